"""Gauss–Newton for the node transforms of the deformation graph (paper §3, Eq. 5–6).

Minimises F(x) = w_reg E_reg + w_rot E_rot (+ w_con E_con for soft handles) over the 12 numbers
of every node (R_i row by row, then T_i). Where each part lives:

- ``energy``: E_reg (``regularisation_jacobian``), the one E_rot kernel (energy, Jᵀf, JᵀJ
  blocks), E_con's linear terms (the model itself is ``core.handles``), F (``energy``);
- ``pattern``: the sparsity pattern of JᵀJ (fixed for a graph and a set of soft handles) and
  its factorisation (CHOLMOD or qdldl:
  symbolic once, numeric per factorisation), after ``elimination`` has taken out each node's
  9×9 R block densely (Schur complement);
- ``pcg``: conjugate gradients preconditioned by the kept factor (the steps after the first);
- ``gauss_newton``: the loop (backtracking, Levenberg–Marquardt damping μ·s·D) and the paper's
  three stopping tests (``stopping_test``);
- ``initial_guess``: the cold start that copes with large rotations;
- ``graph_solver``: ``GraphSolver``, the state for one graph, world units at its boundary.
"""

from edgedeform.core.solver.energy import identity_transforms, split_transforms
from edgedeform.core.solver.gauss_newton import SolveStats, stopping_test
from edgedeform.core.solver.graph_solver import GraphSolver

__all__ = ["GraphSolver", "SolveStats", "identity_transforms", "split_transforms", "stopping_test"]
