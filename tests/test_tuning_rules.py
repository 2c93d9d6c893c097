"""Classical tuning: ultimate gain / period (analytic and by simulation), reaction curve, relay, rules.

References: closed forms (1/(s+1)^3: Ku = 8, Pu = 2 pi / sqrt(3), tangent L = (9 - e^2) / 2,
T = e^2 / 2; FOPDT: atan(w tau) + w theta = pi), the exact zero-order-hold discretisation of the
linearised pendulum (scipy), the exact relay limit cycle of an LTI plant (state-space periodic
solution), and the rule formulas' own limits (Cohen-Coon -> Ziegler-Nichols as L / T -> 0).

Describing-function error (stated): for 1/(s+1)^3 under an ideal relay the exact limit cycle gives
4 d / (pi a) = 0.976 Ku and a period 1.014 Pu, so the relay estimate is within 3 % of Ku and 2 %
of Pu; the simulated relay matches the exact limit cycle within 0.5 %.
"""

import json
import math

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm
from scipy.optimize import brentq

import jaxctrl as jc
from jaxctrl import analysis as A
from jaxctrl import cli, tasks
from jaxctrl import tuning as T

KU3, PU3 = 8.0, 2 * math.pi / math.sqrt(3.0)


@pytest.fixture(scope="module")
def zn_third_order_json():
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert cli.main(["zn", "third_order_p", "--method", "closed", "--json"]) == 0
    return json.loads(buf.getvalue())


def test_zn_third_order_analytic(x64):
    plant = jc.plants.transfer_function(num=(1.0,), den=(1.0, 3.0, 3.0, 1.0))
    u = T.ultimate_analytic(A.plant_model(plant, plant.params))
    assert u.gain == pytest.approx(KU3, rel=1e-9)
    assert u.period == pytest.approx(PU3, rel=1e-9)


def test_zn_third_order_by_simulation_json(zn_third_order_json):
    out = zn_third_order_json
    assert {"ultimate_gain", "ultimate_period", "rules"} <= set(out)
    # Simulation (P sweep + bisection, dt = 2 ms) within 1 % of the closed form.
    assert out["ultimate_gain"] == pytest.approx(KU3, rel=0.01)
    assert out["ultimate_period"] == pytest.approx(PU3, rel=0.01)
    an = out["details"]["analytic"]
    assert an["ultimate_gain"] == pytest.approx(KU3, rel=1e-6)
    assert abs(an["gain_relative_difference"]) < 0.01
    sim = out["details"]["simulation"]
    assert len(sim["sweep_gains"]) == 16 and sim["bracket"][1] / sim["bracket"][0] - 1 <= 1e-3
    # Rules: lecture notes' closed-loop Ziegler-Nichols, both forms.
    zn = out["rules"]["ziegler_nichols"]
    ku, pu = out["ultimate_gain"], out["ultimate_period"]
    assert set(zn) == {"P", "PI", "PID"}
    for form in zn.values():
        assert set(form) == {"kp", "ki", "kd", "K", "Ti", "Td"}
    assert zn["PI"]["K"] == pytest.approx(0.45 * ku) and zn["PI"]["Ti"] == pytest.approx(pu / 1.2)
    assert zn["PID"]["K"] == pytest.approx(0.6 * ku)
    assert zn["PID"]["Ti"] == pytest.approx(pu / 2) and zn["PID"]["Td"] == pytest.approx(pu / 8)
    assert zn["PID"]["ki"] == pytest.approx(0.6 * ku / (pu / 2)) and zn["PID"]["kd"] == pytest.approx(0.6 * ku * pu / 8)
    assert zn["P"]["Ti"] is None and zn["P"]["ki"] == 0.0


