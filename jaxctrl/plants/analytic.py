"""Analytic plants: closed-form ODEs integrated at the physics step.

Each factory returns a :class:`jaxctrl.Plant` whose ``params`` hold the physical constants
(field names as in task files) and ``x0``, the initial state. Unless a plant says otherwise
the disturbance ``d`` is a load added to the input: the plant sees ``u + d``.

Sign and state conventions (``y`` is what the controller compares with the reference):

============================  ========================  =====================================
kind                          state ``x0``              output ``y``
============================  ========================  =====================================
first_order                   ``[x]``                   ``[x]``
double_integrator             ``[x, v]``                ``[x]``
mass_spring_damper            ``[x, v]``                ``[x]``
pendulum                      ``[theta, omega]``        ``[theta]`` (0 = hanging down)
single_joint                  ``[theta, omega]``        ``[theta]`` (0 = horizontal)
cart_slope                    ``[s, v]``                ``[v]`` (speed)
hvac                          ``[T]``                   ``[T]``
unicycle                      ``[x, y, heading]``       ``[distance to wall y=0, heading]``
============================  ========================  =====================================

Friction in the mechanical plants (``double_integrator``, ``mass_spring_damper``, ``pendulum``,
``single_joint``): viscous (``b`` / ``damping``, in the vector field ``plant.ode``) and dry
friction, ``coulomb`` (sliding) and ``static`` (breakaway, ``>= coulomb``), applied by
:func:`stick_slip` after each integrator step. Dry friction is not part of ``plant.ode``, which
stays the smooth part used for linearisation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxctrl import _surrogate as sg
from jaxctrl import registry as _R
from jaxctrl._types import Plant
from jaxctrl.plants import _integrators as integ
from jaxctrl.plants import _state as _st


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _checks(kind, **rules):
    """Validate a factory's physical parameters: ``name=(value, rule, what)``, rule one of
    ``"positive"`` (> 0), ``"nonnegative"`` (>= 0) or ``"finite"``; raises :class:`ConfigError`."""
    for name, (value, rule, what) in rules.items():
        getattr(_R, rule)(kind, name, value, what)


def ode_plant(
    f,
    observe,
    params,
    *,
    nu: int,
    ny: int,
    kind: str,
    integrator: str = "rk4",
    n_pos: int | None = None,
    linear=None,
    friction=None,
    gradient: str = "exact",
    gradient_width: float = 0.1,
    components: bool = False,
) -> Plant:
    """Build a plant from continuous dynamics ``xdot = f(params, x, u, d)``.

    Args:
      f: the vector field; ``x`` of shape ``(n,)``, ``u`` and ``d`` of shape ``(nu,)``.
      observe: ``(params, x) -> (ny,)``.
      params: default parameters; must contain ``x0`` of shape ``(n,)``.
      integrator: ``"rk4"`` (default), ``"euler"``, ``"semi_implicit"`` (mechanical plants
        with ``x = [q, v]``, needs ``n_pos``) or ``"zoh"`` (LTI plants, needs ``linear``).
      linear: ``params -> (A, B, C, D)`` for LTI plants (continuous time).
      friction: ``params -> (M, coulomb, static)`` for a one-degree-of-freedom mechanical plant
        ``x = [q, v]`` with inertia ``M``: adds dry friction by :func:`stick_slip` after each
        step (``f`` is then the smooth part, without dry friction).
      gradient, gradient_width: surrogate for the stick decision (see :func:`stick_slip`).
      components: ``f`` and ``observe`` take the state as a tuple of ``n`` arrays of shape
        ``(1,)`` (``x[0]``, ``x[1]``, ...) and ``f`` returns such a tuple; read inputs as
        ``u[0:1]``. The plant carries its state that way in any case (see
        :mod:`jaxctrl.plants._state`); writing ``f`` on components avoids the stacking and
        slicing of a flat vector at every stage, which lets XLA fuse an unrolled loop into one
        kernel (the built-in plants are written so; several times faster under ``vmap``).

    The returned plant's state is the component tuple; ``plant.ode`` takes and returns flat
    ``(n,)`` arrays and ``plant.observe`` takes either.
    """
    if integrator not in integ.INTEGRATORS:
        raise ValueError(f"plant {kind!r}: integrator must be one of {integ.INTEGRATORS}, got {integrator!r}")
    if integrator == "semi_implicit" and n_pos is None:
        raise ValueError(f"plant {kind!r}: semi_implicit needs a mechanical state [q, v]; use rk4 or euler")
    if integrator == "zoh" and linear is None:
        raise ValueError(f"plant {kind!r} is not linear: the exact 'zoh' integrator needs an LTI plant")
    if components:
        fc = f

        def obs(p, xs):  # the state, or a flat (n,) vector (linearisation)
            return observe(p, xs if isinstance(xs, tuple) else _st.split(xs))

    else:

        def fc(p, xs, u, d):
            return _st.split(f(p, _st.join(xs), u, d))

        def obs(p, xs):
            return observe(p, _st.join(xs) if isinstance(xs, tuple) else xs)

    def ode(p, x, u, d):
        return _st.join(fc(p, _st.split(x), u, d))

    def init(p):
        return _st.split(_f(p["x0"]))

    if integrator == "zoh":

        def prepare(p, dt):
            A, B, _, _ = linear(p)
            Ad, Bd = integ.zoh(A, B, dt)
            return {**p, "_Ad": Ad, "_Bd": Bd}

        def step(p, x, u, d, dt):
            del dt
            return integ.axpy(integ.matvec(p["_Ad"], x), integ.matvec(p["_Bd"], _st.split(u + d)), 1.0)

    else:
        prepare = Plant._field_defaults["prepare"]

        def step(p, x, u, d, dt):
            return integ.integrate(integrator, fc, p, x, u, d, dt, n_pos)

    if friction is not None:
        sg.check(gradient, f"plant {kind!r}")
        smooth_step = step

        def step(p, x, u, d, dt):
            M, coulomb, static = friction(p)
            k1 = fc(p, x, u, d)  # the applied force below; reused as the integrator's first stage
            if integrator == "zoh":
                x_new = smooth_step(p, x, u, d, dt)
            else:
                x_new = integ.integrate(integrator, fc, p, x, u, d, dt, n_pos, k1)
            return stick_slip(x, x_new, k1[1] * M, M, coulomb, static, dt, gradient, gradient_width)

    lin = None if linear is None else (lambda p: (*linear(p), jnp.zeros(())))
    return Plant(init, step, obs, params, nu, ny, kind, prepare, lin, ode)


def stick_slip(x, x_new, force, M, coulomb, static, dt, gradient="exact", gradient_width=0.1):
    """Dry friction over one step of a 1-DOF mechanical state ``x = [q, v]``; returns ``(q, v)``.

    ``x`` and ``x_new`` may be ``(2,)`` arrays or ``(q, v)`` component tuples; the result is a
    tuple of components of the same shape as ``x[0]``.
    ``x_new`` is the step without dry friction (any integrator), ``force`` the applied
    generalised force at the start of the step without dry friction (inputs, springs, gravity,
    viscous: ``M`` times the smooth acceleration). A velocity-stepping (Karnopp-style) rule that
    sees the whole step, so it neither chatters nor injects energy at any ``dt``:

    * sliding (``v != 0``) and still sliding at the end of the step: the Coulomb force
      ``coulomb`` opposes the motion for the whole step;
    * sliding, but the velocity would reach zero within the step (at ``t_c``, linear in the
      step): the joint stops there if ``|force| <= static`` (it sticks, ``v = 0``); otherwise it
      reverses, with Coulomb friction opposing the new direction for the rest of the step;
    * at rest (``v = 0``): it stays at rest (position held exactly) while
      ``|force| <= static``, and breaks away with Coulomb friction opposing ``force`` once
      ``|force|`` exceeds it.

    ``static`` below ``coulomb`` is taken as ``coulomb``; with both zero the step is ``x_new``
    unchanged (bit for bit). Gradient surrogates for the stick decision (margin
    ``static - |force|``): smooth, a logistic blend between the stuck and slipping states of
    width ``gradient_width * static``; straight-through, the tangents of the slipping state (as
    if the joint had broken away), so a gain that pushes harder sees a gradient.
    """
    q, v = x[0], x[1]
    q1, v1 = x_new[0], x_new[1]
    fs = jnp.maximum(static, coulomb)
    moving = v != 0
    # Friction opposes the motion, or at rest the applied force (breakaway).
    sgn = jnp.where(moving, jnp.sign(v), jnp.sign(force))
    dvf = dt * coulomb / M  # velocity Coulomb friction removes over a whole step
    v_slide = v1 - sgn * dvf
    q_slide = q1 - sgn * (0.5 * dt) * dvf
    # The velocity would reach zero within the step (or a breakaway would not overcome friction).
    stop = v_slide * sgn <= 0
    cross = moving & stop
    tc = jnp.where(cross, dt * v / jnp.where(cross, v - v_slide, 1.0), 0.0)  # time of v = 0
    q_stop = q + 0.5 * v * tc
    # Reversal after t_c: friction flips for the rest of the step.
    a_f = sgn * coulomb / M
    v_rev = v1 + a_f * (dt - 2.0 * tc)
    q_rev = q1 + a_f * ((dt - tc) ** 2 - 0.5 * dt**2)
    rev_ok = cross & (v_rev * sgn < 0)
    can_stick = (stop | ~moving) & (fs > 0)
    active = (fs > 0) | (coulomb > 0)
    if gradient == "exact":
        # Scalar selects (several times faster under vmap than selecting stacked states).
        keep = (can_stick & (jnp.abs(force) <= fs)) | (stop & ~rev_ok)
        qn = jnp.where(keep, q_stop, jnp.where(cross, q_rev, q_slide))
        vn = jnp.where(keep, jnp.zeros_like(v), jnp.where(cross, v_rev, v_slide))
        return jnp.where(active, qn, q1), jnp.where(active, vn, v1)
    z = jnp.zeros_like(v)
    # (q, v) stacked on a last axis, so the per-component flags broadcast over it.
    hold_state = jnp.stack([q_stop, z], axis=-1)
    raw = jnp.stack([jnp.where(cross, q_rev, q_slide), jnp.where(cross, v_rev, v_slide)], axis=-1)
    slip_state = jnp.where((~stop | rev_ok)[..., None], raw, hold_state)
    margin = jnp.where(can_stick, fs - jnp.abs(force), -jnp.inf)[..., None]
    w = gradient_width * sg.positive_scale(fs)
    w = w[..., None] if jnp.ndim(w) else w

    def exact(margin, hold, slip, raw, w):
        return jnp.where(margin >= 0, hold, slip)

    def smooth(margin, hold, slip, raw, w):
        g = jax.nn.sigmoid(margin / w)
        return raw + g * (hold - raw)

    def straight(margin, hold, slip, raw, w):
        return raw

    out = sg.surrogate(exact, smooth, straight, gradient)(margin, hold_state, slip_state, raw, w)
    return jnp.where(active, out[..., 0], q1), jnp.where(active, out[..., 1], v1)


def _first(p, x):
    """Output the first state component."""
    return x[0]


def first_order(a=-1.0, b=1.0, x0=0.0, integrator="rk4") -> Plant:
    """``dx/dt = a x + b (u + d)``: a tank, or a velocity-controlled joint (``a = 0``)."""
    _checks("first_order", a=(a, "finite", ""), b=(b, "finite", ""), x0=(x0, "finite", "initial state"))

    def linear(p):
        return (jnp.reshape(p["a"], (1, 1)), jnp.reshape(p["b"], (1, 1)), jnp.ones((1, 1)), jnp.zeros((1, 1)))

    def f(p, x, u, d):
        return (p["a"] * x[0] + p["b"] * (u[0:1] + d[0:1]),)

    params = {"a": _f(a), "b": _f(b), "x0": jnp.atleast_1d(_f(x0))}
    return ode_plant(
        f, _first, params, nu=1, ny=1, kind="first_order", integrator=integrator, linear=linear, components=True
    )


def _friction_params(params, coulomb, static, friction):
    """Add ``coulomb`` / ``static`` to ``params`` if friction is on (auto: either non-zero)."""
    on = (float(coulomb) != 0.0 or float(static) != 0.0) if friction is None else bool(friction)
    if on:
        _R.nonnegative("friction", "coulomb", coulomb, "sliding friction")
        _R.nonnegative("friction", "static", static, "breakaway friction")
        if float(static) and float(static) < float(coulomb):
            raise ValueError(f"friction: static ({static}) must be >= coulomb ({coulomb}): it is the breakaway force")
        params = {**params, "coulomb": _f(coulomb), "static": _f(static)}
    return params, on


def _joint(kind, f, params, inertia, integrator, friction, gradient, gradient_width, linear=None) -> Plant:
    """A one-degree-of-freedom mechanical plant ``x = (q, v)``, output ``q``, with ``inertia(p)``
    for dry friction (when ``friction``)."""
    fr = (lambda p: (inertia(p), p["coulomb"], p["static"])) if friction else None
    return ode_plant(
        f,
        _first,
        params,
        nu=1,
        ny=1,
        kind=kind,
        integrator=integrator,
        n_pos=1,
        linear=linear,
        friction=fr,
        gradient=gradient,
        gradient_width=gradient_width,
        components=True,
    )


def _second_order(kind, params, coeffs, integrator, friction=False, gradient="exact", gradient_width=0.1) -> Plant:
    """``m x'' + b x' + k x = u + d`` with ``(m, b, k) = coeffs(params)``; output ``x``."""

    def linear(p):
        m, b, k = coeffs(p)
        A = jnp.array([[0.0, 1.0], [0.0, 0.0]]) + jnp.array([[0.0, 0.0], [-1.0, 0.0]]) * k / m
        A = A + jnp.array([[0.0, 0.0], [0.0, -1.0]]) * b / m
        B = jnp.array([[0.0], [1.0]]) / m
        return A, B, jnp.array([[1.0, 0.0]]), jnp.zeros((1, 1))

    def f(p, x, u, d):
        m, b, k = coeffs(p)
        return x[1], (u[0:1] + d[0:1] - b * x[1] - k * x[0]) / m

    return _joint(kind, f, params, lambda p: coeffs(p)[0], integrator, friction, gradient, gradient_width, linear)


