"""Plants: analytic ODEs, vehicles and LTI systems (MJX arms live in their own module).

Importing this package registers every built-in plant kind (:mod:`jaxctrl.registry`); the
``mjx_arm`` kind is a lazy entry, so MuJoCo is imported only when a task uses it.
"""

import inspect

from jaxctrl import registry as _registry
from jaxctrl.plants import room as _room  # noqa: F401 (registers the plant kind "unicycle_box")
from jaxctrl.plants.analytic import (
    cart_slope,
    double_integrator,
    first_order,
    hvac,
    mass_spring_damper,
    ode_plant,
    pendulum,
    single_joint,
    unicycle,
)
from jaxctrl.plants.lti import fopdt, state_space, tf_to_ss, transfer_function
from jaxctrl.plants.vehicle import dubins_car

PLANTS = {
    "first_order": first_order,
    "double_integrator": double_integrator,
    "mass_spring_damper": mass_spring_damper,
    "pendulum": pendulum,
    "single_joint": single_joint,
    "cart_slope": cart_slope,
    "hvac": hvac,
    "unicycle": unicycle,
    "dubins_car": dubins_car,
    "transfer_function": transfer_function,
    "state_space": state_space,
    "fopdt": fopdt,
}
# Set from [sim] or by the task (x0, integrator, dt, gradient), or an API-only switch (friction):
# not [plant] fields. discrete and max_delay are fields, listed last.
_NOT_FIELDS = {"x0", "integrator", "dt", "friction", "gradient", "gradient_width", "discrete", "max_delay"}


