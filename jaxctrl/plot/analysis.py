"""Figures of the linear analysis: root locus, Bode, Nyquist, phase portraits (matplotlib, Agg).

Every function takes ``path``: given, the PNG is written there and the path returned; otherwise
the figure is returned. Matplotlib is imported inside the functions; the poles, responses,
margins, equilibria and trajectories come from :mod:`jaxctrl.analysis`.
"""

from __future__ import annotations

import math

import numpy as np

from jaxctrl import analysis as A
from jaxctrl.plot._common import _finish, _plt


def _fmt(x):
    return "inf" if x is None or (isinstance(x, float) and math.isinf(x)) else f"{x:.3g}"


def root_locus(
    loop: A.Loop, path=None, *, vary: str = "loop", gains=None, title: str = "", pade_order: int = A.PADE_ORDER
):
    """Closed-loop poles as one gain varies, the nominal poles and the critical gain marked.

    ``vary``: ``"loop"`` scales the whole controller (``g C(s)``, nominal ``g = 1``) or one of
    ``"kp"``, ``"ki"``, ``"kd"``. ``gains`` defaults to a log grid from 1e-3 to 1e3 times the
    nominal (or the critical gain if that is larger). With dead time the poles are of the Pade
    approximant (stated in the title).
    """
    plt = _plt()
    nominal = 1.0 if vary == "loop" else float(getattr(loop.pid, vary))
    ref = nominal if nominal > 0 else 1.0
    bounds = A.stability_boundaries(loop, vary, pade_order, (ref * 1e-6, ref * 1e6))
    if gains is None:
        top = max([ref] + [g for g, _ in bounds]) * 1e2
        gains = np.geomspace(ref * 1e-4, top, 600)
    gains = np.asarray(gains, float)
    P = A.root_locus(loop, gains, vary, pade_order)
    ol_poles, ol_zeros = A.locus_ends(loop, vary, pade_order)
    nominal_poles = A.poles_at(loop, nominal, vary, pade_order)

    fig, ax = plt.subplots(figsize=(7.0, 5.6))
    lg = np.log10(gains)
    for j in range(P.shape[1]):
        ax.plot(P[:, j].real, P[:, j].imag, color="0.55", lw=0.8, zorder=1)
        sc = ax.scatter(P[:, j].real, P[:, j].imag, c=lg, cmap="viridis", s=4, zorder=2)
    cb = fig.colorbar(sc, ax=ax)
    cb.set_label(f"log10 {vary if vary != 'loop' else 'loop gain multiplier'}")
    ax.scatter(ol_poles.real, ol_poles.imag, marker="x", s=70, color="k", zorder=4, label=f"poles at {vary} = 0")
    if ol_zeros.size:
        ax.scatter(
            ol_zeros.real,
            ol_zeros.imag,
            marker="o",
            s=60,
            facecolors="none",
            edgecolors="k",
            zorder=4,
            label="zeros (end points)",
        )
    ax.scatter(
        nominal_poles.real,
        nominal_poles.imag,
        marker="s",
        s=45,
        color="tab:blue",
        zorder=5,
        label=f"nominal ({vary} = {nominal:.4g})",
    )
    crossing = []
    for g, kind in bounds:
        on = A.axis_poles(loop, g, vary, pade_order)
        crossing.append(on)
        word = "critical" if kind == "lost" else "stabilising"
        ax.scatter(
            on.real,
            on.imag,
            marker="*",
            s=170,
            color="tab:red" if kind == "lost" else "tab:orange",
            zorder=6,
            label=f"{word} {vary} = {g:.4g}"
            + (f" ({g:.3g} x nominal)" if vary == "loop" else "")
            + f": stability {kind}",
        )
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.5, alpha=0.5)
    finite = np.concatenate([P[np.isfinite(P)], nominal_poles, ol_poles])
    # Frame the interesting region: the nominal poles and the axis crossing, not far-off branches.
    core = np.concatenate([nominal_poles, ol_poles, ol_zeros])
    span = max(np.max(np.abs(core)) if core.size else 1.0, 1e-6) * 1.6
    for on in crossing:
        if on.size:
            span = max(span, 1.6 * np.max(np.abs(on)))
    span = min(span, np.max(np.abs(finite)) * 1.1) if finite.size else span
    ax.set_xlim(-span, 0.5 * span)
    ax.set_ylim(-span, span)
    ax.set_xlabel("Re s (1/s)")
    ax.set_ylabel("Im s (rad/s)")
    delay = f", dead time {loop.delay:g} s as Pade [{pade_order}/{pade_order}]" if loop.delay > 0 else ""
    ax.set_title((title + "\n" if title else "") + f"root locus over {vary}{delay}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    return _finish(fig, path)


def bode(loop: A.Loop, path=None, *, title: str = ""):
    """Magnitude (absolute, log axis) and phase (deg) of ``L(jw)`` with the margins marked."""
    plt = _plt()
    m = A.margins(loop)
    marks = [f for f in (m.phase_crossover_frequency, m.gain_crossover_frequency) if math.isfinite(f)]
    w = A.frequency_grid(loop, 3000, extra=marks)
    lo = max(w[0], (min(marks) if marks else 1.0) * 1e-3)
    hi = min(w[-1], (max(marks) if marks else 1.0) * 1e3)
    w = w[(w >= lo) & (w <= hi)]
    L = A.frequency_response(loop, w)
    mag = np.abs(L)
    phase = A.unwrapped_phase(L, w, m.phase_crossover_frequency)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    a1.loglog(w, mag, lw=1.6)
    a1.axhline(1.0, color="k", lw=0.8, ls="--")
    a2.semilogx(w, phase, lw=1.6)
    a2.axhline(-180.0, color="k", lw=0.8, ls="--")
    if math.isfinite(m.gain_crossover_frequency):
        wc = m.gain_crossover_frequency
        ph = np.interp(wc, w, phase)
        for ax in (a1, a2):
            ax.axvline(wc, color="tab:green", lw=1, ls=":")
        a2.annotate(
            "", xy=(wc, ph), xytext=(wc, ph - m.phase_margin), arrowprops={"arrowstyle": "<->", "color": "tab:green"}
        )
        a2.text(
            wc,
            ph - 0.5 * m.phase_margin,
            f"  PM = {m.phase_margin:.3g} deg\n  at {wc:.3g} rad/s",
            color="tab:green",
            fontsize=8,
            va="center",
        )
    if math.isfinite(m.phase_crossover_frequency):
        wp = m.phase_crossover_frequency
        g = 1.0 / m.gain_margin
        for ax in (a1, a2):
            ax.axvline(wp, color="tab:red", lw=1, ls=":")
        a1.annotate("", xy=(wp, g), xytext=(wp, 1.0), arrowprops={"arrowstyle": "<->", "color": "tab:red"})
        a1.text(
            wp,
            math.sqrt(g),
            f"  GM = {m.gain_margin:.3g} (x)\n  at {wp:.3g} rad/s",
            color="tab:red",
            fontsize=8,
            va="center",
        )
    a1.set_ylabel("|L(jw)|")
    a2.set_ylabel("phase L(jw) (deg)")
    a2.set_xlabel("w (rad/s)")
    pmin, pmax = np.min(phase), np.max(phase)
    a2.set_ylim(max(pmin, -720.0) - 20, pmax + 20)
    a2.set_yticks(
        np.arange(-720, 181, 90)[
            (np.arange(-720, 181, 90) >= max(pmin, -720) - 20) & (np.arange(-720, 181, 90) <= pmax + 20)
        ]
    )
    for ax in (a1, a2):
        ax.grid(alpha=0.3, which="both")
    delay = f", dead time {loop.delay:g} s (exact)" if loop.delay > 0 else ""
    a1.set_title(
        (title + "\n" if title else "") + f"Bode plot of L(s) = C(s) G(s){delay}; Ms = {_fmt(m.ms)}", fontsize=10
    )
    return _finish(fig, path)


def nyquist(loop: A.Loop, path=None, *, title: str = ""):
    """``L(jw)`` for ``w > 0`` (solid) and its mirror (dashed), the -1 point, the unit circle,
    the phase-crossover point (gain margin) and the Ms circle (radius ``1 / Ms`` about -1)."""
    plt = _plt()
    m = A.margins(loop)
    marks = [f for f in (m.phase_crossover_frequency, m.gain_crossover_frequency, m.ms_frequency) if math.isfinite(f)]
    w = A.frequency_grid(loop, 4000, extra=marks)
    L = A.frequency_response(loop, w)
    fig, ax = plt.subplots(figsize=(6.6, 6.2))
    # Window: around -1, the crossings and the bulk of the curve (integrators run off to infinity).
    fin = np.abs(L[np.isfinite(L)])
    if fin.size and np.max(fin) <= 20.0:
        R = max(1.6, 1.1 * float(np.max(fin)))
    else:
        R = 2.5
        if math.isfinite(m.gain_margin) and m.gain_margin > 0:
            R = min(max(R, 1.5 / m.gain_margin), 20.0)
    Lc = np.where(np.abs(L) <= 3 * R, L, np.nan)
    ax.plot(Lc.real, Lc.imag, lw=1.6, color="tab:blue", label="L(jw), w > 0")
    ax.plot(Lc.real, -Lc.imag, lw=1.0, ls="--", color="tab:blue", alpha=0.6, label="w < 0")
    # Direction arrow at the gain crossover (or mid curve).
    k = np.searchsorted(w, m.gain_crossover_frequency) if math.isfinite(m.gain_crossover_frequency) else len(w) // 2
    k = int(np.clip(k, 1, len(w) - 2))
    if np.all(np.isfinite(Lc[k - 1 : k + 2])):
        ax.annotate(
            "",
            xy=(Lc[k + 1].real, Lc[k + 1].imag),
            xytext=(Lc[k - 1].real, Lc[k - 1].imag),
            arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.5},
        )
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.6", lw=0.8, label="unit circle")
    if math.isfinite(m.ms) and m.ms > 0:
        rr = 1.0 / m.ms
        ax.plot(
            -1 + rr * np.cos(th),
            rr * np.sin(th),
            color="tab:purple",
            lw=1.0,
            ls="-.",
            label=f"1/Ms = {rr:.3g} (Ms = {m.ms:.3g})",
        )
    ax.plot([-1], [0], "r+", ms=14, mew=2, label="-1")
    if math.isfinite(m.phase_crossover_frequency):
        x = -1.0 / m.gain_margin
        ax.plot(
            [x],
            [0],
            "o",
            color="tab:red",
            ms=6,
            label=f"GM = {m.gain_margin:.3g} at {m.phase_crossover_frequency:.3g} rad/s",
        )
    if math.isfinite(m.gain_crossover_frequency):
        Lg = A.frequency_response(loop, np.array([m.gain_crossover_frequency]))[0]
        ax.plot(
            [Lg.real],
            [Lg.imag],
            "o",
            color="tab:green",
            ms=6,
            label=f"PM = {m.phase_margin:.3g} deg at {m.gain_crossover_frequency:.3g} rad/s",
        )
        ax.plot([0, Lg.real], [0, Lg.imag], color="tab:green", lw=0.8)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlim(-R, R)
    ax.set_ylim(-R, R)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L(jw)")
    ax.set_ylabel("Im L(jw)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    delay = f", dead time {loop.delay:g} s (exact)" if loop.delay > 0 else ""
    ax.set_title((title + "\n" if title else "") + f"Nyquist plot{delay}", fontsize=10)
    return _finish(fig, path)


# ------------------------------------------------------------------------------------------
# Phase portraits.


_FP_STYLE = {
    "stable_node": ("o", True),
    "stable_focus": ("o", True),
    "stable_spiral": ("o", True),
    "centre": ("D", False),
    "saddle": ("X", False),
    "unstable_node": ("o", False),
    "unstable_focus": ("o", False),
    "unstable_spiral": ("o", False),
    "degenerate": ("s", False),
}


def phase_portrait(
    f,
    xlim,
    ylim,
    *,
    starts=None,
    horizon: float = 10.0,
    steps: int = 2000,
    ax=None,
    highlight=None,
    labels=("x", "v"),
    title: str = "",
    path=None,
    density: float = 1.2,
    fixed: bool = True,
):
    """Vector field (streamlines) of a two-state system plus trajectories and equilibria.

    Args:
      f: ``(2,) -> (2,)`` vector field (jax-traceable).
      xlim, ylim: the frame.
      starts: ``(m, 2)`` initial states of the drawn trajectories (default: 12 on the frame).
      horizon, steps: integration time (s) and RK4 steps of each trajectory.
      highlight: one initial state drawn bold (e.g. the task's ``x0``).
      fixed: find and mark equilibria (filled: stable, open: unstable, X: saddle, diamond: centre).
    """
    import jax
    import jax.numpy as jnp

    plt = _plt()
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.8, 5.6))
    else:
        fig = ax.figure
    xs_ = np.linspace(xlim[0], xlim[1], 41)
    ys_ = np.linspace(ylim[0], ylim[1], 41)
    X, Y = np.meshgrid(xs_, ys_)
    pts = jnp.asarray(np.stack([X.ravel(), Y.ravel()], -1), jnp.result_type(float))
    V = np.asarray(jax.jit(jax.vmap(f))(pts), float)
    U, W = V[:, 0].reshape(X.shape), V[:, 1].reshape(X.shape)
    ax.streamplot(X, Y, U, W, color="0.72", density=density, linewidth=0.7, arrowsize=0.9)
    box = (xlim[0], xlim[1], ylim[0], ylim[1])
    if starts is None:
        s = np.linspace(0.1, 0.9, 4)
        starts = np.concatenate(
            [
                np.stack([xlim[0] + s * (xlim[1] - xlim[0]), np.full(4, ylim[1])], -1),
                np.stack([xlim[0] + s * (xlim[1] - xlim[0]), np.full(4, ylim[0])], -1),
                np.stack([np.full(2, xlim[0]), ylim[0] + s[1:3] * (ylim[1] - ylim[0])], -1),
                np.stack([np.full(2, xlim[1]), ylim[0] + s[1:3] * (ylim[1] - ylim[0])], -1),
            ]
        )
    starts = np.asarray(starts, float)
    traj = A.integrate(f, starts, horizon, steps, box)
    colors = plt.get_cmap("tab10")
    for i in range(traj.shape[0]):
        ax.plot(traj[i, :, 0], traj[i, :, 1], lw=1.3, color=colors(i % 10), alpha=0.85)
        ax.plot(starts[i, 0], starts[i, 1], ".", color=colors(i % 10), ms=6)
    if highlight is not None:
        ht = A.integrate(f, np.asarray(highlight, float)[None], horizon, steps, box)[0]
        ax.plot(ht[:, 0], ht[:, 1], lw=2.6, color="tab:red", label="from x0")
        ax.plot(ht[0, 0], ht[0, 1], "o", color="tab:red", ms=7)
    if fixed:
        g = np.stack(np.meshgrid(np.linspace(*xlim, 9), np.linspace(*ylim, 5)), -1).reshape(-1, 2)
        for x, _, kind in A.fixed_points(f, g):
            marker, filled = _FP_STYLE.get(kind, ("s", False))
            ax.plot(x[0], x[1], marker, ms=10, mec="k", mfc="k" if filled else "white", zorder=6)
            ax.annotate(kind.replace("_", " "), (x[0], x[1]), textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title, fontsize=10)
    if highlight is not None:
        ax.legend(loc="upper right", fontsize=8)
    if own:
        return _finish(fig, path)
    return ax


