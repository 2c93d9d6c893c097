"""Linear analysis of a closed loop: characteristic polynomial, poles, Routh-Hurwitz, damping, margins.

The loop is a SISO plant ``G(s) e^{-theta s}`` in unit negative feedback with a PID-family controller
(``e = r - y``), taken in continuous time::

    C(s) = kp + ki / s + kd s / (Tf s + 1)        (Tf = derivative_filter)
    L(s) = C(s) G(s) e^{-theta s}                 (the loop transfer function)

This is the feedback path: the setpoint weights ``b_weight``, ``c_weight`` and ``u_bias`` shape the
reference response only and do not move the poles. The controller is treated as continuous; its
sample-and-hold (period ``h``) adds a lag of about ``h / 2`` that is ignored unless
``sample_delay=True`` adds it to ``theta``. Saturation, actuator and sensor elements are ignored
(noted in ``Loop.notes``).

Plants:

- LTI kinds (``first_order``, ``double_integrator``, ``mass_spring_damper``, ``transfer_function``,
  ``state_space``, ``fopdt``) give ``plant.linear(params) -> (A, B, C, D, delay)``: exact.
- ODE plants (``pendulum``, ``single_joint``, ``cart_slope``, ...) are linearised with ``jax.jacfwd``
  of ``plant.ode`` at the equilibrium of the reference: the state and input with ``y = r`` and
  ``xdot = 0`` (``r`` = the reference's final value), found by Newton's method. Ignorable
  coordinates (no equation depends on them, e.g. a cart's position) are left free to drift and
  are removed from the linear model.

Dead time: the frequency response (margins, crossovers, Ms) uses the exact ``e^{-j w theta}``.
Polynomial quantities (characteristic polynomial, poles, Routh table, damping, classification)
need a rational loop: with ``theta > 0`` they use the ``[N/N]`` Pade approximant of
``e^{-theta s}`` (``pade_order``, default 4) and say so.

Conventions: polynomials are coefficient arrays, highest power first; the characteristic
polynomial is monic. Gain margin is absolute (not dB), phase margin in degrees, frequencies in
rad/s; ``Ms = max_w |1 / (1 + L(jw))|``. Where the Nyquist curve crosses the negative real axis
or the unit circle several times, the gain margin closest to 1 (in log) and the smallest |phase
margin| are reported (python-control's choice). Everything here is numpy float64: it is
analysis, not rollout.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from jaxctrl.metrics import CLASSES

PADE_ORDER = 4
CRITICAL_TOL = 0.05  # |zeta - 1| <= tol is critically damped (as jaxctrl.metrics)
AXIS_TOL = 1e-6  # |Re p| <= AXIS_TOL * max(1, |p|) is on the imaginary axis


class PlantModel(NamedTuple):
    """A SISO continuous-time plant model ``G(s) e^{-delay s}``.

    Attributes:
      A, B, C, D: state space, ``(n, n)``, ``(n, 1)``, ``(1, n)``, ``(1, 1)``.
      num, den: ``G(s)`` without the dead time, coefficients highest power first.
      delay: dead time, s.
      x_eq, u_eq: linearisation point ``(n,)``, ``(1,)`` (``None`` for LTI plants).
      kind: the plant kind.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    num: np.ndarray
    den: np.ndarray
    delay: float
    x_eq: np.ndarray | None
    u_eq: np.ndarray | None
    kind: str


class PID(NamedTuple):
    """Parallel-form gains of the feedback path: ``kp + ki / s + kd s / (tf s + 1)``."""

    kp: float
    ki: float
    kd: float
    tf: float = 0.0


class Loop(NamedTuple):
    """The loop ``L(s) = C(s) G(s) e^{-delay s}`` (see the module docstring)."""

    plant: PlantModel
    pid: PID
    delay: float
    notes: tuple = ()


class Margins(NamedTuple):
    """Stability margins of a loop (``inf`` / ``nan`` where there is no crossing)."""

    gain_margin: float  # absolute
    phase_margin: float  # degrees
    phase_crossover_frequency: float  # rad/s, where L crosses the negative real axis
    gain_crossover_frequency: float  # rad/s, where |L| = 1
    ms: float  # max |1 / (1 + L(jw))|
    ms_frequency: float  # rad/s


