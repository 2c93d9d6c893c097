"""docs/schema.md is the reference generated from the code's schemas, and it lists every key the
loader accepts: an unknown key's error names the allowed keys, and they are the reference's."""

import re
from pathlib import Path

import pytest

from jaxctrl import registry as R
from jaxctrl import tasks
from jaxctrl.registry import ConfigError

ROOT = Path(__file__).resolve().parent.parent
BASE = {
    "plant": {"kind": "first_order"},
    "controller": {"kind": "p", "kp": 1.0},
    "reference": {"kind": "step"},
    "sim": {"dt": 0.01, "horizon": 0.1},
}


def test_schema_md_is_generated_from_the_code():
    doc = (ROOT / "docs" / "schema.md").read_text()
    assert doc == tasks.schema_markdown(), (
        f"docs/schema.md is out of date with the schemas in the code; regenerate it: {tasks.SCHEMA_COMMAND}"
    )


def _keys(title):
    entry = next(e for e in tasks.reference() if e.get("title") == title)
    return [r.key for r in entry["rows"]]


def _allowed(config, where="t.toml"):
    """The allowed keys an unknown key's error lists."""
    with pytest.raises(ConfigError) as info:
        tasks.build(config, where)
    msg = str(info.value)
    m = re.search(r"allowed: (.*)$", msg) or re.search(r"expected one of \((.*)\)$", msg)
    assert m, msg
    return [k.strip().strip("'") for k in m.group(1).split(",") if k.strip()]


def _with(section, table):
    return {**BASE, section: table}


def test_every_key_the_loader_accepts_is_in_the_reference():
    # Top-level sections: the error lists SECTIONS; the reference lists them and name, description.
    assert _allowed({**BASE, "simm": {}}) == list(tasks.SECTIONS)
    assert set(_keys("Top-level keys")) == set(tasks.SECTIONS)
    assert _allowed(_with("sim", {**BASE["sim"], "dtt": 1.0})) == _keys("[sim]")
    assert _allowed(_with("actuator", {"saturationn": 1.0})) == [k for k in _keys("[actuator]") if k != "elements"]
    assert _allowed(_with("sensor", {"noise_sd": 1.0})) == [k for k in _keys("[sensor]") if k != "elements"]
    assert _allowed(_with("drift", {"path": "plant.a", "rat": 1.0})) == _keys("[drift] or [[drift]]")
    # Every registered kind: the registry's error for an unknown field lists the reference's rows.
    kinds = {(e["section"], e["kind"]): [r.key for r in e["rows"]] for e in tasks.reference() if "kind" in e}
    for section in ("plant", "controller", "reference", "disturbance"):
        for name, kind in R.kinds(section).items():
            if not kind.builtin:
                continue
            fields, open_ = kind.fields()
            assert list(fields) == kinds[(section, name)], (section, name)
            if open_:
                continue
            with pytest.raises(ConfigError, match=r"allowed: (.*)$") as info:
                kind.build({"no_such_field": 1.0}, {"where": "t.toml"}, where="t.toml")
            listed = info.value.args[0].rsplit("allowed: ", 1)[1]
            assert [k for k in listed.split(", ") if k] == kinds[(section, name)], (section, name)


def test_sweep_tune_and_expect_errors_list_the_reference_keys():
    from jaxctrl.commands import tune as T
    from jaxctrl.sweeps import _spec as S

    task = tasks.build(dict(BASE), "t.toml")

    def listed(parse, table):
        with pytest.raises(ConfigError, match=r"allowed: ") as info:
            parse(task, table)
        return info.value.args[0].rsplit("allowed: ", 1)[1].split(", ")

    axis = {"path": "controller.kp", "lin": [1.0, 2.0], "n": 2}
    assert listed(S.parse, {"axes": [axis], "bogus": 1}) == _keys("[sweep]")
    assert listed(S.parse, {"axes": [{**axis, "bogus": 1}]}) == _keys("[[sweep.axes]]")
    assert listed(T.parse, {"params": ["controller.kp"], "bogus": 1}) == _keys("[tune]")
    scenario = {"path": "plant.a", "values": [-1.0], "bogus": 1}
    assert listed(T.parse, {"params": ["controller.kp"], "scenarios": [scenario]}) == _keys("[[tune.scenarios]]")
    if "expect" in tasks.SECTIONS:  # the [expect] claims: the claim keys and each entry's fields
        assert _allowed(_with("expect", {"no_such_claim": True})) == _keys("[expect]")
        assert _allowed(_with("expect", {"overshoot": {"valu": 1.0}})) == _keys("[expect] entries")


