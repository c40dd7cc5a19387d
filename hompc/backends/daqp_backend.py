"""DAQP backend: the dense level QP of eqs. (9)-(12) solved by ``daqp.solve``, and DAQP's own hierarchical mode.

DAQP (Arnström, Bemporad, Axehill) is a dual active-set solver for dense
strictly convex QPs, like quadprog exact up to round-off, but it accepts
two-sided bounds and marks equalities with a ``sense`` flag. It is called on
the matrices of :func:`hompc.qp.level_qp_matrices` (and
:func:`hompc.qp.weighted_qp_matrices`), first with tight tolerances
(``primal_tol=1e-10``, ``dual_tol=1e-12``), then with DAQP's defaults if the
tight run cycles or stalls. ``last_solver`` says which one answered.

Measured: per-level agreement with the cvxpy backend to 2e-9 (random
hierarchies) and 1e-14 (MPC hierarchies); faster than quadprog on the larger
MPC levels (coverage with 20 robots: 2-3x), on this machine.

Capabilities: dense only; exact (active set); warm start across calls with
``warm_start=True`` (the previous answer of a level with the same index and
shapes seeds the active set: one MPC step to the next); equality rows native.

:func:`solve_hierarchy_daqp` is a separate path: it hands the *whole*
hierarchy to DAQP in one call (``H = f = None`` with ``break_points``),
DAQP's lexicographic least-squares mode. It has no null-space SVD and no
``sigma``; each soft level's violation carries the small weight ``rho_soft``.
It is *not* exact: measured against the cvxpy backend (``python -m hompc bench
solvers``) it agrees to about 1e-6 on most hierarchies, but after a violated
level whose rows repeat a higher level's it can leave lower levels far from
their optimum (relative gaps up to 0.7 on random hierarchies, about 1e-2 on
some V-A2 and V-B2 MPC steps). It is *not* a backend of
:func:`hompc.solve_hierarchical`; it returns its own report with the per-level
residuals at its answer, to be compared with the exact ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import daqp
import numpy as np

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends._dense import DenseQP, check_answer, level_qp, weighted_qp
from hompc.qp import LevelProblem, WeightedProblem
from hompc.task import as_levels

__all__ = ["DaqpBackend", "DaqpHierarchy", "DaqpLevel", "solve_hierarchy_daqp", "EXIT_FLAGS"]

#: DAQP's infinity for absent bounds.
DAQP_INF = 1e30
#: Constraint kinds of DAQP's ``sense`` argument.
INEQUALITY, EQUALITY = 0, 5

#: DAQP's exit flags (>= 1 is success).
EXIT_FLAGS = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "non-convex",
    -6: "overdetermined initial active set",
}

#: (label, options) tried in order by :class:`DaqpBackend`.
DEFAULT_CHAIN: tuple[tuple[str, dict], ...] = (
    ("daqp", dict(primal_tol=1e-10, dual_tol=1e-12)),
    ("daqp(default tol)", {}),
)


def _flag_text(flag: int) -> str:
    return f"exit flag {flag} ({EXIT_FLAGS.get(flag, 'unknown')})"


def _stack(qp: DenseQP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """DAQP's ``A, bupper, blower, sense`` for ``E xi = f`` (first) and ``G xi <= h``."""
    me, mi = qp.E.shape[0], qp.G.shape[0]
    A = np.ascontiguousarray(np.vstack([qp.E, qp.G]))
    bu = np.concatenate([qp.f, qp.h])
    bl = np.concatenate([qp.f, np.full(mi, -DAQP_INF)])
    sense = np.concatenate([np.full(me, EQUALITY), np.full(mi, INEQUALITY)]).astype(np.int32)
    return A, bu, bl, sense


