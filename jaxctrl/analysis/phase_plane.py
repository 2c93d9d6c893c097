"""Two-state vector fields: a plant closed by a static law or left free, its equilibria and its
trajectories (the data of phase portraits)."""

from __future__ import annotations

import numpy as np

from jaxctrl.analysis.linearise import pid_of, reference_value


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


def integrate(f, starts, horizon: float, steps: int = 2000, box=None):
    """RK4 trajectories of ``xdot = f(x)`` from ``starts`` (``(m, 2)``), vmapped: ``(m, steps + 1, 2)``.

    Points after a trajectory leaves ``box`` (``(xmin, xmax, ymin, ymax)``, enlarged by half its
    size) are ``nan``, so curves stop at the frame.
    """
    import jax
    import jax.numpy as jnp

    h = horizon / steps

    def one(x0):
        def body(x, _):
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            k4 = f(x + h * k3)
            xn = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            return xn, xn

        _, xs = jax.lax.scan(body, x0, None, length=steps)
        return jnp.concatenate([x0[None], xs], axis=0)

    xs = np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(starts, jnp.result_type(float))), float)
    if box is not None:
        x0, x1, y0, y1 = box
        dx, dy = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
        out = (xs[..., 0] < x0 - dx) | (xs[..., 0] > x1 + dx) | (xs[..., 1] < y0 - dy) | (xs[..., 1] > y1 + dy)
        out |= ~np.all(np.isfinite(xs), axis=-1)
        out = np.maximum.accumulate(out, axis=1)
        xs = np.where(out[..., None], np.nan, xs)
    return xs


def open_field(plant):
    """The free vector field ``x -> f(x, u = 0, d = 0)`` of an ODE plant at its own params."""

    import jax.numpy as jnp

    p = {k: jnp.asarray(v) for k, v in plant.params.items()}
    z = jnp.zeros((plant.nu,), jnp.result_type(float))
    return lambda x: plant.ode(p, x, z, z)
