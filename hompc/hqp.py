"""Strict-priority hierarchical QP (eqs. 4-13) and the weighted baseline.

The hierarchy is solved level by level, from the highest priority down. With
``x_bar_0 = 0`` and ``N_0 = I`` (n x n), level ``p`` solves the QP of eq. (8)
for ``z`` (the paper's partial solution ``x_p``) and its slack ``mu_p``, then

* eq. (4): ``x_bar_p = x_bar_{p-1} + N_{p-1} z``;
* eqs. (5)-(7): ``N_p = N_{p-1} Null(A_p N_{p-1})``, the null space taken from
  the SVD with rank ``r = #{sigma_i > tau}``; a level without equalities
  leaves ``N`` unchanged. With the fast paths, a large equality level first
  tries a pivoted QR whose rank is certified to be that ``r``
  (:func:`_qr_factor`), and keeps the SVD when it cannot be;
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

Independent blocks (:mod:`hompc.blocks`): when no row of any level couples
two groups of variables, the hierarchy is solved group by group, the same
computation in smaller pieces. One block runs :func:`_solve_one` (plain 2-D
arrays); blocks of equal shape are stacked and run through :func:`_run`,
the same steps on arrays of shape ``(blocks, rows, columns)``, with a QP call
per block only where a level needs one. Reports add the blocks up (residual
norms and drift bounds as l2 norms, ranks and null-space dimensions as sums).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache, partial
from itertools import accumulate

import numpy as np
import quadprog
from scipy.linalg.lapack import dgeqp3 as _geqp3
from scipy.linalg.lapack import dgesdd as _gesdd
from scipy.linalg.lapack import dorgqr as _orgqr
from scipy.linalg.lapack import dpotrf as _potrf
from scipy.linalg.lapack import dpotrs as _potrs
from scipy.linalg.lapack import dtrtri as _trtri

from hompc.backends import QPFailure, QPInfeasible, get_backend
from hompc.backends.quadprog_backend import QuadprogBackend
from hompc.blocks import find_blocks
from hompc.errors import InfeasibleError, SolverError, TaskError
from hompc.qp import LevelProblem, WeightedProblem
from hompc.task import Level, Task, as_levels

_EPS = float(np.finfo(float).eps)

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


class _FinalResiduals:
    """Residuals of ``rows`` at ``x_final``, computed on first read (the reports' diagnostics).

    For dataclasses with the fields ``rows`` (a :class:`Task`), ``x_final`` and ``_final``.
    """

    def _residuals_final(self) -> tuple[float, float, np.ndarray]:
        if self._final is None:
            self._final = _level_residuals(self.rows, self.x_final)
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
class LevelReport(_FinalResiduals):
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
    it (up to round-off); :meth:`HierarchicalSolution.check_priority` checks.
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
            eq, viol, _ = _level_residuals(self.rows, self.x_global)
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
    """

    x: np.ndarray
    _levels: list[LevelReport] | Callable[[], list[LevelReport]] = field(repr=False)
    backend: str
    sigma: float
    tau: float
    solve_time: float
    blocks: int = 1

    @property
    def levels(self) -> list[LevelReport]:
        if callable(self._levels):
            self._levels = self._levels()
        return self._levels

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
    split: bool | str = "auto",
) -> HierarchicalSolution:
    """Solve a strict-priority hierarchy of tasks, eqs. (4)-(13).

    Args:
        levels: priorities from the highest down; each item a :class:`Task`, a
            list of tasks sharing the level (stacked, equal weights), or a
            :class:`Level` (stacked with relative weights). Task matrices may be
            dense or ``scipy.sparse``.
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
        split: solve independent blocks of variables separately (no row of any
            level couples two blocks; see :mod:`hompc.blocks`), blocks of equal
            shape batched. The same computation as the whole problem, smaller.
            ``"auto"`` looks for blocks when some matrix is sparse or ``n >=
            SPLIT_MIN_COLUMNS``; ``True`` always; ``False`` never (the whole
            hierarchy as one block, used to cross-check).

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
    t_start = time.perf_counter()
    stacked = [lev.stacked() for lev in levs]
    n, L = levs[0].n, len(levs)
    if split not in (True, False, "auto"):
        raise TaskError(f"split must be True, False or 'auto', got {split!r}")
    blocks = None
    if split is not False:
        blocks = find_blocks(stacked, min_columns=SPLIT_MIN_COLUMNS if split == "auto" else 0)
    opts = _Options(be, be_name, sigma, tau, hold_tolerance, drop_tolerance, max_hold_tolerance, fast_paths, levs)
    out = _Record(n, L)
    if blocks is None:
        if not all(type(t.A) is np.ndarray and type(t.C) is np.ndarray for t in stacked):
            stacked = [t.dense() for t in stacked]
        _solve_one([(t.A, t.b, t.C, t.d) for t in stacked], None, opts, out)
        n_blocks = 1
    else:
        for group in blocks.groups:
            if group.size == 1:
                _solve_one([tuple(a[0] for a in lev) for lev in group.levels], group.cols[0], opts, out)
            else:
                _solve_group(group, opts, out)
        n_blocks = blocks.n_blocks
    x = out.x_global[-1].copy()
    total = time.perf_counter() - t_start
    return HierarchicalSolution(x, partial(_level_reports, levs, stacked, out), be_name, sigma, tau, total, n_blocks)


def _level_reports(levs: list[Level], stacked: list[Task], out: _Record) -> list[LevelReport]:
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


SPLIT_MIN_COLUMNS = 48
"""Dense hierarchies with fewer columns are solved whole (the block search would cost more than it saves)."""


@dataclass
class _Options:
    be: object
    be_name: str
    sigma: float
    tau: float
    hold_tolerance: float
    drop_tolerance: float
    max_hold_tolerance: float
    fast_paths: bool
    levs: list


class _Record:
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

    def settle(self) -> None:
        """Compute the diagnostics the solve left for later (see :func:`_settle_one`)."""
        while self.pending:
            self.pending.pop(0)()

    def solver(self, level: int, names) -> None:
        for name in names:
            if name and name not in self.solvers[level]:
                self.solvers[level].append(name)


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product: (B, m, n) @ (B, n) -> (B, m)."""
    return np.matmul(M, v[..., None])[..., 0]


