"""Linear time-invariant plants: transfer functions, state space, first order plus dead time.

State is ``{"x": x, "x_err": x_err, "w": (nu,), "delay": DelayState}`` (``x`` a tuple of ``n``
``(1,)`` components for ``n <= COMPONENT_STATES``, else an ``(n,)`` vector): ``w`` is the input
the plant received on its last step, used for direct feedthrough ``D`` (so ``y_k = C x_k + D
w_{k-1}``, which avoids an algebraic loop with the controller; exact when ``D = 0``). ``x_err``
(the shape of ``x``) is the rounding error of ``x``: each step adds its increment to ``x`` with
that error carried (compensated summation), so a float32 rollout converges to a fixed point as
float64 does instead of stalling where the increment falls below half an ulp.

Dead time delays the plant input (``u + d``) through a ring buffer; it is exact for delays that
are whole multiples of the physics step ``dt`` and linearly interpolated otherwise. The buffer is
sized when the plant is built (``max_delay``, default the given delay), so ``delay`` itself is a
traced parameter that sweeps and gradients may change up to that bound.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl import _delay
from jaxctrl import registry as _R
from jaxctrl._types import Plant
from jaxctrl.plants import _integrators as integ
from jaxctrl.plants import _state as _st

COMPONENT_STATES = 8  # states up to this order are carried as (1,) components


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _lti_plant(linear, params, *, n, nu, ny, kind, integrator, discrete=False, dt=None, max_delay=None):
    _R.nonnegative(kind, "delay", params.get("delay", 0.0), "a dead time, s")
    if np.ndim(params.get("delay", 0.0)):
        raise _R.bad_field(kind, "delay", f"expected one number (s), got {np.asarray(params['delay']).tolist()}")
    delay = float(np.asarray(params.get("delay", 0.0)))
    if max_delay is not None:
        _R.nonnegative(kind, "max_delay", max_delay, "s")
    max_delay = delay if max_delay is None else float(max_delay)
    if max_delay < delay:
        raise _R.bad_field(kind, "max_delay", f"expected >= delay = {delay:g} s, got {max_delay:g}")
    has_delay = max_delay > 0.0
    if has_delay and dt is None:
        raise ValueError(f"plant {kind!r}: a dead time needs the physics step: pass dt=... to size the buffer")
    length = _delay.buffer_length(max_delay, dt) if has_delay else 0
    if discrete and integrator not in ("rk4", "zoh"):
        raise ValueError(f"plant {kind!r}: a discrete state-space plant has no integrator choice")
    if integrator == "semi_implicit":
        raise ValueError(f"plant {kind!r}: semi_implicit needs a mechanical plant; use rk4, euler or zoh")
    if integrator not in integ.INTEGRATORS:
        raise ValueError(f"plant {kind!r}: integrator must be one of {integ.INTEGRATORS}, got {integrator!r}")

    # Small states are carried as (1,) components (see jaxctrl.plants._state: one fused kernel
    # per unrolled block under vmap); large ones as a flat vector with matrix products.
    comp = n <= COMPONENT_STATES

    def mv(M, x):
        return integ.matvec(M, x) if comp else M @ x

    def vec(w):
        return _st.split(w) if comp else w

    def init(p):
        x0 = _f(p["x0"])
        x = _st.split(x0) if comp else x0
        s = {"x": x, "x_err": jax.tree.map(jnp.zeros_like, x), "w": jnp.zeros((nu,), x0.dtype)}
        if has_delay:
            s["delay"] = _delay.init(jnp.zeros((nu,), x0.dtype), length)
        return s

    def f(p, x, w, _):
        A, B, _, _ = linear(p)
        return jax.tree.map(jnp.add, mv(A, x), mv(B, vec(w)))

    if integrator == "zoh" and not discrete:

        def prepare(p, dt_):
            A, _, _, _ = linear(p)
            return {**p, "_G": integ.zoh_integral(A, dt_)}

    else:
        prepare = Plant._field_defaults["prepare"]

    def step(p, s, u, d, dt_):
        w = u + d
        out = {}
        if has_delay:
            w, out["delay"] = _delay.push_read(s["delay"], w, p["delay"], dt_)
        # Every form as an increment added with its rounding error carried (x_err), so
        # float32 keeps its digits near a fixed point (see integ.compensated_add).
        x = s["x"]
        if discrete:
            A, B, _, _ = linear(p)
            dx = jax.tree.map(jnp.add, mv(A - jnp.eye(n, dtype=A.dtype), x), mv(B, vec(w)))
        elif integrator == "zoh":
            dx = mv(p["_G"], f(p, x, w, None))
        elif integrator == "euler":
            dx = jax.tree.map(lambda k: dt_ * k, f(p, x, w, None))
        else:
            dx = integ.rk4_increment(f, p, x, w, None, dt_)
        x, x_err = integ.compensated_add(x, s["x_err"], dx)
        return {"x": x, "x_err": x_err, "w": w, **out}

    def observe(p, s):
        _, _, C, D = linear(p)
        if comp:
            return _st.join(jax.tree.map(jnp.add, mv(C, s["x"]), mv(D, vec(s["w"]))))
        return C @ s["x"] + D @ s["w"]

    def lin(p):
        if discrete:
            raise ValueError(f"plant {kind!r} is discrete-time: no continuous linear model")
        return (*linear(p), p.get("delay", jnp.zeros(())))

    return Plant(init, step, observe, params, nu, ny, kind, prepare, lin)


def tf_to_ss(num, den):
    """Controllable canonical form of ``num(s) / den(s)`` (coefficients highest power first).

    Returns ``(A, B, C, D)`` as jax arrays; traced coefficients are allowed (static lengths).
    """
    num = jnp.atleast_1d(_f(num))
    den = jnp.atleast_1d(_f(den))
    n = den.shape[0] - 1
    if num.shape[0] > den.shape[0]:
        raise ValueError(f"transfer function is improper: num has {num.shape[0]} coefficients, den {den.shape[0]}")
    num = jnp.concatenate([jnp.zeros(n + 1 - num.shape[0], num.dtype), num]) / den[0]
    a = den[1:] / den[0]
    A = jnp.concatenate([-a[None, :], jnp.eye(n - 1, n, dtype=a.dtype)], axis=0)
    B = jnp.eye(n, 1, dtype=a.dtype)
    D = num[:1].reshape(1, 1)
    C = (num[1:] - a * num[0]).reshape(1, n)
    return A, B, C, D


def transfer_function(num=(1.0,), den=(1.0, 1.0), delay=0.0, *, dt=None, max_delay=None, integrator="rk4") -> Plant:
    """SISO ``G(s) = num(s) / den(s) * exp(-delay s)``; strictly proper or bi-proper.

    Args:
      num, den: polynomial coefficients, highest power first; ``len(num) <= len(den)``,
        ``len(den) >= 2``. Leading coefficient of ``den`` must be non-zero.
      delay: dead time in s (needs ``dt``).
      dt: physics step used to size the delay buffer.
    """
    kind = "transfer_function"
    for name, c in (("num", num), ("den", den)):
        _R.finite(kind, name, c, "polynomial coefficients, highest power first")
        if np.ndim(c) > 1:
            raise _R.bad_field(kind, name, f"expected a list of numbers, got {np.asarray(c).tolist()}")
    num_a, den_a = np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))
    if den_a.size < 2:
        raise _R.bad_field(kind, "den", f"expected order >= 1 (got {den_a.tolist()}); a pure gain has no state")
    if den_a[0] == 0:
        raise _R.bad_field(kind, "den", f"expected a non-zero leading coefficient, got {den_a.tolist()}")
    if num_a.size > den_a.size and np.any(num_a[: num_a.size - den_a.size] != 0):
        deg_n = num_a.size - 1 - int(np.argmax(num_a != 0))
        raise _R.bad_field(
            kind,
            "num",
            f"improper: deg num = {deg_n} > deg den = {den_a.size - 1}; "
            "expected a strictly proper or bi-proper transfer function (len(num) <= len(den))",
        )
    if num_a.size > den_a.size:  # leading zeros only: the same proper transfer function
        num_a = num_a[num_a.size - den_a.size :]
    n = den_a.size - 1
    params = {"num": _f(num_a), "den": _f(den_a), "delay": _f(delay), "x0": jnp.zeros(n)}

    def linear(p):
        return tf_to_ss(p["num"], p["den"])

    return _lti_plant(
        linear, params, n=n, nu=1, ny=1, kind="transfer_function", integrator=integrator, dt=dt, max_delay=max_delay
    )


def state_space(A, B, C, D=None, *, discrete=False, delay=0.0, dt=None, max_delay=None, integrator="rk4") -> Plant:
    """``x' = A x + B (u + d)``, ``y = C x + D (u + d)`` (or ``x_{k+1} = ...`` if ``discrete``).

    A discrete plant advances once per physics step: its sample time is the simulation ``dt``.
    """
    kind = "state_space"
    mats = {"A": A, "B": B, "C": C} if D is None else {"A": A, "B": B, "C": C, "D": D}
    for name, M in mats.items():
        try:
            a = np.asarray(M, float)
        except (TypeError, ValueError):  # ragged rows
            raise _R.bad_field(kind, name, f"expected a matrix (a list of equal-length rows), got {M!r}") from None
        if a.ndim > 2 or a.size == 0:
            raise _R.bad_field(kind, name, f"expected a non-empty matrix (a list of rows), got {a.tolist()}")
        _R.finite(kind, name, a)
    A_, B_, C_ = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C))
    n, nu, ny = A_.shape[0], B_.shape[1], C_.shape[0]
    D_ = np.zeros((ny, nu)) if D is None else np.atleast_2d(np.asarray(D, float))
    for name, M, shape in (("A", A_, (n, n)), ("B", B_, (n, nu)), ("C", C_, (ny, n)), ("D", D_, (ny, nu))):
        if M.shape != shape:
            sizes = f"n = {n} states, nu = {nu} inputs, ny = {ny} outputs"
            raise _R.bad_field(kind, name, f"has shape {M.shape}, expected {shape} ({sizes})")
    params = {"A": _f(A_), "B": _f(B_), "C": _f(C_), "D": _f(D_), "delay": _f(delay), "x0": jnp.zeros(n)}

    def linear(p):
        return p["A"], p["B"], p["C"], p["D"]

    return _lti_plant(
        linear,
        params,
        n=n,
        nu=nu,
        ny=ny,
        kind="state_space",
        integrator=integrator,
        discrete=bool(discrete),
        dt=dt,
        max_delay=max_delay,
    )


def fopdt(gain=1.0, tau=1.0, delay=0.0, *, dt=None, max_delay=None, integrator="rk4") -> Plant:
    """First order plus dead time: ``G(s) = gain exp(-delay s) / (tau s + 1)``."""
    _R.finite("fopdt", "gain", gain)
    _R.positive("fopdt", "tau", tau, "a time constant, s")
    params = {"gain": _f(gain), "tau": _f(tau), "delay": _f(delay), "x0": jnp.zeros(1)}

    def linear(p):
        return (
            jnp.reshape(-1.0 / p["tau"], (1, 1)),
            jnp.reshape(p["gain"] / p["tau"], (1, 1)),
            jnp.ones((1, 1)),
            jnp.zeros((1, 1)),
        )

    return _lti_plant(linear, params, n=1, nu=1, ny=1, kind="fopdt", integrator=integrator, dt=dt, max_delay=max_delay)
