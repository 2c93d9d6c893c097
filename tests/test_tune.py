"""Gradient tuning: gradients vs finite differences, known optima, multi-start, guard, resume, CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import cli, tasks
from jaxctrl.tuning.loss import get_path, set_path


def _msd_pid():
    plant = jc.plants.mass_spring_damper(m=1.0, b=2.0, k=4.0)
    system = jc.closed_loop(plant, jc.controllers.pid(kp=10.0, ki=2.0, kd=3.0))
    ref = jc.signals.step(1.0)
    return system, ref, jc.default_params(system, ref)


def _central(f, x, h):
    g = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = h * max(1.0, abs(x.flat[i]))
        g.flat[i] = (f(x + e) - f(x - e)) / (2 * e.flat[i])
    return g


@pytest.mark.parametrize(
    "terms",
    [
        {"ise": 1.0, "itae": 0.5},
        pytest.param({"iae": 1.0, "overshoot": 0.02, "settling_time": 0.5}, marks=pytest.mark.slow),
    ],
)
def test_gradient_matches_central_differences(x64, terms):
    system, ref, params = _msd_pid()
    loss = jc.tuning.rollout_loss(system, ref, 600, 2e-3, terms=terms)
    names = ("kp", "ki", "kd")

    def f(g):
        p = params
        for n, v in zip(names, g, strict=True):
            p = set_path(p, f"controller.{n}", v)
        return loss(p)[0]

    g0 = jnp.asarray([10.0, 2.0, 3.0])
    rev = np.asarray(jax.jit(jax.grad(f))(g0))
    fwd = np.asarray(jax.jit(jax.jacfwd(f))(g0))
    fd = _central(lambda x: float(jax.jit(f)(jnp.asarray(x))), np.asarray(g0), 1e-6)
    np.testing.assert_allclose(rev, fd, rtol=2e-5, atol=1e-9)
    np.testing.assert_allclose(fwd, rev, rtol=1e-9, atol=1e-12)


@pytest.mark.slow  # four float64 compiles (about 25 s on 2 cores)
def test_checkpointed_gradient_equals_plain(x64):
    """The segmented, rematerialised trajectory loop gives the plain loop's gradient."""
    system, ref, params = _msd_pid()
    grads = []
    for ckpt in (True, False):
        loss = jc.tuning.rollout_loss(system, ref, 700, 1e-3, terms={"overshoot": 1.0}, checkpoint=ckpt)
        grads.append(jax.grad(lambda kp, loss=loss: loss(set_path(params, "controller.kp", kp))[0])(10.0))
    np.testing.assert_allclose(float(grads[0]), float(grads[1]), rtol=1e-12)


@pytest.fixture(scope="module")
def fopdt_iae():
    plant = jc.plants.fopdt(gain=1.0, tau=1.0, delay=0.5, dt=0.01)
    system = jc.closed_loop(plant, jc.controllers.pi(kp=1.0, ki=1.0))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    return system, ref, params, jc.tuning.rollout_loss(system, ref, 2000, 0.01, terms={"iae": 1.0})


def test_tuning_reaches_the_dense_grid_optimum(fopdt_iae):
    """The IAE-optimal PI of exp(-0.5 s) / (s + 1): gradient tuning from SIMC's setting matches
    the best of a 61 x 61 grid of the same simulation (and is no worse than it)."""
    system, ref, params, loss = fopdt_iae
    kps, kis = np.linspace(0.8, 1.8, 61), np.linspace(0.6, 1.6, 61)
    KP, KI = (a.ravel() for a in np.meshgrid(kps, kis, indexing="ij"))

    def at(kp, ki):
        return loss(set_path(set_path(params, "controller.kp", kp), "controller.ki", ki))[0]

    grid = np.asarray(jax.jit(jax.vmap(at))(jnp.asarray(KP, jnp.float32), jnp.asarray(KI, jnp.float32)))
    i = int(np.argmin(grid))
    res = jc.tune(loss, params, ["controller.kp", "controller.ki"], steps=100, learning_rate=0.05)
    assert res.loss <= 1.02 * grid[i]
    assert res.loss <= grid[i] * (1 + 1e-4)  # a continuous optimum is no worse than a grid point
    assert abs(float(res.best["controller.kp"]) - KP[i]) < 2 * (kps[1] - kps[0])
    assert abs(float(res.best["controller.ki"]) - KI[i]) < 2 * (kis[1] - kis[0])
    assert res.initial_loss > res.loss and res.info["rejected"] == 0
    assert res.history["loss"].shape == (1, 100) and np.all(np.isfinite(res.history["grad_norm"]))


