"""Bad inputs at the boundary: task files, ``--set`` overrides and the Python API factories.

Every class of bad input gives one short message naming the file, the dotted key and what was
expected; the CLI exits with 2 and prints no traceback; the API raises ``jc.ConfigError`` (a
``ValueError``) with the same words.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

import jaxctrl as jc
from jaxctrl import cli, tasks

BASE = {
    "plant": {"kind": "mass_spring_damper", "m": 1.0, "b": 10.0, "k": 100.0},
    "controller": {"kind": "pid", "kp": 300.0, "ki": 100.0, "kd": 20.0},
    "reference": {"kind": "step", "value": 1.0},
    "sim": {"dt": 0.001, "horizon": 0.05},
}


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def write_task(tmp_path, name="task.toml", drop=(), replace=None, **sections):
    """A task file: BASE with ``sections`` merged in (``plant={"m": -1.0}``) and the tables of
    ``replace`` put in place of BASE's (``{"plant": {"kind": "fopdt"}}``); returns its path."""
    config = {k: dict(v) for k, v in BASE.items()}
    config.update({k: dict(v) for k, v in (replace or {}).items()})
    for section, fields in sections.items():
        config.setdefault(section, {}).update(fields)
    for section, key in drop:
        config[section].pop(key)
    lines = []
    for section, fields in config.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in fields.items()]
        lines.append("")
    path = tmp_path / name
    path.write_text("\n".join(lines))
    return path


def cli_error(capsys, argv) -> str:
    """Run the CLI, expect exit 2 with one ``error:`` line and no traceback; return the line."""
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err and "Traceback" not in out
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def file_error(capsys, tmp_path, *, drop=(), replace=None, **sections) -> tuple[str, str]:
    path = write_task(tmp_path, drop=drop, replace=replace, **sections)
    return cli_error(capsys, ["simulate", str(path)]), str(path)


def set_error(capsys, tmp_path, *overrides) -> tuple[str, str]:
    path = write_task(tmp_path)
    argv = ["simulate", str(path)]
    for o in overrides:
        argv += ["--set", o]
    return cli_error(capsys, argv), str(path)


# ------------------------------------------------------------------------------ unknown keys


@pytest.mark.parametrize(
    "sections, key, hint",
    [
        ({"sim": {"horizn": 1.0}}, "sim.horizn", "'horizon'"),
        ({"sensor": {"noise_sd": 0.1}}, "sensor.noise_sd", "'noise_std'"),
        ({"actuator": {"saturaton": [-1.0, 1.0]}}, "actuator.saturaton", "'saturation'"),
        ({"controller": {"derivative_filtr": 0.01}}, "controller.derivative_filtr", "'derivative_filter'"),
        ({"plant": {"damping": 1.0}}, "plant.damping", "allowed: m, b, k"),
        ({"controler": {"kp": 1.0}}, "controler", "'controller'"),
    ],
)
def test_unknown_key_file(capsys, tmp_path, sections, key, hint):
    msg, path = file_error(capsys, tmp_path, **sections)
    assert msg.startswith(f"error: {path}: {key}:"), msg
    assert hint in msg


def test_unknown_key_set(capsys, tmp_path):
    msg, path = set_error(capsys, tmp_path, "controller.kpp=2.0")
    assert msg.startswith(f"error: {path}: controller.kpp:") and "'kp'" in msg
    assert "(from --set controller.kpp=2.0)" in msg
    msg, path = set_error(capsys, tmp_path, "controll.kp=2.0")
    assert f"{path}: controll.kp:" in msg and "did you mean 'controller'?" in msg


def test_unknown_key_api():
    with pytest.raises(TypeError):  # Python's own message for an unknown keyword
        jc.plants.mass_spring_damper(mass=1.0)
    with pytest.raises(jc.ConfigError, match=r"pid: anti_windup: expected one of .* \(did you mean 'clamp'\?\)"):
        jc.controllers.pid(kp=1.0, anti_windup="clmp")


