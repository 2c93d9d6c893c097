"""Joint-space and model-based controllers for MJX arms (``mjx_arm`` plants).

Torques are N m, angles rad; ``e = q_d - q`` and ``de = qd_d - qd`` with ``q_d, qd_d, qdd_d``
the reference value, rate and acceleration (``(nq,)`` each, exact for smooth references, see
:mod:`jaxctrl.trajectories`). Gains may be scalars (every joint) or ``(nq,)`` vectors. Every
output is clipped to ``[u_min, u_max]``, by default the model's motor torque limits.

    joint_pid           tau = kp e + ki int(e) + kd de                  (no model)
    pd_gravity          tau = kp e + kd de + g~(q)
    computed_torque     tau = M~(q) (qdd_d + kp e + ki int(e) + kd de) + h~(q, qd)
    feedforward_torque  tau = M~(q_d) qdd_d + h~(q_d, qd_d) + kp e + kd de   (kp = kd = 0: pure)
    osc                 tau = J^T (Lambda a* + F_ff) + N^T M~ (kp_null (q_p - q) - kd_null qd) + h~(q, qd)
    force               tau = g~(q) + J^T [motion PD in x, y and orientation;
                                           -(F_d + kfp F_e + kfi int(F_e)) - kd_z vz along z]
                              - kd_null qd

``M~, h~, g~`` come from the *controller's* model: the plant's model with the payload the
controller believes in (``model_payload``, kg, and ``model_payload_com``, m), by default the
plant's nominal payload. A mismatch with the plant's ``payload_mass`` is the model error that
feedback has to absorb (lecture: "mixed position and torque control"). ``h~`` includes Coriolis,
centrifugal, gravity and joint-damping torques; ``g~`` gravity only.

OSC (operational space, Khatib): ``a* = xdd_d + kd (xd_d - xd) + nu kp (x_d - x)`` on the chosen
position ``axes`` of the end-effector site, plus (``orientation = "hold"``) the orientation
spring ``ko_p e_rot - ko_d omega`` towards the site's initial orientation; gains are
accelerations (1/s^2, 1/s). ``Lambda = (J M^-1 J^T + lambda I)^-1``, ``N^T = I - J^T Jbar^T``,
``Jbar = M^-1 J^T Lambda`` (dynamically consistent null space). Velocity saturation (lecture):
``nu = min(1, vmax / |kp e / kd|)`` caps the speed the spring asks for at ``vmax`` (m/s);
``vmax = inf`` turns it off. The posture ``q_p`` is the initial joint configuration unless
``posture`` is given.

Compliant motion (lecture): ``kp`` and ``kd`` are per axis, so a stiffness turned down on one
axis makes that direction compliant; ``kp = 0`` there leaves pure damping, ``a* = xdd_d + kd
(xd_d - xd)``, and the reference's position on that axis is ignored. ``force_ff`` (N, per axis,
default 0) is a force the site exerts along the axes, ``J^T F_ff`` (e.g. ``[0, 0, -5]`` presses
on a table with 5 N whatever its height): with ``kp_z = 0`` the contact force settles at it.

Force (lecture's force control with force feedback) presses on a horizontal surface along
``-z``: ``F_e = F_d - F_tip`` with ``F_tip`` the normal force of the plant's touch sensor
(``force_sensor``, which the plant must output) and ``F_d`` the reference (N, ``(1,)``). In x, y
the site is held where it started (``kp`` N/m, ``kd`` N s/m) and so is its orientation
(``ko_p`` N m/rad, ``ko_d`` N m s/rad); ``kd_z`` (N s/m) damps the approach along z.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxctrl import registry as _R
from jaxctrl._types import Controller, Plant
from jaxctrl.controllers import _kinds
from jaxctrl.controllers.pid import ANTI_WINDUP, DERIVATIVE_ON, windup_increment
from jaxctrl.plants.mjx import Arm, arm_of
from jaxctrl.registry import ConfigError

ORIENTATION = ("hold", "free")
_AXES = {"x": 0, "y": 1, "z": 2}


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _choice(kind, name, value, allowed):
    if value not in allowed:
        raise _R.bad_field(kind, name, f"expected one of {allowed}, got {value!r}{_R.did_you_mean(value, allowed)}")


_RULES = {
    "vmax": ("positive", "m/s; inf turns the velocity saturation off", True),
    "singular_damping": ("nonnegative", "", False),
    "model_payload": ("nonnegative", "a mass, kg", False),
    "tracking_gain": ("nonnegative", "1/s", False),
    "u_min": ("finite", "N m", True),
    "u_max": ("finite", "N m", True),
}


def _numbers(kind, **values):
    """Validate an arm controller's numeric settings: gains finite, the rest as :data:`_RULES`."""
    for name, v in values.items():
        if v is None:
            continue
        rule, what, inf_ok = _RULES.get(name, ("finite", "", False))
        getattr(_R, rule)(kind, name, v, what, inf_ok=inf_ok)
    if values.get("u_min") is not None and values.get("u_max") is not None:
        _R.ordered(kind, "u_max", values["u_min"], values["u_max"], ("u_min", "u_max"))


