"""``jaxctrl bench``: sweep throughput against a bare hand-written ``lax.scan``, side by side.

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

import json
import math
import sys
import time

PLANT = {"m": 1.0, "b": 2.0, "k": 4.0}
KI = 2.0


def _task(steps: int, dt: float):
    from jaxctrl import tasks

    config = {
        "name": "bench_pid_msd",
        "plant": {"kind": "mass_spring_damper", **PLANT},
        "controller": {"kind": "pid", "kp": 10.0, "ki": KI, "kd": 3.0},
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": dt, "horizon": steps * dt},
    }
    return tasks.build(config, "bench")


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
    task = _task(steps, dt)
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


def _table(res):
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


def cmd_bench(args) -> int:
    from jaxctrl import bench_tune

    batch = args.batch or (2**14 if args.quick else 2**22)
    repeat = 2 if args.quick else args.repeat
    res = {}
    if not args.no_sweep:
        res = run(
            batch=batch,
            steps=args.steps,
            unroll=args.unroll,
            sharded=args.sharded,
            repeat=repeat,
            metric_samples=args.metric_samples,
            chunk=args.chunk,
        )
    gbatch = args.gradient_batch or (2**12 if args.quick else 2**16)
    res["gradient"] = bench_tune.gradient(batch=gbatch, steps=args.steps, repeat=repeat)
    if args.tuning_starts:
        res["tuning_run"] = bench_tune.tuning_run(
            starts=args.tuning_starts, iterations=args.tuning_iterations, steps=args.steps
        )
    if args.arm:
        res["arm_gradient"] = bench_tune.arm_gradient(batch=args.arm_batch)
    res["summary"] = {"grad_over_forward": res["gradient"]["grad_over_forward"]}
    if "results" in res:
        by = {r["name"]: r["ratio_to_bare"] for r in res["results"]}
        res["summary"].update(
            sweep_all_vs_bare=by.get("sweep: every metric"),
            sweep_three_vs_bare=by.get("sweep: stable, classification, ise"),
            rollout_vs_bare=by.get("rollout: jc.rollout under vmap, stable/cls/ise"),
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    if "results" in res:
        print(_table(res))
    print(bench_tune.table(res))
    return 0


def add_arguments(p):
    p.add_argument("--quick", action="store_true", help="small batch (2^14) for a CPU check")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--sharded", action="store_true", help="shard the batch over every local device")
    p.add_argument("--batch", type=int, help="points (rounded to a power-of-two grid; default 2^22, 2^14 with --quick)")
    p.add_argument("--steps", type=int, default=1000, help="physics steps per rollout (default 1000)")
    p.add_argument("--unroll", type=int, help="lax.scan unroll for both sides (default 1 on CPU, 16 on accelerators)")
    p.add_argument("--metric-samples", type=int, default=16, help="decimated samples of the sweep's metrics")
    p.add_argument("--chunk", type=int, help="sweep chunk size (default: the sweep's own plan)")
    p.add_argument("--repeat", type=int, default=3, help="timed repetitions (best kept)")
    p.add_argument("--no-sweep", action="store_true", help="skip the sweep rows (gradient rows only)")
    p.add_argument(
        "--gradient-batch", type=int, help="gain sets of the gradient rows (default 2^16, 2^12 with --quick)"
    )
    p.add_argument("--tuning-starts", type=int, default=0, metavar="N", help="also time a tuning run of N starts")
    p.add_argument("--tuning-iterations", type=int, default=200, metavar="N", help="iterations of that run")
    p.add_argument("--arm", action="store_true", help="also the MJX Panda's gradient (tune_arm7_payload)")
    p.add_argument("--arm-batch", type=int, default=1024, help="gain sets of the arm gradient rows")


def register(sub):
    p = sub.add_parser("bench", help="sweep throughput vs a bare hand-written lax.scan (point-steps/s)")
    add_arguments(p)
    p.set_defaults(fn=cmd_bench)


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="bench_sweep", description=__doc__.splitlines()[0])
    add_arguments(p)
    return cmd_bench(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