class Routh(NamedTuple):
    """A Routh-Hurwitz array and its verdict.

    Attributes:
      rows: one list per power ``s^n .. s^0`` (the array as built, epsilon / auxiliary rows in).
      first_column: the first entry of each row.
      sign_changes: sign changes down the first column (= roots in the open right half plane).
      special: notes on special cases (zero pivot replaced by epsilon, zero row replaced by the
        derivative of the auxiliary polynomial, roots at the origin).
      verdict: ``"stable"`` (all roots in the open left half plane), ``"marginally_stable"``
        (none on the right, some on the imaginary axis) or ``"unstable"``.
    """

    rows: list
    first_column: list
    sign_changes: int
    special: list
    verdict: str


# ------------------------------------------------------------------------------------------
# Models.


def _trim(p):
    p = np.atleast_1d(np.asarray(p, float))
    nz = np.flatnonzero(p != 0.0)
    return p[nz[0] :] if nz.size else np.zeros(1)


def _ss2tf(A, B, C, D):
    from scipy import signal

    if A.shape[0] == 0:
        return np.atleast_1d(D.ravel()[:1]), np.ones(1)
    num, den = signal.ss2tf(A, B, C, D)
    num = np.where(np.abs(num[0]) > 1e-12 * np.max(np.abs(num[0]), initial=0.0), num[0], 0.0)
    return _trim(num), _trim(den)


def _scalar(v, what):
    a = np.asarray(v, float)
    if a.size != 1:
        raise ValueError(f"linear analysis: {what} must be a scalar (SISO loop), got shape {a.shape}")
    return float(a.reshape(()))


def operating_point(plant, params: dict, r: float, *, iters: int = 60):
    """Equilibrium ``(x_eq, u_eq)`` with output ``y = r`` and ``xdot = 0`` (numpy, float64).

    LTI plants solve ``[A B; C D] [x; u] = [0; r]`` in least squares; ODE plants run Newton's
    method on ``(f(x, u, 0), observe(x) - r)`` from ``(x0, 0)`` with ``jax.jacfwd`` Jacobians
    (least-squares steps, so a coordinate the equations leave free keeps its initial value).
    ``x_eq`` is ``(n,)``, ``u_eq`` ``(nu,)``.

    Raises:
      ValueError: no equilibrium reaches ``y = r`` (e.g. the input cannot hold it).
    """
    x0 = np.atleast_1d(np.asarray(params["x0"], float))
    n, nu = x0.size, plant.nu
    if plant.linear is not None:
        A, B, C, D, _ = (np.asarray(m, float) for m in plant.linear(params))
        M = np.block([[A, B], [C, D]])
        rhs = np.concatenate([np.zeros(n), np.full(C.shape[0], r)])
        z0 = np.concatenate([x0, np.zeros(nu)])
        # Minimum-norm correction from (x0, 0): free coordinates keep their initial value.
        z = z0 + np.linalg.lstsq(M, rhs - M @ z0, rcond=None)[0]
        res = M @ z - rhs
        scale = 1.0 + abs(r)
        if np.max(np.abs(res)) > 1e-8 * scale * (1.0 + np.max(np.abs(M))):
            raise ValueError(f"plant {plant.kind!r}: no equilibrium with y = {r} (input cannot hold it)")
        return z[:n], z[n:]
    if plant.ode is None:
        raise ValueError(
            f"plant {plant.kind!r} has neither a linear model nor an ODE: linear analysis is not "
            "available (the simulation-based methods, e.g. `jaxctrl zn --method closed`, still work)"
        )
    import jax
    import jax.numpy as jnp

    dtype = jnp.result_type(float)
    p = {k: jnp.asarray(v) for k, v in params.items()}

    def F(z):
        x, u = z[:n], z[n:]
        return jnp.concatenate([plant.ode(p, x, u, jnp.zeros((nu,), dtype)), plant.observe(p, x) - r])

    Fj = jax.jit(F)
    Jj = jax.jit(jax.jacfwd(F))
    z = np.concatenate([x0, np.zeros(nu)])
    # Ignorable coordinates (nothing depends on them, e.g. a cart's position) may drift at a
    # constant rate: their own rows xdot_j = 0 are dropped.
    keep = np.ones(n + plant.ny, bool)
    keep[ignorable(np.asarray(Jj(jnp.asarray(z, dtype)), float)[:, :n])] = False
    res = np.asarray(Fj(jnp.asarray(z, dtype)), float)[keep]
    for _ in range(iters):
        J = np.asarray(Jj(jnp.asarray(z, dtype)), float)[keep]
        z = z - np.linalg.lstsq(J, res, rcond=None)[0]
        res = np.asarray(Fj(jnp.asarray(z, dtype)), float)[keep]
        if np.max(np.abs(res)) < 1e-6 * (1.0 + abs(r)):
            break
    if not np.all(np.isfinite(res)) or np.max(np.abs(res)) > 1e-4 * (1.0 + abs(r)):
        raise ValueError(
            f"plant {plant.kind!r}: no equilibrium with y = {r} found (Newton residual "
            f"{np.max(np.abs(res)):.3g}); linearisation needs a reachable steady state"
        )
    return z[:n], z[n:]