def _torque_arm(plant: Plant, kind: str) -> Arm:
    arm = arm_of(plant)
    if not arm.joint_actuated:
        raise ValueError(
            f"{kind}: needs one torque motor (gear 1) per joint, actuator i on joint i; model {arm.name!r} differs"
        )
    if "qpos" not in arm.slices or "qvel" not in arm.slices:
        raise ValueError(f"{kind}: the plant outputs must include 'qpos' and 'qvel', got {list(arm.outputs)}")
    return arm


def _limits(arm: Arm, u_min, u_max):
    lo = arm.ctrlrange[:, 0] if u_min is None else np.broadcast_to(np.asarray(u_min, float), (arm.nu,))
    hi = arm.ctrlrange[:, 1] if u_max is None else np.broadcast_to(np.asarray(u_max, float), (arm.nu,))
    return {"u_min": _f(lo), "u_max": _f(hi)}


def _model_params(arm: Arm, model_payload, model_payload_com):
    if arm.payload is None:
        if model_payload is not None or model_payload_com is not None:
            raise ValueError(f"model_payload: model {arm.name!r} has no body 'payload'")
        return {}
    mp = arm.defaults["payload_mass"] if model_payload is None else model_payload
    mc = (
        arm.defaults["payload_com"]
        if model_payload_com is None
        else np.broadcast_to(np.asarray(model_payload_com, float), (3,))
    )
    return {"model_payload": _f(mp), "model_payload_com": _f(mc)}


def controller_model(arm: Arm, p):
    """The ``mjx.Model`` a model-based controller uses (its believed payload applied)."""
    if "model_payload" in p:
        return arm.model({"payload_mass": p["model_payload"], "payload_com": p["model_payload_com"]}, derived=False)
    return arm.model({}, derived=False)


def _vec(p, key, n):
    return jnp.broadcast_to(p[key], (n,))


def _every(ref, n):
    """The reference for ``n`` channels: a one-channel reference applies to every one."""
    if ref.value.shape == (1,) and n != 1:
        return tuple(jnp.broadcast_to(x, (n,)) for x in ref)
    return ref.value, ref.rate, ref.accel


def _joint_ref(kind, arm, ref):
    if ref.value.shape not in ((arm.nq,), (1,)):
        raise ValueError(
            f"{kind}: the reference must give one joint position per joint, shape ({arm.nq},), or one for "
            f"every joint; got {ref.value.shape}"
        )
    return _every(ref, arm.nq)


def _reference_channels(update, n):
    """Mark ``update`` with the reference size it expects (the task layer checks a reference
    against it and applies a one-channel reference to every channel)."""
    update.reference_channels = n
    return update


def _clip(p, u):
    return jnp.clip(u, p["u_min"], p["u_max"])


