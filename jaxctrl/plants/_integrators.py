"""Fixed-step integrators for ``xdot = f(params, x, u, d)`` and exact ZOH discretisation.

``rk4`` and ``euler`` take any pytree state (a flat array, or the tuple of ``(1,)`` components
the analytic plants carry, see :mod:`jaxctrl.plants._state`); ``semi_implicit`` takes the
component tuple ``(q_1, ..., q_npos, v_1, ...)``. Each takes ``k1``, the vector field at ``x``
when the caller has already evaluated it (dry friction needs it as the applied force).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

INTEGRATORS = ("rk4", "euler", "semi_implicit", "zoh")


def axpy(x, k, s):
    """``x + s k`` leaf by leaf."""
    return jax.tree.map(lambda a, b: a + s * b, x, k)


def euler(f, p, x, u, d, dt, k1=None):
    return axpy(x, f(p, x, u, d) if k1 is None else k1, dt)


def rk4(f, p, x, u, d, dt, k1=None):
    return jax.tree.map(jnp.add, x, rk4_increment(f, p, x, u, d, dt, k1))


def rk4_increment(f, p, x, u, d, dt, k1=None):
    """The RK4 step's increment ``x_{k+1} - x_k`` (before it is added to ``x``)."""
    k1 = f(p, x, u, d) if k1 is None else k1
    k2 = f(p, axpy(x, k1, 0.5 * dt), u, d)
    k3 = f(p, axpy(x, k2, 0.5 * dt), u, d)
    k4 = f(p, axpy(x, k3, dt), u, d)
    return jax.tree.map(lambda a, b, c, e: (dt / 6.0) * (a + 2.0 * b + 2.0 * c + e), k1, k2, k3, k4)


def compensated_add(x, err, dx):
    """``x + dx`` for a state carried as its rounded value ``x`` and rounding error ``err``
    (leaf by leaf; the state is ``x + err``): ``(x_new, err_new)``.

    Near a fixed point the increment of a step falls below half an ulp of ``x`` and a plain
    ``x + dx`` stalls (float32: ``x = 1`` moves only by increments above 6e-8). Here the
    increment and the carried error are added together, and the rounding error of that sum,
    exact by Knuth's TwoSum, is carried to the next step, so the small increments accumulate
    as in exact arithmetic. Six flops per component; the derivative of ``err_new`` is zero,
    so tangents and cotangents are those of ``x + dx``.
    """
    y = jax.tree.map(jnp.add, dx, err)
    s = jax.tree.map(jnp.add, x, y)

    def error(a, b, s_):
        bp = s_ - a
        return (a - (s_ - bp)) + (b - bp)

    return s, jax.tree.map(error, x, y, s)


def semi_implicit(f, p, x, u, d, dt, n_pos, k1=None):
    """Symplectic Euler for mechanical states ``x = (q..., v...)`` with ``qdot = v``."""
    xdot = f(p, x, u, d) if k1 is None else k1
    v = axpy(tuple(x[n_pos:]), tuple(xdot[n_pos:]), dt)
    return axpy(tuple(x[:n_pos]), v, dt) + v


def integrate(name, f, p, x, u, d, dt, n_pos=None, k1=None):
    """One step of the integrator ``name`` (``rk4``, ``euler`` or ``semi_implicit``)."""
    if name == "rk4":
        return rk4(f, p, x, u, d, dt, k1)
    if name == "euler":
        return euler(f, p, x, u, d, dt, k1)
    return semi_implicit(f, p, x, u, d, dt, n_pos, k1)


def matvec(A, xs):
    """``A @ x`` for a component tuple ``xs``: a tuple of ``(1,)`` rows (unrolled sums)."""
    n = len(xs)
    return tuple(sum(A[i, j] * xs[j] for j in range(n)) for i in range(A.shape[0]))


def zoh_integral(A, dt):
    """``Gamma = integral_0^dt e^{A s} ds``, so that the exact zero-order-hold step of
    ``x' = A x + B u`` is ``x + Gamma (A x + B u)`` (``e^{A dt} = I + Gamma A``).

    Written as an increment, the step keeps its fixed point (``A x + B u = 0``) exactly in
    any precision and adds a small correction to ``x`` (see :func:`compensated_add`), where
    ``e^{A dt} x + B_d u`` rounds ``e^{A dt}`` near ``I`` and loses digits. From the block
    exponential ``expm([[A, I], [0, 0]] dt)``; differentiable in ``A``.
    """
    n = A.shape[0]
    top = jnp.concatenate([A, jnp.eye(n, dtype=A.dtype)], axis=1)
    M = jnp.concatenate([top, jnp.zeros((n, 2 * n), A.dtype)], axis=0)
    return jsl.expm(M * dt)[:n, n:]


def zoh(A, B, dt):
    """Exact zero-order-hold discretisation: ``(Ad, Bd)`` with ``Ad = e^{A dt}``.

    Uses the block-matrix exponential ``expm([[A, B], [0, 0]] dt)``; differentiable in A, B.
    """
    n, m = B.shape
    top = jnp.concatenate([A, B], axis=1)
    M = jnp.concatenate([top, jnp.zeros((m, n + m), A.dtype)], axis=0)
    E = jsl.expm(M * dt)
    return E[:n, :n], E[:n, n:]
