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

from core.solver.pattern import Factorisation, JtJPattern

_MU_MIN = 1e-9
_MU_MAX = 1e12
_BACKTRACKS = 6
# Try a step with the last factorisation before refactorising (see ``gauss_newton``).
_CHORD_STEPS = True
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
    chord_steps: int = 0  # accepted steps that reused the last factorisation
    assembly_ms: float = 0.0  # gradient and JᵀJ
    factor_ms: float = 0.0  # factorisations (with their triangular solve)
    chord_ms: float = 0.0  # triangular solves of chord steps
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


def gauss_newton(
    problem: Problem,
    x0: np.ndarray,
    eliminated: np.ndarray,
    epsilon: float,
    max_iterations: int,
    stop_when: str = "all",
) -> tuple[np.ndarray, SolveStats]:
    """Minimise F from x0 (already carrying the constraint values) over the free unknowns.

    The first iteration factorises JᵀJ + μ·s·D at x0. Later iterations first try the step with
    the last factor kept (a chord step: a triangular solve instead of a factorisation, the
    costly part on large graphs) and keep it when it lowers F; otherwise JᵀJ is refactorised at
    the current x. When the stopping tests hold after a chord step, one more exact step is taken
    before stopping, so the end point is as accurate as with exact steps only. Factors are never
    carried over from an earlier solve: the result depends on x0 and the constraints only.

    ``x0`` (12m,), ``eliminated`` (12m,) bool. Returns the new unknown vector (12m,) and the
    statistics.
    """
    start = time.perf_counter()
    clock = time.perf_counter
    timers = {"assembly": 0.0, "factor": 0.0, "chord": 0.0, "energy": 0.0}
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
    damped = factorisations = chord_steps = 0
    reason = "max-iterations"
    iterations = 0
    last_step: tuple[float | None, float | None] = (None, None)  # (F_{k−1}, ‖d_k‖_∞)
    chord_ready = False  # the factorisation holds one made in this solve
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
        accepted = chord = False
        if chord_ready:
            # A chord step: the last factor kept (a triangular solve instead of a
            # factorisation), taken when it lowers F.
            t = clock()
            step = factorisation.solve(-gradient)
            step[eliminated] = 0.0
            timers["chord"] += clock() - t
            t = clock()
            candidate = x + step
            candidate_energy = problem.energy(candidate)
            timers["energy"] += clock() - t
            chord = bool(np.isfinite(candidate_energy) and candidate_energy <= energy)
            accepted = chord
        if not accepted:
            t = clock()
            base = problem.matrix(x)
            base[entry_held] = 0.0
            base[held_diagonal] = 1.0
            diagonal_scale = float(np.mean(base[pattern.diag_positions]))
            timers["assembly"] += clock() - t
            while mu <= _MU_MAX:
                t = clock()
                data = base.copy()
                data[free_diagonal] += mu * diagonal_scale * damping_weight
                step = factorisation.factor_and_solve(data, -gradient)
                factorisations += 1
                timers["factor"] += clock() - t
                chord_ready = step is not None and _CHORD_STEPS
                if step is not None:
                    step[eliminated] = 0.0
                    # Backtrack along the Gauss–Newton direction (cheap: no refactorisation)
                    # before falling back to a more damped system.
                    t = clock()
                    for _ in range(_BACKTRACKS):
                        candidate = x + step
                        candidate_energy = problem.energy(candidate)
                        if np.isfinite(candidate_energy) and candidate_energy <= energy:
                            accepted = True
                            break
                        step *= 0.5
                    timers["energy"] += clock() - t
                    if accepted:
                        break
                mu *= 10.0
                damped += 1
        if not accepted:
            reason = "no-descent"
            break
        iterations += 1
        chord_steps += chord
        previous = energy
        x, energy = candidate, candidate_energy
        energies.append(energy)
        mu = max(mu / 10.0, _MU_MIN)
        last_step = (previous, float(np.max(np.abs(step) * problem.step_scale)))
        # The tests known right after the step (the gradient at the new x comes next).
        stop = stopping_test(stop_when, epsilon, energy, *last_step)
        if chord and stop is not None:
            # Converged on chord steps: take one exact step before stopping, so that the end
            # point is as accurate as with exact steps only (their last steps converge much
            # faster).
            chord_ready = False
            last_step = (None, None)
            continue
        if stop_when == "any" and stop is not None:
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
        chord_steps=chord_steps,
        assembly_ms=timers["assembly"] * 1e3,
        factor_ms=timers["factor"] * 1e3,
        chord_ms=timers["chord"] * 1e3,
        energy_ms=timers["energy"] * 1e3,
    )
    return x, stats
