"""Gradient surrogates for hard non-smooth maps: exact forward values, chosen tangents.

A hard element (saturation, dead zone, quantization, a relay, a PWM comparator, the stick test
of static friction) has a zero or undefined derivative where it matters, so gradient-based
tuning sees nothing through it. Each such map here is written three ways:

``exact``
    the true map and its true derivative (almost everywhere).
``smooth``
    forward values of the true map, bit for bit; tangents of a smooth approximation of
    width ``width`` times the element's natural scale (documented per element).
``straight_through``
    forward values of the true map; tangents of the ideal map the element approximates
    (identity for saturation / dead zone / quantization, the averaged output for PWM, a hard
    sigmoid for a relay, the slipping branch for stiction).
``smooth_forward``
    the smooth approximation itself, forward and backward: the model whose finite
    differences the ``smooth`` tangents approximate (for checks, or to run a softened plant).

The forward value of ``smooth`` and ``straight_through`` is computed by the exact function
inside a ``jax.custom_jvp``, so a rollout is unchanged unless ``smooth_forward`` is asked for.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

GRADIENTS = ("exact", "smooth", "straight_through")
MODES = GRADIENTS + ("smooth_forward",)


def check(mode: str, where: str = "gradient") -> str:
    if mode not in MODES:
        raise ValueError(f"{where}: gradient must be one of {GRADIENTS} (or 'smooth_forward'), got {mode!r}")
    return mode


def surrogate(exact, smooth, straight, mode: str):
    """``f(*args)`` with the values of ``exact`` and the tangents picked by ``mode``.

    ``exact``, ``smooth`` and ``straight`` take the same array arguments and return arrays of the
    same shape and dtype; they must not close over traced values (pass them as arguments).
    Works under ``jit``, ``vmap``, ``grad`` and ``jvp``.
    """
    if mode == "exact":
        return exact
    if mode == "smooth_forward":
        return smooth
    tangent_fn = smooth if mode == "smooth" else straight

    f = jax.custom_jvp(exact)

    @f.defjvp
    def _jvp(primals, tangents):
        _, t = jax.jvp(tangent_fn, primals, tangents)
        return exact(*primals), t

    return f


def _softplus_w(z, w):
    return w * jax.nn.softplus(z / w)


def span_scale(lo, hi):
    """A positive, finite scale for the range ``[lo, hi]`` (infinite bounds allowed); no gradient."""
    lo, hi = jax.lax.stop_gradient(lo), jax.lax.stop_gradient(hi)
    fl, fh = jnp.isfinite(lo), jnp.isfinite(hi)
    span = jnp.where(fl & fh, hi - lo, jnp.where(fh, jnp.abs(hi), jnp.where(fl, jnp.abs(lo), 1.0)))
    return jnp.where(span > 0, span, 1.0)


def positive_scale(s):
    s = jax.lax.stop_gradient(jnp.abs(s))
    return jnp.where(s > 0, s, 1.0)


def soft_clip(x, lo, hi, w):
    """``x - w softplus((x - hi) / w) + w softplus((lo - x) / w)``: clip with rounded corners."""
    return x - _softplus_w(x - hi, w) + _softplus_w(lo - x, w)


def clip(x, lo, hi, mode: str = "exact", width: float = 0.1):
    """Saturation ``clip(x, lo, hi)``; smooth width ``width * (hi - lo)``; straight-through: identity.

    Infinite bounds are allowed (the smooth scale then falls back to the finite bound, or 1).
    """

    def exact(x, lo, hi):
        return jnp.clip(x, lo, hi)

    def smooth(x, lo, hi):
        return soft_clip(x, lo, hi, width * span_scale(lo, hi))

    def straight(x, lo, hi):
        return x

    shape = jnp.broadcast_shapes(jnp.shape(x), jnp.shape(lo), jnp.shape(hi))
    return surrogate(exact, smooth, straight, mode)(jnp.broadcast_to(x, shape), lo, hi)


def dead_zone(x, d, mode: str = "exact", width: float = 0.1):
    """``0`` for ``|x| <= d``, else ``x - sign(x) d``; smooth width ``width * d``; straight: identity."""

    def exact(x, d):
        return jnp.where(jnp.abs(x) <= d, jnp.zeros_like(x), x - jnp.sign(x) * d)

    def smooth(x, d):
        return x - soft_clip(x, -d, d, width * positive_scale(d))

    def straight(x, d):
        return x

    return surrogate(exact, smooth, straight, mode)(x, d)


def quantize(x, q, mode: str = "exact", width: float = 0.1):
    """``q round(x / q)`` (``x`` itself where ``q <= 0``).

    Smooth: a staircase whose risers are logistic ramps of width ``width * q`` centred on the
    half-steps, rescaled to be continuous; straight-through: identity.
    """

    def exact(x, q):
        qs = jnp.where(q > 0, q, 1.0)
        return jnp.where(q > 0, qs * jnp.round(x / qs), x)

    def smooth(x, q):
        qs = jnp.where(q > 0, q, 1.0)
        z = x / qs
        m = jax.lax.stop_gradient(jnp.floor(z))
        tau = width
        lo, hi = jax.nn.sigmoid(-0.5 / tau), jax.nn.sigmoid(0.5 / tau)
        frac = (jax.nn.sigmoid((z - m - 0.5) / tau) - lo) / (hi - lo)
        return jnp.where(q > 0, qs * (m + frac), x)

    def straight(x, q):
        return x

    return surrogate(exact, smooth, straight, mode)(x, q)


def switch(margin, on, a_on, a_off, mode: str = "exact", width=1.0):
    """A two-level switch: ``a_on`` where ``on`` else ``a_off`` (``on`` a bool array).

    ``margin`` is the signed distance past the switching threshold (``> 0`` on the ON side) in
    the units of ``width``, which is an absolute (traced or static) width. Smooth: the logistic
    ``a_off + (a_on - a_off) sigmoid(margin / width)``; straight-through: the hard sigmoid
    ``clip(1/2 + margin / (4 width), 0, 1)`` (same slope at the threshold).
    """
    onf = on.astype(jnp.result_type(a_on, a_off, margin))

    # ``w`` is an argument, not a closure: custom_jvp rules may not close over tracers.
    def exact(margin, onf, a_on, a_off, w):
        return jnp.where(onf > 0.5, a_on, a_off)

    def smooth(margin, onf, a_on, a_off, w):
        g = jax.nn.sigmoid(margin / w)
        return a_off + (a_on - a_off) * g

    def straight(margin, onf, a_on, a_off, w):
        g = jnp.clip(0.5 + margin / (4.0 * w), 0.0, 1.0)
        return a_off + (a_on - a_off) * g

    shape = jnp.broadcast_shapes(jnp.shape(margin), jnp.shape(a_on), jnp.shape(a_off), jnp.shape(onf))
    b = lambda a: jnp.broadcast_to(a, shape)  # noqa: E731
    w = jax.lax.stop_gradient(jnp.broadcast_to(jnp.asarray(width, onf.dtype), shape))
    return surrogate(exact, smooth, straight, mode)(b(margin), b(onf), b(a_on), b(a_off), w)
