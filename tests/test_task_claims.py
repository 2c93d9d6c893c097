"""Every built-in task shows what it says: the claims of its description, read and checked.

A task states the result it exists to show in an ``[expect]`` table (docs/tasks.md, "Claims"):
``overshoot = {value = 0.0, tol = 0.05, text = "no overshoot"}``. Two checks:

(a) the prose cannot drift from the checked numbers. Every number of the description is either
    inside the ``text`` of an ``[expect]`` entry (the text is in the description or a comment of
    the file, and the number it ends with lies within the entry's range), or a value of the file
    (``kp = 3e4`` must equal ``controller.kp``; a bare number must be a value, a list length or a
    number of the file's comments, in its unit: ms, %, Hz). A number beside a result word
    (overshoot, offset, switches, error, settles, effort, rms, ...) must be a claim or a setting,
    never only a comment's number; and result words ("no overshoot", "unstable", "chatters",
    "offset", "critically damped", ...) need an ``[expect]`` entry of that metric. Sweep and tune
    tasks describe their maps and tuning runs (tests/test_sweep_tasks.py, tests/test_tune.py):
    only their numbers are read.
(b) every task with an ``[expect]`` table is simulated (float32, the default) and held to its
    claims: in the default suite the README's first task and the groups of tasks that share one
    compiled rollout; every other analytic task and the MJX arms under ``-m slow``.
"""

from __future__ import annotations

import copy
import math
import re

import jax
import numpy as np
import pytest

from jaxctrl import tasks
from jaxctrl.metrics import CLASSES

FILES = sorted(tasks.tasks_dir().glob("*.toml"))
NAMES = [p.stem for p in FILES]
CONFIGS = {p.stem: tasks.read_config(p) for p in FILES}
COMMENTS = {p.stem: "\n".join(ln.split("#", 1)[1] for ln in p.read_text().splitlines() if "#" in ln) for p in FILES}
MJX = {n for n, c in CONFIGS.items() if c["plant"]["kind"] == "mjx_arm"}
ANALYTIC = [n for n in NAMES if n not in MJX]
WITH_CLAIMS = [n for n in NAMES if "expect" in CONFIGS[n]]

NUMBER = re.compile(r"(?<![\w.^])(\d+(?:\.\d+)?(?:e[-+]?\d+)?)(x?)(?![\w.]*\w)")
# `name = number`, the number ending the expression (not `Kd = 2 sqrt(k + Kp)`).
ASSIGNED = re.compile(r"\b([A-Za-z_]\w*)\s*=\s*(\d+(?:\.\d+)?(?:e[-+]?\d+)?)(?!\s*(?:[*/+^(]|sqrt|pi|-\s*\w))")
ALIASES = {"tf": "derivative_filter", "lr": "learning_rate"}
UNIT = re.compile(r"\s*(ms|%|Hz|x)\b|\s*(%)")
# Words that state a result: a number beside one must be a claim (or a setting of the file).
RESULT_WORDS = ("overshoot", "switch", "offset", "error", "settl", "effort", "rms", "jitter", "ripple", "stops")
# Result words of the prose and the [expect] keys, one of which must back each.
QUALITATIVE = {
    "overshoot": {"overshoot"},
    "unstable": {"stable"},
    "offset": {"steady_state_error", "steady_state"},
    "steady-state error": {"steady_state_error", "steady_state"},
    "zero error": {"steady_state_error", "max_abs_error"},
    "chatter": {"switches"},
    "switches": {"switches"},
    "oscillat": {"classification", "damping_ratio"},
    "limit cycle": {"classification", "switches"},
    "critically damped": {"classification", "damping_ratio"},
    "underdamped": {"classification", "damping_ratio"},
    "settle": {"settling_time", "classification"},
    "effort": {"effort", "peak_control", "control_final", "control_std_final"},
    "finite time": {"output"},
    "kick": {"peak_control"},
    "ripple": {"control_std_final", "switches"},
}