def _solve_one(levels, cols, opts: _Options, out: _Record) -> None:
    """Run the hierarchy on one block (2-D arrays; ``cols=None`` is the whole ``x``).

    The same steps as the batched :func:`_run`, written for a single problem
    (fewer array operations per level, which is what small problems pay for).
    The inequality rows of all levels are stacked once; the rows held at level
    ``i`` are the first ``off[i]`` of them (eq. 13 holds levels in order), and
    their values ``C x`` are computed once per new ``x``.
    """
    nb = levels[0][0].shape[1]
    x = np.zeros(nb)
    N = None  # identity until the first equality level
    off = list(accumulate((lev[2].shape[0] for lev in levels), initial=0))
    C_all = np.vstack([lev[2] for lev in levels]) if off[-1] else np.zeros((0, nb))
    drops: list[np.ndarray] = []  # ||c N|| at most drops[0] (per row): dropped; computed when first needed
    prods = _HeldProducts(C_all)  # C_all @ N for the drop test and the QPs
    # C x at the current x for the first `valid` rows; every product's shape depends only on the
    # levels solved so far, so a hierarchy and its prefix compute the prefix bit for bit alike
    Cx_all = np.zeros(off[-1])
    valid = off[-1]  # x = 0: every C x is zero
    bound_all = np.zeros(off[-1])  # held bounds of the rows held so far
    held_of: list[tuple[int, int, int]] = []
    eq_held: list[int] = []
    steps: list[tuple] = []  # what each step may cost the higher levels, for the drift bounds (_settle_one)
    for i, (A, b, C, d) in enumerate(levels):
        t0 = time.perf_counter()
        m, k, h = A.shape[0], C.shape[0], off[i]
        held_C, held_bound = C_all[:h], bound_all[:h]
        scale = None  # max(1, |held bound|), when needed
        nz = nb if N is None else N.shape[1]
        svd = None
        qr = None  # a certified _QRFactor of A_p N_{p-1}, in place of the SVD
        AN = None
        tol_used = 0.0
        solver = ""
        pieces = None
        # A level of inequalities that x_bar already satisfies has the unique optimum
        # x_p = 0, mu_p = 0 (its cost sigma/2 ||x_p||^2 + 1/2 ||mu_p||^2 is zero there): no QP.
        if valid < h + k:
            Cx_all[valid : h + k] = C_all[valid : h + k] @ x
            valid = h + k
        needs = nz > 0 and (m > 0 or (k > 0 and bool((Cx_all[h : h + k] > d).any())))
        if needs:
            keep = None  # held rows that still touch a free variable (the drop test), when needed
            tol_used = opts.hold_tolerance
            z = dx = None
            Cx_new = None  # C x_new, when already known
            checked = False  # the held rows were checked against their QP bound already
            pieces = None
            seed = None  # held rows the closed form violated: where the relaxed QP starts
            if opts.fast_paths and k == 0 and N is None and h == 0 and m >= BLOCKWISE_MIN_ROWS:
                pieces = _blockwise_first_level(A, b, x, opts)
            if pieces is not None:
                # the first equality level is block diagonal (e.g. the dynamics: one block per
                # robot): closed form and null space block by block, the same as from one SVD
                z, first_null = pieces
                solver = "closed form"
            elif opts.fast_paths and k == 0:
                # Equalities only: regularised least squares in closed form from the factors of
                # A_p N_{p-1} (kept for eq. 6); the QP's optimum if it satisfies the held rows.
                # A large level tries the certified QR (same rank, same null space), else the SVD.
                AN = A if N is None else A @ N
                res = A @ x - b
                qr = _qr_factor(AN, opts.tau) if min(AN.shape) >= QR_MIN_SIZE else None
                if qr is not None:
                    z = _qr_closed_form(qr, res, opts.sigma)
                    if z is None:
                        qr = None  # too ill-conditioned for the normal equations: the SVD decides
                if qr is None:
                    svd = _svd(AN)
                    U, sv, Vt = svd
                    q = sv.size
                    z = -(Vt[:q].T @ ((sv / (sv * sv + opts.sigma)) * (U[:, :q].T @ res)))
                dx = z if N is None else N @ z
                if h:
                    Cx_new = held_C @ (x + dx)  # k = 0: the held rows only
                    scale = np.maximum(1.0, np.abs(held_bound))
                    over = Cx_new > held_bound + opts.hold_tolerance * scale
                    if over.any():
                        keep = _drop_test(C_all, h, N, drops, opts, prods)
                        over &= keep  # a dropped row does not count (the QP leaves it out)
                    if over.any():
                        z = dx = Cx_new = None
                        seed = over
                    else:
                        checked = True
                if z is not None:
                    solver = "closed form"
            if z is None:
                if keep is None:
                    keep = _drop_test(C_all, h, N, drops, opts, prods)
                Nf = np.eye(nb) if N is None else N
                if opts.fast_paths:
                    eq_only = (AN, res) if AN is not None else None
                    z, tol_used, solver = _level_qp_relaxed(
                        i,
                        A,
                        b,
                        C,
                        d,
                        x,
                        Nf,
                        held_C,
                        held_bound,
                        keep,
                        opts,
                        seed,
                        eq_only,
                        Cx_all[:h],
                        prods.rows(h, N),
                    )
                else:
                    z, tol_used, solver = _level_qp(i, A, b, C, d, x, Nf, held_C, held_bound, keep, opts)
            if dx is None:
                dx = z if N is None else N @ z
            x_new = x + dx
            if Cx_new is None:
                Cx_new = C_all[: h + k] @ x_new
            step = math.sqrt(float(dx @ dx))
            if h:
                if scale is None:
                    scale = np.maximum(1.0, np.abs(held_bound))
                # (an answer not checked yet came from a QP, which had the drop test: keep is set)
                if not checked and keep.any():  # the answer of a QP: check it against the held rows' bounds
                    allowed = np.where(keep, (tol_used + 1e-7) * scale, 0.0)
                    excess = Cx_new[:h] - held_bound
                    worst = int(np.argmax(np.where(keep, excess - allowed, -np.inf)))
                    if excess[worst] > allowed[worst]:
                        _priority_lost(i, worst, excess[worst], allowed[worst], held_of, cols, opts)
            steps.append((i, h, keep, N, scale, tol_used, step, len(eq_held)))
            x = x_new
            Cx_all[: h + k] = Cx_new
            valid = h + k
            if h:
                # Re-read the held bounds from the actual solution (eq. 13).
                np.maximum(held_bound, Cx_all[:h], out=held_bound)
        if k:
            # hold this level (eq. 13)
            bound_all[h : h + k] = np.maximum(d, Cx_all[h : h + k])
            held_of.append((i, h, h + k))
        rank = 0
        if m and nz > 0 and needs and pieces is not None:
            N, rank = first_null
            eq_held.append(i)
        elif m and nz > 0:
            if qr is not None:
                rank, V = qr.rank, qr.null_basis()
            else:
                if svd is None:
                    svd = _svd(A if N is None else A @ N)
                rank = int(np.count_nonzero(svd[1] > opts.tau))
                V = svd[2][rank:].T
            N = V if N is None else N @ V
            prods.moved(V, N)
            eq_held.append(i)
        nz_after = nb if N is None else N.shape[1]
        if cols is None:
            out.x_global[i] = x
        else:
            out.x_global[i][cols] = x
        out.rank[i] += rank
        out.nullspace_dim[i] += nz_after
        out.tol[i] = max(out.tol[i], tol_used)
        out.solver(i, (solver,))
        out.time[i] += time.perf_counter() - t0
    out.pending.append(partial(_settle_one, out, steps, C_all, drops, eq_held, held_of, len(levels), opts))