class DaqpBackend:
    """Eqs. (9)-(12) as dense matrices, solved by DAQP (dual active set).

    Args:
        chain: ``[(label, daqp options), ...]`` tried in order (default :data:`DEFAULT_CHAIN`).
        warm_start: seed each level with the previous answer of the level with the
            same index and shapes (useful across MPC steps; the optimum does not change).
    """

    name = "daqp"
    capabilities = "dense dual active set (DAQP); exact; warm start optional; native equalities"

    def __init__(self, chain=DEFAULT_CHAIN, warm_start: bool = False) -> None:
        self.chain = tuple(chain)
        self.warm_start = bool(warm_start)
        self.last_solver = ""
        self._previous: dict[tuple, np.ndarray] = {}

    def _solve(self, qp: DenseQP, key: tuple) -> np.ndarray:
        A, bu, bl, sense = _stack(qp)
        start = self._previous.get(key) if self.warm_start else None
        errors: list[str] = []
        infeasible = False
        for label, options in self.chain:
            kwargs = dict(options)
            if start is not None:
                kwargs["primal_start"] = start
            x, _fval, flag, _info = daqp.solve(qp.Q, qp.p, A, bu, bl, sense.copy(), **kwargs)
            if flag < 1:
                infeasible = infeasible or flag == -1
                errors.append(f"{label}: {_flag_text(flag)}")
                continue
            try:
                xi = check_answer(qp, x, label)
            except QPFailure as exc:
                errors.append(str(exc))
                continue
            self.last_solver = label
            if self.warm_start:
                self._previous[key] = xi.copy()
            return xi
        kind = QPInfeasible if infeasible else QPFailure
        raise kind(f"daqp failed on {qp.what} ({qp.shape_text()}): " + "; ".join(errors))

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        qp = level_qp(prob)
        xi = self._solve(qp, ("level", prob.index, qp.n, qp.G.shape[0]))
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        qp = weighted_qp(prob)
        return self._solve(qp, ("weighted", qp.n, qp.G.shape[0], qp.E.shape[0]))


@dataclass
class DaqpLevel:
    """Residual norms of one level at the answer of :func:`solve_hierarchy_daqp`."""

    index: int
    name: str
    eq_residual: float
    ineq_violation: float


@dataclass
class DaqpHierarchy:
    """Result of :func:`solve_hierarchy_daqp`.

    Attributes:
        x: (n,) the answer.
        levels: one :class:`DaqpLevel` per level, highest first (same order as the input).
        exitflag: DAQP's exit flag (1 optimal, 2 soft optimal: some soft level is violated).
        rho_soft: the weight of the soft levels.
        solve_time: seconds in ``daqp.solve`` (Python stacking included).
        n_aux: auxiliary residual variables added (see :func:`solve_hierarchy_daqp`).
        backend: ``"daqp-hierarchical"``.
    """

    x: np.ndarray
    levels: list[DaqpLevel]
    exitflag: int
    rho_soft: float
    solve_time: float
    n_aux: int = 0
    backend: str = "daqp-hierarchical"


def _equal_norms(M: np.ndarray) -> bool:
    """True if every row of ``M`` has the same, non-zero norm (DAQP's row scaling then changes nothing)."""
    if M.shape[0] <= 1:
        return M.shape[0] == 0 or bool(np.linalg.norm(M) > 0)
    norms = np.linalg.norm(M, axis=1)
    return bool(norms.min() > 0 and norms.max() - norms.min() <= 1e-12 * norms.max())


