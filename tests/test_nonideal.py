"""Actuator and sensor chains, drift, gain schedules, windup cures, delay compensation, tasks.

References: exact shifts and closed-form steady states, exact element maps (quantizer, play
operator, first-order hold), sampling error of Gaussian noise, closed-form DC-motor and drift
responses, and the delay-free loop a Smith predictor must reproduce.
"""

import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.tasks import TaskError

A, S = jc.actuators, jc.sensors


def scan_element(el, xs, dt, params=None, x0=None, ys=None):
    """Outputs of element ``el`` over inputs ``xs`` (``(n, k)``), one call per row."""
    p = el.params if params is None else params
    s0 = el.init(p, jnp.zeros_like(xs[0]) if x0 is None else x0)
    takes_y = jc.elements.takes_output(el)

    def body(s, inp):
        x, y = inp
        out, s = el.apply(p, s, x, dt, y=y) if takes_y else el.apply(p, s, x, dt)
        return s, out

    ys = jnp.zeros_like(xs) if ys is None else ys
    return jax.lax.scan(body, s0, (xs, ys))[1]


def run(system, ref, steps, dt, params=None, **kw):
    """A trajectory-only rollout (compiles in well under a second, unlike the full metrics)."""
    p = jc.default_params(system, ref) if params is None else params
    return jax.jit(lambda p: jc.rollout(system, p, ref, steps, dt, record="trajectory", **kw))(p)