def _drop_test(C_all, h: int, N, drops: list, opts: _Options, prods: _HeldProducts | None = None) -> np.ndarray:
    """(h,) the held rows ``c`` with ``||c N|| > drop_tolerance ||c||`` (kept in the level QP).

    ``C N`` comes from ``prods`` when given (updated along the null-space chain), else directly.
    """
    if not h:
        return np.ones(0, dtype=bool)
    if prods is not None:
        HN = prods.rows(h, N)
    else:
        HN = C_all[:h] if N is None else C_all[:h] @ N
    return np.sqrt(np.einsum("ij,ij->i", HN, HN)) > _row_norms(C_all, drops, opts)[1][:h]


class _HeldProducts:
    """``C_all[:rows] @ N`` for the current null-space basis ``N``, kept along its updates.

    ``N_p = N_{p-1} V_p`` (eq. 5), so ``C N_p = (C N_{p-1}) V_p``: a product with the small
    ``V_p`` instead of the tall ``N_p``. The updates are applied when the product is next
    needed; rows held later are multiplied by ``N`` when they first are. Every shape depends
    on the levels solved so far only (a hierarchy and its prefix compute alike).
    """

    def __init__(self, C_all: np.ndarray) -> None:
        self.C = C_all
        self.CN = None  # C_all[:len] @ self.N
        self.N = None
        self.chain: list[np.ndarray] = []  # the V_p since self.CN was last brought up to date
        self.target = None  # the N the chain leads to

    def moved(self, V: np.ndarray, N_new: np.ndarray) -> None:
        """``N`` became ``N_new = N V``."""
        if self.CN is not None:
            self.chain.append(V)
            self.target = N_new

    def rows(self, h: int, N) -> np.ndarray:
        """``C_all[:h] @ N``."""
        if N is None:
            return self.C[:h]
        if self.CN is not None and self.chain and self.target is N:
            for V in self.chain:
                self.CN = self.CN @ V
            self.N = N
        self.chain = []
        if self.CN is None or self.N is not N:
            self.CN, self.N = self.C[:h] @ N, N
        elif self.CN.shape[0] < h:
            self.CN = np.vstack([self.CN, self.C[self.CN.shape[0] : h] @ N])
        return self.CN[:h]


def _row_norms(C_all, drops: list, opts: _Options) -> tuple[np.ndarray, np.ndarray]:
    """``||c||`` of every stacked inequality row and its drop limit ``drop_tolerance ||c||``, computed once."""
    if not drops:
        norm = np.sqrt(np.einsum("ij,ij->i", C_all, C_all))
        drops.append((norm, opts.drop_tolerance * np.maximum(norm, 1e-300)))
    return drops[0]


