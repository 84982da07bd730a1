"""Gauss–Newton with backtracking and Levenberg–Marquardt damping (paper §3, Eq. 5–6).

Each iteration solves (Eq. 6, damped)::

    (JᵀJ + μ·s·D) d = −Jᵀf,    x_{k+1} = x_k + d

with s the mean diagonal of JᵀJ's free block and D = ``_DAMPING_WEIGHT`` per unknown (1e4 on the
R entries, 1 on T): among equally good steps — the rotations about a single handle that cost no
energy — it prefers the one that leaves R alone. μ starts tiny (it only guards against the
singular directions of an under-constrained graph). A step that does not lower F is halved a few
times (backtracking); when that fails too, or the factorisation fails, μ grows tenfold
(Levenberg–Marquardt fallback). So F never increases and nothing becomes NaN.

The stopping tests are ``stopping_test``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from edgedeform.core.solver.pattern import Factorisation, JtJPattern
from edgedeform.core.solver.pcg import preconditioned_cg, symmetric_product

# μ starts at _MU_MIN, grows tenfold per failed step and falls back tenfold per accepted one.
# μ·s·D acts as a trust region in the flat valleys of many soft handles (rotations nearly free
# of energy, s inflated by E_con's per-handle weight): at 1e-9 it damped the steps there to a
# fraction of the Gauss–Newton step, and cold solves with 32 handles on the horse poses crept
# (47 iterations median, most at the limit of 50, up to 2 % of the diagonal short of the
# minimiser); at 1e-12 they need 6 (issue 20, docs/BENCHMARKS.md).
_MU_MIN = 1e-12
_MU_MAX = 1e12
_BACKTRACKS = 6
# Solve the steps after the first by conjugate gradients preconditioned by the kept factor
# (see ``gauss_newton``), to this relative residual, in at most this many iterations.
_KEPT_FACTOR_STEPS = True
_CG_TOLERANCE = 1e-2
_CG_ITERATIONS = 8
# After a refactorised step that moved less than this (in the problem's length unit, the step
# test's measure), the kept factor is tried again (until such a try fails): the iterate, and
# with it JᵀJ, hardly moves any more. On the 32-soft-handle cold solves of the horse poses it
# took the last one to three iterations off the factorisation (about 15 % less CPU time a
# solve; issue 20).
_KEPT_RETRY_STEP = 3e-3
# D, the damping per unknown of a node (R entries, then T): among equally good steps — the
# rotations about a single handle that cost no energy — prefer the one that leaves R alone, so a
# mesh dragged by one node with nothing fixed translates instead of also turning.
_DAMPING_WEIGHT = np.r_[np.full(9, 1e4), np.ones(3)]
STOP_RULES = ("all", "any")


@dataclass(frozen=True)
class SolveStats:
    """What one ``solve`` did."""

    iterations: int
    energy: float
    initial_energy: float
    stop_reason: str
    damped_steps: int
    solve_ms: float
    energies: tuple[float, ...]
    factorisations: int = 0  # numeric LDLᵀ factorisations of JᵀJ + μD
    kept_factor_steps: int = 0  # accepted steps solved with the kept factor (no factorisation)
    cg_iterations: int = 0  # conjugate-gradient iterations of those steps (one solve each)
    assembly_ms: float = 0.0  # gradient and JᵀJ
    factor_ms: float = 0.0  # factorisations (with their triangular solve)
    cg_ms: float = 0.0  # conjugate gradients with the kept factor
    energy_ms: float = 0.0  # energy evaluations (line search)


class Problem(Protocol):
    """What the loop needs of a least-squares problem (``GraphSolver`` is one)."""

    pattern: JtJPattern
    factorisation: Factorisation
    step_scale: np.ndarray  # (n,) displacement per unit step of each unknown (the step test)

    def energy(self, x: np.ndarray) -> float: ...
    def gradient(self, x: np.ndarray) -> np.ndarray: ...
    def matrix(self, x: np.ndarray) -> np.ndarray: ...


def stopping_test(
    stop_when: str,
    epsilon: float,
    energy: float,
    previous: float | None = None,
    step_size: float | None = None,
    gradient_norm: float | None = None,
) -> str | None:
    """The paper's three stopping tests (ε the tolerance, F_k = ``energy``)::

        |F_k − F_{k−1}| < ε (1 + F_k)               "energy"    (needs ``previous`` = F_{k−1})
        ‖d_k‖_∞          < ε^{1/2} (1 + ‖d_k‖_∞)     "step"      (needs ``step_size`` = ‖d_k‖_∞)

    ``gauss_newton`` measures ‖d_k‖_∞ in displacement (``Problem.step_scale``: an R entry's step
    times the node's longest edge), so a step that turns nodes without moving anything by more
    than ε^{1/2} of the length unit counts as small. Measured on R entries themselves, cold
    solves with many soft handles (issue 12: 32 handles on the horse poses) crept along a flat
    valley of Gauss–Newton's linear convergence — energy settled to 1e-9, translations to 1e-6,
    R entries still moving 1e-3 per step — until the iteration limit.
        ‖∇F‖_∞           < ε^{1/3} (1 + F_k)         "gradient"  (needs ``gradient_norm``)

    Returns why to stop, or None. ``stop_when="any"`` is the paper's rule: the first test that
    holds ("energy", "step", "gradient"). ``"all"`` (the default of ``GraphSolver``) is Gill,
    Murray and Wright's, where these tests come from: "converged" when all three hold; with "any"
    the loose gradient test (ε^{1/3} = 0.01 at ε = 1e-6) ends solves with rotations still 1e-3
    off. An energy or step test without its quantity fails. Under "all" a missing gradient
    test counts as holding: right after a step, "converged" then means "converged if the
    gradient test at the new point holds too" (the loop checks that next). Besides, a gradient
    below ε (1 + F_k) is "stationary" (e.g. a warm start that already is the solution).
    """
    energy_small = previous is not None and abs(previous - energy) < epsilon * (1.0 + energy)
    step_small = step_size is not None and step_size < np.sqrt(epsilon) * (1.0 + step_size)
    gradient_small = gradient_norm is not None and (
        gradient_norm < epsilon ** (1.0 / 3.0) * (1.0 + energy)
    )
    if stop_when == "any":
        for reason, holds in (
            ("energy", energy_small),
            ("step", step_small),
            ("gradient", gradient_small),
        ):
            if holds:
                return reason
    elif energy_small and step_small and (gradient_small or gradient_norm is None):
        return "converged"
    if gradient_norm is not None and gradient_norm < epsilon * (1.0 + energy):
        return "stationary"
    return None


def _damped(base: np.ndarray, free_diagonal: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """A copy of JᵀJ's data ``base`` with μ·s·D (``shift``) added on the free diagonal."""
    data = base.copy()
    data[free_diagonal] += shift
    return data


def _backtrack(
    problem: Problem, x: np.ndarray, step: np.ndarray, energy: float, eliminated: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """(x + s, F(x + s), s) for the first s of step, step/2, step/4, … (``_BACKTRACKS`` tries)
    that does not raise F above ``energy``, or None — a cheap fallback, no refactorisation,
    before a more damped system. The held unknowns' entries of ``step`` are zeroed first."""
    step[eliminated] = 0.0
    for _ in range(_BACKTRACKS):
        candidate = x + step
        candidate_energy = problem.energy(candidate)
        if np.isfinite(candidate_energy) and candidate_energy <= energy:
            return candidate, candidate_energy, step
        step = 0.5 * step
    return None


def gauss_newton(
    problem: Problem,
    x0: np.ndarray,
    eliminated: np.ndarray,
    epsilon: float,
    max_iterations: int,
    stop_when: str = "all",
    kept_factor: bool = True,
) -> tuple[np.ndarray, SolveStats]:
    """Minimise F from x0 (already carrying the constraint values) over the free unknowns.

    The first iteration factorises JᵀJ + μ·s·D at x0. Later iterations solve their system
    (JᵀJ at the current x) by conjugate gradients preconditioned by that factor
    (``core.solver.pcg``: a few triangular solves instead of a numeric factorisation, the
    costly part on large graphs) to a relative residual of ``_CG_TOLERANCE`` — or to a
    predicted gradient the "stationary" test would accept — so every step is a Gauss–Newton
    step to that tolerance, and no extra exact step is needed before stopping. When the
    iterations do not get there within ``_CG_ITERATIONS``, or the step does not lower F, JᵀJ is
    refactorised at the current x, and so is it at the later iterations of the solve (the
    matrix then changes too fast for a kept factor: a cold solve turning parts far) until a
    refactorised step moves less than ``_KEPT_RETRY_STEP``; then the factor just made is tried
    again. A warm drag update thus costs one numeric factorisation. Factors are never carried
    over from an earlier solve: the result depends on x0 and the constraints only.
    ``kept_factor=False`` starts as if a kept-factor try had failed (refactorising until a step
    is small): a cold solve, whose first try failed on every horse pose with 32 soft handles
    (issue 20), so it only cost time (eight conjugate-gradient iterations) for the step then
    made anyway.

    ``x0`` (12m,), ``eliminated`` (12m,) bool. Returns the new unknown vector (12m,) and the
    statistics.
    """
    start = time.perf_counter()
    clock = time.perf_counter
    timers = {"assembly": 0.0, "factor": 0.0, "cg": 0.0, "energy": 0.0}
    pattern, factorisation = problem.pattern, problem.factorisation
    x = np.array(x0, dtype=np.float64)
    free = ~eliminated
    entry_held, held_diagonal, free_diagonal, damping_weight = pattern.mask_data(
        eliminated, _DAMPING_WEIGHT
    )
    energy = problem.energy(x)
    energies = [energy]
    initial = energy
    mu = _MU_MIN
    damped = factorisations = kept_steps = cg_iterations = 0
    reason = "max-iterations"
    iterations = 0
    last_step: tuple[float | None, float | None] = (None, None)  # (F_{k−1}, ‖d_k‖_∞)
    factor_ready = False  # the factorisation holds one made in this solve
    # Until a kept-factor step fails: then the matrix changes too fast from one iterate to the
    # next (a cold solve turning parts far), and the iterations refactorise until a step is
    # small (``_KEPT_RETRY_STEP``).
    kept_factor_fits = _KEPT_FACTOR_STEPS and kept_factor
    retry = True  # the kept factor may be tried again after a small step, until such a try fails
    retrying = False  # the next kept-factor try is such a retry
    product = np.empty(pattern.n)
    if stop_when not in STOP_RULES:
        raise ValueError("stop_when must be 'all' or 'any'")
    if not free.any():
        reason = "no-free-unknowns"
        max_iterations = 0
    for _ in range(max_iterations):
        t = clock()
        gradient = problem.gradient(x)
        gradient[eliminated] = 0.0
        timers["assembly"] += clock() - t
        gradient_norm = float(np.max(np.abs(2.0 * gradient)))
        stop = stopping_test(stop_when, epsilon, energy, *last_step, gradient_norm)
        if stop is not None:
            reason = stop
            break
        t = clock()
        base = problem.matrix(x)
        base[entry_held] = 0.0
        base[held_diagonal] = 1.0
        diagonal_scale = float(np.mean(base[pattern.diag_positions]))
        timers["assembly"] += clock() - t
        accepted = kept = False
        if factor_ready and kept_factor_fits:
            # The system at x, solved with the kept factor as the preconditioner.
            t = clock()
            data = _damped(base, free_diagonal, mu * diagonal_scale * damping_weight)

            def multiply(v: np.ndarray, data: np.ndarray = data) -> np.ndarray:
                symmetric_product(pattern.indptr, pattern.indices, data, v, product)
                return product

            # Beyond a predicted gradient that the "stationary" test would accept, a more
            # accurate step changes nothing the stopping tests can see.
            step, used = preconditioned_cg(
                multiply, factorisation.solve, -gradient, _CG_TOLERANCE, _CG_ITERATIONS,
                enough=0.5 * epsilon * (1.0 + energy),
            )  # fmt: skip
            cg_iterations += used
            timers["cg"] += clock() - t
            if step is not None:
                t = clock()
                found = _backtrack(problem, x, step, energy, eliminated)
                timers["energy"] += clock() - t
                if found is not None:
                    candidate, candidate_energy, step = found
                    accepted = kept = True
            # A failed try after a small step ends the tries (each costs CG iterations).
            retry = retry and (accepted or not retrying)
            retrying = False
            kept_factor_fits = accepted
        if not accepted:
            while mu <= _MU_MAX:
                t = clock()
                data = _damped(base, free_diagonal, mu * diagonal_scale * damping_weight)
                step = factorisation.factor_and_solve(data, -gradient)
                factorisations += 1
                timers["factor"] += clock() - t
                factor_ready = step is not None
                if step is not None:
                    t = clock()
                    found = _backtrack(problem, x, step, energy, eliminated)
                    timers["energy"] += clock() - t
                    if found is not None:
                        candidate, candidate_energy, step = found
                        accepted = True
                        break
                mu *= 10.0
                damped += 1
        if not accepted:
            reason = "no-descent"
            break
        iterations += 1
        kept_steps += kept
        previous = energy
        x, energy = candidate, candidate_energy
        energies.append(energy)
        mu = max(mu / 10.0, _MU_MIN)
        last_step = (previous, float(np.max(np.abs(step) * problem.step_scale)))
        if not kept and retry and last_step[1] < _KEPT_RETRY_STEP:
            kept_factor_fits = retrying = _KEPT_FACTOR_STEPS
        if stop_when == "any":
            # The tests known right after the step (the gradient at the new x comes next).
            stop = stopping_test(stop_when, epsilon, energy, *last_step)
            if stop is not None:
                reason = stop
                break
    stats = SolveStats(
        iterations=iterations,
        energy=energy,
        initial_energy=initial,
        stop_reason=reason,
        damped_steps=damped,
        solve_ms=(time.perf_counter() - start) * 1e3,
        energies=tuple(energies),
        factorisations=factorisations,
        kept_factor_steps=kept_steps,
        cg_iterations=cg_iterations,
        assembly_ms=timers["assembly"] * 1e3,
        factor_ms=timers["factor"] * 1e3,
        cg_ms=timers["cg"] * 1e3,
        energy_ms=timers["energy"] * 1e3,
    )
    return x, stats
