"""Gradient tuning: optax over any pure loss, many starts in one compiled, vmapped program.

:func:`tune` minimises ``loss(params)`` over the leaves at ``paths``::

    loss = jc.tuning.rollout_loss(system, ref, steps=2000, dt=1e-3, terms={"iae": 1.0})
    res = jc.tune(loss, params, ["controller.kp", "controller.ki"], steps=200, starts=64)
    res.best          # {"controller.kp": ..., "controller.ki": ...} of the best start
    res.history       # loss and gradient norm per iteration, every start

Each tuned leaf is optimised in an unconstrained coordinate ``z``: ``log`` (``value = exp(z)``,
the default for leaves whose values are all positive: gains keep their sign and steps are
relative) or ``lin``; ``bounds`` are enforced by projecting ``z`` after every step. With
``normalize`` (default) the optimizer receives the gradient divided by the loss's current
absolute value, the gradient of ``log |loss|``: learning rates and the clipping norm then mean
relative changes on every plant, and a start in an unstable region (losses of 1e9 falling to 1)
is not slowed by the scale of its first gradients. The history holds the raw loss.

Gradient health, per start:

* the gradient is clipped to ``clip`` in global norm (after normalisation);
* a step is rejected when the loss or its gradient is not finite, or when it leaves a stable
  loop for one marked unstable (``aux["stable"]`` of :func:`jaxctrl.tuning.rollout_loss`)
  without lowering the loss: the
  iterate goes back to the last accepted point and the step is retried at ``backoff`` times the
  learning rate; accepted steps restore the rate by ``1 / backoff`` per 10 steps up to 1;
* the best accepted point is kept (stable points before unstable ones), not the last.

``mode``: ``"reverse"`` (``jax.value_and_grad``; the rollout is checkpointed so memory stays
bounded), ``"forward"`` (``jax.jacfwd``: one pass carrying one tangent per tuned number, no
stored trajectory, best for few gains and long horizons) or ``"auto"``: forward when at most
:data:`FORWARD_MAX` numbers are tuned.

The run goes in chunks of ``chunk`` iterations (one compiled call each, the same program every
time); between chunks a progress bar moves and, with ``checkpoint_path``, the whole state is
written so that a killed run resumes where it stopped and ends with the same result. With a
checkpoint, SIGINT / SIGTERM stop the run after the chunk in flight is saved
(:class:`jaxctrl._io.Interrupted`, a ``KeyboardInterrupt``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxctrl._io import Interrupted, StopRequest, require
from jaxctrl.tuning.loss import did_you_mean, get_path, leaf_paths, set_path

MODES = ("auto", "reverse", "forward")
PARAMETERIZATIONS = ("auto", "log", "lin")
INITS = ("random", "sobol", "grid")
# Forward mode carries one tangent per tuned number through the loop: cheaper than reverse mode
# (forward pass, recomputation, backward pass) up to a handful of numbers.
FORWARD_MAX = 4


class TuneResult(NamedTuple):
    """What :func:`tune` returns (a pytree of arrays and plain values).

    Attributes:
      params: the full params pytree at the best point of the best start.
      best: ``{path: array}`` the tuned leaves there.
      loss: the loss there (float).
      initial_loss: the loss of the best start at its initial point.
      best_start: index of the best start.
      history: ``loss``, ``grad_norm`` (of the raw loss in the tuned coordinates),
        ``accepted`` and ``lr_scale``, each ``(starts, steps)``.
      starts: per start: ``initial`` and ``best`` (``{path: (starts, *shape)}``),
        ``best_loss``, ``initial_loss``, ``stable`` (of the best point), each ``(starts,)``.
      info: mode, counts, times and settings of the run.
    """

    params: dict
    best: dict
    loss: float
    initial_loss: float
    best_start: int
    history: dict
    starts: dict
    info: dict


class _State(NamedTuple):
    """One start's optimiser state (every leaf batched over starts in a run)."""

    z: dict  # {path: leaf shape} iterate in the tuned coordinates
    opt: Any  # optax state to receive the gradient at z
    z_good: dict  # last accepted iterate
    upd_good: dict  # optimizer update computed there (before the learning-rate scale)
    scale: jnp.ndarray  # () learning-rate factor of the guard
    stable_good: jnp.ndarray  # () bool: the last accepted point was stable
    loss_good: jnp.ndarray  # () its loss
    best_z: dict
    best_loss: jnp.ndarray  # ()
    best_stable: jnp.ndarray  # () bool


