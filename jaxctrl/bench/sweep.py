"""Sweep throughput against a bare hand-written ``lax.scan``, side by side (``jaxctrl bench``).

Every row runs PID + mass-spring-damper (``m x'' + b x' + k x = u``, RK4 at ``dt``, a unit step,
``steps`` steps) over the same ``kp x kd`` grid of ``batch`` points, on the same devices:

* **bare**: the arithmetic written inline (PID law, RK4 of the same vector field, the ISE
  accumulated), ``jax.vmap`` over the batch and one ``lax.scan``; nothing else, not even a copy
  of its result to the host inside the timing: the ceiling.
* **rollout**: :func:`jaxctrl.rollout` of the task under ``jax.vmap`` keeping ``stable``,
  ``classification`` and ``ise``, without the sweep around it (no chunks, masking, index
  arithmetic or copy back): the loop's own cost.
* **sweep, every metric**: :func:`jaxctrl.sweep` of an in-memory task on its default settings
  (``record="metrics"``, every metric, the sweep's default ``metric_samples``): masking,
  chunking, sharding and the copy back to the host included, what ``jaxctrl sweep`` runs.
* **sweep, three variables**: the same with only ``stable``, ``classification`` and ``ise``
  kept.
* **peers** (:mod:`jaxctrl.bench.peers`): the same loop in vectorised NumPy and as a Python
  loop of python-control ``forced_response`` calls, on a subset of the gain sets.

Throughput is closed-loop point-steps per second (``points * steps / seconds``), compile time
excluded, best (and median) of ``repeat`` runs. Every row's ISE is compared with the bare loop's as a check
that they compute the same loop. Memory is XLA's temporary buffers of the compiled program
(``memory_analysis``) per point.
"""

from __future__ import annotations

import math
import statistics

import numpy as np

from jaxctrl.bench._task import KI, PLANT, bench_task
from jaxctrl.bench._timing import best_median, compiled, times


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


def _temp_per_point(memory, points):
    temp = getattr(memory, "temp_size_in_bytes", None)
    return None if temp is None or not points else temp / points


def _ise_check(lib, ise_bare):
    lib = np.asarray(lib, np.float64).ravel()
    ok = np.isfinite(lib) & np.isfinite(ise_bare)
    rel = np.abs(lib[ok] - ise_bare[ok]) / np.maximum(np.abs(ise_bare[ok]), 1e-12)
    return {"points_compared": int(ok.sum()), "max_rel_diff_ise": float(rel.max()) if rel.size else None}


