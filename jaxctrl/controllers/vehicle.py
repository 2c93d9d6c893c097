"""Trajectory tracking for planar vehicles: DiffTune's Dubins-car law."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jaxctrl import registry as _R
from jaxctrl._types import Controller

# Reference speed (m/s) below which its heading and yaw rate are undefined: the heading error is
# taken as 0 and the yaw-rate reference as 0 (the reference is at rest, nothing to turn towards).
V_MIN = 1e-6


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


class DubinsTrackingState(NamedTuple):
    """Controller state of :func:`dubins_tracking`."""

    omega_ref: jnp.ndarray  # (1,) yaw-rate reference at the previous update, rad/s
    started: jnp.ndarray  # (1,) bool: omega_ref holds a previous update


def wrap_angle(a):
    """``a`` wrapped to ``(-pi, pi]`` (rad); derivative 1 away from the cut."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def dubins_tracking(kp=5.0, kd=5.0, k_theta=5.0, k_omega=5.0, m=1.0, J=1.0) -> Controller:
    """DiffTune's Dubins-car tracking law (Cheng et al., arXiv 2209.10021), for ``dubins_car``.

    With the car's heading ``b = (cos theta, sin theta)`` and the position reference ``p_r``,
    its velocity ``v_r`` and acceleration ``a_r`` (the :class:`RefSample`, each ``(2,)``)::

        F = m (kp e_p.b + kd e_v.b + a_r.b),     e_p = p_r - p,  e_v = v_r - v b
        M = J (k_theta e_theta + k_omega e_omega + omega_r')
        e_theta = wrap(theta_r - theta) in (-pi, pi],  theta_r = atan2(v_r)
        e_omega = omega_r - omega,                     omega_r = (v_rx a_ry - v_ry a_rx) / |v_r|^2

    ``theta_r`` is the heading of the reference velocity and ``omega_r`` its turn rate. DiffTune's
    code (``examples/dubincar/controller.m`` of Sheng-Cheng/DiffTuneOpenSource) integrates a
    reference car and uses its heading and yaw rate; for a forward-moving reference
    (``|v_r| > 0``) these are the same. The unwrapped heading difference of DiffTune equals the
    wrapped one while it stays within ``(-pi, pi]``.

    ``omega_r'`` (the yaw-acceleration feedforward) needs the reference's jerk, which a
    :class:`RefSample` does not carry: it is the backward difference ``(omega_r,k -
    omega_r,k-1) / h`` over the controller period, carried in the controller state (0 at the
    first update). It is exact (zero up to rounding) for references of constant curvature and
    speed, such as :func:`jaxctrl.signals.circle` at constant speed, and first-order accurate,
    half a period late, otherwise.

    Below a reference speed of :data:`V_MIN` the heading and yaw-rate references are undefined:
    ``e_theta`` and ``omega_r`` are taken as 0 (double ``where``, so gradients stay finite).

    Args:
      kp: position gain, 1/s^2.
      kd: velocity gain, 1/s.
      k_theta: heading gain, 1/s^2.
      k_omega: yaw-rate gain, 1/s.
      m: the controller's model of the car's mass, kg.
      J: the controller's model of its yaw inertia, kg m^2.

    The controller reads ``y = [px, py, theta, v, omega]`` (5,) (m, m, rad, m/s, rad/s) and
    returns ``u = [F, M]`` (2,) (N, N m).
    """
    for name, v in (("kp", kp), ("kd", kd), ("k_theta", k_theta), ("k_omega", k_omega)):
        _R.finite("dubins_tracking", name, v)
    _R.positive("dubins_tracking", "m", m, "a mass, kg")
    _R.positive("dubins_tracking", "J", J, "an inertia, kg m^2")
    params = {"kp": _f(kp), "kd": _f(kd), "k_theta": _f(k_theta), "k_omega": _f(k_omega), "m": _f(m), "J": _f(J)}

    def init(p, y0):
        z = jnp.zeros_like(_f(y0)[:1])
        return DubinsTrackingState(z, jnp.zeros((1,), bool))

    def update(p, s, ref, y, h):
        px, py, theta, v, omega = (y[i : i + 1] for i in range(5))
        c, sn = jnp.cos(theta), jnp.sin(theta)
        r, vr, ar = ref.value, ref.rate, ref.accel
        vx, vy, ax, ay = vr[0:1], vr[1:2], ar[0:1], ar[1:2]
        # Errors projected on the body axis b: the force acts along it.
        ep_b = (r[0:1] - px) * c + (r[1:2] - py) * sn
        ev_b = vx * c + vy * sn - v
        ar_b = ax * c + ay * sn
        force = p["m"] * (p["kp"] * ep_b + p["kd"] * ev_b + ar_b)
        speed2 = vx * vx + vy * vy
        moving = speed2 > V_MIN * V_MIN
        theta_r = jnp.arctan2(jnp.where(moving, vy, 0.0), jnp.where(moving, vx, 1.0))
        e_theta = jnp.where(moving, wrap_angle(theta_r - theta), 0.0)
        omega_r = jnp.where(moving, (vx * ay - vy * ax) / jnp.where(moving, speed2, 1.0), 0.0)
        domega_r = jnp.where(s.started, (omega_r - s.omega_ref) / h, 0.0)
        moment = p["J"] * (p["k_theta"] * e_theta + p["k_omega"] * (omega_r - omega) + domega_r)
        return jnp.concatenate([force, moment]), DubinsTrackingState(omega_r, jnp.ones_like(s.started))

    return Controller(init, update, params, "dubins_tracking")
