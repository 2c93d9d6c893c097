"""What every gallery script shares: its command line, the figure folder and saving a PNG.

Not an example itself (the test and ``make_all.py`` skip files that start with ``_``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "docs" / "img" / "gallery"
DPI = 110


def parse(doc: str, argv=None) -> argparse.Namespace:
    """``--quick`` (a much smaller run, same figure layout) and ``--out DIR`` (default docs/img/gallery)."""
    ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a much smaller run: fewer points, steps and starts")
    ap.add_argument("--out", type=Path, default=OUT, help=f"folder of the PNGs (default {OUT.relative_to(REPO)})")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def save(fig, out: Path, name: str) -> Path:
    """Lay ``fig`` out, write it to ``out / name.png`` at the gallery's resolution, close it.

    The PNG is stored with a palette of 128 colours (a third of the size of full colour for
    these line plots, and no visible change), so the committed figures stay small.
    """
    from PIL import Image

    path = Path(out) / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    with Image.open(path) as im:
        rgb = im.convert("RGB")
    rgb.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def switches(u) -> int:
    """How many times a recorded command changes value (``u``: ``(steps,)``)."""
    import numpy as np

    u = np.asarray(u)
    return int(np.count_nonzero(u[1:] != u[:-1]))
