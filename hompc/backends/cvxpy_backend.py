"""Modelling backend: each level written in cvxpy the way the paper states it.

The level QP (8) is written block by block as printed, with the two decision
variables ``x_p`` and ``mu_p`` kept apart, so the code can be read against
the paper line by line::

    cost = 1/2 x_p^T (N^T A^T A N + sigma I) x_p + (N^T A^T (A x_bar - b))^T x_p
         + 1/2 ||mu_p||^2                                     # eqs. (9)-(10)
    s.t.   C_p N x_p - mu_p <= d_p - C_p x_bar,  mu_p >= 0     # eqs. (11)-(12), row 1
           C_bar N x_p      <= d_bar + mu_bar - C_bar x_bar   # eqs. (11)-(12), row 2

It builds these blocks itself (it does not call
:func:`hompc.qp.level_qp_matrices`), so agreement with the quadprog backend
checks both the code and the solver.

Solvers. cvxpy hands the QP to a chain of solvers, first to last, and keeps
the first answer that has an optimal status *and* satisfies the constraints
to 1e-9 (relative): DAQP (dual active set, exact up to round-off) with tight
tolerances, DAQP with its default tolerances, then Clarabel (interior point)
with tight tolerances, then PIQP (interior point) with tight tolerances (if no
answer is that feasible, the most feasible one within 1e-7 is taken, the margin
the solver layer allows). DAQP can cycle on the degenerate sets of held rows
that contradictory levels leave behind; Clarabel then answers, agreeing with
the active-set solvers to about 1e-5 relative on these problems (the cost is
nearly flat in the directions only ``sigma`` regularises). On a few of them
DAQP reports the level infeasible and Clarabel ends "inaccurate"; PIQP answers
those. The solver that
answered is ``last_solver`` and goes into each
:class:`~hompc.hqp.LevelReport`. If every solver fails, :class:`QPFailure`
(or :class:`QPInfeasible`, if the first solver called the QP infeasible) is
raised. Pass ``chain=[(name, options), ...]`` to choose others.

Capabilities: any cvxpy QP solver; slower (a model is built per level).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from hompc.backends import QPFailure, QPInfeasible
from hompc.qp import LevelProblem, WeightedProblem

#: The default solver chain: (cvxpy solver name, options), tried in order.
DEFAULT_CHAIN: tuple[tuple[str, dict], ...] = (
    ("DAQP", dict(primal_tol=1e-10, dual_tol=1e-12)),
    ("DAQP", {}),
    ("CLARABEL", dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=500)),
    ("PIQP", dict(eps_abs=1e-10, eps_rel=1e-10)),
)

#: The interior-point solvers of the chain: their answers are accurate to about 1e-5 only.
INTERIOR_POINT = ("CLARABEL", "PIQP")

#: An answer this feasible (relative) is taken at once.
ACCEPT_TOL = 1e-9
#: Failing that, the most feasible answer of the chain is taken if it is within this
#: (the margin the solver layer allows on held rows beyond the hold tolerance).
LAST_RESORT_TOL = 1e-7


def solve_problem(problem: cp.Problem, what: str, solver: str = "DAQP", **options) -> None:
    """Solve a cvxpy problem; raise unless the status is optimal."""
    try:
        problem.solve(solver=solver, **options)
    except cp.error.SolverError as exc:
        raise QPFailure(f"cvxpy/{solver} failed on {what}: {exc}") from None
    status = problem.status
    if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        raise QPInfeasible(f"cvxpy/{solver}: {what} is infeasible (status {status})")
    if status != cp.OPTIMAL:
        raise QPFailure(f"cvxpy/{solver}: {what} ended with status {status!r}")


def _violation(G: np.ndarray, h: np.ndarray, v: np.ndarray) -> float:
    """Largest relative violation of ``G v <= h``."""
    if G.shape[0] == 0:
        return 0.0
    return float(np.max((G @ v - h) / np.maximum(1.0, np.abs(h))))


class CvxpyBackend:
    """The level QP (8) written as in the paper, solved through cvxpy.

    Args:
        chain: ``[(solver name, options), ...]`` tried in order (default
            :data:`DEFAULT_CHAIN`).
    """

    name = "cvxpy"
    capabilities = "cvxpy model of eq. (8); DAQP, then Clarabel and PIQP; readable, slower"

    def __init__(self, chain=DEFAULT_CHAIN) -> None:
        self.chain = tuple(chain)
        if not self.chain:
            raise ValueError("CvxpyBackend needs at least one solver in its chain")
        self.last_solver = ""

    def _solve(self, problem: cp.Problem, what: str, check) -> None:
        """Run the chain; ``check()`` returns the relative violation of the answer."""
        errors: list[QPFailure] = []
        best = None  # (violation, solver, values)
        for solver, options in self.chain:
            try:
                solve_problem(problem, what, solver, **options)
            except QPFailure as exc:
                errors.append(exc)
                continue
            worst = check()
            if worst <= ACCEPT_TOL:
                self.last_solver = solver
                return
            errors.append(QPFailure(f"cvxpy/{solver}: answer violates its constraints by {worst:.2g} (relative)"))
            if best is None or worst < best[0]:
                best = (worst, solver, [v.value.copy() for v in problem.variables()])
        if best is not None and best[0] <= LAST_RESORT_TOL:
            for var, value in zip(problem.variables(), best[2]):
                var.value = value
            self.last_solver = best[1]
            return
        kind = type(errors[0]) if isinstance(errors[0], QPInfeasible) else QPFailure
        raise kind("; ".join(str(e) for e in errors))

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        N, x_bar = prob.N, prob.x_bar
        A_p, b_p, C_p, d_p = prob.A, prob.b, prob.C, prob.d
        C_bar, bound = prob.C_held, prob.held_bound  # bound = d_bar + mu_bar* (+ tol), eq. (13)
        x_p = cp.Variable(prob.nz, name="x_p")
        # eq. (9), x block: N^T A^T A N + sigma I;  eq. (10), erratum fixed: N^T A^T (A x_bar - b)
        Q_x = N.T @ A_p.T @ A_p @ N + prob.sigma * np.eye(prob.nz)
        p_x = N.T @ A_p.T @ (A_p @ x_bar - b_p)
        cost = 0.5 * cp.quad_form(x_p, cp.psd_wrap(0.5 * (Q_x + Q_x.T))) + p_x @ x_p
        constraints = []
        mu_p = None
        if prob.k:
            mu_p = cp.Variable(prob.k, name="mu_p")
            cost += 0.5 * cp.sum_squares(mu_p)  # eq. (9), slack block: I
            # eqs. (11)-(12), first block row: C_p N x_p - mu_p <= d_p - C_p x_bar
            constraints += [C_p @ N @ x_p - mu_p <= d_p - C_p @ x_bar, mu_p >= 0]
        held_G, held_h = C_bar @ N, bound - C_bar @ x_bar
        if C_bar.shape[0]:
            # eqs. (11)-(12), second block row: C_bar N x_p <= d_bar + mu_bar - C_bar x_bar
            constraints.append(held_G @ x_p <= held_h)

        def check() -> float:
            z = np.asarray(x_p.value, dtype=float)
            worst = _violation(held_G, held_h, z)
            if mu_p is not None:
                mu = np.asarray(mu_p.value, dtype=float)
                worst = max(worst, _violation(C_p @ N, d_p - C_p @ x_bar + mu, z), float(np.max(-mu, initial=0.0)))
            return worst

        self._solve(cp.Problem(cp.Minimize(cost), constraints), f"level {prob.index} ({prob.name!r})", check)
        mu = np.asarray(mu_p.value, dtype=float) if mu_p is not None else np.zeros(0)
        return np.asarray(x_p.value, dtype=float), mu

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        x = cp.Variable(prob.n, name="x")
        cost = 0.5 * prob.sigma * cp.sum_squares(x)
        if prob.A_soft.shape[0]:
            cost += 0.5 * cp.sum_squares(prob.A_soft @ x - prob.b_soft)
        constraints = []
        w = None
        if prob.k:
            w = cp.Variable(prob.k, name="w")
            cost += 0.5 * (1.0 + prob.sigma) * cp.sum_squares(w)
            constraints += [prob.C_soft @ x - w <= prob.d_soft, w >= 0]
        if prob.A_hard.shape[0]:
            constraints.append(prob.A_hard @ x == prob.b_hard)
        if prob.C_hard.shape[0]:
            constraints.append(prob.C_hard @ x <= prob.d_hard)

        def check() -> float:
            xv = np.asarray(x.value, dtype=float)
            worst = _violation(prob.C_hard, prob.d_hard, xv)
            if prob.A_hard.shape[0]:
                eq = np.abs(prob.A_hard @ xv - prob.b_hard) / np.maximum(1.0, np.abs(prob.b_hard))
                worst = max(worst, float(eq.max()))
            return worst

        self._solve(cp.Problem(cp.Minimize(cost), constraints), "the weighted QP", check)
        w_val = np.asarray(w.value, dtype=float) if w is not None else np.zeros(0)
        return np.concatenate([np.asarray(x.value, dtype=float), w_val])
