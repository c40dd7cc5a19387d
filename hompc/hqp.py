"""Strict-priority hierarchical QP (eqs. 4-13) and the weighted baseline.

The hierarchy is solved level by level, from the highest priority down. With
``x_bar_0 = 0`` and ``N_0 = I`` (n x n), level ``p`` solves the QP of eq. (8)
for ``z`` (the paper's partial solution ``x_p``) and its slack ``mu_p``, then

* eq. (4): ``x_bar_p = x_bar_{p-1} + N_{p-1} z``;
* eqs. (5)-(7): ``N_p = N_{p-1} Null(A_p N_{p-1})``, the null space taken from
  the SVD with rank ``r = #{sigma_i > tau}``; a level without equalities
  leaves ``N`` unchanged;
* eq. (13): the level's inequality rows join the held stack ``C_bar``,
  bounded by ``d_p + mu_p`` so no lower level can increase their violation.

Equalities of higher levels are kept because every later step moves only
inside ``range(N_p)``. Inequalities are kept by the held rows. Two numerical
guards (see the reproduction notes on eqs. 11-12): held rows get a small
positive tolerance, and held rows that no longer touch a free variable
(``C_bar N = 0``) are dropped, because dense active-set solvers reject
constraint sets that are consistent only to round-off. The held bound is
re-read from the actual solution after each level (``max(bound, C_bar x)``),
so the tolerance cannot compound into infeasibility; how much it let a higher
level worsen is reported by :meth:`HierarchicalSolution.priority_drift` and
bounded by :attr:`LevelReport.drift_bound`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hompc.backends import QPFailure, QPInfeasible, get_backend
from hompc.errors import InfeasibleError, SolverError, TaskError
from hompc.qp import LevelProblem, WeightedProblem
from hompc.task import Level, Task, as_levels

__all__ = [
    "LevelReport",
    "HierarchicalSolution",
    "WeightedSolution",
    "TaskReport",
    "null_space",
    "solve_hierarchical",
    "solve_weighted",
]


def null_space(M: np.ndarray, tau: float = 1e-6) -> tuple[np.ndarray, int]:
    """Eqs. (6)-(7): orthonormal basis of the null space of ``M`` (m, n).

    With ``M = U S V^T`` (singular values decreasing), ``r`` counts the singular
    values above ``tau`` and the basis is the last ``n - r`` columns of ``V``.

    Returns:
        ``(V_null, r)`` with ``V_null`` of shape (n, n - r).
    """
    m, n = M.shape
    if m == 0 or n == 0:
        return np.eye(n), 0
    _, s, Vt = np.linalg.svd(M, full_matrices=True)
    r = int(np.count_nonzero(s > tau))
    return Vt[r:].T.copy(), r


@dataclass
class LevelReport:
    """What happened at one priority level.

    Residuals are norms of the level's stacked (weighted) rows. The ``*_at_level``
    values are taken right after the level was solved; the plain ones at the
    final solution. Strict priority means the two agree.

    ``rank`` is ``r`` of eq. (7) for this level, ``nullspace_dim`` the number of
    columns of ``N_p`` after it; ``held_rows``/``dropped_rows`` count the higher
    inequality rows kept in / dropped from this level's QP; ``hold_tolerance``
    is the relative margin they were held with; ``solver`` names the QP solver
    that answered (empty when the level needed no QP); ``x_partial`` is ``N_{p-1} x_p``
    and ``x_global`` is ``x_bar_p`` of eq. (4).

    ``drift_bound`` is what the algorithm guarantees for this level against
    all lower levels, accumulated while solving: a later step ``dx`` can
    change ``||A_p x - b_p||`` by at most ``tau ||dx||`` (it lies in null-space
    directions whose singular values are below ``tau``), and each held
    inequality row by at most the margin it was held with (or by
    ``drop_tolerance ||c|| ||dx||`` while dropped). :attr:`drift` never exceeds
    it (up to round-off); :meth:`HierarchicalSolution.check_priority` checks.
    """

    index: int
    name: str
    tasks: tuple[str, ...]
    n_eq: int
    n_ineq: int
    eq_residual: float
    ineq_violation: float
    slack: np.ndarray
    eq_residual_at_level: float
    ineq_violation_at_level: float
    rank: int
    nullspace_dim: int
    held_rows: int
    dropped_rows: int
    hold_tolerance: float
    solver: str
    solve_time: float
    x_partial: np.ndarray = field(repr=False)
    x_global: np.ndarray = field(repr=False)
    drift_bound: float = 0.0

    @property
    def drift(self) -> float:
        """How much the levels below *worsened* this level's residual norms (>= 0).

        Lower levels may improve a higher level a little (its regularised
        optimum stops ``O(sigma)`` short of the exact one); that is not drift.
        """
        return max(
            0.0, self.eq_residual - self.eq_residual_at_level, self.ineq_violation - self.ineq_violation_at_level
        )


@dataclass
class HierarchicalSolution:
    """Result of :func:`solve_hierarchical`.

    Attributes:
        x: (n,) the global solution ``x_bar_m``.
        levels: one :class:`LevelReport` per level, highest priority first.
        backend, sigma, tau: the settings used.
        solve_time: wall time of the whole hierarchy, in seconds.
    """

    x: np.ndarray
    levels: list[LevelReport]
    backend: str
    sigma: float
    tau: float
    solve_time: float

    def priority_drift(self) -> float:
        """Largest worsening of any level's residual norms after that level was solved.

        Zero in exact arithmetic: lower levels never degrade a higher optimum.
        In floating point it is bounded per level by
        :attr:`LevelReport.drift_bound` (null-space threshold ``tau`` and hold
        tolerance); :meth:`check_priority` enforces that.
        """
        return max((rep.drift for rep in self.levels), default=0.0)

    def check_priority(self, slack: float = 1e-12) -> None:
        """Raise :class:`SolverError` if any level drifted beyond its guaranteed bound.

        ``slack`` is an absolute allowance for round-off, scaled by
        ``1 + ||x|| + residual``.
        """
        scale = 1.0 + float(np.linalg.norm(self.x))
        for rep in self.levels:
            limit = rep.drift_bound + slack * (scale + rep.eq_residual + rep.ineq_violation)
            if rep.drift > limit:
                raise SolverError(
                    f"strict priority violated: residuals moved by {rep.drift:.3g} after the level "
                    f"was solved; the algorithm guarantees at most {limit:.3g}",
                    level=rep.index,
                    tasks=rep.tasks,
                    backend=self.backend,
                )

    def table(self) -> str:
        """A plain-text table of the per-level report."""
        head = (
            f"{'lvl':>3} {'name':<24} {'eq':>4} {'ineq':>4} {'||Ax-b||':>10} "
            f"{'||max(Cx-d,0)||':>16} {'null':>5} {'ms':>7}"
        )
        rows = [head]
        for r in self.levels:
            rows.append(
                f"{r.index:>3} {r.name[:24]:<24} {r.n_eq:>4} {r.n_ineq:>4} {r.eq_residual:>10.3g} "
                f"{r.ineq_violation:>16.3g} {r.nullspace_dim:>5} {1e3 * r.solve_time:>7.2f}"
            )
        return "\n".join(rows)


def _level_residuals(task: Task, x: np.ndarray) -> tuple[float, float, np.ndarray]:
    slack = task.ineq_violation(x)
    return float(np.linalg.norm(task.eq_residual(x))), float(np.linalg.norm(slack)), slack


def solve_hierarchical(
    levels,
    *,
    backend="quadprog",
    sigma: float = 1e-6,
    tau: float = 1e-6,
    hold_tolerance: float = 1e-9,
    drop_tolerance: float = 1e-10,
    max_hold_tolerance: float = 1e-5,
    fast_paths: bool = True,
) -> HierarchicalSolution:
    """Solve a strict-priority hierarchy of tasks, eqs. (4)-(13).

    Args:
        levels: priorities from the highest down; each item a :class:`Task`, a
            list of tasks sharing the level (stacked, equal weights), or a
            :class:`Level` (stacked with relative weights).
        backend: ``"quadprog"`` (dense, fast), ``"cvxpy"`` (reads like the
            paper), another registered name, or a backend object.
        sigma: regularisation of eq. (9), added to the ``x_p`` block only.
        tau: singular-value threshold of eq. (7).
        hold_tolerance: relative slack ``tol * max(1, |bound|)`` on each held
            higher-priority inequality row (zero reproduces the zero-margin
            trap of dense solvers).
        max_hold_tolerance: if a backend still reports the level's constraints
            as inconsistent (they are consistent by construction, so this is
            round-off), the hold tolerance is multiplied by 100 and the level
            retried, up to this value; the tolerance used is reported.
        fast_paths: solve levels without inequalities in closed form (regularised
            least squares from the SVD that eq. (6) needs anyway) when the answer
            satisfies the held rows; it is then the QP's exact optimum. ``False``
            sends every level to the backend (used to cross-check backends).
        drop_tolerance: a held row ``c`` is dropped when ``||c N|| <=
            drop_tolerance * ||c||``: it no longer touches a free variable.

    Returns:
        A :class:`HierarchicalSolution` with ``x`` and a per-level report.

    Raises:
        TaskError: malformed levels (shapes, empty lists, NaN).
        SolverError: a level's QP failed, or its answer violated the held
            higher-priority rows; the message names the level and its tasks.
    """
    levs = as_levels(levels)
    be = get_backend(backend)
    be_name = getattr(be, "name", type(be).__name__)
    if not (sigma > 0 and np.isfinite(sigma)):
        raise TaskError(f"sigma must be positive and finite (eq. 9 needs Q_p > 0), got {sigma}")
    if not (tau >= 0 and np.isfinite(tau)):
        raise TaskError(f"tau must be non-negative and finite, got {tau}")
    n = levs[0].n
    x_bar = np.zeros(n)
    N = np.eye(n)
    held_C = np.zeros((0, n))
    held_bound = np.zeros(0)
    held_rows_of: list[tuple[int, int, int]] = []  # (level, start, stop) in held stack
    row_allow = np.zeros(0)  # per held row: how much lower levels were allowed to raise it
    eq_held: list[int] = []  # levels whose equalities shaped the null space
    eq_allow = np.zeros(len(levs))  # per level: tau * (length of the later steps)
    stacked: list[Task] = []
    reports: list[LevelReport] = []
    t_start = time.perf_counter()
    for i, lev in enumerate(levs):
        task = lev.stacked()
        stacked.append(task)
        t0 = time.perf_counter()
        nz = N.shape[1]
        n_held = n_drop = 0
        tol_used = 0.0
        solver_used = ""
        svd = None
        dx = np.zeros(n)
        # A level of inequalities that x_bar already satisfies has the unique optimum
        # x_p = 0, mu_p = 0 (its cost sigma/2 ||x_p||^2 + 1/2 ||mu_p||^2 is zero there): no QP.
        needs_qp = task.n_eq > 0 or (task.n_ineq > 0 and bool(np.any(task.C @ x_bar > task.d)))
        if nz > 0 and needs_qp:
            keep = np.zeros(0, dtype=bool)
            if held_C.shape[0]:
                row_norm = np.linalg.norm(held_C, axis=1)
                keep = np.linalg.norm(held_C @ N, axis=1) > drop_tolerance * np.maximum(row_norm, 1e-300)
            n_held = int(np.count_nonzero(keep))
            n_drop = int(keep.size - n_held)
            bound = held_bound[keep]
            tol_used = hold_tolerance
            z = None
            if fast_paths and task.n_ineq == 0:
                # Equalities only: the QP (8) without its inequality block is regularised least
                # squares, solved in closed form from the SVD of A_p N_{p-1} (kept for eq. 6). If
                # that point also satisfies the held rows it is the QP's optimum; otherwise the
                # backend solves the level.
                svd = np.linalg.svd(task.A @ N, full_matrices=True)
                U, sv, Vt = svd
                r = task.A @ x_bar - task.b
                k = sv.size
                z = -(Vt[:k].T @ ((sv / (sv * sv + sigma)) * (U[:, :k].T @ r)))
                if n_held:
                    lhs = held_C[keep] @ (x_bar + N @ z)
                    if np.any(lhs > bound + hold_tolerance * np.maximum(1.0, np.abs(bound))):
                        z = None
                if z is not None:
                    solver_used = "closed form"
            if z is None:
                while True:
                    prob = LevelProblem(
                        A=task.A,
                        b=task.b,
                        C=task.C,
                        d=task.d,
                        x_bar=x_bar,
                        N=N,
                        C_held=held_C[keep],
                        held_bound=bound + tol_used * np.maximum(1.0, np.abs(bound)),
                        sigma=sigma,
                        name=lev.name,
                        index=i,
                    )
                    try:
                        z, _mu = be.solve_level(prob)
                        solver_used = getattr(be, "last_solver", "") or be_name
                        break
                    except QPInfeasible as exc:
                        # The level QP is feasible by construction (z = 0 with a large
                        # slack satisfies every row), so "inconsistent" is round-off:
                        # widen the hold margin and try again, up to max_hold_tolerance.
                        if n_held and 0 < tol_used and tol_used * 100 <= max_hold_tolerance:
                            tol_used *= 100
                            continue
                        failure = exc
                    except QPFailure as exc:
                        failure = exc
                    raise SolverError(
                        f"{failure}; sub-problem had {nz} free variables, {task.n_eq} equality rows, "
                        f"{task.n_ineq} inequality rows and {n_held} held higher-priority rows "
                        f"(hold tolerance {tol_used:g})",
                        level=i,
                        tasks=lev.names,
                        backend=be_name,
                    )
            z = np.asarray(z, dtype=float).reshape(-1)
            if z.shape != (nz,) or not np.all(np.isfinite(z)):
                raise SolverError(
                    f"backend returned x_p of shape {z.shape} with non-finite entries "
                    f"or the wrong size (expected ({nz},))",
                    level=i,
                    tasks=lev.names,
                    backend=be_name,
                )
            dx = N @ z
            x_new = x_bar + dx
            step = float(np.linalg.norm(dx))
            # What this step may cost the higher levels (see LevelReport.drift_bound):
            for j in eq_held:
                eq_allow[j] += tau * step
            if held_C.shape[0]:
                row_allow[~keep] += drop_tolerance * np.linalg.norm(held_C[~keep], axis=1) * step
            if n_held:
                excess = held_C[keep] @ x_new - bound
                allowed = (tol_used + 1e-7) * np.maximum(1.0, np.abs(bound))
                row_allow[keep] += allowed
                worst = int(np.argmax(excess - allowed))
                if excess[worst] > allowed[worst]:
                    owner = _owner(np.flatnonzero(keep)[worst], held_rows_of, levs)
                    raise SolverError(
                        f"the answer raises a held higher-priority inequality ({owner}) by "
                        f"{excess[worst]:.3g} > {allowed[worst]:.3g}; strict priority would be lost",
                        level=i,
                        tasks=lev.names,
                        backend=be_name,
                    )
            x_bar = x_new
        # Re-read the held bounds from the actual solution, then hold this level (eq. 13).
        if held_C.shape[0]:
            held_bound = np.maximum(held_bound, held_C @ x_bar)
        if task.n_ineq:
            start = held_C.shape[0]
            held_C = np.vstack([held_C, task.C])
            held_bound = np.concatenate([held_bound, np.maximum(task.d, task.C @ x_bar)])
            held_rows_of.append((i, start, held_C.shape[0]))
            row_allow = np.concatenate([row_allow, np.zeros(task.n_ineq)])
        rank = 0
        if task.n_eq and nz > 0:
            if svd is not None:  # eqs. (6)-(7) from the SVD the closed form already computed
                rank = int(np.count_nonzero(svd[1] > tau))
                V = svd[2][rank:].T
            else:
                V, rank = null_space(task.A @ N, tau)
            N = N @ V
            eq_held.append(i)
        eq_res, viol, slack = _level_residuals(task, x_bar)
        reports.append(
            LevelReport(
                index=i,
                name=lev.name,
                tasks=lev.names,
                n_eq=task.n_eq,
                n_ineq=task.n_ineq,
                eq_residual=eq_res,
                ineq_violation=viol,
                slack=slack,
                eq_residual_at_level=eq_res,
                ineq_violation_at_level=viol,
                rank=rank,
                nullspace_dim=N.shape[1],
                held_rows=n_held,
                dropped_rows=n_drop,
                hold_tolerance=tol_used,
                solver=solver_used,
                solve_time=time.perf_counter() - t0,
                x_partial=dx,
                x_global=x_bar.copy(),
            )
        )
    total = time.perf_counter() - t_start
    for rep, task in zip(reports, stacked):
        rep.eq_residual, rep.ineq_violation, rep.slack = _level_residuals(task, x_bar)
    for lvl, start, stop in held_rows_of:
        reports[lvl].drift_bound = float(np.linalg.norm(row_allow[start:stop]))
    for j in eq_held:
        reports[j].drift_bound += eq_allow[j]
    return HierarchicalSolution(x=x_bar, levels=reports, backend=be_name, sigma=sigma, tau=tau, solve_time=total)


def _owner(row: int, held_rows_of, levs) -> str:
    for lvl, start, stop in held_rows_of:
        if start <= row < stop:
            return f"level {lvl} ({levs[lvl].name!r}), row {row - start}"
    return f"held row {row}"


@dataclass
class TaskReport:
    """Residuals of one task at the weighted solution (unweighted rows)."""

    name: str
    weight_eq: float
    weight_ineq: float
    eq_residual: float
    ineq_violation: float


@dataclass
class WeightedSolution:
    """Result of :func:`solve_weighted`: ``x``, per-task residuals, timing."""

    x: np.ndarray
    tasks: list[TaskReport]
    backend: str
    sigma: float
    solve_time: float


def _split_weight(w, name: str) -> tuple[float, float]:
    if isinstance(w, Sequence) and not isinstance(w, str):
        if len(w) != 2:
            raise TaskError(f"task {name!r}: a weight pair must be (w_eq, w_ineq), got {w!r}")
        we, wi = float(w[0]), float(w[1])
    else:
        we = wi = float(w)
    for v in (we, wi):
        if np.isnan(v) or v <= 0:
            raise TaskError(f"task {name!r}: weight {v} must be positive (inf makes the task hard)")
    return we, wi


def solve_weighted(tasks, weights, *, backend="quadprog", sigma: float = 1e-6) -> WeightedSolution:
    """The weighted baseline of Section V-A: one QP, weighted sum of task costs.

    Minimises over ``x`` and the slacks ``w_t`` of all tasks::

        1/2 sum_t we_t^2 ||A_t x - b_t||^2 + 1/2 sum_t wi_t^2 ||w_t||^2
        + sigma/2 ||[x; w]||^2     s.t.  C_t x - d_t <= w_t,  w_t >= 0.

    The **weights are squared** in the cost (they scale the rows), as in the
    authors' implementation. A weight of ``inf`` makes the task hard: its
    equalities hold exactly and its inequalities without slack (dynamics in
    the MPC). Priorities play no role here.

    Args:
        tasks: a sequence of :class:`Task` (or :class:`Level`, stacked).
        weights: one weight per task: a positive float, ``inf``, or a pair
            ``(w_eq, w_ineq)``.
        backend: as in :func:`solve_hierarchical`.
        sigma: regularisation on the whole decision vector.

    Raises:
        TaskError: malformed tasks or weights.
        InfeasibleError: the hard tasks cannot all hold.
        SolverError: the backend failed or returned a point that breaks a hard
            constraint.
    """
    if isinstance(tasks, (Task, Level)):
        tasks = [tasks]
    tasks = [t.stacked() if isinstance(t, Level) else t for t in tasks]
    if not tasks:
        raise TaskError("solve_weighted: no tasks given")
    for i, t in enumerate(tasks):
        if not isinstance(t, Task):
            raise TaskError(f"solve_weighted: item {i} is a {type(t).__name__}, not a Task")
    if isinstance(weights, (int, float)):
        weights = [weights] * len(tasks)
    weights = list(weights)
    if len(weights) != len(tasks):
        raise TaskError(f"solve_weighted: {len(tasks)} tasks but {len(weights)} weights")
    n = tasks[0].n
    for t in tasks:
        if t.n != n:
            raise TaskError(f"task {t.name!r} has n={t.n} variables but task {tasks[0].name!r} has n={n}")
    be = get_backend(backend)
    be_name = getattr(be, "name", type(be).__name__)
    pairs = [_split_weight(w, t.name) for t, w in zip(tasks, weights)]
    soft_A, soft_b, soft_C, soft_d = [np.zeros((0, n))], [np.zeros(0)], [np.zeros((0, n))], [np.zeros(0)]
    hard_A, hard_b, hard_C, hard_d = [np.zeros((0, n))], [np.zeros(0)], [np.zeros((0, n))], [np.zeros(0)]
    hard_names = []
    for t, (we, wi) in zip(tasks, pairs):
        if np.isinf(we):
            hard_A.append(t.A), hard_b.append(t.b)
        else:
            soft_A.append(we * t.A), soft_b.append(we * t.b)
        if np.isinf(wi):
            hard_C.append(t.C), hard_d.append(t.d)
        else:
            soft_C.append(wi * t.C), soft_d.append(wi * t.d)
        if np.isinf(we) or np.isinf(wi):
            hard_names.append(t.name)
    prob = WeightedProblem(
        A_soft=np.vstack(soft_A),
        b_soft=np.concatenate(soft_b),
        C_soft=np.vstack(soft_C),
        d_soft=np.concatenate(soft_d),
        A_hard=np.vstack(hard_A),
        b_hard=np.concatenate(hard_b),
        C_hard=np.vstack(hard_C),
        d_hard=np.concatenate(hard_d),
        sigma=sigma,
    )
    t0 = time.perf_counter()
    try:
        xi = be.solve_weighted(prob)
    except QPInfeasible as exc:
        raise InfeasibleError(f"hard tasks cannot all hold: {exc}", tasks=tuple(hard_names), backend=be_name) from None
    except QPFailure as exc:
        raise SolverError(str(exc), tasks=tuple(t.name for t in tasks), backend=be_name) from None
    elapsed = time.perf_counter() - t0
    xi = np.asarray(xi, dtype=float).reshape(-1)
    if xi.shape[0] < n or not np.all(np.isfinite(xi)):
        raise SolverError(f"backend returned a vector of shape {xi.shape} (need {n}+ finite entries)", backend=be_name)
    x = xi[:n]
    eq_err = np.abs(prob.A_hard @ x - prob.b_hard)
    if eq_err.size and np.max(eq_err) > 1e-6 * (1 + np.max(np.abs(prob.b_hard))):
        raise InfeasibleError(
            f"hard equalities hold only to {np.max(eq_err):.3g}", tasks=tuple(hard_names), backend=be_name
        )
    in_err = prob.C_hard @ x - prob.d_hard
    if in_err.size and np.max(in_err) > 1e-6 * (1 + np.max(np.abs(prob.d_hard))):
        raise InfeasibleError(
            f"hard inequalities are violated by {np.max(in_err):.3g}", tasks=tuple(hard_names), backend=be_name
        )
    reports = [
        TaskReport(
            name=t.name,
            weight_eq=we,
            weight_ineq=wi,
            eq_residual=float(np.linalg.norm(t.eq_residual(x))),
            ineq_violation=float(np.linalg.norm(t.ineq_violation(x))),
        )
        for t, (we, wi) in zip(tasks, pairs)
    ]
    return WeightedSolution(x=x, tasks=reports, backend=be_name, sigma=sigma, solve_time=elapsed)
