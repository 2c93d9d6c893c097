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
from jaxctrl.registry import ConfigError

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


def schema(names) -> dict:
    """``{field: type}`` for the registry: numbers, except the choices and flags of :data:`TYPES`."""
    return {n: TYPES.get(n, float) for n in names}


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
