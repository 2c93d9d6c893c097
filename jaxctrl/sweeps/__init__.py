"""Batched parameter sweeps: grids and samples -> chunked, sharded vmaps -> xarray / Zarr.

    import jaxctrl as jc
    from jaxctrl import tasks
    ds = jc.sweep(tasks.load("sweep_pid_mass_damper"), out="runs/pid")   # xarray.Dataset
    ds.stable.mean(), ds.ise.where(ds.stable).min()

``jaxctrl.sweep`` is the function; this package, ``jaxctrl.sweeps``, holds it and its helpers
(``from jaxctrl.sweeps import parse, task_stable``).
See ``docs/sweep.md`` for the ``[sweep]`` table, the store layout, masking and multi-process runs.
"""

from jaxctrl.sweeps._boundary import loop_stable, routh_stable, schur_stable, task_stable
from jaxctrl.sweeps._host import available_cores, use_cpu_cores
from jaxctrl.sweeps._layout import Layout, make_layout, process_chunks
from jaxctrl.sweeps._run import ChunkRunner, clean_metrics, default_budget, reduce_scenarios, sweep
from jaxctrl.sweeps._spec import Axis, SweepError, SweepSpec, parse
from jaxctrl.sweeps._summary import best_point, summarize

__all__ = [
    "Axis",
    "available_cores",
    "ChunkRunner",
    "Layout",
    "SweepError",
    "SweepSpec",
    "best_point",
    "clean_metrics",
    "default_budget",
    "loop_stable",
    "make_layout",
    "parse",
    "process_chunks",
    "reduce_scenarios",
    "routh_stable",
    "schur_stable",
    "summarize",
    "sweep",
    "task_stable",
    "use_cpu_cores",
]
