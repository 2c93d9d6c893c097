"""The loop every ``jaxctrl bench`` row runs: PID + mass-spring-damper, as a task."""

from __future__ import annotations

PLANT = {"m": 1.0, "b": 2.0, "k": 4.0}
KI = 2.0


def bench_task(steps: int, dt: float):
    """PID + mass-spring-damper (``PLANT``, ``ki = KI``), a unit step, ``steps`` steps of ``dt``."""
    from jaxctrl import tasks

    config = {
        "name": "bench_pid_msd",
        "plant": {"kind": "mass_spring_damper", **PLANT},
        "controller": {"kind": "pid", "kp": 10.0, "ki": KI, "kd": 3.0},
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": dt, "horizon": steps * dt},
    }
    return tasks.build(config, "bench")