def _leaves(params) -> list[float]:
    return [abs(float(v)) for leaf in jax.tree.leaves(params) for v in np.ravel(np.asarray(leaf, float))]


_PARAMS: dict = {}


def params_of(name) -> list[float]:
    """The built params of an analytic task: defaults the file does not write (a predictor's lag)."""
    if name not in _PARAMS:
        _PARAMS[name] = _leaves(tasks.load(name).params) if name in ANALYTIC else []
    return _PARAMS[name]


def numbers_of(config) -> list[float]:
    """Every number of a parsed task (values, and the lengths of its lists)."""
    out = []
    if isinstance(config, bool):
        return out
    if isinstance(config, int | float):
        return [abs(float(config))]
    if isinstance(config, dict):
        for k, v in config.items():
            if k != "expect":
                out += numbers_of(v)
    elif isinstance(config, list):
        out.append(float(len(config)))
        for v in config:
            out += numbers_of(v)
    return out


def candidates(x: float, unit: str) -> list[float]:
    """What a number of the prose may be as a value of the file, given its unit."""
    if unit == "ms":
        return [x * 1e-3]
    if unit == "%":
        return [x, x * 1e-2]
    if unit == "Hz":
        return [x, 1.0 / x] if x else [x]
    return [x]


def unit_after(text: str, end: int) -> str:
    m = UNIT.match(text, end)
    return (m.group(1) or m.group(2)) if m else ""


def close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-3, abs_tol=1e-12)


def step_size(config) -> float:
    ref = config["reference"]
    v = np.abs(np.asarray(ref.get("value", ref.get("slope", 1.0)), float) - np.asarray(ref.get("initial", 0.0)))
    return float(v.max()) if v.size and v.max() > 0 else 1.0


def entries(spec) -> list[dict]:
    return spec if isinstance(spec, list) else [spec]


def claimed(text: str, key: str, config) -> float | None:
    """The number an [expect] entry's text claims, in the metric's unit: its last number (``%`` is
    percent for overshoot, a fraction of the step otherwise; ``ms`` is 1e-3 s); "no overshoot" is 0."""
    found = list(NUMBER.finditer(text))
    if not found:
        return 0.0 if re.search(r"\bno\b", text) else None
    m = found[-1]
    x, unit = float(m.group(1)), m.group(2) or unit_after(text, m.end())
    if unit == "%" and key not in ("overshoot", "undershoot"):
        return x * 1e-2 * step_size(config)
    return x * 1e-3 if unit == "ms" else x


def in_range(entry: dict, x) -> bool:
    x = np.asarray(x, float)
    if "value" in entry:
        v = np.asarray(entry["value"], float)
        tol = entry.get("tol", 0.0) + entry.get("rtol", 0.0) * np.abs(v)
        same_inf = np.isinf(v) & (x == v)
        return bool(np.all(same_inf | (np.abs(x - v) <= tol)))
    lo, hi = np.asarray(entry.get("min", -np.inf), float), np.asarray(entry.get("max", np.inf), float)
    return bool(np.all((x >= lo) & (x <= hi)))


def spans_of_claims(name, config, comments, desc) -> list[tuple[int, int]]:
    """Where the [expect] texts sit in the description; each text must be in the file."""
    spans = []
    for key, spec in config.get("expect", {}).items():
        if key in ("stable", "classification"):
            continue
        for entry in entries(spec):
            text = entry.get("text")
            if text is None:
                continue
            assert text in desc or text in comments, f"{name}: expect.{key}.text {text!r} is not in the file"
            x = claimed(text, key, config)
            if key == "output" and x is not None:  # "stops at 4 s" (the time) or "near 5 N" (the value)
                ok = close(x, entry["at"]) or in_range(entry, x)
                assert ok, f"{name}: expect.output: the text {text!r} says {x:g}, neither at nor in the range"
            elif x is not None:
                assert in_range(entry, x), f"{name}: expect.{key}: the text {text!r} claims {x:g}, outside {entry}"
            start = desc.find(text)
            while start >= 0:
                spans.append((start, start + len(text)))
                start = desc.find(text, start + 1)
    return spans


