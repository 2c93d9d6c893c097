"""jaxctrl: differentiable, batched closed-loop simulation in JAX for choosing controller gains.

    import jaxctrl as jc
    plant = jc.plants.mass_spring_damper(m=1.0, b=10.0, k=1e4)
    ctrl = jc.controllers.pd(kp=3e4, kd=390.0)
    sys = jc.closed_loop(plant, ctrl)
    ref = jc.signals.step(1.0)
    params = jc.default_params(sys, ref)
    res = jc.rollout(sys, params, ref, steps=2000, dt=1e-4)
    res.metrics["settling_time"]
"""

from importlib.metadata import PackageNotFoundError, version

from jaxctrl import actuators, analysis, controllers, elements, metrics, plants, sensors, signals, tuning
from jaxctrl._experiment import Experiment, ExperimentError, experiment
from jaxctrl._types import Controller, Element, Plant, RefSample, Signal
from jaxctrl.loop import (
    Drift,
    Result,
    Schedule,
    System,
    Trajectory,
    closed_loop,
    default_params,
    drift,
    rollout,
    schedule,
)
from jaxctrl.metrics import CLASSES
from jaxctrl.registry import (
    ConfigError,
    register_controller,
    register_disturbance,
    register_element,
    register_plant,
    register_reference,
)
from jaxctrl.sweeps import sweep
from jaxctrl.tuning import TuneResult, tune

try:
    __version__ = version("jaxctrl")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0"

__all__ = [
    "CLASSES",
    "ConfigError",
    "Controller",
    "Drift",
    "Element",
    "Experiment",
    "ExperimentError",
    "Plant",
    "RefSample",
    "Result",
    "Schedule",
    "Signal",
    "System",
    "Trajectory",
    "TuneResult",
    "__version__",
    "actuators",
    "analysis",
    "closed_loop",
    "controllers",
    "default_params",
    "drift",
    "elements",
    "experiment",
    "metrics",
    "plants",
    "register_controller",
    "register_disturbance",
    "register_element",
    "register_plant",
    "register_reference",
    "rollout",
    "schedule",
    "sensors",
    "signals",
    "sweep",
    "tune",
    "tuning",
]
