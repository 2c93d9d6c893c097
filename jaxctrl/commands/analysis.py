"""``jaxctrl analyze``, ``jaxctrl zn`` and ``jaxctrl portrait``: linear analysis, classical tuning
rules and phase portraits of a task (see docs/analysis.md)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

ANALYZE_KEYS = (
    "characteristic_polynomial",
    "poles",
    "stable",
    "routh",
    "damping_ratio",
    "natural_frequency",
    "classification",
    "gain_margin",
    "phase_margin",
    "phase_crossover_frequency",
    "gain_crossover_frequency",
    "ms",
)


def plain(obj):
    """JSON-ready copy: numpy scalars to Python, inf / nan to ``None``, tuples to lists."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [plain(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _err(msg):
    print(f"error: {msg}", file=sys.stderr)
    return 2


def _control_period(task):
    return task.control_period if task.control_period is not None else task.dt


# ------------------------------------------------------------------------------------------
# analyze


def cmd_analyze(args):
    from jaxctrl import analysis as A
    from jaxctrl import tasks

    task = tasks.load(args.task, args.set)
    horizon = task.steps * task.dt
    try:
        loop = A.loop_of(
            task.system,
            task.params,
            task.reference,
            t_ref=horizon,
            control_period=_control_period(task),
            sample_delay=args.sampled,
        )
        out = A.analyze_loop(loop, pade_order=args.pade)
    except ValueError as exc:
        return _err(f"{task.path or task.name}: {exc}")
    result = {"task": task.name, **{k: out[k] for k in ANALYZE_KEYS}, "model": out["model"]}
    if args.plot:
        from jaxctrl.plot import analysis as PA

        d = Path(args.plot)
        d.mkdir(parents=True, exist_ok=True)
        files = [
            PA.root_locus(loop, d / "root_locus.png", vary=args.locus_gain, title=task.name, pade_order=args.pade),
            PA.bode(loop, d / "bode.png", title=task.name),
            PA.nyquist(loop, d / "nyquist.png", title=task.name),
        ]
        result["plots"] = [str(f) for f in files]
    if args.json:
        from jaxctrl.cli import emit_json, provenance

        emit_json(args, plain({**result, **provenance()}))
        if args.json == "-":
            return 0
    print(_analysis_text(result))
    return 0


