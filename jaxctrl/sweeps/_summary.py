"""What a finished sweep reports: best point, per-point classes, ``summary.json``."""

from __future__ import annotations

import math

import jax
import numpy as np

from jaxctrl.metrics import CLASSES, OSCILLATING
from jaxctrl.sweeps._spec import FLOAT_METRICS


def _versions(packages=("jaxctrl", "jax", "jaxlib", "numpy", "xarray", "zarr", "scipy")) -> dict:
    """Python's version and each installed package's (``None`` where it is not installed)."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in packages:
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def _device_info(devices) -> dict:
    d = devices[0]
    return {
        "platform": d.platform,
        "kind": getattr(d, "device_kind", str(d)),
        "local_devices": len(devices),
        "process_count": jax.process_count(),
        "global_devices": jax.device_count(),
    }


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def best_point(ds, metric: str | None = None) -> dict | None:
    """The stable point with the lowest ``metric`` (default the sweep's): coordinates and value.

    Oscillating points (a sustained oscillation counts as stable) are passed over unless no
    other point is stable. Per-channel metrics are summed over channels.
    """
    metric = metric or ds.attrs.get("metric", "ise")
    if metric not in ds:
        return None
    v = np.asarray(ds[metric].values, np.float64)
    st = np.asarray(ds["stable"].values)
    cls = point_classes(ds)
    if v.ndim > st.ndim:  # per-channel metric: sum over channels
        v = v.sum(axis=tuple(range(st.ndim, v.ndim)))
    ok = st & np.isfinite(v)
    if np.any(ok & (cls != OSCILLATING)):
        ok &= cls != OSCILLATING
    if not ok.any():
        return None
    v = np.where(ok, v, np.inf)
    idx = np.unravel_index(int(np.argmin(v)), v.shape)
    dims = ds["stable"].dims
    point = {}
    names = [d for d in dims if d in ds.coords] + [c for c in ds.coords if c not in dims]
    for name in names:
        coord = ds.coords[name]
        if all(d in dims for d in coord.dims):
            sel = tuple(idx[dims.index(d)] for d in coord.dims)
            point[name] = np.asarray(coord.values)[sel].item()
    c = int(cls[idx])
    return {
        "coords": point,
        "index": [int(i) for i in idx],
        "metric": metric,
        "value": float(v[idx]),
        "classification": CLASSES[c] if 0 <= c < len(CLASSES) else None,
    }


def point_classes(ds) -> np.ndarray:
    """Class of every point; with several output channels the worst (largest code) channel's."""
    cls = np.asarray(ds["classification"].values)
    extra = cls.ndim - np.ndim(ds["stable"].values)
    return cls.max(axis=tuple(range(cls.ndim - extra, cls.ndim))) if extra else cls


def summarize(ds, run: dict) -> dict:
    """What ``summary.json`` holds: axes, counts per class, best point, timing, device, versions."""
    man = ds.attrs["jaxctrl_sweep"]
    cls = point_classes(ds)
    counts = {c: int(np.sum(cls == i)) for i, c in enumerate(CLASSES)}
    not_done = int(np.sum(cls < 0))
    st = np.asarray(ds["stable"].values)
    nonfinite = 0
    for n in ds.data_vars:
        if n in FLOAT_METRICS:
            v = np.asarray(ds[n].values)
            mask = st if v.ndim == st.ndim else st[..., None]
            nonfinite += int(np.sum(~np.isfinite(v) & np.broadcast_to(mask, v.shape)))
    out = {
        "task": man["task"],
        "task_path": man.get("task_path"),
        "fingerprint": man["fingerprint"],
        "axes": man["axes"],
        "dims": man["dims"],
        "shape": man["shape"],
        "n_points": man["n_points"],
        "scenarios_per_point": man["n_scenarios"],
        "steps": man["steps"],
        "dt": man["dt"],
        "metric_samples": man["metric_samples"],
        "counts": counts,
        "stable": int(np.sum(st)),
        "unstable": counts["unstable"],
        "not_computed": not_done,
        "masked_values_of_stable_points": nonfinite,
        "best": best_point(ds, man["metric"]),
        "wall_time_s": run["wall_s"],
        "run_time_s": run["run_s"],
        "compile_time_s": run["compile_s"],
        "points_per_s": run["points_per_s"],
        "point_steps_per_s": run["point_steps_per_s"],
        "points_computed": run["points_computed"],
        "chunks": {"total": run["n_chunks"], "computed": run["chunks_computed"], "skipped": run["chunks_skipped"]},
        "chunking": run["chunking"],
        "complete": run.get("complete", True),
        "device": run["device"],
        "versions": _versions(),
    }
    return jsonable(out)


def jsonable(x):
    """Plain JSON types; non-finite floats become ``None``."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return _finite_or_none(x)
    if x is None or isinstance(x, str):
        return x
    return str(x)
