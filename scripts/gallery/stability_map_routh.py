"""A simulated stability map with its Routh-Hurwitz boundary, continuous and sampled.

PID on the lecture's mass-damper ``M x'' + b x' = u`` (tasks/sweep_pid_mass_damper.toml: M = 1,
b = 0.5, Kd = 1.5), a Kp x Ki log grid swept by ``jc.sweep`` (one vmapped rollout per point, 20 s
unit step, RK4 at 10 ms); every cell is coloured by the class the simulation gave it. The black
dashed line is the analytic boundary: Routh-Hurwitz on the closed loop's characteristic
polynomial ``M s^3 + (b + Kd) s^2 + Kp s + Ki`` (the lecture's ``Ki < (b + Kd) Kp / M``, dotted),
and for the same law run by a controller sampled every 0.2 s, Routh-Hurwitz on the exact
zero-order-hold loop mapped from z to w (``z = (1 + w) / (1 - w)``): sampling bends the boundary
down at high gains, and the simulation follows it.

    python scripts/gallery/stability_map_routh.py [--quick] [--out DIR]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from _common import parse, plt, save
from _png import compact

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.metrics import CLASSES
from jaxctrl.plot.sweep import COLORS

PERIOD = 0.2  # s, the sampled controller of the right panel


def panel(ax, task, n: int, title: str):
    """Sweep ``task`` on an n x n Kp x Ki grid, draw its classes and boundaries; return the agreement."""
    axes = [
        {"path": "controller.kp", "log": [1.0, 100.0], "n": n},
        {"path": "controller.ki", "log": [0.5, 1000.0], "n": n},
    ]
    ds = jc.sweep(task, axes, variables=["ise"], progress=False)
    kp, ki = ds["controller.kp"].values, ds["controller.ki"].values
    cls = ds.classification.transpose("controller.ki", "controller.kp").values
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cmap = ListedColormap([COLORS[c] for c in CLASSES])
    ax.pcolormesh(kp, ki, cls, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, len(CLASSES)), cmap.N), shading="nearest")

    # Routh-Hurwitz of the linear loop (plant model x PID law, continuous or sampled at h):
    # at the cell centres for the agreement, on a fine grid for the drawn boundary.
    p = task.params
    A, B, C, D, _ = (np.asarray(x, np.float64) for x in task.system.plant.linear(p["plant"]))
    h = task.control_period if task.control_period and task.control_period > task.dt else None

    def routh(kp_, ki_):
        c = p["controller"]
        return jc.sweeps.loop_stable(A, B, C, D, "pid", kp_, ki_, float(c["kd"]), float(c["derivative_filter"]), h)

    gk, gi = np.meshgrid(kp, ki, indexing="ij")
    agree = float(np.mean(ds.stable.transpose("controller.kp", "controller.ki").values == routh(gk, gi)))
    fk, fi = np.meshgrid(np.geomspace(1, 100, 241), np.geomspace(0.5, 1000, 241))
    ax.contour(fk, fi, routh(fk, fi).astype(float), levels=[0.5], colors="k", linewidths=2.2, linestyles="--")
    label = "Routh-Hurwitz boundary" + (f" (z -> w, h = {h:g} s)" if h else "")
    ax.plot([], [], "k--", lw=2.2, label=label)
    m, b, kd = float(p["plant"]["m"]), float(p["plant"]["b"]), float(p["controller"]["kd"])
    line = np.geomspace(1, 100, 50)
    ax.plot(line, (b + kd) * line / m, ":", color="w", lw=1.6, label="lecture, continuous: Ki = (b + Kd) Kp / M")
    ax.set(xscale="log", yscale="log", xlim=(1, 100), ylim=(0.5, 1000))
    ax.set(xlabel="Kp (N/m)", ylabel="Ki (N/(m s))")
    ax.set_title(f"{title}\nsimulation and Routh-Hurwitz agree on {100 * agree:.1f} % of {n}x{n} cells", fontsize=10)
    return agree, ds


def main(argv=None) -> list[Path]:
    args = parse(__doc__, argv)
    n = 12 if args.quick else 64
    fig, axs = plt.subplots(1, 2, figsize=(12.5, 5.4), sharey=True)
    cont = tasks.load("sweep_pid_mass_damper")
    sampled = tasks.load("sweep_pid_mass_damper", [f"sim.control_period={PERIOD}"])
    a1, ds = panel(axs[0], cont, n, "PID at the physics step (10 ms)")
    a2, _ = panel(axs[1], sampled, n, f"the same PID sampled every {PERIOD:g} s (zero-order hold)")
    import matplotlib.patches as mpatches

    counts = ds.classification.values.ravel()
    handles = [
        mpatches.Patch(color=COLORS[c], label=f"{c.replace('_', ' ')} (simulated)")
        for i, c in enumerate(CLASSES)
        if np.any(counts == i) or c == "unstable"
    ]
    for ax in axs:
        h, _ = ax.get_legend_handles_labels()
        ax.legend(handles=h + handles, fontsize=8, loc="upper left", framealpha=0.9)
    fig.suptitle("PID on M x'' + b x' = u (M = 1 kg, b = 0.5 N s/m, Kd = 1.5 N s/m): stable region of Kp x Ki")
    path = compact(save(fig, args.out, "stability_map_routh"))
    print(
        f"simulated stable vs Routh-Hurwitz: same verdict on {100 * a1:.1f} % of the cells (continuous), "
        f"{100 * a2:.1f} % (sampled, h = {PERIOD:g} s)"
    )
    return [path]


if __name__ == "__main__":
    main()
