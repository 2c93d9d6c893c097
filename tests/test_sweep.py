"""Sweeps: axes, chunk layout, Routh-Hurwitz maps, two stable intervals, resume after kill -9,
sharding over 4 CPU devices, masking of divergent points, the store and the commands.

References: the lecture's PID conditions on the mass-damper (Kp > 0, Ki > 0,
Ki < (b + Kd) Kp / M); Nyquist crossings of a conditionally stable plant computed from its
polynomials; numpy.roots for the Routh array; an uninterrupted run for resume; one device
for sharding.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import tasks
from jaxctrl.sweeps import (
    SweepError,
    clean_metrics,
    make_layout,
    parse,
    process_chunks,
    routh_stable,
    schur_stable,
    sweep,
    task_stable,
)
from jaxctrl.sweeps._spec import FLOAT_METRICS

REPO = Path(__file__).resolve().parent.parent

# A cheap loop for the mechanics: x' = a x + b u under PI, 600 steps. With a = 1 the open loop
# is unstable; the closed loop s^2 + (kp - 1) s + ki is stable iff kp > 1 and ki > 0, and
# strongly negative kp runs into the blow-up guard (inf without it).
CHEAP = """
name = "cheap_pi"
[plant]
kind = "first_order"
a = 1.0
b = 1.0
[controller]
kind = "pi"
kp = 3.0
ki = 1.0
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.01
horizon = 6.0
metric_samples = 32
[sweep]
[[sweep.axes]]
path = "controller.kp"
lin = [-6.0, 8.0]
n = 30
[[sweep.axes]]
path = "controller.ki"
lin = [0.1, 4.0]
n = 37
"""


def _cheap(tmp_path, text=CHEAP, name="cheap.toml"):
    p = tmp_path / name
    p.write_text(text)
    return tasks.load(p)


def _same(a, b, exact=True):
    """Every data variable and coordinate of two datasets equal (bit for bit or to float rounding)."""
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        x, y = np.asarray(a[v].values), np.asarray(b[v].values)
        assert x.shape == y.shape, v
        if exact or x.dtype.kind in "bi":
            np.testing.assert_array_equal(x, y, err_msg=v)
        else:
            np.testing.assert_allclose(x, y, rtol=2e-6, atol=1e-12, err_msg=v)
    for c in a.coords:
        np.testing.assert_array_equal(a[c].values, b[c].values)


def _python(args, env, timeout=300) -> str:
    """Run ``python ARGS`` from the repository in a fresh process; its stdout (must exit 0)."""
    res = subprocess.run([sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout


# ----------------------------------------------------------------------------- spec and layout


def test_spec_errors_name_file_and_key(tmp_path):
    task = _cheap(tmp_path)
    where = str(tmp_path / "cheap.toml")
    cases = [
        ({"axes": [{"path": "sim.dt", "lin": [0, 1], "n": 3}]}, "sweep.axes[0].path", "static"),
        ({"axes": [{"path": "sim.x0", "lin": [0, 1], "n": 3}]}, "sweep.axes[0].path", "index = i"),
        ({"axes": [{"path": "controller.kp", "log": [0, 1], "n": 3}]}, "sweep.axes[0].log", "positive"),
        ({"axes": [{"path": "controller.kp", "lin": [0, 1]}]}, "sweep.samples", "sampled"),
        ({"axes": [{"path": "controller.kp", "values": [1, "a"]}]}, "sweep.axes[0].values", "numbers"),
        ({"axes": [{"path": "controller.kp", "lin": [0, 1], "n": 2, "reduce": "min"}]}, "reduce", "mean"),
        ({"axes": [{"path": "controller.kp", "lin": [0, 1], "n": 2}], "method": "grid"}, "sweep.method", "sobol"),
        ({"axes": [{"path": "controller.kp", "lin": [0, 1], "n": 2}], "colour": 1}, "sweep.colour", "unknown"),
        ({"axes": [{"path": "controller.kq", "lin": [0, 1], "n": 2}]}, "sweep.axes[0].path", "not a parameter"),
        ({"axes": [{"path": "controller.kp", "values": [1.0], "reduce": "max"}]}, "sweep.axes", "reduced"),
    ]
    for table, key, words in cases:
        with pytest.raises(SweepError) as info:
            parse(task, table)
        msg = str(info.value)
        assert msg.startswith(where) and key in msg, msg
        if words:
            assert words in msg, msg
    # x0 is a vector: an index picks one entry
    spec = parse(task, {"axes": [{"path": "sim.x0", "index": 0, "lin": [0, 1], "n": 3}]})
    assert spec.dims == ("sim.x0[0]",)


def test_sampled_axes_are_in_range_reproducible_and_log_uniform(tmp_path):
    task = _cheap(tmp_path)
    axes = [{"path": "controller.kp", "log": [0.1, 1000.0]}, {"path": "controller.ki", "lin": [-1.0, 1.0]}]
    for method in ("random", "latin_hypercube", "sobol"):
        spec = parse(task, {"axes": axes, "samples": 4096, "method": method, "seed": 3})
        t = spec.sample_table()
        assert t.shape == (4096, 2) and spec.dims == ("sample",)
        assert (t[:, 0] >= 0.1).all() and (t[:, 0] <= 1000.0).all() and (np.abs(t[:, 1]) <= 1).all()
        np.testing.assert_array_equal(t, spec.sample_table())  # same seed, same points
        # log-uniform: each decade holds a quarter of the points (4 sigma of binomial sampling error)
        counts = np.histogram(np.log10(t[:, 0]), bins=[-1, 0, 1, 2, 3])[0]
        assert np.all(np.abs(counts - 1024) < 4 * np.sqrt(4096 * 0.25 * 0.75)), (method, counts)
    other = parse(task, {"axes": axes, "samples": 4096, "method": "random", "seed": 4}).sample_table()
    assert not np.array_equal(
        other, parse(task, {"axes": axes, "samples": 4096, "method": "random", "seed": 3}).sample_table()
    )


@pytest.mark.parametrize("shape", [(7,), (5, 3), (4, 6, 5), (3, 1, 7, 2)])
@pytest.mark.parametrize("chunk", [1, 4, 6, 13, 1000])
def test_layout_chunks_are_contiguous_blocks_covering_once(shape, chunk):
    lay = make_layout(shape, chunk)
    seen = np.zeros(shape, int)
    flat = np.arange(int(np.prod(shape))).reshape(shape)
    for c in range(lay.n_chunks):
        sl, start, count = lay.block(c)
        assert 1 <= count <= max(chunk, 1)
        seen[sl] += 1
        # a chunk is the flat range start .. start + count - 1, in C order
        np.testing.assert_array_equal(flat[sl].ravel(), np.arange(start, start + count))
    assert (seen == 1).all()


@pytest.mark.parametrize("n_chunks", [0, 1, 7, 64])
@pytest.mark.parametrize("count", [1, 2, 3, 8])
def test_process_chunks_disjoint_and_covering(n_chunks, count):
    parts = [process_chunks(n_chunks, i, count) for i in range(count)]
    flat = [c for p in parts for c in p]
    assert sorted(flat) == list(range(n_chunks))  # disjoint and covering
    assert max(len(p) for p in parts) - min(len(p) for p in parts) <= 1  # balanced
    with pytest.raises(ValueError):
        process_chunks(n_chunks, count, count)


def test_routh_array_matches_numpy_roots():
    rng = np.random.default_rng(0)
    for deg in range(1, 8):
        roots = -rng.random((1500, deg)) * 3 + 0.4 * rng.normal(size=(1500, deg))
        c = np.stack([np.poly(r) for r in roots]) * rng.uniform(0.5, 2.0, (1500, 1))
        ref = np.array([np.all(np.roots(x).real < 0) for x in c])
        np.testing.assert_array_equal(routh_stable(c), ref)
        refz = np.array([np.all(np.abs(np.roots(x)) < 1) for x in c])
        np.testing.assert_array_equal(schur_stable(c), refz)
    # leading zeros lower the degree; a zero in the first column is not stable
    assert routh_stable(np.array([[0.0, 1.0, 3.0, 2.0], [1.0, 0.0, 1.0, 0.0]])).tolist() == [True, False]


def test_clean_metrics_masks_and_clamps():
    import jax.numpy as jnp

    m = {
        "stable": jnp.array([True, True, False]),
        "classification": jnp.array([2, 0, 4]),
        "settling_time": jnp.array([0.5, jnp.inf, 0.1]),
        "damping_ratio": jnp.array([0.25, jnp.inf, 0.2]),
        "ise": jnp.array([1.0, jnp.nan, 1e30]),
    }
    import jax

    out = jax.vmap(lambda d: clean_metrics(d, 2.0))(m)
    np.testing.assert_array_equal(np.asarray(out["settling_time"]), [0.5, 2.0, np.nan])
    np.testing.assert_array_equal(np.asarray(out["damping_ratio"]), [0.25, 100.0, np.nan])
    np.testing.assert_array_equal(np.asarray(out["ise"]), [1.0, np.nan, np.nan])
    np.testing.assert_array_equal(np.asarray(out["classification"]), [2, 0, 4])


# ----------------------------------------------------------------------------- against analysis


def _touches(region: np.ndarray) -> np.ndarray:
    """Cells whose 3 x 3 neighbourhood holds both sides of the boundary."""
    from scipy.ndimage import binary_dilation, binary_erosion

    k = np.ones((3,) * region.ndim, bool)
    inside = binary_erosion(region, k, border_value=1)
    outside = ~binary_dilation(region, k)
    return ~(inside | outside)


def test_pid_mass_damper_map_agrees_with_routh_hurwitz():
    """Lecture: M s^3 + (b + Kd) s^2 + Kp s + Ki is stable iff Kp > 0, Ki > 0, Ki < (b + Kd) Kp / M."""
    task = tasks.load("sweep_pid_mass_damper")
    axes = [
        {"path": "controller.kp", "log": [1.0, 100.0], "n": 40},
        {"path": "controller.ki", "log": [0.5, 1000.0], "n": 40},
    ]
    ds = sweep(task, axes, progress=False)
    M, b, kd = 1.0, 0.5, 1.5
    assert float(task.params["plant"]["m"]) == M and float(task.params["controller"]["kd"]) == kd
    kp, ki = np.meshgrid(ds["controller.kp"].values, ds["controller.ki"].values, indexing="ij")
    lecture = (kp > 0) & (ki > 0) & (ki < (b + kd) * kp / M)
    away = ~_touches(lecture)
    assert away.mean() > 0.85
    agree = (ds.stable.values == lecture)[away].mean()
    assert agree >= 0.99, agree
    # The boundary computed from plant.linear and the PID gains is the lecture's.
    spec = parse(task, {"axes": axes})
    rh = task_stable(task, {"controller.kp": kp.ravel(), "controller.ki": ki.ravel()}, spec.axes).reshape(kp.shape)
    np.testing.assert_array_equal(rh[away], lecture[away])
    assert (rh == lecture).mean() > 0.995  # float32 plant matrices may flip a cell on the line
    # unstable points are masked, stable ones have finite metrics
    ise = ds.ise.values
    assert np.isfinite(ise[ds.stable.values]).all() and np.isnan(ise[~ds.stable.values]).all()


def test_msd_kp_kd_map_damping_classes_agree_with_closed_form():
    """PD on the mass-spring-damper: zeta = (b + Kd) / (2 sqrt(m (k + Kp))), unstable for Kd < -b.
    The horizon (0.3 s) leaves the slow mode of the most overdamped cells not died out: their
    class and damping come from a fit with a constant term, which absorbs the offset of the
    final value."""
    ds = sweep(tasks.load("sweep_msd_kp_kd"), progress=False)
    kp, kd = np.meshgrid(ds["controller.kp"].values, ds["controller.kd"].values, indexing="ij")
    zeta = (10.0 + kd) / (2.0 * np.sqrt(1e4 + kp))
    cls = ds.classification.values
    code = {n: i for i, n in enumerate(jc.CLASSES)}
    # At Kd = -25 (zeta = -0.07) the oscillation grows ~9x over the horizon about an offset of
    # 0.9 (no integral action), which the largest |r - y| hardly shows; its swing does.
    np.testing.assert_array_equal(cls == code["unstable"], zeta < 0)
    expected = np.select(
        [zeta < 0.95, zeta <= 1.05], [code["underdamped"], code["critically_damped"]], code["overdamped"]
    )
    away = (zeta > 0.05) & (np.abs(zeta - 0.95) > 0.02) & (np.abs(zeta - 1.05) > 0.02)
    agree = (cls == expected)[away].mean()
    assert agree >= 0.99, agree
    fit = ds.damping_ratio.values
    band = (zeta >= 0.5) & (zeta <= 10.0)
    rel = np.abs(fit[band] - zeta[band]) / zeta[band]
    assert np.median(rel) < 0.05 and rel.max() < 0.2, (np.median(rel), rel.max())


def _polys_jw(c):
    """Real and imaginary parts of c(j w) as polynomials in w (highest power first)."""
    c = np.asarray(c, float)[::-1]  # lowest power first
    re, im = np.zeros_like(c), np.zeros_like(c)
    for k, ck in enumerate(c):
        (re if k % 2 == 0 else im)[k] = ck * (-1) ** (k // 2)
    return re[::-1], im[::-1]


@pytest.mark.slow
def test_gain_sweep_finds_both_stable_intervals(tmp_path):
    """G(s) = (s^2 + 0.8 s + 16) / ((s + 1)^3 (s/40 + 1)^2) under P control: stable for K in (0, K1) U (K2, K3).

    The lightly damped zero pair lifts the phase back above -180 deg between two crossings, so the
    Nyquist curve crosses the negative real axis three times. The crossing gains K = -1 / G(j w)
    at the real roots w of Im[N(j w) D(-j w)] are the boundaries (numpy, no Routh array).
    """
    num = np.array([1.0, 0.8, 16.0])
    den = np.polymul(np.polymul([1.0, 1.0], [1.0, 2.0, 1.0]), np.polymul([1 / 40, 1.0], [1 / 40, 1.0]))
    nr, ni = _polys_jw(num)
    dr, di = _polys_jw(den)
    im = np.polysub(np.polymul(ni, dr), np.polymul(nr, di))
    w = np.roots(im)
    w = np.sort(w[(np.abs(w.imag) < 1e-9) & (w.real > 1e-9)].real)
    g = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    crossings = np.sort(-1.0 / g.real[g.real < 0])
    assert crossings.size == 3
    k1, k2, k3 = crossings
    np.testing.assert_allclose(crossings, [0.64038, 16.1396, 89.765], rtol=1e-4)  # regression anchor
    for k, want in ((k1 / 2, True), ((k1 + k2) / 2, False), (np.sqrt(k2 * k3), True), (2 * k3, False)):
        assert np.all(np.roots(np.polyadd(den, k * num)).real < 0) == want

    text = f"""
