"""Hybrid control laws: a sequence of laws, each with a trigger and a termination condition.

The lecture's followers (open-space, wall, coastal navigator) are laws ``u = H_i(y)`` that hold
only under conditions: a *trigger* (is the law applicable?) and a *termination* (should it
stop?). :func:`sequence` joins such laws into one :class:`~jaxctrl.Controller`. At every
controller update, with the observation ``y``:

1. if the termination of the active law ``i`` holds, the next law after it in cyclic order
   (``i + 1, ..., n - 1, 0, ..., i - 1``) whose trigger holds becomes active; if none does,
   law ``i`` stays active;
2. the active law computes ``u`` (``lax.switch``: one branch per law), updating its own state;
   the states of the other laws are kept as they were.

At ``t = 0`` the first law whose trigger holds is active (law 0 if none). A missing trigger
always holds, a missing termination never does.

Conditions are comparisons of one output with a threshold, ``"range_diag > 1.5"``, joined by
``and`` (all must hold); the thresholds are params leaves, so they may be swept and tuned. In
Python a condition may also be a callable ``y -> bool``. Outputs are named by the plant's output
names (``plant.observe.outputs``, e.g. :data:`jaxctrl.plants.room.OUTPUTS`) or as ``y[i]``.

Params: ``{"laws": {name: law params}, "trigger": {name: {output: threshold}}, "until": ...}``,
so a law's gain is ``controller.laws.follow.k1`` (a law without a ``name`` is named by its
index, ``controller.laws.0.k1``) and a threshold ``controller.until.follow.range_diag`` (an
output compared twice in one condition: ``range_diag_2`` for the second; ``y[3]``: ``y3``).

The state (:class:`SequenceState`) carries the active law, every law's state and the switch
record, which the rollout returns as metrics (:func:`sequence_metrics`): ``law_switches``,
``law_min_dwell`` (the shortest completed stay in a law, s: chatter shows as a dwell of one or
a few controller periods) and ``law_switch_rate`` (switches per second of the horizon).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxctrl import registry as _R
from jaxctrl import signals
from jaxctrl._types import Controller

OPS = {"<": jnp.less, "<=": jnp.less_equal, ">": jnp.greater, ">=": jnp.greater_equal}
_COMPARISON = re.compile(r"^\s*([A-Za-z_][\w]*(?:\[\d+\])?)\s*(<=|>=|<|>)\s*([-+]?[\w.+-]+)\s*$")
_INDEX = re.compile(r"^y\[(\d+)\]$")


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


class Comparison(NamedTuple):
    """One comparison ``y[index] op value``; the value is the params leaf ``key`` (static: index, op)."""

    index: int
    op: str
    key: str  # the threshold's key in the params: the output's name (name_2 for its second use)


class Law(NamedTuple):
    """A control law with its conditions (build with :func:`law`).

    Attributes:
      controller: the law itself.
      name: its key in the params (``controller.laws.NAME``).
      trigger, until: ``None``, a condition string / dict / list of them, or a callable ``y -> bool``.
      inputs: names or indices of the outputs the law reads (``None``: all of ``y``).
    """

    controller: Controller
    name: str | None = None
    trigger: Any = None
    until: Any = None
    inputs: Sequence | None = None


def law(controller: Controller, *, trigger=None, until=None, inputs=None, name: str | None = None) -> Law:
    """A law for :func:`sequence`: ``controller`` active from ``trigger`` until ``until``.

    Args:
      controller: any :class:`~jaxctrl.Controller` (a wall follower, a PID, another sequence).
      trigger: when the law may become active: ``"range_side < 1.0"``, ``"a > 1 and b < 2"``, a
        table ``{"signal": "range_side", "op": "<", "value": 1.0}``, a list of those (all), a
        callable ``y -> bool``, or ``None`` (always).
      until: when the active law stops (same forms; ``None``: never).
      inputs: the outputs the law reads, by name or index (``["wall_distance", "wall_heading"]``);
        ``None`` gives it the whole ``y``.
      name: the law's key in the params (default its index in the sequence).
    """
    if not isinstance(controller, Controller):
        raise TypeError(f"law: expected a jaxctrl Controller, got {type(controller).__name__}")
    return Law(controller, name, trigger, until, inputs)


class SequenceState(NamedTuple):
    """Controller state of :func:`sequence`."""

    law: jnp.ndarray  # () int32 index of the active law
    laws: tuple  # each law's own state, in order
    switches: jnp.ndarray  # () int32 switches so far
    last_switch: jnp.ndarray  # () time of the last switch, s (-inf before the first)
    min_dwell: jnp.ndarray  # () shortest stay between two switches, s (inf until the second)
    t: jnp.ndarray  # () time of the next update, s


def _resolve(signal, outputs, where):
    """The output index that ``signal`` (a name, ``"y[i]"`` or an int) names."""
    if isinstance(signal, int) and not isinstance(signal, bool):
        idx = signal
    elif isinstance(signal, str):
        m = _INDEX.match(signal.strip())
        if m:
            idx = int(m.group(1))
        elif outputs is not None and signal in outputs:
            idx = outputs.index(signal)
        else:
            known = f"; outputs: {', '.join(outputs)}" if outputs else "; this plant names no outputs (write y[i])"
            raise ValueError(f"{where}: unknown output {signal!r}{_R.did_you_mean(signal, outputs or ())}{known}")
    else:
        raise ValueError(f"{where}: expected an output name or index, got {signal!r}")
    return idx


def _comparison(spec, outputs, where):
    """``(Comparison, value)`` from ``"name op value"`` or ``{signal, op, value}``."""
    if isinstance(spec, str):
        m = _COMPARISON.match(spec)
        if not m:
            raise ValueError(f"{where}: expected 'OUTPUT OP VALUE' with OP one of < <= > >=, got {spec!r}")
        signal, op, text = m.groups()
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{where}: expected a number after {op!r}, got {text!r} in {spec!r}") from None
    elif isinstance(spec, Mapping):
        extra = set(spec) - {"signal", "op", "value"}
        missing = [k for k in ("signal", "op", "value") if k not in spec]
        if extra or missing:
            what = f"unknown key {sorted(extra)[0]!r}" if extra else f"missing {missing[0]!r}"
            raise ValueError(f"{where}: a comparison table has keys signal, op, value; {what}")
        signal, op, value = spec["signal"], spec["op"], spec["value"]
        if op not in OPS:
            raise ValueError(f"{where}: op: expected one of {', '.join(OPS)}, got {op!r}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where}: value: expected a number, got {value!r}")
    else:
        raise ValueError(f"{where}: expected a comparison such as 'range_side < 1.0' or a table, got {spec!r}")
    _R.finite(where, "value", value, "a threshold")
    idx = _resolve(signal, outputs, where)
    return Comparison(idx, op, str(signal) if isinstance(signal, str) else f"y{idx}"), float(value)


def _condition(spec, outputs, where):
    """``(static form, threshold values or None)`` of a trigger / termination spec.

    The static form is ``None``, a callable or a tuple of :class:`Comparison`.
    """
    if spec is None or callable(spec):
        return spec, None
    if isinstance(spec, str):
        parts = [p for p in re.split(r"\s+and\s+", spec.strip())]
    elif isinstance(spec, Mapping):
        parts = [spec]
    elif isinstance(spec, list | tuple) and spec:
        parts = list(spec)
    else:
        raise ValueError(f"{where}: expected a condition ('range_side < 1.0'), a table or a list of them, got {spec!r}")
    comps, values = [], {}
    for part in parts:
        c, v = _comparison(part, outputs, where)
        key = re.sub(r"\W", "", c.key.replace("[", ""))  # y[3] -> y3
        n, base = 1, key
        while key in values:
            n += 1
            key = f"{base}_{n}"
        comps.append(c._replace(key=key))
        values[key] = _f(v)
    return tuple(comps), values


def _holds(form, values, y):
    """Whether a condition holds at ``y``: () bool."""
    if form is None:
        return None
    if callable(form):
        out = jnp.asarray(form(y))
        if out.size != 1 or out.dtype != jnp.bool_:
            raise ValueError(f"a condition callable must return one bool, got {out.dtype}{list(out.shape)}")
        return out.reshape(())
    held = [OPS[c.op](y[c.index], values[c.key]) for c in form]
    out = held[0]
    for h in held[1:]:
        out = out & h
    return out


def output_names(plant) -> tuple[str, ...] | None:
    """The names of a plant's outputs, if it gives them (``plant.observe.outputs``)."""
    names = getattr(getattr(plant, "observe", None), "outputs", None)
    return None if names is None else tuple(names)


