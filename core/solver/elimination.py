"""Block elimination of the rotation unknowns: JᵀJ's R blocks out, a third-size system left.

Order the unknowns as d (the 9 R entries of every node whose R meets no other node's R in
JᵀJ) and k (the rest: every T, and the R of nodes that blend into a soft handle, whose E_con
rows tie several nodes' R together). E_rot and E_reg touch R_i only together with R_i itself,
T_i and its neighbours' T_j, so the d-d block is block diagonal, one 9×9 block D_i per node::

    [ D   B ] [x_d]   [r_d]        S = C − Bᵀ D⁻¹ B      (the Schur complement)
    [ Bᵀ  C ] [x_k] = [r_k]        S x_k = r_k − Bᵀ D⁻¹ r_d,   x_d = D⁻¹ (r_d − B x_k)

Each D_i is factorised densely (Cholesky, D_i = L_i L_iᵀ) and W_i = L_i⁻¹ B_i kept, so that
Bᵀ D⁻¹ B = Σ_i W_iᵀ W_i; S, a quarter of the unknowns when there are no soft handles (every T),
goes to the sparse Cholesky (``core.solver.pattern.Factorisation``). A fill-reducing ordering
of the whole matrix eliminates the R unknowns first too; done here with dense 9×9 kernels it
skips the sparse factorisation's bookkeeping for a thousand tiny supernodes (measured on the
horse: factorisation and solve 7.3 ms against CHOLMOD's 9.2 ms on the whole matrix at 1,000
nodes, 21 against 24 ms at 2,000), and every later solve — the conjugate-gradient steps use one
each — runs its sparse part on the small system (0.6 against 0.75 ms at 1,000 nodes). The
sparsity patterns of S, B and the index maps depend on JᵀJ's pattern only
(``RBlockElimination``, made once per pattern). When soft handles tie most nodes' R together,
nothing is eliminated (S is the whole matrix).

Eliminated (held) unknowns need nothing special: their rows and columns are the identity.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from edgedeform.core.unique import unique_ints


class RBlockElimination:
    """Index maps for eliminating the R blocks of ``pattern`` (a ``JtJPattern``).

    Attributes
    ----------
    kept : (nk,) the unknowns of the reduced system, in order.
    block_unknowns : (ne, 9) the eliminated unknowns, node block by node block.
    s_indptr, s_indices : CSC upper-triangle pattern of S (nk × nk).
    """

    def __init__(self, pattern, shortcut: bool = True) -> None:
        n = pattern.n
        rows, cols = pattern.entry_row, pattern.entry_col
        node_of = np.arange(n) // 12
        is_rotation = np.arange(n) % 12 < 9
        # Nodes whose R meets another node's R (soft handles) keep their R in S.
        coupled = _coupled_nodes(rows, cols, n // 12)
        if 9 * np.count_nonzero(~coupled) < n // 2:
            # Soft handles tie most nodes' R together: S would be nearly the whole matrix, and
            # the sparse factorisation does better on its own.
            coupled[:] = True
            if shortcut:
                self._nothing_eliminated(pattern)
                return
        nodes = np.flatnonzero(~coupled)
        eliminated = is_rotation & ~coupled[node_of]
        self.kept = np.flatnonzero(~eliminated)
        self.block_unknowns = 12 * nodes[:, None] + np.arange(9)
        nk, ne = len(self.kept), len(nodes)
        kept_index = np.full(n, -1, dtype=np.int64)
        kept_index[self.kept] = np.arange(nk)
        block_of = np.full(n // 12, -1, dtype=np.int64)
        block_of[nodes] = np.arange(ne)

        # D_i: the full 9×9 block of every eliminated node, as positions of the upper triangle.
        r, c = np.meshgrid(np.arange(9), np.arange(9), indexing="ij")
        lo, hi = np.minimum(r, c).ravel(), np.maximum(r, c).ravel()
        base = 12 * nodes[:, None]
        self.d_positions = pattern.positions_of(base + lo, base + hi).reshape(ne, 9, 9)

        # B_i: the entries between node i's R (row 0..8) and kept unknowns, either triangle.
        row_d = eliminated[rows] & ~eliminated[cols]
        col_d = eliminated[cols] & ~eliminated[rows]
        d_unknown = np.concatenate([rows[row_d], cols[col_d]])
        k_unknown = kept_index[np.concatenate([cols[row_d], rows[col_d]])]
        position = np.concatenate([np.flatnonzero(row_d), np.flatnonzero(col_d)])
        block = block_of[node_of[d_unknown]]
        # The kept columns each block couples to, sorted: block e owns
        # coupled_columns[column_ptr[e]:column_ptr[e + 1]] (k_e of them).
        keys = unique_ints(block * nk + k_unknown)
        key_block = keys // nk
        self.coupled_columns = keys % nk
        self.column_ptr = np.searchsorted(key_block, np.arange(ne + 1))
        width = np.diff(self.column_ptr)
        # B_i dense, stored transposed (k_e × 9: a column of B_i is contiguous) at b_ptr[e];
        # −1 where the pattern has no entry.
        self.b_ptr = np.concatenate([[0], np.cumsum(9 * width)])
        local = np.searchsorted(keys, block * nk + k_unknown) - self.column_ptr[block]
        self.b_positions = np.full(self.b_ptr[-1], -1, dtype=np.int64)
        self.b_positions[self.b_ptr[block] + 9 * local + d_unknown % 12] = position

        # S: C's entries plus every pair of columns a block couples (Bᵀ D⁻¹ B), upper triangle.
        kept_entry = ~eliminated[rows] & ~eliminated[cols]
        c_rows, c_cols = kept_index[rows[kept_entry]], kept_index[cols[kept_entry]]
        # The pairs (a, b), a ≤ b, of each block's columns, row by row: block e's start at
        # pair_ptr[e], its row a at a·k_e − a(a − 1)/2 from there.
        square = np.concatenate([[0], np.cumsum(width**2)])
        pair_block = np.repeat(np.arange(ne), width**2)
        offset = np.arange(square[-1]) - square[pair_block]
        a_local, b_local = offset // width[pair_block], offset % width[pair_block]
        upper = a_local <= b_local
        pair_block, a_local, b_local = pair_block[upper], a_local[upper], b_local[upper]
        self.pair_ptr = np.concatenate([[0], np.cumsum(width * (width + 1) // 2)])
        first = self.coupled_columns[self.column_ptr[pair_block] + a_local]
        second = self.coupled_columns[self.column_ptr[pair_block] + b_local]
        pair_rows, pair_cols = np.minimum(first, second), np.maximum(first, second)
        s_keys = unique_ints(np.concatenate([c_cols * nk + c_rows, pair_cols * nk + pair_rows]))
        s_cols, s_rows = s_keys // nk, s_keys % nk
        self.s_indices = s_rows
        self.s_indptr = np.searchsorted(s_cols, np.arange(nk + 1))
        self.s_entry_col = s_cols
        self.c_source = np.flatnonzero(kept_entry)
        self.c_target = np.searchsorted(s_keys, c_cols * nk + c_rows)
        self.pair_positions = np.searchsorted(s_keys, pair_cols * nk + pair_rows)
        self.n, self.nk, self.ne = n, nk, ne
        # The kernels stream these per factorisation: 32-bit halves the memory traffic.
        for name in ("d_positions", "b_positions", "pair_positions", "c_source", "c_target"):
            setattr(self, name, getattr(self, name).astype(np.int32))

    def _nothing_eliminated(self, pattern) -> None:
        """The maps when nothing is eliminated: S is the whole matrix, in the pattern's own
        order (what the general construction gives then, without its sorts: a third of a
        32-soft-handle set-up on the horse)."""
        n, nnz = pattern.n, len(pattern.indices)
        empty = np.zeros(0, dtype=np.int64)
        self.kept = np.arange(n)
        self.block_unknowns = np.zeros((0, 9), dtype=np.int64)
        self.d_positions = np.zeros((0, 9, 9), dtype=np.int32)
        self.coupled_columns = empty
        self.column_ptr = np.zeros(1, dtype=np.int64)
        self.b_ptr = np.zeros(1, dtype=np.int64)
        self.b_positions = np.zeros(0, dtype=np.int32)
        self.pair_ptr = np.zeros(1, dtype=np.int64)
        self.pair_positions = np.zeros(0, dtype=np.int32)
        self.s_indices = pattern.indices.astype(np.int64)
        self.s_indptr = pattern.indptr.astype(np.int64)
        self.s_entry_col = pattern.entry_col.astype(np.int64)
        self.c_source = np.arange(nnz, dtype=np.int32)
        self.c_target = np.arange(nnz, dtype=np.int32)
        self.n, self.nk, self.ne = n, n, 0

    def blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Empty (L_i (ne, 9, 9), W_i (flat)) for one factorisation's numeric blocks."""
        return np.empty((self.ne, 9, 9)), np.empty(self.b_ptr[-1])

    def reduce(self, data: np.ndarray, lower: np.ndarray, w: np.ndarray) -> np.ndarray | None:
        """S's data (upper triangle, in ``s_indices`` order) for the matrix with values ``data``
        (the ``JtJPattern`` data array); writes L_i and W_i into ``lower`` and ``w``
        (``blocks``). None when a D_i is not positive definite."""
        s_data = np.empty(len(self.s_indices))
        ok = _reduce(
            data, self.d_positions, self.column_ptr, self.b_ptr, self.b_positions,
            self.pair_ptr, self.pair_positions, self.c_source, self.c_target, s_data, lower, w,
        )  # fmt: skip
        return s_data if ok else None

    def forward(
        self, rhs: np.ndarray, lower: np.ndarray, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(L⁻¹ r_d per block (ne, 9), the reduced right-hand side r_k − Bᵀ D⁻¹ r_d (nk,))."""
        y = rhs[self.block_unknowns]
        reduced = rhs[self.kept]
        _forward(y, reduced, lower, w, self.column_ptr, self.b_ptr, self.coupled_columns)
        return y, reduced

    def backward(
        self, y: np.ndarray, kept_solution: np.ndarray, lower: np.ndarray, w: np.ndarray
    ) -> np.ndarray:
        """The whole solution (n,) from ``forward``'s y and S's solution x_k (nk,)."""
        _backward(y, kept_solution, lower, w, self.column_ptr, self.b_ptr, self.coupled_columns)
        out = np.empty(self.n)
        out[self.kept] = kept_solution
        out[self.block_unknowns] = y
        return out


# W_i is stored transposed: column c of W_i (9 numbers) at w[b_ptr[e] + 9c :]. Every sum runs
# over i = 0..8 in order, so the results are exactly defined; where the kernels handle four
# columns at once, that is only to give the processor four independent sums to overlap.


@nb.njit(cache=True)
def _reduce(data, d_positions, column_ptr, b_ptr, b_positions, pair_ptr, pair_positions,
            c_source, c_target, s_data, lower, w):  # fmt: skip
    """S = C − Σ_i W_iᵀ W_i with D_i = L_i L_iᵀ, W_i = L_i⁻¹ B_i (``RBlockElimination``)."""
    s_data[:] = 0.0
    inverse_pivot = np.empty(9)
    for t in range(len(c_source)):
        s_data[c_target[t]] = data[c_source[t]]
    for e in range(d_positions.shape[0]):
        chol = lower[e]
        for j in range(9):
            acc = data[d_positions[e, j, j]]
            for p in range(j):
                acc -= chol[j, p] * chol[j, p]
            if not acc > 0.0:
                return False
            pivot = np.sqrt(acc)
            chol[j, j] = pivot
            inverse = 1.0 / pivot
            for i in range(j + 1, 9):
                acc = data[d_positions[e, i, j]]
                for p in range(j):
                    acc -= chol[i, p] * chol[j, p]
                chol[i, j] = acc * inverse
        width = column_ptr[e + 1] - column_ptr[e]
        w0 = b_ptr[e]
        for i in range(9):  # the pivots' reciprocals, once (multiplying is cheaper)
            inverse_pivot[i] = 1.0 / chol[i, i]
        # Unsigned offsets: numba then skips its negative-index wrap-around test on every
        # access, which kept these loops from pipelining (the reduction 1.4× faster).
        uw, nine = np.uint64(w0), np.uint64(9)
        for c in range(width):
            col = uw + nine * np.uint64(c)
            for i in range(9):
                ui = np.uint64(i)
                q = b_positions[col + ui]
                acc = data[q] if q >= 0 else 0.0
                for p in range(i):
                    acc -= chol[i, p] * w[col + np.uint64(p)]
                w[col + ui] = acc * inverse_pivot[i]
        p0 = pair_ptr[e]
        for a in range(width):
            wa = uw + nine * np.uint64(a)
            out = p0 + a * width - (a * (a - 1)) // 2 - a  # out + b: the pair (a, b)
            b = a
            while b + 3 < width:
                w1 = uw + nine * np.uint64(b)
                w2, w3, w4 = w1 + nine, w1 + 2 * nine, w1 + 3 * nine
                s1 = s2 = s3 = s4 = 0.0
                for i in range(9):
                    ui = np.uint64(i)
                    value = w[wa + ui]
                    s1 += value * w[w1 + ui]
                    s2 += value * w[w2 + ui]
                    s3 += value * w[w3 + ui]
                    s4 += value * w[w4 + ui]
                s_data[pair_positions[out + b]] -= s1
                s_data[pair_positions[out + b + 1]] -= s2
                s_data[pair_positions[out + b + 2]] -= s3
                s_data[pair_positions[out + b + 3]] -= s4
                b += 4
            while b < width:
                wb = uw + nine * np.uint64(b)
                s1 = 0.0
                for i in range(9):
                    ui = np.uint64(i)
                    s1 += w[wa + ui] * w[wb + ui]
                s_data[pair_positions[out + b]] -= s1
                b += 1
    return True


@nb.njit(cache=True)
def _forward(y, reduced, lower, w, column_ptr, b_ptr, coupled_columns):
    """y_i ← L_i⁻¹ y_i; reduced −= W_iᵀ y_i."""
    nine = np.uint64(9)
    for e in range(y.shape[0]):
        chol = lower[e]
        for i in range(9):
            acc = y[e, i]
            for p in range(i):
                acc -= chol[i, p] * y[e, p]
            y[e, i] = acc / chol[i, i]
        uw = np.uint64(b_ptr[e])
        first = column_ptr[e]
        for c in range(column_ptr[e + 1] - first):
            col = uw + nine * np.uint64(c)
            acc = 0.0
            for i in range(9):
                acc += w[col + np.uint64(i)] * y[e, i]
            reduced[coupled_columns[first + c]] -= acc


@nb.njit(cache=True)
def _backward(y, kept_solution, lower, w, column_ptr, b_ptr, coupled_columns):
    """y_i ← L_i⁻ᵀ (y_i − W_i x_k[columns of i])."""
    nine = np.uint64(9)
    for e in range(y.shape[0]):
        chol = lower[e]
        uw = np.uint64(b_ptr[e])
        first = column_ptr[e]
        for c in range(column_ptr[e + 1] - first):
            value = kept_solution[coupled_columns[first + c]]
            col = uw + nine * np.uint64(c)
            for i in range(9):
                y[e, i] -= w[col + np.uint64(i)] * value
        for i in range(8, -1, -1):
            acc = y[e, i]
            for p in range(i + 1, 9):
                acc -= chol[p, i] * y[e, p]
            y[e, i] = acc / chol[i, i]


@nb.njit(cache=True)
def _coupled_nodes(rows, cols, m):
    """(m,) True for the nodes whose R (unknowns 12i..12i+8) meets another node's R in an
    entry (row, col) of the pattern."""
    # Each unknown's node and kind looked up, not divided out per entry (four integer
    # divisions an entry took 0.3 ms on the horse's 39,000 entries, issue 20).
    node = np.empty(12 * m, dtype=np.int64)
    rotation = np.empty(12 * m, dtype=np.bool_)
    for u in range(12 * m):
        node[u] = u // 12
        rotation[u] = u % 12 < 9
    coupled = np.zeros(m, dtype=np.bool_)
    for t in range(len(rows)):
        r, c = rows[t], cols[t]
        if rotation[r] and rotation[c] and node[r] != node[c]:
            coupled[node[r]] = True
            coupled[node[c]] = True
    return coupled
