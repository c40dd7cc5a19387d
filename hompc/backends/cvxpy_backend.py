"""Modelling backend: each level written in cvxpy the way the paper states it.

Where the quadprog backend assembles the matrices of eqs. (9)-(12), this one
writes the level's problem in terms of the task itself, so that the code can
be read against the paper line by line::

    x     = x_bar + N x_p                        # eq. (4) for this level
    cost  = 1/2 ||A_p x - b_p||^2                # eqs. (9)-(10), erratum fixed
          + sigma/2 ||x_p||^2 + 1/2 ||mu_p||^2   # eq. (9)
    s.t.  C_p x - d_p <= mu_p, mu_p >= 0         # eq. (11)-(12), first block
          C_bar x <= d_bar + mu_bar (+ tol)      # eq. (11)-(12), held block

The two formulations share only the null-space recursion; agreeing on every
level is therefore a real cross-check. The default solver under cvxpy is
DAQP (a dual active-set method, exact up to round-off); any cvxpy QP solver can
be chosen with ``CvxpyBackend(solver=...)``. Interior-point solvers (Clarabel,
PIQP) agree only to about 1e-5 relative on these problems: in the directions
that only ``sigma`` regularises the cost is nearly flat. Anything but an
optimal status raises.

Capabilities: any cvxpy QP solver; slower (a model is built per level).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from hompc.backends import QPFailure, QPInfeasible
from hompc.qp import LevelProblem, WeightedProblem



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


class CvxpyBackend:
    """The level QP (8) written as in the paper, solved through cvxpy.

    Args:
        solver: a cvxpy QP solver name (default ``"DAQP"``).
        **options: passed to ``Problem.solve``.
    """

    name = "cvxpy"
    capabilities = "cvxpy model of eq. (8); DAQP by default; readable, slower"

    def __init__(self, solver: str = "DAQP", **options) -> None:
        self.solver = solver
        self.options = options

    def _solve(self, problem: cp.Problem, what: str) -> None:
        solve_problem(problem, what, self.solver, **self.options)

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        x_p = cp.Variable(prob.nz, name="x_p")
        x = prob.x_bar + prob.N @ x_p
        cost = 0.5 * prob.sigma * cp.sum_squares(x_p)
        constraints = []
        if prob.A.shape[0]:
            cost += 0.5 * cp.sum_squares(prob.A @ x - prob.b)
        mu_p = None
        if prob.k:
            mu_p = cp.Variable(prob.k, name="mu_p")
            cost += 0.5 * cp.sum_squares(mu_p)
            constraints += [prob.C @ x - prob.d <= mu_p, mu_p >= 0]
        if prob.C_held.shape[0]:
            constraints.append(prob.C_held @ x <= prob.held_bound)
        self._solve(cp.Problem(cp.Minimize(cost), constraints), f"level {prob.index} ({prob.name!r})")
        mu = np.asarray(mu_p.value, dtype=float) if mu_p is not None else np.zeros(0)
        return np.asarray(x_p.value, dtype=float), mu

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        x = cp.Variable(prob.n, name="x")
        cost = 0.5 * prob.sigma * cp.sum_squares(x)
        if prob.A_soft.shape[0]:
            cost += 0.5 * cp.sum_squares(prob.A_soft @ x - prob.b_soft)
        constraints = []
        w_val = np.zeros(0)
        w = None
        if prob.k:
            w = cp.Variable(prob.k, name="w")
            cost += 0.5 * (1.0 + prob.sigma) * cp.sum_squares(w)
            constraints += [prob.C_soft @ x - w <= prob.d_soft, w >= 0]
        if prob.A_hard.shape[0]:
            constraints.append(prob.A_hard @ x == prob.b_hard)
        if prob.C_hard.shape[0]:
            constraints.append(prob.C_hard @ x <= prob.d_hard)
        self._solve(cp.Problem(cp.Minimize(cost), constraints), "the weighted QP")
        if w is not None:
            w_val = np.asarray(w.value, dtype=float)
        return np.concatenate([np.asarray(x.value, dtype=float), w_val])
