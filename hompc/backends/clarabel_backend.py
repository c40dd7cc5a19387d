"""Clarabel backend: the level QP of eqs. (9)-(12) by a primal-dual interior-point method, called directly.

Clarabel (Goulart, Chen) solves ``min 1/2 x^T P x + q^T x`` s.t.
``A x + s = b``, ``s`` in a product of cones; here equalities are the zero
cone and inequalities the non-negative cone. Tolerances are tight
(``tol_gap_abs = tol_gap_rel = tol_feas = 1e-10``, at most 500 iterations);
"almost solved" is accepted only if the answer is feasible to 1e-7 relative
(:func:`hompc.backends._dense.check_answer`), like every answer. This is the
solver the cvxpy backend falls back on, here without cvxpy's model building.

Measured against the cvxpy backend (``python -m hompc bench solvers``): per-level
agreement to 3e-6 on random hierarchies (1 in 100 fails: insufficient progress)
and to 1e-6 on MPC hierarchies; the level cost is nearly flat in directions only
``sigma`` regularises, so an objective gap of 1e-10 shows as a larger residual gap.

Capabilities: sparse (CSC input, upper triangle of P; the level matrices are dense
after the first null-space projection); no warm start (interior point).
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends._dense import DenseQP, check_answer, level_qp, weighted_qp
from hompc.qp import LevelProblem, WeightedProblem

__all__ = ["ClarabelBackend"]


class ClarabelBackend:
    """Eqs. (9)-(12) solved by Clarabel (interior point) on CSC matrices.

    Args:
        tol: gap and feasibility tolerance; max_iter: iteration cap.
    """

    name = "clarabel"
    capabilities = "sparse primal-dual interior point (Clarabel); tolerance tol; no warm start"

    def __init__(self, tol: float = 1e-10, max_iter: int = 500) -> None:
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.last_solver = ""

    def _solve(self, qp: DenseQP) -> np.ndarray:
        me, mi = qp.E.shape[0], qp.G.shape[0]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = self.tol
        settings.tol_gap_rel = self.tol
        settings.tol_feas = self.tol
        settings.max_iter = self.max_iter
        cones = []
        if me:
            cones.append(clarabel.ZeroConeT(me))
        if mi:
            cones.append(clarabel.NonnegativeConeT(mi))
        A = sp.csc_matrix(np.vstack([qp.E, qp.G])) if me + mi else sp.csc_matrix((0, qp.n))
        solver = clarabel.DefaultSolver(
            sp.triu(sp.csc_matrix(qp.Q), format="csc"), qp.p, A, np.concatenate([qp.f, qp.h]), cones, settings
        )
        sol = solver.solve()
        status = sol.status
        Status = clarabel.SolverStatus
        if status in (Status.PrimalInfeasible, Status.AlmostPrimalInfeasible):
            raise QPInfeasible(f"clarabel: {qp.what} is primal infeasible ({qp.shape_text()})")
        if status not in (Status.Solved, Status.AlmostSolved):
            raise QPFailure(f"clarabel: {qp.what} ended with status {status} ({qp.shape_text()})")
        self.last_solver = self.name if status == Status.Solved else "clarabel(almost solved)"
        return check_answer(qp, np.array(sol.x), "clarabel")

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        xi = self._solve(level_qp(prob))
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        return self._solve(weighted_qp(prob))
