"""The QP sub-problems that the backends solve.

Two problem kinds, both plain data:

* :class:`LevelProblem` -- one priority level of the hierarchy, eq. (8),
  already expressed in the free coordinates ``z`` of the current null space
  ``N`` (``x = x_bar + N z``). :func:`level_qp_matrices` assembles
  eqs. (9)-(12) from it, through :func:`level_qp_arrays`, the one place where
  they are written out (every solver path and backend but cvxpy, which states
  the level QP in its own terms, uses it).
* :class:`WeightedProblem` -- the single QP of the weighted baseline.

The solver layer (:mod:`hompc.hqp`) builds these; backends
(:mod:`hompc.backends`) only solve them. No module here depends on a backend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["LevelProblem", "WeightedProblem", "level_qp_arrays", "level_qp_matrices", "mv", "weighted_qp_matrices"]


@dataclass(frozen=True)
class LevelProblem:
    """Level ``p`` of eq. (8) in the coordinates of the null space ``N_{p-1}``.

    Find ``z`` (the paper's partial solution ``x_p``) and slack ``mu`` (k,)::

        min  1/2 ||A (x_bar + N z) - b||^2 + sigma/2 ||z||^2 + 1/2 ||mu||^2
        s.t. C (x_bar + N z) - d <= mu,          (task inequalities, eq. 11 row 1)
             mu >= 0,                            (harmless, see errata)
             C_held (x_bar + N z) <= held_bound  (higher levels, eq. 11 row 2)

    ``held_bound`` already contains the optimal slacks of the higher levels
    and the hold tolerance (``d_bar + mu_bar + tol`` in eq. 12).

    Attributes:
        A: (m, n) equality rows of the level; b: (m,).
        C: (k, n) inequality rows of the level; d: (k,).
        x_bar: (n,) global solution of the higher levels, eq. (4).
        N: (n, nz) orthonormal null-space basis of the higher equalities, eq. (5).
        C_held: (h, n) inequality rows of all higher levels that still touch a
            free variable (rows with ``C_held N = 0`` are dropped).
        held_bound: (h,) their bounds.
        sigma: regularisation of eq. (9), on the ``z`` block only.
        name: label of the level, for messages.
        index: position of the level, 0 = highest priority.
    """

    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    d: np.ndarray
    x_bar: np.ndarray
    N: np.ndarray
    C_held: np.ndarray
    held_bound: np.ndarray
    sigma: float
    name: str = ""
    index: int = 0

    @property
    def nz(self) -> int:
        """Number of free coordinates, ``n_x - r`` after eq. (7)."""
        return self.N.shape[1]

    @property
    def k(self) -> int:
        """Number of slack variables (inequality rows of the level)."""
        return self.C.shape[0]


def level_qp_matrices(prob: LevelProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (9)-(12): ``Q_p, p_p, C_hat_p, d_hat_p`` of the level QP (8) of ``prob``.

    The products of :func:`level_qp_arrays` computed from the problem's matrices.

    Returns:
        ``(Q, p, C_hat, d_hat)`` with shapes (nz+k, nz+k), (nz+k,),
        (k + k + h, nz+k), (k + k + h,).
    """
    N = prob.N
    return level_qp_arrays(
        prob.A @ N,
        prob.A @ prob.x_bar - prob.b,
        prob.C @ N,
        prob.d - prob.C @ prob.x_bar,
        prob.C_held @ N,
        prob.held_bound - prob.C_held @ prob.x_bar,
        prob.sigma,
    )


def level_qp_arrays(AN, res, CN, gap, HN, held_gap, sigma: float):
    """Eqs. (9)-(12), assembled once for every caller, from the level's products with ``N``.

    The decision vector is ``xi = [z; mu]`` (nz + k,). With ``AN = A N``, ``res = A x_bar - b``,
    ``CN = C N``, ``gap = d - C x_bar``, ``HN = C_held N`` and ``held_gap = held_bound -
    C_held x_bar``::

        Q_p     = [[AN^T AN + sigma I, 0], [0, I]]                       (9)
        p_p     = [AN^T res; 0]                                          (10)
        C_hat_p = [[CN, -I], [0, -I], [HN, 0]]                           (11)
        d_hat_p = [gap; 0; held_gap]                                     (12)

    Eq. (10) is printed with ``A_p^T x_bar``; the gradient of the
    least-squares cost needs ``A_p x_bar`` (erratum). The middle block row of
    (11)-(12) is the slack sign ``mu >= 0``, which the paper leaves implicit:
    it does not change the optimum and keeps the QP bounded in ``mu``. A level
    without inequalities (k = 0) has no slack block: ``xi = z``.

    The matrices may also be ``scipy.sparse`` (2-D): the result is then sparse too, for
    a sparse QP solver. Every dense argument may carry one leading batch dimension (a stack of equal-shape
    blocks, :mod:`hompc.blocks`); the matrices then do too. With ``k = 0`` the
    returned ``C_hat`` and ``d_hat`` are ``HN`` and ``held_gap`` themselves.

    Returns:
        ``(Q, p, C_hat, d_hat)`` with shapes (nz+k, nz+k), (nz+k,),
        (k + k + h, nz+k), (k + k + h,) (after the batch dimension, if any).
    """
    if sp.issparse(AN):
        return _level_qp_sparse(AN, res, CN, gap, HN, held_gap, sigma)
    batch = AN.shape[:-2]
    nz, k, h = AN.shape[-1], CN.shape[-2], HN.shape[-2]
    ANt = np.swapaxes(AN, -1, -2)
    G = ANt @ AN
    if batch:
        diag = np.arange(nz)
        G[..., diag, diag] += sigma
    else:
        if not G.flags.c_contiguous:
            G = np.ascontiguousarray(G)
        G.reshape(-1)[:: nz + 1] += sigma  # contiguous: reshape is a view of G
    p = mv(ANt, res)
    if k == 0:  # no slack block: xi = z, and only the held rows constrain it
        return G, p, HN, held_gap
    Q = np.zeros((*batch, nz + k, nz + k))
    Q[..., :nz, :nz] = G
    minus_eye = -np.eye(k)
    Q[..., nz:, nz:] = -minus_eye
    p = np.concatenate([p, np.zeros((*batch, k))], axis=-1)
    C_hat = np.zeros((*batch, 2 * k + h, nz + k))
    C_hat[..., :k, :nz] = CN
    C_hat[..., :k, nz:] = minus_eye
    C_hat[..., k : 2 * k, nz:] = minus_eye
    C_hat[..., 2 * k :, :nz] = HN
    d_hat = np.concatenate([gap, np.zeros((*batch, k)), held_gap], axis=-1)
    return Q, p, C_hat, d_hat


def _level_qp_sparse(AN, res, CN, gap, HN, held_gap, sigma: float):
    """:func:`level_qp_arrays` with ``scipy.sparse`` matrices (2-D; the matrices come back sparse, CSC)."""
    nz, k = AN.shape[1], CN.shape[0]
    G = (AN.T @ AN + sigma * sp.identity(nz)).tocsc()
    p = AN.T @ res
    if k == 0:
        return G, p, sp.csc_array(HN), held_gap
    eye = sp.identity(k, format="csc")
    Q = sp.block_diag([G, eye], format="csc")
    C_hat = sp.bmat([[CN, -eye], [None, -eye], [HN, None]], format="csc")
    return Q, np.concatenate([p, np.zeros(k)]), C_hat, np.concatenate([gap, np.zeros(k), held_gap])


def mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix times vector, ``(m, n) @ (n,)``, or batched, ``(B, m, n) @ (B, n) -> (B, m)``."""
    if M.ndim == 2:
        return M @ v
    return np.matmul(M, v[..., None])[..., 0]


@dataclass(frozen=True)
class WeightedProblem:
    """The weighted baseline as one QP over ``xi = [x; w]``.

    ::

        min  1/2 ||A_soft x - b_soft||^2 + 1/2 ||w||^2 + sigma/2 ||[x; w]||^2
        s.t. C_soft x - w <= d_soft,   w >= 0,
             A_hard x = b_hard,        C_hard x <= d_hard

    The soft rows arrive already multiplied by their task weights (so the
    weights are squared in the cost); weight ``inf`` tasks are the hard rows.
    """

    A_soft: np.ndarray
    b_soft: np.ndarray
    C_soft: np.ndarray
    d_soft: np.ndarray
    A_hard: np.ndarray
    b_hard: np.ndarray
    C_hard: np.ndarray
    d_hard: np.ndarray
    sigma: float

    @property
    def n(self) -> int:
        return self.A_soft.shape[1]

    @property
    def k(self) -> int:
        return self.C_soft.shape[0]


def weighted_qp_matrices(prob: WeightedProblem):
    """Dense matrices of the weighted QP over ``xi = [x; w]``.

    Returns:
        ``(Q, p, G, h, E, f)`` for ``min 1/2 xi^T Q xi + p^T xi`` subject to
        ``G xi <= h`` and ``E xi = f``.
    """
    n, k = prob.n, prob.k
    Q = np.zeros((n + k, n + k))
    Q[:n, :n] = prob.A_soft.T @ prob.A_soft + prob.sigma * np.eye(n)
    Q[n:, n:] = (1.0 + prob.sigma) * np.eye(k)
    p = np.concatenate([-prob.A_soft.T @ prob.b_soft, np.zeros(k)])
    kh = prob.C_hard.shape[0]
    G = np.zeros((2 * k + kh, n + k))
    G[:k, :n] = prob.C_soft
    G[:k, n:] = -np.eye(k)
    G[k : 2 * k, n:] = -np.eye(k)
    G[2 * k :, :n] = prob.C_hard
    h = np.concatenate([prob.d_soft, np.zeros(k), prob.d_hard])
    E = np.zeros((prob.A_hard.shape[0], n + k))
    E[:, :n] = prob.A_hard
    return Q, p, G, h, E, prob.b_hard.copy()
