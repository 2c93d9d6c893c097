"""Sensor non-idealities: what happens to the true output before the controller sees it.

Every element is an :class:`jaxctrl.Element` applied once per controller period ``h`` (the
``dt`` that ``apply`` receives) to the output ``y`` of shape ``(ny,)``. The controller sees the
sensor; metrics always use the true output. Params use the task-file field names and reduce to
the identity at their neutral values (``noise_std = 0``, ``bias = 0``, ``delay = 0``,
``quantization = 0``, ``sample_period = 0``, ``lowpass = 0``).

:func:`sensor` applies the elements present in the fixed order :data:`ORDER`, the order of a
real measurement chain:

1. ``bias``: a constant offset of the transducer;
2. ``noise``: additive Gaussian noise of the transducer and its electronics;
3. ``lowpass``: the sensor's bandwidth / anti-alias filter (it smooths the noise);
4. ``quantization``: the ADC or encoder resolution;
5. ``sample_period``: sample-and-hold slower than the loop;
6. ``delay``: transport delay of the reading to the controller.

Noise is reproducible: the draw at call ``k`` comes from
``fold_in(fold_in(PRNGKey(seed), STREAM), k)`` with ``seed`` an integer params leaf and ``k`` a
counter in the element state, so the same seed gives the same rollout bit for bit and a
``jax.vmap`` over seeds gives independent noise per environment (:func:`seeds` makes a batch).
``STREAM`` keeps sensor noise independent of a noise disturbance with the same seed.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxctrl import _surrogate as sg
from jaxctrl import registry as _R
from jaxctrl._types import Element
from jaxctrl.actuators import delay as _delay_element
from jaxctrl.actuators import quantization as _quantization
from jaxctrl.elements import identity, series

ORDER = ("bias", "noise", "lowpass", "quantization", "sample_period", "delay")
STREAM = 0x5E45  # folded into the key so that sensor noise differs from disturbance noise


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _none(p, x0):
    return ()


def seeds(seed: int, n: int) -> jnp.ndarray:
    """``n`` distinct integer seeds for a batch of environments (vmap the rollout over them)."""
    return jnp.asarray(seed, jnp.int32) + jnp.arange(n, dtype=jnp.int32)


def bias(value=0.0) -> Element:
    """``y + bias``; params ``{"bias": value}`` (scalar or ``(ny,)``)."""
    _R.finite("bias", "bias", value)

    def apply(p, s, x, dt):
        return x + p["bias"], s

    return Element(_none, apply, {"bias": _f(value)}, "bias")


def noise(std=0.01, seed: int = 0) -> Element:
    """``y + std * N(0, 1)``, a fresh draw per call; params ``{"noise_std", "seed"}``.

    ``seed`` is an int32 leaf (vmap it for independent environments; do not differentiate it).
    """
    _R.nonnegative("noise", "noise_std", std, "a standard deviation")

    def init(p, x0):
        return jnp.zeros((), jnp.int32)

    def apply(p, k, x, dt):
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(p["seed"]), STREAM), k)
        z = jax.random.normal(key, x.shape, dtype=jnp.result_type(x))
        return x + p["noise_std"] * z, k + 1

    return Element(init, apply, {"noise_std": _f(std), "seed": jnp.asarray(seed, jnp.int32)}, "noise")


class LowpassState(NamedTuple):
    value: jnp.ndarray  # (ny,) filter output
    started: jnp.ndarray  # () bool, False before the first call


def lowpass(tau=0.01) -> Element:
    """First-order low-pass filter of time constant ``tau`` (s), discretised exactly per call.

    ``y_f <- y_f + (1 - exp(-dt / tau)) (y - y_f)``; it starts settled on its first input;
    ``tau = 0`` passes the signal through. Params ``{"lowpass": tau}``.
    """
    _R.nonnegative("lowpass", "lowpass", tau, "a time constant, s")

    def init(p, x0):
        x0 = _f(x0)
        return LowpassState(x0, jnp.zeros((), bool))

    def apply(p, s, x, dt):
        tau = p["lowpass"]
        safe = jnp.where(tau > 0, tau, 1.0)
        alpha = jnp.where(tau > 0, -jnp.expm1(-dt / safe), 1.0)
        prev = jnp.where(s.started, s.value, x)
        out = prev + alpha * (x - prev)
        return out, LowpassState(out, jnp.ones((), bool))

    return Element(init, apply, {"lowpass": _f(tau)}, "lowpass")


def quantization(step=0.001, *, gradient: str = "exact", gradient_width: float = 0.1) -> Element:
    """Encoder / ADC resolution: ``step * round(y / step)``; params ``{"quantization": step}``."""
    return _quantization(step, gradient=gradient, gradient_width=gradient_width)


class HoldState(NamedTuple):
    k: jnp.ndarray  # () int32 calls so far
    sample: jnp.ndarray  # () int32 index of the last sample taken (-1 before the first)
    held: jnp.ndarray  # (ny,) the value held


def sample_hold(period=0.01) -> Element:
    """Sample-and-hold: a new sample every ``period`` s (a multiple of the call period), held.

    Sample ``j`` is taken at the first call with ``t >= j * period``; ``period`` no larger than
    the call period samples every call. Params ``{"sample_period": period}``.
    """
    _R.nonnegative("sample_hold", "sample_period", period, "s")

    def init(p, x0):
        x0 = _f(x0)
        return HoldState(jnp.zeros((), jnp.int32), -jnp.ones((), jnp.int32), x0)

    def apply(p, s, x, dt):
        T = p["sample_period"]
        t = s.k * dt
        j = jnp.where(T > dt, jnp.floor(t / jnp.where(T > 0, T, 1.0) + 1e-6), s.k).astype(jnp.int32)
        take = j != s.sample
        held = jnp.where(take, x, s.held)
        return held, HoldState(s.k + 1, j, held)

    return Element(init, apply, {"sample_period": _f(period)}, "sample_hold")


def delay(delay=0.0, *, dt: float, max_delay: float | None = None) -> Element:
    """Measurement delay of ``delay`` s at the controller period ``dt``; before any reading has
    arrived the controller sees the first (initial) output. Params ``{"delay": delay}``."""
    return _delay_element(delay, dt=dt, max_delay=max_delay, fill="first")


def sensor(
    *,
    dt: float,
    noise_std=None,
    seed: int = 0,
    bias=None,
    delay=None,
    max_delay=None,
    quantization=None,
    sample_period=None,
    lowpass=None,
    gradient: str = "exact",
    gradient_width: float = 0.1,
) -> Element:
    """The sensor chain of a task: the elements given (not ``None``), in the order :data:`ORDER`.

    Args:
      dt: the controller period, s (the sensor runs once per controller update).
      seed: integer seed of the noise (used with ``noise_std``).
      gradient, gradient_width: surrogate for the quantizer (see :mod:`jaxctrl._surrogate`).

    Returns an :class:`Element` with flat params named like the arguments (the identity when
    nothing is given).
    """
    import jaxctrl.sensors as S

    sg.check(gradient, "sensor")
    els = []
    if bias is not None:
        els.append(S.bias(bias))
    if noise_std is not None:
        els.append(S.noise(noise_std, seed))
    if lowpass is not None:
        els.append(S.lowpass(lowpass))
    if quantization is not None:
        els.append(S.quantization(quantization, gradient=gradient, gradient_width=gradient_width))
    if sample_period is not None:
        els.append(S.sample_hold(sample_period))
    if delay is not None or max_delay is not None:
        els.append(S.delay(0.0 if delay is None else delay, dt=dt, max_delay=max_delay))
    if not els:
        return identity()
    return series(*els, kind="sensor")


__all__ = [
    "ORDER",
    "STREAM",
    "bias",
    "delay",
    "lowpass",
    "noise",
    "quantization",
    "sample_hold",
    "seeds",
    "sensor",
]