def sequence(laws: Sequence[Law], *, outputs: Sequence[str] | None = None) -> Controller:
    """A hybrid controller: the laws in turn, each from its trigger to its termination.

    Args:
      laws: :class:`Law` items (:func:`law`), or bare controllers (no conditions).
      outputs: the plant's output names, for conditions and inputs that name outputs (pass
        ``output_names(plant)``); without it they are written ``y[i]``.

    Returns:
      A :class:`~jaxctrl.Controller` of kind ``"sequence"``; its state is a
      :class:`SequenceState`, its update gives the switch metrics to the rollout
      (:func:`sequence_metrics`). All laws must give commands of one shape.
    """
    if isinstance(laws, Law | Controller) or not isinstance(laws, Sequence) or not laws:
        raise ValueError(f"sequence: expected a non-empty list of laws, got {laws!r}")
    outputs = None if outputs is None else tuple(outputs)
    items = []
    names = []
    for i, item in enumerate(laws):
        if isinstance(item, Controller):
            item = Law(item)
        if not isinstance(item, Law):
            raise ValueError(f"laws[{i}]: expected a Law (jaxctrl.controllers.hybrid.law) or a Controller")
        name = str(i) if item.name is None else item.name
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_]+", name):
            raise ValueError(f"laws[{i}].name: expected letters, digits or _, got {name!r}")
        if name in names:
            raise ValueError(f"laws[{i}].name: {name!r} is given twice")
        names.append(name)
        where = f"laws[{i}]"
        trig = _condition(item.trigger, outputs, f"{where}.trigger")
        until = _condition(item.until, outputs, f"{where}.until")
        inputs = None
        if item.inputs is not None:
            if not isinstance(item.inputs, list | tuple) or not item.inputs:
                raise ValueError(f"{where}.inputs: expected a non-empty list of outputs, got {item.inputs!r}")
            inputs = tuple(_resolve(s, outputs, f"{where}.inputs") for s in item.inputs)
        items.append((item.controller, trig, until, inputs))
    n = len(items)
    params = {
        "laws": {nm: it[0].params for nm, it in zip(names, items, strict=True)},
        "trigger": {nm: it[1][1] for nm, it in zip(names, items, strict=True) if it[1][1] is not None},
        "until": {nm: it[2][1] for nm, it in zip(names, items, strict=True) if it[2][1] is not None},
    }

    used = [
        (f"laws[{k}].{what}", j)
        for k, (_, trig, until, inputs) in enumerate(items)
        for what, js in (
            ("trigger", [c.index for c in trig[0]] if isinstance(trig[0], tuple) else []),
            ("until", [c.index for c in until[0]] if isinstance(until[0], tuple) else []),
            ("inputs", list(inputs or ())),
        )
        for j in js
    ]

    def check(y):
        """Refuse an output index the plant does not have (JAX would clamp it silently)."""
        ny = y.shape[0] if y.ndim == 1 else None
        for where, j in used:
            if ny is None or j >= ny:
                raise ValueError(f"{where}: reads output y[{j}], but the plant's output has shape {tuple(y.shape)}")

    def view(k, y):
        inputs = items[k][3]
        return y if inputs is None else jnp.stack([y[j] for j in inputs])

    def holds(p, which, k, y):
        form = items[k][1 if which == "trigger" else 2][0]
        out = _holds(form, p[which].get(names[k]), y)
        return jnp.asarray(which == "trigger") if out is None else out

    def init(p, y0):
        check(y0)
        ok = jnp.stack([holds(p, "trigger", k, y0) for k in range(n)])
        first = jnp.where(jnp.any(ok), jnp.argmax(ok), 0).astype(jnp.int32)
        sub = tuple(items[k][0].init(p["laws"][names[k]], view(k, y0)) for k in range(n))
        z = jnp.zeros((), jnp.result_type(float))
        return SequenceState(first, sub, jnp.zeros((), jnp.int32), z - jnp.inf, z + jnp.inf, z)

    def update(p, s, ref, y, h):
        check(y)
        ended = jnp.stack([holds(p, "until", k, y) for k in range(n)])[s.law]
        ok = jnp.stack([holds(p, "trigger", k, y) for k in range(n)])
        # The laws after the active one, in cyclic order; the first whose trigger holds.
        order = (s.law + 1 + jnp.arange(n - 1)) % n
        cand = ok[order] if n > 1 else jnp.zeros((0,), bool)
        found = ended & jnp.any(cand) if n > 1 else jnp.zeros((), bool)
        nxt = jnp.where(found, order[jnp.argmax(cand)] if n > 1 else s.law, s.law).astype(jnp.int32)

        def branch(k):
            def run(sub):
                u, new = items[k][0].update(p["laws"][names[k]], sub[k], ref, view(k, y), h)
                return jnp.asarray(u, jnp.result_type(float)), sub[:k] + (new,) + sub[k + 1 :]

            return run

        u, sub = jax.lax.switch(nxt, [branch(k) for k in range(n)], s.laws)
        dwell = s.t - s.last_switch
        min_dwell = jnp.where(found & (s.switches > 0), jnp.minimum(s.min_dwell, dwell), s.min_dwell)
        return u, SequenceState(
            nxt,
            sub,
            s.switches + found.astype(jnp.int32),
            jnp.where(found, s.t, s.last_switch),
            min_dwell,
            s.t + h,
        )

    update.state_metrics = sequence_metrics
    update.laws = tuple(names)
    return Controller(init, update, params, "sequence")


