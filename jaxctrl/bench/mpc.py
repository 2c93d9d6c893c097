"""MPC closed-loop throughput (``jaxctrl bench --mpc``): jaxctrl's ``kind = "mpc"`` against
python-control's ``optimal`` module solving the same problem at every step.

The problem: the double integrator (``m = 1``) moved by 1 (a unit step reference), ``|u| <= 1``,
``PERIODS`` controller periods of ``H`` s (one physics step each, RK4), a plan of ``HORIZON``
periods with ``q = 1`` on the position error, ``r`` on the input and ``qf = 10`` on the terminal
position error; the state estimate is the EKF on the position.

* **jaxctrl**: ``batch`` closed loops in one ``jax.vmap``, each with its own effort weight
  ``r`` in ``[0.005, 0.05]``, for the ``gradient`` solver (Adam, ``iterations`` per update)
  and the ``mppi`` solver (``samples`` plans, one round): closed-loop steps (controller
  updates) per second over the whole batch, best of ``repeat`` runs after compilation (wall
  seconds, and the process's CPU seconds by ``time.process_time`` beside them).
* **python-control** (the peer, on the CPU): ``control.optimal.solve_ocp`` of the same
  discrete-time problem (ZOH model, state known, input range constraint, warm-started from the
  shifted previous solution) once per step of one loop, ``peer_steps`` steps: steps per second.
"""

from __future__ import annotations

import time

H = 0.05  # controller period, s
HORIZON = 20  # planned periods
PERIODS = 100  # closed-loop periods per rollout
Q, QF, R = 1.0, 10.0, 0.01


def task(solver: str, *, iterations: int = 20, samples: int = 256, periods: int = PERIODS):
    """The benchmark's closed loop for ``solver`` as a task."""
    from jaxctrl import tasks

    ctrl = {"kind": "mpc", "solver": solver, "horizon": HORIZON, "q": Q, "r": R, "qf": QF, "u_min": -1.0, "u_max": 1.0}
    if solver == "gradient":
        ctrl.update(iterations=iterations, learning_rate=0.1)
    else:
        ctrl.update(samples=samples, noise_std=0.5, temperature=0.1)
    config = {
        "name": f"bench_mpc_{solver}",
        "plant": {"kind": "double_integrator", "m": 1.0},
        "controller": ctrl,
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": H, "horizon": periods * H},
    }
    return tasks.build(config, "bench_mpc")


def _best(fn, repeat):
    """``(wall s, process CPU s)`` of the fastest of ``repeat`` calls."""
    import jax

    best = (float("inf"), float("inf"))
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn())
        best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
    return best


def jaxctrl_rows(batch=4096, periods=PERIODS, repeat=3, iterations=20, samples=256):
    """Steps per second of ``batch`` vmapped MPC loops, per solver."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    rows = []
    r = jnp.asarray(np.random.default_rng(0).uniform(0.005, 0.05, batch), jnp.result_type(float))
    for solver in ("gradient", "mppi"):
        t = task(solver, iterations=iterations, samples=samples, periods=periods)

        def run(rw, t=t):
            return t.run(t.set(t.params, "controller.r", rw), record="metrics", metric_samples=16).metrics["ise"]

        f = jax.jit(jax.vmap(run))
        t0 = time.perf_counter()
        ise = jax.block_until_ready(f(r))
        first = time.perf_counter() - t0
        sec, cpu = _best(lambda f=f: f(r), repeat)
        work = f"{iterations} Adam iterations" if solver == "gradient" else f"{samples} samples, 1 round"
        rows.append(
            {
                "name": f"jaxctrl mpc, {solver} ({work})",
                "solver": solver,
                "batch": batch,
                "periods": periods,
                "seconds": sec,
                "cpu_s": cpu,
                "first_call_s": first,
                "steps_per_s": batch * periods / sec,
                "ise_median": float(np.median(np.asarray(ise))),
            }
        )
    return rows


def peer_row(peer_steps=10):
    """python-control's ``solve_ocp`` once per closed-loop step of one loop (the CPU peer)."""
    import numpy as np

    try:
        import control as ct
        import control.optimal as opt
    except ImportError:  # the test extra brings it
        return None
    import scipy.linalg as sla

    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    E = sla.expm(np.block([[A, B], [np.zeros((1, 3))]]) * H)
    Ad, Bd = E[:2, :2], E[:2, 2:]
    sys = ct.ss(Ad, Bd, np.array([[1.0, 0.0]]), 0, H)
    target = np.array([1.0, 0.0])
    Qx = np.diag([Q, 0.0])
    cost = opt.quadratic_cost(sys, Qx, [[R]], x0=target, u0=0.0)
    term = opt.quadratic_cost(sys, np.diag([QF, 0.0]), None, x0=target)
    cons = [opt.input_range_constraint(sys, [-1.0], [1.0])]
    timepts = np.arange(HORIZON + 1) * H
    x = np.zeros(2)
    guess = np.zeros((1, HORIZON + 1))
    us = []
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(peer_steps):
        res = opt.solve_ocp(sys, timepts, x, cost, cons, terminal_cost=term, initial_guess=guess, print_summary=False)
        u = np.atleast_2d(res.inputs)
        us.append(float(u[0, 0]))
        guess = np.concatenate([u[:, 1:], u[:, -1:]], axis=1)
        x = Ad @ x + Bd[:, 0] * u[0, 0]
    sec, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "name": "python-control optimal.solve_ocp per step (CPU)",
        "steps": peer_steps,
        "seconds": sec,
        "cpu_s": cpu,
        "steps_per_s": peer_steps / sec,
        "first_inputs": us[:3],
        "version": ct.__version__,
    }


def run(batch=4096, periods=PERIODS, repeat=3, iterations=20, samples=256, peer_steps=10) -> dict:
    """The MPC rows of ``jaxctrl bench --mpc`` (see the module docstring)."""
    import jax

    rows = jaxctrl_rows(batch=batch, periods=periods, repeat=repeat, iterations=iterations, samples=samples)
    peer = peer_row(peer_steps)
    out = {"device": str(jax.devices()[0]), "rows": rows, "peer": peer}
    if peer is not None:
        for r in rows:
            r["ratio_to_peer"] = r["steps_per_s"] / peer["steps_per_s"]
    return out


def table(res: dict) -> str:
    """The MPC rows as plain text."""
    lines = [f"MPC closed loop: double integrator, horizon {HORIZON} x {H} s, |u| <= 1 ({res['device']})"]
    lines.append(f"{'':52s} {'batch':>7s} {'seconds':>9s} {'cpu s':>9s} {'steps/s':>12s} {'vs peer':>9s}")
    for r in res["rows"]:
        ratio = f"{r['ratio_to_peer']:9.1f}" if "ratio_to_peer" in r else ""
        lines.append(
            f"{r['name']:52s} {r['batch']:7d} {r['seconds']:9.3f} {r['cpu_s']:9.3f} {r['steps_per_s']:12.4g} {ratio}"
        )
    p = res.get("peer")
    if p:
        lines.append(f"{p['name']:52s} {1:7d} {p['seconds']:9.3f} {p['cpu_s']:9.3f} {p['steps_per_s']:12.4g}")
    return "\n".join(lines)
