"""Task files (TOML) -> a closed loop, a reference, params and simulation settings.

A task names a plant, a controller, an optional disturbance, a reference and the simulation
settings; every numeric field is addressable by a dotted path (``controller.kp``, ``plant.m``,
``sim.x0``) for ``--set`` overrides, sweeps and tuning. The schema is in ``docs/tasks.md``;
:func:`schema` returns it as data and :func:`schema_markdown` as the reference
``docs/schema.md`` (``jaxctrl schema``). Errors name the file, the key and what was expected.

Non-idealities (``docs/nonidealities.md``): ``[actuator]`` and ``[sensor]`` chains (paths
``actuator.saturation``, ``sensor.noise_std``, ...), ``[drift]`` / ``[[drift]]`` (path
``drift.FIELD`` for the rate or end value of plant field ``FIELD``), ``[schedule]`` (paths
``schedule.times``, ``schedule.kp``, ...) and the gradient surrogates ``sim.gradient``,
``sim.gradient_width``, ``sim.smooth_forward``.

Kinds come from :mod:`jaxctrl.registry` (``jc.register_plant``, ``jc.register_controller``,
``jc.register_element``, ...), the built-in ones included; a table may also name a user's
factory as ``kind = "package.module:factory"``, imported when the task is built. A kind's other
fields go to its factory, checked by its schema, with the task context it asks for by name.
"""

from __future__ import annotations

import copy
import inspect
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxctrl import _surrogate as SG
from jaxctrl import actuators as A
from jaxctrl import controllers, plants, signals  # noqa: F401 (importing them registers the built-in kinds)
from jaxctrl import elements as E
from jaxctrl import registry as R
from jaxctrl import sensors as SE
from jaxctrl._experiment import Experiment, ExperimentError
from jaxctrl._types import Controller, Element, Plant, Signal
from jaxctrl.controllers import _kinds as CK
from jaxctrl.loop import (
    DRIFT_SHAPES,
    INTERPOLATIONS,
    closed_loop,
    control_every,
    default_params,
    horizon_steps,
)
from jaxctrl.loop import Drift as _Drift
from jaxctrl.loop import Schedule as _Schedule
from jaxctrl.metrics import CLASSES, METRIC_NAMES
from jaxctrl.plants._integrators import INTEGRATORS
from jaxctrl.registry import ConfigError, did_you_mean

# A task file or override is invalid; the message names the file and key. The registry's
# ConfigError itself, so that plants and controllers raise it without importing this module.
TaskError = ConfigError


SECTIONS = (
    "name",
    "description",
    "plant",
    "controller",
    "reference",
    "disturbance",
    "sim",
    "sweep",
    "tune",
    "actuator",
    "sensor",
    "drift",
    "schedule",
    "expect",
)
F = R.Field
# The fields of the task's own sections: type, meaning, unit, default and allowed values, as the
# reference docs/schema.md shows them (the kinds' fields live in their registrations).
SIM_FIELDS = {
    "dt": F(
        "number", "the physics step: plant, actuator, disturbance and metrics advance by dt", "s", "required", "> 0"
    ),
    "horizon": F(
        "number",
        "the simulated time: round(horizon / dt) physics steps, rounded up to whole controller periods",
        "s",
        "required",
        "at least 3 controller periods",
    ),
    "x0": F(
        "list of numbers",
        "initial plant state (the plant's state layout, docs/tasks.md)",
        "SI units of the state",
        "the plant's x0",
        "one value per state",
    ),
    "integrator": F(INTEGRATORS, "fixed-step integrator of the plant (mjx_arm: the model's own)", "", '"rk4"'),
    "control_period": F(
        "number",
        "controller period h: the controller runs every h and its output is held (zero-order hold)",
        "s",
        "sim.dt",
        "a whole multiple of dt",
    ),
    "metric_samples": F(
        int,
        "bound the record the time-domain metrics read to this many samples (static)",
        "",
        "every physics step (exact)",
        ">= 8",
    ),
    "blowup": F(
        "number",
        "divergence guard on |y|: past it the state freezes and the run is unstable",
        "units of y",
        "1e6",
        "> 0",
    ),
    "gradient": F(
        SG.GRADIENTS, "gradient surrogate of hard non-smooth elements (the forward run is unchanged)", "", '"exact"'
    ),
    "gradient_width": F("number", "relative width of the smooth surrogates", "", "0.1", "> 0"),
    "smooth_forward": F(bool, "run the smoothed model forward too (needs gradient = 'smooth')", "", "false"),
}
_U, _NONE = "units of u", "unset (no such element)"
ACTUATOR_FIELDS = {
    "delay": F(
        float,
        "transport delay of the command (exact for whole multiples of dt, else interpolated)",
        "s",
        _NONE,
        ">= 0, one number",
    ),
    "max_delay": F(float, "largest delay a sweep may set (sizes the buffer; static)", "s", "delay", ">= delay"),
    "saturation": F(float, "[lo, hi] command range", _U, _NONE, "lo < hi; inf for no limit"),
    "rate_limit": F(float, "slew-rate limit of the command", "units of u per s", _NONE, "> 0"),
    "quantization": F(float, "command resolution", _U, _NONE, ">= 0"),
    "dead_zone": F(float, "half-width of the dead band around zero", _U, _NONE, ">= 0"),
    "pwm_period": F(float, "PWM carrier period", "s", _NONE, "> 0"),
    "pwm_levels": F(float, "[low, high] PWM output levels", _U, "saturation", "low < high"),
    "pwm_averaged": F(bool, "the averaged PWM model, no ripple (static)", "", "false"),
    "stall_torque": F(
        float,
        "motor stall torque T_s: u within [-T_s (1 + w / w_0), T_s (1 - w / w_0)], |u| <= T_s",
        "N m (or N)",
        _NONE,
        "> 0",
    ),
    "no_load_speed": F(float, "motor no-load speed w_0 (with stall_torque)", "rad/s (or m/s)", _NONE, "> 0"),
    "motor_speed": F(
        A.MOTOR_SPEED,
        "how the motor reads the joint speed from y: its derivative or y itself (static)",
        "",
        '"derivative"',
    ),
    "motor_speed_offset": F(int, "index in y of the first joint the motor reads (static)", "", "0", ">= 0"),
    "backlash": F(float, "total gear play", _U, _NONE, ">= 0"),
}
_Y = "units of y"
SENSOR_FIELDS = {
    "bias": F(float, "constant offset added to the measurement", _Y, _NONE),
    "noise_std": F(float, "standard deviation of additive Gaussian noise", _Y, _NONE, ">= 0"),
    "seed": F(int, "integer seed of the noise (vmap over it for independent environments)", "", "0"),
    "lowpass": F(float, "time constant of a first-order filter", "s", _NONE, ">= 0"),
    "quantization": F(float, "encoder / ADC resolution", _Y, _NONE, ">= 0"),
    "sample_period": F(float, "sample-and-hold period", "s", _NONE, ">= 0"),
    "delay": F(float, "measurement delay, at the controller period", "s", _NONE, ">= 0, one number"),
    "max_delay": F(float, "largest delay a sweep may set (sizes the buffer; static)", "s", "delay", ">= delay"),
}
DRIFT_FIELDS = {
    "path": F(str, "the plant field that drifts, e.g. 'plant.gain'", "", "required"),
    "rate": F(
        float,
        "linear: p0 + rate t; exponential: p0 exp(rate t)",
        "units/s (linear), 1/s (exponential)",
        "one of rate or to",
    ),
    "to": F(
        float,
        "the value reached at the end of the horizon (instead of rate)",
        "units of the field",
        "one of rate or to",
    ),
    "shape": F(DRIFT_SHAPES, "how the field moves over the horizon (static)", "", '"linear"'),
}
SCHEDULE_FIELDS = {
    "times": F(float, "knot times", "s", "required", "increasing"),
    "interpolation": F(
        INTERPOLATIONS, "between knots: hold the last knot's value, or interpolate (static)", "", '"piecewise_constant"'
    ),
    "bumpless": F(bool, "a PID's integral absorbs the gain changes, so u does not jump (static)", "", "true"),
    "<controller field>": F(float, "the scheduled controller field: one value per knot", "the field's", "required"),
}
# [expect]: the task's claims about its own result, checkable (documentation only: the simulation
# ignores the table; tests/test_task_claims.py runs the task and holds it to them, docs/tasks.md).
EXPECT_FIELDS = {
    **{
        m: "a metric of `jaxctrl simulate` (per channel: a list)"
        for m in METRIC_NAMES
        if m not in ("stable", "classification")
    },
    "peak_control": "largest |u| of the controller output over the horizon (a derivative kick shows here)",
    "control_final": "mean of the controller output over the last 5 % of the horizon (the effort at rest)",
    "control_std_final": "standard deviation of the controller output over the last 5 % of the horizon",
    "output": "the output y at time `at` (s)",
    "stable": "true or false",
    "classification": f"one of {CLASSES} (per channel: a list)",
}
EXPECT_ENTRY_FIELDS = {
    "value": "the claimed number (per channel: a list)",
    "tol": "absolute tolerance of value (>= 0)",
    "rtol": "relative tolerance of value (>= 0)",
    "min": "lower bound (instead of value)",
    "max": "upper bound (instead of value)",
    "of": "another task (a built-in name): the claim is that task's metric divided by this one's",
    "at": "time, s (output only)",
    "channel": "index of the output channel (output only; default: every channel)",
    "text": "the words of the description or a comment that state the claim",
}
BOOL_FIELDS = {"discrete", "reset_on_step", "pwm_averaged", "smooth_forward", "bumpless"}
INT_FIELDS = {"seed", "motor_speed_offset"}
# Fields that shape the structure (buffers, modes): settable in the file, not sweepable.
STATIC_FIELDS = {
    "kind",
    "discrete",
    "max_delay",
    "integrator",
    "channels",
    "pwm_averaged",
    "motor_speed",
    "motor_speed_offset",
    "interpolation",
    "bumpless",
    "reset_on_step",
    "path",
    "shape",
}
# Fields that are not plain numbers: their allowed values.
CHOICES = {
    **{("controller", k): v for k, v in CK.TYPES.items() if isinstance(v, tuple)},
    ("sim", "integrator"): INTEGRATORS,
    ("sim", "gradient"): SG.GRADIENTS,
    ("actuator", "motor_speed"): A.MOTOR_SPEED,
    ("schedule", "interpolation"): INTERPOLATIONS,
    ("drift", "shape"): DRIFT_SHAPES,
}
ELEMENTS_FIELD = (
    "array of tables [[SECTION.elements]], each with kind = a registered element or 'package.module:factory' "
    "and its fields; applied after the built-in chain, in order"
)
# What a kind's factory returns, per registry section.
RETURNS = {"plant": Plant, "controller": Controller, "element": Element, "reference": Signal, "disturbance": Signal}


