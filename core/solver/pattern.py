"""The sparsity pattern of JᵀJ and its LDLᵀ factorisation (qdldl), symbolic once, numeric often.

The pattern of JᵀJ is fixed for a graph (and a soft-handle set), whatever the constraints:
constrained unknowns are eliminated by replacing their rows and columns with the identity
(d = 0 there), so the fill-reducing ordering (AMD) and the symbolic factorisation are computed
once, and only the numeric factorisation is redone, every iteration and every drag. The pattern
is the union of the linear terms' entries (E_reg, E_con), each node's 9×9 R block (E_rot) and the
diagonal (the damping), upper triangle only, CSC.
"""

from __future__ import annotations

import numpy as np
import qdldl
import scipy.sparse as sp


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
        pattern = sp.csc_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(n, n))
        pattern.sum_duplicates()
        pattern.sort_indices()
        self.indptr = pattern.indptr.copy()
        self.indices = pattern.indices.copy()
        self.entry_col = np.repeat(np.arange(n), np.diff(self.indptr))
        self.entry_row = self.indices.copy()
        self._keys = self.entry_col.astype(np.int64) * n + self.entry_row
        self.base_data = np.zeros(len(self._keys))
        self.base_data[self.positions_of(a_upper.row, a_upper.col)] += a_upper.data
        upper = (rot_rows <= rot_cols)[0]
        self.rot_positions = self.positions_of(rot_rows[:, upper], rot_cols[:, upper])
        self.diag_positions = self.positions_of(np.arange(n), np.arange(n))
        self._mask_key: bytes | None = None
        self._mask_cache: tuple[np.ndarray, ...] = ()

    def positions_of(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Indices into the data array of the entries (rows, cols) (upper triangle, in pattern)."""
        return np.searchsorted(self._keys, cols.astype(np.int64) * self.n + rows)

    def mask_data(
        self, eliminated: np.ndarray, damping_weight: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """Index arrays that depend on the eliminated set only (cached for the last one).

        ``eliminated`` (n,) bool; ``damping_weight`` (12,) the damping D per unknown of a node.
        Returns (held entries (nnz,) bool, their diagonal positions, the free diagonal
        positions, D on the free unknowns).
        """
        key = eliminated.tobytes()
        if self._mask_key != key:
            free = ~eliminated
            self._mask_key = key
            self._mask_cache = (
                eliminated[self.entry_row] | eliminated[self.entry_col],  # held entries
                self.diag_positions[eliminated],  # their diagonal
                self.diag_positions[free],  # free diagonal
                np.tile(damping_weight, self.n // 12)[free],
            )
        return self._mask_cache


class Factorisation:
    """LDLᵀ of matrices with one ``JtJPattern``: the ordering and symbolic factorisation are
    made on the first ``factor_and_solve``, later calls only refactorise numerically."""

    def __init__(self, pattern: JtJPattern) -> None:
        self.pattern = pattern
        self.solver: qdldl.Solver | None = None

    def factor_and_solve(self, data: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        """Factorise the matrix with values ``data`` (nnz,) and solve for ``rhs`` (n,).

        None when the factorisation fails or the solution is not finite (then the next call
        starts symbolically again)."""
        n = self.pattern.n
        matrix = sp.csc_matrix((data, self.pattern.indices, self.pattern.indptr), shape=(n, n))
        try:
            if self.solver is None:
                self.solver = qdldl.Solver(matrix, upper=True)
            else:
                self.solver.update(matrix, upper=True)
            step = self.solver.solve(rhs)
        except (ValueError, RuntimeError):
            self.solver = None
            return None
        return step if np.all(np.isfinite(step)) else None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A triangular solve with the last factorisation (a chord step)."""
        return self.solver.solve(rhs)
