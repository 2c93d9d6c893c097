"""Losses for gradient tuning: weighted terms of a closed-loop rollout, robust over scenarios.

:func:`rollout_loss` builds the standard loss ``loss(params) -> (value, aux)`` that
:func:`jaxctrl.tuning.tune` minimises. Every term is exact at the physics step and summed over
the output channels. The integral terms (``iae`` to ``max_abs_error``) come from the streaming
metrics of the sweep's loop (O(1) memory per step); the smooth terms and ``u_max`` read the
recorded trajectory:

==================  =============================================================================
term                definition (``e = r - y``, ``t_k = k dt``, sums over the ``steps`` samples)
==================  =============================================================================
``iae``             ``sum |e| dt``
``ise``             ``sum e^2 dt``
``itae``            ``sum t |e| dt``
``effort``          ``sum u^2 dt`` (applied input)
``sse``             ``sum e^2`` (sum of squared errors, DiffTune's loss)
``tracking``        ``sqrt(sum e^2 / steps)``: RMS tracking error of a trajectory
``max_abs_error``   ``max |e|``
``overshoot``       smooth: ``100 w softplus(max_k z_k / w)``, ``z_k = sign(D) (y_k - y_f) / |D|``
``settling_time``   smooth: ``dt sum_k max_{j >= k} sigmoid(x_j)``,
                    ``x_j = (|y_j - y_f| - 0.02 |D|) / (10 w 0.02 |D|)``
``switches``        smooth: ``sum_k sigmoid(-u_k u_{k-1} / (w mean(u^2)))``
``SECTION.FIELD``   the value of a params leaf (summed), e.g. ``controller.ki = -1``
==================  =============================================================================

``y_f`` is the mean output over the last 5 % of the horizon and ``D = y_f - y_0`` the change,
as in :mod:`jaxctrl.metrics`; ``w`` is ``smooth_width``. The smooth overshoot differs from the
exact one only near zero (``100 w log 2`` percent there: 0.69 % at the default ``w = 0.01``),
where the exact clip at zero has no gradient; the smooth settling time is the time of the last
sample outside the 2 % band, the exact one's ``w -> 0`` limit, with a gradient everywhere.
Reports (``jaxctrl tune``) give the exact metrics of :mod:`jaxctrl.metrics` beside.

Constraints are penalties ``penalty * |J| * v^2`` on the relative violation ``v`` (``|J|``, the
unpenalised loss, without gradient: the weight is in units of the loss itself):
``overshoot_max`` (percent, smooth overshoot), ``u_max`` (largest ``|u|``) and ``ms_max``
(sensitivity peak ``Ms`` of the linearised loop on a fixed frequency grid, for PID-family loops
on plants with a linear model: :mod:`jaxctrl.tuning.frequency`).

Scenarios (plant parameters, payloads, disturbance amplitudes, noise seeds, delays) are the
product of the given axes; the rollouts of all scenarios are one ``vmap`` and their losses are
reduced by ``"mean"``, a smooth ``"max"`` (``s T log mean exp(L / (s T))`` with ``s`` the mean
``|L|`` without gradient and ``T = temperature``: between the mean and the max, the max as
``T -> 0``) or ``"cvar"`` (the mean of the worst ``ceil(alpha n)`` scenarios).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxctrl._experiment import Experiment
from jaxctrl.loop import System, default_params, rollout
from jaxctrl.registry import did_you_mean  # noqa: F401 (re-exported: commands.tune and gradient import it here)

# The loss reads the metrics' record only for the stability verdict (its terms are streamed
# exactly or come from the trajectory): a bounded record, not the exact every-step one of a
# single rollout, keeps the loss and its gradients as cheap as the rollout's own accumulators.
STABILITY_SAMPLES = 512

TERMS = (
    "iae",
    "ise",
    "itae",
    "effort",
    "sse",
    "tracking",
    "max_abs_error",
    "overshoot",
    "settling_time",
    "switches",
)
REDUCTIONS = ("mean", "max", "cvar")
SETTLE_BAND = 0.02
FINAL_WINDOW = 0.05


# ------------------------------------------------------------------------------------------
# Dotted paths into a params pytree.


def get_path(params, path: str):
    """The leaf of ``params`` at dotted ``path`` (``"controller.kp"``); ``KeyError`` naming it."""
    node = params
    for i, k in enumerate(path.split(".")):
        if not isinstance(node, Mapping) or k not in node:
            where = ".".join(path.split(".")[:i]) or "params"
            keys = ", ".join(sorted(node)) if isinstance(node, Mapping) else "(a leaf)"
            raise KeyError(f"{path!r}: {where} has no entry {k!r}; it has: {keys}")
        node = node[k]
    return node


def leaf_paths(params, path: str) -> list[str]:
    """The dotted paths of the leaves at or below ``path``: ``[path]`` for a leaf; for a group
    (``"controller.weights"``, a nested dict) every leaf under it, keys in sorted order."""
    node = get_path(params, path)
    if not isinstance(node, Mapping):
        return [path]
    if not node:
        raise KeyError(f"{path!r}: an empty group, no parameters in it")
    return [q for k in sorted(node) for q in leaf_paths(params, f"{path}.{k}")]


def set_path(params, path: str, value):
    """A copy of ``params`` with the leaf at ``path`` replaced (the old leaf's dtype kept)."""
    old = get_path(params, path)
    value = jnp.asarray(value, jnp.result_type(old))

    def rec(node, keys):
        if not keys:
            return value
        return {**node, keys[0]: rec(node[keys[0]], keys[1:])}

    return rec(params, path.split("."))


def scenario_table(scenarios: Mapping | None, params) -> dict:
    """The product grid of scenario axes: ``{path: (n_scenarios, *leaf_shape)}`` (NumPy).

    Args:
      scenarios: ``{path: values}`` with ``values`` a 1-d list of numbers (each applied to the
        whole leaf) or an array ``(n, *leaf_shape)``.
      params: the params pytree the paths point into (shapes and dtypes).
    """
    if not scenarios:
        return {}
    axes = []
    for path, vals in scenarios.items():
        leaf = np.asarray(get_path(params, path))
        v = np.asarray(vals)
        if v.ndim == 0:
            v = v[None]
        if v.shape[1:] not in ((), leaf.shape):
            raise ValueError(
                f"scenario {path!r}: values of shape {v.shape} fit neither a list of numbers nor (n, *{leaf.shape})"
            )
        if v.shape[0] < 1:
            raise ValueError(f"scenario {path!r}: no values")
        if not np.all(np.isfinite(v.astype(float))):
            raise ValueError(f"scenario {path!r}: values must be finite, got {v.tolist()}")
        v = np.broadcast_to(v.reshape(v.shape[:1] + (1,) * (leaf.ndim - v.ndim + 1)), v.shape[:1] + leaf.shape)
        axes.append((path, v.astype(leaf.dtype)))
    idx = np.array(list(itertools.product(*[range(v.shape[0]) for _, v in axes])))
    return {path: v[idx[:, i]] for i, (path, v) in enumerate(axes)}


# ------------------------------------------------------------------------------------------
# Terms from a trajectory.


def _softplus(x):
    return jnp.logaddexp(x, 0.0)


def _safe_abs(d, floor):
    """``|d|`` floored away from zero, NaN-free in gradients (the double-where)."""
    a = jnp.abs(d)
    ok = a > floor
    return jnp.where(ok, jnp.where(ok, a, 1.0), floor)


def _final(y, steps):
    n = max(1, int(round(FINAL_WINDOW * steps)))
    return jnp.mean(y[-n:], axis=0)


def smooth_overshoot(y, steps: int, width: float = 0.01):
    """Smooth percent overshoot per channel, ``(nr,)`` (see the module docstring)."""
    y0, yf = y[0], _final(y, steps)
    d = yf - y0
    mag = _safe_abs(d, 1e-9)
    z = jnp.sign(d)[None] * (y - yf[None]) / mag[None]
    return 100.0 * width * _softplus(jnp.max(z, axis=0) / width)


def exact_overshoot(y, steps: int):
    """Percent overshoot per channel with the clip at zero (no smoothing)."""
    y0, yf = y[0], _final(y, steps)
    d = yf - y0
    mag = _safe_abs(d, 1e-9)
    return 100.0 * jnp.maximum(jnp.max(jnp.sign(d)[None] * (y - yf[None]) / mag[None], axis=0), 0.0)


def smooth_settling_time(y, dt: float, steps: int, width: float = 0.1, band: float = SETTLE_BAND):
    """Smooth 2 % settling time per channel, s, ``(nr,)`` (see the module docstring).

    ``o_j = sigmoid(x_j)`` is how far sample ``j`` is outside the band, with ``x_j = (|y_j - y_f|
    - band |D|) / (width band |D|)``; the settling time is ``dt`` times the sum over ``k`` of the
    largest ``o_j`` at or after ``k``: the exact last-exit time as ``width -> 0``, with a gradient
    through the latest sample near the band edge otherwise."""
    y0, yf = y[0], _final(y, steps)
    mag = _safe_abs(yf - y0, 1e-9)
    x = (jnp.abs(y - yf[None]) - band * mag[None]) / (width * band * mag[None])
    later = jax.lax.cummax(jax.nn.sigmoid(x), axis=0, reverse=True)
    return dt * jnp.sum(later, axis=0)


def smooth_switches(u, width: float = 0.01):
    """Smooth count of sign changes of the input (summed over inputs)."""
    s2 = jax.lax.stop_gradient(jnp.mean(u * u, axis=0)) + 1e-30
    prod = u[1:] * u[:-1]
    return jnp.sum(jax.nn.sigmoid(-prod / (width * s2[None])))


def trajectory_terms(traj, dt: float, names, width: float = 0.01) -> dict:
    """The loss terms ``names`` (from :data:`TERMS`) of one trajectory, each a scalar."""
    steps = traj.t.shape[0]
    nr = traj.r.shape[1]
    y, r, u = traj.y[:, :nr], traj.r, traj.u
    e = r - y
    t = traj.t[:, None]
    out = {}
    for name in names:
        if name == "iae":
            v = jnp.sum(jnp.abs(e)) * dt
        elif name == "ise":
            v = jnp.sum(e * e) * dt
        elif name == "itae":
            v = jnp.sum(t * jnp.abs(e)) * dt
        elif name == "effort":
            v = jnp.sum(u * u) * dt
        elif name == "sse":
            v = jnp.sum(e * e)
        elif name == "tracking":
            ms = jnp.sum(e * e) / steps
            v = jnp.sqrt(jnp.where(ms > 0, ms, 1.0)) * (ms > 0)
        elif name == "max_abs_error":
            v = jnp.sum(jnp.max(jnp.abs(e), axis=0))
        elif name == "overshoot":
            v = jnp.sum(smooth_overshoot(y, steps, width))
        elif name == "settling_time":
            v = jnp.sum(smooth_settling_time(y, dt, steps, 10.0 * width))
        elif name == "switches":
            v = smooth_switches(u, width)
        else:
            raise ValueError(f"unknown loss term {name!r}; known: {', '.join(TERMS)} or a params path")
        out[name] = v
    return out


# ------------------------------------------------------------------------------------------
# Reductions over scenarios.


def reduce_scenarios(losses, how: str = "mean", *, alpha: float = 0.2, temperature: float = 0.05):
    """Reduce per-scenario losses ``(n,)`` to a scalar (see the module docstring)."""
    n = losses.shape[0]
    if how == "mean" or n == 1:
        return jnp.mean(losses)
    if how == "max":
        s = jax.lax.stop_gradient(jnp.mean(jnp.abs(losses))) + 1e-30
        tau = s * temperature
        return tau * (jax.nn.logsumexp(losses / tau) - math.log(n))
    if how == "cvar":
        k = max(1, math.ceil(alpha * n))
        return jnp.mean(jax.lax.top_k(losses, k)[0])
    raise ValueError(f"reduce must be one of {REDUCTIONS}, got {how!r}")


# ------------------------------------------------------------------------------------------
# The standard loss.


def _check_terms(terms, params):
    if not terms:
        raise ValueError(f"terms: give at least one weighted term, e.g. {{'ise': 1.0}}; known: {', '.join(TERMS)}")
    out = {}
    for name, w in terms.items():
        if not isinstance(w, int | float) or isinstance(w, bool) or not math.isfinite(w):
            raise ValueError(f"terms: {name}: expected a finite number (its weight), got {w!r}")
        if "." in name:
            try:
                get_path(params, name)
            except KeyError as exc:
                raise ValueError(f"terms: {name}: not a params path: {exc.args[0]}") from None
        elif name not in TERMS:
            hint = did_you_mean(name, TERMS)
            raise ValueError(f"terms: unknown term {name!r}{hint}; known: {', '.join(TERMS)} or a params path")
        out[name] = float(w)
    return out


def rollout_loss(
    system: System | Experiment,
    reference=None,
    steps: int | None = None,
    dt: float | None = None,
    *,
    terms: Mapping[str, float] | None = None,
    scenarios: Mapping | None = None,
    reduce: str = "mean",
    alpha: float = 0.2,
    temperature: float = 0.05,
    control_period: float | None = None,
    overshoot_max: float | None = None,
    u_max: float | None = None,
    ms_max: float | None = None,
    ms_grid=None,
    penalty: float = 100.0,
    smooth_width: float = 0.01,
    blowup: float = 1e6,
    checkpoint: bool = True,
    unroll: int | None = None,
    params=None,
):
    """The standard tuning loss of a closed loop: ``loss(params) -> (value, aux)``.

    Args:
      system, reference, steps, dt, control_period: the rollout (see :func:`jaxctrl.rollout`);
        or an :class:`~jaxctrl.Experiment` (a task) as ``system``, which supplies
        them and ``params`` (``rollout_loss(exp, terms={"iae": 1})``).
      terms: ``{term: weight}`` from :data:`TERMS` or params paths (default ``{"ise": 1}``).
      scenarios: ``{path: values}`` axes whose product the loss is robust over.
      reduce, alpha, temperature: how scenario losses are combined (:func:`reduce_scenarios`).
      overshoot_max, u_max, ms_max: constraints, as penalties of weight ``penalty``.
      ms_grid: frequencies (rad/s) for ``ms_max`` (default from
        :func:`jaxctrl.tuning.frequency.frequency_grid` at ``params``).
      smooth_width: width ``w`` of the smooth terms (relative).
      checkpoint: rematerialise the time loop in reverse mode (bounded memory).
      unroll: ``lax.scan`` unroll (default 16 on accelerators for analytic plants, else 1, as
        the sweep does).
      params: the params pytree the paths refer to (default the system's defaults).

    Returns:
      A function ``loss(params) -> (value, aux)`` (attribute ``has_aux = True``), pure and
      unbatched: ``aux`` holds ``stable`` (every scenario stable, bool), ``scenario_loss``
      ``(n_scenarios,)`` and ``worst`` (the exact max over scenarios). Use it under ``jax.jit``,
      ``jax.vmap`` and ``jax.grad`` like any function.
    """
    if isinstance(system, Experiment):
        exp = system
        system = exp.system
        reference = exp.reference if reference is None else reference
        steps = exp.steps if steps is None else steps
        dt = exp.dt if dt is None else dt
        control_period = exp.control_period if control_period is None else control_period
        params = exp.params if params is None else params
    elif reference is None or steps is None or dt is None:
        raise TypeError("rollout_loss(system, reference, steps, dt, ...): give all four, or an Experiment alone")
    params = default_params(system, reference) if params is None else params
    terms = _check_terms({"ise": 1.0} if terms is None else dict(terms), params)
    if reduce not in REDUCTIONS:
        raise ValueError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
    if not 0 < alpha <= 1:
        raise ValueError(f"alpha (cvar) must be in (0, 1], got {alpha!r}")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature!r}")
    if not smooth_width > 0:
        raise ValueError(f"smooth_width must be > 0, got {smooth_width!r}")
    for name, v in (("overshoot_max", overshoot_max), ("u_max", u_max), ("ms_max", ms_max)):
        if v is not None and not (math.isfinite(v) and v > (1.0 if name == "ms_max" else 0.0)):
            lim = "> 1" if name == "ms_max" else "> 0"
            raise ValueError(f"{name} must be a finite number {lim}, got {v!r}")
    table = scenario_table(scenarios, params)
    n_scen = next(iter(table.values())).shape[0] if table else 1
    metric_names = tuple(n for n in terms if "." not in n)
    need = set(metric_names) | ({"overshoot"} if overshoot_max is not None else set())
    if ms_max is not None:
        from jaxctrl.tuning import frequency as F

        try:
            w_grid = jnp.asarray(F.frequency_grid(system, params, reference) if ms_grid is None else ms_grid)
            # Plants without a linear model are linearised at the equilibrium of the final reference.
            op = None
            if system.plant.linear is None:
                op = F.operating_point(system, params, reference, t_ref=steps * dt)
        except ValueError as exc:
            raise ValueError(f"ms_max: the loop has no linearisation to compute Ms from: {exc}") from None
    steps_, dt_ = int(steps), float(dt)
    if unroll is None:
        unroll = 1 if jax.default_backend() == "cpu" or system.plant.costly_observe else 16

    # Terms that the streaming metrics give exactly (every physics step) need no trajectory:
    # the rollout then runs the sweep's own loop, with O(1) memory per step.
    streamed = {"iae", "ise", "itae", "effort", "sse", "tracking", "max_abs_error"}
    needs_traj = bool(need - streamed) or u_max is not None

    def streamed_terms(m):
        out = {}
        for n in need:
            if n in ("iae", "ise", "itae", "effort"):
                out[n] = jnp.sum(m[n])
            elif n == "sse":
                out[n] = jnp.sum(m["ise"]) / dt_
            elif n == "tracking":
                ms = jnp.sum(m["ise"]) / (steps_ * dt_)
                out[n] = jnp.sqrt(jnp.where(ms > 0, ms, 1.0)) * (ms > 0)
            else:
                out[n] = jnp.sum(m[n])
        return out

    stream_metrics = tuple(sorted({"ise" if n in ("sse", "tracking") else n for n in need} | {"stable"}))

    def one(p):
        res = rollout(
            system,
            p,
            reference,
            steps_,
            dt_,
            control_period=control_period,
            record="both" if needs_traj else "metrics",
            metrics=("stable",) if needs_traj else stream_metrics,
            metric_samples=STABILITY_SAMPLES,
            blowup=blowup,
            checkpoint=checkpoint,
            unroll=unroll,
        )
        tr = res.trajectory
        vals = trajectory_terms(tr, dt_, sorted(need), smooth_width) if needs_traj else streamed_terms(res.metrics)
        J = sum(w * vals[n] for n, w in terms.items() if "." not in n)
        for n, w in terms.items():
            if "." in n:
                J = J + w * jnp.sum(get_path(p, n))
        J = jnp.asarray(J)
        viol = []
        if overshoot_max is not None:
            os = smooth_overshoot(tr.y[:, : tr.r.shape[1]], steps_, smooth_width)
            viol.append(jnp.sum(jnp.maximum(os - overshoot_max, 0.0)) / max(overshoot_max, 1.0))
        if u_max is not None:
            viol.append(jnp.maximum(jnp.max(jnp.abs(tr.u)) - u_max, 0.0) / u_max)
        if ms_max is not None:
            ms = F.sensitivity_peak(system, p, w_grid, op=op)
            viol.append(jnp.maximum(ms - ms_max, 0.0) / ms_max)
        if viol:
            scale = jax.lax.stop_gradient(jnp.abs(J)) + 1e-12
            J = J + penalty * scale * sum(v * v for v in viol)
        return J, jnp.all(res.metrics["stable"])

    def loss(p):
        if table:

            def at(vals):
                q = p
                for path, v in vals.items():
                    q = set_path(q, path, v)
                return one(q)

            losses, stable = jax.vmap(at)({k: jnp.asarray(v) for k, v in table.items()})
        else:
            J, st = one(p)
            losses, stable = J[None], st[None]
        value = reduce_scenarios(losses, reduce, alpha=alpha, temperature=temperature)
        return value, {"stable": jnp.all(stable), "scenario_loss": losses, "worst": jnp.max(losses)}

    loss.has_aux = True
    loss.n_scenarios = n_scen
    loss.scenarios = table
    loss.terms = terms
    return loss
