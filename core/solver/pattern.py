"""The sparsity pattern of JᵀJ and its factorisation, symbolic once, numeric often.

The pattern of JᵀJ is fixed for a graph (and a soft-handle set), whatever the constraints:
constrained unknowns are eliminated by replacing their rows and columns with the identity
(d = 0 there), so the fill-reducing ordering (AMD) and the symbolic factorisation are computed
once, and only the numeric factorisation is redone (once per solve when the kept factor serves
the later steps, ``core.solver.gauss_newton``). The pattern
is the union of the linear terms' entries (E_reg, E_con), each node's 9×9 R block (E_rot) and the
diagonal (the damping), upper triangle only, CSC. The graph's part is built once; a soft-handle
set adds E_con's entries to it (``JtJPattern.with_gram``: a merge, not a rebuild).

``Factorisation`` first eliminates each node's 9×9 R block densely (``core.solver.elimination``:
the Schur complement S, a quarter of the unknowns without soft handles), then factorises S with
one of two backends, the same system solved to round-off:
``"cholmod"``, CHOLMOD's supernodal Cholesky LLᵀ (BLAS-3 on dense column blocks), the library
cvxopt ships, called directly (``core.solver.cholmod``; through cvxopt's own interface where
that cannot be), when cvxopt is installed; otherwise ``"qdldl"``, a plain (column by column)
LDLᵀ. Both use the AMD ordering (on the node graph, ``node_ordering``, for the direct CHOLMOD
when nothing is eliminated) and keep the symbolic analysis for the pattern's life. The matrix
is positive definite (JᵀJ plus a positive damping, the identity on eliminated unknowns), so
Cholesky applies; when round-off makes a pivot non-positive, both report a failed
factorisation and the solver damps more.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import qdldl
import scipy.sparse as sp
from edgedeform.core.solver import cholmod as _direct
from edgedeform.core.solver.elimination import RBlockElimination
from edgedeform.core.unique import unique_ints

try:  # CHOLMOD through cvxopt: optional (pyproject's dependencies); qdldl when absent
    from cvxopt import cholmod as _cholmod
    from cvxopt import matrix as _cvx_matrix
    from cvxopt import spmatrix as _cvx_spmatrix
except ImportError:  # pragma: no cover - exercised where cvxopt is not installed
    _cholmod = None

BACKENDS = ("cholmod", "qdldl")
# CHOLMOD called directly (``core.solver.cholmod``: the pattern's own columns, no cvxopt
# matrix); cvxopt's interface to the same library otherwise. The same bytes either way.
_DIRECT = _direct.available()


def available_backends() -> tuple[str, ...]:
    """The factorisation backends usable here, fastest first."""
    return BACKENDS if _cholmod is not None else ("qdldl",)


class JtJPattern:
    """Upper-triangular CSC pattern of JᵀJ + μD and the index maps into its data array.

    Parameters
    ----------
    a_lin : (12m, 12m) sparse
        JᵀJ of the linear terms (w_reg E_reg [+ w_con E_con]); its values start ``base_data``.
    m : int
        Number of nodes.

    Attributes
    ----------
    indptr, indices : CSC structure of the upper triangle (n = 12m columns).
    entry_row, entry_col : (nnz,) row and column of every stored entry.
    base_data : (nnz,) the linear terms' values in this pattern (constant per graph).
    rot_positions : (m, 45) where the upper triangle of node i's 9×9 R block is stored.
    diag_positions : (n,) where the diagonal is stored.
    """

    def __init__(self, a_lin: sp.spmatrix, m: int) -> None:
        n = 12 * m
        self.n = n
        block = np.arange(9)
        node_base = 12 * np.arange(m)
        rot_rows = (node_base[:, None, None] + block[None, :, None]) + 0 * block[None, None, :]
        rot_cols = (node_base[:, None, None] + block[None, None, :]) + 0 * block[None, :, None]
        a_upper = sp.triu(a_lin).tocsc().tocoo()
        rows = np.concatenate([a_upper.row, rot_rows.ravel(), np.arange(n)])
        cols = np.concatenate([a_upper.col, rot_cols.ravel(), np.arange(n)])
        keep = rows <= cols
        # The entries sorted by (column, row), duplicates merged: CSC order, by one sort of
        # int64 keys (scipy's COO → CSC conversion took twice as long on every new handle set).
        self._keys = unique_ints(cols[keep].astype(np.int64) * n + rows[keep])
        base_data = np.zeros(len(self._keys))
        base_data[self.positions_of(a_upper.row, a_upper.col)] += a_upper.data
        upper = (rot_rows <= rot_cols)[0]
        self._finish(
            self._keys, base_data, self.positions_of(rot_rows[:, upper], rot_cols[:, upper]),
            self.positions_of(np.arange(n), np.arange(n)),
        )  # fmt: skip

    def _finish(
        self, keys: np.ndarray, base_data: np.ndarray, rot_positions: np.ndarray,
        diag_positions: np.ndarray,
        columns: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:  # fmt: skip
        """Set the structure from the sorted (column·n + row) ``keys`` and the maps;
        ``columns``, when known, are (indptr, entry_row, entry_col) of the same keys."""
        n = self.n
        self._keys = keys
        if columns is None:
            self.entry_col = keys // n
            self.entry_row = keys % n
            indptr = np.searchsorted(self.entry_col, np.arange(n + 1))
        else:
            indptr, self.entry_row, self.entry_col = columns
        index = np.int32 if max(len(keys), n) < 2**31 - 1 else np.int64  # scipy's rule
        self.indptr = indptr.astype(index)
        self.indices = self.entry_row.astype(index)
        self.base_data = base_data
        self.rot_positions = rot_positions
        self.diag_positions = diag_positions
        self._mask_key: bytes | None = None
        self._mask_cache: tuple[np.ndarray, ...] = ()
        self._elimination: RBlockElimination | None = None
        self._node_order: np.ndarray | None = None

    def with_gram(self, jacobian: sp.csr_matrix, weight: float) -> JtJPattern:
        """The pattern of this one's matrix plus ``weight`` · JᵀJ (J = ``jacobian``, CSR with
        this pattern's n columns): this pattern's entries and the pairs of entries of every row
        of J, upper triangle; its data starts as this one's plus weight · JᵀJ.

        The same pattern and data (to round-off: the sums run in another order) as
        ``JtJPattern(a_lin + weight · JᵀJ, m)``, without sorting this pattern's entries again:
        a new soft-handle set (E_con's J) then costs a sort of its own entries only (issue 20:
        on the horse with 32 handles the pattern took 5 of a cold solve's 40 ms).
        """
        n = self.n
        merged_rows, merged_indptr, moved, gram = add_gram(self.indptr, self.entry_row, jacobian)
        new = np.ones(len(merged_rows), dtype=bool)
        new[moved] = False
        dropped = new & (gram == 0.0)
        if dropped.any():
            # New entries whose sum is exactly zero (a handle on a node's own rest point adds
            # zero R coefficients): scipy's product leaves them out of a_lin, and so does this.
            keep = ~dropped
            merged_rows, gram = merged_rows[keep], gram[keep]
            moved = (np.cumsum(keep) - 1)[moved]
            merged_indptr = np.concatenate([[0], np.cumsum(keep)])[merged_indptr]
        merged_cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(merged_indptr))
        merged = merged_cols * n + merged_rows
        base_data = np.zeros(len(merged))
        base_data[moved] = self.base_data
        base_data += weight * gram
        out = object.__new__(JtJPattern)
        out.n = n
        out._finish(merged, base_data, moved[self.rot_positions], moved[self.diag_positions],
                    (merged_indptr, merged_rows, merged_cols))  # fmt: skip
        return out

    @property
    def node_order(self) -> np.ndarray:
        """(m,) AMD's order of the nodes on this pattern's node graph (``node_graph_order``),
        made on first use and kept: the linear start's coordinate system and Gauss–Newton's
        matrix of one handle set share it, 0.2 ms less a new set (issue 20). The coordinate
        system's node graph is part of this one (a block of this matrix plus the rotation
        smoothing over the graph's edges, which E_reg couples already); on the horse's sets
        both graphs give the same order."""
        if self._node_order is None:
            node_of = np.arange(self.n) // 12
            self._node_order = node_graph_order(self.indptr, self.entry_row, node_of)
        return self._node_order

    @property
    def elimination(self) -> RBlockElimination:
        """The index maps that eliminate the R blocks (made on first use, kept)."""
        if self._elimination is None:
            self._elimination = RBlockElimination(self)
        return self._elimination

    def positions_of(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Indices into the data array of the entries (rows, cols) (upper triangle, in pattern)."""
        return np.searchsorted(self._keys, cols.astype(np.int64) * self.n + rows)

    def mask_data(
        self, eliminated: np.ndarray, damping_weight: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """Index arrays that depend on the eliminated set only (cached for the last one).

        ``eliminated`` (n,) bool; ``damping_weight`` (12,) the damping D per unknown of a node.
        Returns (the positions of the held unknowns' entries, their diagonal positions, the
        free diagonal positions, D on the free unknowns).
        """
        key = eliminated.tobytes()
        if self._mask_key != key:
            free = ~eliminated
            self._mask_key = key
            self._mask_cache = (
                np.flatnonzero(eliminated[self.entry_row] | eliminated[self.entry_col]),
                self.diag_positions[eliminated],  # their diagonal
                self.diag_positions[free],  # free diagonal
                np.tile(damping_weight, self.n // 12)[free],
            )
        return self._mask_cache


def add_gram(
    indptr: np.ndarray, entry_row: np.ndarray, jacobian: sp.spmatrix
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The union of an upper-triangular CSC pattern (``indptr``, ``entry_row``, n columns) and
    the pattern of JᵀJ's upper triangle (J = ``jacobian``, n columns): the union's rows and
    column pointers, where each of the pattern's entries went, and JᵀJ's values in the union
    (``merge_gram``)."""
    jacobian = sp.csr_matrix(jacobian)
    if not jacobian.has_canonical_format:
        # Sorted, and no column twice in a row (the pairs of a repeated column would miss
        # their cross term).
        jacobian = jacobian.copy()
        jacobian.sum_duplicates()
    return merge_gram(np.asarray(indptr, dtype=np.int64), np.asarray(entry_row, np.int64),
                      np.asarray(jacobian.indptr, np.int64),
                      np.asarray(jacobian.indices, np.int64), jacobian.data,
                      len(indptr) - 1)  # fmt: skip


@nb.njit(cache=True)
def merge_gram(indptr, entry_row, j_indptr, j_indices, j_data, n):  # noqa: C901 - one pass
    """The union of a CSC pattern (``indptr``, ``entry_row``: rows ascending per column, n
    columns) and the upper triangle of JᵀJ (J the canonical CSR ``j_indptr``, ``j_indices``,
    ``j_data``), column by column with a marker per row: column j of JᵀJ by Gustavson's
    product (the rows r of J through j, each row's entries up to j: JᵀJ_ij = Σ_r J_ri J_rj,
    summed in the order of r), only each column's few new rows sorted. Returns the union's
    rows and column pointers, where each old entry went, and JᵀJ's values per union entry.
    Issue 20: 0.60 against 0.95 ms on the horse's 32 handles for the same bytes as listing
    every pair of every row first and bucketing them by column (the previous
    ``gram_entries`` + ``merge_columns``)."""
    rows_j = len(j_indptr) - 1
    # J by columns: for column j, the rows r holding it (ascending) and that entry's place.
    start = np.zeros(n + 1, dtype=np.int64)
    for p in range(len(j_indices)):
        start[j_indices[p] + 1] += 1
    for j in range(n):
        start[j + 1] += start[j]
    fill = start[:-1].copy()
    by_row = np.empty(len(j_indices), dtype=np.int64)
    by_place = np.empty(len(j_indices), dtype=np.int64)
    for r in range(rows_j):
        for p in range(j_indptr[r], j_indptr[r + 1]):
            c = j_indices[p]
            by_row[fill[c]] = r
            by_place[fill[c]] = p
            fill[c] += 1
    bound = len(entry_row)
    for j in range(n):  # the union has at most the old entries plus every pair
        for b in range(start[j], start[j + 1]):
            r = by_row[b]
            bound += by_place[b] - j_indptr[r] + 1
    out_rows = np.empty(bound, dtype=np.int64)
    gram = np.zeros(bound)
    out_indptr = np.zeros(n + 1, dtype=np.int64)
    moved = np.empty(len(entry_row), dtype=np.int64)
    # A row's state in the current column: −1 none, −2 an old row, −3 a new row, −4 an old
    # row a product lands on.
    slot = np.full(n, -1, dtype=np.int64)
    acc = np.zeros(n)  # the column's sums, by row
    extra = np.empty(n, dtype=np.int64)
    out = 0
    for j in range(n):
        for p in range(indptr[j], indptr[j + 1]):
            slot[entry_row[p]] = -2
        added = 0
        for b in range(start[j], start[j + 1]):
            r = by_row[b]
            value = j_data[by_place[b]]
            for q in range(j_indptr[r], by_place[b] + 1):
                i = j_indices[q]
                if slot[i] == -1:
                    slot[i] = -3
                    extra[added] = i
                    added += 1
                    acc[i] = 0.0
                elif slot[i] == -2:
                    slot[i] = -4  # an old row with a product
                    acc[i] = 0.0
                acc[i] += j_data[q] * value
        for a in range(1, added):  # insertion sort of the column's few new rows, in place
            r = extra[a]
            b = a - 1
            while b >= 0 and extra[b] > r:
                extra[b + 1] = extra[b]
                b -= 1
            extra[b + 1] = r
        p, q = indptr[j], 0
        while p < indptr[j + 1] or q < added:
            if q == added or (p < indptr[j + 1] and entry_row[p] < extra[q]):
                row = entry_row[p]
                moved[p] = out
                p += 1
            else:
                row = extra[q]
                q += 1
            out_rows[out] = row
            if slot[row] != -2:  # a product landed here
                gram[out] = acc[row]
            slot[row] = -1
            out += 1
        out_indptr[j + 1] = out
    return out_rows[:out], out_indptr, moved, gram[:out]


class UpperFactor:
    """One factorisation (ordering included) of the symmetric positive definite A whose upper
    triangle is the CSC (``indptr``, ``rows``, ``values``), by the first available backend
    (``available_backends``), for solves with any number of right-hand sides; ``ok`` is False
    when it failed. For a system whose matrix is fixed while its right-hand side changes (the
    linear start's, kept per handle set: ``GraphSolver``): CHOLMOD's supernodal factorisation
    with its analysis took 1.4 ms on the horse's 800-unknown coordinate system against qdldl's
    2.1 ms, a solve with three right-hand sides a tenth of that. ``node_of`` (n,), optional,
    non-decreasing: the node of every unknown; the direct CHOLMOD then orders node by node
    (``node_ordering``: 1.0 against 1.4 ms with its AMD, issue 20), in ``node_order`` (m,)
    when given (``JtJPattern.node_order``)."""

    def __init__(self, indptr: np.ndarray, rows: np.ndarray, values: np.ndarray,
                 node_of: np.ndarray | None = None,
                 node_order: np.ndarray | None = None) -> None:  # fmt: skip
        n = len(indptr) - 1
        self.n = n
        self.ok = True
        self.backend = available_backends()[0]
        self._direct = None
        if self.backend == "cholmod" and _DIRECT:
            perm = (None if node_of is None or n == 0
                    else node_ordering(indptr, rows, node_of, node_order))  # fmt: skip
            self._direct = _direct.DirectFactor(indptr, rows, perm)
            self.ok = self._direct.factorize(values)
            return
        if self.backend == "cholmod":
            cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
            matrix = _cvx_spmatrix(_cvx_matrix(values), _cvx_matrix(np.asarray(rows, np.int64)),
                                   _cvx_matrix(cols), (n, n))  # fmt: skip
            saved = dict(_cholmod.options)
            _cholmod.options.clear()
            _cholmod.options.update({"supernodal": 2, "postorder": True})
            try:
                self._factor = _cholmod.symbolic(matrix, uplo="U")
                _cholmod.numeric(matrix, self._factor)
            except (ArithmeticError, ValueError):
                self.ok = False
            finally:
                _cholmod.options.clear()
                _cholmod.options.update(saved)
            return
        matrix = sp.csc_matrix((values, rows, indptr), shape=(n, n))
        try:
            self._solver = qdldl.Solver(matrix, upper=True)
        except (ValueError, RuntimeError):
            self.ok = False

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """X (n, k) with A X = ``rhs`` (n, k); only when ``ok``."""
        if self._direct is not None:
            return self._direct.solve(rhs)
        if self.backend == "cholmod":
            solution = _cvx_matrix(np.asarray(rhs, dtype=np.float64))
            _cholmod.solve(self._factor, solution)
            return np.array(solution).reshape(rhs.shape)
        return np.column_stack([self._solver.solve(np.ascontiguousarray(b)) for b in rhs.T])


def node_ordering(indptr: np.ndarray, rows: np.ndarray, node_of: np.ndarray,
                  node_order: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """A fill-reducing ordering of the unknowns of an upper-triangular CSC pattern (``indptr``,
    ``rows``) that keeps each node's unknowns together: AMD (CHOLMOD's ``cholmod_l_amd``) on
    the node graph (nodes i ≤ j joined when an entry couples their unknowns; ``node_of`` (n,)
    the node of every unknown, non-decreasing), each node's unknowns in their own order at the
    node's place. ``node_order``, optional: the nodes' order, when known
    (``JtJPattern.node_order``), instead of AMD on this pattern's node graph. perm (n,):
    unknown perm[k] goes k-th (CHOLMOD's convention); only with the direct CHOLMOD
    (``core.solver.cholmod``).

    With 32 soft handles on the horse (2,400 unknowns, 200 nodes) the analysis with this
    ordering alone skips CHOLMOD's AMD on the whole matrix (issue 20), for a factor as sparse.
    """
    node_of = np.ascontiguousarray(node_of, dtype=np.int64)
    m = int(node_of[-1]) + 1 if len(node_of) else 0
    if node_order is None:
        node_order = node_graph_order(indptr, rows, node_of)
    start = np.searchsorted(node_of, np.arange(m + 1))
    size = np.diff(start)[node_order]
    shift = start[node_order] - (np.cumsum(size) - size)  # a node's first unknown less its place
    return np.repeat(shift, size) + np.arange(len(node_of))


def node_graph_order(indptr: np.ndarray, rows: np.ndarray, node_of: np.ndarray) -> np.ndarray:
    """(m,) AMD's order (``cholmod_l_amd``) of the node graph of an upper-triangular CSC
    pattern whose unknowns belong to the nodes ``node_of`` (non-decreasing, ``_node_graph``)."""
    node_of = np.ascontiguousarray(node_of, dtype=np.int64)
    m = int(node_of[-1]) + 1 if len(node_of) else 0
    node_indptr, node_rows = _node_graph(np.asarray(indptr, dtype=np.int64),
                                         np.asarray(rows, dtype=np.int64), node_of, m)  # fmt: skip
    return _direct.amd_order(node_indptr, node_rows)


@nb.njit(cache=True)
def _node_graph(indptr, rows, node_of, m):
    """The node graph's upper-triangular CSC pattern (rows ascending) of an upper-triangular
    pattern whose unknowns belong to nodes ``node_of`` (non-decreasing): node i ≤ j has an
    entry when some entry couples an unknown of i with one of j."""
    n = len(indptr) - 1
    mark = np.full(m, -1, dtype=np.int64)
    out_ptr = np.zeros(m + 1, dtype=np.int64)
    out_rows = np.empty(min(len(rows), m * m), dtype=np.int64)
    count = 0
    j = 0
    for node in range(m):
        first = count
        while j < n and node_of[j] == node:
            for p in range(indptr[j], indptr[j + 1]):
                other = node_of[rows[p]]
                if mark[other] != node:
                    mark[other] = node
                    out_rows[count] = other
                    count += 1
            j += 1
        out_rows[first:count] = np.sort(out_rows[first:count])
        out_ptr[node + 1] = count
    return out_ptr, out_rows[:count]


def solve_upper(
    indptr: np.ndarray, rows: np.ndarray, values: np.ndarray, rhs: np.ndarray
) -> np.ndarray | None:
    """Solve A X = ``rhs`` (n, k) by one ``UpperFactor`` of A (the symmetric positive definite
    matrix whose upper triangle is the CSC ``indptr``, ``rows``, ``values``); None when it
    cannot be factorised."""
    factor = UpperFactor(indptr, rows, values)
    return factor.solve(rhs) if factor.ok else None


class Factorisation:
    """A factorisation of matrices with one ``JtJPattern``: the R blocks are eliminated densely
    (``core.solver.elimination``), and the remaining system S is factorised by the backend;
    the ordering and symbolic factorisation of S are made on the first ``factor_and_solve``,
    later calls only refactorise numerically.

    ``backend``: ``"cholmod"`` (supernodal LLᵀ; the default when cvxopt is installed) or
    ``"qdldl"`` (LDLᵀ; the default otherwise). Each is deterministic: the same matrix and
    right-hand side give the same bytes; the two agree to round-off (about 1e-13 relative).
    """

    def __init__(self, pattern: JtJPattern, backend: str | None = None) -> None:
        self.pattern = pattern
        self.backend = available_backends()[0] if backend is None else backend
        if self.backend not in available_backends():
            raise ValueError(f"factorisation backend {self.backend!r} is not available")
        self.elimination = pattern.elimination
        self._lower, self._w = self.elimination.blocks()
        self.solver: qdldl.Solver | None = None
        self._matrix = None  # CHOLMOD: the cvxopt matrix of S (fixed structure, values replaced)
        self._symbolic = None  # CHOLMOD: the factor (symbolic analysis kept, numeric redone)
        self._direct: _direct.DirectFactor | None = None  # the same, called directly

    def factor_and_solve(self, data: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        """Factorise the matrix with values ``data`` (nnz,) and solve for ``rhs`` (n,).

        None when the factorisation fails or the solution is not finite (then the next call
        starts symbolically again)."""
        if self.elimination.ne == 0:  # nothing eliminated: S is the matrix itself
            s_data = data
        else:
            s_data = self.elimination.reduce(data, self._lower, self._w)
        if s_data is None:
            return None
        if self.backend == "cholmod":
            factorised = self._cholmod_factor(s_data)
        else:
            factorised = self._qdldl_factor(s_data)
        if not factorised:
            return None
        step = self.solve(rhs)
        return step if np.all(np.isfinite(step)) else None

    def _qdldl_factor(self, s_data: np.ndarray) -> bool:
        elimination = self.elimination
        nk = elimination.nk
        matrix = sp.csc_matrix(
            (s_data, elimination.s_indices, elimination.s_indptr), shape=(nk, nk)
        )
        try:
            if self.solver is None:
                self.solver = qdldl.Solver(matrix, upper=True)
            else:
                self.solver.update(matrix, upper=True)
        except (ValueError, RuntimeError):
            self.solver = None
            return False
        return True

    def _cholmod_factor(self, s_data: np.ndarray) -> bool:
        if _DIRECT:
            if self._direct is None:
                elimination = self.elimination
                perm = None
                if elimination.ne == 0:  # S is the whole matrix: keep each node's 12 together
                    perm = node_ordering(elimination.s_indptr, elimination.s_indices,
                                         np.arange(elimination.nk) // 12,
                                         self.pattern.node_order)  # fmt: skip
                self._direct = _direct.DirectFactor(elimination.s_indptr, elimination.s_indices,
                                                    perm)  # fmt: skip
            if self._direct.factorize(s_data):
                return True
            self._direct = None  # as below: the next call starts symbolically again
            return False
        values = _cvx_matrix(s_data)
        try:
            if self._symbolic is None:
                elimination = self.elimination
                self._matrix = _cvx_spmatrix(
                    values,
                    _cvx_matrix(elimination.s_indices.astype(np.int64)),
                    _cvx_matrix(elimination.s_entry_col.astype(np.int64)),
                    (elimination.nk, elimination.nk),
                )
                saved = dict(_cholmod.options)
                _cholmod.options.clear()
                _cholmod.options.update({"supernodal": 2, "postorder": True})
                try:
                    self._symbolic = _cholmod.symbolic(self._matrix, uplo="U")
                finally:
                    _cholmod.options.clear()
                    _cholmod.options.update(saved)
            else:
                self._matrix.V = values
            _cholmod.numeric(self._matrix, self._symbolic)
        except (ArithmeticError, ValueError):
            self._symbolic = None
            return False
        return True

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A solve with the last factorisation: the R blocks' triangular solves around S's
        (skipped when nothing is eliminated: then S's solution is the solution, the same
        bytes without the two passes' overhead, once per conjugate-gradient iteration)."""
        elimination = self.elimination
        nothing = elimination.ne == 0
        if nothing:
            reduced = np.array(rhs, dtype=np.float64)
        else:
            y, reduced = elimination.forward(rhs, self._lower, self._w)
        if self._direct is not None:
            kept = self._direct.solve(reduced)
        elif self.backend == "cholmod":
            solution = _cvx_matrix(reduced)
            _cholmod.solve(self._symbolic, solution)
            kept = np.array(solution).ravel()
        else:
            kept = self.solver.solve(reduced)
        return kept if nothing else elimination.backward(y, kept, self._lower, self._w)
