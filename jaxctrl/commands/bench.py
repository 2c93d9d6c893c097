"""``jaxctrl bench``: sweep throughput against a bare hand-written ``lax.scan``, side by side.

Argument parsing and printing; what is measured, and how, is :mod:`jaxctrl.bench`
(:mod:`jaxctrl.bench.sweep` for the sweep rows, :mod:`jaxctrl.bench.gradient` for the gradient,
tuning-run and arm rows).
"""

from __future__ import annotations

import sys


def cmd_bench(args) -> int:
    from jaxctrl import bench
    from jaxctrl.sweeps._summary import jsonable

    res = bench.run(
        batch=args.batch or (2**14 if args.quick else 2**22),
        steps=args.steps,
        unroll=args.unroll,
        sharded=args.sharded,
        repeat=2 if args.quick else args.repeat,
        metric_samples=args.metric_samples,
        chunk=args.chunk,
        sweep=not args.no_sweep,
        gradient_batch=args.gradient_batch or (2**12 if args.quick else 2**16),
        tuning_starts=args.tuning_starts,
        tuning_iterations=args.tuning_iterations,
        arm=args.arm,
        arm_batch=args.arm_batch,
        mpc=args.mpc,
        mpc_batch=args.mpc_batch or (64 if args.quick else 4096),
    )
    if args.json:
        from jaxctrl.cli import emit_json

        emit_json(args, jsonable(res))
    if args.json != "-":
        print(bench.table(res))
    return 0


def add_arguments(p):
    p.add_argument("--quick", action="store_true", help="small batch (2^14) for a CPU check")
    from jaxctrl.cli import add_json_argument

    add_json_argument(p, "the results (with versions and device)")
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
    p.add_argument("--mpc", action="store_true", help="also MPC closed-loop steps/s vs python-control (docs/mpc.md)")
    p.add_argument("--mpc-batch", type=int, help="MPC loops in one vmap (default 4096, 64 with --quick)")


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
