"""Root locus: the closed-loop poles as one gain varies, and the gains where stability changes."""

from __future__ import annotations

import math

import numpy as np

from jaxctrl.analysis.linearise import PID, Loop
from jaxctrl.analysis.polynomials import PADE_ORDER, _trim, controller_tf, is_stable, pade


def locus_polynomials(loop: Loop, vary: str = "loop", pade_order: int = PADE_ORDER):
    """``(p0, p1)`` with characteristic polynomial ``p0 + g p1`` as the varied gain ``g`` changes.

    ``vary = "loop"`` scales the whole controller (``g C(s)``, nominal ``g = 1``); ``"kp"``,
    ``"ki"``, ``"kd"`` vary one parallel gain with the others fixed (nominal: its value).
    """
    if vary not in ("loop", "kp", "ki", "kd"):
        raise ValueError(f"root locus gain must be one of loop, kp, ki, kd; got {vary!r}")
    pid = loop.pid
    structure = {"integral": pid.ki != 0 or vary == "ki", "derivative": pid.kd != 0 or vary == "kd"}
    pn, pd = pade(loop.delay, pade_order)
    G = np.polymul(loop.plant.num, pn)
    H = np.polymul(loop.plant.den, pd)
    if vary == "loop":
        nc, dc = controller_tf(pid, **structure)
        p0 = np.polymul(dc, H)
        p1 = np.polymul(nc, G)
    else:
        base = pid._replace(**{vary: 0.0})
        n0, dc = controller_tf(base, **structure)
        unit = PID(*(1.0 if f == vary else 0.0 for f in ("kp", "ki", "kd")), pid.tf)
        n1, _ = controller_tf(unit, **structure)
        p0 = np.polyadd(np.polymul(dc, H), np.polymul(n0, G))
        p1 = np.polymul(n1, G)
    return p0, p1


def _poles_at(p0, p1, g):
    return np.roots(_trim(np.polyadd(p0, g * p1)))


def _roots(p):
    p = _trim(p)
    return np.roots(p) if p.size > 1 else np.zeros(0)


def locus_ends(loop: Loop, vary: str = "loop", pade_order: int = PADE_ORDER):
    """``(poles, zeros)``: where the locus starts (``g = 0``, roots of ``p0``) and where its
    branches end (``g -> inf``, roots of ``p1``); see :func:`locus_polynomials`."""
    p0, p1 = locus_polynomials(loop, vary, pade_order)
    return _roots(p0), _roots(p1)


def poles_at(loop: Loop, g: float, vary: str = "loop", pade_order: int = PADE_ORDER) -> np.ndarray:
    """Closed-loop poles at gain ``g`` (roots of ``p0 + g p1``, unsorted)."""
    p0, p1 = locus_polynomials(loop, vary, pade_order)
    return _poles_at(p0, p1, g)


def axis_poles(loop: Loop, g: float, vary: str = "loop", pade_order: int = PADE_ORDER, tol: float = 1e-3):
    """The poles on the imaginary axis at a boundary gain ``g`` (of :func:`stability_boundaries`):
    of the two nearest the axis, those with ``|Re p| <= tol max(1, |p|)``."""
    cp = poles_at(loop, g, vary, pade_order)
    on = cp[np.argsort(np.abs(cp.real))[:2]]
    return on[np.abs(on.real) <= tol * np.maximum(np.abs(on), 1.0)]


def root_locus(loop: Loop, gains, vary: str = "loop", pade_order: int = PADE_ORDER) -> np.ndarray:
    """Closed-loop poles for each gain: ``(len(gains), n)`` complex, tracked by continuity."""
    from scipy.optimize import linear_sum_assignment

    p0, p1 = locus_polynomials(loop, vary, pade_order)
    n = max(p0.size, p1.size) - 1
    out = np.full((len(gains), n), np.nan + 0j)
    prev = None
    for i, g in enumerate(np.asarray(gains, float)):
        r = _poles_at(p0, p1, g)
        row = np.full(n, np.nan + 0j)
        row[: r.size] = r
        if prev is not None:
            cost = np.abs(prev[:, None] - row[None, :])
            cost = np.where(np.isfinite(cost), cost, 1e300)
            _, j = linear_sum_assignment(cost)
            row = row[j]
        out[i] = row
        prev = row
    return out


def stability_boundaries(
    loop: Loop, vary: str = "loop", pade_order: int = PADE_ORDER, g_range: tuple = (1e-6, 1e6), rtol: float = 1e-10
) -> list:
    """Gains where the characteristic polynomial ``p0 + g p1`` changes stability on ``g_range``.

    Returns ``[(g, "lost" | "gained")]`` in increasing ``g`` ("lost": stable just below,
    unstable just above), found on a 400-point log grid and bisected to ``rtol``; a boundary the
    grid steps over twice (stable, unstable, stable between two grid points) is missed.
    """
    p0, p1 = locus_polynomials(loop, vary, pade_order)

    def stable(g):
        return is_stable(_poles_at(p0, p1, g), axis_tol=0.0)

    gs = np.geomspace(g_range[0], g_range[1], 400)
    st = np.array([stable(g) for g in gs])
    out = []
    for i in np.flatnonzero(st[:-1] != st[1:]):
        lo, hi = gs[i], gs[i + 1]
        s_lo = st[i]
        while hi / lo - 1.0 > rtol:
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if stable(mid) == s_lo else (lo, mid)
        out.append((0.5 * (lo + hi), "lost" if s_lo else "gained"))
    return out


def critical_gain(
    loop: Loop, vary: str = "loop", pade_order: int = PADE_ORDER, g_range: tuple = (1e-6, 1e6), rtol: float = 1e-10
) -> float:
    """The lowest gain on ``g_range`` where a stable loop becomes unstable as ``g`` grows.

    ``vary = "loop"`` gives the gain margin's multiplier for a loop stable at small gain.
    Returns ``inf`` if stability is never lost going up (see :func:`stability_boundaries`).
    """
    for g, kind in stability_boundaries(loop, vary, pade_order, g_range, rtol):
        if kind == "lost":
            return g
    return math.inf