def test_did_you_mean_is_one_helper():
    from jaxctrl.registry import did_you_mean

    assert did_you_mean("horizn", ["dt", "horizon"]) == " (did you mean 'horizon'?)"
    assert did_you_mean("zzz", ["dt", "horizon"]) == ""
    assert did_you_mean(3, ["dt"]) == ""


# ------------------------------------------------------------------------------ wrong types


@pytest.mark.parametrize(
    "sections, key, expected",
    [
        ({"controller": {"kp": "fast"}}, "controller.kp", "expected a number or a list of numbers"),
        ({"controller": {"anti_windup": 1.0}}, "controller.anti_windup", "expected one of"),
        ({"controller": {"reset_on_step": 1}}, "controller.reset_on_step", "expected true or false"),
        ({"sim": {"dt": "1ms"}}, "sim.dt", "expected a number"),
        ({"sim": {"metric_samples": 2.5}}, "sim.metric_samples", "expected an integer >= 8"),
        ({"sensor": {"noise_std": 0.1, "seed": 1.5}}, "sensor.seed", "expected an integer"),
        ({"plant": {"m": [1.0, [2.0]]}}, "plant.m", "expected"),
    ],
)
def test_wrong_type_file(capsys, tmp_path, sections, key, expected):
    msg, path = file_error(capsys, tmp_path, **sections)
    assert msg.startswith(f"error: {path}: {key}:"), msg
    assert expected in msg


def test_wrong_type_set(capsys, tmp_path):
    msg, path = set_error(capsys, tmp_path, 'controller.kp="fast"')
    assert msg.startswith(f"error: {path}: controller.kp: expected a number")


def test_wrong_type_api():
    with pytest.raises(jc.ConfigError, match="mass_spring_damper: m: expected a number"):
        jc.plants.mass_spring_damper(m="heavy")


# ------------------------------------------------------------------------------ non-finite numbers


@pytest.mark.parametrize(
    "sections, key",
    [
        ({"controller": {"kp": math.nan}}, "controller.kp"),
        ({"plant": {"m": math.inf}}, "plant.m"),
        ({"reference": {"value": math.nan}}, "reference.value"),
        ({"sim": {"x0": [0.0, math.nan]}}, "sim.x0"),
        ({"sim": {"horizon": math.inf}}, "sim.horizon"),
        ({"actuator": {"delay": math.nan}}, "actuator.delay"),
    ],
)
def test_nonfinite_file(capsys, tmp_path, sections, key):
    msg, path = file_error(capsys, tmp_path, **sections)
    assert msg.startswith(f"error: {path}: {key}: expected "), msg
    assert "finite number" in msg


@pytest.mark.parametrize("override", ["controller.kp=nan", "plant.k=inf", "controller.kd=-nan", "sim.x0=[nan, 0]"])
def test_nonfinite_set(capsys, tmp_path, override):
    msg, path = set_error(capsys, tmp_path, override)
    key = override.split("=")[0]
    assert msg.startswith(f"error: {path}: {key}: expected "), msg
    assert "finite number" in msg
    assert f"(from --set {override})" in msg


def test_infinite_limits_are_allowed(tmp_path):
    path = write_task(tmp_path, controller={"u_max": math.inf, "u_min": -math.inf})
    task = tasks.load(path)
    assert np.isinf(task.params["controller"]["u_max"])


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: jc.plants.mass_spring_damper(m=float("nan")), "mass_spring_damper: m: expected a finite number"),
        (lambda: jc.plants.first_order(a=float("inf")), "first_order: a: expected a finite number"),
        (lambda: jc.controllers.pid(kp=float("nan")), "pid: kp: expected a finite number"),
        (lambda: jc.controllers.pd(kd=float("nan")), "pd: kd: expected a finite number"),
        (lambda: jc.signals.step(value=float("nan")), "step: value: expected a finite number"),
        (lambda: jc.sensors.bias(float("nan")), "bias: bias: expected a finite number"),
        (lambda: jc.plants.state_space([[float("nan")]], [[1.0]], [[1.0]]), "state_space: A: expected a finite"),
    ],
)
def test_nonfinite_api(factory, match):
    with pytest.raises(jc.ConfigError, match=match):
        factory()
    with pytest.raises(ValueError):  # the same error is a ValueError, as before
        factory()


