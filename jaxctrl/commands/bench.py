"""``jaxctrl bench``: every loop against its bare ``lax.scan`` and the peers a user would
otherwise use, side by side in one run.

Argument parsing and printing; what is measured, and how, is :mod:`jaxctrl.bench`
(:mod:`jaxctrl.bench.sweep` and :mod:`jaxctrl.bench.peers` for the sweep rows,
:mod:`jaxctrl.bench.arm` for the MJX rows, :mod:`jaxctrl.bench.gradient` for the gradient,
tuning-run and arm-gradient rows, :mod:`jaxctrl.bench.mpc` for the MPC rows).
"""

from __future__ import annotations

import sys


def cmd_bench(args) -> int:
    from jaxctrl import bench
    from jaxctrl.bench import arm as arm_bench
    from jaxctrl.cli import apply_cpu_devices
    from jaxctrl.sweeps._summary import jsonable

    quick = args.quick
    if not apply_cpu_devices(args):  # before JAX's first computation, as `jaxctrl sweep` does
        return 2
    mjx_cfg = arm_bench.QUICK if quick else arm_bench.DEFAULT
    to_stdout = args.json == "-"

    def say(line):
        if not to_stdout:
            print(f"  {line}", file=sys.stderr, flush=True)

    if not quick and args.batch is None:
        import jax

        if jax.default_backend() == "cpu":
            say(
                "note: the full run is sized for a GPU (4M points, the arms at 32,768 gain sets x 1000 steps) "
                "and takes hours on a CPU; --quick is the CPU-sized run of every row"
            )
    try:
        arm_bench.check_models(args.mjx_models or ())
    except ValueError as exc:
        print(f"error: --mjx-models: {exc}", file=sys.stderr)
        return 2
    res = bench.run(
        batch=args.batch or (2**14 if quick else 2**22),
        steps=args.steps,
        unroll=args.unroll,
        sharded=not args.one_device,
        repeat=2 if quick and args.repeat is None else (args.repeat or 3),
        metric_samples=args.metric_samples,
        chunk=args.chunk,
        sweep=not args.no_sweep,
        peers=not args.no_peers,
        numpy_batch=args.numpy_batch or (2**12 if quick else 2**16),
        control_sets=args.control_sets or (30 if quick else 200),
        gradient_batch=args.gradient_batch or (2**12 if quick else 2**16),
        tuning_starts=args.tuning_starts,
        tuning_iterations=args.tuning_iterations,
        mjx=not args.no_mjx,
        mjx_models=tuple(args.mjx_models or mjx_cfg["models"]),
        mjx_batch=args.mjx_batch or mjx_cfg["batch"],
        mjx_steps=args.mjx_steps or mjx_cfg["steps"],
        arm=args.arm,
        arm_batch=args.arm_batch,
        mpc=args.mpc,
        mpc_batch=args.mpc_batch or (64 if quick else 4096),
        progress=say,
    )
    if args.plot:
        from jaxctrl.bench.sweep import throughput_vs_batch
        from jaxctrl.plot.bench import throughput

        top = res.get("config", {}).get("batch") or (2**14 if quick else 2**22)
        batches = [2**k for k in range(8 if quick else 10, top.bit_length(), 2)] + [top]
        res["scaling"] = throughput_vs_batch(
            sorted(set(batches)), steps=args.steps, unroll=args.unroll, metric_samples=args.metric_samples
        )
        by = {r["key"]: r for r in res.get("results", [])}
        peers = {by[k]["name"]: by[k]["point_steps_per_s"] for k in ("numpy", "python_control") if k in by}
        d = res["device"]
        card = res["cpu"] if d["platform"] == "cpu" else f"{d['kind']} x {d['local_devices']}"
        throughput(res["scaling"], peers, title=f"{card}, {res['date'][:10]}", path=args.plot)
        say(f"wrote {args.plot}")
    if args.json:
        from jaxctrl.cli import emit_json

        emit_json(args, jsonable(res))
    if not to_stdout:
        print(bench.table(res))
    return 0


def add_arguments(p):
    p.add_argument(
        "--quick",
        action="store_true",
        help="a CPU-sized run of every row (about a minute on 2 cores): batch 2^14, the 2-link arm only",
    )
    from jaxctrl.cli import add_cpu_devices_argument, add_json_argument

    add_json_argument(p, "the results (with versions, device, date, summary and targets)")
    p.add_argument("--plot", metavar="FILE", help="also throughput vs batch size as a PNG")
    p.add_argument(
        "--one-device",
        action="store_true",
        help="run the sweep rows on the first device only (default: every local device, as a sweep does)",
    )
    add_cpu_devices_argument(p, "as `jaxctrl sweep` makes them")
    p.add_argument("--batch", type=int, help="points (rounded to a power-of-two grid; default 2^22, 2^14 with --quick)")
    p.add_argument("--steps", type=int, default=1000, help="physics steps per rollout (default 1000)")
    p.add_argument("--unroll", type=int, help="lax.scan unroll of every JAX row (default: the sweep's own)")
    p.add_argument(
        "--metric-samples", type=int, help="the sweep's metric samples (default: the sweep's own, as a user gets)"
    )
    p.add_argument("--chunk", type=int, help="sweep chunk size (default: the sweep's own plan)")
    p.add_argument("--repeat", type=int, help="timed repetitions, best kept (default 3, 2 with --quick)")
    p.add_argument("--no-sweep", action="store_true", help="skip the sweep rows and their peers")
    p.add_argument("--no-peers", action="store_true", help="skip the NumPy and python-control rows")
    p.add_argument("--numpy-batch", type=int, help="gain sets of the NumPy row (default 2^16, 2^12 with --quick)")
    p.add_argument(
        "--control-sets", type=int, help="gain sets of the python-control loop (default 200, 30 with --quick)"
    )
    p.add_argument(
        "--gradient-batch", type=int, help="gain sets of the gradient rows (default 2^16, 2^12 with --quick)"
    )
    p.add_argument("--tuning-starts", type=int, default=0, metavar="N", help="also time a tuning run of N starts")
    p.add_argument("--tuning-iterations", type=int, default=200, metavar="N", help="iterations of that run")
    p.add_argument("--no-mjx", action="store_true", help="skip the MJX arm rows (project, bare MJX, C MuJoCo)")
    p.add_argument(
        "--mjx-models", nargs="+", metavar="ARM", help="built-in arms of the MJX rows (default arm2 panda; arm2 quick)"
    )
    p.add_argument("--mjx-batch", type=int, help="gain sets of the MJX rows (default 32768, 32 with --quick)")
    p.add_argument("--mjx-steps", type=int, help="physics steps of the MJX rows (default 1000, 100 with --quick)")
    p.add_argument("--arm", action="store_true", help="also the MJX Panda's gradient (tune_arm7_payload)")
    p.add_argument("--arm-batch", type=int, default=1024, help="gain sets of the arm gradient rows")
    p.add_argument("--mpc", action="store_true", help="also MPC closed-loop steps/s vs python-control (docs/mpc.md)")
    p.add_argument("--mpc-batch", type=int, help="MPC loops in one vmap (default 4096, 64 with --quick)")


def register(sub):
    p = sub.add_parser("bench", help="throughput vs a bare lax.scan, NumPy, python-control and C MuJoCo, in one run")
    add_arguments(p)
    p.set_defaults(fn=cmd_bench)


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="bench_sweep", description=__doc__.splitlines()[0])
    add_arguments(p)
    return cmd_bench(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
