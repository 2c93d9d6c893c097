"""The loop in the frequency domain: ``L(jw)`` with the exact dead time, a frequency grid, the
phase and gain crossings, the margins and ``Ms``.

Gain margin is absolute (not dB), phase margin in degrees, frequencies in rad/s;
``Ms = max_w |1 / (1 + L(jw))|``. Where the Nyquist curve crosses the negative real axis or the
unit circle several times, the gain margin closest to 1 (in log) and the smallest |phase margin|
are reported (python-control's choice).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from jaxctrl.analysis.linearise import Loop
from jaxctrl.analysis.polynomials import _trim, controller_tf


class Margins(NamedTuple):
    """Stability margins of a loop (``inf`` / ``nan`` where there is no crossing)."""

    gain_margin: float  # absolute
    phase_margin: float  # degrees
    phase_crossover_frequency: float  # rad/s, where L crosses the negative real axis
    gain_crossover_frequency: float  # rad/s, where |L| = 1
    ms: float  # max |1 / (1 + L(jw))|
    ms_frequency: float  # rad/s


def frequency_response(loop: Loop, w) -> np.ndarray:
    """``L(jw)`` with the exact dead time, ``w`` in rad/s (any shape)."""
    w = np.asarray(w, float)
    s = 1j * w
    num, den = _delay_free(loop)
    with np.errstate(divide="ignore", invalid="ignore"):
        L = np.polyval(num, s) / np.polyval(den, s)
    return L * np.exp(-s * loop.delay)


def _delay_free(loop: Loop):
    nc, dc = controller_tf(loop.pid)
    return np.polymul(nc, loop.plant.num), np.polymul(dc, loop.plant.den)


def frequency_grid(loop: Loop, n: int = 2000, extra=()) -> np.ndarray:
    """A log-spaced grid (rad/s) three decades beyond the loop's corner frequencies.

    Corners are the magnitudes of the delay-free poles and zeros, ``1 / theta`` and any
    ``extra`` frequencies (e.g. crossovers). With dead time a linear grid of about 16 points per
    ``pi`` of delay phase is merged in so that phase wraps are resolved.
    """
    num, den = _delay_free(loop)
    parts = [np.roots(_trim(q)) for q in (num, den) if _trim(q).size > 1]
    corners = np.abs(np.concatenate(parts + [np.asarray(extra, float).ravel()]))
    corners = corners[np.isfinite(corners) & (corners > 1e-9)]
    if loop.delay > 0:
        corners = np.append(corners, 1.0 / loop.delay)
    if not corners.size:
        corners = np.ones(1)
    lo, hi = np.min(corners) * 1e-3, np.max(corners) * 1e3
    w = np.geomspace(lo, hi, n)
    if loop.delay > 0:
        m = int(min(200_000, 16 * hi * loop.delay / np.pi))
        w = np.union1d(w, np.linspace(lo, hi, max(m, 2)))
    return w


def unwrapped_phase(L, w, w180: float = math.nan) -> np.ndarray:
    """Unwrapped phase (deg) of ``L`` sampled at increasing ``w``, shifted by whole turns so that
    it reads -180 at the phase crossover ``w180`` (not +180), when that is finite."""
    ph = np.degrees(np.unwrap(np.angle(L)))
    if math.isfinite(w180):
        ph_at = np.interp(w180, w, ph)
        ph = ph - 360.0 * np.round((ph_at + 180.0) / 360.0)
    return ph


def _iw_parts(p):
    """Real and imaginary parts of ``p(jw)`` as real polynomials in ``w``."""
    p = np.asarray(p, float)
    n = p.size - 1
    c = p * (1j) ** np.arange(n, -1, -1)
    return np.real(c), np.imag(c)


def _real_roots(poly, lo=0.0):
    poly = _trim(poly)
    if poly.size < 2 or np.all(poly == 0):
        return np.zeros(0)
    r = np.roots(poly)
    tol = 1e-6 * np.maximum(1.0, np.abs(r))
    w = np.real(r[np.abs(r.imag) <= tol])
    w = w[w >= lo]
    # Newton polish on the real polynomial.
    d = np.polyder(poly)
    for _ in range(3):
        dv = np.polyval(d, w)
        ok = dv != 0
        w = np.where(ok, w - np.polyval(poly, w) / np.where(ok, dv, 1.0), w)
    return np.unique(np.round(w, 12))


def _refine_roots(f, w):
    """Roots of a real function on the grid ``w``: sign changes, then Brent's method."""
    from scipy.optimize import brentq

    v = f(w)
    idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
    out = [brentq(f, w[i], w[i + 1], xtol=1e-14, rtol=1e-13) for i in idx]
    out += list(w[np.flatnonzero(v == 0.0)])
    return np.array(sorted(out))


