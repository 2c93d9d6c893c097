"""Plants: analytic ODEs, vehicles and LTI systems (MJX arms live in their own module).

Importing this package registers every built-in plant kind (:mod:`jaxctrl.registry`); the
``mjx_arm`` kind is a lazy entry, so MuJoCo is imported only when a task uses it.
"""

import inspect

from jaxctrl import registry as _registry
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


def _schema(factory):
    """The task-file fields of a built-in plant factory: its numeric keywords, ``discrete`` a bool."""
    params = inspect.signature(factory).parameters
    names = [n for n in params if n not in _NOT_FIELDS] + [n for n in ("discrete", "max_delay") if n in params]
    return {n: bool if n == "discrete" else float for n in names}


for _kind, _factory in PLANTS.items():
    _registry.register_plant(_kind, _factory, _schema(_factory))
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