def _kind_fields(section, builtin_only=False) -> dict:
    out = {}
    for name, kind in R.kinds(section).items():
        if kind.builtin or not builtin_only:
            out[name] = tuple(kind.fields()[0])
    return out


def schema() -> dict:
    """Allowed fields per section and kind (``docs/schema.md`` documents them), from the registry.

    Every registered kind is listed, a user's included; ``"element"`` lists the element kinds
    that ``[[actuator.elements]]`` and ``[[sensor.elements]]`` may name.
    """
    return {
        "plant": _kind_fields("plant"),
        "controller": _kind_fields("controller"),
        "reference": _kind_fields("reference"),
        "disturbance": _kind_fields("disturbance"),
        "sim": dict(SIM_FIELDS),
        "actuator": {**ACTUATOR_FIELDS, "elements": ELEMENTS_FIELD.replace("SECTION", "actuator")},
        "sensor": {**SENSOR_FIELDS, "elements": ELEMENTS_FIELD.replace("SECTION", "sensor")},
        "element": _kind_fields("element"),
        "drift": dict(DRIFT_FIELDS),
        "schedule": dict(SCHEDULE_FIELDS),
        "expect": dict(EXPECT_FIELDS),
    }


KINDS_BEGIN = "<!-- kinds: generated by jaxctrl.tasks.kinds_markdown() -->"
KINDS_END = "<!-- /kinds -->"


# The top-level keys of a task file (SECTIONS), for the reference.
SECTION_DOCS = {
    "name": F(str, "the task's name", "", "the file name"),
    "description": F(str, "one line shown by `jaxctrl tasks` (more lines: the task's notes)", "", '""'),
    "plant": F("table", "the plant: kind = ... and its fields", "", "required"),
    "controller": F("table", "the controller: kind = ... and its fields", "", "required"),
    "reference": F("table", "the reference signal r(t): kind = ... and its fields", "", "required"),
    "disturbance": F("table", "a load d(t) added to the plant input (u + d): kind = ... and its fields", "", "zero"),
    "sim": F("table", "simulation settings", "", "required"),
    "sweep": F("table", "gain / parameter sweep (`jaxctrl sweep`)", "", "none"),
    "tune": F("table", "gradient tuning (`jaxctrl tune`)", "", "none"),
    "actuator": F("table", "actuator non-idealities between the controller and the plant", "", "ideal"),
    "sensor": F("table", "sensor non-idealities between the plant and the controller", "", "ideal"),
    "drift": F("table or array of tables", "plant parameters that drift over the horizon", "", "none"),
    "schedule": F("table", "controller fields as functions of time (gain schedule)", "", "none"),
    "expect": F(
        "table", "the task's claims about its own result (checked by the tests; the simulation ignores it)", "", "none"
    ),
}
# [sweep] and its [[sweep.axes]] (validated by jaxctrl.sweeps.parse: keys _spec.SWEEP_KEYS, AXIS_KEYS).
SWEEP_FIELDS = {
    "axes": F("array of tables", "the swept parameters, [[sweep.axes]] (below)", "", "required", "at least one"),
    "samples": F(
        int,
        "points drawn for the sampled axes (axes with lin / log and no n)",
        "",
        "required with sampled axes",
        ">= 1",
    ),
    "method": F(("random", "latin_hypercube", "sobol"), "how the sampled axes are drawn (seeded)", "", '"sobol"'),
    "seed": F(int, "seed of the sampler", "", "0", ">= 0"),
    "metric": F(
        str,
        "metric of the map's overlay and of the best point (lowest wins)",
        "",
        '"ise"',
        "a float metric of jaxctrl simulate",
    ),
    "metric_samples": F(
        int,
        "samples per rollout the time-domain metrics read (decimated record)",
        "",
        "sim.metric_samples, else 128",
        ">= 1",
    ),
    "unroll": F(int, "lax.scan unroll", "", "16 on accelerators, 1 on CPUs and for MJX", ">= 1"),
    "variables": F(
        "list of strings", "metrics to keep (stable, classification and metric always kept)", "", "every metric"
    ),
    "memory_budget": F(
        "integer or string", "bytes per device for one chunk ('2GB', '512MiB')", "", "measured from the device", "> 0"
    ),
    "chunk": F(int, "most points per chunk", "", "from the memory budget", ">= 1"),
}
SWEEP_AXIS_FIELDS = {
    "path": F(str, "dotted path of a numeric parameter (controller.kp, plant.m, sim.x0, ...)", "", "required"),
    "lin": F(
        float,
        "[lo, hi], linear; with n a grid axis, without n a sampled axis",
        "the parameter's",
        "one of lin, log, values",
        "lo != hi",
    ),
    "log": F(
        float,
        "[lo, hi], logarithmic; with n a grid axis, without n a sampled axis",
        "the parameter's",
        "one of lin, log, values",
        "0 < lo, hi",
    ),
    "n": F(int, "grid points on [lo, hi]", "", "unset: a sampled axis", ">= 1"),
    "values": F(
        float,
        "explicit values (a grid axis)",
        "the parameter's",
        "one of lin, log, values",
        "distinct; integers for an integer parameter",
    ),
    "reduce": F(("mean", "max"), "a scenario axis, reduced inside the sweep", "", "unset: a dimension"),
    "index": F(
        int, "one entry of a vector parameter (coordinate path[index])", "", "unset: a scalar parameter", ">= 0"
    ),
    "scale": F(("lin", "log"), "how plots draw a values axis", "", '"lin"'),
}
# [tune] (validated by jaxctrl.commands.tune.parse: keys TUNE_KEYS, SCENARIO_KEYS, loss TERMS).
TUNE_FIELDS = {
    "params": F(
        "list of strings",
        "dotted paths of the tuned parameters, e.g. ['controller.kp', 'controller.ki']",
        "",
        "required",
        "real-valued parameters, each once",
    ),
    "loss": F("table", "weighted terms {term = weight}, [tune.loss] (below)", "", "{ise = 1.0}"),
    "steps": F(int, "optimiser iterations", "", "200", ">= 1"),
    "optimizer": F(str, "optax optimiser name", "", '"adam"'),
    "learning_rate": F(
        "number or table", "a number, or {schedule = '<optax schedule>', ...its arguments}", "", "0.05", "> 0"
    ),
    "bounds": F(
        "table", "{path = [lo, hi]} per tuned parameter (quote dotted keys)", "the parameter's", "none", "lo < hi"
    ),
    "parameterization": F(
        "string or table",
        "'auto' (log for positive gains), 'log', 'lin', or a table per path",
        "",
        '"auto"',
        '"auto" | "log" | "lin"',
    ),
    "starts": F(int, "number of starting points (one vmapped program)", "", "1", ">= 1"),
    "init": F(
        ("random", "sobol", "grid", "zn", "simc", "amigo", "cohen_coon"),
        "how the starts are spread, or a classical rule's gains as the start",
        "",
        '"random"',
    ),
    "seed": F(int, "seed of the random starts", "", "0", ">= 0"),
    "scenarios": F(
        "array of tables", "[[tune.scenarios]] axes (below): the loss is robust over their product", "", "none"
    ),
    "reduce": F(("mean", "max", "cvar"), "how the scenarios' losses combine (max: smooth)", "", '"mean"'),
    "alpha": F(float, "cvar: the fraction of worst scenarios averaged", "", "0.2", "(0, 1]"),
    "temperature": F(float, "smooth-max temperature, relative", "", "0.05", "> 0"),
    "overshoot_max": F(float, "constraint (penalty): smooth overshoot at most this", "%", "none", "> 0"),
    "u_max": F(float, "constraint (penalty): largest |u| at most this", "units of u", "none", "> 0"),
    "ms_max": F(
        float,
        "constraint (penalty): sensitivity peak Ms at most this (PID-family loops with a linear model)",
        "",
        "none",
        "> 1",
    ),
    "penalty": F(float, "weight of the constraint penalties, in units of the loss", "", "100.0", "> 0"),
    "smooth_width": F(float, "width w of the smooth overshoot / settling / switch terms", "", "0.01", "> 0"),
    "clip": F("number or false", "global-norm gradient clip; false: none", "", "1.0", "> 0"),
    "normalize": F(bool, "divide the loss by its value at the start", "", "true"),
    "mode": F(("auto", "reverse", "forward"), "differentiation mode", "", '"auto"'),
    "checkpoint_every": F(
        int,
        "iterations between checkpoints and progress updates",
        "",
        "the largest divisor of steps up to 10",
        "a divisor of steps",
    ),
    "x64": F(bool, "run in float64", "", "false"),
}
TUNE_SCENARIO_FIELDS = {
    "path": F(str, "dotted path of the scenario parameter", "", "required"),
    "values": F(float, "its values", "the parameter's", "one of values, lin, log", "integers for an integer leaf"),
    "lin": F(float, "[lo, hi], n values linearly spaced", "the parameter's", "one of values, lin, log"),
    "log": F(float, "[lo, hi], n values log-spaced", "the parameter's", "one of values, lin, log", "0 < lo, hi"),
    "n": F(int, "points on [lo, hi]", "", "required with lin / log", ">= 1"),
}
# The terms of [tune.loss] (jaxctrl.tuning.loss.TERMS), e = r - y, sums over the physics steps.
LOSS_TERMS = {
    "iae": "sum |e| dt",
    "ise": "sum e^2 dt",
    "itae": "sum t |e| dt",
    "effort": "sum u^2 dt (applied input)",
    "sse": "sum e^2 (DiffTune's loss)",
    "tracking": "sqrt(sum e^2 / steps): RMS tracking error",
    "max_abs_error": "max |e|",
    "overshoot": "smooth overshoot, percent: 100 w softplus(max_k z_k / w), z_k = sign(D) (y_k - y_f) / |D|",
    "settling_time": "smooth settling time, s: dt sum_k max_{j >= k} sigmoid(x_j)",
    "switches": "smooth count of sign changes of u",
    "SECTION.FIELD": "the value of a params leaf (summed), e.g. controller.ki = -1",
}


