"""Arm rollout throughput: jaxctrl's ``mjx_arm`` loop against a bare ``lax.scan(mjx.step)`` and
C MuJoCo on every CPU core.

All three sides run the same joint PD law ``tau = clip(kp (q_d - q) - kd qd, torque limits)`` on the
same MJX model from the same initial state, ``steps`` physics steps, ``jax.vmap`` over
``batch`` gain sets (``kp`` scaled from 0.5x to 2x), and accumulate the ISE:

* **project**: ``jc.rollout`` of an ``mjx_arm`` plant with a ``joint_pid`` controller
  (``ki = 0``), ``record="metrics"``, only the ISE kept (``metrics=("ise",)``): the code path of a
  sweep, with ``prepare`` (params -> traced ``mjx.Model`` + derived constants), streaming
  metrics and the divergence guard;
* **bare**: ``mjx.put_model`` once, ``mjx.make_data``, and one ``lax.scan`` whose body sets
  ``ctrl`` and calls ``mjx.step``, carrying the whole ``mjx.Data``; nothing else;
* **C MuJoCo**: ``mujoco.rollout`` on ``os.cpu_count()`` threads, one ``MjModel`` per gain set
  in which each joint motor has become a position servo with that set's gains
  (:func:`servo_model`: ``force = clip(kp (ctrl - q) - kd qd)``, the force clamped to the
  motor's torque limits), and ``ctrl = q_d`` held for every step: the PD law evaluated by
  MuJoCo's actuator stage instead of by Python (:func:`c_mujoco_rollout`).

Throughput is closed-loop point-steps per second, ``batch * steps / run time`` (best of
``repeats`` runs after compilation, or after a warm-up run for C MuJoCo); compile time is
``lower + compile`` of the jitted batch, and C MuJoCo's ``setup_s`` is the building of its model
copies, data and buffers. The ISEs of the project and C MuJoCo are compared with the bare loop's
as a check that all three simulate the same loop (C MuJoCo always computes in float64).
"""

from __future__ import annotations

import os
import time

from jaxctrl.bench._timing import best_median, compiled, times

DESCRIPTION = (
    "Arm rollout throughput: jaxctrl's mjx_arm loop vs a bare lax.scan(mjx.step) and C MuJoCo's rollout, same PD law."
)
NO_FUSION = "--xla_disable_hlo_passes=fusion"  # --xla-no-fusion (before the first JAX computation)
DEFAULT = {"models": ("arm2", "panda"), "batch": 32768, "steps": 1000}
QUICK = {"models": ("arm2",), "batch": 32, "steps": 100}
STATE_BUFFER_BYTES = 2**28  # C MuJoCo's rollout output per call; longer rollouts run in chunks of steps
GAINS = {  # joint PD gains (N m/rad, N m s/rad) and set-point offsets from the start pose (rad)
    "arm1": ([20.0], [2.0], [0.3]),
    "arm2": ([150.0, 25.0], [15.0, 2.5], [0.3, -0.3]),
    "panda": (
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0],
        [0.3, 0.3, -0.3, 0.3, 0.3, -0.3, 0.3],
    ),
}


def check_models(models) -> None:
    """Raise ``ValueError`` naming any of ``models`` that is not a built-in arm of this benchmark."""
    unknown = [m for m in models if m not in GAINS]
    if unknown:
        raise ValueError(f"unknown arm(s) {unknown}; built-in: {sorted(GAINS)}")


def _timed(fn, arg, repeats):
    import jax

    c, compile_s, _ = compiled(fn, arg)
    out = jax.block_until_ready(c(arg))  # warm-up
    best, med = best_median(times(lambda: c(arg), repeats))
    return out, compile_s, best, med


def servo_template(mj_model):
    """A copy of ``mj_model`` with its joint motors made position servos of zero gain.

    The gains are set per gain set by :func:`servo_model`; this does the checks and the
    conversion that do not depend on them, once.

    Returns:
      ``(model, qadr, gear)``: the converted copy, each actuator's joint ``qpos`` address and its
      gear.
    """
    import copy

    import mujoco
    import numpy as np

    m = copy.copy(mj_model)  # MjModel's copy duplicates every array (mj_copyModel)
    qadr, gear = np.zeros(m.nu, int), np.ones(m.nu)
    for i in range(m.nu):
        if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ValueError(f"actuator {i} does not act on a joint")
        j = int(m.actuator_trnid[i, 0])
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"actuator {i} acts on joint {j}, which is not a hinge or slide joint")
        motor = (
            m.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_NONE
            and m.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED
            and m.actuator_gainprm[i, 0] == 1.0
            and m.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_NONE
        )
        if not motor:
            raise ValueError(f"actuator {i} is not a motor (fixed gain 1, no bias, no dynamics)")
        gear[i] = float(m.actuator_gear[i, 0])
        if gear[i] == 0.0 or np.any(m.actuator_gear[i, 1:] != 0.0):
            raise ValueError(f"actuator {i}: a joint transmission needs one non-zero gear, got {m.actuator_gear[i]}")
        qadr[i] = int(m.jnt_qposadr[j])
        lo, hi = -np.inf, np.inf
        if m.actuator_ctrllimited[i]:
            lo, hi = m.actuator_ctrlrange[i]
        if m.actuator_forcelimited[i]:
            lo, hi = max(lo, m.actuator_forcerange[i, 0]), min(hi, m.actuator_forcerange[i, 1])
        m.actuator_gainprm[i, :] = 0.0
        m.actuator_biastype[i] = mujoco.mjtBias.mjBIAS_AFFINE
        m.actuator_biasprm[i, :] = 0.0
        m.actuator_ctrllimited[i] = 0
        m.actuator_forcelimited[i] = int(np.isfinite(lo) or np.isfinite(hi))
        m.actuator_forcerange[i] = [lo, hi]
    return m, qadr, gear


