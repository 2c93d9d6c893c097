"""Open loop, bang-bang, non-linear P, habituation and the wall follower."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl import _surrogate as sg
from jaxctrl import registry as _R
from jaxctrl._types import Controller

ON_WHEN = ("below", "above")  # bang_bang: ON when the output is below / above the band
LAWS = ("sqrt", "tanh")  # nonlinear_p: the shape of the law

def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def open_loop() -> Controller:
    """``u = r``: the reference is sent to the plant unchanged (no feedback)."""

    def init(p, y0):
        return ()

    def update(p, s, ref, y, h):
        return ref.value, s

    return Controller(init, update, {}, "none")


def bang_bang(
    u_on=1.0,
    u_off=0.0,
    hysteresis=0.0,
    on_when: str = "below",
    *,
    gradient: str = "exact",
    gradient_width: float = 0.1,
) -> Controller:
    """Two-level switching with a hysteresis band of half-width ``hysteresis`` around ``r``.

    ``on_when = "below"``: ON when ``y < r - hysteresis``, OFF when ``y > r + hysteresis``
    (a heater); ``"above"``: ON when ``y > r + hysteresis``, OFF when ``y < r - hysteresis``
    (an air conditioner). Inside the band the last output is kept; the controller starts OFF.
    With ``hysteresis = 0`` it switches on every crossing of ``r`` (chatter).

    Gradient surrogates (the output is unchanged): the switch is seen as a function of the
    signed distance ``m`` past the threshold that is active in the current state (``r - hb - y``
    when OFF, ``r + hb - y`` when ON, signs flipped for ``"above"``); ``"smooth"`` differentiates
    ``u_off + (u_on - u_off) sigmoid(m / w)``, ``"straight_through"`` the hard sigmoid of the
    same slope, with ``w = gradient_width * scale`` and ``scale`` the band ``2 hysteresis``, or
    ``|r|`` without hysteresis (1 if ``r = 0``).
    """
    if on_when not in ON_WHEN:
        raise ValueError(f"bang_bang: on_when must be 'below' or 'above', got {on_when!r}")
    _R.finite("bang_bang", "u_on", u_on)
    _R.finite("bang_bang", "u_off", u_off)
    _R.nonnegative("bang_bang", "hysteresis", hysteresis, "half-width of the band, units of y")
    sg.check(gradient, "bang_bang")
    params = {"u_on": _f(u_on), "u_off": _f(u_off), "hysteresis": _f(hysteresis)}

    def init(p, y0):
        return jnp.zeros_like(_f(y0), dtype=bool)

    def update(p, on, ref, y, h):
        r, hb = ref.value, p["hysteresis"]
        low, high = y < r - hb, y > r + hb
        turn_on, turn_off = (low, high) if on_when == "below" else (high, low)
        prev = on
        on = jnp.where(turn_on, True, jnp.where(turn_off, False, on))
        if gradient == "exact":
            return jnp.where(on, p["u_on"], p["u_off"]), on
        thr = jnp.where(prev, r + hb, r - hb) if on_when == "below" else jnp.where(prev, r - hb, r + hb)
        margin = (thr - y) if on_when == "below" else (y - thr)
        scale = jax.lax.stop_gradient(jnp.where(hb > 0, 2.0 * hb, jnp.abs(r)))
        w = gradient_width * jnp.where(scale > 0, scale, 1.0)
        # margin > 0 exactly when the new state is ON (ties aside), so the state stays discrete.
        return sg.switch(margin, on, p["u_on"], p["u_off"], gradient, w), on

    return Controller(init, update, params, "bang_bang")


def nonlinear_p(k=1.0, law: str = "sqrt", scale=1.0, u_bias=0.0) -> Controller:
    """Non-linear proportional control ``u = u_bias + k f(e)`` (lecture's ``u = -f(e)``).

    ``law = "sqrt"``: ``f(e) = sign(e) sqrt(|e|)``; on a velocity-controlled plant ``x' = u`` it
    stops in finite time ``2 sqrt(|e0|) / k``. ``law = "tanh"``: ``f(e) = tanh(e / scale)``,
    bounded effort ``|u - u_bias| < k``.
    """
    if law not in LAWS:
        raise ValueError(f"nonlinear_p: law must be 'sqrt' or 'tanh', got {law!r}")
    _R.finite("nonlinear_p", "k", k)
    _R.positive("nonlinear_p", "scale", scale, "units of e")
    _R.finite("nonlinear_p", "u_bias", u_bias)
    params = {"k": _f(k), "scale": _f(scale), "u_bias": _f(u_bias)}

    def init(p, y0):
        return ()

    def update(p, s, ref, y, h):
        e = (ref.value - y) / p["scale"]
        if law == "sqrt":
            # Safe square root: finite gradient at e = 0 (the true one is infinite there).
            a = jnp.abs(e)
            safe = jnp.where(a > 1e-12, a, 1.0)
            f = jnp.where(a > 1e-12, jnp.sign(e) * jnp.sqrt(safe), 0.0) * jnp.sqrt(p["scale"])
        else:
            f = jnp.tanh(e)
        return p["u_bias"] + p["k"] * f, s

    return Controller(init, update, params, "nonlinear_p")


def habituation(kp=1.0, kh=0.1, u_bias=0.0) -> Controller:
    """P control toward a setpoint that habituates to the output (lecture: ``x_set' = k_h e``).

    ``u = u_bias + kp (s - y)`` with the working setpoint ``s = r + delta`` and
    ``delta' = kh (y - s)``: a persistent error is slowly accepted instead of fought, so the
    effort against a constant load decays (``kh << kp``).
    """
    for name, v in (("kp", kp), ("kh", kh), ("u_bias", u_bias)):
        _R.finite("habituation", name, v)
    params = {"kp": _f(kp), "kh": _f(kh), "u_bias": _f(u_bias)}

    def init(p, y0):
        return jnp.zeros_like(_f(y0))

    def update(p, delta, ref, y, h):
        sp = ref.value + delta
        u = p["u_bias"] + p["kp"] * (sp - y)
        return u, delta + h * p["kh"] * (y - sp)

    return Controller(init, update, params, "habituation")


def wall_follower(k1=1.0, k2=1.0, v0=1.0) -> Controller:
    """Lecture wall follower: ``omega = -k1 heading - (k2 / v0) (distance - r)``.

    For a unicycle at speed ``v0`` the distance error obeys ``e'' + k1 e' + k2 e = 0`` near the
    wall: a damped spring, critically damped at ``k1 = 2 sqrt(k2)``. ``y = [distance, heading]``.
    ``v0`` must match the plant's speed.
    """
    _R.finite("wall_follower", "k1", k1)
    _R.finite("wall_follower", "k2", k2)
    _R.finite("wall_follower", "v0", v0, "the unicycle's speed")
    if not isinstance(v0, jax.core.Tracer) and np.any(np.asarray(v0, float) == 0):
        raise _R.bad_field("wall_follower", "v0", "expected a non-zero speed (the law divides by v0), got 0.0")
    params = {"k1": _f(k1), "k2": _f(k2), "v0": _f(v0)}

    def init(p, y0):
        return ()

    def update(p, s, ref, y, h):
        omega = -p["k1"] * y[1:2] + (p["k2"] / p["v0"]) * (ref.value[:1] - y[:1])
        return omega, s

    return Controller(init, update, params, "wall_follower")
