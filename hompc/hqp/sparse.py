"""The steps of the cascade on one large, sparse block: fleets whose robots interact.

Collision avoidance between every pair of robots ties the whole fleet into one block
(:mod:`hompc.blocks` finds no split), so the block steps of :class:`hompc.hqp.block.OneBlock`
would work on dense ``n x n`` matrices. Yet such a hierarchy is sparse in two ways that
:class:`SparseBlock` keeps:

* **Structure.** The rows touch a few robots each and the dynamics make the null-space basis
  ``N`` block diagonal, one block per robot. ``A_p``, ``C_p`` and ``N`` are kept as
  ``scipy.sparse`` matrices. The closed form and the null space of an equality level come from
  the SVDs of the independent blocks of ``A_p N_{p-1}`` (the connected components of its
  row-column graph), the same computation as one SVD of the whole matrix (the argument of
  :func:`hompc.hqp.nullspace.blockwise_first_level`).
* **Activity.** Of the many collision rows only those of robots in contact are active. A level
  QP (8) is solved by constraint generation (:func:`hompc.hqp.components.solve_sparse_level`): the
  QP of a working set of rows splits into independent components wherever no row of the set
  couples them; a small component is a dense QP, a jam of robots a sparse one (PIQP, made exact
  by one KKT solve). Rows left out that the answer violates join the set, until none does: then
  the answer is the optimum of the whole level QP. The working sets start from the last MPC
  step's (``warm``).

The answers are those of the dense steps up to round-off (same optima, computed in other
pieces), not bit for bit. :func:`hompc.solve_hierarchical` takes this path for one large block
with sparse rows (``sparse="auto"``), whether it is the whole hierarchy or one block of a
split one; ``sparse=False`` or ``fast_paths=False`` keep the dense steps, which the tests
compare against.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hompc.hqp import components
from hompc.hqp.block import OneBlock, _without_rows
from hompc.hqp.held import as_csr, priority_lost, row_norms_sparse, take_rows
from hompc.hqp.level_qp import LevelAnswer

__all__ = ["SparseBlock"]


class SparseBlock(OneBlock):
    """Eqs. (4)-(13) on the whole ``x`` with sparse rows and a sparse null-space basis.

    The state is that of :class:`~hompc.hqp.block.OneBlock` (``x``, ``N``, the stacked
    inequality rows ``C_all`` with their held bounds), with ``C_all``, ``A_p``, ``C_p`` and
    ``N`` sparse. The drop test of a held row runs only where an answer would raise it (a row
    that no longer touches a free variable cannot move, so every other row passes without it).
    """

    def __init__(self, levels, opts, out, cols=None) -> None:
        self.levels = [(as_csr(A), b, as_csr(C), d) for A, b, C, d in levels]
        self.cols, self.opts, self.out = cols, opts, out
        self.n_levels = len(levels)
        self.nb = levels[0][0].shape[1]
        self.x = np.zeros(self.nb)
        self.N = None  # identity until the first equality level
        self.off = [0]
        for lev in self.levels:
            self.off.append(self.off[-1] + lev[2].shape[0])
        self.empty = _without_rows(self.levels)
        total = self.off[-1]
        self.C_all = as_csr(sp.vstack([lev[2] for lev in self.levels], format="csr"))
        self.Cx_all = np.zeros(total)  # C x at the current x for the first `valid` rows
        self.valid = total
        self.bound_all = np.zeros(total)
        self.held_of: list[tuple[int, int, int]] = []
        self.eq_held: list[int] = []
        self.steps: list[tuple] = []
        self._norms = None  # ||c|| of every stacked row, when first needed
        self._keys = None  # the warm start's key of every stacked row, when first needed
        self._sorted = None  # those keys in increasing order and their rows, when first needed
        self._held: dict[int, sp.csr_array] = {}  # C_all[:h], cut once per h (held)

    solve_level_qp = components.solve_sparse_level
    """Eq. (8): :func:`hompc.hqp.components.solve_sparse_level`."""

    def held(self, h: int) -> sp.csr_array:
        """``C_all[:h]``: the rows held before level ``h``'s own, cut once (each round of a level reads them)."""
        rows = self._held.get(h)
        if rows is None:
            rows = self._held[h] = self.C_all[:h]
        return rows

    def touching(self, rows: np.ndarray) -> np.ndarray:
        """For held ``rows``: whether ``||c N|| > drop_tolerance ||c||`` (the row still touches a free variable)."""
        if rows.size == 0:
            return np.ones(0, dtype=bool)
        return self.in_z(rows)[1]

    def in_z(self, rows: np.ndarray) -> tuple[sp.csr_array, np.ndarray]:
        """For stacked ``rows``: ``C N`` (CSR, the rows in ``z``) and the drop test of :meth:`touching`."""
        C = take_rows(self.C_all, rows)
        CN = as_csr(C if self.N is None else C @ self.N)
        return CN, self.still_touch(CN, self.row_norms()[rows])

    def still_touch(self, CN, norms: np.ndarray) -> np.ndarray:
        """The drop test of :mod:`hompc.hqp.held` on rows ``C N`` whose ``||c||`` are ``norms``."""
        return row_norms_sparse(CN) > self.opts.drop_tolerance * np.maximum(norms, 1e-300)

    def row_keys(self) -> np.ndarray:
        """The warm start's key of every stacked inequality row (:func:`hompc.hqp.components.row_keys`), once."""
        if self._keys is None:
            self._keys = components.row_keys(self.C_all, self.off)
        return self._keys

    def sorted_keys(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`row_keys` in increasing order and the rows they belong to, ``(keys, rows)``, once."""
        if self._sorted is None:
            keys = self.row_keys()
            rows = np.argsort(keys, kind="stable")
            self._sorted = (keys[rows], rows)
        return self._sorted

    def row_norms(self) -> np.ndarray:
        """``||c||`` of every stacked inequality row, computed once."""
        if self._norms is None:
            self._norms = row_norms_sparse(self.C_all)
        return self._norms

    def _check_rows(self, a: LevelAnswer) -> None:
        """Raise if a held row that still touches a free variable rose beyond its hold margin."""
        h = self.h
        allowed = (a.tol + 1e-7) * a.scale
        excess = a.Cx_new[:h] - self.bound_all[:h]
        over = np.flatnonzero(excess > allowed)
        if over.size:
            over = over[self.touching(over)]  # a dropped row is not checked: it cannot move
        if over.size:
            worst = int(over[np.argmax(excess[over] - allowed[over])])
            priority_lost(self.i, worst, excess[worst], allowed[worst], self.held_of, self.cols, self.opts)

    def restrict_null_space(self) -> None:
        """Eqs. (5)-(7) by the independent blocks of ``A_p N_{p-1}``; ``N`` stays sparse."""
        self.rank = 0
        if not (self.m and self.nz > 0):
            return
        if self.factors is None:
            M = self.A if self.N is None else self.A @ self.N
            _, self.factors = components.components_closed_form(M, np.zeros(self.m), self.opts.sigma, self.opts.tau)
        V, self.rank = self.factors
        self.N = V if self.N is None else as_csr(self.N @ V)
        self.eq_held.append(self.i)

    def _held_kept(self, h: int, N, keep):
        """For :meth:`settle`: the drop test of the first ``h`` held rows at the step's ``N``, sparse."""
        CN = self.C_all[:h] if N is None else self.C_all[:h] @ N
        return self.still_touch(CN, self._held_norms(h))

    def _held_norms(self, h: int) -> np.ndarray:
        """For :meth:`settle`: ``||c||`` of the first ``h`` held rows."""
        return self.row_norms()[:h]
