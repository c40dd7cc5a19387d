"""Independent blocks of a hierarchy, found from the sparsity of its rows.

Two variables are *coupled* when some row of some level (equality or
inequality) involves both. The connected components of that relation split
``x`` into blocks that no task links, e.g. one block per robot (or per axis of
an omnidirectional robot) when no task couples robots, as in coverage with
given centroids. Each row of every level touches one block only, so every
level's rows, after permuting rows and columns, are block diagonal, and so
are all the null spaces of eqs. (5)-(7) and the held rows of eq. (13).

Solving the hierarchy block by block is therefore the same computation as
solving it whole, only smaller: the level costs add up over blocks, the
null-space basis of a block-diagonal matrix is the block-diagonal of the
blocks' bases (the same singular values, hence the same ranks), and the
regulariser ``sigma ||x_p||^2`` is invariant to the orthonormal basis chosen.
Blocks with the same shape (columns and rows per level) are stacked into
arrays of shape ``(B, rows, columns)`` so that one batched numpy call serves
them all (:func:`hompc.solve_hierarchical`).

Rows that touch no variable (all zeros) are assigned to the first block.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_tree, connected_components

from hompc.task import Task

__all__ = ["BlockGroup", "Blocks", "find_blocks"]


@dataclass
class BlockGroup:
    """Blocks of equal shape, stacked.

    Attributes:
        cols: (B, nb) global columns of each block, increasing.
        levels: per level ``(A, b, C, d)`` with shapes (B, m, nb), (B, m),
            (B, k, nb), (B, k). Given as a function for a block cut out only when first read
            (see ``DENSE_ON_DEMAND_COLUMNS``).
        rows: per matrix (``A`` then ``C`` of each level) the (B, m) global row
            indices of each block's rows, in the order of ``levels``.
    """

    cols: np.ndarray
    _levels: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | Callable
    rows: list[np.ndarray]

    @property
    def levels(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        if callable(self._levels):
            self._levels = self._levels()
        return self._levels

    @property
    def size(self) -> int:
        return self.cols.shape[0]


DENSE_ON_DEMAND_COLUMNS = 256
"""Of sparse levels, a group of one block this wide is cut out dense only when its ``levels`` are
read. The sparse steps (:mod:`hompc.hqp.sparse`, from ``hompc.hqp.cascade.SPARSE_MIN_COLUMNS``
columns on) take such a block from the rows, so its dense copy is usually never needed: in the
100-robot omni swap it was a (2068, 1584) collision block among others, 13 ms of 14 to cut out."""


@dataclass
class Blocks:
    """The split of a hierarchy: ``n_blocks`` components in ``groups`` of equal shape."""

    n: int
    n_blocks: int
    groups: list[BlockGroup]


def _rank_within(labels: np.ndarray, n_labels: int) -> np.ndarray:
    """Position of each entry among the entries with the same label, in order."""
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=n_labels)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.empty(labels.size, dtype=np.int64)
    out[order] = np.arange(labels.size) - first[labels[order]]
    return out


_CACHE: dict = {}
_CACHE_SIZE = 8


def find_blocks(tasks: list[Task], *, min_columns: int = 0) -> Blocks | None:
    """Split the stacked levels ``tasks`` into independent blocks.

    Returns ``None`` when there is only one block, or when every matrix is
    dense and ``n < min_columns`` (too small to be worth the search): the
    caller then solves the problem whole.

    For dense levels the answer found last time for the same shapes is tried
    first (an MPC asks the same question every step). A split is kept when
    every nonzero entry still lies inside its blocks, which makes it a valid
    split of the new rows too. A "one block" answer is kept when the entries
    of a spanning tree of the old row-column graph are all still nonzero: they
    alone connect every column. Otherwise the search runs again. A kept split
    may be coarser than the new pattern allows: still exact (solving coupled
    blocks together is always exact), at worst slower.
    """
    n = tasks[0].n
    ndarray = np.ndarray
    any_sparse = not all(type(t.A) is ndarray and type(t.C) is ndarray for t in tasks) and any(
        sp.issparse(t.A) or sp.issparse(t.C) for t in tasks
    )
    if not any_sparse and n < min_columns:
        return None
    key = None
    if not any_sparse:
        key = (n, tuple((t.n_eq, t.n_ineq) for t in tasks))
        cached = _CACHE.get(key)
        if cached is not None:
            if cached[0] is _connected:
                if _connected(tasks, cached[1]):
                    return None
            else:
                blocks = _gather_dense(tasks, *cached)
                if blocks is not None:
                    return blocks
    mats = _entries(tasks)
    split = _Split(mats, n, witness=not any_sparse)  # only a dense answer is remembered
    K = split.K
    if K == 1:
        if not any_sparse:
            _remember(key, (_connected, split.witness))
        return None
    structure = split.groups()
    if any_sparse:
        return _gather_sparse(tasks, mats, split, structure)
    gathers = _dense_gathers(structure, n)
    _remember(key, (K, structure, gathers))
    return _gather_dense(tasks, K, structure, gathers)


def _connected(tasks, witness) -> bool:
    """Whether the entries ``witness`` ({matrix q: flat indices}) are all nonzero in ``tasks``."""
    for q, idx in witness.items():
        t = tasks[q // 2]
        M = t.A if q % 2 == 0 else t.C
        if not M.reshape(-1)[idx].all():
            return False
    return True


def _remember(key, value) -> None:
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = value


def _entries(tasks):
    """Nonzero entries of every matrix (A and C of each level): ``(rows, row, col, value)``."""
    mats = []
    for t in tasks:
        for M in (t.A, t.C):
            if sp.issparse(M):
                M = M.tocsr()  # its entries row by row, as tocoo() lists them
                rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
                mats.append((M.shape[0], rows, M.indices.astype(np.int64), M.data))
            else:
                r, c = np.nonzero(M)
                mats.append((M.shape[0], r, c, M[r, c]))
    return mats


class _Split:
    """The components of the row-column graph of ``mats``, and where each row and column goes.

    Components are numbered in the order of their first column. Blocks of the same shape
    (columns, and rows per matrix) form a group; groups come in the order of their first block,
    and a group's blocks in increasing order. Per component: its ``group`` and its ``member``
    index in that group. Per column: its ``comp`` and its ``local`` index in its block. Per
    matrix ``q`` and row: its component ``row_comp[q]`` (0 for a row without entries) and its
    index ``row_local[q]`` among that component's rows of ``q``. When ``K == 1`` only
    ``witness`` is set (if asked for): the entries of a spanning tree (:func:`_spanning_entries`).

    Every step is one vectorised pass per matrix, whatever the number of groups: the blocks of
    all groups are cut out of one buffer per matrix (:meth:`groups`, :meth:`blocks`).
    """

    def __init__(self, mats, n: int, witness: bool = True) -> None:
        offsets = np.cumsum([0] + [m[0] for m in mats])
        n_rows = int(offsets[-1])
        r = np.concatenate([m[1] + off for m, off in zip(mats, offsets[:-1])])
        c = np.concatenate([m[2] for m in mats])
        # the bipartite row-column graph: an edge from each row node to each column of its entries
        # (the entries come row by row, so the row indices are sorted and give the CSR structure)
        indptr = np.zeros(n_rows + n + 1, dtype=np.int64)
        np.cumsum(np.bincount(r, minlength=n_rows), out=indptr[1 : n_rows + 1])
        indptr[n_rows + 1 :] = r.size
        graph = sp.csr_array((np.ones(r.size), n_rows + c, indptr), shape=(n_rows + n, n_rows + n))
        _, raw = connected_components(graph, directed=False)
        col_raw = raw[n_rows:]
        # consecutive labels in order of the first column of each component
        _, first_idx, comp = np.unique(col_raw, return_index=True, return_inverse=True)
        order = np.argsort(first_idx)
        relabel = np.empty_like(order)
        relabel[order] = np.arange(order.size)
        self.comp = relabel[comp.reshape(-1)]
        self.K = K = order.size
        self.witness = None
        self._empty = None
        if K == 1:
            if witness:
                self.witness = _spanning_entries(graph, mats, offsets, n_rows, n)
            return
        comp_of_raw = np.zeros(raw.max() + 1, dtype=np.int64)
        comp_of_raw[col_raw] = self.comp  # rows without entries keep component 0
        n_cols = np.bincount(self.comp, minlength=K)
        self.row_comp = [comp_of_raw[raw[offsets[q] : offsets[q] + m[0]]] for q, m in enumerate(mats)]
        # every matrix's rows ranked within their components at once: label q K + component
        heights = [rc.size for rc in self.row_comp]
        stacked = np.concatenate([rc + q * K for q, rc in enumerate(self.row_comp)])
        self.row_local = np.split(_rank_within(stacked, K * len(mats)), np.cumsum(heights)[:-1])
        counts = np.bincount(stacked, minlength=K * len(mats)).reshape(len(mats), K).T
        signature = np.concatenate([n_cols[:, None], counts], axis=1)
        _, sig_first, sig_of = np.unique(signature, axis=0, return_index=True, return_inverse=True)
        by_first = np.argsort(sig_first)
        rank = np.empty_like(by_first)
        rank[by_first] = np.arange(by_first.size)
        self.group = rank[sig_of.reshape(-1)]
        self.member = _rank_within(self.group, by_first.size)
        first = sig_first[by_first]
        self.size = np.bincount(self.group, minlength=by_first.size)  # blocks per group
        self.nb = n_cols[first]  # columns per block
        self.height = counts[first]  # (G, matrices): rows per block
        cols_sorted = np.argsort(self.comp, kind="stable")
        col_first = np.concatenate([[0], np.cumsum(n_cols)[:-1]])
        self.local = np.empty(n, dtype=np.int64)
        self.local[cols_sorted] = np.arange(n) - col_first[self.comp[cols_sorted]]
        members = np.argsort(self.group, kind="stable")
        ends = np.cumsum(self.size)
        self.cols = [
            cols_sorted[col_first[members[e - B : e]][:, None] + np.arange(nb)[None]]
            for e, B, nb in zip(ends.tolist(), self.size.tolist(), self.nb.tolist())
        ]

    def groups(self) -> list[tuple[np.ndarray, list[np.ndarray]]]:
        """``[(cols (B, nb), [rows (B, m_q) per matrix q])]``, one item per group."""
        G = self.size.size
        rows = []
        none = [np.zeros((B, 0), dtype=np.int64) for B in self.size.tolist()]  # a group without rows in q
        for q, rc in enumerate(self.row_comp):
            height = self.height[:, q]
            out = list(none)
            rows.append(out)
            if not rc.size:
                continue
            starts = np.concatenate([[0], np.cumsum(self.size * height)])
            buf = np.empty(int(starts[-1]), dtype=np.int64)
            g = self.group[rc]
            buf[starts[g] + self.member[rc] * height[g] + self.row_local[q]] = np.arange(rc.size)
            for j in np.flatnonzero(height).tolist():  # a fleet's goal level has rows in one group
                out[j] = buf[starts[j] : starts[j + 1]].reshape(self.size[j], height[j])
        return [(self.cols[j], [r[j] for r in rows]) for j in range(G)]

    def empty_blocks(self) -> list[np.ndarray]:
        """Per group, the block ``(B, 0, nb)`` of a matrix without rows there (one shared array: it has no entries)."""
        if self._empty is None:
            self._empty = [np.zeros((B, 0, nb)) for B, nb in zip(self.size.tolist(), self.nb.tolist())]
        return self._empty

    def blocks(self, q: int, mat, wanted: np.ndarray) -> list[np.ndarray | None]:
        """Per group, the dense blocks (B, m_q, nb) of matrix ``q`` from its entries ``mat``
        (``None`` for the groups that ``wanted`` (G,) leaves out)."""
        m, nz_row, nz_col, nz_val = mat
        if m == 0:  # no rows in any block
            return [e if w else None for e, w in zip(self.empty_blocks(), wanted.tolist())]
        height = self.height[:, q]
        cells = np.where(wanted, self.size * height * self.nb, 0)
        starts = np.concatenate([[0], np.cumsum(cells)])
        buf = np.zeros(int(starts[-1]))
        comp = self.comp[nz_col]  # a row's entries all lie in its component
        g = self.group[comp]
        keep = wanted[g]
        if not keep.all():
            comp, g, nz_row, nz_col, nz_val = comp[keep], g[keep], nz_row[keep], nz_col[keep], nz_val[keep]
        where = starts[g] + (self.member[comp] * height[g] + self.row_local[q][nz_row]) * self.nb[g]
        buf[where + self.local[nz_col]] = nz_val
        out = [e if w else None for e, w in zip(self.empty_blocks(), wanted.tolist())]
        for j in np.flatnonzero(wanted & (height > 0)).tolist():
            out[j] = buf[starts[j] : starts[j + 1]].reshape(self.size[j], height[j], self.nb[j])
        return out


def _spanning_entries(graph, mats, offsets, n_rows: int, n: int) -> dict:
    """Entries of a spanning tree of the connected row-column graph: ``{matrix q: flat indices}``."""
    tree = breadth_first_tree(graph, n_rows, directed=False).tocoo()
    row_node = np.minimum(tree.row, tree.col)  # every edge joins a row node (< n_rows) and a column node
    col = np.maximum(tree.row, tree.col) - n_rows
    # a row that is a leaf of the tree links no two columns: its entry proves nothing
    links = np.bincount(row_node, minlength=n_rows)[row_node] >= 2
    row_node, col = row_node[links], col[links]
    q_of = np.searchsorted(offsets, row_node, side="right") - 1
    witness = {}
    for q in np.unique(q_of):
        sel = q_of == q
        witness[int(q)] = (row_node[sel] - offsets[q]) * n + col[sel]
    return witness


def _dense_gathers(structure, n: int) -> list[list[np.ndarray]]:
    """Per group and matrix ``q``, the flat indices (B, m_q, nb) of its blocks' entries (kept with the split)."""
    return [[idx[:, :, None] * n + cols[:, None, :] for idx in rows] for cols, rows in structure]


