"""Arm rollout throughput: jaxctrl's ``mjx_arm`` loop against a bare ``lax.scan(mjx.step)``.

Both sides run the same joint PD law ``tau = clip(kp (q_d - q) - kd qd, torque limits)`` on the
same MJX model from the same initial state, ``steps`` physics steps, ``jax.vmap`` over
``batch`` gain sets (``kp`` scaled from 0.5x to 2x), and accumulate the ISE:

* **project**: ``jc.rollout`` of an ``mjx_arm`` plant with a ``joint_pid`` controller
  (``ki = 0``), ``record="metrics"``, only the ISE kept (``metrics=("ise",)``): the code path of a
  sweep, with ``prepare`` (params -> traced ``mjx.Model`` + derived constants), streaming
  metrics and the divergence guard;
* **bare**: ``mjx.put_model`` once, ``mjx.make_data``, and one ``lax.scan`` whose body sets
  ``ctrl`` and calls ``mjx.step``, carrying the whole ``mjx.Data``; nothing else.

Throughput is closed-loop point-steps per second, ``batch * steps / run time`` (best of
``repeats`` runs after compilation); compile time is ``lower + compile`` of the jitted batch.
The ISEs of the two sides are compared as a check that they simulate the same loop.
"""

from __future__ import annotations

import os
import time

DESCRIPTION = "Arm rollout throughput: jaxctrl's mjx_arm loop vs a bare lax.scan(mjx.step), same PD law."
NO_FUSION = "--xla_disable_hlo_passes=fusion"  # --xla-no-fusion (before the first JAX computation)
DEFAULT = {"models": ("arm2", "panda"), "batch": 32768, "steps": 1000}
QUICK = {"models": ("arm2",), "batch": 32, "steps": 100}
GAINS = {  # joint PD gains (N m/rad, N m s/rad) and set-point offsets from the start pose (rad)
    "arm1": ([20.0], [2.0], [0.3]),
    "arm2": ([150.0, 25.0], [15.0, 2.5], [0.3, -0.3]),
    "panda": (
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0],
        [0.3, 0.3, -0.3, 0.3, 0.3, -0.3, 0.3],
    ),
}


def _timed(fn, arg, repeats):
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(arg).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(arg))  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(arg))
        best = min(best, time.perf_counter() - t0)
    return out, compile_s, best


