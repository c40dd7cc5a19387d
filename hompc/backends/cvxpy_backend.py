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
checks both the code and the solver. The default solver under cvxpy is
DAQP (a dual active-set method, exact up to round-off); any cvxpy QP solver can
be chosen with ``CvxpyBackend(solver=...)``. DAQP is run with tight
tolerances; when it fails (it can cycle on the degenerate held rows that
contradictory levels leave behind) the level is solved again by Clarabel,
an interior-point method that agrees only to about 1e-5 relative on these
problems (the cost is nearly flat in the directions only ``sigma``
regularises). The solver actually used is ``last_solver`` and goes into each
:class:`~hompc.hqp.LevelReport`. If both fail, :class:`QPFailure` is raised.

Capabilities: any cvxpy QP solver; slower (a model is built per level).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from hompc.backends import QPFailure, QPInfeasible
from hompc.qp import LevelProblem, WeightedProblem

#: DAQP's default primal tolerance (1e-6) is far looser than quadprog's round-off.
DAQP_OPTIONS = dict(primal_tol=1e-10, dual_tol=1e-12)
#: Settings of the fallback solvers (used when the first solver fails).
FALLBACK_OPTIONS = {"CLARABEL": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=500)}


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

    def __init__(self, solver: str = "DAQP", fallback: str | None = "CLARABEL", **options) -> None:
        self.solver = solver
        self.fallback = fallback
        self.options = dict(DAQP_OPTIONS, **options) if solver == "DAQP" else options
        self.last_solver = ""

    def _solve(self, problem: cp.Problem, what: str) -> None:
        try:
            solve_problem(problem, what, self.solver, **self.options)
            self.last_solver = self.solver
        except QPFailure as first:
            if not self.fallback:
                raise
            try:
                solve_problem(problem, what, self.fallback, **FALLBACK_OPTIONS.get(self.fallback, {}))
            except QPFailure as second:
                # keep "infeasible" if the first solver said so: the solver layer
                # then retries with a wider hold margin
                raise type(first)(f"{first}; fallback: {second}") from None
            self.last_solver = self.fallback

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
        if C_bar.shape[0]:
            # eqs. (11)-(12), second block row: C_bar N x_p <= d_bar + mu_bar - C_bar x_bar
            constraints.append(C_bar @ N @ x_p <= bound - C_bar @ x_bar)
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