@pytest.mark.slow
def test_multistart_equals_separate_runs(fopdt_iae):
    system, ref, params, loss = fopdt_iae
    paths = ["controller.kp", "controller.ki"]
    starts = {
        "controller.kp": np.array([0.6, 1.0, 2.0], np.float32),
        "controller.ki": np.array([0.4, 1.0, 0.8], np.float32),
    }
    kw = {"steps": 20, "learning_rate": 0.05}
    multi = jc.tune(loss, params, paths, starts=starts, **kw)
    for i in range(3):
        one = jc.tune(loss, params, paths, starts={p: v[i : i + 1] for p, v in starts.items()}, **kw)
        np.testing.assert_allclose(multi.history["loss"][i], one.history["loss"][0], rtol=1e-4)
        for p in paths:
            np.testing.assert_allclose(multi.starts["best"][p][i], one.best[p], rtol=1e-4)
    assert multi.best_start == int(np.argmin(multi.starts["best_loss"]))


@pytest.mark.slow
def test_unstable_start_never_gives_nan():
    """P control of 1 / (s + 1)^3 (ultimate gain 8) started at kp = 30: the loop blows up, the
    guard freezes it, and tuning walks back into the stable region without a NaN."""
    plant = jc.plants.transfer_function([1.0], [1.0, 3.0, 3.0, 1.0])
    system = jc.closed_loop(plant, jc.controllers.p(kp=30.0))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    loss = jc.tuning.rollout_loss(system, ref, 1000, 0.02, terms={"ise": 1.0})
    assert not bool(jax.jit(loss)(params)[1]["stable"])
    res = jc.tune(loss, params, ["controller.kp"], steps=40, learning_rate=0.1)
    kp = res.starts["best"]["controller.kp"]
    assert np.all(np.isfinite(kp)) and np.all(kp > 0)
    assert np.all(np.isfinite(res.history["grad_norm"]))
    assert bool(res.starts["stable"][0]) and float(res.best["controller.kp"]) < 8.0
    assert res.loss < res.initial_loss


def test_guard_rejects_non_finite_steps_and_backs_off():
    params = {"controller": {"kp": jnp.asarray(1.0)}}

    def loss(p):
        kp = p["controller"]["kp"]
        return jnp.where(kp > 2.0, jnp.nan, (kp - 3.0) ** 2)

    res = jc.tune(loss, params, ["controller.kp"], steps=40, learning_rate=0.3, normalize=False, clip=None)
    acc = res.history["accepted"][0]
    assert not acc.all() and acc[0]
    assert np.min(res.history["lr_scale"][0]) < 1.0
    kp = float(res.best["controller.kp"])
    assert np.isfinite(kp) and 1.5 < kp <= 2.0 and np.isfinite(res.loss)
    assert res.info["rejected"] == int((~acc).sum())


def test_resume_after_kill_equals_uninterrupted(tmp_path, fopdt_iae):
    system, ref, params, loss = fopdt_iae
    paths = ["controller.kp", "controller.ki"]
    kw = {"steps": 30, "learning_rate": 0.05, "starts": 2, "chunk": 10}
    full = jc.tune(loss, params, paths, **kw)
    ckpt = tmp_path / "checkpoint.npz"

    def kill(it, hist):
        if it == 20:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        jc.tune(loss, params, paths, checkpoint_path=ckpt, callback=kill, **kw)
    resumed = jc.tune(loss, params, paths, checkpoint_path=ckpt, **kw)
    assert resumed.info["resumed_from"] == 20
    np.testing.assert_array_equal(resumed.history["loss"], full.history["loss"])
    for p in paths:
        np.testing.assert_array_equal(resumed.best[p], full.best[p])
    with pytest.raises(ValueError, match="another tuning run"):
        jc.tune(loss, params, paths, checkpoint_path=ckpt, **{**kw, "learning_rate": 0.1})