def crossings(loop: Loop):
    """``(w_180, w_c)``: frequencies where ``L(jw)`` is real negative, and where ``|L(jw)| = 1``.

    Without dead time these are the real roots of polynomials in ``w`` (python-control's
    method); with dead time the phase crossings come from a dense grid refined by Brent's method
    on ``Im L(jw)`` (the gain crossings are the same as without it). ``w = 0`` counts as a phase
    crossing when ``L(0)`` is finite and negative.
    """
    num, den = _delay_free(loop)
    nr, ni = _iw_parts(num)
    dr, di = _iw_parts(den)
    mag = np.polysub(
        np.polyadd(np.polymul(nr, nr), np.polymul(ni, ni)), np.polyadd(np.polymul(dr, dr), np.polymul(di, di))
    )
    wc = _real_roots(mag, lo=1e-300)
    if loop.delay == 0:
        im = np.polysub(np.polymul(ni, dr), np.polymul(nr, di))
        w180 = _real_roots(im, lo=0.0)
    else:
        grid = frequency_grid(loop, extra=wc)
        w180 = _refine_roots(lambda w: np.imag(frequency_response(loop, w)), grid)
        L0 = frequency_response(loop, np.array([0.0]))[0]
        if np.isfinite(L0) and abs(L0.imag) < 1e-12 and L0.real < 0:
            w180 = np.concatenate([[0.0], w180])
    if w180.size:
        L = frequency_response(loop, w180)
        keep = np.isfinite(L) & (np.real(L) < 0)
        w180 = w180[keep]
    return np.sort(w180), np.sort(wc)


def margins(loop: Loop) -> Margins:
    """Gain margin (absolute), phase margin (deg), their crossovers (rad/s) and ``Ms``."""
    from scipy.optimize import minimize_scalar

    w180, wc = crossings(loop)
    if w180.size:
        gms = 1.0 / np.abs(frequency_response(loop, w180))
        with np.errstate(divide="ignore"):
            i = int(np.argmin(np.abs(np.log(gms))))
        gm, wpc = float(gms[i]), float(w180[i])
    else:
        gm, wpc = math.inf, math.nan
    if wc.size:
        pms = np.remainder(np.angle(frequency_response(loop, wc), deg=True), 360.0) - 180.0
        i = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[i]), float(wc[i])
    else:
        pm, wgc = math.inf, math.nan
    grid = frequency_grid(loop, n=4000, extra=np.concatenate([w180, wc]))
    grid = np.union1d(grid, np.concatenate([w180, wc]))
    grid = grid[grid > 0]
    dist = np.abs(1.0 + frequency_response(loop, grid))
    dist = np.where(np.isfinite(dist), dist, np.inf)
    i = int(np.argmin(dist))
    wms = float(grid[i])
    if 0 < i < grid.size - 1:
        res = minimize_scalar(
            lambda w: abs(1.0 + frequency_response(loop, np.array([w]))[0]),
            bounds=(grid[i - 1], grid[i + 1]),
            method="bounded",
            options={"xatol": 1e-12 * grid[i]},
        )
        if res.fun < dist[i]:
            wms = float(res.x)
            dist_min = float(res.fun)
        else:
            dist_min = float(dist[i])
    else:
        # The supremum is approached at the end of the grid: w -> 0 or w -> inf.
        dist_min = float(dist[i])
        wms = 0.0 if i == 0 else math.inf
    # Limit w -> inf: S -> 1 for a strictly proper loop, 1 / |1 + L(inf)| (worst phase with dead
    # time) for a bi-proper one, 0 for an improper one.
    num, den = (_trim(q) for q in _delay_free(loop))
    if num.size < den.size:
        d_inf = 1.0
    elif num.size == den.size:
        l_inf = num[0] / den[0]
        d_inf = abs(1.0 - abs(l_inf)) if loop.delay > 0 else abs(1.0 + l_inf)
    else:
        d_inf = math.inf
    if d_inf < dist_min:
        dist_min, wms = d_inf, math.inf
    ms = math.inf if dist_min == 0 else 1.0 / dist_min
    return Margins(gm, pm, wpc, wgc, ms, wms)
