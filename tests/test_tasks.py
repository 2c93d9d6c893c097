"""Task files, validation errors and the command line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from jaxctrl import cli, tasks
from jaxctrl.tasks import TaskError

CORE_TASKS = [
    "arm_box_torque_p",
    "arm_box_torque_pi",
    "arm_velocity_p_1hz",
    "cruise_slope_p",
    "cruise_slope_pi",
    "finite_time_stop",
    "habituation",
    "hvac_bang_bang_chatter",
    "hvac_bang_bang_hysteresis",
    "joint_vertical_pd",
    "joint_vertical_pid",
    "msd_pd_critical",
    "p_ramp_tracking",
    "pi_ramp_feedforward",
    "pi_ramp_tracking",
    "wall_follower",
]


# The default suite runs a few; tests/test_task_claims.py (slow) simulates every task's claims.
DEFAULT_TASKS = {"arm_box_torque_p", "joint_vertical_pid", "msd_pd_critical", "wall_follower"}


@pytest.mark.parametrize(
    "name", [n if n in DEFAULT_TASKS else pytest.param(n, marks=pytest.mark.slow) for n in CORE_TASKS]
)
def test_builtin_task_runs(name):
    task = tasks.load(name)
    assert task.description
    m = task.run().metrics
    assert bool(m["stable"])
    for k in ("iae", "ise", "effort", "steady_state", "overshoot"):
        assert np.all(np.isfinite(np.asarray(m[k]))), k


def write(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """
[plant]
kind = "mass_spring_damper"
m = 1.0
b = 1.0
k = 1.0
[controller]
kind = "pid"
kp = 2.0
ki = 1.0
kd = 0.5
[reference]
kind = "step"
value = 1.0
[sim]
dt = 0.01
horizon = 2.0
"""


@pytest.mark.parametrize(
    "edit, key, expect",
    [
        (("m = 1.0", "mass = 1.0"), "plant.mass", "no field 'mass'"),
        (('kind = "pid"', 'kind = "pidd"'), "controller.kind", "unknown kind 'pidd'"),
        (("dt = 0.01", "dt = -1"), "sim.dt", "positive number"),
        (("kp = 2.0", 'kp = "fast"'), "controller.kp", "number"),
        (("horizon = 2.0", "horizon = 2.0\ncontrol_period = 0.015"), "sim.control_period", "whole multiple"),
        (("horizon = 2.0", "horizon = 2.0\nx0 = [1.0]"), "sim.x0", "expected 2 values"),
        (("horizon = 2.0", 'horizon = 2.0\nintegrator = "leapfrog"'), "sim.integrator", "expected one of"),
        (('kind = "pid"', 'kind = "pid"\nanti_windup = "magic"'), "controller.anti_windup", "expected one of"),
        (("[sim]", "[simulation]"), "simulation", "unknown section"),
    ],
)
def test_validation_errors_name_file_and_key(tmp_path, edit, key, expect):
    p = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(TaskError) as err:
        tasks.load(p)
    msg = str(err.value)
    assert str(p) in msg and key in msg and expect in msg, msg


def test_missing_section_and_bad_toml(tmp_path):
    p = write(tmp_path, GOOD.split("[reference]")[0] + "[sim]\ndt = 0.01\nhorizon = 1.0\n")
    with pytest.raises(TaskError, match=r"\[reference\]: missing section"):
        tasks.load(p)
    with pytest.raises(TaskError, match="not valid TOML"):
        tasks.load(write(tmp_path, "[plant\nkind=1", "bad.toml"))


def test_standard_form_and_kind_fields(tmp_path):
    std = GOOD.replace("kp = 2.0\nki = 1.0\nkd = 0.5", 'form = "standard"\nK = 2.0\nTi = 2.0\nTd = 0.25')
    t_std, t_par = tasks.load(write(tmp_path, std, "s.toml")), tasks.load(write(tmp_path, GOOD))
    np.testing.assert_allclose(float(t_std.run().metrics["ise"]), float(t_par.run().metrics["ise"]), rtol=1e-5)
    with pytest.raises(TaskError, match="need form = 'standard'"):
        tasks.load(write(tmp_path, GOOD.replace("kp = 2.0", "K = 2.0\nkp = 2.0"), "x.toml"))
    with pytest.raises(TaskError, match="kind 'p' has no field 'ki'"):
        tasks.load(write(tmp_path, GOOD.replace('kind = "pid"', 'kind = "p"'), "y.toml"))


def test_overrides_and_paths():
    task = tasks.load("msd_pd_critical", ["controller.kd=100", "plant.m=2", "sim.x0=[0.1, 0.0]"])
    assert float(task.params["controller"]["kd"]) == 100.0
    assert float(task.params["plant"]["m"]) == 2.0
    np.testing.assert_allclose(np.asarray(task.get(task.params, "sim.x0")), [0.1, 0.0])
    assert task.param_path("sim.x0") == ("plant", "x0")
    p2 = task.set(task.params, "controller.kp", 5.0)
    assert float(task.get(p2, "controller.kp")) == 5.0 and float(task.get(task.params, "controller.kp")) == 3e4
    with pytest.raises(TaskError, match="static"):
        task.param_path("sim.dt")
    with pytest.raises(TaskError, match="structural"):
        task.param_path("controller.anti_windup")
    with pytest.raises(TaskError, match="PATH=VALUE"):
        tasks.load("msd_pd_critical", ["controller.kd"])


def test_cli_simulate_json_and_plot(tmp_path, capsys):
    png = tmp_path / "step.png"
    rc = cli.main(
        ["simulate", "tasks/msd_pd_critical.toml", "--set", "controller.kd=100", "--json", "--plot", str(png)]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["task"] == "msd_pd_critical"
    m = out["metrics"]
    for key in (
        "rise_time",
        "settling_time",
        "overshoot",
        "undershoot",
        "peak",
        "peak_time",
        "steady_state",
        "steady_state_error",
        "max_abs_error",
        "iae",
        "ise",
        "itae",
        "effort",
        "switches",
        "stable",
        "classification",
    ):
        assert key in m, key
    assert m["classification"] == "underdamped" and m["stable"] is True
    assert png.stat().st_size > 10_000
    assert cli.main(["simulate", "msd_pd_critical"]) == 0
    assert "settling_time" in capsys.readouterr().out


def test_cli_errors_and_tasks_list(capsys):
    assert cli.main(["simulate", "tasks/msd_pd_critical.toml", "--set", "plant.mass=3"]) == 2
    assert "plant.mass" in capsys.readouterr().err
    assert cli.main(["tasks"]) == 0
    listed = capsys.readouterr().out
    for name in CORE_TASKS:
        assert name in listed


def test_console_script_entry_point():
    out = subprocess.run([sys.executable, "-m", "jaxctrl", "tasks"], capture_output=True, text=True, check=True)
    assert "msd_pd_critical" in out.stdout
