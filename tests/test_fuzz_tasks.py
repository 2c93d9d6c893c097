"""The task loader, fuzzed: no input ends in an uncaught exception.

Random TOML-like documents and mutations of every built-in task (a key deleted, a value of
another type, a NaN or an infinity, a negative or zero value, another or a misspelt kind, an
extra key) either build, and then a short rollout runs (analytic plants; MJX tasks are only
built, for speed), or stop with a ``ConfigError`` whose message starts with the file's name.

The default profile is small (a few hundred inputs in well under a minute of the suite); the
``slow`` tests run the same properties with many more examples.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from collections import Counter

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from jaxctrl import registry as R  # noqa: E402
from jaxctrl import tasks  # noqa: E402
from jaxctrl.registry import ConfigError  # noqa: E402

WHERE = "fuzz.toml"
TASKS = sorted(tasks.tasks_dir().glob("*.toml"))
CONFIGS = {p.stem: tasks.read_config(p) for p in TASKS}
MJX = {name for name, c in CONFIGS.items() if c.get("plant", {}).get("kind") == "mjx_arm"}
ANALYTIC = sorted(set(CONFIGS) - MJX)
ROLLOUT_STEPS = 40

COUNTS: Counter = Counter()  # outcomes, reported at the end of the module (pytest -s)

FAST = settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
SLOW = settings(FAST, max_examples=400)


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    total = sum(COUNTS.values())
    print(f"\nfuzzed task inputs: {total} ({dict(sorted(COUNTS.items()))})")


# ------------------------------------------------------------------------------ the property


def check(config, *, rollout=True, label="mutation"):
    """Build ``config``; a ConfigError must name the file; a built task must run a short rollout."""
    try:
        task = tasks.build(config, WHERE, None)
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith(f"{WHERE}: "), msg
        assert "\n" not in msg.strip(), msg
        COUNTS[f"{label}: ConfigError"] += 1
        return
    if not rollout:
        COUNTS[f"{label}: built"] += 1
        return
    n_sub = max(1, round((task.control_period or task.dt) / task.dt))
    steps = max(3, min(task.steps, ROLLOUT_STEPS) // n_sub) * n_sub
    res = dataclasses.replace(task, steps=steps).run()
    assert res.metrics  # it ran (values may be NaN or inf: an unstable loop is not an error)
    COUNTS[f"{label}: built and ran"] += 1


# ------------------------------------------------------------------------------ mutations

KINDS = sorted({k for s in R.SECTIONS for k in R.kinds(s)} | {"pidd", "", "mass_spring", "no.such.module:factory"})

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.booleans(),
    st.text(max_size=6),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)


def _paths(node, prefix=()):
    """Every (path, value) of the config: tables, their keys, list items."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((prefix + (k,), v))
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((prefix + (i,), v))
            out += _paths(v, prefix + (i,))
    return out


def _parent(config, path):
    node = config
    for k in path[:-1]:
        node = node[k]
    return node


def _negate(v):
    if isinstance(v, bool):
        return not v
    if isinstance(v, int | float):
        return -v if v else -1.0
    if isinstance(v, list):
        return [_negate(x) for x in v]
    return v


@st.composite
def mutated(draw, names):
    name = draw(st.sampled_from(names))
    config = copy.deepcopy(CONFIGS[name])
    for _ in range(draw(st.integers(1, 2))):
        paths = _paths(config)
        path, old = draw(st.sampled_from(paths))
        parent = _parent(config, path)
        key = path[-1]
        op = draw(st.sampled_from(["delete", "type", "nan", "negative", "zero", "kind", "extra", "swap_section"]))
        if op == "delete":
            del parent[key]
        elif op == "type":
            parent[key] = draw(values)
        elif op == "nan":
            parent[key] = draw(st.sampled_from([math.nan, math.inf, -math.inf, [math.nan], [1.0, math.inf]]))
        elif op == "negative":
            parent[key] = _negate(old)
        elif op == "zero":
            parent[key] = 0.0 if not isinstance(old, list) else [0.0] * len(old)
        elif op == "kind":
            table = parent if isinstance(parent, dict) else None
            if table is not None:
                table["kind"] = draw(st.sampled_from(KINDS))
        elif op == "extra":
            table = old if isinstance(old, dict) else parent if isinstance(parent, dict) else config
            extra = draw(
                st.sampled_from(["kp", "ki", "m", "tau", "delay", "saturation", "x0", "horizn", "kind"])
                | st.text(max_size=6)
            )
            table[extra] = draw(values)
        elif op == "swap_section":  # a table where a value belongs, or the other way round
            parent[key] = {} if not isinstance(old, dict) else draw(scalars)
    return name, config