def servo_model(mj_model, kp, kd, template=None):
    """A copy of ``mj_model`` whose joint motors are position servos with gains ``kp``, ``kd``.

    Actuator ``i`` on joint ``j`` (gear ``g``) becomes ``force = kp_j ctrl - (kp_j / g) length -
    (kd_j / g) velocity`` with MuJoCo's joint transmission (``length = g q_j``, ``velocity = g
    qd_j``), that is ``force = kp_j (ctrl - q_j) - kd_j qd_j``, clamped to the motor's control
    range (and its force range if it had one), applied as ``g force`` like the motor's ``ctrl``.
    With ``ctrl = q_d`` this is the benchmark's joint PD law ``clip(kp (q_d - q) - kd qd)``; the
    control limits are lifted so that ``ctrl = q_d`` reaches the servo unclipped.

    Args:
      mj_model: a compiled ``mujoco.MjModel`` whose actuators are motors (fixed gain 1, no
        bias, no activation dynamics) on hinge or slide joints; not modified.
      kp, kd: ``(nq,)`` joint gains, indexed like ``qpos``.
      template: :func:`servo_template` of ``mj_model``, to reuse over many gain sets.

    Returns:
      The new ``mujoco.MjModel`` (its own arrays).
    """
    import copy

    import numpy as np

    base, qadr, gear = template if template is not None else servo_template(mj_model)
    m = copy.copy(base)
    kp, kd = np.asarray(kp, float)[qadr], np.asarray(kd, float)[qadr]
    m.actuator_gainprm[:, 0] = kp
    m.actuator_biasprm[:, 1] = -kp / gear
    m.actuator_biasprm[:, 2] = -kd / gear
    return m


