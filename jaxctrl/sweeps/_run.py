"""Running a sweep: one compiled, sharded chunk function; a host loop that overlaps compute and writes."""

from __future__ import annotations

import json
import os
import time
from collections import OrderedDict

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl._io import Interrupted, StopRequest, write_atomic
from jaxctrl.loop import control_every
from jaxctrl.metrics import METRIC_NAMES, MetricConfig
from jaxctrl.sweeps._layout import Layout, make_layout, process_chunks
from jaxctrl.sweeps._spec import FLOAT_METRICS, SweepError, SweepSpec, parse
from jaxctrl.sweeps._store import _dtype_of, _Outputs, _var_attrs, fingerprint, manifest_attrs
from jaxctrl.sweeps._summary import _device_info, summarize

CONSTANT_LEAF_SIZE = 64  # unswept parameter leaves up to this many elements are compiled in

DEFAULT_METRIC_SAMPLES = 128
DAMPING_CAP = 100.0
TIME_METRICS = ("rise_time", "settling_time", "peak_time")
# Most points per device in one chunk. On CPU a vmapped rollout runs fastest while its state
# stays in cache (measured: see benchmarks/NOTES.md, Sweep design decisions, chunk size);
# accelerators want the largest batch that fits.
MAX_CHUNK_PER_DEVICE = {"cpu": 2**15}
MAX_CHUNK_PER_DEVICE_ACCEL = 2**22
COMPILED_CACHE_SIZE = 8


class _ProgramCache:
    """The last :data:`COMPILED_CACHE_SIZE` values per program key. An entry also holds the
    task's system and reference: the key names them by ``id``, which a later object can reuse."""

    def __init__(self):
        self._d = OrderedDict()

    def get(self, key, keep):
        hit = self._d.get(key)
        if hit is None or hit[1] is not keep[0] or hit[2] is not keep[1]:
            return None
        self._d.move_to_end(key)
        return hit[0]

    def put(self, key, value, keep):
        self._d[key] = (value, *keep)
        while len(self._d) > COMPILED_CACHE_SIZE:
            self._d.popitem(last=False)

    def clear(self):
        self._d.clear()


# Compiled chunk functions kept for later sweeps of the same task and sweep structure (new axis
# values are arguments: a second sweep compiles nothing).
_COMPILED = _ProgramCache()
# What those functions return (names, shapes, dtypes of one point): finding it traces the whole
# rollout, which costs more than a small sweep's run (measured: see benchmarks/NOTES.md, Sweep
# design decisions, result shapes).
_SHAPES = _ProgramCache()
# Results of one chunk per device, at most (bytes): writing them to the host or the store then
# overlaps computing the next chunk instead of following the last one (every metric of 4M
# points is ~280 MB: five chunks; stable, classification and ISE: 24 MB, one chunk).
CHUNK_OUTPUT_BYTES = 64 * 2**20
# On accelerators a sweep into a store of at least twice this many points per device runs in
# two chunks or more, so writing one chunk overlaps computing the next; more chunks do not pay,
# since launching one costs the host time (measured: see benchmarks/NOTES.md, Sweep design
# decisions, two chunks). An in-memory sweep keeps one chunk, whose host arrays become the
# result without a copy.
MIN_SPLIT_PER_DEVICE_ACCEL = 2**20


# ----------------------------------------------------------------------------- per point


def _assign(task, params, axis, value):
    leaf = jnp.asarray(task.get(params, axis.path))  # a compiled-in constant is a numpy array
    v = jnp.asarray(value, jnp.result_type(leaf))
    if axis.index is not None:
        v = leaf.at[axis.index].set(v)
    return task.set(params, axis.path, v)


def clean_metrics(m: dict, horizon: float) -> dict:
    """Mask and clamp one rollout's metrics so no inf / NaN leaks into reductions or plots.

    * A time never reached (``inf``: no rise, no settling within the horizon) becomes the
      horizon ``T``: ``settling_time == T`` reads "did not settle in the simulated time".
    * ``damping_ratio`` is clipped to ``[-100, 100]`` (``inf`` marks a first-order response).
    * Every float metric of an unstable rollout, and any value still not finite, is NaN:
      *masked*, the xarray convention for missing data, skipped by reductions and plots.
    ``stable``, ``classification`` and ``switches`` are never masked.
    """
    stable = m["stable"]
    out = {}
    for k, v in m.items():
        if k in FLOAT_METRICS:
            if k in TIME_METRICS:
                v = jnp.where(v > horizon, horizon, v)
            if k == "damping_ratio":
                v = jnp.clip(v, -DAMPING_CAP, DAMPING_CAP)
            v = jnp.where(stable & jnp.isfinite(v), v, jnp.nan)
        out[k] = v
    return out


