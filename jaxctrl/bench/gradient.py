"""Gradient and tuning throughput (part of ``jaxctrl bench``).

* **gradient / forward**: the tuning loss of PID + mass-spring-damper (``jaxctrl bench``'s
  plant, ``steps`` RK4 steps, the ISE of :func:`jaxctrl.tuning.rollout_loss` on its default
  settings) over ``batch`` gain sets under ``jax.vmap``: the loss alone (forward), its gradient
  with respect to ``kp, ki, kd`` by forward mode (``jax.jacfwd``) and by reverse mode
  (``jax.value_and_grad``, the time loop checkpointed), and the sweep's rollout (``jc.rollout``,
  streaming ISE) as a second baseline. Best of ``repeat`` runs after compilation; memory is
  XLA's compiled temporary buffers (``memory_analysis``), per rollout.
* **tuning run**: :func:`jaxctrl.tune` of the same loss from ``starts`` random gain sets,
  ``iterations`` iterations each, in one vmapped program: wall time with and without the first
  (compiling) call.
* **arm gradient** (``--arm``): the reverse-mode gradient of an MJX arm's tracking loss with
  respect to per-joint ``kp, kd`` (tasks/tune_arm7_payload.toml, nominal payload), its memory and
  time beside the forward loss, at ``arm_batch`` gain sets.
"""

from __future__ import annotations

import time

from jaxctrl.bench._task import bench_task
from jaxctrl.bench._timing import best_median, compiled, times


def _compiled(fn, *args):
    c, compile_s, ma = compiled(fn, *args)
    temp = None if ma is None else int(ma.temp_size_in_bytes)
    out = None if ma is None else int(ma.output_size_in_bytes)
    return c, compile_s, temp, out


def _gains(batch, dtype):
    import jax.numpy as jnp
    import numpy as np

    rng = np.random.default_rng(0)
    kp = jnp.asarray(rng.uniform(5.0, 50.0, batch), dtype)
    ki = jnp.asarray(rng.uniform(0.5, 5.0, batch), dtype)
    kd = jnp.asarray(rng.uniform(1.0, 10.0, batch), dtype)
    return kp, ki, kd