# ------------------------------------------------------------------------------------ joint PID
class JointPIDState(NamedTuple):
    integral: jnp.ndarray  # (nq,) integral term, N m


def joint_pid(
    plant: Plant,
    kp=100.0,
    ki=0.0,
    kd=10.0,
    *,
    u_bias=0.0,
    u_min=None,
    u_max=None,
    anti_windup: str = "clamp",
    tracking_gain=0.0,
    derivative_on: str = "error",
) -> Controller:
    """Independent PID per joint: ``tau = u_bias + kp e + I + kd de``, clipped.

    The derivative uses the measured joint velocity (``de = qd_d - qd``, or ``-qd`` with
    ``derivative_on = "measurement"``), not a finite difference. Anti-windup as in
    :func:`jaxctrl.controllers.pid`: ``"clamp"`` holds the integral while saturated and pushing
    outwards; ``"back_calculation"`` bleeds it at ``tracking_gain`` (1/s, 0 picks ``ki / kp``).
    """
    kind = "joint_pid"
    _choice(kind, "anti_windup", anti_windup, ANTI_WINDUP)
    _choice(kind, "derivative_on", derivative_on, DERIVATIVE_ON)
    _numbers(kind, kp=kp, ki=ki, kd=kd, u_bias=u_bias, u_min=u_min, u_max=u_max, tracking_gain=tracking_gain)
    arm = _torque_arm(plant, kind)
    n = arm.nq
    params = {"kp": _f(kp), "ki": _f(ki), "kd": _f(kd), "u_bias": _f(u_bias), **_limits(arm, u_min, u_max)}
    if anti_windup == "back_calculation":
        params["tracking_gain"] = _f(tracking_gain)

    def init(p, y0):
        return JointPIDState(jnp.zeros((n,), _f(y0).dtype))

    def update(p, s, ref, y, h):
        q, qd = arm.split(y)
        r, rd, _ = _joint_ref(kind, arm, ref)
        kp_, ki_, kd_ = (_vec(p, k, n) for k in ("kp", "ki", "kd"))
        e = r - q
        de = rd - qd if derivative_on == "error" else -qd
        v = p["u_bias"] + kp_ * e + s.integral + kd_ * de
        u = _clip(p, v)
        d_int = windup_increment(anti_windup, p, ki_ * h * e, v, u, kp_, ki_, h)
        return u, JointPIDState(s.integral + d_int)

    return Controller(init, _reference_channels(update, n), params, kind)


# ------------------------------------------------------------------------------------ PD + gravity
def pd_gravity(
    plant: Plant,
    kp=100.0,
    kd=10.0,
    *,
    model_payload=None,
    model_payload_com=None,
    u_min=None,
    u_max=None,
) -> Controller:
    """PD plus gravity compensation from the controller's model: ``tau = kp e + kd de + g~(q)``.

    With an exact model the steady state of a set-point is exact (the lecture's PD offset
    ``kp e = g(q)`` disappears); with ``model_payload`` wrong, ``kp e_ss = g(q) - g~(q)``.
    """
    return _pd_plus_model(
        plant,
        "pd_gravity",
        kp,
        kd,
        model_payload,
        model_payload_com,
        u_min,
        u_max,
        lambda arm, model, q, r, rd, rdd: arm.gravity_torque(model, q),
    )


def _pd_plus_model(plant, kind, kp, kd, model_payload, model_payload_com, u_min, u_max, model_torque) -> Controller:
    """Stateless joint PD plus a torque from the controller's model:
    ``tau = kp e + kd de + model_torque(arm, model, q, r, rd, rdd)``, clipped to the limits."""
    _numbers(kind, kp=kp, kd=kd, model_payload=model_payload, model_payload_com=model_payload_com)
    _numbers(kind, u_min=u_min, u_max=u_max)
    arm = _torque_arm(plant, kind)
    n = arm.nq
    params = {
        "kp": _f(kp),
        "kd": _f(kd),
        **_model_params(arm, model_payload, model_payload_com),
        **_limits(arm, u_min, u_max),
    }

    def init(p, y0):
        return ()

    def update(p, s, ref, y, h):
        q, qd = arm.split(y)
        r, rd, rdd = _joint_ref(kind, arm, ref)
        tau = model_torque(arm, controller_model(arm, p), q, r, rd, rdd)
        u = _vec(p, "kp", n) * (r - q) + _vec(p, "kd", n) * (rd - qd) + tau
        return _clip(p, u), s

    return Controller(init, _reference_channels(update, n), params, kind)


