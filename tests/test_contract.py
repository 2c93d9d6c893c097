"""The contract every registered plant and controller keeps (DESIGN.md, core contract).

For each registered kind, on a built-in task that uses it (or a small task dict for a kind no
built-in task uses): one rollout vmapped over three gain sets equals three single rollouts; the
gradient of a rollout loss with respect to every float controller parameter is finite; new
parameter values do not retrace; the unbatched plant step and controller update give the same
under ``jax.jit`` as without it. The MJX kinds run the same checks on the 2-link arm (slow).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxctrl import registry, tasks

STEPS = 120  # physics steps of each rollout: the contract is about structure, not horizon

# Kinds that no built-in task uses, as small task tables.
EXTRA = {
    "double_integrator": {
        "plant": {"kind": "double_integrator"},
        "controller": {"kind": "pd", "kp": 4.0, "kd": 2.0},
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": 0.01, "horizon": 1.2},
    },
    "state_space": {
        "plant": {"kind": "state_space", "A": [[0.0, 1.0], [-2.0, -0.5]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]},
        "controller": {"kind": "pi", "kp": 2.0, "ki": 1.0},
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": 0.01, "horizon": 1.2},
    },
    "none": {
        "plant": {"kind": "first_order", "a": -1.0, "b": 1.0},
        "controller": {"kind": "none"},
        "reference": {"kind": "step", "value": 1.0},
        "disturbance": {"kind": "sine", "amplitude": 0.5, "frequency": 1.0},
        "sim": {"dt": 0.01, "horizon": 1.2},
    },
}
MJX_TASKS = {"mjx_arm": "arm2_pid", "joint_pid": "arm2_pid"}


def _cases():
    """``{kind: task name or EXTRA key}`` covering every registered plant and controller kind."""
    import tomllib

    cover = {}
    for path in sorted(tasks.tasks_dir().glob("*.toml")):
        cfg = tomllib.loads(path.read_text())
        if cfg["plant"]["kind"] == "mjx_arm":
            continue
        for section in ("plant", "controller"):
            cover.setdefault((section, cfg[section]["kind"]), path.stem)
    for name, cfg in EXTRA.items():
        for section in ("plant", "controller"):
            cover.setdefault((section, cfg[section]["kind"]), name)
    return cover


def _load(name):
    if name in EXTRA:
        task = tasks.build(EXTRA[name], name)
    else:
        task = tasks.load(name)
    n_sub = round((task.control_period or task.dt) / task.dt)
    steps = max(STEPS // n_sub, 4) * n_sub
    return task.replace(steps=steps)


def _gain_sets(cparams, n=3):
    """``n`` copies of the controller params with every float leaf scaled by 1, 1.1, 1.2."""
    scale = jnp.asarray([1.0 + 0.1 * i for i in range(n)])

    def one(x):
        x = jnp.asarray(x)
        if not jnp.issubdtype(x.dtype, jnp.floating):
            return jnp.broadcast_to(x, (n,) + x.shape)
        s = scale.reshape((n,) + (1,) * x.ndim).astype(x.dtype)
        x = jnp.broadcast_to(x, (n,) + x.shape)  # array leaves too (a policy's weights)
        return jnp.where(jnp.isfinite(x), x * s, x)

    return jax.tree.map(one, cparams)


def _float_leaves(tree):
    return jax.tree.map(lambda x: jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating), tree)


def check_contract(task):
    params = task.params
    cp0 = params["controller"]
    floats = _float_leaves(cp0)
    traces = []

    def run(cp):
        # A rollout loss and its gradient with respect to every float controller parameter.
        traces.append(1)

        def loss(c):
            c = jax.tree.map(lambda a, f, b: a if f else b, c, floats, cp0)
            res = task.run({**params, "controller": c}, record="both", metric_samples=16)
            y = res.trajectory.y
            return jnp.mean(jnp.where(jnp.isfinite(y), y, 0.0) ** 2), (y, res.metrics["ise"])

        (_, aux), g = jax.value_and_grad(loss, has_aux=True)(cp)
        return aux, g

    batch = _gain_sets(cp0)
    (ys, ises), gs = jax.jit(jax.vmap(run, axis_size=3))(batch)
    single = jax.jit(run)
    traces.clear()
    for i in range(3):
        (y, ise), g = single(jax.tree.map(lambda x, i=i: x[i], batch))
        np.testing.assert_allclose(np.asarray(ys[i]), np.asarray(y), rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(float(ises[i]), float(ise), rtol=2e-5, atol=1e-9)
        for path, a, b in zip(
            jax.tree_util.tree_leaves_with_path(g), jax.tree.leaves(gs), jax.tree.leaves(g), strict=True
        ):
            a, b = np.asarray(a)[i], np.asarray(b)
            if np.issubdtype(b.dtype, np.floating):
                where = f"controller{jax.tree_util.keystr(path[0])}"
                assert np.all(np.isfinite(b)), f"non-finite gradient at {where}"
                np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6, err_msg=where)
    assert len(traces) == 1, "new gain values retraced the rollout"

    # The unbatched plant step and controller update, jitted and not.
    plant, ctrl = task.system.plant, task.system.controller
    pp = plant.prepare(params["plant"], task.dt)
    x = plant.init(pp)
    y = plant.observe(pp, x)
    u = jnp.full((plant.nu,), 0.3, y.dtype)
    d = jnp.zeros((plant.nu,), y.dtype)
    for a, b in zip(
        jax.tree.leaves(plant.step(pp, x, u, d, task.dt)),
        jax.tree.leaves(jax.jit(plant.step, static_argnums=4)(pp, x, u, d, task.dt)),
        strict=True,
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
    cs = ctrl.init(cp0, y)
    ref = task.reference
    from jaxctrl import RefSample

    r = jnp.asarray(ref.value(params["reference"], jnp.asarray(0.5, y.dtype)), y.dtype)
    sample = RefSample(r, jnp.zeros_like(r), jnp.zeros_like(r))
    h = task.control_period or task.dt
    plain = ctrl.update(cp0, cs, sample, y, h)
    jitted = jax.jit(ctrl.update, static_argnums=4)(cp0, cs, sample, y, h)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)


CASES = _cases()


def _kinds_of(name):
    import tomllib

    cfg = EXTRA[name] if name in EXTRA else tomllib.loads((tasks.tasks_dir() / f"{name}.toml").read_text())
    return {("plant", cfg["plant"]["kind"]), ("controller", cfg["controller"]["kind"])}


# Tasks whose compile costs far more than another task with the same kinds (MPPI's vmapped
# samples, the navigator's rays): the cover takes them only for a kind no other task has.
HEAVY = {"mppi_pendulum_swingup", "coastal_navigator", "delay_smith", "third_order_p"}


def _cover(cases):
    """Few of the cases' tasks that together use every kind (greedy set cover, cheap tasks first)."""
    names = [p.stem for p in tasks.tasks_dir().glob("*.toml")] + list(EXTRA)
    by_task = {n: k for n in names if (k := _kinds_of(n)) <= set(cases)}
    left, chosen = set(cases), []
    while left:
        best = max(sorted(by_task), key=lambda n: (len(by_task[n] & left) > 0, n not in HEAVY, len(by_task[n] & left)))
        chosen.append(best)
        left -= by_task[best]
    return sorted(chosen)


