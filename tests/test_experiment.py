"""The functional engine: an Experiment built by hand is swept, tuned and fingerprinted like a task."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl._types import Plant
from jaxctrl.sweeps import SweepError
from jaxctrl.tuning import rollout_loss

DT, STEPS = 1e-3, 2000


def scaled(inner, gain=1.0):
    """A user's chained block: ``gain`` times an inner controller (nested params)."""

    def init(p, y0):
        return inner.init(p["inner"], y0)

    def update(p, s, r, y, h):
        u, s = inner.update(p["inner"], s, r, y, h)
        return p["gain"] * u, s

    return jc.Controller(init, update, {"inner": inner.params, "gain": jnp.asarray(gain, jnp.float32)}, kind="scaled")


def first_order(c):
    """A user's plant dx/dt = -c x + u whose pole ``c`` is a Python constant (not a param)."""

    def step(p, x, u, d, dt):
        return x + dt * (-c * x + p["b"] * (u + d))

    params = {"b": jnp.asarray(1.0, jnp.float32), "x0": jnp.zeros(1, jnp.float32)}
    return Plant(init=lambda p: p["x0"], step=step, observe=lambda p, x: x, params=params, nu=1, ny=1, kind="mine")


@pytest.fixture(scope="module")
def exp():
    plant = jc.plants.mass_spring_damper(m=1.0, b=0.5, k=4.0)
    system = jc.closed_loop(plant, scaled(jc.controllers.pid(kp=5.0, ki=1.0, kd=1.0), gain=1.0))
    return jc.experiment(system, jc.signals.step(1.0), dt=DT, steps=STEPS, name="scaled_pid")


def test_experiment_run_is_rollout(exp):
    res = exp.run()
    ref = jc.rollout(exp.system, exp.params, exp.reference, STEPS, DT, metric_samples=exp.metric_samples)
    assert float(res.metrics["ise"]) == float(ref.metrics["ise"])
    assert exp.horizon == pytest.approx(STEPS * DT)


def test_deep_path_get_set(exp):
    assert exp.param_path("controller.inner.kp") == ("controller", "inner", "kp")
    p = exp.set(exp.params, "controller.inner.kp", 7.0)
    assert float(exp.get(p, "controller.inner.kp")) == 7.0
    assert p["controller"]["inner"]["kp"].dtype == exp.params["controller"]["inner"]["kp"].dtype
    assert float(exp.params["controller"]["inner"]["kp"]) == 5.0  # no mutation
    with pytest.raises(jc.ExperimentError, match=r"controller\.inner\.kq.*controller\.inner has .*kp"):
        exp.param_path("controller.inner.kq")
    with pytest.raises(jc.ExperimentError, match="group of parameters"):
        exp.param_path("controller.inner")


def test_sweep_of_a_hand_built_system_at_a_nested_leaf(exp):
    kps = [1.0, 4.0, 16.0]
    gains = [0.5, 2.0]
    ds = jc.sweep(
        exp,
        [{"path": "controller.inner.kp", "values": kps}, {"path": "controller.gain", "values": gains}],
        variables=["ise", "overshoot"],
        progress=False,
    )
    assert ds.ise.dims == ("controller.inner.kp", "controller.gain")
    samples = ds.attrs["jaxctrl_sweep"]["metric_samples"]
    # One compiled single run, the point's params its argument.
    single = jax.jit(lambda p: exp.run(p, metric_samples=samples).metrics["ise"])
    for i, kp in enumerate(kps):
        for j, g in enumerate(gains):
            p = exp.set(exp.set(exp.params, "controller.inner.kp", kp), "controller.gain", g)
            want = float(single(p))
            assert float(ds.ise[i, j]) == pytest.approx(want, rel=1e-5)
    man = ds.attrs["jaxctrl_sweep"]
    assert man["task"] == "scaled_pid" and man["task_path"] is None


def test_sweep_of_an_experiment_needs_axes(exp):
    with pytest.raises(SweepError, match="axes"):
        jc.sweep(exp, progress=False)


