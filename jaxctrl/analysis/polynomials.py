"""Polynomials of the loop: controller and loop transfer functions, the Pade approximant of a
dead time, the characteristic polynomial, its poles and what they say (stability, dominant
damping, poles cancelled by zeros).

Coefficient arrays, highest power first; the characteristic polynomial is monic. A dead time
enters the polynomial quantities as its ``[N/N]`` Pade approximant (the frequency domain,
:mod:`jaxctrl.analysis.frequency`, uses it exactly).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from jaxctrl.metrics import CLASSES

if TYPE_CHECKING:
    from jaxctrl.analysis.linearise import PID, Loop

PADE_ORDER = 4
CRITICAL_TOL = 0.05  # |zeta - 1| <= tol is critically damped (as jaxctrl.metrics)
AXIS_TOL = 1e-6  # |Re p| <= AXIS_TOL * max(1, |p|) is on the imaginary axis


def _trim(p):
    p = np.atleast_1d(np.asarray(p, float))
    nz = np.flatnonzero(p != 0.0)
    return p[nz[0] :] if nz.size else np.zeros(1)


def controller_tf(pid: PID, *, integral: bool | None = None, derivative: bool | None = None):
    """``(num, den)`` of ``C(s)``; terms with a zero gain are left out unless forced on."""
    kp, ki, kd, tf = pid
    has_i = (ki != 0.0) if integral is None else integral
    has_d = (kd != 0.0) if derivative is None else derivative
    num, den = np.array([kp]), np.array([1.0])
    if has_d:
        if tf > 0:
            num = np.polyadd(kp * np.array([tf, 1.0]), np.array([kd, 0.0]))
            den = np.array([tf, 1.0])
        else:
            num = np.array([kd, kp])
    if has_i:
        num = np.polyadd(np.polymul(num, [1.0, 0.0]), ki * den)
        den = np.polymul(den, [1.0, 0.0])
    return num, den


def pade(delay: float, order: int = PADE_ORDER):
    """``[N/N]`` Pade approximant of ``e^{-delay s}``: ``(num, den)``, highest power first."""
    if order < 1:
        raise ValueError(f"pade order must be >= 1, got {order}")
    if delay == 0.0:
        return np.ones(1), np.ones(1)
    n = order
    c = np.array(
        [
            math.factorial(2 * n - k)
            * math.factorial(n)
            / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k))
            for k in range(n + 1)
        ]
    )
    pw = delay ** np.arange(n + 1)
    num = (c * pw * (-1.0) ** np.arange(n + 1))[::-1]
    den = (c * pw)[::-1]
    return num / den[0], den / den[0]


def loop_tf(loop: Loop, pade_order: int = PADE_ORDER, **structure):
    """Rational ``(num, den)`` of ``L(s)``; a dead time enters as its Pade approximant."""
    nc, dc = controller_tf(loop.pid, **structure)
    pn, pd = pade(loop.delay, pade_order)
    return np.polymul(np.polymul(nc, loop.plant.num), pn), np.polymul(np.polymul(dc, loop.plant.den), pd)


def characteristic_polynomial(loop: Loop, pade_order: int = PADE_ORDER, **structure) -> np.ndarray:
    """Monic ``den_L(s) + num_L(s)`` (highest power first); Pade for a dead time."""
    num, den = loop_tf(loop, pade_order, **structure)
    p = _trim(np.polyadd(den, num))
    if p[0] == 0.0:
        raise ValueError("characteristic polynomial is identically zero")
    return p / p[0]


def poles(char_poly) -> np.ndarray:
    """Roots of a polynomial, sorted by real part (largest first), then imaginary part."""
    r = np.roots(np.asarray(char_poly, float))
    return r[np.lexsort((-r.imag, -r.real))]


def dominant(pole_list, *, zeros=(), critical_tol: float = CRITICAL_TOL, axis_tol: float = AXIS_TOL):
    """Damping ratio, natural frequency and class of the dominant (slowest) pole pair.

    Poles cancelled by a zero of the loop (``zeros``; within ``1e-6`` relative) are not excited by
    the reference and are skipped for the damping (not for stability). Of the rest, the dominant
    pole is the one with the largest real part. A complex one gives
    ``zeta = -Re p / |p|``, ``wn = |p|``; a real one is paired with the next slowest pole when that
    is real too (``wn = sqrt(p1 p2)``, ``zeta = -(p1 + p2) / (2 wn)``, >= 1) and is otherwise
    first-order (``zeta = inf``, ``wn = |p1|``, overdamped, as :mod:`jaxctrl.metrics` does).
    Class, with names from :data:`jaxctrl.CLASSES`: ``unstable`` if a pole has ``Re p > 0`` or a
    pole sits at the origin (not asymptotically stable); ``oscillating`` (undamped) if the
    dominant pair is on the imaginary axis; else ``underdamped`` (``zeta < 1 - tol``),
    ``critically_damped`` (``|zeta - 1| <= tol``) or ``overdamped``.

    Returns:
      ``(zeta, wn, class_name)``.
    """
    allp = np.asarray(pole_list, complex)
    if allp.size == 0:
        return math.inf, 0.0, CLASSES[0]
    amag = np.maximum(np.abs(allp), 1.0)
    a_axis = np.abs(allp.real) <= axis_tol * amag
    unstable = np.any((allp.real > 0) & ~a_axis) or np.any(a_axis & (np.abs(allp.imag) <= axis_tol * amag))
    p = allp[~cancelled(allp, zeros)]
    if p.size == 0:
        p = allp
    p = p[np.lexsort((-np.abs(p.imag), -p.real))]
    mag = np.maximum(np.abs(p), 1.0)
    on_axis = np.abs(p.real) <= axis_tol * mag
    p1 = p[0]
    is_complex = abs(p1.imag) > axis_tol * max(1.0, abs(p1))
    if is_complex:
        wn = float(abs(p1))
        zeta = float(-p1.real / wn)
    elif p.size > 1 and abs(p[1].imag) <= axis_tol * max(1.0, abs(p[1])):
        prod = float(p1.real * p[1].real)
        if prod > 0:
            wn = math.sqrt(prod)
            zeta = float(-(p1.real + p[1].real) / (2.0 * wn))
        else:
            wn, zeta = float(abs(p1)), (-math.inf if p1.real > 0 else math.inf)
    else:
        wn = float(abs(p1.real))
        zeta = math.inf if p1.real <= 0 else -math.inf
    if unstable:
        cls = "unstable"
    elif on_axis[0]:
        cls = "oscillating"
    elif zeta < 1.0 - critical_tol:
        cls = "underdamped"
    elif zeta <= 1.0 + critical_tol:
        cls = "critically_damped"
    else:
        cls = "overdamped"
    assert cls in CLASSES
    return zeta, wn, cls


def cancelled(pole_list, zeros, tol: float = 1e-6) -> np.ndarray:
    """Mask of the poles that coincide with a zero (``|p - z| <= tol max(1, |p|)``), one zero each."""
    p = np.asarray(pole_list, complex)
    z = list(np.asarray(zeros, complex).ravel())
    out = np.zeros(p.size, bool)
    for i, pi in enumerate(p):
        if not z:
            break
        d = np.abs(np.asarray(z) - pi)
        j = int(np.argmin(d))
        if d[j] <= tol * max(1.0, abs(pi)):
            out[i] = True
            z.pop(j)
    return out


def is_stable(pole_list, *, axis_tol: float = AXIS_TOL) -> bool:
    """Asymptotic stability: every pole left of the imaginary axis by more than ``axis_tol`` (relative)."""
    p = np.asarray(pole_list, complex)
    return bool(np.all(p.real < -axis_tol * np.maximum(np.abs(p), 1.0)))
