"""Ground vehicles: the Dubins car with force and torque inputs (DiffTune's benchmark).

============================  ====================================  ==========================
kind                          state ``x0``                          output ``y``
============================  ====================================  ==========================
dubins_car                    ``[px, py, theta, v, omega]``         the full state
============================  ====================================  ==========================

The output leads with the position, so a 2-channel position reference compares with
``y[:2]`` (the metrics read the first ``nr`` output channels).
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxctrl import registry as _R
from jaxctrl._types import Plant
from jaxctrl.plants import _state as _st
from jaxctrl.plants.analytic import ode_plant


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def dubins_car(m=1.0, J=1.0, x0=(0.0, 0.0, 0.0, 0.0, 0.0), integrator="rk4") -> Plant:
    """A unicycle driven by a forward force and a yaw torque (Cheng et al., DiffTune, 2022).

    ::

        px' = v cos(theta)        py' = v sin(theta)        theta' = omega
        v'  = (F + d_0) / m       omega' = (M + d_1) / J

    State (and output, ``(5,)``): position ``px``, ``py`` (m), heading ``theta`` (rad, from the
    x axis, counter-clockwise), forward speed ``v`` (m/s, along the body x axis), yaw rate
    ``omega`` (rad/s). Input ``u = [F, M]``: force along the body x axis (N) and yaw moment
    (N m); the disturbance ``d`` (2,) adds to it. ``m`` (kg) and ``J`` (kg m^2) are params.
    ``integrator``: ``"rk4"`` (default) or ``"euler"`` (the plant is neither mechanical in the
    ``[q, v]`` sense nor linear, so ``semi_implicit`` and ``zoh`` do not apply).
    """
    _R.positive("dubins_car", "m", m, "a mass, kg")
    _R.positive("dubins_car", "J", J, "an inertia, kg m^2")
    _R.finite("dubins_car", "x0", x0, "initial state")

    def f(p, x, u, d):
        theta, v, omega = x[2], x[3], x[4]
        return (
            v * jnp.cos(theta),
            v * jnp.sin(theta),
            omega,
            (u[0:1] + d[0:1]) / p["m"],
            (u[1:2] + d[1:2]) / p["J"],
        )

    params = {"m": _f(m), "J": _f(J), "x0": _f(x0) * jnp.ones(5)}
    return ode_plant(
        f, lambda p, x: _st.join(x), params, nu=2, ny=5, kind="dubins_car", integrator=integrator, components=True
    )