def test_fingerprint_follows_structure_not_only_params(tmp_path):
    ref = jc.signals.step(1.0)
    ctrl = jc.controllers.pi(kp=2.0, ki=1.0)
    e1 = jc.experiment(jc.closed_loop(first_order(1.0), ctrl), ref, dt=DT, steps=500)
    e2 = jc.experiment(jc.closed_loop(first_order(3.0), ctrl), ref, dt=DT, steps=500)
    assert jax.tree.structure(e1.params) == jax.tree.structure(e2.params)
    i1, i2 = e1.identity(), e2.identity()
    assert i1["params"] == i2["params"] and i1["structure"] != i2["structure"]
    assert e1.identity() == i1  # deterministic

    axes = [{"path": "controller.kp", "values": [1.0, 2.0]}]
    ds1 = jc.sweep(e1, axes, out=tmp_path, variables=["ise"], progress=False)
    again = jc.sweep(e1, axes, out=tmp_path, variables=["ise"], progress=False)  # resumes: nothing to do
    assert again.attrs["run"]["points_computed"] == 0 and again.attrs["run"]["chunks_skipped"] >= 1
    np.testing.assert_array_equal(np.asarray(again.ise), np.asarray(ds1.ise))
    with pytest.raises(SweepError, match="refused"):
        jc.sweep(e2, axes, out=tmp_path, variables=["ise"], progress=False)
    # New params values of the same structure are another experiment too.
    e3 = e1.replace(params=e1.set(e1.params, "plant.b", 2.0))
    with pytest.raises(SweepError, match="refused"):
        jc.sweep(e3, axes, out=tmp_path, variables=["ise"], progress=False)


def test_task_is_an_experiment_and_its_fingerprint_ignores_labels():
    t = tasks.load("sweep_msd_kp_kd")
    assert isinstance(t, jc.Experiment)
    relabelled = t.replace(name="other", description="other words")
    assert {k: v for k, v in t.identity().items() if k != "name"} == {
        k: v for k, v in relabelled.identity().items() if k != "name"
    }
    hand = jc.experiment(t.system, t.reference, dt=t.dt, steps=t.steps, params=t.params)
    assert hand.identity()["structure"] == t.identity()["structure"]


@pytest.mark.slow
def test_rollout_loss_of_an_experiment(exp):
    a = rollout_loss(exp, terms={"iae": 1.0})
    b = rollout_loss(exp.system, exp.reference, exp.steps, exp.dt, terms={"iae": 1.0}, params=exp.params)
    assert float(jax.jit(a)(exp.params)[0]) == float(jax.jit(b)(exp.params)[0])
    with pytest.raises(TypeError, match="Experiment"):
        rollout_loss(exp.system)
    # And it tunes a nested leaf.
    res = jc.tune(a, exp.params, ["controller.inner.kp", "controller.inner.kd"], steps=5, learning_rate=0.05)
    assert res.loss <= res.initial_loss


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(dt=0.0, steps=10), "dt"),
        (dict(dt=1e-3), "exactly one"),
        (dict(dt=1e-3, steps=10, horizon=1.0), "exactly one"),
        (dict(dt=1e-3, steps=0), "steps"),
        (dict(dt=1e-3, steps=10, control_period=1.5e-3), "control"),
    ],
)
def test_experiment_validates(kw, match):
    system = jc.closed_loop(first_order(1.0), jc.controllers.p(kp=1.0))
    with pytest.raises(jc.ExperimentError, match=match):
        jc.experiment(system, jc.signals.step(1.0), **kw)


@pytest.mark.slow
def test_analyze_and_zn_take_an_experiment():
    from jaxctrl import analysis
    from jaxctrl.tuning import ultimate_simulation

    t = tasks.load("third_order_p")
    a = analysis.analyze(t)
    b = analysis.analyze(t.system, t.params, t.reference, t_ref=t.horizon, control_period=t.control_period)
    assert a["poles"] == b["poles"] and a["stable"] == b["stable"]
    hand = jc.experiment(t.system, t.reference, dt=t.dt, steps=t.steps, params=t.params)
    u1 = ultimate_simulation(hand, n_sweep=8, rtol=1e-2)
    u2 = ultimate_simulation(t.system, t.params, t.reference, t.steps, t.dt, n_sweep=8, rtol=1e-2)
    assert u1.gain == u2.gain and u1.period == u2.period
    with pytest.raises(TypeError, match="Experiment"):
        analysis.analyze(t.system)