def _optimizer(optimizer, learning_rate) -> optax.GradientTransformation:
    if isinstance(optimizer, optax.GradientTransformation):
        return optimizer
    if not isinstance(optimizer, str):
        raise TypeError(f"optimizer must be an optax name or a GradientTransformation, got {optimizer!r}")
    fn = getattr(optax, optimizer, None)
    if fn is None or not callable(fn) or optimizer.startswith("_"):
        names = ["adam", "adamw", "sgd", "rmsprop", "adabelief", "lion", "nadam", "adagrad", "adamax", "lamb"]
        hint = did_you_mean(optimizer, names, dir(optax))
        raise ValueError(f"optimizer {optimizer!r} is not an optax optimizer{hint}; e.g. {', '.join(names)}")
    try:
        opt = fn(learning_rate)
    except TypeError as exc:
        raise ValueError(f"optimizer {optimizer!r}: optax.{optimizer}(learning_rate) failed: {exc}") from None
    if not isinstance(opt, optax.GradientTransformation):
        raise ValueError(f"optimizer {optimizer!r}: optax.{optimizer} is not an optimizer (returned {type(opt)})")
    return opt


def _as_bounds(bounds, paths, params0):
    out = {}
    bounds = dict(bounds or {})
    for k in bounds:
        if k not in paths:
            raise ValueError(f"bounds: {k!r} is not a tuned path; tuned: {', '.join(paths)}")
    for p in paths:
        shape = np.shape(get_path(params0, p))
        lo, hi = bounds.get(p, (None, None))
        lo = np.broadcast_to(np.asarray(-np.inf if lo is None else lo, float), shape)
        hi = np.broadcast_to(np.asarray(np.inf if hi is None else hi, float), shape)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo >= hi):
            raise ValueError(f"bounds: {p}: expected lo < hi, got [{lo.tolist()}, {hi.tolist()}]")
        out[p] = (lo, hi)
    return out


def _coordinates(parameterization, paths, values, bounds):
    """``{path: "log" | "lin"}``; ``values`` are the starting values ``{path: (N, *shape)}``."""
    if isinstance(parameterization, str):
        if parameterization not in PARAMETERIZATIONS:
            raise ValueError(f"parameterization must be one of {PARAMETERIZATIONS}, got {parameterization!r}")
        parameterization = dict.fromkeys(paths, parameterization)
    out = {}
    for p in paths:
        kind = parameterization.get(p, "auto")
        if kind not in PARAMETERIZATIONS:
            raise ValueError(f"parameterization: {p}: expected one of {PARAMETERIZATIONS}, got {kind!r}")
        positive = bool(np.all(values[p] > 0)) and bool(np.all(bounds[p][1] > 0))
        if kind == "auto":
            kind = "log" if positive else "lin"
        if kind == "log":
            if not positive:
                got = np.asarray(values[p]).ravel()[:8].tolist()
                raise ValueError(
                    f"{p}: a log parameterisation needs positive values, got {got}"
                    " (use parameterization 'lin' for gains that may be zero or negative)"
                )
        out[p] = kind
    return out


