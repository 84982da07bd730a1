"""The energy F = w_reg E_reg + w_rot E_rot (+ w_con E_con) and its Gauss–Newton terms (paper §3).

Unknowns: the 12 numbers of every node, x[12i : 12i + 9] = R_i row by row, x[12i + 9 : 12i + 12]
= T_i. Over the d directed graph edges i → l with g_il = P_l − P_i, the m nodes with columns
c1, c2, c3 of R_i and the h soft handles, E_reg and E_rot are *means*, so that the weights mean
the same at 200 and 2,000 nodes (issue 12), and E_con is a *sum*, so that a handle pulls as hard
whether it is alone or one of 2,000 held vertices (issue 17; ``econ="per-handle"``)::

    E_reg = 1/d Σ_i Σ_{l ∈ N(i)} ‖R_i g_il + P_i + T_i − (P_l + T_l)‖² / ‖g_il‖²  (regularisation)
    E_rot = 1/m Σ_i (c1·c2)² + (c1·c3)² + (c2·c3)² + (c1·c1 − 1)² + (c2·c2 − 1)² + (c3·c3 − 1)²
            (with ``scale_rigidity`` λ ≠ 1 its uniform-scale part weighed by λ: ``rotation_energy``)
    E_con = Σ_c ‖ṽ_c − q_c‖²            (soft handles, ṽ_c the blended point: ``core.handles``)

``econ="mean"`` (sessions of the first format) keeps the earlier E_con = 1/h Σ_c ‖ṽ_c − q_c‖²,
under which holding a large region weakens every moved handle (1,465 held vertices left three
landmarks of the femur 0.75–1.41 mm short of a 12 mm move).

The paper's (Sumner's) sums are these without the means and without the 1/‖g_il‖²: there an
edge's residual counts by its length squared, so long edges (smooth, coarse regions) dominate
and short ones (detail) hardly matter, and more nodes shift the balance of the three terms.
Measured on the captured horse poses (``edgedeform compare --poses``, docs/QUALITY.md) the
relative (strain) form is much closer to the truth.

The plain sums stay as the setting ``energy = "sums"`` (``ENERGY_RULES``): sessions written
before the scale-free energy (2026-12-15, commit 138e363) were solved with them, and read as
they were written (``core.session``), they give the mesh they gave then. Only three factors
differ: E_reg's row scale (``regularisation_jacobian``), ``rotation_weight`` and
``constraint_weight``.

E_reg and E_con are *linear* least squares in x (f = J x − g): their parts of JᵀJ and Jᵀf are
built once per graph / handle set. E_rot is the only non-linear term: one kernel,
``_rotation_kernel``, gives its energy, its part of Jᵀf and its 9×9 JᵀJ block per node.

Everything here is in the solver's units (lengths divided by the bounding-box diagonal; the
conversion is ``core.solver.graph_solver.GraphSolver``'s alone).
"""

from __future__ import annotations

import numba as nb
import numpy as np
import scipy.sparse as sp
from edgedeform.core.handles import SoftHandles
from edgedeform.core.options import ECON_MODES, ENERGY_RULES


def identity_transforms(m: int) -> np.ndarray:
    """Unknown vector (12m,) of identity transforms: R_i = I, T_i = 0."""
    x = np.zeros((m, 12))
    x[:, [0, 4, 8]] = 1.0
    return x.ravel()


