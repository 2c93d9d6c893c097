"""Gradient tuning against Ziegler-Nichols, SIMC, AMIGO and a dense sweep, on one loss per loop.

Every gain set of a loop is scored by the same loss, the IAE of the loop's setpoint step over its
horizon (``jc.tuning.rollout_loss(..., terms={"iae": 1.0})``: a unit step for the SISO loops, the
task's step from hanging to raised for the arm), and by the exact step metrics of one more rollout
(every physics step). The rollouts each method needed are counted: the gradient's starts x
iterations x scenarios, the Ziegler-Nichols P sweep's own count, one simulated step test shared by
SIMC and AMIGO, and the grid size of the sweep.

    python scripts/compare_tuning.py [--quick] [--no-arm] [--loops NAME ...] [--json FILE] [--write-docs] [--x64]

``--quick`` shrinks everything (grids, iterations, starts, the arm's horizon); what is left is
mostly XLA compilation, about 100 s on a 2-core CPU, half of it the MJX arm's (``--no-arm``).
``--write-docs`` puts the table into docs/tuning.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxctrl as jc
from jaxctrl import tuning as T
from jaxctrl.bench import cpu_name
from jaxctrl.tuning.loss import set_path

DOCS = Path(__file__).resolve().parents[1] / "docs" / "tuning.md"
BEGIN, END = "<!-- comparison:begin -->", "<!-- comparison:end -->"
GAINS = ("kp", "ki", "kd")
METHODS = ("gradient", "Ziegler-Nichols", "SIMC", "AMIGO", "dense sweep")
ARM_BOX = (0.25, 32.0)  # common factors of the arm's per-joint gains, swept and tuned
ARM_NO_RULES = "n/a: MIMO arm (2 coupled joints, gravity, torque limits); the rules need a SISO loop"


class Loop(NamedTuple):
    """One benchmark loop and how its gains are tuned.

    ``params`` is the pytree the compared gains live in and ``paths`` their dotted paths in it
    (``controller.kp`` ...); ``lift(params)`` gives the closed loop's params (the identity for
    the SISO loops; for the arm, common factors times the task's per-joint gains).
    """

    name: str
    condition: str  # plant, controller, dt and horizon, for the docs
    system: jc.System
    params: dict
    paths: tuple
    lift: Callable
    reference: object
    steps: int
    dt: float
    control_period: float | None
    form: str  # "PI" or "PID": the rules' setting used
    zn_steps: int  # horizon of the Ziegler-Nichols P sweep (it must hold many periods)
    no_rules: str | None  # why the classical rules do not apply, or None
    box: dict | None  # fixed sweep / tuning box {path: (lo, hi)}; None: around the rule settings


def _identity(p):
    return p


def siso(name, condition, plant, form, horizon, dt, zn_horizon, control_period=None):
    ctrl = jc.controllers.pid(kp=1.0, ki=1.0, kd=0.1) if form == "PID" else jc.controllers.pi(kp=1.0, ki=1.0)
    system = jc.closed_loop(plant, ctrl)
    ref = jc.signals.step(1.0)
    paths = tuple(f"controller.{g}" for g in (GAINS if form == "PID" else GAINS[:2]))
    return Loop(
        name=name,
        condition=condition,
        system=system,
        params=jc.default_params(system, ref),
        paths=paths,
        lift=_identity,
        reference=ref,
        steps=round(horizon / dt),
        dt=dt,
        control_period=control_period,
        form=form,
        zn_steps=round(zn_horizon / dt),
        no_rules=None,
        box=None,
    )


def arm(horizon):
    """The MJX 2-link arm of tasks/arm2_pid.toml; its per-joint PID gains times common factors."""
    from jaxctrl import tasks

    task = tasks.load("arm2_pid", [f"sim.horizon={horizon}"])
    base = task.params
    f = jnp.result_type(float)

    def lift(q):
        c = {**base["controller"], **{g: base["controller"][g] * q["scale"][g] for g in GAINS}}
        return {**base, "controller": c}

    paths = tuple(f"scale.{g}" for g in GAINS)
    return Loop(
        name="arm",
        condition=f"MJX 2-link arm (tasks/arm2_pid.toml), joint PID x common factors, dt {task.dt:g} s, "
        f"horizon {horizon:g} s",
        system=task.system,
        params={"scale": {g: jnp.asarray(1.0, f) for g in GAINS}},
        paths=paths,
        lift=lift,
        reference=task.reference,
        steps=task.steps,
        dt=task.dt,
        control_period=task.control_period,
        form="PID",
        zn_steps=0,
        no_rules=ARM_NO_RULES,
        box=dict.fromkeys(paths, ARM_BOX),
    )


def loops(quick: bool, with_arm: bool, names=None) -> list[Loop]:
    """The benchmark loops (physics step 0.01 s, RK4; the arm: MJX at 1 ms)."""
    out = [
        siso(
            "second-order",
            "1/(s+1)^2, PID sampled every 0.1 s (zero-order hold; it alone gives the P loop a finite "
            "ultimate gain), dt 0.01 s, horizon 10 s",
            jc.plants.transfer_function([1.0], [1.0, 2.0, 1.0]),
            "PID",
            horizon=10.0,
            dt=0.01,
            zn_horizon=20.0,
            control_period=0.1,
        ),
        siso(
            "dead-time",
            "e^(-0.5 s)/(s+1), PI, dt 0.01 s, horizon 20 s",
            jc.plants.fopdt(gain=1.0, tau=1.0, delay=0.5, dt=0.01),
            "PI",
            horizon=20.0,
            dt=0.01,
            zn_horizon=20.0,
        ),
        siso(
            "non-minimum-phase",
            "(1-s)/(s+1)^3, PI, dt 0.01 s, horizon 40 s",
            jc.plants.transfer_function([-1.0, 1.0], [1.0, 3.0, 3.0, 1.0]),
            "PI",
            horizon=40.0,
            dt=0.01,
            zn_horizon=120.0,
        ),
    ]
    if with_arm:
        out.append(arm(0.5 if quick else 2.0))
    if names:
        unknown = set(names) - {lp.name for lp in out}
        if unknown:
            raise SystemExit(f"unknown loop(s) {sorted(unknown)}; loops: {', '.join(lp.name for lp in out)}")
        out = [lp for lp in out if lp.name in names]
    return out


# ------------------------------------------------------------------------------------------
# The methods. Each gives a point {path: value} in loop.params, or a reason it does not apply.


def with_point(loop: Loop, point: dict):
    q = loop.params
    for p in loop.paths:
        q = set_path(q, p, point[p])
    return q


def rule_points(loop: Loop, quick: bool) -> dict:
    """Ziegler-Nichols (closed loop, simulated P sweep), SIMC and AMIGO (simulated step test)."""
    if loop.no_rules:
        return {m: {"na": loop.no_rules} for m in ("Ziegler-Nichols", "SIMC", "AMIGO")}
    out = {}

    def point(g):
        return {p: getattr(g, p.split(".")[-1]) for p in loop.paths}

    t0 = time.perf_counter()
    try:
        u = T.ultimate_simulation(
            loop.system,
            loop.params,
            loop.reference,
            loop.zn_steps,
            loop.dt,
            control_period=loop.control_period,
            rtol=1e-2 if quick else 1e-3,
        )
        g = T.rules_closed(u.gain, u.period)["ziegler_nichols"][loop.form]
        out["Ziegler-Nichols"] = {
            "point": point(g),
            "rollouts": u.details["rollouts"],
            "ultimate_gain": u.gain,
            "ultimate_period": u.period,
            "experiment_horizon_s": loop.zn_steps * loop.dt,
        }
    except ValueError as exc:
        out["Ziegler-Nichols"] = {"na": f"n/a: {exc}"}
    out["Ziegler-Nichols"]["wall_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rc = T.step_test(loop.system, loop.params, loop.steps, loop.dt, control_period=loop.control_period)
    rules = T.rules_open(rc.process_gain, rc.dead_time, rc.time_constant)
    wall = time.perf_counter() - t0
    for name, key in (("SIMC", "simc"), ("AMIGO", "amigo")):
        out[name] = {
            "point": point(rules[key][loop.form]),
            "rollouts": 1,
            "reaction_curve": {"K": rc.process_gain, "L": rc.dead_time, "T": rc.time_constant},
            "wall_s": wall,
        }
    return out


def box_around(loop: Loop, rules: dict, factor: float = 3.0) -> dict:
    """The sweep's (and the gradient's) box: from a third of the smallest rule setting of each
    gain to three times the largest (or the loop's fixed box)."""
    if loop.box is not None:
        return loop.box
    pts = [r["point"] for r in rules.values() if "point" in r]
    return {p: (min(x[p] for x in pts) / factor, max(x[p] for x in pts) * factor) for p in loop.paths}


def dense_sweep(loss, loop: Loop, box: dict, n: int) -> dict:
    """Best stable point of an ``n``-per-axis log grid of the loss over ``box``: one vmapped jit."""
    t0 = time.perf_counter()
    axes = [np.geomspace(*box[p], n) for p in loop.paths]
    mesh = np.meshgrid(*axes, indexing="ij")
    f = jnp.result_type(float)
    grid = {p: jnp.asarray(m.ravel(), f) for p, m in zip(loop.paths, mesh, strict=True)}

    def at(point):
        value, aux = loss(with_point(loop, point))
        return value, aux["stable"]

    values, stable = jax.device_get(jax.jit(jax.vmap(at))(grid))
    i = int(np.argmin(np.where(stable & np.isfinite(values), values, np.inf)))
    return {
        "point": {p: float(grid[p][i]) for p in loop.paths},
        "rollouts": int(values.size),
        "grid": f"{n}^{len(loop.paths)} log-spaced",
        "loss": float(values[i]),
        "on_edge": [p for p, k in zip(loop.paths, np.unravel_index(i, mesh[0].shape), strict=True) if k in (0, n - 1)],
        "wall_s": time.perf_counter() - t0,
    }


def gradient(loss, loop: Loop, start: dict, box: dict, starts: int, iterations: int) -> dict:
    """``jc.tune`` from ``start`` (a rule setting) and ``starts - 1`` random points of ``box``."""
    res = jc.tune(
        loss,
        with_point(loop, start),
        list(loop.paths),
        steps=iterations,
        learning_rate=0.05,
        starts=starts,
        bounds=box,
        seed=0,
    )
    return {
        "point": {p: float(res.best[p]) for p in loop.paths},
        "rollouts": starts * iterations * getattr(loss, "n_scenarios", 1),
        "loss": res.loss,
        "initial_loss": res.initial_loss,
        "best_start": res.best_start,
        "start_losses": np.asarray(res.starts["best_loss"]).tolist(),
        "rejected_steps": res.info["rejected"],
        "mode": res.info["mode"],
        "starts": starts,
        "iterations": iterations,
        "nonfinite_losses": int(np.sum(~np.isfinite(res.history["loss"]))),
        "wall_s": res.info["wall_time_s"],
    }


def evaluate(loop: Loop, points: list[dict]) -> list[dict]:
    """Exact step metrics of each point (one vmapped rollout, every physics step sampled); the
    arm's overshoot and settling time are those of the worse joint, its IAE the sum of both."""
    f = jnp.result_type(float)

    def one(point):
        m = jc.rollout(
            loop.system,
            loop.lift(with_point(loop, point)),
            loop.reference,
            loop.steps,
            loop.dt,
            control_period=loop.control_period,
            metric_samples=loop.steps,
            metrics=("iae", "overshoot", "settling_time", "stable"),
        ).metrics
        return {
            "iae": jnp.sum(m["iae"]),
            "overshoot": jnp.max(m["overshoot"]),
            "settling_time": jnp.max(m["settling_time"]),
            "stable": jnp.all(m["stable"]),
        }

    batch = {p: jnp.asarray([pt[p] for pt in points], f) for p in loop.paths}
    out = jax.device_get(jax.jit(jax.vmap(one))(batch))
    return [{k: (bool(v[i]) if k == "stable" else float(v[i])) for k, v in out.items()} for i in range(len(points))]


def compare(loop: Loop, quick: bool) -> dict:
    """Every method on one loop: ``{method: {point | na, rollouts, metrics, ...}}``."""
    t0 = time.perf_counter()
    base = T.rollout_loss(
        loop.system,
        loop.reference,
        loop.steps,
        loop.dt,
        terms={"iae": 1.0},
        control_period=loop.control_period,
        params=loop.lift(loop.params),
    )
    if loop.lift is _identity:
        loss = base
    else:

        def loss(q):
            return base(loop.lift(q))

        loss.has_aux, loss.n_scenarios = True, base.n_scenarios

    rules = rule_points(loop, quick)
    box = box_around(loop, rules)
    n = {"PI": 16, "PID": 8}[loop.form] if quick else {"PI": 64, "PID": 24}[loop.form]
    if loop.name == "arm":
        n = 4 if quick else 12
    sweep = dense_sweep(loss, loop, box, n)
    start = rules["SIMC"]["point"] if "point" in rules["SIMC"] else {p: 1.0 for p in loop.paths}
    grad = gradient(loss, loop, start, box, starts=2 if quick else 4, iterations=30 if quick else 100)
    grad["start"] = "SIMC" if "point" in rules["SIMC"] else "task gains"
    out = {"gradient": grad, **rules, "dense sweep": sweep}
    names = [m for m in METHODS if "point" in out[m]]
    for m, metrics in zip(names, evaluate(loop, [out[m]["point"] for m in names]), strict=True):
        out[m]["metrics"] = metrics
        lifted = loop.lift(with_point(loop, out[m]["point"]))
        c = lifted["controller"]
        out[m]["gains"] = {g: np.asarray(c[g]).tolist() if g in c else None for g in GAINS}
    out["box"] = {p: list(b) for p, b in box.items()}
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------
# Output.


def _gain(v):
    if v is None:
        return "-"
    if isinstance(v, list):
        return "/".join(f"{x:.4g}" for x in v)
    return f"{v:.4g}"


def rows(results: dict) -> list[list[str]]:
    """Table rows: loop, method, kp, ki, kd, IAE, overshoot %, settling s, stable, rollouts."""
    out = []
    for loop, res in results.items():
        for m in METHODS:
            r = res[m]
            if "na" in r:
                out.append([loop, m, r["na"], "", "", "", "", "", "", ""])
                continue
            g, mt = r["gains"], r["metrics"]
            settle = mt["settling_time"]
            out.append(
                [
                    loop,
                    m,
                    *(_gain(g[k]) for k in GAINS),
                    f"{mt['iae']:.4f}",
                    f"{mt['overshoot']:.1f}",
                    f"{settle:.2f}" if math.isfinite(settle) else "not settled",
                    "yes" if mt["stable"] else "no",
                    f"{r['rollouts']:,}",
                ]
            )
    return out


HEAD = ["loop", "method", "kp", "ki", "kd", "IAE", "overshoot %", "settling s", "stable", "rollouts"]


def text_table(rs) -> str:
    """Aligned columns; an n/a row's reason runs on past them."""
    full = [HEAD] + [r for r in rs if not r[2].startswith("n/a")]
    w = [max(len(r[i]) for r in full) for i in range(len(HEAD))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip() for r in [HEAD, *rs]]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)