# ------------------------------------------------------------------------------------ computed torque
class IntegralState(NamedTuple):
    integral: jnp.ndarray  # (nq,) int(e) dt, rad s


def computed_torque(
    plant: Plant,
    kp=100.0,
    ki=0.0,
    kd=20.0,
    *,
    model_payload=None,
    model_payload_com=None,
    u_min=None,
    u_max=None,
) -> Controller:
    """Computed torque (inverse dynamics + PID on the error, lecture's mixed control).

    ``tau = M~(q) (qdd_d + kp e + ki int(e) + kd de) + h~(q, qd)``. With an exact model the
    error obeys ``e'' + kd e' + kp e + ki int(e) = 0`` for every joint: gains are 1/s^2, 1/s^3
    and 1/s (``kp = wn^2``, ``kd = 2 zeta wn``), the same for every joint and configuration.
    """
    kind = "computed_torque"
    _numbers(kind, kp=kp, ki=ki, kd=kd, model_payload=model_payload, model_payload_com=model_payload_com)
    _numbers(kind, u_min=u_min, u_max=u_max)
    arm = _torque_arm(plant, kind)
    n = arm.nq
    params = {
        "kp": _f(kp),
        "ki": _f(ki),
        "kd": _f(kd),
        **_model_params(arm, model_payload, model_payload_com),
        **_limits(arm, u_min, u_max),
    }

    def init(p, y0):
        return IntegralState(jnp.zeros((n,), _f(y0).dtype))

    def update(p, s, ref, y, h):
        q, qd = arm.split(y)
        r, rd, rdd = _joint_ref(kind, arm, ref)
        e = r - q
        M, bias = arm.dynamics(controller_model(arm, p), q, qd)
        v = rdd + _vec(p, "kp", n) * e + _vec(p, "ki", n) * s.integral + _vec(p, "kd", n) * (rd - qd)
        return _clip(p, M @ v + bias), IntegralState(s.integral + h * e)

    return Controller(init, _reference_channels(update, n), params, kind)


def feedforward_torque(
    plant: Plant,
    kp=0.0,
    kd=0.0,
    *,
    model_payload=None,
    model_payload_com=None,
    u_min=None,
    u_max=None,
) -> Controller:
    """Feedforward torque from the model along the reference, plus optional PD.

    ``tau = M~(q_d) qdd_d + h~(q_d, qd_d) + kp e + kd de``. With ``kp = kd = 0`` it is pure
    feedforward: exact only with an exact model and no initial error; otherwise it drifts.
    """

    def model_torque(arm, model, q, r, rd, rdd):
        M, bias = arm.dynamics(model, r, rd)
        return M @ rdd + bias

    return _pd_plus_model(
        plant, "feedforward_torque", kp, kd, model_payload, model_payload_com, u_min, u_max, model_torque
    )


# ------------------------------------------------------------------------------------ task space
def _rot_error(R, Rd):
    """Rotation error ``(3,)`` taking ``R`` towards ``Rd`` (small-angle axis-angle, world)."""
    return 0.5 * (jnp.cross(R[:, 0], Rd[:, 0]) + jnp.cross(R[:, 1], Rd[:, 1]) + jnp.cross(R[:, 2], Rd[:, 2]))


