"""The ``[sweep]`` table of a task file: axes, sampling and run options, validated.

Schema (every key but ``axes`` optional)::

    [sweep]
    samples = 4096              # points drawn for the axes that have no n / values
    method = "sobol"            # "random" | "latin_hypercube" | "sobol" (default "sobol")
    seed = 0                    # seed of the sampler
    metric = "ise"              # metric of the overlay and of the best point (lowest wins)
    metric_samples = 64         # decimated points per rollout for time-domain metrics
    unroll = 16                 # lax.scan unroll (default 16 on accelerators, 1 on CPUs / MJX)
    variables = ["ise", ...]    # metrics to keep (stable and classification are always kept)
    memory_budget = "2GB"       # bytes per device for one chunk (default: measured, see docs)
    chunk = 65536               # most points per chunk (default: from the budget)

    [[sweep.axes]]
    path = "controller.kp"      # any numeric dotted path (task.param_path)
    log = [0.1, 100.0]          # or lin = [lo, hi]; with n: a grid axis, without: sampled
    n = 64
    [[sweep.axes]]
    path = "disturbance.value"
    values = [-1.0, 0.0, 1.0]   # explicit values (a grid axis)
    reduce = "max"              # scenario axis: reduced inside the sweep ("mean" | "max")
    [[sweep.axes]]
    path = "sim.x0"
    index = 0                   # one entry of a vector parameter
    lin = [0.0, 1.0]
    n = 5

Errors name the task file and the key (``sweep.axes[1].log``) and say what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from jaxctrl.metrics import METRIC_NAMES
from jaxctrl.registry import ConfigError

METHODS = ("random", "latin_hypercube", "sobol")
REDUCE = ("mean", "max")
AXIS_KEYS = ("path", "lin", "log", "n", "values", "reduce", "index", "scale")
SWEEP_KEYS = (
    "axes",
    "samples",
    "method",
    "seed",
    "metric",
    "metric_samples",
    "unroll",
    "variables",
    "memory_budget",
    "chunk",
)
# Every metric of jaxctrl.metrics except the integer / boolean ones, in the same order.
FLOAT_METRICS = tuple(m for m in METRIC_NAMES if m not in ("switches", "stable", "classification"))
ALL_VARIABLES = FLOAT_METRICS + ("switches", "stable", "classification")


class SweepError(ConfigError):
    """A sweep specification or output directory is invalid; the message names file and key.
    A :class:`jaxctrl.ConfigError` (a ``ValueError``), like every input error."""


def _err(where, key, msg):
    raise SweepError(f"{where}: {key}: {msg}")


def _is_number(v):
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass(frozen=True)
class Axis:
    """One swept parameter.

    Attributes:
      path: dotted task path (``controller.kp``).
      index: entry of a vector parameter, or ``None`` for a scalar one.
      kind: ``"lin"``, ``"log"`` or ``"values"``.
      values: the grid values (float64 or int64), or ``None`` for a sampled axis.
      lo, hi: range of a lin / log axis (``None`` for values).
      scale: ``"lin"`` or ``"log"`` (how plots draw it).
      reduce: ``None``, ``"mean"`` or ``"max"`` (a scenario axis, reduced inside the sweep).
      integer: the parameter is an integer leaf (e.g. a noise seed).
    """

    path: str
    index: int | None
    kind: str
    values: np.ndarray | None
    lo: float | None = None
    hi: float | None = None
    scale: str = "lin"
    reduce: str | None = None
    integer: bool = False

    @property
    def name(self) -> str:
        """Coordinate name: the path, with ``[i]`` for one entry of a vector parameter."""
        return self.path if self.index is None else f"{self.path}[{self.index}]"

    @property
    def sampled(self) -> bool:
        return self.values is None

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map points of the unit interval onto the axis range (log-uniform on log axes)."""
        if self.kind == "log":
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + (self.hi - self.lo) * u

    def describe(self) -> dict:
        d = {"name": self.name, "path": self.path, "kind": self.kind, "scale": self.scale}
        if self.index is not None:
            d["index"] = self.index
        if self.lo is not None:
            d["range"] = [self.lo, self.hi]
        if self.values is not None:
            d["n"] = int(self.values.size)
            d["values"] = self.values.tolist()
        if self.reduce:
            d["reduce"] = self.reduce
        if self.sampled:
            d["sampled"] = True
        return d


