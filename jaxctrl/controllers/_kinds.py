"""Task-file factories of the built-in controller kinds (registered in :mod:`jaxctrl.controllers`).

Each takes the table's fields as keywords and, by name, the task context it needs (see
:mod:`jaxctrl.registry`). The PID family reads the surrogate settings, the schedule's
``bumpless`` and the actuator's ``saturation`` (the anti-windup limits default to it); the
predictor's ``lag`` and the Smith predictor's ``model_delay`` default to the loop's
``dead_time``, and the Smith model's gain and time constant to those of an ``fopdt`` plant.

On an ``mjx_arm`` plant, ``kind = "p" | "pi" | "pd" | "pid"`` is the PID per joint of the
lecture: :func:`~jaxctrl.controllers.model_based.joint_pid` with the same gains (scalars apply
to every joint), its derivative on the measured joint velocity. The PID options that
``joint_pid`` does not have (``form = "standard"``, ``derivative_filter``, set-point weights,
feedforward, ``reset_on_step``) are refused there with a message naming the field.
"""

import numpy as np

from jaxctrl.controllers.compensation import predictor, smith
from jaxctrl.controllers.pid import ANTI_WINDUP, DERIVATIVE_ON, FEEDFORWARD, FORMS, PID_KINDS, pid
from jaxctrl.controllers.simple import LAWS, ON_WHEN, wall_follower
from jaxctrl.registry import ConfigError, Field

PID_GAINS = ("kp", "ki", "kd", "K", "Ti", "Td")
PID_COMMON = (
    "form",
    "derivative_on",
    "derivative_filter",
    "b_weight",
    "c_weight",
    "u_bias",
    "u_min",
    "u_max",
    "anti_windup",
    "tracking_gain",
    "feedforward",
    "feedforward_gain",
    "reset_on_step",
    "reset_threshold",
)
# Fields that are not numbers: their choices or type.
TYPES = {
    "form": FORMS,
    "derivative_on": DERIVATIVE_ON,
    "anti_windup": ANTI_WINDUP,
    "feedforward": FEEDFORWARD,
    "reset_on_step": bool,
    "on_when": ON_WHEN,
    "law": LAWS,
}


# Laws that act channel by channel, u_i from r_i and y_i: they need a plant with one output
# per input (or a single output). The task layer checks it and names the per-joint kind on arms.
PER_CHANNEL = (*PID_KINDS, "predictor", "smith", "bang_bang", "nonlinear_p", "habituation")
# The PID fields joint_pid has, and those it lacks with the value that leaves them out.
_JOINT_PID_FIELDS = ("kp", "ki", "kd", "u_bias", "u_min", "u_max", "anti_windup", "tracking_gain", "derivative_on")
_NOT_JOINT_PID = {
    "derivative_filter": 0.0,
    "b_weight": 1.0,
    "c_weight": 1.0,
    "feedforward": "none",
    "feedforward_gain": 1.0,
    "reset_on_step": False,
    "reset_threshold": 0.0,
}