def _masked_reduce(v, op, axis):
    valid = ~jnp.isnan(v)
    n = jnp.sum(valid, axis=axis)
    if op == "mean":
        r = jnp.sum(jnp.where(valid, v, 0.0), axis=axis) / jnp.maximum(n, 1).astype(v.dtype)
    else:
        r = jnp.max(jnp.where(valid, v, -jnp.inf), axis=axis)
    return jnp.where(n > 0, r, jnp.nan)


def reduce_scenarios(m: dict, counts: tuple[int, ...], ops: tuple[str, ...]) -> dict:
    """Reduce metrics of ``prod(counts)`` scenarios (leading axis) to one robust point.

    ``stable``: every scenario stable; ``stable_fraction``: the fraction that is;
    ``classification``: the most oscillatory class met (unstable if any scenario is); float
    metrics and ``switches``: mean or max over the scenarios whose value is not masked, per
    scenario axis in turn (last axis first), NaN only if every scenario is masked.
    """
    out = {}
    for k, v in m.items():
        w = v.reshape(counts + v.shape[1:])
        if k == "stable":
            out[k] = jnp.all(v, axis=0)
            out["stable_fraction"] = jnp.mean(v.astype(jnp.result_type(float)), axis=0)
        elif k == "classification":
            out[k] = jnp.max(v, axis=0)
        else:
            if k == "switches" and "mean" in ops:
                w = w.astype(jnp.result_type(float))
            for i in reversed(range(len(counts))):
                w = _masked_reduce(w, ops[i], i) if w.dtype.kind == "f" else jnp.max(w, axis=i)
            out[k] = w
    return out


def resolve_metric_samples(task, explicit: int | None = None) -> int:
    """The metric samples a sweep of ``task`` reads: ``explicit`` (``metric_samples=`` or
    ``[sweep] metric_samples``), else the task's ``[sim] metric_samples``, else the task's own
    count capped at :data:`DEFAULT_METRIC_SAMPLES`."""
    explicit = explicit or task.config.get("sim", {}).get("metric_samples")
    return int(explicit or min(task.metric_samples or DEFAULT_METRIC_SAMPLES, DEFAULT_METRIC_SAMPLES))


SAMPLE_GUARD_MIN_BLOCK = 32  # physics steps per sample block (see sweep_guard)


def sweep_guard(task, metric_samples: int) -> str:
    """The rollout guard of a sweep: ``"sample"`` where it is cheaper than ``"step"``.

    A sweep is not differentiated and masks every point that trips the guard, so checking it
    once per sample block (:func:`jaxctrl.rollout`'s ``guard="sample"``) gives the same numbers
    for every other point and drops the per-step check. Undoing a block keeps its start state
    alive and selects over it at the block's end, which only blocks of
    :data:`SAMPLE_GUARD_MIN_BLOCK` steps or more pay back, on CPUs and GPUs alike (measured:
    see benchmarks/NOTES.md, Sweep design decisions, sample guard).
    """
    n_sub = control_every(task.dt, task.control_period)
    block = MetricConfig.for_rollout(task.steps, task.dt, metric_samples, n_sub).decimation
    return "sample" if block >= SAMPLE_GUARD_MIN_BLOCK else "step"


def _point_function(task, spec: SweepSpec, metric_samples: int, unroll: int):
    """``(base, grid values, sampled values, scenario tables) -> metrics`` of one point."""
    horizon = task.steps * task.dt
    keep = set(spec.variables)
    wanted = tuple(n for n in METRIC_NAMES if n in keep or n == "stable")  # the rest is pruned
    scen = spec.scenario_axes
    counts = tuple(int(a.values.size) for a in scen)
    ops = tuple(a.reduce for a in scen)
    guard = sweep_guard(task, metric_samples)

    def one(p):
        m = task.run(
            p, record="metrics", metric_samples=metric_samples, unroll=unroll, metrics=wanted, guard=guard
        ).metrics
        m = clean_metrics(m, horizon)
        return {k: v for k, v in m.items() if k in keep}

    def point(base, gvals, svals, scen_tables):
        p = base
        for ax, v in zip(spec.grid_axes, gvals, strict=True):
            p = _assign(task, p, ax, v)
        for ax, v in zip(spec.sampled_axes, svals, strict=True):
            p = _assign(task, p, ax, v)
        if not scen:
            return one(p)

        def scenario(vals):
            q = p
            for ax, v in zip(scen, vals, strict=True):
                q = _assign(task, q, ax, v)
            return one(q)

        return reduce_scenarios(jax.vmap(scenario)(scen_tables), counts, ops)

    return point