def gradient(batch=65536, steps=1000, dt=1e-3, repeat=3):
    """Forward loss vs its gradient in both modes (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    from jaxctrl.tuning import rollout_loss
    from jaxctrl.tuning.loss import set_path

    task = bench_task(steps, dt)
    loss = rollout_loss(task.system, task.reference, task.steps, task.dt, terms={"ise": 1.0}, params=task.params)
    base = task.params

    def value(g):
        p = base
        for name, v in zip(("kp", "ki", "kd"), g, strict=True):
            p = set_path(p, f"controller.{name}", v)
        return loss(p)[0]

    def sweep_rollout(g):
        p = base
        for name, v in zip(("kp", "ki", "kd"), g, strict=True):
            p = set_path(p, f"controller.{name}", v)
        return task.run(p, metrics=("ise",)).metrics["ise"]

    fns = {
        "loss (forward)": jax.vmap(lambda *g: value(g)),
        "rollout, streaming ISE (sweep path)": jax.vmap(lambda *g: sweep_rollout(g)),
        "gradient, forward mode (jacfwd)": jax.vmap(lambda *g: jax.jacfwd(value)(g)),
        "gradient, reverse mode (value_and_grad)": jax.vmap(lambda *g: jax.value_and_grad(value)(g)),
    }
    g = _gains(batch, jnp.result_type(float))
    rows = []
    for name, fn in fns.items():
        c, comp, temp, out = _compiled(fn, *g)
        sec, med = best_median(times(lambda c=c: c(*g), repeat))
        rows.append(
            {
                "name": name,
                "seconds": sec,
                "median_s": med,
                "compile_s": comp,
                "temp_bytes": temp,
                "temp_bytes_per_rollout": None if temp is None else temp / batch,
            }
        )
    fwd = rows[0]["seconds"]
    for r in rows:
        r["ratio_to_loss"] = r["seconds"] / fwd
        r["ratio_to_rollout"] = r["seconds"] / rows[1]["seconds"]
    from jaxctrl.tuning import FORWARD_MAX

    default = "forward" if 3 <= FORWARD_MAX else "reverse"
    pick = rows[2] if default == "forward" else rows[3]
    return {
        "batch": batch,
        "steps": steps,
        "dt": dt,
        "tuned": ["controller.kp", "controller.ki", "controller.kd"],
        "default_mode": default,
        "rows": rows,
        "grad_over_forward": pick["ratio_to_loss"],
        "grad_over_rollout": pick["ratio_to_rollout"],
    }


def tuning_run(starts=1000, iterations=200, steps=1000, dt=1e-3):
    """Wall time of one multi-start tuning run on its default settings."""
    import jax

    from jaxctrl import tune
    from jaxctrl.tuning import rollout_loss

    task = bench_task(steps, dt)
    loss = rollout_loss(task.system, task.reference, task.steps, task.dt, terms={"ise": 1.0}, params=task.params)
    paths = ["controller.kp", "controller.ki", "controller.kd"]
    t0 = time.perf_counter()
    res = tune(loss, task.params, paths, steps=iterations, starts=starts, init="random", seed=0)
    wall = time.perf_counter() - t0
    return {
        "starts": starts,
        "iterations": iterations,
        "steps": steps,
        "dt": dt,
        "wall_s": wall,
        "first_call_s": res.info["first_call_s"],
        "after_first_call_s": wall - res.info["first_call_s"],
        "mode": res.info["mode"],
        "best_loss": res.loss,
        "initial_loss_of_best": res.initial_loss,
        "rejected": res.info["rejected"],
        "rollouts": starts * iterations,
        "device": jax.devices()[0].device_kind,
    }


def arm_gradient(batch=1024, task_name="tune_arm7_payload", repeat=2):
    """Reverse-mode gradient of the arm task's tracking loss (nominal payload) vs its forward loss."""
    import jax
    import jax.numpy as jnp

    from jaxctrl import tasks
    from jaxctrl.tuning import rollout_loss
    from jaxctrl.tuning.loss import get_path, set_path

    task = tasks.load(task_name)
    loss = rollout_loss(
        task.system, task.reference, task.steps, task.dt, terms={"ise": 1.0, "effort": 1e-7}, params=task.params
    )
    kp0 = jnp.asarray(get_path(task.params, "controller.kp"))
    kd0 = jnp.asarray(get_path(task.params, "controller.kd"))
    scale = jnp.linspace(0.5, 2.0, batch, dtype=kp0.dtype)[:, None]
    kp, kd = kp0[None] * scale, kd0[None] * jnp.sqrt(scale)

    def value(g):
        p = set_path(set_path(task.params, "controller.kp", g[0]), "controller.kd", g[1])
        return loss(p)[0]

    rows = []
    for name, fn in (
        ("loss (forward)", jax.vmap(lambda a, b: value((a, b)))),
        ("gradient, reverse mode, checkpointed", jax.vmap(lambda a, b: jax.value_and_grad(value)((a, b)))),
    ):
        c, comp, temp, out = _compiled(fn, kp, kd)
        sec, med = best_median(times(lambda c=c: c(kp, kd), repeat))
        rows.append({"name": name, "seconds": sec, "median_s": med, "compile_s": comp, "temp_bytes": temp})
    peak = None
    try:
        peak = jax.devices()[0].memory_stats().get("peak_bytes_in_use")
    except Exception:  # noqa: BLE001 - CPU devices have no memory stats
        pass
    return {
        "task": task_name,
        "batch": batch,
        "steps": task.steps,
        "dt": task.dt,
        "rows": rows,
        "grad_over_forward": rows[1]["seconds"] / rows[0]["seconds"],
        "process_peak_bytes": peak,
    }


def table(res: dict) -> str:
    """The gradient, tuning-run and arm rows of a ``jaxctrl bench`` result as plain text."""
    lines = []
    g = res.get("gradient")
    if g:
        lines.append(f"gradient of the tuning loss: batch {g['batch']:,}, {g['steps']} steps, kp/ki/kd")
        lines.append(f"{'':44s} {'seconds':>9s} {'vs loss':>8s} {'vs rollout':>10s} {'temp MB/1k':>11s}")
        for r in g["rows"]:
            mb = "" if r["temp_bytes_per_rollout"] is None else f"{r['temp_bytes_per_rollout'] * 1e3 / 1e6:11.2f}"
            lines.append(
                f"{r['name']:44s} {r['seconds']:9.4f} {r['ratio_to_loss']:8.2f} {r['ratio_to_rollout']:10.2f} {mb}"
            )
        lines.append(f"default mode {g['default_mode']}: gradient / forward loss = {g['grad_over_forward']:.2f}x")
    t = res.get("tuning_run")
    if t:
        lines.append(
            f"tuning run: {t['starts']} starts x {t['iterations']} iterations x {t['steps']} steps: "
            f"{t['wall_s']:.2f} s ({t['first_call_s']:.2f} s first call with compile), {t['mode']} mode"
        )
    a = res.get("arm_gradient")
    if a:
        for r in a["rows"]:
            mb = "n/a" if r["temp_bytes"] is None else f"{r['temp_bytes'] / 2**20:.1f} MiB"
            lines.append(
                f"arm {a['task']} batch {a['batch']} x {a['steps']} steps: {r['name']}: {r['seconds']:.3f} s, "
                f"compile {r['compile_s']:.1f} s, temp {mb}"
            )
        lines.append(f"arm gradient / forward = {a['grad_over_forward']:.2f}x; process peak {a['process_peak_bytes']}")
    return "\n".join(lines)
