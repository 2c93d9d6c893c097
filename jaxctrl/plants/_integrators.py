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
    k1 = f(p, x, u, d) if k1 is None else k1
    k2 = f(p, axpy(x, k1, 0.5 * dt), u, d)
    k3 = f(p, axpy(x, k2, 0.5 * dt), u, d)
    k4 = f(p, axpy(x, k3, dt), u, d)
    return jax.tree.map(lambda x_, a, b, c, e: x_ + (dt / 6.0) * (a + 2.0 * b + 2.0 * c + e), x, k1, k2, k3, k4)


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


def zoh(A, B, dt):
    """Exact zero-order-hold discretisation: ``(Ad, Bd)`` with ``Ad = e^{A dt}``.

    Uses the block-matrix exponential ``expm([[A, B], [0, 0]] dt)``; differentiable in A, B.
    """
    n, m = B.shape
    top = jnp.concatenate([A, B], axis=1)
    M = jnp.concatenate([top, jnp.zeros((m, n + m), A.dtype)], axis=0)
    E = jsl.expm(M * dt)
    return E[:n, :n], E[:n, n:]