def task_portrait(
    system,
    params: dict,
    reference,
    *,
    t_ref: float,
    horizon: float,
    path=None,
    open_loop: bool = False,
    xlim=None,
    ylim=None,
    title: str = "",
):
    """Phase portrait of a two-state plant in its task's loop (see :func:`jaxctrl.analysis.vector_field`).

    The frame defaults to the box around the trajectory from the task's ``x0`` (and the
    equilibrium), enlarged by 30 %.
    """
    n = int(np.size(params["plant"]["x0"]))
    if n != 2:
        raise ValueError(f"phase portrait needs a two-state plant; {system.plant.kind!r} has {n} states")
    f, law = A.vector_field(system, params, reference, t_ref=t_ref, open_loop=open_loop)
    x0 = np.asarray(params["plant"]["x0"], float)
    if xlim is None or ylim is None:
        tr = A.integrate(f, x0[None], horizon, 4000)[0]
        tr = tr[np.all(np.isfinite(tr), axis=1)]
        lo, hi = tr.min(0), tr.max(0)
        span = hi - lo  # per axis: the states have different units
        span = np.where(span > 1e-9 * (1.0 + np.abs(hi)), span, 1.0)
        lo, hi = lo - 0.3 * span, hi + 0.3 * span
        xlim = xlim or (float(lo[0]), float(hi[0]))
        ylim = ylim or (float(lo[1]), float(hi[1]))
    labels = _STATE_LABELS.get(system.plant.kind, ("state x[0]", "state x[1]"))
    return phase_portrait(
        f,
        xlim,
        ylim,
        horizon=horizon,
        highlight=x0,
        path=path,
        labels=labels,
        title=(title + "\n" if title else "") + law,
    )


