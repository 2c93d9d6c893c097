"""Delay compensation: the lecture's predictor and a Smith predictor for FOPDT plants.

Both wrap an inner feedback law (a PID, usually) and change only the measurement it sees. Their
params are the inner controller's params plus their own keys, in one flat dict (so task paths
stay ``controller.kp``, ``controller.lag``, ``controller.model_delay``).

Predictor (lecture, "Time Delay"): at time ``t`` the sensor tells us ``s(t1)`` with
``t1 < t`` and the command takes effect at ``t2 > t``; with the lag ``L = t2 - t1`` estimate
``s(t2) = s(t1) + ds/dt L`` and compute the command from ``s(t2)``. ``ds/dt`` is the backward
difference of the measurement over the controller period, optionally low-pass filtered
(``rate_filter``, s, like the PID's derivative filter). Exact for ramps; for a dead time ``L``
in a loop whose output is smooth it removes most of the phase lag ``omega L``.

Smith predictor: with an internal model ``G_m(s) = K / (tau s + 1)`` (``model_gain``,
``model_tau``) and dead time ``L`` (``model_delay``), the inner law sees
``y + y_m(t) - y_m(t - L)``: the measured output with the model's delayed response swapped for
its undelayed one. If the model is exact the loop behaves as the inner law on the delay-free
plant, followed by the delay. The model runs at the controller period ``h`` with the exact
zero-order-hold discretisation ``y_m <- a y_m + K (1 - a) u``, ``a = exp(-h / tau)``; its delay
line is a ring buffer sized when the controller is built (``max_delay``), the delay itself a
traced param. The model is driven by the controller's own output (it cannot know what the
actuator does to it).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxctrl import _delay
from jaxctrl import registry as _R
from jaxctrl._types import Controller


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _merge(kind, inner: Controller, own: dict) -> dict:
    clash = set(inner.params) & set(own)
    if clash:
        raise ValueError(f"{kind}: the inner controller already has params {sorted(clash)}")
    return {**inner.params, **own}


class PredictorState(NamedTuple):
    inner: Any  # the inner controller's state
    y_prev: jnp.ndarray  # (ny,) previous measurement
    rate: jnp.ndarray  # (ny,) filtered rate estimate ds/dt


def predictor(inner: Controller, lag=0.0, rate_filter=0.0, kind: str = "predictor") -> Controller:
    """The lecture's predictor around ``inner``: it sees ``y + lag * dy/dt`` instead of ``y``.

    Args:
      inner: the feedback law (e.g. :func:`jaxctrl.controllers.pid`).
      lag: ``t2 - t1`` in s: measurement delay plus actuation delay (plus any plant dead time).
      rate_filter: time constant (s) of the first-order filter on the rate estimate (0: none).
    """
    _R.nonnegative(kind, "lag", lag, "s")
    _R.nonnegative(kind, "rate_filter", rate_filter, "a time constant, s")
    params = _merge(kind, inner, {"lag": _f(lag), "rate_filter": _f(rate_filter)})

    def init(p, y0):
        y0 = _f(y0)
        return PredictorState(inner.init(p, y0), y0, jnp.zeros_like(y0))

    def update(p, s: PredictorState, ref, y, h):
        tf = p["rate_filter"]
        rate = (tf * s.rate + (y - s.y_prev)) / (tf + h)
        y_pred = y + p["lag"] * rate
        u, c = inner.update(p, s.inner, ref, y_pred, h)
        return u, PredictorState(c, y, rate)

    return Controller(init, update, params, kind)


class SmithState(NamedTuple):
    inner: Any  # the inner controller's state
    model: jnp.ndarray  # (ny,) undelayed model output y_m
    line: _delay.DelayState  # past model outputs


def smith(
    inner: Controller,
    model_gain=1.0,
    model_tau=1.0,
    model_delay=0.0,
    *,
    period: float,
    max_delay: float | None = None,
    kind: str = "smith",
) -> Controller:
    """A Smith predictor around ``inner`` for a first-order-plus-dead-time plant (SISO).

    Args:
      inner: the feedback law tuned for the delay-free model.
      model_gain, model_tau, model_delay: the FOPDT model ``K e^{-L s} / (tau s + 1)``
        (gain, s, s): traced params.
      period: the controller period ``h`` in s (sizes the model's delay line).
      max_delay: largest ``model_delay`` the line must hold (default ``model_delay``).
    """
    _R.finite(kind, "model_gain", model_gain)
    _R.positive(kind, "model_tau", model_tau, "a time constant, s")
    _R.nonnegative(kind, "model_delay", model_delay, "a dead time, s")
    if np.ndim(model_delay):
        raise _R.bad_field(kind, "model_delay", f"expected one number (s), got {np.asarray(model_delay).tolist()}")
    L = float(model_delay)
    if max_delay is not None:
        _R.nonnegative(kind, "max_delay", max_delay, "s")
    max_delay = L if max_delay is None else float(max_delay)
    if max_delay < L:
        raise _R.bad_field(kind, "max_delay", f"expected >= model_delay = {L:g} s, got {max_delay:g}")
    length = _delay.buffer_length(max_delay, period)
    built = float(period)
    params = _merge(
        kind, inner, {"model_gain": _f(model_gain), "model_tau": _f(model_tau), "model_delay": _f(model_delay)}
    )

    def init(p, y0):
        y0 = _f(y0)
        line = _delay.DelayState(jnp.broadcast_to(y0, (length,) + y0.shape), jnp.zeros((), jnp.int32))
        return SmithState(inner.init(p, y0), y0, line)

    def update(p, s: SmithState, ref, y, h):
        if abs(h - built) > 1e-9 * max(1.0, built):
            raise ValueError(f"smith: built for controller period {built} s, run at {h} s")
        delayed, line = _delay.push_read(s.line, s.model, p["model_delay"], h)
        u, c = inner.update(p, s.inner, ref, y + s.model - delayed, h)
        a = jnp.exp(-h / p["model_tau"])
        model = a * s.model + p["model_gain"] * (1.0 - a) * u
        return u, SmithState(c, model, line)

    return Controller(init, update, params, kind)


__all__ = ["PredictorState", "SmithState", "predictor", "smith"]
