"""The lecture's arm holding a box under P control: more gain, less sag; too slow a loop goes unstable.

(a) Torque P control of the arm with the box (tasks/arm_box_torque_p.toml: 20 kg at 0.5 m, 5 kg
at 0.7 m, gravity torque 132.4 N m at the horizontal): the arm settles where the P torque holds
the weight, ``kp theta + 132.4 cos(theta) = 0``, so the sag shrinks as kp rises but never
vanishes. (b) The same law at kp = 500 run by a slower controller (zero-order hold): the
sampled loop rings more and more and at 1 Hz it diverges. (c) The lecture's exercise
(tasks/arm_velocity_p_1hz.toml): a velocity-controlled joint dropping at 1 rad/s under its load,
P control at 1 Hz: ``e[k+1] = (1 - kp) e[k] + 1``, offset 1/kp, unstable for kp > 2.

    python scripts/gallery/arm_p_gain.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np
from _common import parse, plt, save
from _png import compact

from jaxctrl import tasks

TORQUE_KP = (150.0, 300.0, 600.0, 1200.0, 2400.0)  # N m / rad
SAMPLED_KP = 500.0  # the task's gain
PERIODS = (0.001, 0.1, 0.2, 1.0)  # controller periods, s
VELOCITY_KP = (0.5, 1.0, 1.5, 1.8, 2.1)  # (rad/s) / rad


def sag(kp: float, gravity_torque: float) -> float:
    """Equilibrium angle (rad) of ``kp (0 - theta) = gravity_torque cos(theta)`` (Newton)."""
    th = -gravity_torque / kp
    for _ in range(50):
        th -= (kp * th + gravity_torque * math.cos(th)) / (kp - gravity_torque * math.sin(th))
    return th


def responses(task, path: str, values) -> np.ndarray:
    """Output trajectories ``(len(values), steps)`` of ``task`` with ``path`` set to each value: one vmap."""

    def one(v):
        return task.run(task.set(task.params, path, v), record="trajectory").trajectory.y[:, 0]

    return np.asarray(jax.jit(jax.vmap(one))(np.asarray(values, np.float32)))


def main(argv=None) -> list[Path]:
    args = parse(__doc__, argv)

    horizon = 2.0 if args.quick else 5.0
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(13.5, 4.4))

    # (a) The torque P family at 1 kHz.
    box = tasks.load("arm_box_torque_p", [f"sim.horizon={horizon}"])
    g = float(box.params["plant"]["gravity_torque"])
    t = np.arange(box.steps) * box.dt
    ys = responses(box, "controller.kp", TORQUE_KP)
    sags = []
    for kp, y in zip(TORQUE_KP, ys, strict=True):
        s = sag(kp, g)
        sags.append((kp, float(y[-1]), s))
        ax1.plot(
            t, np.degrees(y), lw=1.6, label=f"kp = {kp:g}: sag {np.degrees(y[-1]):.1f}° (theory {np.degrees(s):.1f}°)"
        )
    ax1.axhline(0.0, color="k", ls="--", lw=1.0, label="target q_d = 0 (horizontal)")
    ax1.set(
        title="(a) torque P at 1 kHz: sag ≈ gravity torque / kp",
        xlabel="time (s)",
        ylabel="arm angle θ (deg)",
    )

    # (b) The task's gain, sampled more and more slowly.
    for h in PERIODS:
        hz = 1.0 / h
        task = tasks.load("arm_box_torque_p", [f"sim.horizon={2 * horizon}", f"sim.control_period={h}"])
        y = np.asarray(task.run(record="trajectory").trajectory.y[:, 0])
        tt = np.arange(task.steps) * task.dt
        late = np.abs(y[len(y) // 2 :] - sag(SAMPLED_KP, g)).max()
        verdict = (
            "diverges (run stopped at |θ| = 1e6 rad)" if not late < 1.0 else f"swings ±{np.degrees(late):.1f}° late on"
        )
        ax2.plot(tt, np.degrees(y), lw=1.4, label=f"{hz:g} Hz (h = {h:g} s): {verdict}")
    ax2.axhline(np.degrees(sag(SAMPLED_KP, g)), color="k", ls=":", lw=1.0, label="sag at kp = 500")
    ax2.set_ylim(-150, 60)
    ax2.set(
        title=f"(b) the same law, kp = {SAMPLED_KP:g}, at slower control rates",
        xlabel="time (s)",
        ylabel="arm angle θ (deg)",
    )

    # (c) The lecture's 1 Hz velocity-control exercise.
    vel = tasks.load("arm_velocity_p_1hz", [f"sim.horizon={12.0 if args.quick else 30.0}"])
    tv = np.arange(vel.steps) * vel.dt
    yv = responses(vel, "controller.kp", VELOCITY_KP)
    offsets = []
    for kp, y in zip(VELOCITY_KP, yv, strict=True):
        if abs(1.0 - kp) < 1.0:
            offsets.append((kp, float(1.0 - y[-1])))
            lab = f"kp = {kp:g}: offset {1.0 - y[-1]:.2f} rad (1/kp = {1 / kp:.2f})"
        else:
            offsets.append((kp, math.nan))
            lab = f"kp = {kp:g}: unstable, |1 - kp| = {abs(1 - kp):.1f} > 1"
        ax3.plot(tv, y, lw=1.4, label=lab)
    ax3.axhline(1.0, color="k", ls="--", lw=1.0, label="target q_d = 1 rad")
    ax3.set_ylim(-3.0, 3.0)
    ax3.set(
        title="(c) lecture: velocity P at 1 Hz, load 1 rad/s",
        xlabel="time (s)",
        ylabel="joint angle q (rad)",
    )
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="lower right")
    path = compact(save(fig, args.out, "arm_p_gain"))
    print(
        "sag (deg, simulated / theory): "
        + ", ".join(f"kp {k:g}: {np.degrees(y):.1f}/{np.degrees(s):.1f}" for k, y, s in sags)
    )
    print(
        "1 Hz velocity P offset (rad): "
        + ", ".join(f"kp {k:g}: " + (f"{o:.2f}" if math.isfinite(o) else "unstable") for k, o in offsets)
    )
    return [path]


if __name__ == "__main__":
    main()
