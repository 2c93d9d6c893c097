"""How a sweep's point space is cut into chunks, and which process takes which chunk.

The points of a sweep form an array of shape ``spec.shape`` (grid axes, then ``sample``), in C
order. A chunk is a block ``(1, ..., 1, c, n_{j+1}, ..., n_k)``: whole trailing axes and a run of
``c`` along one axis. Such a block is a contiguous range of flat point indices, so a chunk is
computed from its first index alone, and it is exactly one chunk of every Zarr array of the
store (no two writers ever touch the same Zarr chunk, which makes concurrent writes safe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Layout:
    """Chunking of a point space.

    Attributes:
      shape: the point space (grid axis lengths, then the number of samples).
      chunk_shape: the block every chunk is (edge chunks are cut by the array bounds).
    """

    shape: tuple[int, ...]
    chunk_shape: tuple[int, ...]

    @property
    def grid(self) -> tuple[int, ...]:
        """Number of chunks along each axis."""
        return tuple(-(-n // c) for n, c in zip(self.shape, self.chunk_shape, strict=True))

    @property
    def n_chunks(self) -> int:
        return math.prod(self.grid)

    @property
    def chunk_points(self) -> int:
        """Points in a full chunk (the compiled batch before padding)."""
        return math.prod(self.chunk_shape)

    def block(self, chunk: int) -> tuple[tuple[slice, ...], int, int]:
        """``(slices into the point array, first flat index, number of points)`` of one chunk."""
        if not 0 <= chunk < self.n_chunks:
            raise IndexError(f"chunk {chunk} out of range (0..{self.n_chunks - 1})")
        pos = np.unravel_index(chunk, self.grid)
        sl = tuple(
            slice(int(p) * c, min((int(p) + 1) * c, n))
            for p, c, n in zip(pos, self.chunk_shape, self.shape, strict=True)
        )
        start = int(np.ravel_multi_index(tuple(s.start for s in sl), self.shape))
        count = math.prod(s.stop - s.start for s in sl)
        return sl, start, count


def make_layout(shape, chunk_points: int) -> Layout:
    """The layout whose chunks hold at most ``chunk_points`` points (at least one)."""
    shape = tuple(int(n) for n in shape)
    rem = max(1, int(chunk_points))
    cs = [1] * len(shape)
    for i in reversed(range(len(shape))):
        if shape[i] <= rem:
            cs[i] = shape[i]
            rem //= shape[i]
        else:
            cs[i] = rem
            break
    return Layout(shape, tuple(cs))


def process_chunks(n_chunks: int, process_index: int, process_count: int) -> list[int]:
    """The chunks one process of a multi-process sweep computes: every ``process_count``-th.

    Round-robin keeps the processes' loads within one chunk of each other; the sets of all
    processes are disjoint and together cover ``range(n_chunks)``.
    """
    if process_count < 1 or not 0 <= process_index < process_count:
        raise ValueError(f"process {process_index} of {process_count}: expected 0 <= index < count")
    return list(range(process_index, n_chunks, process_count))
