"""Runtime faults: non-finite and diverging rollouts never crash a sweep or a tuning run and never
change their neighbours' numbers; ``simulate --check`` names the first non-finite value.

Faults are injected on purpose: a plant whose state becomes NaN from a chosen step on
(``k_nan``, a params leaf, so a sweep can poison some points and not others), gains that make
the loop diverge, and NaN gains set in the params pytree (past the task-file validation).
References: each point run alone (same program, batch of one) and each start tuned alone.
"""

from __future__ import annotations

import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import cli
from jaxctrl.sweeps import sweep

NAN_BLOCKS = '''
import jax.numpy as jnp
import jaxctrl as jc


def poisoned(a=-1.0, b=1.0, k_nan=1e9, x0=0.0):
    """x' = a x + b u (Euler); from physics step k_nan on the state is NaN."""
    f = jnp.result_type(float)

    def init(p):
        return (jnp.reshape(jnp.asarray(p["x0"], f), (1,)), jnp.zeros((), f))

    def step(p, s, u, d, dt):
        x, k = s
        x = x + dt * (p["a"] * x + p["b"] * (u + d))
        return (jnp.where(k + 1 >= p["k_nan"], jnp.nan, x), k + 1)

    def observe(p, s):
        return s[0]

    params = {k: jnp.asarray(v, f) for k, v in dict(a=a, b=b, k_nan=k_nan, x0=x0).items()}
    return jc.Plant(init, step, observe, params, 1, 1, "poisoned")
'''

TASK = """
name = "poisoned_pi"
[plant]
kind = "nanblocks:poisoned"
k_nan = 300.0
[controller]
kind = "pi"
kp = 3.0
ki = 1.0
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.01
horizon = 3.0
"""


@pytest.fixture
def poisoned_task(tmp_path, monkeypatch):
    (tmp_path / "nanblocks.py").write_text(NAN_BLOCKS)
    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / "poisoned.toml"
    path.write_text(textwrap.dedent(TASK))
    return path


def _point(ds, i):
    return {v: np.asarray(ds[v].values)[i] for v in ds.data_vars}


def _assert_same(a, b, rtol=0.0):
    for k in a:
        x, y = np.asarray(a[k], float), np.asarray(b[k], float)
        close = np.abs(x - y) <= rtol * np.abs(y)
        assert (close | (np.isnan(x) & np.isnan(y))).all(), (k, x, y)


def test_nan_points_never_poison_their_neighbours(poisoned_task):
    """Points whose state turns NaN at steps 1 and 150 sit between healthy ones: the sweep runs,
    the faulty points are marked unstable with masked metrics, and every healthy point's numbers
    equal those of a sweep of that point alone, bit for bit."""
    from jaxctrl import tasks

    task = tasks.load(poisoned_task)
    values = [500.0, 1.0, 600.0, 150.0, 700.0]  # a horizon of 300 steps: 500, 600, 700 never trip
    both = sweep(task, [{"path": "plant.k_nan", "values": values}], progress=False, variables=["ise", "iae"])
    st = both.stable.values
    assert st.tolist() == [True, False, True, False, True]
    assert np.isnan(both.ise.values[[1, 3]]).all() and np.isfinite(both.ise.values[st]).all()
    for i in (0, 2, 4):
        solo = sweep(task, [{"path": "plant.k_nan", "values": [values[i]]}], progress=False, variables=["ise", "iae"])
        _assert_same(_point(both, i), _point(solo, 0))


