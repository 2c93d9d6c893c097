"""Benchmarks: jaxctrl's loops timed against bare hand-written ones, apart from the library.

Nothing in the library imports this package; ``jaxctrl bench``, ``scripts/bench_sweep.py`` and
``scripts/bench_arm.py`` do. Figures measured with it are in ``benchmarks/NOTES.md`` and
``benchmarks/results/``.

- :mod:`~jaxctrl.bench.sweep`: :func:`jaxctrl.sweep` and ``jc.rollout`` under ``vmap`` against a
  bare inline ``lax.scan`` of the same PID + mass-spring-damper loop (point-steps/s);
- :mod:`~jaxctrl.bench.gradient`: the tuning loss against its forward- and reverse-mode
  gradients, a timed tuning run, the MJX Panda's gradient;
- :mod:`~jaxctrl.bench.arm`: the ``mjx_arm`` loop against a bare ``lax.scan(mjx.step)``;
- :mod:`~jaxctrl.bench.mpc`: MPC closed-loop steps/s per solver against python-control's
  ``optimal`` module (``--mpc``).

:func:`run` is what ``jaxctrl bench`` measures, :func:`table` what it prints.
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


def run(
    *,
    batch=2**22,
    steps=1000,
    unroll=None,
    sharded=False,
    repeat=3,
    metric_samples=16,
    chunk=None,
    sweep=True,
    gradient_batch=2**16,
    tuning_starts=0,
    tuning_iterations=200,
    arm=False,
    arm_batch=1024,
    mpc=False,
    mpc_batch=4096,
) -> dict:
    """The rows of ``jaxctrl bench`` as one JSON-able dict.

    Args:
      batch, steps, unroll, sharded, repeat, metric_samples, chunk: the sweep rows
        (:func:`jaxctrl.bench.sweep.run`); ``sweep=False`` skips them.
      gradient_batch: gain sets of the gradient rows (:func:`jaxctrl.bench.gradient.gradient`).
      tuning_starts, tuning_iterations: a timed tuning run of that many starts (none if 0).
      arm, arm_batch: the MJX Panda's gradient rows, at ``arm_batch`` gain sets.
      mpc, mpc_batch: the MPC rows (:func:`jaxctrl.bench.mpc.run`), ``mpc_batch`` loops.

    Returns:
      The sweep result's keys (``config``, ``device``, ``versions``, ``results``, ``ise_check``)
      when the sweep ran, ``gradient``, ``tuning_run`` and ``arm_gradient`` when they ran, and
      ``summary`` (the headline ratios).
    """
    from jaxctrl.bench import gradient
    from jaxctrl.bench import sweep as sweep_bench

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
        )
    res["gradient"] = gradient.gradient(batch=gradient_batch, steps=steps, repeat=repeat)
    if tuning_starts:
        res["tuning_run"] = gradient.tuning_run(starts=tuning_starts, iterations=tuning_iterations, steps=steps)
    if arm:
        res["arm_gradient"] = gradient.arm_gradient(batch=arm_batch)
    if mpc:
        from jaxctrl.bench import mpc as mpc_bench

        res["mpc"] = mpc_bench.run(batch=mpc_batch, repeat=repeat)
    res["summary"] = {"grad_over_forward": res["gradient"]["grad_over_forward"]}
    if "results" in res:
        by = {r["name"]: r["ratio_to_bare"] for r in res["results"]}
        res["summary"].update(
            sweep_all_vs_bare=by.get("sweep: every metric"),
            sweep_three_vs_bare=by.get("sweep: stable, classification, ise"),
            rollout_vs_bare=by.get("rollout: jc.rollout under vmap, stable/cls/ise"),
        )
    return res


def table(res: dict) -> str:
    """:func:`run`'s result as the plain text ``jaxctrl bench`` prints."""
    from jaxctrl.bench import gradient
    from jaxctrl.bench import sweep as sweep_bench

    parts = [sweep_bench.table(res)] if "results" in res else []
    if "mpc" in res:
        from jaxctrl.bench import mpc as mpc_bench

        parts.append(mpc_bench.table(res["mpc"]))
    return "\n".join(parts + [gradient.table(res)])


__all__ = ["KI", "PLANT", "bench_task", "run", "table"]
