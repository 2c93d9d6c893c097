"""Model-predictive control: a receding horizon over the controller's own model of the plant.

At every controller update (period ``h``) the controller

1. estimates the state of its **model** (any jaxctrl :class:`~jaxctrl.Plant`, which may differ
   from the true plant) from the measurement ``y``;
2. plans ``N`` inputs ``U = (u_0, ..., u_{N-1})``, each held over one period ``h``, minimising

       J(U) = sum_{k < n} [ q (y_k - r_k)^2 + r u_k^2 ] + V_f(z_n)

   over the model's prediction ``z_{k+1} = f(z_k, u_k)`` (``substeps`` steps of the model's own
   ``step`` over ``h``) with ``y_k = observe(z_k)[:nr]``, subject to ``u_min <= u_k <= u_max``
   and ``|u_k - u_{k-1}| <= rate_limit h`` (``u_{-1}`` the previous command). ``V_f`` is
   ``qf (y_n - r_n)^2`` (``terminal = "quadratic"``) or ``(z_n - z_s)' P (z_n - z_s)`` with
   ``P`` the discrete Riccati solution of the model's linearisation and ``z_s`` the steady
   state that gives ``y = r_n`` (``terminal = "riccati"``, linear models);
3. applies ``u_0`` and keeps ``U`` for the next update, which starts from it shifted by one
   period (the warm start).

The reference over the horizon is extrapolated from the sample the loop gives,
``r_k = r + r' t_k + r'' t_k^2 / 2`` (exact for steps, ramps and parabolas).

**Horizon.** ``max_horizon`` (static) sizes the plan; ``horizon`` is a params leaf of at most
``max_horizon`` periods: the cost masks the stages past it and takes the terminal cost at it,
so a sweep over ``controller.horizon`` is one compiled program (set ``max_horizon`` to the
largest value swept).

**Solvers** (``solver``, static), each a fixed amount of work per update:

* ``"gradient"``: shooting, ``iterations`` steps of optax's Adam on ``J(U)`` (step size
  ``learning_rate`` in units of ``u``, decayed to 1 % over the iterations), each followed by
  the projection onto the bounds; or, with ``optimizer = "newton"``, Newton steps on the
  Hessian of ``J`` (exact in one step for a linear model without active bounds).
* ``"mppi"``: model-predictive path integral, ``iterations`` rounds of ``samples`` perturbed
  plans ``U + noise_std * N(0, 1)`` (the first unperturbed), projected on the bounds and
  averaged with weights ``softmax(-J / temperature)``.
* ``"cem"``: the cross-entropy method, ``iterations`` rounds of ``samples`` Gaussian plans
  whose mean and standard deviation are refitted to the ``elite_fraction`` best.

The samples draw from an explicit PRNG key in the controller state, seeded by ``seed``.
Bounds are a box (clipped) and a rate band: the projection clips each input to the band its
predecessor allows, in order (a feasible plan, not the Euclidean projection).

**State estimate** (``estimator``, static): ``"observed"``: ``y`` is the model's whole state in
its ``x0`` layout (a state-space model with ``C = I``), and the state is ``model.init(x0 = y)``;
``"ekf"`` (default): an extended Kalman filter on the model's flattened state, predicted with
the command over each period and corrected with ``y`` (noise: an input disturbance of std
``process_noise`` and measurement noise of std ``measurement_noise``; prior std
``state_std`` around the model's ``x0``).

Every number is a params leaf (``q``, ``r``, ``qf``, the bounds, ``horizon``,
``learning_rate``, ``noise_std``, ``temperature``, ``elite_fraction``, the noise levels and the
model's own params under ``"model"``), so sweeps, ``jax.vmap`` and ``jax.grad`` through the
closed loop reach them; the structure (solver, iterations, samples, ``max_horizon``,
``substeps``) is static.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxctrl import registry as _R
from jaxctrl._types import Controller, Plant

SOLVERS = ("gradient", "mppi", "cem")
TERMINALS = ("quadratic", "riccati")
ESTIMATORS = ("ekf", "observed")
OPTIMIZERS = ("adam", "newton")
ERRORS = ("difference", "angle")
DEFAULT_ITERATIONS = {"gradient": 20, "mppi": 1, "cem": 4}
FINAL_LR = 0.01  # Adam's step size decays to this fraction of learning_rate over the iterations
RICCATI_ITERATIONS = 40  # doubling steps of the Riccati solution (quadratic convergence)


class MPCState(NamedTuple):
    """The controller state carried from one update to the next."""

    z: jnp.ndarray  # (nz,) the model's flattened state, predicted for this update
    cov: jnp.ndarray  # (nz, nz) its covariance (EKF; unused with estimator="observed")
    plan: jnp.ndarray  # (max_horizon, nu) the last plan, u_0 first
    u_prev: jnp.ndarray  # (nu,) the last command (the rate bound's reference)
    key: jnp.ndarray  # (2,) uint32 PRNG key of the sampling solvers
    cost: jnp.ndarray  # () the planned cost J of the last plan


def _f(x):
    return jnp.asarray(x, jnp.result_type(float))


def dare(A, B, Q, R, iterations: int = RICCATI_ITERATIONS):
    """The stabilising solution ``P`` of ``P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q``.

    Structure-preserving doubling (quadratic convergence): jittable and differentiable in every
    argument. ``A`` ``(n, n)``, ``B`` ``(n, m)``, ``Q`` ``(n, n)`` PSD, ``R`` ``(m, m)`` PD;
    ``(A, B)`` stabilisable and ``(A, Q)`` detectable.
    """
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    G = B @ jnp.linalg.solve(R, B.T)

    def body(_, c):
        Ak, Gk, Hk = c
        W = eye + Gk @ Hk
        V1 = jnp.linalg.solve(W, Ak)
        V2 = jnp.linalg.solve(W, Gk)
        return Ak @ V1, Gk + Ak @ V2 @ Ak.T, Hk + Ak.T @ Hk @ V1

    _, _, P = jax.lax.fori_loop(0, iterations, body, (A, G, Q))
    return 0.5 * (P + P.T)


def project(U, u_prev, lo, hi, dmax, rate: bool):
    """``U`` ``(N, nu)`` made feasible: clipped to ``[lo, hi]`` and, if ``rate``, each input to
    ``u_{k-1} -+ dmax`` (``dmax = rate_limit h``), in order from ``u_prev``."""
    U = jnp.clip(U, lo[None, :], hi[None, :])
    if not rate:
        return U

    def one(prev, u):
        u = jnp.clip(u, jnp.maximum(lo, prev - dmax), jnp.minimum(hi, prev + dmax))
        return u, u

    return jax.lax.scan(one, u_prev, U)[1]


class _Model(NamedTuple):
    """The model over one controller period, on the flattened state ``z``."""

    f: Any  # (z, u) -> z after one period h
    g: Any  # z -> y, (ny,)
    unravel: Any  # z -> the model's state pytree
    params: dict  # the model's params prepared for its step


def _model_over(model: Plant, pm, h: float, substeps: int, dtype) -> _Model:
    dt = h / substeps
    pp = model.prepare(pm, dt)
    _, unravel = ravel_pytree(jax.tree.map(lambda a: jnp.asarray(a, dtype), model.init(pp)))
    nu = model.nu

    def f(z, u):
        d = jnp.zeros((nu,), z.dtype)
        if substeps == 1:
            return ravel_pytree(model.step(pp, unravel(z), u, d, dt))[0].astype(z.dtype)

        def sub(zk, _):
            return ravel_pytree(model.step(pp, unravel(zk), u, d, dt))[0].astype(z.dtype), None

        return jax.lax.scan(sub, z, None, length=substeps)[0]

    def g(z):
        return model.observe(pp, unravel(z))

    return _Model(f, g, unravel, pp)


def _references(ref, n_plus: int, h: float):
    """``(n_plus, nr)`` reference over the horizon, extrapolated from value, rate, acceleration."""
    t = (jnp.arange(n_plus, dtype=ref.value.dtype) * h)[:, None]
    return ref.value[None, :] + ref.rate[None, :] * t + 0.5 * ref.accel[None, :] * t**2


def _riccati_terminal(m: _Model, p, z_like, nu: int, nr: int, r_end):
    """``(P, z_s)``: the Riccati matrix of the model linearised at zero and the steady state whose
    output is ``r_end`` (least squares where it is not unique)."""
    z0 = jnp.zeros_like(z_like)
    u0 = jnp.zeros((nu,), z_like.dtype)
    A = jax.jacfwd(m.f, 0)(z0, u0)
    B = jax.jacfwd(m.f, 1)(z0, u0)
    c = m.f(z0, u0)
    H = jax.jacfwd(m.g)(z0)[:nr]
    g0 = m.g(z0)[:nr]
    q = jnp.broadcast_to(p["q"], (nr,))
    rr = jnp.broadcast_to(p["r"], (nu,))
    P = dare(A, B, H.T @ (q[:, None] * H), jnp.diag(rr))
    nz = z0.shape[0]
    M = jnp.concatenate(
        [
            jnp.concatenate([A - jnp.eye(nz, dtype=A.dtype), B], axis=1),
            jnp.concatenate([H, jnp.zeros((nr, nu), A.dtype)], axis=1),
        ],
        axis=0,
    )
    rhs = jnp.concatenate([-c, r_end - g0])
    zs = (jnp.linalg.pinv(M) @ rhs)[:nz]
    return P, zs


def _error2(y, r, error: str):
    """The squared output error: ``(y - r)^2``, or ``2 (1 - cos(y - r))`` for angles."""
    if error == "angle":
        return 2.0 * (1.0 - jnp.cos(y - r))
    return (y - r) ** 2


def _objective(m: _Model, p, z0, refs, n, nr: int, terminal, error: str):
    """``J(U)`` for the plan ``U`` ``(N, nu)`` from ``z0``; ``n``: the active horizon."""
    q = jnp.broadcast_to(p["q"], (nr,))[None, :]

    def J(U):
        N = U.shape[0]

        def step(z, u):
            z1 = m.f(z, u)
            return z1, z1

        _, zs = jax.lax.scan(step, z0, U)
        Z = jnp.concatenate([z0[None], zs[:-1]], axis=0)
        Y = jax.vmap(m.g)(Z)[:, :nr]
        rw = jnp.broadcast_to(p["r"], U.shape[-1:])[None, :]
        stage = jnp.sum(q * _error2(Y, refs[:N], error), axis=1) + jnp.sum(rw * U**2, axis=1)
        live = jnp.arange(N) < n
        zn = jax.lax.dynamic_index_in_dim(zs, n - 1, keepdims=False)
        rn = jax.lax.dynamic_index_in_dim(refs, n, keepdims=False)
        return jnp.sum(jnp.where(live, stage, 0.0)) + terminal(zn, rn)

    return J


def _solve_gradient(J, U0, proj, p, iterations: int, optimizer: str):
    if optimizer == "newton":
        shape = U0.shape

        def flat(u):
            return J(u.reshape(shape))

        def newton(U, _):
            u = U.ravel()
            g = jax.grad(flat)(u)
            Hs = jax.hessian(flat)(u)
            Hs = 0.5 * (Hs + Hs.T)
            damp = 1e-9 * (1.0 + jnp.max(jnp.abs(jnp.diag(Hs))))
            step = jnp.linalg.solve(Hs + damp * jnp.eye(u.shape[0], dtype=u.dtype), g)
            return proj((u - step).reshape(shape)), None

        return jax.lax.scan(newton, U0, None, length=iterations)[0]

    import optax

    lr = p["learning_rate"]
    opt = optax.chain(
        optax.scale_by_adam(),
        optax.scale_by_schedule(lambda count: -lr * FINAL_LR ** (count / max(iterations - 1, 1))),
    )

    def adam(c, _):
        U, s = c
        upd, s = opt.update(jax.grad(J)(U), s, U)
        return (proj(U + upd), s), None

    return jax.lax.scan(adam, (U0, opt.init(U0)), None, length=iterations)[0][0]


def _finite_costs(Js):
    return jnp.where(jnp.isfinite(Js), Js, jnp.inf)


def _solve_mppi(J, U0, proj, p, key, iterations: int, samples: int):
    def rnd(c, _):
        U, key = c
        key, sub = jax.random.split(key)
        std = jnp.broadcast_to(p["noise_std"], U.shape[-1:]).astype(U.dtype)
        eps = jax.random.normal(sub, (samples,) + U.shape, U.dtype) * std[None, None, :]
        Us = jax.vmap(proj)(U[None] + eps.at[0].set(0.0))
        Js = _finite_costs(jax.vmap(J)(Us))
        w = jax.nn.softmax(-(Js - jnp.min(Js)) / p["temperature"])
        return (jnp.einsum("k,kij->ij", w, Us), key), None

    return jax.lax.scan(rnd, (U0, key), None, length=iterations)[0]


def _solve_cem(J, U0, proj, p, key, iterations: int, samples: int):
    std0 = jnp.broadcast_to(p["noise_std"], U0.shape).astype(U0.dtype)
    n_elite = jnp.clip(jnp.round(p["elite_fraction"] * samples), 1, samples)

    def rnd(c, _):
        mean, std, key = c
        key, sub = jax.random.split(key)
        eps = jax.random.normal(sub, (samples,) + mean.shape, mean.dtype)
        Us = jax.vmap(proj)(mean[None] + std[None] * eps.at[0].set(0.0))
        Js = _finite_costs(jax.vmap(J)(Us))
        rank = jnp.argsort(jnp.argsort(Js))
        w = (rank < n_elite).astype(mean.dtype)
        w = w / jnp.sum(w)
        mean = jnp.einsum("k,kij->ij", w, Us)
        var = jnp.einsum("k,kij->ij", w, (Us - mean[None]) ** 2)
        std = jnp.sqrt(var + (1e-3 * std0) ** 2)
        return (mean, std, key), None

    mean, _, key = jax.lax.scan(rnd, (U0, std0, key), None, length=iterations)[0]
    return mean, key


def _ekf_correct(g, z, cov, y, mnoise):
    H = jax.jacfwd(g)(z)
    ny = H.shape[0]
    S = H @ cov @ H.T + jnp.diag(jnp.broadcast_to(mnoise, (ny,)) ** 2)
    K = jnp.linalg.solve(S, H @ cov).T
    ImKH = jnp.eye(z.shape[0], dtype=z.dtype) - K @ H
    cov = ImKH @ cov @ ImKH.T + K @ (S - H @ cov @ H.T) @ K.T
    return z + K @ (y - g(z)), 0.5 * (cov + cov.T)


def _ekf_predict(f, z, cov, u, pnoise):
    F = jax.jacfwd(f, 0)(z, u)
    G = jax.jacfwd(f, 1)(z, u)
    w = jnp.broadcast_to(pnoise, u.shape) ** 2
    cov = F @ cov @ F.T + (G * w[None, :]) @ G.T
    return f(z, u), 0.5 * (cov + cov.T)


def _int(owner, field, v, low):
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
        raise _R.bad_field(owner, field, f"expected an integer >= {low}, got {v!r}")
    return int(v)


def mpc(
    model: Plant,
    *,
    horizon=20,
    max_horizon: int | None = None,
    solver: str = "gradient",
    q=1.0,
    r=0.01,
    qf=0.0,
    terminal: str = "quadratic",
    u_min=-math.inf,
    u_max=math.inf,
    rate_limit=None,
    iterations: int | None = None,
    learning_rate=0.1,
    optimizer: str = "adam",
    samples: int = 256,
    noise_std=1.0,
    temperature=1.0,
    elite_fraction=0.1,
    seed: int = 0,
    estimator: str = "ekf",
    process_noise=1.0,
    measurement_noise=0.01,
    state_std=1.0,
    substeps: int = 1,
    error: str = "difference",
) -> Controller:
    """Model-predictive control over ``model`` (see the module docstring for the problem).

    Args:
      model: the controller's model of the plant (a :class:`~jaxctrl.Plant`; its params become
        the controller's ``params["model"]``). Its state must be float arrays (no dead time).
      horizon: the planned periods, ``1 <= horizon <= max_horizon`` (a params leaf).
      max_horizon: the plan's length (static; default ``horizon``).
      solver: ``"gradient"``, ``"mppi"`` or ``"cem"``.
      q, r, qf: weights of the output error (``(nr,)`` or a scalar), of the input
        (``(nu,)``) and of the terminal output error (``terminal = "quadratic"``); ``>= 0``.
      terminal: ``"quadratic"`` or ``"riccati"`` (a linear model and ``r > 0``).
      u_min, u_max: input bounds, ``(nu,)`` or scalars (``-inf`` / ``inf``: none).
      rate_limit: bound on ``|du/dt|``, units of ``u`` per s (None: none).
      iterations: solver iterations or rounds per update (static; default 20 for gradient, 1
        for mppi, 4 for cem).
      learning_rate: Adam's step size, units of ``u`` (``solver = "gradient"``).
      optimizer: ``"adam"`` or ``"newton"`` (``solver = "gradient"``).
      samples: sampled plans per round (static; mppi and cem).
      noise_std: sampling standard deviation, units of ``u`` (mppi and cem).
      temperature: MPPI's temperature, units of ``J``.
      elite_fraction: CEM's share of elite samples, in ``(0, 1]``.
      seed: integer seed of the sampling key.
      estimator: ``"ekf"`` or ``"observed"``.
      process_noise, measurement_noise, state_std: the EKF's input-disturbance std (units of
        ``u``), measurement-noise std (units of ``y``) and prior std (state units).
      substeps: model steps per controller period (static).
      error: ``"difference"`` (``(y - r)^2``) or ``"angle"`` (``2 (1 - cos(y - r))``, periodic,
        for angle outputs); static.

    Returns:
      A :class:`~jaxctrl.Controller` of kind ``"mpc"``; its state is :class:`MPCState`.
    """
    own = "mpc"
    if not isinstance(model, Plant):
        raise _R.bad_field(own, "model", f"expected a jaxctrl Plant, got {type(model).__name__}")
    for name, v, ch in (
        ("solver", solver, SOLVERS),
        ("terminal", terminal, TERMINALS),
        ("estimator", estimator, ESTIMATORS),
        ("optimizer", optimizer, OPTIMIZERS),
        ("error", error, ERRORS),
    ):
        if v not in ch:
            raise _R.bad_field(own, name, f"expected one of {ch}, got {v!r}{_R.did_you_mean(v, ch)}")
    _R.positive(own, "horizon", horizon, "controller periods")
    if np.ndim(horizon) or float(horizon) != round(float(horizon)):
        raise _R.bad_field(own, "horizon", f"expected a whole number of controller periods, got {horizon!r}")
    N = _int(own, "max_horizon", int(horizon) if max_horizon is None else max_horizon, 1)
    if float(horizon) > N:
        raise _R.bad_field(own, "horizon", f"expected <= max_horizon = {N}, got {horizon!r}")
    iterations = _int(own, "iterations", DEFAULT_ITERATIONS[solver] if iterations is None else iterations, 1)
    substeps = _int(own, "substeps", substeps, 1)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise _R.bad_field(own, "seed", f"expected an integer, got {seed!r}")
    for name, v in (("q", q), ("r", r), ("qf", qf)):
        _R.nonnegative(own, name, v, "a weight")
    _R.finite(own, "u_min", u_min, inf_ok=True)
    _R.finite(own, "u_max", u_max, inf_ok=True)
    _R.ordered(own, "u_max", u_min, u_max, ("u_min", "u_max"))
    nu = model.nu
    for name, v in (("u_min", u_min), ("u_max", u_max), ("r", r)):
        if np.ndim(v) and np.shape(v) != (nu,):
            raise _R.bad_field(
                own, name, f"expected a number or {nu} values (one per input), got {np.asarray(v).tolist()}"
            )
    if rate_limit is not None:
        _R.positive(own, "rate_limit", rate_limit, "units of u per s", inf_ok=True)
    shape = jax.eval_shape(model.init, model.params)
    if not all(jnp.issubdtype(a.dtype, jnp.floating) for a in jax.tree.leaves(shape)):
        raise _R.bad_field(own, "model", f"plant {model.kind!r}: a state of float arrays is needed (no dead time)")
    nx = int(np.prod(np.shape(model.params["x0"]))) if "x0" in model.params else -1
    if estimator == "observed" and model.ny != nx:
        msg = f"estimator = 'observed' reads y as the model's state, but plant {model.kind!r} has {model.ny} outputs "
        raise _R.bad_field(own, "estimator", msg + f"and {nx} states; use estimator = 'ekf'")
    if terminal == "riccati":
        if model.linear is None:
            raise _R.bad_field(own, "terminal", f"'riccati' needs a linear model; plant {model.kind!r} is not linear")
        if np.any(np.asarray(r, float) <= 0):
            raise _R.bad_field(own, "r", f"expected > 0 with terminal = 'riccati', got {np.asarray(r).tolist()}")

    params = {"horizon": _f(horizon), "q": _f(q), "r": _f(r), "qf": _f(qf), "u_min": _f(u_min), "u_max": _f(u_max)}
    if rate_limit is not None:
        params["rate_limit"] = _f(rate_limit)
    if solver == "gradient" and optimizer == "adam":
        _R.positive(own, "learning_rate", learning_rate, "units of u")
        params["learning_rate"] = _f(learning_rate)
    if solver in ("mppi", "cem"):
        samples = _int(own, "samples", samples, 2)
        _R.positive(own, "noise_std", noise_std, "units of u")
        params["noise_std"] = _f(noise_std)
        params["seed"] = _f(seed)  # a float leaf (jax.grad over the params passes it); read as an integer
    if solver == "mppi":
        _R.positive(own, "temperature", temperature, "units of the cost")
        params["temperature"] = _f(temperature)
    if solver == "cem":
        _R.positive(own, "elite_fraction", elite_fraction)
        if np.any(np.asarray(elite_fraction, float) > 1):
            raise _R.bad_field(own, "elite_fraction", f"expected <= 1, got {elite_fraction!r}")
        params["elite_fraction"] = _f(elite_fraction)
    if estimator == "ekf":
        _R.nonnegative(own, "process_noise", process_noise, "units of u")
        _R.positive(own, "measurement_noise", measurement_noise, "units of y")
        _R.positive(own, "state_std", state_std, "state units")
        params.update(process_noise=_f(process_noise), measurement_noise=_f(measurement_noise), state_std=_f(state_std))
    params["model"] = model.params
    has_rate = rate_limit is not None

    def init(p, y0):
        dtype = y0.dtype
        z, _ = ravel_pytree(jax.tree.map(lambda a: jnp.asarray(a, dtype), model.init(p["model"])))
        lo = jnp.broadcast_to(p["u_min"], (nu,)).astype(dtype)
        hi = jnp.broadcast_to(p["u_max"], (nu,)).astype(dtype)
        u0 = jnp.clip(jnp.zeros((nu,), dtype), lo, hi)
        std = p["state_std"] if estimator == "ekf" else jnp.ones((), dtype)
        return MPCState(
            z=z,
            cov=jnp.eye(z.shape[0], dtype=dtype) * (std**2).astype(dtype),
            plan=jnp.broadcast_to(u0, (N, nu)),
            u_prev=u0,
            key=jax.random.PRNGKey(jnp.round(p["seed"]).astype(jnp.int32))
            if "seed" in p
            else jnp.zeros((2,), jnp.uint32),
            cost=jnp.zeros((), dtype),
        )

    def update(p, s, ref, y, h):
        dtype = y.dtype
        m = _model_over(model, p["model"], h, substeps, dtype)
        if estimator == "observed":
            z = ravel_pytree(jax.tree.map(lambda a: jnp.asarray(a, dtype), model.init({**m.params, "x0": y})))[0]
            cov = s.cov
        else:
            z, cov = _ekf_correct(m.g, s.z, s.cov, y, p["measurement_noise"])
        nr = ref.value.shape[0]
        n = jnp.clip(jnp.round(p["horizon"]).astype(jnp.int32), 1, N)
        refs = _references(ref, N + 1, h)
        lo = jnp.broadcast_to(p["u_min"], (nu,)).astype(dtype)
        hi = jnp.broadcast_to(p["u_max"], (nu,)).astype(dtype)
        dmax = (jnp.broadcast_to(p["rate_limit"], (nu,)) * h).astype(dtype) if has_rate else None

        def proj(U):
            return project(U, s.u_prev, lo, hi, dmax, has_rate)

        if terminal == "riccati":
            rn = jax.lax.dynamic_index_in_dim(refs, n, keepdims=False)
            P, zs = _riccati_terminal(m, p, z, nu, nr, rn)

            def term(zn, rn):
                e = zn - zs
                return e @ P @ e

        else:

            def term(zn, rn):
                return jnp.sum(p["qf"] * _error2(m.g(zn)[:nr], rn, error))

        J = _objective(m, p, z, refs, n, nr, term, error)
        U0 = proj(jnp.concatenate([s.plan[1:], s.plan[-1:]], axis=0))
        key = s.key
        if solver == "gradient":
            U = _solve_gradient(J, U0, proj, p, iterations, optimizer)
        elif solver == "mppi":
            U, key = _solve_mppi(J, U0, proj, p, key, iterations, samples)
        else:
            U, key = _solve_cem(J, U0, proj, p, key, iterations, samples)
        u = U[0]
        if estimator == "ekf":
            z_next, cov = _ekf_predict(m.f, z, cov, u, p["process_noise"])
        else:
            z_next = z
        return u, MPCState(z_next, cov, U, u, key, J(U))

    # One compiled program for the update wherever it is called from (inlined in a rollout):
    # a direct call and a jitted one give the same bits, where op-by-op float32 would differ
    # by roundoff in the sampling solvers' weighted sums.
    update_jit = jax.jit(update, static_argnums=4)

    def update_any(p, s, ref, y, h):
        if isinstance(h, int | float):
            return update_jit(p, s, ref, y, float(h))
        return update(p, s, ref, y, h)

    return Controller(init, update_any, params, kind="mpc")


SCHEMA = {
    "model": (object, "the controller's model: a table [controller.model] with a plant kind (default: the true plant)"),
    "horizon": (float, "planned controller periods, <= max_horizon (a parameter)"),
    "max_horizon": (int, "the plan's length, periods (static; default horizon)"),
    "solver": (SOLVERS, "gradient (optax shooting), mppi or cem"),
    "q": (float, "weight of the output error, per reference channel"),
    "r": (float, "weight of the input, per input"),
    "qf": (float, "weight of the terminal output error"),
    "terminal": (TERMINALS, "quadratic (qf) or riccati (linear models)"),
    "u_min": (float, "lower input bound"),
    "u_max": (float, "upper input bound"),
    "rate_limit": (float, "bound on |du/dt|, units of u per s"),
    "iterations": (int, "solver iterations per update (static)"),
    "learning_rate": (float, "Adam's step size, units of u (gradient)"),
    "optimizer": (OPTIMIZERS, "adam or newton (gradient)"),
    "samples": (int, "sampled plans per round (mppi, cem; static)"),
    "noise_std": (float, "sampling std, units of u (mppi, cem)"),
    "temperature": (float, "MPPI temperature, units of the cost"),
    "elite_fraction": (float, "CEM elite share, (0, 1]"),
    "seed": (int, "seed of the sampling key"),
    "estimator": (ESTIMATORS, "ekf, or observed (y is the model's state)"),
    "process_noise": (float, "EKF input-disturbance std, units of u"),
    "measurement_noise": (float, "EKF measurement-noise std, units of y"),
    "state_std": (float, "EKF prior std of the model's state"),
    "error": (ERRORS, "difference, or angle: 2 (1 - cos(y - r)) for angle outputs"),
    "substeps": (int, "model steps per controller period (static; default control_period / dt)"),
}


# Fields that only one solver or the EKF reads: a task file naming them otherwise is refused.
SOLVER_FIELDS = {
    "learning_rate": ("gradient",),
    "optimizer": ("gradient",),
    "samples": ("mppi", "cem"),
    "noise_std": ("mppi", "cem"),
    "seed": ("mppi", "cem"),
    "temperature": ("mppi",),
    "elite_fraction": ("cem",),
}
EKF_FIELDS = ("process_noise", "measurement_noise", "state_std")


def mpc_task(*, plant, dt, control_period, where="task", task_dir=None, model=None, substeps=None, **kw):
    """``kind = "mpc"``: the model is ``[controller.model]`` (a plant table) or the true plant.

    A model table's plant starts from the task's initial state where the layouts agree;
    ``substeps`` defaults to the physics steps per controller period.
    """
    solver, estimator = kw.get("solver", "gradient"), kw.get("estimator", "ekf")
    for key in kw:
        if key in SOLVER_FIELDS and solver in SOLVERS and solver not in SOLVER_FIELDS[key]:
            owners = " or ".join(repr(x) for x in SOLVER_FIELDS[key])
            msg = f"is a parameter of solver {owners}; this controller's solver is {solver!r}"
            raise _R.ConfigError(_R._msg(where, f"controller.{key}", msg))
        if key in EKF_FIELDS and estimator != "ekf":
            msg = f"is a parameter of estimator 'ekf'; this controller's estimator is {estimator!r}"
            raise _R.ConfigError(_R._msg(where, f"controller.{key}", msg))
    if substeps is None:
        substeps = max(1, round(float(control_period) / float(dt)))
    if model is None:
        mplant = plant
    else:
        if not isinstance(model, dict):
            msg = f"expected a table [controller.model] naming a plant kind, got {model!r}"
            raise _R.ConfigError(_R._msg(where, "controller.model", msg))
        kinds = _R.kinds("plant")
        kind = model.get("kind")
        if not isinstance(kind, str) or (":" not in kind and kind not in kinds):
            hint = _R.did_you_mean(kind, kinds)
            msg = f"expected a plant kind{hint}, one of {sorted(kinds)} or 'package.module:factory'; got {kind!r}"
            raise _R.ConfigError(_R._msg(where, "controller.model.kind", msg))
        h = float(control_period)
        n_sub = substeps if isinstance(substeps, int) and not isinstance(substeps, bool) and substeps > 0 else 1
        ctx = {"dt": h / n_sub, "control_period": h, "where": where, "task_dir": task_dir}
        try:
            mplant = _R.lookup("plant", kind).build(model, ctx, where=where, label="controller.model")
        except _R.ConfigError as exc:  # already in the task's words: not a field of the controller
            raise _R.ConfigError(str(exc)) from None
        if not isinstance(mplant, Plant):
            msg = f"{kind!r} returned a {type(mplant).__name__}, expected a jaxctrl Plant"
            raise _R.ConfigError(_R._msg(where, "controller.model.kind", msg))
        x0 = plant.params.get("x0")
        if x0 is not None and np.shape(mplant.params.get("x0")) == np.shape(x0):
            mplant = mplant._replace(params={**mplant.params, "x0": x0})
    return mpc(mplant, substeps=substeps, **kw)


_R.register_controller("mpc", mpc_task, SCHEMA)

__all__ = [
    "ERRORS",
    "ESTIMATORS",
    "MPCState",
    "OPTIMIZERS",
    "SOLVERS",
    "TERMINALS",
    "dare",
    "mpc",
    "mpc_task",
    "project",
]