def check_description(name, config, comments):
    """Part (a) for one task: every number of its description is a claim or a value of the file."""
    desc = str(config.get("description", ""))
    assert desc, f"{name}: no description"
    spans = spans_of_claims(name, config, comments, desc)
    values = numbers_of(config)
    comment_numbers = [float(m.group(1)) for m in NUMBER.finditer(comments)]
    tables = {k: v for k, v in config.items() if isinstance(v, dict) and k != "expect"}
    for m in ASSIGNED.finditer(desc):
        if any(a <= m.start() < b for a, b in spans):  # inside a claim: "c/kp = 0.1 rad" is a result
            continue
        key, x = m.group(1), float(m.group(2))
        key = ALIASES.get(key.lower(), key)
        for section in ("controller", "plant", "actuator", "sensor", "tune", "sweep"):
            tab = {k.lower(): v for k, v in tables.get(section, {}).items()}
            if key.lower() in tab and not isinstance(tab[key.lower()], list | dict | str | bool):
                unit = unit_after(desc, m.end())
                want = float(tab[key.lower()])
                assert any(close(c, abs(want)) for c in candidates(x, unit)), (
                    f"{name}: the description says {m.group(0)!r}, the file has {section}.{key} = {want!r}"
                )
                spans.append(m.span())
                break
    for m in NUMBER.finditer(desc):
        if any(a <= m.start() < b for a, b in spans):
            continue
        x = float(m.group(1))
        unit = m.group(2) or unit_after(desc, m.end())
        if x == 0.0 and not unit:
            continue  # "0 < e", "kp > 0": a bound, not a value
        clause = re.split(r"[,;:()]", desc[: m.start()])[-1] + re.split(r"[,;:()]", desc[m.end() :])[0]
        is_value = any(close(c, v) for c in candidates(x, unit) for v in values)
        is_value = is_value or any(close(c, v) for c in candidates(x, unit) for v in params_of(name))
        if any(w in clause.lower() for w in RESULT_WORDS):
            assert is_value, (
                f"{name}: the description states {m.group(0)}{unit and ' ' + unit} beside a result "
                f"({clause.strip()!r}) with no [expect] entry whose text says it"
            )
        else:
            in_comments = any(close(c, v) for c in candidates(x, unit) for v in comment_numbers)
            assert is_value or in_comments, (
                f"{name}: {m.group(0)}{unit and ' ' + unit} in the description is neither a claim of [expect] "
                f"nor a value of the file ({clause.strip()!r})"
            )


def check_result_words(name, config):
    desc = str(config.get("description", "")).lower()
    have = set(config.get("expect", {}))
    for word, keys in QUALITATIVE.items():
        if word in desc:
            assert have & keys, f"{name}: the description says {word!r}; [expect] needs one of {sorted(keys)}"


@pytest.mark.parametrize("name", NAMES)
def test_description_numbers_are_claims_or_values(name):
    check_description(name, CONFIGS[name], COMMENTS[name])


@pytest.mark.parametrize("name", [n for n in NAMES if "sweep" not in CONFIGS[n] and "tune" not in CONFIGS[n]])
def test_result_words_have_claims(name):
    check_result_words(name, CONFIGS[name])


@pytest.mark.parametrize(
    "edit, message",
    [
        (("no overshoot", "32 % overshoot"), "claims 32, outside"),  # the text no longer in the range
        (("kd = 390", "kd = 100"), "the file has controller.kd = 390.0"),
        (("by PD", "by PD (settles in 3 ms)"), "beside a result"),
        (("at 200 rad/s", "at 250 rad/s"), "is not in the file"),
        (("PD on the", "PD, 1.5x faster, on the"), "neither a claim of [expect] nor a value"),
    ],
)
def test_drifted_prose_is_caught(edit, message):
    """The reader bites: msd_pd_critical's description edited away from its claims and values."""
    config = copy.deepcopy(CONFIGS["msd_pd_critical"])
    config["description"] = config["description"].replace(*edit)
    expect = config["expect"]
    if edit[0] == "no overshoot":
        expect["overshoot"]["text"] = edit[1]
    with pytest.raises(AssertionError, match=re.escape(message)):
        check_description("msd_pd_critical", config, COMMENTS["msd_pd_critical"])
    del expect["overshoot"]
    config["description"] = CONFIGS["msd_pd_critical"]["description"]
    with pytest.raises(AssertionError, match="says 'overshoot'"):
        check_result_words("msd_pd_critical", config)


