"""Learned policies: a small MLP whose weights are params leaves, tuned through the plant.

The policy maps features of the loop to the command, squashed into the actuator range::

    x  = input_scale * [features of (r, y)]        (n_in,) = (len(features) * ny,)
    h1 = tanh(x W0 + b0), ..., hL = tanh(h_{L-1} W_{L-1} + b_{L-1})
    u  = mid + half tanh(hL W_L + b_L),   mid = (u_max + u_min) / 2, half = (u_max - u_min) / 2

so ``u_min <= u <= u_max`` for any weights (the range must be finite). Features, each ``(ny,)``:

    error        e = r - y
    measurement  y
    reference    r
    integral     int e dt (error-seconds; the sum of h e before this update)
    derivative   -dy/dt: the measurement's rate by a backward difference, first-order filtered
                 with time constant ``derivative_filter`` (s; 0 = unfiltered). It is de/dt for a
                 constant reference and does not kick at a step (derivative on the measurement).

The weights are the nested dict ``params["weights"] = {"layer0": {"w": (n_in, h0), "b": (h0,)},
..., "layerL": {"w": (h_{L-1}, nu), "b": (nu,)}}``: a ``[tune] params = ["controller.weights"]``
tunes every leaf of it (``jaxctrl.tuning.tune`` expands a group path into its leaves). The
hidden sizes and the features are static (shapes); the initial weights come from an explicit
PRNG key (LeCun normal, ``std = init_scale / sqrt(fan_in)``, biases zero): the same key gives
the same weights on every machine.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl import registry as _R
from jaxctrl._types import Controller

FEATURES = ("error", "measurement", "reference", "integral", "derivative")
KIND = "mlp"
MAX_UNITS = 4096  # per hidden layer: a "small" policy; a larger one is a mistake in the file


class MLPState(NamedTuple):
    integral: jnp.ndarray  # (ny,) int e dt, units of y times s
    derivative: jnp.ndarray  # (ny,) filtered -dy/dt, units of y per s
    prev: jnp.ndarray  # (ny,) previous measurement


def init_weights(key, sizes: Sequence[int], init_scale: float = 1.0, dtype=None) -> dict:
    """Weights of an MLP with layer sizes ``sizes = (n_in, h0, ..., n_out)`` from PRNG ``key``.

    Returns ``{"layer{i}": {"w": (sizes[i], sizes[i+1]), "b": (sizes[i+1],)}}``; ``w`` entries
    are normal with standard deviation ``init_scale / sqrt(sizes[i])``, ``b`` zero.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    keys = jax.random.split(key, len(sizes) - 1)
    out = {}
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:], strict=True)):
        w = jax.random.normal(k, (n_in, n_out), dtype) * (init_scale / np.sqrt(n_in))
        out[f"layer{i}"] = {"w": w, "b": jnp.zeros((n_out,), dtype)}
    return out


def forward(weights: dict, x):
    """The network's output before scaling, in ``[-1, 1]``: ``(n_in,) -> (n_out,)``."""
    n = len(weights)
    h = x
    for i in range(n):
        layer = weights[f"layer{i}"]
        h = jnp.tanh(h @ layer["w"] + layer["b"])
    return h


def _sizes(hidden) -> tuple[int, ...]:
    if isinstance(hidden, int | np.integer) and not isinstance(hidden, bool):
        hidden = (hidden,)
    ok = isinstance(hidden, Sequence) and not isinstance(hidden, str)
    ok = ok and all(isinstance(h, int | np.integer) and not isinstance(h, bool) and 1 <= h <= MAX_UNITS for h in hidden)
    if not ok:
        msg = f"expected a list of integers from 1 to {MAX_UNITS} (units per layer), got {hidden!r}"
        raise _R.bad_field(KIND, "hidden", msg)
    return tuple(int(h) for h in hidden)


def _features(features) -> tuple[str, ...]:
    if isinstance(features, str):
        features = (features,)
    if not isinstance(features, Sequence) or not features or not all(isinstance(f, str) for f in features):
        raise _R.bad_field(KIND, "features", f"expected a non-empty list of names from {FEATURES}, got {features!r}")
    for f in features:
        if f not in FEATURES:
            raise _R.bad_field(
                KIND, "features", f"unknown feature {f!r}{_R.did_you_mean(f, FEATURES)}; expected names from {FEATURES}"
            )
    if len(set(features)) != len(features):
        raise _R.bad_field(KIND, "features", f"each feature once, got {list(features)}")
    return tuple(features)


def _limits(u_min, u_max, saturation, nu):
    if u_min is None and u_max is None and saturation is not None:
        u_min, u_max = np.asarray(saturation, float)
    if u_min is None or u_max is None:
        raise _R.bad_field(
            KIND,
            "u_min" if u_min is None else "u_max",
            "missing; the tanh output is scaled to [u_min, u_max] (give both, or an actuator saturation)",
        )
    for name, v in (("u_min", u_min), ("u_max", u_max)):
        _R.finite(KIND, name, v, "the tanh output needs a finite actuator range")
        if np.ndim(v) > 1 or np.size(v) not in (1, nu):
            raise _R.bad_field(KIND, name, f"expected a number or {nu} numbers (one per input), got {v!r}")
    _R.ordered(KIND, "u_max", u_min, u_max, ("u_min", "u_max"))
    lo = np.broadcast_to(np.asarray(u_min, float), (nu,))
    hi = np.broadcast_to(np.asarray(u_max, float), (nu,))
    return lo, hi


