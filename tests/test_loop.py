"""Rollout mechanics: vmap, recompilation, gradients, float64, control period, metrics plumbing."""

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks


@pytest.fixture(scope="module")
def msd():
    plant = jc.plants.mass_spring_damper(m=1.0, b=2.0, k=4.0)
    system = jc.closed_loop(plant, jc.controllers.pid(kp=10.0, ki=2.0, kd=3.0))
    ref = jc.signals.step(1.0)
    return system, ref, jc.default_params(system, ref)


@pytest.mark.slow
def test_vmap_equals_loop():
    plant = jc.plants.mass_spring_damper(m=1.0, b=2.0, k=4.0)
    system = jc.closed_loop(plant, jc.controllers.pd(kp=10.0, kd=3.0))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    kps = jnp.linspace(1.0, 30.0, 7)
    kds = jnp.linspace(0.5, 8.0, 7)

    def one(kp, kd):
        p = {**params, "controller": {**params["controller"], "kp": kp, "kd": kd}}
        return jc.rollout(system, p, ref, 8000, 1e-3).metrics

    batched = jax.jit(jax.vmap(one))(kps, kds)
    single = jax.jit(one)
    for i in range(len(kps)):
        m = single(kps[i], kds[i])
        for k in ("ise", "overshoot", "settling_time", "classification", "stable"):
            np.testing.assert_allclose(np.asarray(batched[k][i]), np.asarray(m[k]), rtol=1e-5, err_msg=k)
        # The AR(2) damping fit amplifies float32 rounding differences of vmapped code.
        np.testing.assert_allclose(np.asarray(batched["damping_ratio"][i]), np.asarray(m["damping_ratio"]), rtol=1e-3)


def test_new_gains_do_not_retrace(msd):
    system, ref, params = msd
    traces = []

    @jax.jit
    def loss(p):
        traces.append(1)
        return jc.rollout(system, p, ref, 500, 1e-3).metrics["ise"]

    # New values of the same dtype (weakly typed Python scalars count as another type).
    for kp in (1.0, 2.0, 5.0):
        p = {**params, "controller": {**params["controller"], "kp": jnp.asarray(kp, jnp.float32)}}
        loss(p).block_until_ready()
    p = {**params, "plant": {**params["plant"], "m": jnp.asarray(3.0, jnp.float32)}}
    loss(p).block_until_ready()
    task = tasks.load("msd_pd_critical")
    run = jax.jit(lambda p: (traces.append(1), task.run(p))[1].metrics["ise"])
    for kd in (100.0, 200, 390.0):  # Task.set keeps each leaf's dtype, ints included
        run(task.set(task.params, "controller.kd", kd)).block_until_ready()
    assert len(traces) == 2


@pytest.mark.slow
def test_gradient_matches_finite_differences(x64, msd):
    system, ref, _ = msd
    params = jc.default_params(system, ref)

    def loss(g):
        p = {**params, "controller": {**params["controller"], "kp": g[0], "kd": g[1], "ki": g[2]}}
        m = jc.rollout(system, p, ref, 3000, 1e-3).metrics
        return m["ise"] + 1e-4 * m["effort"]

    g0 = jnp.array([10.0, 3.0, 2.0])
    grad = jax.jit(jax.grad(loss))(g0)
    eps = 1e-5
    fd = np.array([(loss(g0.at[i].add(eps)) - loss(g0.at[i].add(-eps))) / (2 * eps) for i in range(3)])
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-5)
    assert np.all(np.isfinite(np.asarray(grad)))


@pytest.mark.slow
def test_gradient_through_saturation_is_finite():
    plant = jc.plants.double_integrator(1.0)
    system = jc.closed_loop(plant, jc.controllers.pd(kp=5.0, kd=1.0, u_min=-1.0, u_max=1.0))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)

    def loss(kp):
        p = {**params, "controller": {**params["controller"], "kp": kp}}
        return jc.rollout(system, p, ref, 20000, 1e-3).metrics["ise"]

    g = jax.grad(loss)(jnp.asarray(5.0))
    assert np.isfinite(float(g))


@pytest.mark.slow
def test_float64_matches_float32():
    task = tasks.load("joint_vertical_pid")
    m32 = task.run().metrics
    jax.config.update("jax_enable_x64", True)
    try:
        m64 = tasks.load("joint_vertical_pid").run().metrics
        assert m64["ise"].dtype == jnp.float64
    finally:
        jax.config.update("jax_enable_x64", False)
    for k in ("ise", "iae", "overshoot", "steady_state", "rise_time", "settling_time", "damping_ratio"):
        np.testing.assert_allclose(np.asarray(m32[k]), np.asarray(m64[k]), rtol=2e-3, atol=1e-6, err_msg=k)
    assert int(m32["classification"][0]) == int(m64["classification"][0])