def _settle_one(out: _Record, steps, C_all, drops, eq_held, held_of, L: int, opts: _Options) -> None:
    """Held and dropped rows per level and the drift bounds of one block solved by :func:`_solve_one`.

    Diagnostics, computed when the reports are first read, from what each step recorded: a
    step ``dx`` after an equality level may cost it ``tau ||dx||``; a held row, the margin it
    was held with (``(tol + 1e-7) max(1, |bound|)``), or ``drop_tolerance ||c|| ||dx||`` while
    dropped. The drop test is the solver's own (:func:`_drop_test`, same arrays), so the counts
    are those of the QPs that ran. Blocks combine the bounds as an l2 norm.
    """
    row_allow = np.zeros(C_all.shape[0])
    eq_allow = np.zeros(L)
    for i, h, keep, N, scale, tol_used, step, n_eq in steps:
        for j in eq_held[:n_eq]:
            eq_allow[j] += opts.tau * step
        if not h:
            continue
        if keep is None:
            keep = _drop_test(C_all, h, N, drops, opts)
        n_held = int(np.count_nonzero(keep))
        if n_held < h:
            norm = _row_norms(C_all, drops, opts)[0][:h]
            row_allow[:h][~keep] += opts.drop_tolerance * norm[~keep] * step
        if n_held:
            row_allow[:h] += np.where(keep, (tol_used + 1e-7) * scale, 0.0)
        out.held[i] += n_held
        out.dropped[i] += h - n_held
    bound = eq_allow
    for lvl, lo, hi in held_of:
        seg = row_allow[lo:hi]
        bound[lvl] += math.sqrt(float(seg @ seg))
    out.bound_sq += bound * bound


BLOCKWISE_MIN_ROWS = 24
"""A first equality level with at least this many rows is checked for independent blocks of its own."""


def _blockwise_first_level(A, b, x, opts: _Options):
    """Closed form and null space of the first equality level (``N = I``, nothing held) by blocks.

    The level's rows alone may split into blocks (:func:`hompc.blocks.find_blocks`) even when
    later levels couple them: the dynamics rows of a fleet are one block per robot. The
    regularised least-squares step is then separable, and the block-diagonal union of the
    blocks' orthonormal null-space bases is an orthonormal basis of the level's null space
    with the same rank (the singular values are the union of the blocks'): the computation of
    one SVD of the whole level, in pieces.

    The factorisation depends on ``A`` only. When ``A`` is the same matrix as in the previous
    call with this shape and ``tau`` (the dynamics of a linear model, e.g. omnidirectional
    robots, are the same at every MPC step), it is reused: the same numbers, not recomputed.
    Matrices above ``FIRST_LEVEL_CACHE_MAX`` entries are not kept.

    Returns ``(z, (N, rank))``, or ``None`` when the rows do not split.
    """
    n = A.shape[1]
    key = ("blocks", A.shape, opts.tau)
    hit = _first_level_hit(key, A)
    if hit is not None:
        factors, N, rank = hit
    else:
        blocks = find_blocks([Task._trusted(A, b, np.zeros((0, n)), np.zeros(0), "")])
        if blocks is None:
            return None
        factors, N, rank = _factor_blocks(blocks, n, opts.tau)
        N.setflags(write=False)  # shared with later calls: nothing may change it in place
        _first_level_keep(key, A, (factors, N, rank))
    z = np.zeros(n)
    residual = A @ x - b
    for cols, rows, U, s, Vt in factors:
        r = residual[rows]
        q = s.shape[1]
        coef = (s / (s * s + opts.sigma)) * np.einsum("bmq,bm->bq", U[:, :, :q], r)
        z[cols] = -np.einsum("bqz,bq->bz", Vt[:, :q, :], coef)
    return z, (N, rank)


_FIRST_LEVEL: dict = {}
"""The last first-level factorisation per kind, shape and ``tau``: ``(A, factors)``."""


def _first_level_hit(key, A: np.ndarray):
    """The factors kept for ``key`` if they were computed from a matrix equal to ``A``, else ``None``."""
    hit = _FIRST_LEVEL.get(key)
    if hit is not None and np.array_equal(hit[0], A):
        return hit[1]
    return None


def _first_level_keep(key, A: np.ndarray, factors) -> None:
    """Keep ``factors`` of ``A`` for the next call (at most 8 entries; matrices up to ``FIRST_LEVEL_CACHE_MAX``)."""
    if A.size <= FIRST_LEVEL_CACHE_MAX:
        if len(_FIRST_LEVEL) >= 8:
            _FIRST_LEVEL.pop(next(iter(_FIRST_LEVEL)))
        _FIRST_LEVEL[key] = (A.copy(), factors)


FIRST_LEVEL_CACHE_MAX = 1 << 21
"""Largest first-level matrix (entries) whose factorisation is kept for the next call (16 MB)."""


def _factor_blocks(blocks, n: int, tau: float):
    """Batched SVD of each block of a split first level; the block-diagonal null-space basis."""
    factors, bases = [], []
    rank = 0
    for group in blocks.groups:
        U, s, Vt = np.linalg.svd(group.levels[0][0], full_matrices=True)
        factors.append((group.cols, group.rows[0], U, s, Vt))
        ranks = np.count_nonzero(s > tau, axis=1)
        rank += int(ranks.sum())
        for j in range(group.size):
            bases.append((group.cols[j], Vt[j, ranks[j] :, :].T))
    width = sum(V.shape[1] for _, V in bases)
    N = np.zeros((n, width))
    at = 0
    for cols, V in bases:
        N[cols, at : at + V.shape[1]] = V
        at += V.shape[1]
    return factors, N, rank


QR_MIN_SIZE = 16
"""Equality levels with ``min(rows, free variables)`` at least this try :func:`_qr_factor` before the SVD."""

QR_KAPPA_MAX = 1e6
"""Largest certified condition number of the normal equations :func:`_qr_closed_form` solves."""


@dataclass
class _QRFactor:
    """``M^T[:, piv] = Q R`` with a certified rank (see :func:`_qr_factor`)."""

    Q: np.ndarray  # (nz, nz) orthogonal
    R1: np.ndarray  # (rank, m): the leading rows of R
    piv: np.ndarray  # (m,) row permutation of M
    rank: int
    norm: float  # ||M||_F
    s_low: float  # a lower bound on the rank-th singular value of M

    def null_basis(self) -> np.ndarray:
        """Orthonormal basis of the null space of ``M`` (nz, nz - rank), eq. (6)."""
        return self.Q[:, self.rank :]