F = Field
_U = "units of u"
_LIMIT = "the actuator's saturation when anti_windup is set, else "
# What each field of a built-in controller means: DOCS[kind][field], then COMMON[field] (the
# PID family's fields, shared by p, pi, pd, pid, predictor and smith). The defaults come from the
# factories' signatures unless a Field says otherwise. The reference docs/schema.md is made of these.
COMMON = {
    "kp": F(float, "proportional gain: u = kp e + ki int(e) + kd de/dt, e = r - y", "units of u per unit of e"),
    "ki": F(float, "integral gain", "units of u per unit of e per s"),
    "kd": F(float, "derivative gain", "units of u s per unit of e"),
    "K": F(
        float,
        "gain of the standard form (kp = K, ki = K / Ti, kd = K Td); needs form = 'standard'",
        "units of u per unit of e",
        "1.0",
    ),
    "Ti": F(float, "integral time of the standard form; inf: no integral action", "s", "inf", "> 0 or inf"),
    "Td": F(float, "derivative time of the standard form", "s", "0.0", ">= 0"),
    "form": F(FORMS, "'parallel' takes kp, ki, kd; 'standard' takes K, Ti, Td (static)"),
    "derivative_on": F(DERIVATIVE_ON, "differentiate the error c_weight r - y, or -y only (no kick on a step)"),
    "derivative_filter": F(
        float, "time constant Tf of the first-order filter on the derivative; 0: none", "s", allowed=">= 0"
    ),
    "b_weight": F(float, "set-point weight of the proportional term: P = kp (b_weight r - y)"),
    "c_weight": F(float, "set-point weight of the derivative term: s = c_weight r - y"),
    "u_bias": F(float, "constant added to the output", _U),
    "u_min": F(float, "lower output limit (the output is clipped)", _U, _LIMIT + "-inf", "< u_max; -inf: none"),
    "u_max": F(float, "upper output limit (the output is clipped)", _U, _LIMIT + "inf", "> u_min; inf: none"),
    "anti_windup": F(ANTI_WINDUP, "integrator windup cure while the output is clipped (static)"),
    "tracking_gain": F(float, "back-calculation rate; 0: ki / kp (1 / Ti)", "1/s", allowed=">= 0"),
    "feedforward": F(FEEDFORWARD, "'reference_rate' adds feedforward_gain dr/dt to the output (static)"),
    "feedforward_gain": F(float, "weight of the reference rate dr/dt in the output", "units of u s per unit of r"),
    "reset_on_step": F(bool, "zero the integral when the reference jumps by more than reset_threshold (static)"),
    "reset_threshold": F(
        float, "jump that resets the integral; 0: 1e-3 max(|r_k|, |r_k-1|)", "units of r", allowed=">= 0"
    ),
}
_ARM_LIMIT = "the model's motor torque limits"
_PAYLOAD = {
    "model_payload": F(
        float,
        "payload mass of the controller's model (its M, h, g); a mismatch with the plant's "
        "payload_mass is the model error",
        "kg",
        "the plant's payload",
        ">= 0",
    ),
    "model_payload_com": F(float, "centre of mass of that payload in the payload body frame (3,)", "m", "the plant's"),
}
_ARM_LIMITS = {
    "u_min": F(float, "lower torque limit per joint (the output is clipped)", "N m", _ARM_LIMIT),
    "u_max": F(float, "upper torque limit per joint (the output is clipped)", "N m", _ARM_LIMIT),
}
_JOINT = "per joint (a scalar applies to every joint)"
DOCS = {
    "bang_bang": {
        "u_on": F(float, "output while ON", _U),
        "u_off": F(float, "output while OFF (it starts OFF)", _U),
        "hysteresis": F(
            float, "half-width of the band around r inside which the last output is kept", "units of y", allowed=">= 0"
        ),
        "on_when": F(ON_WHEN, "'below': ON when y < r - hysteresis (a heater); 'above': ON when y > r + hysteresis"),
    },
    "nonlinear_p": {
        "k": F(float, "gain: u = u_bias + k f(e)", _U),
        "law": F(LAWS, "f(e) = sign(e) sqrt(|e|) (finite-time stop) or tanh(e / scale) (bounded effort)"),
        "scale": F(float, "error scale of the law", "units of e", allowed="> 0"),
        "u_bias": COMMON["u_bias"],
    },
    "habituation": {
        "kp": F(
            float,
            "gain towards the working setpoint s = r + delta: u = u_bias + kp (s - y)",
            "units of u per unit of y",
        ),
        "kh": F(float, "habituation rate: delta' = kh (y - s)", "1/s"),
        "u_bias": COMMON["u_bias"],
    },
    "wall_follower": {
        "k1": F(float, "heading gain: omega = -k1 h - (k2 / v0)(y - r)", "1/s"),
        "k2": F(float, "distance gain (e'' + k1 e' + k2 e = 0; critical at k1 = 2 sqrt(k2))", "1/s^2"),
        "v0": F(float, "the vehicle's speed the law assumes", "m/s", "the unicycle plant's v0 (else 1.0)"),
    },
    "dubins_tracking": {
        "kp": F(float, "position gain: F = m (kp e_p.b + kd e_v.b + a_r.b)", "1/s^2"),
        "kd": F(float, "velocity gain", "1/s"),
        "k_theta": F(float, "heading gain: M = J (k_theta e_th + k_omega e_w + w_r')", "1/s^2"),
        "k_omega": F(float, "yaw-rate gain", "1/s"),
        "m": F(float, "mass of the controller's model of the car", "kg"),
        "J": F(float, "yaw inertia of the controller's model of the car", "kg m^2"),
    },
    "predictor": {
        "lag": F(
            float,
            "look-ahead: the PID sees y + lag dy/dt",
            "s",
            "the loop's dead time (plant + actuator + sensor delay)",
        ),
        "rate_filter": F(float, "time constant of the filter on the rate estimate; 0: none", "s", allowed=">= 0"),
    },
    "smith": {
        "model_gain": F(
            float,
            "gain of the predictor's FOPDT model",
            "units of y per unit of u",
            "the fopdt plant's gain (required on other plants)",
        ),
        "model_tau": F(float, "time constant of the model", "s", "the fopdt plant's tau (required on other plants)"),
        "model_delay": F(float, "dead time of the model", "s", "the loop's dead time", ">= 0"),
        "max_delay": F(float, "largest model_delay a sweep may set (sizes the delay line; static)", "s", "model_delay"),
    },
    "joint_pid": {
        "kp": F(float, f"proportional gain {_JOINT}: tau = kp e + ki int(e) + kd de", "N m/rad"),
        "ki": F(float, f"integral gain {_JOINT}", "N m/(rad s)"),
        "kd": F(float, f"derivative gain {_JOINT}", "N m s/rad"),
        "u_bias": F(float, "constant torque added per joint", "N m"),
        "anti_windup": COMMON["anti_windup"],
        "tracking_gain": COMMON["tracking_gain"],
        "derivative_on": F(DERIVATIVE_ON, "'error': de = qd_d - qd; 'measurement': de = -qd"),
        **_ARM_LIMITS,
    },
    "pd_gravity": {
        "kp": F(float, f"stiffness {_JOINT}: tau = kp e + kd de + g~(q)", "N m/rad"),
        "kd": F(float, f"damping {_JOINT}", "N m s/rad"),
        **_PAYLOAD,
        **_ARM_LIMITS,
    },
    "computed_torque": {
        "kp": F(float, f"{_JOINT}: tau = M~(q)(qdd_d + kp e + ki int(e) + kd de) + h~(q, qd)", "1/s^2"),
        "ki": F(float, _JOINT, "1/s^3"),
        "kd": F(float, _JOINT, "1/s"),
        **_PAYLOAD,
        **_ARM_LIMITS,
    },
    "feedforward_torque": {
        "kp": F(
            float, f"{_JOINT}: tau = M~(q_d) qdd_d + h~(q_d, qd_d) + kp e + kd de (0: pure feedforward)", "N m/rad"
        ),
        "kd": F(float, _JOINT, "N m s/rad"),
        **_PAYLOAD,
        **_ARM_LIMITS,
    },
    "osc": {
        "kp": F(float, "task-space stiffness: a* = xdd_d + kd (xd_d - xd) + nu kp (x_d - x)", "1/s^2"),
        "kd": F(float, "task-space damping", "1/s"),
        "vmax": F(
            float,
            "speed cap of the spring's demand, nu = min(1, vmax / |kp e / kd|); inf: off",
            "m/s",
            allowed="> 0 or inf",
        ),
        "ko_p": F(float, "orientation stiffness (orientation = 'hold')", "1/s^2"),
        "ko_d": F(float, "orientation damping", "1/s"),
        "kp_null": F(float, "null-space stiffness towards the posture", "1/s^2"),
        "kd_null": F(float, "null-space damping", "1/s"),
        "posture": F(float, "null-space posture q_p (nq,)", "rad", "the initial joint configuration"),
        "orientation": F(str, "'hold': keep the site's initial orientation; 'free': position only"),
        "axes": F(str, "the controlled position axes, letters of 'xyz'"),
        "force_ff": F(float, "force the site exerts along the axes, J^T F_ff (per axis)", "N"),
        "singular_damping": F(
            float, "lambda of Lambda = (J M^-1 J^T + lambda I)^-1 near singularities", allowed=">= 0"
        ),
        **_PAYLOAD,
        **_ARM_LIMITS,
    },
    "force": {
        "kp": F(float, "x, y stiffness holding the site where it started", "N/m"),
        "kd": F(float, "x, y damping", "N s/m"),
        "kd_z": F(float, "damping of the approach along z", "N s/m"),
        "kfp": F(float, "proportional force-feedback gain on F_e = F_d - F_tip"),
        "kfi": F(float, "integral force-feedback gain", "1/s"),
        "ko_p": F(float, "orientation stiffness", "N m/rad"),
        "ko_d": F(float, "orientation damping", "N m s/rad"),
        "kd_null": F(float, "joint damping: tau -= kd_null qd", "N m s/rad"),
        "force_sensor": F(str, "name of the plant's touch sensor (a scalar normal force the plant outputs)"),
        **_PAYLOAD,
        **_ARM_LIMITS,
    },
}


