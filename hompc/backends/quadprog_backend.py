"""Dense backend: eqs. (9)-(12) assembled as matrices and solved by quadprog.

quadprog implements the Goldfarb-Idnani dual active-set method for strictly
convex dense QPs. It is exact up to round-off and fast for the small dense
problems of one priority level, but strict: a constraint set that is
consistent only to round-off is reported as "constraints are inconsistent".
The solver layer avoids that trap by holding higher-priority inequalities with
a small positive tolerance and dropping rows that touch no free variable.

Capabilities: dense only; no warm start; equality constraints via ``meq``.

Known limitation: quadprog has no iteration limit, and on a degenerate QP (more rows active at
the optimum than have a positive multiplier) its active set can cycle without end, inside one
call. None of the committed runs meets one, but a change that moves a circle swap's trajectory by
round-off can. On 2026-12-24 four trajectories, each moved by a solver change that was then
taken back, met one each, all in the dense one-block path (``relaxed`` ->
``quadprog_equality_level``): an 18-variable level QP of the 200-robot omni swap (37 rows), a
72-variable one of the 50-robot mixed swap (63 rows of lengths 0.05 to 1.4), and, with every
call's rows scaled to unit length, one in the 100-robot omni swap and one in the 50-robot mixed
swap. Scaled rows solve the first two (20 and 25 iterations), but scaling every call only moved
the trajectories onto other cycles; scaling by powers of two changes nothing (quadprog's
arithmetic stays exactly the same). The way out is a dense solver with an iteration limit for
these level QPs (DAQP, with the golden answers captured again: ``ANSWERS_VERSION`` in
``tests/golden/capture.py``).
"""

from __future__ import annotations

import numpy as np
import quadprog

from hompc.backends import QPFailure, QPInfeasible
from hompc.qp import LevelProblem, WeightedProblem, level_qp_matrices, weighted_qp_matrices


def solve_dense_qp(Q, p, G, h, E=None, f=None) -> np.ndarray:
    """``argmin 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= h``, ``E xi = f``.

    Raises:
        QPInfeasible: quadprog found the constraints inconsistent.
        QPFailure: any other quadprog error (e.g. Q not positive definite).
    """
    Q = 0.5 * (Q + Q.T)
    n = Q.shape[0]
    meq = 0 if E is None else E.shape[0]
    if meq + G.shape[0] == 0:
        try:
            return quadprog.solve_qp(Q, -p)[0]
        except ValueError as exc:
            raise QPFailure(f"quadprog: {exc} (n={n})") from None
    # quadprog's convention: min 1/2 x'Gx - a'x  s.t.  Cq' x >= bq, first meq equalities.
    if meq:
        Cq = np.vstack([E, -G]).T
        bq = np.concatenate([f, -h])
    else:  # the same arrays without the empty equality block
        Cq = (-G).T
        bq = -h
    try:
        return quadprog.solve_qp(Q, -p, np.ascontiguousarray(Cq), bq, meq)[0]
    except ValueError as exc:
        msg = f"quadprog: {exc} (n={n}, {meq} equalities, {G.shape[0]} inequalities)"
        if "inconsistent" in str(exc):
            raise QPInfeasible(msg) from None
        raise QPFailure(msg) from None


class QuadprogBackend:
    """Eqs. (9)-(12) as dense matrices, solved by quadprog."""

    name = "quadprog"
    capabilities = "dense Goldfarb-Idnani active set; exact; no warm start"

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        Q, p, C_hat, d_hat = level_qp_matrices(prob)
        xi = solve_dense_qp(Q, p, C_hat, d_hat)
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        Q, p, G, h, E, f = weighted_qp_matrices(prob)
        return solve_dense_qp(Q, p, G, h, E, f)