def test_checks_skip_traced_values():
    import jax

    def build(m):  # a factory called under jit with a traced mass
        return jc.plants.mass_spring_damper(m=m).params["m"]

    assert float(jax.jit(build)(2.0)) == 2.0


# ------------------------------------------------------------------------------ physically impossible


IMPOSSIBLE = [
    ({"plant": {"m": -1.0}}, "plant.m", "expected > 0 (a mass)"),
    ({"plant": {"m": 0.0}}, "plant.m", "expected > 0"),
    ({"plant": {"b": -0.5}}, "plant.b", "expected >= 0 (a damping)"),
    ({"replace": {"plant": {"kind": "single_joint", "inertia": 0.0}}}, "plant.inertia", "expected > 0 (an inertia)"),
    ({"replace": {"plant": {"kind": "pendulum", "l": -0.3}}}, "plant.l", "expected > 0 (a link length)"),
    ({"replace": {"plant": {"kind": "fopdt", "tau": 0.0}}}, "plant.tau", "expected > 0 (a time constant, s)"),
    ({"replace": {"plant": {"kind": "fopdt", "delay": -0.1}}}, "plant.delay", "expected >= 0"),
    ({"replace": {"plant": {"kind": "dubins_car", "J": -1.0}}}, "plant.J", "expected > 0 (an inertia"),
    ({"replace": {"controller": {"kind": "bang_bang", "hysteresis": -0.1}}}, "controller.hysteresis", "expected >= 0"),
    ({"actuator": {"delay": -0.01}}, "actuator.delay", "expected >= 0"),
    ({"actuator": {"saturation": [1.0, -1.0]}}, "actuator.saturation", "expected lo < hi"),
    ({"actuator": {"saturation": [1.0, 1.0]}}, "actuator.saturation", "expected lo < hi"),
    ({"sensor": {"noise_std": -0.01}}, "sensor.noise_std", "expected >= 0"),
    ({"controller": {"u_min": 1.0, "u_max": -1.0}}, "controller.u_max", "expected u_min < u_max"),
    ({"controller": {"derivative_filter": -0.01}}, "controller.derivative_filter", "expected >= 0"),
    ({"sim": {"dt": 0.0}}, "sim.dt", "expected a positive number"),
    ({"sim": {"dt": -0.001}}, "sim.dt", "expected a positive number"),
    ({"sim": {"horizon": 0.0005}}, "sim.horizon", "expected at least 2 steps"),
    ({"sim": {"control_period": 0.0015}}, "sim.control_period", "whole multiple"),
]


@pytest.mark.parametrize("sections, key, expected", IMPOSSIBLE, ids=[f"{c[1]}-{i}" for i, c in enumerate(IMPOSSIBLE)])
def test_impossible_file(capsys, tmp_path, sections, key, expected):
    msg, path = file_error(capsys, tmp_path, **sections)
    assert msg.startswith(f"error: {path}: {key}:"), msg
    assert expected in msg, msg


