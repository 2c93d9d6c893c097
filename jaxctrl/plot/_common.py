"""What every figure module shares: the matplotlib loader (Agg) and save-or-return."""

from __future__ import annotations


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    """Write ``fig`` to ``path`` as a PNG (closing it) and return the path; without a path,
    return the figure."""
    if path is None:
        return fig
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def _finish(fig, path):
    """Lay the figure out, then :func:`_save` it."""
    fig.tight_layout()
    return _save(fig, path)