F = _registry.Field
_COULOMB = "dry (Coulomb) friction while sliding, opposing the motion; added after each integrator step"
_STATIC = (
    "breakaway friction at rest (taken as coulomb when smaller); the plant sticks while the applied force is below it"
)
_DELAY = F(
    float,
    "dead time of the plant input (u + d); exact for whole multiples of sim.dt, else interpolated",
    "s",
    allowed=">= 0, one number",
)
_MAX_DELAY = F(
    float, "largest delay a sweep or tuning run may set (sizes the delay buffer; static)", "s", "delay", ">= delay"
)
# What each field of a built-in plant means, with its unit and the values allowed (the
# defaults come from the factories' signatures): the reference docs/schema.md is made of these.
DOCS = {
    "first_order": {
        "a": F(
            float,
            "state coefficient: x' = a x + b (u + d); a < 0 is a stable pole at s = a, a = 0 an integrator",
            "1/s",
        ),
        "b": F(float, "input gain: x' = a x + b (u + d)", "units of x per unit of u per s"),
    },
    "double_integrator": {
        "m": F(float, "mass: m x'' + b x' = u + d", "kg", allowed="> 0"),
        "b": F(float, "viscous friction", "N s/m", allowed=">= 0"),
        "coulomb": F(float, _COULOMB, "N (units of u)", allowed=">= 0"),
        "static": F(float, _STATIC, "N (units of u)", allowed=">= 0"),
    },
    "mass_spring_damper": {
        "m": F(float, "mass: m x'' + b x' + k x = u + d", "kg", allowed="> 0"),
        "b": F(float, "viscous damping; damping ratio b / (2 sqrt(k m))", "N s/m", allowed=">= 0"),
        "k": F(float, "spring stiffness; natural frequency sqrt(k / m)", "N/m"),
        "coulomb": F(float, _COULOMB, "N (units of u)", allowed=">= 0"),
        "static": F(float, _STATIC, "N (units of u)", allowed=">= 0"),
    },
    "pendulum": {
        "m": F(float, "bob mass: m l^2 th'' + b th' + m g l sin th = u + d (th = 0 hangs down)", "kg", allowed="> 0"),
        "l": F(float, "length to the bob", "m", allowed="> 0"),
        "b": F(float, "viscous damping at the pivot", "N m s/rad", allowed=">= 0"),
        "g": F(float, "gravitational acceleration", "m/s^2"),
        "coulomb": F(float, _COULOMB, "N m", allowed=">= 0"),
        "static": F(float, _STATIC, "N m", allowed=">= 0"),
    },
    "single_joint": {
        "inertia": F(
            float, "joint inertia: I th'' + c th' + G cos th = u + d (th = 0 horizontal)", "kg m^2", allowed="> 0"
        ),
        "damping": F(float, "viscous joint damping c", "N m s/rad", allowed=">= 0"),
        "gravity_torque": F(float, "G = m g r of the link and its load (0: motion in a horizontal plane)", "N m"),
        "coulomb": F(float, _COULOMB, "N m", allowed=">= 0"),
        "static": F(float, _STATIC, "N m", allowed=">= 0"),
    },
    "cart_slope": {
        "m": F(
            float,
            "vehicle mass: m v' = u + d - drag v - m g sin(slope); u is the traction force (N)",
            "kg",
            allowed="> 0",
        ),
        "drag": F(float, "linear drag coefficient", "N s/m", allowed=">= 0"),
        "slope": F(float, "road angle, positive uphill", "rad"),
        "g": F(float, "gravitational acceleration", "m/s^2"),
    },
    "hvac": {
        "heat_rate": F(float, "heating of the room with the cooler OFF: T' = heat_rate - cool_rate u + d", "K/s"),
        "cool_rate": F(float, "cooling at u = 1 (u is clipped to [0, 1])", "K/s"),
    },
    "unicycle": {"v0": F(float, "constant forward speed: x' = v0 cos h, y' = v0 sin h, h' = u + d", "m/s")},
    "dubins_car": {
        "m": F(float, "mass: m v' = F + d_0", "kg", allowed="> 0"),
        "J": F(float, "yaw inertia: J w' = M + d_1", "kg m^2", allowed="> 0"),
    },
    "transfer_function": {
        "num": F(float, "numerator coefficients of G(s), highest power first", allowed="deg num <= deg den"),
        "den": F(float, "denominator coefficients, highest power first", allowed="at least 2, den[0] != 0"),
        "delay": _DELAY,
        "max_delay": _MAX_DELAY,
    },
    "state_space": {
        "A": F(
            float, "state matrix, x' = A x + B (u + d) (x_{k+1} = ... with discrete = true)", allowed="(n, n), required"
        ),
        "B": F(float, "input matrix", allowed="(n, nu), required"),
        "C": F(float, "output matrix, y = C x + D (u + d)", allowed="(ny, n), required"),
        "D": F(float, "feedthrough matrix; y_k uses the input of the previous step", "", "zeros (ny, nu)", "(ny, nu)"),
        "delay": _DELAY,
        "discrete": F(bool, "a discrete-time plant advancing once per physics step sim.dt (static)"),
        "max_delay": _MAX_DELAY,
    },
    "fopdt": {
        "gain": F(float, "static gain K of K e^{-delay s} / (tau s + 1)", "units of y per unit of u"),
        "tau": F(float, "time constant", "s", allowed="> 0"),
        "delay": _DELAY,
        "max_delay": _MAX_DELAY,
    },
}


def _schema(kind, factory):
    """The task-file fields of a built-in plant factory: its numeric keywords, ``discrete`` a bool,
    described by :data:`DOCS`."""
    params = inspect.signature(factory).parameters
    names = [n for n in params if n not in _NOT_FIELDS] + [n for n in ("discrete", "max_delay") if n in params]
    docs = DOCS.get(kind, {})
    return {n: docs.get(n, bool if n == "discrete" else float) for n in names}


for _kind, _factory in PLANTS.items():
    _registry.register_plant(_kind, _factory, _schema(_kind, _factory))
_registry.register_plant("mjx_arm", "jaxctrl.plants.mjx:from_task")
del _kind, _factory

__all__ = [
    "PLANTS",
    "cart_slope",
    "double_integrator",
    "dubins_car",
    "first_order",
    "fopdt",
    "hvac",
    "mass_spring_damper",
    "ode_plant",
    "pendulum",
    "single_joint",
    "state_space",
    "tf_to_ss",
    "transfer_function",
    "unicycle",
]
