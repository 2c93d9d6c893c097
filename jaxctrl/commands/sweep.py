"""``jaxctrl sweep TASK --out DIR`` and ``jaxctrl plot DIR``: batched sweeps and their maps."""

from __future__ import annotations

import json
import sys


def _print_summary(s: dict, out: str, plot: bool = True):
    lines = [f"task: {s['task']}  ({s['n_points']} points x {s['scenarios_per_point']} scenarios, {s['steps']} steps)"]
    width = max(len(c) for c in s["counts"])
    for c, n in s["counts"].items():
        lines.append(f"  {c:<{width}}  {n}")
    if s.get("not_computed"):
        lines.append(f"  {'not computed':<{width}}  {s['not_computed']}")
    b = s.get("best")
    if b:
        where = ", ".join(f"{k} = {v:.4g}" for k, v in b["coords"].items())
        lines.append(f"best {b['metric']} = {b['value']:.4g} at {where} ({b['classification']})")
    pps = s.get("points_per_s")
    lines.append(
        f"wall {s['wall_time_s']:.2f} s (compile {s['compile_time_s']:.2f} s, run {s['run_time_s']:.2f} s"
        + (f", {pps:.4g} points/s, {s['point_steps_per_s']:.3g} point-steps/s" if pps else "")
        + f"); chunks computed {s['chunks']['computed']}, skipped {s['chunks']['skipped']} of {s['chunks']['total']}"
    )
    d = s["device"]
    lines.append(f"device: {d['kind']} ({d['platform']}) x {d['local_devices']}, processes {d['process_count']}")
    lines.append(f"wrote {out}/sweep.zarr, {out}/summary.json" + (f", {out}/stability_map.png" if plot else ""))
    print("\n".join(lines))


def _axes_with_n(task, n):
    import copy

    axes = copy.deepcopy(task.config.get("sweep", {}).get("axes"))
    if not isinstance(axes, list):
        return None
    for a in axes:
        if isinstance(a, dict) and "n" in a and a.get("reduce") is None:
            a["n"] = n
    return axes


def _initialize_distributed(args):
    import jax

    kw = {}
    if args.coordinator:
        kw.update(coordinator_address=args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    jax.distributed.initialize(**kw)


def cmd_sweep(args) -> int:
    from pathlib import Path

    from jaxctrl import tasks
    from jaxctrl.cli import apply_cpu_devices
    from jaxctrl.sweeps import sweep

    if not apply_cpu_devices(args):  # before JAX's first computation
        return 2
    if args.distributed:
        _initialize_distributed(args)
    import jax

    task = tasks.load(args.task, args.set)
    axes = _axes_with_n(task, args.n) if args.n else None
    ds = sweep(  # SweepError / TaskError: one line and exit 2 in jaxctrl.cli.main
        task,
        axes,
        out=args.out,
        force=args.force,
        metric=args.metric,
        metric_samples=args.metric_samples,
        unroll=args.unroll,
        memory_budget=args.memory_budget,
        chunk=args.chunk,
        progress=not args.no_progress,
    )
    if jax.process_index() != 0:
        return 0
    out = Path(args.out)
    summary = json.loads((out / "summary.json").read_text())
    if not args.no_plot:
        from jaxctrl.plot import stability_map

        stability_map(ds, path=out / "stability_map.png", task=task)
    if args.json:
        from jaxctrl.cli import emit_json

        emit_json(args, summary)
    if args.json != "-":
        _print_summary(summary, args.out, plot=not args.no_plot)
    return 0


def cmd_plot(args) -> int:
    from pathlib import Path

    from jaxctrl._io import require
    from jaxctrl.plot import stability_map

    xr = require("xarray", "jaxctrl plot")
    store = Path(args.dir) / "sweep.zarr"
    if not store.is_dir():
        print(
            f"error: {args.dir}: no sweep.zarr here (run `jaxctrl sweep TASK --out {args.dir}` first)", file=sys.stderr
        )
        return 2
    at = {}
    for item in args.at:
        if "=" not in item:
            print(f"error: --at {item!r}: expected PATH=VALUE, e.g. plant.delay=0.5", file=sys.stderr)
            return 2
        k, v = item.split("=", 1)
        try:
            at[k.strip()] = float(v)
        except ValueError:
            print(f"error: --at {item!r}: VALUE must be a number", file=sys.stderr)
            return 2
    ds = xr.open_zarr(str(store), consolidated=True)
    if args.out:
        path = Path(args.out)
    else:
        parts = [p for p in (args.x, args.y) if p] + [f"{k}={v:g}" for k, v in at.items()]
        path = Path(args.dir) / (
            "stability_map.png" if not parts else "map_" + "_".join(parts).replace("/", "-") + ".png"
        )
    try:
        stability_map(ds, x=args.x, y=args.y, at=at, metric=args.metric, path=path)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"plot: {path}")
    return 0


def register(sub):
    from jaxctrl.cli import add_cpu_devices_argument, add_json_argument

    s = sub.add_parser("sweep", help="batched sweep of a task: sweep.zarr + summary.json + stability_map.png")
    s.add_argument("task", help="task file or built-in task name (with a [sweep] table)")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory (a rerun resumes)")
    s.add_argument("--force", action="store_true", help="overwrite DIR when it holds a different sweep")
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override a task field")
    s.add_argument("--n", type=int, metavar="N", help="points on every lin/log grid axis (not scenario axes)")
    s.add_argument("--metric", help="metric of the overlay and the best point (default the task's, else ise)")
    s.add_argument("--metric-samples", type=int, metavar="M", help="decimated samples per rollout for metrics")
    s.add_argument(
        "--unroll", type=int, metavar="U", help="lax.scan unroll (default 16 on accelerators, 1 on CPUs and for MJX)"
    )
    s.add_argument("--chunk", type=int, metavar="N", help="most points per chunk (default from the memory budget)")
    s.add_argument("--memory-budget", metavar="SIZE", help="bytes per device for a chunk, e.g. 4GB (default measured)")
    add_cpu_devices_argument(s)
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument("--no-plot", action="store_true", help="skip stability_map.png")
    add_json_argument(s, "summary.json (with versions and device)")
    g = s.add_argument_group("multi-process (see docs/sweep.md)")
    g.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() first")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="coordinator address (else auto-detected)")
    g.add_argument("--num-processes", type=int, metavar="N")
    g.add_argument("--process-id", type=int, metavar="I")
    s.set_defaults(fn=cmd_sweep)

    p = sub.add_parser("plot", help="stability map of a sweep directory (any 1-D / 2-D slice)")
    p.add_argument("dir", metavar="DIR", help="a directory written by `jaxctrl sweep`")
    p.add_argument("--x", metavar="PATH", help="horizontal axis (default the first)")
    p.add_argument("--y", metavar="PATH", help="vertical axis (default the second; omit with --at for 1-D)")
    p.add_argument("--at", action="append", default=[], metavar="PATH=VALUE", help="fix an axis (nearest value)")
    p.add_argument("--metric", help="contoured metric (default the sweep's)")
    p.add_argument("--out", metavar="FILE", help="PNG path (default DIR/stability_map.png or DIR/map_*.png)")
    p.set_defaults(fn=cmd_plot)