def ignorable(J) -> np.ndarray:
    """State indices no equation depends on: zero columns of ``[df/dx; dh/dx]`` (``J``)."""
    J = np.asarray(J, float)
    return np.flatnonzero(np.all(J == 0.0, axis=0))


def plant_model(plant, params: dict, r: float = 0.0) -> PlantModel:
    """The plant's SISO linear model; ODE plants are linearised at the equilibrium for ``y = r``.

    Args:
      plant: a :class:`jaxctrl.Plant`.
      params: its params (``params["plant"]`` of a full pytree).
      r: output value at which a non-linear plant is linearised (ignored for LTI plants).
    """
    if plant.nu != 1 or plant.ny != 1:
        raise ValueError(
            f"linear analysis: plant {plant.kind!r} has nu = {plant.nu}, ny = {plant.ny}; "
            "only single-input single-output loops are supported"
        )
    x_eq = u_eq = None
    if plant.linear is not None:
        A, B, C, D, delay = (np.asarray(m, float) for m in plant.linear(params))
        delay = _scalar(delay, "plant.delay")
    elif plant.ode is not None:
        import jax
        import jax.numpy as jnp

        x_eq, u_eq = operating_point(plant, params, r)
        dtype = jnp.result_type(float)
        p = {k: jnp.asarray(v) for k, v in params.items()}
        xe, ue, d0 = jnp.asarray(x_eq, dtype), jnp.asarray(u_eq, dtype), jnp.zeros((1,), dtype)
        A = np.asarray(jax.jacfwd(lambda x: plant.ode(p, x, ue, d0))(xe), float)
        B = np.asarray(jax.jacfwd(lambda u: plant.ode(p, xe, u, d0))(ue), float)
        C = np.asarray(jax.jacfwd(lambda x: plant.observe(p, x))(xe), float)
        D = np.zeros((1, 1))
        delay = 0.0
        drop = ignorable(np.vstack([A, C]))
        if drop.size:  # remove them: they would add a pole at 0 cancelled by a zero
            keep = np.setdiff1d(np.arange(A.shape[0]), drop)
            A, B, C = A[np.ix_(keep, keep)], B[keep], C[:, keep]
    else:
        operating_point(plant, params, r)  # raises the explanatory error
        raise AssertionError("unreachable")
    if plant.kind == "transfer_function" and "num" in params and "den" in params:
        den = _trim(params["den"])
        num = _trim(params["num"]) / den[0]
        den = den / den[0]
    else:
        num, den = _ss2tf(A, B, C, D)
    if delay < 0:
        raise ValueError(f"plant {plant.kind!r}: delay must be >= 0, got {delay}")
    return PlantModel(A, B, C, D, num, den, delay, x_eq, u_eq, plant.kind)


def pid_of(controller, cparams: dict) -> PID:
    """Feedback-path gains of a PID-family controller (either form) as a :class:`PID`."""
    from jaxctrl.controllers import PID_KINDS, gains

    if controller.kind not in PID_KINDS:
        raise ValueError(
            f"linear analysis needs a PID-family controller ({', '.join(PID_KINDS)}); "
            f"got controller kind {controller.kind!r}"
        )
    form = "standard" if "K" in cparams else "parallel"
    kp, ki, kd = (_scalar(g, f"controller gain {n}") for g, n in zip(gains(cparams, form), "pid", strict=True))
    tf = _scalar(cparams.get("derivative_filter", 0.0), "controller.derivative_filter")
    if tf < 0:
        raise ValueError(f"controller.derivative_filter must be >= 0, got {tf}")
    return PID(kp, ki, kd, tf)