def sequence_metrics(s: SequenceState) -> dict:
    """The switch metrics of a final :class:`SequenceState`.

    ``law_switches`` (int32), ``law_min_dwell`` (s; the shortest stay that began and ended
    with a switch, ``inf`` with fewer than two switches), ``law_switch_rate`` (switches per
    second of the time covered, 1/s) and ``law`` (the law active at the end).
    """
    return {
        "law_switches": s.switches,
        "law_min_dwell": s.min_dwell,
        "law_switch_rate": s.switches / jnp.where(s.t > 0, s.t, 1.0),
        "law": s.law,
    }


def law_trace(controller: Controller, params, reference, reference_params, y, h: float):
    """The active law at every controller update of a recorded run, replayed from its measurements.

    The sequence is deterministic given what it saw, so running its updates again over the
    measurements of a trajectory (``trajectory.y_meas`` at the controller ticks, every
    ``control_period / dt`` rows) gives the law behind each command, for plots and checks.
    The controller's params must be those of the run (no gain schedule).

    Args:
      controller: a :func:`sequence`.
      params: its params (``params["controller"]`` of the run).
      reference: the run's reference signal; ``reference_params`` its params.
      y: (n, ny) the measurements at the controller updates, the first one at ``t = 0``.
      h: the controller period, s.

    Returns:
      ``(law, state)``: (n,) int32 index of the law active over each period, and the
      :class:`SequenceState` after the last update.
    """
    y = jnp.asarray(y)

    def tick(s, k):
        ref = signals.sample(reference, reference_params, k * h)
        _, s = controller.update(params, s, ref, y[k], h)
        return s, s.law

    s0 = controller.init(params, y[0])
    final, laws = jax.lax.scan(tick, s0, jnp.arange(y.shape[0]))
    return laws, final