def test_second_call_with_new_values_does_not_retrace(fopdt_iae):
    system, ref, params, inner = fopdt_iae
    traces = []

    def loss(p):
        traces.append(1)
        return inner(p)

    loss.has_aux = True
    paths = ["controller.kp", "controller.ki"]
    jc.tune(loss, params, paths, steps=10)
    n = len(traces)
    p2 = set_path(params, "controller.kp", 1.3)
    jc.tune(loss, p2, paths, steps=10, bounds={"controller.kp": (0.5, 3.0)})
    assert len(traces) == n


def test_vector_gain_and_scalar_bounds(fopdt_iae):
    """A leaf of any shape is tuned; bounds may be scalars applied to every entry."""
    params = {"controller": {"k": jnp.asarray([1.0, 2.0, 3.0])}}

    def loss(p):
        return jnp.sum((p["controller"]["k"] - jnp.asarray([0.5, 5.0, 3.0])) ** 2)

    res = jc.tune(loss, params, ["controller.k"], steps=150, learning_rate=0.1, bounds={"controller.k": (0.8, 4.0)})
    np.testing.assert_allclose(res.best["controller.k"], [0.8, 4.0, 3.0], atol=2e-2)


def test_scenarios_and_reductions():
    """A robust loss is the reduction of the separate rollouts' losses: mean, smooth max, cvar."""
    system, ref, params = _msd_pid()
    masses = [0.5, 1.0, 2.0]
    robust = jc.tuning.rollout_loss(system, ref, 800, 1e-3, scenarios={"plant.m": masses})
    single = jax.jit(jc.tuning.rollout_loss(system, ref, 800, 1e-3))
    each = np.array([float(single(set_path(params, "plant.m", m))[0]) for m in masses])
    value, aux = jax.jit(robust)(params)
    np.testing.assert_allclose(np.asarray(aux["scenario_loss"]), each, rtol=1e-5)
    np.testing.assert_allclose(float(value), each.mean(), rtol=1e-5)
    losses = jnp.asarray(each)
    smax = float(jc.tuning.reduce_scenarios(losses, "max"))
    assert each.mean() <= smax <= each.max() * (1 + 1e-6)
    np.testing.assert_allclose(
        float(jc.tuning.reduce_scenarios(losses, "max", temperature=1e-3)), each.max(), rtol=1e-2
    )
    np.testing.assert_allclose(float(jc.tuning.reduce_scenarios(losses, "cvar", alpha=0.2)), each.max(), rtol=1e-6)
    top2 = np.sort(each)[-2:].mean()
    np.testing.assert_allclose(float(jc.tuning.reduce_scenarios(losses, "cvar", alpha=0.5)), top2, rtol=1e-6)
    table = jc.tuning.scenario_table({"plant.m": masses, "plant.b": [1.0, 2.0]}, params)
    assert table["plant.m"].shape == (6,) and sorted(set(table["plant.b"].tolist())) == [1.0, 2.0]


@pytest.mark.slow
def test_smooth_terms_track_the_exact_metrics(x64):
    """Smooth overshoot and settling time (the loss's) against the exact step metrics of the same
    trajectory: an underdamped loop with about 30 % overshoot."""
    plant = jc.plants.mass_spring_damper(m=1.0, b=1.6, k=4.0)
    system = jc.closed_loop(plant, jc.controllers.p(kp=4.0))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    res = jc.rollout(system, params, ref, 5000, 2e-3, record="both")
    tr = res.trajectory
    os_s = float(jc.tuning.loss.smooth_overshoot(tr.y, 5000, 0.01)[0])
    ts_s = float(jc.tuning.loss.smooth_settling_time(tr.y, 2e-3, 5000, 0.1)[0])
    ts_0 = float(jc.tuning.loss.smooth_settling_time(tr.y, 2e-3, 5000, 1e-4)[0])
    os_x, ts_x = float(res.metrics["overshoot"][0]), float(res.metrics["settling_time"][0])
    assert os_x > 10
    assert abs(os_s - os_x) < 0.05
    assert abs(ts_0 - ts_x) <= 2.5e-3  # the exact last exit in the limit (one sample)
    assert abs(ts_s - ts_x) < 0.05 * ts_x


