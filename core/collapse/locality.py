"""A vertex and face order that keeps neighbours near in memory, for the rounds of ``simplify``.

A large mesh's vertex ids often say nothing about where a vertex is: after two Loop
subdivisions of the horse the three vertices of a face lie 305,000 ids apart (median), so every
ring the collapse gathers misses the caches. ``simplify`` therefore runs a large mesh's rounds
and exact tail on a relabelled copy — vertices in Morton (Z-curve) order of their positions,
faces in order of their first vertex — and ``in_input_ids`` maps the result back. The rules see
the same mesh; what the order changes is which vertex a round visits first and how exact cost
ties are broken (by the new ids), so the result is the same for the same input (docs/
BENCHMARKS.md, issue 20: 26 % off the 776k horse's collapse).

Morton code of a vertex, each coordinate quantised to ``MORTON_BITS`` bits over the bounding
box's largest side s (q_k = ⌊(p_k − lo_k) / s · (2^b − 1)⌋)::

    code = Σ_i  bit_i(q_x) · 2^(3i) + bit_i(q_y) · 2^(3i+1) + bit_i(q_z) · 2^(3i+2)
"""

from __future__ import annotations

import numba as nb
import numpy as np
from edgedeform.core.collapse.rules import KeyPoints

MORTON_BITS = 21  # 3 × 21 = 63 bits: the code fits a non-negative int64


@nb.njit(cache=True)
def _morton_codes(positions):
    n = len(positions)
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = np.inf
        hi[k] = -np.inf
    for i in range(n):
        for k in range(3):
            p = positions[i, k]
            if p < lo[k]:
                lo[k] = p
            if p > hi[k]:
                hi[k] = p
    side = max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    codes = np.zeros(n, np.int64)
    if not side > 0.0 or not np.isfinite(side):
        return codes  # one point, or non-finite coordinates: the input order (stable sort)
    top = (1 << MORTON_BITS) - 1
    for i in range(n):
        code = 0
        for k in range(3):
            q = int((positions[i, k] - lo[k]) / side * top)
            q = min(max(q, 0), top)
            code |= _spread_bits(q) << k
        codes[i] = code
    return codes


@nb.njit(cache=True, inline="always")
def _spread_bits(q):
    """Bit b of q (b < 21) moved to bit 3b (the usual magic-number steps)."""
    q &= 0x1FFFFF
    q = (q | (q << 32)) & 0x1F00000000FFFF
    q = (q | (q << 16)) & 0x1F0000FF0000FF
    q = (q | (q << 8)) & 0x100F00F00F00F00F
    q = (q | (q << 4)) & 0x10C30C30C30C30C3
    q = (q | (q << 2)) & 0x1249249249249249
    return q


@nb.njit(cache=True)
def _stable_argsort(codes):
    """``np.argsort(codes, kind="stable")`` for non-negative int64 codes: a least
    significant digit radix sort, 8 bits a pass (stable, so ties keep their input order);
    passes whose digit is the same for every code are skipped."""
    n = len(codes)
    order = np.arange(n)
    spare = np.empty(n, np.int64)
    count = np.empty(257, np.int64)
    for shift in range(0, 64, 8):
        count[:] = 0
        for i in range(n):
            count[((codes[i] >> shift) & 0xFF) + 1] += 1
        if count.max() == n:
            continue  # one digit for all: the pass would keep the order
        for d in range(256):
            count[d + 1] += count[d]
        for i in range(n):
            j = order[i]
            d = (codes[j] >> shift) & 0xFF
            spare[count[d]] = j
            count[d] += 1
        order, spare = spare, order
    return order


@nb.njit(cache=True)
def _faces_by_first_vertex(faces, new_id):
    """faces relabelled by ``new_id``, rows in ascending order of their smallest new vertex
    (a stable counting sort: rows with the same smallest vertex keep their input order)."""
    n = len(new_id)
    n_faces = len(faces)
    start = np.zeros(n + 1, np.int64)
    smallest = np.empty(n_faces, np.int64)
    for f in range(n_faces):
        s = min(new_id[faces[f, 0]], new_id[faces[f, 1]], new_id[faces[f, 2]])
        smallest[f] = s
        start[s + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    out = np.empty((n_faces, 3), np.int64)
    for f in range(n_faces):
        row = start[smallest[f]]
        start[smallest[f]] += 1
        for k in range(3):
            out[row, k] = new_id[faces[f, k]]
    return out


def locality_order(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order, relabelled faces): vertex i of the copy is input vertex ``order[i]`` (Morton
    order, ties in input order), and the copy's faces are the input's rows with the new ids,
    sorted by their smallest vertex. An input already in this order comes back unchanged
    (``order`` the identity, the faces the same rows)."""
    positions = np.ascontiguousarray(vertices, dtype=np.float64)
    order = _stable_argsort(_morton_codes(positions))
    new_id = np.empty(len(order), np.int64)
    new_id[order] = np.arange(len(order))
    return order, _faces_by_first_vertex(np.ascontiguousarray(faces, dtype=np.int64), new_id)


def in_input_ids(keypoints: KeyPoints, order: np.ndarray) -> KeyPoints:
    """``keypoints`` of the relabelled copy (``locality_order``) in the input's vertex ids, in
    ``KeyPoints``' own form: nodes ascending, node indices renumbered to match, graph edges
    ascending pairs in sorted rows."""
    nodes = order[keypoints.node_vertices]
    ascending = np.argsort(nodes, kind="stable")
    index = np.empty(len(nodes), np.int64)  # copy's node index → the input's
    index[ascending] = np.arange(len(nodes))
    edges = np.sort(index[keypoints.graph_edges], axis=1)
    edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
    owner = np.empty(len(order), np.int64)
    owner[order] = np.where(keypoints.owner >= 0, index[keypoints.owner], -1)
    return KeyPoints(
        node_vertices=nodes[ascending],
        graph_edges=edges.reshape(-1, 2),
        simplified_faces=index[keypoints.simplified_faces].reshape(-1, 3),
        owner=owner,
        sequence=order[keypoints.sequence].reshape(-1, 2),
        stopped_early=keypoints.stopped_early,
    )
