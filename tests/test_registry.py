"""Kinds from the registry: users' plants, controllers, elements and signals in task files."""

import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import userblocks  # tests/userblocks.py: tests/ is on sys.path (rootdir conftest, no __init__.py)

import jaxctrl as jc
from jaxctrl import registry, tasks
from jaxctrl.tasks import TaskError

ROOT = Path(__file__).resolve().parents[1]

SIM = {"dt": 0.01, "horizon": 2.0}


def config(plant, controller, **extra):
    return {"plant": plant, "controller": controller, "reference": {"kind": "step", "value": 1.0}, "sim": SIM, **extra}


@pytest.fixture
def registered():
    """Register the user blocks under plain names; unregister them afterwards."""
    jc.register_plant("tank", userblocks.tank)
    jc.register_controller("proportional", userblocks.proportional)
    jc.register_element("gearbox", userblocks.gearbox)
    jc.register_reference("double_step", lambda value=1.0: jc.signals.step(2.0 * value))
    yield
    for section, kind in [("plant", "tank"), ("controller", "proportional"), ("element", "gearbox")]:
        registry.unregister(section, kind)
    registry.unregister("reference", "double_step")


def write(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_registered_plant_and_controller_build_and_get_their_context(registered):
    sim = {"dt": 0.01, "horizon": 2.0, "control_period": 0.02, "integrator": "euler"}
    cfg = config({"kind": "tank", "area": 2.0, "outflow": 1.0}, {"kind": "proportional", "gain": 3.0}, sim=sim)
    userblocks.CALLS.clear()
    task = tasks.build(cfg)
    assert userblocks.CALLS == [
        {"factory": "tank", "dt": 0.01, "integrator": "euler"},
        {"factory": "proportional", "plant": "tank", "control_period": 0.02},
    ]
    assert task.system.plant.kind == "tank" and task.system.controller.kind == "proportional"
    # The same loop built by hand: a first-order plant under P control.
    plant = jc.plants.first_order(a=-0.5, b=0.5, integrator="euler")
    system = jc.closed_loop(plant, jc.controllers.p(kp=3.0))
    ref = jc.signals.step(1.0)
    params = jc.default_params(system, ref)
    want = jc.rollout(system, params, ref, task.steps, 0.01, control_period=0.02, record="trajectory")
    got = task.run(record="trajectory")
    np.testing.assert_allclose(np.asarray(got.trajectory.y), np.asarray(want.trajectory.y), rtol=1e-6)
    # The user's fields are dotted paths like any gain.
    params = task.set(task.params, "controller.gain", 1.0)
    assert float(task.get(params, "controller.gain")) == 1.0


def test_registered_element_and_reference(registered):
    cfg = config(
        {"kind": "first_order"},
        {"kind": "p", "kp": 1.0},
        actuator={"saturation": [-5.0, 5.0], "elements": [{"kind": "gearbox", "ratio": 3.0}]},
    )
    cfg["reference"] = {"kind": "double_step", "value": 0.5}
    task = tasks.build(cfg)
    assert task.system.actuator.kind == "actuator"
    assert set(task.params["actuator"]) == {"saturation", "ratio"}
    np.testing.assert_allclose(np.asarray(task.params["reference"]["value"]), 1.0)
    # Saturation first (the built-in chain), then the gearbox: u = 3 clip(e, -5, 5).
    traj = task.run(record="trajectory").trajectory
    e0 = 1.0 - float(np.asarray(traj.y)[0, 0])
    np.testing.assert_allclose(float(np.asarray(traj.u)[0, 0]), 3.0 * e0, rtol=1e-6)


def test_module_factory_named_in_a_task_file(tmp_path):
    p = write(
        tmp_path,
        """
[plant]
kind = "userblocks:tank"
area = 2.0
[controller]
kind = "userblocks:proportional"
gain = 3.0
[reference]
kind = "step"
value = 1.0
[[sensor.elements]]
kind = "userblocks:gearbox"
ratio = 1.0
[sim]
dt = 0.01
horizon = 2.0
""",
    )
    task = tasks.load(p)
    assert task.system.plant.kind == "tank"
    assert float(task.params["sensor"]["ratio"]) == 1.0 and float(task.params["plant"]["b"]) == 0.5
    assert bool(task.run().metrics["stable"])
    # --set reaches the user's fields like a built-in's.
    assert float(tasks.load(p, ["controller.gain=5"]).params["controller"]["gain"]) == 5.0


def test_module_next_to_the_task_file_is_importable(tmp_path):
    (tmp_path / "blocks_beside_the_task.py").write_text(
        "import jaxctrl as jc\n\ndef plant(a=-2.0):\n    return jc.plants.first_order(a=a)\n"
    )
    p = write(tmp_path, (ROOT / "tasks" / "msd_pd_critical.toml").read_text())
    text = p.read_text().replace('kind = "mass_spring_damper"\nm = 1.0\nb = 10.0\nk = 10000.0', "")
    p.write_text(text.replace("[plant]", '[plant]\nkind = "blocks_beside_the_task:plant"\na = -3.0', 1))
    before = list(sys.path)
    task = tasks.load(p)
    assert float(task.params["plant"]["a"]) == -3.0
    assert sys.path == before


@pytest.mark.parametrize(
    "plant, key, expect",
    [
        ({"kind": "userblocks:tank", "volume": 1.0}, "plant.volume", "plant kind 'userblocks:tank' has no field"),
        ({"kind": "userblocks:tank", "area": "big"}, "plant.area", "expected a number or a list of numbers"),
        ({"kind": "no_such_blocks_mod:tank"}, "plant.kind", "cannot import module 'no_such_blocks_mod'"),
        ({"kind": "userblocks:nope"}, "plant.kind", "module 'userblocks' has no attribute 'nope'"),
        ({"kind": "userblocks:NOT_CALLABLE"}, "plant.kind", "is not callable"),
        ({"kind": "userblocks:"}, "plant.kind", "expected 'package.module:factory'"),
        ({"kind": "userblocks:gearbox"}, "plant.kind", "returned a Element, expected a jaxctrl Plant"),
        ({"kind": "userblocks:typed", "mode": "c"}, "plant.mode", "expected one of ('a', 'b', 'bad')"),
        ({"kind": "userblocks:typed", "level": "x"}, "plant.level", "expected a number"),
        ({"kind": "userblocks:typed", "mode": "bad"}, "plant.mode", "'bad' is not allowed here"),
        ({"kind": "userblocks:typed", "where": "x"}, "plant.where", "has no field 'where'; allowed: mode, level"),
    ],
)
def test_errors_name_the_file_and_key(tmp_path, plant, key, expect):
    lines = "\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in plant.items())
    p = write(tmp_path, f"[plant]\n{lines}\n" + '[controller]\nkind = "p"\n[reference]\nkind = "step"\n')
    p.write_text(p.read_text() + "[sim]\ndt = 0.01\nhorizon = 1.0\n")
    with pytest.raises(TaskError) as err:
        tasks.load(p)
    msg = str(err.value)
    assert msg.startswith(f"{p}: {key}: ") and expect in msg, msg


def test_unknown_field_lists_the_allowed_ones():
    with pytest.raises(TaskError) as err:
        tasks.build(config({"kind": "userblocks:tank", "volume": 1.0}, {"kind": "p"}), "t.toml")
    assert str(err.value) == (
        "t.toml: plant.volume: plant kind 'userblocks:tank' has no field 'volume'; allowed: area, outflow"
    )


def test_missing_module_error_carries_the_import_error():
    with pytest.raises(TaskError, match=r"ModuleNotFoundError: No module named 'no_such_blocks_mod'") as err:
        tasks.build(config({"kind": "first_order"}, {"kind": "no_such_blocks_mod.sub:law"}), "t.toml")
    assert str(err.value).startswith("t.toml: controller.kind: cannot import module 'no_such_blocks_mod.sub'")


def test_element_errors():
    act = {"elements": [{"kind": "userblocks:gearbox", "ratio": 2.0}, {"kind": "nope"}]}
    with pytest.raises(TaskError, match=r"t.toml: actuator.elements\[1\].kind: unknown kind 'nope'"):
        tasks.build(config({"kind": "first_order"}, {"kind": "p"}, actuator=act), "t.toml")
    act = {"elements": [{"kind": "userblocks:gearbox", "gain": 2.0}]}
    with pytest.raises(TaskError, match=r"actuator.elements\[0\].gain: element kind 'userblocks:gearbox' has no"):
        tasks.build(config({"kind": "first_order"}, {"kind": "p"}, actuator=act), "t.toml")
    with pytest.raises(TaskError, match=r"sensor.elements: expected an array of tables"):
        tasks.build(config({"kind": "first_order"}, {"kind": "p"}, sensor={"elements": 3}), "t.toml")
    act = {"elements": [{"kind": "userblocks:gearbox"}, {"kind": "userblocks:gearbox"}]}
    with pytest.raises(TaskError, match=r"\[actuator\]: series: elements share param keys \['ratio'\]"):
        tasks.build(config({"kind": "first_order"}, {"kind": "p"}, actuator=act), "t.toml")


def test_registered_kinds_appear_in_the_schema(registered):
    sch = tasks.schema()
    assert sch["plant"]["tank"] == ("area", "outflow")
    assert sch["controller"]["proportional"] == ("gain",)
    assert sch["element"]["gearbox"] == ("ratio",)
    assert sch["reference"]["double_step"] == ("value",)
    assert "elements" in sch["actuator"] and "elements" in sch["sensor"]
    # Built-in kinds, the lazily imported MJX ones included.
    assert "payload_mass" in sch["plant"]["mjx_arm"] and "kp" in sch["controller"]["computed_torque"]
    assert sch["plant"]["state_space"] == ("A", "B", "C", "D", "delay", "discrete", "max_delay")
    registry.unregister("plant", "tank")
    assert "tank" not in tasks.schema()["plant"]


def test_register_checks():
    def law(k=1.0):
        return jc.controllers.p(kp=k)

    jc.register_controller("law_for_test", law)
    try:
        jc.register_controller("law_for_test", law)  # the same factory again: fine
        with pytest.raises(ValueError, match="already registered"):
            jc.register_controller("law_for_test", userblocks.proportional)
        jc.register_controller("law_for_test", userblocks.proportional, replace=True)
        assert registry.kinds("controller")["law_for_test"].factory is userblocks.proportional
    finally:
        registry.unregister("controller", "law_for_test")
    with pytest.raises(ValueError, match="already registered"):
        jc.register_plant("pendulum", userblocks.tank)
    with pytest.raises(ValueError, match="without ':'"):
        jc.register_plant("a:b", userblocks.tank)
    with pytest.raises(ValueError, match="expected a description"):
        jc.register_plant("bad_schema", userblocks.tank, {"area": 3})
    with pytest.raises(ValueError, match="context name"):
        jc.register_plant("bad_schema", userblocks.tank, {"dt": "the step"})
    assert "bad_schema" not in registry.kinds("plant")


def test_signature_schema_types_and_kwargs():
    def plant(a=-1.0, mode="x", flag=False, *, where, **rest):
        assert where == "t.toml"
        return jc.plants.first_order(a=a)

    jc.register_plant("sig_for_test", plant)
    try:
        fields, open_ = registry.kinds("plant")["sig_for_test"].fields()
        assert {k: f.type for k, f in fields.items()} == {"a": float, "mode": str, "flag": bool} and open_
        tasks.build(config({"kind": "sig_for_test", "a": -2.0, "extra": [1, 2]}, {"kind": "p"}), "t.toml")
        with pytest.raises(TaskError, match="plant.flag: expected true or false"):
            tasks.build(config({"kind": "sig_for_test", "flag": 1}, {"kind": "p"}), "t.toml")
        with pytest.raises(TaskError, match="plant.where: plant kind 'sig_for_test' has no field 'where'"):
            tasks.build(config({"kind": "sig_for_test", "where": "x"}, {"kind": "p"}), "t.toml")
    finally:
        registry.unregister("plant", "sig_for_test")


def test_factory_value_errors_name_the_section():
    def law(k=1.0):
        raise ValueError(f"k must be small, got {k}")

    jc.register_controller("failing_for_test", law)
    try:
        with pytest.raises(TaskError, match=r"^t.toml: \[controller\]: k must be small, got 2.0$"):
            tasks.build(config({"kind": "first_order"}, {"kind": "failing_for_test", "k": 2.0}), "t.toml")
    finally:
        registry.unregister("controller", "failing_for_test")


def test_task_error_is_the_registry_error():
    assert TaskError is registry.ConfigError is jc.ConfigError
    assert issubclass(TaskError, ValueError)


def test_lower_layers_do_not_import_the_task_layer():
    for rel in ("jaxctrl/plants/mjx.py", "jaxctrl/controllers/model_based.py"):
        assert "jaxctrl.tasks" not in (ROOT / rel).read_text(), rel
    # The registry is the bottom layer: it imports nothing of jaxctrl.
    lines = (ROOT / "jaxctrl" / "registry.py").read_text().splitlines()
    assert not [ln for ln in lines if ln.startswith(("from jaxctrl", "import jaxctrl"))]


def test_import_and_schema_do_not_import_mujoco():
    code = (
        "import sys, jaxctrl, jaxctrl.tasks as t\n"
        "assert 'mujoco' not in sys.modules and 'jaxctrl.plants.mjx' not in sys.modules\n"
        "t.schema()\n"
        "assert 'mujoco' not in sys.modules, 'schema() imported mujoco'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_docs_list_every_builtin_kind():
    doc = (ROOT / "docs" / "schema.md").read_text()
    assert tasks.kinds_markdown() in doc, f"docs/schema.md is out of date: regenerate it, {tasks.SCHEMA_COMMAND}"
    assert "(schema.md)" in (ROOT / "docs" / "tasks.md").read_text()


def test_element_context_dt_is_the_sensor_period():
    seen = {}

    def probe(*, dt, plant):
        seen.setdefault("dt", []).append(dt)
        return jc.elements.identity()

    jc.register_element("probe_for_test", probe)
    try:
        sim = {"dt": 0.01, "horizon": 1.0, "control_period": 0.05}
        cfg = config({"kind": "first_order"}, {"kind": "p"}, sim=sim)
        cfg["actuator"] = {"elements": [{"kind": "probe_for_test"}]}
        cfg["sensor"] = {"elements": [{"kind": "probe_for_test"}]}
        tasks.build(cfg)
        assert seen["dt"] == [0.01, 0.05]
    finally:
        registry.unregister("element", "probe_for_test")


def test_builtin_behaviour_through_the_registry():
    # A PID's anti-windup limits still default to the actuator's saturation; noise's period to dt.
    cfg = config(
        {"kind": "first_order"},
        {"kind": "pi", "kp": 1.0, "ki": 1.0, "anti_windup": "clamp"},
        actuator={"saturation": [-0.5, 0.5]},
        disturbance={"kind": "noise", "std": 0.1},
    )
    task = tasks.build(cfg)
    assert float(task.params["controller"]["u_max"]) == 0.5
    assert float(task.params["disturbance"]["period"]) == pytest.approx(0.01)
    assert jnp.result_type(task.params["disturbance"]["seed"]) == jnp.int32