def kinds_markdown() -> str:
    """The generated kinds table of ``docs/tasks.md``: every built-in kind and its fields."""
    lines = [KINDS_BEGIN, "", "| section | kind | fields |", "|---|---|---|"]
    for section in ("plant", "controller", "reference", "disturbance", "element"):
        for name, fields in _kind_fields(section, builtin_only=True).items():
            lines.append(f"| {section} | `{name}` | {', '.join(f'`{f}`' for f in fields) or '(none)'} |")
    return "\n".join([*lines, "", KINDS_END])


# ------------------------------------------------------------------ the reference, docs/schema.md
SCHEMA_COMMAND = "jaxctrl schema > docs/schema.md"
_TYPE_NAMES = {float: "number or list", int: "integer", bool: "boolean", str: "string", object: "any"}


@dataclass(frozen=True)
class Row:
    """One key of the reference: what ``docs/schema.md`` shows in a table row."""

    key: str
    type: str
    unit: str
    default: str
    allowed: str
    meaning: str


def _literal(v) -> str:
    """``v`` as TOML writes it (a default from a signature)."""
    if v is None:
        return "unset"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    return repr(v)


def _row(key, spec, defaults=None) -> Row:
    """A :class:`Row` from a :class:`~jaxctrl.registry.Field` (or a bare description) and the
    factory's signature defaults (``None``: a section of the task itself)."""
    f = spec if isinstance(spec, R.Field) else R.Field(object, str(spec))
    t = f.type
    typ = "string" if isinstance(t, tuple) else t if isinstance(t, str) else _TYPE_NAMES.get(t, "any")
    allowed = []
    if isinstance(t, tuple):
        allowed.append(" | ".join(f'"{c}"' for c in t))
    elif t is bool and not f.allowed:
        allowed.append("true | false")
    if f.allowed:
        allowed.append(f.allowed)
    if f.default:
        default = f.default
    elif defaults is not None and key in defaults:
        d = defaults[key]
        default = "required" if d is inspect.Parameter.empty else _literal(d)
    else:
        default = "unset"
    return Row(key, typ, f.unit, default, "; ".join(allowed), f.doc)


