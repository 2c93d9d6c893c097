"""Linear analysis: poles, Routh-Hurwitz, margins, damping classes, linearisation, CLI, figures.

References: python-control (poles of the feedback loop, stability_margins, evalfr) on a seeded
family of random stable and unstable plants under the PID family; closed forms for dead-time
margins and for the pendulum / joint linearisation; np.roots for Routh-Hurwitz; simulated step
responses classified by jaxctrl.metrics for the damping classes.
"""

import json
import math

import control
import jax
import numpy as np
import pytest
from scipy.optimize import brentq, linear_sum_assignment

import jaxctrl as jc
from jaxctrl import analysis as A
from jaxctrl import cli
from jaxctrl.analysis.frequency import _delay_free
from jaxctrl.commands.analysis import ANALYZE_KEYS


def tf_loop(num, den, kp, ki=0.0, kd=0.0, tf=0.0, delay=0.0, dt=None):
    """System + params of a transfer-function plant under a PID (through the public API)."""
    plant = jc.plants.transfer_function(num=num, den=den, delay=delay, dt=dt)
    ctrl = jc.controllers.pid(kp=kp, ki=ki, kd=kd, derivative_filter=tf)
    system = jc.closed_loop(plant, ctrl)
    ref = jc.signals.step(1.0)
    return system, jc.default_params(system, ref), ref


def control_loop(num, den, kp, ki, kd, tf):
    s = control.tf("s")
    c = kp + (ki / s if ki else 0) + (kd * s / (tf * s + 1) if kd else 0)
    return c * control.tf(num, den)


def match(a, b):
    """Max relative distance between two root sets after an optimal pairing."""
    a, b = np.asarray(a, complex), np.asarray(b, complex)
    assert a.size == b.size, (a, b)
    cost = np.abs(a[:, None] - b[None, :]) / np.maximum(1.0, np.abs(a[:, None]))
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j])) if a.size else 0.0


