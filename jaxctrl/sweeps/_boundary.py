"""Analytic stability of LTI loops for stability maps: characteristic polynomial + Routh-Hurwitz.

For a task whose plant is linear (``plant.linear(params)`` gives ``(A, B, C, D, delay)`` with
no dead time), whose controller is of the PID family (``p``, ``pi``, ``pd``, ``pid``, either
form, without output limits) and whose actuator and sensor are ideal, the closed loop is
linear and its stability is decided by the roots of one polynomial:

* continuous time (the controller runs at the physics step): with the plant
  ``G(s) = N(s) / D(s)`` and ``C(s) = kp + ki / s + kd s / (Tf s + 1)``, the characteristic
  polynomial is ``Dc(s) D(s) + Nc(s) N(s)`` (``C = Nc / Dc``, only the terms the controller
  kind has). For PID on the mass-damper ``M x'' + b x' = u`` (``Tf = 0``) this is the
  lecture's ``M s^3 + (b + Kd) s^2 + Kp s + Ki``.
* sampled data (``control_period`` longer than ``dt``): the plant is discretised exactly with a
  zero-order hold at the controller period ``h``, the controller is the discrete law the
  simulation runs (integral ``ki h / (z - 1)``, derivative ``kd (z - 1) / ((Tf + h) z - Tf)``),
  and the polynomial in ``z`` is mapped to ``w`` by ``z = (1 + w) / (1 - w)`` so that the
  unit disc becomes the left half-plane, where Routh-Hurwitz applies.

``N`` and ``D`` come from ``(A, B, C, D)`` without inverting anything: ``D(s) = det(sI - A)``
(Faddeev-LeVerrier) and, for one input and one output, ``N(s) = det(sI - A + BC) - det(sI - A)
+ D det(sI - A)``. The Routh array (:func:`jaxctrl.analysis.routh_stable`, the batched form of
the analysis report's Routh-Hurwitz) decides strict stability (every root in the open left
half-plane); a zero in its first column counts as not stable (a root on the boundary).
"""

from __future__ import annotations

import numpy as np

from jaxctrl.analysis.routh import routh_stable

PID_FAMILY = ("p", "pi", "pd", "pid")


def charpoly(A: np.ndarray) -> np.ndarray:
    """Characteristic polynomials ``det(sI - A)`` of ``(..., n, n)`` matrices, ``(..., n+1)``, highest first."""
    A = np.asarray(A, np.float64)
    n = A.shape[-1]
    eye = np.broadcast_to(np.eye(n), A.shape)
    coeffs = [np.ones(A.shape[:-2])]
    M = np.zeros_like(A)
    for k in range(1, n + 1):
        M = A @ M + coeffs[-1][..., None, None] * eye
        coeffs.append(-np.trace(A @ M, axis1=-2, axis2=-1) / k)
    return np.stack(coeffs, axis=-1)


def polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise product of polynomials ``(..., m)`` and ``(..., k)`` (highest first) -> ``(..., m+k-1)``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    out = np.zeros(shape + (a.shape[-1] + b.shape[-1] - 1,))
    for i in range(a.shape[-1]):
        out[..., i : i + b.shape[-1]] += a[..., i : i + 1] * b
    return out