def reference_value(reference, rparams: dict, t: float) -> float:
    """The reference's first channel at time ``t`` (the linearisation point of a task)."""
    import jax.numpy as jnp

    return float(np.asarray(reference.value(rparams, jnp.asarray(t, jnp.result_type(float))))[0])


def loop_of(
    system,
    params: dict,
    reference=None,
    *,
    t_ref: float | None = None,
    control_period: float | None = None,
    sample_delay: bool = False,
) -> Loop:
    """The linear loop of a :class:`jaxctrl.System` (see the module docstring).

    Args:
      system: from :func:`jaxctrl.closed_loop`, with a PID-family controller.
      params: the full params pytree.
      reference: the reference signal; its value at ``t_ref`` is where ODE plants are
        linearised (0 if omitted).
      t_ref: time at which the reference is read, s (the task's horizon).
      control_period: controller period ``h`` in s; with ``sample_delay`` adds ``h / 2`` of
        dead time (the lag of the zero-order hold).
    """
    r = 0.0 if reference is None else reference_value(reference, params["reference"], t_ref or 0.0)
    plant = plant_model(system.plant, params["plant"], r)
    pid = pid_of(system.controller, params["controller"])
    notes = []
    delay = plant.delay
    if sample_delay:
        if control_period is None:
            raise ValueError("sample_delay=True needs control_period (the controller period, s)")
        delay += 0.5 * control_period
        notes.append(f"controller sample-and-hold modelled as {0.5 * control_period:g} s of dead time")
    elif control_period is not None:
        notes.append(f"controller treated as continuous (period {control_period:g} s ignored)")
    if plant.x_eq is not None:
        notes.append(
            f"plant linearised at x = {np.round(plant.x_eq, 9).tolist()}, "
            f"u = {np.round(plant.u_eq, 9).tolist()} (y = {r:g})"
        )
    cp = params["controller"]
    lo, hi = (float(np.min(np.asarray(cp.get(k, v)))) for k, v in (("u_min", -np.inf), ("u_max", np.inf)))
    if np.isfinite(lo) or np.isfinite(hi):
        notes.append(f"controller saturation [{lo:g}, {hi:g}] ignored")
    for name, el in (("actuator", system.actuator), ("sensor", system.sensor)):
        if el.kind != "identity":
            notes.append(f"{name} element {el.kind!r} ignored (ideal {name} assumed)")
    return Loop(plant, pid, float(delay), tuple(notes))


# ------------------------------------------------------------------------------------------
# Polynomials.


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


def routh_hurwitz(coeffs, *, eps: float = 1e-9) -> Routh:
    """Routh-Hurwitz array of a real polynomial (highest power first) and its stability verdict.

    A zero first entry in a non-zero row is replaced by ``eps`` times the row scale (the limit
    ``eps -> 0+``); an all-zero row is replaced by the derivative of the auxiliary polynomial
    above it (its roots, symmetric about the origin, are then roots of the polynomial too).
    Factors of ``s`` (roots at the origin) are split off first.
    """
    a = _trim(coeffs)
    if a[0] < 0:
        a = -a
    special = []
    scale = np.max(np.abs(a))
    k0 = 0
    while a.size > 1 and abs(a[-1]) <= 1e-14 * scale:
        a = a[:-1]
        k0 += 1
    if k0:
        special.append(f"{k0} root(s) at the origin (factor s^{k0} split off)")
    n = a.size - 1
    width = n // 2 + 1
    rows = []
    r0 = np.zeros(width)
    r1 = np.zeros(width)
    r0[: a[0::2].size] = a[0::2]
    r1[: a[1::2].size] = a[1::2]
    rows = [r0, r1] if n >= 1 else [r0]
    axis = False
    for i in range(2, n + 1):
        prev2, prev1 = rows[-2], rows[-1]
        row_scale = max(np.max(np.abs(prev1)), 1e-300)
        if np.all(np.abs(prev1) <= 1e-10 * max(np.max(np.abs(prev2)), 1e-300)):
            # Zero row: replace by the derivative of the auxiliary polynomial from prev2.
            deg = n - i + 2  # power of the row above
            powers = np.arange(deg, -1, -2)
            new = np.zeros(width)
            new[: powers.size] = prev2[: powers.size] * powers
            rows[-1] = new
            prev1 = new
            axis = True
            special.append(
                f"zero row at s^{n - i + 1}: replaced by the derivative of the auxiliary polynomial (symmetric roots)"
            )
            row_scale = max(np.max(np.abs(prev1)), 1e-300)
        if abs(prev1[0]) <= 1e-12 * row_scale or prev1[0] == 0.0:
            prev1 = prev1.copy()
            prev1[0] = eps * row_scale
            rows[-1] = prev1
            special.append(f"zero pivot at s^{n - i + 1}: replaced by epsilon")
        new = np.zeros(width)
        for j in range(width - 1):
            new[j] = (prev1[0] * prev2[j + 1] - prev2[0] * prev1[j + 1]) / prev1[0]
        rows.append(new)
    first = [float(r[0]) for r in rows]
    signs = np.sign([f if f != 0.0 else eps for f in first])
    changes = int(np.sum(signs[1:] != signs[:-1]))
    if changes:
        verdict = "unstable"
    elif axis or k0:
        verdict = "marginally_stable"
    else:
        verdict = "stable"
    return Routh([[float(v) for v in r] for r in rows], first, changes, special, verdict)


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


