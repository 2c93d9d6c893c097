"""Carry a flat ODE state as a tuple of ``(1,)`` components through the time loop.

A ``(n,)`` state array under ``vmap`` is a ``(batch, n)`` array whose components are read by
strided slices and rebuilt by concatenation at every step; XLA then cannot fuse the steps of an
unrolled loop into one kernel and duplicates work between the fusions it makes (several times
slower on CPU and GPU). The plant's signals ``u``, ``d`` and ``y`` are ``(nu,)`` / ``(ny,)``
vectors, ``(batch, 1)`` for a single-input single-output loop; carrying each state component as
a ``(1,)`` array keeps every value in the loop the same ``(batch, 1)`` shape, so XLA fuses a
whole unrolled block into one elementwise kernel, as for a hand-written scalar loop.

Built-in vector fields are written on the components (``x[0]``, ``x[1]`` are ``(1,)`` arrays;
inputs are read as ``u[0:1]``); :func:`split` / :func:`join` convert from and to the flat vector
for the public array API (``plant.ode``, linearisation).
"""

from __future__ import annotations

import jax.numpy as jnp


def split(x) -> tuple:
    """``(n,)`` array -> tuple of ``n`` arrays of shape ``(1,)``."""
    x = jnp.asarray(x)
    return tuple(x[i : i + 1] for i in range(x.shape[0]))


def join(xs) -> jnp.ndarray:
    """Tuple of ``(1,)`` (or ``()``) components -> ``(n,)`` array."""
    return jnp.concatenate([jnp.reshape(c, (1,)) for c in xs])