def c_mujoco_rollout(
    model, kp_sets, kd_sets, q_d, steps: int, threads: int | None = None, *, x0=None, repeats: int = 3
) -> dict:
    """The benchmark's PD loop in C MuJoCo: ``mujoco.rollout`` over one servo model per gain set.

    Each gain set gets its own :func:`servo_model`; every rollout starts from ``x0`` and holds
    ``ctrl = q_d`` for ``steps`` steps, on a persistent pool of ``threads`` threads (one
    ``MjData`` each). Rollouts longer than :data:`STATE_BUFFER_BYTES` of output run in chunks of
    steps, each chunk starting from the last state of the one before. A first run (untimed)
    gives the ISE; the time is the best of ``repeats`` further runs of the rollout calls alone.

    Args:
      model: a built-in model name, an MJCF path or a compiled ``mujoco.MjModel``.
      kp_sets, kd_sets: ``(batch, nq)`` joint gains, or ``(nq,)`` for every set.
      q_d: ``(nq,)`` set-point (rad).
      steps: physics steps per rollout.
      threads: the pool's threads (``None``: ``os.cpu_count()``).
      x0: ``(2 nq,)`` initial ``[qpos, qvel]`` (``None``: the model's first keyframe, ``"home"``
        in the built-ins, else ``qpos0``, at rest, where ``mjx_arm`` starts).
      repeats: timed runs after the first (the best is kept).

    Returns:
      ``{"ise": (batch,) dt sum_t |q_d - q_t|^2 over the states before each step (t = 0 ..
      steps - 1, as the MJX loops accumulate it), "run_s", "steps_per_s", "threads", "setup_s",
      "chunks"}``.
    """
    import mujoco
    import numpy as np
    from mujoco import rollout as mj_rollout

    if not isinstance(model, mujoco.MjModel):
        from jaxctrl.plants.mjx import load

        model = load(str(model))
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    nq = int(model.nq)
    q_d = np.asarray(q_d, float)
    kp_sets, kd_sets = np.atleast_2d(np.asarray(kp_sets, float)), np.atleast_2d(np.asarray(kd_sets, float))
    batch = max(kp_sets.shape[0], kd_sets.shape[0])
    kp_sets, kd_sets = np.broadcast_to(kp_sets, (batch, nq)), np.broadcast_to(kd_sets, (batch, nq))
    if x0 is None:
        qpos0 = np.array(model.key_qpos[0]) if model.nkey else np.array(model.qpos0)
        x0 = np.concatenate([qpos0, np.zeros(model.nv)])
    x0 = np.asarray(x0, float)
    threads = int(threads or os.cpu_count() or 1)
    dt = float(model.opt.timestep)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(model, full)
    qadr = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)  # qpos follows time in the state
    chunk = max(1, min(steps, STATE_BUFFER_BYTES // (8 * batch * nstate)))

    t0 = time.perf_counter()
    template = servo_template(model)
    models = [servo_model(model, kp_sets[b], kd_sets[b], template) for b in range(batch)]
    datas = [mujoco.MjData(model) for _ in range(threads)]
    d = datas[0]
    d.qpos[:], d.qvel[:] = x0[:nq], x0[nq:]
    init = np.empty(nstate)
    mujoco.mj_getState(model, d, init, full)
    init = np.ascontiguousarray(np.broadcast_to(init, (batch, nstate)))
    ctrl = np.empty(model.nu)
    for i in range(model.nu):
        ctrl[i] = q_d[model.jnt_qposadr[model.actuator_trnid[i, 0]]]
    control = np.tile(ctrl, batch * chunk)  # flat buffers: a chunk's arrays are their leading parts
    buf = np.empty(batch * chunk * nstate)
    pool = mj_rollout.Rollout(nthread=threads)
    setup_s = time.perf_counter() - t0

    def once(ise=None):
        start, done = init, 0
        while done < steps:
            n = min(chunk, steps - done)
            state = buf[: batch * n * nstate].reshape(batch, n, nstate)
            u = control[: batch * n * model.nu].reshape(batch, n, model.nu)
            pool.rollout(models, datas, start, u, skip_checks=True, nstep=n, state=state)
            if ise is not None:  # states after steps done+1 .. done+n; the last one is not summed
                q = state[:, : n - 1 if done + n == steps else n, qadr : qadr + nq]
                ise += dt * np.sum((q_d - q) ** 2, axis=(1, 2))
            start = np.ascontiguousarray(state[:, -1])
            done += n

    try:
        ise = np.full(batch, dt * float(np.sum((q_d - x0[:nq]) ** 2)))  # the state before the first step
        once(ise)
        best, med = best_median(times(once, repeats))
    finally:
        pool.close()
    return {
        "ise": ise,
        "run_s": best,
        "median_s": med,
        "steps_per_s": batch * steps / best,
        "threads": threads,
        "setup_s": setup_s,
        "chunks": -(-steps // chunk),
    }


def bench_model(
    model: str,
    batch: int,
    steps: int,
    repeats: int = 3,
    unroll: int = 1,
    *,
    c_mujoco: bool = True,
    threads: int | None = None,
) -> dict:
    """Project, bare and C MuJoCo throughput for one built-in arm model (see the module docstring).

    Args:
      model: a built-in arm model with gains in :data:`GAINS`.
      batch, steps: gain sets and physics steps per rollout.
      repeats: timed runs (the best is kept).
      unroll: ``lax.scan`` unroll of the two MJX sides.
      c_mujoco: also time C MuJoCo (:func:`c_mujoco_rollout`); ``False`` leaves out the
        ``c_mujoco`` and ``vs_c_mujoco`` keys.
      threads: C MuJoCo's threads (``None``: ``os.cpu_count()``).

    Returns:
      The model's row: ``project`` and ``bare`` timings, ``ratio`` (project / bare
      throughput), ``ise_max_rel_diff`` (project vs bare) and, with ``c_mujoco``, ``c_mujoco``
      (``run_s``, ``steps_per_s``, ``threads``, ``setup_s``, ``ise_max_rel_diff`` vs bare) and
      ``vs_c_mujoco`` (project / C MuJoCo throughput).
    """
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
        ise_p, comp_p, run_p, med_p = _timed(jax.vmap(project), scales, repeats)
        ise_b, comp_b, run_b, med_b = _timed(jax.vmap(bare), scales, repeats)
    ise_p, ise_b = np.asarray(ise_p), np.asarray(ise_b)

    def rel_diff(ise):
        return float(np.max(np.abs(ise - ise_b) / np.maximum(np.abs(ise_b), 1e-12)))

    work = batch * steps
    row = {
        "model": model,
        "nq": arm.nq,
        "batch": batch,
        "steps": steps,
        "dt": dt,
        "law": "joint PD (joint_pid, ki = 0)",
        "project": {"compile_s": comp_p, "run_s": run_p, "median_s": med_p, "steps_per_s": work / run_p},
        "bare": {"compile_s": comp_b, "run_s": run_b, "median_s": med_b, "steps_per_s": work / run_b},
        "ratio": run_b / run_p,
        "ise_max_rel_diff": rel_diff(ise_p),
    }
    if c_mujoco:
        kp_sets = kp0 * np.asarray(scales, float)[:, None]
        c = c_mujoco_rollout(arm.mj_model, kp_sets, kd0, q_d, steps, threads, x0=x0, repeats=repeats)
        row["c_mujoco"] = {
            "run_s": c["run_s"],
            "median_s": c["median_s"],
            "steps_per_s": c["steps_per_s"],
            "threads": c["threads"],
            "setup_s": c["setup_s"],
            "ise_max_rel_diff": rel_diff(c["ise"]),
        }
        row["vs_c_mujoco"] = c["run_s"] / run_p
    return row


def run(
    quick: bool = False,
    *,
    models=None,
    batch=None,
    steps=None,
    repeats: int = 3,
    unroll: int = 1,
    progress=None,
    c_mujoco: bool = True,
    threads: int | None = None,
) -> dict:
    """Run the arm benchmark; ``quick`` is a small CPU-sized case (a smoke test).

    Returns:
      ``{"device", "backend", "x64", "results": [bench_model(...) per model]}``; ``ratio`` is
      project throughput / bare throughput (the target is >= 0.8 on a GPU), ``vs_c_mujoco``
      project throughput / C MuJoCo throughput (``c_mujoco=False`` skips C MuJoCo; ``threads``
      is its thread count, ``None`` for ``os.cpu_count()``). ``progress`` is called with each
      model's result as it completes.
    """
    import jax

    from jaxctrl.bench import cpu_name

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
        results.append(
            bench_model(
                m, cfg["batch"], cfg["steps"], repeats=repeats, unroll=unroll, c_mujoco=c_mujoco, threads=threads
            )
        )
        if progress is not None:
            progress(results[-1])
    return {
        "benchmark": "arm rollout: jaxctrl mjx_arm loop vs bare lax.scan(mjx.step)"
        + (" and C MuJoCo (mujoco.rollout)" if c_mujoco else ""),
        "cpu": cpu_name(),
        "device": getattr(dev, "device_kind", str(dev)),
        "backend": jax.default_backend(),
        "n_devices": jax.device_count(),
        "x64": bool(jax.config.jax_enable_x64),
        "quick": bool(quick),
        "results": results,
    }


def format_table(out: dict) -> str:
    """A plain-text table of :func:`run`'s result (C MuJoCo's columns where it ran)."""
    lines = [f"{out['benchmark']}  [{out['device']}, {out['backend']}, x64={out['x64']}]"]
    with_c = any("c_mujoco" in r for r in out["results"])
    head = (
        f"{'model':<7}{'batch':>8}{'steps':>7}  {'project st/s':>13}{'bare st/s':>12}{'ratio':>7}"
        f"  {'compile p/b (s)':>16}  {'ise diff':>8}"
    )
    if with_c:
        head += f"  {'C MuJoCo st/s':>14}{'threads':>8}{'vs C':>7}{'C ise diff':>11}"
    lines.append(head)
    for r in out["results"]:
        p, b = r["project"], r["bare"]
        line = (
            f"{r['model']:<7}{r['batch']:>8}{r['steps']:>7}  {p['steps_per_s']:>13.3e}{b['steps_per_s']:>12.3e}"
            f"{r['ratio']:>7.2f}  {p['compile_s']:>7.1f} / {b['compile_s']:<6.1f}  {r['ise_max_rel_diff']:>8.1e}"
        )
        if "c_mujoco" in r:
            c = r["c_mujoco"]
            line += (
                f"  {c['steps_per_s']:>14.3e}{c['threads']:>8}{r['vs_c_mujoco']:>7.2f}{c['ise_max_rel_diff']:>11.1e}"
            )
        lines.append(line)
    if with_c and out.get("cpu"):
        lines.append(f"C MuJoCo on {out['cpu']}")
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
    ap.add_argument("--no-c-mujoco", action="store_true", help="skip the C MuJoCo (mujoco.rollout) side")
    ap.add_argument("--threads", type=int, help="C MuJoCo's threads (default: all CPU cores)")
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
        c = f", C MuJoCo {r['c_mujoco']['steps_per_s']:.3e} st/s" if "c_mujoco" in r else ""
        print(
            f"  {r['model']}: project {r['project']['steps_per_s']:.3e} st/s, bare {r['bare']['steps_per_s']:.3e} st/s"
            + c,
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
        c_mujoco=not args.no_c_mujoco,
        threads=args.threads,
    )
    print(format_table(out))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
