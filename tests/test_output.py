"""Machine-readable output and reproducibility.

* ``--json`` prints only JSON on stdout (third-party chatter included), ``--json FILE`` writes it
  atomically; every JSON output records versions and device.
* A missing package is one line naming the pip command; ``--debug`` shows tracebacks.
* The same task and seed give bit-identical sweeps and tuning runs; noise is common to the
  points of a gain sweep (common random numbers) and independent across ``sensor.seed``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxctrl import _io, cli
from jaxctrl.sweeps import sweep

REPO = Path(__file__).resolve().parent.parent


def _json_out(capsys, argv, code=0):
    assert cli.main(argv) == code
    cap = capsys.readouterr()
    out = json.loads(cap.out)  # the whole of stdout is one JSON document
    assert {"versions", "device"} <= set(out), sorted(out)
    assert out["versions"]["jaxctrl"] and out["versions"]["jax"] and out["device"]["platform"]
    return out, cap.err


@pytest.mark.slow
def test_mjx_simulate_json_is_only_json_in_a_fresh_process():
    """mujoco.mjx prints "Failed to import warp" when it is first imported: not on stdout."""
    r = subprocess.run(
        [sys.executable, "-m", "jaxctrl", "simulate", "arm2_pid", "--json", "--set", "sim.horizon=0.05"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["task"] == "arm2_pid" and out["versions"]["mujoco-mjx"]
    assert "Failed to import" not in r.stdout + r.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "third_order_p", "--json"],
        ["analyze", "third_order_p", "--json"],
        ["zn", "third_order_p", "--json", "--sweep", "8"],
    ],
    ids=["simulate", "analyze", "zn"],
)
def test_json_stdout_is_only_json(capsys, argv):
    _json_out(capsys, argv)


SMALL = """
name = "small_pi"
[plant]
kind = "first_order"
a = -1.0
b = 1.0
[controller]
kind = "pi"
kp = 1.0
ki = 0.5
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.01
horizon = 2.0
[sweep]
axes = [{ path = "controller.kp", lin = [0.5, 4.0], n = 4 }, { path = "controller.ki", lin = [0.1, 2.0], n = 3 }]
[tune]
params = ["controller.kp", "controller.ki"]
steps = 4
"""


@pytest.mark.slow
def test_sweep_and_tune_json_stdout_and_file(capsys, tmp_path):
    task = tmp_path / "small.toml"
    task.write_text(SMALL)
    out, _ = _json_out(capsys, ["sweep", str(task), "--out", str(tmp_path / "s"), "--no-plot", "--json"])
    assert out == json.loads((tmp_path / "s" / "summary.json").read_text())
    argv = ["tune", str(task), "--out", str(tmp_path / "t"), "--no-progress"]
    out, _ = _json_out(capsys, argv + ["--json"])
    assert out == json.loads((tmp_path / "t" / "tuned.json").read_text())
    # --json FILE: the file, and the usual text on stdout
    assert cli.main(argv + ["--json", str(tmp_path / "tune.json")]) == 0
    assert capsys.readouterr().out.startswith("task: ")
    assert json.loads((tmp_path / "tune.json").read_text())["best"] == out["best"]
    assert cli.main(["simulate", str(task), "--json", str(tmp_path / "sim.json")]) == 0
    assert capsys.readouterr().out.startswith("task: small_pi")
    assert "metrics" in json.loads((tmp_path / "sim.json").read_text())


def test_write_atomic_keeps_the_old_file_when_a_write_fails(tmp_path, monkeypatch):
    p = tmp_path / "summary.json"
    _io.write_atomic(p, '{"old": 1}\n')

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        _io.write_atomic(p, '{"new": 2}\n')
    assert json.loads(p.read_text()) == {"old": 1}
    assert [q.name for q in tmp_path.iterdir()] == ["summary.json"]  # no temporary file left


def test_missing_package_is_one_line_with_the_pip_command(capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "xarray", None)  # `import xarray` now fails as if not installed
    with pytest.raises(_io.MissingDependency, match=r"^a sweep needs xarray, which is not installed: pip install"):
        _io.require("xarray", "a sweep")
    assert cli.main(["sweep", "sweep_pid_mass_damper", "--out", str(tmp_path), "--n", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'xarray" in err[0], err
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    assert cli.main(["simulate", "third_order_p", "--plot", str(tmp_path / "a.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'matplotlib" in err[0], err


def test_debug_shows_the_traceback(capsys):
    from jaxctrl.registry import ConfigError

    argv = ["simulate", "third_order_p", "--set", "controller.nope=1"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    with pytest.raises(ConfigError):
        cli.main(["--debug", *argv])


# ----------------------------------------------------------------------------- reproducibility

NOISY = "noise_derivative_pd"  # sensor noise, seed 1


def _arrays(ds):
    return {v: np.asarray(ds[v].values) for v in ds.data_vars}


@pytest.mark.slow
def test_same_task_and_seed_give_bit_identical_sweeps_and_tuning():
    from jaxctrl import tasks

    task = tasks.load(NOISY, ["sim.horizon=0.3"])
    axes = [{"path": "controller.kp", "lin": [10.0, 30.0], "n": 3}, {"path": "controller.kd", "values": [1.0, 2.0]}]
    a, b = (_arrays(sweep(task, axes, progress=False)) for _ in range(2))
    for v in a:
        np.testing.assert_array_equal(a[v], b[v])
    import jaxctrl as jc

    loss = jc.tuning.rollout_loss(
        task.system, task.reference, task.steps, task.dt, terms={"iae": 1.0}, params=task.params
    )
    kw = dict(steps=3, starts=2, seed=3)
    r1, r2 = (jc.tune(loss, task.params, ["controller.kp", "controller.kd"], **kw) for _ in range(2))
    np.testing.assert_array_equal(r1.history["loss"], r2.history["loss"])
    assert r1.best_start == r2.best_start and r1.loss == r2.loss


def test_noise_is_common_across_gains_and_independent_across_seeds():
    """A gain sweep sees one noise sequence at every point (common random numbers: differences
    between points are the gains' alone), so a point's numbers do not depend on its place in the
    batch; a sweep over
    ``sensor.seed`` draws independent sequences."""
    from jaxctrl import tasks

    task = tasks.load(NOISY, ["sim.horizon=0.5"])
    # kd = 2.0 in two sweeps with other neighbours: its noise (and so its numbers) is the same
    one = sweep(task, [{"path": "controller.kd", "values": [2.0, 3.0]}], progress=False, variables=["effort"])
    two = sweep(task, [{"path": "controller.kd", "values": [4.0, 2.0]}], progress=False, variables=["effort"])
    e1, e2 = one.effort.values, two.effort.values
    assert e1[0] == e2[1] and e1[0] != e1[1]
    seeds = sweep(task, [{"path": "sensor.seed", "values": [1, 2, 3]}], progress=False, variables=["effort"])
    s = seeds.effort.values
    assert len(set(s.tolist())) == 3  # three independent noise draws, three efforts
