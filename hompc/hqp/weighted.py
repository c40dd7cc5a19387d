"""The weighted baseline of Section V-A: every task in one QP, its rows scaled by a weight.

Priorities play no role here: a lower task can degrade a higher one whenever the weights let
it. The paper compares the hierarchy against this baseline (Table I, Fig. 2, Table II).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hompc.backends import QPFailure, QPInfeasible, get_backend
from hompc.errors import InfeasibleError, SolverError, TaskError
from hompc.hqp.reports import FinalResiduals
from hompc.qp import WeightedProblem
from hompc.task import Level, Task


@dataclass
class TaskReport(FinalResiduals):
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

    def residuals(self) -> tuple[np.ndarray, np.ndarray]:
        """``(eq (T,), ineq (T,))``: each task's ``eq_residual`` and ``ineq_violation`` at ``x``."""
        return np.array([r.eq_residual for r in self.tasks]), np.array([r.ineq_violation for r in self.tasks])


def _split_weight(w, name: str) -> tuple[float, float]:
    if isinstance(w, Sequence) and not isinstance(w, str):
        if len(w) != 2:
            raise TaskError(f"task {name!r}: a weight pair must be (w_eq, w_ineq), got {w!r}")
        we, wi = float(w[0]), float(w[1])
    else:
        we = wi = float(w)
    for v in (we, wi):
        if math.isnan(v) or v <= 0:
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
    for t, (we, wi) in zip(tasks, pairs):  # (we, wi are floats: math.isinf)
        hard_eq, hard_ineq = math.isinf(we), math.isinf(wi)
        if hard_eq:
            hard_A.append(t.A), hard_b.append(t.b)
        else:
            soft_A.append(we * t.A), soft_b.append(we * t.b)
        if hard_ineq:
            hard_C.append(t.C), hard_d.append(t.d)
        else:
            soft_C.append(wi * t.C), soft_d.append(wi * t.d)
        if hard_eq or hard_ineq:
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