def _num(v, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "none" if v is None or math.isnan(v) else ("inf" if v > 0 else "-inf")
    return f"{v:.6g}{unit}"


def _poly_text(c):
    n = len(c) - 1
    terms = []
    for i, a in enumerate(c):
        k = n - i
        if a == 0:
            continue
        s = f"{a:.6g}" + ("" if k == 0 else (" s" if k == 1 else f" s^{k}"))
        terms.append(s)
    return " + ".join(terms).replace("+ -", "- ")


def _analysis_text(r):
    m = r["model"]
    lines = [f"task: {r['task']}", f"  characteristic polynomial  {_poly_text(r['characteristic_polynomial'])}"]
    lines.append(
        "  poles                      "
        + ", ".join(f"{re:.6g}{'+' if im >= 0 else '-'}{abs(im):.6g}j" if im else f"{re:.6g}" for re, im in r["poles"])
    )
    rh = r["routh"]
    lines.append(
        f"  stable                     {r['stable']}  (Routh-Hurwitz: {rh['verdict']}, "
        f"{rh['sign_changes']} sign change(s))"
    )
    for note in rh["special"]:
        lines.append(f"    routh: {note}")
    lines.append(f"  damping ratio              {_num(r['damping_ratio'])}")
    lines.append(f"  natural frequency          {_num(r['natural_frequency'], ' rad/s')}")
    lines.append(f"  classification             {r['classification']}")
    lines.append(
        f"  gain margin                {_num(r['gain_margin'])} (absolute) at "
        f"{_num(r['phase_crossover_frequency'], ' rad/s')}"
    )
    lines.append(
        f"  phase margin               {_num(r['phase_margin'], ' deg')} at "
        f"{_num(r['gain_crossover_frequency'], ' rad/s')}"
    )
    lines.append(f"  Ms                         {_num(r['ms'])} at {_num(m['ms_frequency'], ' rad/s')}")
    if m["delay"]:
        lines.append(f"  dead time                  {m['delay']:g} s ({m['delay_model']})")
    for note in m["notes"]:
        lines.append(f"  note: {note}")
    for f in r.get("plots", []):
        lines.append(f"  plot: {f}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# zn


def _rules_json(rules):
    return {name: {form: g._asdict() for form, g in forms.items()} for name, forms in rules.items()}


def _analytic_model(task, sampled=False):
    from jaxctrl import analysis as A

    r = A.reference_value(task.reference, task.params["reference"], task.steps * task.dt)
    model = A.plant_model(task.system.plant, task.params["plant"], r)
    if sampled:
        model = model._replace(delay=model.delay + 0.5 * _control_period(task))
    return model


def cmd_zn(args):
    from jaxctrl import tasks
    from jaxctrl import tuning as T

    task = tasks.load(args.task, args.set)
    steps, dt, cp = task.steps, task.dt, task.control_period
    try:
        model = _analytic_model(task, args.sampled)
        model_error = None
    except ValueError as exc:
        model, model_error = None, str(exc)
    result = {"task": task.name, "method": args.method}
    try:
        if args.method == "closed":
            analytic = None
            if model is not None:
                try:
                    analytic = T.ultimate_analytic(model)
                except ValueError as exc:
                    model_error = str(exc)
            rng = (
                tuple(args.gain_range)
                if args.gain_range
                else ((analytic.gain / 8, analytic.gain * 8) if analytic else (1e-3, 1e3))
            )
            u = T.ultimate_simulation(
                task.system,
                task.params,
                task.reference,
                steps,
                dt,
                control_period=cp,
                gain_range=rng,
                n_sweep=args.sweep,
                rtol=args.rtol,
            )
            result.update(
                ultimate_gain=u.gain, ultimate_period=u.period, rules=_rules_json(T.rules_closed(u.gain, u.period))
            )
            details = {"simulation": u.details}
            if analytic:
                details["analytic"] = {
                    "ultimate_gain": analytic.gain,
                    "ultimate_period": analytic.period,
                    "gain_relative_difference": u.gain / analytic.gain - 1.0,
                    "period_relative_difference": u.period / analytic.period - 1.0,
                    "model": "linear model"
                    + (", sample-and-hold as h/2 dead time" if args.sampled else ", controller sampling ignored"),
                }
            else:
                details["analytic"] = {"error": model_error}
                if model is not None:
                    details["warning"] = (
                        "the linear model has no finite ultimate gain: the simulated one comes from effects it "
                        "leaves out (sampling, non-linearity, limits); check the P-loop trajectories"
                    )
        elif args.method == "open":
            rc = T.step_test(task.system, task.params, steps, dt, step=args.step, control_period=cp)
            result.update(
                process_gain=rc.process_gain,
                dead_time=rc.dead_time,
                time_constant=rc.time_constant,
                rules=_open_rules(rc, args.tau_c),
            )
            details = {"simulation": rc.details}
            if model is not None and task.system.plant.linear is not None:
                try:
                    ra = T.step_test_analytic(model, steps * dt, step=args.step)
                    details["analytic"] = {
                        "process_gain": ra.process_gain,
                        "dead_time": ra.dead_time,
                        "time_constant": ra.time_constant,
                    }
                except ValueError as exc:
                    details["analytic"] = {"error": str(exc)}
        else:
            from jaxctrl import analysis as A

            setpoint = A.reference_value(task.reference, task.params["reference"], steps * dt)
            bias = args.relay_bias
            if bias is None:
                try:
                    bias = float(A.operating_point(task.system.plant, task.params["plant"], setpoint)[1][0])
                except ValueError:
                    bias = 0.0
            u = T.relay_test(
                task.system,
                task.params,
                steps,
                dt,
                amplitude=args.relay_amplitude,
                hysteresis=args.hysteresis,
                setpoint=setpoint,
                bias=bias,
                control_period=cp,
            )
            result.update(
                ultimate_gain=u.gain, ultimate_period=u.period, rules=_rules_json(T.rules_closed(u.gain, u.period))
            )
            details = {"relay": u.details}
            if model is not None:
                try:
                    a = T.ultimate_analytic(model)
                    details["analytic"] = {
                        "ultimate_gain": a.gain,
                        "ultimate_period": a.period,
                        "gain_relative_difference": u.gain / a.gain - 1.0,
                        "period_relative_difference": u.period / a.period - 1.0,
                        "harmonic_ratio": T.describing_function_error(model, 2 * math.pi / u.period),
                    }
                except ValueError as exc:
                    details["analytic"] = {"error": str(exc)}
    except ValueError as exc:
        return _err(f"{task.path or task.name}: {exc}")
    result["details"] = details
    if args.json:
        from jaxctrl.cli import emit_json, provenance

        emit_json(args, plain({**result, **provenance()}))
        if args.json == "-":
            return 0
    print(_zn_text(result))
    return 0


def _open_rules(rc, tau_c):
    from jaxctrl import tuning as T

    if rc.dead_time <= 1e-6 * abs(rc.time_constant):
        raise ValueError(
            f"step test: apparent dead time {rc.dead_time:.3g} s is ~0; reaction-curve rules divide by it "
            "(unbounded gains). Use --method closed or relay, or a plant with dead time / higher order"
        )
    return _rules_json(T.rules_open(rc.process_gain, rc.dead_time, rc.time_constant, tau_c))


def _zn_text(r):
    lines = [f"task: {r['task']}  (method: {r['method']})"]
    for k in ("ultimate_gain", "ultimate_period", "process_gain", "dead_time", "time_constant"):
        if k in r:
            lines.append(f"  {k:<16} {_num(r[k])}")
    if "warning" in r["details"]:
        lines.append(f"  warning: {r['details']['warning']}")
    an = r["details"].get("analytic", {})
    if "error" in an:
        lines.append(f"  analytic: {an['error']}")
    elif an:
        lines.append("  analytic: " + ", ".join(f"{k} {_num(v)}" for k, v in an.items() if isinstance(v, float)))
    lines.append(f"  {'rule':<16} {'form':<4} {'kp':>11} {'ki':>11} {'kd':>11}   {'K':>10} {'Ti':>10} {'Td':>10}")
    for name, forms in r["rules"].items():
        for form, g in forms.items():
            lines.append(
                f"  {name:<16} {form:<4} {g['kp']:>11.5g} {g['ki']:>11.5g} {g['kd']:>11.5g}   "
                f"{g['K']:>10.5g} {_num(g['Ti']):>10} {g['Td']:>10.5g}"
            )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# portrait


def cmd_portrait(args):
    from jaxctrl.plot import analysis as PA

    if args.gallery:
        fn = {"spring": PA.spring_gallery, "pendulum": PA.pendulum_gallery}[args.gallery]
        print(f"plot: {fn(args.out)}")
        return 0
    if not args.task:
        return _err("portrait needs a TASK (or --gallery spring|pendulum)")
    from jaxctrl import tasks

    task = tasks.load(args.task, args.set)
    horizon = args.horizon or task.steps * task.dt
    try:
        PA.task_portrait(
            task.system,
            task.params,
            task.reference,
            t_ref=task.steps * task.dt,
            horizon=horizon,
            path=args.out,
            open_loop=args.open_loop,
            xlim=args.xlim,
            ylim=args.ylim,
            title=task.name,
        )
    except ValueError as exc:
        return _err(f"{task.path or task.name}: {exc}")
    print(f"plot: {args.out}")
    return 0


def register(sub):
    from jaxctrl.cli import add_json_argument

    a = sub.add_parser("analyze", help="linear analysis of the closed loop: poles, Routh, damping, margins")
    a.add_argument("task", help="task file or built-in task name")
    a.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    add_json_argument(a, "the analysis, versions and device")
    a.add_argument("--plot", metavar="DIR", help="write root_locus.png, bode.png, nyquist.png into DIR")
    a.add_argument("--pade", type=int, default=4, metavar="N", help="Pade order for poles with dead time (default 4)")
    a.add_argument(
        "--sampled", action="store_true", help="model the controller's sample-and-hold as half a period of dead time"
    )
    a.add_argument(
        "--locus-gain",
        default="loop",
        choices=("loop", "kp", "ki", "kd"),
        help="gain varied in the root locus (default: the whole controller)",
    )
    a.set_defaults(fn=cmd_analyze)

    z = sub.add_parser("zn", help="Ziegler-Nichols and other classical tuning rules (by simulation)")
    z.add_argument("task", help="task file or built-in task name")
    z.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    z.add_argument(
        "--method",
        default="closed",
        choices=("closed", "open", "relay"),
        help="closed: ultimate gain by P sweep; open: reaction curve; relay: relay experiment",
    )
    add_json_argument(z, "the rules, versions and device")
    z.add_argument(
        "--sampled",
        action="store_true",
        help="analytic comparison: model the controller's sample-and-hold as h/2 dead time",
    )
    z.add_argument("--gain-range", type=float, nargs=2, metavar=("LO", "HI"), help="kp range of the P sweep")
    z.add_argument("--sweep", type=int, default=16, help="gains in the vmapped P sweep (default 16)")
    z.add_argument("--rtol", type=float, default=1e-3, help="bisection tolerance on Ku (default 1e-3)")
    z.add_argument("--step", type=float, default=1.0, help="input step of the open-loop test (default 1)")
    z.add_argument("--tau-c", type=float, default=None, help="SIMC closed-loop time constant (default: dead time)")
    z.add_argument("--relay-amplitude", type=float, default=1.0, help="relay output amplitude d (default 1)")
    z.add_argument("--hysteresis", type=float, default=0.0, help="relay hysteresis half-width (default 0)")
    z.add_argument(
        "--relay-bias",
        type=float,
        default=None,
        help="relay centre input (default: the input holding y at the setpoint, else 0)",
    )
    z.set_defaults(fn=cmd_zn)

    p = sub.add_parser("portrait", help="phase portrait of a two-state plant (vector field and trajectories)")
    p.add_argument("task", nargs="?", help="task file or built-in task name")
    p.add_argument("--out", required=True, metavar="FILE", help="PNG to write")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    p.add_argument("--open-loop", action="store_true", help="draw the plant alone (u = 0)")
    p.add_argument("--horizon", type=float, default=None, help="trajectory length, s (default: the task's)")
    p.add_argument("--xlim", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    p.add_argument("--ylim", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    p.add_argument(
        "--gallery",
        choices=("spring", "pendulum"),
        help="the lecture's portraits instead of a task: damped spring cases or the pendulum",
    )
    p.set_defaults(fn=cmd_portrait)