def overshoot(y, y0=0.0):
    """Percent overshoot of ``y`` (1-D) past its final value (mean of the last 5 %)."""
    yf = y[-max(1, len(y) // 20) :].mean()
    return 100.0 * max(0.0, (y.max() - yf) / (yf - y0))


def late_swing(y, frac=0.25):
    """Peak-to-peak of ``y`` over the last ``frac`` of the horizon."""
    tail = y[-int(len(y) * frac) :]
    return float(tail.max() - tail.min())


FIRST = jc.plants.first_order(-1.0, 1.0)


# --------------------------------------------------------------------------- delays


def test_actuator_and_sensor_delays_shift_by_exactly_their_length():
    dt, n = 1e-3, 50
    ref = jc.signals.step(1.0)
    base = run(jc.closed_loop(FIRST, jc.controllers.open_loop()), ref, 400, dt).trajectory
    act = A.actuator(dt=dt, delay=n * dt)
    shifted = run(jc.closed_loop(FIRST, jc.controllers.open_loop(), act), ref, 400, dt).trajectory
    np.testing.assert_array_equal(np.asarray(shifted.y[n:]), np.asarray(base.y[:-n]))
    np.testing.assert_array_equal(np.asarray(shifted.y[: n + 1]), 0.0)
    np.testing.assert_array_equal(np.asarray(shifted.u[n:]), np.asarray(base.u[:-n]))

    # Sensor delay at a controller period of 2 dt: the controller sees y from 3 periods ago.
    h, m = 2 * dt, 3
    sen = S.sensor(dt=h, delay=m * h)
    tr = run(jc.closed_loop(FIRST, jc.controllers.pi(kp=2.0, ki=1.0), None, sen), ref, 400, dt, control_period=h)
    tr = tr.trajectory
    y_at_ticks, seen = np.asarray(tr.y[::2, 0]), np.asarray(tr.y_meas[::2, 0])
    np.testing.assert_array_equal(seen[m:], y_at_ticks[:-m])
    np.testing.assert_array_equal(seen[:m], y_at_ticks[0])


def test_traced_delay_vmaps_up_to_max_delay():
    dt = 1e-3
    ref = jc.signals.step(1.0)
    sys = jc.closed_loop(FIRST, jc.controllers.open_loop(), A.actuator(dt=dt, delay=0.0, max_delay=0.04))
    p = jc.default_params(sys, ref)
    delays = jnp.array([0.0, 0.01, 0.025, 0.04])

    def y_of(d):
        q = {**p, "actuator": {**p["actuator"], "delay": d}}
        return jc.rollout(sys, q, ref, 200, dt, record="trajectory").trajectory.y[:, 0]

    ys = np.asarray(jax.jit(jax.vmap(y_of))(delays))
    for i, d in enumerate(np.asarray(delays)):
        n = int(round(d / dt))
        np.testing.assert_array_equal(ys[i, n:], ys[0, : 200 - n])


# --------------------------------------------------------------------------- memoryless maps


def test_saturation_and_dead_zone_steady_states():
    # P control of dx/dt = -x + u, r = 1.  Saturated: u = hi, y = hi.  Dead zone d:
    # y = kp (r - y) - d  =>  y = (kp r - d) / (1 + kp).
    dt, steps, ref = 0.01, 1500, jc.signals.step(1.0)
    sat = run(
        jc.closed_loop(FIRST, jc.controllers.p(kp=10.0), A.actuator(dt=dt, saturation=[-0.3, 0.3])), ref, steps, dt
    )
    np.testing.assert_allclose(float(sat.trajectory.y[-1, 0]), 0.3, atol=1e-5)
    assert np.max(np.abs(np.asarray(sat.trajectory.u))) <= np.float32(0.3)
    kp, d = 4.0, 0.2
    dz = run(jc.closed_loop(FIRST, jc.controllers.p(kp=kp), A.actuator(dt=dt, dead_zone=d)), ref, steps, dt)
    np.testing.assert_allclose(float(dz.trajectory.y[-1, 0]), (kp - d) / (1 + kp), atol=1e-5)
    # Below the dead band nothing moves.
    small = run(jc.closed_loop(FIRST, jc.controllers.p(kp=0.15), A.actuator(dt=dt, dead_zone=d)), ref, 200, dt)
    np.testing.assert_array_equal(np.asarray(small.trajectory.y), 0.0)


def test_quantization_steps_are_exact(x64):
    q_s, q_a, dt = 0.01, 0.05, 1e-3
    act = A.actuator(dt=dt, quantization=q_a)
    sen = S.sensor(dt=dt, quantization=q_s)
    tr = run(jc.closed_loop(FIRST, jc.controllers.pi(kp=3.0, ki=2.0), act, sen), jc.signals.step(1.0), 2000, dt)
    tr = tr.trajectory
    y, ym, uc, u = (np.asarray(a[:, 0]) for a in (tr.y, tr.y_meas, tr.u_cmd, tr.u))
    np.testing.assert_array_equal(ym, q_s * np.round(y / q_s))
    np.testing.assert_array_equal(u, q_a * np.round(uc / q_a))
    assert np.all(np.abs(ym - y) <= q_s / 2 + 1e-15)
    levels = np.unique(np.round(u / q_a, 9))
    np.testing.assert_array_equal(levels, np.round(levels))
    assert len(levels) > 5


def test_backlash_dead_band(x64):
    # Triangle 0 -> 1 -> 0 through a play of width 0.2: rising, the output lags by 0.1; after
    # the reversal it holds until the input has come back by exactly 0.2.
    play = 0.2
    up = np.linspace(0.0, 1.0, 101)
    x = np.concatenate([up, up[::-1][1:]])
    out = np.asarray(scan_element(A.backlash(play), jnp.asarray(x)[:, None], 0.01)[:, 0])
    rising = slice(0, 101)
    np.testing.assert_allclose(out[rising], np.maximum(x[rising] - play / 2, 0.0), atol=1e-12)
    falling_x, falling_out = x[100:], out[100:]
    held = np.isclose(falling_out, 1.0 - play / 2, atol=1e-12)
    band = falling_x[held]
    np.testing.assert_allclose(band.max() - band.min(), play, atol=1e-12)
    follow = ~held
    np.testing.assert_allclose(falling_out[follow], falling_x[follow] + play / 2, atol=1e-12)


def test_rate_limit_lowpass_sample_hold_bias():
    dt = 0.01
    step = jnp.ones((50, 1))
    rl = scan_element(A.rate_limit(2.0), step, dt)[:, 0]
    np.testing.assert_allclose(np.asarray(rl), np.minimum(0.02 * np.arange(1, 51), 1.0), rtol=1e-5)
    # Low-pass, starting settled at 0: y_k = 1 - exp(-k dt / tau) exactly.
    xs = jnp.concatenate([jnp.zeros((1, 1)), jnp.ones((40, 1))])
    lp = scan_element(S.lowpass(0.1), xs, dt)[:, 0]
    np.testing.assert_allclose(np.asarray(lp), 1 - np.exp(-np.arange(41) * dt / 0.1), atol=1e-6)
    # Sample-and-hold at 5 calls: the output is the input of the last multiple of 5.
    ramp = jnp.arange(23.0)[:, None]
    sh = np.asarray(scan_element(S.sample_hold(0.05), ramp, dt)[:, 0])
    np.testing.assert_array_equal(sh, 5.0 * (np.arange(23) // 5))
    b = scan_element(S.bias(0.3), jnp.zeros((3, 1)), dt)
    np.testing.assert_allclose(np.asarray(b), 0.3)


def test_pwm_pulses_average_to_the_command():
    dt, period, u = 1e-4, 0.01, 0.3  # 100 physics steps per carrier period
    n = 100
    xs = jnp.full((5 * n, 1), u)
    sw = np.asarray(scan_element(A.pwm(period, (-1.0, 1.0)), xs, dt)[:, 0])
    assert set(np.unique(sw)) == {-1.0, 1.0}
    means = sw.reshape(5, n).mean(axis=1)
    np.testing.assert_allclose(means, u, atol=2.0 / n)  # duty resolution dt / period
    on = (sw.reshape(5, n) > 0).sum(axis=1)
    np.testing.assert_array_equal(on, round((u + 1) / 2 * n))  # pulse of round(duty N) steps
    avg = np.asarray(scan_element(A.pwm(period, (-1.0, 1.0), averaged=True), xs, dt)[:, 0])
    np.testing.assert_allclose(avg, u, rtol=1e-6)


def test_motor_torque_speed_limit_closed_form():
    # J w' = Ts (1 - w / w0) under a saturating command: w = w0 (1 - exp(-t / tau)),
    # tau = J w0 / Ts, so theta = w0 (t - tau (1 - exp(-t / tau))).
    J, Ts, w0, dt, steps = 0.01, 1.0, 10.0, 1e-4, 5000
    plant = jc.plants.single_joint(inertia=J)
    act = A.actuator(dt=dt, stall_torque=Ts, no_load_speed=w0)
    tr = run(jc.closed_loop(plant, jc.controllers.open_loop(), act), jc.signals.step(5.0), steps, dt).trajectory
    t = np.arange(1, steps + 1) * dt
    tau = J * w0 / Ts
    theta = w0 * (t - tau * (1 - np.exp(-t / tau)))
    np.testing.assert_allclose(np.asarray(tr.y[1:, 0]), theta[:-1], rtol=2e-3, atol=1e-5)
    assert float(np.max(np.asarray(tr.u))) <= Ts
    # Element level: at the no-load speed no forward torque is left, full braking torque is.
    el = A.motor(Ts, w0, speed="output")
    out = scan_element(el, jnp.array([[5.0], [-5.0], [5.0]]), dt, ys=jnp.array([[w0], [w0], [0.5 * w0]]))
    np.testing.assert_allclose(np.asarray(out[:, 0]), [0.0, -Ts, 0.5 * Ts], atol=1e-6)


# --------------------------------------------------------------------------- noise


def test_noise_statistics_and_seeds():
    dt, N, std, bias = 1e-3, 4000, 0.1, 0.05
    sen = S.sensor(dt=dt, noise_std=std, seed=7, bias=bias)
    plant = jc.plants.first_order(-1.0, 0.0)  # y stays at 0
    sys = jc.closed_loop(plant, jc.controllers.open_loop(), None, sen)
    ref = jc.signals.step(0.0)
    p = jc.default_params(sys, ref)

    def meas(seed):
        q = {**p, "sensor": {**p["sensor"], "seed": seed}}
        return jc.rollout(sys, q, ref, N, dt, record="trajectory").trajectory.y_meas[:, 0]

    one = jax.jit(meas)
    z = np.asarray(one(jnp.int32(7)))
    assert abs(z.mean() - bias) < 4 * std / math.sqrt(N)
    assert abs(z.std() - std) < 4 * std / math.sqrt(2 * N)
    np.testing.assert_array_equal(np.asarray(one(jnp.int32(7))), z)  # same seed, same bits
    seeds = S.seeds(0, 6)
    batched = jax.jit(jax.vmap(meas))
    batch = np.asarray(batched(seeds))
    np.testing.assert_array_equal(np.asarray(batched(seeds)), batch)  # reproducible batch
    for i in (0, 5):  # a row of the batch is that seed's rollout (to float rounding of the vmap)
        np.testing.assert_allclose(batch[i], np.asarray(one(seeds[i])), rtol=1e-6, atol=1e-7)
    c = np.corrcoef(batch)
    off = c[~np.eye(len(seeds), dtype=bool)]
    assert np.all(np.abs(off) < 4 / math.sqrt(N)), off
    # Independent of a noise disturbance with the same seed.
    dist = jc.signals.noise(std=std, seed=7, period=dt)
    d = np.asarray(jax.vmap(lambda k: dist.value(dist.params, k * dt))(jnp.arange(N))[:, 0])
    assert abs(np.corrcoef(d, z)[0, 1]) < 4 / math.sqrt(N)


# --------------------------------------------------------------------------- windup, reset, schedule


def test_anti_windup_cuts_saturated_pi_overshoot_by_half():
    names = ("windup_pi", "windup_pi_clamp", "windup_pi_back_calculation")
    over = {n: overshoot(np.asarray(tasks.load(n).run(record="trajectory").trajectory.y[:, 0])) for n in names}
    assert over["windup_pi"] > 10.0
    assert over["windup_pi_clamp"] <= 0.5 * over["windup_pi"], over
    assert over["windup_pi_back_calculation"] <= 0.5 * over["windup_pi"], over


def test_reset_on_step_zeroes_integral_on_jumps_only():
    h, ki = 0.1, 2.0
    ctrl = jc.controllers.pi(kp=1.0, ki=ki, reset_on_step=True)
    plain = jc.controllers.pi(kp=1.0, ki=ki)

    def integrals(c, refs):
        s = c.init(c.params, jnp.zeros(1))
        out = []
        for r, rate in refs:
            _, s = c.update(c.params, s, jc.RefSample(jnp.array([r]), jnp.array([rate]), jnp.zeros(1)), jnp.zeros(1), h)
            out.append(float(s.integral[0]))
        return np.array(out)

    steps = [(1.0, 0.0)] * 10 + [(2.0, 0.0)] * 2
    i_reset, i_plain = integrals(ctrl, steps), integrals(plain, steps)
    np.testing.assert_allclose(i_reset[:10], i_plain[:10], rtol=1e-6)  # the t = 0 jump found I = 0 anyway
    np.testing.assert_allclose(i_reset[10], ki * h * 2.0, rtol=1e-6)  # reset, then one step of e = 2
    np.testing.assert_allclose(i_plain[10], i_plain[9] + ki * h * 2.0, rtol=1e-6)
    ramp = [(0.5 * k * h, 0.5) for k in range(1, 20)]
    np.testing.assert_allclose(integrals(ctrl, ramp)[1:], integrals(plain, ramp)[1:], rtol=1e-6)


@pytest.mark.parametrize("interp", ["piecewise_constant", "linear"])
def test_gain_schedule_values(interp):
    # y stays 0 (b = 0): a P controller's output is its scheduled gain times r = 1.
    plant = jc.plants.first_order(-1.0, 0.0)
    dt = 0.01
    sched = jc.schedule([0.0, 1.0, 2.0], interpolation=interp, kp=[1.0, 3.0, 2.0])
    sys = jc.closed_loop(plant, jc.controllers.p(kp=1.0), schedule=sched)
    tr = run(sys, jc.signals.step(1.0), 300, dt).trajectory
    t = np.asarray(tr.t)
    if interp == "linear":
        want = np.interp(t, [0.0, 1.0, 2.0], [1.0, 3.0, 2.0])
    else:
        want = np.where(t < 1.0 - 1e-9, 1.0, np.where(t < 2.0 - 1e-9, 3.0, 2.0))
    np.testing.assert_allclose(np.asarray(tr.u_cmd[:, 0]), want, atol=1e-5)


def test_bumpless_gain_change():
    # PI tracking a ramp has a constant error; kp jumps from 1 to 4 at t = 3 s.
    dt, ref = 0.01, jc.signals.ramp(1.0)
    sched = jc.schedule([0.0, 3.0], kp=[1.0, 4.0])
    jumps = {}
    for bumpless in (False, True):
        sys = jc.closed_loop(FIRST, jc.controllers.pi(kp=1.0, ki=2.0, bumpless=bumpless), schedule=sched)
        u = np.asarray(run(sys, ref, 500, dt).trajectory.u_cmd[:, 0])
        jumps[bumpless] = abs(u[300] - u[299])
        typical = np.median(np.abs(np.diff(u[200:299])))
    assert jumps[False] > 0.3  # 3 * e, e ~ 0.5 - 0.25
    assert jumps[True] < 3 * typical + 1e-6, (jumps, typical)


# --------------------------------------------------------------------------- drift


@pytest.mark.parametrize(
    "shape,to,value",
    [("linear", False, -0.3), ("linear", True, 0.25), ("exponential", False, -0.5), ("exponential", True, 0.5)],
)
def test_drift_from_t(shape, to, value):
    # x' = b(t) u with u = 1: under RK4 each step adds dt * b(t_j) exactly.
    dt, steps, b0 = 0.01, 200, 2.0
    plant = jc.plants.first_order(0.0, b0)
    item = jc.drift("b", to=value, shape=shape) if to else jc.drift("b", rate=value, shape=shape)
    sys = jc.closed_loop(plant, jc.controllers.open_loop(), drift=[item])
    res = run(sys, jc.signals.step(1.0), steps, dt)
    t, T = np.arange(steps) * dt, steps * dt
    if shape == "linear":
        b = b0 + (value - b0) * t / T if to else b0 + value * t
    else:
        b = b0 * (value / b0) ** (t / T) if to else b0 * np.exp(value * t)
    np.testing.assert_allclose(float(res.trajectory.y[-1, 0]) + b[-1] * dt, dt * b.sum(), rtol=1e-5)


# --------------------------------------------------------------------------- delay compensation


def test_predictor_sees_linear_extrapolation():
    h, lag, c = 0.01, 0.05, 2.0
    ctrl = jc.controllers.predictor(jc.controllers.p(kp=1.0), lag=lag)
    s = ctrl.init(ctrl.params, jnp.zeros(1))
    ref = jc.RefSample(jnp.zeros(1), jnp.zeros(1), jnp.zeros(1))
    us = []
    for k in range(1, 6):
        u, s = ctrl.update(ctrl.params, s, ref, jnp.array([c * k * h]), h)
        us.append(float(u[0]))
    np.testing.assert_allclose(us[1:], [-(c * k * h + lag * c) for k in range(2, 6)], rtol=1e-5)


def test_smith_predictor_is_the_delay_free_loop_delayed(x64):
    # With an exact model the Smith loop's output is the delay-free PI loop's output, L later.
    dt, L, steps = 0.01, 0.5, 1000
    ref = jc.signals.step(1.0)
    pi = dict(kp=3.0, ki=3.0)
    free = run(jc.closed_loop(jc.plants.fopdt(1.0, 1.0), jc.controllers.pi(**pi)), ref, steps, dt).trajectory
    plant = jc.plants.fopdt(1.0, 1.0, L, dt=dt)
    smith = jc.controllers.smith(jc.controllers.pi(**pi), 1.0, 1.0, L, period=dt)
    tr = run(jc.closed_loop(plant, smith), ref, steps, dt).trajectory
    n = int(round(L / dt))
    np.testing.assert_allclose(np.asarray(tr.y[n:, 0]), np.asarray(free.y[:-n, 0]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(tr.u_cmd[:, 0]), np.asarray(free.u_cmd[:, 0]), atol=1e-6)


# --------------------------------------------------------------------------- everything vmaps


def test_everything_vmaps():
    dt, h = 1e-3, 2e-3
    plant = jc.plants.single_joint(0.1, 0.5, coulomb=0.05, static=0.08)
    act = A.actuator(
        dt=dt,
        delay=0.004,
        max_delay=0.01,
        saturation=[-3.0, 3.0],
        rate_limit=200.0,
        quantization=0.01,
        dead_zone=0.02,
        backlash=0.01,
        stall_torque=5.0,
        no_load_speed=50.0,
    )
    sen = S.sensor(
        dt=h,
        noise_std=1e-3,
        seed=1,
        bias=1e-3,
        lowpass=0.004,
        quantization=1e-3,
        sample_period=0.004,
        delay=0.004,
        max_delay=0.01,
    )
    sys = jc.closed_loop(
        plant,
        jc.controllers.pid(kp=8.0, ki=2.0, kd=1.0, derivative_filter=0.01, bumpless=True),
        act,
        sen,
        drift=[jc.drift("inertia", rate=0.01)],
        schedule=jc.schedule([0.0, 0.5], kp=[8.0, 6.0]),
    )
    ref = jc.signals.step(1.0)
    p = jc.default_params(sys, ref)
    leaves = {
        ("actuator", "saturation"): jnp.array([[-3.0, 3.0], [-2.0, 2.0], [-1.0, 1.5]]),
        ("actuator", "delay"): jnp.array([0.0, 0.004, 0.01]),
        ("actuator", "backlash"): jnp.array([0.0, 0.01, 0.05]),
        ("sensor", "seed"): jnp.array([1, 2, 3], jnp.int32),
        ("sensor", "delay"): jnp.array([0.0, 0.002, 0.01]),
        ("plant", "static"): jnp.array([0.05, 0.08, 0.2]),
        ("drift", "inertia"): jnp.array([0.0, 0.01, -0.02]),
        ("schedule", "kp"): jnp.array([[8.0, 6.0], [5.0, 9.0], [8.0, 8.0]]),
    }

    def one(vals):
        q = {k: dict(v) for k, v in p.items()}
        for (sec, key), v in zip(leaves, vals, strict=True):
            q[sec][key] = v
        tr = jc.rollout(sys, q, ref, 600, dt, control_period=h, record="trajectory").trajectory
        return jnp.sum((tr.r - tr.y) ** 2) * dt

    batch = jax.jit(jax.vmap(one))(tuple(leaves.values()))
    single = jax.jit(one)
    for i in range(3):
        np.testing.assert_allclose(float(batch[i]), float(single(tuple(v[i] for v in leaves.values()))), rtol=1e-5)
    assert len(set(np.round(np.asarray(batch), 6))) == 3


# --------------------------------------------------------------------------- task files


NONIDEAL_TASKS = [
    "windup_pi",
    "windup_pi_clamp",
    "windup_pi_back_calculation",
    "stiction_p",
    "stiction_pi",
    "noise_derivative_pd",
    "noise_derivative_pd_filtered",
    "delay_pi",
    "delay_smith",
    "delay_pd",
    "delay_predictor",
    "backlash_pid",
    "backlash_pid_no_play",
    "chatter_bang_bang",
    "chatter_bang_bang_hysteresis",
    "pwm_joint",
    "pwm_joint_averaged",
]


@pytest.fixture(scope="module")
def builtin_runs():
    out = {}
    for name in NONIDEAL_TASKS:
        task = tasks.load(name)
        assert task.description
        tr = task.run(record="trajectory").trajectory
        out[name] = {k: np.asarray(getattr(tr, k)[:, 0]) for k in ("y", "r", "u")}
        out[name]["dt"] = task.dt
    return out


@pytest.mark.slow
def test_builtin_tasks_show_effect_and_cure(builtin_runs):
    m = builtin_runs
    err = {n: float(v["r"][-1] - v["y"][-1]) for n, v in m.items()}
    effort = {n: float(np.sum(v["u"] ** 2) * v["dt"]) for n, v in m.items()}
    switches = {n: int(np.sum(np.sign(v["u"][1:]) != np.sign(v["u"][:-1]))) for n, v in m.items()}
    over = {n: overshoot(v["y"]) for n, v in m.items()}
    swing = {n: late_swing(v["y"]) for n, v in m.items()}
    # Stiction: P sticks short with 0 < e <= static / kp; PI pushes through (see also test_friction).
    assert 0 < err["stiction_p"] <= 0.5 / 2.0
    assert m["stiction_pi"]["y"].max() > 1.0 and abs(err["stiction_pi"]) < 0.5 * err["stiction_p"]
    # Noisy derivative: the filter cuts the control effort.
    assert effort["noise_derivative_pd_filtered"] < 0.2 * effort["noise_derivative_pd"]
    # Dead time: PI oscillates, the Smith predictor settles without overshoot; the predictor helps PD.
    assert swing["delay_pi"] > 0.5 and swing["delay_smith"] < 1e-3 and over["delay_smith"] < 1.0
    assert over["delay_predictor"] < 0.25 * over["delay_pd"]
    # Backlash: a limit cycle that the same loop without the play does not have.
    assert swing["backlash_pid"] > 0.02 and swing["backlash_pid_no_play"] < 1e-4
    # Chatter: hysteresis cuts the switching.
    assert switches["chatter_bang_bang_hysteresis"] < 0.2 * switches["chatter_bang_bang"]
    # PWM: the switched stage burns full effort and switches at the carrier; the average does not.
    assert effort["pwm_joint"] > 5 * effort["pwm_joint_averaged"]
    assert switches["pwm_joint"] > 100 > switches["pwm_joint_averaged"]
    assert swing["pwm_joint"] > 10 * swing["pwm_joint_averaged"]
    for name in NONIDEAL_TASKS:
        assert np.all(np.isfinite(m[name]["y"])), name


def write(tmp_path, text):
    p = tmp_path / "t.toml"
    p.write_text(text)
    return p


BASE = """
[plant]
kind = "mass_spring_damper"
m = 1.0
b = 1.0
k = 1.0
[controller]
kind = "pi"
kp = 2.0
ki = 1.0
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.01
horizon = 1.0
"""


@pytest.mark.parametrize(
    "extra,key,expect",
    [
        ("[actuator]\nsaturation = [1.0, -1.0]\n", "actuator.saturation", "lo < hi"),
        ("[actuator]\nsaturation = 2.0\n", "actuator.saturation", "[lo, hi]"),
        ("[actuator]\nrate_limt = 2.0\n", "actuator.rate_limt", "unknown field"),
        ("[actuator]\ndelay = 0.1\nmax_delay = 0.05\n", "actuator.max_delay", ">= delay"),
        ("[actuator]\npwm_period = 0.01\n", "actuator.pwm_levels", "missing"),
        ("[actuator]\nstall_torque = 1.0\n", "actuator.no_load_speed", "missing"),
        (
            "[actuator]\nmotor_speed = 'fast'\nstall_torque = 1.0\nno_load_speed = 2.0\n",
            "actuator.motor_speed",
            "one of",
        ),
        ("[sensor]\nnoise_std = 0.1\nseed = 1.5\n", "sensor.seed", "integer"),
        ("[sensor]\nnoise_std = -0.1\n", "sensor.noise_std", ">= 0"),
        ("[drift]\npath = 'plant.mass'\nrate = 0.1\n", "drift.path", "no parameter 'mass'"),
        ("[drift]\npath = 'plant.m'\nrate = 0.1\nto = 2.0\n", "drift", "exactly one"),
        ("[[drift]]\npath = 'plant.m'\nto = -1.0\nshape = 'exponential'\n", "drift[0].to", "sign"),
        ("[schedule]\ntimes = [0.0, 1.0]\nkp = [1.0]\n", "schedule.kp", "one value per knot"),
        ("[schedule]\ntimes = [0.0, 1.0]\nkq = [1.0, 2.0]\n", "schedule.kq", "no parameter 'kq'"),
        ("[schedule]\ntimes = [1.0, 0.0]\nkp = [1.0, 2.0]\n", "schedule.times", "increasing"),
    ],
)
def test_nonideal_validation_errors_name_file_and_key(tmp_path, extra, key, expect):
    p = write(tmp_path, BASE + extra)
    with pytest.raises(TaskError) as err:
        tasks.load(p)
    msg = str(err.value)
    assert str(p) in msg and f"{key}:" in msg and expect in msg, msg


def test_sim_gradient_settings_are_validated(tmp_path):
    for extra, key in (
        ("gradient = 'soft'\n", "sim.gradient"),
        ("smooth_forward = true\n", "sim.smooth_forward"),
        ("gradient_width = 0.0\n", "sim.gradient_width"),
    ):
        p = write(tmp_path, BASE + extra)
        with pytest.raises(TaskError, match=key.replace(".", r"\.")):
            tasks.load(p)


def test_dotted_paths_for_nonideal_sections(tmp_path):
    text = (
        BASE.replace("[reference]", "[schedule]\ntimes = [0.0, 0.5]\nkp = [2.0, 3.0]\n\n[reference]")
        + """
[actuator]
saturation = [-2.0, 2.0]
delay = 0.02
max_delay = 0.05
[sensor]
noise_std = 0.01
seed = 3
[[drift]]
path = "plant.m"
rate = 0.1
[[drift]]
path = "plant.k"
to = 2.0
shape = "exponential"
"""
    )
    task = tasks.load(write(tmp_path, text), ["actuator.rate_limit=50.0", "sim.gradient='smooth'"])
    assert task.param_path("actuator.saturation") == ("actuator", "saturation")
    assert task.param_path("drift.m") == task.param_path("drift.plant.m") == ("drift", "m")
    assert task.get(task.params, "actuator.saturation").shape == (2,)
    assert task.get(task.params, "sensor.seed").dtype == jnp.int32
    assert task.get(task.params, "schedule.kp").shape == (2,)
    p = task.set(task.params, "actuator.saturation", [-1.0, 1.0])
    p = task.set(p, "sensor.noise_std", 0.0)
    p = task.set(p, "drift.k", 3.0)
    p = task.set(p, "schedule.kp", [1.0, 1.0])
    p = task.set(p, "actuator.delay", 0.04)
    assert float(task.get(p, "actuator.rate_limit")) == 50.0
    y = jax.jit(lambda q: task.run(q, record="trajectory").trajectory.y)(p)
    assert np.all(np.isfinite(np.asarray(y)))
    with pytest.raises(TaskError, match="not a parameter of this task"):
        task.get(task.params, "actuator.dead_zone")
    for static in ("actuator.max_delay", "schedule.interpolation", "controller.reset_on_step"):
        with pytest.raises(TaskError, match="structural"):
            task.param_path(static)
    # Anti-windup limits default to the actuator's saturation.
    aw = tasks.load(
        write(
            tmp_path,
            BASE.replace("ki = 1.0", "ki = 1.0\nanti_windup = 'clamp'") + "[actuator]\nsaturation = [-0.5, 0.7]\n",
        )
    )
    lim = [aw.params["controller"][k] for k in ("u_min", "u_max")]
    np.testing.assert_array_equal(lim, np.float32([-0.5, 0.7]))


def test_task_drift_and_schedule_match_the_api(tmp_path):
    text = (
        BASE
        + "[drift]\npath = 'plant.k'\nrate = 2.0\n"
        + "[schedule]\ntimes = [0.0, 0.4]\nkp = [2.0, 5.0]\ninterpolation = 'linear'\n"
    )
    task = tasks.load(write(tmp_path, text))
    plant = jc.plants.mass_spring_damper(1.0, 1.0, 1.0)
    sys = jc.closed_loop(
        plant,
        jc.controllers.pi(kp=2.0, ki=1.0, bumpless=True),
        drift=[jc.drift("k", rate=2.0)],
        schedule=jc.schedule([0.0, 0.4], kp=[2.0, 5.0], interpolation="linear"),
    )
    ref = jc.signals.step(1.0)
    want = run(sys, ref, task.steps, task.dt).trajectory.y
    np.testing.assert_array_equal(np.asarray(task.run(record="trajectory").trajectory.y), np.asarray(want))


def test_schema_lists_nonideal_sections():
    sch = tasks.schema()
    assert "saturation" in sch["actuator"] and "noise_std" in sch["sensor"]
    assert "coulomb" in sch["plant"]["single_joint"] and "b" in sch["plant"]["double_integrator"]
    assert "lag" in sch["controller"]["predictor"] and "model_delay" in sch["controller"]["smith"]
    cfg = tomllib.loads(BASE + "[actuator]\nsaturation = [-1.0, 1.0]\n")
    assert tasks.build(cfg).system.actuator.kind == "actuator"
    assert tasks.build(tomllib.loads(BASE)).system.actuator.kind == "identity"
