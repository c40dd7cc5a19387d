"""Dense backend: eqs. (9)-(12) assembled as matrices and solved by quadprog.

quadprog implements the Goldfarb-Idnani dual active-set method for strictly
convex dense QPs. It is exact up to round-off and fast for the small dense
problems of one priority level, but strict: a constraint set that is
consistent only to round-off is reported as "constraints are inconsistent".
The solver layer avoids that trap by holding higher-priority inequalities with
a small positive tolerance and dropping rows that touch no free variable.

Capabilities: dense only; no warm start; equality constraints via ``meq``.

Known limitation: quadprog has no iteration limit, and on a degenerate QP (more rows active at
the optimum than have a positive multiplier) whose rows differ in length its active set can
cycle without end. Seen twice on circle swaps (2026-12-24), each on a trajectory that a solver
change had moved: an 18-variable level QP of the 200-robot omni swap (37 held rows, row norms
0.07 to 1.4) ran for over ten minutes, and a 72-variable one of the 50-robot mixed swap (63 rows,
norms 0.05 to 1.4) for over twenty. With the rows scaled to unit length they take 20 and 25
iterations (0.6 ms), so every call here scales them (:func:`unit_rows`); scaling by powers of two
does not help, since it leaves quadprog's arithmetic exactly as it was. This is not a proof that
no QP can cycle: a hang would still be quadprog's, inside one call.
"""

from __future__ import annotations

import numpy as np
import quadprog

from hompc.backends import QPFailure, QPInfeasible
from hompc.qp import LevelProblem, WeightedProblem, level_qp_matrices, weighted_qp_matrices


def unit_rows(C: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows ``C xi <= d`` (or ``=``) scaled to unit length: the same constraints, for quadprog.

    quadprog has no iteration limit, and on degenerate QPs whose rows differ in length its
    active set has cycled without end (see the module docstring). Scaled rows take it along
    another path of round-off; rows of zero length stay as they are.
    """
    norms = np.sqrt(np.einsum("ij,ij->i", C, C))
    scale = np.ones_like(norms)
    np.divide(1.0, norms, out=scale, where=norms > 0)
    return C * scale[:, None], d * scale


def solve_dense_qp(Q, p, G, h, E=None, f=None) -> np.ndarray:
    """``argmin 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= h``, ``E xi = f`` (rows scaled by :func:`unit_rows`).

    Raises:
        QPInfeasible: quadprog found the constraints inconsistent.
        QPFailure: any other quadprog error (e.g. Q not positive definite).
    """
    Q = 0.5 * (Q + Q.T)
    n = Q.shape[0]
    meq = 0 if E is None else E.shape[0]
    G, h = unit_rows(G, h)
    if meq:
        E, f = unit_rows(E, f)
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
