"""The PID family: one discrete PID with the options industrial controllers have.

Sign convention: the error is ``e = r - y`` and ``u = kp e + ki int(e) + kd de/dt``. The lecture
notes write ``e = x - x_set`` and ``u = -k e``: the same law with both signs flipped, so their
positive gains are ours.

The law, evaluated every controller period ``h`` (Astrom & Hagglund's discrete form)::

    P   = kp (b_weight r - y)
    D_k = (Tf D_{k-1} + kd (s_k - s_{k-1})) / (Tf + h),  s = c_weight r - y  (or -y on measurement)
    v   = u_bias + P + I_k + D_k + feedforward_gain dr/dt (if feedforward = "reference_rate")
    u   = clip(v, u_min, u_max)
    I_{k+1} = I_k + ki h e   (+ h tracking_gain (u - v) for back-calculation;
                              held while saturated and pushing outwards for "clamp")

``Tf = derivative_filter`` (s, 0 = unfiltered backward difference). The reference is zero
before ``t = 0``, so a derivative on the error kicks once at the first sample, the discrete
counterpart of the impulse a continuous PD gives to a step. ``form = "standard"`` takes
``K, Ti, Td`` with ``kp = K, ki = K / Ti, kd = K Td`` (``Ti = inf`` disables the integral).

Windup cures beyond the anti-windup above (see ``docs/nonidealities.md``):

* ``reset_on_step``: ``I_k = 0`` when the reference jumps, i.e. when
  ``|r_k - r_{k-1} - h (dr_k + dr_{k-1}) / 2| > reset_threshold`` (per channel; the rate term
  ignores ramps and smooth references; ``reset_threshold = 0`` means ``1e-3 max(|r_k|, |r_{k-1}|)``).
* ``bumpless``: when ``kp`` or ``b_weight`` change between two updates (a gain schedule), the
  integral absorbs the change of the proportional term at the current signals,
  ``I_k += kp_old (b_old r - y) - kp_new (b_new r - y)``, so ``u`` does not jump. ``ki`` and
  ``kd`` changes are bumpless by construction (the integral and the filtered derivative are
  stored in units of ``u``). Without integral action (``ki = 0``) there is no integrator to
  absorb the bump and the output jumps.

``gradient`` picks the surrogate of the output clip ``[u_min, u_max]`` (see
:mod:`jaxctrl._surrogate`); the forward law is unchanged.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jaxctrl import _surrogate as sg
from jaxctrl import registry as _R
from jaxctrl._static import known_unbounded, known_zero
from jaxctrl._types import Controller

FORMS = ("parallel", "standard")
DERIVATIVE_ON = ("error", "measurement")
ANTI_WINDUP = ("none", "clamp", "back_calculation")
FEEDFORWARD = ("none", "reference_rate")
PID_KINDS = {"p": ("kp",), "pi": ("kp", "ki"), "pd": ("kp", "kd"), "pid": ("kp", "ki", "kd")}
STANDARD_FIELDS = {"p": ("K",), "pi": ("K", "Ti"), "pd": ("K", "Td"), "pid": ("K", "Ti", "Td")}


class PIDState(NamedTuple):
    integral: jnp.ndarray  # (n,) integral term I_k, in units of u
    derivative: jnp.ndarray  # (n,) filtered derivative term D_{k-1}, in units of u
    prev: jnp.ndarray  # (n,) previous derivative signal s_{k-1}
    ref_last: jnp.ndarray | None = None  # (n,) previous reference (reset_on_step only)
    rate_last: jnp.ndarray | None = None  # (n,) previous reference rate (reset_on_step only)
    kp_last: jnp.ndarray | None = None  # kp of the previous update (bumpless only)
    b_last: jnp.ndarray | None = None  # b_weight of the previous update (bumpless only)


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _check(name, value, allowed):
    if value not in allowed:
        raise _R.bad_field("pid", name, f"expected one of {allowed}, got {value!r}{_R.did_you_mean(value, allowed)}")


def check_numbers(kind: str, values: dict) -> None:
    """Validate a PID's numeric settings (gains finite; limits, filters, times as the law needs)."""
    rules = {
        "derivative_filter": ("nonnegative", "a time constant, s"),
        "tracking_gain": ("nonnegative", "1/s"),
        "reset_threshold": ("nonnegative", "units of r"),
        "Td": ("nonnegative", "s"),
    }
    for name, v in values.items():
        if v is None:
            continue
        if name == "Ti":
            _R.positive(kind, name, v, "s; inf disables the integral", inf_ok=True)
        elif name in ("u_min", "u_max"):
            _R.finite(kind, name, v, "inf for no limit", inf_ok=True)
        elif name in rules:
            getattr(_R, rules[name][0])(kind, name, v, rules[name][1])
        else:
            _R.finite(kind, name, v)
    if values.get("u_min") is not None and values.get("u_max") is not None:
        _R.ordered(kind, "u_max", values["u_min"], values["u_max"], ("u_min", "u_max"))