_STATE_LABELS = {
    "pendulum": ("theta (rad)", "omega (rad/s)"),
    "single_joint": ("theta (rad)", "omega (rad/s)"),
    "mass_spring_damper": ("x", "v"),
    "double_integrator": ("x", "v"),
    "cart_slope": ("position s (m)", "speed v (m/s)"),
}


SPRING_CASES = (
    # (name, b, c): x'' + b x' + c x = 0, as in the lecture's damped spring.
    ("node (overdamped, b=3, c=1)", 3.0, 1.0),
    ("focus (critically damped, b=2, c=1)", 2.0, 1.0),
    ("spiral (underdamped, b=0.5, c=1)", 0.5, 1.0),
    ("centre (undamped, b=0, c=1)", 0.0, 1.0),
    ("saddle (b=0.5, c=-1)", 0.5, -1.0),
)


def spring_gallery(path=None):
    """The damped spring ``x'' + b x' + c x = 0`` in its five regimes (the lecture's portraits),
    each from ``jaxctrl.plants.mass_spring_damper`` (``m = 1``, ``k = c``) with ``u = 0``."""
    from jaxctrl import plants

    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 8.6))
    for ax, (name, b, c) in zip(axes.ravel(), SPRING_CASES, strict=False):
        pl = plants.mass_spring_damper(m=1.0, b=b, k=c)
        sysf = A.open_field(pl)
        phase_portrait(sysf, (-2, 2), (-2, 2), ax=ax, horizon=12.0, labels=("x", "v"), title=name, density=1.0)
    axes.ravel()[-1].axis("off")
    axes.ravel()[-1].text(
        0.05,
        0.5,
        "x'' + b x' + c x = 0\nfilled marker: stable equilibrium\nopen: unstable; X: saddle; diamond: centre",
        fontsize=11,
        va="center",
    )
    return _finish(fig, path)


def pendulum_gallery(path=None, *, b: float = 0.5):
    """The free pendulum ``m l^2 theta'' + b theta' + m g l sin(theta) = 0`` without and with
    damping (``jaxctrl.plants.pendulum``, ``m = l = 1``), over two turns of ``theta``."""
    from jaxctrl import plants

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.6))
    for ax, bb in zip(axes, (0.0, b), strict=True):
        f = A.open_field(plants.pendulum(m=1.0, l=1.0, b=bb))
        phase_portrait(
            f,
            (-2 * np.pi, 2 * np.pi),
            (-8, 8),
            ax=ax,
            horizon=12.0,
            steps=3000,
            labels=("theta (rad)", "omega (rad/s)"),
            title=f"pendulum, b = {bb:g}",
            density=1.3,
        )
    return _finish(fig, path)


__all__ = [
    "bode",
    "nyquist",
    "pendulum_gallery",
    "phase_portrait",
    "root_locus",
    "spring_gallery",
    "task_portrait",
]
