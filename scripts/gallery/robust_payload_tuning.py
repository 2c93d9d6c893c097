"""Robust against nominal tuning over payloads: computed-torque gains of a 2-link arm (MJX).

The setting of tasks/tune_arm7_payload.toml, reduced to the 2-link planar arm of
tasks/models/arm2.xml (links 0.5 m / 1 kg and 0.4 m / 0.8 kg in a vertical plane, torque limits
30 / 15 N m) so that the tuning finishes in minutes on a CPU: computed torque
``M(q)(qdd_d + kp e + kd de) + h(q, qd)`` whose model has no payload, a minimum-jerk move from
(-1.2, 0.3) to (0.3, 0.6) rad in 1 s (1.2 s horizon, MJX at 2 ms), joint-angle noise of 1e-3 rad.
The loss is the ISE of the joint error: stiffer gains follow an unmodelled payload better but
feed more noise into the torques. ``jc.tune`` tunes kp and kd (common to both joints) twice:
nominal, with no payload, and robust, the smooth maximum (``jc.tuning.reduce_scenarios``) over
payloads of 0, 1/3, 2/3 and 1 kg at the tip (held out straight, the Panda's 3 kg would need more
than this arm's 30 N m shoulder). Both are then evaluated across payloads.

    python scripts/gallery/robust_payload_tuning.py [--quick] [--out DIR]
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import parse, plt, save
from _png import compact

import jaxctrl as jc
from jaxctrl import tasks

PATHS = ["controller.kp", "controller.kd"]
PAYLOADS = [0.0, 1 / 3, 2 / 3, 1.0]  # kg, the robust tune's scenarios
BOUNDS = {"controller.kp": (25.0, 4000.0), "controller.kd": (2.0, 400.0)}


def arm_task(horizon: float):
    """The 2-link arm's computed-torque task (a task file's tables, built in place)."""
    config = {
        "name": "arm2_computed_torque_payload",
        "plant": {"kind": "mjx_arm", "model": "arm2", "payload_mass": 0.0},
        "controller": {"kind": "computed_torque", "kp": 100.0, "kd": 20.0, "model_payload": 0.0},
        "reference": {"kind": "minimum_jerk", "waypoints": [[-1.2, 0.3], [0.3, 0.6]], "times": [0.0, 1.0]},
        "sensor": {"noise_std": 1e-3, "seed": 0},
        "sim": {"dt": 0.002, "horizon": horizon, "x0": [-1.2, 0.3, 0.0, 0.0]},
    }
    return tasks.build(config, "arm2_computed_torque_payload")


def payload_loss(task):
    """``loss(params)``: the smooth maximum over ``params["payloads"]`` (kg) of the step's joint ISE."""
    base = jc.tuning.rollout_loss(task, terms={"ise": 1.0})

    def loss(params):
        core = {k: v for k, v in params.items() if k != "payloads"}

        def at(mass):
            value, aux = base(task.set(core, "plant.payload_mass", mass))
            return value, aux["stable"]

        values, stable = jax.vmap(at)(params["payloads"])
        return jc.tuning.reduce_scenarios(values, "max"), {"stable": jnp.all(stable), "scenario_loss": values}

    loss.has_aux = True
    return loss


def main(argv=None) -> list[Path]:
    args = parse(__doc__, argv)
    task = arm_task(0.1 if args.quick else 1.2)
    iters = 2 if args.quick else 12
    loss = payload_loss(task)
    tuned = {}
    for name, payloads in (("nominal (0 kg)", [0.0] * len(PAYLOADS)), ("robust (0-1 kg, max)", PAYLOADS)):
        # One loss for both tunes: the payloads are params, so the second run reuses the program.
        params0 = {**task.params, "payloads": jnp.asarray(payloads, jnp.float32)}
        res = jc.tune(loss, params0, PATHS, steps=iters, learning_rate=0.25, bounds=BOUNDS)
        tuned[name] = {p: float(res.best[p]) for p in PATHS}
        tuned[name]["history"] = np.asarray(res.history["loss"][0])
        tuned[name]["wall"] = res.info["wall_time_s"]

    # Both gain sets at every payload, one vmapped program: ISE and the joint error over time.
    masses = np.linspace(0.0, 1.0, 5 if args.quick else 11)

    def one(kp, kd, m):
        p = task.set(task.set(task.set(task.params, PATHS[0], kp), PATHS[1], kd), "plant.payload_mass", m)
        traj = task.run(p, record="trajectory").trajectory
        e = traj.r - traj.y[:, : traj.r.shape[1]]
        return jnp.sum(e**2) * task.dt, jnp.linalg.norm(e, axis=1)

    names = list(tuned)
    kp = np.asarray([tuned[n][PATHS[0]] for n in names], np.float32)
    kd = np.asarray([tuned[n][PATHS[1]] for n in names], np.float32)
    ise, err = jax.jit(jax.vmap(jax.vmap(one, (None, None, 0)), (0, 0, None)))(kp, kd, masses.astype(np.float32))
    ise, err = np.asarray(ise), np.asarray(err)

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(14, 4.6))
    colors = {names[0]: "tab:gray", names[1]: "tab:blue"}
    t = np.arange(task.steps) * task.dt
    for i, n in enumerate(names):
        g = tuned[n]
        lab = f"{n}: kp {g[PATHS[0]]:.0f} /s², kd {g[PATHS[1]]:.1f} /s"
        ax1.plot(masses, ise[i], "-o", ms=4, color=colors[n], label=lab)
        ax2.plot(t, err[i, -1], color=colors[n], lw=1.3, label=f"{n}: ISE {ise[i, -1]:.2g} rad² s")
        ax3.plot(np.arange(1, iters + 1), g["history"], color=colors[n], label=n)
    ax1.axvspan(PAYLOADS[0], PAYLOADS[-1], color="tab:blue", alpha=0.06, label="robust tune's payloads")
    ax1.set(
        yscale="log",
        xlabel="payload at the tip (kg), not in the controller's model",
        ylabel="ISE of the joint error (rad² s)",
    )
    ax1.set_title("tuned gains evaluated across payloads", fontsize=10)
    ax2.set(yscale="log", xlabel="time (s)", ylabel="joint error |q_d - q| (rad)")
    ax2.set_title(f"the move with a {masses[-1]:g} kg payload (noise 1e-3 rad)", fontsize=10)
    ax3.set(yscale="log", xlabel="Adam iteration", ylabel="tuning loss")
    ax3.set_title("loss while tuning (smooth max of the ISE over 4 payloads)", fontsize=10)
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(
        f"2-link arm (MJX, 2 ms, {task.horizon:g} s), computed torque with no payload in its model: "
        f"kp, kd tuned by jc.tune ({iters} Adam iterations each)",
        fontsize=10,
    )
    path = compact(save(fig, args.out, "robust_payload_tuning"))
    for i, n in enumerate(names):
        g = tuned[n]
        print(
            f"{n}: kp {g[PATHS[0]]:.4g} kd {g[PATHS[1]]:.4g} (tuned in {g['wall']:.0f} s); ISE at "
            + ", ".join(f"{m:.2g} kg {v:.3g}" for m, v in zip(masses, ise[i], strict=True))
        )
    return [path]


if __name__ == "__main__":
    main()