def _first_line(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    return doc.strip().split("\n\n")[0].replace("\n", " ")


def _kind_entry(section: str, kind: R.Kind) -> dict:
    factory = kind.load()
    fields, open_ = kind.fields(factory)
    defaults = R.signature_defaults(factory)
    summary = next((s for s in map(_first_line, (factory, *getattr(factory, "forwards", ()))) if s), "")
    target = kind.factory if isinstance(kind.factory, str) else R._describe(kind.factory)
    return {
        "section": section,
        "kind": kind.name,
        "factory": target,
        "summary": summary,
        "open": open_,
        "rows": [_row(n, f, defaults) for n, f in fields.items()],
    }


def _table_entry(section, title, intro, fields) -> dict:
    return {"section": section, "title": title, "intro": intro, "rows": [_row(k, v) for k, v in fields.items()]}


def _own_sections() -> list[str]:
    """The sections that are a table of fixed fields (``<SECTION>_FIELDS`` in this module)."""
    own = [s for s in SECTIONS if s not in ("sweep", "tune")]  # those two have their own tables below
    return [s for s in own if isinstance(globals().get(f"{s.upper()}_FIELDS"), dict)]


def reference(builtin_only: bool = True) -> list[dict]:
    """The task-file reference as data: every section, key and kind, in the order of
    ``docs/schema.md``. Each entry is a section's table (``title``, ``intro``, ``rows``) or a kind
    (``section``, ``kind``, ``factory``, ``summary``, ``rows``); a row is a :class:`Row`.

    Kinds come from the registry (``builtin_only``: jaxctrl's own), their fields from their
    schemas and their defaults from the factories' signatures (:func:`jaxctrl.registry.signature_defaults`).
    """
    from jaxctrl.commands import tune as T
    from jaxctrl.sweeps import _spec as S
    from jaxctrl.tuning.loss import TERMS

    out = [_table_entry("top", "Top-level keys", "A task file's keys: two strings and these tables.", SECTION_DOCS)]
    for section in _own_sections():
        fields = dict(globals()[f"{section.upper()}_FIELDS"])
        if section in ("actuator", "sensor"):
            fields["elements"] = R.Field("array of tables", ELEMENTS_FIELD.replace("SECTION", section), "", "none")
        title = {"drift": "[drift] or [[drift]]"}.get(section, f"[{section}]")
        out.append(_table_entry(section, title, _INTROS.get(section, ""), fields))
        entries = globals().get(f"{section.upper()}_ENTRY_FIELDS")
        if isinstance(entries, dict):
            out.append(_table_entry(section, f"[{section}] entries", "The fields of each entry.", entries))
    for section in ("plant", "controller", "reference", "disturbance", "element"):
        for kind in R.kinds(section).values():
            if kind.builtin or not builtin_only:
                out.append(_kind_entry(section, kind))
    sweep = {k: SWEEP_FIELDS.get(k, "") for k in S.SWEEP_KEYS}
    axis = {k: SWEEP_AXIS_FIELDS.get(k, "") for k in S.AXIS_KEYS}
    out.append(_table_entry("sweep", "[sweep]", _INTROS["sweep"], sweep))
    out.append(_table_entry("sweep", "[[sweep.axes]]", _INTROS["sweep.axes"], axis))
    tune = {k: TUNE_FIELDS.get(k, T.TUNE_KEYS[k]) for k in T.TUNE_KEYS}
    loss = {k: R.Field("number", LOSS_TERMS.get(k, ""), "", "0 (not in the loss)") for k in (*TERMS, "SECTION.FIELD")}
    scen = {k: TUNE_SCENARIO_FIELDS.get(k, "") for k in T.SCENARIO_KEYS}
    out.append(_table_entry("tune", "[tune]", _INTROS["tune"], tune))
    out.append(_table_entry("tune", "[tune.loss]", _INTROS["tune.loss"], loss))
    out.append(_table_entry("tune", "[[tune.scenarios]]", _INTROS["tune.scenarios"], scen))
    return out


_INTROS = {
    "sim": "Simulation settings; only `sim.x0` is a parameter (sweepable, differentiable), the rest is static.",
    "actuator": (
        "The built-in actuator chain, applied at the physics step in the order delay, saturation, rate_limit, "
        "quantization, dead_zone, PWM, motor, backlash (docs/nonidealities.md); each field is `actuator.FIELD`."
    ),
    "sensor": (
        "The built-in sensor chain, applied at the controller period in the order bias, noise, lowpass, "
        "quantization, sample_period, delay; the controller sees the sensor, the metrics the true output."
    ),
    "drift": "One table, or an array of tables for several fields; give exactly one of rate or to.",
    "schedule": "Controller fields as functions of time, evaluated at each controller update.",
    "sweep": "Validated by `jaxctrl sweep` (docs/sweep.md).",
    "sweep.axes": "One table per swept parameter; give exactly one of lin, log or values.",
    "tune": "Validated by `jaxctrl tune` (docs/tuning.md).",
    "tune.loss": (
        "Each key is a term and its weight (a number); y_f is the mean output over the last 5 % of the horizon, "
        "D = y_f - y(0), w = smooth_width (docs/tuning.md)."
    ),
    "tune.scenarios": "One table per scenario axis; give values, or lin / log with n.",
}
_HEADINGS = {
    "plant": "Plants: [plant] kind = ...",
    "controller": "Controllers: [controller] kind = ...",
    "reference": "References: [reference] kind = ...",
    "disturbance": "Disturbances: [disturbance] kind = ...",
    "element": "Elements: [[actuator.elements]] / [[sensor.elements]] kind = ...",
}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _rows_markdown(rows) -> list[str]:
    if not rows:
        return ["(no fields)"]
    lines = ["| key | type | unit | default | allowed | meaning |", "|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"`{r.key}`", r.type, r.unit, r.default, r.allowed, r.meaning]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return lines


def schema_markdown(builtin_only: bool = True) -> str:
    """``docs/schema.md``: every section, key and built-in kind of a task file, with its type,
    unit, default, allowed values and meaning (:func:`reference`). ``jaxctrl schema`` prints it.
    """
    entries = reference(builtin_only)
    lines = [
        "# Task-file reference",
        "",
        f"<!-- generated by jaxctrl.tasks.schema_markdown(); do not edit: change the schemas in the code, then run "
        f"`{SCHEMA_COMMAND}` -->",
        "",
        "Every section and key a task file may hold, generated from the schemas the loader validates with (the",
        "kinds' registrations, `jaxctrl/tasks.py`, the `[sweep]` and `[tune]` parsers). Units are SI; \"units of",
        'u" / "units of y" are those of the plant\'s input and output (N, N m, K, ...). `default` is what an absent',
        "key means; `required` keys must be given. Numbers may be lists where a field is per channel or per",
        "joint. Sign, time and metric conventions: [conventions.md](conventions.md); the narrative:",
        "[tasks.md](tasks.md).",
        "",
        kinds_markdown(),
    ]
    section = None
    for e in entries:
        if "kind" in e:
            if e["section"] != section:
                section = e["section"]
                lines += ["", f"## {_HEADINGS[section]}"]
            lines += ["", f"### {section} `{e['kind']}`", ""]
            if e["summary"]:
                lines += [e["summary"], ""]
            note = "; unknown fields pass to the factory (`**kwargs`)" if e["open"] else ""
            lines += [f"Factory: `{e['factory']}`{note}.", ""]
            lines += _rows_markdown(e["rows"])
            continue
        section = None
        lines += ["", f"## {e['title']}", ""]
        if e["intro"]:
            lines += [e["intro"], ""]
        lines += _rows_markdown(e["rows"])
    if not any(e.get("section") == "element" and "kind" in e for e in entries):
        lines += [
            "",
            f"## {_HEADINGS['element']}",
            "",
            "No built-in element kinds; register one with",
            '`jc.register_element` or name a factory as `kind = "package.module:factory"` (docs/extending.md).',
        ]
    return "\n".join(lines) + "\n"


def reference_json(builtin_only: bool = True) -> list[dict]:
    """:func:`reference` as plain JSON data (rows as dicts)."""
    return [{**e, "rows": [r.__dict__ for r in e["rows"]]} for e in reference(builtin_only)]


@dataclass(frozen=True, eq=False, kw_only=True)
class Task(Experiment):
    """A loaded task file: an :class:`~jaxctrl.Experiment` that remembers its file.

    ``path`` and ``config`` (the parsed table) are the task's own; dotted paths follow the task
    schema (``SECTION.FIELD``, ``sim.x0``, ``drift.FIELD``) and reach deeper leaves of the params
    (``controller.inner.kp``) the same way an experiment's do.
    """

    extra: dict = field(default_factory=dict)

    def param_path(self, path: str) -> tuple[str, ...]:
        """The params pytree keys behind a dotted task path (``sim.x0`` -> plant ``x0``)."""
        parts = path.split(".")
        if len(parts) > 2 and parts[0] in PARAM_SECTIONS and parts[0] != "drift":
            try:
                return Experiment.param_path(self, path)
            except ExperimentError as exc:
                raise TaskError(str(exc)) from None
        return param_path(self.config, path, self._where())

    def sized_for(self, maxima: dict) -> Task:
        """The task rebuilt with a delay buffer for the largest ``plant.delay`` in ``maxima``."""
        need = float(maxima.get("plant.delay", 0.0))
        ptab = self.config.get("plant", {})
        if need <= 0.0 or float(ptab.get("max_delay", ptab.get("delay", 0.0))) >= need:
            return self
        config = copy.deepcopy(self.config)
        config["plant"]["max_delay"] = need
        return build(config, self._where(), self.path)

    def get(self, params, path: str):
        node = params
        for k in self.param_path(path):
            if not isinstance(node, dict) or k not in node:
                _err(
                    self._where(),
                    path,
                    "not a parameter of this task (an optional field becomes a parameter once it is set in "
                    "the file, e.g. [actuator] rate_limit = ... or [plant] coulomb = ...)",
                )
            node = node[k]
        return node


def _err(where, key, msg):
    raise TaskError(R._msg(where, key, msg))


def _relabel(exc: ConfigError, where, label) -> ConfigError:
    """A library :class:`ConfigError` as the task's: ``where: label.field: ...`` (or ``[label]``)."""
    if exc.field is not None:
        return R.relabel(exc, where, label)
    return TaskError(f"{where}: [{label}]: {exc}")


# Fields where an infinity means "no limit" (``u_max = inf``, ``Ti = inf``); NaN is never valid.
INF_OK = {"u_min", "u_max", "Ti", "vmax", "saturation", "blowup", "rate_limit"}
# Sections validated by their own commands; only NaN is refused here.
_OWN_CHECKS = {"sweep", "tune", "expect"}


def _largest() -> float:
    """The largest finite number of the default float type (float32 unless x64 is on)."""
    return float(np.finfo(jnp.result_type(float)).max)


def _finite(where, node, key="", inf_ok=False, big=None):
    """Refuse a NaN anywhere in the parsed task, an infinity outside :data:`INF_OK`, and a
    number too large for the float type (it would become an infinity)."""
    big = _largest() if big is None else big
    if isinstance(node, bool):
        return
    if isinstance(node, int | float):
        if isinstance(node, float) and (math.isnan(node) or (math.isinf(node) and not inf_ok)):
            _err(where, key, f"expected a finite number, got {node!r}")
        if math.isfinite(node) and abs(node) > big:
            _err(where, key, f"expected a number of magnitude <= {big:.4g} (the float type's range), got {node!r}")
    elif isinstance(node, dict):
        for k, v in node.items():
            sub = f"{key}.{k}" if key else str(k)
            _finite(where, v, sub, inf_ok or k in INF_OK or (not key and k in _OWN_CHECKS), big)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            if isinstance(v, float) and (math.isnan(v) or (math.isinf(v) and not inf_ok)):
                _err(where, key, f"expected finite numbers, got {v!r} at index {i} of {node!r}")
            _finite(where, v, f"{key}[{i}]" if isinstance(v, dict) else key, inf_ok, big)


# How a multi-output plant's outputs read, for messages; and the law written for it.
_OUTPUTS = {"unicycle": "[y, h]", "dubins_car": "[px, py, th, v, w]"}
_LAW_FOR = {"unicycle": "wall_follower", "dubins_car": "dubins_tracking"}
_ARM_LAW = "use kind = 'joint_pid' (the PID per joint; 'pid' on an arm is the same law) or another arm controller"


def _plant_io(plant) -> str:
    """``"4 outputs (qpos[2], qvel[2]) and 2 inputs"``: the plant's signals, for messages."""
    if plant.kind == "mjx_arm":
        from jaxctrl.plants.mjx import arm_of

        arm = arm_of(plant)
        names = ", ".join(f"{k}[{sl.stop - sl.start}]" for k, sl in arm.slices.items())
        return f"(model {arm.name!r}) has {plant.ny} outputs ({names}) and {plant.nu} inputs"
    names = f" {_OUTPUTS[plant.kind]}" if plant.kind in _OUTPUTS else ""
    return f"has {plant.ny} outputs{names} and {plant.nu} input{'s' if plant.nu != 1 else ''}"


def _channels(signal: Signal) -> int:
    import jax

    out = jax.eval_shape(lambda p: signal.value(p, jnp.zeros(())), signal.params)
    return int(np.prod(out.shape)) if out.ndim <= 1 else -1


def _fit(where, plant, controller, ckind, reference, disturbance, dt, h):
    """Check that the controller, reference and disturbance fit the plant; returns the
    reference, a one-channel one applied to every channel where an arm controller asks."""
    import jax

    io = _plant_io(plant)
    if controller.kind in CK.PER_CHANNEL and plant.ny > 1 and plant.ny != plant.nu:
        if plant.kind == "mjx_arm":
            hint = _ARM_LAW
        elif plant.kind in _LAW_FOR:
            hint = f"use the law written for it, kind = {_LAW_FOR[plant.kind]!r}"
        else:
            hint = "it needs one output per input (give C one row per input) or a law for this plant"
        msg = f"{ckind!r} is a per-channel (SISO) law, u_i from r_i - y_i, but plant {plant.kind!r} {io}; {hint}"
        _err(where, "controller.kind", msg)
    try:
        nr = _channels(reference)
    except (ValueError, TypeError, IndexError) as exc:  # a reference whose params do not broadcast
        _err(where, "reference", f"cannot be evaluated: {type(exc).__name__}: {str(exc).splitlines()[0]}")
    want = getattr(controller.update, "reference_channels", None)
    if want is not None:
        if nr == 1 and want != 1:
            reference = signals.broadcast(reference, want)
        elif nr != want:
            what = "one per joint, or one for every joint" if ckind != "osc" else "one per axis"
            _err(where, "reference", f"expected {want} values ({what}) for {ckind!r}, got {nr}")
    elif nr < 1 or nr > plant.ny:
        _err(where, "reference", f"gives {nr} channels but plant {plant.kind!r} {io} (the metrics compare y[:nr])")
    if disturbance is not None:
        try:
            nd = _channels(disturbance)
        except (ValueError, TypeError, IndexError) as exc:
            _err(where, "disturbance", f"cannot be evaluated: {type(exc).__name__}: {str(exc).splitlines()[0]}")
        if nd not in (1, plant.nu):
            _err(where, "disturbance", f"gives {nd} channels; expected 1 or {plant.nu} (one per plant input)")
    if plant.costly_observe:  # MJX: the rollout traces it; the checks above cover the arm laws
        return reference
    # One controller update and one plant step, traced: a law that does not fit the plant
    # stops here with a message, not in the middle of the rollout.
    from jaxctrl.signals import sample

    def one(pp, cp, rp):
        pp = plant.prepare(pp, dt)
        x = plant.init(pp)
        y = plant.observe(pp, x)
        ref = sample(reference, rp, jnp.zeros((), y.dtype))
        c0 = controller.init(cp, y)
        u, c1 = controller.update(cp, c0, ref, y, h)
        x1 = plant.step(pp, x, jnp.broadcast_to(u, (plant.nu,)), jnp.zeros((plant.nu,), y.dtype), dt)
        return u, (c0, x), (c1, x1)

    try:
        u, before, after = jax.eval_shape(one, plant.params, controller.params, reference.params)
    except (ValueError, TypeError, IndexError) as exc:  # shapes that do not fit (a bug elsewhere propagates)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        msg = f"{ckind!r} does not fit plant {plant.kind!r}, which {io}: {type(exc).__name__}: {first}"
        _err(where, "controller.kind", msg)
    shapes = [jax.tree.map(lambda a: (a.shape, a.dtype), t) for t in (before, after)]
    if jax.tree.structure(before) != jax.tree.structure(after) or shapes[0] != shapes[1]:
        _err(where, "controller", f"the state of {ckind!r} changes shape in an update (a gain's shape does not fit)")
    if u.ndim > 1 or (u.ndim == 1 and u.shape[0] not in (1, plant.nu)):
        msg = f"{ckind!r} gives {u.shape[0]} outputs, but plant {plant.kind!r} {io}"
        _err(where, "controller.kind", msg)
    return reference


def param_path(config: dict, path: str, where: str = "task") -> tuple[str, ...]:
    parts = path.split(".")
    if parts[0] == "sim" and parts[1:] == ["x0"]:
        return ("plant", "x0")
    if parts[0] == "sim":
        _err(where, path, "simulation settings other than x0 are static (they set shapes); not a parameter")
    if parts[0] == "drift" and len(parts) >= 2:
        rest = ".".join(parts[1:])
        return ("drift", rest[len("plant.") :] if rest.startswith("plant.") else rest)
    if parts[0] not in PARAM_SECTIONS or len(parts) != 2:
        _err(where, path, f"expected SECTION.FIELD with SECTION one of {', '.join(PARAM_SECTIONS)}, sim")
    section, key = parts
    if (section, key) in CHOICES or key in STATIC_FIELDS:
        _err(where, path, "is a structural setting, not a numeric parameter (change it in the file or with --set)")
    return (section, key)


PARAM_SECTIONS = ("plant", "controller", "reference", "disturbance", "actuator", "sensor", "drift", "schedule")


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(config: dict, overrides, where="task") -> dict:
    """Apply ``PATH=VALUE`` strings (VALUE parsed as TOML, else a bare string)."""
    config = copy.deepcopy(config)
    for item in overrides or ():
        if "=" not in item:
            _err(where, item, "override must look like PATH=VALUE, e.g. controller.kp=2.0")
        path, text = item.split("=", 1)
        parts = path.strip().split(".")
        if len(parts) != 2 or parts[0] not in SECTIONS[2:] or not parts[1]:
            hint = did_you_mean(parts[0], SECTIONS[2:])
            _err(where, path, f"--set: expected SECTION.FIELD with SECTION one of {', '.join(SECTIONS[2:])}{hint}")
        section, key = parts
        config.setdefault(section, {})
        if not isinstance(config[section], dict):
            _err(where, section, "--set: not a table in this task (an array of tables [[...]]); edit the file")
        config[section][key] = _parse_value(text.strip())
    return config


def _is_number(v):
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_numeric(where, key, v):
    if _is_number(v):
        return
    if (
        isinstance(v, list)
        and v
        and all(_is_number(x) or (isinstance(x, list) and x and all(map(_is_number, x))) for x in v)
    ):
        return
    _err(where, key, f"expected a number or a non-empty list of numbers, got {v!r}")


def _check_value(where, section, key, v):
    """One field's value against its type: a choice, a boolean, an integer or numbers."""
    choices = CHOICES.get((section, key))
    if choices is not None:
        if v not in choices:
            _err(where, f"{section}.{key}", f"expected one of {choices}, got {v!r}")
    elif key in BOOL_FIELDS:
        if not isinstance(v, bool):
            _err(where, f"{section}.{key}", f"expected true or false, got {v!r}")
    elif key in INT_FIELDS:
        if not isinstance(v, int) or isinstance(v, bool) or (key != "seed" and v < 0) or abs(v) >= 2**31:
            what = "an integer" if key == "seed" else "a non-negative integer"
            _err(where, f"{section}.{key}", f"expected {what}, got {v!r}")
    else:
        _check_numeric(where, f"{section}.{key}", v)


def _kind(where, section, table, registry, label=None):
    label = label or section
    if not isinstance(table, dict):
        _err(where, label, f"expected a table [{label}]")
    kind = table.get("kind")
    expected = f"one of {sorted(registry)}" if registry else "'package.module:factory' (none registered)"
    if kind is None:
        _err(where, f"{label}.kind", f"missing; expected {expected}")
    if not isinstance(kind, str):
        _err(where, f"{label}.kind", f"expected a kind name (a string), {expected}; got {kind!r}")
    if ":" in kind:  # a user's factory, "package.module:factory"
        return kind
    if kind not in registry:
        _err(where, f"{label}.kind", f"unknown kind {kind!r}{did_you_mean(kind, registry)}; expected {expected}")
    return kind


def _make(where, section, table, context, label=None):
    """Build the registered (or ``"module:factory"``) kind that ``table`` names, in ``section``."""
    label = label or ("element" if section == "element" else section)
    kind = R.lookup(section, _kind(where, section, table, R.kinds(section), label))
    obj = kind.build(table, context, where=where, label=label)
    want = RETURNS[section]
    if not isinstance(obj, want):
        msg = f"{kind.name!r} returned a {type(obj).__name__}, expected a jaxctrl {want.__name__}"
        _err(where, f"{label}.kind", msg)
    return obj


def _gradient(where, sim):
    mode = sim.get("gradient", "exact")
    width = sim.get("gradient_width", 0.1)
    if not _is_number(width) or not width > 0 or not math.isfinite(width):
        _err(where, "sim.gradient_width", f"expected a positive number, got {width!r}")
    if sim.get("smooth_forward", False):
        if mode != "smooth":
            msg = f"runs the smooth surrogates forward: needs sim.gradient = 'smooth', got {mode!r}"
            _err(where, "sim.smooth_forward", msg)
        mode = "smooth_forward"
    return mode, float(width)


def _table(where, section, tab, fields):
    if not isinstance(tab, dict):
        _err(where, section, f"expected a table [{section}]")
    for key, v in tab.items():
        if key not in fields:
            _err(where, f"{section}.{key}", f"unknown field{did_you_mean(key, fields)}; allowed: {', '.join(fields)}")
        _check_value(where, section, key, v)
    return dict(tab)


def _bound(where, key, v, *, positive=False):
    a = np.asarray(v, float)
    bad = ~(a > 0) if positive else ~(a >= 0)
    if np.any(bad):
        _err(where, key, f"expected {'> 0' if positive else '>= 0'}, got {v!r}")


def _pair(where, key, v, strict=False):
    a = np.asarray(v, float)
    if a.ndim < 1 or a.shape[0] != 2:
        _err(where, key, f"expected [lo, hi], got {v!r}")
    if np.any(a[0] >= a[1]) if strict else np.any(a[0] > a[1]):
        _err(where, key, f"expected lo {'<' if strict else '<='} hi, got {v!r}")


def _delays(where, section, tab):
    d = tab.get("delay", 0.0)
    _bound(where, f"{section}.delay", d)
    if "max_delay" in tab:
        _bound(where, f"{section}.max_delay", tab["max_delay"])
        if float(tab["max_delay"]) < float(d):
            _err(where, f"{section}.max_delay", f"must be >= delay = {d}, got {tab['max_delay']!r}")
    if np.ndim(d):
        _err(where, f"{section}.delay", f"expected one number (s), got {d!r}")


def _split_elements(where, section, tab):
    """``(tab without elements, [element tables])`` of an ``[actuator]`` / ``[sensor]`` table."""
    if not isinstance(tab, dict) or "elements" not in tab:
        return tab, []
    tab = dict(tab)
    items = tab.pop("elements")
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        _err(where, f"{section}.elements", f"expected an array of tables [[{section}.elements]], each with a kind")
    return tab, items


def _with_elements(where, section, chain, items, context):
    """The built-in chain followed by the user elements of ``[[SECTION.elements]]``."""
    if not items:
        return chain
    parts = [] if chain.kind == "identity" else [chain]
    parts += [_make(where, "element", t, context, f"{section}.elements[{i}]") for i, t in enumerate(items)]
    try:
        return E.series(*parts, kind=section)
    except ValueError as exc:
        raise TaskError(f"{where}: [{section}]: {exc}") from exc


def _actuator_from(where, tab, dt, mode, width, context=None):
    tab, items = _split_elements(where, "actuator", tab)
    kw = _table(where, "actuator", tab, ACTUATOR_FIELDS)
    _delays(where, "actuator", kw)
    if "saturation" in kw:
        _pair(where, "actuator.saturation", kw["saturation"], strict=True)
    if "pwm_levels" in kw:
        _pair(where, "actuator.pwm_levels", kw["pwm_levels"], strict=True)
    for key in ("rate_limit", "pwm_period", "stall_torque", "no_load_speed"):
        if key in kw:
            _bound(where, f"actuator.{key}", kw[key], positive=True)
    for key in ("quantization", "dead_zone", "backlash"):
        if key in kw:
            _bound(where, f"actuator.{key}", kw[key])
    if "pwm_period" in kw and "pwm_levels" not in kw and "saturation" not in kw:
        _err(where, "actuator.pwm_levels", "missing; pwm_period needs the output levels [low, high] (or a saturation)")
    for key in ("pwm_levels", "pwm_averaged"):
        if key in kw and "pwm_period" not in kw:
            _err(where, f"actuator.{key}", "needs actuator.pwm_period")
    if ("stall_torque" in kw) != ("no_load_speed" in kw):
        missing = "no_load_speed" if "stall_torque" in kw else "stall_torque"
        _err(where, f"actuator.{missing}", "missing; the motor torque-speed limit needs stall_torque and no_load_speed")
    for key in ("motor_speed", "motor_speed_offset"):
        if key in kw and "stall_torque" not in kw:
            _err(where, f"actuator.{key}", "needs actuator.stall_torque and actuator.no_load_speed")
    try:
        chain = A.actuator(dt=dt, gradient=mode, gradient_width=width, **kw)
    except ConfigError as exc:
        raise _relabel(exc, where, "actuator") from None
    except (ValueError, TypeError) as exc:
        raise TaskError(f"{where}: [actuator]: {exc}") from exc
    return _with_elements(where, "actuator", chain, items, context or {})


def _sensor_from(where, tab, h, mode, width, context=None):
    tab, items = _split_elements(where, "sensor", tab)
    kw = _table(where, "sensor", tab, SENSOR_FIELDS)
    _delays(where, "sensor", kw)
    for key in ("noise_std", "lowpass", "quantization", "sample_period"):
        if key in kw:
            _bound(where, f"sensor.{key}", kw[key])
    if "seed" in kw and "noise_std" not in kw:
        _err(where, "sensor.seed", "needs sensor.noise_std")
    try:
        chain = SE.sensor(dt=h, gradient=mode, gradient_width=width, **kw)
    except ConfigError as exc:
        raise _relabel(exc, where, "sensor") from None
    except (ValueError, TypeError) as exc:
        raise TaskError(f"{where}: [sensor]: {exc}") from exc
    return _with_elements(where, "sensor", chain, items, context or {})


def _drifts_from(where, spec, plant):
    items = spec if isinstance(spec, list) else [spec]
    out = []
    for i, tab in enumerate(items):
        label = "drift" if not isinstance(spec, list) else f"drift[{i}]"
        if not isinstance(tab, dict):
            _err(where, label, "expected a table [drift] or an array of tables [[drift]]")
        for key in tab:
            if key not in DRIFT_FIELDS:
                hint = did_you_mean(key, DRIFT_FIELDS)
                _err(where, f"{label}.{key}", f"unknown field{hint}; allowed: {', '.join(DRIFT_FIELDS)}")
        path = tab.get("path")
        if not isinstance(path, str) or not path.startswith("plant.") or len(path) <= len("plant."):
            _err(where, f"{label}.path", f"expected 'plant.FIELD' (the plant parameter that drifts), got {path!r}")
        key = path[len("plant.") :]
        node = plant.params
        for k in key.split("."):
            if not isinstance(node, dict) or k not in node:
                msg = f"plant {plant.kind!r} has no parameter {key!r}; params: {', '.join(plant.params)}"
                _err(where, f"{label}.path", msg)
            node = node[k]
        if ("rate" in tab) == ("to" in tab):
            _err(where, label, "give exactly one of rate (per second) or to (the value at the end of the horizon)")
        value = tab.get("rate", tab.get("to"))
        _check_numeric(where, f"{label}.{'rate' if 'rate' in tab else 'to'}", value)
        shape = tab.get("shape", "linear")
        if shape not in DRIFT_SHAPES:
            _err(where, f"{label}.shape", f"expected one of {DRIFT_SHAPES}, got {shape!r}")
        if shape == "exponential" and "to" in tab:
            p0, v = np.asarray(node, float), np.asarray(value, float)
            if np.any(p0 == 0) or np.any(np.sign(p0) != np.sign(v)):
                msg = f"an exponential drift needs a non-zero end value of the sign of {key} = {p0.tolist()}"
                _err(where, f"{label}.to", f"{msg}, got {value!r}")
        if any(d.path == key for d in out):
            _err(where, f"{label}.path", f"{path} drifts twice")
        out.append(_Drift(key, value, shape, "to" in tab))
    return tuple(out)


def _schedule_table(where, tab):
    if not isinstance(tab, dict):
        _err(where, "schedule", "expected a table [schedule]")
    if "times" not in tab:
        _err(where, "schedule.times", "missing; the knot times (s) of the schedule")
    times = tab["times"]
    _check_numeric(where, "schedule.times", times)
    t = np.atleast_1d(np.asarray(times, float))
    if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) < 0):
        _err(where, "schedule.times", f"expected an increasing list of times, got {times!r}")
    values = {}
    for key, v in tab.items():
        if key in ("times", "interpolation", "bumpless"):
            continue
        _check_numeric(where, f"schedule.{key}", v)
        a = np.asarray(v, float)
        if a.ndim < 1 or a.shape[0] != t.size:
            _err(where, f"schedule.{key}", f"expected one value per knot ({t.size}), got {v!r}")
        values[key] = v
    if not values:
        _err(where, "schedule", "no controller field scheduled (add e.g. kp = [1.0, 2.0])")
    interp = tab.get("interpolation", "piecewise_constant")
    if interp not in INTERPOLATIONS:
        _err(where, "schedule.interpolation", f"expected one of {INTERPOLATIONS}, got {interp!r}")
    bumpless = tab.get("bumpless", True)
    if not isinstance(bumpless, bool):
        _err(where, "schedule.bumpless", f"expected true or false, got {bumpless!r}")
    return _Schedule(times, values, interp), bumpless