def initial_points(params0, paths, n: int, *, method: str = "random", bounds=None, seed: int = 0, spread: float = 10.0):
    """``n`` starting points ``{path: (n, *shape)}`` spread over ``bounds``.

    Where a bound is missing, a positive leaf ``v`` spans ``[v / spread, v * spread]`` (drawn
    log-uniformly) and any other ``[v - spread |v|, v + spread |v|]`` (``[-1, 1]`` about 0).
    ``method``: ``"random"`` (seeded), ``"sobol"`` (scrambled, seeded) or ``"grid"`` (``n``
    must be ``k^d`` for ``d`` tuned numbers). The first point is always ``params0`` itself.
    """
    if method not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {method!r}")
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"starts must be a positive integer, got {n!r}")
    paths = list(paths)
    bnd = _as_bounds(bounds, paths, params0)
    cols = []  # (lo, hi, log) per scalar entry
    for p in paths:
        v = np.asarray(get_path(params0, p), float)
        lo, hi = bnd[p]
        for vi, li, hi_ in zip(v.ravel(), lo.ravel(), hi.ravel(), strict=True):
            pos = vi > 0 and (li >= 0 or np.isneginf(li))
            half = spread * max(abs(vi), 1.0)
            a = li if np.isfinite(li) and (li > 0 or not pos) else (vi / spread if pos else vi - half)
            b = hi_ if np.isfinite(hi_) else (vi * spread if pos else vi + half)
            cols.append((a, b, pos and a > 0))
    d = len(cols)
    if method == "grid":
        k = round(n ** (1.0 / d))
        if k**d != n:
            lower, upper = max(1, math.floor(n ** (1.0 / d))), math.ceil(n ** (1.0 / d))
            raise ValueError(
                f"starts = {n} is not a grid of {d} tuned numbers: use {lower**d} or {upper**d}, or init = 'random'"
            )
        u = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, k) if k > 1 else [0.5]] * d, indexing="ij"), -1)
        u = u.reshape(n, d)
    elif method == "sobol":
        import warnings

        from scipy.stats import qmc

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            u = qmc.Sobol(d, seed=seed).random(n)
    else:
        u = np.random.default_rng(seed).random((n, d))
    x = np.empty((n, d))
    for j, (a, b, lg) in enumerate(cols):
        x[:, j] = a * (b / a) ** u[:, j] if lg else a + (b - a) * u[:, j]
    out, j = {}, 0
    for p in paths:
        leaf = np.asarray(get_path(params0, p))
        m = leaf.size
        vals = x[:, j : j + m].reshape((n,) + leaf.shape)
        if method != "grid":
            vals[0] = leaf
        out[p] = vals.astype(leaf.dtype)
        j += m
    return out


def _tree_where(c, a, b):
    return jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)


def _global_norm(tree):
    leaves = jax.tree.leaves(tree)
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in leaves))


def _fingerprint(settings: dict, params0, starts) -> str:
    h = hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode())
    for leaf in jax.tree.leaves(params0):
        a = np.asarray(leaf)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    for k in sorted(starts):
        h.update(k.encode())
        h.update(np.ascontiguousarray(starts[k]).tobytes())
    return h.hexdigest()[:20]