@pytest.mark.parametrize(
    "override, key",
    [("plant.m=-1.0", "plant.m"), ("plant.b=-1", "plant.b"), ("actuator.saturation=[2, 1]", "actuator.saturation")],
)
def test_impossible_set(capsys, tmp_path, override, key):
    msg, path = set_error(capsys, tmp_path, override)
    assert msg.startswith(f"error: {path}: {key}: expected"), msg


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: jc.plants.mass_spring_damper(m=-1.0), r"mass_spring_damper: m: expected > 0 \(a mass\), got -1.0"),
        (lambda: jc.plants.mass_spring_damper(b=-1.0), "mass_spring_damper: b: expected >= 0"),
        (lambda: jc.plants.single_joint(inertia=0.0), "single_joint: inertia: expected > 0"),
        (lambda: jc.plants.pendulum(l=0.0), "pendulum: l: expected > 0"),
        (lambda: jc.plants.fopdt(tau=-1.0), "fopdt: tau: expected > 0"),
        (lambda: jc.plants.fopdt(delay=-0.1, dt=0.01), "fopdt: delay: expected >= 0"),
        (lambda: jc.plants.dubins_car(m=0.0), "dubins_car: m: expected > 0"),
        (lambda: jc.actuators.saturation(1.0, -1.0), "saturation: saturation: expected lo < hi"),
        (lambda: jc.actuators.delay(-0.1, dt=0.01), "delay: delay: expected >= 0"),
        (lambda: jc.actuators.backlash(-0.1), "backlash: backlash: expected >= 0"),
        (lambda: jc.sensors.noise(std=-1.0), "noise: noise_std: expected >= 0"),
        (lambda: jc.controllers.bang_bang(hysteresis=-0.1), "bang_bang: hysteresis: expected >= 0"),
        (lambda: jc.controllers.pid(u_min=1.0, u_max=0.0), "pid: u_max: expected u_min < u_max"),
        (lambda: jc.signals.circle(radius=0.0), "circle: radius: expected > 0"),
    ],
)
def test_impossible_api(factory, match):
    with pytest.raises(jc.ConfigError, match=match):
        factory()


# ------------------------------------------------------------------------------ LTI structure


def test_improper_transfer_function(capsys, tmp_path):
    path = write_task(
        tmp_path, replace={"plant": {"kind": "transfer_function", "num": [1.0, 0.0, 0.0], "den": [1.0, 1.0]}}
    )
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: plant.num: improper: deg num = 2 > deg den = 1"), msg
    msg = cli_error(capsys, ["simulate", str(path), "--set", "plant.den=[0.0, 1.0, 1.0]"])
    assert f"{path}: plant.den: expected a non-zero leading coefficient" in msg
    with pytest.raises(jc.ConfigError, match="transfer_function: num: improper"):
        jc.plants.transfer_function(num=[1.0, 2.0, 3.0], den=[1.0, 1.0])
    # leading zeros do not raise the degree
    assert jc.plants.transfer_function(num=[0.0, 0.0, 1.0], den=[1.0, 1.0]).ny == 1


def test_state_space_shapes(capsys, tmp_path):
    path = tmp_path / "ss.toml"
    path.write_text(
        textwrap.dedent(
            """
            [plant]
            kind = "state_space"
            A = [[0.0, 1.0], [-1.0, -1.0]]
            B = [[0.0], [1.0]]
            C = [[1.0, 0.0, 0.0]]
            [controller]
            kind = "p"
            kp = 1.0
            [reference]
            kind = "step"
            [sim]
            dt = 0.01
            horizon = 0.1
            """
        )
    )
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: plant.C: has shape (1, 3), expected (1, 2)"), msg
    msg = cli_error(capsys, ["simulate", str(path), "--set", "plant.B=[[0.0, 1.0], [1.0]]"])
    assert f"{path}: plant.B: expected a matrix" in msg
    with pytest.raises(jc.ConfigError, match=r"state_space: B: has shape \(1, 1\), expected \(2, 1\)"):
        jc.plants.state_space([[0.0, 1.0], [-1.0, -1.0]], [[1.0]], [[1.0, 0.0]])


# ------------------------------------------------------------------------------ controller vs plant


def test_siso_law_on_multi_output_plant(capsys, tmp_path):
    path = write_task(tmp_path, replace={"plant": {"kind": "unicycle"}})
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: controller.kind: 'pid' is a per-channel (SISO) law"), msg
    assert "2 outputs [y, h] and 1 input" in msg and "'wall_follower'" in msg