def _expect_table(where, tab):
    """Check an ``[expect]`` table (:data:`EXPECT_FIELDS`); the simulation does not read it."""
    if not isinstance(tab, dict):
        _err(where, "expect", "expected a table [expect] of claims, e.g. overshoot = {value = 0.0, tol = 0.01}")
    for key, spec in tab.items():
        label = f"expect.{key}"
        if key not in EXPECT_FIELDS:
            _err(where, label, f"unknown claim{did_you_mean(key, EXPECT_FIELDS)}; allowed: {', '.join(EXPECT_FIELDS)}")
        if key == "stable":
            if not isinstance(spec, bool):
                _err(where, label, f"expected true or false, got {spec!r}")
            continue
        if key == "classification":
            items = spec if isinstance(spec, list) and spec else [spec]
            for c in items:
                if c not in CLASSES:
                    _err(where, label, f"expected one of {CLASSES} (or a list, one per channel), got {spec!r}")
            continue
        entries = spec if isinstance(spec, list) and spec else [spec]
        for i, entry in enumerate(entries):
            sub = label if not isinstance(spec, list) else f"{label}[{i}]"
            if not isinstance(entry, dict):
                want = "a table {value = ..., tol = ...} or {min = ..., max = ...}"
                _err(where, sub, f"expected {want}, got {entry!r}")
            for k, v in entry.items():
                if k not in EXPECT_ENTRY_FIELDS:
                    hint = did_you_mean(k, EXPECT_ENTRY_FIELDS)
                    _err(where, f"{sub}.{k}", f"unknown field{hint}; allowed: {', '.join(EXPECT_ENTRY_FIELDS)}")
                if k in ("text", "of"):
                    if not isinstance(v, str) or not v.strip():
                        _err(where, f"{sub}.{k}", f"expected a non-empty string, got {v!r}")
                elif k in ("at", "channel"):
                    if key != "output":
                        _err(where, f"{sub}.{k}", f"only an output claim has a {k} (expect.output = {{at = ..., ...}})")
                    if k == "at" and (not _is_number(v) or not math.isfinite(v) or v < 0):
                        _err(where, f"{sub}.at", f"expected a time >= 0 (s), got {v!r}")
                    if k == "channel" and (not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < 2**31):
                        _err(where, f"{sub}.channel", f"expected an output index >= 0, got {v!r}")
                else:
                    _check_numeric(where, f"{sub}.{k}", v)
            has_value, has_bound = "value" in entry, "min" in entry or "max" in entry
            if has_value == has_bound:
                _err(where, sub, "give value (with tol or rtol) or bounds min / max, not both")
            if has_value and "tol" not in entry and "rtol" not in entry:
                _err(where, sub, "value needs a tolerance: tol (absolute) or rtol (relative)")
            if has_bound and ("tol" in entry or "rtol" in entry):
                _err(where, sub, "tol / rtol go with value, not with min / max")
            nums = {k: v for k, v in entry.items() if k in ("value", "tol", "rtol", "min", "max")}
            try:
                np.broadcast(*(np.asarray(v, float) for v in nums.values()))
            except ValueError:
                _err(where, sub, f"expected numbers or lists of one length (one per channel), got {nums!r}")
            if "min" in entry and "max" in entry and np.any(np.asarray(entry["min"], float) > entry["max"]):
                _err(where, sub, f"expected min <= max, got min = {entry['min']!r}, max = {entry['max']!r}")
            for k in ("tol", "rtol"):
                if k in entry:
                    _bound(where, f"{sub}.{k}", entry[k])
            if "of" in entry and entry["of"] not in {q.stem for q in tasks_dir().glob("*.toml")}:
                hint = did_you_mean(entry["of"], sorted(q.stem for q in tasks_dir().glob("*.toml")))
                _err(where, f"{sub}.of", f"no built-in task {entry['of']!r}{hint}")
            if key == "output" and "at" not in entry:
                _err(where, f"{sub}.at", "missing; an output claim names its time, s")
            if "of" in entry and key == "output":
                _err(where, f"{sub}.of", "a ratio claim compares a metric of two tasks, not an output sample")


