"""Eqs. (5)-(7): the null space of a level's equalities, and the factors its closed form shares.

* :func:`hompc.null_space` is eqs. (6)-(7) as printed: the SVD ``M = U S V^T`` and the last
  ``n - r`` columns of ``V``, ``r = #{sigma_i > tau}``.
* :func:`svd` is the same factorisation with less call overhead (LAPACK ``gesdd``).
* :func:`qr_factor` is a pivoted QR whose rank is *certified* to be the SVD's ``r``, so its
  trailing columns of ``Q`` span the same null space; :func:`qr_closed_form` solves the
  level's regularised least squares from it. Tried first on large equality levels.
* :func:`blockwise_first_level`: the first equality level (``N_0 = I``) of a fleet often splits
  into one block per robot (the dynamics); its null space and closed form are then computed
  block by block, and reused while the matrix is unchanged (:func:`first_level_svd_stack` does
  the same for a stack of equal blocks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dgeqp3 as _geqp3
from scipy.linalg.lapack import dgesdd as _gesdd
from scipy.linalg.lapack import dorgqr as _orgqr
from scipy.linalg.lapack import dpotrf as _potrf
from scipy.linalg.lapack import dpotrs as _potrs
from scipy.linalg.lapack import dtrtri as _trtri

from hompc.blocks import find_blocks
from hompc.task import Task

_EPS = float(np.finfo(float).eps)

QR_MIN_SIZE = 16
"""Equality levels with ``min(rows, free variables)`` at least this try :func:`qr_factor` before the SVD."""

QR_KAPPA_MAX = 1e6
"""Largest certified condition number of the normal equations :func:`qr_closed_form` solves."""

BLOCKWISE_MIN_ROWS = 24
"""A first equality level with at least this many rows is checked for independent blocks of its own."""

FIRST_LEVEL_CACHE_MAX = 1 << 21
"""Largest first-level matrix (entries) whose factorisation is kept for the next call (16 MB)."""


def null_space(M: np.ndarray, tau: float = 1e-6) -> tuple[np.ndarray, int]:
    """Eqs. (6)-(7): orthonormal basis of the null space of ``M`` (m, n).

    With ``M = U S V^T`` (singular values decreasing), ``r`` counts the singular
    values above ``tau`` and the basis is the last ``n - r`` columns of ``V``.

    Returns:
        ``(V_null, r)`` with ``V_null`` of shape (n, n - r).
    """
    m, n = M.shape
    if m == 0 or n == 0:
        return np.eye(n), 0
    _, s, Vt = np.linalg.svd(M, full_matrices=True)
    r = int(np.count_nonzero(s > tau))
    return Vt[r:].T.copy(), r


def svd(M: np.ndarray):
    """``U, s, Vt`` of a 2-D matrix, full matrices (LAPACK gesdd directly: less call overhead)."""
    if M.shape[0] and M.shape[1]:
        U, s, Vt, info = _gesdd(M, compute_uv=1, full_matrices=1)
        if info == 0:
            return U, s, Vt
    return np.linalg.svd(M, full_matrices=True)


def svd_closed_form(factors, res: np.ndarray, sigma: float) -> np.ndarray:
    """``argmin ||M z + res||^2 + sigma ||z||^2`` from the SVD ``(U, s, Vt)`` of ``M``."""
    U, sv, Vt = factors
    q = sv.size
    return -(Vt[:q].T @ ((sv / (sv * sv + sigma)) * (U[:, :q].T @ res)))


def svd_null_basis(factors, tau: float) -> tuple[int, np.ndarray]:
    """``(r, V_null)`` of eqs. (6)-(7) from the SVD ``(U, s, Vt)``."""
    rank = int(np.count_nonzero(factors[1] > tau))
    return rank, factors[2][rank:].T


@dataclass
class QRFactor:
    """``M^T[:, piv] = Q R`` with a certified rank (see :func:`qr_factor`)."""

    Q: np.ndarray  # (nz, nz) orthogonal
    R1: np.ndarray  # (rank, m): the leading rows of R
    piv: np.ndarray  # (m,) row permutation of M
    rank: int
    norm: float  # ||M||_F
    s_low: float  # a lower bound on the rank-th singular value of M

    def null_basis(self) -> np.ndarray:
        """Orthonormal basis of the null space of ``M`` (nz, nz - rank), eq. (6)."""
        return self.Q[:, self.rank :]


def qr_factor(M: np.ndarray, tau: float) -> QRFactor | None:
    """Rank-revealing QR of ``M`` (m, nz) whose rank is certified to be the SVD's of eq. (7).

    ``M^T P = Q R`` (LAPACK ``geqp3``, column pivoting). Let ``r`` count the diagonal
    entries of ``R`` above ``tau``, ``R11`` its leading ``r x r`` block and ``R22`` the
    trailing block. Then ``sigma_r(M) >= sigma_min(R11) >= 1 / ||R11^-1||_F`` and
    ``sigma_{r+1}(M) <= ||R22||_2 <= ||R22||_F``. The
    factor is accepted only when these bounds put ``tau`` strictly between the two
    singular values with a margin ``delta = 64 max(m, nz) eps ||M||_F`` for round-off,
    *and* ``||R22||_F <= delta`` (``M`` is rank deficient to working precision, so the
    last ``nz - r`` columns of ``Q`` span the null space the SVD would give, to
    round-off). Otherwise ``None``: the caller takes the SVD.
    """
    m, nz = M.shape
    k = min(m, nz)
    qr, jpvt, tq, _, info = _geqp3(M.T)
    if info != 0 or not np.isfinite(qr).all():
        return None
    r = int(np.count_nonzero(np.abs(qr.diagonal()[:k]) > tau))
    norm = math.sqrt(float(np.einsum("ij,ij->", M, M)))
    delta = 64 * max(m, nz) * _EPS * norm
    R = qr[:k] * _upper_mask(k, m)  # R (the reflectors below the diagonal zeroed)
    R22 = R[r:, r:]
    t22 = math.sqrt(float(np.einsum("ij,ij->", R22, R22)))
    if not (t22 <= delta and t22 + delta < tau):
        return None
    R1 = R[:r]
    s_low = math.inf
    if r:
        inv, info = _trtri(R1[:, :r])
        if info != 0:
            return None
        s_low = 0.99 / math.sqrt(float(np.einsum("ij,ij->", inv, inv)))  # ||X||_2 <= ||X||_F
        if not s_low - delta > tau:
            return None
    if nz <= m:
        Q, _, info = _orgqr(qr[:, :nz], tq)
    else:
        full = np.zeros((nz, nz))
        full[:, :m] = qr
        Q, _, info = _orgqr(full, tq)
    if info != 0:
        return None
    return QRFactor(Q, R1, jpvt - 1, r, norm, s_low)


@lru_cache(maxsize=64)
def _upper_mask(k: int, m: int) -> np.ndarray:
    """(k, m) 1.0 on and above the diagonal, 0.0 below (read-only)."""
    mask = np.triu(np.ones((k, m)))
    mask.setflags(write=False)
    return mask


def qr_closed_form(f: QRFactor, res: np.ndarray, sigma: float) -> np.ndarray | None:
    """``argmin ||M z + res||^2 + sigma ||z||^2`` from a certified :class:`QRFactor`.

    With ``w = Q^T z``, ``M z = P R^T w``. ``R22`` is zero to working precision, so the
    last ``nz - r`` entries of ``w`` only cost ``sigma``: they are 0, and the first ``r``
    solve ``(R1 R1^T + sigma I) w1 = -R1 P^T res`` (Cholesky). ``None`` when the bound on
    that system's condition number, ``(||M||_F^2 + sigma) / (s_low^2 + sigma)``, exceeds
    ``QR_KAPPA_MAX`` (the caller takes the SVD).
    """
    r = f.rank
    if r == 0:
        return np.zeros(f.Q.shape[0])
    if (f.norm * f.norm + sigma) / (f.s_low * f.s_low + sigma) > QR_KAPPA_MAX:
        return None
    G = f.R1 @ f.R1.T
    G.flat[:: r + 1] += sigma
    c, info = _potrf(G)
    if info != 0:
        return None
    w, info = _potrs(c, f.R1 @ res[f.piv])
    if info != 0:
        return None
    return -(f.Q[:, :r] @ w)


def blockwise_first_level(A, b, x, sigma: float, tau: float):
    """Closed form and null space of the first equality level (``N = I``, nothing held) by blocks.

    The level's rows alone may split into blocks (``hompc.blocks.find_blocks``) even when
    later levels couple them: the dynamics rows of a fleet are one block per robot. The
    regularised least-squares step is then separable, and the block-diagonal union of the
    blocks' orthonormal null-space bases is an orthonormal basis of the level's null space
    with the same rank (the singular values are the union of the blocks'): the computation of
    one SVD of the whole level, in pieces.

    The factorisation depends on ``A`` only. When ``A`` is the same matrix as in the previous
    call with this shape and ``tau`` (the dynamics of a linear model, e.g. omnidirectional
    robots, are the same at every MPC step), it is reused: the same numbers, not recomputed.
    Matrices above ``FIRST_LEVEL_CACHE_MAX`` entries are not kept.

    Returns ``(z, (N, rank))``, or ``None`` when the rows do not split.
    """
    n = A.shape[1]
    key = ("blocks", A.shape, tau)
    hit = _first_level_hit(key, A)
    if hit is not None:
        factors, N, rank = hit
    else:
        blocks = find_blocks([Task._trusted(A, b, np.zeros((0, n)), np.zeros(0), "")])
        if blocks is None:
            return None
        factors, N, rank = _factor_blocks(blocks, n, tau)
        N.setflags(write=False)  # shared with later calls: nothing may change it in place
        _first_level_keep(key, A, (factors, N, rank))
    z = np.zeros(n)
    residual = A @ x - b
    for cols, rows, U, s, Vt in factors:
        z[cols] = block_minimisers(U, s, Vt, residual[rows], sigma)
    return z, (N, rank)


def block_minimisers(U, s, Vt, rs, sigma: float) -> np.ndarray:
    """(B, n_b) ``argmin ||M_j z + r_j||^2 + sigma ||z||^2`` of each block ``M_j = U_j S_j Vt_j`` of a stack
    (``rs``: (B, m_b), each block's residual): ``z_j = -V_j S_j (S_j^2 + sigma)^-1 U_j^T r_j``, as
    :func:`svd_closed_form` for one matrix."""
    q = s.shape[1]
    coef = (s / (s * s + sigma)) * np.einsum("bmq,bm->bq", U[:, :, :q], rs)
    return -np.einsum("bqz,bq->bz", Vt[:, :q, :], coef)


FIRST_LEVEL_CACHE: dict = {}
"""The last first-level factorisation per kind, shape and ``tau``: ``(A, factors)``."""


def _first_level_hit(key, A: np.ndarray):
    """The factors kept for ``key`` if they were computed from a matrix equal to ``A``, else ``None``."""
    hit = FIRST_LEVEL_CACHE.get(key)
    if hit is not None and np.array_equal(hit[0], A):
        return hit[1]
    return None


def _first_level_keep(key, A: np.ndarray, factors) -> None:
    """Keep ``factors`` of ``A`` for the next call (at most 8 entries; matrices up to ``FIRST_LEVEL_CACHE_MAX``)."""
    if A.size <= FIRST_LEVEL_CACHE_MAX:
        if len(FIRST_LEVEL_CACHE) >= 8:
            FIRST_LEVEL_CACHE.pop(next(iter(FIRST_LEVEL_CACHE)))
        FIRST_LEVEL_CACHE[key] = (A.copy(), factors)


def _factor_blocks(blocks, n: int, tau: float):
    """Batched SVD of each block of a split first level; the block-diagonal null-space basis."""
    factors, bases = [], []
    rank = 0
    for group in blocks.groups:
        U, s, Vt = np.linalg.svd(group.levels[0][0], full_matrices=True)
        factors.append((group.cols, group.rows[0], U, s, Vt))
        ranks = np.count_nonzero(s > tau, axis=1)
        rank += int(ranks.sum())
        for j in range(group.size):
            bases.append((group.cols[j], Vt[j, ranks[j] :, :].T))
    width = sum(V.shape[1] for _, V in bases)
    N = np.zeros((n, width))
    at = 0
    for cols, V in bases:
        N[cols, at : at + V.shape[1]] = V
        at += V.shape[1]
    return factors, N, rank


def first_level_svd_stack(A: np.ndarray, tau: float):
    """``np.linalg.svd(A)`` of a stack of first-level matrices (B, m, n), reused while ``A`` is unchanged.

    As :func:`blockwise_first_level` for one block: the dynamics of a linear model are the
    same at every MPC step, so the factors are the same numbers; compared entry by entry,
    kept up to ``FIRST_LEVEL_CACHE_MAX`` entries, handed out read-only.
    """
    key = ("batch", A.shape, tau)
    factors = _first_level_hit(key, A)
    if factors is None:
        factors = np.linalg.svd(A, full_matrices=True)
        for f in factors:
            f.setflags(write=False)
        _first_level_keep(key, A, factors)
    return factors