def windup_increment(mode: str, p, d_int, v, u, kp, ki, h):
    """The integral's increment ``d_int`` after anti-windup (one law for every PID of jaxctrl).

    Args:
      mode: ``"none"``, ``"clamp"`` (hold the integral while the output is saturated and the
        error pushes further out) or ``"back_calculation"`` (bleed it by ``h kt (u - v)``, with
        ``kt = p["tracking_gain"]`` in 1/s, or ``ki / kp`` where that is 0).
      p: the controller params (``u_min``, ``u_max``, ``tracking_gain``).
      d_int: the plain increment ``ki h e``; v: the unclipped output; u: the clipped output.
      kp, ki: the gains in parallel form; h: the controller period, s.
    """
    if mode == "clamp":
        pushing_out = ((v > p["u_max"]) & (d_int > 0)) | ((v < p["u_min"]) & (d_int < 0))
        return jnp.where(pushing_out, 0.0, d_int)
    if mode == "back_calculation":
        kt = p["tracking_gain"]
        kt = jnp.where(kt > 0, kt, ki / jnp.where(kp != 0, kp, 1.0))
        return d_int + h * kt * (u - v)
    return d_int


def gains(params, form: str = "parallel"):
    """``(kp, ki, kd)`` from either form's params."""
    if form == "standard":
        K = params["K"]
        return K, K / params["Ti"], K * params["Td"]
    return params["kp"], params["ki"], params["kd"]