def _dead_time(plant, act_tab, sens_tab):
    """Total dead time of the loop from the task: plant delay + actuator delay + sensor delay."""
    total = float(np.asarray(plant.params.get("delay", 0.0)))
    for tab in (act_tab, sens_tab):
        if isinstance(tab, dict) and _is_number(tab.get("delay")):
            total += float(tab["delay"])
    return total


def build(config: dict, where: str = "task", path: Path | None = None) -> Task:
    """Validate a task config (a parsed TOML dict) and build it."""
    _finite(where, config)
    for key in config:
        if key not in SECTIONS:
            _err(where, key, f"unknown section{did_you_mean(key, SECTIONS)}; expected one of {SECTIONS}")
    for key in ("plant", "controller", "reference", "sim"):
        if key not in config:
            _err(where, f"[{key}]", "missing section")
    if "expect" in config:
        _expect_table(where, config["expect"])
    sim = config["sim"]
    if not isinstance(sim, dict):
        _err(where, "sim", "expected a table [sim]")
    for key, v in sim.items():
        if key not in SIM_FIELDS:
            _err(where, f"sim.{key}", f"unknown field{did_you_mean(key, SIM_FIELDS)}; allowed: {', '.join(SIM_FIELDS)}")
        if ("sim", key) in CHOICES:
            if v not in CHOICES[("sim", key)]:
                _err(where, f"sim.{key}", f"expected one of {CHOICES[('sim', key)]}, got {v!r}")
        elif key in BOOL_FIELDS:
            if not isinstance(v, bool):
                _err(where, f"sim.{key}", f"expected true or false, got {v!r}")
        else:
            _check_numeric(where, f"sim.{key}", v)
    for key in ("dt", "horizon"):
        if key not in sim:
            _err(where, f"sim.{key}", f"missing; {SIM_FIELDS[key].doc} (s, required)")
        if not _is_number(sim[key]) or not sim[key] > 0 or not math.isfinite(sim[key]):
            _err(where, f"sim.{key}", f"expected a positive number, got {sim[key]!r}")
    dt = float(sim["dt"])
    try:
        steps = horizon_steps(float(sim["horizon"]), dt)
    except ValueError:
        _err(where, "sim.horizon", f"expected at least 2 steps of sim.dt = {dt:g} s, got {sim['horizon']!r} s")
    cp = sim.get("control_period")
    if cp is not None and not (_is_number(cp) and cp > 0):
        _err(where, "sim.control_period", f"expected a positive number (s), got {cp!r}")
    try:
        n_sub = control_every(dt, None if cp is None else float(cp))
    except ValueError as exc:
        _err(where, "sim.control_period", str(exc))
    ms, blowup = sim.get("metric_samples"), sim.get("blowup")
    if ms is not None and (not isinstance(ms, int) or isinstance(ms, bool) or ms < 8):
        _err(where, "sim.metric_samples", f"expected an integer >= 8, got {ms!r}")
    if blowup is not None and not (_is_number(blowup) and blowup > 0):
        _err(where, "sim.blowup", f"expected a positive number, got {blowup!r}")
    if steps % n_sub:
        steps += n_sub - steps % n_sub
    if steps // n_sub < 3:  # the step metrics need three samples
        msg = f"expected at least 3 controller periods of {n_sub * dt:g} s (the metrics need 3 samples), got"
        _err(where, "sim.horizon", f"{msg} {sim['horizon']!r} s")
    h = n_sub * dt
    mode, width = _gradient(where, sim)

    # Plant. The context a kind's factory may ask for by name (jaxctrl.registry.CONTEXT).
    ptab = config["plant"]
    task_dir = path.parent if path is not None else Path.cwd()
    context = {
        "dt": dt,
        "control_period": h,
        "sim": sim,
        "gradient": mode,
        "gradient_width": width,
        "task_dir": task_dir,
        "where": where,
        **({"integrator": sim["integrator"]} if "integrator" in sim else {}),
    }
    plant = _make(where, "plant", ptab, context)
    pkind = ptab["kind"]
    if "x0" in sim:
        x0 = np.atleast_1d(np.asarray(sim["x0"], float))
        want = np.shape(plant.params["x0"])
        if x0.shape != want:
            _err(
                where,
                "sim.x0",
                f"expected {want[0]} values for plant {pkind!r} (state layout in docs/tasks.md), got {x0.tolist()}",
            )
        plant = plant._replace(params={**plant.params, "x0": jnp.asarray(x0, jnp.result_type(float))})

    # Actuator, sensor, drift, schedule.
    act_tab, sens_tab = config.get("actuator"), config.get("sensor")
    context["plant"] = plant
    actuator = None if act_tab is None else _actuator_from(where, act_tab, dt, mode, width, context)
    sensor = None if sens_tab is None else _sensor_from(where, sens_tab, h, mode, width, {**context, "dt": h})
    drifts = () if config.get("drift") is None else _drifts_from(where, config["drift"], plant)
    sched, bumpless = (None, False) if config.get("schedule") is None else _schedule_table(where, config["schedule"])
    ctrl_context = {
        **context,
        "bumpless": bumpless,
        "saturation": act_tab.get("saturation") if isinstance(act_tab, dict) else None,
        "dead_time": _dead_time(plant, act_tab, sens_tab),
    }

    # Controller.
    ctab = config["controller"]
    controller = _make(where, "controller", ctab, ctrl_context)
    ckind = ctab["kind"]

    # Signals.
    sig_context = {k: v for k, v in context.items() if k != "plant"}
    reference = _make(where, "reference", config["reference"], sig_context)
    dtab = config.get("disturbance")
    disturbance = None if dtab is None else _make(where, "disturbance", dtab, sig_context)
    reference = _fit(where, plant, controller, ckind, reference, disturbance, dt, h)
    if sched is not None:
        for key in sched.values:
            if key not in controller.params:
                _err(
                    where,
                    f"schedule.{key}",
                    f"controller kind {ckind!r} has no parameter {key!r}; parameters: {', '.join(controller.params)}",
                )
    try:
        system = closed_loop(plant, controller, actuator, sensor, disturbance, drift=drifts, schedule=sched)
    except (ValueError, TypeError) as exc:
        raise TaskError(f"{where}: {exc}") from exc
    params = default_params(system, reference)
    return Task(
        name=str(config.get("name", path.stem if path else "task")),
        path=path,
        config=config,
        system=system,
        reference=reference,
        params=params,
        dt=dt,
        steps=steps,
        control_period=None if sim.get("control_period") is None else float(sim["control_period"]),
        metric_samples=None if sim.get("metric_samples") is None else int(sim["metric_samples"]),
        blowup=float(sim.get("blowup", 1e6)),
        description=str(config.get("description", "")),
    )