def _axes(kind, axes):
    if not isinstance(axes, str) or not axes or any(a not in _AXES for a in axes) or len(set(axes)) != len(axes):
        raise ValueError(f"{kind}: axes must be a string of distinct letters from 'xyz', got {axes!r}")
    return np.array([_AXES[a] for a in axes])


class OSCState(NamedTuple):
    posture: jnp.ndarray  # (nq,) null-space posture, rad
    rot: jnp.ndarray  # (3, 3) orientation to hold (site axes in world)


def osc(
    plant: Plant,
    kp=100.0,
    kd=20.0,
    *,
    vmax=float("inf"),
    ko_p=100.0,
    ko_d=20.0,
    kp_null=10.0,
    kd_null=5.0,
    posture=None,
    orientation: str = "hold",
    axes: str = "xyz",
    force_ff=0.0,
    singular_damping=1e-6,
    model_payload=None,
    model_payload_com=None,
    u_min=None,
    u_max=None,
) -> Controller:
    """Operational-space control of the plant's end-effector site (see the module docstring).

    The reference is the site position on ``axes`` (m, ``(len(axes),)``) with its rate and
    acceleration; ``kp``, ``kd`` and ``force_ff`` may be per axis (``kp = 0`` on an axis: pure
    damping there, the compliant direction).
    """
    kind = "osc"
    _choice(kind, "orientation", orientation, ORIENTATION)
    _numbers(
        kind,
        kp=kp,
        kd=kd,
        vmax=vmax,
        ko_p=ko_p,
        ko_d=ko_d,
        kp_null=kp_null,
        kd_null=kd_null,
        posture=posture,
        force_ff=force_ff,
        singular_damping=singular_damping,
        model_payload=model_payload,
        model_payload_com=model_payload_com,
    )
    _numbers(kind, u_min=u_min, u_max=u_max)
    idx = _axes(kind, axes)
    for name, v in (("kp", kp), ("kd", kd), ("force_ff", force_ff)):
        if np.ndim(v) > 1 or np.size(v) not in (1, len(idx)):
            raise _R.bad_field(kind, name, f"expected a number or one per axis of {axes!r}, got {v!r}")
    arm = _torque_arm(plant, kind)
    if arm.site is None:
        raise ValueError(f"{kind}: the plant has no end-effector site {arm.site_name!r}")
    n, k = arm.nq, len(idx)
    params = {
        "kp": _f(kp),
        "kd": _f(kd),
        "vmax": _f(vmax),
        "force_ff": _f(force_ff),
        "kp_null": _f(kp_null),
        "kd_null": _f(kd_null),
        "singular_damping": _f(singular_damping),
        **_model_params(arm, model_payload, model_payload_com),
        **_limits(arm, u_min, u_max),
    }
    if orientation == "hold":
        params.update(ko_p=_f(ko_p), ko_d=_f(ko_d))
    if posture is not None:
        params["posture"] = _f(np.broadcast_to(np.asarray(posture, float), (n,)))

    def init(p, y0):
        q0, _ = arm.split(_f(y0))
        _, R0, _, _ = arm.site_frame(controller_model(arm, p), q0)
        return OSCState(q0, R0)

    def update(p, s, ref, y, h):
        q, qd = arm.split(y)
        if ref.value.shape not in ((k,), (1,)):
            raise ValueError(
                f"{kind}: the reference must be the site position on axes {axes!r}, shape ({k},); got {ref.value.shape}"
            )
        r, rd, rdd = _every(ref, k)
        m = controller_model(arm, p)
        pos, R, jacp, jacr = arm.site_frame(m, q)
        M, bias = arm.dynamics(m, q, qd)
        J = jacp[idx]
        e = r - pos[idx]
        kp_, kd_ = jnp.broadcast_to(p["kp"], (k,)), jnp.broadcast_to(p["kd"], (k,))
        a = rdd + kd_ * (rd - J @ qd) + _saturation(p["vmax"], kp_ * e, kd_) * kp_ * e
        if orientation == "hold":
            a = jnp.concatenate([a, p["ko_p"] * _rot_error(R, s.rot) - p["ko_d"] * (jacr @ qd)])
            J = jnp.concatenate([J, jacr])
        minv = jnp.linalg.inv(M)
        lam = jnp.linalg.inv(J @ minv @ J.T + p["singular_damping"] * jnp.eye(J.shape[0], dtype=M.dtype))
        jbar = minv @ J.T @ lam
        nt = jnp.eye(n, dtype=M.dtype) - J.T @ jbar.T
        qp = p["posture"] if "posture" in p else s.posture
        tau0 = M @ (_vec(p, "kp_null", n) * (qp - q) - _vec(p, "kd_null", n) * qd)
        u = J.T @ (lam @ a) + nt @ tau0 + bias + jacp[idx].T @ jnp.broadcast_to(p["force_ff"], (k,))
        return _clip(p, u), s

    return Controller(init, _reference_channels(update, k), params, kind)


