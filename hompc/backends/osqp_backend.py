"""OSQP backend: the level QP of eqs. (9)-(12) by ADMM, with solution polishing.

OSQP (Stellato et al.) is an operator-splitting (ADMM) solver for sparse QPs,
``min 1/2 x^T P x + q^T x`` s.t. ``l <= A x <= u``. ADMM converges slowly to
high accuracy, so it runs with ``eps_abs = eps_rel = 1e-9`` and *polishing*:
once the active set is guessed, OSQP solves the reduced KKT system exactly. An
answer is accepted only if it is feasible to 1e-7 relative
(:func:`hompc.backends._dense.check_answer`); OSQP's "solved inaccurate" is a failure.

Measured against the cvxpy backend (``python -m hompc bench solvers``): exact when
it answers (polishing; per-level agreement to 7e-8), but it fails (iteration limit,
"solved inaccurate") on about 13 % of the random hierarchies and on some MPC levels
with many degenerate held rows.

Capabilities: sparse (CSC input; the dense level matrices are converted, and they
are dense after the first null-space projection, so sparsity does not pay here);
warm start supported by OSQP but not used (a new problem per level); accuracy
limited by ADMM unless polishing succeeds.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

import numpy as np
import osqp
import scipy.sparse as sp

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends._dense import DenseQP, check_answer, level_qp, weighted_qp
from hompc.qp import LevelProblem, WeightedProblem

__all__ = ["OsqpBackend"]


@contextmanager
def _quiet_stdout():
    """Silence file descriptor 1 (C-level prints) for the duration of the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class OsqpBackend:
    """Eqs. (9)-(12) solved by OSQP (ADMM + polishing) on CSC matrices.

    Args:
        eps: absolute and relative tolerance; max_iter: ADMM iteration cap.
        eps_infeasible: OSQP's infeasibility tolerances (the level QPs are feasible and strictly
            convex, so a certificate can only come from round-off or slow convergence).
    """

    name = "osqp"
    capabilities = "sparse ADMM (OSQP) with polishing; tolerance eps; no warm start used"

    def __init__(self, eps: float = 1e-9, max_iter: int = 50_000, eps_infeasible: float = 1e-14) -> None:
        self.eps = float(eps)
        self.max_iter = int(max_iter)
        self.eps_infeasible = float(eps_infeasible)
        self.last_solver = ""

    def _solve(self, qp: DenseQP) -> np.ndarray:
        me, mi = qp.E.shape[0], qp.G.shape[0]
        A = sp.csc_matrix(np.vstack([qp.E, qp.G])) if me + mi else sp.csc_matrix((0, qp.n))
        lower = np.concatenate([qp.f, np.full(mi, -np.inf)])
        upper = np.concatenate([qp.f, qp.h])
        solver = osqp.OSQP()
        solver.setup(
            sp.triu(sp.csc_matrix(qp.Q), format="csc"),
            qp.p,
            A,
            lower,
            upper,
            verbose=False,
            eps_abs=self.eps,
            eps_rel=self.eps,
            max_iter=self.max_iter,
            polishing=True,
            polish_refine_iter=10,
            eps_prim_inf=self.eps_infeasible,
            eps_dual_inf=self.eps_infeasible,
        )
        with _quiet_stdout():  # OSQP's C code prints polishing notes even with verbose=False
            res = solver.solve(raise_error=False)
        status = res.info.status_val
        if status in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE, osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            raise QPInfeasible(f"osqp: {qp.what} is primal infeasible ({qp.shape_text()})")
        if status != osqp.SolverStatus.OSQP_SOLVED:
            raise QPFailure(f"osqp: {qp.what} ended with status {res.info.status!r} ({qp.shape_text()})")
        self.last_solver = self.name
        return check_answer(qp, res.x, self.name)

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        xi = self._solve(level_qp(prob))
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        return self._solve(weighted_qp(prob))
