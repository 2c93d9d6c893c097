"""Time responses: one rollout's output, reference and input; two rollouts side by side."""

from __future__ import annotations

import numpy as np

from jaxctrl.plot._common import _finish, _plt


def step_response(traj, metrics=None, title="", path=None):
    """Output and reference over time, with the input below; rise/settling marked if given.

    Args:
      traj: a :class:`jaxctrl.Trajectory` (unbatched).
      metrics: optional metrics dict of the same rollout (marks settling time and the 2 % band).
      path: write a PNG there (and close the figure); otherwise return the figure.
    """
    plt = _plt()
    t = np.asarray(traj.t)
    y, r, u = (np.asarray(a) for a in (traj.y, traj.r, traj.u))
    nr = r.shape[1]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True, height_ratios=(2.2, 1))
    for c in range(nr):
        ax1.plot(t, y[:, c], lw=1.8, label="output y" if nr == 1 else f"y[{c}]")
        ax1.plot(t, r[:, c], "--", lw=1.2, color="k", alpha=0.7, label="reference r" if c == 0 else None)
    if not np.array_equal(np.asarray(traj.y_meas), y):
        ax1.plot(t, np.asarray(traj.y_meas)[:, 0], lw=0.6, alpha=0.5, label="measured")
    if metrics is not None:
        yf = np.atleast_1d(np.asarray(metrics["steady_state"]))[0]
        y0 = y[0, 0]
        band = 0.02 * max(abs(yf - y0), 1e-12)
        ax1.axhspan(yf - band, yf + band, color="tab:green", alpha=0.12, label="2 % band")
        ts = float(np.atleast_1d(np.asarray(metrics["settling_time"]))[0])
        if np.isfinite(ts):
            ax1.axvline(ts, color="tab:green", lw=1, ls=":", label=f"settled {ts:.3g} s")
    ax1.set_ylabel("y")
    ax1.grid(alpha=0.3)
    ax1.legend(loc="best", fontsize=8)
    for c in range(u.shape[1]):
        ax2.plot(t, u[:, c], lw=1.2, color="tab:red", label="input u" if c == 0 else None)
    mag = np.abs(u[np.isfinite(u)])
    if mag.size > 20 and mag.max() > 20 * (np.percentile(mag, 99) + 1e-12):
        lo, hi = np.percentile(u, 0.5), np.percentile(u, 99.5)
        pad = 0.15 * (hi - lo + 1e-12)
        ax2.set_ylim(lo - pad, hi + pad)
        ax2.annotate(
            f"peak {u.flat[np.argmax(np.abs(u))]:.3g} (clipped)",
            (0.99, 0.9),
            xycoords="axes fraction",
            ha="right",
            fontsize=8,
            color="tab:red",
        )
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("u")
    ax2.grid(alpha=0.3)
    ax1.set_title(title)
    return _finish(fig, path)


def response_comparison(before, after, labels=("before", "after"), title="", path=None):
    """Output vs reference (top) and input (bottom) of two rollouts, e.g. before and after tuning.

    Args:
      before, after: :class:`jaxctrl.Trajectory` (unbatched) of the same task.
      path: write a PNG there (and close the figure); otherwise return the figure.
    """
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True, height_ratios=(2.2, 1))
    r = np.asarray(before.r)
    nr = r.shape[1]
    shown = min(nr, 4)
    colors = ("tab:gray", "tab:blue")
    for traj, lab, col, ls in zip((before, after), labels, colors, ("-", "-"), strict=True):
        t, y, u = np.asarray(traj.t), np.asarray(traj.y), np.asarray(traj.u)
        for c in range(shown):
            ax1.plot(
                t,
                y[:, c],
                ls,
                color=col,
                lw=1.6 if col == "tab:blue" else 1.2,
                alpha=1.0 if c == 0 else 0.6,
                label=lab if c == 0 else None,
            )
        for c in range(min(u.shape[1], 4)):
            ax2.plot(t, u[:, c], color=col, lw=1.0, alpha=1.0 if c == 0 else 0.6, label=lab if c == 0 else None)
    t = np.asarray(before.t)
    for c in range(shown):
        ax1.plot(t, r[:, c], "--", color="k", lw=1.0, alpha=0.7, label="reference" if c == 0 else None)
    if nr > shown:
        ax1.annotate(f"first {shown} of {nr} channels", (0.99, 0.03), xycoords="axes fraction", ha="right", fontsize=8)
    ax1.set_ylabel("y")
    ax2.set_ylabel("u")
    ax2.set_xlabel("time (s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    u_all = np.concatenate([np.asarray(before.u).ravel(), np.asarray(after.u).ravel()])
    mag = np.abs(u_all[np.isfinite(u_all)])
    if mag.size > 20 and mag.max() > 20 * (np.percentile(mag, 99) + 1e-12):
        lo, hi = np.percentile(u_all, 0.5), np.percentile(u_all, 99.5)
        pad = 0.15 * (hi - lo + 1e-12)
        ax2.set_ylim(lo - pad, hi + pad)
    ax1.set_title(title)
    return _finish(fig, path)