def field(kind: str, name: str, typ=None) -> Field:
    """The registry :class:`Field` of controller ``kind``'s ``name``: its description from
    :data:`DOCS` / :data:`COMMON`, with type ``typ`` (default: :data:`TYPES`, else a number)."""
    doc = DOCS.get(kind, {}).get(name) or COMMON.get(name) or Field()
    return doc._replace(type=TYPES.get(name, float) if typ is None else typ)


def schema(names, kind: str | None = None) -> dict:
    """``{field: Field}`` for the registry: numbers, except the choices and flags of :data:`TYPES`,
    described by :data:`DOCS` (``kind``'s own) and :data:`COMMON`."""
    return {n: field(kind, n) for n in names}


def _pid_kw(kind, kw, *, where, gradient, gradient_width, bumpless, saturation) -> dict:
    """The :func:`~jaxctrl.controllers.pid` keywords of a PID-family table (form checked)."""
    form = kw.get("form", "parallel")
    std, par = {"K", "Ti", "Td"} & set(kw), {"kp", "ki", "kd"} & set(kw)
    if form == "standard" and par:
        raise ConfigError(f"{where}: controller.{sorted(par)[0]}: form = 'standard' takes K, Ti, Td (not kp, ki, kd)")
    if form == "parallel" and std:
        raise ConfigError(f"{where}: controller.{sorted(std)[0]}: K, Ti, Td need form = 'standard'")
    kind = kind if kind in PID_KINDS else "pid"
    kw = dict(kw, kind=kind, gradient=gradient, gradient_width=gradient_width, bumpless=bumpless)
    if kw.get("anti_windup", "none") != "none" and saturation is not None:
        # Anti-windup needs to know the limits: default them to the actuator's range.
        lo, hi = np.asarray(saturation, float)
        kw.setdefault("u_min", lo.tolist())
        kw.setdefault("u_max", hi.tolist())
    return kw


