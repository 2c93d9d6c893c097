"""The loop as a linear model: a plant's SISO model (exact for LTI plants, ``jax.jacfwd`` at the
equilibrium of the reference for ODE plants), the PID's feedback-path gains, the loop.

LTI kinds give ``plant.linear(params) -> (A, B, C, D, delay)``. ODE plants are linearised at the
state and input with ``y = r`` and ``xdot = 0`` (``r`` = the reference's final value), found by
Newton's method; ignorable coordinates (no equation depends on them, e.g. a cart's position)
are left free to drift and are removed from the linear model. Everything is numpy float64.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxctrl.analysis.polynomials import _trim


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
