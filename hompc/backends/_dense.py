"""What the extra backends share: the dense QP of a level or of the weighted baseline, and a check of the answer.

Every backend here solves one problem form::

    min  1/2 xi^T Q xi + p^T xi   s.t.  G xi <= h,  E xi = f

built by :func:`hompc.qp.level_qp_matrices` (no equalities) or
:func:`hompc.qp.weighted_qp_matrices`. A status flag is never trusted alone:
:func:`check_answer` measures the answer's constraint violation and the backend
raises :class:`~hompc.backends.QPFailure` when it exceeds :data:`FEASIBILITY_TOL`
(relative), the margin the solver layer allows on held rows (see
:func:`hompc.hqp.solve_hierarchical`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hompc.backends import QPFailure
from hompc.qp import LevelProblem, WeightedProblem, level_qp_matrices, weighted_qp_matrices

__all__ = ["DenseQP", "FEASIBILITY_TOL", "check_answer", "level_qp", "weighted_qp", "relative_violation"]

#: Largest relative violation ``(G xi - h) / max(1, |h|)`` (or ``|E xi - f|``) an answer may have.
FEASIBILITY_TOL = 1e-7


@dataclass(frozen=True)
class DenseQP:
    """``min 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= h``, ``E xi = f``.

    Shapes: Q (n, n), p (n,), G (mi, n), h (mi,), E (me, n), f (me,).
    """

    Q: np.ndarray
    p: np.ndarray
    G: np.ndarray
    h: np.ndarray
    E: np.ndarray
    f: np.ndarray
    what: str

    @property
    def n(self) -> int:
        return self.Q.shape[0]

    def shape_text(self) -> str:
        return f"n={self.n}, {self.E.shape[0]} equalities, {self.G.shape[0]} inequalities"


def level_qp(prob: LevelProblem) -> DenseQP:
    """The level QP of eqs. (9)-(12) as a :class:`DenseQP` (no equalities)."""
    Q, p, G, h = level_qp_matrices(prob)
    n = Q.shape[0]
    return DenseQP(0.5 * (Q + Q.T), p, G, h, np.zeros((0, n)), np.zeros(0), f"level {prob.index} ({prob.name!r})")


def weighted_qp(prob: WeightedProblem) -> DenseQP:
    """The weighted baseline as a :class:`DenseQP`."""
    Q, p, G, h, E, f = weighted_qp_matrices(prob)
    return DenseQP(0.5 * (Q + Q.T), p, G, h, E, f, "the weighted QP")


def relative_violation(qp: DenseQP, xi: np.ndarray) -> float:
    """Largest relative violation of the QP's constraints at ``xi`` (0 if all hold)."""
    worst = 0.0
    if qp.G.shape[0]:
        worst = max(worst, float(np.max((qp.G @ xi - qp.h) / np.maximum(1.0, np.abs(qp.h)))))
    if qp.E.shape[0]:
        worst = max(worst, float(np.max(np.abs(qp.E @ xi - qp.f) / np.maximum(1.0, np.abs(qp.f)))))
    return worst


def check_answer(qp: DenseQP, xi, solver: str, tol: float = FEASIBILITY_TOL) -> np.ndarray:
    """Return ``xi`` as a float vector if it is finite, of the right size and feasible to ``tol``.

    Raises:
        QPFailure: naming the solver, the problem and the violation.
    """
    if xi is None:
        raise QPFailure(f"{solver}: no answer for {qp.what} ({qp.shape_text()})")
    xi = np.asarray(xi, dtype=float).reshape(-1)
    if xi.shape != (qp.n,) or not np.all(np.isfinite(xi)):
        raise QPFailure(f"{solver}: answer for {qp.what} has shape {xi.shape} or non-finite entries")
    worst = relative_violation(qp, xi)
    if worst > tol:
        raise QPFailure(
            f"{solver}: answer for {qp.what} violates its constraints by {worst:.2g} (relative) > {tol:g} "
            f"({qp.shape_text()})"
        )
    return xi