def random_family(seed=6, n=40):
    """Seeded plants (orders 1-4, some with right-half-plane poles) under P / PI / PD / PID."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        order = int(rng.integers(1, 5))
        poles = []
        while len(poles) < order:
            if order - len(poles) >= 2 and rng.random() < 0.5:
                re, im = -rng.uniform(0.2, 4.0), rng.uniform(0.3, 4.0)
                poles += [complex(re, im), complex(re, -im)]
            else:
                poles.append(complex(-rng.uniform(0.1, 5.0)))
        poles = np.array(poles)
        if i % 2:  # open-loop unstable: mirror one real pole or one pair
            k = int(rng.integers(0, order))
            poles = np.where(poles.real == poles[k].real, -poles.real + 1j * poles.imag, poles)
        den = np.real(np.poly(poles))
        nz = int(rng.integers(0, order))
        num = rng.uniform(0.3, 4.0) * np.real(np.poly(rng.uniform(-5.0, 5.0, nz))) * rng.choice([-1.0, 1.0])
        kind = ("p", "pi", "pd", "pid")[i % 4]
        kp = rng.uniform(0.1, 8.0)
        ki = rng.uniform(0.1, 4.0) if "i" in kind else 0.0
        kd = rng.uniform(0.05, 1.5) if "d" in kind else 0.0
        tf = rng.uniform(0.01, 0.2) if kd else 0.0
        out.append((num, den, kp, ki, kd, tf))
    return out


FAMILY = random_family()


def test_family_covers_stable_and_unstable():
    n_ol_unstable = sum(np.any(np.roots(den).real > 0) for _, den, *_ in FAMILY)
    n_cl_unstable = 0
    for num, den, kp, ki, kd, tf in FAMILY:
        n_cl_unstable += not np.all(control.feedback(control_loop(num, den, kp, ki, kd, tf), 1).poles().real < 0)
    assert n_ol_unstable >= 15 and 8 <= n_cl_unstable <= 32


@pytest.mark.parametrize("case", range(len(FAMILY)))
def test_poles_margins_match_python_control(case):
    num, den, kp, ki, kd, tf = FAMILY[case]
    system, params, ref = tf_loop(num, den, kp, ki, kd, tf)
    out = A.analyze(system, params, ref)
    # The oracle sees the same (float32-rounded) numbers the params hold.
    pp, pc = params["plant"], params["controller"]
    num, den = np.asarray(pp["num"], float), np.asarray(pp["den"], float)
    kp, ki, kd, tf = (float(pc[k]) for k in ("kp", "ki", "kd", "derivative_filter"))
    L = control_loop(num, den, kp, ki, kd, tf)
    # Closed-loop poles: roots of 1 + L, relative 1e-6.
    ref_poles = control.feedback(L, 1).poles()
    ours = np.array([complex(re, im) for re, im in out["poles"]])
    assert match(ours, ref_poles) < 1e-6
    assert out["stable"] == bool(np.all(ref_poles.real < 0))
    # Routh-Hurwitz: sign changes = right-half-plane roots.
    rh = out["routh"]
    assert rh["sign_changes"] == int(np.sum(ref_poles.real > 0))
    assert (rh["verdict"] == "stable") == out["stable"]
    # Margins and crossover frequencies, relative 1e-6 (python-control's choice of crossing).
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(L)
    for ours_v, ref_v in (
        (out["gain_margin"], gm),
        (out["phase_crossover_frequency"], wpc),
        (out["phase_margin"], pm),
        (out["gain_crossover_frequency"], wgc),
    ):
        if math.isfinite(ref_v):
            assert ours_v == pytest.approx(ref_v, rel=1e-6, abs=1e-9)
        else:
            assert not math.isfinite(ours_v)
    # Ms: python-control's interior minimum of |1 + L|; ours also takes w -> 0, inf into account.
    if math.isfinite(sm) and sm > 0:
        assert out["ms"] >= 1.0 / sm * (1 - 1e-7)
        if math.isfinite(out["model"]["ms_frequency"]) and out["model"]["ms_frequency"] > 0:
            assert out["ms"] == pytest.approx(1.0 / sm, rel=1e-6)


def test_frequency_response_matches_evalfr(x64):
    num, den, kp, ki, kd, tf = [1.0, 2.0], [1.0, 3.0, 5.0, 2.0], 2.0, 1.5, 0.4, 0.05
    system, params, ref = tf_loop(num, den, kp, ki, kd, tf)
    loop = A.loop_of(system, params, ref)
    w = np.geomspace(1e-2, 1e3, 50)
    L = control_loop(num, den, kp, ki, kd, tf)
    np.testing.assert_allclose(A.frequency_response(loop, w), L(1j * w), rtol=1e-10)


def test_state_space_and_msd_match_python_control(x64):
    # Mass-spring-damper under PID via its state-space model (ss2tf path).
    plant = jc.plants.mass_spring_damper(m=2.0, b=1.0, k=3.0)
    system = jc.closed_loop(plant, jc.controllers.pid(kp=5.0, ki=2.0, kd=1.0, derivative_filter=0.02))
    ref = jc.signals.step(1.0)
    out = A.analyze(system, jc.default_params(system, ref), ref)
    L = control_loop([1.0], [2.0, 1.0, 3.0], 5.0, 2.0, 1.0, 0.02)
    assert match([complex(*p) for p in out["poles"]], control.feedback(L, 1).poles()) < 1e-6
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(L)
    assert out["phase_margin"] == pytest.approx(pm, rel=1e-6)
    assert out["gain_crossover_frequency"] == pytest.approx(wgc, rel=1e-6)


def test_third_order_closed_forms(x64):
    # 1/(s+1)^3 under kp: char poly s^3 + 3 s^2 + 3 s + 1 + kp; phase crossover sqrt(3),
    # gain margin 8 / kp; at kp = 8 the poles are -3 and +-j sqrt(3).
    system, params, ref = tf_loop([1.0], [1.0, 3.0, 3.0, 1.0], 4.0)
    out = A.analyze(system, params, ref)
    np.testing.assert_allclose(out["characteristic_polynomial"], [1.0, 3.0, 3.0, 5.0], rtol=1e-12)
    assert out["gain_margin"] == pytest.approx(2.0, rel=1e-10)
    assert out["phase_crossover_frequency"] == pytest.approx(math.sqrt(3.0), rel=1e-10)
    assert out["classification"] == "underdamped"
    p8 = tf_loop([1.0], [1.0, 3.0, 3.0, 1.0], 8.0)
    out8 = A.analyze(*p8)
    assert out8["classification"] == "oscillating" and not out8["stable"]
    assert out8["routh"]["verdict"] == "marginally_stable"
    assert match([complex(*p) for p in out8["poles"]], [-3.0, 1j * math.sqrt(3), -1j * math.sqrt(3)]) < 1e-9
    loop = A.loop_of(*tf_loop([1.0], [1.0, 3.0, 3.0, 1.0], 1.0))
    assert A.critical_gain(loop) == pytest.approx(8.0, rel=1e-8)


def test_dead_time_margins_closed_form(x64):
    # P on K e^{-theta s} / (tau s + 1): |L| = 1 at w_c = sqrt((kp K)^2 - 1) / tau,
    # PM = 180 - atan(w_c tau) - w_c theta; phase crossover atan(w tau) + w theta = pi.
    K, tau, theta, kp = 1.5, 2.0, 0.4, 3.0
    plant = jc.plants.fopdt(gain=K, tau=tau, delay=theta, dt=1e-3)
    system = jc.closed_loop(plant, jc.controllers.p(kp=kp))
    ref = jc.signals.step(1.0)
    out = A.analyze(system, jc.default_params(system, ref), ref)
    wc = math.sqrt((kp * K) ** 2 - 1.0) / tau
    pm = 180.0 - math.degrees(math.atan(wc * tau) + wc * theta)
    w180 = brentq(lambda w: math.atan(w * tau) + w * theta - math.pi, 1e-6, math.pi / theta)
    gm = math.sqrt(1.0 + (w180 * tau) ** 2) / (kp * K)
    assert out["gain_crossover_frequency"] == pytest.approx(wc, rel=1e-9)
    assert out["phase_margin"] == pytest.approx(pm, rel=1e-9)
    assert out["phase_crossover_frequency"] == pytest.approx(w180, rel=1e-9)
    assert out["gain_margin"] == pytest.approx(gm, rel=1e-9)
    # Ms by brute force on a fine grid with the exact delay.
    w = np.linspace(1e-3, 50.0, 400_001)
    L = kp * K * np.exp(-1j * w * theta) / (1j * w * tau + 1.0)
    assert out["ms"] == pytest.approx(np.max(1.0 / np.abs(1.0 + L)), rel=1e-6)
    assert out["model"]["pade_order"] == 4 and "Pade" in out["model"]["delay_model"]


def test_dead_time_pade_poles_near_exact_roots(x64):
    # Dominant Pade [4/4] poles vs the roots of the exact quasi-polynomial den + num e^{-theta s}
    # (Newton from the Pade root): relative error below 1e-4 for the three slowest.
    from jaxctrl import tasks

    task = tasks.load("deadtime_fopdt_pi")
    loop = A.loop_of(task.system, task.params, task.reference)
    num, den = _delay_free(loop)
    theta = loop.delay

    def f(s):
        return np.polyval(den, s) + np.polyval(num, s) * np.exp(-theta * s)

    def df(s):
        return np.polyval(np.polyder(den), s) + np.exp(-theta * s) * (
            np.polyval(np.polyder(num), s) - theta * np.polyval(num, s)
        )

    pl = A.poles(A.characteristic_polynomial(loop))
    for p in pl[:3]:
        s = p
        for _ in range(50):
            s = s - f(s) / df(s)
        assert abs(f(s)) < 1e-9
        assert abs(s - p) / abs(p) < 1e-4


def test_routh_special_cases_and_random_polynomials():
    r = A.routh_hurwitz([1.0, 3.0, 3.0, 9.0])  # (s + 3)(s^2 + 3)
    assert r.verdict == "marginally_stable" and r.sign_changes == 0 and r.special
    r = A.routh_hurwitz([1.0, 1.0, 2.0, 2.0, 3.0])  # zero pivot, two RHP roots
    assert r.verdict == "unstable" and r.sign_changes == 2 and "epsilon" in r.special[0]
    r = A.routh_hurwitz([1.0, 2.0, 1.0, 0.0])  # s (s + 1)^2
    assert r.verdict == "marginally_stable" and "origin" in r.special[0]
    r = A.routh_hurwitz([1.0, 6.0, 11.0, 6.0])  # (s+1)(s+2)(s+3)
    assert r.verdict == "stable" and r.first_column == pytest.approx([1.0, 6.0, 10.0, 6.0])
    rng = np.random.default_rng(0)
    for _ in range(200):
        c = rng.normal(size=int(rng.integers(2, 8)))
        c[0] = abs(c[0]) + 0.1
        roots = np.roots(c)
        r = A.routh_hurwitz(c)
        assert r.sign_changes == int(np.sum(roots.real > 0)), (c, r)


def test_dominant_and_cancellation():
    z, wn, cls = A.dominant([-1.0 + 2.0j, -1.0 - 2.0j, -10.0])
    assert cls == "underdamped" and z == pytest.approx(1 / math.sqrt(5)) and wn == pytest.approx(math.sqrt(5))
    assert A.dominant([-2.0, -2.0 * (1 + 1e-3)])[2] == "critically_damped"
    assert A.dominant([-1.0, -4.0])[:2] == pytest.approx((1.25, 2.0))
    assert A.dominant([-1.0, -4.0])[2] == "overdamped"
    assert A.dominant([1j, -1j, -3.0])[2] == "oscillating"
    assert A.dominant([0.0, -1.0])[2] == "unstable"
    assert A.dominant([0.1 + 1j, 0.1 - 1j])[2] == "unstable"
    # A pole cancelled by a loop zero is skipped for the damping, not for stability.
    assert A.dominant([-1.0, -2.0 + 2j, -2.0 - 2j], zeros=[-1.0])[2] == "underdamped"
    assert A.dominant([1.0, -2.0 + 2j, -2.0 - 2j], zeros=[1.0])[2] == "unstable"


@pytest.mark.parametrize("r", [0.0, 0.5, 1.2])
def test_pendulum_and_joint_linearisation(r, x64):
    m, l, b, g = 0.8, 1.3, 0.2, 9.81
    plant = jc.plants.pendulum(m=m, l=l, b=b, g=g)
    model = A.plant_model(plant, plant.params, r)
    ml2 = m * l * l
    np.testing.assert_allclose(model.A, [[0, 1], [-m * g * l * math.cos(r) / ml2, -b / ml2]], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model.B, [[0], [1 / ml2]], rtol=1e-6)
    np.testing.assert_allclose(model.x_eq, [r, 0.0], atol=1e-6)
    np.testing.assert_allclose(model.u_eq, [m * g * l * math.sin(r)], rtol=1e-5, atol=1e-6)
    j = jc.plants.single_joint(inertia=0.5, damping=0.1, gravity_torque=9.81)
    mj = A.plant_model(j, j.params, r)
    np.testing.assert_allclose(mj.A, [[0, 1], [9.81 * math.sin(r) / 0.5, -0.2]], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mj.u_eq, [9.81 * math.cos(r)], rtol=1e-5)


def test_ignorable_coordinate_removed(x64):
    # Cruise control: position is ignorable; the speed loop is first order, 1/(m s + drag).
    plant = jc.plants.cart_slope(m=1000.0, drag=50.0, slope=0.05)
    model = A.plant_model(plant, plant.params, 25.0)
    assert model.A.shape == (1, 1)
    np.testing.assert_allclose(model.den / model.den[0], [1.0, 0.05], rtol=1e-6)
    assert model.u_eq[0] == pytest.approx(50.0 * 25.0 + 1000.0 * 9.81 * math.sin(0.05), rel=1e-5)


def test_errors_name_the_problem():
    plant = jc.plants.first_order()
    sysbb = jc.closed_loop(plant, jc.controllers.bang_bang())
    ref = jc.signals.step(1.0)
    with pytest.raises(ValueError, match="PID-family"):
        A.analyze(sysbb, jc.default_params(sysbb, ref), ref)
    uni = jc.closed_loop(jc.plants.unicycle(), jc.controllers.wall_follower())
    with pytest.raises(ValueError, match="single-input single-output"):
        A.analyze(uni, jc.default_params(uni, ref), ref)


# Damped spring m x'' + (b + kd) x' + (k + kp) x = kp r under PD: (m, b, k, kp, kd, expected class).
CLASS_CASES = [
    (1.0, 1.0, 4.0, 5.0, 0.8, "underdamped"),  # zeta = 0.3
    (1.0, 1.0, 4.0, 5.0, 5.0, "critically_damped"),  # zeta = 1
    (1.0, 1.0, 4.0, 5.0, 14.0, "overdamped"),  # zeta = 2.5
    (1.0, 0.0, 0.0, 4.0, 0.0, "oscillating"),  # x'' = 4 (r - x): centre
    (1.0, -0.5, 4.0, 1.0, 0.0, "unstable"),  # negative damping
]


def jax_tree_f64(tree):
    import jax.numpy as jnp

    def f64(a):
        a = jnp.asarray(a)
        return a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a

    return jax.tree.map(f64, tree)


def test_damping_class_agrees_with_simulation(x64):
    # One vmapped rollout over the five cases; metrics classify the simulated step responses.
    import jax.numpy as jnp

    system = jc.closed_loop(jc.plants.mass_spring_damper(), jc.controllers.pd())
    ref = jc.signals.step(1.0)
    base = jax_tree_f64(jc.default_params(system, ref))
    cases = []
    for m, b, k, kp, kd, _ in CLASS_CASES:
        p = jax.tree.map(lambda a: a, base)
        p["plant"] = {**p["plant"], "m": jnp.float64(m), "b": jnp.float64(b), "k": jnp.float64(k)}
        p["controller"] = {**p["controller"], "kp": jnp.float64(kp), "kd": jnp.float64(kd)}
        cases.append(p)
    batch = jax.tree.map(lambda *a: jnp.stack(a), *cases)
    mets = jax.jit(jax.vmap(lambda p: jc.rollout(system, p, ref, 15_000, 2e-3).metrics))(batch)
    for i, (*_, expected) in enumerate(CLASS_CASES):
        out = A.analyze(system, cases[i], ref)
        simulated = jc.CLASSES[int(np.asarray(mets["classification"])[i, 0])]
        assert out["classification"] == expected, i
        assert simulated == expected, i
        if expected in ("underdamped", "critically_damped"):
            # Dominant-pair damping from the poles vs the AR(2) fit of the simulated error.
            assert float(np.asarray(mets["damping_ratio"])[i, 0]) == pytest.approx(out["damping_ratio"], abs=0.03)


@pytest.mark.slow
def test_damping_class_third_order_agrees_with_simulation(x64):
    # 1/(s+1)^3 under kp = 4: a fast real pole and a slow, lightly damped dominant pair.
    system, params, ref = tf_loop([1.0], [1.0, 3.0, 3.0, 1.0], 4.0)
    out = A.analyze(system, params, ref)
    m = jax.jit(lambda p: jc.rollout(system, p, ref, 30_000, 2e-3).metrics)(params)
    assert out["classification"] == "underdamped"
    assert jc.CLASSES[int(np.asarray(m["classification"])[0])] == "underdamped"
    # (The metrics' AR(2) damping fit sees the fast real pole too: no value comparison here.)


def test_vector_field_and_fixed_points():
    # PD on the damped spring: closed-loop field x' = v, v' = -(k + kp) x - (b + kd) v + kp r.
    plant = jc.plants.mass_spring_damper(m=1.0, b=0.5, k=2.0)
    system = jc.closed_loop(plant, jc.controllers.pd(kp=3.0, kd=1.0))
    ref = jc.signals.step(0.5)
    f, law = A.vector_field(system, jc.default_params(system, ref), ref, t_ref=1.0)
    x = np.array([0.3, -0.7])
    np.testing.assert_allclose(np.asarray(f(x)), [-0.7, -5.0 * 0.3 - 1.5 * -0.7 + 1.5], rtol=1e-6)
    fp = A.fixed_points(f, [[0.0, 0.0], [1.0, 1.0]])
    assert len(fp) == 1 and fp[0][2] == "stable_spiral"
    np.testing.assert_allclose(fp[0][0], [0.3, 0.0], atol=1e-6)
    # The free pendulum: centre at 0, saddles at +-pi.
    pend = jc.plants.pendulum(b=0.0)
    fpend, _ = A.vector_field(
        jc.closed_loop(pend, jc.controllers.p()),
        jc.default_params(jc.closed_loop(pend, jc.controllers.p()), ref),
        ref,
        open_loop=True,
    )
    kinds = {round(float(x[0]), 3): k for x, _, k in A.fixed_points(fpend, [[-3.5, 0.0], [0.1, 0.1], [3.5, 0.0]])}
    assert kinds == {-3.142: "saddle", 0.0: "centre", 3.142: "saddle"}
    with pytest.raises(ValueError, match="integral"):
        s2 = jc.closed_loop(plant, jc.controllers.pi(kp=1.0, ki=1.0))
        A.vector_field(s2, jc.default_params(s2, ref), ref)


def test_cli_analyze_json_keys(capsys, tmp_path):
    assert cli.main(["analyze", "third_order_p", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == set(ANALYZE_KEYS) | {"task", "model", "versions", "device"}
    assert out["gain_margin"] == pytest.approx(2.0, rel=1e-9)
    assert out["classification"] in jc.CLASSES
    assert all(len(p) == 2 for p in out["poles"])
    # A set override reaches the analysis; non-finite values are JSON null.
    assert cli.main(["analyze", "third_order_p", "--json", "--set", "controller.kp=8.0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["classification"] == "oscillating" and out["stable"] is False
    assert cli.main(["analyze", "msd_pd_critical", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["gain_margin"] is None and out["phase_crossover_frequency"] is None
    assert out["classification"] == "critically_damped"
    # Non-PID controllers fail with a message, not a traceback.
    assert cli.main(["analyze", "hvac_bang_bang_chatter"]) == 2


@pytest.mark.slow
def test_cli_plots(tmp_path, capsys):
    d = tmp_path / "figs"
    assert cli.main(["analyze", "deadtime_fopdt_pi", "--plot", str(d)]) == 0
    for name in ("root_locus.png", "bode.png", "nyquist.png"):
        assert (d / name).stat().st_size > 10_000
    f = tmp_path / "portrait.png"
    assert cli.main(["portrait", "joint_vertical_pd", "--out", str(f)]) == 0
    assert f.stat().st_size > 10_000
    assert cli.main(["portrait", "joint_vertical_pid", "--out", str(f)]) == 2