def _qr_factor(M: np.ndarray, tau: float) -> _QRFactor | None:
    """Rank-revealing QR of ``M`` (m, nz) whose rank is certified to be the SVD's of eq. (7).

    ``M^T P = Q R`` (LAPACK ``geqp3``, column pivoting). Let ``r`` count the diagonal
    entries of ``R`` above ``tau``, ``R11`` its leading ``r x r`` block and ``R22`` the
    trailing block. Then ``sigma_r(M) >= sigma_min(R11) >= 1 / ||R11^-1||_F`` and
    ``sigma_{r+1}(M) <= ||R22||_2 <= ||R22||_F``. The
    factor is accepted only when these bounds put ``tau`` strictly between the two
    singular values with a margin ``delta = 64 max(m, nz) eps ||M||_F`` for round-off,
    *and* ``||R22||_F <= delta`` (``M`` is rank deficient to working precision, so the
    last ``nz - r`` columns of ``Q`` span the null space the SVD would give, to
    round-off). Otherwise ``None``: the caller takes the SVD.
    """
    m, nz = M.shape
    k = min(m, nz)
    qr, jpvt, tq, _, info = _geqp3(M.T)
    if info != 0 or not np.isfinite(qr).all():
        return None
    r = int(np.count_nonzero(np.abs(qr.diagonal()[:k]) > tau))
    norm = math.sqrt(float(np.einsum("ij,ij->", M, M)))
    delta = 64 * max(m, nz) * _EPS * norm
    R = qr[:k] * _upper_mask(k, m)  # R (the reflectors below the diagonal zeroed)
    R22 = R[r:, r:]
    t22 = math.sqrt(float(np.einsum("ij,ij->", R22, R22)))
    if not (t22 <= delta and t22 + delta < tau):
        return None
    R1 = R[:r]
    s_low = math.inf
    if r:
        inv, info = _trtri(R1[:, :r])
        if info != 0:
            return None
        s_low = 0.99 / math.sqrt(float(np.einsum("ij,ij->", inv, inv)))  # ||X||_2 <= ||X||_F
        if not s_low - delta > tau:
            return None
    if nz <= m:
        Q, _, info = _orgqr(qr[:, :nz], tq)
    else:
        full = np.zeros((nz, nz))
        full[:, :m] = qr
        Q, _, info = _orgqr(full, tq)
    if info != 0:
        return None
    return _QRFactor(Q, R1, jpvt - 1, r, norm, s_low)


@lru_cache(maxsize=64)
def _upper_mask(k: int, m: int) -> np.ndarray:
    """(k, m) 1.0 on and above the diagonal, 0.0 below (read-only)."""
    mask = np.triu(np.ones((k, m)))
    mask.setflags(write=False)
    return mask


def _qr_closed_form(f: _QRFactor, res: np.ndarray, sigma: float) -> np.ndarray | None:
    """``argmin ||M z + res||^2 + sigma ||z||^2`` from a certified :class:`_QRFactor`.

    With ``w = Q^T z``, ``M z = P R^T w``. ``R22`` is zero to working precision, so the
    last ``nz - r`` entries of ``w`` only cost ``sigma``: they are 0, and the first ``r``
    solve ``(R1 R1^T + sigma I) w1 = -R1 P^T res`` (Cholesky). ``None`` when the bound on
    that system's condition number, ``(||M||_F^2 + sigma) / (s_low^2 + sigma)``, exceeds
    ``QR_KAPPA_MAX`` (the caller takes the SVD).
    """
    r = f.rank
    if r == 0:
        return np.zeros(f.Q.shape[0])
    if (f.norm * f.norm + sigma) / (f.s_low * f.s_low + sigma) > QR_KAPPA_MAX:
        return None
    G = f.R1 @ f.R1.T
    G.flat[:: r + 1] += sigma
    c, info = _potrf(G)
    if info != 0:
        return None
    w, info = _potrs(c, f.R1 @ res[f.piv])
    if info != 0:
        return None
    return -(f.Q[:, :r] @ w)


def _svd(M: np.ndarray):
    """``U, s, Vt`` of a 2-D matrix, full matrices (LAPACK gesdd directly: less call overhead)."""
    if M.shape[0] and M.shape[1]:
        U, s, Vt, info = _gesdd(M, compute_uv=1, full_matrices=1)
        if info == 0:
            return U, s, Vt
    return np.linalg.svd(M, full_matrices=True)


def _priority_lost(level, row, excess, allowed, held_of, cols, opts: _Options):
    owner = _owner(row, held_of, opts.levs)
    where = "" if cols is None else f" (independent block of {len(cols)} variables)"
    raise SolverError(
        f"the answer raises a held higher-priority inequality ({owner}){where} by "
        f"{excess:.3g} > {allowed:.3g}; strict priority would be lost",
        level=level,
        tasks=opts.levs[level].names,
        backend=opts.be_name,
    )


def _solve_group(group, opts: _Options, out: _Record) -> None:
    """Run the hierarchy on a stack of equal-shape blocks (batched); rank splits recurse."""
    B, nb = group.cols.shape
    state = {
        "x": np.zeros((B, nb)),
        "N": np.broadcast_to(np.eye(nb), (B, nb, nb)),
        "C": np.zeros((B, 0, nb)),
        "bound": np.zeros((B, 0)),
        "allow": np.zeros((B, 0)),
        "eq_allow": np.zeros((B, len(group.levels))),
        "eq_held": [],
        "held_of": [],
    }
    _run(group, np.arange(B), 0, state, opts, out)