_FRICTION_DOC = """

    Dry friction (see :func:`stick_slip`): ``coulomb`` (sliding) and ``static`` (breakaway,
    ``>= coulomb``), in units of the input; the fields exist in ``params`` when either is
    non-zero or ``friction=True``. ``gradient`` picks the surrogate of the stick decision."""


def double_integrator(
    m=1.0,
    x0=(0.0, 0.0),
    integrator="rk4",
    *,
    b=0.0,
    coulomb=0.0,
    static=0.0,
    friction=None,
    gradient="exact",
    gradient_width=0.1,
) -> Plant:
    """``m x'' + b x' = u + d`` (acceleration control: a rocket, a mass pushed by a force).

    ``b`` is viscous friction (default 0: the ideal double integrator)."""
    _checks(
        "double_integrator",
        m=(m, "positive", "a mass"),
        b=(b, "nonnegative", "a viscous damping"),
        x0=(x0, "finite", "initial state"),
    )
    params, on = _friction_params({"m": _f(m), "b": _f(b), "x0": _f(x0) * jnp.ones(2)}, coulomb, static, friction)
    return _second_order(
        "double_integrator", params, lambda p: (p["m"], p["b"], 0.0), integrator, on, gradient, gradient_width
    )


def mass_spring_damper(
    m=1.0,
    b=1.0,
    k=1.0,
    x0=(0.0, 0.0),
    integrator="rk4",
    *,
    coulomb=0.0,
    static=0.0,
    friction=None,
    gradient="exact",
    gradient_width=0.1,
) -> Plant:
    """``m x'' + b x' + k x = u + d``; natural frequency ``sqrt(k/m)``, damping ``b / (2 sqrt(k m))``."""
    _checks(
        "mass_spring_damper",
        m=(m, "positive", "a mass"),
        b=(b, "nonnegative", "a damping"),
        k=(k, "finite", "a stiffness"),
        x0=(x0, "finite", "initial state"),
    )
    params = {"m": _f(m), "b": _f(b), "k": _f(k), "x0": _f(x0) * jnp.ones(2)}
    params, on = _friction_params(params, coulomb, static, friction)
    return _second_order(
        "mass_spring_damper", params, lambda p: (p["m"], p["b"], p["k"]), integrator, on, gradient, gradient_width
    )