def test_dead_time_ultimate_gain_simulation_vs_frequency_domain():
    task = tasks.load("deadtime_fopdt_pi")  # exp(-0.5 s) / (s + 1), dt = 1 ms
    model = A.plant_model(task.system.plant, task.params["plant"])
    fd = T.ultimate_analytic(model)
    # Independent closed form: atan(w) + 0.5 w = pi, Ku = sqrt(1 + w^2).
    w = brentq(lambda w: math.atan(w) + 0.5 * w - math.pi, 0.1, 2 * math.pi)
    assert fd.gain == pytest.approx(math.sqrt(1 + w * w), rel=1e-6)
    assert fd.period == pytest.approx(2 * math.pi / w, rel=1e-6)
    sim = T.ultimate_simulation(
        task.system, task.params, task.reference, task.steps, task.dt, gain_range=(fd.gain / 8, fd.gain * 8)
    )
    assert sim.gain == pytest.approx(fd.gain, rel=0.01)
    assert sim.period == pytest.approx(fd.period, rel=0.01)


@pytest.mark.slow
def test_nonlinear_pendulum_ultimate_gain_vs_exact_discretisation():
    # Non-linear pendulum, P control sampled at h = 50 ms: the sweep simulates the non-linear
    # plant; the reference is the exact ZOH discretisation of its linearisation at 0.5 rad.
    task = tasks.load("zn_pendulum_sampled")
    h = task.control_period
    model = A.plant_model(task.system.plant, task.params["plant"], 0.5)
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((model.A, model.B, model.C, model.D), h, method="zoh")
    num, den = signal.ss2tf(Ad, Bd, Cd, Dd)

    def rho(k):
        return np.max(np.abs(np.roots(np.polyadd(den, k * num[0]))))

    ku_d = brentq(lambda k: rho(k) - 1.0, 1.0, 200.0)
    sim = T.ultimate_simulation(
        task.system, task.params, task.reference, task.steps, task.dt, control_period=h, gain_range=(2.0, 100.0)
    )
    assert sim.gain == pytest.approx(ku_d, rel=0.005)


def third_order_system():
    plant = jc.plants.transfer_function(num=(1.0,), den=(1.0, 3.0, 3.0, 1.0))
    system = jc.closed_loop(plant, jc.controllers.p(kp=1.0))
    ref = jc.signals.step(1.0)
    return system, jc.default_params(system, ref), ref


def test_reaction_curve_third_order_and_fopdt():
    system, params, _ = third_order_system()
    rc = T.step_test(system, params, 15_000, 2e-3)
    # Tangent at the inflection t = 2 of 1 - e^{-t}(1 + t + t^2/2): L = (9 - e^2)/2, T = e^2/2.
    e2 = math.exp(2.0)
    assert rc.process_gain == pytest.approx(1.0, rel=1e-3)
    assert rc.dead_time == pytest.approx((9 - e2) / 2, rel=5e-3)
    assert rc.time_constant == pytest.approx(e2 / 2, rel=5e-3)
    plant = jc.plants.fopdt(gain=2.0, tau=1.5, delay=0.3, dt=1e-3)
    s2 = jc.closed_loop(plant, jc.controllers.p())
    rc2 = T.step_test(s2, jc.default_params(s2, jc.signals.step(1.0)), 12_000, 1e-3, step=0.5)
    assert (rc2.process_gain, rc2.dead_time, rc2.time_constant) == pytest.approx((2.0, 0.3, 1.5), rel=5e-3)
    ra = T.step_test_analytic(A.plant_model(plant, plant.params), 12.0)
    assert (ra.process_gain, ra.dead_time, ra.time_constant) == pytest.approx((2.0, 0.3, 1.5), rel=1e-3)


def test_reaction_curve_refuses_integrator():
    plant = jc.plants.first_order(a=0.0, b=1.0)
    s = jc.closed_loop(plant, jc.controllers.p())
    with pytest.raises(ValueError, match="not settled"):
        T.step_test(s, jc.default_params(s, jc.signals.step(1.0)), 2000, 1e-3)
    with pytest.raises(ValueError, match="no finite ultimate gain"):
        T.ultimate_analytic(A.plant_model(plant, plant.params))


