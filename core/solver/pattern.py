"""The sparsity pattern of JᵀJ and its factorisation, symbolic once, numeric often.

The pattern of JᵀJ is fixed for a graph (and a soft-handle set), whatever the constraints:
constrained unknowns are eliminated by replacing their rows and columns with the identity
(d = 0 there), so the fill-reducing ordering (AMD) and the symbolic factorisation are computed
once, and only the numeric factorisation is redone (once per solve when the kept factor serves
the later steps, ``core.solver.gauss_newton``). The pattern
is the union of the linear terms' entries (E_reg, E_con), each node's 9×9 R block (E_rot) and the
diagonal (the damping), upper triangle only, CSC.

``Factorisation`` first eliminates each node's 9×9 R block densely (``core.solver.elimination``:
the Schur complement S, a quarter of the unknowns without soft handles), then factorises S with
one of two backends, the same system solved to round-off:
``"cholmod"``, CHOLMOD's supernodal Cholesky LLᵀ (BLAS-3 on dense column blocks) through cvxopt,
when cvxopt is installed; otherwise ``"qdldl"``, a plain (column by column) LDLᵀ. Both use the AMD
ordering and keep the symbolic analysis for the pattern's life. The matrix is positive definite
(JᵀJ plus a positive damping, the identity on eliminated unknowns), so Cholesky applies; when
round-off makes a pivot non-positive, both report a failed factorisation and the solver damps
more.
"""

from __future__ import annotations

import numpy as np
import qdldl
import scipy.sparse as sp
from edgedeform.core.solver.elimination import RBlockElimination
from edgedeform.core.unique import unique_ints

try:  # CHOLMOD through cvxopt: optional (pyproject's dependencies); qdldl when absent
    from cvxopt import cholmod as _cholmod
    from cvxopt import matrix as _cvx_matrix
    from cvxopt import spmatrix as _cvx_spmatrix
except ImportError:  # pragma: no cover - exercised where cvxopt is not installed
    _cholmod = None

BACKENDS = ("cholmod", "qdldl")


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
        self.entry_col = self._keys // n
        self.entry_row = self._keys % n
        index = np.int32 if max(len(self._keys), n) < 2**31 - 1 else np.int64  # scipy's rule
        self.indptr = np.searchsorted(self.entry_col, np.arange(n + 1)).astype(index)
        self.indices = self.entry_row.astype(index)
        self.base_data = np.zeros(len(self._keys))
        self.base_data[self.positions_of(a_upper.row, a_upper.col)] += a_upper.data
        upper = (rot_rows <= rot_cols)[0]
        self.rot_positions = self.positions_of(rot_rows[:, upper], rot_cols[:, upper])
        self.diag_positions = self.positions_of(np.arange(n), np.arange(n))
        self._mask_key: bytes | None = None
        self._mask_cache: tuple[np.ndarray, ...] = ()
        self._elimination: RBlockElimination | None = None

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

    def factor_and_solve(self, data: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        """Factorise the matrix with values ``data`` (nnz,) and solve for ``rhs`` (n,).

        None when the factorisation fails or the solution is not finite (then the next call
        starts symbolically again)."""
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
        """A solve with the last factorisation: the R blocks' triangular solves around S's."""
        y, reduced = self.elimination.forward(rhs, self._lower, self._w)
        if self.backend == "cholmod":
            solution = _cvx_matrix(reduced)
            _cholmod.solve(self._symbolic, solution)
            kept = np.array(solution).ravel()
        else:
            kept = self.solver.solve(reduced)
        return self.elimination.backward(y, kept, self._lower, self._w)