double_integrator.__doc__ += _FRICTION_DOC
mass_spring_damper.__doc__ += _FRICTION_DOC


def pendulum(
    m=1.0,
    l=1.0,
    b=0.0,
    g=9.81,
    x0=(0.0, 0.0),
    integrator="rk4",
    *,
    coulomb=0.0,
    static=0.0,
    friction=None,
    gradient="exact",
    gradient_width=0.1,
) -> Plant:
    """``m l^2 theta'' + b theta' + m g l sin(theta) = u + d``; ``theta = 0`` hangs down."""
    _checks(
        "pendulum",
        m=(m, "positive", "a mass"),
        l=(l, "positive", "a link length"),
        b=(b, "nonnegative", "a damping"),
        g=(g, "finite", "gravity"),
        x0=(x0, "finite", "initial state"),
    )

    def f(p, x, u, d):
        ml2 = p["m"] * p["l"] ** 2
        acc = (u[0:1] + d[0:1] - p["b"] * x[1] - p["m"] * p["g"] * p["l"] * jnp.sin(x[0])) / ml2
        return x[1], acc

    params = {"m": _f(m), "l": _f(l), "b": _f(b), "g": _f(g), "x0": _f(x0) * jnp.ones(2)}
    params, on = _friction_params(params, coulomb, static, friction)
    return _joint("pendulum", f, params, lambda p: p["m"] * p["l"] ** 2, integrator, on, gradient, gradient_width)


