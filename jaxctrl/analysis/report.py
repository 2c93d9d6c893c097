"""The whole linear-analysis report of a loop, as plain Python values."""

from __future__ import annotations

import numpy as np

from jaxctrl._experiment import Experiment
from jaxctrl.analysis.frequency import margins
from jaxctrl.analysis.linearise import Loop, loop_of
from jaxctrl.analysis.polynomials import (
    CRITICAL_TOL,
    PADE_ORDER,
    _trim,
    cancelled,
    characteristic_polynomial,
    controller_tf,
    dominant,
    is_stable,
    loop_tf,
    poles,
)
from jaxctrl.analysis.routh import routh_hurwitz


def analyze_loop(loop: Loop, *, pade_order: int = PADE_ORDER, critical_tol: float = CRITICAL_TOL) -> dict:
    """Every linear-analysis quantity of a loop as plain Python values (``inf`` / ``nan`` kept).

    Keys: ``characteristic_polynomial`` (monic, highest power first), ``poles`` (``[re, im]``
    pairs), ``stable``, ``routh`` (rows, first_column, sign_changes, special, verdict),
    ``damping_ratio``, ``natural_frequency``, ``classification`` (a name in
    :data:`jaxctrl.CLASSES`), ``gain_margin`` (absolute), ``phase_margin`` (deg),
    ``phase_crossover_frequency``, ``gain_crossover_frequency`` (rad/s), ``ms``, and ``model``
    (how the loop was modelled: plant and controller transfer functions, dead time, Pade order,
    linearisation point, poles cancelled by loop zeros, the frequency of Ms, notes).
    """
    char = characteristic_polynomial(loop, pade_order)
    pl = poles(char)
    num_l = _trim(loop_tf(loop, pade_order)[0])
    zl = np.roots(num_l) if num_l.size > 1 else np.zeros(0)
    zeta, wn, cls = dominant(pl, zeros=zl, critical_tol=critical_tol)
    canc = pl[cancelled(pl, zl)]
    rh = routh_hurwitz(char)
    m = margins(loop)
    nc, dc = controller_tf(loop.pid)
    model = {
        "plant_kind": loop.plant.kind,
        "plant_num": loop.plant.num.tolist(),
        "plant_den": loop.plant.den.tolist(),
        "controller": dict(loop.pid._asdict()),
        "controller_num": nc.tolist(),
        "controller_den": dc.tolist(),
        "delay": loop.delay,
        "delay_model": (
            f"exact e^(-s theta) in the frequency domain; Pade [{pade_order}/{pade_order}] "
            "for the polynomial, poles, Routh table and damping"
        )
        if loop.delay > 0
        else "none",
        "pade_order": pade_order if loop.delay > 0 else None,
        "linearisation": None
        if loop.plant.x_eq is None
        else {"x_eq": loop.plant.x_eq.tolist(), "u_eq": loop.plant.u_eq.tolist()},
        "cancelled_poles": [[float(p.real), float(p.imag)] for p in canc],
        "ms_frequency": m.ms_frequency,
        "critical_tol": critical_tol,
        "notes": list(loop.notes),
    }
    return {
        "characteristic_polynomial": char.tolist(),
        "poles": [[float(p.real), float(p.imag)] for p in pl],
        "stable": is_stable(pl),
        "routh": rh._asdict(),
        "damping_ratio": zeta,
        "natural_frequency": wn,
        "classification": cls,
        "gain_margin": m.gain_margin,
        "phase_margin": m.phase_margin,
        "phase_crossover_frequency": m.phase_crossover_frequency,
        "gain_crossover_frequency": m.gain_crossover_frequency,
        "ms": m.ms,
        "model": model,
    }


def analyze(
    system,
    params: dict | None = None,
    reference=None,
    *,
    t_ref: float | None = None,
    control_period: float | None = None,
    sample_delay: bool = False,
    pade_order: int = PADE_ORDER,
    critical_tol: float = CRITICAL_TOL,
) -> dict:
    """Linear analysis of a closed loop (see :func:`analyze_loop` for the keys).

    Args:
      system, params, reference: as for :func:`jaxctrl.rollout`; or a :class:`jaxctrl.Experiment`
        (a task) as ``system``, which supplies them, ``control_period`` and ``t_ref`` (its horizon).
      t_ref: time at which the reference gives the linearisation point (s).
      control_period, sample_delay: see :func:`loop_of`.
      pade_order: order of the Pade approximant used for the poles when there is dead time.
      critical_tol: tolerance on ``|zeta - 1|`` for ``critically_damped``.
    """
    if isinstance(system, Experiment):
        exp = system
        system, params = exp.system, exp.params if params is None else params
        reference = exp.reference if reference is None else reference
        t_ref = exp.horizon if t_ref is None else t_ref
        control_period = exp.control_period if control_period is None else control_period
    elif params is None:
        raise TypeError("analyze(system, params, reference, ...): give params, or an Experiment alone")
    loop = loop_of(system, params, reference, t_ref=t_ref, control_period=control_period, sample_delay=sample_delay)
    return analyze_loop(loop, pade_order=pade_order, critical_tol=critical_tol)
