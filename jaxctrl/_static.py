"""Trace-time knowledge of parameter values.

A params leaf that is not traced (a Python number, a NumPy array, a concrete ``jax.Array``, as
the sweep passes the parameters it does not vary) has a value known while the loop is traced.
Elements use it to drop work that such a value makes an identity (a derivative filter of 0 s,
infinite output limits): the same numbers, a smaller compiled loop. A traced leaf (under the
user's ``jit`` / ``vmap`` / ``grad``, or a swept one) always takes the general path.
"""

from __future__ import annotations

import jax
import numpy as np


def known(x):
    """``x`` as a NumPy array when its value is known at trace time, else ``None``."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except (TypeError, ValueError):  # pragma: no cover - not an array-like value
        return None


def known_zero(x) -> bool:
    """Whether ``x`` is known at trace time and zero everywhere."""
    v = known(x)
    return v is not None and bool(np.all(v == 0))


def known_unbounded(lo, hi) -> bool:
    """Whether the interval ``[lo, hi]`` is known at trace time to be the whole real line."""
    a, b = known(lo), known(hi)
    return a is not None and b is not None and bool(np.all(a == -np.inf) and np.all(b == np.inf))
