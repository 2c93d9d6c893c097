"""Benchmarks: closed-loop throughput against the batch size (``jaxctrl bench --plot``)."""

from __future__ import annotations

from jaxctrl.plot._common import _finish, _plt

_LABELS = {
    "bare": "bare lax.scan (the ceiling)",
    "rollout": "jc.rollout under vmap",
    "sweep_all": "jaxctrl.sweep, default (every metric)",
    "sweep_three": "jaxctrl.sweep, stable / class / ISE",
}


def throughput(scaling: dict, peers: dict | None = None, title: str = "", path=None):
    """Point-steps/s against the batch (log-log), one line per row, peers as horizontal lines.

    Args:
      scaling: :func:`jaxctrl.bench.sweep.throughput_vs_batch`'s result.
      peers: ``{label: point-steps/s}`` drawn flat (a peer's throughput hardly depends on the
        batch once it is vectorised, and a Python loop's not at all).
      path: write a PNG there (and close the figure); otherwise return the figure.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    b = scaling["batches"]
    for key, ys in scaling["rows"].items():
        pts = [(x, y) for x, y in zip(b, ys, strict=True) if y]
        if pts:
            ax.plot(*zip(*pts, strict=True), "o-", label=_LABELS.get(key, key))
    for i, (label, v) in enumerate((peers or {}).items()):
        if v:
            ax.axhline(v, ls="--", lw=1, color=f"C{3 + i}", label=label)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("batch (closed loops in one vmap)")
    ax.set_ylabel("closed-loop point-steps / s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "PID + mass-spring-damper, 1000 RK4 steps")
    return _finish(fig, path)