def run(
    batch=2**22,
    steps=1000,
    dt=1e-3,
    unroll=None,
    sharded=True,
    repeat=3,
    metric_samples=None,
    chunk=None,
    peers=True,
    numpy_batch=2**16,
    control_sets=200,
):
    """Run the benchmark; returns a JSON-able dict of results.

    Args:
      batch: points (rounded to a power-of-two ``kp x kd`` grid).
      steps, dt: the rollout.
      unroll: ``lax.scan`` unroll of every JAX row (default: the sweep's own).
      sharded: shard the batch over every local device (what a sweep does; else the first only).
      repeat: timed runs per row, after a first untimed (compiling) call; the best is kept.
      metric_samples: the sweep's and the rollout row's metric samples (default: the sweep's).
      chunk: the sweep's chunk size (default: its own plan).
      peers: also the NumPy and python-control rows, on ``numpy_batch`` and ``control_sets``
        of the gain sets.
    """
    import jax
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    from jaxctrl.sweeps import sweep
    from jaxctrl.sweeps._run import default_unroll, resolve_metric_samples, sweep_guard
    from jaxctrl.sweeps._summary import _device_info, _versions

    devices = jax.local_devices() if sharded else jax.local_devices()[:1]
    task = bench_task(steps, dt)
    if unroll is None:  # the sweep's own default, for every row
        unroll = default_unroll(task, devices)
    metric_samples = resolve_metric_samples(task, metric_samples)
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
    bare_c, bare_compile, bare_mem = compiled(
        jax.vmap(lambda a, b_, c: bare_rollout(a, b_, c, steps=steps, dt=dt, unroll=unroll)),
        kp_d,
        ki_d,
        kd_d,
        out_shardings=sharding,
    )
    ise_bare = np.asarray(bare_c(kp_d, ki_d, kd_d), np.float64)[:batch]
    bare_s, bare_med = best_median(times(lambda: bare_c(kp_d, ki_d, kd_d), repeat))

    rows = [
        {
            "name": "bare lax.scan (inline PID + MSD, RK4, ISE)",
            "key": "bare",
            "seconds": bare_s,
            "median_s": bare_med,
            "compile_s": bare_compile,
            "points": batch,
            "temp_bytes_per_point": _temp_per_point(bare_mem, batch),
        }
    ]

    # The library's closed loop alone, under the same vmap: what the sweep machinery adds is
    # the difference to the sweep rows.
    def point(kp_, kd_):
        p = {**task.params, "controller": {**task.params["controller"], "kp": kp_, "kd": kd_}}
        m = task.run(
            p, metric_samples=metric_samples, unroll=unroll, metrics=("stable", "classification", "ise"), guard=guard
        )
        return m.metrics["stable"], m.metrics["classification"], m.metrics["ise"]

    loop_c, loop_compile, loop_mem = compiled(jax.vmap(point), kp_d, kd_d, out_shardings=sharding)
    ise_loop = np.asarray(loop_c(kp_d, kd_d)[2])[:batch]
    loop_s, loop_med = best_median(times(lambda: loop_c(kp_d, kd_d), repeat))
    rows.append(
        {
            "name": "rollout: jc.rollout under vmap, stable/cls/ise",
            "key": "rollout",
            "seconds": loop_s,
            "median_s": loop_med,
            "compile_s": loop_compile,
            "points": batch,
            "temp_bytes_per_point": _temp_per_point(loop_mem, batch),
            "ise_check": _ise_check(ise_loop, ise_bare),
        }
    )
    for label, key, variables in (
        ("sweep: every metric (default)", "sweep_all", None),
        ("sweep: stable, classification, ise", "sweep_three", ["ise"]),
    ):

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
        check = _ise_check(ds["ise"].values, ise_bare)
        del ds
        best, run_t = None, []
        for _ in range(repeat):
            r = run_sweep().attrs["run"]
            run_t.append(r["run_s"])
            if best is None or r["run_s"] < best["run_s"]:
                best = r
        chunk_points = best["chunking"]["chunk_points"]
        rows.append(
            {
                "name": label,
                "key": key,
                "seconds": best["run_s"],
                "median_s": statistics.median(run_t),
                "compile_s": compile_s,
                "points": batch,
                "compiled": best["compiled"],
                "chunk_points": chunk_points,
                "n_chunks": best["n_chunks"],
                "temp_bytes_per_point": None
                if best.get("temp_bytes") is None
                else best["temp_bytes"] / (chunk_points * len(devices)),
                "ise_check": check,
            }
        )
    if peers:
        from jaxctrl.bench import peers as peers_bench

        kp_h = np.asarray(kp_d)[:batch]
        kd_h = np.asarray(kd_d)[:batch]
        pr = peers_bench.run(
            kp_h, kd_h, ise_bare, steps=steps, dt=dt, numpy_batch=numpy_batch, sets=control_sets, repeat=repeat
        )
        for key in ("numpy", "python_control"):
            if pr.get(key) is not None:
                row = pr[key]
                rows.append(
                    {
                        "name": row["name"],
                        "key": key,
                        "seconds": row["seconds"],
                        "median_s": row.get("median_s"),
                        "points": row["points"],
                        "peer": True,
                        "ise_check": {"points_compared": row["points"], "max_rel_diff_ise": row["ise_max_rel_diff"]},
                        **{k: row[k] for k in ("dtype", "version") if k in row},
                    }
                )
    for row in rows:
        row["point_steps_per_s"] = row["points"] * steps / row["seconds"]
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
        "versions": _versions(("jaxctrl", "jax", "jaxlib", "numpy", "xarray", "zarr", "scipy", "control", "mujoco")),
        "results": rows,
        "ise_check": next((r["ise_check"] for r in rows if r["key"] == "sweep_all"), None),
    }


def throughput_vs_batch(batches, steps=1000, dt=1e-3, unroll=None, repeat=2, metric_samples=None):
    """Point-steps/s of the bare loop, the rollout row and both sweep rows at each batch size
    (``jaxctrl bench --plot``): ``{"batches": [...], "rows": {key: [point-steps/s, ...]}}``."""
    out = {"batches": [], "rows": {"bare": [], "rollout": [], "sweep_all": [], "sweep_three": []}}
    for b in batches:
        res = run(
            batch=b, steps=steps, dt=dt, unroll=unroll, repeat=repeat, metric_samples=metric_samples, peers=False
        )
        out["batches"].append(res["config"]["batch"])
        by = {r["key"]: r["point_steps_per_s"] for r in res["results"]}
        for k in out["rows"]:
            out["rows"][k].append(by.get(k))
    return out


def table(res) -> str:
    """The sweep rows of :func:`run`'s result as a plain-text table."""
    c, d = res["config"], res["device"]
    lines = [
        f"device: {d['kind']} ({d['platform']}) x {d['local_devices']}; batch {c['batch']:,}, {c['steps']} steps, "
        f"unroll {c['unroll']}, guard {c['guard']}, metric_samples {c['metric_samples']}, {c['dtype']}",
        f"{'':46s} {'points':>9s} {'best s':>9s} {'median s':>9s} {'point-steps/s':>14s} {'vs bare':>8s}"
        f" {'B/point':>8s} {'ISE diff':>8s}",
    ]
    for r in res["results"]:
        mem = r.get("temp_bytes_per_point")
        chk = (r.get("ise_check") or {}).get("max_rel_diff_ise")
        med = r.get("median_s")
        lines.append(
            f"{r['name'][:46]:46s} {r['points']:9,d} {r['seconds']:9.3f} {'' if med is None else f'{med:.3f}':>9s}"
            f" {r['point_steps_per_s']:14.3e}"
            f" {r['ratio_to_bare']:8.2g} {'' if mem is None else f'{mem:.0f}':>8s}"
            f" {'' if chk is None else f'{chk:.1e}':>8s}"
        )
    return "\n".join(lines)