def machine() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else ``platform``) and JAX's device."""
    return f"{cpu_name()} (JAX {jax.__version__}, device {jax.devices()[0].device_kind})"


def conditions(results: dict, meta: dict) -> str:
    """The two sentences under the table."""
    loops_txt = "; ".join(f"{name}: {r['condition']}" for name, r in results.items())
    g = next(iter(results.values()))["gradient"]
    zn = ", ".join(
        f"{name} {r['Ziegler-Nichols']['experiment_horizon_s']:g} s"
        for name, r in results.items()
        if "point" in r["Ziegler-Nichols"]
    )
    fixed = f" (the arm: factors {ARM_BOX[0]:g} to {ARM_BOX[1]:g} of the task's gains)" if "arm" in results else ""
    return (
        ("Quick run (--quick: small grids, few iterations). " if meta["quick"] else "")
        + f"Every gain set is scored by one loss, the IAE of the loop's setpoint step over its horizon (a unit "
        f"step; the arm: the task's step from hanging to [0.3, 0.6] rad, IAE summed over both joints, overshoot "
        f"and settling of the worse joint), simulated in {meta['dtype']} with RK4 (the arm: MJX) on "
        f"{meta['machine']}, the whole run (compilation included) taking {meta['wall_s']:.0f} s: {loops_txt}. "
        f"Gradient: Adam (learning rate 0.05, {g['mode']} mode) from {g['starts']} starts (the SIMC setting, the "
        f"task's gains for the arm, and random points of the sweep's box) x {g['iterations']} iterations, kept in "
        f"that box; Ziegler-Nichols: closed loop, from a simulated P sweep (16 gains in one vmap, then bisection; "
        f"horizon {zn or 'n/a'}); SIMC "
        f"(tau_c = L) and AMIGO: from one simulated open-loop step test; dense sweep: the best stable point of a "
        f"log-spaced grid of the same loss over each gain from a third of the smallest rule setting to three "
        f"times the largest{fixed}; overshoot and settling (2 % band) "
        f"are exact at every physics step."
    )