def _gather_dense(tasks, K, structure, gathers) -> Blocks | None:
    """Blocks copied out of dense levels; ``None`` if an entry lies outside the blocks."""
    n = tasks[0].n
    flat = [(M.reshape(-1), v) for t in tasks for M, v in ((t.A, t.b), (t.C, t.d))]
    inside = [0] * len(flat)
    groups = []
    for (cols, rows), where in zip(structure, gathers):
        levels = []
        for p in range(len(tasks)):
            pair = []
            for q in (2 * p, 2 * p + 1):
                M, v = flat[q]
                block = M.take(where[q])
                inside[q] += np.count_nonzero(block)
                pair += [block, v.take(rows[q])]
            levels.append(tuple(pair))
        groups.append(BlockGroup(cols, levels, rows))
    for q, (M, _) in enumerate(flat):
        if inside[q] != np.count_nonzero(M):
            return None
    return Blocks(n=n, n_blocks=K, groups=groups)


def _gather_sparse(tasks, mats, split: _Split, structure) -> Blocks:
    """Blocks scattered from the nonzero entries (large sparse levels), one pass per matrix.

    A group of one block of ``DENSE_ON_DEMAND_COLUMNS`` or more columns is cut out when its
    levels are first read.
    """
    later = (split.size == 1) & (split.nb >= DENSE_ON_DEMAND_COLUMNS)

    def cut(wanted: np.ndarray) -> list[list]:
        flat = [[] for _ in structure]
        none = [np.zeros((B, 0)) for B in split.size.tolist()]  # the vector of a group without rows in q
        for p, t in enumerate(tasks):
            for q, vec in ((2 * p, t.b), (2 * p + 1, t.d)):
                for levels, (_, rows), block, empty in zip(flat, structure, split.blocks(q, mats[q], wanted), none):
                    levels += [block, vec[rows[q]] if rows[q].shape[1] else empty]
        return [[tuple(f[4 * p : 4 * p + 4]) for p in range(len(tasks))] for f in flat]

    now = cut(~later) if not later.all() else [None] * len(structure)
    groups = []
    for g, (cols, rows) in enumerate(structure):
        if later[g]:
            wanted = np.arange(later.size) == g
            groups.append(BlockGroup(cols, lambda wanted=wanted, g=g: cut(wanted)[g], rows))
        else:
            groups.append(BlockGroup(cols, now[g], rows))
    return Blocks(n=tasks[0].n, n_blocks=split.K, groups=groups)
