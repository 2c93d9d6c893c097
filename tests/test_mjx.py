"""MJX arm plants and model-based controllers against C MuJoCo, in float64.

References and tolerances:
* rollouts vs ``mujoco.mj_step`` in a plain Python loop driven by the same (jitted) controller:
  1e-9 rad over 1 s (MJX and C agree to ~1e-15 in float64; the margin covers summation order);
* M(q), bias forces, gravity and site Jacobians vs ``mj_fullM`` / ``qfrc_bias`` /
  ``mj_jacSite``: 1e-9;
* payload / physical params applied by ``prepare`` vs models recompiled (``MjSpec``) or edited +
  ``mj_setConst`` by C MuJoCo: derived constants 1e-10 relative, rollouts 1e-9;
* the PD steady state vs the root of ``kp (q_d - q) = g(q)`` with C MuJoCo's gravity: 1e-4 rad;
* gradients vs central finite differences: 1e-4 relative.
Numerics use the 1- and 2-link arms; the 7-DOF checks that need MJX compiles are marked slow.
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mujoco.mjx")

import jaxctrl as jc  # noqa: E402
from jaxctrl import signals, tasks  # noqa: E402
from jaxctrl import trajectories as T  # noqa: E402
from jaxctrl.controllers import model_based as MB  # noqa: E402
from jaxctrl.plants import mjx as P  # noqa: E402


@pytest.fixture(scope="module")
def x64m():
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", prev)


def c_loop(mj, controller, params_c, reference, params_r, x0, steps, dt, substeps=1, outputs=("qpos", "qvel")):
    """C MuJoCo in a plain loop, driven by the jaxctrl controller (same law, same sample times)."""
    d = mujoco.MjData(mj)
    nq = mj.nq
    d.qpos[:] = x0[:nq]
    d.qvel[:] = x0[nq:]
    mujoco.mj_forward(mj, d)
    upd = jax.jit(lambda c, r, y: controller.update(params_c, c, r, y, dt))
    samp = jax.jit(lambda t: signals.sample(reference, params_r, t))

    def obs():
        parts = {"qpos": d.qpos, "qvel": d.qvel, "sensors": d.sensordata}
        return np.concatenate([parts[o] for o in outputs])

    c = controller.init(params_c, jnp.asarray(obs()))
    ys, us = [], []
    for i in range(steps):
        y = obs()
        u, c = upd(c, samp(i * dt), jnp.asarray(y))
        ys.append(y)
        us.append(np.asarray(u))
        d.ctrl[:] = us[-1]
        for _ in range(substeps):
            mujoco.mj_step(mj, d)
    return np.array(ys), np.array(us)


def recompiled(name, payload_mass, payload_com=(0.0, 0.0, 0.0), radius=0.04):
    """The built-in model compiled by C MuJoCo with a payload set in its spec."""
    spec = mujoco.MjSpec.from_file(str(P.resolve_model(name)))
    b = spec.body("payload")
    b.mass = payload_mass
    b.ipos = list(payload_com)
    b.inertia = [0.4 * payload_mass * radius**2] * 3
    b.explicitinertial = True
    return spec.compile()


# ------------------------------------------------------------------------------ rollouts vs C
@pytest.mark.parametrize("dt, substeps", [(0.001, 1), pytest.param(0.002, 2, marks=pytest.mark.slow)])
def test_arm2_joint_pid_matches_c_mujoco(x64m, dt, substeps):
    task = tasks.load("arm2_pid", [f"sim.dt={dt}", "sim.horizon=1.0"])
    assert task.steps * dt == pytest.approx(1.0)
    res = jax.jit(lambda p: task.run(p, record="trajectory"))(task.params)
    plant, ctrl = task.system.plant, task.system.controller
    arm = P.arm_of(plant)
    assert arm.substeps(dt) == substeps
    ys, us = c_loop(
        arm.mj_model,
        ctrl,
        task.params["controller"],
        task.reference,
        task.params["reference"],
        np.asarray(task.params["plant"]["x0"]),
        task.steps,
        dt,
        substeps,
    )
    np.testing.assert_allclose(np.asarray(res.trajectory.y), ys, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.asarray(res.trajectory.u), us, atol=1e-7, rtol=0)
    assert np.abs(ys[-1, :2] - [0.3, 0.6]).max() < 0.05  # it got there (not a trivial match)


def test_dt_must_be_a_multiple_of_the_timestep():
    plant = P.mjx_arm("arm1")
    with pytest.raises(ValueError, match="whole multiple"):
        plant.prepare(plant.params, 0.0015)


@pytest.mark.parametrize("name", ["arm2", pytest.param("panda", marks=pytest.mark.slow)])
def test_controller_dynamics_match_c_mujoco(x64m, name):
    """M(q), h(q, qd), g(q) and the site Jacobian of the controller's model vs C MuJoCo."""
    plant = P.mjx_arm(name)
    arm = P.arm_of(plant)
    mp, com = 1.3, np.array([0.01, -0.02, 0.03])
    mj = recompiled(name, mp, com)
    d = mujoco.MjData(mj)

    @jax.jit
    def f(q, qd):
        m = MB.controller_model(arm, {"model_payload": jnp.asarray(mp), "model_payload_com": jnp.asarray(com)})
        M, h = arm.dynamics(m, q, qd)
        return M, h, arm.gravity_torque(m, q), arm.site_frame(m, q)

    rng = np.random.default_rng(1)
    for _ in range(3):
        q, qd = rng.uniform(-2, 2, arm.nq), rng.uniform(-2, 2, arm.nv)
        M, h, g, (pos, rot, jp_, jr_) = f(q, qd)
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(mj, d)
        Mc = np.zeros((mj.nv, mj.nv))
        mujoco.mj_fullM(mj, d, Mc)
        np.testing.assert_allclose(M, Mc, atol=1e-9)
        np.testing.assert_allclose(h, d.qfrc_bias - d.qfrc_passive, atol=1e-9)
        jpc, jrc = np.zeros((3, mj.nv)), np.zeros((3, mj.nv))
        mujoco.mj_jacSite(mj, d, jpc, jrc, arm.site)
        np.testing.assert_allclose(pos, d.site_xpos[arm.site], atol=1e-12)
        np.testing.assert_allclose(rot, d.site_xmat[arm.site].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(jp_, jpc, atol=1e-12)
        np.testing.assert_allclose(jr_, jrc, atol=1e-12)
        d.qvel[:] = 0
        mujoco.mj_forward(mj, d)
        np.testing.assert_allclose(g, d.qfrc_bias, atol=1e-9)


# ------------------------------------------------------------------------------ physical params
DERIVED = (
    "body_mass",
    "body_inertia",
    "body_ipos",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "dof_M0",
    "actuator_acc0",
)


@pytest.mark.parametrize("name", ["arm2", pytest.param("panda_table", marks=pytest.mark.slow)])
def test_batched_payload_equals_recompiled_model(x64m, name):
    plant = P.mjx_arm(name)
    arm = P.arm_of(plant)
    masses = np.array([0.0, 0.7, 1.5, 3.0])
    coms = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.01], [0.0, -0.03, 0.05], [0.01, 0.01, 0.01]])

    def model(pm, pc):
        return arm.model({**plant.params, "payload_mass": pm, "payload_com": pc})

    ms = jax.jit(jax.vmap(model))(jnp.asarray(masses), jnp.asarray(coms))
    for i, (pm, pc) in enumerate(zip(masses, coms, strict=True)):
        ref = recompiled(name, pm, pc)
        for field in DERIVED:
            got, want = np.asarray(getattr(ms, field))[i], getattr(ref, field)
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12, err_msg=field)
        np.testing.assert_allclose(np.asarray(ms.stat.meaninertia)[i], ref.stat.meaninertia, rtol=1e-10)