def _joint_pid(kind, kw, *, plant, where, saturation):
    """``kind = "pid"`` (or ``p``, ``pi``, ``pd``) on an arm: the per-joint law ``joint_pid``."""
    from jaxctrl.controllers.model_based import joint_pid_task

    law = f"on an mjx_arm plant, kind = {kind!r} is the PID per joint ('joint_pid', derivative on the joint velocity)"
    std = sorted({"K", "Ti", "Td"} & set(kw))
    if kw.get("form", "parallel") != "parallel" or std:
        key = std[0] if std else "form"
        raise ConfigError(f"{where}: controller.{key}: {law}: give kp, ki, kd (form = 'parallel')")
    for key, default in _NOT_JOINT_PID.items():
        if key in kw and kw[key] != default:
            raise ConfigError(f"{where}: controller.{key}: {law}, which has no {key}; remove it")
    out = {k: kw[k] for k in _JOINT_PID_FIELDS if k in kw}
    for gain in ("kp", "ki", "kd"):  # a PID's gains default to 0 (joint_pid's would not)
        out.setdefault(gain, 0.0)
    out.setdefault("anti_windup", "none")  # a PID's default
    if out["anti_windup"] != "none" and saturation is not None:
        lo, hi = np.asarray(saturation, float)
        out.setdefault("u_min", lo.tolist())
        out.setdefault("u_max", hi.tolist())
    return joint_pid_task(plant=plant, where=where, **out)