def tasks_dir() -> Path:
    """The built-in task folder (``tasks/`` beside the package in a source checkout)."""
    return Path(__file__).resolve().parent.parent / "tasks"


def resolve(name_or_path: str | Path) -> Path:
    """A task file path from a path or a built-in task name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    for cand in (tasks_dir() / p, tasks_dir() / f"{p}.toml", Path("tasks") / f"{p}.toml"):
        if cand.is_file():
            return cand
    hint = did_you_mean(p.stem, sorted(q.stem for q in tasks_dir().glob("*.toml")))
    raise TaskError(f"{name_or_path}: no such task file or built-in task{hint} (see `jaxctrl tasks`)")


def read_config(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except OSError as exc:
        raise TaskError(f"{path}: cannot read the task file: {exc.strerror or exc}") from exc


def load(name_or_path, overrides=()) -> Task:
    """Load, override (``["controller.kp=2", ...]``), validate and build a task file.

    An error about a key that an override set says so: ``... (from --set controller.kp=nan)``.
    """
    path = resolve(name_or_path)
    config = apply_overrides(read_config(path), overrides, str(path))
    try:
        return build(config, str(path), path)
    except TaskError as exc:
        msg = str(exc)
        for item in reversed(list(overrides or ())):
            key = item.split("=", 1)[0].strip()
            if msg.startswith(f"{path}: {key}:"):
                raise TaskError(f"{msg} (from --set {item})") from None
        raise


def builtin() -> list[tuple[str, str]]:
    """``(name, description)`` of every built-in task."""
    out = []
    for p in sorted(tasks_dir().glob("*.toml")):
        try:
            cfg = read_config(p)
        except TaskError:
            continue
        out.append((p.stem, str(cfg.get("description", "")).strip().splitlines()[0] if cfg.get("description") else ""))
    return out
