"""Step-response metrics against exact forms on synthetic signals, and python-control's step_info.

The signals are sampled at ``t_k = k dt`` and read by :func:`jaxctrl.metrics.from_trajectory`
(every metric exact, no decimation) in float64, except one closed loop read by the streaming
path of ``rollout``. Sampled times (rise, settling, peak) are held to the closed form within a
sample or two; sums to their exact discrete values and to the integral within ``dt``.
"""

import math

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import metrics as M

# One length and channel count for every synthetic signal: one compiled program for the file.
N, DT = 2000, 0.01
T = np.arange(N) * DT
_from_trajectory = jax.jit(M.from_trajectory, static_argnames="dt")


def metrics_of(y, r=None, u=None):
    """Metrics of a sampled response ``y`` (``(N,)``) to reference ``r`` (default a unit step)."""
    y = np.asarray(y, np.float64)[:, None]
    r = np.ones_like(y) if r is None else np.asarray(r, np.float64)[:, None]
    u = np.zeros_like(y) if u is None else np.asarray(u, np.float64)[:, None]
    m = _from_trajectory(jnp.asarray(T), jnp.asarray(y), jnp.asarray(r), jnp.asarray(u), dt=DT)
    return {k: np.asarray(v) for k, v in m.items()}


def first_order(tau):
    return 1.0 - np.exp(-T / tau)