def test_errors_name_what_is_wrong(fopdt_iae):
    system, ref, params, loss = fopdt_iae
    with pytest.raises(KeyError, match="controller has no entry 'kq'"):
        jc.tune(loss, params, ["controller.kq"])
    with pytest.raises(ValueError, match="did you mean .*'adam'"):
        jc.tune(loss, params, ["controller.kp"], optimizer="adma")
    with pytest.raises(ValueError, match="not a grid"):
        jc.tune(loss, params, ["controller.kp", "controller.ki"], starts=10, init="grid")
    with pytest.raises(ValueError, match="did you mean 'settling_time'"):
        jc.tuning.rollout_loss(system, ref, 100, 0.01, terms={"settle_time": 1.0})
    with pytest.raises(ValueError, match="log parameterisation needs positive"):
        jc.tune(loss, set_path(params, "controller.kp", -1.0), ["controller.kp"], parameterization="log")


def test_initial_points():
    params = {"c": {"a": jnp.asarray(2.0), "b": jnp.asarray(-1.0)}}
    pts = jc.tuning.initial_points(params, ["c.a", "c.b"], 9, method="grid", bounds={"c.a": (1.0, 4.0)})
    assert sorted(set(np.round(pts["c.a"], 6).tolist())) == [1.0, 2.0, 4.0]  # log-spaced in the bounds
    rnd = jc.tuning.initial_points(params, ["c.a", "c.b"], 16, method="sobol")
    assert rnd["c.a"][0] == 2.0 and rnd["c.b"][0] == -1.0  # the first start is params0
    assert np.all((rnd["c.a"] >= 0.2) & (rnd["c.a"] <= 20.0))


# ------------------------------------------------------------------------------------------
# Task files and the command line.