@pytest.fixture(scope="module")
def arm2_pd_batch(x64m):
    """A 0.3 s arm2 PD rollout vmapped over plant params: a function of (name, value) pairs."""
    plant = P.mjx_arm("arm2", x0=[-0.5, 0.8, 0.0, 0.0])
    ctrl = MB.joint_pid(plant, kp=[40.0, 20.0], kd=[4.0, 2.0])
    ref = signals.constant([0.2, 0.1])
    system = jc.closed_loop(plant, ctrl)
    params = jc.default_params(system, ref)

    @jax.jit
    def run(pplant):
        return jax.vmap(lambda pp: jc.rollout(system, {**params, "plant": pp}, ref, 300, 1e-3, record="trajectory"))(
            pplant
        )

    return system, params, ref, run


@pytest.mark.slow
def test_batched_payload_rollouts_equal_recompiled(arm2_pd_batch):
    system, params, ref, run = arm2_pd_batch
    masses = np.array([0.0, 0.5, 2.0])
    pplant = {k: jnp.stack([v] * 3) for k, v in params["plant"].items()}
    pplant["payload_mass"] = jnp.asarray(masses)
    traj = run(pplant).trajectory
    for i, pm in enumerate(masses):
        ys, _ = c_loop(
            recompiled("arm2", pm),
            system.controller,
            params["controller"],
            ref,
            params["reference"],
            np.asarray(params["plant"]["x0"]),
            300,
            1e-3,
        )
        np.testing.assert_allclose(np.asarray(traj.y[i]), ys, atol=1e-9, rtol=0)
    # Payloads matter: the three rollouts differ.
    assert np.abs(np.asarray(traj.y[2] - traj.y[0])).max() > 1e-2


