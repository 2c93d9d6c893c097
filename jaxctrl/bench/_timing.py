"""What every benchmark row times the same way: the compile, and repeated calls."""

from __future__ import annotations

import statistics
import time


def compiled(fn, *args, **jit_kwargs):
    """``jax.jit(fn, **jit_kwargs)`` lowered and compiled for ``args``.

    Returns:
      ``(compiled, compile seconds, memory)``: ``memory`` is XLA's ``memory_analysis()`` of the
      program, ``None`` where the backend does not report one.
    """
    import jax

    t0 = time.perf_counter()
    c = jax.jit(fn, **jit_kwargs).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    try:
        memory = c.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend reports it
        memory = None
    return c, compile_s, memory


def times(fn, repeat: int) -> list[float]:
    """Wall seconds of ``repeat`` calls of ``fn``, each until its result is ready (a NumPy or
    ``None`` result is ready when it returns)."""
    import jax

    out = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t0)
    return out


def best_median(ts: list[float]) -> tuple[float, float]:
    """The best and the median of :func:`times`."""
    return min(ts), statistics.median(ts)
