"""The cascade of eqs. (4)-(13), written once, and :func:`hompc.solve_hierarchical` around it.

:func:`cascade` walks the levels as Section III-A does. For level ``p`` it

1. solves the level's QP (8) for the partial solution ``x_p`` (unless ``x_bar`` already is
   optimal for it): :mod:`hompc.hqp.level_qp` decides how;
2. checks that the answer keeps every held higher-priority inequality (strict priority);
3. updates the global solution, eq. (4): ``x_bar_p = x_bar_{p-1} + N_{p-1} x_p``;
4. holds the level's inequalities at their optimal slack, eq. (13) (:mod:`hompc.hqp.held`);
5. restricts the null space, eqs. (5)-(7): ``N_p = N_{p-1} Null(A_p N_{p-1})``
   (:mod:`hompc.hqp.nullspace`).

The same cascade runs on one block of variables (:class:`hompc.hqp.block.OneBlock`, 2-D arrays)
and on a stack of equal independent blocks (:class:`hompc.hqp.stack.BlockStack`, 3-D arrays,
one numpy call per step for all of them); why both exist is measured in :mod:`hompc.hqp.stack`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial

import numpy as np
import scipy.sparse as sp

from hompc.backends import get_backend
from hompc.blocks import find_blocks
from hompc.errors import TaskError
from hompc.hqp.block import OneBlock
from hompc.hqp.held import take_rows
from hompc.hqp.reports import HierarchicalSolution, Record, level_reports
from hompc.hqp.sparse import SparseBlock
from hompc.hqp.stack import BlockStack
from hompc.task import Task, as_levels

SPLIT_MIN_COLUMNS = 48
"""Dense hierarchies with fewer columns are solved whole (the block search would cost more than it saves)."""

SPARSE_MIN_COLUMNS = 256
"""A hierarchy that is one block takes the sparse steps (``sparse="auto"``) from this many columns on ..."""

SPARSE_MAX_DENSITY = 0.05
"""... when at most this fraction of its row entries is nonzero."""


def cascade(work, start: int = 0) -> None:
    """Eqs. (4)-(13) from level ``start`` down.

    ``work`` is a :class:`~hompc.hqp.block.OneBlock` or a :class:`~hompc.hqp.stack.BlockStack`.
    A level without rows in the block leaves ``x``, ``N`` and the held rows as they are: the
    block records it as such and goes on (``skip_empty``; a fleet's block of one robot has no
    rows in the other robots' goal levels).
    """
    p = work.skip_empty(start)
    while p < work.n_levels:
        work.begin(p)  # the level's rows A_p, b_p, C_p, d_p
        if work.needs_qp():  # else x_p = 0, mu_p = 0 is the level's optimum
            answer = work.solve_level_qp()  # eq. (8), with (9)-(12)
            work.check_held(answer)  # no held row raised beyond its margin
            work.update_solution(answer)  # eq. (4)
        work.hold()  # eq. (13)
        parts = work.restrict_null_space()  # eqs. (5)-(7)
        work.record()
        if parts:  # blocks of a stack whose ranks differ go on apart
            for part in parts:
                cascade(part, p + 1)
            return
        p = work.skip_empty(p + 1)
    work.finish()


@dataclass
class Options:
    """The settings of one solve (see :func:`hompc.solve_hierarchical`) and the levels, for messages."""

    be: object
    be_name: str
    sigma: float
    tau: float
    hold_tolerance: float
    drop_tolerance: float
    max_hold_tolerance: float
    fast_paths: bool
    levs: list
    warm: dict | None = None
    violation_tolerance: float = 0.0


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
    sparse: bool | str = "auto",
    warm: dict | None = None,
    violation_tolerance: float = 0.0,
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
        sparse: solve a hierarchy that is one block with the sparse steps of
            :mod:`hompc.hqp.sparse` (sparse null space, level QPs by independent
            components of their active rows): the same optima as the dense steps,
            to round-off. ``"auto"`` when it has at least ``SPARSE_MIN_COLUMNS``
            columns and at most ``SPARSE_MAX_DENSITY`` nonzero entries (fleets
            whose robots interact, e.g. collision avoidance between all pairs);
            ``True`` always; ``False`` never. Needs ``fast_paths``.
        warm: a dict the caller keeps from one call to the next (an MPC keeps one per
            controller; :class:`hompc.HOMPC` does). The sparse steps remember in it each
            level's final working rows and start the next call's working sets with the rows
            of the same pattern (:func:`hompc.hqp.components.row_keys`). Only the order in
            which rows join changes, not the optimum. ``None``: start cold.
        violation_tolerance: a level of inequalities only (no equality rows) whose rows
            ``x_bar`` violates by at most ``violation_tolerance * max(1, |d|)`` each needs no
            QP: ``x_p = 0``, and its rows are held where ``x_bar`` leaves them (eq. 13 holds
            them at ``max(d, C x_bar)``). The level's answer then differs from its QP's
            optimum by about that violation. ``0`` (the default) solves the QP for any
            violation. An MPC sets it above ``hold_tolerance``: its nominal is the previous
            plan, which lower levels were allowed to push past these rows by their hold
            margins, and removing that 1e-9 costs a QP per block and level at every step
            (:class:`hompc.HOMPC` uses ``1e-8``).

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
    if split not in (True, False, "auto"):
        raise TaskError(f"split must be True, False or 'auto', got {split!r}")
    if sparse not in (True, False, "auto"):
        raise TaskError(f"sparse must be True, False or 'auto', got {sparse!r}")
    if not (isinstance(violation_tolerance, (int, float, np.floating)) and 0 <= violation_tolerance < np.inf):
        raise TaskError(f"violation_tolerance must be non-negative and finite, got {violation_tolerance}")
    if warm is not None and not isinstance(warm, dict):
        raise TaskError(f"warm must be a dict kept between calls, or None, got {type(warm).__name__}")
    t_start = time.perf_counter()
    stacked = [lev.stacked() for lev in levs]
    n, L = levs[0].n, len(levs)
    blocks = None
    if split is not False:
        blocks = find_blocks(stacked, min_columns=SPLIT_MIN_COLUMNS if split == "auto" else 0)
    opts = Options(
        be,
        be_name,
        sigma,
        tau,
        hold_tolerance,
        drop_tolerance,
        max_hold_tolerance,
        fast_paths,
        levs,
        warm,
        float(violation_tolerance),
    )
    out = Record(n, L)
    use_sparse = fast_paths and sparse is not False
    if blocks is None:
        if use_sparse and (sparse is True or _sparse_enough(stacked, n)):
            cascade(SparseBlock([(t.A, t.b, t.C, t.d) for t in stacked], opts, out))
        else:
            if not all(type(t.A) is np.ndarray and type(t.C) is np.ndarray for t in stacked):
                stacked = [t.dense() for t in stacked]
            cascade(OneBlock([(t.A, t.b, t.C, t.d) for t in stacked], None, opts, out))
        n_blocks = 1
    else:
        for group in blocks.groups:
            sub = _sparse_block(stacked, group) if use_sparse and group.size == 1 else None
            if sub is not None and (sparse is True or _sparse_enough(sub, sub[0].n)):
                cascade(SparseBlock([(t.A, t.b, t.C, t.d) for t in sub], opts, out, group.cols[0]))
            elif group.size == 1:
                levels = [(A[0], b[0], C[0], d[0]) for A, b, C, d in group.levels]  # the group's one block
                cascade(OneBlock(levels, group.cols[0], opts, out))
            else:
                cascade(BlockStack(group, np.arange(group.size), opts, out))
        n_blocks = blocks.n_blocks
    x = out.x_global[-1].copy()
    total = time.perf_counter() - t_start
    reports = partial(level_reports, levs, stacked, out)
    return HierarchicalSolution(x, reports, be_name, sigma, tau, total, n_blocks, rows=stacked)


def _sparse_block(stacked, group) -> list | None:
    """One large block of a split hierarchy as sparse levels (its rows and columns), or ``None``.

    A jam of robots that collision rows couple is one block among others (the robots the
    reach bound leaves apart): it takes the sparse steps as a whole hierarchy would.
    """
    cols = group.cols[0]
    if cols.size < SPARSE_MIN_COLUMNS:
        return None
    position = np.full(stacked[0].n, -1, dtype=np.int64)  # global column -> column of the block
    position[cols] = np.arange(cols.size)
    out = []
    for p, t in enumerate(stacked):
        rows_A, rows_C = group.rows[2 * p][0], group.rows[2 * p + 1][0]
        A = take_rows(t.A, rows_A, position, cols.size)
        C = take_rows(t.C, rows_C, position, cols.size)
        out.append(Task._trusted(A, t.b[rows_A], C, t.d[rows_C], t.name))
    return out


def _sparse_enough(stacked, n: int) -> bool:
    """Whether one block of ``n`` columns goes to the sparse steps (see ``sparse`` of :func:`solve_hierarchical`)."""
    if n < SPARSE_MIN_COLUMNS:
        return False
    entries = nonzero = 0
    for t in stacked:
        for M in (t.A, t.C):
            entries += M.shape[0] * n
            nonzero += M.nnz if sp.issparse(M) else int(np.count_nonzero(M))
    return entries > 0 and nonzero <= SPARSE_MAX_DENSITY * entries