def bench_model(model: str, batch: int, steps: int, repeats: int = 3, unroll: int = 1) -> dict:
    """Project vs bare throughput for one built-in arm model (see the module docstring)."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx

    import jaxctrl as jc
    from jaxctrl.controllers.model_based import joint_pid
    from jaxctrl.plants.mjx import arm_of, mjx_arm

    kp0, kd0, offset = (np.asarray(v) for v in GAINS[model])
    plant = mjx_arm(model)
    arm = arm_of(plant)
    dt = arm.timestep
    x0 = np.asarray(plant.params["x0"])
    q_d = x0[: arm.nq] + offset
    ctrl = joint_pid(plant, kp=kp0, ki=0.0, kd=kd0)
    ref = jc.signals.constant(q_d.tolist())
    system = jc.closed_loop(plant, ctrl)
    params = jc.default_params(system, ref)
    scales = jnp.linspace(0.5, 2.0, batch, dtype=jnp.result_type(float))

    def project(s):
        p = {**params, "controller": {**params["controller"], "kp": params["controller"]["kp"] * s}}
        res = jc.rollout(system, p, ref, steps, dt, record="metrics", metrics=("ise",), unroll=unroll)
        return res.metrics["ise"]

    mx = mjx.put_model(arm.mj_model)
    d0 = mjx.make_data(mx).replace(qpos=jnp.asarray(x0[: arm.nq]), qvel=jnp.asarray(x0[arm.nq :]))
    lo, hi = jnp.asarray(arm.ctrlrange[:, 0]), jnp.asarray(arm.ctrlrange[:, 1])
    qd_ = jnp.asarray(q_d)
    kp_, kd_ = jnp.asarray(kp0), jnp.asarray(kd0)

    def bare(s):
        def body(carry, _):
            d, ise = carry
            e = qd_ - d.qpos
            u = jnp.clip(kp_ * s * e - kd_ * d.qvel, lo, hi)
            d = mjx.step(mx, d.replace(ctrl=u))
            return (d, ise + dt * jnp.sum(e * e)), None

        (_, ise), _ = jax.lax.scan(body, (d0, jnp.zeros((), d0.qpos.dtype)), None, length=steps, unroll=unroll)
        return ise

    with jax.numpy_rank_promotion("allow"):
        ise_p, comp_p, run_p = _timed(jax.vmap(project), scales, repeats)
        ise_b, comp_b, run_b = _timed(jax.vmap(bare), scales, repeats)
    ise_p, ise_b = np.asarray(ise_p), np.asarray(ise_b)
    rel = float(np.max(np.abs(ise_p - ise_b) / np.maximum(np.abs(ise_b), 1e-12)))
    work = batch * steps
    return {
        "model": model,
        "nq": arm.nq,
        "batch": batch,
        "steps": steps,
        "dt": dt,
        "law": "joint PD (joint_pid, ki = 0)",
        "project": {"compile_s": comp_p, "run_s": run_p, "steps_per_s": work / run_p},
        "bare": {"compile_s": comp_b, "run_s": run_b, "steps_per_s": work / run_b},
        "ratio": run_b / run_p,
        "ise_max_rel_diff": rel,
    }


def run(
    quick: bool = False, *, models=None, batch=None, steps=None, repeats: int = 3, unroll: int = 1, progress=None
) -> dict:
    """Run the arm benchmark; ``quick`` is a small CPU-sized case (a smoke test).

    Returns:
      ``{"device", "backend", "x64", "results": [bench_model(...) per model]}``; ``ratio`` is
      project throughput / bare throughput (the target is >= 0.8 on a GPU). ``progress`` is
      called with each model's result as it completes.
    """
    import jax

    cfg = dict(QUICK if quick else DEFAULT)
    if models is not None:
        cfg["models"] = tuple(models)
    if batch is not None:
        cfg["batch"] = int(batch)
    if steps is not None:
        cfg["steps"] = int(steps)
    dev = jax.devices()[0]
    results = []
    for m in cfg["models"]:
        results.append(bench_model(m, cfg["batch"], cfg["steps"], repeats=repeats, unroll=unroll))
        if progress is not None:
            progress(results[-1])
    return {
        "benchmark": "arm rollout: jaxctrl mjx_arm loop vs bare lax.scan(mjx.step)",
        "device": getattr(dev, "device_kind", str(dev)),
        "backend": jax.default_backend(),
        "n_devices": jax.device_count(),
        "x64": bool(jax.config.jax_enable_x64),
        "quick": bool(quick),
        "results": results,
    }


def format_table(out: dict) -> str:
    """A plain-text table of :func:`run`'s result."""
    lines = [f"{out['benchmark']}  [{out['device']}, {out['backend']}, x64={out['x64']}]"]
    head = (
        f"{'model':<7}{'batch':>8}{'steps':>7}  {'project st/s':>13}{'bare st/s':>12}{'ratio':>7}"
        f"  {'compile p/b (s)':>16}  ise diff"
    )
    lines.append(head)
    for r in out["results"]:
        p, b = r["project"], r["bare"]
        lines.append(
            f"{r['model']:<7}{r['batch']:>8}{r['steps']:>7}  {p['steps_per_s']:>13.3e}{b['steps_per_s']:>12.3e}"
            f"{r['ratio']:>7.2f}  {p['compile_s']:>7.1f} / {b['compile_s']:<6.1f}  {r['ise_max_rel_diff']:.1e}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python scripts/bench_arm.py [--quick] [--models ...] [--batch N] ... [--json FILE]``."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=DESCRIPTION)
    ap.add_argument("--quick", action="store_true", help="small CPU-sized run")
    ap.add_argument("--models", nargs="+", help="built-in arm models (default: arm2 panda)")
    ap.add_argument("--batch", type=int, help="gain sets per vmapped rollout")
    ap.add_argument("--steps", type=int, help="physics steps per rollout")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after compilation (best is kept)")
    ap.add_argument("--unroll", type=int, default=1, help="lax.scan unroll on both sides")
    ap.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    ap.add_argument(
        "--xla-no-fusion",
        action="store_true",
        help="CPU only: disable XLA fusion (XLA CPU's fusion recomputes deep kinematic chains; see docs/arms.md)",
    )
    args = ap.parse_args(argv)
    if args.xla_no_fusion and NO_FUSION not in os.environ.get("XLA_FLAGS", ""):
        # XLA reads its flags when JAX starts its backends (the first computation, not the import).
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + NO_FUSION).strip()

    def progress(r):
        print(
            f"  {r['model']}: project {r['project']['steps_per_s']:.3e} st/s, bare {r['bare']['steps_per_s']:.3e} st/s",
            flush=True,
        )

    out = run(
        args.quick,
        models=args.models,
        batch=args.batch,
        steps=args.steps,
        repeats=args.repeats,
        unroll=args.unroll,
        progress=progress,
    )
    print(format_table(out))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
