"""The ``jaxctrl`` command line."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


def _jsonable(v):
    a = np.asarray(v)
    if a.dtype == bool:
        return a.tolist()
    if a.ndim == 0:
        x = a.item()
        return x if not isinstance(x, float) or math.isfinite(x) else None
    return [_jsonable(x) for x in a]


def metrics_dict(metrics: dict) -> dict:
    """Plain-Python metrics: one value per channel is unwrapped; inf / NaN become ``None``."""
    from jaxctrl.metrics import CLASSES

    out = {}
    for k, v in metrics.items():
        a = np.asarray(v)
        if a.ndim == 1 and a.shape[0] == 1:
            a = a[0]
        if k == "classification":
            out[k] = CLASSES[int(a)] if a.ndim == 0 else [CLASSES[int(c)] for c in a]
        else:
            out[k] = _jsonable(a)
    return out


_STDOUT = None  # the real stdout while a `--json` command runs with sys.stdout sent to stderr


def add_json_argument(parser, what="the results"):
    """``--json [FILE]``, the same on every command: bare ``--json`` prints only JSON on stdout
    (anything else goes to stderr); ``--json FILE`` writes it to FILE atomically."""
    parser.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="FILE",
        help=f"{what} as JSON: on stdout (only JSON there), or written to FILE",
    )


def add_cpu_devices_argument(parser, what="the batch sharded over them"):
    """``--cpu-devices N|auto``, the same on every command that shards over devices."""
    parser.add_argument(
        "--cpu-devices",
        default="auto",
        metavar="N",
        help=f"CPU cores as JAX devices, {what} (default auto: every available core; 1: one device); "
        "no effect on GPUs, or when XLA_FLAGS sets a count",
    )


def apply_cpu_devices(args) -> bool:
    """Make ``--cpu-devices`` CPU cores JAX devices (before JAX's first computation); ``False``
    (with the error on stderr) where the value is not a count >= 1 or ``auto``."""
    if args.cpu_devices == "1":
        return True
    from jaxctrl.sweeps import use_cpu_cores

    try:
        use_cpu_cores(None if args.cpu_devices == "auto" else int(args.cpu_devices))
    except ValueError:
        print(f"error: --cpu-devices {args.cpu_devices!r}: expected a count >= 1 or auto", file=sys.stderr)
        return False
    return True


def emit_json(args, obj) -> None:
    """Write ``obj`` as the command's JSON output (see :func:`add_json_argument`)."""
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    if args.json in (None, "-"):
        out = _STDOUT or sys.stdout
        out.write(text)
        out.flush()
    else:
        from jaxctrl._io import write_atomic

        write_atomic(args.json, text)


def _shown(k, v) -> str:
    """A metric as the terminal table shows it: floats to 6 significant digits, per-channel
    lists element by element, ``None`` as never / n/a."""
    if isinstance(v, float):
        return f"{v:.6g}"
    if v is None:
        return "never (inf)" if k.endswith("_time") else "n/a"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_shown(k, x) for x in v) + "]"
    return str(v)


def _table(name, metrics):
    lines = [f"task: {name}"]
    width = max(len(k) for k in metrics)
    for k, v in metrics.items():
        lines.append(f"  {k:<{width}}  {_shown(k, v)}")
    return "\n".join(lines)


def _check_finite(tree, what, k, t):
    """A ``checkify`` user check per float leaf of ``tree``: the first non-finite entry, named."""
    import jax
    import jax.numpy as jnp
    from jax.experimental import checkify

    leaves = jax.tree_util.tree_leaves_with_path(tree)
    for path, leaf in leaves:
        a = jnp.ravel(jnp.asarray(leaf))
        if a.size == 0 or not jnp.issubdtype(a.dtype, jnp.inexact):
            continue
        bad = ~jnp.isfinite(a)
        name = what + (jax.tree_util.keystr(path) if len(leaves) > 1 else "")
        checkify.check(
            ~jnp.any(bad),
            f"first non-finite value: {name}[{{i}}] = {{v}} at step {{k}}, t = {{t}} s",
            i=jnp.argmax(bad),
            v=a[jnp.argmax(bad)],
            k=k,
            t=t,
        )