def _saturation(vmax, kpe, kd):
    """``nu = min(1, vmax / |kp e / kd|)`` (1 where ``vmax`` is infinite); NaN-free gradients."""
    kd_safe = jnp.where(kd > 0, kd, 1.0)
    speed = jnp.sqrt(jnp.sum((kpe / kd_safe) ** 2) + 1e-30)
    finite = jnp.isfinite(vmax)
    ratio = jnp.where(finite, vmax, 1.0) / speed
    return jnp.where(finite, jnp.minimum(1.0, ratio), 1.0)


class ForceState(NamedTuple):
    integral: jnp.ndarray  # () kfi int(F_e) dt, N
    hold: jnp.ndarray  # (3,) site position to hold in x, y, m
    rot: jnp.ndarray  # (3, 3) orientation to hold


def force(
    plant: Plant,
    kp=2000.0,
    kd=100.0,
    *,
    kd_z=50.0,
    kfp=0.5,
    kfi=5.0,
    ko_p=50.0,
    ko_d=5.0,
    kd_null=2.0,
    force_sensor: str = "tip_touch",
    model_payload=None,
    model_payload_com=None,
    u_min=None,
    u_max=None,
) -> Controller:
    """Force control with force feedback, pressing along ``-z`` (see the module docstring).

    The reference is the desired normal force ``F_d`` (N, shape ``(1,)``).
    """
    kind = "force"
    _numbers(
        kind,
        kp=kp,
        kd=kd,
        kd_z=kd_z,
        kfp=kfp,
        kfi=kfi,
        ko_p=ko_p,
        ko_d=ko_d,
        kd_null=kd_null,
        model_payload=model_payload,
        model_payload_com=model_payload_com,
    )
    _numbers(kind, u_min=u_min, u_max=u_max)
    arm = _torque_arm(plant, kind)
    if arm.site is None:
        raise ValueError(f"{kind}: the plant has no end-effector site {arm.site_name!r}")
    if force_sensor not in arm.sensor_slices:
        raise ValueError(
            f"{kind}: force_sensor {force_sensor!r} is not a sensor of model {arm.name!r} ({sorted(arm.sensor_slices)})"
        )
    if force_sensor not in arm.slices and "sensors" not in arm.slices:
        raise ValueError(f"{kind}: the plant outputs must include the force sensor {force_sensor!r}")
    ssl = arm.sensor_slices[force_sensor]
    if ssl.stop - ssl.start != 1:
        raise ValueError(f"{kind}: force_sensor {force_sensor!r} must be a scalar normal-force (touch) sensor")
    if force_sensor in arm.slices:
        fslice = arm.slices[force_sensor]
    else:
        base = arm.slices["sensors"].start
        fslice = slice(base + ssl.start, base + ssl.stop)
    n = arm.nq
    params = {
        "kp": _f(kp),
        "kd": _f(kd),
        "kd_z": _f(kd_z),
        "kfp": _f(kfp),
        "kfi": _f(kfi),
        "ko_p": _f(ko_p),
        "ko_d": _f(ko_d),
        "kd_null": _f(kd_null),
        **_model_params(arm, model_payload, model_payload_com),
        **_limits(arm, u_min, u_max),
    }

    def init(p, y0):
        y0 = _f(y0)
        q0, _ = arm.split(y0)
        pos, R0, _, _ = arm.site_frame(controller_model(arm, p), q0)
        return ForceState(jnp.zeros((), y0.dtype), pos, R0)

    def update(p, s, ref, y, h):
        q, qd = arm.split(y)
        if ref.value.shape != (1,):
            raise ValueError(
                f"{kind}: the reference must be the desired normal force, shape (1,); got {ref.value.shape}"
            )
        f_d = ref.value[0]
        f_e = f_d - y[fslice][0]
        m = controller_model(arm, p)
        pos, R, jacp, jacr = arm.site_frame(m, q)
        v, w = jacp @ qd, jacr @ qd
        f_xy = p["kp"] * (s.hold[:2] - pos[:2]) - p["kd"] * v[:2]
        f_z = -(f_d + p["kfp"] * f_e + s.integral) - p["kd_z"] * v[2]
        moment = p["ko_p"] * _rot_error(R, s.rot) - p["ko_d"] * w
        wrench = jnp.concatenate([f_xy, f_z[None], moment])
        J = jnp.concatenate([jacp, jacr])
        u = arm.gravity_torque(m, q) + J.T @ wrench - _vec(p, "kd_null", n) * qd
        return _clip(p, u), s._replace(integral=s.integral + h * p["kfi"] * f_e)

    return Controller(init, _reference_channels(update, 1), params, kind)