def scenario_tables(spec: SweepSpec, task) -> tuple:
    """The scenario axes' cartesian product, one ``(S,)`` array per axis in the leaf dtype."""
    axes = spec.scenario_axes
    if not axes:
        return ()
    grids = np.meshgrid(*[a.values for a in axes], indexing="ij")
    return tuple(
        np.asarray(g.reshape(-1), jnp.result_type(task.get(task.params, a.path)))
        for a, g in zip(axes, grids, strict=True)
    )


# ----------------------------------------------------------------------------- chunk function


class ChunkRunner:
    """The compiled chunk function of one sweep on this process's local devices.

    ``runner(start)`` launches (asynchronously) the points ``start .. start + padded - 1`` of
    the flat point space, sharded over the devices along the batch axis, and returns a dict
    of ``(padded, ...)`` arrays. Points past the end repeat the last point (discarded).
    """

    def __init__(self, task, spec: SweepSpec, *, devices, metric_samples, unroll, host_outputs=None):
        from jax.sharding import Mesh, NamedSharding
        from jax.sharding import PartitionSpec as P

        self.task, self.spec = task, spec
        self.devices = list(devices)
        self.mesh = Mesh(np.array(self.devices), ("batch",))
        self.replicated = NamedSharding(self.mesh, P())
        # Results straight into page-locked host memory: the copy back is a DMA at full link
        # speed issued by the program itself, several times a pageable copy's (measured: see
        # benchmarks/NOTES.md, Sweep design decisions, pinned host memory).
        self.host_outputs = _pinned_host_ok(self.devices) if host_outputs is None else bool(host_outputs)
        point = self._point = _point_function(task, spec, metric_samples, unroll)
        shape, n_grid, n_points = spec.shape, len(spec.grid_axes), spec.n_points
        has_samples = bool(spec.sampled_axes)
        scen_mean = any(a.reduce == "mean" for a in spec.scenario_axes)
        self._per = None

        # Parameters the sweep does not vary are compile-time constants when small (XLA folds
        # them: a filter time of 0, infinite output limits, unit weights cost nothing; measured:
        # see benchmarks/NOTES.md, Sweep design decisions, constants); large leaves (MJX model
        # arrays, tables) stay arguments.
        leaves, treedef = jax.tree.flatten(task.params)
        small = [int(np.size(v)) <= CONSTANT_LEAF_SIZE for v in leaves]
        consts = [np.asarray(v) if sm else None for v, sm in zip(leaves, small, strict=True)]

        def rebuild(big):
            it = iter(big)
            return jax.tree.unflatten(treedef, [c if sm else next(it) for c, sm in zip(consts, small, strict=True)])

        def body(per, start, big, gtabs, stab, stabs):
            base = rebuild(big)
            dev = jax.lax.axis_index("batch").astype(jnp.int32)
            idx = start + dev * per + jnp.arange(per, dtype=jnp.int32)
            rem = jnp.minimum(idx, n_points - 1)
            coords = []
            for n in reversed(shape):
                coords.append(rem % n)
                rem = rem // n
            coords = coords[::-1]
            gvals = tuple(tab[c] for tab, c in zip(gtabs, coords[:n_grid], strict=True))
            svals = tuple(col[coords[-1]] for col in stab) if has_samples else ()
            out = jax.vmap(point, in_axes=(None, 0, 0, None))(base, gvals, svals, stabs)
            # The store's integer dtypes on the device: fewer bytes to copy back.
            return {k: v if (dt := _dtype_of(k, scen_mean)) is None else v.astype(dt) for k, v in out.items()}

        self._body = body
        # Everything the compiled program depends on except the chunk size and the output memory:
        # the loop's functions (by identity, kept alive by the cache entry), the compiled-in
        # constants, the shapes of the rest, the point space and what is returned. Axis values,
        # sample tables and scenario tables are arguments.
        self._key = (
            id(task.system),
            id(task.reference),
            task.steps,
            task.dt,
            task.control_period,
            task.blowup,
            json.dumps(task.config, sort_keys=True, default=str),
            treedef,
            tuple(
                (c.dtype.str, c.shape, c.tobytes()) if sm else (str(jnp.result_type(v)), np.shape(v))
                for v, c, sm in zip(leaves, consts, small, strict=True)
            ),
            tuple(
                (a.path, a.index, a.sampled, a.reduce, a.integer, None if a.values is None else a.values.shape)
                for a in spec.axes
            ),
            shape,
            n_points,
            spec.variables,
            metric_samples,
            unroll,
            tuple(d.id for d in self.devices),
            self.devices[0].platform,
            bool(jax.config.jax_enable_x64),
        )
        self._keep = (task.system, task.reference)
        leaf_dtype = lambda a: jnp.result_type(task.get(task.params, a.path))  # noqa: E731
        self.args = jax.device_put(
            (
                [v for v, sm in zip(leaves, small, strict=True) if not sm],
                # NumPy arrays, put once: `jnp.asarray` would run a conversion program per axis.
                tuple(np.asarray(a.values, leaf_dtype(a)) for a in spec.grid_axes),
                tuple(
                    np.asarray(c, leaf_dtype(a)) for a, c in zip(spec.sampled_axes, spec.sample_table().T, strict=True)
                ),
                scenario_tables(spec, task),
            ),
            self.replicated,
        )
        self.compiled = None
        self.memory = None
        self.compile_s = 0.0
        self.compiles = 0  # programs compiled by this runner (not taken from the cache)

    def point_shapes(self) -> dict:
        """``{name: ShapeDtypeStruct}`` of one point's results (traced once per program)."""
        hit = _SHAPES.get(self._key, self._keep)
        if hit is not None:
            return hit
        task, spec = self.task, self.spec

        def zeros(axes):
            return tuple(jnp.zeros((), jnp.result_type(task.get(task.params, a.path))) for a in axes)

        shapes = jax.eval_shape(
            lambda p: self._point(p, zeros(spec.grid_axes), zeros(spec.sampled_axes), scenario_tables(spec, task)),
            task.params,
        )
        _SHAPES.put(self._key, shapes, self._keep)
        return shapes

    def compile(self, per_device: int):
        """Compile for ``per_device`` points per device; returns the compiled memory analysis."""
        from jax.sharding import NamedSharding
        from jax.sharding import PartitionSpec as P

        key = (self._key, per_device, self.host_outputs)
        hit = _COMPILED.get(key, self._keep)
        if hit is not None:
            self.compiled, self.host_outputs, self.memory = hit
            self._per = per_device
            return self.memory
        fn = jax.shard_map(
            lambda start, *a: self._body(per_device, start, *a),
            mesh=self.mesh,
            in_specs=(P(), P(), P(), P(), P()),
            out_specs=P("batch"),
            # The rollout's scan carries start replicated and become per-device; the body
            # has no collectives, so the varying-axes check has nothing to protect.
            check_vma=False,
        )
        start = jax.device_put(jnp.zeros((), jnp.int32), self.replicated)
        t0 = time.perf_counter()
        if self.host_outputs:
            out = NamedSharding(self.mesh, P("batch"), memory_kind="pinned_host")
            try:
                self.compiled = jax.jit(fn, out_shardings=out).lower(start, *self.args).compile()
            except Exception:  # noqa: BLE001 - a backend without host outputs: device memory
                self.host_outputs = False
        if not self.host_outputs:
            self.compiled = jax.jit(fn).lower(start, *self.args).compile()
        self.compile_s += time.perf_counter() - t0
        self._per = per_device
        try:
            self.memory = self.compiled.memory_analysis()
        except Exception:  # noqa: BLE001 - not every backend reports it
            self.memory = None
        self.compiles += 1
        _COMPILED.put(key, (self.compiled, self.host_outputs, self.memory), self._keep)
        return self.memory

    @property
    def padded(self) -> int:
        return self._per * len(self.devices)

    def bytes(self) -> tuple[int | None, int | None]:
        """``(per-point bytes, fixed bytes)`` per device from the compiled memory analysis."""
        m = self.memory
        if m is None:
            return None, None
        per_point = (m.temp_size_in_bytes + m.output_size_in_bytes) / self._per
        return per_point, m.argument_size_in_bytes

    def __call__(self, start: int):
        # From a NumPy scalar: `jnp.asarray` would run a conversion program first, host time
        # before the chunk starts (measured: see benchmarks/NOTES.md, Sweep design decisions,
        # chunk start).
        s = jax.device_put(np.int32(start), self.replicated)
        return self.compiled(s, *self.args)


