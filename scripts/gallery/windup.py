"""Integrator windup behind a saturated actuator, and two cures: clamping and back-calculation.

Tasks windup_pi, windup_pi_clamp, windup_pi_back_calculation: a first-order plant
``y' = -y + u`` under PI (kp = 2, ki = 5) whose command is clipped to +-1.2, stepped to 1. While
the actuator is saturated the plain PI keeps integrating the error, so its integral ends far
above the 1.0 the plant needs at rest and must be unwound by an error of the other sign: the
output overshoots. Clamping (conditional integration) holds the integral while the clipped output
pushes further out; back-calculation bleeds it by ``kt (u - v)`` (``kt = ki / kp``). The integral
term is not part of the recorded trajectory: it is replayed by the controller's own pure
``update`` over the recorded measurements, exactly as the loop called it.

    python scripts/gallery/windup.py [--quick] [--out DIR]
"""

from __future__ import annotations

import jax
import numpy as np
from _common import parse, plt, save

import jaxctrl as jc
from jaxctrl import tasks

TASKS = {"windup_pi": "no anti-windup", "windup_pi_clamp": "clamping", "windup_pi_back_calculation": "back-calculation"}


def integral_replay(task, traj):
    """The PI's command and integral term ``I_k`` (units of u) at every update, each ``(steps,)``.

    Runs ``controller.update`` over the measurements the loop fed it (``traj.y_meas``) with the
    same reference samples and period; the controller is pure, so this is its state in the loop
    (the replayed command equals the recorded ``traj.u_cmd``).
    """
    ctrl, cp = task.system.controller, task.params["controller"]
    h = task.control_period or task.dt

    def body(state, row):
        t, y_meas = row
        ref = jc.signals.sample(task.reference, task.params["reference"], t)
        u, new = ctrl.update(cp, state, ref, y_meas, h)
        return new, (u[0], state.integral[0])

    state0 = ctrl.init(cp, traj.y_meas[0])
    _, (u, integral) = jax.lax.scan(body, state0, (traj.t, traj.y_meas))
    return u, integral


def main(argv=None):
    args = parse(__doc__, argv)
    horizon = 6.0 if args.quick else 10.0
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7.5, 7.4), sharex=True, height_ratios=(2, 1.1, 1.3))
    colors = ("tab:red", "tab:green", "tab:blue")
    rows, replay_err = [], 0.0
    for (name, label), color in zip(TASKS.items(), colors, strict=True):
        task = tasks.load(name, [f"sim.horizon={horizon}"])

        @jax.jit
        def run(params, task=task):
            traj = task.run(params, record="trajectory").trajectory
            return traj, integral_replay(task, traj)

        traj, (u_replay, integral) = run(task.params)
        t, y, u = np.asarray(traj.t), np.asarray(traj.y[:, 0]), np.asarray(traj.u[:, 0])
        integral = np.asarray(integral)
        replay_err = max(replay_err, float(np.abs(np.asarray(u_replay) - np.asarray(traj.u_cmd[:, 0])).max()))
        over = 100 * max(y.max() - 1.0, 0.0)
        rows.append(f"{label}: overshoot {over:.1f} %, peak integral {integral.max():.2f}")
        ax1.plot(t, y, color=color, lw=1.8, label=f"{label}: overshoot {over:.1f} %")
        ax2.plot(t, u, color=color, lw=1.4)
        ax3.plot(t, integral, color=color, lw=1.6, label=f"{label}: peak {integral.max():.2f}")
    lo, hi = (float(v) for v in np.asarray(task.get(task.params, "actuator.saturation")))
    ax1.axhline(1.0, color="k", ls="--", lw=1, label="reference 1")
    ax1.set_ylabel("output y")
    ax1.set_title(f"PI (kp = 2, ki = 5) on y' = -y + u, u clipped to [{lo:g}, {hi:g}]")
    ax1.legend(fontsize=8, loc="lower right")
    ax1.grid(alpha=0.3)
    ax2.axhline(hi, color="0.4", ls=":", lw=1.1, label=f"saturation {hi:g}")
    ax2.set_ylabel("applied u")
    ax2.legend(fontsize=8, loc="lower right")
    ax2.grid(alpha=0.3)
    ax3.axhline(1.0, color="0.4", ls=":", lw=1.1, label="1.0: the input that holds y = 1")
    ax3.set_ylabel("integral term I")
    ax3.set_xlabel("time (s)")
    ax3.legend(fontsize=8, loc="upper right")
    ax3.grid(alpha=0.3)
    path = save(fig, args.out, "windup")
    print("; ".join(rows))
    print(f"replayed controller commands vs the loop's: max difference {replay_err:.1e}")
    return [path]


if __name__ == "__main__":
    main()