# ------------------------------------------------------------------------------------ task files
FACTORIES = {
    "joint_pid": joint_pid,
    "pd_gravity": pd_gravity,
    "computed_torque": computed_torque,
    "feedforward_torque": feedforward_torque,
    "osc": osc,
    "force": force,
}
STRINGS = {
    "anti_windup": ANTI_WINDUP,
    "derivative_on": DERIVATIVE_ON,
    "orientation": ORIENTATION,
    "axes": None,
    "force_sensor": None,
}


def fields(kind: str) -> tuple[str, ...]:
    """Task-file fields of a controller kind (its factory's keyword arguments)."""
    import inspect

    return tuple(n for n in inspect.signature(FACTORIES[kind]).parameters if n != "plant")


def _task_kind(kind: str):
    """The task-file factory of ``[controller] kind = KIND`` (registered lazily by
    :mod:`jaxctrl.controllers`): the arm controller's keywords are the fields
    (``schema``), the plant comes from the task and must be an ``mjx_arm``."""
    factory = FACTORIES[kind]

    def from_task(*, plant, where, **kw) -> Controller:
        if plant.kind != "mjx_arm":
            msg = f"{kind!r} needs an mjx_arm plant, got plant kind {plant.kind!r}"
            raise ConfigError(f"{where}: controller.kind: {msg}")
        return _R.call(factory, where, "controller", args=(plant,), kwargs=kw, catch=(ValueError,))

    from_task.__name__ = from_task.__qualname__ = f"{kind}_task"
    typ = {key: (STRINGS[key] or str) if key in STRINGS else float for key in fields(kind)}
    from_task.schema = {key: _kinds.field(kind, key, t) for key, t in typ.items()}  # described in _kinds.DOCS
    from_task.forwards = (factory,)  # its defaults, for the reference
    return from_task


joint_pid_task = _task_kind("joint_pid")
pd_gravity_task = _task_kind("pd_gravity")
computed_torque_task = _task_kind("computed_torque")
feedforward_torque_task = _task_kind("feedforward_torque")
osc_task = _task_kind("osc")
force_task = _task_kind("force")


__all__ = [
    "computed_torque",
    "controller_model",
    "feedforward_torque",
    "force",
    "joint_pid",
    "osc",
    "pd_gravity",
]
