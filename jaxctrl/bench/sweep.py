"""Sweep throughput against a bare hand-written ``lax.scan``, side by side (``jaxctrl bench``).

Both sides run PID + mass-spring-damper (``m x'' + b x' + k x = u``, RK4 at ``dt``, a unit step,
``steps`` steps) over the same ``kp x kd`` grid of ``batch`` points, on the same devices:

* **sweep**: :func:`jaxctrl.sweep` on an in-memory task, ``record="metrics"`` with a small
  ``metric_samples``: every metric, masking, chunking, sharding and the copy back to the host;
  again with only ``stable``, ``classification`` and ``ise`` kept (less to copy back).
* **rollout**: :func:`jaxctrl.rollout` of the task under ``jax.vmap`` keeping the same three
  variables, without the sweep around it (no chunks, masking, index arithmetic or copy back):
  the loop's own cost, so the machinery's share is the difference to the sweep rows.
* **bare**: the same arithmetic written inline (PID law, RK4 of the same vector field, the ISE
  accumulated), ``jax.vmap`` over the batch and one ``lax.scan`` with the same ``unroll``;
  nothing else, not even a copy of its result to the host inside the timing.

Throughput is closed-loop point-steps per second (``batch * steps / seconds``), compile time
excluded. The ISE of both sides is compared as a check that they compute the same loop.
"""

from __future__ import annotations

import math
import time

from jaxctrl.bench._task import KI, PLANT, bench_task


