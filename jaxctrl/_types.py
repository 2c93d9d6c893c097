"""The building blocks of a closed loop: plants, controllers, actuators, sensors, signals.

Every block is a NamedTuple of pure functions plus ``params``, a dict of default parameter
arrays. Functions never read the defaults: the caller passes a params pytree in (so gains are
traced array leaves that can be vmapped, differentiated and changed without recompiling) and
gets new state out. Static structure (integrator, form, buffer sizes) is fixed when the block
is built and closed over by its functions.

Shapes: plant inputs ``u`` are ``(nu,)``, outputs ``y`` are ``(ny,)``, signals are ``(n,)``.
Scalar parameters are 0-d arrays so a sweep can stack them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax.numpy as jnp

PyTree = Any
Params = dict[str, Any]


def _identity_prepare(params: Params, dt: float) -> Params:
    del dt
    return params


class Plant(NamedTuple):
    """A dynamical system ``x_{k+1} = step(params, x_k, u_k, d_k, dt)``, ``y_k = observe(x_k)``.

    Attributes:
      init: ``(params) -> state``; the initial state is ``params["x0"]``.
      step: ``(params, state, u, d, dt) -> state``; ``u``, ``d`` of shape ``(nu,)``, ``dt`` in s.
      observe: ``(params, state) -> y`` of shape ``(ny,)``.
      params: default parameters (dict of arrays; field names as in task files).
      nu, ny: input and output sizes (static).
      kind: the task-file ``kind`` this plant was built from.
      prepare: ``(params, dt) -> params`` run once per rollout before the time loop (e.g. exact
        discretisation); its result is what ``step`` receives. Identity by default.
      linear: ``(params) -> (A, B, C, D, delay)`` continuous-time LTI model, or ``None`` for
        non-linear plants (used by the analysis layer).
      ode: ``(params, x, u, d) -> xdot``, the continuous vector field of an ODE plant whose
        state is the flat array ``x`` (``None`` otherwise); ``jax.jacfwd`` of it linearises.
      costly_observe: ``observe`` does real work (forward kinematics): the time loop then
        carries ``y`` from step to step; otherwise it calls ``observe`` at every step and the
        loop carries the state alone (less memory traffic per step on accelerators).
    """

    init: Callable[[Params], PyTree]
    step: Callable[..., PyTree]
    observe: Callable[[Params, PyTree], jnp.ndarray]
    params: Params
    nu: int
    ny: int
    kind: str = "custom"
    prepare: Callable[[Params, float], Params] = _identity_prepare
    linear: Callable[[Params], tuple] | None = None
    ode: Callable[..., jnp.ndarray] | None = None
    costly_observe: bool = False


class RefSample(NamedTuple):
    """A reference at one instant: value and its first two time derivatives, each ``(nr,)``."""

    value: jnp.ndarray
    rate: jnp.ndarray
    accel: jnp.ndarray


class Controller(NamedTuple):
    """A feedback law ``u_k, c_{k+1} = update(params, c_k, r_k, y_k, h)``.

    Attributes:
      init: ``(params, y0) -> cstate``.
      update: ``(params, cstate, reference: RefSample, y, h) -> (u, cstate)``; ``h`` is the
        controller period in s; ``u`` of shape ``(nu,)``.
      params: default gains and settings (arrays).
      kind: the task-file ``kind``.
    """

    init: Callable[[Params, jnp.ndarray], PyTree]
    update: Callable[..., tuple[jnp.ndarray, PyTree]]
    params: Params
    kind: str = "custom"


class Element(NamedTuple):
    """An actuator or sensor element: ``out, s_{k+1} = apply(params, s_k, x, dt)``.

    Attributes:
      init: ``(params, x0) -> state``; ``x0`` is the first input, giving the signal's shape.
      apply: ``(params, state, x, dt) -> (out, state)``. Randomness comes from a seed in
        ``params`` and a counter in ``state`` (no key argument). An actuator element that needs
        the plant output declares a keyword ``y`` (see :mod:`jaxctrl.elements`).
      params: default parameters.
      kind: a short name.
    """

    init: Callable[[Params, jnp.ndarray], PyTree]
    apply: Callable[..., tuple[jnp.ndarray, PyTree]]
    params: Params
    kind: str = "identity"


class Signal(NamedTuple):
    """A time signal ``value(params, t) -> (n,)``; zero before ``t = 0`` by convention.

    Attributes:
      value: ``(params, t) -> (n,)`` array; ``t`` a scalar time in s.
      params: default parameters.
      kind: the task-file ``kind``.
    """

    value: Callable[[Params, jnp.ndarray], jnp.ndarray]
    params: Params
    kind: str = "constant"
