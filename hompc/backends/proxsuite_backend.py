"""ProxQP backend (proxsuite): the dense level QP of eqs. (9)-(12) by a proximal augmented Lagrangian.

ProxQP (Bambade et al.) is a primal-dual proximal augmented-Lagrangian method
with a dense LDLT backend (``proxsuite.proxqp.dense``). It converges to the
exact optimum in the limit; here it stops at ``eps_abs = 1e-10`` (absolute,
on the primal and dual residuals) and its answer is checked for feasibility
(:func:`hompc.backends._dense.check_answer`). Equalities are native (``A x = b``),
inequalities two-sided (``l <= C x <= u``).

Measured against the cvxpy backend (``python -m hompc bench solvers``): accurate
when it answers (per-level agreement to 2.4e-6), but it reaches the iteration limit
on about 10 % of the random hierarchies and on some MPC levels whose held rows form
zero-width bands (degenerate constraints slow the augmented Lagrangian down).

Capabilities: dense (a sparse backend exists in proxsuite, unused here because the
level matrices are dense after the first null-space projection); warm start supported
by ProxQP (``x, y, z``) but not used (level shapes change between calls); accuracy
set by ``eps_abs``.
"""

from __future__ import annotations

import numpy as np
import proxsuite

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends._dense import DenseQP, check_answer, level_qp, weighted_qp
from hompc.qp import LevelProblem, WeightedProblem

__all__ = ["ProxsuiteBackend"]

_INF = 1e20


class ProxsuiteBackend:
    """Eqs. (9)-(12) as dense matrices, solved by ProxQP (dense backend).

    Args:
        eps_abs: absolute stopping tolerance; max_iter: iteration cap.
        eps_infeasible: ProxQP's primal and dual infeasibility tolerances.
    """

    name = "proxsuite"
    capabilities = "dense proximal augmented Lagrangian (ProxQP); tolerance eps_abs; no warm start used"

    def __init__(self, eps_abs: float = 1e-10, max_iter: int = 2_000, eps_infeasible: float = 1e-14) -> None:
        self.eps_abs = float(eps_abs)
        self.max_iter = int(max_iter)
        self.eps_infeasible = float(eps_infeasible)
        self.last_solver = ""

    def _solve(self, qp: DenseQP) -> np.ndarray:
        proxqp = proxsuite.proxqp
        me, mi = qp.E.shape[0], qp.G.shape[0]
        solver = proxqp.dense.QP(qp.n, me, mi)
        s = solver.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = 0.0
        s.max_iter = self.max_iter
        s.verbose = False
        # The level QPs are feasible and strictly convex by construction (sigma > 0), so
        # infeasibility certificates can only be round-off: make them (almost) impossible.
        s.eps_primal_inf = self.eps_infeasible
        s.eps_dual_inf = self.eps_infeasible
        solver.init(
            qp.Q,
            qp.p,
            qp.E if me else None,
            qp.f if me else None,
            qp.G if mi else None,
            np.full(mi, -_INF) if mi else None,
            qp.h if mi else None,
        )
        solver.solve()
        status = solver.results.info.status
        if status == proxqp.PROXQP_PRIMAL_INFEASIBLE:
            raise QPInfeasible(f"proxsuite: {qp.what} is primal infeasible ({qp.shape_text()})")
        if status != proxqp.PROXQP_SOLVED:
            raise QPFailure(f"proxsuite: {qp.what} ended with status {status} ({qp.shape_text()})")
        self.last_solver = self.name
        return check_answer(qp, np.array(solver.results.x), self.name)

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        xi = self._solve(level_qp(prob))
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        return self._solve(weighted_qp(prob))
