"""Linear analysis of a closed loop: characteristic polynomial, poles, Routh-Hurwitz, damping, margins.

The loop is a SISO plant ``G(s) e^{-theta s}`` in unit negative feedback with a PID-family controller
(``e = r - y``), taken in continuous time::

    C(s) = kp + ki / s + kd s / (Tf s + 1)        (Tf = derivative_filter)
    L(s) = C(s) G(s) e^{-theta s}                 (the loop transfer function)

This is the feedback path: the setpoint weights ``b_weight``, ``c_weight`` and ``u_bias`` shape the
reference response only and do not move the poles. The controller is treated as continuous; its
sample-and-hold (period ``h``) adds a lag of about ``h / 2`` that is ignored unless
``sample_delay=True`` adds it to ``theta``. Saturation, actuator and sensor elements are ignored
(noted in ``Loop.notes``).

Plants:

- LTI kinds (``first_order``, ``double_integrator``, ``mass_spring_damper``, ``transfer_function``,
  ``state_space``, ``fopdt``) give ``plant.linear(params) -> (A, B, C, D, delay)``: exact.
- ODE plants (``pendulum``, ``single_joint``, ``cart_slope``, ...) are linearised with ``jax.jacfwd``
  of ``plant.ode`` at the equilibrium of the reference: the state and input with ``y = r`` and
  ``xdot = 0`` (``r`` = the reference's final value), found by Newton's method. Ignorable
  coordinates (no equation depends on them, e.g. a cart's position) are left free to drift and
  are removed from the linear model.

Dead time: the frequency response (margins, crossovers, Ms) uses the exact ``e^{-j w theta}``.
Polynomial quantities (characteristic polynomial, poles, Routh table, damping, classification)
need a rational loop: with ``theta > 0`` they use the ``[N/N]`` Pade approximant of
``e^{-theta s}`` (``pade_order``, default 4) and say so.

Conventions: polynomials are coefficient arrays, highest power first; the characteristic
polynomial is monic. Gain margin is absolute (not dB), phase margin in degrees, frequencies in
rad/s; ``Ms = max_w |1 / (1 + L(jw))|``. Where the Nyquist curve crosses the negative real axis
or the unit circle several times, the gain margin closest to 1 (in log) and the smallest |phase
margin| are reported (python-control's choice). Everything here is numpy float64: it is
analysis, not rollout.

One module per concept:

- :mod:`~jaxctrl.analysis.linearise`: the loop's linear model (:func:`loop_of`, :func:`plant_model`,
  :func:`operating_point`, :func:`pid_of`, :func:`reference_value`);
- :mod:`~jaxctrl.analysis.polynomials`: transfer functions, Pade, characteristic polynomial, poles,
  dominant damping, cancellation, stability;
- :mod:`~jaxctrl.analysis.routh`: the Routh-Hurwitz array (:func:`routh_hurwitz`) and its batched
  strict test (:func:`routh_stable`, used by the sweeps' stability maps);
- :mod:`~jaxctrl.analysis.frequency`: ``L(jw)``, frequency grid, crossings, margins and ``Ms``;
- :mod:`~jaxctrl.analysis.locus`: root locus, stability boundaries, critical gain;
- :mod:`~jaxctrl.analysis.phase_plane`: two-state vector fields, equilibria, trajectories;
- :mod:`~jaxctrl.analysis.report`: :func:`analyze_loop` and :func:`analyze`, every quantity at once.
"""

from jaxctrl.analysis.frequency import (
    Margins,
    crossings,
    frequency_grid,
    frequency_response,
    margins,
    unwrapped_phase,
)
from jaxctrl.analysis.linearise import (
    PID,
    Loop,
    PlantModel,
    ignorable,
    loop_of,
    operating_point,
    pid_of,
    plant_model,
    reference_value,
)
from jaxctrl.analysis.locus import (
    axis_poles,
    critical_gain,
    locus_ends,
    locus_polynomials,
    poles_at,
    root_locus,
    stability_boundaries,
)
from jaxctrl.analysis.phase_plane import fixed_points, integrate, open_field, vector_field
from jaxctrl.analysis.polynomials import (
    AXIS_TOL,
    CRITICAL_TOL,
    PADE_ORDER,
    cancelled,
    characteristic_polynomial,
    controller_tf,
    dominant,
    is_stable,
    loop_tf,
    pade,
    poles,
)
from jaxctrl.analysis.report import analyze, analyze_loop
from jaxctrl.analysis.routh import Routh, routh_hurwitz, routh_stable

__all__ = [
    "AXIS_TOL",
    "CRITICAL_TOL",
    "Loop",
    "Margins",
    "PADE_ORDER",
    "PID",
    "PlantModel",
    "Routh",
    "analyze",
    "analyze_loop",
    "axis_poles",
    "cancelled",
    "characteristic_polynomial",
    "controller_tf",
    "critical_gain",
    "crossings",
    "dominant",
    "fixed_points",
    "frequency_grid",
    "frequency_response",
    "ignorable",
    "integrate",
    "is_stable",
    "locus_ends",
    "locus_polynomials",
    "loop_of",
    "loop_tf",
    "margins",
    "open_field",
    "operating_point",
    "pade",
    "pid_of",
    "plant_model",
    "poles",
    "poles_at",
    "reference_value",
    "root_locus",
    "routh_hurwitz",
    "routh_stable",
    "stability_boundaries",
    "unwrapped_phase",
    "vector_field",
]