def test_physical_params_equal_edited_c_model(arm2_pd_batch):
    """Link masses (inertia scaled with them), damping, armature and gravity as params leaves."""
    system, params, ref, run = arm2_pd_batch
    cases = [
        {"link_mass": [1.5, 0.6], "damping": [0.5, 0.2], "armature": [0.02, 0.005], "gravity": [0.0, 0.0, -9.81]},
        {"link_mass": [0.8, 1.2], "damping": [0.0, 1.0], "armature": [0.0, 0.03], "gravity": [1.0, 0.0, -3.0]},
    ]
    pplant = {k: jnp.stack([v] * 2) for k, v in params["plant"].items()}
    for key in cases[0]:
        pplant[key] = jnp.asarray([c[key] for c in cases])
    traj = run(pplant).trajectory
    arm = P.arm_of(system.plant)
    for i, case in enumerate(cases):
        mj = copy.copy(arm.mj_model)
        links = list(arm.links)
        scale = np.asarray(case["link_mass"]) / mj.body_mass[links]
        mj.body_mass[links] = case["link_mass"]
        mj.body_inertia[links] *= scale[:, None]
        mj.dof_damping[:] = case["damping"]
        mj.dof_armature[:] = case["armature"]
        mj.opt.gravity[:] = case["gravity"]
        mujoco.mj_setConst(mj, mujoco.MjData(mj))
        ys, _ = c_loop(
            mj,
            system.controller,
            params["controller"],
            ref,
            params["reference"],
            np.asarray(params["plant"]["x0"]),
            300,
            1e-3,
        )
        np.testing.assert_allclose(np.asarray(traj.y[i]), ys, atol=1e-9, rtol=0)


@pytest.mark.slow
def test_frictionloss_rows_match_c(x64m):
    """Dry friction (a constraint row per joint) as a params leaf, gravity off."""
    plant = P.mjx_arm("arm1", frictionloss=0.3, gravity=[0.0, 0.0, 0.0], x0=[0.0, 0.0])
    arm = P.arm_of(plant)
    assert "frictionloss" in plant.params
    kp = 10.0
    ctrl = MB.joint_pid(plant, kp=kp, kd=1.0)
    ref = signals.constant([0.4])
    system = jc.closed_loop(plant, ctrl)
    params = jc.default_params(system, ref)

    def run(fl):
        p = {**params, "plant": {**params["plant"], "frictionloss": fl}}
        return jc.rollout(system, p, ref, 1500, 1e-3, record="trajectory")

    traj = jax.jit(jax.vmap(run))(jnp.asarray([[0.3], [1.5]])).trajectory
    for i, fl in enumerate([0.3, 1.5]):
        mj = copy.copy(arm.mj_model)
        mj.dof_frictionloss[:] = fl
        mj.opt.gravity[:] = 0.0
        ys, _ = c_loop(mj, ctrl, params["controller"], ref, params["reference"], np.zeros(2), 1500, 1e-3)
        # Both engines solve the friction constraint iteratively (to their tolerance).
        np.testing.assert_allclose(np.asarray(traj.y[i]), ys, atol=1e-6, rtol=0)
    # The arm stops (MuJoCo's soft friction lets it creep) where the spring torque no longer
    # beats the friction: |e| <= fl / kp.
    e = np.abs(0.4 - np.asarray(traj.y[:, -1, 0]))
    assert e[0] <= 0.3 / kp * 1.05 and e[1] <= 1.5 / kp * 1.05
    assert e[1] > e[0]


