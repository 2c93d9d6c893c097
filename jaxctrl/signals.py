"""References and disturbances: pure functions of time over a params dict.

All signals are causal: they are taken as zero before ``t = 0`` (where they are never evaluated),
so a ``constant`` reference is a step applied at ``t = 0`` (a controller that differentiates the
error sees it).
Values are ``(n,)`` arrays; scalar fields give ``n = 1``, list fields give one channel per entry.
"""

from __future__ import annotations

import inspect

import jax
import jax.numpy as jnp

from jaxctrl import registry as _registry
from jaxctrl import trajectories as _traj  # waypoint trajectories (quintic, minimum jerk)
from jaxctrl._types import RefSample, Signal


def _arr(x, dtype=None):
    return jnp.asarray(x, dtype=dtype if dtype is not None else jnp.result_type(float))


def _finite(kind, **values):
    for name, v in values.items():
        _registry.finite(kind, name, v)


def constant(value=0.0) -> Signal:
    """``s(t) = value``."""
    _registry.finite("constant", "value", value)

    def fn(p, t):
        del t
        return jnp.atleast_1d(p["value"])

    return Signal(fn, {"value": _arr(value)}, "constant")


def step(value=1.0, start=0.0, initial=0.0) -> Signal:
    """``s(t) = initial`` before ``start`` (s), ``value`` from then on."""
    _finite("step", value=value, start=start, initial=initial)

    def fn(p, t):
        return jnp.atleast_1d(jnp.where(t >= p["start"], p["value"], p["initial"]))

    return Signal(fn, {"value": _arr(value), "start": _arr(start), "initial": _arr(initial)}, "step")


def ramp(slope=1.0, start=0.0, offset=0.0) -> Signal:
    """``s(t) = offset + slope * max(t - start, 0)``; ``slope`` in units/s."""
    _finite("ramp", slope=slope, start=start, offset=offset)

    def fn(p, t):
        return jnp.atleast_1d(p["offset"] + jnp.where(t >= p["start"], p["slope"] * (t - p["start"]), 0.0))

    return Signal(fn, {"slope": _arr(slope), "start": _arr(start), "offset": _arr(offset)}, "ramp")


def sine(amplitude=1.0, frequency=1.0, offset=0.0, phase=0.0) -> Signal:
    """``s(t) = offset + amplitude * sin(2 pi frequency t + phase)``; ``frequency`` in Hz."""
    _finite("sine", amplitude=amplitude, frequency=frequency, offset=offset, phase=phase)

    def fn(p, t):
        return jnp.atleast_1d(
            p["offset"] + p["amplitude"] * jnp.sin(2 * jnp.pi * p["frequency"] * t + p["phase"])
        )

    params = {
        "amplitude": _arr(amplitude),
        "frequency": _arr(frequency),
        "offset": _arr(offset),
        "phase": _arr(phase),
    }
    return Signal(fn, params, "sine")


def circle(radius=1.0, speed=1.0, center=(0.0, 0.0), phase=0.0) -> Signal:
    """A point moving on a circle: ``s(t) = center + radius (cos a, sin a)``, ``a = phase + speed t / radius``.

    A 2-channel position reference (m) for a planar vehicle. ``radius`` (m, > 0), ``speed``
    (m/s along the circle; positive: counter-clockwise, angular rate ``speed / radius``),
    ``center`` (2,) (m), ``phase`` (rad, the angle at ``t = 0``). The reference velocity is
    tangent to the circle, so its heading is ``a + pi / 2`` (``speed > 0``).
    """
    _registry.positive("circle", "radius", radius, "m")
    _finite("circle", speed=speed, center=center, phase=phase)

    def fn(p, t):
        a = p["phase"] + p["speed"] * t / p["radius"]
        return p["center"] + p["radius"] * jnp.stack([jnp.cos(a), jnp.sin(a)])

    center = _arr(center)
    if center.shape != (2,):
        raise ValueError(f"circle: center must be 2 numbers [x, y], got {center.tolist()!r}")
    params = {"radius": _arr(radius), "speed": _arr(speed), "center": center, "phase": _arr(phase)}
    return Signal(fn, params, "circle")


def noise(std=1.0, seed=0, period=0.01, mean=0.0, channels=1) -> Signal:
    """Gaussian noise, piecewise constant over ``period`` (s): a fresh sample each period.

    The sample for interval ``k = floor(t / period)`` is drawn from
    ``fold_in(PRNGKey(seed), k)``, so the signal is a pure function of ``t``: the same seed
    gives the same signal bit for bit, and a vmap over ``seed`` gives independent draws.
    ``seed`` is an integer leaf (differentiate with respect to other leaves only).
    """
    _registry.nonnegative("noise", "std", std, "a standard deviation")
    _registry.positive("noise", "period", period, "s")
    _registry.finite("noise", "mean", mean)
    whole = (isinstance(channels, int) and not isinstance(channels, bool)) or (
        isinstance(channels, float) and channels.is_integer()
    )
    if not whole or channels < 1:
        raise _registry.bad_field("noise", "channels", f"expected a positive integer, got {channels!r}")
    channels = int(channels)

    def fn(p, t):
        k = jnp.floor(t / p["period"] + 1e-6).astype(jnp.int32)
        key = jax.random.fold_in(jax.random.PRNGKey(p["seed"]), k)
        z = jax.random.normal(key, (channels,), dtype=jnp.result_type(p["std"]))
        return p["mean"] + p["std"] * z

    params = {
        "std": _arr(std),
        "seed": jnp.asarray(seed, dtype=jnp.int32),
        "period": _arr(period),
        "mean": _arr(mean),
    }
    return Signal(fn, params, "noise")


