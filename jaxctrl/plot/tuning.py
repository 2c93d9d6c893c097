"""Tuning runs: loss and gradient norm per iteration of every start."""

from __future__ import annotations

import numpy as np

from jaxctrl.plot._common import _finish, _plt


def tuning_curves(history, best=0, title="", path=None):
    """Loss (top) and gradient norm (bottom) per iteration of every start of a tuning run.

    Args:
      history: ``TuneResult.history`` (``loss``, ``grad_norm``, ``accepted``: ``(starts, steps)``).
      best: index of the best start (drawn on top, in colour).
      path: write a PNG there (and close the figure); otherwise return the figure.
    """
    plt = _plt()
    loss = np.asarray(history["loss"], float)
    gn = np.asarray(history["grad_norm"], float)
    acc = np.asarray(history["accepted"], bool)
    n, steps = loss.shape
    it = np.arange(steps)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True, height_ratios=(2.2, 1))
    fin = loss[np.isfinite(loss)]
    # Log scale where the loss spans a decade or more (an unstable start falling by 1e9).
    positive = fin.size > 0 and np.all(fin > 0) and fin.max() > 10 * fin.min()
    alpha = max(0.05, min(0.5, 8.0 / n))
    for i in range(n):
        if i != best:
            ax1.plot(it, loss[i], color="0.5", lw=0.7, alpha=alpha)
            ax2.plot(it, gn[i], color="0.5", lw=0.7, alpha=alpha)
    ax1.plot(it, loss[best], color="tab:blue", lw=1.8, label=f"best start ({best})")
    ax1.plot(
        it,
        np.fmin.accumulate(np.where(acc[best], loss[best], np.inf)),
        "--",
        color="tab:blue",
        lw=1,
        label="best so far",
    )
    rej = ~acc[best]
    if rej.any():
        ax1.plot(it[rej], loss[best][rej], "x", color="tab:red", ms=5, label="rejected step")
    if n > 1:
        ax1.plot([], [], color="0.5", lw=0.7, label=f"other starts ({n - 1})")
    if positive:
        ax1.set_yscale("log")
    gfin = gn[np.isfinite(gn)]
    if gfin.size and np.all(gfin > 0) and gfin.max() > 10 * gfin.min():
        ax2.set_yscale("log")
    ax2.plot(it, gn[best], color="tab:orange", lw=1.4)
    ax1.set_ylabel("loss")
    ax2.set_ylabel("gradient norm")
    ax2.set_xlabel("iteration")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    ax1.set_title(title)
    return _finish(fig, path)
