"""The sweep's outputs: numpy arrays in memory or a Zarr store on disk, its manifest and fingerprint."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from jaxctrl._io import require
from jaxctrl.metrics import CLASSES
from jaxctrl.sweeps._layout import Layout
from jaxctrl.sweeps._spec import FLOAT_METRICS, SweepSpec

STORE = "sweep.zarr"
PROGRESS = ".sweep_progress"
UNITS = {
    "rise_time": "s",
    "settling_time": "s",
    "peak_time": "s",
    "overshoot": "%",
    "undershoot": "%",
    "natural_frequency": "rad/s",
}


def _dtype_of(name, scen_mean):
    if name == "stable":
        return np.dtype(bool)
    if name == "classification":
        return np.dtype(np.int8)
    if name == "switches":
        return np.dtype(np.float32 if scen_mean else np.int32)
    return None  # float: the run's float dtype


def _fill(dtype):
    if dtype.kind == "b":
        return False
    if dtype.kind == "i":
        return -1
    return np.nan


def _var_attrs(name):
    a = {}
    if name == "classification":
        a.update(
            flag_values=list(range(len(CLASSES))),
            flag_meanings=" ".join(CLASSES),
            long_name="step-response class (-1: not computed)",
        )
    elif name == "stable":
        a["long_name"] = "stable over the horizon (every scenario, if reduced)"
    elif name == "stable_fraction":
        a["long_name"] = "fraction of scenarios that are stable"
    elif name in FLOAT_METRICS:
        a["long_name"] = name.replace("_", " ") + " (NaN: unstable, masked)"
    if name in UNITS:
        a["units"] = UNITS[name]
    return a


def fingerprint(task, spec: SweepSpec, metric_samples: int, dtype) -> tuple[str, dict]:
    """A hash of everything that determines the data (not how it is computed).

    The experiment's identity (its params tree and the jaxpr of its rollout, see
    :meth:`jaxctrl.Experiment.identity`), not its task file: a hand-built system
    can never resume into a store of another, and two files that build the same loop agree.
    """
    from jaxctrl import __version__

    exp = task.identity(metric_samples)
    exp.pop("name")
    ident = {
        "experiment": exp,
        "sweep": spec.describe(),
        "variables": list(spec.variables),
        "metric_samples": metric_samples,
        "dtype": str(np.dtype(dtype)),
        "jaxctrl": __version__,
    }
    text = json.dumps(ident, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16], ident


PARALLEL_COPY_BYTES = 4 * 2**20  # copies at least this large are split over threads
_POOL = None


def copy_into(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[...] = src``, split along the first long axis over a few threads when large.

    One thread copies a few GB/s, which a chunk's results then wait for (measured: see
    benchmarks/NOTES.md, Sweep design decisions, host copies); numpy releases the GIL while it
    copies, so the slices run in parallel.
    """
    global _POOL
    workers = min(8, (os.cpu_count() or 1) // 2, dst.nbytes // PARALLEL_COPY_BYTES)
    axis = next((i for i, n in enumerate(dst.shape) if n >= 2 * workers), None)
    if workers < 2 or axis is None:
        dst[...] = src
        return
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=8, thread_name_prefix="jaxctrl-copy")
    edges = np.linspace(0, dst.shape[axis], workers + 1).astype(int)
    index = (slice(None),) * axis

    def part(i):
        sl = index + (slice(edges[i], edges[i + 1]),)
        dst[sl] = src[sl]

    list(_POOL.map(part, range(workers)))


class _HostBuffer:
    """A chunk's host array seen by numpy as writable: the owner of the buffer (kept alive here)
    is the sweep's own result, read by nothing else."""

    def __init__(self, a: np.ndarray):
        self._keep = a
        self.__array_interface__ = {**a.__array_interface__, "data": (a.__array_interface__["data"][0], False)}


def _writable(a: np.ndarray) -> np.ndarray:
    """``a`` itself when writable, else a writable view of its buffer (no copy): the zero-copy
    host view of a result that JAX marks read-only. A copy into fresh arrays was a sixth of a
    GPU sweep's time (measured: see benchmarks/NOTES.md, Sweep design decisions, host copies)."""
    return a if a.flags.writeable else np.asarray(_HostBuffer(a))