name = "two_intervals"
[plant]
kind = "transfer_function"
num = {num.tolist()}
den = {den.tolist()}
[controller]
kind = "p"
kp = 1.0
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.002
horizon = 60.0
metric_samples = 128
[sweep]
[[sweep.axes]]
path = "controller.kp"
log = [0.01, 300.0]
n = 121
"""
    task = _cheap(tmp_path, textwrap.dedent(text), "two.toml")
    ds = sweep(task, progress=False)
    K = ds["controller.kp"].values
    st = ds.stable.values
    truth = (K < k1) | ((K > k2) & (K < k3))
    step = np.log(K[1] / K[0])
    near = np.min(np.abs(np.log(K)[:, None] - np.log(crossings)[None, :]), axis=1) < 2.01 * step
    np.testing.assert_array_equal(st[~near], truth[~near])
    runs = np.flatnonzero(np.diff(np.concatenate([[0], st.astype(int), [0]])))
    intervals = [(K[a], K[b - 1]) for a, b in zip(runs[::2], runs[1::2], strict=True)]
    assert len(intervals) == 2, intervals
    (lo1, hi1), (lo2, hi2) = intervals
    assert lo1 == K[0] and abs(np.log(hi1 / k1)) < 2 * step
    assert abs(np.log(lo2 / k2)) < 2 * step and abs(np.log(hi2 / k3)) < 2 * step
    spec = parse(task)
    fine = np.geomspace(0.01, 300.0, 20001)
    rh = task_stable(task, {"controller.kp": fine}, spec.axes)
    edges = fine[np.flatnonzero(np.diff(rh.astype(int)))]
    np.testing.assert_allclose(edges, crossings, rtol=2e-3)  # Routh-Hurwitz on plant.linear


# ----------------------------------------------------------------------------- store, resume, devices


KILL_SCRIPT = """
import sys, time
from jaxctrl.sweeps import _store as S
from jaxctrl import tasks
real = S._Outputs.write
def slow(self, *a, **k):
    time.sleep(0.25)  # keeps the run going long enough to be killed mid-way
    return real(self, *a, **k)
