"""An experiment: a closed loop, its params, a reference and the simulation settings, as one value.

This is what every tool above the loop takes: :func:`jaxctrl.sweep` sweeps any params leaf of
it, :func:`jaxctrl.tuning.rollout_loss` builds a loss from it, the analysis reads its system and
params. A task file is one way to build it (:func:`jaxctrl.tasks.load` returns a
:class:`~jaxctrl.tasks.Task`, an ``Experiment`` that remembers its file); a hand-built system is
another::

    import jaxctrl as jc
    sys = jc.closed_loop(jc.plants.mass_spring_damper(m=1.0, b=0.5, k=4.0), jc.controllers.pid(kp=5.0, ki=1.0, kd=1.0))
    exp = jc.experiment(sys, jc.signals.step(1.0), dt=1e-3, horizon=10.0)
    exp.run().metrics["ise"]
    ds = jc.sweep(exp, [{"path": "controller.kp", "log": [0.1, 100.0], "n": 64}])

Parameters are named by dotted paths into the params pytree at any depth (``controller.kp``,
``plant.x0``, ``controller.inner.kp`` for a chained block), plus the aliases of the experiment
(``sim.x0`` names ``plant.x0``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl.loop import System, control_every, default_params, horizon_steps, rollout

DEFAULT_ALIASES = {"sim.x0": ("plant", "x0")}


class ExperimentError(ValueError):
    """A path does not name a parameter of the experiment, or a setting is invalid."""


@dataclass(frozen=True, eq=False)
class Experiment:
    """Everything one rollout needs (unbatched; vmap over ``params`` for many).

    Attributes:
      system: the closed loop (:func:`jaxctrl.closed_loop`).
      params: the params pytree (``default_params(system, reference)`` and any changes).
      reference: the reference signal.
      steps: physics steps of one rollout.
      dt: physics step, s.
      control_period: controller period, s (a multiple of ``dt``), or ``None`` for every step.
      metric_samples: samples of the time-domain metrics' record (``None``: every step, exact;
        a number bounds the record and interpolates its crossings, see :func:`jaxctrl.rollout`).
      blowup: ``|y|`` above which a rollout counts as diverged.
      name, description: labels carried into sweep stores and reports.
      aliases: extra dotted names -> params keys (``{"sim.x0": ("plant", "x0")}``).
      path, config: the task file and its parsed table, when built from one (else ``None``, ``{}``).
    """

    system: System
    params: dict
    reference: Any
    steps: int
    dt: float
    control_period: float | None = None
    metric_samples: int | None = None
    blowup: float = 1e6
    name: str = "experiment"
    description: str = ""
    aliases: dict = field(default_factory=lambda: dict(DEFAULT_ALIASES))
    path: Any = None
    config: dict = field(default_factory=dict, repr=False)

    @property
    def horizon(self) -> float:
        return self.steps * self.dt

    def run(self, params=None, record="metrics", **kw):
        """One rollout (params default to the experiment's own); see :func:`jaxctrl.rollout`."""
        return rollout(
            self.system,
            self.params if params is None else params,
            self.reference,
            self.steps,
            self.dt,
            control_period=self.control_period,
            record=record,
            metric_samples=kw.pop("metric_samples", self.metric_samples),
            blowup=kw.pop("blowup", self.blowup),
            **kw,
        )

    def _where(self) -> str:
        return str(self.path) if self.path else self.name

    def param_path(self, path: str) -> tuple[str, ...]:
        """The params pytree keys behind a dotted path (an alias, or the path split at dots)."""
        if path in self.aliases:
            return tuple(self.aliases[path])
        keys = tuple(path.split("."))
        node = self.params
        for i, k in enumerate(keys):
            if not isinstance(node, dict) or k not in node:
                have = sorted(node) if isinstance(node, dict) else []
                at = ".".join(keys[:i]) or "params"
                raise ExperimentError(
                    f"{self._where()}: {path}: not a parameter of this experiment"
                    + (f"; {at} has {', '.join(have)}" if have else f"; {at} is a leaf")
                )
            node = node[k]
        if isinstance(node, dict):
            raise ExperimentError(
                f"{self._where()}: {path}: names a group of parameters ({', '.join(sorted(node))}), not one leaf"
            )
        return keys

    def get(self, params, path: str):
        """The leaf of ``params`` at a dotted path."""
        node = params
        for k in self.param_path(path):
            if not isinstance(node, dict) or k not in node:
                raise ExperimentError(f"{self._where()}: {path}: not a parameter of these params")
            node = node[k]
        return node

    def set(self, params, path: str, value):
        """A copy of ``params`` with the leaf at ``path`` replaced (no mutation).

        The value takes the old leaf's dtype (a new value never changes the jit signature); its
        shape may differ (a scalar gain may become a per-channel vector).
        """
        keys = self.param_path(path)
        old = self.get(params, path)
        return _set_in(params, keys, jnp.asarray(value, dtype=jnp.result_type(old)))

    def replace(self, **changes) -> Experiment:
        """A copy with some fields changed (``exp.replace(params=...)``)."""
        return dataclasses.replace(self, **changes)

    def sized_for(self, maxima: dict) -> Experiment:
        """This experiment with static buffers large enough for ``{path: largest value}``.

        A delay line's length is static (a shape): a sweep calls this with the largest value of
        each axis before it compiles. A hand-built experiment is returned as it is (build its
        plant with ``max_delay`` for delays beyond its own); a task rebuilds its plant.
        """
        return self

    def identity(self, metric_samples: int | None = None) -> dict:
        """What determines this experiment's results: for fingerprints of stores and checkpoints.

        The params tree (structure, dtypes, shapes and a hash of every value) and the structure
        of the computation: the jaxpr of one rollout, with a hash of its constants (an MJX
        model's arrays, a closure's numbers). Two experiments with the same identity give the
        same rollouts; a hand-built system changed in any way gets a different one.
        """
        ms = self.metric_samples if metric_samples is None else int(metric_samples)
        leaves, treedef = jax.tree.flatten(self.params)
        structure, constants = self._structure(ms, treedef, leaves)
        return {
            "name": self.name,
            "params": {"tree": str(treedef), "leaves": [_leaf_id(x) for x in leaves]},
            "structure": structure,
            "constants": constants,
            "steps": int(self.steps),
            "dt": float(self.dt),
            "control_period": self.control_period,
            "blowup": float(self.blowup),
        }


    def _structure(self, ms, treedef, leaves) -> tuple[str, str]:
        # The jaxpr depends on the params' structure, shapes and dtypes, not their values: it is
        # traced once per system (kept here so that a repeated sweep traces nothing).
        key = (
            id(self.system),
            id(self.reference),
            self.steps,
            self.dt,
            self.control_period,
            self.blowup,
            ms,
            treedef,
            tuple((np.shape(x), jnp.result_type(x)) for x in leaves),
        )
        hit = _STRUCTURES.get(key)
        if hit is None:
            closed = jax.make_jaxpr(lambda p: self.run(p, record="metrics", metric_samples=ms, unroll=1).metrics)(
                self.params
            )
            text = _ADDRESS.sub("", str(closed.jaxpr))
            hit = (
                hashlib.sha256(text.encode()).hexdigest()[:16],
                hashlib.sha256(b"".join(_leaf_id(c).encode() for c in closed.consts)).hexdigest()[:16],
                (self.system, self.reference),  # keeps the ids of the key alive
            )
            if len(_STRUCTURES) >= 64:
                _STRUCTURES.pop(next(iter(_STRUCTURES)))
            _STRUCTURES[key] = hit
        return hit[0], hit[1]


_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")
_STRUCTURES: dict = {}


def _leaf_id(x) -> str:
    a = np.asarray(x)
    return f"{a.dtype}{list(a.shape)}:{hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:12]}"


def _set_in(tree, keys, value):
    if not keys:
        return value
    new = dict(tree)
    new[keys[0]] = _set_in(tree[keys[0]], keys[1:], value)
    return new


def experiment(
    system: System,
    reference,
    *,
    dt: float,
    steps: int | None = None,
    horizon: float | None = None,
    params: dict | None = None,
    control_period: float | None = None,
    metric_samples: int | None = None,
    blowup: float = 1e6,
    name: str = "experiment",
    description: str = "",
    aliases: dict | None = None,
) -> Experiment:
    """Build an :class:`Experiment` from a closed loop and a reference.

    Args:
      system: from :func:`jaxctrl.closed_loop`.
      reference: a signal (:mod:`jaxctrl.signals`).
      dt: physics step, s (> 0).
      steps, horizon: the rollout length, as steps or in seconds (exactly one).
      params: the params pytree (default ``default_params(system, reference)``).
      control_period: controller period, s, a multiple of ``dt`` (default: every step).
      metric_samples, blowup, name, description: see :class:`Experiment`.
      aliases: extra dotted names -> params key tuples (``sim.x0`` -> ``plant.x0`` always).

    Raises:
      ExperimentError: a setting is invalid (naming it).
    """
    if not isinstance(system, System):
        raise ExperimentError(f"system: expected a System from jaxctrl.closed_loop, got {type(system).__name__}")
    if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
        raise ExperimentError(f"dt: expected a positive number of seconds, got {dt!r}")
    if (steps is None) == (horizon is None):
        raise ExperimentError("steps / horizon: give exactly one of them")
    try:
        if steps is None:
            steps = horizon_steps(float(horizon), float(dt))
        control_every(float(dt), control_period)
    except ValueError as exc:
        raise ExperimentError(str(exc)) from exc
    if not (isinstance(steps, int | np.integer) and steps >= 1):
        raise ExperimentError(f"steps: expected a positive integer, got {steps!r}")
    return Experiment(
        system=system,
        params=default_params(system, reference) if params is None else params,
        reference=reference,
        steps=int(steps),
        dt=float(dt),
        control_period=None if control_period is None else float(control_period),
        metric_samples=None if metric_samples is None else int(metric_samples),
        blowup=float(blowup),
        name=name,
        description=description,
        aliases={**DEFAULT_ALIASES, **(aliases or {})},
    )