def broadcast(signal: Signal, n: int) -> Signal:
    """``signal`` with its one channel applied to each of ``n`` channels (the same params).

    A scalar reference for an arm (``value = 0.5`` for every joint): the metrics then follow
    every joint, and the params (``reference.value``) stay the one number.
    """

    def fn(p, t):
        return jnp.broadcast_to(signal.value(p, t), (n,))

    return Signal(fn, signal.params, signal.kind)


def sample(signal: Signal, params, t) -> RefSample:
    """Value, first and second time derivative of ``signal`` at ``t`` (forward-mode in t)."""
    t = jnp.asarray(t, dtype=jnp.result_type(float))

    def f(tt):
        return signal.value(params, tt)

    def df(tt):
        return jax.jvp(f, (tt,), (jnp.ones_like(tt),))[1]

    value, rate = jax.jvp(f, (t,), (jnp.ones_like(t),))
    accel = jax.jvp(df, (t,), (jnp.ones_like(t),))[1]
    return RefSample(value, rate, accel)


REFERENCES = {
    "constant": constant,
    "step": step,
    "ramp": ramp,
    "sine": sine,
    "circle": circle,
    "quintic": _traj.quintic,
    "minimum_jerk": _traj.minimum_jerk,
}
DISTURBANCES = {"constant": constant, "step": step, "sine": sine, "noise": noise, "ramp": ramp}


def _noise_task(std=1.0, seed: int = 0, period=None, mean=0.0, channels=1, *, dt):
    """``[disturbance] kind = "noise"``: a new sample every ``period`` s (default: the physics step)."""
    return noise(std, seed, dt if period is None else period, mean, channels)


_F = _registry.Field
_UNITS = "units of the reference (or, for a disturbance, of the plant input)"
# What each field of a built-in signal means (defaults from the factories' signatures): the
# reference docs/schema.md is made of these.
DOCS = {
    "constant": {"value": _F(float, "the value for t >= 0 (a list: one channel each)", _UNITS)},
    "step": {
        "value": _F(float, "the value from start on (a list: one channel each)", _UNITS),
        "start": _F(float, "time of the step", "s"),
        "initial": _F(float, "the value before start", _UNITS),
    },
    "ramp": {
        "slope": _F(float, "rate of change from start on: offset + slope max(t - start, 0)", _UNITS + " per s"),
        "start": _F(float, "time the ramp begins", "s"),
        "offset": _F(float, "the value before start", _UNITS),
    },
    "sine": {
        "amplitude": _F(float, "offset + amplitude sin(2 pi frequency t + phase)", _UNITS),
        "frequency": _F(float, "frequency", "Hz"),
        "offset": _F(float, "mean value", _UNITS),
        "phase": _F(float, "phase at t = 0", "rad"),
    },
    "circle": {
        "radius": _F(
            float,
            "radius of the circle: center + radius (cos a, sin a), a = phase + speed t / radius",
            "m",
            allowed="> 0",
        ),
        "speed": _F(float, "speed along the circle; positive: counter-clockwise", "m/s"),
        "center": _F(float, "centre [x, y]", "m", allowed="2 numbers"),
        "phase": _F(float, "angle a at t = 0", "rad"),
    },
    "quintic": {
        "waypoints": _F(
            float,
            "points (K, n), or (K,) for one channel; joint angles (rad) or positions (m)",
            "units of the reference",
            "required",
            ">= 2 points",
        ),
        "times": _F(float, "time of each waypoint (K,)", "s", "required", "strictly increasing"),
        "velocities": _F(float, "velocity at each waypoint (K, n)", "units of the reference per s", "zeros"),
        "accelerations": _F(float, "acceleration at each waypoint (K, n)", "units of the reference per s^2", "zeros"),
    },
    "minimum_jerk": {
        "waypoints": _F(
            float,
            "points (K, n), or (K,) for one channel; each segment a minimum-jerk profile at rest at both ends",
            "units of the reference",
            "required",
            ">= 2 points",
        ),
        "times": _F(float, "time of each waypoint (K,)", "s", "required", "strictly increasing"),
    },
    "noise": {
        "std": _F(float, "standard deviation of the Gaussian samples", _UNITS, allowed=">= 0"),
        "seed": _F(int, "integer seed (vmap over it for independent draws)"),
        "period": _F(float, "a new sample every period, held in between", "s", "sim.dt", "> 0"),
        "mean": _F(float, "mean of the samples", _UNITS),
        "channels": _F(float, "number of independent channels", "", allowed="a positive integer (static)"),
    },
}


def _schema(factory, kind):
    """Task-file fields of a built-in signal: its keywords, numbers (``seed`` an integer),
    described by :data:`DOCS`."""
    docs = DOCS.get(kind, {})
    return {n: docs.get(n, int if n == "seed" else float) for n in inspect.signature(factory).parameters}


for _kind, _factory in REFERENCES.items():
    _registry.register_reference(_kind, _factory, _schema(_factory, _kind))
for _kind, _factory in DISTURBANCES.items():
    _registry.register_disturbance(_kind, _noise_task if _kind == "noise" else _factory, _schema(_factory, _kind))
del _kind, _factory