# ------------------------------------------------------------------------------------------
# Frequency domain.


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


# ------------------------------------------------------------------------------------------
# Root locus.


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


def root_locus(loop: Loop, gains, vary: str = "loop", pade_order: int = PADE_ORDER) -> np.ndarray:
    """Closed-loop poles for each gain: ``(len(gains), n)`` complex, tracked by continuity."""
    from scipy.optimize import linear_sum_assignment

    p0, p1 = locus_polynomials(loop, vary, pade_order)
    n = max(p0.size, p1.size) - 1
    out = np.full((len(gains), n), np.nan + 0j)
    prev = None
    for i, g in enumerate(np.asarray(gains, float)):
        r = np.roots(_trim(np.polyadd(p0, g * p1)))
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
        return is_stable(np.roots(_trim(np.polyadd(p0, g * p1))), axis_tol=0.0)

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


# ------------------------------------------------------------------------------------------
# Two-state vector fields (phase portraits).


def vector_field(system, params: dict, reference=None, *, t_ref: float | None = None, open_loop: bool = False):
    """The continuous closed-loop vector field ``x -> xdot`` of a plant under a static law.

    The plant's ODE (``plant.ode``, or ``A x + B u`` of a delay-free LTI plant) closed with:
    the task's P / PD law in continuous time, ``u = u_bias + kp (b r - y) - kd dy/dt`` (constant
    reference ``r`` read at ``t_ref``; ``dy/dt`` along the uncontrolled-derivative field; the
    derivative filter is ignored), clipped to ``[u_min, u_max]``; ``u = r`` for the ``none``
    controller; ``u = 0`` with ``open_loop=True``. Integral action (PI, PID) adds a state, so it
    is refused: use ``open_loop`` or a P / PD task.

    Returns:
      ``(f, info)``: ``f`` maps ``(n,)`` to ``(n,)`` (jax-traceable) and ``info`` is a short
      description of the law.
    """
    import jax
    import jax.numpy as jnp

    plant = system.plant
    pp = {k: jnp.asarray(v) for k, v in params["plant"].items()}
    dtype = jnp.result_type(float)
    if plant.ode is not None:

        def f0(x, u):
            return plant.ode(pp, x, u, jnp.zeros((plant.nu,), dtype))
    elif plant.linear is not None:
        A, B, C, D, delay = plant.linear(pp)
        if float(np.asarray(delay)) > 0:
            raise ValueError(f"plant {plant.kind!r} has dead time: it has no finite-dimensional phase portrait")

        def f0(x, u):
            return A @ x + B @ u
    else:
        raise ValueError(f"plant {plant.kind!r} has no ODE or linear model: no vector field to draw")
    r = 0.0 if reference is None else reference_value(reference, params["reference"], t_ref or 0.0)
    ctrl = system.controller
    if open_loop:
        return (lambda x: f0(x, jnp.zeros((plant.nu,), dtype))), "open loop, u = 0"
    if ctrl.kind == "none":
        return (lambda x: f0(x, jnp.full((plant.nu,), r, dtype))), f"open loop, u = r = {r:g}"
    pid = pid_of(ctrl, params["controller"])
    if pid.ki != 0:
        raise ValueError(
            f"controller {ctrl.kind!r} has integral action (ki = {pid.ki:g}): the closed loop has a third "
            "state; draw the plant alone (open_loop) or use a P / PD controller"
        )
    cp = params["controller"]
    bw = float(np.asarray(cp.get("b_weight", 1.0)))
    ub = float(np.asarray(cp.get("u_bias", 0.0)))
    lo = float(np.asarray(cp.get("u_min", -np.inf)))
    hi = float(np.asarray(cp.get("u_max", np.inf)))

    def f(x):
        y = plant.observe(pp, x)
        u_p = ub + pid.kp * (bw * r - y)
        ydot = jax.jvp(lambda xx: plant.observe(pp, xx), (x,), (f0(x, u_p),))[1]
        u = jnp.clip(u_p - pid.kd * ydot, lo, hi)
        return f0(x, u)

    law = f"u = {ub:g} + {pid.kp:g} ({bw:g} r - y)" + (f" - {pid.kd:g} dy/dt" if pid.kd else "") + f", r = {r:g}"
    return f, law


