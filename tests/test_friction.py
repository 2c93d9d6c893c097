"""Dry friction in the mechanical plants: closed-form sliding, breakaway, stick-slip stability.

References: a block decelerating under Coulomb friction (stopping distance v0^2 m / (2 Fc)),
a Coulomb-damped oscillator (amplitude falls by 2 Fc / k per half cycle and sticks once
|k x| <= Fs), the breakaway threshold, and the P-under-stiction bound 0 < e <= Fs / kp.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxctrl as jc


def traj(plant, ctrl, ref, steps, dt, params=None, disturbance=None):
    sys = jc.closed_loop(plant, ctrl, disturbance=disturbance)
    p = jc.default_params(sys, ref) if params is None else params
    return jax.jit(lambda p: jc.rollout(sys, p, ref, steps, dt, record="trajectory"))(p).trajectory


def zero():
    return jc.signals.step(0.0)  # built inside each test, so it follows the x64 setting


def test_sliding_block_stops_at_the_closed_form_distance(x64):
    m, fc, v0, dt = 2.0, 1.0, 3.0, 1e-3
    plant = jc.plants.double_integrator(m, x0=(0.0, v0), coulomb=fc, static=1.5)
    tr = traj(plant, jc.controllers.open_loop(), zero(), 8000, dt)
    y = np.asarray(tr.y[:, 0])
    stop = v0**2 * m / (2 * fc)  # 9 m after t = v0 m / fc = 6 s
    np.testing.assert_allclose(y[-1], stop, rtol=1e-9)
    t = np.asarray(tr.t)
    moving = t < 6.0 - dt
    a = fc / m
    np.testing.assert_allclose(y[moving], v0 * t[moving] - 0.5 * a * t[moving] ** 2, rtol=1e-9, atol=1e-12)
    assert np.all(y[t > 6.0 + dt] == y[-1])  # at rest: held exactly, no creep


def test_stopping_distance_gradient_in_coulomb(x64):
    # d/dFc [v0^2 m / (2 Fc)] = -v0^2 m / (2 Fc^2) through the stick-slip step.
    m, v0, dt = 2.0, 3.0, 1e-3
    plant = jc.plants.double_integrator(m, x0=(0.0, v0), coulomb=1.0, static=1.5)
    sys = jc.closed_loop(plant, jc.controllers.open_loop())
    p = jc.default_params(sys, zero())

    def final(fc):
        q = {**p, "plant": {**p["plant"], "coulomb": fc}}
        return jc.rollout(sys, q, zero(), 8000, dt, record="trajectory").trajectory.y[-1, 0]

    g = jax.jit(jax.grad(final))(1.0)
    np.testing.assert_allclose(float(g), -(v0**2) * m / 2, rtol=1e-3)
    fcs = jnp.array([0.8, 1.0, 1.2])
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(final))(fcs)), v0**2 * m / (2 * np.asarray(fcs)), rtol=1e-6)


@pytest.mark.parametrize("force,moves", [(0.99, False), (1.2, True)])
def test_breakaway_threshold(x64, force, moves):
    m, fc, fs, dt, steps = 1.0, 0.5, 1.0, 1e-3, 1000
    plant = jc.plants.double_integrator(m, coulomb=fc, static=fs)
    tr = traj(plant, jc.controllers.open_loop(), jc.signals.step(force), steps, dt)
    y = np.asarray(tr.y[:, 0])
    if not moves:
        np.testing.assert_array_equal(y, 0.0)
    else:
        t = np.asarray(tr.t)
        np.testing.assert_allclose(y, 0.5 * (force - fc) / m * t**2, rtol=1e-9, atol=1e-12)


def test_coulomb_oscillator_amplitudes_and_sticking(x64):
    # m x'' + k x = -Fc sign(x'): extremes at |x_n| = x0 - 2 n Fc / k, sticks once |k x| <= Fs.
    m, k, fc, fs, x0, dt = 1.0, 10.0, 0.5, 0.8, 1.03, 1e-3
    plant = jc.plants.mass_spring_damper(m, 0.0, k, x0=(x0, 0.0), coulomb=fc, static=fs)
    tr = traj(plant, jc.controllers.open_loop(), zero(), 12000, dt)
    y = np.asarray(tr.y[:, 0])
    v = np.diff(y)
    turning = np.where((v[1:] * v[:-1] < 0) | ((v[:-1] != 0) & (v[1:] == 0)))[0] + 1
    extremes = np.abs(y[turning])
    n = len(extremes)
    expect = x0 - 2 * np.arange(1, n + 1) * fc / k
    np.testing.assert_allclose(extremes, expect, atol=2e-4)
    assert n == 10 and abs(k * y[-1]) <= fs and expect[-1] > 0  # 1.03 -> 0.93 -> ... -> 0.03
    final = turning[-1]
    assert np.all(y[final:] == y[-1])  # stuck for good


def test_stick_slip_stable_at_a_coarse_step():
    # dt = 0.05 s is a fifth of the oscillator's time constant sqrt(m / k): still no chatter.
    plant = jc.plants.mass_spring_damper(
        1.0, 0.0, 10.0, x0=(1.0, 0.0), coulomb=0.5, static=0.8, integrator="semi_implicit"
    )
    tr = traj(plant, jc.controllers.open_loop(), zero(), 400, 0.05)
    y = np.asarray(tr.y[:, 0])
    assert abs(10.0 * y[-1]) <= 0.8
    assert np.all(y[200:] == y[-1])
    energy = 0.5 * 10.0 * y**2 + 0.5 * (np.diff(y, prepend=y[0]) / 0.05) ** 2
    assert energy[-1] < energy[0]


def test_static_friction_holds_a_pendulum_and_joint(x64):
    pend = jc.plants.pendulum(1.0, 1.0, 0.0, 9.81, x0=(0.1, 0.0), static=2.0)  # gravity 0.98 N m < 2
    np.testing.assert_array_equal(np.asarray(traj(pend, jc.controllers.open_loop(), zero(), 500, 1e-3).y), 0.1)
    slips = jc.plants.pendulum(1.0, 1.0, 0.0, 9.81, x0=(0.5, 0.0), static=2.0)  # 4.7 N m > 2
    assert float(traj(slips, jc.controllers.open_loop(), zero(), 500, 1e-3).y[-1, 0]) < 0.5
    joint = jc.plants.single_joint(1.0, 0.0, 5.0, coulomb=3.0, static=6.0)  # cos(0) * 5 < 6: held
    np.testing.assert_array_equal(np.asarray(traj(joint, jc.controllers.open_loop(), zero(), 500, 1e-3).y), 0.0)


@pytest.mark.slow
def test_zero_friction_is_the_frictionless_plant_bit_for_bit():
    ref = jc.signals.step(1.0)
    ctrl = jc.controllers.pid(kp=10.0, ki=2.0, kd=3.0)
    a = traj(jc.plants.mass_spring_damper(1.0, 2.0, 4.0), ctrl, ref, 1000, 1e-3)
    b = traj(jc.plants.mass_spring_damper(1.0, 2.0, 4.0, friction=True), ctrl, ref, 1000, 1e-3)
    np.testing.assert_array_equal(np.asarray(a.y), np.asarray(b.y))
    assert "coulomb" not in jc.plants.mass_spring_damper().params
    assert {"coulomb", "static", "b"} <= set(jc.plants.double_integrator(coulomb=0.1).params)


def test_ode_stays_the_smooth_part():
    plant = jc.plants.mass_spring_damper(2.0, 3.0, 5.0, coulomb=1.0, static=2.0)
    jac = jax.jacfwd(lambda x: plant.ode(plant.params, x, jnp.zeros(1), jnp.zeros(1)))(jnp.array([0.1, 0.2]))
    np.testing.assert_allclose(np.asarray(jac), [[0.0, 1.0], [-2.5, -1.5]], rtol=1e-6)


def test_p_under_stiction_stops_short_and_pi_pushes_through():
    kp, fs = 2.0, 0.5
    plant = jc.plants.single_joint(0.1, 1.0, coulomb=0.3, static=fs)
    ref = jc.signals.step(1.0)
    p_run = traj(plant, jc.controllers.p(kp=kp), ref, 8000, 1e-3)
    y = np.asarray(p_run.y[:, 0])
    e = 1.0 - y[-1]
    assert 0 < e <= fs / kp
    assert np.all(y[-2000:] == y[-1])  # stuck
    pi_run = traj(plant, jc.controllers.pi(kp=kp, ki=1.0), ref, 16000, 1e-3)
    ypi = np.asarray(pi_run.y[:, 0])
    assert ypi.max() > 1.0 > y.max()  # the integral drives it through the stuck point
    assert abs(1.0 - ypi[-1]) < e