# ------------------------------------------------------------------------------ controllers
TRAJ = ([[-1.2, 0.3], [0.3, 0.9], [-0.5, -0.4]], [0.0, 1.0, 2.0])  # arm2 joint waypoints, s
PAYLOADS = np.array([0.0, 0.1, 0.25, 0.5, 1.0])


@pytest.fixture(scope="module")
def arm2_tracking(x64m):
    """arm2 over a minimum-jerk trajectory that ends in a 1 s hold, for several controllers,
    each vmapped over the plant payload (the controllers' models assume none): the plant and a
    function of a controller's name and the payloads giving the rollouts' metrics, each
    (controller, payloads) compiled and run once, when a test first asks for it."""
    plant = P.mjx_arm("arm2", x0=[-1.2, 0.3, 0.0, 0.0])
    ref = T.minimum_jerk(*TRAJ)
    ctrls = {
        "pd": lambda: MB.joint_pid(plant, kp=[150.0, 25.0], kd=[15.0, 2.5]),
        "pd_gravity": lambda: MB.pd_gravity(plant, kp=[150.0, 25.0], kd=[15.0, 2.5]),
        "computed_torque": lambda: MB.computed_torque(plant, kp=400.0, kd=40.0),
    }
    done = {}

    def metrics(name, payloads=PAYLOADS):
        key = (name, tuple(float(pm) for pm in payloads))
        if key not in done:
            system = jc.closed_loop(plant, ctrls[name]())
            params = jc.default_params(system, ref)

            def run(pm):
                p = {**params, "plant": {**params["plant"], "payload_mass": pm}}
                return jc.rollout(system, p, ref, 3000, 1e-3).metrics

            done[key] = jax.jit(jax.vmap(run))(jnp.asarray(payloads))
        return done[key]

    return plant, metrics


@pytest.mark.slow
def test_computed_torque_tracks_far_better_than_pd(arm2_tracking):
    _, m = arm2_tracking
    ise_pd, ise_ct = np.asarray(m("pd")["ise"]), np.asarray(m("computed_torque")["ise"])
    assert ise_ct[0] * 10 <= ise_pd[0]  # exact model: at least 10x lower (measured ~1e5x)
    assert ise_ct[0] < 1e-5


@pytest.mark.slow
def test_computed_torque_degrades_gracefully_with_payload(arm2_tracking):
    _, m = arm2_tracking
    ise_pd, ise_ct = np.asarray(m("pd")["ise"]), np.asarray(m("computed_torque")["ise"])
    assert np.asarray(m("computed_torque")["stable"]).all()
    assert np.all(np.diff(ise_ct) > 0)  # error grows with the unmodelled payload ...
    assert np.all(ise_ct < ise_pd)  # ... and stays below PD's at the same payload (up to 1 kg)
    # ... smoothly: no jump between neighbouring payloads bigger than the payload ratio squared
    ratio = ise_ct[2:] / ise_ct[1:-1]
    assert np.all(ratio < (PAYLOADS[2:] / PAYLOADS[1:-1]) ** 2 * 1.5)


def test_gravity_compensation_removes_pd_offset(arm2_tracking):
    """PD and PD + gravity at rest after the hold, with no payload and the heaviest one (the
    default suite compiles only these two controllers, each over those two payloads)."""
    from scipy.optimize import fsolve

    plant, m = arm2_tracking
    ends = PAYLOADS[[0, -1]]
    arm = P.arm_of(plant)
    mj = arm.mj_model
    d = mujoco.MjData(mj)
    kp, qd = np.array([150.0, 25.0]), np.array(TRAJ[0][-1])

    def residual(q):  # PD at rest: kp (q_d - q) = g(q), g from C MuJoCo
        d.qpos[:], d.qvel[:] = q, 0
        mujoco.mj_forward(mj, d)
        return kp * (qd - q) - d.qfrc_bias

    q_ss = fsolve(residual, qd, xtol=1e-12)
    e_pd = np.asarray(m("pd", ends)["steady_state_error"])[0]
    np.testing.assert_allclose(e_pd, qd - q_ss, atol=1e-4)
    assert np.abs(e_pd).max() > 0.02  # PD alone has a clear offset
    e_g = np.asarray(m("pd_gravity", ends)["steady_state_error"])[0]
    assert np.abs(e_g).max() < 1e-5  # gone with an exact model
    # With an unmodelled payload the offset returns: kp e = g(q) - g~(q) > 0.
    assert np.abs(np.asarray(m("pd_gravity", ends)["steady_state_error"])[-1]).max() > 0.01


