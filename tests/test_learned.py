"""The MLP policy controller (kind "mlp"): limits, gradients, batching, tuning of a weights group.

References: an explicit NumPy forward pass of the network; central finite differences of a
rollout loss in float64; single rollouts for the vmapped batch; the loss before tuning.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.controllers import learned
from jaxctrl.registry import ConfigError
from jaxctrl.tuning.loss import leaf_paths

FEATURES = ("error", "integral", "derivative", "reference")


def _loop(hidden=(6,), seed=0, steps=150, init_scale=1.0):
    plant = jc.plants.mass_spring_damper(m=1.0, b=0.5, k=2.0)
    ctrl = jc.controllers.mlp(
        hidden=hidden, features=FEATURES, u_min=-4.0, u_max=4.0, seed=seed, init_scale=init_scale, plant=plant
    )
    system = jc.closed_loop(plant, ctrl)
    return jc.experiment(system, jc.signals.step(1.0), dt=0.01, steps=steps)


def _numpy_policy(weights, x, lo, hi):
    h = np.asarray(x, float)
    for i in range(len(weights)):
        h = np.tanh(h @ np.asarray(weights[f"layer{i}"]["w"], float) + np.asarray(weights[f"layer{i}"]["b"], float))
    return 0.5 * (hi + lo) + 0.5 * (hi - lo) * h


def test_output_is_the_network_and_within_the_limits_for_any_weights():
    """Weights up to 1e6 (tanh saturated) and asymmetric per-channel ranges: u in [u_min, u_max];
    moderate weights: u equals the NumPy forward pass (float32, 1e-5)."""
    lo, hi = np.array([-1.0, 0.5]), np.array([3.0, 0.75])
    ctrl = learned.mlp(nu=2, ny=1, hidden=(5, 4), features=("error", "measurement", "derivative"), u_min=lo, u_max=hi)
    p0 = ctrl.params
    rng = np.random.default_rng(1)
    n = 64
    scales = 10.0 ** rng.uniform(-3, 6, n)
    batch = jax.tree.map(
        lambda w: jnp.asarray(rng.normal(size=(n,) + w.shape) * scales.reshape((n,) + (1,) * w.ndim), w.dtype),
        p0["weights"],
    )
    ys = jnp.asarray(rng.normal(size=(n, 1)) * 10.0, jnp.float32)
    ref = jc.RefSample(jnp.ones((1,)), jnp.zeros((1,)), jnp.zeros((1,)))

    def u_of(w, y):
        p = {**p0, "weights": w}
        s = ctrl.init(p, jnp.zeros((1,)))
        return ctrl.update(p, s, ref, y, 0.01)[0]

    u_of = jax.jit(u_of)
    u = np.asarray(jax.jit(jax.vmap(u_of))(batch, ys))
    assert np.all(np.isfinite(u))
    assert np.all(u >= lo) and np.all(u <= hi), (u.min(0), u.max(0))
    assert np.any(u == hi) and np.any(u == lo)  # huge weights reach the ends, not past them
    # Moderate weights: the exact forward pass. Features: e, y, -dy/dt = -(y - 0) / h.
    for i in range(4):
        w = jax.tree.map(lambda a, i=i: a[i] / scales[i], batch)
        y = float(ys[i, 0])
        x = np.array([1.0 - y, y, -y / 0.01])
        np.testing.assert_allclose(u_of(w, ys[i]), _numpy_policy(w, x, lo, hi), rtol=1e-5, atol=1e-6)


def test_seeded_initialisation_is_deterministic():
    a = learned.mlp(hidden=(8,), u_min=-1, u_max=1, seed=3).params["weights"]
    b = learned.mlp(hidden=(8,), u_min=-1, u_max=1, key=jax.random.key(3)).params["weights"]
    c = learned.mlp(hidden=(8,), u_min=-1, u_max=1, seed=4).params["weights"]
    for x, y, z in zip(jax.tree.leaves(a), jax.tree.leaves(b), jax.tree.leaves(c), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert x.shape == z.shape
    assert not np.allclose(np.asarray(a["layer0"]["w"]), np.asarray(c["layer0"]["w"]))
    # LeCun normal: std init_scale / sqrt(fan_in) (3 inputs, 4000 draws: 5 % band).
    w = jax.jit(lambda k: learned.init_weights(k, (3, 4000), init_scale=2.0))(jax.random.key(0))["layer0"]["w"]
    assert abs(float(jnp.std(w)) - 2.0 / np.sqrt(3)) < 0.05 * 2.0 / np.sqrt(3)


def test_vmapped_batch_equals_single_rollouts():
    exp = _loop(steps=60)
    ws = [_loop(seed=s, steps=60).params["controller"]["weights"] for s in range(3)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *ws)

    def run(w):
        p = {**exp.params, "controller": {**exp.params["controller"], "weights": w}}
        return exp.run(p, record="trajectory").trajectory.y

    yb = jax.jit(jax.vmap(run))(batch)
    one = jax.jit(run)
    for i, w in enumerate(ws):
        np.testing.assert_allclose(np.asarray(yb[i]), np.asarray(one(w)), rtol=2e-5, atol=1e-6)


def test_gradient_wrt_weights_matches_finite_differences(x64):
    """d(sum e^2 dt)/d(weights) along three random directions vs central differences, float64."""
    exp = _loop(hidden=(3,), steps=50)
    p0 = exp.params

    def loss(w):
        p = {**p0, "controller": {**p0["controller"], "weights": w}}
        y = exp.run(p, record="trajectory").trajectory.y
        return jnp.sum((1.0 - y) ** 2) * exp.dt

    w0 = p0["controller"]["weights"]
    vg = jax.jit(jax.value_and_grad(loss))  # one program for the gradient and the differences
    _, g = vg(w0)
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(3):
        v = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), w0)
        f_plus = vg(jax.tree.map(lambda a, b: a + eps * b, w0, v))[0]
        f_minus = vg(jax.tree.map(lambda a, b: a - eps * b, w0, v))[0]
        fd = (f_plus - f_minus) / (2 * eps)
        ad = sum(jnp.vdot(a, b) for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(v), strict=True))
        np.testing.assert_allclose(float(ad), float(fd), rtol=1e-6, atol=1e-9)
        assert abs(float(ad)) > 1e-6  # the direction matters: not a zero gradient


@pytest.mark.slow
def test_tuning_a_weights_group_lowers_the_loss():
    exp = _loop(hidden=(6,), steps=150, init_scale=0.5)
    loss = jc.tuning.rollout_loss(exp, terms={"iae": 1.0, "effort": 1e-3})
    res = jc.tune(loss, exp.params, ["controller.weights"], steps=30, learning_rate=0.05)
    assert sorted(res.best) == leaf_paths(exp.params, "controller.weights")
    assert len(res.best) == 4
    assert res.loss < 0.7 * res.initial_loss, (res.initial_loss, res.loss)
    assert res.info["mode"] == "reverse"  # 37 numbers


def test_task_tune_table_expands_the_weights_group():
    from jaxctrl.commands import tune as cmd

    task = tasks.load("mlp_vs_pid")
    cfg = {"params": ["controller.weights"], "bounds": {"controller.weights": [-5.0, 5.0]}}
    spec = cmd.parse(task, cfg)
    want = ["controller.weights.layer0.b", "controller.weights.layer0.w", "controller.weights.layer1.b"]
    assert spec.paths == [*want, "controller.weights.layer1.w"]
    assert spec.task_paths == spec.paths
    assert set(spec.bounds) == set(spec.paths)
    n = sum(np.size(learned_leaf) for learned_leaf in jax.tree.leaves(task.params["controller"]["weights"]))
    assert n == 4 * 16 + 16 + 16 + 1
    with pytest.raises(ConfigError, match="each parameter once"):
        cmd.parse(task, {"params": ["controller.weights", "controller.weights.layer0.w"]})


@pytest.mark.parametrize(
    ("change", "field", "text"),
    [
        ({"features": ["error", "speed"]}, "features", "unknown feature 'speed'"),
        ({"hidden": [16, 0]}, "hidden", "integers from 1 to 4096"),
        ({"u_max": float("inf")}, "u_max", "finite"),
        ({"u_min": 4.0}, "u_max", "u_min < u_max"),
    ],
)
def test_bad_fields_name_the_field(change, field, text):
    kw = {"u_min": -4.0, "u_max": 4.0, **change}
    with pytest.raises(ConfigError, match=text) as info:
        learned.mlp(**kw)
    assert info.value.field == field


def test_task_without_a_range_names_the_field():
    cfg = tasks.read_config(tasks.resolve("mlp_vs_pid"))
    del cfg["actuator"]
    with pytest.raises(ConfigError, match=r"^t\.toml: controller\.u_min: missing"):
        tasks.build(cfg, "t.toml")