S._Outputs.write = slow
from jaxctrl.sweeps import sweep
sweep(tasks.load(sys.argv[1]), out=sys.argv[2], chunk=128, progress=False)
"""


def test_resume_after_kill_9_matches_uninterrupted_run(tmp_path):
    task_file = tmp_path / "cheap.toml"
    task_file.write_text(CHEAP)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(task_file), str(out)], cwd=REPO)
    markers = out / ".sweep_progress"
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            if markers.is_dir() and len(list(markers.iterdir())) >= 3:
                break
            if proc.poll() is not None:
                pytest.fail(f"sweep subprocess ended (rc {proc.returncode}) before it could be killed")
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = sorted(int(p.name) for p in markers.iterdir())
    n_chunks = make_layout((30, 37), 128).n_chunks  # blocks of 3 x 37 points: 10 chunks
    assert n_chunks == 10 and 3 <= len(done) < n_chunks
    # A kill between a chunk's data and its marker, and a half-written chunk: both redone.
    (markers / f"{done[-1]:09d}").unlink()
    import zarr

    g = zarr.open_group(str(out / "sweep.zarr"), mode="r+", use_consolidated=False)
    g["ise"][-1, -5:] = 12345.0
    task = tasks.load(task_file)
    resumed = sweep(task, out=out, chunk=128, progress=False)
    run = resumed.attrs["run"]
    assert run["chunks_skipped"] == len(done) - 1 and run["chunks_computed"] == n_chunks - len(done) + 1
    reference = sweep(task, out=tmp_path / "straight", chunk=128, progress=False)
    _same(resumed.load(), reference.load(), exact=True)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["not_computed"] == 0
    assert sum(summary["counts"].values()) == 1110
    # a second rerun has nothing left to do
    again = sweep(task, out=out, chunk=128, progress=False)
    assert again.attrs["run"]["chunks_computed"] == 0


SHARD_SCRIPT = """
import json, sys
import jax, numpy as np
from jaxctrl import tasks
from jaxctrl.sweeps import sweep
task = tasks.load(sys.argv[1])
devs = jax.local_devices()
four = sweep(task, chunk=148, progress=False, devices=devs)  # blocks of 4 x 37: 37 points per device
one_same = sweep(task, chunk=37, progress=False, devices=devs[:1])  # 37 points per device
one_big = sweep(task, chunk=148, progress=False, devices=devs[:1])  # 148 points on one device
def compare(a, b):
    res = {}
    for v in a.data_vars:
        x, y = np.asarray(a[v].values, float), np.asarray(b[v].values, float)
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        rel = np.abs(x - y)[~same] / np.maximum(np.abs(y[~same]), 1e-30)
        res[v] = {"bitwise": bool(same.all()), "same_nan": bool((np.isnan(x) == np.isnan(y)).all()),
                  "rel": float(rel.max()) if rel.size else 0.0, "differ": int((~same).sum())}
    return res