def test_control_period_holds_command():
    task = tasks.load("arm_velocity_p_1hz")
    tr = task.run(record="trajectory").trajectory
    u = np.asarray(tr.u[:, 0]).reshape(-1, 100)  # dt = 0.01, control period 1 s
    assert np.all(u == u[:, :1])
    with pytest.raises(ValueError, match="whole multiple"):
        jc.rollout(task.system, task.params, task.reference, 100, 0.01, control_period=0.015)


@pytest.fixture(scope="module")
def critical_msd_record():
    """msd_pd_critical with kd = 100 in float64, its whole trajectory recorded (run once): the
    task, the time and output as NumPy arrays, and the metrics."""
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        task = tasks.load("msd_pd_critical", ["controller.kd=100"])
        res = task.run(record="both")
        t, y = np.asarray(res.trajectory.t), np.asarray(res.trajectory.y[:, 0])
        m = jax.tree.map(np.asarray, res.metrics)
    finally:
        jax.config.update("jax_enable_x64", prev)
    return task, t, y, m


def test_metrics_match_python_control_step_info_exactly(critical_msd_record):
    _, t, y, m = critical_msd_record
    yf = float(m["steady_state"][0])
    info = control.step_info(y, t, final_output=yf)
    np.testing.assert_allclose(float(m["rise_time"][0]), info["RiseTime"], rtol=1e-9)
    np.testing.assert_allclose(float(m["settling_time"][0]), info["SettlingTime"], rtol=1e-9)
    np.testing.assert_allclose(float(m["overshoot"][0]), info["Overshoot"], rtol=1e-9)
    np.testing.assert_allclose(float(m["undershoot"][0]), info["Undershoot"], atol=1e-12)
    np.testing.assert_allclose(float(m["peak"][0]), info["Peak"], rtol=1e-9)
    np.testing.assert_allclose(float(m["peak_time"][0]), info["PeakTime"], rtol=1e-9)
    # The final value is the mean over the last 5 % of the horizon.
    np.testing.assert_allclose(yf, y[-len(y) // 20 :].mean(), rtol=1e-12)


# 100 samples: the final window spans several sample blocks; 8: it lies in the last block and
# the tail (the final-window sums join the loop's carry at different points).
@pytest.mark.parametrize("n", [100, pytest.param(8, marks=pytest.mark.slow)])
def test_streaming_metrics_match_the_full_record(x64, critical_msd_record, n):
    """Streaming (decimated) metrics agree with the full-trajectory ones to the sample spacing."""
    task, _, _, m = critical_msd_record
    ms = task.run(metric_samples=n).metrics
    dt_s = task.dt * task.steps / n
    for k in ("rise_time", "settling_time"):
        assert abs(float(ms[k][0]) - float(m[k][0])) <= dt_s + 1e-12, (n, k)
    for k in ("overshoot", "iae", "ise", "peak", "steady_state", "steady_state_error"):
        np.testing.assert_allclose(np.asarray(ms[k]), np.asarray(m[k]), rtol=1e-12, atol=1e-15, err_msg=f"{n} {k}")


def test_integral_metrics(x64):
    task = tasks.load("p_ramp_tracking")
    res = task.run(record="both")
    tr, m = res.trajectory, res.metrics
    e = np.asarray(tr.r - tr.y)[:, 0]
    t = np.asarray(tr.t)
    dt = task.dt
    np.testing.assert_allclose(float(m["iae"]), np.sum(np.abs(e)) * dt, rtol=1e-10)
    np.testing.assert_allclose(float(m["ise"]), np.sum(e**2) * dt, rtol=1e-10)
    np.testing.assert_allclose(float(m["itae"]), np.sum(t * np.abs(e)) * dt, rtol=1e-10)
    np.testing.assert_allclose(float(m["effort"]), np.sum(np.asarray(tr.u) ** 2) * dt, rtol=1e-10)
    np.testing.assert_allclose(float(m["max_abs_error"][0]), np.max(np.abs(e)), rtol=1e-12)


@pytest.mark.parametrize("guard", ["step", "sample"])
@pytest.mark.parametrize("a", [1.0, 300.0])  # 300: overflows to inf within one sample block
def test_unstable_loop_stays_finite(guard, a):
    # Positive feedback through a negative gain: exponential divergence, guarded.
    plant = jc.plants.first_order(a=a, b=1.0)
    system = jc.closed_loop(plant, jc.controllers.p(0.5))
    ref = jc.signals.step(1.0)
    m = jc.rollout(system, jc.default_params(system, ref), ref, 5000, 1e-2, metric_samples=16, guard=guard).metrics
    assert not bool(m["stable"])
    assert jc.CLASSES[int(m["classification"][0])] == "unstable"
    for k in ("iae", "ise", "itae", "effort", "overshoot", "undershoot", "steady_state", "peak", "max_abs_error"):
        assert np.all(np.isfinite(np.asarray(m[k]))), k


@pytest.mark.slow
def test_sample_guard_gives_the_step_guard_numbers_where_it_does_not_trip(msd):
    """guard="sample" (the sweep's) drops the per-step check: the same metrics, bit for bit, for
    every point that stays within the guard; the same stable flag everywhere."""
    system, ref, params = msd
    kp, kd = np.meshgrid(np.linspace(-40.0, 100.0, 36), np.linspace(-25.0, 20.0, 30))

    def run(guard):
        def point(a, b):
            p = {**params, "controller": {**params["controller"], "kp": a, "kd": b}}
            return jc.rollout(system, p, ref, 1200, 1e-3, metric_samples=16, guard=guard).metrics

        return jax.jit(jax.vmap(point))(jnp.asarray(kp.ravel(), jnp.float32), jnp.asarray(kd.ravel(), jnp.float32))

    step, sample = run("step"), run("sample")
    stable = np.asarray(step["stable"])
    assert 0.2 < stable.mean() < 0.9
    np.testing.assert_array_equal(np.asarray(sample["stable"]), stable)
    for k in step:
        np.testing.assert_array_equal(np.asarray(sample[k])[stable], np.asarray(step[k])[stable], err_msg=k)
    with pytest.raises(ValueError, match="guard='sample' needs record='metrics'"):
        jc.rollout(system, params, ref, 100, 1e-3, record="trajectory", guard="sample")
    with pytest.raises(ValueError, match="guard must be one of"):
        jc.rollout(system, params, ref, 100, 1e-3, guard="block")


def test_slow_stable_convergence_not_unstable():
    # tau = 50 s on a 100 s horizon: far from settled, but decaying: stable.
    plant = jc.plants.first_order(a=-0.02, b=0.02)
    system = jc.closed_loop(plant, jc.controllers.open_loop())
    ref = jc.signals.step(1.0)
    m = jc.rollout(system, jc.default_params(system, ref), ref, 1000, 0.1).metrics
    assert bool(m["stable"])


def test_standard_form_equals_parallel():
    plant = jc.plants.mass_spring_damper(1.0, 1.0, 1.0)
    ref = jc.signals.step(1.0)
    K, Ti, Td = 4.0, 2.0, 0.25
    outs = []
    for ctrl in (jc.controllers.pid(K, K / Ti, K * Td), jc.controllers.pid(K=K, Ti=Ti, Td=Td, form="standard")):
        system = jc.closed_loop(plant, ctrl)
        outs.append(
            np.asarray(
                jc.rollout(system, jc.default_params(system, ref), ref, 3000, 1e-3, record="trajectory").trajectory.y
            )
        )
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-6)


def test_setpoint_weights_and_derivative_kick():
    plant = jc.plants.mass_spring_damper(1.0, 1.0, 1.0)
    ref = jc.signals.step(1.0)

    def first_u(**kw):
        system = jc.closed_loop(plant, jc.controllers.pid(2.0, 1.0, 0.5, **kw))
        tr = jc.rollout(system, jc.default_params(system, ref), ref, 10, 1e-3, record="trajectory").trajectory
        return float(tr.u[0, 0])

    assert first_u() == pytest.approx(2.0 + 0.5 / 1e-3)  # P plus the one-sample derivative kick
    assert first_u(derivative_on="measurement") == pytest.approx(2.0)
    assert first_u(c_weight=0.0) == pytest.approx(2.0)
    assert first_u(b_weight=0.0, derivative_on="measurement") == pytest.approx(0.0)
    # A filtered derivative spreads the kick: kd / (Tf + h).
    assert first_u(derivative_filter=0.01) == pytest.approx(2.0 + 0.5 / (0.01 + 1e-3))


@pytest.mark.slow
def test_clamping_anti_windup_reduces_overshoot():
    plant = jc.plants.first_order(a=-1.0, b=1.0)
    ref = jc.signals.step(1.0)
    over = {}
    for aw in ("none", "clamp", "back_calculation"):
        ctrl = jc.controllers.pi(kp=2.0, ki=5.0, u_min=-1.2, u_max=1.2, anti_windup=aw)
        system = jc.closed_loop(plant, ctrl)
        over[aw] = float(jc.rollout(system, jc.default_params(system, ref), ref, 10000, 1e-3).metrics["overshoot"][0])
    assert over["clamp"] < 0.5 * over["none"]
    assert over["back_calculation"] < 0.5 * over["none"]


def test_noise_disturbance_reproducible_and_independent():
    noise = jc.signals.noise(std=0.5, seed=3, period=1e-3)
    p = noise.params
    ts = jnp.arange(5000) * 1e-3
    a = jax.vmap(lambda t: noise.value(p, t))(ts)
    b = jax.vmap(lambda t: noise.value(p, t))(ts)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert abs(float(a.mean())) < 4 * 0.5 / np.sqrt(5000)
    np.testing.assert_allclose(float(a.std()), 0.5, rtol=0.05)
    c = jax.vmap(lambda t: noise.value({**p, "seed": jnp.asarray(4, jnp.int32)}, t))(ts)
    assert abs(float(jnp.corrcoef(a[:, 0], c[:, 0])[0, 1])) < 0.1


def test_metric_selection():
    task = tasks.load("msd_pd_critical")
    full = task.run().metrics
    assert set(full) == set(jc.metrics.METRIC_NAMES)
    some = task.run(metrics=("ise", "stable", "settling_time")).metrics
    assert set(some) == {"ise", "stable", "settling_time"}
    for k in some:
        np.testing.assert_array_equal(np.asarray(some[k]), np.asarray(full[k]))
    with pytest.raises(ValueError, match="unknown metrics"):
        task.run(metrics=("isee",))


@pytest.mark.parametrize(
    "make",
    [
        lambda: jc.plants.mass_spring_damper(m=1.0, b=10.0, k=1e4),
        lambda: jc.plants.mass_spring_damper(m=1.0, b=10.0, k=1e4, coulomb=0.5, static=0.8),
        lambda: jc.plants.pendulum(),
        lambda: jc.plants.transfer_function([1.0], [1.0, 3.0, 3.0, 1.0]),
    ],
    ids=["msd", "msd_friction", "pendulum", "tf3"],
)
def test_vmapped_siso_loop_keeps_one_shape(make):
    """Under vmap every batched value inside the time loop of a SISO loop is (batch, 1): the state
    is carried as (1,) components, so XLA can fuse an unrolled block into one kernel (a stacked
    (batch, n) state was 10x slower on a GPU). Reductions over the size-1 channel axis fold away."""
    from jax.extend import core as jcore

    n = 37
    plant = make()
    system = jc.closed_loop(plant, jc.controllers.pid(kp=3.0, ki=1.0, kd=0.2))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)

    def ise(kp):
        p = {**params, "controller": {**params["controller"], "kp": kp}}
        return jc.rollout(system, p, ref, steps=64, dt=1e-3, metric_samples=16, unroll=4).metrics["ise"]

    found = set()

    def walk(jaxpr, inside):
        for eqn in jaxpr.eqns:
            for v in eqn.params.values():
                if isinstance(v, jcore.ClosedJaxpr | jcore.Jaxpr):
                    walk(v.jaxpr if isinstance(v, jcore.ClosedJaxpr) else v, inside or eqn.primitive.name == "scan")
            if inside:
                for v in eqn.outvars:
                    shape = getattr(v.aval, "shape", ())
                    if shape and shape[0] == n and shape != (n, 1):
                        found.add((eqn.primitive.name, shape))

    walk(jax.make_jaxpr(jax.vmap(ise))(jnp.linspace(1.0, 5.0, n)).jaxpr, False)
    assert {name for name, _ in found} <= {"reduce_and", "reduce_sum", "reduce_or"}, found
    assert {shape for _, shape in found} <= {(n,)}, found