def _save(path, fingerprint, state, hist, it):
    leaves = jax.tree.leaves(state)
    arrays = {f"s{i}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays.update({f"h_{k}": np.asarray(v) for k, v in hist.items()})
    tmp = f"{path}.tmp.npz"
    np.savez(tmp, fingerprint=np.asarray(fingerprint), iteration=np.asarray(it), **arrays)
    os.replace(tmp, path)


def _load(path, fingerprint, state_like):
    with np.load(path) as f:
        fp = str(f["fingerprint"])
        if fp != fingerprint:
            raise ValueError(
                f"{path}: a checkpoint of another tuning run (fingerprint {fp}, this run {fingerprint}); "
                "remove it or use another output directory"
            )
        leaves, treedef = jax.tree.flatten(state_like)
        saved = sum(1 for k in f.files if k.startswith("s") and k[1:].isdigit())
        if saved != len(leaves):
            raise ValueError(f"{path}: a checkpoint of another layout ({saved} arrays, this run {len(leaves)})")
        new = [jnp.asarray(f[f"s{i}"], dtype=x.dtype) for i, x in enumerate(leaves)]
        hist = {k[2:]: np.array(f[k]) for k in f.files if k.startswith("h_")}
        it = int(f["iteration"])
    return jax.tree.unflatten(treedef, new), hist, it


def _program(
    loss, paths, optimizer, learning_rate, clip, coords, dtype, has_aux, mode_used, normalize, guard, backoff, chunk
):
    """The compiled pieces of a run: ``(init, run_chunk, from_z)``, each vmapped over starts.
    Numbers (params, starts, bounds) are arguments, so a new call with new values reuses them."""
    coords = dict(coords)
    dtype = {p: jnp.dtype(d) for p, d in zip(paths, dtype, strict=True)}
    opt = _optimizer(optimizer, learning_rate)
    if clip is not None:
        opt = optax.chain(optax.clip_by_global_norm(clip), opt)

    def to_z(vals):
        return {p: jnp.log(vals[p]) if coords[p] == "log" else vals[p] for p in paths}

    def from_z(z):
        return {p: (jnp.exp(z[p]) if coords[p] == "log" else z[p]).astype(dtype[p]) for p in paths}

    def project(z, zb):
        return {p: jnp.clip(z[p], zb[0][p], zb[1][p]) for p in paths}

    def full(z, base):
        q = base
        for p, v in from_z(z).items():
            q = set_path(q, p, v)
        return q

    def objective(z, base):
        out = loss(full(z, base))
        val, aux = out if has_aux else (out, {})
        stable = jnp.asarray(aux.get("stable", True)) if isinstance(aux, Mapping) else jnp.asarray(True)
        return jnp.asarray(val), (jnp.asarray(val), jnp.all(stable))

    if mode_used == "reverse":

        def value_grad(z, base):
            (_, (val, stable)), g = jax.value_and_grad(objective, has_aux=True)(z, base)
            return val, stable, g

    else:

        def value_grad(z, base):
            g, (val, stable) = jax.jacfwd(objective, has_aux=True)(z, base)
            return val, stable, g

    recover = (1.0 / backoff) ** 0.1

    def iterate(state: _State, base, zb):
        val, stable, g = value_grad(state.z, base)
        finite = jnp.isfinite(val) & jnp.all(jnp.asarray([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(g)]))
        norm = jnp.where(finite, jnp.maximum(jnp.abs(val), 1e-30), 1.0) if normalize else 1.0
        # A step from a stable point to one marked unstable is taken only if it lowers the loss:
        # the stability verdict is a horizon heuristic, the loss is what is minimised (the first
        # point is always taken: loss_good starts at inf).
        ok = finite & (stable | ~state.stable_good | (val < state.loss_good)) if guard else finite
        gs = jax.tree.map(lambda x: jnp.where(finite, x / norm, 0.0), g)
        upd, opt_new = opt.update(gs, state.opt, state.z)
        z_ok = project(jax.tree.map(lambda z, u: z + state.scale * u, state.z, upd), zb)
        scale_bad = state.scale * backoff
        z_bad = project(jax.tree.map(lambda z, u: z + scale_bad * u, state.z_good, state.upd_good), zb)
        better = ok & ((stable & ~state.best_stable) | ((stable == state.best_stable) & (val < state.best_loss)))
        new = _State(
            z=_tree_where(ok, z_ok, z_bad),
            opt=_tree_where(ok, opt_new, state.opt),
            z_good=_tree_where(ok, state.z, state.z_good),
            upd_good=_tree_where(ok, upd, state.upd_good),
            scale=jnp.where(ok, jnp.minimum(1.0, state.scale * recover), scale_bad).astype(state.scale.dtype),
            stable_good=jnp.where(ok, stable, state.stable_good),
            loss_good=jnp.where(ok, val, state.loss_good),
            best_z=_tree_where(better, state.z, state.best_z),
            best_loss=jnp.where(better, val, state.best_loss),
            best_stable=jnp.where(better, stable, state.best_stable),
        )
        rec = {"loss": val, "grad_norm": _global_norm(g), "accepted": ok, "lr_scale": state.scale}
        return new, rec

    def init_state(vals):
        z = to_z(vals)
        f = jnp.result_type(float)
        zeros = jax.tree.map(jnp.zeros_like, z)
        return _State(
            z=z,
            opt=opt.init(z),
            z_good=z,
            upd_good=zeros,
            scale=jnp.ones((), f),
            stable_good=jnp.ones((), bool),
            loss_good=jnp.full((), jnp.inf, f),
            best_z=z,
            best_loss=jnp.full((), jnp.inf, f),
            best_stable=jnp.zeros((), bool),
        )

    def run_one(state, base, zb):
        return jax.lax.scan(lambda s, _: iterate(s, base, zb), state, None, length=chunk)

    return jax.jit(jax.vmap(init_state)), jax.jit(jax.vmap(run_one, in_axes=(0, None, None))), jax.jit(jax.vmap(from_z))


_PROGRAMS: OrderedDict = OrderedDict()
_PROGRAMS_MAX = 8


def tune(
    loss: Callable,
    params0: dict,
    paths: Sequence[str],
    *,
    steps: int = 200,
    optimizer: str | optax.GradientTransformation = "adam",
    learning_rate: float | Callable = 0.05,
    bounds: Mapping[str, tuple] | None = None,
    parameterization: str | Mapping[str, str] = "auto",
    starts: int | Mapping[str, Any] | None = None,
    init: str = "random",
    seed: int = 0,
    clip: float | None = 1.0,
    normalize: bool = True,
    mode: str = "auto",
    has_aux: bool | None = None,
    guard: bool = True,
    backoff: float = 0.5,
    chunk: int | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    key: str = "",
    progress: bool = False,
    callback: Callable | None = None,
) -> TuneResult:
    """Minimise ``loss`` over the params leaves at ``paths`` by gradient descent (optax).

    Args:
      loss: pure ``loss(params) -> scalar`` (or ``-> (scalar, aux)`` with ``has_aux``, the
        default when ``loss.has_aux`` is set, as :func:`rollout_loss` does; ``aux["stable"]``
        is used by the guard). Traced: any jax code.
      params0: the full params pytree; leaves not tuned stay as they are.
      paths: dotted paths of the tuned leaves (``"controller.kp"``; scalars or arrays), or of
        groups of them (``"controller.weights"``: every leaf below, each a tuned path).
      steps: optimiser iterations (one gradient each) per start.
      optimizer: an optax name (``"adam"``, ``"sgd"``, ...) or a ``GradientTransformation``.
      learning_rate: a float or an optax schedule (``optax.cosine_decay_schedule(...)``).
      bounds: ``{path: (lo, hi)}`` (``None`` for an open side; scalars or per entry).
      parameterization: ``"auto"`` (log for positive leaves), ``"log"``, ``"lin"``, or per path.
      starts: ``None`` (one start at ``params0``), a count (``init`` spreads them over the
        bounds; the first is ``params0``) or ``{path: (n, *shape)}`` starting values.
      init, seed: how a count of starts is spread (:func:`initial_points`).
      clip: global-norm clip of the (normalised) gradient; ``None`` for none.
      normalize: divide the gradient by the loss's absolute value at each point (``log |loss|``).
      mode: ``"auto"``, ``"reverse"`` or ``"forward"`` (see the module docstring).
      guard, backoff: the step guard (module docstring) and its learning-rate factor.
      chunk: iterations per compiled call (default: a divisor of ``steps`` near 10).
      checkpoint_path: ``.npz`` file written after every chunk; an existing one of the same run
        (same settings, params, starts and ``key``) is resumed.
      key: text that identifies the loss in the checkpoint's fingerprint (e.g. a task config).
      progress: show a tqdm bar with the best loss.
      callback: ``callback(iteration, history_so_far)`` after every chunk.

    Returns:
      A :class:`TuneResult`.
    """
    t_start = time.perf_counter()
    paths = [paths] if isinstance(paths, str) else list(paths)
    if not paths:
        raise ValueError("paths: name at least one params leaf to tune, e.g. ['controller.kp']")
    # A path may name a group of leaves (a policy's "controller.weights"): each leaf under it is
    # tuned, and a bound or parameterisation given for the group applies to each of them.
    groups = {p: leaf_paths(params0, p) for p in paths}
    paths = [q for p in paths for q in groups[p]]
    if bounds:
        bounds = {q: b for k, b in bounds.items() for q in groups.get(k, [k])}
    if isinstance(parameterization, Mapping):
        parameterization = {q: v for k, v in parameterization.items() for q in groups.get(k, [k])}
    if len(set(paths)) != len(paths):
        raise ValueError(f"paths: each leaf once, got {paths}")
    for p in paths:
        leaf = get_path(params0, p)
        if not jnp.issubdtype(jnp.result_type(leaf), jnp.floating):
            raise ValueError(f"{p}: only floating-point leaves can be tuned, got dtype {jnp.result_type(leaf)}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if not 0 < backoff < 1:
        raise ValueError(f"backoff must be in (0, 1), got {backoff!r}")
    if clip is not None and not clip > 0:
        raise ValueError(f"clip must be > 0 or None, got {clip!r}")
    has_aux = bool(getattr(loss, "has_aux", False)) if has_aux is None else has_aux
    bnd = _as_bounds(bounds, paths, params0)

    # Starting values {path: (N, *shape)}.
    if starts is None:
        start_vals = {p: np.asarray(get_path(params0, p))[None] for p in paths}
    elif isinstance(starts, int) and not isinstance(starts, bool):
        start_vals = initial_points(params0, paths, starts, method=init, bounds=bounds, seed=seed)
    elif isinstance(starts, Mapping):
        if set(starts) != set(paths):
            raise ValueError(f"starts: expected values for exactly the tuned paths {paths}, got {sorted(starts)}")
        start_vals = {}
        for p in paths:
            leaf = np.asarray(get_path(params0, p))
            v = np.asarray(starts[p], leaf.dtype)
            if v.ndim == 1 and leaf.ndim == 0:
                pass
            elif v.shape[1:] != leaf.shape:
                v = np.broadcast_to(v.reshape(v.shape[:1] + (1,) * leaf.ndim), v.shape[:1] + leaf.shape)
            start_vals[p] = np.array(v)
        ns = {v.shape[0] for v in start_vals.values()}
        if len(ns) != 1:
            raise ValueError(f"starts: every path needs the same number of starts, got {ns}")
    else:
        raise TypeError(f"starts must be None, a count or a mapping of start values, got {starts!r}")
    n_starts = next(iter(start_vals.values())).shape[0]
    for p, v in start_vals.items():
        if not np.all(np.isfinite(v)):
            raise ValueError(f"starts: {p}: start values must be finite, got {v.ravel()[:8].tolist()}")
        lo, hi = bnd[p]
        start_vals[p] = np.clip(v, lo, hi).astype(v.dtype)
    coords = _coordinates(parameterization, paths, start_vals, bnd)
    n_numbers = sum(int(np.size(get_path(params0, p))) for p in paths)
    mode_used = ("forward" if n_numbers <= FORWARD_MAX else "reverse") if mode == "auto" else mode
    if chunk is None:
        chunk = max(d for d in range(1, min(steps, 10) + 1) if steps % d == 0)
    if not isinstance(chunk, int) or chunk < 1 or steps % chunk:
        raise ValueError(f"chunk must be a positive divisor of steps = {steps}, got {chunk!r}")
    _optimizer(optimizer, learning_rate)  # validate before building anything
    dtype = {p: jnp.result_type(get_path(params0, p)) for p in paths}
    with np.errstate(divide="ignore"):  # log(0) = -inf: no lower bound in log coordinates
        zlo = {p: np.log(np.maximum(bnd[p][0], 0.0)) if coords[p] == "log" else bnd[p][0] for p in paths}
        zhi = {p: np.log(bnd[p][1]) if coords[p] == "log" else bnd[p][1] for p in paths}
    zb = tuple({p: jnp.asarray(z[p], dtype[p]) for p in paths} for z in (zlo, zhi))
    prog_key = (
        loss,
        tuple(paths),
        optimizer,
        learning_rate,
        clip,
        tuple(coords.items()),
        tuple(str(dtype[p]) for p in paths),
        has_aux,
        mode_used,
        normalize,
        guard,
        backoff,
        chunk,
        bool(jax.config.jax_enable_x64),
    )
    try:
        init_fn, run_chunk, from_z_b = _PROGRAMS[prog_key]
        _PROGRAMS.move_to_end(prog_key)
    except KeyError:
        init_fn, run_chunk, from_z_b = _PROGRAMS[prog_key] = _program(*prog_key[:-1])
        while len(_PROGRAMS) > _PROGRAMS_MAX:
            _PROGRAMS.popitem(last=False)
    except TypeError:  # an unhashable loss or optimizer: no reuse
        init_fn, run_chunk, from_z_b = _program(*prog_key[:-1])
    state = init_fn({p: jnp.asarray(v) for p, v in start_vals.items()})
    hist = {
        "loss": np.full((n_starts, steps), np.nan),
        "grad_norm": np.full((n_starts, steps), np.nan),
        "accepted": np.zeros((n_starts, steps), bool),
        "lr_scale": np.full((n_starts, steps), np.nan),
    }
    settings = {
        "paths": paths,
        "steps": steps,
        "optimizer": optimizer if isinstance(optimizer, str) else repr(optimizer),
        "learning_rate": learning_rate if isinstance(learning_rate, int | float) else repr(learning_rate),
        "bounds": {p: [b[0].tolist(), b[1].tolist()] for p, b in bnd.items()},
        "coords": coords,
        "clip": clip,
        "normalize": normalize,
        "mode": mode_used,
        "guard": guard,
        "backoff": backoff,
        "chunk": chunk,
        "has_aux": has_aux,
        "key": key,
        "x64": bool(jax.config.jax_enable_x64),
    }
    fingerprint = _fingerprint(settings, params0, start_vals)
    done = 0
    resumed_from = None
    if checkpoint_path is not None and os.path.exists(checkpoint_path):
        state, saved, done = _load(os.fspath(checkpoint_path), fingerprint, state)
        for k in hist:
            hist[k][:, :done] = saved[k][:, :done]
        resumed_from = done
    base = params0
    bar = None
    if progress:
        tqdm = require("tqdm.auto", "a tuning progress bar").tqdm
        bar = tqdm(total=steps, initial=done, desc=f"tune {n_starts} start{'s' * (n_starts > 1)}", unit="it")
    compile_s = None
    # With a checkpoint, SIGINT / SIGTERM stop after the chunk of iterations in flight is saved
    # (a rerun resumes it); without one there is nothing to resume, so they interrupt as usual.
    with StopRequest(enabled=checkpoint_path is not None) as stop:
        while done < steps and not stop.requested:
            t0 = time.perf_counter()
            state, rec = run_chunk(state, base, zb)
            rec = jax.device_get(rec)
            if compile_s is None:
                compile_s = time.perf_counter() - t0
            for k in hist:
                hist[k][:, done : done + chunk] = np.asarray(rec[k])
            done += chunk
            if checkpoint_path is not None:
                _save(os.fspath(checkpoint_path), fingerprint, state, hist, done)
            if bar is not None:
                best = np.nanmin(np.where(np.isfinite(hist["loss"][:, :done]), hist["loss"][:, :done], np.nan))
                bar.set_postfix(loss=f"{best:.4g}")
                bar.update(chunk)
            if callback is not None:
                callback(done, {k: v[:, :done] for k, v in hist.items()})
    if bar is not None:
        bar.close()
    if done < steps:
        raise Interrupted(
            f"tuning stopped by {stop.name()} after {done} of {steps} iterations; "
            f"{os.fspath(checkpoint_path)} holds them",
            stop.signum,
        )

    best_loss = np.asarray(state.best_loss, float)
    best_stable = np.asarray(state.best_stable)
    order = np.lexsort((np.where(np.isfinite(best_loss), best_loss, np.inf), ~best_stable))
    b = int(order[0])
    best_vals = jax.device_get(from_z_b(state.best_z))
    best = {p: np.asarray(best_vals[p][b]) for p in paths}
    params = params0
    for p, v in best.items():
        params = set_path(params, p, v)
    init_loss = hist["loss"][:, 0]
    info = {
        "mode": mode_used,
        "parameterization": coords,
        "n_numbers": n_numbers,
        "n_starts": n_starts,
        "steps": steps,
        "chunk": chunk,
        "gradient_evaluations": int(n_starts * steps),
        "rejected": int(np.sum(~hist["accepted"])),
        "wall_time_s": time.perf_counter() - t_start,
        "first_call_s": compile_s,
        "resumed_from": resumed_from,
        "fingerprint": fingerprint,
        "optimizer": settings["optimizer"],
        "learning_rate": settings["learning_rate"],
        "clip": clip,
        "normalize": normalize,
    }
    return TuneResult(
        params=params,
        best=best,
        loss=float(best_loss[b]),
        initial_loss=float(init_loss[b]),
        best_start=b,
        history=hist,
        starts={
            "initial": {p: np.asarray(v) for p, v in start_vals.items()},
            "best": {p: np.asarray(v) for p, v in best_vals.items()},
            "best_loss": best_loss,
            "initial_loss": init_loss,
            "stable": best_stable,
        },
        info=info,
    )