def pid(
    kp=0.0,
    ki=0.0,
    kd=0.0,
    *,
    K=None,
    Ti=None,
    Td=None,
    form: str = "parallel",
    derivative_on: str = "error",
    derivative_filter=0.0,
    b_weight=1.0,
    c_weight=1.0,
    u_bias=0.0,
    u_min=-jnp.inf,
    u_max=jnp.inf,
    anti_windup: str = "none",
    tracking_gain=0.0,
    feedforward: str = "none",
    feedforward_gain=1.0,
    reset_on_step: bool = False,
    reset_threshold=0.0,
    bumpless: bool = False,
    gradient: str = "exact",
    gradient_width: float = 0.1,
    kind: str = "pid",
) -> Controller:
    """A PID controller (see the module docstring for the exact law).

    Gains may be scalars or ``(n,)`` vectors (one per output channel). ``tracking_gain`` (1/s)
    sets how fast back-calculation unwinds the integrator; 0 picks ``ki / kp`` (``1 / Ti``).
    ``reset_on_step`` (static) zeroes the integral when the reference jumps by more than
    ``reset_threshold`` (units of r); ``bumpless`` (static) keeps ``u`` continuous when gains
    change during a rollout; ``gradient``, ``gradient_width`` (static) pick the surrogate of
    the output clip.
    """
    sg.check(gradient, "pid")
    check_numbers(
        kind,
        dict(
            kp=kp,
            ki=ki,
            kd=kd,
            K=K,
            Ti=Ti,
            Td=Td,
            derivative_filter=derivative_filter,
            b_weight=b_weight,
            c_weight=c_weight,
            u_bias=u_bias,
            u_min=u_min,
            u_max=u_max,
            tracking_gain=tracking_gain,
            feedforward_gain=feedforward_gain,
            reset_threshold=reset_threshold,
        ),
    )
    _check("form", form, FORMS)
    _check("derivative_on", derivative_on, DERIVATIVE_ON)
    _check("anti_windup", anti_windup, ANTI_WINDUP)
    _check("feedforward", feedforward, FEEDFORWARD)
    if form == "standard":
        K = 1.0 if K is None else K
        Ti = jnp.inf if Ti is None else Ti
        Td = 0.0 if Td is None else Td
        params = {"K": _f(K), "Ti": _f(Ti), "Td": _f(Td)}
    else:
        params = {"kp": _f(kp), "ki": _f(ki), "kd": _f(kd)}
    params.update(
        derivative_filter=_f(derivative_filter),
        b_weight=_f(b_weight),
        c_weight=_f(c_weight),
        u_bias=_f(u_bias),
        u_min=_f(u_min),
        u_max=_f(u_max),
    )
    if anti_windup == "back_calculation":
        params["tracking_gain"] = _f(tracking_gain)
    if feedforward == "reference_rate":
        params["feedforward_gain"] = _f(feedforward_gain)
    if reset_on_step:
        params["reset_threshold"] = _f(reset_threshold)

    def init(p, y0):
        y0 = _f(y0)
        z = jnp.zeros_like(y0)
        s = PIDState(z, z, -y0)
        if reset_on_step:
            s = s._replace(ref_last=z, rate_last=z)
        if bumpless:
            kp_ = gains(p, form)[0]
            s = s._replace(kp_last=kp_ + z, b_last=p["b_weight"] + z)
        return s

    def update(p, s: PIDState, ref, y, h):
        kp_, ki_, kd_ = gains(p, form)
        r = ref.value
        e = r - y
        integral = s.integral
        if bumpless:
            bump = s.kp_last * (s.b_last * r - y) - kp_ * (p["b_weight"] * r - y)
            integral = jnp.where(ki_ != 0, integral + bump, integral)
        if reset_on_step:
            dev = jnp.abs(r - s.ref_last - 0.5 * h * (ref.rate + s.rate_last))
            thr = p["reset_threshold"]
            thr = jnp.where(thr > 0, thr, 1e-3 * jnp.maximum(jnp.abs(r), jnp.abs(s.ref_last)))
            integral = jnp.where(dev > thr, jnp.zeros_like(integral), integral)
        prop = kp_ * (p["b_weight"] * r - y)
        sig = (p["c_weight"] * r - y) if derivative_on == "error" else -y
        tf = p["derivative_filter"]
        if known_zero(tf):  # unfiltered: the same value, and D_{k-1} leaves the loop carry
            deriv = kd_ * (sig - s.prev) / h
        else:
            deriv = (tf * s.derivative + kd_ * (sig - s.prev)) / (tf + h)
        v = p["u_bias"] + prop + integral + deriv
        if feedforward == "reference_rate":
            v = v + p["feedforward_gain"] * ref.rate
        if known_unbounded(p["u_min"], p["u_max"]):
            u = v
        else:
            u = sg.clip(v, p["u_min"], p["u_max"], gradient, gradient_width)
        d_int = windup_increment(anti_windup, p, ki_ * h * e, v, u, kp_, ki_, h)
        new = PIDState(integral + d_int, deriv, sig)
        if reset_on_step:
            new = new._replace(ref_last=r + jnp.zeros_like(integral), rate_last=ref.rate + jnp.zeros_like(integral))
        if bumpless:
            new = new._replace(kp_last=kp_ + jnp.zeros_like(integral), b_last=p["b_weight"] + jnp.zeros_like(integral))
        return u, new

    return Controller(init, update, params, kind)
