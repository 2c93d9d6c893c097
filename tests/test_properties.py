"""Property-based tests (hypothesis): random stable LTI plants in loops with random PID gains.

Plants are all-pole transfer functions of order 2 and 3 with random stable poles (real, or a
complex pair) and a random gain; the PID is the library's discrete law at the physics step. One
jitted program per plant order takes every number as a traced argument, so no example
recompiles. Properties:

* simulated ``stable`` agrees with the closed-loop poles of the sampled loop (eigenvalues of its
  state matrix, numpy) wherever the dominant pole is away from the boundary;
* a vmapped batch equals the same points run one by one;
* overshoot and settling time are invariant under output scaling (the reference scaled: in
  percent and seconds they stay) and, with rise time, under a time shift of the reference step
  (the settling time shifts by the delay, the rest stays).

The default profile runs a few examples per property; ``-m slow`` runs the heavy profile.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, assume, given, note, settings
from hypothesis import strategies as st

import jaxctrl as jc

DT = 1e-3
STEPS = 40_000  # 40 s: every loop tested for invariance has settled to float32 noise by the final window
NAMES = ("stable", "overshoot", "settling_time", "rise_time", "peak_time", "classification")
MARGIN = 0.3  # 1/s: the dominant pole's continuous-time real part is at least this far from 0

FAST = settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
HEAVY = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


@functools.cache
def programs(order):
    """``(one, batch)``: the jitted rollout of one point and its vmap over points, for plants of
    ``order``; a point is ``(num, den, kp, ki, kd, r, start)``."""
    system = jc.closed_loop(
        jc.plants.transfer_function((1.0,), (1.0,) * (order + 1)), jc.controllers.pid(kp=1.0, ki=1.0, kd=0.0)
    )
    ref = jc.signals.step(1.0)
    base = jc.default_params(system, ref)

    def one(num, den, kp, ki, kd, r, start):
        p = {
            **base,
            "plant": {**base["plant"], "num": num, "den": den},
            "controller": {**base["controller"], "kp": kp, "ki": ki, "kd": kd},
            "reference": {**base["reference"], "value": r, "start": start},
        }
        return jc.rollout(system, p, ref, STEPS, DT, metrics=NAMES).metrics

    return jax.jit(one), jax.jit(jax.vmap(one))


@st.composite
def loops(draw, orders=(2, 3)):
    """A plant ``K prod(-p_i) / prod(s - p_i)`` (DC gain ``K``) and PID gains."""
    order = draw(st.sampled_from(orders))
    poles = []
    if draw(st.booleans()):  # a complex pair
        sigma = draw(st.floats(0.2, 2.0))
        omega = draw(st.floats(0.3, 3.0))
        poles += [complex(-sigma, omega), complex(-sigma, -omega)]
    while len(poles) < order:
        poles.append(complex(-draw(st.floats(0.3, 4.0)), 0.0))
    den = np.real(np.poly(poles))
    gain = draw(st.floats(0.2, 5.0))
    num = np.array([gain * den[-1]])
    kp = draw(st.floats(0.0, 20.0))
    ki = draw(st.floats(0.1, 10.0))
    kd = draw(st.floats(0.0, 3.0))
    return order, num, den, kp, ki, kd


def dominant_rate(num, den, kp, ki, kd, h=DT):
    """Largest ``log|lambda| / h`` over the closed loop's eigenvalues ``lambda``: the plant held
    over ``h`` (exact zero-order hold) with the PID's discrete law (integral ``I_{k+1} = I_k + ki h
    e_k``, derivative ``kd (e_k - e_{k-1}) / h``), in the continuous-time units of a pole's real
    part (1/s)."""
    n = len(den) - 1
    a = np.asarray(den[1:]) / den[0]
    A = np.vstack([-a[None, :], np.eye(n - 1, n)])
    B = np.eye(n, 1)
    C = np.zeros((1, n))
    C[0, -1] = num[0] / den[0]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * h)
    Ad, Bd = E[:n, :n], E[:n, n:]
    # State (x, I, s_prev) with r = 0: e = s = -C x, u = kp e + I + kd (s - s_prev) / h.
    ku = -(kp + kd / h) * C
    M = np.block(
        [
            [Ad + Bd @ ku, Bd, -Bd * (kd / h)],
            [-ki * h * C, np.ones((1, 1)), np.zeros((1, 1))],
            [-C, np.zeros((1, 1)), np.zeros((1, 1))],
        ]
    )
    lam = np.abs(np.linalg.eigvals(M))
    return float(np.max(np.log(np.maximum(lam, 1e-300)) / h))


def _f(x):
    return jnp.asarray(x, jnp.result_type(float))


def point(num, den, kp, ki, kd, r=1.0, start=-0.5 * DT):
    """The arguments of :func:`programs`' functions (the step at ``k = 0`` by default)."""
    return tuple(_f(v) for v in (num, den, kp, ki, kd, np.full((1,), r), np.full((1,), start)))


def run(order, *args):
    return {k: np.asarray(v) for k, v in programs(order)[0](*args).items()}


