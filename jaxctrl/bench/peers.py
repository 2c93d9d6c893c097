"""What a user would otherwise write: the benchmark loop in vectorised NumPy and as a Python
loop of python-control simulations (part of ``jaxctrl bench``).

Both compute the ISE of the same PID + mass-spring-damper loop as the bare ``lax.scan`` of
:mod:`jaxctrl.bench.sweep` (``m x'' + b x' + k x = u``, a unit step, ``steps`` steps of ``dt``,
``u = kp e + I + kd (e - e_prev) / dt`` with ``I += ki dt e`` after the law):

* **NumPy**: the same arithmetic, RK4 included, on arrays of ``batch`` gain sets, one Python
  iteration per time step (the loop a user vectorises by hand); in the dtype JAX computes in.
* **python-control**: per gain set, the discrete closed loop built as a user would
  (``c2d`` of the plant with a zero-order hold, the PID as ``kp + ki dt / (z - 1) + kd (z - 1) /
  (z dt)``, ``feedback``) and its error response to the step by ``forced_response``, then the
  ISE; a Python loop over ``sets`` gain sets. The zero-order hold is the exact solution of the
  plant over a step, which RK4 matches to its truncation error, so the ISEs agree with the bare
  loop's to float32 rounding.

Throughput is point-steps per second (``gain sets * steps / seconds``), best of ``repeat`` runs
after an untimed one;
each peer's ISEs are compared with the bare loop's on the same gain sets.
"""

from __future__ import annotations

import time

import numpy as np

from jaxctrl.bench._task import KI, PLANT
from jaxctrl.bench._timing import best_median, times


def numpy_rollout(kp, ki, kd, *, steps, dt, m=PLANT["m"], b=PLANT["b"], k=PLANT["k"], r=1.0):
    """ISE per gain set of the benchmark loop in vectorised NumPy (arrays of any one shape)."""
    kp, ki, kd = np.broadcast_arrays(*(np.asarray(a) for a in (kp, ki, kd)))
    dtype = kp.dtype
    dt = dtype.type(dt)
    half, sixth = dtype.type(0.5) * dt, dt / dtype.type(6.0)
    inv_m = dtype.type(1.0 / m)
    b, k, r = dtype.type(b), dtype.type(k), dtype.type(r)

    def acc(x, v, u):
        return (u - b * v - k * x) * inv_m

    x = np.zeros_like(kp)
    v = np.zeros_like(kp)
    integ = np.zeros_like(kp)
    prev = np.zeros_like(kp)
    ise = np.zeros_like(kp)
    for _ in range(steps):
        e = r - x
        u = kp * e + integ + kd * (e - prev) / dt
        integ = integ + ki * dt * e
        k1x, k1v = v, acc(x, v, u)
        k2x, k2v = v + half * k1v, acc(x + half * k1x, v + half * k1v, u)
        k3x, k3v = v + half * k2v, acc(x + half * k2x, v + half * k2v, u)
        k4x, k4v = v + dt * k3v, acc(x + dt * k3x, v + dt * k3v, u)
        x = x + sixth * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + sixth * (k1v + 2 * k2v + 2 * k3v + k4v)
        ise = ise + e * e * dt
        prev = e
    return ise


def python_control_ise(kp, ki, kd, *, steps, dt, m=PLANT["m"], b=PLANT["b"], k=PLANT["k"]):
    """ISE of one gain set by python-control: the discrete closed loop's error response to the
    unit step (``e = S r``, ``S = 1 / (1 + C P)``), summed as the bare loop sums it."""
    import control as ct

    plant = ct.c2d(ct.tf([1.0], [m, b, k]), dt, "zoh")
    z = ct.tf([1.0, 0.0], [1.0], dt)
    pid = kp + ki * dt / (z - 1) + kd * (z - 1) / (z * dt)
    sens = ct.feedback(ct.tf([1.0], [1.0], dt), pid * plant)
    t = np.arange(steps) * dt
    e = ct.forced_response(sens, t, np.ones(steps)).outputs
    return float(np.sum(np.square(e)) * dt)


def _rel(a, ref):
    a, ref = np.asarray(a, np.float64), np.asarray(ref, np.float64)
    ok = np.isfinite(a) & np.isfinite(ref)
    if not ok.any():
        return None
    return float(np.max(np.abs(a[ok] - ref[ok]) / np.maximum(np.abs(ref[ok]), 1e-12)))


def run(kp, kd, ise_bare, *, steps=1000, dt=1e-3, numpy_batch=2**16, sets=200, repeat=3) -> dict:
    """Time both peers on the first gain sets of ``kp``, ``kd`` (``ki = KI``).

    Args:
      kp, kd: the bare loop's gain sets (flat arrays, the dtype it computed in).
      ise_bare: the bare loop's ISE of those sets, for the agreement check.
      numpy_batch: gain sets of the NumPy rows (one array each).
      sets: gain sets of the python-control loop (evenly spaced through ``kp``, ``kd``).

    Returns:
      ``{"numpy": row, "python_control": row}``; a row holds ``seconds`` (best of ``repeat``,
      ``median_s`` the median; python-control runs once, its loop is long), ``points``,
      ``point_steps_per_s`` and ``ise_max_rel_diff``. ``python_control`` is ``None`` when the package is missing.
    """
    kp, kd, ise_bare = (np.asarray(a) for a in (kp, kd, ise_bare))
    n = min(numpy_batch, kp.size)
    ki = np.full(n, KI, kp.dtype)
    ise = numpy_rollout(kp[:n], ki, kd[:n], steps=steps, dt=dt)  # the check's values, untimed
    best, med = best_median(times(lambda: numpy_rollout(kp[:n], ki, kd[:n], steps=steps, dt=dt), repeat))
    out = {
        "numpy": {
            "name": "NumPy, vectorised over gain sets",
            "seconds": best,
            "median_s": med,
            "points": n,
            "dtype": str(kp.dtype),
            "point_steps_per_s": n * steps / best,
            "ise_max_rel_diff": _rel(ise, ise_bare[:n]),
        }
    }
    try:
        import control  # noqa: F401
    except ImportError:
        out["python_control"] = None
        return out
    idx = np.unique(np.linspace(0, kp.size - 1, min(sets, kp.size)).astype(int))
    t0 = time.perf_counter()
    ise = [python_control_ise(float(kp[i]), KI, float(kd[i]), steps=steps, dt=dt) for i in idx]
    sec = time.perf_counter() - t0
    import control

    out["python_control"] = {
        "name": "python-control forced_response, a Python loop",
        "seconds": sec,
        "points": int(idx.size),
        "version": control.__version__,
        "point_steps_per_s": idx.size * steps / sec,
        "ise_max_rel_diff": _rel(ise, ise_bare[idx]),
    }
    return out