def _run(group, members: np.ndarray, start: int, st: dict, opts: _Options, out: _Record) -> None:
    x, N, held_C, held_bound, row_allow, eq_allow = st["x"], st["N"], st["C"], st["bound"], st["allow"], st["eq_allow"]
    eq_held, held_of = list(st["eq_held"]), list(st["held_of"])
    cols = group.cols[members]
    B = members.size
    whole = B == group.size  # every member (members is then 0..B-1): the stacked arrays as they are
    for i in range(start, len(group.levels)):
        A, b, C, d = group.levels[i] if whole else (a[members] for a in group.levels[i])
        m, k = A.shape[1], C.shape[1]
        t0 = time.perf_counter()
        nz = N.shape[2]
        h = held_C.shape[1]
        svd = None
        # A level of inequalities that x_bar already satisfies has the unique optimum
        # x_p = 0, mu_p = 0 (its cost sigma/2 ||x_p||^2 + 1/2 ||mu_p||^2 is zero there): no QP.
        if m:
            needs = np.ones(B, dtype=bool)
        elif k:
            needs = np.any(_mv(C, x) > d, axis=1)
        else:
            needs = np.zeros(B, dtype=bool)
        if nz == 0:
            needs[:] = False
        tol = np.where(needs, opts.hold_tolerance, 0.0)
        keep = np.ones((B, h), dtype=bool)
        solvers = [""] * B
        if needs.any():
            if h:
                row_norm = np.linalg.norm(held_C, axis=2)
                keep = np.linalg.norm(np.matmul(held_C, N), axis=2) > opts.drop_tolerance * np.maximum(row_norm, 1e-300)
            z = np.zeros((B, nz))
            qp = needs.copy()
            if opts.fast_paths and k == 0:
                # Equalities only: the QP (8) without its inequality block is regularised least
                # squares, solved in closed form from the SVD of A_p N_{p-1} (kept for eq. 6). If
                # that point also satisfies the held rows it is the QP's optimum; otherwise the
                # backend solves the level.
                if i == 0:  # N = I: the factors of the first level's matrix, reused while it is unchanged
                    svd = _first_level_svd_batch(A, opts.tau)
                else:
                    svd = np.linalg.svd(np.matmul(A, N), full_matrices=True)
                U, sv, Vt = svd
                r = _mv(A, x) - b
                q = sv.shape[1]
                coef = (sv / (sv * sv + opts.sigma)) * np.einsum("bmq,bm->bq", U[:, :, :q], r)
                z = -np.einsum("bqz,bq->bz", Vt[:, :q, :], coef)
                ok = np.ones(B, dtype=bool)
                if h:
                    lhs = _mv(held_C, x + _mv(N, z))
                    over = lhs > held_bound + opts.hold_tolerance * np.maximum(1.0, np.abs(held_bound))
                    ok = ~np.any(over & keep, axis=1)
                qp = needs & ~ok
                for j in np.flatnonzero(needs & ok):
                    solvers[j] = "closed form"
            todo = np.flatnonzero(qp)
            if todo.size and type(opts.be) is QuadprogBackend:
                todo = _quadprog_batch(todo, A, b, C, d, x, N, held_C, held_bound, keep, opts, z, solvers)
            for j in todo:
                z[j], tol[j], solvers[j] = _level_qp(
                    i, A[j], b[j], C[j], d[j], x[j], N[j], held_C[j], held_bound[j], keep[j], opts
                )
            dx = _mv(N, z)
            x_new = x + dx
            step = np.linalg.norm(dx, axis=1)
            # What this step may cost the higher levels (see LevelReport.drift_bound):
            for j in eq_held:
                eq_allow[:, j] += opts.tau * step
            if h:
                row_allow = row_allow + np.where(keep, 0.0, opts.drop_tolerance * row_norm * step[:, None])
                excess = _mv(held_C, x_new) - held_bound
                allowed = (tol[:, None] + 1e-7) * np.maximum(1.0, np.abs(held_bound))
                counted = keep & needs[:, None]
                row_allow = row_allow + np.where(counted, allowed, 0.0)
                bad = counted & (excess > allowed)
                if bad.any():
                    j, row = np.argwhere(bad)[0]
                    _priority_lost(i, int(row), excess[j, row], allowed[j, row], held_of, cols[j], opts)
            x = x_new
        # Re-read the held bounds from the actual solution, then hold this level (eq. 13).
        if h:
            held_bound = np.maximum(held_bound, _mv(held_C, x))
        if k:
            held_C = np.concatenate([held_C, C], axis=1)
            held_bound = np.concatenate([held_bound, np.maximum(d, _mv(C, x))], axis=1)
            held_of.append((i, h, h + k))
            row_allow = np.concatenate([row_allow, np.zeros((B, k))], axis=1)
        rank = np.zeros(B, dtype=np.int64)
        split_by_rank = None
        if m and nz > 0:
            if svd is None:
                svd = np.linalg.svd(np.matmul(A, N), full_matrices=True)
            rank = np.count_nonzero(svd[1] > opts.tau, axis=1)
            eq_held.append(i)
            if np.all(rank == rank[0]):
                N = np.matmul(N, np.swapaxes(svd[2][:, rank[0] :, :], 1, 2))
            else:
                split_by_rank = svd[2]
        held_count = np.where(needs, keep.sum(axis=1), 0)
        out.x_global[i][cols] = x
        out.rank[i] += rank.sum()
        out.held[i] += held_count.sum()
        out.dropped[i] += np.where(needs, h - held_count, 0).sum()
        out.tol[i] = max(out.tol[i], float(tol.max(initial=0.0)))
        out.solver(i, solvers)
        if split_by_rank is not None:
            out.time[i] += time.perf_counter() - t0
            for r in np.unique(rank):
                sub = np.flatnonzero(rank == r)
                Ns = np.matmul(N[sub], np.swapaxes(split_by_rank[sub][:, r:, :], 1, 2))
                out.nullspace_dim[i] += sub.size * Ns.shape[2]
                st_sub = {
                    "x": x[sub],
                    "N": Ns,
                    "C": held_C[sub],
                    "bound": held_bound[sub],
                    "allow": row_allow[sub],
                    "eq_allow": eq_allow[sub],
                    "eq_held": eq_held,
                    "held_of": held_of,
                }
                _run(group, members[sub], i + 1, st_sub, opts, out)
            return
        out.nullspace_dim[i] += B * N.shape[2]
        out.time[i] += time.perf_counter() - t0
    # drift bounds of this batch, combined over blocks as an l2 norm (the level's residual is one)
    bound = np.zeros((B, len(group.levels)))
    for lvl, lo, hi in held_of:
        bound[:, lvl] += np.linalg.norm(row_allow[:, lo:hi], axis=1)
    for j in eq_held:
        bound[:, j] += eq_allow[:, j]
    out.bound_sq += np.sum(bound * bound, axis=0)