def test_the_schema_command_prints_the_reference(capsys):
    import json

    from jaxctrl import cli

    assert cli.main(["schema"]) == 0
    assert capsys.readouterr().out == tasks.schema_markdown()
    assert cli.main(["schema", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)["reference"]
    sim = next(e for e in data if e.get("title") == "[sim]")
    assert sim["rows"][0] == {
        "key": "dt",
        "type": "number",
        "unit": "s",
        "default": "required",
        "allowed": "> 0",
        "meaning": tasks.SIM_FIELDS["dt"].doc,
    }


def test_sweep_and_tune_keys_are_the_parsers():
    from jaxctrl.commands import tune as T
    from jaxctrl.sweeps import _spec as S
    from jaxctrl.tuning.loss import TERMS

    assert _keys("[sweep]") == list(S.SWEEP_KEYS) and set(tasks.SWEEP_FIELDS) == set(S.SWEEP_KEYS)
    assert _keys("[[sweep.axes]]") == list(S.AXIS_KEYS) and set(tasks.SWEEP_AXIS_FIELDS) == set(S.AXIS_KEYS)
    assert _keys("[tune]") == list(T.TUNE_KEYS) and set(tasks.TUNE_FIELDS) == set(T.TUNE_KEYS)
    assert _keys("[[tune.scenarios]]") == list(T.SCENARIO_KEYS)
    assert _keys("[tune.loss]") == [*TERMS, "SECTION.FIELD"] and set(tasks.LOSS_TERMS) == {*TERMS, "SECTION.FIELD"}
    # The stated defaults are the parsers' own.
    spec = {f.name: f.default for f in T.TuneSpec.__dataclass_fields__.values()}
    for key in (
        "steps",
        "optimizer",
        "learning_rate",
        "starts",
        "init",
        "seed",
        "reduce",
        "alpha",
        "temperature",
        "penalty",
        "smooth_width",
        "clip",
        "normalize",
        "mode",
        "x64",
    ):
        assert tasks.TUNE_FIELDS[key].default == tasks._literal(spec[key]), key
    sweep = {f.name: f.default for f in S.SweepSpec.__dataclass_fields__.values()}
    for key in ("method", "seed", "metric"):
        assert tasks.SWEEP_FIELDS[key].default == tasks._literal(sweep[key]), key


def test_every_builtin_field_is_described():
    missing = [
        f"{e['section']} {e['kind']}: {r.key}"
        for e in tasks.reference()
        if "kind" in e
        for r in e["rows"]
        if not r.meaning
    ]
    missing += [f"{e['title']}: {r.key}" for e in tasks.reference() if "title" in e for r in e["rows"] if not r.meaning]
    assert not missing, (
        "fields without a description (give their registration a jaxctrl.registry.Field(type, doc, unit, ...)): "
        + "; ".join(missing)
    )


def test_defaults_come_from_the_signatures():
    rows = {r.key: r for r in next(e for e in tasks.reference() if e.get("kind") == "mass_spring_damper")["rows"]}
    assert (rows["m"].default, rows["m"].unit, rows["m"].allowed) == ("1.0", "kg", "> 0")
    rows = {r.key: r for r in next(e for e in tasks.reference() if e.get("kind") == "pid")["rows"]}
    assert rows["kp"].default == "0.0" and rows["u_max"].default.endswith("inf")  # pid()'s, through forwards
    assert rows["anti_windup"].allowed == '"none" | "clamp" | "back_calculation"'
    rows = {r.key: r for r in next(e for e in tasks.reference() if e.get("kind") == "joint_pid")["rows"]}
    assert rows["kp"].default == "100.0" and rows["anti_windup"].default == '"clamp"'
    rows = {r.key: r for r in next(e for e in tasks.reference() if e.get("kind") == "quintic")["rows"]}
    assert rows["waypoints"].default == "required"


def test_a_registered_kind_joins_the_reference():
    def law(gain=2.0, mode="a"):
        """A user's law."""
        from jaxctrl.controllers import p

        return p(kp=gain)

    R.register_controller("law_for_schema_test", law, {"gain": R.Field(float, "its gain", "1/s", allowed="> 0")})
    try:
        md = tasks.schema_markdown(builtin_only=False)
        assert "### controller `law_for_schema_test`" in md
        assert "| `gain` | number or list | 1/s | 2.0 | > 0 | its gain |" in md
        assert "law_for_schema_test" not in tasks.schema_markdown()
    finally:
        R.unregister("controller", "law_for_schema_test")


@pytest.mark.slow  # one rollout with its exact metric record: a compile of several seconds on a CPU
def test_conventions_time_and_metric_formulas():
    """docs/conventions.md, "Time" and "Metrics": the first update sees y(0) at t = 0, the command
    is held over the controller period, and the metrics are the stated sums and windows."""
    import numpy as np

    cfg = {
        "plant": {"kind": "mass_spring_damper", "m": 1.0, "b": 0.6, "k": 1.0},
        "controller": {"kind": "pi", "kp": 2.0, "ki": 0.5},
        "reference": {"kind": "step", "value": 1.0},
        "sim": {"dt": 0.01, "horizon": 6.0, "control_period": 0.05, "x0": [0.25, 0.0]},
    }
    res = tasks.build(cfg).run(record="both")
    tr, m = res.trajectory, {k: np.asarray(v) for k, v in res.metrics.items()}
    t, y, r, u, uc = (np.asarray(a, float) for a in (tr.t, tr.y[:, 0], tr.r[:, 0], tr.u[:, 0], tr.u_cmd[:, 0]))
    dt, n = 0.01, len(t)
    np.testing.assert_allclose(t, np.arange(n) * dt, rtol=1e-6)
    assert uc[0] == pytest.approx(2.0 * (1.0 - 0.25)) and np.all(uc[:5] == uc[0]) and uc[5] != uc[4]
    e = r - y
    close = {"rtol": 1e-4, "atol": 1e-6}  # float32 sums in another order
    np.testing.assert_allclose(m["iae"], np.sum(np.abs(e)) * dt, **close)
    np.testing.assert_allclose(m["ise"], np.sum(e**2) * dt, **close)
    np.testing.assert_allclose(m["itae"], np.sum(t * np.abs(e)) * dt, **close)
    np.testing.assert_allclose(m["effort"], np.sum(u**2) * dt, **close)
    nf = max(1, round(0.05 * n))
    yf, d = y[n - nf :].mean(), y[n - nf :].mean() - y[0]
    np.testing.assert_allclose(m["steady_state"][0], yf, **close)
    np.testing.assert_allclose(m["steady_state_error"][0], e[n - nf :].mean(), rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(m["overshoot"][0], 100 * max((y - y[0]).max() - abs(d), 0) / abs(d), rtol=1e-4)
    t10, t90 = t[np.argmax(y - y[0] >= 0.1 * d)], t[np.argmax(y - y[0] >= 0.9 * d)]
    np.testing.assert_allclose(m["rise_time"][0], t90 - t10, atol=1e-6)
    last = np.nonzero(np.abs(y - yf) >= 0.02 * abs(d))[0].max()
    np.testing.assert_allclose(m["settling_time"][0], t[last + 1] if last < n - 1 else np.inf, atol=1e-6)
    np.testing.assert_allclose(m["max_abs_error"][0], np.abs(e).max(), **close)
    assert int(m["switches"]) == int(np.sum(np.sign(u[1:]) != np.sign(u[:-1])))