out = {"n_devices": len(devs), "used": four.attrs["run"]["device"]["local_devices"],
       "per_device": four.attrs["run"]["chunking"]["per_device"],
       "same_batch": compare(four, one_same), "same_chunk": compare(four, one_big)}
print("RESULT" + json.dumps(out))
"""


@pytest.mark.slow
def test_four_cpu_devices_give_the_data_of_one(tmp_path):
    """Sharding the batch over 4 CPU devices: bit for bit the data of one device with the same
    per-device batch; to float rounding with the same chunk on one device (a different batch
    size can change how XLA vectorises, and the AR(2) damping fit amplifies rounding)."""
    task_file = tmp_path / "cheap.toml"
    task_file.write_text(CHEAP)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    out = json.loads(_python(["-c", SHARD_SCRIPT, str(task_file)], env).split("RESULT", 1)[1])
    assert out["n_devices"] == 4 and out["used"] == 4 and out["per_device"] == 37
    for v, r in out["same_batch"].items():
        assert r["bitwise"], (v, r)
    for v, r in out["same_chunk"].items():
        assert r["same_nan"], (v, r)
        if v in ("stable", "classification", "switches"):
            assert r["bitwise"], (v, r)
        elif v in ("damping_ratio", "natural_frequency"):
            assert r["rel"] < 2e-3, (v, r)  # float32 least-squares fit: amplifies a 1-ulp input change
        else:
            assert r["rel"] < 2e-6, (v, r)


@pytest.mark.slow
def test_divergent_points_never_reach_reductions_or_plots(tmp_path):
    """Scenario axes where some plants blow up: reduced metrics stay finite wherever defined."""
    task = _cheap(tmp_path)
    axes = [
        {"path": "controller.kp", "lin": [-6.0, 8.0], "n": 15},
        {"path": "controller.ki", "lin": [0.1, 4.0], "n": 4},
        {"path": "plant.a", "values": [-1.0, 1.0, 3.0], "reduce": "mean"},  # a = 3 needs kp > 3
        {"path": "reference.value", "values": [0.5, 1.0], "reduce": "max"},
    ]
    out = tmp_path / "robust"
    ds = sweep(task, axes, out=out, progress=False, variables=["ise", "settling_time", "overshoot", "switches"]).load()
    frac = ds.stable_fraction.values
    assert ds.stable.dims == ("controller.kp", "controller.ki")
    assert 0 < (frac == 0).mean() < 1 and 0 < ((frac > 0) & (frac < 1)).mean()
    np.testing.assert_array_equal(ds.stable.values, frac == 1.0)
    # robust class: the worst scenario's
    assert (ds.classification.values[frac < 1] == 4).all()
    for v in ds.data_vars:
        a = np.asarray(ds[v].values)
        if v in FLOAT_METRICS:
            assert np.isfinite(a[frac > 0]).all(), v  # mean / max over the stable scenarios
            assert np.isnan(a[frac == 0]).all(), v  # every scenario unstable: masked
    # the robust point of kp = 2 (stable for a = -1 and 1, not 3) against a by-hand reduction
    kp2 = int(np.argmin(np.abs(ds["controller.kp"].values - 2.0)))
    assert np.allclose(frac[kp2], 2 / 3) and not ds.stable.values[kp2].any()
    text = (out / "summary.json").read_text()
    summary = json.loads(text)
    assert "NaN" not in text and "Infinity" not in text
    assert summary["masked_values_of_stable_points"] == 0 and summary["best"]["value"] > 0
    from jaxctrl.plot import stability_map

    assert stability_map(ds, path=tmp_path / "map.png").is_file()


def test_reduce_scenarios_masked_mean_and_max():
    import jax.numpy as jnp

    from jaxctrl.sweeps import reduce_scenarios

    nan = np.nan
    # 3 x 2 scenarios (axis a: mean, axis b: max); scenario (2, *) unstable, (1, 0) ise masked
    ise = jnp.array([1.0, 3.0, nan, 5.0, nan, nan])
    st = jnp.array([True, True, True, True, False, False])
    cls = jnp.array([0, 2, 1, 0, 4, 4])
    out = reduce_scenarios({"ise": ise, "stable": st, "classification": cls}, (3, 2), ("mean", "max"))
    assert float(out["ise"]) == (3.0 + 5.0) / 2  # max over b per a (3, 5, masked), mean of the defined
    assert not bool(out["stable"]) and int(out["classification"]) == 4
    assert np.isclose(float(out["stable_fraction"]), 4 / 6)
    none = reduce_scenarios(
        {"ise": jnp.full(6, nan), "stable": st & False, "classification": cls}, (3, 2), ("max", "max")
    )
    assert np.isnan(float(none["ise"])) and float(none["stable_fraction"]) == 0.0


@pytest.mark.slow
def test_cli_sweep_plot_refuse_force_and_delay_facets(tmp_path, capsys):
    """PI on a dead-time plant over kp x ki x delay (max_delay sized from the axis), via the CLI."""
    from jaxctrl.cli import main

    text = """