def _first_level_svd_batch(A: np.ndarray, tau: float):
    """``np.linalg.svd(A)`` of a stack of first-level matrices (B, m, n), reused while ``A`` is unchanged.

    As :func:`_blockwise_first_level` for one block: the dynamics of a linear model are the
    same at every MPC step, so the factors are the same numbers; compared entry by entry,
    kept up to ``FIRST_LEVEL_CACHE_MAX`` entries, handed out read-only.
    """
    key = ("batch", A.shape, tau)
    svd = _first_level_hit(key, A)
    if svd is None:
        svd = np.linalg.svd(A, full_matrices=True)
        for f in svd:
            f.setflags(write=False)
        _first_level_keep(key, A, svd)
    return svd


def _quadprog_batch(todo, A, b, C, d, x, N, held_C, held_bound, keep, opts: _Options, z, solvers) -> np.ndarray:
    """The level QPs (8) of several blocks, matrices (9)-(12) assembled batched, quadprog per block.

    The same matrices as :func:`hompc.qp.level_qp_matrices` (held rows per block
    selected by ``keep``), written into ``z``; returns the blocks quadprog
    rejected, for :func:`_level_qp` and its retry ladder.
    """
    A, b, C, d, xs, Ns = A[todo], b[todo], C[todo], d[todo], x[todo], N[todo]
    s, k, nz = todo.size, C.shape[1], Ns.shape[2]
    AN = np.matmul(A, Ns)
    ANt = np.swapaxes(AN, 1, 2)
    Q = np.zeros((s, nz + k, nz + k))
    Q[:, :nz, :nz] = np.matmul(ANt, AN) + opts.sigma * np.eye(nz)
    Q[:, nz:, nz:] = np.eye(k)
    Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    p = np.zeros((s, nz + k))
    p[:, :nz] = _mv(ANt, _mv(A, xs) - b)
    bound = held_bound[todo]
    h = bound.shape[1]
    G = np.zeros((s, 2 * k + h, nz + k))
    G[:, :k, :nz] = np.matmul(C, Ns)
    G[:, :k, nz:] = -np.eye(k)
    G[:, k : 2 * k, nz:] = -np.eye(k)
    G[:, 2 * k :, :nz] = np.matmul(held_C[todo], Ns)
    rhs = np.concatenate(
        [
            d - _mv(C, xs),
            np.zeros((s, k)),
            bound + opts.hold_tolerance * np.maximum(1.0, np.abs(bound)) - _mv(held_C[todo], xs),
        ],
        axis=1,
    )
    rows = np.ones((s, 2 * k + h), dtype=bool)
    rows[:, 2 * k :] = keep[todo]
    failed = []
    for a, j in enumerate(todo):
        r = rows[a]
        try:
            if not r.any():
                xi = quadprog.solve_qp(Q[a], -p[a])[0]
            else:
                xi = quadprog.solve_qp(Q[a], -p[a], np.ascontiguousarray(-G[a][r].T), -rhs[a][r], 0)[0]
        except ValueError:
            failed.append(j)  # the general path retries with a wider hold margin or reports
            continue
        z[j] = xi[:nz]
        solvers[j] = "quadprog"
    return np.asarray(failed, dtype=np.int64)


def _level_qp(i, A, b, C, d, x_bar, N, held_C, held_bound, keep, opts: _Options):
    """One level's QP (8) through the backend, with the hold-tolerance retry ladder.

    Returns ``(z, hold tolerance used, solver name)``.
    """
    lev = opts.levs[i]
    bound = held_bound[keep]
    n_held = bound.size
    tol_used = opts.hold_tolerance
    nz = N.shape[1]
    while True:
        prob = LevelProblem(
            A=A,
            b=b,
            C=C,
            d=d,
            x_bar=x_bar,
            N=N,
            C_held=held_C[keep],
            held_bound=bound + tol_used * np.maximum(1.0, np.abs(bound)),
            sigma=opts.sigma,
            name=lev.name,
            index=i,
        )
        try:
            z, _mu = opts.be.solve_level(prob)
            solver = getattr(opts.be, "last_solver", "") or opts.be_name
            break
        except QPInfeasible as exc:
            # The level QP is feasible by construction (z = 0 with a large
            # slack satisfies every row), so "inconsistent" is round-off:
            # widen the hold margin and try again, up to max_hold_tolerance.
            if n_held and 0 < tol_used and tol_used * 100 <= opts.max_hold_tolerance:
                tol_used *= 100
                continue
            failure = exc
        except QPFailure as exc:
            failure = exc
        raise SolverError(
            f"{failure}; sub-problem had {nz} free variables, {A.shape[0]} equality rows, "
            f"{C.shape[0]} inequality rows and {n_held} held higher-priority rows "
            f"(hold tolerance {tol_used:g})",
            level=i,
            tasks=lev.names,
            backend=opts.be_name,
        )
    z = np.asarray(z, dtype=float).reshape(-1)
    if z.shape != (nz,) or not np.all(np.isfinite(z)):
        raise SolverError(
            f"backend returned x_p of shape {z.shape} with non-finite entries or the wrong size (expected ({nz},))",
            level=i,
            tasks=lev.names,
            backend=opts.be_name,
        )
    return z, tol_used, solver