def test_cli_tune_writes_outputs_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["tune", "tune_fopdt_pi_iae", "--out", str(out), "--steps", "10", "--no-progress", "--set", "sim.horizon=6"]
    assert cli.main(argv) == 0
    first = json.loads((out / "tuned.json").read_text())
    assert set(first["best"]) == {"controller.kp", "controller.ki"}
    assert first["loss"] < first["initial_loss"] and len(first["history"]["loss"]) == 10
    assert first["metrics_after"]["iae"] < first["metrics_before"]["iae"]
    for name in ("loss.png", "response.png", "history.npz", "checkpoint.npz"):
        assert (out / name).stat().st_size > 0
    assert "controller.kp" in capsys.readouterr().out
    assert cli.main(argv + ["--json"]) == 0  # a rerun resumes the finished checkpoint
    again = json.loads(capsys.readouterr().out)
    assert again["run"]["resumed_from"] == 10 and again["best"] == first["best"]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("tune.stpes=3", "tune.stpes: unknown key (did you mean 'steps'"),
        ("tune.optimizer='adma'", "or 'adam'"),
        ("tune.params=['controller.kq']", "controller.kq"),
        ("tune.loss={iea = 1.0}", "tune.loss.iea: unknown term (did you mean"),
        ("tune.bounds={'controller.kd' = [0.1, 1.0]}", "tune.bounds.controller.kd: not a tuned parameter"),
        ("tune.learning_rate=-1", "tune.learning_rate: expected a positive number"),
        ("tune.reduce='worst'", "tune.reduce: expected one of"),
        ("tune.ms_max=0.9", "tune.ms_max: expected a number > 1"),
        ("tune.params=['sim.dt']", "static"),
    ],
)
def test_cli_tune_errors(tmp_path, capsys, override, message):
    rc = cli.main(["tune", "tune_fopdt_pi_iae", "--out", str(tmp_path), "--set", override, "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "tune_fopdt_pi_iae.toml" in err and "Traceback" not in err


def test_task_without_tune_section(tmp_path, capsys):
    assert cli.main(["tune", "deadtime_fopdt_pi", "--out", str(tmp_path)]) == 2
    assert "[tune]: missing section" in capsys.readouterr().err


@pytest.mark.slow  # a step test, a tuning run and the report's compiles (about 12 s on 2 cores)
def test_rule_start_is_the_rule(tmp_path):
    from jaxctrl.commands import tune as T

    task = tasks.load("tune_fopdt_pi_iae", ["tune.init='simc'", "tune.steps=2"])
    spec = T.parse(task)
    gains = T.rule_gains(task, "simc")
    rc = jc.tuning.step_test(task.system, task.params, task.steps, task.dt)
    want = jc.tuning.simc(rc.process_gain, rc.dead_time, rc.time_constant)["PI"]
    np.testing.assert_allclose([gains["kp"], gains["ki"]], [want.kp, want.ki], rtol=1e-9)
    res, report = T.tune_task(task, spec)
    np.testing.assert_allclose(report["starts"][0]["initial"]["controller.kp"], want.kp, rtol=1e-5)
    assert float(get_path(res.params, "controller.kp")) > 0


@pytest.mark.slow  # about 40 s of MJX compiles on 2 cores; test_mjx checks the plain rollout's gradient by default
def test_mjx_arm_tuning_gradient_matches_central_differences(x64):
    """The tuning loss of an MJX arm (checkpointed reverse mode, as tune uses for many gains)
    against central differences, then three tuning steps that lower it (one compile each)."""
    pytest.importorskip("mujoco.mjx")
    from jaxctrl.controllers import model_based as MB
    from jaxctrl.plants import mjx as P

    plant = P.mjx_arm("arm1", x0=[-0.5, 0.0])
    system = jc.closed_loop(plant, MB.joint_pid(plant, kp=20.0, ki=0.0, kd=2.0))
    ref = jc.signals.constant([0.3])
    params = jc.default_params(system, ref)
    loss = jc.tuning.rollout_loss(system, ref, 300, 1e-3, terms={"ise": 1.0, "effort": 1e-3})

    def f(g):
        p = set_path(set_path(params, "controller.kp", g[0:1]), "controller.kd", g[1:2])
        return loss(p)[0]

    vg = jax.jit(jax.value_and_grad(f))
    g0 = jnp.asarray([20.0, 2.0])
    _, grad = vg(g0)
    h = 1e-5 * np.asarray(g0)
    fd = np.array([(vg(g0.at[i].add(h[i]))[0] - vg(g0.at[i].add(-h[i]))[0]) / (2 * h[i]) for i in range(2)])
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-5)


@pytest.mark.slow
def test_migo_reaches_the_most_integral_gain_under_ms():
    """tune_migo_pi (maximise ki subject to Ms <= 1.4) against a dense kp grid of the largest ki
    that meets the constraint (bisection on ki per kp, the same Ms on the same frequencies)."""
    from jaxctrl import analysis as A
    from jaxctrl.commands import tune as T
    from jaxctrl.tuning import frequency as F

    task = tasks.load("tune_migo_pi")
    spec = T.parse(task)
    res = jc.tune(T.build_loss(task, spec), task.params, spec.paths, steps=spec.steps, learning_rate=0.03)
    sys_, p0 = task.system, task.params
    w = jnp.asarray(F.frequency_grid(sys_, p0, task.reference))

    def ms(kp, ki):
        return F.sensitivity_peak(sys_, set_path(set_path(p0, "controller.kp", kp), "controller.ki", ki), w)

    kps = jnp.linspace(0.3, 1.0, 71)
    lo, hi = jnp.zeros_like(kps), jnp.full_like(kps, 3.0)
    f = jax.jit(jax.vmap(ms))
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        ok = f(kps, mid) <= 1.4
        lo, hi = jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)
    ki_best = float(jnp.max(lo))
    ki = float(res.best["controller.ki"])
    assert 0.98 * ki_best <= ki <= 1.02 * ki_best
    assert A.margins(A.loop_of(sys_, res.params, task.reference)).ms <= 1.41


def test_docs_list_every_tune_key():
    from pathlib import Path

    from jaxctrl.commands.tune import TUNE_KEYS
    from jaxctrl.tuning.loss import TERMS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "tuning.md").read_text()
    missing = [k for k in (*TUNE_KEYS, *TERMS) if f"`{k}`" not in doc]
    assert not missing, f"docs/tuning.md does not document {missing}"
