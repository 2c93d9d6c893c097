"""docs/extending.md runs as written: its Python blocks in order, then its commands.

The page's ``jaxctrl tune`` command compiles a second tuning run (the CLI's, after the page's
own ``jc.tune``); it runs under ``-m slow``, and tests/test_tune.py keeps a CLI tune in the
default suite.
"""

import contextlib
import os
import re
import sys
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parent.parent / "docs" / "extending.md"


def blocks():
    return re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)


@contextlib.contextmanager
def page_run(tmp_path, monkeypatch):
    """The page's Python blocks run in order in ``tmp_path``; yields their namespace and
    unregisters the kinds they registered afterwards."""
    from jaxctrl import registry

    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    ns = {}
    try:
        for i, code in enumerate(blocks()):
            exec(compile(code, f"{PAGE.name}[block {i}]", "exec"), ns)
        yield ns
    finally:
        for section, kind in (("plant", "tank"), ("controller", "deadband_pi"), ("element", "pump")):
            if registry.lookup(section, kind) is not None:
                registry.unregister(section, kind)
        sys.modules.pop("tankblocks", None)
    assert os.getcwd() == str(tmp_path)


def test_extending_page_runs(tmp_path, monkeypatch, capsys):
    from jaxctrl.cli import main

    with page_run(tmp_path, monkeypatch) as ns:
        out = capsys.readouterr().out
        # The level ends near the 1 m set point; the tuned loss is lower than the start's.
        level = float(out.splitlines()[0].split()[1])
        assert level == pytest.approx(1.0, abs=0.05)
        res = ns["result"]
        assert res.loss < res.initial_loss
        assert ns["task"].params["actuator"]  # the pump's capacity is a parameter
        assert main(["simulate", "tank_pi.toml", "--json"]) == 0
        assert '"ise"' in capsys.readouterr().out
        # The short names the page registers work in a task file too.
        text = (tmp_path / "tank_pi.toml").read_text().replace("tankblocks:", "")
        (tmp_path / "short.toml").write_text(text)
        assert main(["simulate", "short.toml"]) == 0


@pytest.mark.slow
def test_extending_page_tune_command(tmp_path, monkeypatch, capsys):
    from jaxctrl.cli import main

    with page_run(tmp_path, monkeypatch):
        assert main(["tune", "tank_pi.toml", "--out", "runs/tank_tuned", "--steps", "3"]) == 0
        assert (tmp_path / "runs" / "tank_tuned" / "tuned.json").is_file()
