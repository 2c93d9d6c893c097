"""Benchmarks: jaxctrl's loops timed against bare hand-written ones and the tools a user would
otherwise reach for, in one run (``jaxctrl bench``), apart from the library.

Nothing in the library imports this package; ``jaxctrl bench``, ``scripts/bench_sweep.py`` and
``scripts/bench_arm.py`` do. Figures measured with it are in ``benchmarks/NOTES.md`` and
``benchmarks/results/``.

- :mod:`~jaxctrl.bench.sweep`: :func:`jaxctrl.sweep` on its default settings and ``jc.rollout``
  under ``vmap`` against a bare inline ``lax.scan`` of the same PID + mass-spring-damper loop
  (point-steps/s);
- :mod:`~jaxctrl.bench.peers`: the same loop in vectorised NumPy and as a Python loop of
  python-control simulations;
- :mod:`~jaxctrl.bench.gradient`: the tuning loss against its forward- and reverse-mode
  gradients, a timed tuning run, the MJX Panda's gradient;
- :mod:`~jaxctrl.bench.arm`: the ``mjx_arm`` loop against a bare ``lax.scan(mjx.step)`` and C
  MuJoCo's ``rollout`` on every CPU core;
- :mod:`~jaxctrl.bench.mpc`: MPC closed-loop steps/s per solver against python-control's
  ``optimal`` module (``--mpc``).

:func:`run` is what ``jaxctrl bench`` measures, :func:`summary` its headline ratios,
:func:`targets` those ratios read against the project's targets, :func:`table` what it prints.
"""

from __future__ import annotations

from jaxctrl.bench._task import KI, PLANT, bench_task


def cpu_name() -> str:
    """This machine's CPU: its model name (``/proc/cpuinfo``, else ``platform``) and core count,
    what a timing names beside its figure."""
    import os
    import platform
    from pathlib import Path

    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


# Targets a run is read against, by device platform: (summary key, comparison, bound, what).
TARGETS = {
    "gpu": [
        ("sweep_all_vs_bare", ">=", 0.5, "default sweep (every metric) vs the bare loop"),
        ("sweep_three_vs_bare", ">=", 0.9, "sweep of three variables vs the bare loop"),
        ("grad_over_forward", "<=", 3.0, "one gradient vs one forward rollout"),
        ("mjx.panda.vs_bare", ">=", 0.9, "MJX 7-DOF rollout vs bare lax.scan(mjx.step)"),
        ("mjx.panda.vs_c_mujoco", ">=", 10.0, "MJX 7-DOF rollout vs C MuJoCo on every CPU core"),
    ],
    "cpu": [
        ("sweep_all_vs_bare", ">=", 0.5, "default sweep (every metric) vs the bare loop"),
        ("sweep_three_vs_bare", ">=", 0.9, "sweep of three variables vs the bare loop"),
        ("vs_numpy", ">=", 3.0, "default sweep vs vectorised NumPy"),
        ("vs_python_control", ">=", 1000.0, "default sweep vs a python-control loop"),
    ],
}


def _lookup(summary, key):
    v = summary
    for part in key.split("."):
        if not isinstance(v, dict) or part not in v:
            return None
        v = v[part]
    return v


def targets(summary: dict, platform: str) -> list[dict]:
    """Each target of ``platform`` (``"cpu"``, ``"gpu"``; TPUs read the GPU's) with the ratio
    measured and whether it is met (``None`` where the run did not measure it)."""
    out = []
    for key, op, bound, what in TARGETS["cpu" if platform == "cpu" else "gpu"]:
        v = _lookup(summary, key)
        met = None if v is None else (v >= bound if op == ">=" else v <= bound)
        out.append({"key": key, "what": what, "target": f"{op} {bound:g}", "measured": v, "met": met})
    return out