def split_transforms(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (m, 3, 3), T (m, 3)) from the unknown vector (12m,)."""
    blocks = x.reshape(-1, 12)
    return blocks[:, :9].reshape(-1, 3, 3).copy(), blocks[:, 9:].copy()


# Modes of ``_rotation_kernel``.
ENERGY, GRADIENT, GRADIENT_AND_MATRIX = 0, 1, 2


def regularisation_jacobian(
    positions: np.ndarray, edges: np.ndarray, *, energy: str
) -> tuple[sp.csr_matrix, np.ndarray]:
    """E_reg as a linear least-squares problem: J_reg (3d, 12m) and g (3d,), E_reg = ‖J_reg x − g‖².

    ``positions`` (m, 3) are the rest node positions P, ``edges`` (e, 2) the undirected graph
    edges; both directions i → l enter (d = 2e). Row 3k + a of edge k = (i → l) is the a-th
    component of R_i g_il + P_i + T_i − (P_l + T_l) with the constant part moved to g:
    J x = R_i g_il + T_i − T_l and g = P_l − P_i = g_il; every row of edge k is then divided by
    ‖g_il‖ √d (the module's mean relative form) when ``energy`` is "scale-free"; with "sums"
    (the paper's plain sum) the rows are left as they are.
    """
    m = len(positions)
    source = np.concatenate([edges[:, 0], edges[:, 1]])
    target = np.concatenate([edges[:, 1], edges[:, 0]])
    g = positions[target] - positions[source]  # (d, 3)
    d = len(source)
    rows = np.arange(3 * d).reshape(d, 3)
    # Row 3e + a: R_i[a, b] · g_b (b = 0..2), + T_i[a], − T_l[a].
    r_cols = 12 * source[:, None, None] + 3 * np.arange(3)[None, :, None] + np.arange(3)
    cols = np.concatenate(
        [r_cols.reshape(d, 9), 12 * source[:, None] + 9 + np.arange(3),
         12 * target[:, None] + 9 + np.arange(3)], axis=1,
    )  # fmt: skip
    vals = np.concatenate(
        [np.repeat(g[:, None, :], 3, axis=1).reshape(d, 9), np.ones((d, 3)), -np.ones((d, 3))],
        axis=1,
    )
    row_ids = np.concatenate([np.repeat(rows, 3, axis=1), rows, rows], axis=1)
    if _plain_sums(energy):
        jacobian = sp.csr_matrix(
            (vals.ravel(), (row_ids.ravel(), cols.ravel())), shape=(3 * d, 12 * m)
        )
        return jacobian, g.ravel()
    # 1 / (‖g_il‖ √d) per edge; coincident nodes (never made by the graph builders) get the
    # weight of the shortest real edge instead of an infinite one.
    length = np.linalg.norm(g, axis=1)
    positive = length[length > 0]
    floor = positive.min() if len(positive) else 1.0
    row_scale = 1.0 / (np.maximum(length, floor) * np.sqrt(max(d, 1)))
    vals = vals * row_scale[:, None]
    jacobian = sp.csr_matrix((vals.ravel(), (row_ids.ravel(), cols.ravel())), shape=(3 * d, 12 * m))
    return jacobian, (g * row_scale[:, None]).ravel()


def step_scale(positions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per unknown (12m,), what a unit step moves a point by, in the problem's length unit.

    A step of T_i moves node i by itself (1); a step δ of an entry of R_i moves the points that
    node i carries, at distance up to r_i = max_l ‖g_il‖ (its longest graph edge), by up to
    |δ| r_i. So ``max |d ∘ step_scale|`` is a step's largest displacement — the step test in
    length units, the same for a node with short edges (detail) and long ones.
    """
    m = len(positions)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    length = np.linalg.norm(positions[edges[:, 1]] - positions[edges[:, 0]], axis=1)
    radius = np.zeros(m)
    np.maximum.at(radius, edges[:, 0], length)
    np.maximum.at(radius, edges[:, 1], length)
    return np.column_stack([np.repeat(radius[:, None], 9, axis=1), np.ones((m, 3))]).ravel()


def _plain_sums(energy: str) -> bool:
    """True for the paper's plain sums, False for the scale-free means (the two ENERGY_RULES)."""
    if energy not in ENERGY_RULES:
        raise ValueError(f"unknown energy rule {energy!r}")  # options.py checks it first
    return energy == "sums"


def rotation_weight(w_rot: float, m: int, *, energy: str) -> float:
    """The factor of the plain sum Σ_i in w_rot E_rot: w_rot / m (E_rot is a mean over nodes);
    w_rot itself under the "sums" rule."""
    return w_rot if _plain_sums(energy) else w_rot / max(int(m), 1)


def constraint_weight(w_con: float, handles: SoftHandles, *, energy: str, econ: str) -> float:
    """The factor of the plain sum Σ_c in w_con E_con: w_con under the "sums" rule and under
    ``econ="per-handle"`` (a sum over the handles: a handle's pull does not depend on how many
    others exist), w_con / h under ``econ="mean"`` (version 1's mean over them)."""
    if econ not in ECON_MODES:
        raise ValueError(f"unknown E_con normalisation {econ!r}")  # options.py checks it first
    if _plain_sums(energy) or econ == "per-handle":
        return float(w_con)
    return w_con / max(handles.count, 1)


def constraint_normal_equations(handles: SoftHandles, weight: float) -> sp.csr_matrix:
    """E_con's constant part of JᵀJ: weight · J_conᵀ J_con (12m, 12m) for a handle set
    (``weight`` the factor of the plain sum, ``constraint_weight``)."""
    return weight * (handles.jacobian.T @ handles.jacobian)


def constraint_pull(handles: SoftHandles, targets: np.ndarray, weight: float) -> np.ndarray:
    """E_con's target-dependent part of −Jᵀf at x = 0: weight · J_conᵀ (q − offset) (12m,).

    ``targets`` (3h,) are the handle targets q in solver units, ``weight`` the factor of the
    plain sum (``constraint_weight``).
    """
    return weight * (handles.jacobian.T @ (targets - handles.offset))


@nb.njit(cache=True)
def sum_of_squares(v):
    """Σ v_k² of a 1-D array, serially (see ``energy``: no threaded BLAS dot)."""
    total = 0.0
    for value in v:
        total += value * value
    return total


@nb.njit(cache=True, inline="always")
def _rotation_residuals(x, b, scale, res):
    """The E_rot residuals of the node whose R starts at x[b] (R row by row), into res (7,):
    c1·c2, c1·c3, c2·c3, then with ``scale`` λ = 1 (the paper's) c_k·c_k − 1 (k = 1..3) and
    res[6] = 0; with any other λ the split c_k·c_k − s² (k = 1..3, s² = Σ_k c_k·c_k / 3) and
    res[6] = √(3λ) (s² − 1) (``rotation_energy``)."""
    # Column k of R_i is (x[b + k], x[b + 3 + k], x[b + 6 + k]).
    res[0] = x[b] * x[b + 1] + x[b + 3] * x[b + 4] + x[b + 6] * x[b + 7]
    res[1] = x[b] * x[b + 2] + x[b + 3] * x[b + 5] + x[b + 6] * x[b + 8]
    res[2] = x[b + 1] * x[b + 2] + x[b + 4] * x[b + 5] + x[b + 7] * x[b + 8]
    n1 = x[b] * x[b] + x[b + 3] * x[b + 3] + x[b + 6] * x[b + 6]
    n2 = x[b + 1] * x[b + 1] + x[b + 4] * x[b + 4] + x[b + 7] * x[b + 7]
    n3 = x[b + 2] * x[b + 2] + x[b + 5] * x[b + 5] + x[b + 8] * x[b + 8]
    if scale == 1.0:  # the paper's terms, computed as they always were (the same bytes)
        res[3] = n1 - 1.0
        res[4] = n2 - 1.0
        res[5] = n3 - 1.0
        res[6] = 0.0
        return
    s2 = (n1 + n2 + n3) / 3.0
    res[3] = n1 - s2
    res[4] = n2 - s2
    res[5] = n3 - s2
    res[6] = np.sqrt(3.0 * scale) * (s2 - 1.0)


@nb.njit(cache=True, inline="always")
def _rotation_jacobian(x, b, scale, jac):
    """jac (7, 9)[row, 3a + k] = d residual_row / d R[a, k] of the node at x[b]
    (``_rotation_residuals``); with λ = 1 the entries that are always zero are left as they
    are (zero)."""
    iso = np.sqrt(3.0 * scale) * 2.0 / 3.0
    for a in range(3):
        c1 = x[b + 3 * a]
        c2 = x[b + 3 * a + 1]
        c3 = x[b + 3 * a + 2]
        jac[0, 3 * a] = c2
        jac[0, 3 * a + 1] = c1
        jac[1, 3 * a] = c3
        jac[1, 3 * a + 2] = c1
        jac[2, 3 * a + 1] = c3
        jac[2, 3 * a + 2] = c2
        if scale == 1.0:
            jac[3, 3 * a] = 2.0 * c1
            jac[4, 3 * a + 1] = 2.0 * c2
            jac[5, 3 * a + 2] = 2.0 * c3
            continue
        # d(c_j·c_j − s²)/d R[a, k] = 2 c_k[a] (δ_jk − 1/3); d(s² − 1)/d R[a, k] = 2 c_k[a] / 3.
        for k in range(3):
            c = x[b + 3 * a + k]
            for j in range(3):
                jac[3 + j, 3 * a + k] = 2.0 * c * ((1.0 if j == k else 0.0) - 1.0 / 3.0)
            jac[6, 3 * a + k] = iso * c


@nb.njit(cache=True)
def _rotation_kernel(x, w_rot, scale, gradient, data, rot_positions, mode):
    """The one E_rot kernel, node by node (x (12m,) the unknowns, ``scale`` λ the weight of the
    uniform-scale part, ``rotation_energy``).

    - ``mode == ENERGY``: returns E_rot(x), unweighted; ``gradient`` and ``data`` are untouched.
    - ``mode >= GRADIENT``: adds w_rot J_rotᵀ f_rot to ``gradient`` (12m,) and returns 0;
    - ``mode == GRADIENT_AND_MATRIX``: also adds w_rot J_rotᵀ J_rot, the upper triangle of each
      node's 9×9 R block, to ``data`` at ``rot_positions`` (m, 45) (``pattern.JtJPattern``).
    """
    res = np.empty(7)
    jac = np.zeros((7, 9))
    rows = 6 if scale == 1.0 else 7  # λ = 1: the paper's six residuals
    total = 0.0
    for i in range(len(x) // 12):
        b = 12 * i
        _rotation_residuals(x, b, scale, res)
        if mode == ENERGY:
            total += (
                res[0] * res[0]
                + res[1] * res[1]
                + res[2] * res[2]
                + res[3] * res[3]
                + res[4] * res[4]
                + res[5] * res[5]
            )
            if rows == 7:
                total += res[6] * res[6]
            continue
        _rotation_jacobian(x, b, scale, jac)
        for p in range(9):
            s = 0.0
            for r in range(rows):
                s += jac[r, p] * res[r]
            gradient[b + p] += w_rot * s
        if mode != GRADIENT_AND_MATRIX:
            continue
        k = 0
        for p in range(9):
            for q in range(p, 9):
                s = 0.0
                for r in range(rows):
                    s += jac[r, p] * jac[r, q]
                data[rot_positions[i, k]] += w_rot * s
                k += 1
    return total


_NO_DATA = np.zeros(0)
_NO_POSITIONS = np.zeros((0, 45), dtype=np.int64)


def rotation_energy(x: np.ndarray, scale: float) -> float:
    """m E_rot(x): the plain sum over the nodes, unweighted (x (12m,) the unknowns).

    With n_k = c_k·c_k and s² = (n_1 + n_2 + n_3) / 3 the paper's length terms split exactly
    into a shape part and a uniform-scale part, Σ_k (n_k − 1)² = Σ_k (n_k − s²)² + 3 (s² − 1)²;
    ``scale`` λ (the setting ``scale_rigidity``) weighs the second::

        E_rot,i = (c1·c2)² + (c1·c3)² + (c2·c3)² + Σ_k (n_k − s²)² + 3λ (s² − 1)²

    λ = 1 is the paper's E_rot (computed with its own six residuals, the same bytes); λ = 0
    is as-similar-as-possible: a node may grow or shrink uniformly (growth, breathing, another
    body's proportions) but not shear or stretch one way.
    """
    return _rotation_kernel(x, 1.0, scale, _NO_DATA, _NO_DATA, _NO_POSITIONS, ENERGY)


def add_rotation_gradient(x: np.ndarray, w_rot: float, scale: float, gradient: np.ndarray) -> None:
    """gradient (12m,) += w_rot J_rotᵀ f_rot at x (``scale`` λ: ``rotation_energy``)."""
    _rotation_kernel(x, w_rot, scale, gradient, _NO_DATA, _NO_POSITIONS, GRADIENT)


def add_rotation_matrix(
    x: np.ndarray, w_rot: float, scale: float, data: np.ndarray, rot_positions: np.ndarray
) -> None:
    """data (nnz,) += w_rot J_rotᵀ J_rot at x, the upper 9×9 block per node at rot_positions
    (``scale`` λ: ``rotation_energy``)."""
    scratch = np.zeros(len(x))
    _rotation_kernel(x, w_rot, scale, scratch, data, rot_positions, GRADIENT_AND_MATRIX)


def energy(
    x: np.ndarray,
    j_reg: sp.csr_matrix,
    g_reg: np.ndarray,
    w_reg: float,
    w_rot: float,
    handles: SoftHandles | None,
    targets: np.ndarray | None,
    con_weight: float,
    *,
    energy: str,
    scale: float,
) -> float:
    """F(x) = w_reg ‖J_reg x − g‖² + w_rot E_rot(x) [+ w_con E_con(x)]: under the "scale-free"
    rule E_reg and E_rot are means (``rotation_weight``; J_reg already carries E_reg's), plain
    sums under "sums"; ``con_weight`` is the factor of E_con's plain sum
    (``constraint_weight``); ``scale`` λ weighs E_rot's uniform-scale part
    (``rotation_energy``)."""
    f_reg = j_reg @ x - g_reg
    # Not f_reg @ f_reg: BLAS's threaded dot waits for a second thread, which on a busy
    # two-core machine cost milliseconds per call (the line search calls this often).
    w_rot_sum = rotation_weight(w_rot, len(x) // 12, energy=energy)
    total = w_reg * sum_of_squares(f_reg) + w_rot_sum * rotation_energy(x, scale)
    if handles is not None:
        f_con = handles.jacobian @ x + handles.offset - targets
        total += con_weight * sum_of_squares(f_con)
    return float(total)