def second_order(zeta, wn):
    """Unit-step response of ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``, ``zeta < 1``."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * T) * (np.cos(wd * T) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * T))


def cls(m):
    return jc.CLASSES[int(m["classification"][0])]


@pytest.mark.parametrize("tau", [0.5, 1.0])
def test_first_order_step(x64, tau):
    # y = 1 - exp(-t / tau): rise time (10 % -> 90 %) tau ln 9, 2 % settling tau ln 50, no
    # overshoot; one real mode, so no damping ratio (inf) and natural frequency 1 / tau.
    m = metrics_of(first_order(tau))
    assert abs(m["rise_time"][0] - tau * math.log(9.0)) <= DT
    assert abs(m["settling_time"][0] - tau * math.log(50.0)) <= DT
    # No overshoot, but for the final value: the mean over the last 5 %, which lies below the
    # last samples of a response still rising by exp(-t / tau).
    assert 0.0 <= m["overshoot"][0] <= 100.0 * math.exp(-0.95 * N * DT / tau)
    assert m["undershoot"][0] == 0.0
    np.testing.assert_allclose(m["steady_state"][0], 1.0, atol=1e-8)
    assert m["damping_ratio"][0] == np.inf
    np.testing.assert_allclose(m["natural_frequency"][0], 1.0 / tau, rtol=1e-6)
    assert cls(m) == "overdamped" and bool(m["stable"])


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6])
def test_second_order_underdamped_step(x64, zeta):
    # Overshoot exp(-zeta pi / sqrt(1 - zeta^2)) (in %), peak at pi / w_d, w_d = wn sqrt(1 - zeta^2).
    # A sampled peak lies within dt / 2 of the true one, so it is low by at most y'' dt^2 / 8 with
    # |y''| = wn^2 * overshoot there. The AR(2) fit is exact for a sampled second-order mode.
    wn = 4.0
    m = metrics_of(second_order(zeta, wn))
    mp = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    tp = math.pi / (wn * math.sqrt(1.0 - zeta**2))
    np.testing.assert_allclose(m["overshoot"][0], 100.0 * mp, atol=100.0 * wn**2 * mp * DT**2 / 8 + 1e-6)
    assert abs(m["peak_time"][0] - tp) <= DT / 2 + 1e-12
    np.testing.assert_allclose(m["peak"][0], 1.0 + mp, atol=wn**2 * mp * DT**2 / 8)
    np.testing.assert_allclose(m["damping_ratio"][0], zeta, rtol=1e-6)
    np.testing.assert_allclose(m["natural_frequency"][0], wn, rtol=1e-6)
    assert cls(m) == "underdamped"


def test_critically_damped_and_oscillating_and_unstable(x64):
    wn = 3.0
    crit = metrics_of(1.0 - (1.0 + wn * T) * np.exp(-wn * T))  # repeated root: zeta = 1
    np.testing.assert_allclose(crit["damping_ratio"][0], 1.0, atol=1e-3)
    np.testing.assert_allclose(crit["natural_frequency"][0], wn, rtol=1e-3)
    assert cls(crit) == "critically_damped"
    # An undamped oscillation about the reference keeps crossing it: oscillating, yet stable.
    osc = metrics_of(1.0 - 0.5 * np.cos(2.0 * T))
    assert cls(osc) == "oscillating" and bool(osc["stable"])
    assert osc["settling_time"][0] == np.inf
    # An oscillation growing by exp(0.15 * 10) = 4.5 from the first quarter to the last: unstable.
    grow = metrics_of(1.0 - 0.1 * np.exp(0.15 * T) * np.cos(3.0 * T))
    assert cls(grow) == "unstable" and not bool(grow["stable"])


def test_steady_state_error_of_a_response_settling_to_0_9(x64):
    # y = 0.9 (1 - exp(-t)) under a unit step: y_ss = 0.9, e_ss = 0.1 (the means over the last 5 %).
    y = 0.9 * first_order(1.0)
    m = metrics_of(y)
    np.testing.assert_allclose(m["steady_state"][0], 0.9, atol=1e-8)
    np.testing.assert_allclose(m["steady_state_error"][0], 0.1, atol=1e-8)
    final = slice(N - N // 20, N)
    np.testing.assert_allclose(m["steady_state"][0], y[final].mean(), rtol=1e-14)
    np.testing.assert_allclose(m["steady_state_error"][0], (1.0 - y[final]).mean(), rtol=1e-12)
    # The rise and settling times are read relative to the final value 0.9.
    assert abs(m["rise_time"][0] - math.log(9.0)) <= DT
    assert abs(m["settling_time"][0] - math.log(50.0)) <= DT


def test_error_integrals_of_exp(x64):
    # e = r - y = exp(-t): IAE = int e = 1, ISE = int e^2 = 1/2, ITAE = int t e = 1. The metrics
    # are left Riemann sums, exact against their geometric sums and within dt of the integrals.
    e = np.exp(-T)
    m = metrics_of(1.0 - e, u=e)
    q = math.exp(-DT)
    iae = DT * (1.0 - q**N) / (1.0 - q)
    ise = DT * (1.0 - q ** (2 * N)) / (1.0 - q**2)
    np.testing.assert_allclose(m["iae"], iae, rtol=1e-12)
    np.testing.assert_allclose(m["ise"], ise, rtol=1e-12)
    np.testing.assert_allclose(m["itae"], np.sum(T * e) * DT, rtol=1e-12)
    np.testing.assert_allclose(m["effort"], ise, rtol=1e-12)  # u = e
    assert abs(m["iae"] - 1.0) <= DT
    assert abs(m["ise"] - 0.5) <= DT
    assert abs(m["itae"] - 1.0) <= DT
    np.testing.assert_allclose(m["max_abs_error"][0], 1.0, rtol=1e-15)


@pytest.mark.parametrize(
    "name, y",
    [
        ("first_order", first_order(0.7)),
        ("underdamped", second_order(0.25, 5.0)),
        ("undershoot", 1.0 - np.exp(-T) - 3.0 * T * np.exp(-2.0 * T)),  # y'(0) = -2: dips first
    ],
)
def test_matches_python_control_step_info(x64, name, y):
    # The same sampled trajectory through control.step_info, with our final value: the same
    # definitions, so the same numbers up to rounding.
    m = metrics_of(y)
    info = control.step_info(y, T, final_output=float(m["steady_state"][0]))
    for ours, theirs in (
        ("rise_time", "RiseTime"),
        ("settling_time", "SettlingTime"),
        ("overshoot", "Overshoot"),
        ("undershoot", "Undershoot"),
        ("peak", "Peak"),
        ("peak_time", "PeakTime"),
    ):
        np.testing.assert_allclose(m[ours][0], info[theirs], rtol=1e-9, atol=1e-12, err_msg=f"{name} {ours}")
    if name == "undershoot":
        assert m["undershoot"][0] > 1.0


def test_streaming_metrics_of_a_first_order_loop(x64):
    # theta' = u, u = kp (1 - theta), zero-order hold at dt: e_k = q^k with q = 1 - kp dt, a first
    # order response with tau = 1 / kp. The rollout reads rise and settling times from decimated
    # samples (within two sample spacings of the closed form) and sums the integrals every step
    # (exact against the geometric sums).
    kp, dt, steps = 5.0, 1e-3, 4000
    system = jc.closed_loop(jc.plants.first_order(a=0.0, b=1.0), jc.controllers.p(kp))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    names = ("rise_time", "settling_time", "iae", "ise", "effort", "overshoot")  # no damping fit to compile
    m = jax.jit(lambda p: jc.rollout(system, p, ref, steps, dt, metric_samples=256, metrics=names).metrics)(params)
    m = {k: np.asarray(v) for k, v in m.items()}
    spacing = steps * dt / 256
    tau = 1.0 / kp
    assert abs(m["rise_time"][0] - tau * math.log(9.0)) <= 2 * spacing
    assert abs(m["settling_time"][0] - tau * math.log(50.0)) <= 2 * spacing
    q = 1.0 - kp * dt
    np.testing.assert_allclose(m["iae"], dt * (1.0 - q**steps) / (1.0 - q), rtol=1e-12)
    np.testing.assert_allclose(m["ise"], dt * (1.0 - q ** (2 * steps)) / (1.0 - q**2), rtol=1e-12)
    np.testing.assert_allclose(m["effort"], kp**2 * dt * (1.0 - q ** (2 * steps)) / (1.0 - q**2), rtol=1e-12)
    assert 0.0 <= m["overshoot"][0] <= 100.0 * q ** (0.95 * steps)  # the final value, as above