def checked(task):
    """The experiment with ``checkify`` checks around its plant and controller: the controller's
    input ``y`` and output ``u``, the plant's input ``u`` and every leaf of the new plant state,
    each at the physics step where it arises (a step counter rides in the plant and controller
    states). The blow-up guard freezes a non-finite state before the trajectory records it; these
    checks see it where it is made."""
    import jax.numpy as jnp

    from jaxctrl.loop import control_every

    plant, ctrl, dt = task.system.plant, task.system.controller, task.dt
    n_sub = control_every(task.dt, task.control_period)
    f = jnp.result_type(float)

    def p_init(p):
        return plant.init(p), jnp.zeros((), jnp.int32)

    def p_step(p, s, u, d, h):
        x, k = s
        _check_finite(u, "u (plant input)", k, k.astype(f) * dt)
        x = plant.step(p, x, u, d, h)
        _check_finite(x, "state", k + 1, (k + 1).astype(f) * dt)
        return x, k + 1

    def p_observe(p, s):
        return plant.observe(p, s[0])

    def c_init(p, y0):
        return ctrl.init(p, y0), jnp.zeros((), jnp.int32)

    def c_update(p, s, ref, y, h):
        c, k = s
        step = k * n_sub
        _check_finite(y, "y (measured output)", step, step.astype(f) * dt)
        u, c = ctrl.update(p, c, ref, y, h)
        _check_finite(u, "u (controller output)", step, step.astype(f) * dt)
        return u, (c, k + 1)

    system = task.system._replace(
        plant=plant._replace(init=p_init, step=p_step, observe=p_observe, ode=None),
        controller=ctrl._replace(init=c_init, update=c_update),
    )
    return task.replace(system=system)


def check_rollout(task, params=None):
    """One rollout under ``jax.experimental.checkify`` (user checks, see :func:`checked`):
    ``None`` if every value is finite, else one line naming the first non-finite value, its
    signal (state, u, y), entry, physics step and time."""
    import jax
    from jax.experimental import checkify

    exp = checked(task)
    params = task.params if params is None else params
    err, _ = checkify.checkify(jax.jit(lambda p: exp.run(p, record="metrics").metrics), errors=checkify.user_checks)(
        params
    )
    msg = err.get()
    return None if msg is None else msg.replace(" (`check` failed)", "").strip()


def provenance(devices=None) -> dict:
    """``{"versions", "device"}`` recorded in every JSON output: Python and package versions,
    the device kind, platform and count, and the float width."""
    import jax

    from jaxctrl.sweeps._summary import _device_info, _versions

    pkgs = ("jaxctrl", "jax", "jaxlib", "numpy", "scipy", "optax", "xarray", "zarr", "mujoco", "mujoco-mjx")
    devices = jax.local_devices() if devices is None else devices
    return {
        "versions": _versions(pkgs),
        "device": {**_device_info(devices), "x64": bool(jax.config.jax_enable_x64)},
    }


def cmd_simulate(args):
    import jax

    from jaxctrl import tasks

    task = tasks.load(args.task, args.set)
    record = "both" if args.plot else "metrics"
    res = jax.jit(lambda p: task.run(p, record=record))(task.params)
    mets = metrics_dict(res.metrics)
    fault = check_rollout(task) if args.check else None
    if args.plot:
        from jaxctrl import plot

        plot.step_response(res.trajectory, res.metrics, title=task.name, path=args.plot)
    if args.json:
        out = {"task": task.name, "metrics": mets}
        if args.check:
            out["check"] = {"finite": fault is None, "message": fault}
        emit_json(args, {**out, **provenance()})
    if args.json != "-":
        print(_table(task.name, mets))
        if args.plot:
            print(f"plot: {args.plot}")
        if args.check and fault is None:
            print("check: every state, input and output value is finite")
    if fault is not None:
        print(f"check: {task.name}: {fault}", file=sys.stderr)
        return 1
    return 0