def test_siso_law_on_state_space_with_two_outputs(capsys, tmp_path):
    path = tmp_path / "ss2.toml"
    path.write_text(
        textwrap.dedent(
            """
            [plant]
            kind = "state_space"
            A = [[0.0, 1.0], [-1.0, -1.0]]
            B = [[0.0], [1.0]]
            C = [[1.0, 0.0], [0.0, 1.0]]
            [controller]
            kind = "pi"
            kp = 1.0
            [reference]
            kind = "step"
            [sim]
            dt = 0.01
            horizon = 0.1
            """
        )
    )
    msg = cli_error(capsys, ["simulate", str(path)])
    assert f"{path}: controller.kind: 'pi' is a per-channel (SISO) law" in msg
    assert "2 outputs and 1 input" in msg


def test_reference_wider_than_the_plant(capsys, tmp_path):
    msg, path = file_error(capsys, tmp_path, reference={"value": [1.0, 2.0]})
    assert msg.startswith(f"error: {path}: reference: gives 2 channels"), msg


def test_law_for_another_plant(capsys, tmp_path):
    path = write_task(tmp_path, replace={"controller": {"kind": "dubins_tracking"}})
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: controller.kind: 'dubins_tracking' does not fit plant"), msg


# ------------------------------------------------------------------------------ kinds, files, TOML


def test_unknown_kind(capsys, tmp_path):
    msg, path = file_error(capsys, tmp_path, plant={"kind": "mass_spring"})
    assert msg.startswith(f"error: {path}: plant.kind: unknown kind 'mass_spring'"), msg
    assert "did you mean 'mass_spring_damper'?" in msg and "'first_order'" in msg  # the valid ones are listed
    msg, path = set_error(capsys, tmp_path, 'controller.kind="pidd"')
    assert f"{path}: controller.kind: unknown kind 'pidd' (did you mean 'pid'" in msg
    msg, path = file_error(capsys, tmp_path, reference={"kind": "stepp"})
    assert f"{path}: reference.kind: unknown kind 'stepp' (did you mean 'step'" in msg


