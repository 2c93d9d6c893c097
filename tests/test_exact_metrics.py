"""Exact step metrics of a single rollout, and the error bound of a decimated (sweep) record.

A rollout that does not name ``metric_samples`` samples every physics step: its rise and settling
times equal python-control's ``step_info`` on the same trajectory within ``dt`` (the example of
issue 20: 1/(s^2 + 0.6 s + 1), 60 s at 1 ms, where 512 decimated samples were off by up to one
sample spacing). A record bounded to ``metric_samples`` points interpolates the crossings between
samples; the error against the exact record stays within the bound stated in docs/tasks.md:
``dt + h^2 max|y''| / (8 min|y'|)`` over the sample interval that brackets the crossing.
"""

import functools

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl._types import Controller

DT, STEPS = 1e-3, 60_000
BOUND_STEPS = 30_000  # 30 s: every response here settles well before its final window


def open_loop():
    """``u = r``: the plant's own step response."""
    return Controller(lambda p, y0: (), lambda p, c, r, y, h: (r.value, c), {}, "open_loop")


@functools.cache
def _runner(order, steps, dtype, kw):
    """One jitted rollout per plant order, horizon and settings; ``den`` is a traced param."""
    system = jc.closed_loop(jc.plants.transfer_function((1.0,), (1.0,) * (order + 1)), open_loop())
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    run = jax.jit(
        lambda den: jc.rollout(system, {**params, "plant": {**params["plant"], "den": den}}, ref, steps, DT, **dict(kw))
    )
    return lambda den: run(jnp.asarray(den, dtype))


def _rollout(den, steps=STEPS, **kw):
    """Unit-step response of ``1 / den(s)``, ``steps`` steps of ``DT``."""
    den = np.asarray(den, float)
    g = _runner(len(den) - 1, steps, jnp.result_type(float), tuple(sorted(kw.items())))
    return g(den)


def _step_info(y):
    t = np.arange(y.shape[0]) * DT
    return control.step_info(np.asarray(y, np.float64), t)


def test_default_rollout_equals_step_info():
    """The issue's example in float32: rise 1.321 s and settling 11.231 s, as step_info."""
    den = (1.0, 0.6, 1.0)
    m = _rollout(den).metrics
    y = _rollout(den, record="trajectory").trajectory.y[:, 0]
    info = _step_info(y)
    assert abs(float(m["rise_time"][0]) - info["RiseTime"]) <= DT * 1.01
    assert abs(float(m["settling_time"][0]) - info["SettlingTime"]) <= DT * 1.01
    assert abs(float(m["peak_time"][0]) - info["PeakTime"]) <= DT * 1.01
    assert abs(float(m["overshoot"][0]) - info["Overshoot"]) <= 1e-3
    np.testing.assert_allclose(info["RiseTime"], 1.321, atol=DT)
    np.testing.assert_allclose(info["SettlingTime"], 11.231, atol=DT)


def test_default_record_is_the_trajectory_path():
    """Every step sampled: the streaming metrics equal those of a recorded trajectory."""
    den = (1.0, 2.0, 1.0)
    a = _rollout(den).metrics
    b = _rollout(den, record="both").metrics
    for k in ("rise_time", "settling_time", "overshoot", "peak_time", "classification", "stable"):
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def _crossing_bound(y, k, dec):
    """The stated bound for a crossing first seen at step ``k`` (the first step past it):
    ``dt + h^2 max|y''| / (8 min|y'|)`` over the sample interval of ``dec`` steps bracketing it."""
    i1 = -(-k // dec) * dec
    i0 = max(i1 - dec, 0)
    seg = y[i0 : i1 + 1]
    d1 = np.diff(seg) / DT
    d2 = np.diff(seg, 2) / DT**2
    h = dec * DT
    return DT + h**2 * np.max(np.abs(d2)) / (8 * np.min(np.abs(d1)))


DENS = {
    "zeta0.3": (1.0, 0.6, 1.0),
    "zeta0.7": (1.0, 1.4, 1.0),
    "first_order": (2.0, 1.0),
    "triple_pole": (1.0, 3.0, 3.0, 1.0),
}


@pytest.mark.parametrize(
    "den, samples",
    [
        pytest.param(d, n, id=f"{n}-{k}", marks=() if (k, n) == ("zeta0.3", 512) else pytest.mark.slow)
        for n in (64, 512)
        for k, d in DENS.items()
    ],
)
def test_decimated_within_stated_bound(x64, den, samples):
    """Interpolated rise and settling times against the exact record, within the bound."""
    exact = _rollout(den, BOUND_STEPS, record="both")
    y = np.asarray(exact.trajectory.y[:, 0])
    m = exact.metrics
    dec = -(-BOUND_STEPS // samples)
    d = _rollout(den, BOUND_STEPS, metric_samples=samples).metrics
    y0, yf = y[0], float(m["steady_state"][0])
    # Rise: first steps at or past 10 % and 90 %.
    bound = 0.0
    for frac in (0.1, 0.9):
        k = int(np.argmax(y - y0 >= frac * (yf - y0)))
        bound += _crossing_bound(y, k, dec)
    err = abs(float(d["rise_time"][0]) - float(m["rise_time"][0]))
    assert err <= bound, (err, bound)
    # Settling: the last step outside the 2 % band; the crossing is seen at the step after it.
    band = 0.02 * abs(yf - y0)
    k = int(np.nonzero(np.abs(y - yf) >= band)[0][-1])
    err = abs(float(d["settling_time"][0]) - float(m["settling_time"][0]))
    bound = _crossing_bound(y, k + 1, dec)
    assert err <= bound, (err, bound)
    # Far tighter than the sample spacing that uninterpolated samples gave.
    assert err < 0.25 * dec * DT