@pytest.mark.parametrize(
    "options",
    [
        {},  # unfiltered derivative, unbounded output: both dropped from the compiled loop when known
        pytest.param({"derivative_filter": 0.02, "u_min": -4.0, "u_max": 6.0}, marks=pytest.mark.slow),
        pytest.param({"derivative_filter": 0.0, "u_max": 3.0, "anti_windup": "clamp"}, marks=pytest.mark.slow),
    ],
)
@pytest.mark.slow
def test_known_and_traced_parameters_give_the_same_rollout(options, x64):
    """Params known at trace time (closed over, as the sweep passes its unswept ones) take the
    shorter path of the PID and the loop; traced params take the general one: the same numbers.
    The output is not carried for an analytic plant, so the (frozen) guard must keep y = observe(x)."""
    plant = jc.plants.mass_spring_damper(m=1.0, b=0.5, k=2.0)
    system = jc.closed_loop(plant, jc.controllers.pid(kp=12.0, ki=4.0, kd=2.0, **options))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)

    def run(p):
        return jc.rollout(system, p, ref, 3000, 1e-3, record="both", metric_samples=64)

    known = jax.jit(lambda: run(params))()
    traced = jax.jit(run)(params)
    np.testing.assert_allclose(known.trajectory.y, traced.trajectory.y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(known.trajectory.u, traced.trajectory.u, rtol=1e-12, atol=1e-12)
    for k in ("ise", "overshoot", "settling_time", "damping_ratio", "steady_state_error"):
        np.testing.assert_allclose(known.metrics[k], traced.metrics[k], rtol=1e-10, atol=1e-12, err_msg=k)
    np.testing.assert_array_equal(known.metrics["classification"], traced.metrics["classification"])
    # A diverging loop freezes at the guard and stays flagged in both.
    hot = {**params, "controller": {**params["controller"], "kp": jnp.asarray(-50.0)}}
    a = jax.jit(lambda: run(hot))().metrics
    b = jax.jit(run)(hot).metrics
    assert not bool(a["stable"]) and not bool(b["stable"])
    np.testing.assert_allclose(a["peak"], b["peak"], rtol=1e-12)


@pytest.mark.parametrize("reference", ["step", pytest.param("ramp", marks=pytest.mark.slow)])
@pytest.mark.slow
def test_metrics_read_as_rows_equal_the_stacked_form(x64, msd, monkeypatch, reference):
    """Up to ``ROWS_MAX`` samples the finalize reads the record as rows (elementwise work XLA
    fuses), more as one stacked array: one computation written once, so in float64 the two
    agree to rounding, unstable gains included."""
    from jaxctrl import metrics as M

    system, _, _ = msd
    ref = jc.signals.step(1.0) if reference == "step" else jc.signals.ramp(0.5, offset=0.2)
    params = jc.default_params(system, ref)
    kps = jnp.asarray([-30.0, -3.0, 0.5, 4.0, 10.0, 60.0, 400.0])

    def metrics():
        def run(kp):  # a new function per call: traced again, not taken from jit's cache
            p = {**params, "controller": {**params["controller"], "kp": kp}}
            return jc.rollout(system, p, ref, 2000, 1e-3, metric_samples=16, guard="sample").metrics

        return jax.jit(jax.vmap(run))(kps)

    rows = metrics()
    monkeypatch.setattr(M, "ROWS_MAX", 0)
    stacked = metrics()
    assert np.asarray(rows["stable"]).tolist() == np.asarray(stacked["stable"]).tolist()
    assert not np.asarray(rows["stable"]).all() and np.asarray(rows["stable"]).any()
    for k in M.METRIC_NAMES:
        a, b = np.asarray(rows[k], np.float64), np.asarray(stacked[k], np.float64)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=k)