# ------------------------------------------------------------------------------ the simulation


def measured(res) -> dict:
    """A rollout's metrics (numpy, per channel) and the claims read from its trajectory."""
    out = {k: np.asarray(v) for k, v in res.metrics.items()}
    tr = res.trajectory
    u = np.asarray(tr.u_cmd).reshape(len(np.asarray(tr.t)), -1)
    tail = max(1, int(math.ceil(0.05 * u.shape[0])))
    out["peak_control"] = np.abs(u).max(axis=0)
    out["control_final"] = u[-tail:].mean(axis=0)
    out["control_std_final"] = u[-tail:].std(axis=0)
    out["_t"], out["_y"] = np.asarray(tr.t), np.asarray(tr.y).reshape(u.shape[0], -1)
    return out


# Tasks that differ only in traced numbers (a gain, a band, a play, a filter constant) run through
# one compiled rollout: the first's, with each one's own params. test_shared_compile_is_exact
# (slow) holds each to its own compile.
GROUPS = [
    ("chatter_bang_bang", "chatter_bang_bang_hysteresis"),
    ("hvac_bang_bang_chatter", "hvac_bang_bang_hysteresis"),
    ("noise_derivative_pd", "noise_derivative_pd_filtered"),
    ("backlash_pid", "backlash_pid_no_play"),
]
GROUP_OF = {n: g for g in GROUPS for n in g}
# The default suite's share: the README's first task and the groups; the rest run under -m slow.
DEFAULT = ["msd_pd_critical", *(n for g in GROUPS for n in g)]


def structure(config):
    """A task's config with its traced numbers blanked (sim settings and delays kept: static)."""

    def strip(node, key=""):
        if isinstance(node, dict):
            return {k: strip(v, k) for k, v in node.items() if k not in ("name", "description", "expect")}
        if isinstance(node, list):
            return [strip(v, key) for v in node]
        if isinstance(node, bool | str) or "delay" in key or key in tasks.STATIC_FIELDS:
            return node
        return None

    return {**strip(config), "sim": config["sim"]}


_COMPILED: dict = {}
_CACHE: dict = {}


def run_task(name, shared=True) -> dict:
    """``measured`` for a built-in task, through its group's compiled rollout when ``shared``."""
    if (name, shared) in _CACHE:
        return _CACHE[(name, shared)]
    task = tasks.load(name)
    lead = GROUP_OF.get(name, (name,))[0] if shared else name
    if lead != name:
        assert structure(CONFIGS[lead]) == structure(CONFIGS[name]), f"{name} and {lead} differ in structure"
    if (lead, shared) not in _COMPILED:
        first = task if lead == name else tasks.load(lead)
        _COMPILED[(lead, shared)] = jax.jit(lambda p: first.run(p, record="both"))
    _CACHE[(name, shared)] = measured(_COMPILED[(lead, shared)](task.params))
    return _CACHE[(name, shared)]


