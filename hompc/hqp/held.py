"""Eq. (13): the inequality rows of the higher levels, held at their optimal slack.

After level ``p`` its rows ``C_p`` join the held stack ``C_bar`` with the bound
``d_p + mu_p``, so that no lower level can increase their violation. Two numerical
guards from the reproduction notes (eqs. 11-12):

* a held row ``c`` that no longer touches a free variable (``||c N|| <= drop_tolerance
  ||c||``) is dropped from the level QP: it cannot move, and dense active-set solvers
  reject sets that are consistent only to round-off (:func:`drop_test`);
* held rows get a small relative margin ``tol * max(1, |bound|)``, and their bounds are
  re-read from the actual solution after every level (``max(bound, C_bar x)``), so the
  margin cannot compound.

:func:`priority_lost` is the error raised when an answer raises a held row by more than
its margin: strict priority would be lost, and the solver says so instead of going on.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hompc.errors import SolverError


def drop_test(C_all, h: int, N, drops: list, drop_tolerance: float, prods: HeldProducts | None = None) -> np.ndarray:
    """(h,) the held rows ``c`` with ``||c N|| > drop_tolerance ||c||`` (kept in the level QP).

    ``C N`` comes from ``prods`` when given (updated along the null-space chain), else directly.
    """
    if not h:
        return np.ones(0, dtype=bool)
    if prods is not None:
        HN = prods.rows(h, N)
    else:
        HN = C_all[:h] if N is None else C_all[:h] @ N
    return np.sqrt(np.einsum("ij,ij->i", HN, HN)) > row_norms(C_all, drops, drop_tolerance)[1][:h]


def row_norms(C_all, drops: list, drop_tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """``||c||`` of every stacked inequality row and its drop limit ``drop_tolerance ||c||``, computed once."""
    if not drops:
        norm = np.sqrt(np.einsum("ij,ij->i", C_all, C_all))
        drops.append((norm, drop_tolerance * np.maximum(norm, 1e-300)))
    return drops[0]


def as_csr(M) -> sp.csr_array:
    """``M`` as a ``csr_array`` (no copy when it already is one)."""
    if type(M) is sp.csr_array:
        return M
    if type(M) is np.ndarray and M.size == 0:  # a level without rows: scipy's conversion costs 0.1 ms
        return _empty_csr(*M.shape)
    return sp.csr_array(M)


def _empty_csr(m: int, n: int) -> sp.csr_array:
    """An ``(m, n)`` ``csr_array`` without entries."""
    return sp.csr_array((np.zeros(0), np.zeros(0, dtype=np.int32), np.zeros(m + 1, dtype=np.int32)), shape=(m, n))


def take_rows(M, rows: np.ndarray, position: np.ndarray | None = None, width: int | None = None) -> sp.csr_array:
    """``M[rows]`` as a ``csr_array``, gathered in one pass (scipy's row indexing, without its overhead).

    With ``position`` (each column's new index, ``-1`` for a column left out) and ``width``
    (the number of new columns), also the columns: ``M[rows][:, cols]``; entries in columns
    left out are dropped. The result has the same entries in the same order as scipy's.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.size == 0:  # a level with no rows in the block (most levels of a fleet's goals)
        return _empty_csr(0, M.shape[1] if width is None else width)
    M = as_csr(M)
    starts = M.indptr[rows]
    counts = M.indptr[rows + 1] - starts
    at = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
    columns, data = M.indices[at], M.data[at]
    if position is not None:
        columns = position[columns]
        inside = columns >= 0
        if not inside.all():
            counts = np.bincount(np.repeat(np.arange(rows.size), counts)[inside], minlength=rows.size)
            columns, data = columns[inside], data[inside]
    indptr = np.zeros(rows.size + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    return sp.csr_array((data, columns, indptr), shape=(rows.size, M.shape[1] if width is None else width))


def row_norms_sparse(M) -> np.ndarray:
    """``||m_i||`` of every row of a sparse matrix."""
    M = as_csr(M)
    rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
    return np.sqrt(np.bincount(rows, weights=M.data * M.data, minlength=M.shape[0]))


def hold_scale(bound: np.ndarray) -> np.ndarray:
    """``max(1, |bound|)``: what the relative hold margin of each held row is relative to."""
    return np.maximum(1.0, np.abs(bound))


def satisfied_below(d: np.ndarray, tolerance: float) -> np.ndarray:
    """The largest ``C x`` that counts as satisfying a level's own row ``C x <= d``.

    ``d`` itself, or ``d + tolerance * max(1, |d|)`` with a ``violation_tolerance`` (see
    :func:`hompc.solve_hierarchical`).
    """
    return d + tolerance * hold_scale(d) if tolerance else d


class HeldProducts:
    """``C_all[:rows] @ N`` for the current null-space basis ``N``, kept along its updates.

    ``N_p = N_{p-1} V_p`` (eq. 5), so ``C N_p = (C N_{p-1}) V_p``: a product with the small
    ``V_p`` instead of the tall ``N_p``. The updates are applied when the product is next
    needed; rows held later are multiplied by ``N`` when they first are. Every shape depends
    on the levels solved so far only (a hierarchy and its prefix compute alike).
    """

    def __init__(self, C_all: np.ndarray) -> None:
        self.C = C_all
        self.CN = None  # C_all[:len] @ self.N
        self.N = None
        self.chain: list[np.ndarray] = []  # the V_p since self.CN was last brought up to date
        self.target = None  # the N the chain leads to

    def moved(self, V: np.ndarray, N_new: np.ndarray) -> None:
        """``N`` became ``N_new = N V``."""
        if self.CN is not None:
            self.chain.append(V)
            self.target = N_new

    def rows(self, h: int, N) -> np.ndarray:
        """``C_all[:h] @ N``."""
        if N is None:
            return self.C[:h]
        if self.CN is not None and self.chain and self.target is N:
            for V in self.chain:
                self.CN = self.CN @ V
            self.N = N
        self.chain = []
        if self.CN is None or self.N is not N:
            self.CN, self.N = self.C[:h] @ N, N
        elif self.CN.shape[0] < h:
            self.CN = np.vstack([self.CN, self.C[self.CN.shape[0] : h] @ N])
        return self.CN[:h]


def priority_lost(level, row, excess, allowed, held_of, cols, opts):
    """Raise :class:`~hompc.errors.SolverError`: the answer of ``level`` raised held row ``row`` beyond its margin."""
    owner = _owner(row, held_of, opts.levs)
    where = "" if cols is None else f" (independent block of {len(cols)} variables)"
    raise SolverError(
        f"the answer raises a held higher-priority inequality ({owner}){where} by "
        f"{excess:.3g} > {allowed:.3g}; strict priority would be lost",
        level=level,
        tasks=opts.levs[level].names,
        backend=opts.be_name,
    )


def _owner(row: int, held_rows_of, levs) -> str:
    for lvl, start, stop in held_rows_of:
        if start <= row < stop:
            return f"level {lvl} ({levs[lvl].name!r}), row {row - start}"
    return f"held row {row}"
