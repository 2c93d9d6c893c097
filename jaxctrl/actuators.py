"""Actuator non-idealities: what happens to the command between the controller and the plant.

Every element is an :class:`jaxctrl.Element` applied at the physics step ``dt`` to the command
``u`` of shape ``(nu,)``. Params use the task-file field names (``params["saturation"]`` is the
``(2,)`` array ``[lo, hi]``), so :func:`actuator` can merge them into one flat dict. Every
element reduces to the identity at its neutral value (``delay = 0``, ``dead_zone = 0``,
``quantization = 0``, ``backlash = 0``, ``rate_limit = inf``, ``saturation = [-inf, inf]``), so a
sweep may start there. The static parts (buffer length, PWM mode, gradient surrogate) are fixed
when the element is built.

:func:`actuator` applies the elements present in the fixed order :data:`ORDER`:

1. ``delay``: transport delay of the command (bus, computation) before it reaches the drive;
2. ``saturation``: the range the drive accepts, so the later stages only see feasible commands;
3. ``rate_limit``: the drive's slew rate (units/s), after saturation so that it cannot wind
   up outside the range;
4. ``quantization``: the DAC / command resolution;
5. ``dead_zone``: the amplifier's dead band around zero;
6. ``pwm``: the switching power stage (or its averaged model);
7. ``motor``: the torque-speed limit of the motor driven by that stage;
8. ``backlash``: the gear play between the motor and the load, last because it is mechanical.

Hard elements (saturation, dead zone, quantization, PWM, the motor limit) take
``gradient = "exact" | "smooth" | "straight_through"`` and a relative ``gradient_width``; see
:mod:`jaxctrl._surrogate` and ``docs/nonidealities.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl import _delay
from jaxctrl import _surrogate as sg
from jaxctrl import registry as _R
from jaxctrl._types import Element
from jaxctrl.elements import series

ORDER = ("delay", "saturation", "rate_limit", "quantization", "dead_zone", "pwm", "motor", "backlash")
MOTOR_SPEED = ("derivative", "output")


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _none(p, x0):
    return ()


# --------------------------------------------------------------------------- memoryless


def saturation(lo=-1.0, hi=1.0, *, gradient: str = "exact", gradient_width: float = 0.1) -> Element:
    """``clip(u, lo, hi)``; params ``{"saturation": [lo, hi]}``, shape ``(2,)`` or ``(2, nu)``.

    Smooth surrogate: rounded corners of width ``gradient_width * (hi - lo)``; straight-through: identity.
    """
    sg.check(gradient, "saturation")
    _R.finite("saturation", "saturation", lo, "lo", inf_ok=True)
    _R.finite("saturation", "saturation", hi, "hi", inf_ok=True)
    _R.ordered("saturation", "saturation", lo, hi)
    lim = jnp.stack([_f(lo), _f(hi)])

    def apply(p, s, x, dt):
        lim = p["saturation"]
        return sg.clip(x, lim[0], lim[1], gradient, gradient_width), s

    return Element(_none, apply, {"saturation": lim}, "saturation")


def quantization(step=0.01, *, gradient: str = "exact", gradient_width: float = 0.1) -> Element:
    """``step * round(u / step)`` (identity for ``step = 0``); params ``{"quantization": step}``.

    Smooth surrogate: logistic risers of width ``gradient_width * step``; straight-through: identity.
    """
    sg.check(gradient, "quantization")
    _R.nonnegative("quantization", "quantization", step, "the command resolution")

    def apply(p, s, x, dt):
        return sg.quantize(x, p["quantization"], gradient, gradient_width), s

    return Element(_none, apply, {"quantization": _f(step)}, "quantization")


def dead_zone(half_width=0.1, *, gradient: str = "exact", gradient_width: float = 0.1) -> Element:
    """``0`` for ``|u| <= half_width``, else ``u - sign(u) half_width``; params ``{"dead_zone"}``.

    Smooth surrogate: rounded corners of width ``width * half_width``; straight-through: identity.
    """
    sg.check(gradient, "dead_zone")
    _R.nonnegative("dead_zone", "dead_zone", half_width, "half-width of the dead band")

    def apply(p, s, x, dt):
        return sg.dead_zone(x, p["dead_zone"], gradient, gradient_width), s

    return Element(_none, apply, {"dead_zone": _f(half_width)}, "dead_zone")


# --------------------------------------------------------------------------- with memory


def rate_limit(rate=1.0) -> Element:
    """Slew-rate limit: the output moves toward ``u`` by at most ``rate * dt`` per step.

    ``rate`` in units of ``u`` per second; params ``{"rate_limit": rate}``; the output starts
    at the initial input (zero). Piecewise linear, so its exact gradient is used.
    """
    _R.positive("rate_limit", "rate_limit", rate, "units of u per s", inf_ok=True)

    def init(p, x0):
        return _f(x0)

    def apply(p, prev, x, dt):
        step = p["rate_limit"] * dt
        out = prev + jnp.clip(x - prev, -step, step)
        return out, out

    return Element(init, apply, {"rate_limit": _f(rate)}, "rate_limit")


def backlash(play=0.1) -> Element:
    """Gear play of total width ``play``: the output follows ``u`` only once ``u`` has moved
    ``play`` past a reversal (a play / hysteresis operator).

    While ``u`` moves one way the output lags it by ``play / 2``; after a reversal the output
    holds until ``u`` has travelled ``play`` back. Params ``{"backlash": play}``; the output
    starts at the initial input, in the middle of the play.
    """
    _R.nonnegative("backlash", "backlash", play, "total gear play")

    def init(p, x0):
        return _f(x0)

    def apply(p, prev, x, dt):
        half = 0.5 * p["backlash"]
        out = jnp.clip(prev, x - half, x + half)
        return out, out

    return Element(init, apply, {"backlash": _f(play)}, "backlash")


def delay(delay=0.0, *, dt: float, max_delay: float | None = None, fill: str = "initial") -> Element:
    """Transport delay of ``delay`` seconds (exact for whole multiples of ``dt``).

    Args:
      delay: delay in s; a traced param ``{"delay": delay}`` that may vary up to ``max_delay``.
      dt: the period the element is applied at (physics step for actuators, controller
        period for sensors); sizes the static buffer and is checked at every call.
      max_delay: largest delay the buffer must hold (default ``delay``).
      fill: what the delay line holds before ``t = 0``: ``"initial"`` the ``x0`` given to
        ``init`` (an actuator: zero command), ``"first"`` the first input (a sensor: the output
        the plant rested at).
    """
    _R.nonnegative("delay", "delay", delay, "a transport delay, s")
    if np.ndim(delay):
        raise _R.bad_field("delay", "delay", f"expected one number (s), got {np.asarray(delay).tolist()}")
    d = float(delay)
    if max_delay is not None:
        _R.nonnegative("delay", "max_delay", max_delay, "s")
    max_delay = d if max_delay is None else float(max_delay)
    if max_delay < d:
        raise _R.bad_field("delay", "max_delay", f"expected >= delay = {d:g} s, got {max_delay:g}")
    if fill not in ("initial", "first"):
        raise ValueError(f"delay: fill must be 'initial' or 'first', got {fill!r}")
    length = _delay.buffer_length(max_delay, dt)
    dt_built = float(dt)

    def init(p, x0):
        x0 = _f(x0)
        return _delay.DelayState(jnp.broadcast_to(x0, (length,) + x0.shape), jnp.zeros((), jnp.int32))

    def apply(p, s, x, dt):
        if abs(dt - dt_built) > 1e-9 * max(1.0, dt_built):
            raise ValueError(f"delay element was sized for period {dt_built} s but is applied at {dt} s")
        if fill == "first":
            buf = jnp.where(s.idx == 0, jnp.broadcast_to(x, s.buf.shape), s.buf)
            s = _delay.DelayState(buf, s.idx)
        return _delay.push_read(s, x, p["delay"], dt)

    return Element(init, apply, {"delay": _f(d)}, "delay")


class PWMState(NamedTuple):
    k: jnp.ndarray  # () int32, physics steps taken
    cycle: jnp.ndarray  # () int32, index of the current carrier period (-1 before the first)
    duty: jnp.ndarray  # (nu,) duty cycle latched at the start of the period, in [0, 1]


def pwm(
    period=1e-3, levels=(-1.0, 1.0), *, averaged: bool = False, gradient: str = "exact", gradient_width: float = 0.1
) -> Element:
    """Pulse-width modulation at carrier period ``period`` between ``levels = [low, high]``.

    At the start of every carrier period the duty cycle ``clip((u - low) / (high - low), 0, 1)``
    is latched; the output is ``high`` for that fraction of the period and ``low`` for the rest
    (the lecture's ``t_on / t_period``), sampled at the middle of each physics step, so the pulse
    lasts ``round(duty * period / dt)`` steps: the duty resolution is ``dt / period``; make the
    carrier a good multiple of the physics step. ``averaged = True`` outputs the mean over the period,
    ``low + (high - low) duty`` (the averaged model of a fast switching stage; no ripple).

    Params ``{"pwm_period", "pwm_levels"}``. Surrogates for the switched output: smooth, a
    logistic edge ``gradient_width`` wide in duty units (keep it ``> dt / period``); straight-through,
    the gradient of the averaged output.
    """
    sg.check(gradient, "pwm")
    _R.positive("pwm", "pwm_period", period, "the carrier period, s")
    _R.finite("pwm", "pwm_levels", levels)
    _R.ordered("pwm", "pwm_levels", levels[0], levels[1], ("low", "high"))
    params = {"pwm_period": _f(period), "pwm_levels": jnp.stack([_f(levels[0]), _f(levels[1])])}

    def init(p, x0):
        x0 = _f(x0)
        return PWMState(jnp.zeros((), jnp.int32), -jnp.ones((), jnp.int32), jnp.zeros_like(x0))

    def apply(p, s, x, dt):
        T = p["pwm_period"]
        low, high = p["pwm_levels"][0], p["pwm_levels"][1]
        Ts = jnp.where(T > 0, T, 1.0)
        z = s.k * dt / Ts
        cycle = jnp.floor(z + 1e-6).astype(jnp.int32)
        frac = jnp.clip(z - cycle, 0.0, 1.0)
        span = high - low
        new_duty = jnp.clip((x - low) / jnp.where(span != 0, span, 1.0), 0.0, 1.0)
        duty = jnp.where(cycle != s.cycle, new_duty, s.duty)
        mean = low + span * duty
        if averaged:
            out = mean
        else:
            # Compare at mid-step, so the pulse is on for round(duty * period / dt) steps.
            margin = duty - (frac + 0.5 * dt / Ts)

            def exact(margin, duty, low, high):
                return jnp.where(margin > 0, high, low)

            def smooth(margin, duty, low, high):
                return low + (high - low) * jax.nn.sigmoid(margin / gradient_width)

            def straight(margin, duty, low, high):
                return low + (high - low) * duty

            shape = margin.shape
            b = lambda a: jnp.broadcast_to(a, shape)  # noqa: E731
            out = sg.surrogate(exact, smooth, straight, gradient)(margin, duty, b(low), b(high))
        out = jnp.where(T > 0, out, jnp.clip(x, low, high))
        return out, PWMState(s.k + 1, cycle, duty)

    return Element(init, apply, params, "pwm")


class MotorState(NamedTuple):
    prev: jnp.ndarray  # (nu,) last position read from y (for the backward-difference speed)
    k: jnp.ndarray  # () int32 calls so far


def motor(
    stall_torque=1.0,
    no_load_speed=10.0,
    *,
    speed: str = "derivative",
    offset: int = 0,
    gradient: str = "exact",
    gradient_width: float = 0.1,
) -> Element:
    """DC-motor torque-speed limit: ``tau`` clipped to the band a voltage-limited motor can give.

    With speed ``w`` the available torque is ``[-T_s (1 + w / w_0), T_s (1 - w / w_0)]``, and
    at most ``T_s`` either way (current limit), where ``T_s = stall_torque`` and
    ``w_0 = no_load_speed`` (rad/s or m/s): full torque at stall, none forward at the no-load
    speed. Params ``{"stall_torque", "no_load_speed"}``.

    The element reads the plant: ``apply(..., y=...)`` gets the true output at the start of the
    physics step. ``speed = "derivative"``: ``y[offset:offset + nu]`` are joint positions and
    the speed is their backward difference over ``dt`` (0 on the first step);
    ``speed = "output"``: ``y[offset:offset + nu]`` are the speeds themselves (e.g. an MJX arm
    that outputs ``qvel``). Surrogates as for saturation (scale ``stall_torque``).
    """
    sg.check(gradient, "motor")
    if speed not in MOTOR_SPEED:
        raise ValueError(f"motor: speed must be one of {MOTOR_SPEED}, got {speed!r}")
    offset = int(offset)
    _R.positive("motor", "stall_torque", stall_torque, "N m")
    _R.positive("motor", "no_load_speed", no_load_speed, "rad/s or m/s")
    params = {"stall_torque": _f(stall_torque), "no_load_speed": _f(no_load_speed)}

    def init(p, x0):
        x0 = _f(x0)
        return MotorState(jnp.zeros_like(x0), jnp.zeros((), jnp.int32))

    def apply(p, s, x, dt, y=None):
        if y is None:
            raise ValueError("motor: needs the plant output y (closed_loop / rollout pass it)")
        nu = x.shape[0]
        if y.shape[0] < offset + nu:
            raise ValueError(f"motor: y has {y.shape[0]} entries; need y[{offset}:{offset + nu}]")
        q = y[offset : offset + nu]
        if speed == "derivative":
            w = jnp.where(s.k > 0, (q - s.prev) / dt, 0.0)
        else:
            w = q
        ts, w0 = p["stall_torque"], p["no_load_speed"]
        hi = jnp.minimum(ts * (1.0 - w / w0), ts)
        lo = jnp.maximum(-ts * (1.0 + w / w0), -ts)
        out = sg.clip(x, lo, hi, gradient, gradient_width)
        return out, MotorState(q, s.k + 1)

    return Element(init, apply, params, "motor")


# --------------------------------------------------------------------------- the chain


def actuator(
    *,
    dt: float,
    delay=None,
    max_delay=None,
    saturation=None,
    rate_limit=None,
    quantization=None,
    dead_zone=None,
    pwm_period=None,
    pwm_levels=None,
    pwm_averaged: bool = False,
    stall_torque=None,
    no_load_speed=None,
    motor_speed: str = "derivative",
    motor_speed_offset: int = 0,
    backlash=None,
    gradient: str = "exact",
    gradient_width: float = 0.1,
) -> Element:
    """The actuator chain of a task: the elements given (not ``None``), in the order :data:`ORDER`.

    Args:
      dt: physics step, s (sizes the delay buffer).
      saturation: ``[lo, hi]``; also the default PWM levels.
      pwm_levels: ``[low, high]`` of the switching stage (default ``saturation``).
      stall_torque, no_load_speed: both or neither (the motor limit).
      gradient, gradient_width: the surrogate for every hard element (see the module docstring).

    Returns an :class:`Element` with flat params named like the arguments; with nothing given
    it is the identity.
    """
    import jaxctrl.actuators as A

    sg.check(gradient, "actuator")
    els = []
    if delay is not None or max_delay is not None:
        els.append(A.delay(0.0 if delay is None else delay, dt=dt, max_delay=max_delay))
    if saturation is not None:
        lim = _f(saturation)
        if lim.shape[:1] != (2,):
            raise ValueError(f"actuator: saturation must be [lo, hi], got {saturation!r}")
        els.append(A.saturation(lim[0], lim[1], gradient=gradient, gradient_width=gradient_width))
    if rate_limit is not None:
        els.append(A.rate_limit(rate_limit))
    if quantization is not None:
        els.append(A.quantization(quantization, gradient=gradient, gradient_width=gradient_width))
    if dead_zone is not None:
        els.append(A.dead_zone(dead_zone, gradient=gradient, gradient_width=gradient_width))
    if pwm_period is not None:
        levels = pwm_levels if pwm_levels is not None else saturation
        if levels is None:
            raise ValueError("actuator: pwm_period needs pwm_levels = [low, high] (or a saturation)")
        lv = _f(levels)
        if lv.shape[:1] != (2,):
            raise ValueError(f"actuator: pwm_levels must be [low, high], got {levels!r}")
        els.append(
            A.pwm(pwm_period, (lv[0], lv[1]), averaged=pwm_averaged, gradient=gradient, gradient_width=gradient_width)
        )
    elif pwm_levels is not None:
        raise ValueError("actuator: pwm_levels given without pwm_period")
    if (stall_torque is None) != (no_load_speed is None):
        raise ValueError("actuator: the motor limit needs both stall_torque and no_load_speed")
    if stall_torque is not None:
        els.append(
            A.motor(
                stall_torque,
                no_load_speed,
                speed=motor_speed,
                offset=motor_speed_offset,
                gradient=gradient,
                gradient_width=gradient_width,
            )
        )
    if backlash is not None:
        els.append(A.backlash(backlash))
    if not els:
        from jaxctrl.elements import identity

        return identity()
    return series(*els, kind="actuator")


__all__ = [
    "MOTOR_SPEED",
    "ORDER",
    "actuator",
    "backlash",
    "dead_zone",
    "delay",
    "motor",
    "pwm",
    "quantization",
    "rate_limit",
    "saturation",
]
