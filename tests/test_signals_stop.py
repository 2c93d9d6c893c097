"""SIGINT and SIGTERM stop a sweep or a tuning run cleanly: after the chunk in flight is written,
with exit code 130 / 143 and one line saying how to resume; the rerun then gives the result of an
uninterrupted run, bit for bit. (kill -9: tests/test_sweep.py and tests/test_tune.py.)

Each run is a real ``jaxctrl`` process; its writes are slowed down so that a signal lands mid-run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxctrl import cli

REPO = Path(__file__).resolve().parent.parent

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
horizon = 3.0
[sweep]
axes = [
  { path = "controller.kp", lin = [0.0, 6.0], n = 12 },
  { path = "controller.ki", lin = [0.1, 4.0], n = 10 },
]
[tune]
params = ["controller.kp", "controller.ki"]
loss = { iae = 1.0 }
steps = 40
checkpoint_every = 4
"""

# The command line in a child process, its writes slowed (sweep chunks, tuning checkpoints).
CHILD = """
import sys, time
from jaxctrl.sweeps import _store as S
from jaxctrl.tuning import gradient as G
real_write, real_save = S._Outputs.write, G._save
def slow_write(self, *a, **k):
    time.sleep(0.3)
    return real_write(self, *a, **k)
def slow_save(*a, **k):
    real_save(*a, **k)
    time.sleep(0.3)
S._Outputs.write, G._save = slow_write, slow_save
from jaxctrl import cli
sys.exit(cli.main(sys.argv[1:]))
"""

# Each runner with each signal; SIGINT on a sweep in the default run (a child process costs
# ~15 s), the other three under -m slow.
SWEEP_SIGNALS = [
    pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),
    pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow),
]
TUNE_SIGNALS = [
    pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),
    pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow),
]


def _interrupt(argv, ready, sig):
    """Run ``jaxctrl argv`` in a child, send ``sig`` once ``ready()``; return (rc, stderr)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, *argv], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    deadline = time.time() + 120
    try:
        while time.time() < deadline and not ready():
            if proc.poll() is not None:
                pytest.fail(f"child ended (rc {proc.returncode}) before the signal: {proc.stderr.read()}")
            time.sleep(0.02)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err


@pytest.fixture(scope="module")
def task_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("stop") / "cheap.toml"
    p.write_text(CHEAP)
    return p


@pytest.fixture(scope="module")
def straight(task_file, tmp_path_factory):
    """Uninterrupted sweep and tuning run (in this process)."""
    d = tmp_path_factory.mktemp("straight")
    assert (
        cli.main(["sweep", str(task_file), "--out", str(d / "sweep"), "--chunk", "10", "--no-progress", "--no-plot"])
        == 0
    )
    assert cli.main(["tune", str(task_file), "--out", str(d / "tune"), "--no-progress"]) == 0
    return d


def _sweep_arrays(out):
    import xarray as xr

    ds = xr.open_zarr(str(Path(out) / "sweep.zarr"), consolidated=True)
    return {v: np.asarray(ds[v].values) for v in ds.data_vars}


@pytest.mark.parametrize("sig,code", SWEEP_SIGNALS, ids=["SIGINT", "SIGTERM"])
def test_sweep_stops_after_a_chunk_and_resumes(task_file, straight, tmp_path, sig, code):
    out = tmp_path / "sweep"
    markers = out / ".sweep_progress"
    argv = ["sweep", str(task_file), "--out", str(out), "--chunk", "10", "--no-progress", "--no-plot"]
    rc, err = _interrupt(argv, lambda: markers.is_dir() and len(list(markers.iterdir())) >= 2, sig)
    assert rc == code, err
    line = err.strip().splitlines()[-1]
    assert f"stopped by {signal.Signals(sig).name}" in line and "to resume, rerun: jaxctrl sweep" in line
    done = len(list(markers.iterdir()))
    assert 2 <= done < 12  # 12 chunks of one kp row each
    assert not (out / "summary.json").exists()
    assert cli.main(argv) == 0  # the resume
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["chunks"]["skipped"] == done
    a, b = _sweep_arrays(out), _sweep_arrays(straight / "sweep")
    for v in b:
        np.testing.assert_array_equal(a[v], b[v])


@pytest.mark.parametrize("sig,code", TUNE_SIGNALS, ids=["SIGINT", "SIGTERM"])
def test_tuning_stops_after_a_chunk_and_resumes(task_file, straight, tmp_path, sig, code):
    out = tmp_path / "tune"
    ckpt = out / "checkpoint.npz"
    argv = ["tune", str(task_file), "--out", str(out), "--no-progress"]
    rc, err = _interrupt(argv, ckpt.exists, sig)
    assert rc == code, err
    line = err.strip().splitlines()[-1]
    assert f"stopped by {signal.Signals(sig).name}" in line and "to resume, rerun: jaxctrl tune" in line
    with np.load(ckpt) as f:
        it = int(f["iteration"])
    assert 4 <= it < 40 and it % 4 == 0
    assert not (out / "tuned.json").exists()
    assert cli.main(argv) == 0
    a = json.loads((out / "tuned.json").read_text())
    b = json.loads((straight / "tune" / "tuned.json").read_text())
    assert a["run"]["resumed_from"] == it
    assert a["best"] == b["best"] and a["loss"] == b["loss"] and a["history"] == b["history"]


@pytest.mark.slow
def test_no_temporary_files_left(straight):
    left = [p for p in straight.rglob("*") if p.name.endswith(".tmp") or ".tmp." in p.name]
    assert not left, left
    assert os.path.getsize(straight / "tune" / "tuned.json") > 0


def test_ctrl_c_before_a_resumable_loop_is_one_line(monkeypatch, capsys):
    """Ctrl-C while a command compiles (before a sweep or tune takes the signal over) exits 130
    with one line naming the rerun, not a traceback."""
    parser = cli.build_parser()

    def stopped(args):
        raise KeyboardInterrupt

    real = parser.parse_args
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    monkeypatch.setattr(parser, "parse_args", lambda argv: real(argv).__class__(**{**vars(real(argv)), "fn": stopped}))
    assert cli.main(["simulate", "msd_pd_critical"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("stopped by SIGINT; rerun: jaxctrl simulate msd_pd_critical"), err
    with pytest.raises(KeyboardInterrupt):
        cli.main(["--debug", "simulate", "msd_pd_critical"])