def single_joint(
    inertia=1.0,
    damping=0.0,
    gravity_torque=0.0,
    x0=(0.0, 0.0),
    integrator="rk4",
    *,
    coulomb=0.0,
    static=0.0,
    friction=None,
    gradient="exact",
    gradient_width=0.1,
) -> Plant:
    """``inertia theta'' + damping theta' + gravity_torque cos(theta) = u + d`` (torque control).

    ``gravity_torque = m g r`` of the link and its load; ``theta = 0`` is horizontal, where
    gravity loads the joint most; ``gravity_torque = 0`` is motion in a horizontal plane.
    """
    _checks(
        "single_joint",
        inertia=(inertia, "positive", "an inertia"),
        damping=(damping, "nonnegative", "a damping"),
        gravity_torque=(gravity_torque, "finite", ""),
        x0=(x0, "finite", "initial state"),
    )

    def f(p, x, u, d):
        acc = (u[0:1] + d[0:1] - p["damping"] * x[1] - p["gravity_torque"] * jnp.cos(x[0])) / p["inertia"]
        return x[1], acc

    params = {
        "inertia": _f(inertia),
        "damping": _f(damping),
        "gravity_torque": _f(gravity_torque),
        "x0": _f(x0) * jnp.ones(2),
    }
    params, on = _friction_params(params, coulomb, static, friction)
    return _joint("single_joint", f, params, lambda p: p["inertia"], integrator, on, gradient, gradient_width)