def pid_kind(kind: str):
    """The factory of ``kind = "p" | "pi" | "pd" | "pid"`` (on an arm: the PID per joint)."""

    def factory(
        *, where="task", gradient="exact", gradient_width=0.1, bumpless=False, saturation=None, plant=None, **kw
    ):
        if plant is not None and plant.kind == "mjx_arm":
            return _joint_pid(kind, kw, plant=plant, where=where, saturation=saturation)
        ctx = dict(where=where, gradient=gradient, gradient_width=gradient_width, bumpless=bumpless)
        return pid(**_pid_kw(kind, kw, saturation=saturation, **ctx))

    factory.__name__ = factory.__qualname__ = f"{kind}_task"
    factory.forwards = (pid,)  # its defaults, for the reference
    return factory


def predictor_task(
    *, where="task", dead_time=0.0, gradient="exact", gradient_width=0.1, bumpless=False, saturation=None, **kw
):
    """``kind = "predictor"``: the lecture's predictor around a PID (fields of both)."""
    own = {k: kw.pop(k) for k in ("lag", "rate_filter") if k in kw}
    ctx = dict(where=where, gradient=gradient, gradient_width=gradient_width, bumpless=bumpless)
    pid_kw = _pid_kw("predictor", kw, saturation=saturation, **ctx)
    own.setdefault("lag", dead_time)
    return predictor(pid(**pid_kw), **own)


def smith_task(
    *,
    where="task",
    plant,
    control_period,
    dead_time=0.0,
    gradient="exact",
    gradient_width=0.1,
    bumpless=False,
    saturation=None,
    **kw,
):
    """``kind = "smith"``: a Smith predictor around a PID (fields of both)."""
    own = {k: kw.pop(k) for k in ("model_gain", "model_tau", "model_delay", "max_delay") if k in kw}
    ctx = dict(where=where, gradient=gradient, gradient_width=gradient_width, bumpless=bumpless)
    pid_kw = _pid_kw("smith", kw, saturation=saturation, **ctx)
    own.setdefault("model_delay", dead_time)
    for key, pkey in (("model_gain", "gain"), ("model_tau", "tau")):
        if key not in own:
            if plant.kind != "fopdt":
                msg = f"missing; the Smith predictor's model needs it (plant {plant.kind!r} is not fopdt)"
                raise ConfigError(f"{where}: controller.{key}: {msg}")
            own[key] = float(np.asarray(plant.params[pkey]))
    return smith(pid(**pid_kw), period=control_period, **own)


def wall_follower_task(*, plant, **kw):
    """``kind = "wall_follower"``: ``v0`` defaults to a unicycle plant's speed."""
    if "v0" not in kw and plant.kind == "unicycle":
        kw["v0"] = float(np.asarray(plant.params["v0"]))
    return wall_follower(**kw)


# The functions the task factories pass their fields to: their signatures hold the defaults.
predictor_task.forwards = (predictor, pid)
smith_task.forwards = (smith, pid)
wall_follower_task.forwards = (wall_follower,)