def git_commit() -> str | None:
    """The commit of the jaxctrl checkout being measured (``None`` outside a git checkout), with
    ``+dirty`` where tracked files differ from it: what a result file names beside its figures."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return None
        status = ["git", "status", "--porcelain", "--untracked-files=no"]
        dirty = subprocess.run(status, cwd=root, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def run(
    *,
    batch=2**22,
    steps=1000,
    unroll=None,
    sharded=True,
    repeat=3,
    metric_samples=None,
    chunk=None,
    sweep=True,
    peers=True,
    numpy_batch=2**16,
    control_sets=200,
    gradient_batch=2**16,
    tuning_starts=0,
    tuning_iterations=200,
    mjx=True,
    mjx_models=("arm2", "panda"),
    mjx_batch=32768,
    mjx_steps=1000,
    arm=False,
    arm_batch=1024,
    mpc=False,
    mpc_batch=4096,
    progress=None,
) -> dict:
    """The rows of ``jaxctrl bench`` as one JSON-able dict.

    Args:
      batch, steps, unroll, sharded, repeat, metric_samples, chunk: the sweep rows
        (:func:`jaxctrl.bench.sweep.run`); ``sweep=False`` skips them.
      peers, numpy_batch, control_sets: the NumPy and python-control rows
        (:mod:`jaxctrl.bench.peers`) on that many of the sweep's gain sets.
      gradient_batch: gain sets of the gradient rows (:func:`jaxctrl.bench.gradient.gradient`).
      tuning_starts, tuning_iterations: a timed tuning run of that many starts (none if 0).
      mjx, mjx_models, mjx_batch, mjx_steps: the MJX arm rows (:mod:`jaxctrl.bench.arm`: the
        project's rollout, a bare ``lax.scan(mjx.step)`` and C MuJoCo).
      arm, arm_batch: the MJX Panda's gradient rows, at ``arm_batch`` gain sets.
      mpc, mpc_batch: the MPC rows (:func:`jaxctrl.bench.mpc.run`), ``mpc_batch`` loops.
      progress: called with a line of text as each part finishes.

    Returns:
      The sweep result's keys (``config``, ``device``, ``versions``, ``results``, ``ise_check``)
      when the sweep ran, ``gradient``, ``mjx``, ``tuning_run``, ``arm_gradient`` and ``mpc``
      when they ran, ``date`` (UTC), ``summary`` (the headline ratios) and ``targets``
      (:func:`targets`).
    """
    import datetime

    import jax

    from jaxctrl.bench import gradient
    from jaxctrl.bench import sweep as sweep_bench
    from jaxctrl.sweeps._summary import _device_info, _versions

    say = progress or (lambda line: None)
    if mjx:  # checked before anything runs
        from jaxctrl.bench.arm import check_models

        check_models(mjx_models)
    res = {}
    if sweep:
        res = sweep_bench.run(
            batch=batch,
            steps=steps,
            unroll=unroll,
            sharded=sharded,
            repeat=repeat,
            metric_samples=metric_samples,
            chunk=chunk,
            peers=peers,
            numpy_batch=numpy_batch,
            control_sets=control_sets,
        )
        say("sweep rows done")
    else:
        res["device"] = _device_info(jax.local_devices()[:1])
        res["versions"] = _versions(("jaxctrl", "jax", "jaxlib", "numpy", "scipy", "control", "mujoco"))
    res["date"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    res["cpu"] = cpu_name()
    res["commit"] = git_commit()
    res["gradient"] = gradient.gradient(batch=gradient_batch, steps=steps, repeat=repeat)
    say("gradient rows done")
    if mjx:
        from jaxctrl.bench import arm as arm_bench

        res["mjx"] = arm_bench.run(models=mjx_models, batch=mjx_batch, steps=mjx_steps, repeats=repeat)
        say("MJX rows done")
    if tuning_starts:
        res["tuning_run"] = gradient.tuning_run(starts=tuning_starts, iterations=tuning_iterations, steps=steps)
    if arm:
        res["arm_gradient"] = gradient.arm_gradient(batch=arm_batch)
    if mpc:
        from jaxctrl.bench import mpc as mpc_bench

        res["mpc"] = mpc_bench.run(batch=mpc_batch, repeat=repeat)
    res["summary"] = summary(res)
    res["targets"] = targets(res["summary"], res["device"]["platform"])
    return res


def summary(res: dict) -> dict:
    """The headline ratios of a :func:`run` result (``None`` where a row did not run).

    ``*_vs_bare``: throughput over the bare ``lax.scan``'s; ``vs_numpy``, ``vs_python_control``:
    the default sweep's (every metric) throughput over that peer's; ``grad_over_forward``: one
    gradient's time over one forward loss's; ``mjx``: per arm, the project's rollout throughput
    over the bare ``lax.scan(mjx.step)``'s and over C MuJoCo's.
    """
    by = {r["key"]: r for r in res.get("results", [])}

    def ratio(a, b):
        if a not in by or b not in by:
            return None
        return by[a]["point_steps_per_s"] / by[b]["point_steps_per_s"]

    out = {
        "sweep_all_vs_bare": ratio("sweep_all", "bare"),
        "sweep_three_vs_bare": ratio("sweep_three", "bare"),
        "rollout_vs_bare": ratio("rollout", "bare"),
        "vs_numpy": ratio("sweep_all", "numpy"),
        "vs_python_control": ratio("sweep_all", "python_control"),
        "bare_vs_numpy": ratio("bare", "numpy"),
        "grad_over_forward": (res.get("gradient") or {}).get("grad_over_forward"),
        "mjx": {
            r["model"]: {"vs_bare": r.get("ratio"), "vs_c_mujoco": r.get("vs_c_mujoco")}
            for r in (res.get("mjx") or {}).get("results", [])
        },
    }
    out["device"] = (res.get("device") or {}).get("kind")
    out["date"] = res.get("date")
    out["commit"] = res.get("commit")
    out["versions"] = res.get("versions")
    return out


def table(res: dict) -> str:
    """:func:`run`'s result as the plain text ``jaxctrl bench`` prints."""
    from jaxctrl.bench import gradient
    from jaxctrl.bench import sweep as sweep_bench

    parts = [sweep_bench.table(res)] if "results" in res else []
    if "mjx" in res:
        from jaxctrl.bench import arm as arm_bench

        parts.append(arm_bench.format_table(res["mjx"]))
    if "mpc" in res:
        from jaxctrl.bench import mpc as mpc_bench

        parts.append(mpc_bench.table(res["mpc"]))
    parts.append(gradient.table(res))
    if res.get("targets"):
        lines = [f"targets ({res['device']['kind']}, {res.get('date', '')}):"]
        for t in res["targets"]:
            v = "not measured" if t["measured"] is None else f"{t['measured']:.3g}"
            mark = {True: "met", False: "NOT met", None: ""}[t["met"]]
            lines.append(f"  {t['what']:52s} {t['target']:>8s}  {v:>12s}  {mark}")
        parts.append("\n".join(lines))
    return "\n".join(parts)


__all__ = ["KI", "PLANT", "TARGETS", "bench_task", "cpu_name", "git_commit", "run", "summary", "table", "targets"]