def check_claims(name):
    config = CONFIGS[name]
    got = run_task(name)
    failures = []
    for key, spec in config["expect"].items():
        if key == "stable":
            if bool(np.all(got["stable"])) != spec:
                failures.append(f"stable: claimed {spec}, simulated {got['stable'].tolist()}")
            continue
        if key == "classification":
            want = np.broadcast_to(np.asarray(spec if isinstance(spec, list) else [spec]), got[key].shape)
            have = [CLASSES[int(c)] for c in got[key].ravel()]
            if have != list(want):
                failures.append(f"classification: claimed {spec}, simulated {have}")
            continue
        for entry in entries(spec):
            if key == "output":
                i = int(np.argmin(np.abs(got["_t"] - entry["at"])))
                x = got["_y"][i] if "channel" not in entry else got["_y"][i, entry["channel"]]
            else:
                x = got[key]
                if "of" in entry:
                    x = run_task(entry["of"])[key] / x
            if not in_range(entry, x):
                failures.append(f"{key}: claimed {entry}, simulated {np.asarray(x).tolist()}")
    assert not failures, f"{name}: " + "; ".join(failures)


@pytest.mark.parametrize("name", [n for n in DEFAULT if n in WITH_CLAIMS])
def test_task_shows_its_claims(name):
    check_claims(name)


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in WITH_CLAIMS if n not in MJX and n not in DEFAULT])
def test_analytic_task_shows_its_claims(name):
    check_claims(name)


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for g in GROUPS for n in g[1:]])
def test_shared_compile_is_exact(name):
    """A task run through its group's compiled rollout gives what its own compile gives."""
    shared, own = run_task(name), run_task(name, shared=False)
    for k in shared:
        np.testing.assert_array_equal(shared[k], own[k], err_msg=k)


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in WITH_CLAIMS if n in MJX])
def test_arm_task_shows_its_claims(name):
    pytest.importorskip("mujoco.mjx")
    check_claims(name)


def test_every_behaviour_task_has_claims():
    """Each task that is not a sweep map or a tuning run states its result in [expect]."""
    missing = [n for n in NAMES if "sweep" not in CONFIGS[n] and "tune" not in CONFIGS[n] and n not in WITH_CLAIMS]
    assert not missing, f"tasks without an [expect] table: {missing}"


def test_expect_table_is_validated(tmp_path):
    base = (tasks.tasks_dir() / "msd_pd_critical.toml").read_text().split("[expect]")[0]
    bad = {
        "overshot = {value = 0.0, tol = 0.1}": "expect.overshot: unknown claim (did you mean 'overshoot'",
        "overshoot = {value = 0.0}": "expect.overshoot: value needs a tolerance",
        "overshoot = {value = 0.0, tol = -1.0}": "expect.overshoot.tol: expected >= 0",
        "overshoot = {value = 0.0, tol = 0.1, max = 1.0}": "expect.overshoot: give value (with tol or rtol) or bounds",
        "overshoot = {min = 2.0, max = 1.0}": "expect.overshoot: expected min <= max",
        "overshoot = {value = 0.0, tol = 0.1, txt = 'x'}": "expect.overshoot.txt: unknown field (did you mean 'text'?)",
        "stable = 1": "expect.stable: expected true or false",
        "classification = 'damped'": "expect.classification: expected one of",
        "effort = {of = 'pwm_joynt', value = 1.0, tol = 0.1}": "expect.effort.of: no built-in task 'pwm_joynt'",
        "output = {value = 0.0, tol = 0.1}": "expect.output.at: missing",
        "overshoot = {value = 0.0, tol = 0.1, at = 1.0}": "expect.overshoot.at: only an output claim",
        "output = {at = 1.0, channel = -1, value = 0.0, tol = 0.1}": "expect.output.channel: expected an output index",
        "overshoot = 'none'": "expect.overshoot: expected a table",
    }
    for line, msg in bad.items():
        p = tmp_path / "t.toml"
        p.write_text(base + "[expect]\n" + line + "\n")
        with pytest.raises(tasks.TaskError) as err:
            tasks.load(p)
        assert str(err.value).startswith(f"{p}: ") and msg in str(err.value), (line, str(err.value))
    # The table is documentation: the same task without it builds the same params.
    with_claims = tasks.load("msd_pd_critical")
    p = tmp_path / "t.toml"
    p.write_text(base)
    without = tasks.load(p)
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(np.all(a == b)), with_claims.params, without.params))
