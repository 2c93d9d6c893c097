"""A smaller PNG for the gallery: the figures have few colours, so a 256-colour palette keeps
them sharp at a third of the size (the committed images stay under ~150 KB).

Not an example itself (the test and ``make_all.py`` skip files that start with ``_``).
"""

from __future__ import annotations

from pathlib import Path


def compact(path: Path) -> Path:
    """Re-encode the PNG at ``path`` with an adaptive 256-colour palette, in place; returns ``path``."""
    from PIL import Image

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=256)
    small.save(path, optimize=True)
    return path