def fixed_points(f, starts, *, iters: int = 40, tol: float = 1e-7):
    """Equilibria of a vector field found by Newton's method from ``starts`` (``(m, n)``).

    Returns ``[(x, eigenvalues, kind)]`` with ``kind`` one of ``stable_node``, ``stable_focus``
    (repeated real eigenvalue), ``stable_spiral``, ``centre``, ``saddle``, ``unstable_node``,
    ``unstable_spiral``, ``degenerate``; duplicates (within ``1e-4`` of the span) are merged.
    """
    import jax
    import jax.numpy as jnp

    J = jax.jit(jax.jacfwd(f))
    F = jax.jit(f)
    starts = np.asarray(starts, float)
    span = max(float(np.ptp(starts)), 1e-9)
    found = []
    for x in starts:
        x = jnp.asarray(x, jnp.result_type(float))
        for _ in range(iters):
            dx = jnp.linalg.lstsq(J(x), F(x))[0]
            x = x - dx
            if float(jnp.max(jnp.abs(dx))) < tol * span:
                break
        xn = np.asarray(x, float)
        if not np.all(np.isfinite(xn)) or np.max(np.abs(np.asarray(F(x)))) > 1e-5 * (1 + span):
            continue
        if np.any(xn < starts.min(0) - 1e-9) or np.any(xn > starts.max(0) + 1e-9):
            continue
        if any(np.max(np.abs(xn - y)) < 1e-4 * span for y, _, _ in found):
            continue
        ev = np.linalg.eigvals(np.asarray(J(x), float))
        found.append((xn, ev, _fixed_point_kind(ev)))
    return found


def _fixed_point_kind(ev):
    ev = np.asarray(ev, complex)
    scale = max(np.max(np.abs(ev)), 1e-12)
    re, im = ev.real, ev.imag
    tol = 1e-6 * scale
    if ev.size != 2:
        return "stable" if np.all(re < -tol) else ("unstable" if np.any(re > tol) else "degenerate")
    if np.any(np.abs(ev) <= tol):
        return "degenerate"
    if np.all(np.abs(im) > tol):
        if np.all(np.abs(re) <= tol):
            return "centre"
        return "stable_spiral" if np.all(re < 0) else "unstable_spiral"
    if re[0] * re[1] < 0:
        return "saddle"
    if abs(re[0] - re[1]) <= 1e-3 * scale:
        return "stable_focus" if np.all(re < 0) else "unstable_focus"
    return "stable_node" if np.all(re < 0) else "unstable_node"


# ------------------------------------------------------------------------------------------
# The whole report.