name = "pi_delay"
[plant]
kind = "fopdt"
gain = 1.0
tau = 1.0
delay = 0.1
[controller]
kind = "p"
kp = 1.0
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.01
horizon = 20.0
metric_samples = 64
[sweep]
metric = "iae"
[[sweep.axes]]
path = "controller.kp"
lin = [0.5, 4.0]
n = 8
[[sweep.axes]]
path = "plant.tau"
values = [0.5, 1.0]
[[sweep.axes]]
path = "plant.delay"
values = [0.2, 1.0]
"""
    f = tmp_path / "pi_delay.toml"
    f.write_text(textwrap.dedent(text))
    out = tmp_path / "run"
    assert main(["sweep", str(f), "--out", str(out), "--no-progress"]) == 0
    for name in ("sweep.zarr", "summary.json", "stability_map.png"):
        assert (out / name).exists(), name
    import xarray as xr

    ds = xr.open_zarr(out / "sweep.zarr")
    assert ds.stable.dims == ("controller.kp", "plant.tau", "plant.delay")
    # P on 1/(s+1) e^{-Ls}: ultimate gain 8.8 at L = 0.2 but 2.26 at L = 1 (tau = 1)
    st = ds.stable.sel({"plant.tau": 1.0}).values
    kp = ds["controller.kp"].values
    assert st[kp == 3.0, 0].all() and not st[kp == 3.0, 1].any()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["axes"][2]["values"] == [0.2, 1.0] and summary["device"]["platform"] == "cpu"
    assert set(summary["counts"]) == {"overdamped", "critically_damped", "underdamped", "oscillating", "unstable"}
    for key in ("wall_time_s", "points_per_s", "versions", "chunking"):
        assert summary[key] is not None, key
    assert main(["plot", str(out), "--x", "controller.kp", "--at", "plant.tau=1", "--at", "plant.delay=1.0"]) == 0
    assert (out / "map_controller.kp_plant.tau=1_plant.delay=1.png").is_file()
    assert main(["plot", str(out), "--x", "nope"]) == 2
    # a different task into the same DIR is refused; --force overwrites
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out), "--set", "plant.gain=2.0", "--no-progress", "--no-plot"]) == 2
    assert "refused" in capsys.readouterr().err
    assert main(["sweep", str(f), "--out", str(out), "--set", "plant.gain=2.0", "--no-progress", "--force"]) == 0
    assert json.loads((out / "summary.json").read_text())["chunks"]["skipped"] == 0


@pytest.mark.slow
def test_sampled_sweep_dataset(tmp_path):
    task = _cheap(tmp_path)
    axes = [{"path": "controller.kp", "lin": [-6.0, 8.0]}, {"path": "controller.ki", "log": [0.1, 4.0]}]
    ds = sweep(
        task, axes, samples=200, method="latin_hypercube", seed=1, progress=False, variables=["ise"], out=tmp_path / "s"
    )
    assert ds.stable.dims == ("sample",) and ds["controller.kp"].dims == ("sample",)
    assert {"controller.kp", "controller.ki"} <= set(ds.coords) and set(ds.data_vars) == {
        "ise",
        "stable",
        "classification",
    }
    kp = ds["controller.kp"].values
    # s^2 + (kp - 1) s + ki: stable iff kp > 1 (ki > 0); keep clear of the line kp = 1
    away = np.abs(kp - 1.0) > 0.3
    np.testing.assert_array_equal(ds.stable.values[away], (kp > 1.0)[away])
    from jaxctrl.plot import stability_map

    assert stability_map(ds, path=tmp_path / "samples.png").is_file()


@pytest.mark.slow
def test_unswept_parameters_compiled_in_give_the_same_data(tmp_path, monkeypatch):
    """Small unswept leaves are compile-time constants (XLA folds them); the data equal a run
    that passes every leaf as an argument, to float32 rounding."""
    import importlib

    run_mod = importlib.import_module("jaxctrl.sweeps._run")
    task = _cheap(tmp_path)
    axes = [{"path": "controller.kp", "lin": [-6.0, 8.0], "n": 9}, {"path": "controller.ki", "log": [0.1, 4.0], "n": 5}]
    folded = sweep(task, axes, progress=False, variables=["ise", "overshoot"])
    monkeypatch.setattr(run_mod, "CONSTANT_LEAF_SIZE", -1)
    passed = sweep(task, axes, progress=False, variables=["ise", "overshoot"])
    np.testing.assert_array_equal(folded.stable.values, passed.stable.values)
    np.testing.assert_array_equal(folded.classification.values, passed.classification.values)
    assert folded.stable.values.any() and not folded.stable.values.all()
    for v in ("ise", "overshoot"):
        np.testing.assert_allclose(folded[v].values, passed[v].values, rtol=1e-5, atol=1e-6, equal_nan=True)


@pytest.mark.slow
def test_multi_output_loop_has_a_channel_dimension(tmp_path):
    """Two decoupled channels x_i' = -a_i x_i + u_i under PI: channel 0 is stable iff kp[0] > -1."""
    text = """
name = "two_channels"
[plant]
kind = "state_space"
A = [[-1.0, 0.0], [0.0, -2.0]]
B = [[1.0, 0.0], [0.0, 1.0]]
C = [[1.0, 0.0], [0.0, 1.0]]
[controller]
kind = "pi"
kp = [1.0, 2.0]
ki = [1.0, 1.0]
[reference]
kind = "step"
value = [1.0, 0.5]
[sim]
dt = 0.01
horizon = 8.0
metric_samples = 32
[sweep]
[[sweep.axes]]
path = "controller.kp"
index = 0
values = [-3.0, -2.0, 0.0, 1.0, 3.0]
[[sweep.axes]]
path = "controller.ki"
index = 1
values = [0.5, 2.0]
"""
    task = _cheap(tmp_path, textwrap.dedent(text), "mimo.toml")
    ds = sweep(task, out=tmp_path / "mimo", progress=False, variables=["ise", "settling_time"]).load()
    assert ds.settling_time.dims == ("controller.kp[0]", "controller.ki[1]", "channel")
    assert ds.sizes["channel"] == 2 and ds.ise.dims == ("controller.kp[0]", "controller.ki[1]")
    np.testing.assert_array_equal(ds.stable.values[:, 0], [False, False, True, True, True])
    assert (ds.classification.values[:2, :, 0] == 4).all() and (ds.classification.values[2:, :, 1] < 4).all()
    summary = json.loads((tmp_path / "mimo" / "summary.json").read_text())
    assert summary["counts"]["unstable"] == 4 and summary["best"]["coords"]["controller.kp[0]"] == 3.0


