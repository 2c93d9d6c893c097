"""``jaxctrl bench``: the peers compute the benchmark's loop, and a run carries every row, the
summary a user reads and the targets it is judged by."""

from __future__ import annotations

import numpy as np
import pytest

from jaxctrl import bench
from jaxctrl.bench import peers
from jaxctrl.bench.sweep import bare_rollout


def _bare_ise(kp, kd, steps, dt=1e-3, ki=bench.KI):
    import jax

    return np.asarray(jax.vmap(lambda a, c: bare_rollout(a, ki, c, steps=steps, dt=dt, unroll=1))(kp, kd))


def test_numpy_peer_is_the_bare_loop():
    kp = np.linspace(1.0, 100.0, 16).astype(np.float32)
    kd = np.linspace(0.5, 20.0, 16).astype(np.float32)
    ise = peers.numpy_rollout(kp, np.float32(bench.KI), kd, steps=300, dt=1e-3)
    assert ise.dtype == np.float32
    np.testing.assert_allclose(ise, _bare_ise(kp, kd, 300), rtol=2e-5)


def test_python_control_peer_matches_the_bare_loop():
    """The discrete closed loop (ZOH plant, the benchmark's PID) against the RK4 loop: RK4's
    truncation error at dt = 1 ms is far below float32 rounding."""
    pytest.importorskip("control")
    kp, kd = np.float32([5.0, 60.0]), np.float32([1.0, 12.0])
    ref = _bare_ise(kp, kd, 400)
    got = [
        peers.python_control_ise(float(a), bench.KI, float(c), steps=400, dt=1e-3) for a, c in zip(kp, kd, strict=True)
    ]
    np.testing.assert_allclose(got, ref, rtol=1e-4)


def test_summary_and_targets_of_a_small_run():
    res = bench.run(
        batch=64,
        steps=200,
        repeat=1,
        numpy_batch=32,
        control_sets=2,
        gradient_batch=8,
        mjx=False,
    )
    keys = [r["key"] for r in res["results"]]
    assert keys[:4] == ["bare", "rollout", "sweep_all", "sweep_three"] and "numpy" in keys
    for r in res["results"]:
        assert r["point_steps_per_s"] > 0 and np.isfinite(r["ratio_to_bare"])
        if r["key"] != "python_control":  # one run of a long loop; every other row repeats
            assert r["median_s"] >= r["seconds"], r
        if r["key"] != "bare":  # every row computes the bare loop's ISE
            assert r["ise_check"]["max_rel_diff_ise"] < 1e-4, r
    # The sweep's own default metric samples, as a user's sweep reads them.
    from jaxctrl.sweeps._run import resolve_metric_samples

    assert res["config"]["metric_samples"] == resolve_metric_samples(bench.bench_task(200, 1e-3))
    s = res["summary"]
    for k in ("sweep_all_vs_bare", "sweep_three_vs_bare", "rollout_vs_bare", "vs_numpy", "grad_over_forward"):
        assert s[k] is not None and s[k] > 0, k
    assert s["mjx"] == {} and s["device"] == res["device"]["kind"] and s["date"] == res["date"]
    assert s["commit"] == res["commit"]
    assert s["versions"]["jax"]
    by = {t["key"]: t for t in res["targets"]}
    assert set(by) == {k for k, *_ in bench.TARGETS["cpu"]}
    t = by["sweep_all_vs_bare"]
    assert t["measured"] == s["sweep_all_vs_bare"] and t["met"] == (s["sweep_all_vs_bare"] >= 0.5)
    text = bench.table(res)
    assert "targets" in text and "NumPy" in text


def test_targets_read_nested_keys_and_missing_rows():
    summary = {"grad_over_forward": 2.0, "mjx": {"panda": {"vs_bare": 0.5, "vs_c_mujoco": 12.0}}}
    by = {t["key"]: t for t in bench.targets(summary, "gpu")}
    assert by["grad_over_forward"]["met"] is True
    assert by["mjx.panda.vs_bare"]["met"] is False and by["mjx.panda.vs_c_mujoco"]["met"] is True
    assert by["sweep_all_vs_bare"]["measured"] is None and by["sweep_all_vs_bare"]["met"] is None