def test_toml_syntax_error(capsys, tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[plant]\nkind = "first_order"\n[controller\nkind = "p"\n')
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: not valid TOML:") and "line 3" in msg, msg


def test_missing_file(capsys, tmp_path):
    msg = cli_error(capsys, ["simulate", str(tmp_path / "nothere.toml")])
    assert msg.startswith(f"error: {tmp_path / 'nothere.toml'}: no such task file"), msg
    msg = cli_error(capsys, ["simulate", "msd_pd_critcal"])
    assert "did you mean 'msd_pd_critical'?" in msg


def test_missing_section(capsys, tmp_path):
    msg, path = file_error(capsys, tmp_path, drop=[("sim", "dt")])
    assert msg.startswith(f"error: {path}: sim.dt: missing"), msg


def test_invalid_mjcf(capsys, tmp_path):
    pytest.importorskip("mujoco")
    (tmp_path / "bad.xml").write_text(
        '<mujoco><worldbody><body><joint type="hinge"/><geom size="0.1" typo="x"/></body></worldbody></mujoco>'
    )
    path = tmp_path / "arm.toml"
    path.write_text(
        '[plant]\nkind = "mjx_arm"\nmodel = "bad.xml"\n[controller]\nkind = "joint_pid"\n'
        '[reference]\nkind = "constant"\nvalue = 0.5\n[sim]\ndt = 0.001\nhorizon = 0.1\n'
    )
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: plant.model: MuJoCo could not compile {tmp_path / 'bad.xml'}"), msg
    assert "unrecognized attribute: 'typo'" in msg  # MuJoCo's own words
    from jaxctrl.plants import mjx

    with pytest.raises(mjx.MJCFError, match="unrecognized attribute"):
        mjx.load(str(tmp_path / "bad.xml"))


def test_cli_subprocess_no_traceback(tmp_path):
    """The installed entry point, end to end: exit 2, one line on stderr, nothing on stdout."""
    import subprocess
    import sys

    path = write_task(tmp_path, plant={"m": -1.0})
    proc = subprocess.run(
        [sys.executable, "-m", "jaxctrl", "simulate", str(path), "--json"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert f"error: {path}: plant.m: expected > 0 (a mass), got -1.0" in proc.stderr


# ------------------------------------------------------------------------------ arms (item 4 of issue 20)

ARM = {
    "plant": {"kind": "mjx_arm", "model": "arm2"},
    "reference": {"kind": "step", "value": 0.5},
    "sim": {"dt": 0.002, "horizon": 0.06},
}


def _arm(tmp_path, controller, name="arm.toml", **extra):
    pytest.importorskip("mujoco")
    return write_task(tmp_path, name=name, replace={**ARM, "controller": controller, **extra})


def _metrics(path, overrides=()):
    import jax

    task = tasks.load(path, overrides)
    res = jax.jit(lambda p: task.run(p))(task.params)
    return task, {k: np.asarray(v) for k, v in res.metrics.items()}


def _first_command(task):
    """The controller's first command on the task's initial output (no rollout, no MJX step)."""
    from jaxctrl.signals import sample

    plant, ctrl = task.system.plant, task.system.controller
    pp = task.params["plant"]
    y = plant.observe(pp, plant.init(plant.prepare(pp, task.dt)))
    ref = sample(task.reference, task.params["reference"], 0.0)
    cp = task.params["controller"]
    return np.asarray(ctrl.update(cp, ctrl.init(cp, y), ref, y, task.dt)[0]), np.asarray(ref.value)


@pytest.mark.slow
def test_arm_scalar_reference_and_gains_load(tmp_path):
    scalar = tasks.load(_arm(tmp_path, {"kind": "joint_pid", "kp": 60.0, "ki": 0.0, "kd": 6.0}))
    vec = tasks.load(
        _arm(
            tmp_path,
            {"kind": "joint_pid", "kp": [60.0, 60.0], "ki": [0.0, 0.0], "kd": [6.0, 6.0]},
            name="vec.toml",
            reference={"kind": "step", "value": [0.5, 0.5]},
        )
    )
    (u_s, r_s), (u_v, r_v) = _first_command(scalar), _first_command(vec)
    np.testing.assert_array_equal(r_s, [0.5, 0.5])
    np.testing.assert_array_equal(r_v, [0.5, 0.5])
    np.testing.assert_array_equal(u_s, u_v)


@pytest.mark.slow
def test_pid_on_an_arm_loads_as_the_pid_per_joint(tmp_path):
    gains = {"kp": 60.0, "ki": 20.0, "kd": 6.0}
    as_pid = tasks.load(_arm(tmp_path, {"kind": "pid", **gains}))
    as_joint = tasks.load(_arm(tmp_path, {"kind": "joint_pid", "anti_windup": "none", **gains}, name="joint.toml"))
    assert as_pid.system.controller.kind == "joint_pid"
    assert as_pid.params["controller"].keys() == as_joint.params["controller"].keys()
    np.testing.assert_array_equal(_first_command(as_pid)[0], _first_command(as_joint)[0])
    pd = tasks.load(_arm(tmp_path, {"kind": "pd", "kp": 60.0, "kd": 6.0}, name="pd.toml"))
    assert float(pd.params["controller"]["ki"]) == 0.0  # a PD has no integral (joint_pid's default would differ)


@pytest.mark.slow
def test_arm_scalar_reference_and_gains_apply_to_every_joint(tmp_path):
    path = _arm(tmp_path, {"kind": "joint_pid", "kp": 60.0, "ki": 0.0, "kd": 6.0})
    task, scalar = _metrics(path)
    assert np.shape(task.params["reference"]["value"]) == ()  # the one number stays the parameter
    assert scalar["steady_state"].shape == (2,)  # metrics for every joint
    # the same as the reference and gains written per joint
    vec = write_task(
        tmp_path,
        name="vec.toml",
        replace={
            **ARM,
            "reference": {"kind": "step", "value": [0.5, 0.5]},
            "controller": {"kind": "joint_pid", "kp": [60.0, 60.0], "ki": [0.0, 0.0], "kd": [6.0, 6.0]},
        },
    )
    _, per_joint = _metrics(vec)
    for k in ("iae", "steady_state", "max_abs_error"):
        np.testing.assert_array_equal(scalar[k], per_joint[k])
    _, const = _metrics(path, ['reference.kind="constant"'])  # a constant reference too
    assert const["steady_state"].shape == (2,)


@pytest.mark.slow
def test_pid_on_an_arm_is_the_pid_per_joint(tmp_path):
    gains = {"kp": 60.0, "ki": 20.0, "kd": 6.0}
    task, as_pid = _metrics(_arm(tmp_path, {"kind": "pid", **gains}))
    assert task.system.controller.kind == "joint_pid"
    _, as_joint = _metrics(_arm(tmp_path, {"kind": "joint_pid", "anti_windup": "none", **gains}, name="joint.toml"))
    for k in as_pid:
        np.testing.assert_array_equal(as_pid[k], as_joint[k])
    task = tasks.load(_arm(tmp_path, {"kind": "pd", "kp": 60.0, "kd": 6.0}, name="pd.toml"))
    assert float(task.params["controller"]["ki"]) == 0.0  # a PD has no integral (joint_pid's default would differ)


@pytest.mark.parametrize(
    "extra, key",
    [
        ({"derivative_filter": 0.01}, "controller.derivative_filter"),
        ({"form": "standard", "K": 1.0}, "controller.K"),
        ({"feedforward": "reference_rate"}, "controller.feedforward"),
    ],
)
def test_pid_on_an_arm_refuses_what_joint_pid_lacks(capsys, tmp_path, extra, key):
    path = _arm(tmp_path, {"kind": "pid", "kp": 60.0, **extra})
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: {key}: on an mjx_arm plant, kind = 'pid' is the PID per joint"), msg


def test_siso_law_on_an_arm_names_its_outputs(capsys, tmp_path):
    path = _arm(tmp_path, {"kind": "bang_bang", "u_on": 1.0})
    msg = cli_error(capsys, ["simulate", str(path)])
    assert msg.startswith(f"error: {path}: controller.kind: 'bang_bang' is a per-channel (SISO) law"), msg
    assert "(model 'arm2') has 4 outputs (qpos[2], qvel[2]) and 2 inputs" in msg and "'joint_pid'" in msg


def test_arm_reference_of_the_wrong_size(capsys, tmp_path):
    path = _arm(tmp_path, {"kind": "joint_pid"})
    msg = cli_error(capsys, ["simulate", str(path), "--set", "reference.value=[0.1, 0.2, 0.3]"])
    assert msg.startswith(f"error: {path}: reference: expected 2 values (one per joint"), msg


@pytest.mark.slow
def test_arm_api_scalar_reference():
    """The Python API: joint_pid takes a one-channel reference for every joint."""
    pytest.importorskip("mujoco")
    from jaxctrl.plants import mjx

    plant = mjx.mjx_arm("arm2")
    from jaxctrl.controllers import model_based

    ctrl = model_based.joint_pid(plant, kp=60.0, ki=0.0, kd=6.0)
    assert ctrl.update.reference_channels == 2
    ref = jc.signals.broadcast(jc.signals.step(0.5), 2)  # or step(0.5) itself: joint_pid broadcasts it
    system = jc.closed_loop(plant, ctrl)
    res = jc.rollout(system, jc.default_params(system, ref), ref, steps=20, dt=0.002)
    assert res.metrics["steady_state"].shape == (2,)


def test_arm_api_errors():
    pytest.importorskip("mujoco")
    from jaxctrl.controllers import model_based
    from jaxctrl.plants import mjx

    with pytest.raises(jc.ConfigError, match=r"mjx_arm: link_mass: expected > 0 \(a mass, kg\)"):
        mjx.mjx_arm("arm2", link_mass=0.0)
    plant = mjx.mjx_arm("arm2")
    with pytest.raises(jc.ConfigError, match="joint_pid: kp: expected a finite number"):
        model_based.joint_pid(plant, kp=float("nan"))
    with pytest.raises(jc.ConfigError, match="osc: vmax: expected > 0"):
        model_based.osc(plant, vmax=0.0)