def analyze_loop(loop: Loop, *, pade_order: int = PADE_ORDER, critical_tol: float = CRITICAL_TOL) -> dict:
    """Every linear-analysis quantity of a loop as plain Python values (``inf`` / ``nan`` kept).

    Keys: ``characteristic_polynomial`` (monic, highest power first), ``poles`` (``[re, im]``
    pairs), ``stable``, ``routh`` (rows, first_column, sign_changes, special, verdict),
    ``damping_ratio``, ``natural_frequency``, ``classification`` (a name in
    :data:`jaxctrl.CLASSES`), ``gain_margin`` (absolute), ``phase_margin`` (deg),
    ``phase_crossover_frequency``, ``gain_crossover_frequency`` (rad/s), ``ms``, and ``model``
    (how the loop was modelled: plant and controller transfer functions, dead time, Pade order,
    linearisation point, poles cancelled by loop zeros, the frequency of Ms, notes).
    """
    char = characteristic_polynomial(loop, pade_order)
    pl = poles(char)
    num_l = _trim(loop_tf(loop, pade_order)[0])
    zl = np.roots(num_l) if num_l.size > 1 else np.zeros(0)
    zeta, wn, cls = dominant(pl, zeros=zl, critical_tol=critical_tol)
    canc = pl[cancelled(pl, zl)]
    rh = routh_hurwitz(char)
    m = margins(loop)
    nc, dc = controller_tf(loop.pid)
    model = {
        "plant_kind": loop.plant.kind,
        "plant_num": loop.plant.num.tolist(),
        "plant_den": loop.plant.den.tolist(),
        "controller": dict(loop.pid._asdict()),
        "controller_num": nc.tolist(),
        "controller_den": dc.tolist(),
        "delay": loop.delay,
        "delay_model": (
            f"exact e^(-s theta) in the frequency domain; Pade [{pade_order}/{pade_order}] "
            "for the polynomial, poles, Routh table and damping"
        )
        if loop.delay > 0
        else "none",
        "pade_order": pade_order if loop.delay > 0 else None,
        "linearisation": None
        if loop.plant.x_eq is None
        else {"x_eq": loop.plant.x_eq.tolist(), "u_eq": loop.plant.u_eq.tolist()},
        "cancelled_poles": [[float(p.real), float(p.imag)] for p in canc],
        "ms_frequency": m.ms_frequency,
        "critical_tol": critical_tol,
        "notes": list(loop.notes),
    }
    return {
        "characteristic_polynomial": char.tolist(),
        "poles": [[float(p.real), float(p.imag)] for p in pl],
        "stable": is_stable(pl),
        "routh": rh._asdict(),
        "damping_ratio": zeta,
        "natural_frequency": wn,
        "classification": cls,
        "gain_margin": m.gain_margin,
        "phase_margin": m.phase_margin,
        "phase_crossover_frequency": m.phase_crossover_frequency,
        "gain_crossover_frequency": m.gain_crossover_frequency,
        "ms": m.ms,
        "model": model,
    }


def analyze(
    system,
    params: dict,
    reference=None,
    *,
    t_ref: float | None = None,
    control_period: float | None = None,
    sample_delay: bool = False,
    pade_order: int = PADE_ORDER,
    critical_tol: float = CRITICAL_TOL,
) -> dict:
    """Linear analysis of a closed loop (see :func:`analyze_loop` for the keys).

    Args:
      system, params, reference: as for :func:`jaxctrl.rollout`.
      t_ref: time at which the reference gives the linearisation point (s).
      control_period, sample_delay: see :func:`loop_of`.
      pade_order: order of the Pade approximant used for the poles when there is dead time.
      critical_tol: tolerance on ``|zeta - 1|`` for ``critically_damped``.
    """
    loop = loop_of(system, params, reference, t_ref=t_ref, control_period=control_period, sample_delay=sample_delay)
    return analyze_loop(loop, pade_order=pade_order, critical_tol=critical_tol)


__all__ = [
    "Loop",
    "Margins",
    "PID",
    "PlantModel",
    "Routh",
    "analyze",
    "analyze_loop",
    "characteristic_polynomial",
    "controller_tf",
    "critical_gain",
    "crossings",
    "dominant",
    "cancelled",
    "fixed_points",
    "ignorable",
    "frequency_grid",
    "frequency_response",
    "is_stable",
    "locus_polynomials",
    "loop_of",
    "loop_tf",
    "margins",
    "operating_point",
    "pade",
    "pid_of",
    "plant_model",
    "poles",
    "reference_value",
    "root_locus",
    "routh_hurwitz",
    "stability_boundaries",
    "vector_field",
]