def edges(results: dict) -> str:
    """A sentence naming the sweeps whose best point lies on the edge of the box, if any."""
    hit = []
    for name, r in results.items():
        if r["dense sweep"]["on_edge"]:
            hit.append(f"{name} ({', '.join(p.split('.')[-1] for p in r['dense sweep']['on_edge'])})")
    return f" The sweep's best lies on the edge of its box for: {'; '.join(hit)}." if hit else ""


def markdown(results: dict, meta: dict) -> str:
    rs = rows(results)
    lines = ["| " + " | ".join(HEAD) + " |", "|" + "|".join("---" for _ in HEAD) + "|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rs]
    return "\n".join(lines) + "\n\n" + conditions(results, meta) + edges(results)


def write_docs(text: str, path: Path = DOCS):
    doc = path.read_text()
    i, j = doc.index(BEGIN) + len(BEGIN), doc.index(END)
    path.write_text(doc[:i] + "\n" + text + "\n" + doc[j:])


def run(quick=False, with_arm=True, names=None) -> tuple[dict, dict]:
    """Compare every method on every loop; returns ``(results, meta)``."""
    t0 = time.perf_counter()
    results = {}
    for loop in loops(quick, with_arm, names):
        print(f"{loop.name}: {loop.condition} ...", file=sys.stderr, flush=True)
        results[loop.name] = {"condition": loop.condition, **compare(loop, quick)}
    meta = {
        "quick": quick,
        "dtype": "float64" if jax.config.jax_enable_x64 else "float32",
        "machine": machine(),
        "wall_s": time.perf_counter() - t0,
    }
    return results, meta


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small grids, few iterations, short arm horizon")
    ap.add_argument("--no-arm", action="store_true", help="leave out the MJX arm (slow to compile on CPUs)")
    ap.add_argument("--loops", nargs="+", metavar="NAME", help="only these loops (second-order, dead-time, ...)")
    ap.add_argument("--json", metavar="FILE", help="write every number to FILE")
    ap.add_argument("--write-docs", action="store_true", help=f"put the table between the markers in {DOCS.name}")
    ap.add_argument("--x64", action="store_true", help="simulate in float64")
    args = ap.parse_args(argv)
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    results, meta = run(args.quick, not args.no_arm, args.loops)
    print(text_table(rows(results)))
    print(f"\n{meta['dtype']}, {meta['machine']}; wall time {meta['wall_s']:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"meta": meta, "results": results}, indent=2, default=float))
    if args.write_docs:
        write_docs(markdown(results, meta))
        print(f"wrote the table into {DOCS}")
    return results, meta


if __name__ == "__main__":
    main()