def solve_hierarchy_daqp(levels, *, rho_soft: float = 1e-10, always_aux: bool = False, **options) -> DaqpHierarchy:
    """Solve a whole hierarchy with DAQP's native hierarchical mode, in one call.

    DAQP's mode (``H = f = None`` with ``break_points``) minimises, level after
    level, the squared violation of each level's rows while holding the levels
    above at their optimum. Two details make it differ from eq. (8) as given:

    * DAQP scales every constraint row to unit norm, so inside a level it
      minimises ``sum_i ((a_i x - b_i) / ||a_i||)^2``, a *weighted* least-squares
      problem. To get the level's plain ``||A x - b||^2 + ||max(C x - d, 0)||^2``
      a level whose rows differ in norm gets auxiliary variables: residuals
      ``r = A x - b`` and ``s = C x - d`` are defined by hard rows of a first
      level, and the level itself asks ``r = 0``, ``s <= 0`` (unit rows, which the
      scaling leaves alone). A level with one row, or rows of equal norm, is
      passed as it is.
    * Soft levels carry DAQP's weight ``rho_soft``: a level's residual ends
      about ``rho_soft`` (relative) above its exact optimum. There is no ``sigma``
      (eq. 9) and no rank threshold ``tau`` (eq. 7); DAQP resolves the directions
      no level fixes by its own minimum-norm choice.

    The per-level residuals are reported at the answer, to be compared with
    :func:`hompc.solve_hierarchical` (see ``tests/test_backends_extra.py`` and
    ``python -m hompc bench solvers`` for the measured agreement).

    Args:
        levels: as for :func:`hompc.solve_hierarchical`.
        rho_soft: DAQP's soft-constraint weight (smaller = closer to exact).
        **options: more DAQP settings (``primal_tol``, ``iter_limit``, ...).

    Raises:
        QPFailure: DAQP ended without an answer (exit flag < 1); the message names the flag.
    """
    levs = as_levels(levels)
    tasks = [lev.stacked() for lev in levs]
    n = levs[0].n
    t0 = time.perf_counter()
    aux = [t.n_eq + t.n_ineq > 0 and (always_aux or not _equal_norms(np.vstack([t.A, t.C]))) for t in tasks]
    n_aux = sum(t.n_eq + t.n_ineq for t, a in zip(tasks, aux) if a)
    width = n + n_aux
    definitions, targets = [], []  # hard first level: [A, -I] [x; r] = b, [C, -I] [x; s] = d
    rows, bu, bl, sense, ends = [], [], [], [], []
    count = col = 0

    def wide(M: np.ndarray) -> np.ndarray:
        out = np.zeros((M.shape[0], width))
        out[:, :n] = M
        return out

    for task, use_aux in zip(tasks, aux):
        m_eq, m_in = task.n_eq, task.n_ineq
        if m_eq + m_in == 0:
            continue
        if use_aux:
            D = wide(np.vstack([task.A, task.C]))
            D[:, n + col : n + col + m_eq + m_in] = -np.eye(m_eq + m_in)
            definitions.append(D)
            targets.append(np.concatenate([task.b, task.d]))
            unit = np.zeros((m_eq + m_in, width))
            unit[:, n + col : n + col + m_eq + m_in] = np.eye(m_eq + m_in)
            rows.append(unit)
            bu += [np.zeros(m_eq), np.zeros(m_in)]
            col += m_eq + m_in
        else:
            rows.append(wide(np.vstack([task.A, task.C])))
            bu += [task.b, task.d]
        bl += [bu[-2].copy(), np.full(m_in, -DAQP_INF)]
        sense += [np.full(m_eq, EQUALITY), np.full(m_in, INEQUALITY)]
        count += m_eq + m_in
        ends.append(count)
    if not ends:
        x = np.zeros(n)
        flag = 1
    else:
        if definitions:
            Dm = np.vstack(definitions)
            dv = np.concatenate(targets)
            rows.insert(0, Dm)
            bu.insert(0, dv)
            bl.insert(0, dv)
            sense.insert(0, np.full(dv.size, EQUALITY))
            break_points = np.array([dv.size, *(dv.size + e for e in ends)], dtype=np.int32)
        else:
            break_points = np.array([0, *ends], dtype=np.int32)
        x, _fval, flag, _info = daqp.solve(
            None,
            None,
            np.ascontiguousarray(np.vstack(rows)),
            np.concatenate(bu),
            np.concatenate(bl),
            np.concatenate(sense).astype(np.int32),
            break_points=break_points,
            rho_soft=rho_soft,
            **options,
        )
        if flag < 1:
            raise QPFailure(
                f"daqp hierarchical mode: {_flag_text(flag)} ({len(ends)} levels, {count} rows, n={n}, "
                f"{n_aux} auxiliary variables)"
            )
        x = np.asarray(x, dtype=float)[:n]
    elapsed = time.perf_counter() - t0
    reports = [
        DaqpLevel(
            index=i,
            name=lev.name,
            eq_residual=float(np.linalg.norm(task.eq_residual(x))),
            ineq_violation=float(np.linalg.norm(task.ineq_violation(x))),
        )
        for i, (lev, task) in enumerate(zip(levs, tasks))
    ]
    return DaqpHierarchy(
        x=x, levels=reports, exitflag=int(flag), rho_soft=float(rho_soft), solve_time=elapsed, n_aux=n_aux
    )
