"""The gallery (scripts/gallery/, docs/gallery.md): every script's --quick run writes the PNGs it
returns, and the page links only figures and scripts that exist.

Each script runs in this process, as ``make_all.py`` runs it; the full runs (what
docs/img/gallery/ holds) run under ``-m slow``.
"""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GALLERY = ROOT / "scripts" / "gallery"
DOC = ROOT / "docs" / "gallery.md"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MAX_KB = 250  # the committed figures aim at about 150 KB


def _scripts():
    return sorted(p for p in GALLERY.glob("*.py") if p.name != "make_all.py" and not p.name.startswith("_"))


def _load(path: Path, monkeypatch):
    monkeypatch.syspath_prepend(str(path.parent))
    spec = importlib.util.spec_from_file_location(f"gallery_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _check_png(path: Path, name: str, out: Path):
    from PIL import Image

    path = Path(path)
    assert path.parent == out, f"{name}: wrote {path} outside --out {out}"
    assert re.fullmatch(rf"{re.escape(name)}(_[a-z0-9_]+)?\.png", path.name), f"{name}: PNG named {path.name}"
    assert path.stat().st_size > 5000, f"{name}: {path.name} is only {path.stat().st_size} bytes"
    assert path.read_bytes()[:8] == PNG_MAGIC, f"{name}: {path.name} is not a PNG"
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        w, h = im.size
        assert w >= 300 and h >= 200, f"{name}: {path.name} is {w} x {h} px"
        # Not a blank canvas: a figure has at least a few distinct colours.
        assert len(im.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 4, f"{name}: {path.name} looks blank"


def test_gallery_has_scripts():
    names = {p.stem for p in _scripts()}
    assert {"thermostat_hysteresis", "pd_critical_msd", "phase_portraits"} <= names


# Their --quick runs compile MJX programs (a reverse-mode tune, the Panda): about a minute of CPU
# each, so they run under -m slow with the full runs.
MJX_QUICK = {"arm7_computed_torque_vs_pd", "robust_payload_tuning"}
# The costliest analytic --quick runs (an ultimate-gain search and a gradient tune; two swept grids) also
# run under -m slow; what they call keeps default tests (tests/test_tuning_rules.py,
# tests/test_tune.py, tests/test_sweep.py's Routh-Hurwitz map).
HEAVY_QUICK = {"tuning_rules_vs_gradient", "stability_map_routh"}


def _quick_params():
    slow = MJX_QUICK | HEAVY_QUICK
    return [pytest.param(p, marks=pytest.mark.slow) if p.stem in slow else p for p in _scripts()]


@pytest.mark.parametrize("path", _quick_params(), ids=lambda p: p.stem)
def test_script_quick(path, tmp_path, monkeypatch, capsys):
    module = _load(path, monkeypatch)
    pngs = module.main(["--quick", "--out", str(tmp_path)])
    assert isinstance(pngs, list) and pngs, f"{path.name}: main() returned {pngs!r}, not a list of PNG paths"
    for png in pngs:
        _check_png(png, path.stem, tmp_path)
    printed = capsys.readouterr().out
    assert printed.strip(), f"{path.name}: printed none of the numbers its figure shows"


def test_make_all_runs_every_script(monkeypatch):
    make_all = _load(GALLERY / "make_all.py", monkeypatch)
    assert make_all.scripts() == _scripts()
    with pytest.raises(SystemExit, match="no gallery script named nope"):
        make_all.main(["--only", "nope"])


def test_page_links_existing_figures_and_scripts():
    text = DOC.read_text()
    images = re.findall(r"!\[[^\]]*\]\((img/gallery/[^)]+\.png)\)", text)
    assert images, "docs/gallery.md shows no figure"
    for rel in images:
        png = DOC.parent / rel
        assert png.is_file(), f"docs/gallery.md shows {rel}, which is not in the repository"
        assert png.stat().st_size < MAX_KB * 1024, f"{rel}: {png.stat().st_size // 1024} KB"
    commands = re.findall(r"python (scripts/gallery/[a-z0-9_]+\.py)", text)
    assert commands, "docs/gallery.md gives no command"
    for rel in commands:
        assert (ROOT / rel).is_file(), f"docs/gallery.md runs {rel}, which does not exist"
    # Every figure shown is one a script of the gallery writes (named after it).
    stems = {p.stem for p in _scripts()}
    for rel in images:
        stem = Path(rel).stem
        assert any(stem == s or stem.startswith(s + "_") for s in stems), f"no gallery script writes {rel}"


def test_every_script_is_on_the_page():
    text = DOC.read_text()
    for p in _scripts():
        assert f"img/gallery/{p.stem}" in text, f"docs/gallery.md shows no figure of scripts/gallery/{p.name}"
        assert f"python scripts/gallery/{p.name}" in text, f"docs/gallery.md gives no command for {p.name}"


@pytest.mark.slow
@pytest.mark.parametrize("path", _scripts(), ids=lambda p: p.stem)
def test_script_full(path, tmp_path, monkeypatch):
    """The full run, as make_all.py makes the committed figure: its PNGs and their size."""
    module = _load(path, monkeypatch)
    pngs = module.main(["--out", str(tmp_path)])
    assert pngs, f"{path.name}: wrote no PNG"
    for png in pngs:
        _check_png(png, path.stem, tmp_path)
        size = Path(png).stat().st_size
        assert size < MAX_KB * 1024, f"{Path(png).name}: {size // 1024} KB in full mode"