class _Outputs:
    """Where finished chunks go: numpy arrays in memory, or a Zarr store on disk."""

    def __init__(self, names, dtypes, spec, nr, per_channel=(), out_dir=None):
        self.names, self.dtypes, self.spec, self.nr = names, dtypes, spec, nr
        # Per-channel metrics of a loop with several outputs get a trailing ``channel`` axis.
        self.extra = {n: ((nr,) if nr > 1 and n in per_channel else ()) for n in names}
        self.dir = None if out_dir is None else Path(out_dir)
        self.arrays = None
        self.adopt = False
        self.group = None

    # in memory
    def allocate(self, layout: Layout):
        """The result arrays of an in-memory sweep; a sweep of one chunk adopts that chunk's
        host arrays instead (see :meth:`write`), so nothing is allocated for it."""
        self.adopt = layout.n_chunks == 1
        if self.adopt:
            self.arrays = {}
            return
        self.arrays = {
            n: np.full(self.spec.shape + self.extra[n], _fill(self.dtypes[n]), self.dtypes[n]) for n in self.names
        }

    def write(self, layout: Layout, chunk: int, data: dict):
        sl, _, count = layout.block(chunk)
        bshape = tuple(s.stop - s.start for s in sl)
        for n in self.names:
            block = np.asarray(data[n][:count]).reshape(bshape + self.extra[n]).astype(self.dtypes[n], copy=False)
            if self.group is not None:
                self.group[n][sl] = block
            elif self.adopt:  # the chunk is the whole result: its host arrays are the result arrays
                self.arrays[n] = _writable(block)
            else:
                copy_into(self.arrays[n][sl], block)
        if self.dir is not None:
            marker = self.dir / PROGRESS / f"{chunk:09d}"
            marker.touch()

    # on disk
    @property
    def store(self) -> Path:
        return self.dir / STORE

    def done_chunks(self) -> set[int]:
        p = self.dir / PROGRESS
        if not p.is_dir():
            return set()
        return {int(f.name) for f in p.iterdir() if f.name.isdigit()}

    def read_manifest(self):
        """The manifest of the store in ``out``, or ``None`` if there is no (finished) store."""
        zarr = require("zarr", "a sweep store")

        if not (self.store / "zarr.json").is_file():
            return None
        g = zarr.open_group(str(self.store), mode="r", use_consolidated=False)
        return dict(g.attrs).get("jaxctrl_sweep")

    def create(self, layout: Layout, coords: dict, manifest: dict):
        import warnings

        zarr = require("zarr", "a sweep store")

        shutil.rmtree(self.dir / PROGRESS, ignore_errors=True)
        if self.store.exists():
            shutil.rmtree(self.store)
        self.dir.mkdir(parents=True, exist_ok=True)
        g = zarr.open_group(str(self.store), mode="w", zarr_format=3)
        for n in self.names:
            dt = self.dtypes[n]
            a = g.create_array(
                n,
                shape=self.spec.shape + self.extra[n],
                chunks=tuple(layout.chunk_shape) + self.extra[n],
                dtype=dt,
                fill_value=_fill(dt),
                dimension_names=list(self.spec.dims) + ["channel"] * len(self.extra[n]),
            )
            attrs = _var_attrs(n)
            aux = [name for name, (cdims, _) in coords.items() if list(cdims) != [name]]
            if aux:  # non-dimension coordinates (sampled axes): the CF attribute xarray decodes
                attrs["coordinates"] = " ".join(aux)
            a.attrs.update(attrs)
        for name, (cdims, values) in coords.items():
            values = np.asarray(values)
            c = g.create_array(
                name, shape=values.shape, chunks=values.shape, dtype=values.dtype, dimension_names=list(cdims)
            )
            c[...] = values
        g.attrs.update(manifest_attrs(manifest))
        (self.dir / PROGRESS).mkdir(parents=True, exist_ok=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # consolidated metadata is a Zarr v3 extension
            zarr.consolidate_metadata(str(self.store))

    def open(self):
        zarr = require("zarr", "a sweep store")

        self.group = zarr.open_group(str(self.store), mode="r+", use_consolidated=False)

    def finalize(self, extra_attrs: dict):
        import warnings

        zarr = require("zarr", "a sweep store")

        g = zarr.open_group(str(self.store), mode="r+", use_consolidated=False)
        g.attrs.update(extra_attrs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            zarr.consolidate_metadata(str(self.store))


def manifest_attrs(manifest: dict) -> dict:
    """Dataset attributes: a few flat ones for reading, and the full manifest."""
    return {
        "task": manifest["task"],
        "description": manifest.get("description", ""),
        "metric": manifest["metric"],
        "horizon": manifest["horizon"],
        "dt": manifest["dt"],
        "masking": (
            "float metrics of unstable points are NaN; never-reached times are the horizon; "
            "damping_ratio is clipped to [-100, 100]"
        ),
        "jaxctrl_sweep": manifest,
    }