def polyadd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise sum of polynomials (highest first), aligned at the constant term."""
    m = max(a.shape[-1], b.shape[-1])
    pad = lambda x: np.concatenate([np.zeros(x.shape[:-1] + (m - x.shape[-1],)), x], axis=-1)  # noqa: E731
    return pad(np.asarray(a, np.float64)) + pad(np.asarray(b, np.float64))


def to_w_plane(coeffs: np.ndarray) -> np.ndarray:
    """``p(z) (1 - w)^n`` at ``z = (1 + w) / (1 - w)``: unit disc -> left half-plane (highest first)."""
    c = np.asarray(coeffs, np.float64)
    n = c.shape[-1] - 1
    rows = []
    for i in range(n + 1):  # the term a_i z^(n-i) becomes a_i (1 + w)^(n-i) (1 - w)^i
        b = np.ones(1)
        for _ in range(n - i):
            b = np.polymul(b, [1.0, 1.0])
        for _ in range(i):
            b = np.polymul(b, [-1.0, 1.0])
        rows.append(b)
    return c @ np.stack(rows)


def schur_stable(coeffs) -> np.ndarray:
    """Every root strictly inside the unit circle (Routh-Hurwitz after the w-transform)."""
    w = to_w_plane(coeffs)
    # A root at z = -1 lowers the degree in w (a root at infinity): it is on the boundary.
    lead_ok = np.abs(w[..., 0]) > 1e-12 * np.max(np.abs(w), axis=-1)
    return routh_stable(w) & lead_ok


def plant_polynomials(A, B, C, D):
    """``(N, D)`` of a SISO state-space model, batched ``(..., n, n)`` etc.; both ``(..., n+1)``."""
    A, B, C, D = (np.asarray(x, np.float64) for x in (A, B, C, D))
    den = charpoly(A)
    cl = charpoly(A - B @ C)
    num = cl - den + D[..., 0, 0][..., None] * den
    return num, den


def _zoh(A, B, h):
    from scipy.linalg import expm

    n, m = A.shape[-1], B.shape[-1]
    M = np.zeros(A.shape[:-2] + (n + m, n + m))
    M[..., :n, :n] = A * h
    M[..., :n, n:] = B * h
    E = expm(M)
    return E[..., :n, :n], E[..., :n, n:]


def controller_polynomials(kind, kp, ki, kd, tf, h=None):
    """``(Nc, Dc)`` of the PID-family law: continuous if ``h`` is None, else in ``z`` at period ``h``."""
    kp, ki, kd, tf = np.broadcast_arrays(*(np.asarray(x, np.float64) for x in (kp, ki, kd, tf)))
    one, zero = np.ones_like(kp), np.zeros_like(kp)
    st = lambda *cs: np.stack(cs, axis=-1)  # noqa: E731
    if h is None:
        dint, dder = st(one, zero), st(tf, one)  # s, Tf s + 1
        nint, nder = st(zero, ki), st(kd, zero)  # ki, kd s
    else:
        dint, dder = st(one, -one), st(tf + h, -tf)  # z - 1, (Tf + h) z - Tf
        nint, nder = st(zero, ki * h), st(kd, -kd)  # ki h, kd (z - 1)
    has_i, has_d = kind in ("pi", "pid"), kind in ("pd", "pid")
    den = st(one)
    if has_i:
        den = polymul(den, dint)
    if has_d:
        den = polymul(den, dder)
    num = kp[..., None] * den
    if has_i:
        num = polyadd(num, polymul(nint, dder) if has_d else nint)
    if has_d:
        num = polyadd(num, polymul(nder, dint) if has_i else nder)
    return num, den


def loop_stable(A, B, C, D, kind, kp, ki, kd, tf, h=None) -> np.ndarray:
    """Strict stability of plant ``(A, B, C, D)`` under the PID-family law (batched; see module doc).

    Args:
      A, B, C, D: ``(..., n, n)``, ``(..., n, 1)``, ``(..., 1, n)``, ``(..., 1, 1)`` continuous-time model.
      kind: ``"p"``, ``"pi"``, ``"pd"`` or ``"pid"`` (which terms the law has).
      kp, ki, kd, tf: gains and derivative filter time constant (s), broadcastable ``(...)``.
      h: controller period (s) for the sampled-data loop; ``None`` for continuous time.
    """
    if kind not in PID_FAMILY:
        raise ValueError(f"loop_stable: controller kind must be one of {PID_FAMILY}, got {kind!r}")
    A, B = np.asarray(A, np.float64), np.asarray(B, np.float64)
    if h is not None:
        A, B = _zoh(A, B, h)
    num, den = plant_polynomials(A, B, C, D)
    nc, dc = controller_polynomials(kind, kp, ki, kd, tf, h)
    char = polyadd(polymul(dc, den), polymul(nc, num))
    return routh_stable(char) if h is None else schur_stable(char)


def not_applicable(task) -> str | None:
    """Why the loop of ``task`` has no analytic boundary here, or ``None`` if it has one."""
    system = task.system
    if system.plant.linear is None:
        return f"plant {system.plant.kind!r} is not linear"
    if system.controller.kind not in PID_FAMILY:
        return f"controller {system.controller.kind!r} is not of the PID family"
    if system.plant.nu != 1 or system.plant.ny != 1:
        return "only single-input single-output loops"
    if system.actuator.kind != "identity" or system.sensor.kind != "identity":
        return "the actuator or sensor is not ideal"
    pc = task.params["controller"]
    lo, hi = (np.asarray(pc.get(k, np.inf * s)) for k, s in (("u_min", -1), ("u_max", 1)))
    if np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)):
        return "the controller output is limited (u_min / u_max)"
    return None


def task_stable(task, values: dict, axes) -> np.ndarray | None:
    """Analytic stability at points of a sweep, or ``None`` if the loop has no analytic boundary.

    Args:
      task: the swept task.
      values: ``{axis name: (B,) array}`` for the axes in ``axes``; other parameters keep the
        task's values.
      axes: the :class:`Axis` objects named in ``values``.

    Returns:
      ``(B,)`` bool, or ``None`` (dead time, non-linear plant or controller, limits, ...).
    """
    import jax
    import jax.numpy as jnp

    from jaxctrl.controllers import gains

    if not_applicable(task) is not None:
        return None
    system = task.system
    # A standard-form PID holds K, Ti, Td (jaxctrl.controllers.pid); a task file also says so.
    form = (task.config or {}).get("controller", {}).get("form")
    form = form or ("standard" if "K" in task.params["controller"] else "parallel")

    def one(vals):
        p = task.params
        for ax in axes:
            leaf = task.get(p, ax.path)
            v = jnp.asarray(vals[ax.name], jnp.result_type(leaf))
            p = task.set(p, ax.path, v if ax.index is None else leaf.at[ax.index].set(v))
        A, B, C, D, delay = system.plant.linear(p["plant"])
        kp, ki, kd = gains(p["controller"], form)
        tf = p["controller"].get("derivative_filter", jnp.zeros(()))
        return A, B, C, D, jnp.max(delay), kp, ki, kd, tf

    vals = {ax.name: jnp.asarray(np.asarray(values[ax.name])) for ax in axes}
    A, B, C, D, delay, kp, ki, kd, tf = (np.asarray(x, np.float64) for x in jax.jit(jax.vmap(one))(vals))
    if np.any(delay > 0):
        return None
    n_sub = round((task.control_period or task.dt) / task.dt)
    h = None if n_sub == 1 else n_sub * task.dt
    return loop_stable(A, B, C, D, system.controller.kind, kp, ki, kd, tf, h)
