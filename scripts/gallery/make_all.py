"""Regenerate every gallery figure into docs/img/gallery/ by running each gallery script.

The scripts are every ``scripts/gallery/*.py`` but this one and the files that start with ``_``;
each runs in this process, in name order.

    python scripts/gallery/make_all.py [--quick] [--out DIR] [--only NAME ...]

Each script is also a program of its own (``python scripts/gallery/NAME.py``); see
docs/gallery.md for what each figure teaches.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE.parents[1] / "docs" / "img" / "gallery"


def scripts() -> list[Path]:
    """The gallery's example scripts, sorted by name."""
    return sorted(p for p in HERE.glob("*.py") if p.name != "make_all.py" and not p.name.startswith("_"))


def load(path: Path):
    """Import a gallery script as a module (its folder on ``sys.path`` for the shared helpers)."""
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(f"gallery_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not callable(getattr(module, "main", None)):
        raise SystemExit(f"{path.name}: a gallery script must define main(argv=None) -> list of PNG paths")
    return module


def main(argv=None) -> list[Path]:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="each script's small run (what the tests run)")
    ap.add_argument("--out", type=Path, default=OUT, help="folder of the PNGs (default docs/img/gallery)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these scripts (names without .py)")
    args = ap.parse_args(argv)
    todo = scripts()
    if args.only:
        known = {p.stem: p for p in todo}
        unknown = [n for n in args.only if n.removesuffix(".py") not in known]
        if unknown:
            raise SystemExit(f"--only: no gallery script named {', '.join(unknown)}; have {', '.join(known)}")
        todo = [known[n.removesuffix(".py")] for n in args.only]
    written = []
    for path in todo:
        print(f"== {path.name}", flush=True)
        t0 = time.perf_counter()
        pngs = load(path).main((["--quick"] if args.quick else []) + ["--out", str(args.out)])
        for png in pngs:
            print(f"   wrote {png} ({Path(png).stat().st_size / 1024:.0f} KB)")
        print(f"   {time.perf_counter() - t0:.1f} s", flush=True)
        written += [Path(p) for p in pngs]
    return written


if __name__ == "__main__":
    main()