def check_stability_agrees(case):
    order, num, den, kp, ki, kd = case
    rate = dominant_rate(num, den, kp, ki, kd)
    note(f"dominant rate {rate:.3f} 1/s")
    assume(abs(rate) >= MARGIN)
    m = run(order, *point(num, den, kp, ki, kd))
    assert bool(m["stable"]) == (rate < 0), (rate, m)


def check_vmap_equals_loop(cases):
    order = cases[0][0]
    pts = [point(*c[1:]) for c in cases]
    batch = programs(order)[1](*(jnp.stack(col) for col in zip(*pts, strict=True)))
    for i, p in enumerate(pts):
        one = run(order, *p)
        for k in NAMES:
            a, b = np.asarray(batch[k][i]), one[k]
            if k in ("stable", "classification"):
                np.testing.assert_array_equal(a, b, err_msg=k)
            elif k.endswith("_time"):
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=2.5 * DT, err_msg=k)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4, err_msg=k)


def _settled(case):
    """Stable with margin enough for every transient to die out before the final window."""
    rate = dominant_rate(*case[1:])
    note(f"dominant rate {rate:.3f} 1/s")
    return rate <= -0.5


def check_scaling(case, scale):
    assume(_settled(case))
    order, *rest = case
    a = run(order, *point(*rest))
    b = run(order, *point(*rest, r=scale))
    assert bool(a["stable"]) and bool(b["stable"])
    exact = scale == 2.0 ** round(np.log2(scale))  # a power of two scales every rounding exactly
    tol_t = 0.0 if exact else 2.5 * DT
    # Otherwise the float32 final value (a running sum over the last 2,000 steps) rounds to
    # about 1e-4 of the step: overshoot to a hundredth of a percentage point.
    tol_os = 0.0 if exact else 1e-2
    for k in ("settling_time", "rise_time"):
        np.testing.assert_allclose(b[k], a[k], rtol=0, atol=tol_t, err_msg=k)
    if exact:  # the time of a flat maximum (an overdamped loop's) moves with a rounding
        np.testing.assert_array_equal(b["peak_time"], a["peak_time"])
    np.testing.assert_allclose(b["overshoot"], a["overshoot"], rtol=1e-4 * (not exact), atol=tol_os)


def check_time_shift(case, shift_steps):
    assume(_settled(case))
    order, *rest = case
    t0 = shift_steps * DT
    a = run(order, *point(*rest))
    b = run(order, *point(*rest, start=(shift_steps - 0.5) * DT))
    assert bool(a["stable"]) and bool(b["stable"])
    np.testing.assert_allclose(b["settling_time"], a["settling_time"] + t0, rtol=0, atol=2.5 * DT)
    np.testing.assert_allclose(b["rise_time"], a["rise_time"], rtol=0, atol=2.5 * DT)
    np.testing.assert_allclose(b["overshoot"], a["overshoot"], rtol=0, atol=1e-2)


SCALES = st.one_of(st.sampled_from([0.125, 0.5, 4.0, 64.0]), st.floats(0.1, 10.0))
SHIFTS = st.integers(1, 3000)  # up to 3 s


@FAST
@given(loops())
def test_stability_agrees_with_poles(case):
    check_stability_agrees(case)


@FAST
@given(st.sampled_from([2, 3]).flatmap(lambda o: st.lists(loops((o,)), min_size=3, max_size=3)))
def test_vmap_equals_loop(cases):
    check_vmap_equals_loop(cases)


@FAST
@given(loops(), SCALES)
def test_overshoot_and_settling_invariant_under_scaling(case, scale):
    check_scaling(case, scale)


@FAST
@given(loops(), SHIFTS)
def test_times_shift_with_the_reference(case, shift):
    check_time_shift(case, shift)


def test_no_retrace_across_examples():
    """New numbers reuse the compiled program of their order."""
    one, _ = programs(2)
    case = (np.array([2.0]), np.array([1.0, 1.0, 2.0]), 3.0, 1.0, 0.5)
    one(*point(*case))
    size = one._cache_size()
    one(*point(np.array([1.0]), np.array([1.0, 3.0, 2.0]), 7.0, 2.0, 0.1, r=2.0, start=0.7))
    assert one._cache_size() == size


@pytest.mark.slow
@HEAVY
@given(loops())
def test_stability_agrees_with_poles_heavy(case):
    check_stability_agrees(case)


@pytest.mark.slow
@HEAVY
@given(st.sampled_from([2, 3]).flatmap(lambda o: st.lists(loops((o,)), min_size=8, max_size=8)))
def test_vmap_equals_loop_heavy(cases):
    check_vmap_equals_loop(cases)


@pytest.mark.slow
@HEAVY
@given(loops(), SCALES)
def test_scaling_heavy(case, scale):
    check_scaling(case, scale)


@pytest.mark.slow
@HEAVY
@given(loops(), SHIFTS)
def test_time_shift_heavy(case, shift):
    check_time_shift(case, shift)