def turn(rate=None, *, radius=None, v0=1.0) -> Controller:
    """A constant command, the corner turn of a follower: ``u = rate``, or ``u = -v0 / radius``.

    With ``radius`` (m) the law turns right (clockwise) on a circle of that radius at speed
    ``v0`` (m/s), the turn of a robot that keeps the wall on its right; with ``rate`` it sends
    that turn rate (rad/s, or any constant command). Params: ``rate``, or ``radius`` and ``v0``.
    """
    if (rate is None) == (radius is None):
        raise _R.bad_field("turn", "rate", "give exactly one of rate (rad/s) or radius (m)")
    if rate is not None:
        _R.finite("turn", "rate", rate, "rad/s")
        params = {"rate": _f(rate)}
    else:
        _R.positive("turn", "radius", radius, "m")
        _R.finite("turn", "v0", v0, "the speed, m/s")
        params = {"radius": _f(radius), "v0": _f(v0)}

    def init(p, y0):
        return ()

    def update(p, s, ref, y, h):
        u = p["rate"] if "rate" in p else -p["v0"] / p["radius"]
        return jnp.reshape(u, (-1,)), s

    return Controller(init, update, params, "turn")


# Kinds a [[controller.laws]] table may name besides the registered controller kinds.
LAW_KINDS: dict[str, Callable] = {"turn": turn}
_LAW_KEYS = ("name", "trigger", "until", "inputs")
_CONTEXT = tuple(_R.CONTEXT)