def relay_cycle(A_, B_, C_, d, eps, w_guess):
    """Exact symmetric limit cycle of x' = A x + B u, y = C x under the relay u = +-d with
    hysteresis eps (ON below -eps): half period tau with x(tau) = -x(0), C x(0) = -eps.

    Returns (amplitude a = max |y|, period 2 tau)."""
    n = A_.shape[0]

    def phi_gam(t):
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n:] = A_, B_
        E = expm(M * t)
        return E[:n, :n], E[:n, n:]

    def x0(tau):
        Phi, Gam = phi_gam(tau)
        return -np.linalg.solve(np.eye(n) + Phi, Gam[:, 0] * d)

    tau0 = math.pi / w_guess
    tau = brentq(lambda t: float((C_ @ x0(t))[0]) + eps, 0.6 * tau0, 1.4 * tau0, xtol=1e-14)
    xs = x0(tau)
    Phi, Gam = phi_gam(tau / 4000)
    ys, x = [], xs
    for _ in range(4001):
        ys.append(float((C_ @ x)[0]))
        x = Phi @ x + Gam[:, 0] * d
    return max(abs(min(ys)), abs(max(ys))), 2 * tau


@pytest.mark.parametrize("eps", [0.0, 0.05])
def test_relay_matches_exact_limit_cycle_and_df_error(eps):
    system, params, _ = third_order_system()
    model = A.plant_model(system.plant, params["plant"])
    r = T.relay_test(system, params, 40_000, 1e-3, amplitude=1.0, hysteresis=eps)
    a_exact, p_exact = relay_cycle(model.A, model.B, model.C, 1.0, eps, math.sqrt(3.0))
    # Simulated relay (dt = 1 ms, switching at samples) vs the exact limit cycle: 0.5 %.
    assert r.details["oscillation_amplitude"] == pytest.approx(a_exact, rel=5e-3)
    assert r.period == pytest.approx(p_exact, rel=5e-3)
    if eps == 0.0:
        # Describing-function error, stated: exact cycle gives 4 d / (pi a) = 0.976 Ku, 1.014 Pu.
        assert 4 / (math.pi * a_exact) / KU3 == pytest.approx(0.976, abs=0.001)
        assert p_exact / PU3 == pytest.approx(1.014, abs=0.001)
        assert r.gain == pytest.approx(KU3, rel=0.03)
        assert r.period == pytest.approx(PU3, rel=0.02)
        # The harmonics the describing function neglects: about 2 % here.
        assert T.describing_function_error(model, 2 * math.pi / r.period) == pytest.approx(0.022, abs=0.003)
    else:
        # Hysteresis: the DF puts the cycle where G(jw) = -(pi / 4d)(sqrt(a^2 - eps^2) + j eps).
        w = 2 * math.pi / p_exact
        g = complex(1.0 / (1j * w + 1.0) ** 3)
        target = -(math.pi / 4) * complex(math.sqrt(a_exact**2 - eps**2), eps)
        assert abs(g - target) / abs(target) < 0.05


