"""An independent check of strict priority, with no null space.

:func:`solve_lexicographic` solves the same hierarchy the textbook way: level
``p`` is an ordinary constrained QP over the full vector ``x``::

    min  1/2 ||A_p x - b_p||^2 + 1/2 ||w_p||^2
    s.t. C_p x - d_p <= w_p,  w_p >= 0,
         A_j x = A_j x^(p-1)                 for every higher level j,
         C_j x <= max(d_j + w_j, C_j x^(p-1)) for every higher level j,

where ``x^(p-1)`` is this method's own answer after level ``p-1``. The optimum
of a level's equality residual ``A_j x`` and of its slack ``w_j`` is unique
(the cost is strictly convex in them), so holding those values is exactly
"never degrade a higher level". There is no regularisation and no rank
threshold; the QPs are written in cvxpy and solved by DAQP with its default
tolerances (Clarabel is tried when DAQP fails; any cvxpy QP solver can be
chosen). Its own accuracy is about 1e-6 relative, which bounds how closely
it can confirm a solution.

:func:`compare_levels` returns the per-level differences of the residual norms
between a :class:`~hompc.HierarchicalSolution` and this reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from hompc.backends import QPFailure
from hompc.backends.cvxpy_backend import solve_problem
from hompc.errors import SolverError
from hompc.task import as_levels

__all__ = ["ReferenceLevel", "solve_lexicographic", "compare_levels"]


@dataclass
class ReferenceLevel:
    """Per-level residual norms of the reference solution (at its final x)."""

    name: str
    eq_residual: float
    ineq_violation: float


def solve_lexicographic(
    levels, *, hold_tolerance: float = 1e-10, solver: str = "DAQP"
) -> tuple[np.ndarray, list[ReferenceLevel]]:
    """Solve a hierarchy as a sequence of explicitly constrained QPs.

    Args:
        levels: as for :func:`hompc.solve_hierarchical`.
        hold_tolerance: absolute slack on held inequality rows.
        solver: the cvxpy QP solver.

    Returns:
        ``(x, reports)``: the final point and one :class:`ReferenceLevel` per level.

    Raises:
        SolverError: a level's QP did not reach an optimal status.
    """
    levs = as_levels(levels)
    tasks = [lev.stacked().dense() for lev in levs]
    n = levs[0].n
    x_prev = np.zeros(n)
    for p, task in enumerate(tasks):
        x = cp.Variable(n)
        cost = 0.0 * cp.sum(x)
        constraints = []
        if task.n_eq:
            cost = cost + 0.5 * cp.sum_squares(task.A @ x - task.b)
        if task.n_ineq:
            w = cp.Variable(task.n_ineq)
            cost = cost + 0.5 * cp.sum_squares(w)
            constraints += [task.C @ x - task.d <= w, w >= 0]
        for j in range(p):
            hj = tasks[j]
            if hj.n_eq:
                constraints.append(hj.A @ x == hj.A @ x_prev)
            if hj.n_ineq:
                bound = np.maximum(hj.d + hj.ineq_violation(x_prev), hj.C @ x_prev)
                constraints.append(hj.C @ x <= bound + hold_tolerance)
        if not (task.n_eq or task.n_ineq):
            continue
        problem = cp.Problem(cp.Minimize(cost), constraints)
        try:
            solve_problem(problem, f"reference level {p}", solver)
        except QPFailure as exc:
            try:  # a second, interior-point opinion before giving up
                solve_problem(problem, f"reference level {p}", "CLARABEL")
            except QPFailure as exc2:
                raise SolverError(f"{exc}; {exc2}", level=p, tasks=levs[p].names, backend="reference") from None
        x_prev = np.asarray(x.value, dtype=float)
    reports = [
        ReferenceLevel(
            name=lev.name,
            eq_residual=float(np.linalg.norm(t.eq_residual(x_prev))),
            ineq_violation=float(np.linalg.norm(t.ineq_violation(x_prev))),
        )
        for lev, t in zip(levs, tasks)
    ]
    return x_prev, reports


def compare_levels(solution, reference: list[ReferenceLevel]) -> np.ndarray:
    """Per-level ``max(|eq residual diff|, |inequality violation diff|)``.

    Args:
        solution: a :class:`~hompc.HierarchicalSolution`.
        reference: the reports of :func:`solve_lexicographic` on the same levels.

    Returns:
        (m,) array of absolute disagreements, one per level.
    """
    if len(solution.levels) != len(reference):
        raise ValueError(f"{len(solution.levels)} levels in the solution but {len(reference)} in the reference")
    return np.array(
        [
            max(abs(s.eq_residual - r.eq_residual), abs(s.ineq_violation - r.ineq_violation))
            for s, r in zip(solution.levels, reference)
        ]
    )


def solution_scale(solution) -> float:
    """``1 + max level residual + ||x||``: the yardstick for relative comparisons."""
    worst = max((max(r.eq_residual, r.ineq_violation) for r in solution.levels), default=0.0)
    return 1.0 + worst + float(np.linalg.norm(solution.x))


def level_disagreement(a, b) -> float:
    """Largest per-level residual difference of two solutions, relative to their scale."""
    diff = max(
        max(abs(x.eq_residual - y.eq_residual), abs(x.ineq_violation - y.ineq_violation))
        for x, y in zip(a.levels, b.levels)
    )
    return diff / max(solution_scale(a), solution_scale(b))


def sigma_limit(tasks, sigmas=(1e-8, 1e-9), rtol: float = 1e-6, backend="quadprog"):
    """The hierarchical solution at ``sigmas[-1]`` if it has converged in sigma, else ``None``.

    The reference of :func:`solve_lexicographic` has no regularisation: it is
    the limit ``sigma -> 0`` of eq. (9). Some hierarchies have a level whose
    optimum is attained only far away (a constraint nearly orthogonal to the
    free directions); there ``sigma`` decides how far the solver goes, and no
    finite ``sigma`` matches the limit. Those return ``None``, and so do
    hierarchies on which the backend fails at the tiny ``sigma`` (the level
    Hessians are then nearly singular; quadprog can report inconsistent
    constraints or return a point that the solver layer rejects).
    """
    from hompc.hqp import solve_hierarchical

    try:
        sols = [solve_hierarchical(tasks, backend=backend, sigma=s) for s in sigmas]
    except SolverError:
        return None
    for a, b in zip(sols, sols[1:]):
        if level_disagreement(a, b) > rtol:
            return None
    return sols[-1]


@dataclass
class RandomCheck:
    """Summary of :func:`check_random_hierarchies`."""

    cases: int
    levels: int
    worst_backends: float
    worst_reference: float
    sigma_sensitive: int
    worst_drift: float
    seconds: float


def check_random_hierarchies(cases: int = 200, seed: int = 0, backends=("quadprog", "cvxpy")) -> RandomCheck:
    """Solve random hierarchies with every backend and with the reference.

    Returns the worst relative per-level disagreement between the backends (at
    the default ``sigma``), the worst between the sigma-converged quadprog
    solution (:func:`sigma_limit`) and :func:`solve_lexicographic`, how many
    cases were sigma-sensitive (not compared with the reference), and the worst
    relative :meth:`~hompc.HierarchicalSolution.priority_drift`.
    """
    import time

    from hompc.hqp import solve_hierarchical
    from hompc.random_tasks import build, random_spec

    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    worst_b = worst_r = worst_d = 0.0
    n_levels = sensitive = 0
    for _ in range(cases):
        tasks = build(random_spec(rng))
        n_levels += len(tasks)
        sols = [solve_hierarchical(tasks, backend=be) for be in backends]
        for s in sols[1:]:
            worst_b = max(worst_b, level_disagreement(sols[0], s))
        worst_d = max(worst_d, max(s.priority_drift() / solution_scale(s) for s in sols))
        lim = sigma_limit(tasks)
        if lim is None:
            sensitive += 1
            continue
        _, ref = solve_lexicographic(tasks)
        worst_r = max(worst_r, float(compare_levels(lim, ref).max()) / solution_scale(lim))
    return RandomCheck(cases, n_levels, worst_b, worst_r, sensitive, worst_d, time.perf_counter() - t0)
