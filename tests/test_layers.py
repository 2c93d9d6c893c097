"""Imports point one way: no module of jaxctrl imports one of a higher layer, lazily or not.

Layers, bottom to top (DESIGN.md): the private base (types, surrogates, registry), signals and
metrics; plants and controllers; actuator / sensor elements; the loop and the experiment;
analysis and tuning; the sweep; tasks, commands, the CLI, plots and benchmarks.
"""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "jaxctrl"

LAYERS = [
    ("jaxctrl._types", "jaxctrl._surrogate", "jaxctrl._delay", "jaxctrl._static", "jaxctrl._io", "jaxctrl.registry"),
    ("jaxctrl.trajectories", "jaxctrl.signals", "jaxctrl.metrics"),
    ("jaxctrl.plants", "jaxctrl.controllers"),
    ("jaxctrl.elements", "jaxctrl.actuators", "jaxctrl.sensors"),
    ("jaxctrl.loop", "jaxctrl._experiment"),
    ("jaxctrl.analysis", "jaxctrl.tuning"),
    ("jaxctrl.sweeps",),
    ("jaxctrl.tasks", "jaxctrl.commands", "jaxctrl.cli", "jaxctrl.plot", "jaxctrl.bench", "jaxctrl.__main__"),
]


def layer(module: str) -> int | None:
    best = None
    for i, names in enumerate(LAYERS):
        for n in names:
            if module == n or module.startswith(n + "."):
                if best is None or len(n) > best[1]:
                    best = (i, len(n))
    return None if best is None else best[0]


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, name: str):
    """Every ``jaxctrl...`` module the file imports (top level or inside functions)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod == "jaxctrl":  # from jaxctrl import tasks, plot: each name is a module
                for a in node.names:
                    yield node.lineno, f"jaxctrl.{a.name}"
            else:
                yield node.lineno, mod


FILES = sorted(p for p in PKG.rglob("*.py") if module_name(p) != "jaxctrl")


def test_every_module_has_a_layer():
    missing = [module_name(p) for p in FILES if layer(module_name(p)) is None]
    assert not missing, f"add these modules to a layer in tests/test_layers.py: {missing}"


@pytest.mark.parametrize("path", FILES, ids=lambda p: module_name(p))
def test_no_upward_import(path):
    me = module_name(path)
    mine = layer(me)
    bad = []
    for line, mod in imports(path, me):
        if not mod.startswith("jaxctrl"):
            continue
        theirs = layer(mod)
        if theirs is not None and theirs > mine:
            bad.append(f"{path.relative_to(PKG.parent)}:{line} imports {mod} (layer {theirs} > {mine})")
    assert not bad, "\n".join(bad)