@pytest.mark.slow
def test_diverging_gains_never_poison_their_neighbours():
    """kp = -50 (diverges, caught by the guard) and kp = -1e30 (overflows to inf in one step)
    between healthy gains on x' = x + u under PI: the healthy points' numbers are those of the
    same sweep with healthy neighbours, bit for bit (same program), and of each point alone
    (a batch of one is another program: XLA rounds the float32 damping fit differently, 1e-4)."""
    system = jc.closed_loop(jc.plants.first_order(a=1.0, b=1.0), jc.controllers.pi(kp=3.0, ki=1.0))
    exp = jc.experiment(system, jc.signals.step(1.0), dt=0.01, steps=400, name="cheap")
    ds = sweep(exp, [{"path": "controller.kp", "values": [3.0, -50.0, 5.0, -1e30, 8.0]}], progress=False)
    assert ds.stable.values.tolist() == [True, False, True, False, True]
    clean = sweep(exp, [{"path": "controller.kp", "values": [3.0, 4.0, 5.0, 6.0, 8.0]}], progress=False)
    for i, kp in ((0, 3.0), (2, 5.0), (4, 8.0)):
        _assert_same(_point(ds, i), _point(clean, i))
        alone = sweep(exp, [{"path": "controller.kp", "values": [kp]}], progress=False)
        _assert_same(_point(ds, i), _point(alone, 0), rtol=1e-4)


@pytest.mark.slow
def test_tuning_with_a_start_that_goes_non_finite():
    """Three starts, one at kp = 1e30 (the first rollout overflows): the run completes, its
    best is finite, and the healthy starts' histories are those of a run with a healthy third
    start, bit for bit, and of their runs alone."""
    system = jc.closed_loop(jc.plants.first_order(a=-1.0, b=1.0), jc.controllers.pi(kp=1.0, ki=0.5))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    loss = jc.tuning.rollout_loss(system, ref, 300, 0.01, terms={"iae": 1.0}, params=params)
    paths = ["controller.kp", "controller.ki"]
    kw = dict(steps=20, bounds={"controller.kp": (1e-3, 1e31)})
    starts = {"controller.kp": np.array([1.0, 1e30, 2.0]), "controller.ki": np.array([0.5, 0.5, 1.0])}
    res = jc.tune(loss, params, paths, starts=starts, **kw)
    assert np.isfinite(res.loss) and res.best_start != 1
    assert np.all(np.isfinite(np.asarray(res.params["controller"]["kp"])))
    healthy = {"controller.kp": np.array([1.0, 1.5, 2.0]), "controller.ki": starts["controller.ki"]}
    ref_run = jc.tune(loss, params, paths, starts=healthy, **kw)
    for i in (0, 2):  # the same program with a healthy neighbour: bit for bit; alone: to rounding
        np.testing.assert_array_equal(res.history["loss"][i], ref_run.history["loss"][i])
        np.testing.assert_array_equal(res.starts["best_loss"][i], ref_run.starts["best_loss"][i])
        alone = jc.tune(loss, params, paths, starts={p: v[i : i + 1] for p, v in starts.items()}, **kw)
        np.testing.assert_allclose(res.history["loss"][i], alone.history["loss"][0], rtol=1e-5)


@pytest.mark.slow
def test_check_names_the_first_non_finite_value(poisoned_task, capsys):
    from jaxctrl import tasks

    task = tasks.load(poisoned_task)
    msg = cli.check_rollout(task)
    assert msg == "first non-finite value: state[0][0] = nan at step 300, t = 3.0 s"
    ok = task.set(task.params, "plant.k_nan", jnp.asarray(1e9, jnp.float32))
    assert cli.check_rollout(task, ok) is None
    bad_gain = task.set(ok, "controller.kp", jnp.asarray(jnp.nan, jnp.float32))
    assert cli.check_rollout(task, bad_gain).startswith(
        "first non-finite value: u (controller output)[0] = nan at step 0"
    )
    # The command: metrics as usual, the fault as one line on stderr, exit code 1.
    assert cli.main(["simulate", str(poisoned_task), "--check"]) == 1
    cap = capsys.readouterr()
    assert "stable" in cap.out
    assert cap.err.strip().splitlines() == [f"check: poisoned_pi: {msg}"]
    assert cli.main(["simulate", str(poisoned_task), "--check", "--set", "plant.k_nan=1e9"]) == 0
    assert "every state, input and output value is finite" in capsys.readouterr().out