def cmd_tasks(args):
    from jaxctrl import tasks

    items = tasks.builtin()
    width = max((len(n) for n, _ in items), default=0)
    for name, desc in items:
        print(f"{name:<{width}}  {desc}")
    return 0


def cmd_schema(args):
    """The task-file reference (docs/schema.md) from the schemas in the code, or its data as JSON."""
    from jaxctrl import tasks

    if args.json:
        emit_json(args, {"reference": tasks.reference_json(), **provenance()})
    else:
        sys.stdout.write(tasks.schema_markdown())
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="jaxctrl", description="Batched, differentiable controller-gain tuning in JAX")
    p.add_argument("--x64", action="store_true", help="run in float64 (default float32)")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error (default: one line)")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("simulate", help="one rollout of a task: metrics (and a plot)")
    s.add_argument("task", help="task file or built-in task name")
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    add_json_argument(s, "task, metrics, versions and device")
    s.add_argument("--plot", metavar="FILE", help="write a step-response PNG")
    s.add_argument(
        "--check",
        action="store_true",
        help="checkify the rollout: report the first non-finite value (signal, step, time); exit 1 if any",
    )
    s.set_defaults(fn=cmd_simulate)
    t = sub.add_parser("tasks", help="list the built-in tasks")
    t.set_defaults(fn=cmd_tasks)
    sc = sub.add_parser("schema", help="the task-file reference: every section, key and kind (docs/schema.md)")
    add_json_argument(sc, "the reference as data")
    sc.set_defaults(fn=cmd_schema)
    import importlib

    from jaxctrl.commands import MODULES

    for name in MODULES:
        importlib.import_module(name).register(sub)
    return p


def _resume_hint(argv) -> str:
    import shlex

    argv = [a for a in (sys.argv[1:] if argv is None else argv) if a != "--force"]
    return "jaxctrl " + shlex.join(argv)


def main(argv=None):
    """Exit codes: 0 done; 1 a runtime fault found by ``--check``; 2 a bad input (task file,
    ``--set``, flags) or a missing package, one line on stderr (``--debug`` shows the
    traceback); 130 / 143 stopped by SIGINT / SIGTERM after a complete chunk (rerun resumes)."""
    global _STDOUT
    args = build_parser().parse_args(argv)
    if args.x64:
        import jax

        jax.config.update("jax_enable_x64", True)
    from jaxctrl._experiment import ExperimentError
    from jaxctrl._io import Interrupted, MissingDependency, missing_message
    from jaxctrl.registry import ConfigError

    to_stdout = getattr(args, "json", None) == "-"
    saved = sys.stdout
    if to_stdout:  # only the JSON goes to stdout: any other print (ours or a library's) to stderr
        _STDOUT, sys.stdout = saved, sys.stderr
    try:
        return args.fn(args)
    except (ConfigError, ExperimentError, MissingDependency) as exc:  # TaskError, SweepError, TuneError too
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        msg = missing_message(exc.name or "")
        if args.debug or msg is None:
            raise
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        if args.debug:
            raise
        print(f"{exc}; to resume, rerun: {_resume_hint(argv)}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # Ctrl-C before a resumable loop took the signal (while compiling)
        if args.debug:
            raise
        hint = f"{_resume_hint(argv)} (a sweep or tune resumes from its store)"
        print(f"stopped by SIGINT; rerun: {hint}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`jaxctrl ... | head`): stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), saved.fileno())
        return 141
    finally:
        if to_stdout:
            sys.stdout, _STDOUT = saved, None


if __name__ == "__main__":
    sys.exit(main())