def default_unroll(task, devices) -> int:
    """The ``lax.scan`` unroll of a sweep that sets none: 16 for analytic and LTI loops on
    accelerators (one kernel per 16 steps, several times the throughput of unroll 1), 1 on CPUs
    (XLA's CPU fusion recomputes an unrolled block) and for MJX plants (no gain, a longer
    compile). Measured: see benchmarks/NOTES.md, Sweep design decisions, unroll."""
    if devices[0].platform == "cpu" or task.system.plant.costly_observe:
        return 1
    return 16


def _pinned_host_ok(devices) -> bool:
    """Whether chunk results should go to pinned host memory: accelerators that have it."""
    d = devices[0]
    if d.platform == "cpu":  # host memory already; nothing to copy
        return False
    try:
        return "pinned_host" in {m.kind for m in d.addressable_memories()}
    except Exception:  # noqa: BLE001 - an older runtime without memory kinds
        return False


def default_budget(devices) -> tuple[int, str]:
    """Bytes one chunk may use per device, and where the figure came from.

    Accelerators: 40 % of the memory free on the device (two chunks are in flight: one
    computing, one being copied out). Host devices share the machine's RAM: a quarter of the
    available memory, split over the local devices.
    """
    d = devices[0]
    try:
        stats = d.memory_stats()
    except Exception:  # noqa: BLE001
        stats = None
    if stats and stats.get("bytes_limit"):
        free = stats["bytes_limit"] - stats.get("bytes_in_use", 0)
        return int(0.4 * free), "device memory_stats"
    try:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        avail = 8 * 2**30
    return int(0.25 * avail / len(devices)), "host RAM"