# ----------------------------------------------------------------------------- slow


MP_SCRIPT = """
import sys
import jax
jax.distributed.initialize(coordinator_address=sys.argv[3], num_processes=2, process_id=int(sys.argv[4]))
from jaxctrl import tasks
from jaxctrl.sweeps import sweep
ds = sweep(tasks.load(sys.argv[1]), out=sys.argv[2], chunk=128, progress=False)
print("DONE", jax.process_index(), ds.attrs["run"]["chunks_computed"])
"""


@pytest.mark.slow
def test_two_processes_write_one_store(tmp_path):
    """jax.distributed with two CPU processes: disjoint chunks, one store, same data as one process."""
    import socket

    task_file = tmp_path / "cheap.toml"
    task_file.write_text(CHEAP)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "mp"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", MP_SCRIPT, str(task_file), str(out), f"127.0.0.1:{port}", str(i)],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, se) in zip(procs, outs, strict=True):
        assert p.returncode == 0, se[-3000:]
    computed = sorted(int(so.split("DONE", 1)[1].split()[1]) for so, _ in outs)
    assert computed == [5, 5]  # 10 chunks of 3 x 37 points, round-robin
    import xarray as xr

    reference = sweep(tasks.load(task_file), out=tmp_path / "one", chunk=128, progress=False)
    _same(xr.open_zarr(out / "sweep.zarr").load(), reference.load(), exact=True)


