"""What the solver reports: the solution, one report per level, and the check of strict priority.

:class:`HierarchicalSolution` carries ``x`` and one :class:`LevelReport` per level. Reports and
their residuals are diagnostics: they are built and computed when first read, so a caller that
only needs ``x`` (the MPC) does not pay for them. :meth:`hompc.HierarchicalSolution.check_priority`
verifies the guarantee of eqs. (4)-(13): no level was worsened by the levels below beyond the
bound the solver accumulated for it (:attr:`hompc.LevelReport.drift_bound`).

:class:`Record` is where the cascade writes each block's per-level results, in the global
columns; :func:`level_reports` turns it into reports.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hompc.errors import SolverError
from hompc.task import Level, Task


class FinalResiduals:
    """Residuals of ``rows`` at ``x_final``, computed on first read (the reports' diagnostics).

    For dataclasses with the fields ``rows`` (a :class:`Task`), ``x_final`` and ``_final``.
    """

    def _residuals_final(self) -> tuple[float, float, np.ndarray]:
        if self._final is None:
            self._final = level_residuals(self.rows, self.x_final)
        return self._final

    @property
    def eq_residual(self) -> float:
        """``||A x - b||`` at the final solution."""
        return self._residuals_final()[0]

    @property
    def ineq_violation(self) -> float:
        """``||max(C x - d, 0)||`` at the final solution."""
        return self._residuals_final()[1]

    @property
    def slack(self) -> np.ndarray:
        """(k,) ``max(C x - d, 0)`` at the final solution: the smallest feasible slack."""
        return self._residuals_final()[2]


@dataclass
class LevelReport(FinalResiduals):
    """What happened at one priority level.

    Residuals are norms of the level's stacked (weighted) rows. The ``*_at_level``
    values are taken right after the level was solved; the plain ones at the
    final solution. Strict priority means the two agree.

    ``rank`` is ``r`` of eq. (7) for this level, ``nullspace_dim`` the number of
    columns of ``N_p`` after it; ``held_rows``/``dropped_rows`` count the higher
    inequality rows kept in / dropped from this level's QP (summed over the
    independent blocks whose QP ran, see :mod:`hompc.blocks`); ``hold_tolerance``
    is the relative margin they were held with; ``solver`` names the QP solver
    that answered (empty when the level needed no QP; comma-separated when
    blocks were answered differently, e.g. ``"closed form, quadprog"``); ``x_partial`` is ``N_{p-1} x_p``
    and ``x_global`` is ``x_bar_p`` of eq. (4).

    ``rows`` is the level's stacked task (its rows of eq. 3, weights applied);
    the residuals are computed from it on first access: the final ones
    (``eq_residual``, ``ineq_violation``, ``slack``) at ``x_final``, the
    ``*_at_level`` ones at ``x_global``. Nothing is computed for a report
    that is never read.

    ``drift_bound`` is what the algorithm guarantees for this level against
    all lower levels, accumulated while solving: a later step ``dx`` can
    change ``||A_p x - b_p||`` by at most ``tau ||dx||`` (it lies in null-space
    directions whose singular values are below ``tau``), and each held
    inequality row by at most the margin it was held with (or by
    ``drop_tolerance ||c|| ||dx||`` while dropped). :attr:`drift` never exceeds
    it (up to round-off); :meth:`hompc.HierarchicalSolution.check_priority` checks.
    """

    index: int
    name: str
    tasks: tuple[str, ...]
    n_eq: int
    n_ineq: int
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
    rows: Task | None = field(default=None, repr=False)
    x_final: np.ndarray | None = field(default=None, repr=False)
    _final: tuple[float, float, np.ndarray] | None = field(default=None, init=False, repr=False)
    _at_level: tuple[float, float] | None = field(default=None, init=False, repr=False)

    def _residuals_at_level(self) -> tuple[float, float]:
        if self._at_level is None:
            eq, viol, _ = level_residuals(self.rows, self.x_global)
            self._at_level = (eq, viol)
        return self._at_level

    @property
    def eq_residual_at_level(self) -> float:
        """``||A_p x - b_p||`` right after this level was solved (at ``x_global``)."""
        return self._residuals_at_level()[0]

    @property
    def ineq_violation_at_level(self) -> float:
        """``||max(C_p x - d_p, 0)||`` right after this level was solved (at ``x_global``)."""
        return self._residuals_at_level()[1]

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
        levels: one :class:`LevelReport` per level, highest priority first. The
            solver may pass a function that builds them; they are then built on
            first read (diagnostics: ``x`` does not need them).
        backend, sigma, tau: the settings used.
        solve_time: wall time of the whole hierarchy, in seconds (the reports not included
            when they are built on first read).
        rows: the levels' stacked rows (the reports' ``rows``), if the solver passed them:
            :meth:`residuals` then needs no reports.
    """

    x: np.ndarray
    _levels: list[LevelReport] | Callable[[], list[LevelReport]] = field(repr=False)
    backend: str
    sigma: float
    tau: float
    solve_time: float
    blocks: int = 1
    rows: list[Task] | None = field(default=None, repr=False)

    @property
    def levels(self) -> list[LevelReport]:
        if callable(self._levels):
            self._levels = self._levels()
        return self._levels

    def residuals(self) -> tuple[np.ndarray, np.ndarray]:
        """``(eq (L,), ineq (L,))``: each level's ``eq_residual`` and ``ineq_violation`` at ``x``.

        The values the reports give (the same function of the same rows at the same ``x``),
        without building the reports and their other diagnostics when they are not built yet.
        """
        if self.rows is None or not callable(self._levels):
            reports = self.levels
            return np.array([r.eq_residual for r in reports]), np.array([r.ineq_violation for r in reports])
        res = [level_residuals(task, self.x) for task in self.rows]
        return np.array([r[0] for r in res]), np.array([r[1] for r in res])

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


