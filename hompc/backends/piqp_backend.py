"""PIQP backend: the dense level QP of eqs. (9)-(12) by a proximal interior-point method.

PIQP (Schwan, Jiang, Kuhn, Jones) combines an interior-point method with
proximal regularisation, so it needs no constraint qualification and copes
with the degenerate, nearly redundant held rows that contradictory levels leave
behind. The dense solver (``piqp.DenseSolver``) is used with
``eps_abs = eps_rel = 1e-10``; the answer is checked for feasibility
(:func:`hompc.backends._dense.check_answer`). Equalities are native, inequalities
two-sided.

Measured against the cvxpy backend (``python -m hompc bench solvers``): per-level
agreement to 7e-6 on random hierarchies (2 in 100 reach the iteration limit) and to
5e-6 on MPC hierarchies.

Capabilities: dense (PIQP also has a sparse solver, unused: the level matrices are
dense after the first null-space projection); no warm start (interior point);
accuracy set by ``eps_abs``/``eps_rel``.
"""

from __future__ import annotations

import numpy as np
import piqp

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends._dense import DenseQP, check_answer, level_qp, weighted_qp
from hompc.qp import LevelProblem, WeightedProblem

__all__ = ["PiqpBackend"]


class PiqpBackend:
    """Eqs. (9)-(12) as dense matrices, solved by PIQP (dense proximal interior point).

    Args:
        eps: absolute and relative stopping tolerance; max_iter: iteration cap.
    """

    name = "piqp"
    capabilities = "dense proximal interior point (PIQP); tolerance eps; no warm start"

    def __init__(self, eps: float = 1e-10, max_iter: int = 1000) -> None:
        self.eps = float(eps)
        self.max_iter = int(max_iter)
        self.last_solver = ""

    def _solve(self, qp: DenseQP) -> np.ndarray:
        solver = piqp.DenseSolver()
        s = solver.settings
        s.verbose = False
        s.eps_abs = self.eps
        s.eps_rel = self.eps
        s.max_iter = self.max_iter
        me, mi = qp.E.shape[0], qp.G.shape[0]
        solver.setup(
            np.asfortranarray(qp.Q),
            qp.p,
            np.asfortranarray(qp.E) if me else None,
            qp.f if me else None,
            np.asfortranarray(qp.G) if mi else None,
            None,
            qp.h if mi else None,
        )
        status = solver.solve()
        if status == piqp.PIQP_PRIMAL_INFEASIBLE:
            raise QPInfeasible(f"piqp: {qp.what} is primal infeasible ({qp.shape_text()})")
        if status != piqp.PIQP_SOLVED:
            raise QPFailure(f"piqp: {qp.what} ended with status {status} ({qp.shape_text()})")
        self.last_solver = self.name
        return check_answer(qp, np.array(solver.result.x), self.name)

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        xi = self._solve(level_qp(prob))
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        return self._solve(weighted_qp(prob))
