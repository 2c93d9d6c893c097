"""``jaxctrl tune TASK --out DIR``: gradient tuning of a task file's gains.

The ``[tune]`` table (schema in ``docs/tuning.md``) is read into a :class:`TuneSpec`, and
:func:`tune_task` runs :func:`jaxctrl.tuning.tune` on :func:`jaxctrl.tuning.rollout_loss`
built from the task: the command line is a thin adapter over the functional API. Outputs:
``DIR/tuned.json``, ``DIR/history.npz``, ``DIR/loss.png``, ``DIR/response.png`` and
``DIR/checkpoint.npz`` (resumed by a rerun).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxctrl.registry import ConfigError

RULE_INITS = ("zn", "simc", "amigo", "cohen_coon")
TUNE_KEYS = {
    "params": "dotted paths of the tuned parameters (required), e.g. ['controller.kp', 'controller.ki']",
    "loss": "table of weighted terms {term = weight} (default {ise = 1.0})",
    "steps": "optimiser iterations (default 200)",
    "optimizer": "optax optimizer name (default 'adam')",
    "learning_rate": "number, or a table {schedule = '<optax schedule>', ...its arguments} (default 0.05)",
    "bounds": 'table {path = [lo, hi]} (quote dotted keys: "controller.kp" = [0.1, 10])',
    "parameterization": "'auto' (log for positive gains), 'log', 'lin', or a table per path",
    "starts": "number of starting points (default 1)",
    "init": "how starts are spread: 'random', 'sobol', 'grid', or a rule 'zn', 'simc', 'amigo', 'cohen_coon'",
    "seed": "seed of random starts (default 0)",
    "scenarios": "[[tune.scenarios]] axes {path, values | lin / log with n}: the loss is robust over them",
    "reduce": "'mean', 'max' (smooth) or 'cvar' over scenarios (default 'mean')",
    "alpha": "cvar fraction of worst scenarios (default 0.2)",
    "temperature": "smooth-max temperature, relative (default 0.05)",
    "overshoot_max": "constraint: overshoot at most this, percent",
    "u_max": "constraint: |u| at most this",
    "ms_max": "constraint: sensitivity peak Ms at most this (> 1; PID-family loops with a linear model)",
    "penalty": "weight of the constraint penalties (default 100)",
    "smooth_width": "width of the smooth overshoot / settling / switch terms (default 0.01)",
    "clip": "global-norm gradient clip (default 1.0; false for none)",
    "normalize": "divide the loss by its value at the start (default true)",
    "mode": "'auto', 'reverse' or 'forward' differentiation (default 'auto')",
    "checkpoint_every": "iterations between checkpoints and progress updates (a divisor of steps; default ~10)",
    "x64": "run in float64 (default false)",
}
SCENARIO_KEYS = ("path", "values", "lin", "log", "n")


class TuneError(ConfigError):
    """A ``[tune]`` table is invalid; the message names the file and key (a
    :class:`jaxctrl.ConfigError`, a ``ValueError``)."""


def _err(where, key, msg):
    raise TuneError(f"{where}: {key}: {msg}")


def _num(v):
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _flatten(tab, prefix=""):
    """``{"controller": {"kp": x}}`` (TOML's reading of a bare dotted key) -> ``{"controller.kp": x}``."""
    out = {}
    for k, v in tab.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and "schedule" not in v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


@dataclass
class TuneSpec:
    """A validated ``[tune]`` table (paths are params-pytree paths)."""

    paths: list
    task_paths: list
    terms: dict
    steps: int = 200
    optimizer: str = "adam"
    learning_rate: object = 0.05
    lr_text: object = 0.05
    bounds: dict = field(default_factory=dict)
    parameterization: object = "auto"
    starts: int = 1
    init: str = "random"
    seed: int = 0
    scenarios: dict = field(default_factory=dict)
    reduce: str = "mean"
    alpha: float = 0.2
    temperature: float = 0.05
    overshoot_max: float | None = None
    u_max: float | None = None
    ms_max: float | None = None
    penalty: float = 100.0
    smooth_width: float = 0.01
    clip: float | None = 1.0
    normalize: bool = True
    mode: str = "auto"
    chunk: int | None = None
    x64: bool = False


def _get_leaf(params, path):
    node = params
    for k in path.split("."):
        node = node[k]
    return node


def _schedule(where, tab):
    import optax

    tab = dict(tab)
    name = tab.pop("schedule")
    fn = getattr(optax, name, None) if isinstance(name, str) else None
    if fn is None or not name.endswith("schedule"):
        known = [n for n in dir(optax) if n.endswith("_schedule") and not n.startswith("_")]
        _err(where, "tune.learning_rate.schedule", f"expected an optax schedule name, one of {', '.join(known)}")
    try:
        return fn(**tab)
    except TypeError as exc:
        _err(where, "tune.learning_rate", f"optax.{name}: {exc}")


def parse(task, table=None) -> TuneSpec:
    """Validate ``task.config["tune"]`` (or ``table``) against the task."""
    from jaxctrl.tuning.gradient import INITS, MODES, PARAMETERIZATIONS
    from jaxctrl.tuning.loss import REDUCTIONS, TERMS, did_you_mean

    where = str(task.path) if task.path else task.name
    tab = task.config.get("tune") if table is None else table
    if tab is None:
        _err(where, "[tune]", "missing section; add [tune] with params = [...] (see docs/tuning.md)")
    if not isinstance(tab, dict):
        _err(where, "tune", "expected a table [tune]")
    for k in tab:
        if k not in TUNE_KEYS:
            hint = did_you_mean(k, TUNE_KEYS)
            _err(where, f"tune.{k}", f"unknown key{hint}; allowed: {', '.join(TUNE_KEYS)}")
    tp = tab.get("params")
    if isinstance(tp, str):
        tp = [tp]
    if not isinstance(tp, list) or not tp or not all(isinstance(p, str) for p in tp):
        _err(where, "tune.params", f"expected a list of dotted paths like ['controller.kp'], got {tp!r}")
    if len(set(tp)) != len(tp):
        _err(where, "tune.params", f"each path once, got {tp}")
    from jaxctrl.tuning.loss import leaf_paths

    paths, leaves, groups = [], [], {}
    for p in tp:
        keys = task.param_path(p)
        node = task.get(task.params, p)
        base = ".".join(keys)
        # A group (a policy's weights, a nested dict) stands for every leaf below it.
        found = leaf_paths(task.params, base) if isinstance(node, dict) else [base]
        groups[p] = [(p + q[len(base) :], q) for q in found]
        for tq, q in groups[p]:
            leaf = np.asarray(_get_leaf(task.params, q))
            if not np.issubdtype(leaf.dtype, np.floating):
                _err(where, "tune.params", f"{tq} is an integer parameter; only real-valued ones can be tuned")
            leaves.append(tq)
            paths.append(q)
    if len(set(paths)) != len(paths):
        _err(where, "tune.params", f"each parameter once (a group names every leaf under it), got {tp}")
    task_to_param = dict(zip(leaves, paths, strict=True))
    group_of = {p: [q for _, q in g] for p, g in groups.items() if len(g) != 1 or g[0][0] != p}
    tp = leaves

    loss_tab = tab.get("loss", {"ise": 1.0})
    if not isinstance(loss_tab, dict) or not loss_tab:
        _err(where, "tune.loss", f"expected a table of weighted terms, e.g. iae = 1.0; terms: {', '.join(TERMS)}")
    terms = {}
    for k, w in _flatten(loss_tab).items():
        if not _num(w):
            _err(where, f"tune.loss.{k}", f"expected a finite number (the term's weight), got {w!r}")
        if "." in k:
            try:
                terms[".".join(task.param_path(k))] = float(w)
                task.get(task.params, k)
            except ValueError as exc:
                _err(where, f"tune.loss.{k}", str(exc))
        elif k not in TERMS:
            hint = did_you_mean(k, TERMS)
            _err(where, f"tune.loss.{k}", f"unknown term{hint}; terms: {', '.join(TERMS)} or a parameter path")
        else:
            terms[k] = float(w)

    def integer(key, default, lo=1):
        v = tab.get(key, default)
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            _err(where, f"tune.{key}", f"expected an integer >= {lo}, got {v!r}")
        return v

    def number(key, default, ok=lambda v: True, what="a number"):
        v = tab.get(key, default)
        if v is None:
            return None
        if not _num(v) or not ok(v):
            _err(where, f"tune.{key}", f"expected {what}, got {v!r}")
        return float(v)

    def choice(key, default, options):
        v = tab.get(key, default)
        if v not in options:
            _err(where, f"tune.{key}", f"expected one of {tuple(options)}, got {v!r}")
        return v

    steps = integer("steps", 200)
    optimizer = tab.get("optimizer", "adam")
    if not isinstance(optimizer, str):
        _err(where, "tune.optimizer", f"expected an optax optimizer name like 'adam', got {optimizer!r}")
    lr = tab.get("learning_rate", 0.05)
    if isinstance(lr, dict):
        if "schedule" not in lr:
            _err(where, "tune.learning_rate", "a table needs schedule = '<optax schedule name>' and its arguments")
        lr_fn = _schedule(where, lr)
    elif _num(lr) and lr > 0:
        lr_fn = float(lr)
    else:
        _err(where, "tune.learning_rate", f"expected a positive number or a schedule table, got {lr!r}")
    try:
        from jaxctrl.tuning.gradient import _optimizer

        _optimizer(optimizer, lr_fn)
    except (ValueError, TypeError) as exc:
        _err(where, "tune.optimizer", str(exc))

    bounds = {}
    btab = tab.get("bounds", {})
    if not isinstance(btab, dict):
        _err(where, "tune.bounds", "expected a table {path = [lo, hi]}")
    for k, v in _flatten(btab).items():
        if k not in task_to_param and k not in group_of:
            _err(where, f"tune.bounds.{k}", f"not a tuned parameter; tuned: {', '.join(tp)}")
        ok = isinstance(v, list) and len(v) == 2 and all(x is None or _num(x) or isinstance(x, list) for x in v)
        if not ok:
            _err(where, f"tune.bounds.{k}", f"expected [lo, hi] (numbers), got {v!r}")
        lo, hi = (np.asarray(x, float) for x in v)
        if np.any(lo >= hi):
            _err(where, f"tune.bounds.{k}", f"expected lo < hi, got {v!r}")
        for q in group_of.get(k, [task_to_param.get(k)]):
            bounds[q] = (lo, hi)

    param = tab.get("parameterization", "auto")
    if isinstance(param, dict):
        pp = {}
        for k, v in _flatten(param).items():
            if k not in task_to_param and k not in group_of:
                _err(where, f"tune.parameterization.{k}", f"not a tuned parameter; tuned: {', '.join(tp)}")
            if v not in PARAMETERIZATIONS:
                _err(where, f"tune.parameterization.{k}", f"expected one of {PARAMETERIZATIONS}, got {v!r}")
            for q in group_of.get(k, [task_to_param.get(k)]):
                pp[q] = v
        param = pp
    elif param not in PARAMETERIZATIONS:
        _err(where, "tune.parameterization", f"expected one of {PARAMETERIZATIONS} or a table per path, got {param!r}")

    starts = integer("starts", 1)
    init = choice("init", "random", INITS + RULE_INITS)
    seed = integer("seed", 0, lo=0)

    scen = {}
    stab = tab.get("scenarios", [])
    if isinstance(stab, dict):
        stab = [stab]
    if not isinstance(stab, list):
        _err(where, "tune.scenarios", "expected [[tune.scenarios]] tables with path and values")
    for i, s in enumerate(stab):
        key = f"tune.scenarios[{i}]"
        if not isinstance(s, dict):
            _err(where, key, "expected a table with path and values (or lin / log with n)")
        for k in s:
            if k not in SCENARIO_KEYS:
                _err(where, f"{key}.{k}", f"unknown key; allowed: {', '.join(SCENARIO_KEYS)}")
        path = s.get("path")
        if not isinstance(path, str):
            _err(where, f"{key}.path", f"expected a dotted path like 'plant.m', got {path!r}")
        try:
            keys = task.param_path(path)
            leaf = np.asarray(task.get(task.params, path))
        except ValueError as exc:
            _err(where, f"{key}.path", str(exc))
        given = [k for k in ("values", "lin", "log") if k in s]
        if len(given) != 1:
            _err(where, key, f"give exactly one of values = [...], lin = [lo, hi] or log = [lo, hi]; got {given}")
        if given[0] == "values":
            vals = s["values"]
            if not isinstance(vals, list) or not vals or not all(_num(v) for v in vals):
                _err(where, f"{key}.values", f"expected a non-empty list of finite numbers, got {vals!r}")
            if np.issubdtype(leaf.dtype, np.integer) and not all(isinstance(v, int) for v in vals):
                _err(where, f"{key}.values", f"{path} is an integer parameter (e.g. a seed); expected integers")
            arr = np.asarray(vals)
        else:
            rng, n = s[given[0]], s.get("n")
            if not isinstance(rng, list) or len(rng) != 2 or not all(_num(v) for v in rng):
                _err(where, f"{key}.{given[0]}", f"expected [lo, hi], got {rng!r}")
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                _err(where, f"{key}.n", f"expected a positive integer (points on [lo, hi]), got {n!r}")
            if given[0] == "log" and min(rng) <= 0:
                _err(where, f"{key}.log", f"a log range needs positive bounds, got {rng!r}")
            arr = np.linspace(*rng, n) if given[0] == "lin" else np.geomspace(*rng, n)
        pkey = ".".join(keys)
        if pkey in scen:
            _err(where, f"{key}.path", f"{path} appears twice")
        scen[pkey] = arr

    reduce = choice("reduce", "mean", REDUCTIONS)
    alpha = number("alpha", 0.2, lambda v: 0 < v <= 1, "a number in (0, 1]")
    temperature = number("temperature", 0.05, lambda v: v > 0, "a positive number")
    overshoot_max = number("overshoot_max", None, lambda v: v > 0, "a positive percentage")
    u_max = number("u_max", None, lambda v: v > 0, "a positive number")
    ms_max = number("ms_max", None, lambda v: v > 1, "a number > 1 (Ms >= 1 always)")
    penalty = number("penalty", 100.0, lambda v: v > 0, "a positive number")
    width = number("smooth_width", 0.01, lambda v: v > 0, "a positive number")
    clip = tab.get("clip", 1.0)
    if clip is False:
        clip = None
    elif not _num(clip) or clip <= 0:
        _err(where, "tune.clip", f"expected a positive number or false, got {clip!r}")
    normalize = tab.get("normalize", True)
    if not isinstance(normalize, bool):
        _err(where, "tune.normalize", f"expected true or false, got {normalize!r}")
    mode = choice("mode", "auto", MODES)
    chunk = tab.get("checkpoint_every")
    if chunk is not None:
        if not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1 or steps % chunk:
            _err(where, "tune.checkpoint_every", f"expected a positive divisor of steps = {steps}, got {chunk!r}")
    x64 = tab.get("x64", False)
    if not isinstance(x64, bool):
        _err(where, "tune.x64", f"expected true or false, got {x64!r}")
    return TuneSpec(
        paths=paths,
        task_paths=tp,
        terms=terms,
        steps=steps,
        optimizer=optimizer,
        learning_rate=lr_fn,
        lr_text=lr,
        bounds=bounds,
        parameterization=param,
        starts=starts,
        init=init,
        seed=seed,
        scenarios=scen,
        reduce=reduce,
        alpha=alpha,
        temperature=temperature,
        overshoot_max=overshoot_max,
        u_max=u_max,
        ms_max=ms_max,
        penalty=penalty,
        smooth_width=width,
        clip=None if clip is None else float(clip),
        normalize=normalize,
        mode=mode,
        chunk=chunk,
        x64=x64,
    )


def rule_gains(task, rule: str) -> dict:
    """Controller params ``{name: value}`` of a classical rule for the task's PID-family loop:
    ``zn`` from the simulated ultimate gain (closed-loop Ziegler-Nichols), ``simc``, ``amigo``
    and ``cohen_coon`` from a simulated open-loop step test."""
    from jaxctrl import tuning as T

    kind = task.system.controller.kind
    form = {"p": "P", "pi": "PI", "pid": "PID"}.get(kind)
    where = str(task.path) if task.path else task.name
    if form is None:
        _err(where, "tune.init", f"a rule start needs a P, PI or PID controller; the task's is {kind!r}")
    try:
        if rule == "zn":
            u = T.ultimate_simulation(
                task.system, task.params, task.reference, task.steps, task.dt, control_period=task.control_period
            )
            table = T.rules_closed(u.gain, u.period)["ziegler_nichols"]
        else:
            rc = T.step_test(task.system, task.params, task.steps, task.dt, control_period=task.control_period)
            table = T.rules_open(rc.process_gain, rc.dead_time, rc.time_constant)[rule]
    except ValueError as exc:
        _err(where, "tune.init", f"rule {rule!r} could not be applied: {exc}")
    if form not in table:
        _err(where, "tune.init", f"rule {rule!r} has no {form} setting (it gives {', '.join(table)})")
    g = table[form]
    standard = "K" in task.params["controller"]
    if standard:
        return {"K": g.K, "Ti": g.Ti, "Td": g.Td}
    return {"kp": g.kp, "ki": g.ki, "kd": g.kd}


def _start_values(task, spec: TuneSpec):
    """``(params0, starts)`` for :func:`jaxctrl.tuning.tune`."""
    from jaxctrl.tuning import initial_points
    from jaxctrl.tuning.loss import get_path, set_path

    params0 = task.params
    if spec.init in RULE_INITS:
        gains = rule_gains(task, spec.init)
        for p in spec.paths:
            sec, name = p.split(".", 1)
            if sec == "controller" and name in gains:
                params0 = set_path(params0, p, np.asarray(gains[name]))
        if spec.starts == 1:
            return params0, {p: np.asarray(get_path(params0, p))[None] for p in spec.paths}
        pts = initial_points(
            params0, spec.paths, spec.starts, method="random", bounds=spec.bounds, seed=spec.seed, spread=3.0
        )
        return params0, pts
    if spec.starts == 1:
        return params0, None
    try:
        return params0, initial_points(
            params0, spec.paths, spec.starts, method=spec.init, bounds=spec.bounds, seed=spec.seed
        )
    except ValueError as exc:
        where = str(task.path) if task.path else task.name
        _err(where, "tune.starts", str(exc))


def build_loss(task, spec: TuneSpec):
    """:func:`jaxctrl.tuning.rollout_loss` of the task under ``spec``."""
    from jaxctrl.tuning import rollout_loss

    return rollout_loss(
        task.system,
        task.reference,
        task.steps,
        task.dt,
        terms=spec.terms,
        scenarios=spec.scenarios or None,
        reduce=spec.reduce,
        alpha=spec.alpha,
        temperature=spec.temperature,
        control_period=task.control_period,
        overshoot_max=spec.overshoot_max,
        u_max=spec.u_max,
        ms_max=spec.ms_max,
        penalty=spec.penalty,
        smooth_width=spec.smooth_width,
        blowup=task.blowup,
        params=task.params,
    )


def tune_task(task, spec: TuneSpec | None = None, *, out=None, progress=False, force=False, steps=None, starts=None):
    """Tune a task: the ``[tune]`` table through :func:`jaxctrl.tuning.tune`.

    Returns ``(result, report)``: the :class:`jaxctrl.tuning.TuneResult` and the report dict
    written to ``out/tuned.json`` (when ``out`` is given, with the figures and checkpoint).
    """
    import dataclasses
    import time

    import jax

    from jaxctrl import tuning as T
    from jaxctrl._io import write_atomic
    from jaxctrl.cli import metrics_dict
    from jaxctrl.sweeps._summary import _device_info, _versions, jsonable

    spec = parse(task) if spec is None else spec
    if steps is not None or starts is not None:
        spec = dataclasses.replace(spec, steps=steps or spec.steps, starts=starts or spec.starts)
        if spec.chunk is not None and spec.steps % spec.chunk:
            spec = dataclasses.replace(spec, chunk=None)
    loss = build_loss(task, spec)
    params0, start_vals = _start_values(task, spec)
    ckpt = None
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        ckpt = out / "checkpoint.npz"
        if force and ckpt.exists():
            ckpt.unlink()
    key = json.dumps(task.config, sort_keys=True, default=str)
    t0 = time.perf_counter()
    try:
        res = T.tune(
            loss,
            params0,
            spec.paths,
            steps=spec.steps,
            optimizer=spec.optimizer,
            learning_rate=spec.learning_rate,
            bounds=spec.bounds,
            parameterization=spec.parameterization,
            starts=start_vals,
            clip=spec.clip,
            normalize=spec.normalize,
            mode=spec.mode,
            chunk=spec.chunk,
            checkpoint_path=ckpt,
            key=key,
            progress=progress,
        )
    except ValueError as exc:
        where = str(task.path) if task.path else task.name
        raise TuneError(f"{where}: [tune]: {exc}") from exc
    wall = time.perf_counter() - t0

    # One compiled evaluation (exact metrics at every step, trajectory, per-scenario losses)
    # serves every point the report shows.
    def evaluate_fn(p):
        value, aux = loss(p)
        return task.run(p, record="both"), aux["scenario_loss"], value

    evaluate = jax.jit(evaluate_fn)
    run0, scen0, loss0 = evaluate(params0)
    run1, scen1, _ = evaluate(res.params)
    runt, _, task_loss = (run0, scen0, loss0) if params0 is task.params else evaluate(task.params)
    before, after, start0 = (metrics_dict(r.metrics) for r in (runt, run1, run0))
    scen_before, scen_after = np.asarray(scen0).tolist(), np.asarray(scen1).tolist()
    horizon = task.steps * task.dt
    for m in (before, after, start0):  # RMS tracking error sqrt(ise / horizon), all channels together
        m["tracking_rmse"] = None if m.get("ise") is None else math.sqrt(max(m["ise"], 0.0) / horizon)
    b = res.best_start
    conv = _iterations_to_converge(res.history["loss"][b])

    def tolist(v):
        a = np.asarray(v, float)
        return a.item() if a.ndim == 0 else a.tolist()

    pairs = list(zip(spec.task_paths, spec.paths, strict=True))
    report = {
        "task": task.name,
        "best": {tp: tolist(res.best[p]) for tp, p in zip(spec.task_paths, spec.paths, strict=True)},
        "loss": res.loss,
        "initial_loss": res.initial_loss,
        "task_loss": _finite(task_loss),
        "improvement": (res.initial_loss - res.loss) / abs(res.initial_loss) if res.initial_loss else None,
        "iterations_to_converge": conv,
        "best_start": b,
        "history": {
            "loss": _finite_list(res.history["loss"][b]),
            "grad_norm": _finite_list(res.history["grad_norm"][b]),
            "accepted": res.history["accepted"][b].tolist(),
            "lr_scale": _finite_list(res.history["lr_scale"][b]),
        },
        "metrics_before": before,
        "metrics_after": after,
        "metrics_start": start0,
        "scenario_loss_before": scen_before,
        "scenario_loss_after": scen_after,
        "starts": [
            {
                "initial": {tp: tolist(res.starts["initial"][p][i]) for tp, p in pairs},
                "best": {tp: tolist(res.starts["best"][p][i]) for tp, p in pairs},
                "initial_loss": _finite(res.starts["initial_loss"][i]),
                "best_loss": _finite(res.starts["best_loss"][i]),
                "stable": bool(res.starts["stable"][i]),
            }
            for i in range(res.info["n_starts"])
        ],
        "settings": {
            "params": spec.task_paths,
            "loss": spec.terms,
            "steps": spec.steps,
            "starts": res.info["n_starts"],
            "init": spec.init,
            "optimizer": spec.optimizer,
            "learning_rate": spec.lr_text,
            "bounds": {k: [np.asarray(v[0]).tolist(), np.asarray(v[1]).tolist()] for k, v in spec.bounds.items()},
            "parameterization": res.info["parameterization"],
            "scenarios": {k: np.asarray(v).tolist() for k, v in spec.scenarios.items()},
            "n_scenarios": loss.n_scenarios,
            "reduce": spec.reduce,
            "constraints": {
                k: v
                for k, v in (("overshoot_max", spec.overshoot_max), ("u_max", spec.u_max), ("ms_max", spec.ms_max))
                if v is not None
            },
            "clip": spec.clip,
            "normalize": spec.normalize,
            "mode": res.info["mode"],
        },
        "run": {
            "wall_time_s": wall,
            "first_call_s": res.info["first_call_s"],
            "gradient_evaluations": res.info["gradient_evaluations"],
            "rollouts": res.info["gradient_evaluations"] * loss.n_scenarios,
            "rejected_steps": res.info["rejected"],
            "resumed_from": res.info["resumed_from"],
            "steps_per_rollout": task.steps,
            "dt": task.dt,
        },
        "versions": _versions(("jaxctrl", "jax", "jaxlib", "optax", "numpy", "scipy", "mujoco", "mujoco-mjx")),
        "device": {**_device_info(jax.local_devices()), "x64": bool(jax.config.jax_enable_x64)},
    }
    if ms := _ms_report(task, loss, params0, res.params, spec):
        report["ms"] = ms
    report = jsonable(report)  # plain JSON types; a non-finite loss (every start diverged) is null
    if out is not None:
        write_atomic(out / "tuned.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
        np.savez(out / "history.npz", **{k: np.asarray(v) for k, v in res.history.items()})
        from jaxctrl import plot

        plot.tuning_curves(res.history, best=b, title=f"{task.name}: loss per iteration", path=out / "loss.png")
        plot.response_comparison(
            run0.trajectory, run1.trajectory, labels=("before", "tuned"), title=task.name, path=out / "response.png"
        )
    return res, report


def _ms_report(task, loss, p0, p1, spec):
    if spec.ms_max is None:
        return None
    from jaxctrl import analysis as A

    out = {"ms_max": spec.ms_max}
    for name, p in (("before", p0), ("after", p1)):
        try:
            loop = A.loop_of(task.system, p, task.reference, t_ref=task.steps * task.dt)
            out[name] = float(A.margins(loop).ms)
        except (ValueError, AttributeError) as exc:
            out[name] = f"n/a: {exc}"
    return out


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _finite_list(a):
    return [_finite(x) for x in np.asarray(a, float)]


def _iterations_to_converge(losses, rtol=0.01):
    """First iteration whose loss is within ``rtol`` (relative) of the best of the run."""
    a = np.asarray(losses, float)
    ok = np.isfinite(a)
    if not ok.any():
        return None
    best = np.min(a[ok])
    tol = rtol * max(abs(best), 1e-300)
    idx = np.nonzero(ok & (a <= best + tol))[0]
    return int(idx[0]) if idx.size else None


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list) and np.size(v) > 8:  # a weight matrix: its shape and size, not every entry
        a = np.asarray(v, float)
        return f"<{'x'.join(map(str, a.shape))} array, max |.| {np.max(np.abs(a)):.3g}>"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return "n/a" if v is None else str(v)


def _g6(v):
    return "n/a (not finite)" if v is None else f"{v:.6g}"


def print_report(r: dict, out):
    lines = [
        f"task: {r['task']}  ({r['settings']['starts']} starts x {r['settings']['steps']} iterations, "
        f"{r['settings']['n_scenarios']} scenarios, {r['settings']['mode']} mode)"
    ]
    for k, v in r["best"].items():
        start = r["starts"][r["best_start"]]["initial"][k]
        lines.append(f"  {k:<24} {_fmt(start)} -> {_fmt(v)}")
    imp = r["improvement"]
    n_starts = r["settings"]["starts"]
    lines.append(
        f"loss {_g6(r['initial_loss'])} -> {_g6(r['loss'])}"
        + (f" ({100 * imp:.1f} % lower)" if imp is not None else "")
        + (f" from start {r['best_start']} of {n_starts}" if n_starts > 1 else "")
        + f", within 1 % of its best after {r['iterations_to_converge']} iterations; "
        f"{r['run']['rejected_steps']} steps rejected"
    )
    if n_starts > 1 and r["task_loss"] is not None:
        lines.append(f"loss at the task file's gains {r['task_loss']:.6g}")
    keys = [
        k
        for k in (
            "tracking_rmse",
            "iae",
            "ise",
            "overshoot",
            "settling_time",
            "rise_time",
            "steady_state_error",
            "stable",
            "classification",
        )
        if k in r["metrics_after"]
    ]
    lines.append(f"  {'exact metric':<20} {'task':>12} {'tuned':>12}")
    for k in keys:
        lines.append(f"  {k:<20} {_fmt(r['metrics_before'][k]):>12} {_fmt(r['metrics_after'][k]):>12}")
    if "ms" in r:
        lines.append(
            f"  {'Ms':<20} {_fmt(r['ms']['before']):>12} {_fmt(r['ms']['after']):>12}  (limit {r['ms']['ms_max']})"
        )
    run = r["run"]
    lines.append(
        f"wall {run['wall_time_s']:.2f} s (first call {_fmt(run['first_call_s'])} s), {run['rollouts']} rollouts; "
        f"device {r['device']['kind']}"
    )
    if out is not None:
        lines.append(f"wrote {out}/tuned.json, {out}/history.npz, {out}/loss.png, {out}/response.png")
    print("\n".join(lines))


def cmd_tune(args) -> int:
    from jaxctrl import tasks

    # TuneError / TaskError: one line and exit 2 in jaxctrl.cli.main.
    if not args.x64:  # [tune] x64 = true switches float64 on before anything is built
        cfg = tasks.apply_overrides(tasks.read_config(tasks.resolve(args.task)), args.set)
        if isinstance(cfg.get("tune"), dict) and cfg["tune"].get("x64") is True:
            import jax

            jax.config.update("jax_enable_x64", True)
    task = tasks.load(args.task, args.set)
    res, report = tune_task(
        task, out=args.out, progress=not args.no_progress, force=args.force, steps=args.steps, starts=args.starts
    )
    if args.json:
        from jaxctrl.cli import emit_json

        emit_json(args, report)
    if args.json != "-":
        print_report(report, args.out)
    return 0


def register(sub):
    from jaxctrl.cli import add_json_argument

    s = sub.add_parser("tune", help="gradient tuning of a task's gains: tuned.json + loss.png + response.png")
    s.add_argument("task", help="task file or built-in task name (with a [tune] table)")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory (a rerun resumes its checkpoint)")
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override a task field")
    s.add_argument("--steps", type=int, metavar="N", help="iterations (default the task's tune.steps)")
    s.add_argument("--starts", type=int, metavar="N", help="starting points (default the task's tune.starts)")
    s.add_argument("--force", action="store_true", help="start afresh, discarding DIR/checkpoint.npz")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_argument(s, "tuned.json (with versions and device)")
    s.set_defaults(fn=cmd_tune)