def sequence_task(
    laws=None,
    *,
    where="task",
    plant=None,
    dt=None,
    control_period=None,
    sim=None,
    integrator=None,
    gradient=None,
    gradient_width=None,
    task_dir=None,
    saturation=None,
    dead_time=None,
    bumpless=None,
):
    """``kind = "sequence"``: ``[[controller.laws]]`` tables, each a controller kind's fields plus
    ``name``, ``trigger``, ``until`` and ``inputs``; a wall follower's or a turn's ``v0``
    defaults to a unicycle plant's speed."""
    label = "controller.laws"
    if not isinstance(laws, list) or not laws or not all(isinstance(t, dict) for t in laws):
        raise _R.ConfigError(f"{where}: {label}: expected an array of tables [[controller.laws]], got {laws!r}")
    ctx = dict(
        where=where,
        plant=plant,
        dt=dt,
        control_period=control_period,
        sim=sim,
        integrator=integrator,
        gradient=gradient,
        gradient_width=gradient_width,
        task_dir=task_dir,
        saturation=saturation,
        dead_time=dead_time,
        bumpless=bumpless,
    )
    ctx = {k: v for k, v in ctx.items() if v is not None or k in ("saturation",)}
    outputs = output_names(plant)
    speed = None
    if plant is not None and "v0" in plant.params and plant.kind in ("unicycle", "unicycle_box"):
        speed = float(jnp.asarray(plant.params["v0"]))
    built = []
    for i, tab in enumerate(laws):
        at = f"{label}[{i}]"
        conds = {k: tab[k] for k in _LAW_KEYS if k in tab}
        fields = {k: v for k, v in tab.items() if k not in _LAW_KEYS}
        kind = fields.get("kind")
        if not isinstance(kind, str):
            known = sorted({*_R.kinds("controller"), *LAW_KINDS} - {"sequence"})
            raise _R.ConfigError(f"{where}: {at}.kind: missing or not a name; expected one of {known}")
        if kind in ("wall_follower", "turn") and speed is not None and "v0" not in fields and "rate" not in fields:
            fields["v0"] = speed
        if kind in LAW_KINDS:
            entry = _R.Kind("controller", kind, LAW_KINDS[kind])
        else:
            entry = _R.lookup("controller", kind)
            if entry is None:
                known = sorted({*_R.kinds("controller"), *LAW_KINDS})
                hint = _R.did_you_mean(kind, known)
                raise _R.ConfigError(f"{where}: {at}.kind: unknown kind {kind!r}{hint}; expected one of {known}")
        try:
            ctrl = entry.build(fields, ctx, where=where, label=at)
        except _R.ConfigError as exc:  # already in the law's words: not relabelled as controller.FIELD
            raise _R.ConfigError(str(exc)) from None
        if not isinstance(ctrl, Controller):
            raise _R.ConfigError(f"{where}: {at}.kind: {kind!r} returned a {type(ctrl).__name__}, not a Controller")
        name = conds.get("name")
        if name is not None and not isinstance(name, str):
            raise _R.ConfigError(f"{where}: {at}.name: expected a string, got {name!r}")
        built.append(Law(ctrl, name, conds.get("trigger"), conds.get("until"), conds.get("inputs")))
    try:
        return sequence(built, outputs=outputs)
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        key = "controller." if msg.startswith("laws[") else "controller: "
        raise _R.ConfigError(f"{where}: {key}{msg.removeprefix('sequence: ')}") from None


_LAWS_DOC = (
    "[[controller.laws]]: each a controller kind's table (kind and its fields) plus name, trigger, until and inputs; "
    "switched by trigger / until conditions on named outputs"
)
_R.register_controller("sequence", sequence_task, {"laws": _R.Field(object, _LAWS_DOC, "", "required")})