def test_no_retrace_for_new_gains(x64m):
    """New gains and payload reuse the compiled rollout. The first run (an exact model) is also
    the default suite's numeric check of computed torque: the error follows
    ``e'' + kd e' + kp e = 0``, here critically damped, ``e = e0 (1 + 10 t) exp(-10 t)``."""
    plant = P.mjx_arm("arm1")
    ctrl = MB.computed_torque(plant, kp=100.0, kd=20.0)
    ref = signals.constant([0.3])
    system = jc.closed_loop(plant, ctrl)
    params = jc.default_params(system, ref)
    traces = []

    @jax.jit
    def run(p):
        traces.append(1)
        return jc.rollout(system, p, ref, 50, 1e-3).metrics["ise"]

    a = run(params)
    t = np.arange(50) * 1e-3
    e = 0.3 * (1 + 10 * t) * np.exp(-10 * t)  # from rest at q = 0
    np.testing.assert_allclose(float(a), np.sum(e**2) * 1e-3, rtol=1e-2)  # the 1 ms ZOH is well inside 1 %
    pc, pp = params["controller"], params["plant"]
    p2 = {
        **params,
        "controller": {**pc, "kp": jnp.full_like(pc["kp"], 300.0)},
        "plant": {**pp, "payload_mass": jnp.full_like(pp["payload_mass"], 0.5)},
    }
    b = run(p2)
    assert len(traces) == 1 and float(a) != float(b)


def test_rollout_gradient_matches_finite_differences(x64m):
    """d(ISE of a 0.5 s arm rollout)/d(kp, ki, kd) vs central differences (one compile)."""
    plant = P.mjx_arm("arm1", x0=[-0.5, 0.0])
    ctrl = MB.joint_pid(plant, kp=20.0, ki=5.0, kd=2.0)
    ref = signals.constant([0.3])
    system = jc.closed_loop(plant, ctrl)
    params = jc.default_params(system, ref)

    def loss(g):
        c = {**params["controller"], "kp": g[0], "ki": g[1], "kd": g[2]}
        return jc.rollout(system, {**params, "controller": c}, ref, 500, 1e-3).metrics["ise"]

    vg = jax.jit(jax.value_and_grad(loss))
    g0 = jnp.asarray([20.0, 5.0, 2.0])
    _, grad = vg(g0)
    assert np.all(np.isfinite(grad)) and np.all(grad != 0)
    h = 1e-4 * np.asarray(g0)
    fd = np.array([(vg(g0.at[i].add(h[i]))[0] - vg(g0.at[i].add(-h[i]))[0]) / (2 * h[i]) for i in range(3)])
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-4)