COVER = _cover(CASES)
ANALYTIC = sorted(set(CASES.values()) | set(COVER))


def test_every_registered_kind_is_covered():
    missing = []
    for section in ("plant", "controller"):
        for kind in registry.kinds(section):
            if (section, kind) not in CASES and kind not in MJX_TASKS and not _is_arm_controller(kind):
                missing.append(f"{section} {kind!r}")
    assert not missing, f"no task checks the contract of {missing}: add one to EXTRA in tests/test_contract.py"


def _is_arm_controller(kind):
    entry = registry.lookup("controller", kind)
    return isinstance(entry.factory, str) and "model_based" in entry.factory


# Tasks that compile an optimiser or ray casts per update (20-30 s each on a 2-core CPU): their
# contract runs under -m slow; tests/test_hybrid.py keeps a cheap vmap check of the sequence
# in the default suite, tests/test_mpc.py the MPC's LQR, python-control and MPPI checks.
SLOW_CONTRACT = {"mpc_double_integrator", "mppi_pendulum_swingup", "coastal_navigator"}


@pytest.mark.parametrize(
    "name",
    [n if n in COVER and n not in SLOW_CONTRACT else pytest.param(n, marks=pytest.mark.slow) for n in ANALYTIC],
)
def test_contract(name):
    check_contract(_load(name))


@pytest.mark.slow
def test_contract_mjx_arm():
    check_contract(_load("arm2_pid").replace(steps=40))