def plan_chunks(
    runner: ChunkRunner,
    spec: SweepSpec,
    budget: int,
    max_chunk: int | None,
    out_bytes: int | None = None,
    split: bool = True,
) -> tuple[Layout, dict]:
    """The chunk layout: as large as the platform cap (or ``max_chunk``) allows, shrunk to ``budget``.

    Without ``max_chunk``, a chunk also returns at most :data:`CHUNK_OUTPUT_BYTES` per device
    (``out_bytes``: bytes of results per point), so its results are written while the next runs;
    with ``split`` (a sweep written to a store), on accelerators a sweep of
    ``2 * MIN_SPLIT_PER_DEVICE_ACCEL`` points per device or more is at least two chunks for the
    same reason. An in-memory sweep does not split: one chunk's host arrays become the result
    without a copy (see ``_Outputs.write``).

    Compiles once at that size and reads the compiled memory analysis (bytes per device); if
    the chunk does not fit the budget, the per-point cost measured there sizes a smaller chunk,
    compiled once more. Returns the layout and a record of the decision.
    """
    ndev = len(runner.devices)
    platform = runner.devices[0].platform
    target = max_chunk or MAX_CHUNK_PER_DEVICE.get(platform, MAX_CHUNK_PER_DEVICE_ACCEL) * ndev
    if max_chunk is None and out_bytes:
        target = min(target, max(1, CHUNK_OUTPUT_BYTES // int(out_bytes)) * ndev)
    if split and max_chunk is None and platform != "cpu" and spec.n_points >= 2 * MIN_SPLIT_PER_DEVICE_ACCEL * ndev:
        target = min(target, -(-spec.n_points // 2))
    layout = make_layout(spec.shape, min(target, spec.n_points))
    runner.compile(-(-layout.chunk_points // ndev))
    bpp, fixed = runner.bytes()
    source = "compiled memory analysis"
    if bpp is None:
        source = "unavailable (chunk not limited by memory)"
    elif fixed + bpp * runner._per > budget:
        fit = int((budget - fixed) // bpp)
        if fit < 1:
            raise SweepError(
                f"{spec.where}: sweep.memory_budget: {budget} bytes per device cannot hold one point "
                f"({bpp:.0f} bytes per point + {fixed} fixed, measured)"
            )
        layout = make_layout(spec.shape, fit * ndev)
        runner.compile(-(-layout.chunk_points // ndev))
    return layout, {
        "chunk_points": layout.chunk_points,
        "chunk_shape": list(layout.chunk_shape),
        "per_device": runner._per,
        "output_bytes_per_point": out_bytes,
        "bytes_per_point": None if bpp is None else float(bpp),
        "fixed_bytes": fixed,
        "memory_budget": int(budget),
        "memory_source": source,
    }


# ----------------------------------------------------------------------------- public entry


def _resolve_task(task):
    if isinstance(task, str | os.PathLike):
        raise TypeError(
            f"sweep: expected an Experiment, got the name {str(task)!r}: load a task file first "
            "(jaxctrl.tasks.load(name)) or build one (jaxctrl.experiment(system, reference, ...))"
        )
    return task


def _sized_for_axes(task, spec: SweepSpec):
    """The experiment with static buffers that hold the axes' largest values (a plant's delay)."""
    need = {}
    for a in spec.axes:
        top = float(np.max(a.values)) if a.values is not None else max(a.lo, a.hi)
        need[a.path] = max(need.get(a.path, -np.inf), top)
    return task.sized_for(need)


def _barrier(name: str):
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def sweep(
    task,
    axes: list[dict] | None = None,
    *,
    out: str | os.PathLike | None = None,
    force: bool = False,
    samples: int | None = None,
    method: str | None = None,
    seed: int | None = None,
    metric: str | None = None,
    variables: list[str] | None = None,
    metric_samples: int | None = None,
    unroll: int | None = None,
    memory_budget: int | str | None = None,
    chunk: int | None = None,
    devices=None,
    progress: bool = True,
):
    """Run an experiment at every point of a grid or sample of parameters; return an xarray Dataset.

    Args:
      task: a :class:`jaxctrl.Experiment`: a hand-built system (:func:`jaxctrl.experiment`)
        or a :class:`jaxctrl.tasks.Task` (``tasks.load(name)``, an experiment from a task file).
      axes: axis tables (``[{"path": "controller.kp", "log": [0.1, 10], "n": 32}, ...]``); a
        path is any params leaf at any depth (``controller.inner.kp``); default: the task's
        ``[sweep]`` table (an experiment without a task file must pass them). The other keyword
        arguments override the keys of the same name in that table (see ``docs/sweep.md``).
      out: a directory: the results go to ``out/sweep.zarr`` chunk by chunk (a rerun resumes),
        with ``out/summary.json``; ``None`` keeps them in memory.
      force: overwrite ``out`` when it holds a different sweep (otherwise refused).
      memory_budget: bytes one chunk may use per device (int or "2GB"); default measured
        (see :func:`default_budget`).
      chunk: most points per chunk (default: as many as the budget holds, capped per platform).
      devices: local devices to shard the batch over (default all of this process's).
      progress: show a tqdm bar (points done, points/s, ETA).

    Returns:
      ``xarray.Dataset`` with one dimension per grid axis (coordinate named by the dotted path),
      ``sample`` for sampled axes, ``channel`` for multi-output loops; data variables
      ``stable``, ``classification``, every metric, ``stable_fraction`` with scenario axes.
      Float metrics of unstable points are NaN (masked). ``attrs["jaxctrl_sweep"]`` holds the
      manifest and ``attrs["run"]`` the timing of this call. With ``out`` the dataset reads
      lazily from the store.

    Multi-process: call ``jax.distributed.initialize()`` first in every process and pass the
    same ``out``; each process computes its own chunks (see :func:`process_chunks`).
    """
    from jaxctrl._io import require

    xr = require("xarray", "a sweep")
    tqdm = require("tqdm.auto", "a sweep").tqdm

    t_start = time.perf_counter()
    task = _resolve_task(task)
    overrides = dict(
        axes=axes,
        samples=samples,
        method=method,
        seed=seed,
        metric=metric,
        variables=variables,
        metric_samples=metric_samples,
        unroll=unroll,
        memory_budget=memory_budget,
        chunk=chunk,
    )
    spec = parse(task, None, **overrides)
    task = _sized_for_axes(task, spec)
    spec = parse(task, None, **overrides)
    nproc, pid = jax.process_count(), jax.process_index()
    if nproc > 1 and out is None:
        raise SweepError(f"{spec.where}: a multi-process sweep needs out=DIR (each process writes its chunks there)")
    devices = list(devices) if devices is not None else jax.local_devices()
    ms = resolve_metric_samples(task, spec.metric_samples)
    unroll_ = int(spec.unroll) if spec.unroll else default_unroll(task, devices)
    fdtype = np.dtype(jnp.result_type(float))
    fp, ident = fingerprint(task, spec, ms, fdtype)

    runner = ChunkRunner(task, spec, devices=devices, metric_samples=ms, unroll=unroll_)
    # What the chunk function returns (structure only, no compile).
    probe = runner.point_shapes()
    names = list(probe)
    nr = max(int(np.prod(v.shape)) for v in probe.values())
    per_channel = [n for n, v in probe.items() if v.ndim == 1 and nr > 1]
    scen_mean = any(a.reduce == "mean" for a in spec.scenario_axes)
    dtypes = {n: _dtype_of(n, scen_mean) or fdtype for n in names}
    out_bytes = sum(np.dtype(dtypes[n]).itemsize * int(np.prod(v.shape)) for n, v in probe.items())

    coords = {a.name: ([a.name], a.values) for a in spec.grid_axes}
    if spec.sampled_axes:
        table = spec.sample_table()
        for i, a in enumerate(spec.sampled_axes):
            coords[a.name] = (["sample"], table[:, i])
    manifest = {
        "fingerprint": fp,
        "task": task.name,
        "task_path": str(task.path) if task.path else None,
        "description": task.description,
        "config": json.loads(json.dumps(task.config, default=str)),
        **spec.describe(),
        "scenarios": [a.describe() for a in spec.scenario_axes],
        "n_points": spec.n_points,
        "n_scenarios": spec.n_scenarios,
        "metric": spec.metric,
        "variables": names,
        "metric_samples": ms,
        "steps": task.steps,
        "dt": task.dt,
        "horizon": task.steps * task.dt,
        "control_period": task.control_period,
        "dtype": str(fdtype),
        "jaxctrl_version": ident["jaxctrl"],
    }

    outputs = _Outputs(names, dtypes, spec, nr, per_channel, out)
    budget, budget_source = (spec.memory_budget, "given") if spec.memory_budget is not None else default_budget(devices)
    plan = None
    if out is not None:
        existing = outputs.read_manifest() if outputs.store.exists() else None
        if pid == 0:
            if existing is not None and existing.get("fingerprint") != fp:
                if not force:
                    raise SweepError(
                        f"{outputs.dir}: holds a sweep of task {existing.get('task')!r} "
                        f"(fingerprint {existing.get('fingerprint')}); this is task {task.name!r} "
                        f"(fingerprint {fp}) with different params, loop or sweep: refused; use --force "
                        "(force=True) to overwrite, or another directory"
                    )
                existing = None
            if existing is None:
                layout, plan = plan_chunks(runner, spec, budget, spec.chunk, out_bytes)
                manifest["layout"] = {"shape": list(layout.shape), "chunk_shape": list(layout.chunk_shape)}
                outputs.create(layout, coords, manifest)
        _barrier("jaxctrl-sweep-created")
        existing = outputs.read_manifest()
        if existing is None or existing.get("fingerprint") != fp:
            raise SweepError(f"{outputs.dir}: the store was not created by process 0 for this sweep")
        layout = Layout(tuple(existing["layout"]["shape"]), tuple(existing["layout"]["chunk_shape"]))
        outputs.open()
        done = outputs.done_chunks()
    else:
        layout, plan = plan_chunks(runner, spec, budget, spec.chunk, out_bytes, split=False)
        outputs.allocate(layout)
        done = set()
    mine = process_chunks(layout.n_chunks, pid, nproc)
    todo = [c for c in mine if c not in done]
    per_dev = -(-layout.chunk_points // len(devices))
    if todo and (runner.compiled is None or runner._per != per_dev):
        runner.compile(per_dev)
    if plan is None:  # resuming, or a process other than 0: the store's layout
        bpp, fixed = runner.bytes() if runner.compiled is not None else (None, None)
        plan = {
            "chunk_points": layout.chunk_points,
            "chunk_shape": list(layout.chunk_shape),
            "per_device": per_dev,
            "bytes_per_point": None if bpp is None else float(bpp),
            "fixed_bytes": fixed,
            "memory_budget": int(budget),
            "memory_source": "compiled memory analysis (layout of the existing store)",
        }
    plan["budget_source"] = budget_source

    total_mine = sum(layout.block(c)[2] for c in mine)
    done_mine = total_mine - sum(layout.block(c)[2] for c in todo)
    bar = tqdm(
        total=total_mine,
        initial=done_mine,
        unit="pt",
        unit_scale=True,
        disable=not progress,
        desc=f"sweep {task.name}" + (f" [{pid}/{nproc}]" if nproc > 1 else ""),
        smoothing=0.05,
    )
    t_run = time.perf_counter()
    pending = None
    computed = 0
    finished = 0
    # With a store, SIGINT / SIGTERM stop after the chunk in flight is written (a rerun resumes);
    # in memory there is nothing to resume, so they interrupt as usual.
    with StopRequest(enabled=out is not None) as stop:
        for c in todo:
            if stop.requested:
                break
            result = runner(layout.block(c)[1])  # asynchronous dispatch
            if not runner.host_outputs:
                for a in result.values():
                    a.copy_to_host_async()  # the copy back starts as soon as the chunk is computed
            launched = (c, result)
            if pending is not None:
                computed += _finish(outputs, layout, pending, bar)
                finished += 1
            pending = launched
        if pending is not None:
            computed += _finish(outputs, layout, pending, bar)
            finished += 1
    run_s = time.perf_counter() - t_run
    bar.close()
    if stop.requested and finished < len(todo):
        n_done = len(mine) - len(todo) + finished
        raise Interrupted(
            f"sweep {task.name} stopped by {stop.name()} after {n_done} of {len(mine)} chunks "
            f"({computed} points this run); {outputs.dir} holds every finished chunk",
            stop.signum,
        )
    steps_per_point = task.steps * spec.n_scenarios
    run = {
        "wall_s": time.perf_counter() - t_start,
        "run_s": run_s,
        "compile_s": runner.compile_s,
        # XLA's temporary buffers of the chunk program (None where the backend does not say).
        "temp_bytes": getattr(runner.memory, "temp_size_in_bytes", None),
        # "reused": the chunk function came from an earlier sweep of this task in this process.
        "compiled": "compiled" if runner.compiles else ("reused" if runner.compiled is not None else "none"),
        "points_computed": computed,
        "chunks_computed": len(todo),
        "chunks_skipped": len(mine) - len(todo),
        "n_chunks": layout.n_chunks,
        "points_per_s": computed / run_s if run_s > 0 and computed else None,
        "point_steps_per_s": computed * steps_per_point / run_s if run_s > 0 and computed else None,
        "rollouts_per_point": spec.n_scenarios,
        "steps": task.steps,
        "unroll": unroll_,
        "outputs_to": "pinned_host" if runner.host_outputs else "device",
        "chunking": plan,
        "device": _device_info(devices),
        "process_index": pid,
    }

    if out is None:
        data_vars = {}
        for n in names:
            dims = list(spec.dims) + ["channel"] * len(outputs.extra[n])
            data_vars[n] = (dims, outputs.arrays[n], _var_attrs(n))
        ds = xr.Dataset(data_vars, coords={k: (d, np.asarray(v)) for k, (d, v) in coords.items()})
        ds.attrs.update(manifest_attrs(manifest))
        ds.attrs["run"] = run
        return ds

    _barrier("jaxctrl-sweep-finished")
    if pid == 0:
        missing = set(range(layout.n_chunks)) - outputs.done_chunks()
        run["complete"] = not missing
        outputs.finalize({"run": run, "complete": not missing})
        ds = xr.open_zarr(str(outputs.store), consolidated=True)
        summary = summarize(ds, run)
        write_atomic(outputs.dir / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    else:
        ds = xr.open_zarr(str(outputs.store), consolidated=False)
    ds.attrs["run"] = run
    return ds


def _finish(outputs: _Outputs, layout: Layout, pending, bar) -> int:
    chunk, result = pending
    host = jax.device_get(result)  # waits for this chunk only; the next one is already running
    outputs.write(layout, chunk, host)
    count = layout.block(chunk)[2]
    bar.update(count)
    return count