def _grid(batch: int):
    n1 = 2 ** math.ceil(math.log2(max(batch, 1)) / 2)
    n2 = max(1, batch // n1)
    axes = [
        {"path": "controller.kp", "lin": [1.0, 100.0], "n": n1},
        {"path": "controller.kd", "lin": [0.5, 20.0], "n": n2},
    ]
    return axes, n1, n2


def bare_rollout(kp, ki, kd, *, steps, dt, unroll, m=PLANT["m"], b=PLANT["b"], k=PLANT["k"], r=1.0):
    """ISE of PID + mass-spring-damper, one point: the bare loop the sweep is measured against."""
    import jax
    import jax.numpy as jnp

    def f(x, v, u):
        return v, (u - b * v - k * x) / m

    def step(c, _):
        x, v, integ, prev, ise = c
        e = r - x
        u = kp * e + integ + kd * (e - prev) / dt
        integ = integ + ki * dt * e
        k1x, k1v = f(x, v, u)
        k2x, k2v = f(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, u)
        k3x, k3v = f(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v, u)
        k4x, k4v = f(x + dt * k3x, v + dt * k3v, u)
        x = x + (dt / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        v = v + (dt / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        return (x, v, integ, e, ise + e * e * dt), None

    z = jnp.zeros_like(kp)
    c, _ = jax.lax.scan(step, (z, z, z, z, z), None, length=steps, unroll=unroll)
    return c[-1]


def _time(fn, repeat):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(batch=2**22, steps=1000, dt=1e-3, unroll=None, sharded=False, repeat=3, metric_samples=16, chunk=None):
    """Run the benchmark; returns a JSON-able dict of results."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    from jaxctrl.sweeps import sweep
    from jaxctrl.sweeps._run import default_unroll, sweep_guard
    from jaxctrl.sweeps._summary import _device_info, _versions

    devices = jax.local_devices() if sharded else jax.local_devices()[:1]
    task = bench_task(steps, dt)
    if unroll is None:  # the sweep's own default, for both sides
        unroll = default_unroll(task, devices)
    guard = sweep_guard(task, metric_samples)  # the sweep's loop, for the rollout row
    axes, n1, n2 = _grid(batch)
    batch = n1 * n2
    kp, kd = np.meshgrid(np.linspace(1.0, 100.0, n1), np.linspace(0.5, 20.0, n2), indexing="ij")
    sharding = NamedSharding(Mesh(np.array(devices), ("batch",)), P("batch"))
    pad = -batch % len(devices)
    dtype = jnp.result_type(float)
    kp_d = jax.device_put(jnp.asarray(np.concatenate([kp.ravel(), kp.ravel()[:pad]]), dtype), sharding)
    kd_d = jax.device_put(jnp.asarray(np.concatenate([kd.ravel(), kd.ravel()[:pad]]), dtype), sharding)
    ki_d = jnp.full_like(kp_d, KI)
    bare = jax.jit(
        jax.vmap(lambda a, b_, c: bare_rollout(a, b_, c, steps=steps, dt=dt, unroll=unroll)),
        out_shardings=sharding,
    )
    t0 = time.perf_counter()
    bare_c = bare.lower(kp_d, ki_d, kd_d).compile()
    bare_compile = time.perf_counter() - t0
    ise_bare = np.asarray(bare_c(kp_d, ki_d, kd_d))[:batch]
    bare_s = _time(lambda: bare_c(kp_d, ki_d, kd_d).block_until_ready(), repeat)

    rows = [{"name": "bare lax.scan (inline PID + MSD, RK4, ISE)", "seconds": bare_s, "compile_s": bare_compile}]

    # The library's closed loop alone, under the same vmap: what the sweep machinery adds is
    # the difference to the sweep rows.
    def point(kp_, kd_):
        p = {**task.params, "controller": {**task.params["controller"], "kp": kp_, "kd": kd_}}
        m = task.run(
            p, metric_samples=metric_samples, unroll=unroll, metrics=("stable", "classification", "ise"), guard=guard
        )
        return m.metrics["stable"], m.metrics["classification"], m.metrics["ise"]

    loop = jax.jit(jax.vmap(point), out_shardings=sharding)
    t0 = time.perf_counter()
    loop_c = loop.lower(kp_d, kd_d).compile()
    loop_compile = time.perf_counter() - t0
    loop_s = _time(lambda: jax.block_until_ready(loop_c(kp_d, kd_d)), repeat)
    rows.append(
        {"name": "rollout: jc.rollout under vmap, stable/cls/ise", "seconds": loop_s, "compile_s": loop_compile}
    )
    check = None
    for label, variables in (("sweep: every metric", None), ("sweep: stable, classification, ise", ["ise"])):

        def run_sweep(variables=variables):
            return sweep(
                task,
                axes,
                variables=variables,
                metric_samples=metric_samples,
                unroll=unroll,
                devices=devices,
                progress=False,
                chunk=chunk,
            )

        # An untimed first call compiles (and, on accelerators, grows the pinned host memory the
        # results land in); each timed call follows the release of the last one's results, as in
        # a script that sweeps in a loop.
        ds = run_sweep()
        compile_s = ds.attrs["run"]["compile_s"]
        if check is None:
            lib = np.asarray(ds["ise"].values, np.float64).ravel()
            ok = np.isfinite(lib)
            rel = np.abs(lib[ok] - ise_bare[ok]) / np.maximum(np.abs(ise_bare[ok]), 1e-12)
            check = {"points_compared": int(ok.sum()), "max_rel_diff_ise": float(rel.max()) if rel.size else None}
        del ds
        best = None
        for _ in range(repeat):
            r = run_sweep().attrs["run"]
            if best is None or r["run_s"] < best["run_s"]:
                best = r
        rows.append(
            {
                "name": label,
                "seconds": best["run_s"],
                "compile_s": compile_s,
                "compiled": best["compiled"],
                "chunk_points": best["chunking"]["chunk_points"],
                "n_chunks": best["n_chunks"],
            }
        )
    for row in rows:
        row["point_steps_per_s"] = batch * steps / row["seconds"]
        row["ratio_to_bare"] = row["point_steps_per_s"] / rows[0]["point_steps_per_s"]
    return {
        "config": {
            "batch": batch,
            "grid": [n1, n2],
            "steps": steps,
            "dt": dt,
            "unroll": unroll,
            "guard": guard,
            "metric_samples": metric_samples,
            "sharded": sharded,
            "repeat": repeat,
            "dtype": str(np.dtype(dtype)),
            "plant": PLANT,
            "ki": KI,
        },
        "device": _device_info(devices),
        "versions": _versions(),
        "results": rows,
        "ise_check": check,
    }


def table(res) -> str:
    """The sweep rows of :func:`run`'s result as a plain-text table."""
    c, d = res["config"], res["device"]
    lines = [
        f"device: {d['kind']} ({d['platform']}) x {d['local_devices']}; batch {c['batch']:,}, {c['steps']} steps, "
        f"unroll {c['unroll']}, guard {c['guard']}, metric_samples {c['metric_samples']}, {c['dtype']}",
        f"{'':44s} {'seconds':>9s} {'point-steps/s':>14s} {'vs bare':>8s}",
    ]
    for r in res["results"]:
        lines.append(f"{r['name']:44s} {r['seconds']:9.3f} {r['point_steps_per_s']:14.3e} {r['ratio_to_bare']:8.2f}")
    chk = res["ise_check"]
    if chk and chk["max_rel_diff_ise"] is not None:
        lines.append(
            f"ISE sweep vs bare: max relative difference {chk['max_rel_diff_ise']:.2e}"
            f" over {chk['points_compared']} points"
        )
    return "\n".join(lines)