@FAST
@given(mutated(ANALYTIC))
def test_mutated_analytic_tasks(case):
    _, config = case
    check(config, rollout=True)


@FAST
@given(mutated(sorted(MJX)))
def test_mutated_mjx_tasks_build_or_fail_cleanly(case):
    _, config = case
    check(config, rollout=False, label="mutation (MJX)")


@FAST
@given(st.sampled_from(ANALYTIC), st.sampled_from(["nan", "inf", "-1", "0", '"x"', "[1, 2, 3]", "{a = 1}", "true"]))
def test_overrides_of_every_numeric_field(name, text):
    """``--set SECTION.FIELD=VALUE`` for a random field of a built-in task and a bad value."""
    config = CONFIGS[name]
    fields = [
        f"{s}.{k}"
        for s, tab in config.items()
        if isinstance(tab, dict) and s in tasks.PARAM_SECTIONS + ("sim",)
        for k in tab
        if k != "kind"
    ]
    if not fields:
        return
    for field in fields[:: max(1, len(fields) // 4)]:
        try:
            cfg = tasks.apply_overrides(config, [f"{field}={text}"], WHERE)
        except ConfigError as exc:
            assert str(exc).startswith(WHERE)
            COUNTS["--set: ConfigError"] += 1
            continue
        check(cfg, rollout=True, label="--set")


# ------------------------------------------------------------------------------ random documents

SECTION_NAMES = st.sampled_from(list(tasks.SECTIONS) + ["plnt", "x"])
documents = st.dictionaries(
    SECTION_NAMES,
    st.one_of(
        st.dictionaries(
            st.sampled_from(["kind", "kp", "m", "dt", "horizon", "value", "x0", "k", "delay"]), values, max_size=5
        ),
        values,
    ),
    max_size=7,
)


@FAST
@given(documents)
def test_random_documents(config):
    check(config, rollout=True, label="random document")


@st.composite
def documents_with_required_sections(draw):
    """Documents that get past the section checks: random kinds and fields in every table."""
    config = {}
    for section in ("plant", "controller", "reference"):
        kind = draw(st.sampled_from(sorted(R.kinds(section)) + ["nope"]))
        table = {"kind": kind}
        if kind in R.kinds(section) and kind != "mjx_arm":
            fields = list(R.kinds(section)[kind].fields()[0])
            for f in draw(st.lists(st.sampled_from(fields), max_size=3)) if fields else []:
                table[f] = draw(scalars | st.lists(scalars, max_size=3))
        elif kind == "mjx_arm":
            table = {"kind": "pendulum"}
        config[section] = table
    config["sim"] = {
        "dt": draw(st.sampled_from([0.001, 0.01, -1.0, 0.0])),
        "horizon": draw(st.sampled_from([0.05, 0.0, 1e-9])),
    }
    return config


@FAST
@given(documents_with_required_sections())
def test_random_kinds_and_fields(config):
    check(config, rollout=True, label="random kinds")


toml_text = st.lists(
    st.one_of(
        st.sampled_from(["[plant]", "[controller]", "[reference]", "[sim]", "[[drift]]", "[plant", "kind = ", "= 1"]),
        st.builds(
            lambda k, v: f"{k} = {v}", st.sampled_from(["kind", "kp", "dt", "horizon", "m"]), st.text(max_size=8)
        ),
        st.text(max_size=20),
    ),
    max_size=12,
).map("\n".join)


@FAST
@given(toml_text)
def test_random_toml_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "doc.toml"
    path.write_bytes(text.encode("utf-8", "replace"))
    try:
        config = tasks.read_config(path)
    except ConfigError as exc:
        assert str(exc).startswith(f"{path}: not valid TOML"), str(exc)
        COUNTS["TOML text: syntax error"] += 1
        return
    try:
        tasks.build(config, str(path), path)
    except ConfigError as exc:
        assert str(exc).startswith(str(path))
        COUNTS["TOML text: ConfigError"] += 1
        return
    COUNTS["TOML text: built"] += 1


def test_builtin_tasks_parse():
    for p in TASKS:
        with open(p, "rb") as fh:
            tomllib.load(fh)


# ------------------------------------------------------------------------------ heavier profile


@pytest.mark.slow
@SLOW
@given(mutated(ANALYTIC))
def test_mutated_analytic_tasks_slow(case):
    check(case[1], rollout=True)


@pytest.mark.slow
@settings(SLOW, max_examples=150)
@given(mutated(sorted(MJX)))
def test_mutated_mjx_tasks_slow(case):
    check(case[1], rollout=False, label="mutation (MJX)")


@pytest.mark.slow
@SLOW
@given(documents_with_required_sections())
def test_random_kinds_and_fields_slow(config):
    check(config, rollout=True, label="random kinds")
