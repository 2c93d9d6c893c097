"""Every CPU core a JAX device, so that a sweep on the CPU shards its batch over all of them."""

from __future__ import annotations

import os


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS reports one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def use_cpu_cores(n: int | None = None) -> int | None:
    """Expose ``n`` (default: every available core) CPU cores as that many JAX CPU devices.

    JAX gives the CPU one device, and one XLA program runs its loop on one core; a sweep shards
    its batch over the local devices, so ``n`` devices run ``n`` shards at once (measured: see
    benchmarks/NOTES.md, Sweep design decisions, CPU cores). The data are those of one
    device to float rounding (bit for bit at the same batch per device). Must run before JAX's
    first computation, like
    ``jax.config.update("jax_num_cpu_devices", n)``, which it calls.

    Returns the device count set, or ``None`` when it is left alone: JAX is already running, or
    ``XLA_FLAGS`` / ``JAX_NUM_CPU_DEVICES`` already choose a count.
    """
    import jax

    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "") or os.environ.get(
        "JAX_NUM_CPU_DEVICES"
    ):
        return None
    n = available_cores() if n is None else int(n)
    if n < 1:
        raise ValueError(f"use_cpu_cores: n must be >= 1, got {n}")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # backends already initialised: too late, keep what there is
        return None
    return n