@pytest.mark.slow
def test_bench_quick_runs_and_agrees(tmp_path):
    from jaxctrl.bench.sweep import run

    res = run(batch=256, steps=1000, repeat=1)
    assert res["ise_check"]["max_rel_diff_ise"] < 1e-4
    assert [r["key"] for r in res["results"]] == [
        "bare",
        "rollout",
        "sweep_all",
        "sweep_three",
        "numpy",
        "python_control",
    ]
    assert all(r["point_steps_per_s"] > 0 for r in res["results"])


@pytest.mark.slow
def test_pinned_host_outputs_give_the_same_data(tmp_path, monkeypatch):
    """Chunk results written to pinned host memory (the accelerator path, forced here on the
    CPU) are the data of the default path, over several chunks."""
    import importlib

    run_mod = importlib.import_module("jaxctrl.sweeps._run")
    task = _cheap(tmp_path)
    axes = [{"path": "controller.kp", "lin": [-6.0, 8.0], "n": 9}, {"path": "controller.ki", "log": [0.1, 4.0], "n": 5}]
    plain = sweep(task, axes, progress=False, variables=["ise"], chunk=10)
    monkeypatch.setattr(run_mod, "_pinned_host_ok", lambda devices: True)
    pinned = sweep(task, axes, progress=False, variables=["ise"], chunk=10)
    assert pinned.attrs["run"]["n_chunks"] > 1 and pinned.attrs["run"]["outputs_to"] == "pinned_host"
    assert plain.attrs["run"]["outputs_to"] == "device"
    for v in ("stable", "classification", "ise"):
        np.testing.assert_array_equal(pinned[v].values, plain[v].values)


def test_default_unroll_per_platform_and_plant(tmp_path):
    """Accelerators get one kernel per 16 steps, CPUs and MJX plants a rolled loop."""
    from types import SimpleNamespace

    from jaxctrl.sweeps._run import default_unroll

    task = _cheap(tmp_path)
    cpu, gpu = SimpleNamespace(platform="cpu"), SimpleNamespace(platform="gpu")
    assert default_unroll(task, [cpu]) == 1 and default_unroll(task, [gpu]) == 16
    mjx_like = SimpleNamespace(system=SimpleNamespace(plant=task.system.plant._replace(costly_observe=True)))
    assert default_unroll(mjx_like, [gpu]) == 1
    ds = sweep(task, [{"path": "controller.kp", "lin": [0.5, 2.0], "n": 3}], progress=False)
    assert ds.attrs["run"]["unroll"] == 1


def test_second_sweep_with_new_axis_values_compiles_nothing(tmp_path, monkeypatch):
    """Axis values are arguments of the compiled chunk function: a second sweep of the same task
    over new values of the same axes reuses it, traces nothing (not even for the shapes of its
    results) and gives the data of a fresh compile; another unswept parameter value or another
    set of variables compiles anew."""
    import importlib

    run_mod = importlib.import_module("jaxctrl.sweeps._run")
    task = _cheap(tmp_path)
    axes = lambda lo: [  # noqa: E731
        {"path": "controller.kp", "lin": [lo, 8.0], "n": 9},
        {"path": "controller.ki", "log": [0.1, 4.0], "n": 5},
    ]
    first = sweep(task, axes(-6.0), progress=False, variables=["ise"])
    assert first.attrs["run"]["compiled"] in ("compiled", "reused")
    traced = []
    run = type(task).run
    monkeypatch.setattr(type(task), "run", lambda self, *a, **k: traced.append(1) or run(self, *a, **k))
    second = sweep(task, axes(-2.0), progress=False, variables=["ise"])
    assert second.attrs["run"]["compiled"] == "reused" and second.attrs["run"]["compile_s"] == 0.0
    assert not traced
    run_mod._COMPILED.clear()
    fresh = sweep(task, axes(-2.0), progress=False, variables=["ise"])
    assert fresh.attrs["run"]["compiled"] == "compiled"
    np.testing.assert_array_equal(second["controller.kp"].values, fresh["controller.kp"].values)
    for v in ("stable", "classification", "ise"):
        np.testing.assert_array_equal(second[v].values, fresh[v].values)
    assert not np.array_equal(first["ise"].values, second["ise"].values, equal_nan=True)
    # A compiled-in constant changed: not the same program.
    other = dataclasses.replace(task, params=task.set(task.params, "controller.kd", 0.7))
    assert sweep(other, axes(-2.0), progress=False, variables=["ise"]).attrs["run"]["compiled"] == "compiled"
    assert sweep(task, axes(-2.0), progress=False, variables=["iae"]).attrs["run"]["compiled"] == "compiled"


CORES_SCRIPT = """
import sys
from jaxctrl.sweeps import use_cpu_cores
n = use_cpu_cores(int(sys.argv[1]))
import jax
print("RESULT", n, jax.local_device_count(), use_cpu_cores(2))
"""