@pytest.mark.slow
def test_rows_and_stacked_forms_agree_on_several_channels(x64, monkeypatch):
    """Two channels, a reference that steps late and one that ramps, read from short recorded
    responses (16 samples: rows) and as stacked arrays."""
    from jaxctrl import metrics as M

    n, dt = 16, 0.05
    assert n <= M.ROWS_MAX
    t = np.arange(n) * dt
    y = np.stack([1.0 - np.exp(-3.0 * t) * np.cos(9.0 * t), 0.4 * t - 0.1 * np.exp(-2.0 * t) * np.sin(6.0 * t)], 1)
    r = np.stack([np.where(t >= 0.3, 1.0, 0.0), 0.4 * t], 1)
    u = np.stack([np.sin(5.0 * t), np.cos(3.0 * t)], 1)

    def metrics():
        return M.from_trajectory(jnp.asarray(t), jnp.asarray(y), jnp.asarray(r), jnp.asarray(u), dt=dt)

    rows = metrics()
    monkeypatch.setattr(M, "ROWS_MAX", 0)
    stacked = metrics()
    for k in M.METRIC_NAMES:
        a, b = np.asarray(rows[k], np.float64), np.asarray(stacked[k], np.float64)
        assert a.shape == b.shape, k
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=k)
    assert np.asarray(rows["rise_time"]).shape == (2,)
