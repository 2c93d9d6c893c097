"""Classical PID tuning rules and the experiments that feed them, run as simulations.

Experiments (each on the task's own plant, actuator and sensor, with the controller swapped):

- :func:`ultimate_simulation`: Ziegler-Nichols closed loop. A P-only loop is swept over a log
  grid of gains in one ``jax.vmap`` of the rollout, then bisected on the bracket where the
  oscillation stops decaying; works for any plant (non-linear, MJX) because it only simulates.
- :func:`ultimate_analytic`: the same two numbers from the linear model, ``Ku = 1 / |G(j w180)|``,
  ``Pu = 2 pi / w180`` with the exact dead time.
- :func:`step_test` / :func:`step_test_analytic`: the reaction curve (open-loop step response;
  tangent at the inflection point gives process gain ``K``, dead time ``L`` and time constant
  ``T``), simulated or from the exact LTI step response.
- :func:`relay_test`: a virtual relay experiment (Astrom-Hagglund) with hysteresis;
  ``Ku ~ 4 d / (pi a)`` from the describing function of the relay.

Rules map those numbers to gains: :func:`ziegler_nichols_closed`, :func:`ziegler_nichols_open`,
:func:`cohen_coon`, :func:`simc`, :func:`amigo`. Each returns ``{"P"|"PI"|"PID": Gains}``; a
:class:`Gains` holds both the parallel (``kp, ki, kd``) and standard (``K, Ti, Td``) forms, with
``kp = K``, ``ki = K / Ti``, ``kd = K Td`` (``Ti = inf``: no integral action).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

FORMS = ("P", "PI", "PID")


class Gains(NamedTuple):
    """One PID setting in both forms (floats; ``Ti = inf`` means no integral)."""

    kp: float
    ki: float
    kd: float
    K: float
    Ti: float
    Td: float

    def params(self, form: str = "parallel") -> dict:
        """Controller params (0-d float arrays) ready for a task or ``jaxctrl tune`` seed."""
        import jax.numpy as jnp

        f = jnp.result_type(float)
        if form == "standard":
            return {"K": jnp.asarray(self.K, f), "Ti": jnp.asarray(self.Ti, f), "Td": jnp.asarray(self.Td, f)}
        if form != "parallel":
            raise ValueError(f"form must be 'parallel' or 'standard', got {form!r}")
        return {"kp": jnp.asarray(self.kp, f), "ki": jnp.asarray(self.ki, f), "kd": jnp.asarray(self.kd, f)}

    def overrides(self) -> list[str]:
        """``--set`` strings for a parallel-form PID task (``controller.kp=...`` etc.)."""
        return [f"controller.{k}={getattr(self, k):.6g}" for k in ("kp", "ki", "kd")]


def standard(K: float, Ti: float = math.inf, Td: float = 0.0) -> Gains:
    """Gains from the standard (ideal) form ``K (1 + 1 / (Ti s) + Td s)``."""
    K, Ti, Td = float(K), float(Ti), float(Td)
    return Gains(K, 0.0 if math.isinf(Ti) else K / Ti, K * Td, K, Ti, Td)


def series(Kc: float, Ti: float, Td: float) -> Gains:
    """Gains from the series (interacting) form ``Kc (1 + 1 / (Ti s)) (1 + Td s)``."""
    f = 1.0 + Td / Ti
    return standard(Kc * f, Ti * f, Td / f)


def _need(name, value, positive=True):
    if not math.isfinite(value) or (positive and value <= 0):
        raise ValueError(f"tuning rule needs a finite positive {name}, got {value}")


# ------------------------------------------------------------------------------------------
# Rules.


def ziegler_nichols_closed(ku: float, pu: float) -> dict:
    """Ziegler-Nichols closed loop (lecture notes): P ``0.5 Ku``; PI ``0.45 Ku, Pu / 1.2``;
    PID ``0.6 Ku, Pu / 2, Pu / 8``."""
    _need("ultimate gain", ku)
    _need("ultimate period", pu)
    return {
        "P": standard(0.5 * ku),
        "PI": standard(0.45 * ku, pu / 1.2),
        "PID": standard(0.6 * ku, pu / 2.0, pu / 8.0),
    }


def ziegler_nichols_open(K: float, L: float, T: float) -> dict:
    """Ziegler-Nichols reaction curve: P ``T / (K L)``; PI ``0.9 T / (K L), 3.33 L``; PID as the
    lecture notes give it, ``1.5 T / (K L), 2.5 L, 0.4 L`` (the 1942 paper: 1.2, 2 L, 0.5 L)."""
    _need("process gain", abs(K))
    _need("dead time", L)
    _need("time constant", T)
    a = T / (K * L)
    return {"P": standard(a), "PI": standard(0.9 * a, L / 0.3), "PID": standard(1.5 * a, 2.5 * L, 0.4 * L)}


def cohen_coon(K: float, L: float, T: float) -> dict:
    """Cohen-Coon (1953) for first order plus dead time, ``r = L / T``."""
    _need("process gain", abs(K))
    _need("dead time", L)
    _need("time constant", T)
    r = L / T
    a = 1.0 / (K * r)
    return {
        "P": standard(a * (1.0 + r / 3.0)),
        "PI": standard(a * (0.9 + r / 12.0), L * (30.0 + 3.0 * r) / (9.0 + 20.0 * r)),
        "PID": standard(a * (4.0 / 3.0 + r / 4.0), L * (32.0 + 6.0 * r) / (13.0 + 8.0 * r), 4.0 * L / (11.0 + 2.0 * r)),
    }


def simc(K: float, L: float, T: float, tau_c: float | None = None) -> dict:
    """Skogestad's SIMC (2003) with closed-loop time constant ``tau_c`` (default ``L``).

    P and PI: ``Kc = T / (K (tau_c + L))``, ``Ti = min(T, 4 (tau_c + L))``. PID: the "improved"
    SIMC of Grimholt & Skogestad (2018), the PI setting in series form with ``Td = L / 3``,
    converted to the standard form.
    """
    _need("process gain", abs(K))
    _need("dead time", L, positive=False)
    _need("time constant", T)
    tau_c = L if tau_c is None else float(tau_c)
    _need("tau_c", tau_c)
    kc = T / (K * (tau_c + L))
    ti = min(T, 4.0 * (tau_c + L))
    pid = series(kc, ti, L / 3.0) if L > 0 else standard(kc, ti)
    return {"P": standard(kc), "PI": standard(kc, ti), "PID": pid}


def amigo(K: float, L: float, T: float) -> dict:
    """AMIGO (Astrom & Hagglund 2004) step-response rules for PI and PID (no P rule)."""
    _need("process gain", abs(K))
    _need("dead time", L)
    _need("time constant", T)
    kpi = 0.15 / K + (0.35 - L * T / (L + T) ** 2) * T / (K * L)
    tipi = 0.35 * L + 13.0 * L * T**2 / (T**2 + 12.0 * L * T + 7.0 * L**2)
    kpid = (0.2 + 0.45 * T / L) / K
    tipid = (0.4 * L + 0.8 * T) / (L + 0.1 * T) * L
    tdpid = 0.5 * L * T / (0.3 * L + T)
    return {"PI": standard(kpi, tipi), "PID": standard(kpid, tipid, tdpid)}


RULES_CLOSED = {"ziegler_nichols": ziegler_nichols_closed}
RULES_OPEN = {"ziegler_nichols": ziegler_nichols_open, "cohen_coon": cohen_coon, "simc": simc, "amigo": amigo}


def rules_closed(ku: float, pu: float) -> dict:
    """``{rule: {form: Gains}}`` of every rule that takes ``(Ku, Pu)``."""
    return {name: fn(ku, pu) for name, fn in RULES_CLOSED.items()}


def rules_open(K: float, L: float, T: float, tau_c: float | None = None) -> dict:
    """``{rule: {form: Gains}}`` of every rule that takes the reaction curve ``(K, L, T)``."""
    out = {}
    for name, fn in RULES_OPEN.items():
        out[name] = fn(K, L, T, tau_c) if name == "simc" else fn(K, L, T)
    return out


# ------------------------------------------------------------------------------------------
# Experiment results.


class Ultimate(NamedTuple):
    """Ultimate gain ``Ku`` and period ``Pu`` (s) of the P-only loop, with how they were found."""

    gain: float
    period: float
    details: dict


class ReactionCurve(NamedTuple):
    """Process gain (output / input units), dead time (s) and time constant (s) of a step response."""

    process_gain: float
    dead_time: float
    time_constant: float
    details: dict


def ultimate_analytic(model, *, pade_order: int = 6) -> Ultimate:
    """``Ku``, ``Pu`` of ``kp G(s) e^{-theta s}`` from the frequency response of a linear model.

    Candidates are the frequencies ``w > 0`` where ``G(jw)`` is real and negative; the first
    (lowest gain) across which the P loop goes from stable to unstable (checked at +-1 % with a
    Pade ``[pade_order]`` of the dead time) is the ultimate point.

    Args:
      model: a :class:`jaxctrl.analysis.PlantModel` (see :func:`jaxctrl.analysis.plant_model`).

    Raises:
      ValueError: the P loop never reaches a sustained oscillation (phase never reaches -180 deg
        where the loop loses stability), e.g. a first- or second-order plant without dead time.
    """
    from jaxctrl import analysis as A

    loop = A.Loop(model, A.PID(1.0, 0.0, 0.0), model.delay)
    w180, _ = A.crossings(loop)
    w180 = w180[w180 > 0]
    cands = sorted(zip(1.0 / np.abs(A.frequency_response(loop, w180)), w180, strict=True))

    def stable(k):
        return A.is_stable(
            A.poles(A.characteristic_polynomial(loop._replace(pid=A.PID(k, 0.0, 0.0)), pade_order)), axis_tol=0.0
        )

    for k, w in cands:
        if stable(0.99 * k) and not stable(1.01 * k):
            return Ultimate(float(k), float(2 * np.pi / w), {"source": "frequency response", "frequency": float(w)})
    raise ValueError(
        f"plant {model.kind!r}: no finite ultimate gain (the P loop never loses stability through an "
        "oscillation: its phase does not reach -180 deg where it would); Ziegler-Nichols closed loop does not apply"
    )


def p_only(system, params: dict):
    """The task's loop with P action only, and the params key of the swept gain.

    A controller with ``kp`` / ``ki`` / ``kd`` params (the PID family, per-joint PIDs of arm
    plugins) keeps its structure, limits and ``u_bias`` with ``ki = kd = 0`` and sweeps ``kp``
    (broadcast to the leaf's shape, e.g. one gain for every joint); a standard-form PID sweeps
    ``K`` with ``Ti = inf``, ``Td = 0``. Any other controller is replaced by
    :func:`jaxctrl.controllers.p` (single-input plants).

    Returns:
      ``(system, params, key)``.
    """
    import jax.numpy as jnp

    from jaxctrl import controllers
    from jaxctrl.loop import closed_loop

    cp = dict(params["controller"])
    if "kp" in cp and ("ki" in cp or "kd" in cp):
        for k in ("ki", "kd"):
            if k in cp:
                cp[k] = jnp.zeros_like(cp[k])
        return system, {**params, "controller": cp}, "kp"
    if "K" in cp and "Ti" in cp and "Td" in cp:
        cp["Ti"] = jnp.full_like(cp["Ti"], jnp.inf)
        cp["Td"] = jnp.zeros_like(cp["Td"])
        return system, {**params, "controller": cp}, "K"
    if system.plant.nu != 1:
        raise ValueError(
            f"P-sweep: controller {system.controller.kind!r} has no kp / ki / kd gains and the plant has "
            f"{system.plant.nu} inputs; give the task a PID-family controller"
        )
    psys = closed_loop(system.plant, controllers.p(kp=1.0), system.actuator, system.sensor, system.disturbance)
    pc = dict(psys.controller.params)
    if "u_bias" in cp:
        pc["u_bias"] = cp["u_bias"]
    return psys, {**params, "controller": pc}, "kp"


def _require_siso_input(system, what):
    if system.plant.nu != 1:
        raise ValueError(f"{what}: needs a single-input plant; {system.plant.kind!r} has {system.plant.nu} inputs")


def oscillation_stats(y, dt: float):
    """Amplitude and period statistics of a response ``y`` (``(steps,)``), jax-traceable.

    With ``z = y - mean(y over the last quarter)``: ``amp_mid`` / ``amp_late`` are ``max |z|``
    over the third and the last quarter of the horizon; ``excursion`` is ``max |y - y(0)|``;
    ``period`` is the mean spacing of upward zero crossings of ``z`` in the second half (s,
    ``nan`` with fewer than two), ``crossings`` their count; ``finite`` whether ``y`` stayed finite.
    """
    import jax.numpy as jnp

    n = y.shape[0]
    q = max(n // 4, 1)
    finite = jnp.all(jnp.isfinite(y))
    ys = jnp.where(jnp.isfinite(y), y, 0.0)
    z = ys - jnp.mean(ys[n - q :])
    amp_mid = jnp.max(jnp.abs(z[2 * q : 3 * q]))
    amp_late = jnp.max(jnp.abs(z[3 * q :]))
    excursion = jnp.max(jnp.abs(ys - ys[0]))
    zh = z[n // 2 :]
    up = (zh[:-1] < 0) & (zh[1:] >= 0)
    den = jnp.where(up, zh[1:] - zh[:-1], 1.0)
    tc = (jnp.arange(zh.shape[0] - 1) + jnp.where(up, -zh[:-1] / den, 0.0)) * dt
    count = jnp.sum(up)
    t_first = jnp.min(jnp.where(up, tc, jnp.inf))
    t_last = jnp.max(jnp.where(up, tc, -jnp.inf))
    period = jnp.where(count >= 2, (t_last - t_first) / jnp.maximum(count - 1, 1), jnp.nan)
    return {
        "amp_mid": amp_mid,
        "amp_late": amp_late,
        "excursion": excursion,
        "period": period,
        "crossings": count,
        "finite": finite,
    }


def _sustained(st, ref_scale, blow_ratio=1e3, floor=1e-4):
    """Not decaying in some channel: diverged, or its late oscillation at least as large as before.

    ``st`` holds per-channel :func:`oscillation_stats`; ``ref_scale`` the per-channel size of the
    reference change.
    """
    finite = np.asarray(st["finite"], bool)
    exc = np.asarray(st["excursion"], float)
    late, mid = np.asarray(st["amp_late"], float), np.asarray(st["amp_mid"], float)
    blown = exc > blow_ratio * np.maximum(np.asarray(ref_scale, float), 1e-12)
    growing = (late > mid) & (late > floor * exc)
    return bool(np.any(~finite | blown | growing))


def ultimate_simulation(
    system,
    params: dict | None = None,
    reference=None,
    steps: int | None = None,
    dt: float | None = None,
    *,
    control_period: float | None = None,
    gain_range: tuple | None = None,
    n_sweep: int = 16,
    rtol: float = 1e-3,
    channel: int | None = None,
) -> Ultimate:
    """Ziegler-Nichols ultimate gain and period by simulation: vmapped P sweep, then bisection.

    The loop is made P-only by :func:`p_only` (the task's own controller with ``ki = kd = 0``
    where it has those gains, so limits, ``u_bias`` and per-joint structure stay). For each gain
    every tracked output channel's oscillation about its late mean is measured in the third and
    last quarters of the horizon (:func:`oscillation_stats`); a loop in which some channel's late
    amplitude is not smaller (or that diverges) is "sustained". A log grid of ``n_sweep`` gains
    over ``gain_range`` runs as one ``jax.vmap``; the first stable -> sustained bracket is then
    bisected (geometric midpoint, one jitted rollout per step) until ``hi / lo - 1 <= rtol``.
    ``Ku`` is the bracket's geometric mean and ``Pu`` the oscillation period at its stable end.

    The horizon must hold many periods: the growth rate near ``Ku`` is small, and its sign is
    what is detected. Divergence is not cut short (``blowup = inf``): a run that overflows counts
    as sustained.

    Args:
      system, params, reference, steps, dt, control_period: as for :func:`jaxctrl.rollout`; or
        a :class:`jaxctrl.Experiment` (a task) as ``system``, which supplies them.
      gain_range: ``(lo, hi)`` for the sweep, ``lo > 0``.
      n_sweep: gains in the vmapped sweep.
      rtol: relative width of the final bracket.
      channel: the output channel observed; ``None`` (default) watches every channel the
        reference tracks, and ``Pu`` comes from the one oscillating most.

    Returns:
      :class:`Ultimate` with ``details``: bracket, sweep gains and verdicts, rollouts run.

    Raises:
      ValueError: no stable -> sustained transition on ``gain_range``.
    """
    import jax
    import jax.numpy as jnp

    from jaxctrl._experiment import Experiment
    from jaxctrl.loop import rollout

    if isinstance(system, Experiment):
        exp = system
        system, params = exp.system, exp.params if params is None else params
        reference = exp.reference if reference is None else reference
        steps, dt = exp.steps if steps is None else steps, exp.dt if dt is None else dt
        control_period = exp.control_period if control_period is None else control_period
    elif params is None or reference is None or steps is None or dt is None:
        raise TypeError("ultimate_simulation(system, params, reference, steps, dt, ...): give all, or an Experiment")
    lo_k, hi_k = (1e-3, 1e3) if gain_range is None else (float(gain_range[0]), float(gain_range[1]))
    if not 0 < lo_k < hi_k:
        raise ValueError(f"gain_range must satisfy 0 < lo < hi, got {gain_range}")
    psys, base, key = p_only(system, params)
    dtype = jnp.result_type(float)
    shape = jnp.shape(base["controller"][key])

    def one(kp):
        p = {**base, "controller": {**base["controller"], key: jnp.broadcast_to(kp, shape).astype(dtype)}}
        traj = rollout(
            psys, p, reference, steps, dt, control_period=control_period, record="trajectory", blowup=float("inf")
        ).trajectory
        nr = traj.r.shape[1]
        ys = traj.y[:, :nr] if channel is None else traj.y[:, channel : channel + 1]
        rs = traj.r if channel is None else traj.r[:, channel : channel + 1]
        st = jax.vmap(oscillation_stats, in_axes=(1, None))(ys, dt)
        st["ref_scale"] = jnp.max(jnp.abs(rs - ys[:1]), axis=0)
        return st

    sweep = jax.jit(jax.vmap(one))
    single = jax.jit(one)
    ks = np.geomspace(lo_k, hi_k, n_sweep)
    stats = jax.device_get(sweep(jnp.asarray(ks, dtype)))
    ref_scale = np.max(np.asarray(stats["ref_scale"]), axis=0)  # (channels,)
    if not np.any(np.asarray(stats["excursion"]) > 0) and not np.any(ref_scale > 0):
        raise ValueError("P-sweep: the output never moves; the reference must change (a step) to excite the loop")
    verdict = [_sustained({k: v[i] for k, v in stats.items()}, ref_scale) for i in range(n_sweep)]
    idx = [i for i in range(n_sweep - 1) if not verdict[i] and verdict[i + 1]]
    if not idx:
        raise ValueError(
            f"P-sweep over kp in [{lo_k:g}, {hi_k:g}]: no gain where a stable loop starts to oscillate "
            f"(sustained: {['y' if v else 'n' for v in verdict]}); widen the gain range or lengthen the horizon"
        )
    i = idx[0]
    lo, hi = float(ks[i]), float(ks[i + 1])
    st_lo = {k: v[i] for k, v in stats.items()}
    runs = n_sweep
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        st = jax.device_get(single(jnp.asarray(mid, dtype)))
        runs += 1
        if _sustained(st, ref_scale):
            hi = mid
        else:
            lo, st_lo = mid, st
    period = float(np.asarray(st_lo["period"])[int(np.argmax(np.asarray(st_lo["amp_late"])))])
    if not math.isfinite(period):
        raise ValueError(
            f"P-sweep: the loop stops decaying near {key} = {lo:.6g} but shows no oscillation period there "
            "(fewer than two crossings in the second half of the horizon): lengthen the horizon, or the "
            "loss of stability is not oscillatory (a real pole crossed) and Ziegler-Nichols does not apply"
        )
    details = {
        "source": "simulation",
        "bracket": [lo, hi],
        "rtol": rtol,
        "sweep_gains": ks.tolist(),
        "sweep_sustained": verdict,
        "swept": f"controller.{key}",
        "rollouts": runs,
        "horizon": steps * dt,
        "dt": dt,
        "control_period": control_period,
    }
    return Ultimate(math.sqrt(lo * hi), period, details)


def reaction_curve(t, y, step: float = 1.0) -> ReactionCurve:
    """Tangent-at-inflection analysis of an open-loop step response (numpy).

    The response ``y`` (``(n,)`` at times ``t``, uniform) to an input step of size ``step`` at
    ``t = 0`` gives ``K = (y_final - y(0)) / step`` (final value: mean of the last 5 %). The
    steepest slope ``s`` (forward differences, at the interval midpoints) is the tangent at the
    inflection point; where it meets ``y(0)`` is the dead time ``L`` and it rises to the final
    value in the time constant ``T = (y_final - y(0)) / s``.

    Raises:
      ValueError: the response has not settled (change over the last 10 % above 1 % of the total:
        not self-regulating, or the horizon is too short) or does not move.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if not np.all(np.isfinite(y)):
        raise ValueError("step test: the open-loop response diverged (the plant is not self-regulating)")
    n = y.size
    nf = max(1, int(round(0.05 * n)))
    y0, yf = y[0], float(np.mean(y[-nf:]))
    change = yf - y0
    if abs(change) <= 1e-9 * (1.0 + abs(y0)):
        raise ValueError("step test: the output does not respond to the input step")
    tail = y[-max(2, int(round(0.1 * n))) :]
    if np.max(tail) - np.min(tail) > 0.01 * abs(change):
        raise ValueError(
            "step test: the open-loop step response has not settled within the horizon "
            f"(last 10 % still moves by {np.ptp(tail):.3g} of {abs(change):.3g}); lengthen sim.horizon, "
            "or the plant is not self-regulating (the reaction curve needs a steady state)"
        )
    dt = np.diff(t)
    slope = np.diff(y) / dt
    sgn = 1.0 if change > 0 else -1.0
    i = int(np.argmax(sgn * slope))
    s = slope[i]
    tm = 0.5 * (t[i] + t[i + 1])
    ym = 0.5 * (y[i] + y[i + 1])
    L = tm - (ym - y0) / s
    T = change / s
    K = change / step
    return ReactionCurve(
        float(K),
        float(L),
        float(T),
        {
            "inflection_time": float(tm),
            "inflection_value": float(ym),
            "max_slope": float(s),
            "final_value": yf,
            "initial_value": float(y0),
            "step": step,
        },
    )


def step_test(
    system,
    params: dict,
    steps: int,
    dt: float,
    *,
    step: float = 1.0,
    control_period: float | None = None,
    channel: int = 0,
) -> ReactionCurve:
    """Reaction curve from a simulated open-loop step: the controller is replaced by ``u = r``
    and ``r`` steps by ``step`` at ``t = 0`` (the plant starts from its ``x0``)."""
    import jax

    from jaxctrl import controllers, signals
    from jaxctrl.loop import closed_loop, rollout

    _require_siso_input(system, "step test")
    osys = closed_loop(system.plant, controllers.open_loop(), system.actuator, system.sensor, system.disturbance)
    ref = signals.step(step)
    p = {**params, "controller": osys.controller.params, "reference": ref.params}
    traj = jax.jit(
        lambda q: (
            rollout(
                osys, q, ref, steps, dt, control_period=control_period, record="trajectory", blowup=float("inf")
            ).trajectory
        )
    )(p)
    rc = reaction_curve(np.asarray(traj.t), np.asarray(traj.y)[:, channel], step)
    return rc._replace(details={**rc.details, "source": "simulation", "horizon": steps * dt, "dt": dt})


def step_test_analytic(model, horizon: float, n: int = 200_001, step: float = 1.0) -> ReactionCurve:
    """Reaction curve of the exact step response of a linear model (``scipy.signal.step``),
    shifted by its dead time."""
    from scipy import signal

    t = np.linspace(0.0, horizon, n)
    sysd = signal.StateSpace(model.A, model.B, model.C, model.D)
    _, y = signal.step(sysd, T=t)
    y = step * np.interp(t - model.delay, t, y, left=0.0)
    rc = reaction_curve(t, y, step)
    return rc._replace(details={**rc.details, "source": "exact LTI step response"})


def relay_test(
    system,
    params: dict,
    steps: int,
    dt: float,
    *,
    amplitude: float = 1.0,
    hysteresis: float = 0.0,
    setpoint: float = 0.0,
    bias: float = 0.0,
    control_period: float | None = None,
    channel: int = 0,
) -> Ultimate:
    """A virtual relay experiment: ``u = bias +- amplitude`` switching on ``r - y`` with hysteresis.

    The controller is replaced by :func:`jaxctrl.controllers.bang_bang` (``u_on = bias + d``
    below ``setpoint - hysteresis``, ``u_off = bias - d`` above ``setpoint + hysteresis``),
    the reference by ``setpoint``. Over the second half of the horizon the limit cycle's
    half peak-to-peak amplitude ``a`` and period give ``Ku = 4 d / (pi a)`` and ``Pu``: the
    describing function of the relay, exact only for a sinusoidal output (the neglected harmonics
    are the estimate's error; hysteresis ``eps`` moves the point to phase ``-180 + asin(eps/a)``).
    Assumes a positive plant gain (``u`` up raises ``y``).
    """
    import jax
    import jax.numpy as jnp

    from jaxctrl import controllers, signals
    from jaxctrl.loop import closed_loop, rollout

    _require_siso_input(system, "relay test")
    d = float(amplitude)
    if d <= 0:
        raise ValueError(f"relay amplitude must be > 0, got {amplitude}")
    ctrl = controllers.bang_bang(u_on=bias + d, u_off=bias - d, hysteresis=hysteresis, on_when="below")
    rsys = closed_loop(system.plant, ctrl, system.actuator, system.sensor, system.disturbance)
    ref = signals.constant(setpoint)
    p = {**params, "controller": rsys.controller.params, "reference": ref.params}
    y = jax.jit(
        lambda q: rollout(
            rsys, q, ref, steps, dt, control_period=control_period, record="trajectory", blowup=float("inf")
        ).trajectory.y[:, channel]
    )(p)
    y = np.asarray(y, float)
    if not np.all(np.isfinite(y)):
        raise ValueError("relay test: the loop diverged (a negative plant gain, or the relay cannot hold the setpoint)")
    half = y[y.size // 2 :]
    a = 0.5 * float(np.max(half) - np.min(half))
    st = jax.device_get(oscillation_stats(jnp.asarray(y), dt))
    period, count = float(st["period"]), int(st["crossings"])
    if count < 3 or not math.isfinite(period) or a <= 0:
        raise ValueError(
            f"relay test: no sustained oscillation in the second half of the horizon ({count} crossings); "
            "lengthen sim.horizon or raise the relay amplitude"
        )
    ku = 4.0 * d / (math.pi * a)
    details = {
        "source": "relay",
        "relay_amplitude": d,
        "hysteresis": float(hysteresis),
        "oscillation_amplitude": a,
        "setpoint": float(setpoint),
        "bias": float(bias),
        "horizon": steps * dt,
        "dt": dt,
        "periods_seen": count,
    }
    return Ultimate(ku, period, details)


def describing_function_error(model, w: float, harmonics: int = 99) -> float:
    """``sum_{k = 3, 5, ..} |G(jkw)| / (k |G(jw)|)``: the relay output's harmonics relative to its
    fundamental at ``w`` (rad/s), the size of what the describing function neglects."""
    from jaxctrl import analysis as A

    loop = A.Loop(model, A.PID(1.0, 0.0, 0.0), model.delay)
    k = np.arange(3, 2 * harmonics + 2, 2)
    g1 = abs(A.frequency_response(loop, np.array([w]))[0])
    gk = np.abs(A.frequency_response(loop, k * w))
    return float(np.sum(gk / k) / g1)


__all__ = [
    "FORMS",
    "RULES_CLOSED",
    "RULES_OPEN",
    "Gains",
    "ReactionCurve",
    "Ultimate",
    "amigo",
    "cohen_coon",
    "describing_function_error",
    "oscillation_stats",
    "p_only",
    "reaction_curve",
    "relay_test",
    "rules_closed",
    "rules_open",
    "series",
    "simc",
    "standard",
    "step_test",
    "step_test_analytic",
    "ultimate_analytic",
    "ultimate_simulation",
    "ziegler_nichols_closed",
    "ziegler_nichols_open",
]
