"""Closed-loop responses against the lecture notes' closed forms and scipy / python-control."""

import math

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as sig

import jaxctrl as jc
from jaxctrl import tasks


def run(plant, ctrl, ref, steps, dt, record="both", **kw):
    system = jc.closed_loop(plant, ctrl, disturbance=kw.pop("disturbance", None))
    params = jc.default_params(system, ref)
    return jax.jit(lambda p: jc.rollout(system, p, ref, steps, dt, record=record, **kw))(params)


def test_p_control_first_order_time_constant(x64):
    # Lecture: velocity control theta' = kp (theta_d - theta): e(t) = e0 exp(-kp t), tau = 1/kp,
    # 2 % settling at ln(50)/kp. Discrete ZOH control at dt: e_k = e0 (1 - kp dt)^k.
    kp, dt, steps = 10.0, 1e-4, 10000
    res = run(jc.plants.first_order(a=0.0, b=1.0), jc.controllers.p(kp), jc.signals.step(1.0), steps, dt)
    t = np.asarray(res.trajectory.t)
    e = 1.0 - np.asarray(res.trajectory.y[:, 0])
    np.testing.assert_allclose(e, np.exp(-kp * t), atol=2e-4)
    np.testing.assert_allclose(e, (1 - kp * dt) ** np.arange(steps), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(float(res.metrics["settling_time"][0]), math.log(50) / kp, rtol=2e-3)
    assert jc.CLASSES[int(res.metrics["classification"][0])] == "overdamped"


@pytest.mark.slow
def test_ramp_error_is_c_over_kp():
    task = tasks.load("p_ramp_tracking")  # c = 3 rad/s, kp = 30
    m = task.run().metrics
    np.testing.assert_allclose(float(m["steady_state_error"][0]), 3.0 / 30.0, rtol=1e-3)


def test_pi_ramp_critically_damped_zero_error():
    task = tasks.load("pi_ramp_tracking")  # kp = 80, ki = 1600: w_n = 40, zeta = 1
    m = task.run().metrics
    assert abs(float(m["steady_state_error"][0])) < 1e-5
    np.testing.assert_allclose(float(m["damping_ratio"][0]), 1.0, atol=0.03)
    np.testing.assert_allclose(float(m["natural_frequency"][0]), 40.0, rtol=0.03)
    assert jc.CLASSES[int(m["classification"][0])] == "critically_damped"
    # Feedforward of the reference rate makes the tracking error far smaller.
    ff = tasks.load("pi_ramp_feedforward").run().metrics
    assert float(ff["ise"]) < 1e-3 * float(m["ise"])


@pytest.mark.parametrize(
    "zeta", [z if z == 0.5 else pytest.param(z, marks=pytest.mark.slow) for z in (0.05, 0.2, 0.5, 0.7)]
)
def test_second_order_overshoot_and_damping(zeta):
    # Open-loop m x'' + b x' + k x = u, u = unit step: overshoot exp(-zeta pi / sqrt(1 - zeta^2)).
    wn = 10.0
    plant = jc.plants.mass_spring_damper(m=1.0, b=2 * zeta * wn, k=wn**2)
    res = run(plant, jc.controllers.open_loop(), jc.signals.step(1.0), 80000, 5e-4, record="both")
    m = res.metrics
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    np.testing.assert_allclose(float(m["overshoot"][0]), expected, atol=0.3)
    np.testing.assert_allclose(float(m["damping_ratio"][0]), zeta, atol=0.01)
    np.testing.assert_allclose(float(m["natural_frequency"][0]), wn, rtol=0.01)
    assert jc.CLASSES[int(m["classification"][0])] == "underdamped"


@pytest.mark.parametrize("offset", [0.0, 0.01])
@pytest.mark.parametrize("zeta", [0.05, 0.3, 0.7, 0.95, 1.05, 1.5, 3.0])
@pytest.mark.parametrize("wn_h", [0.02, 0.08, 0.4])
def test_damping_fit_of_slow_modes_in_float32(zeta, wn_h, offset):
    # The AR(2) fit behind damping_ratio / natural_frequency, on 64 float32 samples of a mode
    # sampled slowly (w_n h = 0.02: both discrete roots within 2 % of 1), and with the final
    # value off by 1 % of the step (a horizon the slowest mode has not died out in). The plain
    # normal equations on the samples lost every digit there (zeta 0.7 read as 0.29, 0.95 as
    # inf) and the offset moved zeta by up to 50 %.
    from jaxctrl import metrics as M

    h, wn = 0.04, wn_h / 0.04
    t = np.arange(64) * h
    if zeta < 1:
        z = np.exp(-zeta * wn * t) * np.cos(wn * math.sqrt(1 - zeta**2) * t)
    else:
        root = math.sqrt(zeta**2 - 1)
        z = np.exp(-wn * (zeta - root) * t) - 0.5 * np.exp(-wn * (zeta + root) * t)
    z = z + offset
    fit_zeta, fit_wn, _ = M._damping_ar2(jnp.asarray(z, jnp.float32), jnp.ones(64, bool), h)
    rtol = 2e-2 if wn_h < 0.05 else 2e-3
    np.testing.assert_allclose(float(fit_zeta), zeta, rtol=rtol)
    np.testing.assert_allclose(float(fit_wn), wn, rtol=rtol)


@pytest.mark.slow
def test_msd_lecture_exercise_natural_and_pd():
    # m = 1, k = 1e4, b = 10: w0 = 100 rad/s, zeta = 0.05 (underdamped); PD kp = 3e4, kd = 390
    # makes w_n = 200 rad/s and zeta = 1.
    plant = jc.plants.mass_spring_damper(m=1.0, b=10.0, k=1e4)
    m0 = run(plant, jc.controllers.open_loop(), jc.signals.step(1.0), 20000, 5e-5, record="metrics").metrics
    np.testing.assert_allclose(float(m0["natural_frequency"][0]), 100.0, rtol=0.01)
    np.testing.assert_allclose(float(m0["damping_ratio"][0]), 0.05, atol=0.005)
    m1 = tasks.load("msd_pd_critical", ["sim.dt=1e-5"]).run().metrics
    np.testing.assert_allclose(float(m1["natural_frequency"][0]), 200.0, rtol=0.01)
    np.testing.assert_allclose(float(m1["damping_ratio"][0]), 1.0, atol=0.01)
    assert jc.CLASSES[int(m1["classification"][0])] == "critically_damped"
    np.testing.assert_allclose(float(m1["steady_state"][0]), 3e4 / 4e4, rtol=1e-4)


@pytest.mark.slow
def test_gravity_offset_of_pd_removed_by_pid():
    pd = tasks.load("joint_vertical_pd").run().metrics
    th = float(pd["steady_state"][0])
    # Static balance of PD: kp (r - theta) = mgr cos(theta).
    np.testing.assert_allclose(100.0 * (0.5 - th), 9.81 * math.cos(th), rtol=1e-3)
    assert float(pd["steady_state_error"][0]) > 0.08
    pid = tasks.load("joint_vertical_pid").run().metrics
    assert abs(float(pid["steady_state_error"][0])) < 1e-3
    # The arm holding a box: P leaves gravity_torque cos(theta) / kp, PI removes it.
    p = tasks.load("arm_box_torque_p").run().metrics
    e = float(p["steady_state_error"][0])
    np.testing.assert_allclose(500.0 * e, 132.4 * math.cos(-e), rtol=1e-3)
    assert abs(float(tasks.load("arm_box_torque_pi").run().metrics["steady_state_error"][0])) < 1e-3


@pytest.mark.slow
def test_cruise_control_offset_and_pi():
    p = tasks.load("cruise_slope_p").run().metrics
    # Steady state of m v' = kp (r - v) - drag v - m g sin(slope) = 0.
    v = (800 * 25 - 1000 * 9.81 * math.sin(0.05)) / (800 + 50)
    np.testing.assert_allclose(float(p["steady_state"][0]), v, rtol=1e-4)
    pi = tasks.load("cruise_slope_pi").run().metrics
    assert abs(float(pi["steady_state_error"][0])) < 0.01


@pytest.mark.slow
def test_velocity_p_at_1hz_stability_boundary():
    # q_{k+1} = q_k + kp (q_d - q_k) - 1 at 1 Hz: stable iff 0 < kp < 2; offset 1/kp.
    for kp, stable in [(0.5, True), (1.5, True), (1.9, True), (2.1, False), (3.0, False)]:
        m = tasks.load("arm_velocity_p_1hz", [f"controller.kp={kp}", "sim.horizon=60"]).run().metrics
        assert bool(m["stable"]) is stable, kp
        if stable:
            np.testing.assert_allclose(float(m["steady_state_error"][0]), 1.0 / kp, rtol=1e-3)
        else:
            assert jc.CLASSES[int(m["classification"][0])] == "unstable"
            finite = ("iae", "ise", "itae", "effort", "peak", "steady_state", "overshoot", "max_abs_error")
            assert all(np.all(np.isfinite(np.asarray(m[k]))) for k in finite)


@pytest.mark.slow
def test_bang_bang_chatter_without_hysteresis():
    chatter = tasks.load("hvac_bang_bang_chatter").run(record="both")
    hyst = tasks.load("hvac_bang_bang_hysteresis").run(record="both")
    # From 90 F the room cools at 4 F/s and reaches 70 F at t = 5 s; without hysteresis the AC
    # then toggles every 0.5 s period: about (30 - 5) / 0.5 = 50 switches.
    n_chatter = int(chatter.metrics["switches"])
    assert 45 <= n_chatter <= 52
    assert int(hyst.metrics["switches"]) <= n_chatter // 2
    y = np.asarray(hyst.trajectory.y[:, 0])
    t = np.asarray(hyst.trajectory.t)
    late = y[t > 10]
    # Hysteresis +-2 F plus at most one 2 F period of travel past each threshold.
    assert late.min() >= 70 - 4 - 1e-4 and late.max() <= 70 + 4 + 1e-4
    assert jc.CLASSES[int(chatter.metrics["classification"][0])] == "oscillating"


def test_finite_time_stopping():
    res = tasks.load("finite_time_stop").run(record="trajectory").trajectory
    t, x = np.asarray(res.t), np.asarray(res.y[:, 0])
    # x' = -k sqrt(x): sqrt(x) = sqrt(x0) - k t / 2, stopping at 2 sqrt(x0) / k = 4 s.
    np.testing.assert_allclose(x[t < 3.5], (2.0 - t[t < 3.5] / 2) ** 2, atol=1e-2)
    stop = t[np.argmax(np.abs(x) < 1e-5)]
    np.testing.assert_allclose(stop, 4.0, atol=0.02)
    # A linear P with the same initial effort (kp = 1 / sqrt(x0)) is still far out at 6 s.
    plant = jc.plants.first_order(a=0.0, b=1.0, x0=4.0)
    lin = run(plant, jc.controllers.p(0.5), jc.signals.constant(0.0), 6000, 1e-3, record="trajectory")
    assert float(lin.trajectory.y[-1, 0]) > 0.1


@pytest.mark.slow
def test_wall_follower_damped_spring():
    m = tasks.load("wall_follower").run().metrics
    # e'' + k1 e' + k2 e = 0 near the wall: zeta = k1 / (2 sqrt(k2)) = 0.9, w_n = 1.
    np.testing.assert_allclose(float(m["damping_ratio"][0]), 0.9, atol=0.03)
    np.testing.assert_allclose(float(m["natural_frequency"][0]), 1.0, rtol=0.05)
    assert abs(float(m["steady_state_error"][0])) < 1e-3


def test_habituation_effort_decays():
    tr = tasks.load("habituation").run(record="trajectory").trajectory
    u = np.abs(np.asarray(tr.u[:, 0]))
    t = np.asarray(tr.t)
    # Working setpoint drifts to the output; the effort against the constant load decays.
    assert u[np.argmin(np.abs(t - 39.0))] < 0.2 * u[np.argmin(np.abs(t - 1.0))]


def test_transfer_function_open_loop_matches_scipy(x64):
    num, den = [2.0, 3.0], [1.0, 3.0, 5.0, 2.0]
    dt, steps = 1e-3, 8000
    t = np.arange(steps) * dt
    for integ, tol in [("rk4", 1e-9), ("zoh", 1e-12)]:
        plant = jc.plants.transfer_function(num, den, integrator=integ)
        res = run(plant, jc.controllers.open_loop(), jc.signals.step(1.0), steps, dt, record="trajectory")
        y = np.asarray(res.trajectory.y[:, 0])
        A, B, C, D = sig.tf2ss(num, den)
        _, yd = sig.dstep(sig.cont2discrete((A, B, C, D), dt, method="zoh"), n=steps)
        np.testing.assert_allclose(y, np.squeeze(yd[0]), atol=tol)
        _, yc = sig.step((num, den), T=t)
        np.testing.assert_allclose(y, yc, atol=1e-8)


def test_pid_closed_loop_matches_continuous_response(x64):
    # PID (derivative on measurement, filtered) on 1/(s^2 + 2s + 1): compare with the
    # continuous closed loop from python-control; the discrete PID at dt = 1e-4 is O(dt) close.
    kp, ki, kd, tf = 4.0, 2.0, 1.0, 0.05
    plant = jc.plants.transfer_function([1.0], [1.0, 2.0, 1.0])
    ctrl = jc.controllers.pid(kp, ki, kd, derivative_on="measurement", derivative_filter=tf)
    dt, steps = 1e-4, 100000
    res = run(plant, ctrl, jc.signals.step(1.0), steps, dt)
    s = control.tf("s")
    G = 1 / (s**2 + 2 * s + 1)
    C_fb = kp + ki / s + kd * s / (tf * s + 1)  # acts on -y
    C_r = kp + ki / s  # acts on r
    T = C_r * G / (1 + C_fb * G)
    t = np.asarray(res.trajectory.t)
    _, yc = control.step_response(T, T=t)
    np.testing.assert_allclose(np.asarray(res.trajectory.y[:, 0]), yc, atol=2e-3)
    info = control.step_info(yc, t)
    m = res.metrics
    np.testing.assert_allclose(float(m["rise_time"][0]), info["RiseTime"], rtol=0.01)
    np.testing.assert_allclose(float(m["settling_time"][0]), info["SettlingTime"], rtol=0.01)
    np.testing.assert_allclose(float(m["overshoot"][0]), info["Overshoot"], atol=0.2)
    np.testing.assert_allclose(float(m["peak_time"][0]), info["PeakTime"], rtol=0.01)


def test_dead_time_shifts_response_exactly(x64):
    dt, steps = 1e-3, 3000
    ref = jc.signals.step(1.0)
    base = run(jc.plants.fopdt(2.0, 0.5), jc.controllers.open_loop(), ref, steps, dt, record="trajectory")
    for delay in (0.3, 0.0123):
        n = round(delay / dt) if abs(delay / dt - round(delay / dt)) < 1e-6 else None
        plant = jc.plants.fopdt(2.0, 0.5, delay=delay, dt=dt)
        res = run(plant, jc.controllers.open_loop(), ref, steps, dt, record="trajectory")
        y, y0 = np.asarray(res.trajectory.y[:, 0]), np.asarray(base.trajectory.y[:, 0])
        if n is not None:
            np.testing.assert_array_equal(y[n:], y0[: steps - n])
            np.testing.assert_array_equal(y[:n], 0.0)
        else:  # fractional: linear interpolation between neighbouring shifts
            k = int(delay / dt)
            frac = delay / dt - k
            interp = (1 - frac) * y0[: steps - k] + frac * np.concatenate([[0.0], y0[: steps - k - 1]])
            np.testing.assert_allclose(y[k:], interp, atol=1e-6)


def test_integrators_agree_on_lti():
    ref = jc.signals.step(1.0)
    outs = {}
    for integ in ("rk4", "zoh", "euler", "semi_implicit"):
        plant = jc.plants.mass_spring_damper(1.0, 0.4, 4.0, integrator=integ)
        outs[integ] = np.asarray(
            run(plant, jc.controllers.open_loop(), ref, 4000, 1e-3, record="trajectory").trajectory.y
        )
    np.testing.assert_allclose(outs["rk4"], outs["zoh"], atol=5e-5)
    np.testing.assert_allclose(outs["euler"], outs["zoh"], atol=5e-3)
    np.testing.assert_allclose(outs["semi_implicit"], outs["zoh"], atol=5e-3)


def test_state_space_mimo_and_discrete():
    A = [[-1.0, 0.5], [0.0, -2.0]]
    B = [[1.0, 0.0], [0.0, 1.0]]
    C = [[1.0, 0.0], [0.0, 1.0]]
    plant = jc.plants.state_space(A, B, C)
    ctrl = jc.controllers.pi(kp=jnp.array([2.0, 3.0]), ki=jnp.array([1.0, 2.0]))
    res = run(plant, ctrl, jc.signals.step([1.0, -1.0]), 20000, 1e-3, record="metrics")
    np.testing.assert_allclose(np.asarray(res.metrics["steady_state"]), [1.0, -1.0], atol=1e-3)
    assert res.metrics["rise_time"].shape == (2,)
    # Discrete plant: x_{k+1} = 0.5 x_k + u_k under open loop u = 1: x_k = 2 (1 - 0.5^k).
    dplant = jc.plants.state_space([[0.5]], [[1.0]], [[1.0]], discrete=True)
    tr = run(dplant, jc.controllers.open_loop(), jc.signals.constant(1.0), 10, 0.1, record="trajectory").trajectory
    np.testing.assert_allclose(np.asarray(tr.y[:, 0]), 2 * (1 - 0.5 ** np.arange(10)), rtol=1e-6)


def test_pendulum_small_angle_period():
    # m l^2 th'' + m g l sin th = 0: small-angle period 2 pi sqrt(l / g).
    plant = jc.plants.pendulum(m=1.0, l=0.5, b=0.0, g=9.81, x0=(0.05, 0.0))
    tr = run(plant, jc.controllers.open_loop(), jc.signals.constant(0.0), 4000, 1e-3, record="trajectory").trajectory
    th = np.asarray(tr.y[:, 0])
    crossings = np.nonzero((th[:-1] > 0) & (th[1:] <= 0))[0]
    period = np.mean(np.diff(crossings)) * 1e-3
    np.testing.assert_allclose(period, 2 * math.pi * math.sqrt(0.5 / 9.81), rtol=2e-3)
    # Energy is conserved by RK4 to high accuracy over 4 s.
    w = np.asarray(tr.y)  # only theta observed; check amplitude instead
    assert abs(np.max(th) - 0.05) < 1e-5 and w.shape[1] == 1


@pytest.mark.slow
def test_array_vector_field_equals_the_component_form(x64):
    """A user plant written on flat (n,) vectors (ode_plant's default) runs the same loop as the
    built-in plant written on (1,) components; plant.ode takes and returns flat vectors."""
    m, b, k = 1.0, 0.4, 4.0

    def f(p, x, u, d):
        return jnp.stack([x[1], (u[0] + d[0] - p["b"] * x[1] - p["k"] * x[0]) / p["m"]])

    params = {"m": jnp.asarray(m), "b": jnp.asarray(b), "k": jnp.asarray(k), "x0": jnp.zeros(2)}
    user = jc.plants.ode_plant(f, lambda p, x: x[:1], params, nu=1, ny=1, kind="user_msd", n_pos=1)
    builtin = jc.plants.mass_spring_damper(m, b, k)
    ctrl = jc.controllers.pid(kp=20.0, ki=5.0, kd=2.0)
    ref = jc.signals.step(1.0)
    a = run(user, ctrl, ref, 3000, 1e-3)
    c = run(builtin, ctrl, ref, 3000, 1e-3)
    np.testing.assert_allclose(np.asarray(a.trajectory.y), np.asarray(c.trajectory.y), rtol=0, atol=1e-12)
    assert float(a.metrics["ise"]) == pytest.approx(float(c.metrics["ise"]), rel=1e-12)
    x = jnp.array([0.3, -0.2])
    u = jnp.array([1.5])
    np.testing.assert_allclose(user.ode(params, x, u, jnp.zeros(1)), builtin.ode(builtin.params, x, u, jnp.zeros(1)))
    assert builtin.ode(builtin.params, x, u, jnp.zeros(1)).shape == (2,)
    assert builtin.observe(builtin.params, x).shape == (1,)  # a flat state is accepted too


@pytest.mark.slow
def test_lti_component_and_vector_states_agree(x64, monkeypatch):
    """Small LTI states are carried as components, large ones as a vector: the same loop."""
    from jaxctrl.plants import lti

    ctrl = jc.controllers.pi(kp=0.8, ki=0.4)
    ref = jc.signals.step(1.0)
    outs = []
    for limit in (8, 0):
        monkeypatch.setattr(lti, "COMPONENT_STATES", limit)
        for integ in ("rk4", "zoh"):
            plant = jc.plants.transfer_function([1.0], [1.0, 3.0, 3.0, 1.0], integrator=integ)
            outs.append(np.asarray(run(plant, ctrl, ref, 4000, 1e-3, record="trajectory").trajectory.y))
    np.testing.assert_allclose(outs[0], outs[2], atol=1e-12)
    np.testing.assert_allclose(outs[1], outs[3], atol=1e-12)
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-6)
