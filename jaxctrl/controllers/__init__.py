"""Controllers: the PID family, simple non-linear laws, delay compensation and vehicle tracking.

Importing this package registers every built-in controller kind (:mod:`jaxctrl.registry`);
the arm controllers of :mod:`jaxctrl.controllers.model_based` are lazy entries, imported when a
task uses them.
"""

from jaxctrl import registry as _registry
from jaxctrl.controllers import _kinds
from jaxctrl.controllers import hybrid as _hybrid  # noqa: F401 (registers the controller kind "sequence")
from jaxctrl.controllers import mpc as _mpc  # noqa: F401 (registers the controller kind "mpc")
from jaxctrl.controllers.compensation import predictor, smith
from jaxctrl.controllers.learned import mlp
from jaxctrl.controllers.pid import PID_KINDS, STANDARD_FIELDS, PIDState, gains, pid
from jaxctrl.controllers.simple import bang_bang, habituation, nonlinear_p, open_loop, wall_follower
from jaxctrl.controllers.vehicle import DubinsTrackingState, dubins_tracking


def p(kp=1.0, **kw):
    """Proportional control (a :func:`pid` with ``ki = kd = 0``)."""
    return pid(kp=kp, kind="p", **kw)


def pi(kp=1.0, ki=0.0, **kw):
    """Proportional-integral control."""
    return pid(kp=kp, ki=ki, kind="pi", **kw)


def pd(kp=1.0, kd=0.0, **kw):
    """Proportional-derivative control."""
    return pid(kp=kp, kd=kd, kind="pd", **kw)


# Task-file kinds, in the order `jaxctrl.tasks.schema()` lists them.
_registry.register_controller("none", open_loop, {})
_registry.register_controller(
    "bang_bang", bang_bang, _kinds.schema(("u_on", "u_off", "hysteresis", "on_when"), "bang_bang")
)
_registry.register_controller("nonlinear_p", nonlinear_p, _kinds.schema(("k", "law", "scale", "u_bias"), "nonlinear_p"))
_registry.register_controller("habituation", habituation, _kinds.schema(("kp", "kh", "u_bias"), "habituation"))
_registry.register_controller(
    "wall_follower", _kinds.wall_follower_task, _kinds.schema(("k1", "k2", "v0"), "wall_follower")
)
_registry.register_controller(
    "dubins_tracking", dubins_tracking, _kinds.schema(("kp", "kd", "k_theta", "k_omega", "m", "J"), "dubins_tracking")
)
for _kind, _gains in PID_KINDS.items():
    _fields = _gains + STANDARD_FIELDS[_kind] + _kinds.PID_COMMON
    _registry.register_controller(_kind, _kinds.pid_kind(_kind), _kinds.schema(_fields))
_registry.register_controller(
    "predictor",
    _kinds.predictor_task,
    _kinds.schema(_kinds.PID_GAINS + _kinds.PID_COMMON + ("lag", "rate_filter"), "predictor"),
)
_registry.register_controller(
    "smith",
    _kinds.smith_task,
    _kinds.schema(
        _kinds.PID_GAINS + _kinds.PID_COMMON + ("model_gain", "model_tau", "model_delay", "max_delay"), "smith"
    ),
)
for _kind in ("joint_pid", "pd_gravity", "computed_torque", "feedforward_torque", "osc", "force"):
    _registry.register_controller(_kind, f"jaxctrl.controllers.model_based:{_kind}_task")
del _kind, _gains, _fields


__all__ = [
    "DubinsTrackingState",
    "PID_KINDS",
    "PIDState",
    "bang_bang",
    "dubins_tracking",
    "gains",
    "habituation",
    "mlp",
    "nonlinear_p",
    "open_loop",
    "p",
    "pd",
    "pi",
    "pid",
    "predictor",
    "smith",
    "wall_follower",
]
