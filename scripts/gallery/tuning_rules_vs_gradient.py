"""Ziegler-Nichols, SIMC and AMIGO against gradient tuning, PI on the dead-time plant e^(-0.5 s) / (s + 1).

Each rule gets its numbers from a simulated experiment on the task's own loop
(tasks/tune_fopdt_pi_iae.toml, RK4 at 10 ms, 20 s unit step): Ziegler-Nichols closed loop from a
P sweep that finds the ultimate gain Ku and period Pu (lecture: PI ``P = 0.45 Ku, Ti = Pu / 1.2``),
SIMC (tau_c = L) and AMIGO from an open-loop step test (reaction curve K, L, T). ``jc.tune`` then
starts from all three rule settings at once (one vmapped program) and descends the IAE of the
same step. Every setting is scored by one more rollout, every physics step recorded.

    python scripts/gallery/tuning_rules_vs_gradient.py [--quick] [--out DIR]
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
from _common import parse, plt, save
from _png import compact

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl import tuning as T

PATHS = ("controller.kp", "controller.ki")


def rule_gains(task, quick: bool) -> tuple[dict, dict]:
    """``{method: (kp, ki)}`` of the three rules, and the experiments' numbers."""
    u = T.ultimate_simulation(task, rtol=1e-2 if quick else 1e-3)
    zn = T.ziegler_nichols_closed(u.gain, u.period)["PI"]
    rc = T.step_test(task.system, task.params, task.steps, task.dt)
    op = T.rules_open(rc.process_gain, rc.dead_time, rc.time_constant)
    gains = {
        "Ziegler-Nichols": (zn.kp, zn.ki),
        "SIMC": (op["simc"]["PI"].kp, op["simc"]["PI"].ki),
        "AMIGO": (op["amigo"]["PI"].kp, op["amigo"]["PI"].ki),
    }
    info = {"Ku": u.gain, "Pu": u.period, "K": rc.process_gain, "L": rc.dead_time, "T": rc.time_constant}
    return gains, info


def scored(task, gains: dict):
    """Trajectories and exact step metrics of each ``(kp, ki)``: one vmapped rollout."""
    kp, ki = (np.asarray([g[i] for g in gains.values()], np.float32) for i in (0, 1))

    def one(kp, ki):
        p = task.set(task.set(task.params, PATHS[0], kp), PATHS[1], ki)
        res = task.run(p, record="both")
        m = {k: jax.numpy.ravel(res.metrics[k])[0] for k in ("iae", "overshoot", "settling_time")}
        return res.trajectory.y[:, 0], res.trajectory.u[:, 0], m

    y, u, m = jax.device_get(jax.jit(jax.vmap(one))(kp, ki))
    return np.asarray(y), np.asarray(u), {k: np.asarray(v) for k, v in m.items()}


def main(argv=None) -> list[Path]:
    args = parse(__doc__, argv)

    task = tasks.load("tune_fopdt_pi_iae")
    gains, info = rule_gains(task, args.quick)

    # Gradient descent on the IAE from the three rule settings at once; the best start wins.
    loss = T.rollout_loss(task, terms={"iae": 1.0})
    starts = {p: np.asarray([g[i] for g in gains.values()], np.float32) for i, p in enumerate(PATHS)}
    iters = 8 if args.quick else 100
    res = jc.tune(loss, task.params, list(PATHS), steps=iters, learning_rate=0.05, starts=starts)
    start_name = list(gains)[res.best_start]
    gains[f"gradient (from {start_name})"] = tuple(float(res.best[p]) for p in PATHS)

    y, u, m = scored(task, gains)
    t = np.arange(task.steps) * task.dt
    names = list(gains)
    colors = ["tab:orange", "tab:green", "tab:purple", "tab:blue"]

    fig = plt.figure(figsize=(13, 5.4))
    gs = fig.add_gridspec(2, 3, width_ratios=(2.2, 1, 1), height_ratios=(2.2, 1))
    ax_y = fig.add_subplot(gs[0, 0])
    ax_u = fig.add_subplot(gs[1, 0], sharex=ax_y)
    for i, n in enumerate(names):
        kp, ki = gains[n]
        lab = f"{n}: kp {kp:.3g}, ki {ki:.3g}, settles in {m['settling_time'][i]:.2f} s"
        ax_y.plot(t, y[i], color=colors[i], lw=2.0 if i == 3 else 1.4, label=lab)
        ax_u.plot(t, u[i], color=colors[i], lw=1.2)
    ax_y.axhline(1.0, color="k", ls="--", lw=1.0, label="reference (unit step)")
    ax_y.set(ylabel="output y", title="PI on e^(-0.5 s)/(s + 1): unit step (first 10 s of 20 s)")
    ax_y.legend(fontsize=8, loc="lower right")
    ax_u.set(xlabel="time (s)", ylabel="input u")
    ax_y.set_xlim(0, 10)
    for ax in (ax_y, ax_u):
        ax.grid(alpha=0.3)

    short = [n.split(" (")[0] if n.startswith("gradient") else n.replace("Ziegler-Nichols", "Z-N") for n in names]
    for col, (key, label) in enumerate((("iae", "IAE over the 20 s step"), ("overshoot", "overshoot (%)"))):
        ax = fig.add_subplot(gs[:, 1 + col])
        bars = ax.bar(range(len(names)), m[key], color=colors)
        ax.bar_label(bars, fmt="%.3g", fontsize=8)
        ax.set_xticks(range(len(names)), short, rotation=30, ha="right", fontsize=8)
        ax.set_title(label, fontsize=10)
        ax.set_ylim(0, 1.15 * np.nanmax(m[key]))
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(
        f"Ku = {info['Ku']:.3g}, Pu = {info['Pu']:.3g} s (simulated P sweep); reaction curve K = {info['K']:.3g}, "
        f"L = {info['L']:.3g} s, T = {info['T']:.3g} s; gradient: Adam, {iters} iterations x 3 starts",
        fontsize=9,
    )
    path = compact(save(fig, args.out, "tuning_rules_vs_gradient"))
    for i, n in enumerate(names):
        print(
            f"{n}: kp {gains[n][0]:.4g} ki {gains[n][1]:.4g}  IAE {m['iae'][i]:.4f}  "
            f"overshoot {m['overshoot'][i]:.1f} %  settling {m['settling_time'][i]:.2f} s"
        )
    return [path]


if __name__ == "__main__":
    main()
