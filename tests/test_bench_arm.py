"""The arm benchmark's C MuJoCo side: its position servos are the benchmark's PD law.

``c_mujoco_rollout`` turns each joint motor into a servo with one gain set's ``kp``, ``kd`` and
holds ``ctrl = q_d``; the reference is a plain Python loop of ``mujoco.mj_step`` on the original
model with the torque ``clip(kp (q_d - q) - kd qd, torque limits)`` written to ``ctrl`` before
each step, its ISE summed over the states before each step, as the MJX loops sum it.
"""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mujoco.rollout")

from jaxctrl.bench import arm as B  # noqa: E402
from jaxctrl.plants.mjx import load  # noqa: E402


def _python_loop(m, kp_sets, kd, q_d, steps):
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    ises = []
    for kp in kp_sets:
        d = mujoco.MjData(m)
        ise = 0.0
        for _ in range(steps):
            e = q_d - d.qpos
            ise += m.opt.timestep * float(e @ e)
            d.ctrl[:] = np.clip(kp * e - kd * d.qvel, lo, hi)
            mujoco.mj_step(m, d)
        ises.append(ise)
    return np.array(ises)


def _case(batch=4):
    kp0, kd0, offset = (np.asarray(v, float) for v in B.GAINS["arm2"])
    kp_sets = kp0 * np.linspace(0.5, 2.0, batch)[:, None]
    return kp_sets, kd0, offset


@pytest.mark.parametrize("gear", [1.0, 2.0])
def test_c_mujoco_rollout_matches_python_pd_loop(gear, monkeypatch):
    """4 gain sets (the stiffest saturates both motors), 50 steps of arm2: the servo rollout's
    ISE equals the Python PD loop's to float64 rounding, in one call and in chunks of steps,
    with the motors' gear 1 and 2 (the servo's bias terms divide by the gear)."""
    m = load("arm2")
    m.actuator_gear[:, 0] = gear
    kp_sets, kd, offset = _case()
    q_d = m.qpos0 + offset
    steps = 50
    assert np.any(np.abs(kp_sets[-1] * offset) > m.actuator_ctrlrange[:, 1])  # the clip is exercised
    ref = _python_loop(m, kp_sets, kd, q_d, steps)
    out = B.c_mujoco_rollout(m, kp_sets, kd, q_d, steps, threads=2, repeats=1)
    assert out["threads"] == 2 and out["chunks"] == 1
    assert out["run_s"] > 0 and out["setup_s"] > 0 and out["steps_per_s"] == pytest.approx(4 * steps / out["run_s"])
    np.testing.assert_allclose(out["ise"], ref, rtol=1e-12)
    # A state buffer of 7 steps: 8 chunks, each starting from the last state of the one before.
    monkeypatch.setattr(B, "STATE_BUFFER_BYTES", 8 * 4 * 5 * 7)
    chunked = B.c_mujoco_rollout(m, kp_sets, kd, q_d, steps, threads=2, repeats=1)
    assert chunked["chunks"] == 8
    np.testing.assert_allclose(chunked["ise"], ref, rtol=1e-12)


def test_servo_model_copies_and_rejects_non_motors():
    """The servo model owns its arrays (the source model is unchanged) and only motors convert."""
    m = load("arm2")
    gain = m.actuator_gainprm.copy()
    s = B.servo_model(m, [100.0, 20.0], [10.0, 2.0])
    np.testing.assert_array_equal(m.actuator_gainprm, gain)
    assert list(s.actuator_gainprm[:, 0]) == [100.0, 20.0]
    np.testing.assert_array_equal(s.actuator_biasprm[:, :3], [[0.0, -100.0, -10.0], [0.0, -20.0, -2.0]])
    np.testing.assert_array_equal(s.actuator_forcerange, m.actuator_ctrlrange)
    assert not s.actuator_ctrllimited.any() and s.actuator_forcelimited.all()
    with pytest.raises(ValueError, match="not a motor"):
        B.servo_model(s, [1.0, 1.0], [0.0, 0.0])


@pytest.mark.slow
def test_run_quick_has_every_key():
    """``run(quick=True)``: all three sides, their keys, and ISEs that agree with the bare loop."""
    out = B.run(quick=True, repeats=1)
    for key in ("benchmark", "device", "backend", "n_devices", "x64", "quick", "cpu", "results"):
        assert key in out
    (r,) = out["results"]
    assert r["model"] == "arm2"
    for side in ("project", "bare"):
        assert set(r[side]) == {"compile_s", "run_s", "median_s", "steps_per_s"}
    assert set(r["c_mujoco"]) == {"run_s", "median_s", "steps_per_s", "threads", "setup_s", "ise_max_rel_diff"}
    assert r["vs_c_mujoco"] == pytest.approx(r["project"]["steps_per_s"] / r["c_mujoco"]["steps_per_s"])
    tol = 1e-9 if out["x64"] else 1e-3
    assert r["ise_max_rel_diff"] < tol and r["c_mujoco"]["ise_max_rel_diff"] < tol
    table = B.format_table(out)
    assert "C MuJoCo st/s" in table and "vs C" in table
    without = {**out, "results": [{k: v for k, v in r.items() if k not in ("c_mujoco", "vs_c_mujoco")}]}
    assert "C MuJoCo" not in B.format_table(without).splitlines()[1]
