"""MPC (kind = "mpc"): references for the planner, the solvers and the closed loop.

* the doubling Riccati solution equals scipy's ``solve_discrete_are``;
* unconstrained linear MPC with the Riccati terminal cost is the LQR feedback for every
  horizon, and without it approaches LQR as the horizon grows (LQR from scipy);
* constrained MPC reproduces python-control's documented ``optimal`` example (MPT3's
  regulation problem, tests/optimal_test.py ``test_finite_horizon_simple``);
* MPPI lowers the planned cost over rounds in expectation (mean over seeds);
* gradients through MPC in the loop match central finite differences;
* a vmapped batch of MPC loops equals the looped runs;
* bad settings are refused with the field named.

Slow: MPPI swings the pendulum up for a range of seeds; the two built-in tasks meet their
stated bounds; CEM solves the constrained example.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.controllers import mpc as M
from jaxctrl.registry import ConfigError

H = 0.1  # controller period of the LQR examples, s


def _di_ss(integrator="zoh"):
    """Double integrator as a state-space plant that observes its whole state (C = I)."""
    return jc.plants.state_space([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), integrator=integrator)


def _lqr_gain(A, B, q, r, h):
    n, m = B.shape
    E = sla.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    Ad, Bd = E[:n, :n], E[:n, n:]
    Q, R = np.diag(q), np.diag(r)
    P = sla.solve_discrete_are(Ad, Bd, Q, R)
    return np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)


def _first_input(ctrl, params, x, h=H):
    """The first planned input from state ``x`` (observed), reference zero."""
    ref = jc.RefSample(jnp.zeros(2), jnp.zeros(2), jnp.zeros(2))
    y = jnp.asarray(x)
    u, st = ctrl.update(params, ctrl.init(params, y), ref, y, h)
    return u, st


def test_dare_matches_scipy(x64):
    rng = np.random.default_rng(0)
    n, m = 4, 2
    A = rng.normal(size=(n, n))  # unstable: eigenvalues up to about 2 in modulus
    B = rng.normal(size=(n, m))
    Q, R = np.eye(n) * 0.5, np.eye(m) * 0.2
    P = np.asarray(jax.jit(M.dare)(*map(jnp.asarray, (A, B, Q, R))))
    np.testing.assert_allclose(P, sla.solve_discrete_are(A, B, Q, R), rtol=1e-9, atol=1e-9)


Q_LQR, R_LQR = [1.0, 0.5], [0.1]
XS = [[1.0, 0.0], [-0.5, 2.0], [0.3, -1.0]]


def _lqr_case(terminal, n_max):
    """Unconstrained MPC (Newton: exact for a linear model) of the ZOH double integrator, its
    first input from each of the states ``XS`` as a function of the params, and the LQR gain."""
    K = _lqr_gain(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), Q_LQR, R_LQR, H)
    c = jc.controllers.mpc.mpc(
        _di_ss(), horizon=n_max, solver="gradient", optimizer="newton", iterations=1, q=Q_LQR, r=R_LQR,
        terminal=terminal, estimator="observed",
    )  # fmt: skip
    step = jax.jit(jax.vmap(lambda p, x: _first_input(c, p, x)[0], in_axes=(None, 0)))
    return c, step, K


def test_riccati_terminal_cost_gives_the_lqr_feedback_for_every_horizon(x64):
    c, step, K = _lqr_case("riccati", 6)
    xs = np.asarray(XS)
    for n in (1, 2, 6):  # one compile: the horizon is a params leaf under max_horizon
        u = step({**c.params, "horizon": jnp.asarray(float(n))}, jnp.asarray(xs))
        np.testing.assert_allclose(np.asarray(u), -(xs @ K.T), rtol=1e-8, atol=1e-10)


@pytest.mark.slow
def test_without_terminal_cost_mpc_approaches_lqr_as_the_horizon_grows(x64):
    c, step, K = _lqr_case("quadratic", 40)
    xs = np.asarray(XS)
    errs = []
    for n in (2, 5, 10, 20, 40):
        u = step({**c.params, "horizon": jnp.asarray(float(n))}, jnp.asarray(xs))
        errs.append(float(np.max(np.abs(np.asarray(u) + xs @ K.T))))
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False)), errs
    assert errs[0] > 1.0 and errs[-1] < 1e-3, errs  # 3.7 at 2 periods, 7e-5 at 40


def _mpt3(solver="gradient", **kw):
    """python-control's constrained example: x+ = [[1, 1], [0, 1]] x + [1, 0.5] u, |u| <= 1,
    Q = I, R = 1, the stage cost also as terminal cost, 5 time points from x0 = [4, 0]."""
    plant = jc.plants.state_space([[1.0, 1.0], [0.0, 1.0]], [[1.0], [0.5]], np.eye(2), discrete=True)
    # python-control sums the stage cost over the first 4 points and adds the terminal cost at
    # the last: horizon 4, terminal Q on x_4 (u_4 = 0 at the optimum; its cost 32.4898).
    return jc.controllers.mpc.mpc(
        plant, horizon=4, solver=solver, q=1.0, r=1.0, qf=1.0, u_min=-1.0, u_max=1.0, estimator="observed", **kw
    )


MPT3_INPUTS = [-1.0, -1.0, 0.1393, 0.3361]  # python-control's optimal_test.py (decimal=4)


def test_constrained_mpc_reproduces_python_control_optimal(x64):
    ctrl = _mpt3(iterations=200, learning_rate=0.2)
    _, st = jax.jit(lambda p: _first_input(ctrl, p, jnp.asarray([4.0, 0.0]), h=1.0))(ctrl.params)
    plan = np.asarray(st.plan[:, 0])
    np.testing.assert_allclose(plan, MPT3_INPUTS, atol=2e-3)

    import control as ct
    import control.optimal as opt

    sys = ct.ss([[1, 1], [0, 1]], [[1], [0.5]], np.eye(2), 0, 1)
    cost = opt.quadratic_cost(sys, np.eye(2), [[1]])
    res = opt.solve_ocp(
        sys, np.arange(5), [4, 0], cost, [opt.input_range_constraint(sys, [-1], [1])], terminal_cost=cost,
        squeeze=True, print_summary=False,
    )  # fmt: skip
    np.testing.assert_allclose(plan, res.inputs[:4], atol=2e-3)
    assert abs(float(st.cost) - res.cost) < 1e-3 * res.cost


def test_mppi_lowers_the_cost_over_rounds_in_expectation():
    plant = jc.plants.double_integrator()
    ctrl = jc.controllers.mpc.mpc(
        plant, horizon=10, solver="mppi", samples=32, noise_std=0.5, temperature=0.5, u_min=-1.0, u_max=1.0,
        estimator="ekf",
    )  # fmt: skip
    p = ctrl.params
    h = 0.1
    m = M._model_over(plant, p["model"], h, 1, jnp.float32)
    z0 = jnp.asarray([0.0, 0.0])
    refs = jnp.ones((11, 1))
    J = M._objective(m, p, z0, refs, jnp.asarray(10), 1, lambda zn, rn: 0.0, "difference")
    lo, hi = jnp.asarray([-1.0]), jnp.asarray([1.0])

    def proj(U):
        return M.project(U, jnp.zeros(1), lo, hi, None, False)

    def rounds(key):
        def one(c, _):
            U, key = M._solve_mppi(J, c[0], proj, p, c[1], 1, 32)
            return (U, key), J(U)

        return jax.lax.scan(one, (jnp.zeros((10, 1)), key), None, length=5)[1]

    costs = jax.jit(jax.vmap(rounds))(jax.random.split(jax.random.PRNGKey(0), 16))
    mean = np.asarray(costs).mean(axis=0)
    J0 = float(J(jnp.zeros((10, 1))))
    assert mean[0] < J0
    assert np.all(np.diff(mean) < 0), mean


def _short_task(**ctrl):
    cfg = {
        "plant": {"kind": "double_integrator", "m": 1.0},
        "controller": {
            "kind": "mpc", "horizon": 8, "q": 1.0, "r": 0.05, "qf": 5.0, "u_min": -2.0, "u_max": 2.0,
            "iterations": 6, **ctrl,
        },
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": 0.1, "horizon": 1.5},
    }  # fmt: skip
    return tasks.build(cfg, "short")


@pytest.mark.slow
def test_gradient_through_mpc_in_the_loop_matches_finite_differences(x64):
    task = _short_task(model={"kind": "double_integrator", "m": 1.3})

    def loss(r, m):
        p = task.set(task.params, "controller.r", r)
        p = task.set(p, "controller.model.m", m)
        return task.run(p, record="metrics").metrics["ise"]

    f = jax.jit(loss)
    g = jax.jit(jax.grad(loss, argnums=(0, 1)))(0.05, 1.3)
    eps = 1e-5
    fd = [(f(0.05 + eps, 1.3) - f(0.05 - eps, 1.3)) / (2 * eps), (f(0.05, 1.3 + eps) - f(0.05, 1.3 - eps)) / (2 * eps)]
    for a, b in zip(g, fd, strict=True):
        assert np.isfinite(float(a))
        np.testing.assert_allclose(float(a), float(b), rtol=1e-4, atol=1e-9)


@pytest.mark.slow
def test_vmapped_batch_of_mpc_loops_equals_looped_runs():
    task = _short_task(solver="cem", samples=16, iterations=2, noise_std=0.5)
    seeds = jnp.arange(3, dtype=jnp.int32)
    rs = jnp.asarray([0.02, 0.05, 0.2])

    def run(seed, r):
        p = task.set(task.params, "controller.r", r)
        p = {**p, "controller": {**p["controller"], "seed": seed}}
        return task.run(p, record="trajectory").trajectory.u

    batch = jax.jit(jax.vmap(run))(seeds, rs)
    one = jax.jit(run)
    for i in range(3):
        np.testing.assert_allclose(np.asarray(batch[i]), np.asarray(one(seeds[i], rs[i])), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"solver": "mpi"}, "controller.solver: expected one of ('gradient', 'mppi', 'cem')"),
        ({"horizon": 30, "max_horizon": 20}, "controller.horizon: expected <= max_horizon = 20"),
        ({"horizon": 2.5}, "controller.horizon: expected a whole number of controller periods"),
        ({"u_min": 1.0, "u_max": -1.0}, "controller.u_max"),
        ({"terminal": "riccati", "model": {"kind": "pendulum"}}, "controller.terminal: 'riccati' needs a linear model"),
        ({"estimator": "observed"}, "controller.estimator: estimator = 'observed' reads y as the model's state"),
        ({"model": {"kind": "double_integratr"}}, "controller.model.kind: expected a plant kind (did you mean"),
        ({"model": {"kind": "double_integrator", "m": -1.0}}, "controller.model.m: expected > 0"),
        ({"model": 3.0}, "controller.model: expected a table [controller.model]"),
        ({"solver": "cem", "elite_fraction": 1.5}, "controller.elite_fraction: expected <= 1"),
        ({"temperature": 1.0}, "controller.temperature: is a parameter of solver 'mppi'"),
    ],
)
def test_bad_settings_name_the_field(change, message):
    with pytest.raises(ConfigError) as exc:
        _short_task(**change)
    assert message in str(exc.value)


@pytest.mark.slow
def test_mppi_swings_the_pendulum_up_for_a_range_of_seeds():
    task = tasks.load("mppi_pendulum_swingup")

    def run(seed):
        p = {**task.params, "controller": {**task.params["controller"], "seed": seed}}
        return task.run(p, record="trajectory").trajectory

    traj = jax.jit(jax.vmap(run))(jnp.arange(6, dtype=jnp.int32))
    theta = np.asarray(traj.y[:, -200:, 0])  # the last 2 s
    u = np.asarray(traj.u)
    assert np.all(np.abs(u) <= 3.0 + 1e-6)
    # upright: cos(theta) = -1 within 0.1 rad for the last 2 s, every seed
    assert np.all(np.cos(theta) < np.cos(np.pi - 0.1)), np.cos(theta).max(axis=1)


@pytest.mark.slow
def test_double_integrator_task_meets_its_bounds():
    task = tasks.load("mpc_double_integrator")
    res = task.run(record="both")
    y, u = np.asarray(res.trajectory.y[:, 0]), np.asarray(res.trajectory.u_cmd[:, 0])
    assert np.all(np.abs(u) <= 1.0 + 1e-6)
    steps = round(0.05 / task.dt)
    du = np.abs(np.diff(u[::steps])) / 0.05
    assert np.all(du <= 20.0 * (1 + 1e-5)), du.max()
    assert abs(y[-1] - 1.0) < 0.01 and float(res.metrics["overshoot"][0]) < 10.0


@pytest.mark.slow
def test_cem_and_mppi_approach_the_constrained_example(x64):
    for solver, kw in (("cem", dict(samples=512, iterations=20, noise_std=1.0, elite_fraction=0.05)),
                       ("mppi", dict(samples=1024, iterations=20, noise_std=0.3, temperature=0.05))):  # fmt: skip
        ctrl = _mpt3(solver, **kw)
        _, st = jax.jit(lambda p, c=ctrl: _first_input(c, p, jnp.asarray([4.0, 0.0]), h=1.0))(ctrl.params)
        np.testing.assert_allclose(np.asarray(st.plan[:, 0]), MPT3_INPUTS, atol=0.05, err_msg=solver)