def test_rule_formulas():
    zn = T.ziegler_nichols_closed(10.0, 2.0)
    assert zn["P"].kp == 5.0 and zn["PI"].K == 4.5 and zn["PI"].Ti == pytest.approx(2.0 / 1.2)
    assert (zn["PID"].K, zn["PID"].Ti, zn["PID"].Td) == pytest.approx((6.0, 1.0, 0.25))
    assert (zn["PID"].kp, zn["PID"].ki, zn["PID"].kd) == pytest.approx((6.0, 6.0, 1.5))
    # Lecture notes' open-loop PID: P = 1.5 T / (K d), Ti = 2.5 d, Td = 0.4 d.
    op = T.ziegler_nichols_open(2.0, 0.5, 3.0)
    assert (op["PID"].K, op["PID"].Ti, op["PID"].Td) == pytest.approx((4.5, 1.25, 0.2))
    assert (
        op["P"].K == pytest.approx(3.0) and op["PI"].K == pytest.approx(2.7) and op["PI"].Ti == pytest.approx(0.5 / 0.3)
    )
    # Cohen-Coon reduces to Ziegler-Nichols' P and PI gains as L / T -> 0.
    cc = T.cohen_coon(2.0, 1e-6, 3.0)
    zo = T.ziegler_nichols_open(2.0, 1e-6, 3.0)
    assert cc["P"].K == pytest.approx(zo["P"].K, rel=1e-6)
    assert cc["PI"].K == pytest.approx(zo["PI"].K, rel=1e-6)
    # SIMC (tau_c = theta): Kc = T / (2 K theta), Ti = min(T, 8 theta).
    si = T.simc(2.0, 0.5, 3.0)
    assert si["PI"].K == pytest.approx(1.5) and si["PI"].Ti == pytest.approx(3.0)
    assert T.simc(2.0, 0.1, 3.0)["PI"].Ti == pytest.approx(0.8)
    # The series -> standard conversion gives the same controller transfer function.
    kc, ti, td = 1.5, 3.0, 0.5 / 3
    g = si["PID"]
    for s in (0.3j, 2.0j, 1.0 + 1.0j):
        series = kc * (1 + 1 / (ti * s)) * (1 + td * s)
        ideal = g.K * (1 + 1 / (g.Ti * s) + g.Td * s)
        assert abs(series - ideal) < 1e-12 * abs(series)
    # AMIGO: L = T gives PID K = 0.65 / K_p, Ti = 1.2 / 1.1 L, Td = 0.5 / 1.3 L.
    am = T.amigo(1.0, 1.0, 1.0)
    assert (am["PID"].K, am["PID"].Ti, am["PID"].Td) == pytest.approx((0.65, 1.2 / 1.1, 0.5 / 1.3))
    assert set(am) == {"PI", "PID"}
    with pytest.raises(ValueError, match="dead time"):
        T.cohen_coon(1.0, 0.0, 1.0)
    p = zn["PID"].params("standard")
    assert set(p) == {"K", "Ti", "Td"} and float(p["K"]) == 6.0


def test_cli_zn_open_and_relay_keys(capsys):
    assert cli.main(["zn", "deadtime_fopdt_pi", "--method", "open", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"process_gain", "dead_time", "time_constant"} <= set(out)
    assert "ultimate_gain" not in out
    assert set(out["rules"]) == {"ziegler_nichols", "cohen_coon", "simc", "amigo"}
    assert out["dead_time"] == pytest.approx(0.5, rel=5e-3) and out["time_constant"] == pytest.approx(1.0, rel=5e-3)
    assert cli.main(["zn", "third_order_p", "--method", "relay", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"ultimate_gain", "ultimate_period"} <= set(out) and set(out["rules"]) == {"ziegler_nichols"}
    assert out["ultimate_gain"] == pytest.approx(KU3, rel=0.03)
    # A first-order plant has no ultimate gain and no dead time: clear errors, exit code 2.
    assert cli.main(["zn", "p_ramp_tracking", "--method", "closed", "--gain-range", "1", "100"]) == 2
    assert "no gain where a stable loop starts to oscillate" in capsys.readouterr().err


def test_p_only_keeps_the_task_controller():
    task = tasks.load("deadtime_fopdt_pi")
    system, params, key = T.p_only(task.system, task.params)
    assert system is task.system and key == "kp"
    assert float(params["controller"]["ki"]) == 0.0 and float(params["controller"]["kd"]) == 0.0
    assert float(params["controller"]["kp"]) == 1.0
    std = jc.closed_loop(task.system.plant, jc.controllers.pid(K=1.0, Ti=1.0, Td=0.1, form="standard"))
    _, p2, key2 = T.p_only(std, jc.default_params(std, task.reference))
    assert key2 == "K" and math.isinf(float(p2["controller"]["Ti"])) and float(p2["controller"]["Td"]) == 0.0
    bb = jc.closed_loop(jc.plants.first_order(), jc.controllers.bang_bang())
    s3, p3, key3 = T.p_only(bb, jc.default_params(bb, jc.signals.step(1.0)))
    assert s3.controller.kind == "p" and key3 == "kp"