def level_residuals(task: Task, x: np.ndarray) -> tuple[float, float, np.ndarray]:
    """``||A x - b||``, ``||max(C x - d, 0)||`` and that slack, from the task's own rows."""
    eq = viol = 0.0
    if task.n_eq:
        r = task.A @ x - task.b
        eq = math.sqrt(float(r @ r))
    slack = np.zeros(0)
    if task.n_ineq:
        slack = np.maximum(task.C @ x - task.d, 0.0)
        viol = math.sqrt(float(slack @ slack))
    return eq, viol, slack


def level_reports(levs: list[Level], stacked: list[Task], out: Record) -> list[LevelReport]:
    """The per-level reports of a solved hierarchy (built when first read)."""
    out.settle()
    x_final = out.x_global[-1].copy()  # what the reports' residuals are computed at, when first read
    x_final.setflags(write=False)
    reports = []
    for i, (lev, task) in enumerate(zip(levs, stacked)):
        reports.append(
            LevelReport(
                index=i,
                name=lev.name,
                tasks=lev.names,
                n_eq=task.n_eq,
                n_ineq=task.n_ineq,
                rank=int(out.rank[i]),
                nullspace_dim=int(out.nullspace_dim[i]),
                held_rows=int(out.held[i]),
                dropped_rows=int(out.dropped[i]),
                hold_tolerance=float(out.tol[i]),
                solver=", ".join(out.solvers[i]),
                solve_time=float(out.time[i]),
                x_partial=out.x_global[i] - (out.x_global[i - 1] if i else 0.0),
                x_global=out.x_global[i],
                drift_bound=float(np.sqrt(out.bound_sq[i])),
                rows=task,
                x_final=x_final,
            )
        )
    return reports


class Record:
    """Per-level results of all blocks, assembled in the global columns."""

    def __init__(self, n: int, L: int) -> None:
        self.x_global = np.zeros((L, n))
        # per-level scalars as Python lists: cheaper to update one entry than numpy arrays
        self.rank = [0] * L
        self.nullspace_dim = [0] * L
        self.held = [0] * L
        self.dropped = [0] * L
        self.tol = [0.0] * L
        self.time = [0.0] * L
        self.bound_sq = np.zeros(L)
        self.solvers: list[list[str]] = [[] for _ in range(L)]
        self.pending: list = []  # diagnostics left to compute (held/dropped counts, drift bounds)
        self.pending_stacks: list = []  # the same for stacks of blocks, computed first
        self.stack_counts: list = []  # (level, needs, keep, h) of every level of every stack of blocks

    def settle(self) -> None:
        """Compute the diagnostics the solve left for later (see :meth:`hompc.hqp.block.OneBlock.settle`
        and :meth:`hompc.hqp.stack.BlockStack.settle`).

        The stacks' drift bounds are added before the single blocks' (the order they add up in).
        """
        for i, needs, keep, h in self.stack_counts:
            held_count = np.where(needs, keep.sum(axis=1), 0)
            self.held[i] += held_count.sum()
            self.dropped[i] += np.where(needs, h - held_count, 0).sum()
        self.stack_counts = []
        while self.pending_stacks:
            self.pending_stacks.pop(0)()
        while self.pending:
            self.pending.pop(0)()

    def solver(self, level: int, names) -> None:
        for name in names:
            if name and name not in self.solvers[level]:
                self.solvers[level].append(name)