@dataclass(frozen=True)
class SweepSpec:
    """A validated ``[sweep]`` table (see the module docstring)."""

    axes: tuple[Axis, ...]
    samples: int | None = None
    method: str = "sobol"
    seed: int = 0
    metric: str = "ise"
    metric_samples: int | None = None
    unroll: int | None = None
    variables: tuple[str, ...] = ALL_VARIABLES
    memory_budget: int | None = None
    chunk: int | None = None
    where: str = "task"
    extra: dict = field(default_factory=dict)

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        """Axes that become dimensions of the dataset (not reduced, not sampled)."""
        return tuple(a for a in self.axes if not a.sampled and a.reduce is None)

    @property
    def sampled_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.sampled)

    @property
    def scenario_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.reduce is not None)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the point space: grid axes, then ``sample`` if there are sampled axes."""
        s = tuple(int(a.values.size) for a in self.grid_axes)
        return s + ((self.samples,) if self.sampled_axes else ())

    @property
    def dims(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.grid_axes) + (("sample",) if self.sampled_axes else ())

    @property
    def n_points(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def n_scenarios(self) -> int:
        return int(np.prod([a.values.size for a in self.scenario_axes], dtype=np.int64))

    def sample_table(self) -> np.ndarray:
        """``(samples, n_sampled)`` values of the sampled axes (float64), reproducible by seed."""
        axes = self.sampled_axes
        if not axes:
            return np.zeros((0, 0))
        d, n = len(axes), self.samples
        if self.method == "random":
            u = np.random.default_rng(self.seed).random((n, d))
        else:
            import warnings

            from scipy.stats import qmc

            eng = qmc.Sobol(d, seed=self.seed) if self.method == "sobol" else qmc.LatinHypercube(d, seed=self.seed)
            with warnings.catch_warnings():
                # Sobol balance is best at powers of two; any n is still a valid low-discrepancy set.
                warnings.simplefilter("ignore", UserWarning)
                u = eng.random(n)
        cols = [a.from_unit(u[:, i]) for i, a in enumerate(axes)]
        return np.stack(cols, axis=1)

    def describe(self) -> dict:
        d = {"axes": [a.describe() for a in self.axes], "dims": list(self.dims), "shape": list(self.shape)}
        if self.sampled_axes:
            d.update(samples=self.samples, method=self.method, seed=self.seed)
        return d


def _parse_bytes(where, key, v) -> int:
    if _is_int(v) and v > 0:
        return v
    if isinstance(v, str):
        s = v.strip().upper().replace(" ", "")
        units = {
            "KIB": 2**10,
            "MIB": 2**20,
            "GIB": 2**30,
            "TIB": 2**40,
            "KB": 1e3,
            "MB": 1e6,
            "GB": 1e9,
            "TB": 1e12,
            "B": 1,
        }
        for u, mult in units.items():
            if s.endswith(u):
                try:
                    x = float(s[: -len(u)])
                except ValueError:
                    break
                if x > 0:
                    return int(x * mult)
                break
    _err(where, key, f"expected a positive number of bytes or a size like '2GB' / '512MiB', got {v!r}")


def _axis(task, where, i, tab) -> Axis:
    key = f"sweep.axes[{i}]"
    if not isinstance(tab, dict):
        _err(where, key, f"expected a table ([[sweep.axes]]), got {tab!r}")
    for k in tab:
        if k not in AXIS_KEYS:
            _err(where, f"{key}.{k}", f"unknown key; allowed: {', '.join(AXIS_KEYS)}")
    path = tab.get("path")
    if not isinstance(path, str):
        _err(
            where, f"{key}.path", f"missing or not a string; expected a dotted path like 'controller.kp', got {path!r}"
        )
    try:
        task.param_path(path)
    except ValueError as exc:  # TaskError: static field, unknown section ...
        _err(where, f"{key}.path", str(exc))
    try:
        leaf = np.asarray(task.get(task.params, path))
    except (KeyError, TypeError, ValueError):  # TaskError from newer loaders
        _err(where, f"{key}.path", f"{path!r} is not a parameter of this task's {path.split('.')[0]}")
    index = tab.get("index")
    if index is not None:
        if not _is_int(index) or index < 0:
            _err(where, f"{key}.index", f"expected a non-negative integer, got {index!r}")
        if leaf.ndim != 1 or index >= leaf.shape[0]:
            _err(where, f"{key}.index", f"{path} has shape {leaf.shape}; index {index} is out of range")
    elif leaf.ndim != 0:
        _err(where, f"{key}.path", f"{path} is a vector of shape {leaf.shape}; add index = i to sweep one entry")
    integer = np.issubdtype(leaf.dtype, np.integer)
    given = [k for k in ("lin", "log", "values") if k in tab]
    if len(given) != 1:
        _err(where, key, f"give exactly one of lin = [lo, hi], log = [lo, hi] or values = [...]; got {given or 'none'}")
    kind = given[0]
    reduce = tab.get("reduce")
    if reduce is not None and reduce not in REDUCE:
        _err(where, f"{key}.reduce", f"expected one of {REDUCE}, got {reduce!r}")
    scale = tab.get("scale")
    if scale is not None and (kind != "values" or scale not in ("lin", "log")):
        _err(where, f"{key}.scale", "only a values axis takes scale, and it must be 'lin' or 'log'")
    if kind == "values":
        vals = tab["values"]
        if "n" in tab:
            _err(where, f"{key}.n", "a values axis takes no n (its length is the number of values)")
        if not isinstance(vals, list) or not vals or not all(_is_number(v) for v in vals):
            _err(where, f"{key}.values", f"expected a non-empty list of finite numbers, got {vals!r}")
        if integer and not all(_is_int(v) for v in vals):
            _err(where, f"{key}.values", f"{path} is an integer parameter; expected integers, got {vals!r}")
        arr = np.asarray(vals, np.int64 if integer else np.float64)
        if len(np.unique(arr)) != arr.size:
            _err(where, f"{key}.values", f"values must be distinct, got {vals!r}")
        if scale == "log" and np.any(arr <= 0):
            _err(where, f"{key}.scale", "a log scale needs positive values")
        return Axis(path, index, "values", arr, scale=scale or "lin", reduce=reduce, integer=integer)
    rng = tab[kind]
    if integer:
        _err(where, f"{key}.{kind}", f"{path} is an integer parameter; give values = [...]")
    if not isinstance(rng, list) or len(rng) != 2 or not all(_is_number(v) for v in rng) or rng[0] == rng[1]:
        _err(where, f"{key}.{kind}", f"expected [lo, hi], two different finite numbers, got {rng!r}")
    lo, hi = float(rng[0]), float(rng[1])
    if kind == "log" and (lo <= 0 or hi <= 0):
        _err(where, f"{key}.log", f"a log axis needs positive bounds, got {rng!r}")
    if "n" not in tab:
        if reduce is not None:
            _err(where, f"{key}.n", "a scenario axis (reduce) needs n or values: it cannot be sampled")
        return Axis(path, index, kind, None, lo, hi, scale=kind, reduce=None)
    n = tab["n"]
    if not _is_int(n) or n < 1:
        _err(where, f"{key}.n", f"expected a positive integer, got {n!r}")
    vals = np.linspace(lo, hi, n) if kind == "lin" else np.geomspace(lo, hi, n)
    return Axis(path, index, kind, vals, lo, hi, scale=kind, reduce=reduce)


def parse(task, table: dict | None = None, **overrides) -> SweepSpec:
    """Validate a ``[sweep]`` table (default ``task.config["sweep"]``) against ``task``.

    Args:
      task: a loaded :class:`jaxctrl.tasks.Task` (paths are checked against its params).
      table: the ``[sweep]`` table as a dict; ``overrides`` (e.g. ``axes=[...]``,
        ``samples=1024``) replace its keys. ``None`` values in ``overrides`` are ignored.

    Raises:
      SweepError: naming the task file and key.
    """
    where = str(task.path) if getattr(task, "path", None) else getattr(task, "name", "task")
    tab = dict(task.config.get("sweep", {}) if table is None else table)
    if not isinstance(tab, dict):
        _err(where, "sweep", "expected a table [sweep]")
    tab.update({k: v for k, v in overrides.items() if v is not None})
    for k in tab:
        if k not in SWEEP_KEYS:
            _err(where, f"sweep.{k}", f"unknown key; allowed: {', '.join(SWEEP_KEYS)}")
    axes_tab = tab.get("axes")
    if not isinstance(axes_tab, list) or not axes_tab:
        _err(where, "sweep.axes", "missing or empty; add [[sweep.axes]] tables with path and lin/log/values")
    axes = tuple(_axis(task, where, i, t) for i, t in enumerate(axes_tab))
    names = [a.name for a in axes]
    for i, nm in enumerate(names):
        if nm in names[:i]:
            _err(where, f"sweep.axes[{i}].path", f"{nm} is swept twice")
    sampled = [a for a in axes if a.sampled]
    samples = tab.get("samples")
    if samples is not None and (not _is_int(samples) or samples < 1):
        _err(where, "sweep.samples", f"expected a positive integer, got {samples!r}")
    if sampled and samples is None:
        _err(
            where,
            "sweep.samples",
            f"axes without n ({', '.join(a.name for a in sampled)}) are sampled: set samples = N",
        )
    if samples is not None and not sampled:
        _err(where, "sweep.samples", "no axis to sample: sampled axes have lin/log bounds and no n")
    method = tab.get("method", "sobol")
    if method not in METHODS:
        _err(where, "sweep.method", f"expected one of {METHODS}, got {method!r}")
    seed = tab.get("seed", 0)
    if not _is_int(seed) or seed < 0:
        _err(where, "sweep.seed", f"expected a non-negative integer, got {seed!r}")
    metric = tab.get("metric", "ise")
    if metric not in FLOAT_METRICS:
        _err(where, "sweep.metric", f"expected one of {FLOAT_METRICS}, got {metric!r}")
    for key in ("metric_samples", "unroll", "chunk"):
        v = tab.get(key)
        if v is not None and (not _is_int(v) or v < 1):
            _err(where, f"sweep.{key}", f"expected a positive integer, got {v!r}")
    variables = tab.get("variables")
    if variables is None:
        variables = ALL_VARIABLES
    else:
        if not isinstance(variables, list | tuple) or not all(v in ALL_VARIABLES for v in variables):
            _err(where, "sweep.variables", f"expected a list drawn from {ALL_VARIABLES}, got {variables!r}")
        keep = set(variables) | {"stable", "classification", metric}
        variables = tuple(v for v in ALL_VARIABLES if v in keep)
    budget = tab.get("memory_budget")
    budget = None if budget is None else _parse_bytes(where, "sweep.memory_budget", budget)
    spec = SweepSpec(
        axes=axes,
        samples=samples,
        method=method,
        seed=seed,
        metric=metric,
        metric_samples=tab.get("metric_samples"),
        unroll=tab.get("unroll"),
        variables=variables,
        memory_budget=budget,
        chunk=tab.get("chunk"),
        where=where,
    )
    if not spec.grid_axes and not sampled:
        _err(where, "sweep.axes", "every axis is reduced; keep at least one axis without reduce")
    if spec.n_points >= 2**31:
        _err(where, "sweep.axes", f"{spec.n_points} points is too many for one sweep (limit 2^31); split it")
    return spec
