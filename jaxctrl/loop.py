"""The closed loop and its rollout: one ``lax.scan``, one code path for every use.

Per controller period ``h = control_every * dt``::

    y   = observe(x)                     true output
    y_m = sensor(y)                      what the controller sees
    u_c = controller.update(r(t), y_m)   held over the period
    repeat control_every times (physics step dt):
        u = actuator(u_c)                what the plant gets
        x = plant.step(x, u, d(t), dt)

The stages are module-level functions of the rollout's fixed inputs (:class:`Loop`) and the
carry (:class:`Carry`), as in MJX's ``forward``: :func:`control_update` (sensor, controller),
:func:`physics_step` (actuator, plant, guard, metrics), :func:`control_period` (one update and
its physics steps), :func:`ticks` (a ``lax.scan`` over periods) and, when only metrics are
recorded, :func:`metric_block` (one decimated sample and the periods up to the next).

Metrics always use the true output ``y`` and the applied input ``u``. Everything is unbatched:
``jax.vmap`` over any params leaf gives a sweep, ``jax.grad`` gives tuning. Structure (plant,
controller, steps, dt, record) is static; every number in ``params`` is traced, so new gains do
not recompile.

Two optional time variations, both computed from ``t`` (never accumulated), so a drift or
schedule of any length costs nothing per step beyond its own arithmetic:

* **Parameter drift** (:class:`Drift`): a plant param moves linearly or exponentially over the
  horizon; the drifted plant params (re-``prepare``-d) are used for every physics step at its
  start time ``t = j dt``. Rates / end values live in ``params["drift"]``.
* **Gain schedule** (:class:`Schedule`): controller params as piecewise-constant or linearly
  interpolated functions of time, evaluated at each controller update (and at ``t = 0`` for
  ``init``). Knot times and values live in ``params["schedule"]``. Build the PID with
  ``bumpless=True`` so its integral absorbs the jumps (see :mod:`jaxctrl.controllers.pid`).

An actuator whose ``apply`` takes a keyword ``y`` (a motor torque-speed limit) is passed the
true plant output at the start of each physics step (see :mod:`jaxctrl.elements`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxctrl import metrics as M
from jaxctrl import signals
from jaxctrl._types import Controller, Element, Plant, Signal
from jaxctrl.elements import identity, takes_output

RECORD = ("metrics", "trajectory", "both")
GUARDS = ("step", "sample")
DRIFT_SHAPES = ("linear", "exponential")
INTERPOLATIONS = ("piecewise_constant", "linear")


class Drift(NamedTuple):
    """Drift of one plant parameter over the horizon ``T = steps * dt``.

    With ``p0`` the parameter's value in ``params["plant"]`` and ``v = params["drift"][path]``:

    ==============  ==============================  ==================================
    shape           ``to = False`` (``v`` a rate)   ``to = True`` (``v`` the end value)
    ==============  ==============================  ==================================
    linear          ``p0 + v t`` (units/s)          ``p0 + (v - p0) t / T``
    exponential     ``p0 exp(v t)`` (1/s)           ``p0 (v / p0)^(t / T)``
    ==============  ==============================  ==================================

    Attributes:
      path: key of the plant param (dotted for nested param dicts), e.g. ``"gain"``.
      value: default rate or end value (a number or an array of the param's shape).
      shape: ``"linear"`` or ``"exponential"``.
      to: whether ``value`` is the end value instead of a rate.
    """

    path: str
    value: Any
    shape: str = "linear"
    to: bool = False


def drift(path: str, *, rate=None, to=None, shape: str = "linear") -> Drift:
    """A :class:`Drift` of plant param ``path`` at ``rate`` or toward ``to`` (one of the two)."""
    if (rate is None) == (to is None):
        raise ValueError(f"drift {path!r}: give exactly one of rate or to")
    if shape not in DRIFT_SHAPES:
        raise ValueError(f"drift {path!r}: shape must be one of {DRIFT_SHAPES}, got {shape!r}")
    return Drift(path, rate if to is None else to, shape, to is not None)


class Schedule(NamedTuple):
    """Controller params as functions of time: knots ``times`` (s, increasing, shape ``(n,)``)
    and ``values[name]`` of shape ``(n, ...)``; ``interpolation`` is ``"piecewise_constant"``
    (the value of the last knot at or before ``t``) or ``"linear"``; both hold the end values
    outside the knots."""

    times: Any
    values: dict
    interpolation: str = "piecewise_constant"


def schedule(times, interpolation: str = "piecewise_constant", **values) -> Schedule:
    """A :class:`Schedule`: ``schedule([0, 2], kp=[1.0, 3.0], interpolation="linear")``."""
    return Schedule(times, values, interpolation)


class System(NamedTuple):
    """A plant in feedback with a controller, with actuator, sensor and disturbance.

    ``params`` holds the defaults ``{"plant", "controller", "actuator", "sensor", "disturbance"}``
    and, when present, ``"drift"`` (``{path: rate or end value}``) and ``"schedule"``
    (``{"times": (n,), name: (n, ...)}``). ``drift`` is the static part of the drifts,
    ``((path, shape, to), ...)``; ``schedule`` is ``(interpolation, names)`` or ``None``.
    """

    plant: Plant
    controller: Controller
    actuator: Element
    sensor: Element
    disturbance: Signal
    params: dict
    drift: tuple = ()
    schedule: tuple | None = None


class Trajectory(NamedTuple):
    """Recorded signals at the physics step, each ``(steps, n)``; sample k is at ``t[k]``."""

    t: jnp.ndarray  # (steps,) s
    y: jnp.ndarray  # (steps, ny) true output
    y_meas: jnp.ndarray  # (steps, ny) sensor output the controller saw (held between samples)
    r: jnp.ndarray  # (steps, nr) reference
    u_cmd: jnp.ndarray  # (steps, nu) controller output
    u: jnp.ndarray  # (steps, nu) input applied to the plant
    d: jnp.ndarray  # (steps, nu) disturbance


class Result(NamedTuple):
    metrics: dict | None
    trajectory: Trajectory | None


def closed_loop(
    plant: Plant,
    controller: Controller,
    actuator: Element | None = None,
    sensor: Element | None = None,
    disturbance: Signal | None = None,
    *,
    drift=(),
    schedule: Schedule | None = None,
) -> System:
    """Compose a closed loop. Missing elements are ideal; a missing disturbance is zero.

    ``drift``: :class:`Drift` items (plant params that drift over the horizon); ``schedule``: a
    :class:`Schedule` of controller params over time.
    """
    actuator = identity() if actuator is None else actuator
    sensor = identity() if sensor is None else sensor
    disturbance = signals.constant(0.0) if disturbance is None else disturbance
    params = {
        "plant": plant.params,
        "controller": controller.params,
        "actuator": actuator.params,
        "sensor": sensor.params,
        "disturbance": disturbance.params,
    }
    drift_static = []
    if drift:
        pdrift = {}
        for item in drift:
            if not isinstance(item, Drift):
                raise TypeError(f"closed_loop: drift items must be Drift (see jaxctrl.drift), got {item!r}")
            if item.shape not in DRIFT_SHAPES:
                raise ValueError(f"drift {item.path!r}: shape must be one of {DRIFT_SHAPES}, got {item.shape!r}")
            if item.path in pdrift:
                raise ValueError(f"drift {item.path!r}: given twice")
            p0 = _get(plant.params, item.path.split("."), f"drift: plant {plant.kind!r} has no param {item.path!r}")
            pdrift[item.path] = jnp.asarray(item.value, jnp.result_type(p0))
            drift_static.append((item.path, item.shape, bool(item.to)))
        params["drift"] = pdrift
    sched_static = None
    if schedule is not None:
        if schedule.interpolation not in INTERPOLATIONS:
            raise ValueError(f"schedule: interpolation must be one of {INTERPOLATIONS}, got {schedule.interpolation!r}")
        times = jnp.asarray(schedule.times, jnp.result_type(float))
        if times.ndim != 1 or times.shape[0] < 1:
            raise ValueError(f"schedule: times must be a non-empty list of knot times, got shape {times.shape}")
        psched = {"times": times}
        for name, vals in schedule.values.items():
            if name not in controller.params:
                raise ValueError(
                    f"schedule: controller {controller.kind!r} has no param {name!r}; "
                    f"params: {', '.join(sorted(controller.params))}"
                )
            vals = jnp.asarray(vals, jnp.result_type(controller.params[name]))
            if vals.ndim < 1 or vals.shape[0] != times.shape[0]:
                n = times.shape[0]
                raise ValueError(f"schedule: {name} needs one value per knot ({n}), got shape {vals.shape}")
            psched[name] = vals
        params["schedule"] = psched
        sched_static = (schedule.interpolation, tuple(schedule.values))
    return System(plant, controller, actuator, sensor, disturbance, params, tuple(drift_static), sched_static)


def _get(tree, keys, msg):
    node = tree
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            raise ValueError(msg)
        node = node[k]
    return node


def _set(tree, keys, value):
    if not keys:
        return value
    return {**tree, keys[0]: _set(tree[keys[0]], keys[1:], value)}


def drifted_params(plant_params: dict, drift_params: dict, drift: tuple, t, horizon: float) -> dict:
    """Plant params at time ``t`` under the drifts ``drift`` (see :class:`Drift`)."""
    out = plant_params
    for path, shape, to in drift:
        keys = path.split(".")
        p0 = _get(plant_params, keys, f"drift: no plant param {path!r}")
        v = drift_params[path]
        frac = t / horizon
        if shape == "linear":
            val = p0 + (v - p0) * frac if to else p0 + v * t
        else:
            val = p0 * jnp.exp(jnp.log(v / p0) * frac) if to else p0 * jnp.exp(v * t)
        out = _set(out, keys, jnp.asarray(val, jnp.result_type(p0)))
    return out


def interpolate(times, values, t, interpolation: str):
    """Value of a schedule ``values`` (``(n, ...)``) at knot ``times`` (``(n,)``) at time ``t``."""
    n = times.shape[0]
    i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, n - 1)
    v0 = values[i]
    if interpolation == "piecewise_constant" or n == 1:
        return v0
    i1 = jnp.minimum(i + 1, n - 1)
    t0, t1 = times[i], times[i1]
    gap = t1 - t0
    w = jnp.where(gap > 0, jnp.clip((t - t0) / jnp.where(gap > 0, gap, 1.0), 0.0, 1.0), 0.0)
    return v0 + w * (values[i1] - v0)


def scheduled_params(controller_params: dict, schedule_params: dict, schedule: tuple, t) -> dict:
    """Controller params at time ``t`` under the gain schedule ``schedule``."""
    interpolation, names = schedule
    out = dict(controller_params)
    for name in names:
        val = interpolate(schedule_params["times"], schedule_params[name], t, interpolation)
        out[name] = jnp.asarray(val, jnp.result_type(controller_params[name]))
    return out


def default_params(system: System, reference: Signal) -> dict:
    """The system's default params plus ``"reference"``: the full pytree ``rollout`` takes."""
    return {**system.params, "reference": reference.params}


def control_every(dt: float, control_period: float | None) -> int:
    """Physics steps per controller update; ``control_period`` must be a multiple of ``dt``."""
    if control_period is None:
        return 1
    ratio = control_period / dt
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
        raise ValueError(
            f"sim.control_period = {control_period} s must be a whole multiple of sim.dt = {dt} s (ratio {ratio:.6g})"
        )
    return n


@dataclasses.dataclass(frozen=True, eq=False)
class Loop:
    """What every stage of one rollout reads and none changes (like MJX's ``Model``).

    Python values are static structure; ``params`` and ``plant_params`` hold traced arrays.
    """

    system: System
    reference: Signal
    params: dict  # the full params pytree (see default_params)
    plant_params: dict  # params["plant"] prepared for dt (before any drift)
    cfg: M.MetricConfig
    dt: float  # physics step, s
    n_sub: int  # physics steps per controller period
    nr: int  # reference channels; the metrics read y[:nr]
    blowup: float  # guard on |y|
    unroll: int  # lax.scan unroll
    full: bool  # a trajectory is recorded
    step_guard: bool  # guard="step": checked after every physics step
    keep_y: bool  # the output is carried (plant.costly_observe)
    actuator_takes_y: bool  # actuator.apply takes the true output (a motor limit)

    @functools.cached_property
    def period_body(self):
        """:func:`control_period` of this loop as a ``lax.scan`` body: one function object per
        rollout, so every scan over controller periods reuses one trace (an MJX plant's step
        is then traced and compiled once)."""
        return functools.partial(control_period, self)


class Carry(NamedTuple):
    """The time loop's carry from one controller period to the next.

    The element states are each element's own pytree, e.g. ``(2,)`` position and velocity of
    a mass-spring-damper, a ``PIDState`` of ``(nu,)`` arrays.
    """

    x: Any  # plant state, (nx,) or a pytree (MJX: qpos, qvel, ...)
    controller: Any  # controller state
    actuator: Any  # actuator element state (delay line, backlash, ...), () when ideal
    sensor: Any  # sensor element state (noise key, hold, filter, ...), () when ideal
    metrics: M.MetricState  # streaming accumulators, (nr,) / (nu,) / (1,) leaves
    y: jnp.ndarray | None  # (ny,) true output; None unless plant.costly_observe


class PhysicsCarry(NamedTuple):
    """The carry of the physics sub-steps of one controller period: :class:`Carry` without the
    controller and sensor states, which only change at controller updates."""

    x: Any  # plant state
    actuator: Any  # actuator element state
    metrics: M.MetricState  # streaming metric accumulators
    y: jnp.ndarray | None  # (ny,) true output, or None (see Carry.y)


def plant_params_at(loop: Loop, t) -> dict:
    """Prepared plant params at time ``t`` (s): the drifted ones if the system drifts."""
    system = loop.system
    if not system.drift:
        return loop.plant_params
    horizon = loop.cfg.steps * loop.dt
    drifted = drifted_params(loop.params["plant"], loop.params["drift"], system.drift, t, horizon)
    return system.plant.prepare(drifted, loop.dt)


def controller_params_at(loop: Loop, t) -> dict:
    """Controller params at time ``t`` (s): the scheduled ones if the system has a schedule."""
    pc = loop.params["controller"]
    if loop.system.schedule is None:
        return pc
    return scheduled_params(pc, loop.params["schedule"], loop.system.schedule, t)


def output(loop: Loop, x, y, t):
    """True output ``(ny,)`` of state ``x`` at time ``t``: the carried ``y`` where observe is
    costly, else recomputed from the state (one loop-carried array less; the guard keeps
    ``y = observe(x)``)."""
    return y if loop.keep_y else loop.system.plant.observe(plant_params_at(loop, t), x)


def _tripped(loop: Loop, y, diverged):
    """The guard: ``|y|`` past ``blowup`` (also true for NaN) or already diverged. (1,), like
    the (1,) signals of a SISO loop: every value in the loop keeps one shape and XLA fuses an
    unrolled block into one kernel (a () flag splits it; see plants._state)."""
    return ~jnp.all(jnp.abs(y) <= loop.blowup, keepdims=True) | diverged


def _keep(bad, old, new):
    """``old`` where the guard tripped, else ``new`` (leaf by leaf)."""
    return jax.tree.map(lambda a, b: jnp.where(bad if a.ndim else bad[0], a, b), old, new)


def init_carry(loop: Loop, x0, y0, r0) -> Carry:
    """The carry at ``t = 0``.

    Args:
      loop: the rollout's fixed inputs.
      x0: initial plant state.
      y0: (ny,) its output.
      r0: (nr,) reference at ``t = 0``.

    Returns:
      :class:`Carry` with every element initialised and empty metric accumulators.
    """
    system, params = loop.system, loop.params
    u_zero = jnp.zeros((system.plant.nu,), y0.dtype)
    return Carry(
        x=x0,
        controller=system.controller.init(controller_params_at(loop, jnp.zeros((), y0.dtype)), y0),
        actuator=system.actuator.init(params["actuator"], u_zero),
        sensor=system.sensor.init(params["sensor"], y0),
        metrics=M.init_state(loop.cfg, y0[: loop.nr], r0, u_zero),
        y=y0 if loop.keep_y else None,
    )


def physics_step(loop: Loop, carry: PhysicsCarry, j, u_cmd, y_meas):
    """Physics step ``j``: actuator, plant step over ``dt``, guard and metrics.

    Args:
      loop: the rollout's fixed inputs.
      carry: the state at ``t_j = j dt``.
      j: () int32 physics step index.
      u_cmd: (nu,) controller output, held over the controller period.
      y_meas: (ny,) sensor output the controller saw (recorded only).

    Returns:
      ``(carry, row)``: the state at ``t_{j+1}``, and the :class:`Trajectory` row of ``t_j``
      (shapes without the steps axis) if a trajectory is recorded, else ``None``.
    """
    system, params, dt = loop.system, loop.params, loop.dt
    plant = system.plant
    t = j * dt
    y = output(loop, carry.x, carry.y, t)
    r = loop.reference.value(params["reference"], t)
    d = jnp.broadcast_to(system.disturbance.value(params["disturbance"], t), (plant.nu,))
    if loop.actuator_takes_y:
        u, a_state = system.actuator.apply(params["actuator"], carry.actuator, u_cmd, dt, y=y)
    else:
        u, a_state = system.actuator.apply(params["actuator"], carry.actuator, u_cmd, dt)
    pp_t = plant_params_at(loop, t)
    x_new = plant.step(pp_t, carry.x, u, d, dt)
    y_new = plant.observe(pp_t, x_new) if loop.keep_y or loop.step_guard else None
    if loop.step_guard:
        bad = _tripped(loop, y_new, carry.metrics.diverged)
        x_new = _keep(bad, carry.x, x_new)
        y_new = _keep(bad, y, y_new) if loop.keep_y else None
    else:  # checked once per sample block (see `guarded`)
        bad = jnp.zeros((1,), bool)
    ms = M.update_state(loop.cfg, carry.metrics, j, y[: loop.nr], r, u, bad)
    row = Trajectory(t, y, y_meas, r, u_cmd, u, d) if loop.full else None
    return PhysicsCarry(x_new, a_state, ms, y_new), row


def control_update(loop: Loop, carry: Carry, t):
    """The controller update at time ``t``: sensor, then controller.

    Args:
      loop: the rollout's fixed inputs.
      carry: the state at ``t`` (s), the start of a controller period of ``h = n_sub dt``.
      t: () time, s.

    Returns:
      ``(carry, u_cmd, y_meas)``: controller and sensor states updated, the command ``(nu,)``
      held over the period and the measurement ``(ny,)`` it was computed from.
    """
    system, params = loop.system, loop.params
    h = loop.n_sub * loop.dt
    y_meas, s_state = system.sensor.apply(params["sensor"], carry.sensor, output(loop, carry.x, carry.y, t), h)
    ref = signals.sample(loop.reference, params["reference"], t)
    u_cmd, c_state = system.controller.update(controller_params_at(loop, t), carry.controller, ref, y_meas, h)
    u_cmd = jnp.broadcast_to(u_cmd, (system.plant.nu,))
    return carry._replace(controller=c_state, sensor=s_state), u_cmd, y_meas


def control_period(loop: Loop, carry: Carry, i):
    """Controller period ``i``: one :func:`control_update`, then ``n_sub`` physics steps.

    Args:
      loop: the rollout's fixed inputs.
      carry: the state at ``t = i h``.
      i: () int32 controller tick.

    Returns:
      ``(carry, rows)``: the state at ``(i + 1) h``, and the :class:`Trajectory` rows of the
      period (each ``(n_sub, ...)``) or ``None``.
    """
    n_sub = loop.n_sub
    t = i * (n_sub * loop.dt)
    carry, u_cmd, y_meas = control_update(loop, carry, t)
    inner = PhysicsCarry(carry.x, carry.actuator, carry.metrics, carry.y)
    if n_sub == 1:
        inner, rows = physics_step(loop, inner, i, u_cmd, y_meas)
        rows = None if rows is None else jax.tree.map(lambda a: a[None], rows)
    else:
        js = i * n_sub + jnp.arange(n_sub)
        inner, rows = jax.lax.scan(
            lambda c, j: physics_step(loop, c, j, u_cmd, y_meas), inner, js, unroll=min(loop.unroll, n_sub)
        )
    return carry._replace(x=inner.x, actuator=inner.actuator, metrics=inner.metrics, y=inner.y), rows


def ticks(loop: Loop, carry: Carry, i0, n: int):
    """Run ``n`` controller periods from tick ``i0``: ``(carry, rows)``, rows ``(n, n_sub, ...)``."""
    unroll = max(1, min(loop.unroll, n)) if loop.n_sub == 1 else 1
    return jax.lax.scan(loop.period_body, carry, i0 + jnp.arange(n), unroll=unroll)


def guarded_ticks(loop: Loop, carry: Carry, i0, n: int) -> Carry:
    """:func:`ticks` for a block the sample guard may undo: the first ticks (one unrolled group)
    are written out ahead of the loop. The loop then starts from buffers of its own, so the
    block's start state stays alive for the undo without a copy: XLA copies every carried
    array of a loop whose initial value is still read after it (measured: benchmarks/NOTES.md,
    "Sweep design decisions", guarded block). Not for MJX plants: their step, the bulk of their
    compile time, would be compiled a second time."""
    if loop.step_guard or loop.system.plant.costly_observe:
        return ticks(loop, carry, i0, n)[0]
    k = min(n, max(1, loop.unroll) if loop.n_sub == 1 else 1)
    for j in range(k):
        carry, _ = control_period(loop, carry, i0 + j)
    return ticks(loop, carry, i0 + k, n - k)[0] if n > k else carry


def guarded(loop: Loop, run, carry: Carry, t_end) -> Carry:
    """``run(carry)``, undone as a whole if it ends past the guard or NaN (``guard="sample"``):
    the state at the start, marked diverged, is kept and frozen from then on."""
    new = run(carry)
    if loop.step_guard:
        return new
    bad = _tripped(loop, output(loop, new.x, new.y, t_end), carry.metrics.diverged)
    frozen = carry._replace(metrics=carry.metrics._replace(diverged=bad))
    return _keep(bad, frozen, new._replace(metrics=new.metrics._replace(diverged=bad)))


def metric_block(loop: Loop, carry: Carry, b):
    """Metric sample block ``b``: the sample at its start, then its ``decimation`` physics steps.

    Args:
      loop: the rollout's fixed inputs (``record="metrics"``).
      carry: the state at ``t_b = b * decimation * dt``.
      b: () int32 block index.

    Returns:
      ``(carry, (y, r))``: the state at the block's end (undone if the sample guard trips), and
      the sample ``(nr,)`` output and ``(nr,)`` reference at ``t_b``.
    """
    cfg, dt = loop.cfg, loop.dt
    per = cfg.decimation // loop.n_sub
    t = (b * cfg.decimation) * dt
    y = output(loop, carry.x, carry.y, t)[: loop.nr]
    r = loop.reference.value(loop.params["reference"], t)
    t_end = ((b + 1) * cfg.decimation) * dt
    carry = guarded(loop, lambda c: guarded_ticks(loop, c, b * per, per), carry, t_end)
    return carry, (y, r)


def _run_trajectory(loop: Loop, carry: Carry, checkpoint: bool):
    """Every physics step recorded: ``(carry, trajectory)``, trajectory leaves ``(steps, ...)``."""
    steps = loop.cfg.steps
    n_ctrl = steps // loop.n_sub
    if checkpoint and n_ctrl > 1:
        carry, rows = _segmented(loop, carry, n_ctrl)
    else:
        carry, rows = ticks(loop, carry, 0, n_ctrl)
    return carry, jax.tree.map(lambda a: a.reshape((steps,) + a.shape[2:]), rows)


def _run_metric_blocks(loop: Loop, carry: Carry, checkpoint: bool):
    """Streaming metrics: ``(carry, ys, rs)``, the samples ``(n_samples, nr)`` of the output and
    the reference.

    The time-domain metrics read the output every ``decimation`` steps: outputs of an outer
    scan over sample blocks, so the carry stays O(1) and nothing is written per step.
    """
    cfg = loop.cfg
    n_ctrl = cfg.steps // loop.n_sub
    per = cfg.decimation // loop.n_sub
    n_blocks = cfg.n_samples

    def block(c, b):
        return metric_block(loop, c, b)

    if checkpoint:
        block = jax.checkpoint(block)

    # The final-window sums are not carried through the sample blocks that end before the
    # final window (two loop-carried arrays fewer for most of the run; the sums they would
    # add are exact zeros). MJX plants keep one carry structure: a second block body would
    # compile the plant step again.
    n1 = 0 if loop.system.plant.costly_observe else min(n_blocks, cfg.final_start // cfg.decimation)
    parts = []
    if n1:
        early = carry._replace(metrics=M.without_final(carry.metrics))
        carry, out = jax.lax.scan(block, early, jnp.arange(n1))
        carry = carry._replace(metrics=M.open_final(carry.metrics))
        parts.append(out)
    if n_blocks > n1:
        carry, out = jax.lax.scan(block, carry, jnp.arange(n1, n_blocks))
        parts.append(out)
    if len(parts) == 1:
        ys, rs = parts[0]
    else:  # the samples of both parts, in time order
        ys, rs = (jnp.concatenate(z) for z in zip(*parts, strict=True))
    if n_ctrl > n_blocks * per:
        rest = n_ctrl - n_blocks * per
        carry = guarded(loop, lambda c: guarded_ticks(loop, c, n_blocks * per, rest), carry, cfg.steps * loop.dt)
    return carry, ys, rs


def _metrics(loop: Loop, ms: M.MetricState, ys, rs, names, cstate=None) -> dict:
    """The metrics dict from the final accumulators ``ms`` and the samples ``ys``, ``rs``
    (``(n, nr)``), restricted to ``names`` (all if ``None``). A controller whose update has a
    ``state_metrics`` attribute (``cstate -> dict``, a hybrid sequence's switch record) adds
    the metrics it reads from its final state ``cstate``."""
    # A barrier per leaf: XLA must not fuse the loop's last steps into every metric that
    # reads them (it duplicates the producer, an unrolled tail of RK4 steps, into each
    # consumer); one per leaf, so the accumulators of metrics not returned stay dead code.
    ms, ys = jax.tree.map(jax.lax.optimization_barrier, (ms, ys))
    pr = loop.params["reference"]
    mets = M.finalize(loop.cfg, ms, ys, rs, _final_reference(loop.reference, pr, loop.cfg, loop.dt))
    state_metrics = getattr(loop.system.controller.update, "state_metrics", None)
    if state_metrics is not None:
        mets = {**mets, **state_metrics(cstate)}
    if names is not None:
        unknown = set(names) - set(mets)
        if unknown:
            raise ValueError(f"unknown metrics {sorted(unknown)}; known: {M.METRIC_NAMES}")
        mets = {k: mets[k] for k in names}
    return mets


def rollout(
    system: System,
    params: dict,
    reference: Signal,
    steps: int,
    dt: float,
    *,
    control_period: float | None = None,
    record: str = "metrics",
    metric_samples: int | None = None,
    blowup: float = 1e6,
    unroll: int = 1,
    metrics: tuple[str, ...] | None = None,
    guard: str = "step",
    checkpoint: bool = False,
) -> Result:
    """Simulate ``steps`` physics steps of ``dt`` seconds.

    Args:
      system: from :func:`closed_loop`.
      params: full params pytree (see :func:`default_params`); any leaf may be traced.
      reference: the reference signal; its params are ``params["reference"]``.
      steps: physics steps (horizon ``steps * dt``); a multiple of the control ratio.
      dt: physics step, s (static).
      control_period: controller period, s, a multiple of ``dt`` (default ``dt``).
      record: ``"metrics"`` (streaming accumulators and a record of the output and reference
        for the time-domain metrics, ``metric_samples`` points), ``"trajectory"`` or ``"both"``.
      metric_samples: points of that record in ``"metrics"`` mode. ``None`` (default): every
        physics step up to :data:`jaxctrl.metrics.EXACT_SAMPLES` steps, so rise and settling
        times are those of python-control's ``step_info`` on the physics grid (memory of two
        ``(nr,)`` values per step). A number bounds the record (a sweep's memory per point): the
        samples are every ``ceil(steps / metric_samples)`` steps and the rise and settling
        crossings are interpolated between them (error bound in docs/tasks.md, Metrics).
      blowup: guard on ``|y|``; past it the state freezes and the run is marked unstable.
      unroll: ``lax.scan`` unroll of the physics loop (a speed knob on accelerators: 16 on GPUs;
        keep 1 on CPUs, where XLA may recompute an unrolled block once per output).
      metrics: names of the metrics to return (default all, :data:`jaxctrl.metrics.METRIC_NAMES`);
        the work of the others is pruned from the compiled loop, which matters in large sweeps.
      guard: where the ``blowup`` guard is checked. ``"step"`` (default): after every physics
        step; the state freezes at the last step within the guard. ``"sample"`` (``record=
        "metrics"`` only): at the end of every metric sample block (``decimation`` steps) and of
        the tail; a block that ends past the guard or NaN is undone as a whole (state, controller
        and metric accumulators back to the block's start, then frozen). A run that never trips
        the guard gives the same numbers either way; ``"sample"`` drops the guard's per-step
        arithmetic (a tenth or more of a small plant's step) but pays for undoing per block:
        :func:`jaxctrl.sweep` uses it for blocks of 32 steps or more.
        Do not differentiate through a ``"sample"`` rollout that trips the guard: the undone
        block may hold inf, whose zero cotangent is NaN.
      checkpoint: rematerialise the time loop in reverse-mode differentiation
        (``jax.checkpoint``): only the carry at the start of each segment is stored (the sample
        blocks in ``"metrics"`` mode; about ``sqrt(steps)`` segments of controller periods
        otherwise) and each segment is recomputed on the backward pass, so the memory of a
        gradient grows with the number of segments instead of the number of steps. No effect
        on a forward rollout or on forward-mode (``jax.jvp``) derivatives.

    Returns:
      ``Result(metrics, trajectory)``; the one not recorded is ``None``.
    """
    if record not in RECORD:
        raise ValueError(f"record must be one of {RECORD}, got {record!r}")
    if guard not in GUARDS:
        raise ValueError(f"guard must be one of {GUARDS}, got {guard!r}")
    if guard == "sample" and record != "metrics":
        raise ValueError(f"guard='sample' needs record='metrics' (a trajectory is guarded every step), got {record!r}")
    if metrics is not None and not metrics:
        raise ValueError("metrics must name at least one metric (or be None for all)")
    n_sub = control_every(dt, control_period)
    if steps % n_sub:
        raise ValueError(f"steps = {steps} must be a multiple of control_period / dt = {n_sub}")
    plant = system.plant
    pp = plant.prepare(params["plant"], dt)
    full = record != "metrics"
    if full:
        cfg = M.MetricConfig(steps=steps, dt=dt, decimation=1, control_every=n_sub)
    else:
        cfg = M.MetricConfig.for_rollout(steps, dt, metric_samples, n_sub)

    x0 = plant.init(pp)
    y0 = plant.observe(pp, x0)
    r0 = reference.value(params["reference"], jnp.zeros((), y0.dtype))
    loop = Loop(
        system=system,
        reference=reference,
        params=params,
        plant_params=pp,
        cfg=cfg,
        dt=dt,
        n_sub=n_sub,
        nr=r0.shape[0],
        blowup=blowup,
        unroll=unroll,
        full=full,
        step_guard=guard == "step",
        keep_y=plant.costly_observe,
        actuator_takes_y=takes_output(system.actuator),
    )
    carry = init_carry(loop, x0, y0, r0)
    if full:
        carry, traj = _run_trajectory(loop, carry, checkpoint)
        ys, rs = traj.y[:, : loop.nr], traj.r
    else:
        carry, ys, rs = _run_metric_blocks(loop, carry, checkpoint)
        traj = None
    mets = _metrics(loop, carry.metrics, ys, rs, metrics, carry.controller) if record != "trajectory" else None
    return Result(mets, traj)


def _segmented(loop: Loop, carry: Carry, n_ctrl: int):
    """``ticks(loop, carry, 0, n_ctrl)`` as an outer scan over about ``sqrt(n_ctrl)`` segments,
    each under ``jax.checkpoint`` (its residuals are recomputed on the backward pass), plus a tail."""
    seg = max(1, math.isqrt(n_ctrl))
    n_seg, rest = divmod(n_ctrl, seg)

    @jax.checkpoint
    def segment(c, s):
        return ticks(loop, c, s * seg, seg)

    carry, rows = jax.lax.scan(segment, carry, jnp.arange(n_seg))
    rows = jax.tree.map(lambda a: a.reshape((n_seg * seg,) + a.shape[2:]), rows)
    if rest:
        carry, tail = ticks(loop, carry, n_seg * seg, rest)
        rows = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), rows, tail)
    return carry, rows


def _final_reference(reference: Signal, pr, cfg: M.MetricConfig, dt: float):
    """Mean of the reference over the metrics' final window (the physics steps it sums)."""
    k0, nf = cfg.final_start, cfg.steps - cfg.final_start

    def add(acc, k):
        return acc + reference.value(pr, k * dt), None

    ks = k0 + jnp.arange(nf, dtype=jnp.int32)  # int32 steps times dt: the loop's own t
    total, _ = jax.lax.scan(add, reference.value(pr, ks[0] * dt), ks[1:], unroll=min(max(nf - 1, 1), 16))
    return total / nf


def horizon_steps(horizon: float, dt: float) -> int:
    """Number of physics steps in ``horizon`` seconds (rounded to the nearest step)."""
    n = int(round(horizon / dt))
    if n < 2 or not math.isfinite(horizon):
        raise ValueError(f"sim.horizon = {horizon} s gives {n} steps of dt = {dt} s; need at least 2")
    return n