def mlp(
    nu: int = 1,
    ny: int = 1,
    *,
    hidden=(16,),
    features=("error", "measurement", "reference"),
    u_min=None,
    u_max=None,
    key=None,
    seed: int = 0,
    init_scale=1.0,
    input_scale=1.0,
    derivative_filter=0.0,
    plant=None,
    saturation=None,
) -> Controller:
    """An MLP policy controller (see the module docstring).

    Args:
      nu, ny: command and measurement sizes (taken from ``plant`` when it is given).
      hidden: units of each hidden layer (static), e.g. ``(16,)`` or ``(32, 32)``.
      features: the inputs, names from :data:`FEATURES`, in order (static).
      u_min, u_max: the actuator range the output is scaled to (finite; a number or ``(nu,)``;
        default ``saturation``, the actuator's range).
      key: a ``jax.random`` key for the initial weights; default ``jax.random.key(seed)``.
      seed: the key's seed when ``key`` is not given.
      init_scale: the initial weights' scale (LeCun normal times this).
      input_scale: a number or ``(n_in,)`` multiplying the features (normalisation; a params leaf).
      derivative_filter: time constant of the derivative feature's filter, s (a params leaf).
      plant: a plant whose ``nu`` / ``ny`` the policy fits (a task passes it).
      saturation: ``[lo, hi]`` default range (a task passes ``actuator.saturation``).

    Returns:
      A :class:`~jaxctrl.Controller` of kind ``"mlp"`` whose params are ``weights`` (the nested
      dict above), ``input_scale`` ``(n_in,)``, ``u_min`` / ``u_max`` ``(nu,)`` and, with the
      ``derivative`` feature, ``derivative_filter`` ``()``.
    """
    if plant is not None:
        nu, ny = int(plant.nu), int(plant.ny)
    for name, v in (("nu", nu), ("ny", ny)):
        if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
            raise _R.bad_field(KIND, name, f"expected a positive integer, got {v!r}")
    sizes_h = _sizes(hidden)
    feats = _features(features)
    lo, hi = _limits(u_min, u_max, saturation, nu)
    _R.positive(KIND, "init_scale", init_scale)
    _R.finite(KIND, "input_scale", input_scale)
    _R.nonnegative(KIND, "derivative_filter", derivative_filter, "a time constant, s")
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
        raise _R.bad_field(KIND, "seed", f"expected an integer, got {seed!r}")
    n_in = len(feats) * ny
    if np.ndim(input_scale) > 1 or np.size(input_scale) not in (1, n_in):
        msg = f"expected a number or {n_in} numbers (one per input: {feats} x {ny}), got {input_scale!r}"
        raise _R.bad_field(KIND, "input_scale", msg)
    f = jnp.result_type(float)
    key = jax.random.key(int(seed)) if key is None else key
    params = {
        "weights": init_weights(key, (n_in, *sizes_h, nu), float(init_scale), f),
        "input_scale": jnp.broadcast_to(jnp.asarray(input_scale, f), (n_in,)),
        "u_min": jnp.asarray(lo, f),
        "u_max": jnp.asarray(hi, f),
    }
    if "derivative" in feats:
        params["derivative_filter"] = jnp.asarray(derivative_filter, f)

    def init(p, y0):
        y0 = jnp.asarray(y0)
        z = jnp.zeros((ny,), y0.dtype)
        return MLPState(z, z, jnp.broadcast_to(y0, (ny,)))

    def update(p, s, ref, y, h):
        r = jnp.broadcast_to(ref.value, (ny,))
        e = r - y
        rate = (y - s.prev) / h
        if "derivative" in feats:
            alpha = h / (p["derivative_filter"] + h)
            deriv = s.derivative + alpha * (-rate - s.derivative)
        else:
            deriv = s.derivative
        signals = {"error": e, "measurement": y, "reference": r, "integral": s.integral, "derivative": deriv}
        x = jnp.concatenate([signals[k] for k in feats]) * p["input_scale"]
        mid, half = 0.5 * (p["u_max"] + p["u_min"]), 0.5 * (p["u_max"] - p["u_min"])
        u = jnp.clip(mid + half * forward(p["weights"], x), p["u_min"], p["u_max"])
        return u, MLPState(s.integral + h * e, deriv, y)

    return Controller(init, update, params, KIND)


def mlp_task(*, plant, saturation=None, hidden=(16,), features=("error", "measurement", "reference"), **kw):
    """``[controller] kind = "mlp"``: the policy sized for the task's plant, the range defaulting
    to ``actuator.saturation``."""
    hidden = list(hidden) if isinstance(hidden, list | tuple) else hidden
    return mlp(plant=plant, saturation=saturation, hidden=hidden, features=features, **kw)


SCHEMA = {
    "hidden": (object, "units of each hidden layer, a list of positive integers (default [16])"),
    "features": (object, f"the inputs, a list of names from {list(FEATURES)} (default error, measurement, reference)"),
    "u_min": (float, "lower end of the output range (default actuator.saturation)"),
    "u_max": (float, "upper end of the output range (default actuator.saturation)"),
    "seed": (int, "seed of the initial weights' PRNG key (default 0)"),
    "init_scale": (float, "scale of the initial weights (default 1)"),
    "input_scale": (float, "a number or one per input, multiplying the features (default 1)"),
    "derivative_filter": (float, "time constant of the derivative feature's filter, s (default 0)"),
}

_R.register_controller(KIND, mlp_task, SCHEMA)

__all__ = ["FEATURES", "MLPState", "forward", "init_weights", "mlp"]