@pytest.mark.slow
def test_osc_velocity_saturation_arm2(x64m):
    """Planar OSC on the x-z tip position: a far target is reached at no more than vmax."""
    plant = P.mjx_arm("arm2", outputs=("site_x", "site_z", "qpos", "qvel"), x0=[0.3, 0.6, 0.0, 0.0])
    arm = P.arm_of(plant)
    ctrl = MB.osc(plant, kp=100.0, kd=20.0, orientation="free", axes="xz", kp_null=0.0, kd_null=0.0)
    target = [0.2, 0.6]
    ref = signals.constant(target)
    system = jc.closed_loop(plant, ctrl)
    params = jc.default_params(system, ref)

    def run(vmax):
        p = {**params, "controller": {**params["controller"], "vmax": vmax}}
        return jc.rollout(system, p, ref, 2000, 1e-3, record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(jnp.asarray([0.5, jnp.inf]))
    y = np.asarray(traj.y)
    q, qd = y[:, :, 2:4], y[:, :, 4:6]
    speed = np.zeros(y.shape[:2])
    jac = jax.jit(jax.vmap(lambda qq: arm.site_frame(arm.model({}, derived=False), qq)[2]))
    for b in range(2):
        J = np.asarray(jac(jnp.asarray(q[b])))  # (steps, 3, nv)
        v = np.einsum("tij,tj->ti", J, qd[b])[:, [0, 2]]
        speed[b] = np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(y[:, -1, :2], [target, target], atol=1e-3)  # both arrive
    assert speed[0].max() < 0.5 * 1.05  # saturated: never faster than vmax (5 % for the lag)
    assert speed[1].max() > 0.8  # unsaturated: the spring asks for much more
    assert y[0, 300, 0] > y[1, 300, 0]  # so the saturated one is behind after 0.3 s


@pytest.mark.slow
def test_panda_pd_gravity_matches_c_mujoco(x64m):
    task = tasks.load("arm7_pd_gravity", ["sim.horizon=1.0"])
    res = jax.jit(lambda p: task.run(p, record="trajectory"))(task.params)
    arm = P.arm_of(task.system.plant)
    ys, _ = c_loop(
        arm.mj_model,
        task.system.controller,
        task.params["controller"],
        task.reference,
        task.params["reference"],
        np.asarray(task.params["plant"]["x0"]),
        task.steps,
        task.dt,
    )
    np.testing.assert_allclose(np.asarray(res.trajectory.y), ys, atol=1e-9, rtol=0)


@pytest.mark.slow
def test_panda_force_control_reaches_the_force(x64m):
    task = tasks.load("arm7_force")
    m = jax.jit(lambda p: task.run(p))(task.params).metrics
    assert bool(m["stable"])
    assert abs(float(np.asarray(m["steady_state_error"]).ravel()[0])) < 0.1  # N, of 10 N


@pytest.mark.slow
def test_panda_force_matches_c_mujoco(x64m):
    """Contact dynamics too: MJX vs C with the force controller for 0.5 s (tip hits the table)."""
    task = tasks.load("arm7_force", ["sim.horizon=0.5"])
    res = jax.jit(lambda p: task.run(p, record="trajectory"))(task.params)
    arm = P.arm_of(task.system.plant)
    mj = arm.mj_model
    touch = arm.sensor_slices["tip_touch"]

    d = mujoco.MjData(mj)
    ctrl, pc, pr = task.system.controller, task.params["controller"], task.params["reference"]
    x0 = np.asarray(task.params["plant"]["x0"])
    d.qpos[:], d.qvel[:] = x0[:7], x0[7:]
    mujoco.mj_forward(mj, d)
    upd = jax.jit(lambda c, r, y: ctrl.update(pc, c, r, y, task.dt))
    samp = jax.jit(lambda t: signals.sample(task.reference, pr, t))
    obs = lambda: np.concatenate([d.sensordata[touch], d.qpos, d.qvel])  # noqa: E731
    c = ctrl.init(pc, jnp.asarray(obs()))
    ys = []
    for i in range(task.steps):
        ys.append(obs())
        u, c = upd(c, samp(i * task.dt), jnp.asarray(ys[-1]))
        d.ctrl[:] = np.asarray(u)
        mujoco.mj_step(mj, d)
    ys = np.array(ys)
    assert ys[:, 0].max() > 1.0  # contact happened
    np.testing.assert_allclose(np.asarray(res.trajectory.y)[:, 1:], ys[:, 1:], atol=1e-6)
    np.testing.assert_allclose(np.asarray(res.trajectory.y)[:, 0], ys[:, 0], atol=1e-3 * 10)


@pytest.mark.slow
def test_sample_guard_on_an_mjx_arm_gives_the_step_guard_numbers():
    """The block guard with a carried output (MJX): the same metrics, bit for bit, for a run
    within the guard; a run past a tiny guard is unstable and finite."""
    t = tasks.load("arm2_pid")
    run = {
        (g, b): jc.rollout(t.system, t.params, t.reference, 400, t.dt, metric_samples=8, guard=g, blowup=b).metrics
        for g in ("step", "sample")
        for b in (1e6, 1e-3)
    }
    for k, v in run[("step", 1e6)].items():
        np.testing.assert_array_equal(np.asarray(run[("sample", 1e6)][k]), np.asarray(v), err_msg=k)
    assert bool(run[("step", 1e6)]["stable"])
    for g in ("step", "sample"):
        m = run[(g, 1e-3)]
        assert not bool(m["stable"])
        assert all(np.isfinite(np.asarray(m[k])).all() for k in ("ise", "iae", "peak", "max_abs_error")), g