@pytest.mark.slow
def test_use_cpu_cores_before_jax_starts_and_not_after(tmp_path):
    """CPU cores become JAX devices in a fresh process; once JAX runs, or when XLA_FLAGS already
    chooses a count, nothing changes."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env["JAX_PLATFORMS"] = "cpu"

    def run(extra, n):
        return _python(["-c", CORES_SCRIPT, str(n)], {**env, **extra}, timeout=120).split("RESULT", 1)[1].split()

    assert run({}, 3) == ["3", "3", "None"]
    assert run({"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}, 3) == ["None", "2", "None"]


@pytest.mark.slow
def test_cli_cpu_devices_shards_over_cores(tmp_path):
    """`jaxctrl sweep --cpu-devices 2` runs on two CPU devices; the data are those of one."""
    task_file = tmp_path / "cheap.toml"
    task_file.write_text(CHEAP)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env["JAX_PLATFORMS"] = "cpu"
    out = tmp_path / "two"
    _python(["-m", "jaxctrl", "sweep", str(task_file), "--out", str(out), "--cpu-devices", "2", "--no-plot"], env)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["device"]["local_devices"] == 2
    import xarray as xr

    two = xr.open_zarr(str(out / "sweep.zarr")).load()
    one = sweep(tasks.load(task_file), progress=False)
    assert set(two.data_vars) == set(one.data_vars)
    for v in one.data_vars:
        x, y = np.asarray(two[v].values, float), np.asarray(one[v].values, float)
        if v in ("stable", "classification", "switches"):
            np.testing.assert_array_equal(x, y, err_msg=v)
        else:  # another batch per device may round differently; the AR(2) fit amplifies it
            rtol = 2e-3 if v in ("damping_ratio", "natural_frequency") else 2e-6
            np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-9, equal_nan=True, err_msg=v)


@pytest.mark.parametrize("shape", [(64, 2048), (1, 3, 4096, 2), (5,), (2, 1)])
def test_threaded_copy_into_a_block_of_the_output(monkeypatch, shape):
    """The chunk write's copy, split over threads: the block and nothing around it."""
    from jaxctrl.sweeps import _store

    monkeypatch.setattr(_store.os, "cpu_count", lambda: 16)
    monkeypatch.setattr(_store, "PARALLEL_COPY_BYTES", 1024)
    rng = np.random.default_rng(0)
    src = rng.normal(size=shape).astype(np.float32)
    out = np.full((shape[0] + 3,) + shape[1:], -7.0, np.float32)
    _store.copy_into(out[2 : 2 + shape[0]], src)
    np.testing.assert_array_equal(out[2 : 2 + shape[0]], src)
    assert (out[:2] == -7.0).all() and (out[2 + shape[0] :] == -7.0).all()


@pytest.mark.parametrize(
    "platform, n1, n2, out_bytes, ndev, chunks, split",
    [
        ("gpu", 2048, 2048, 6, 1, 2, True),  # 4M points into a store: two chunks, writes overlap
        ("gpu", 2048, 2048, 6, 1, 1, False),  # in memory: one chunk, adopted without a copy
        ("gpu", 1024, 1024, 6, 1, 1, True),  # 1M: one chunk
        ("gpu", 2048, 2048, 6, 2, 2, True),  # 2M per device: two chunks
        ("gpu", 2048, 1024, 6, 2, 1, True),  # 1M per device: one chunk
        ("gpu", 4096, 4096, 6, 1, 4, True),  # 16M: the 2^22-per-device cap
        ("gpu", 4096, 4096, 6, 1, 4, False),  # ... in memory too
        ("gpu", 2048, 2048, 70, 1, 5, True),  # every metric: the 64 MiB output cap
        ("cpu", 256, 256, 6, 1, 2, True),  # CPUs: the 2^15 cache cap alone
    ],
)
def test_chunk_plan_caps(tmp_path, platform, n1, n2, out_bytes, ndev, chunks, split):
    """plan_chunks without a compile (a stand-in runner): caps per platform, outputs, splits."""
    from types import SimpleNamespace

    from jaxctrl.sweeps._run import plan_chunks

    task = _cheap(tmp_path)
    axes = [
        {"path": "controller.kp", "lin": [0.1, 5.0], "n": n1},
        {"path": "controller.ki", "lin": [0.1, 4.0], "n": n2},
    ]
    spec = parse(task, axes=axes)

    class Runner:
        devices = [SimpleNamespace(platform=platform)] * ndev
        _per = None

        def compile(self, per):
            self._per = per

        def bytes(self):
            return None, None

    layout, plan = plan_chunks(Runner(), spec, 2**40, None, out_bytes, split=split)
    assert layout.n_chunks == chunks, plan


@pytest.mark.slow
def test_one_chunk_result_is_adopted_writable_and_equal(tmp_path):
    """An in-memory sweep of one chunk hands its host arrays over (no copy) as writable
    arrays, with the data of the same sweep in several chunks."""
    task = _cheap(tmp_path)
    axes = [
        {"path": "controller.kp", "lin": [0.1, 5.0], "n": 12},
        {"path": "controller.ki", "lin": [0.1, 4.0], "n": 10},
    ]
    one = jc.sweep(task, axes, progress=False)
    many = jc.sweep(task, axes, progress=False, chunk=25)
    assert one.attrs["run"]["n_chunks"] == 1 and many.attrs["run"]["n_chunks"] == 6
    for name in many.data_vars:
        np.testing.assert_array_equal(one[name].values, many[name].values)
        v = one[name].values
        assert v.flags.writeable and v.flags.c_contiguous, name
    v = one["ise"].values
    v[0, 0] = 123.0  # a user may edit the result in place
    assert one["ise"].values[0, 0] == 123.0


def test_sweep_guard_per_block_only_for_long_blocks():
    from jaxctrl import tasks
    from jaxctrl.bench import bench_task
    from jaxctrl.sweeps._run import sweep_guard

    assert sweep_guard(bench_task(1000, 1e-3), 16) == "sample"  # 63-step blocks
    assert sweep_guard(tasks.load("sweep_pid_mass_damper"), 256) == "step"  # 8-step blocks
    assert sweep_guard(bench_task(1000, 1e-3), 32) == "sample"  # 32-step blocks
    assert sweep_guard(bench_task(1000, 1e-3), 64) == "step"  # 16-step blocks
