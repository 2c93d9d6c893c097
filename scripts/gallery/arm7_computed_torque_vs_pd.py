"""Computed torque against PD on the 7-DOF Panda arm (MJX), with a payload the model may not know.

The move of tasks/arm7_computed_torque.toml: every joint of the Panda (tasks/models/panda.xml)
follows a minimum-jerk trajectory from the home pose to a second pose and back (1.5 s each way,
MuJoCo MJX at 2 ms). PD is the joint PD of tasks/arm7_pd.toml (Franka's joint-impedance gains,
no model: gravity and the payload both load the error). Computed torque is
``M(q)(qdd_d + kp e + kd de) + h(q, qd)`` with kp = 400 / s^2, kd = 40 / s (critically damped at
20 rad/s), its model of the arm without the payload (``controller.model_payload = 0``) or with it.
The payload is ``plant.payload_mass`` at the flange (3 kg is the Panda's rated payload). Each
controller's runs are one vmapped program over the payloads.

    python scripts/gallery/arm7_computed_torque_vs_pd.py [--quick] [--out DIR]
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
from _common import parse, plt, save
from _png import compact

from jaxctrl import tasks

PAYLOAD = 2.0  # kg at the flange


def errors(task, settings: list[dict]) -> np.ndarray:
    """Joint error norms ``|q_d - q|`` (rad), ``(len(settings), steps)``: one vmapped rollout."""
    paths = list(settings[0])

    def one(values):
        p = task.params
        for k in paths:
            p = task.set(p, k, values[k])
        traj = task.run(p, record="trajectory").trajectory
        n = traj.r.shape[1]
        return jax.numpy.linalg.norm(traj.r - traj.y[:, :n], axis=1)

    batch = {k: np.asarray([s[k] for s in settings], np.float32) for k in paths}
    return np.asarray(jax.jit(jax.vmap(one))(batch))


def main(argv=None) -> list[Path]:
    args = parse(__doc__, argv)
    horizon = 0.04 if args.quick else 3.5
    sim = [f"sim.horizon={horizon}"]
    ct = tasks.load("arm7_computed_torque", sim)
    # The same move under the joint PD of arm7_pd: the move's task file with arm7_pd's controller.
    cfg = tasks.read_config(tasks.resolve("arm7_computed_torque"))
    cfg["controller"] = tasks.read_config(tasks.resolve("arm7_pd"))["controller"]
    cfg["sim"] = {**cfg["sim"], "horizon": horizon}
    pd = tasks.build(cfg, "arm7_computed_torque with the joint PD of arm7_pd")

    e_pd = errors(pd, [{"plant.payload_mass": 0.0}, {"plant.payload_mass": PAYLOAD}])
    e_ct = errors(
        ct,
        [
            {"plant.payload_mass": 0.0, "controller.model_payload": 0.0},
            {"plant.payload_mass": PAYLOAD, "controller.model_payload": 0.0},
            {"plant.payload_mass": PAYLOAD, "controller.model_payload": PAYLOAD},
        ],
    )
    t = np.arange(ct.steps) * ct.dt
    curves = [
        (e_pd[0], "PD, no payload", "tab:red", "--"),
        (e_pd[1], f"PD, {PAYLOAD:g} kg payload", "tab:red", "-"),
        (e_ct[0], "computed torque, no payload", "tab:blue", "--"),
        (e_ct[1], f"computed torque, {PAYLOAD:g} kg payload, model without it", "tab:blue", "-"),
        (e_ct[2], f"computed torque, {PAYLOAD:g} kg payload in the model", "tab:green", "-"),
    ]
    fig, ax = plt.subplots(figsize=(9, 5.2))
    summary = []
    for e, label, color, ls in curves:
        peak, rms = float(e.max()), float(np.sqrt(np.mean(e**2)))
        summary.append((label, peak, rms))
        ax.plot(t, e, ls, color=color, lw=1.6, label=f"{label}: peak {peak:.2g} rad, RMS {rms:.2g} rad")
    ax.set_yscale("log")
    ax.set(xlabel="time (s)", ylabel="joint error |q_d - q| over the 7 joints (rad)")
    ax.set_title(
        "Panda (MJX, 2 ms): minimum-jerk move out and back (1.5 s each)\n"
        "PD: Franka gains, no model; computed torque: kp = 400 / s², kd = 40 / s",
        fontsize=10,
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower right")
    path = compact(save(fig, args.out, "arm7_computed_torque_vs_pd"))
    for label, peak, rms in summary:
        print(f"{label}: peak {peak:.3g} rad, RMS {rms:.3g} rad")
    return [path]


if __name__ == "__main__":
    main()
