"""Stability maps of sweeps (matplotlib, imported only when a figure is drawn).

:func:`stability_map` draws any sweep dataset from :func:`jaxctrl.sweep`:

* two axes: the classification of every cell in its colour (legend with counts), contours of a
  metric over the stable cells, axes scaled as swept (log where log), the analytic
  Routh-Hurwitz boundary of LTI loops (:mod:`jaxctrl.sweeps._boundary`) and the best point;
* one axis: the metric against the axis with the stable bands shaded and a class strip;
* more: a facet grid over a third axis (others at their middle value), or the slice given by
  ``at`` (``{"plant.delay": 0.5}``, nearest swept value);
* sampled axes: a scatter plot of the samples, coloured by class.

Masked values (NaN: unstable points) are left out of contours, lines and colour scales.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxctrl.metrics import CLASSES
from jaxctrl.plot._common import _plt, _save

COLORS = {
    "overdamped": "#4c72b0",
    "critically_damped": "#55a868",
    "underdamped": "#dd8452",
    "oscillating": "#8172b3",
    "unstable": "#c44e52",
}
NOT_COMPUTED = "#ffffff"


def _manifest(ds) -> dict:
    return ds.attrs.get("jaxctrl_sweep", {})


def _axis_info(ds) -> dict:
    """``{coordinate name: axis description}`` from the dataset manifest."""
    return {a["name"]: a for a in _manifest(ds).get("axes", [])}


def _scale(ds, name) -> str:
    return _axis_info(ds).get(name, {}).get("scale", "lin")


def _edges(v: np.ndarray, scale: str) -> np.ndarray:
    v = np.asarray(v, np.float64)
    if v.size == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if scale == "log" else np.array([v[0] - 0.5, v[0] + 0.5])
    t = np.log(v) if scale == "log" else v
    mid = 0.5 * (t[1:] + t[:-1])
    e = np.concatenate([[t[0] - (mid[0] - t[0])], mid, [t[-1] + (t[-1] - mid[-1])]])
    return np.exp(e) if scale == "log" else e


def _fine(v: np.ndarray, scale: str, n: int) -> np.ndarray:
    lo, hi = float(np.min(v)), float(np.max(v))
    return np.geomspace(lo, hi, n) if scale == "log" else np.linspace(lo, hi, n)


def load_task(ds):
    """Rebuild the swept task from the manifest (for analytic boundaries), or ``None``."""
    from jaxctrl import tasks

    man = _manifest(ds)
    if "config" not in man:
        return None
    path = man.get("task_path")
    path = Path(path) if path and Path(path).is_file() else None
    try:
        return tasks.build(man["config"], man.get("task", "task"), path)
    except (tasks.TaskError, ValueError, ImportError, FileNotFoundError):
        return None


def _axes_objects(ds, names):
    from jaxctrl.sweeps._spec import Axis

    info = _axis_info(ds)
    out = []
    for n in names:
        a = info[n]
        out.append(Axis(a["path"], a.get("index"), a["kind"], None, scale=a.get("scale", "lin")))
    return out


def _boundary(ax, ds, task, vals, gx, gy, notes):
    """Draw the analytic stability boundary on the ``(gx, gy)`` grid, or note why there is none."""
    st, label = analytic_stable(ds, task, vals)
    if st is None:
        notes.append(f"no analytic boundary: {label}")
        return
    st = st.reshape(gx.shape).astype(float)
    if 0 < st.mean() < 1:
        ax.contour(gx, gy, st, levels=[0.5], colors="k", linewidths=2.0, linestyles="--")
    ax.plot([], [], "k--", lw=2.0, label=label)


def analytic_stable(ds, task, values: dict) -> tuple[np.ndarray | None, str]:
    """Routh-Hurwitz stability at ``values`` (``{axis name: (B,) array}``) and a label / reason."""
    from jaxctrl.sweeps._boundary import not_applicable, task_stable

    if task is None:
        return None, "task not rebuildable"
    why = not_applicable(task)
    if why is not None:
        return None, why
    axes = _axes_objects(ds, list(values))
    st = task_stable(task, values, axes)
    if st is None:
        return None, "dead time: no rational characteristic polynomial"
    sampled = task.control_period is not None and round(task.control_period / task.dt) > 1
    label = f"Routh-Hurwitz boundary (sampled, h = {task.control_period:g} s)" if sampled else "Routh-Hurwitz boundary"
    return st, label


def _slice(ds, x, y, at: dict):
    """Select ``at`` (nearest) and the middle of every other dimension except x, y, channel."""
    sel, notes = {}, []
    for d in ds["stable"].dims:
        if d in (x, y, "channel"):
            continue
        if d in at:
            c = np.asarray(ds[d].values)
            i = int(np.argmin(np.abs(c - float(at[d]))))
        else:
            i = ds.sizes[d] // 2
        sel[d] = i
        notes.append(f"{d} = {np.asarray(ds[d].values)[i]:.4g}")
    return ds.isel(sel), notes, {d: float(np.asarray(ds[d].values)[i]) for d, i in sel.items()}


def _classes(ds):
    """Per-point class (the worst channel's for loops with several outputs)."""
    c = ds["classification"]
    return c.max("channel") if "channel" in c.dims else c


def _metric_values(ds, metric):
    if metric not in ds:
        return None
    v = ds[metric]
    if "channel" in v.dims:
        v = v.isel(channel=0)
    st = ds["stable"].values
    a = np.asarray(v.values, np.float64)
    return np.where(st & np.isfinite(a), a, np.nan)


def _legend_handles(cls_values):
    import matplotlib.patches as mpatches

    handles = []
    for i, c in enumerate(CLASSES):
        n = int(np.sum(cls_values == i))
        handles.append(mpatches.Patch(color=COLORS[c], label=f"{c.replace('_', ' ')} ({n})"))
    if np.any(cls_values < 0):
        handles.append(mpatches.Patch(facecolor=NOT_COMPUTED, edgecolor="0.5", label="not computed"))
    return handles


def _cmap():
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cmap = ListedColormap([NOT_COMPUTED] + [COLORS[c] for c in CLASSES])
    norm = BoundaryNorm(np.arange(-1.5, len(CLASSES)), cmap.N)
    return cmap, norm


def _levels(v):
    """Contour levels over the better part of the stable values (the worst 10 % crowd boundaries)."""
    f = v[np.isfinite(v)]
    if f.size < 4:
        return None, False
    lo, hi = float(f.min()), float(np.percentile(f, 90))
    if not hi > lo:
        return None, False
    if lo > 0 and hi / lo > 10:
        lv = np.geomspace(lo, hi, 7)[1:]
        log = True
    else:
        lv = np.linspace(lo, hi, 7)[1:]
        log = False
    lv = np.unique(np.array([float(f"{x:.2g}") for x in lv]))
    return (lv if lv.size else None), log


def _draw_2d(ax, ds, x, y, metric, task, fixed: dict, boundary=True, legend=True):
    xs, ys = np.asarray(ds[x].values, np.float64), np.asarray(ds[y].values, np.float64)
    sx, sy = _scale(ds, x), _scale(ds, y)
    cls = _classes(ds).transpose(y, x).values.astype(int)
    cmap, norm = _cmap()
    ax.pcolormesh(_edges(xs, sx), _edges(ys, sy), cls, cmap=cmap, norm=norm, shading="flat")
    mv = _metric_values(ds.transpose(y, x, ...), metric)
    if mv is not None:
        levels, _ = _levels(mv)
        if levels is not None:
            # Contours of very fine grids follow cell-to-cell noise: draw them on at most ~200 x 200.
            sy_, sx_ = max(1, mv.shape[0] // 200), max(1, mv.shape[1] // 200)
            cs = ax.contour(
                xs[::sx_], ys[::sy_], mv[::sy_, ::sx_], levels=levels, colors="k", linewidths=0.7, alpha=0.75
            )
            ax.clabel(cs, fmt="%.3g", fontsize=7, inline=False)
    notes = []
    if boundary:
        fx, fy = _fine(xs, sx, 241), _fine(ys, sy, 241)
        gx, gy = np.meshgrid(fx, fy)
        vals = {x: gx.ravel(), y: gy.ravel()}
        for k, v in fixed.items():
            if k in _axis_info(ds):
                vals[k] = np.full(gx.size, v)
        _boundary(ax, ds, task, vals, gx, gy, notes)
    from jaxctrl.sweeps import best_point

    best = best_point(ds, metric)
    if best is not None:
        bx, by = best["coords"].get(x), best["coords"].get(y)
        if bx is not None and by is not None:
            ax.plot(
                [bx],
                [by],
                marker="*",
                ms=16,
                color="gold",
                mec="k",
                mew=1.0,
                ls="none",
                label=f"best {metric} = {best['value']:.3g}",
            )
    ax.set_xscale("log" if sx == "log" else "linear")
    ax.set_yscale("log" if sy == "log" else "linear")
    ax.set_xlim(_edges(xs, sx)[[0, -1]])
    ax.set_ylim(_edges(ys, sy)[[0, -1]])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    return cls, notes


def _draw_1d(fig, ds, x, metric, task, fixed, title):
    plt = _plt()
    xs = np.asarray(ds[x].values, np.float64)
    sx = _scale(ds, x)
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=(3, 0.8))
    st = np.asarray(ds["stable"].values, bool)
    ed = _edges(xs, sx)
    # Stable bands: contiguous runs of stable points, edges halfway to the neighbours.
    first = True
    i = 0
    while i < len(st):
        if st[i]:
            j = i
            while j + 1 < len(st) and st[j + 1]:
                j += 1
            ax1.axvspan(
                ed[i],
                ed[j + 1],
                color=COLORS["critically_damped"],
                alpha=0.15,
                lw=0,
                label="stable (simulated)" if first else None,
            )
            first = False
            i = j + 1
        else:
            i += 1
    mv = _metric_values(ds, metric)
    if mv is not None:
        ax1.plot(xs, mv, "-o", ms=2.5, lw=1.2, color="k", label=metric)
        f = mv[np.isfinite(mv)]
        if f.size and f.min() > 0 and f.max() / f.min() > 30:
            ax1.set_yscale("log")
    ax1.set_ylabel(f"{metric} (stable points)")
    cls = np.asarray(_classes(ds).values, int)
    cmap, norm = _cmap()
    ax2.pcolormesh(ed, [0, 1], cls[None, :], cmap=cmap, norm=norm, shading="flat")
    ax2.set_yticks([0.5], ["class"])
    fine = _fine(xs, sx, 4001)
    vals = {x: fine, **{k: np.full(fine.size, v) for k, v in fixed.items() if k in _axis_info(ds)}}
    rh, label = analytic_stable(ds, task, vals)
    if rh is not None:
        edges = np.nonzero(np.diff(rh.astype(int)))[0]
        for n, e in enumerate(edges):
            xb = np.sqrt(fine[e] * fine[e + 1]) if sx == "log" else 0.5 * (fine[e] + fine[e + 1])
            for a in (ax1, ax2):
                a.axvline(xb, color="k", ls="--", lw=1.5, label=label if (a is ax1 and n == 0) else None)
        if not len(edges):
            ax1.plot([], [], "k--", label=f"{label}: {'stable' if rh.all() else 'unstable'} throughout")
    else:
        title += f"\nno analytic boundary: {label}"
    from jaxctrl.sweeps import best_point

    best = best_point(ds, metric)
    if best is not None and x in best["coords"]:
        ax1.plot(
            [best["coords"][x]],
            [best["value"]],
            marker="*",
            ms=15,
            color="gold",
            mec="k",
            ls="none",
            label=f"best {metric} = {best['value']:.3g}",
        )
    ax2.set_xscale("log" if sx == "log" else "linear")
    ax2.set_xlim(ed[0], ed[-1])
    ax2.set_xlabel(x)
    ax1.grid(alpha=0.3)
    h1, _ = ax1.get_legend_handles_labels()
    ax1.legend(handles=h1 + _legend_handles(cls), fontsize=7, loc="best", ncol=2)
    ax1.set_title(title, fontsize=10)
    fig.tight_layout()
    del plt


def stability_map(ds, x=None, y=None, at=None, metric=None, path=None, task=None, title=None, facets=6):
    """Draw a sweep's stability map (see the module docstring).

    Args:
      ds: a dataset from :func:`jaxctrl.sweep` (or ``xarray.open_zarr(DIR/sweep.zarr)``).
      x, y: coordinate names of the plotted axes (default the first two dimensions).
      at: ``{name: value}`` fixing other axes (nearest swept value); dimensions left free
        become facets (the first one) or sit at their middle value.
      metric: the contoured metric and the best-point criterion (default the sweep's).
      path: write a PNG there and return the path; otherwise return the figure.
      task: the swept task, for the analytic boundary (default rebuilt from the manifest).
      facets: most facets drawn along a free third axis.
    """
    plt = _plt()
    at = dict(at or {})
    man = _manifest(ds)
    metric = metric or man.get("metric", "ise")
    task = load_task(ds) if task is None else task
    dims = [d for d in ds["stable"].dims if d != "channel"]
    for name in [x, y, *at]:
        if name is not None and name not in ds.coords:
            raise ValueError(f"stability_map: {name!r} is not an axis of this sweep; axes: {', '.join(ds.coords)}")
    title = title or man.get("task", "sweep")
    if "sample" in dims:
        fig = _scatter(plt, ds, x, y, metric, task, title)
    elif len(dims) == 1 or (x is not None and y is None and len([d for d in dims if d not in at]) == 1):
        x = x or dims[0]
        sub, notes, fixed = _slice(ds, x, None, at)
        fig = plt.figure(figsize=(8, 5.5))
        _draw_1d(fig, sub, x, metric, task, fixed, title + ("\n" + ", ".join(notes) if notes else ""))
    else:
        free = [d for d in dims if d not in at]
        x = x or free[0]
        y = y or next(d for d in free if d != x)
        rest = [d for d in free if d not in (x, y)]
        if rest:
            fdim = rest[0]
            vals = np.asarray(ds[fdim].values)
            idx = np.unique(np.linspace(0, len(vals) - 1, min(facets, len(vals))).round().astype(int))
            ncol = min(3, len(idx))
            nrow = -(-len(idx) // ncol)
            fig, axs = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 4.4 * nrow + 0.8), squeeze=False)
            cls_all = []
            notes = []
            for k, i in enumerate(idx):
                ax = axs.flat[k]
                sub, n2, fixed = _slice(ds, x, y, {**at, fdim: vals[i]})
                cls, nb = _draw_2d(ax, sub, x, y, metric, task, fixed)
                cls_all.append(cls.ravel())
                notes = nb or notes
                ax.set_title(", ".join(n2), fontsize=9)
            for ax in axs.flat[len(idx) :]:
                ax.axis("off")
            h, _ = axs.flat[0].get_legend_handles_labels()
            fig.legend(
                handles=_legend_handles(np.concatenate(cls_all)) + h[:1],
                loc="lower center",
                ncol=4,
                fontsize=8,
                frameon=False,
            )
            fig.suptitle(
                title + (f"\ncontours: {metric}" if metric in ds else "") + ("\n" + notes[0] if notes else ""),
                fontsize=10,
            )
            fig.tight_layout(rect=(0, 0.06, 1, 1))
        else:
            sub, n2, fixed = _slice(ds, x, y, at)
            fig, ax = plt.subplots(figsize=(10, 6.4))
            cls, notes = _draw_2d(ax, sub, x, y, metric, task, fixed)
            h, _ = ax.get_legend_handles_labels()
            ax.legend(handles=_legend_handles(cls) + h, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
            sub_t = ", ".join(n2 + ([f"contours: {metric}"] if metric in ds else []) + notes)
            ax.set_title(title + ("\n" + sub_t if sub_t else ""), fontsize=10)
            fig.tight_layout()
    return _save(fig, path)


def _scatter(plt, ds, x, y, metric, task, title):
    info = _axis_info(ds)
    sampled = [n for n, a in info.items() if a.get("sampled")]
    x = x or sampled[0]
    y = y or (sampled[1] if len(sampled) > 1 else None)
    fig, ax = plt.subplots(figsize=(8, 6.4))
    cls = np.asarray(_classes(ds).values, int)
    while cls.ndim > 1:  # grid axes beside the samples: show the middle of each
        cls = cls[cls.shape[0] // 2]
    xs = np.asarray(ds[x].values)
    ys = np.asarray(ds[y].values) if y else np.zeros_like(xs)
    colors = np.array([COLORS[CLASSES[c]] if c >= 0 else NOT_COMPUTED for c in cls])
    ax.scatter(xs, ys, c=colors, s=float(np.clip(40000 / max(len(xs), 1), 4, 40)), lw=0)
    from jaxctrl.sweeps import best_point

    best = best_point(ds, metric) if cls.ndim == 1 and np.ndim(ds["stable"].values) == 1 else None
    if best is not None and x in best["coords"]:
        ax.plot(
            [best["coords"][x]],
            [best["coords"].get(y, 0.0)],
            marker="*",
            ms=16,
            color="gold",
            mec="k",
            ls="none",
            label=f"best {metric} = {best['value']:.3g}",
        )
    ax.set_xscale("log" if info[x].get("scale") == "log" else "linear")
    if y:
        ax.set_yscale("log" if info[y].get("scale") == "log" else "linear")
        ax.set_ylabel(y)
    ax.set_xlabel(x)
    notes = []
    if y and len(sampled) == 2:
        fx, fy = _fine(xs, info[x].get("scale"), 201), _fine(ys, info[y].get("scale"), 201)
        gx, gy = np.meshgrid(fx, fy)
        _boundary(ax, ds, task, {x: gx.ravel(), y: gy.ravel()}, gx, gy, notes)
    h, _ = ax.get_legend_handles_labels()
    ax.legend(handles=_legend_handles(cls) + h, fontsize=8, loc="best")
    ax.set_title(title + f"\n{len(xs)} samples" + ("; " + notes[0] if notes else ""), fontsize=10)
    fig.tight_layout()
    return fig
