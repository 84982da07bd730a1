"""Key points by directed edge collapse (paper section 1, Eq. 1–2).

A directed edge u → v is collapsed by moving u onto v: u and the triangles T(uv) that hold the
edge disappear, the other triangles of u are re-attached to v. No vertex moves, so the
survivors — the key points, the nodes of the deformation graph — are a subset of the original
vertices, and the edges of the simplified mesh are the graph edges.

Importance of u with respect to the edge (Eq. 1, ``rules.importance``), N unit face normals::

    λ_u = Σ_{t ∈ T(u) − T(uv)}  min_{f ∈ T(uv)} (1 − N_t · N_f)

Cost (Eq. 2, ``rules.edge_cost``)::

    C(u → v) = ‖v − u‖ · λ_u

Greedy loop (the paper's "collapse the cheapest edge, recompute, repeat")::

    for every vertex u: push (min over valid v of (C(u→v), u, v)) with stamp[u]
    while more than `target` vertices remain:
        pop the smallest (cost, u, v, stamp)        # ties: smaller u, then smaller v
        skip it if u is gone or its stamp is stale
        collapse u → v; owner[u] = v
        for a in {v} ∪ ring(v): stamp[a] += 1; push a's new best edge

Only the costs of edges leaving v and its ring change after a collapse, so this gives the same
sequence as recomputing every cost each step (``simplify_reference`` does that, for tests), in
O(n log n). A collapse is *valid* when (decisions the paper leaves open):

- boundary: a boundary vertex u only moves along a boundary edge, so holes keep their outline;
- link condition: the common neighbours of u and v are exactly the vertices opposite the edge,
  so the collapse does not pinch the surface (non-manifold edges are allowed and stay as they
  are: T(uv) may hold more than two faces);
- no face flips, folds or becomes degenerate: every re-attached face keeps its orientation
  and turns by at most 60°;
- no face is duplicated, and no vertex loses its last face (so every component keeps at least
  one triangle and three vertices, and every survivor has graph edges).

When no valid collapse is left before `target` vertices remain, simplification stops there
(``KeyPoints.stopped_early``).

Meshes of more than 50,000 vertices (``greedy.EXACT_VERTICES``) are first collapsed in
threshold rounds, down to max(4,000, 20 × target) vertices, and then in the exact order above:
each round collapses, in vertex order, every vertex whose cheapest collapse costs at most the
50 % quantile of the current costs, with the same cost and validity rules (``simplify``). Such a
mesh is collapsed on a copy whose vertices are in Morton order (``locality``: neighbours near in
memory), and the result is given in the input's ids. Below the limit the sequence is the exact
greedy one, bit for bit.

Modules: ``rules`` (the paper's rules stated plainly — λ_u, the cost, validity, ``best_edge``,
``collapse_edge`` — and the brute-force ``simplify_reference``), ``fast`` (their fast twin, kept
on purpose so that tests compare two implementations), ``heap`` (the indexed heap),
``locality`` (the large meshes' vertex and face order) and ``greedy`` (``simplify``: the greedy
loop on the fast twin and the heap).
"""

from edgedeform.core.collapse.greedy import simplify
from edgedeform.core.collapse.rules import KeyPoints, edge_cost, importance, simplify_reference

__all__ = ["KeyPoints", "edge_cost", "importance", "simplify", "simplify_reference"]
