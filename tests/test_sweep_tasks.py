"""The built-in sweep tasks, loaded and run small, against what their descriptions claim."""

import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks


def test_velocity_joint_1hz_is_stable_for_kp_below_two():
    """Its description: P control at 1 Hz, stable for 0 < Kp < 2 (discrete pole 1 - Kp)."""
    task = tasks.load("sweep_velocity_joint_1hz")
    ds = jc.sweep(task, progress=False, variables=["iae", "steady_state_error"])  # the task's own 59 points
    kp = ds["controller.kp"].values
    stable = ds.stable.values
    # Away from the boundary, and from Kp = 0.1 whose pole 0.9 has not settled in 30 ticks.
    away = (np.abs(kp - 2.0) > 0.06) & (kp > 0.12)
    np.testing.assert_array_equal(stable[away], (kp < 2.0)[away])
    # P control against a constant load leaves an error: e = load / kp for the integrator plant.
    ss = ds.steady_state_error.values
    ok = stable & (kp < 1.5)
    np.testing.assert_allclose(np.abs(ss[ok]), 1.0 / kp[ok], rtol=0.02)


@pytest.mark.slow
def test_pi_dead_time_faceted_over_delay():
    task = tasks.load("sweep_pi_dead_time")
    axes = [
        {"path": "controller.kp", "lin": [0.2, 3.0], "n": 5},
        {"path": "controller.ki", "lin": [0.1, 2.0], "n": 4},
        {"path": "plant.delay", "values": [0.2, 0.5, 1.0]},  # beyond the file's delay: the buffer grows
    ]
    ds = jc.sweep(task, axes, progress=False, variables=["iae"])
    assert ds.stable.dims == ("controller.kp", "controller.ki", "plant.delay")
    frac = ds.stable.mean(("controller.kp", "controller.ki")).values
    assert frac[0] >= frac[1] >= frac[2] and frac[0] > frac[2]  # more dead time, fewer stable gains
    # One point equals its own rollout (delay 1.0 s needs the longer buffer).
    one = tasks.load(
        "sweep_pi_dead_time", ["plant.delay=1.0", "plant.max_delay=1.0", "controller.kp=0.2", "controller.ki=0.1"]
    )
    want = float(one.run(metric_samples=ds.attrs["jaxctrl_sweep"]["metric_samples"]).metrics["iae"])
    assert float(ds.iae.sel({"controller.kp": 0.2, "controller.ki": 0.1, "plant.delay": 1.0})) == pytest.approx(
        want, rel=1e-4
    )


@pytest.mark.slow
def test_joint_robust_takes_the_worst_case_over_scenarios():
    task = tasks.load("sweep_joint_robust")
    axes = [
        {"path": "controller.kp", "log": [10.0, 1000.0], "n": 3},
        {"path": "controller.kd", "values": [5.0, 40.0]},
        {"path": "plant.m", "values": [0.25, 2.0], "reduce": "max"},
        {"path": "disturbance.value", "values": [0.0, 2.0], "reduce": "max"},
    ]
    ds = jc.sweep(task, axes, progress=False, variables=["overshoot", "iae"])
    assert ds.overshoot.dims == ("controller.kp", "controller.kd")
    ms = ds.attrs["jaxctrl_sweep"]["metric_samples"]
    kp, kd = 100.0, 5.0
    worst = max(
        float(
            tasks.load(
                "sweep_joint_robust",
                [f"controller.kp={kp}", f"controller.kd={kd}", f"plant.m={m}", f"disturbance.value={d}"],
            )
            .run(metric_samples=ms)
            .metrics["iae"]
        )
        for m in (0.25, 2.0)
        for d in (0.0, 2.0)
    )
    got = float(ds.iae.sel({"controller.kp": kp, "controller.kd": kd}, method="nearest"))
    assert got == pytest.approx(worst, rel=1e-4)
