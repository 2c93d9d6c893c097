"""Compliant motion with operational-space control: per-axis stiffness, a push force, a surface.

References: the closed form of the OSC law at rest (``J qdd = a* + J M^-1 J^T F_ff`` with
``a*`` free of the position on an axis whose stiffness is zero), C MuJoCo (``mujoco.mj_step``
driven by the same jitted controller) for the 7-DOF arm tracing the table, and the contact force
the push sets. The 7-DOF cases are slow (MJX compiles); the 2-link closed form is cheap.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mujoco.mjx")

import jaxctrl as jc  # noqa: E402
from jaxctrl import signals, tasks  # noqa: E402
from jaxctrl.controllers import model_based as MB  # noqa: E402
from jaxctrl.plants import mjx as P  # noqa: E402
from jaxctrl.registry import ConfigError  # noqa: E402

TASK = "arm7_compliant_surface"
STIFF = ["controller.kp=[900.0,900.0,900.0]", "controller.force_ff=[0.0,0.0,0.0]"]


def test_zero_stiffness_axis_is_pure_damping_closed_form(x64):
    """2-link arm, axes x, z, kp_z = 0: at rest the task acceleration is
    ``a* + J M^-1 J^T F_ff`` with ``a*_x = xdd_d + kp_x e_x + kd_x xd_d`` and
    ``a*_z = zdd_d + kd_z zd_d``, whatever the z position asked (1e-9)."""
    plant = P.mjx_arm("arm2", outputs=("qpos", "qvel"), x0=[0.4, 0.9, 0.0, 0.0])
    arm = P.arm_of(plant)
    kp, kd, f_ff = np.array([100.0, 0.0]), np.array([20.0, 15.0]), np.array([1.5, -3.0])
    ctrl = MB.osc(
        plant, kp=kp, kd=kd, force_ff=f_ff, axes="xz", orientation="free", kp_null=0.0, kd_null=0.0,
        singular_damping=0.0,
    )  # fmt: skip
    p = ctrl.params
    q = jnp.asarray([0.4, 0.9])
    y = jnp.concatenate([q, jnp.zeros(2)])

    @jax.jit
    def everything(dr):
        m = arm.model({}, derived=False)
        pos, _, jacp, _ = arm.site_frame(m, q)
        M, bias = arm.dynamics(m, q, jnp.zeros(2))
        r = jnp.stack([pos[0] + 0.01, pos[2] - 0.05])[None] + dr  # (3, 2): three references

        def u_of(r):
            ref = jc.RefSample(r, jnp.asarray([0.2, -0.1]), jnp.asarray([0.5, 1.0]))
            return ctrl.update(p, ctrl.init(p, y), ref, y, 1e-3)[0]

        return jax.vmap(u_of)(r), jacp[jnp.asarray([0, 2])], M, bias

    dr = jnp.asarray([[0.0, 0.0], [0.0, 0.3], [0.01, 0.0]])
    u, J, M, bias = (np.asarray(a) for a in everything(dr))
    qdd = np.linalg.solve(M, u[0] - bias)
    a_star = np.array([0.5 + 100.0 * 0.01 + 20.0 * 0.2, 1.0 + 15.0 * -0.1])
    want = a_star + J @ np.linalg.solve(M, J.T @ f_ff)
    np.testing.assert_allclose(J @ qdd, want, rtol=1e-9, atol=1e-9)
    # The z position asked does not matter on the compliant axis; the x one does.
    np.testing.assert_allclose(u[1], u[0], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(u[2] - u[0])) > 1e-3
    with pytest.raises(ConfigError, match="force_ff: expected a number or one per axis"):
        MB.osc(plant, axes="xz", orientation="free", force_ff=[0.0, 0.0, -5.0])


def _c_rollout(task, steps):
    """C MuJoCo driven by the task's jitted controller: ``y`` as the task outputs it."""
    arm = P.arm_of(task.system.plant)
    mj = arm.mj_model
    touch = arm.sensor_slices["tip_touch"]
    site = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, "tip")
    d = mujoco.MjData(mj)
    ctrl, pc, pr = task.system.controller, task.params["controller"], task.params["reference"]
    x0 = np.asarray(task.params["plant"]["x0"])
    d.qpos[:], d.qvel[:] = x0[:7], x0[7:]
    mujoco.mj_forward(mj, d)
    upd = jax.jit(lambda c, r, y: ctrl.update(pc, c, r, y, task.dt))
    samp = jax.jit(lambda t: signals.sample(task.reference, pr, t))

    def obs():
        # The site at the current qpos (mj_step leaves the kinematics of the step's start); the
        # touch sensor as mj_step computed it, which is what the MJX plant outputs too.
        mujoco.mj_kinematics(mj, d)
        return np.concatenate([d.site_xpos[site], d.sensordata[touch], d.qpos, d.qvel])

    c = ctrl.init(pc, jnp.asarray(obs()))
    ys = []
    for i in range(steps):
        ys.append(obs())
        u, c = upd(c, samp(i * task.dt), jnp.asarray(ys[-1]))
        d.ctrl[:] = np.asarray(u)
        mujoco.mj_step(mj, d)
    return np.array(ys)


@pytest.mark.slow
def test_compliant_surface_matches_c_mujoco(x64):
    """MJX vs C MuJoCo with the compliant OSC through the touch-down on the table (0.6 s)."""
    task = tasks.load(TASK, ["sim.horizon=0.6"])
    y = np.asarray(jax.jit(lambda p: task.run(p, record="trajectory"))(task.params).trajectory.y)
    yc = _c_rollout(task, task.steps)
    assert yc[:, 3].max() > 1.0  # the tip touched the table
    np.testing.assert_allclose(y[:, :3], yc[:, :3], atol=1e-6)  # tip position, m
    np.testing.assert_allclose(y[:, 4:], yc[:, 4:], atol=1e-5)  # q, qd
    np.testing.assert_allclose(y[:, 3], yc[:, 3], atol=1e-2)  # normal force, N


@pytest.mark.slow
def test_compliant_z_bounds_the_contact_force():
    """Sliding on the table with the path planned 1 cm below it: the compliant z presses with
    about its 5 N push; the stiff z with tens of newtons. x, y follow the path in both."""
    task = tasks.load(TASK)
    stiff = tasks.load(TASK, STIFF)

    def run(p):
        tr = task.run(p, record="trajectory").trajectory
        return tr.y, tr.r

    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), task.params, stiff.params)
    y, r = (np.asarray(a) for a in jax.jit(jax.vmap(run))(batch))
    sliding = slice(int(1.0 / task.dt), None)  # after the touch-down
    f_soft, f_stiff = y[0, sliding, 3], y[1, sliding, 3]
    assert 4.0 < np.mean(f_soft) < 6.5, np.mean(f_soft)
    assert np.mean(f_stiff) > 3 * np.mean(f_soft), (np.mean(f_stiff), np.mean(f_soft))
    assert np.mean(f_soft > 0.5) > 0.95  # in contact while it slides
    xy_err = np.abs(y[:, sliding, :2] - r[:, sliding, :2]).max(axis=(1, 2))
    assert np.all(xy_err < 0.01), xy_err