RELAXED_ROUNDS = 4
"""Rounds of :func:`_level_qp_relaxed` on a working set before it solves the level with every row."""


def _level_qp_relaxed(
    i, A, b, C, d, x_bar, N, held_C, held_bound, keep, opts: _Options, seed=None, eq_only=None, held_x=None, held_N=None
):
    """The level QP (8) by constraint generation: the same optimum from a few of its rows.

    Most inequality rows of a level and most held rows are far from active. The QP is
    first solved with a working set: the level's own rows that ``x_bar`` violates, the
    held rows active at ``x_bar`` and the held rows in ``seed`` (those the closed form
    violated). Rows outside the set that the answer violates join it and the QP is
    solved again. An answer that satisfies every row left out is the optimum of the
    whole QP: leaving rows out can only lower the optimal cost, and this answer attains
    it with every row in place (an own row it satisfies has slack ``mu = 0``, costing
    nothing). The optimum is unique (the cost is strictly convex), so it is the answer
    of the full QP, not just one of them. After ``RELAXED_ROUNDS`` rounds, or when a
    round fails, the full QP is solved (the reference path, :func:`_level_qp`).

    ``held_x`` is ``held_C x_bar`` and ``held_N`` is ``held_C N`` when the caller has them.
    ``eq_only = (A N, A x_bar - b)`` for a level of equalities already multiplied out by the
    closed form: with the quadprog backend the rounds then call quadprog on eqs. (9)-(12)
    directly (no slack block, :func:`_quadprog_eq_level`).

    Returns ``(z, hold tolerance used, solver name)``.
    """
    direct = eq_only is not None and C.shape[0] == 0 and type(opts.be) is QuadprogBackend
    scale = np.maximum(1.0, np.abs(held_bound))
    if held_x is None:
        held_x = held_C @ x_bar
    if held_N is None:
        held_N = held_C @ N
    work_h = keep & (held_x >= held_bound - opts.hold_tolerance * scale)
    if seed is not None:
        work_h |= seed
    work_c = C @ x_bar > d
    total = int(np.count_nonzero(keep)) + C.shape[0]
    for _ in range(RELAXED_ROUNDS):
        if 2 * (int(np.count_nonzero(work_h)) + int(np.count_nonzero(work_c))) > total:
            break  # most rows are in: the full QP costs about the same
        if direct:
            tol_used, solver = opts.hold_tolerance, "quadprog"
            z = _quadprog_eq_level(
                *eq_only, held_N[work_h], held_bound[work_h] + tol_used * scale[work_h], held_x[work_h], opts.sigma
            )
            if z is None:
                break  # quadprog refused: the full QP decides, with its retry ladder
        else:
            try:
                z, tol_used, solver = _level_qp(
                    i, A, b, C[work_c], d[work_c], x_bar, N, held_C, held_bound, work_h, opts
                )
            except SolverError:
                break  # the full QP decides (and reports, if it fails too)
        add_h = keep & ~work_h & (held_x + held_N @ z > held_bound + tol_used * scale)
        add_c = ~work_c & (C @ (x_bar + N @ z) > d)
        if not (add_h.any() or add_c.any()):
            return z, tol_used, solver
        work_h |= add_h
        work_c |= add_c
    return _level_qp(i, A, b, C, d, x_bar, N, held_C, held_bound, keep, opts)


def _quadprog_eq_level(AN, res, WN, lim, Wx, sigma: float):
    """quadprog on the QP (8) of an equality level: eqs. (9)-(12) without the slack block.

    ``min 1/2 ||AN z + res||^2 + sigma/2 ||z||^2`` s.t. ``W (x_bar + N z) <= lim``, with
    ``WN = W N`` and ``Wx = W x_bar``. Returns ``z``, or ``None`` when quadprog rejects the problem.
    """
    Q = AN.T @ AN
    Q.flat[:: Q.shape[0] + 1] += sigma
    p = AN.T @ res
    try:
        if WN.shape[0] == 0:
            z = quadprog.solve_qp(Q, -p)[0]
        else:
            z = quadprog.solve_qp(Q, -p, np.ascontiguousarray(-WN.T), Wx - lim, 0)[0]
    except ValueError:
        return None
    return z if np.isfinite(z).all() else None


def _owner(row: int, held_rows_of, levs) -> str:
    for lvl, start, stop in held_rows_of:
        if start <= row < stop:
            return f"level {lvl} ({levs[lvl].name!r}), row {row - start}"
    return f"held row {row}"


@dataclass
class TaskReport(_FinalResiduals):
    """Residuals of one task at the weighted solution (unweighted rows), computed on first read."""

    name: str
    weight_eq: float
    weight_ineq: float
    rows: Task = field(repr=False)
    x_final: np.ndarray = field(repr=False)
    _final: tuple[float, float, np.ndarray] | None = field(default=None, init=False, repr=False)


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
    tasks = [t.dense() for t in tasks]  # one dense QP (sparse rows from large fleets included)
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
    x_final = x.copy()  # what the reports' residuals are computed at, when first read
    x_final.setflags(write=False)
    reports = [
        TaskReport(name=t.name, weight_eq=we, weight_ineq=wi, rows=t, x_final=x_final)
        for t, (we, wi) in zip(tasks, pairs)
    ]
    return WeightedSolution(x=x, tasks=reports, backend=be_name, sigma=sigma, solve_time=elapsed)