pendulum.__doc__ += _FRICTION_DOC
single_joint.__doc__ += _FRICTION_DOC


def cart_slope(m=1000.0, drag=50.0, slope=0.0, g=9.81, x0=(0.0, 0.0), integrator="rk4") -> Plant:
    """Cruise control on a hill: ``m v' = u + d - drag v - m g sin(slope)``; output speed.

    ``u`` is the traction force (N), ``slope`` the road angle (rad, positive uphill).
    """
    _checks(
        "cart_slope",
        m=(m, "positive", "a mass"),
        drag=(drag, "nonnegative", "a damping"),
        slope=(slope, "finite", "rad"),
        g=(g, "finite", "gravity"),
        x0=(x0, "finite", "initial state"),
    )

    def f(p, x, u, d):
        acc = (u[0:1] + d[0:1] - p["drag"] * x[1] - p["m"] * p["g"] * jnp.sin(p["slope"])) / p["m"]
        return x[1], acc

    params = {"m": _f(m), "drag": _f(drag), "slope": _f(slope), "g": _f(g), "x0": _f(x0) * jnp.ones(2)}
    return ode_plant(
        f, lambda p, x: x[1], params, nu=1, ny=1, kind="cart_slope", integrator=integrator, n_pos=1, components=True
    )


def hvac(heat_rate=4.0, cool_rate=8.0, x0=20.0, integrator="rk4") -> Plant:
    """Thermostat room: ``dT/dt = heat_rate - cool_rate u + d`` with ``u`` clipped to ``[0, 1]``.

    ``u = 1`` is the air conditioner ON. The disturbance is a heat load added to ``dT/dt``.
    """
    _checks(
        "hvac",
        heat_rate=(heat_rate, "finite", ""),
        cool_rate=(cool_rate, "finite", ""),
        x0=(x0, "finite", "initial state"),
    )

    def f(p, x, u, d):
        return (p["heat_rate"] - p["cool_rate"] * jnp.clip(u[0:1], 0.0, 1.0) + d[0:1],)

    params = {"heat_rate": _f(heat_rate), "cool_rate": _f(cool_rate), "x0": jnp.atleast_1d(_f(x0))}
    return ode_plant(f, _first, params, nu=1, ny=1, kind="hvac", integrator=integrator, components=True)


def unicycle(v0=1.0, x0=(0.0, 1.0, 0.0), integrator="rk4") -> Plant:
    """Constant-speed unicycle beside the wall ``y = 0``: ``x' = v0 cos h, y' = v0 sin h, h' = u + d``.

    Input: turn rate (rad/s). Outputs: distance to the wall ``y`` and heading ``h`` (rad).
    """
    _checks("unicycle", v0=(v0, "finite", "speed"), x0=(x0, "finite", "initial state"))

    def f(p, x, u, d):
        h = x[2]
        return p["v0"] * jnp.cos(h), p["v0"] * jnp.sin(h), u[0:1] + d[0:1]

    params = {"v0": _f(v0), "x0": _f(x0) * jnp.ones(3)}
    return ode_plant(
        f, lambda p, x: _st.join(x[1:]), params, nu=1, ny=2, kind="unicycle", integrator=integrator, components=True
    )
