"""The rows of a binary PLY element whose lists differ in length (polygons of mixed sizes),
walked in compiled code and gathered with numpy.

Row r's byte offset depends on every list length before it, so the walk is sequential; it runs
in numba over the file's bytes (one pass, two integers per property and row), and the values
are then gathered with vectorised indexing. Every offset is checked against the file's size
before it is read. Memory is bounded by the file: each property of each row takes at least one
byte, so the (rows, properties) tables hold at most 16 bytes per byte of the file.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _walk(data, offset, count, kinds, widths, item_widths, big):
    """Offsets and list lengths of ``count`` rows starting at ``offset``.

    kinds[p]: 0 a scalar, 1 a list with an unsigned length, 2 one with a signed length;
    widths[p]: the scalar's or the length's size in bytes; item_widths[p]: a list item's size.
    Returns (starts (count, P), lengths (count, P), end offset); the end is -1 when a row runs
    past the file and -2 when a list length is negative.
    """
    n_props = kinds.shape[0]
    size = data.shape[0]
    starts = np.empty((count, n_props), np.int64)
    lengths = np.zeros((count, n_props), np.int64)
    at = offset
    for r in range(count):
        for p in range(n_props):
            starts[r, p] = at
            width = widths[p]
            if at + width > size:
                return starts, lengths, -1
            if kinds[p] == 0:
                at += width
                continue
            value = 0
            for b in range(width):
                byte = data[at + b] if big else data[at + width - 1 - b]
                value = (value << 8) | np.int64(byte)
            top = data[at] if big else data[at + width - 1]
            if kinds[p] == 2 and top >= 128:
                return starts, lengths, -2  # a negative length
            if value < 0:
                return starts, lengths, -1  # an unsigned 64-bit length past 2**63
            at += width
            if value * item_widths[p] > size - at:
                return starts, lengths, -1
            lengths[r, p] = value
            at += value * item_widths[p]
    return starts, lengths, at


def _gather(raw: np.ndarray, starts: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Values of ``dtype`` at byte offsets ``starts`` of ``raw``."""
    if len(starts) == 0:
        return np.empty(0, dtype)
    index = starts[:, None] + np.arange(dtype.itemsize)
    return raw[index].reshape(-1).view(dtype)


def walk_element(data: bytes, offset: int, count: int, properties, order: str):
    """Parse ``count`` rows of a binary PLY element with lists of any lengths.

    ``properties``: ("name", dtype) scalars and ("name", count dtype, item dtype) lists, as
    ``intake._ply_header`` gives them. Returns (end offset, {scalar: (count,) array},
    {list: (concatenated items, (count,) lengths)}), or raises ValueError("truncated") or
    ValueError("negative") for a row past the end or a negative length.
    """
    raw = np.frombuffer(data, np.uint8)
    kinds = np.array([0 if len(p) == 2 else 2 if np.dtype(p[1]).kind == "i" else 1
                      for p in properties], dtype=np.int64)  # fmt: skip
    widths = np.array([np.dtype(p[1]).itemsize for p in properties], dtype=np.int64)
    items = np.array([np.dtype(p[2]).itemsize if len(p) == 3 else 0 for p in properties],
                     dtype=np.int64)  # fmt: skip
    starts, lengths, end = _walk(raw, offset, count, kinds, widths, items, order == ">")
    if end < 0:
        raise ValueError("negative" if end == -2 else "truncated")
    scalars, lists = {}, {}
    for index, prop in enumerate(properties):
        if len(prop) == 2:
            scalars[prop[0]] = _gather(raw, starts[:, index], np.dtype(prop[1]).newbyteorder(order))
            continue
        counts = lengths[:, index]
        item = np.dtype(prop[2]).newbyteorder(order)
        first = starts[:, index] + widths[index]
        within = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        at = np.repeat(first, counts) + within * item.itemsize
        lists[prop[0]] = (_gather(raw, at, item), counts.copy())
    return int(end), scalars, lists
