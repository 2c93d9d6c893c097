"""Compliant motion on the table: the Panda's tip traces a square with a stiff and a compliant z.

    python scripts/compliant_surface.py [--horizon S] [--png FILE] [--npz FILE] [--json FILE]

Runs the task ``arm7_compliant_surface`` (OSC stiff in x, y, pure damping and a 5 N push in z)
and the same task with a stiff z (``kp = 900`` on every axis, no push) as one vmapped MJX
rollout, and draws the tip's path over the table (top view), the normal contact force and the
tip's height over the table against time. Both follow a path planned 1 cm below the surface.
Prints the contact force and the x-y tracking error while the tip slides.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl import tasks

ROOT = Path(__file__).resolve().parents[1]
TASK = "arm7_compliant_surface"
STIFF = ["controller.kp=[900.0,900.0,900.0]", "controller.force_ff=[0.0,0.0,0.0]"]
LABELS = ("compliant z (kp_z = 0, 5 N push)", "stiff z (kp_z = 900 1/s^2)")
SURFACE = 0.519 + 0.02  # table plane + tip sphere radius: the tip centre's height on the table, m
SLIDING = 1.0  # s: the tip is on the table from here on (touch-down before)


def simulate(horizon=None):
    """``t (steps,)``, ``y (2, steps, ny)``, ``r (2, steps, 3)`` of the compliant and stiff runs."""
    sets = [] if horizon is None else [f"sim.horizon={horizon}"]
    soft, stiff = tasks.load(TASK, sets), tasks.load(TASK, sets + STIFF)

    def run(p):
        tr = soft.run(p, record="trajectory").trajectory
        return tr.y, tr.r

    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), soft.params, stiff.params)
    y, r = jax.jit(jax.vmap(run))(batch)
    return np.arange(soft.steps) * soft.dt, np.asarray(y), np.asarray(r)


def summary(t, y, r):
    k = t >= SLIDING
    out = {}
    for label, yi, ri in zip(LABELS, y, r, strict=True):
        f = yi[k, 3]
        err = np.linalg.norm(yi[k, :2] - ri[k, :2], axis=1)
        out[label] = {
            "force_mean_N": float(np.mean(f)),
            "force_max_N": float(np.max(f)),
            "force_max_touchdown_N": float(np.max(yi[~k, 3])),
            "in_contact": float(np.mean(f > 0.5)),
            "xy_error_rms_mm": float(1e3 * np.sqrt(np.mean(err**2))),
            "xy_error_max_mm": float(1e3 * np.max(err)),
            "depth_mean_mm": float(1e3 * np.mean(SURFACE - yi[k, 2])),
        }
    return out


def plot(t, y, r, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4.0), constrained_layout=True)
    colors = ("tab:blue", "tab:red")
    ax[0].plot(r[0, :, 1], r[0, :, 0], color="0.6", lw=1.0, ls="--", label="planned path")
    for label, c, yi in zip(LABELS, colors, y, strict=True):
        ax[0].plot(yi[:, 1], yi[:, 0], color=c, lw=1.2, label=label)
        ax[1].plot(t, yi[:, 3], color=c, lw=1.0, label=label)
        ax[2].plot(t, 1e3 * (yi[:, 2] - SURFACE), color=c, lw=1.0, label=label)
    ax[2].plot(t, 1e3 * (r[0, :, 2] - SURFACE), color="0.6", lw=1.0, ls="--", label="planned (1 cm below)")
    ax[2].axhline(0.0, color="k", lw=0.6)
    ax[0].set(xlabel="y (m)", ylabel="x (m)", title="tip over the table (top view)", aspect="equal")
    ax[0].legend(fontsize=7, loc="upper right")
    ax[1].set(xlabel="t (s)", ylabel="normal force (N)", title="contact force (touch sensor)")
    ax[1].set_ylim(0.0, min(ax[1].get_ylim()[1], 80.0))
    ax[1].legend(fontsize=8)
    ax[2].set(xlabel="t (s)", ylabel="tip height over the table (mm)", title="z: the surface stops the tip")
    ax[2].legend(fontsize=8)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, help="s (default: the task's)")
    ap.add_argument("--png", default=str(ROOT / "docs" / "img" / "arm7_compliant_surface.png"))
    ap.add_argument("--npz", help="write t, y, r here")
    ap.add_argument("--json", help="write the summary here")
    args = ap.parse_args(argv)
    t, y, r = simulate(args.horizon)
    if args.npz:
        np.savez(args.npz, t=t, y=y, r=r)
    s = summary(t, y, r)
    for label, row in s.items():
        print(
            f"{label:<34} force {row['force_mean_N']:.2f} N mean, {row['force_max_N']:.2f} N max while sliding "
            f"({row['force_max_touchdown_N']:.2f} N at touch-down), in contact {100 * row['in_contact']:.1f} %; "
            f"x-y error {row['xy_error_rms_mm']:.2f} mm RMS, {row['xy_error_max_mm']:.2f} mm max; "
            f"{row['depth_mean_mm']:.2f} mm into the table"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(s, indent=2) + "\n")
    plot(t, y, r, args.png)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
