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
            (B, k, nb), (B, k).
        rows: per matrix (``A`` then ``C`` of each level) the (B, m) global row
            indices of each block's rows, in the order of ``levels``.
    """

    cols: np.ndarray
    levels: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    rows: list[np.ndarray]

    @property
    def size(self) -> int:
        return self.cols.shape[0]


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
    K, structure = _structure(tasks, mats, n)
    if K == 1:
        if not any_sparse:
            _remember(key, (_connected, structure))
        return None
    if any_sparse:
        return _gather_sparse(tasks, mats, K, structure, n)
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
                coo = M.tocsr().tocoo()
                mats.append((M.shape[0], coo.row.astype(np.int64), coo.col.astype(np.int64), coo.data))
            else:
                r, c = np.nonzero(M)
                mats.append((M.shape[0], r, c, M[r, c]))
    return mats


def _structure(tasks, mats, n):
    """Components of the row-column graph and, per group of equal shape, columns and rows.

    Returns ``(K, groups)``, each group ``(cols (B, nb), [rows (B, m_q) per matrix q])``: the
    block's columns and, per matrix, the indices of its rows, where matrix ``q`` is ``A``
    (even) or ``C`` (odd) of level ``q // 2``. When ``K == 1``, ``groups`` is instead the
    entries of a spanning tree, which prove the graph connected (:func:`_connected`).
    """
    offsets = np.cumsum([0] + [m[0] for m in mats])
    n_rows = int(offsets[-1])
    r = np.concatenate([m[1] + off for m, off in zip(mats, offsets[:-1])])
    c = np.concatenate([m[2] for m in mats])
    graph = sp.csr_array((np.ones(r.size), (r, n_rows + c)), shape=(n_rows + n, n_rows + n))
    _, raw = connected_components(graph, directed=False)
    col_raw = raw[n_rows:]
    # consecutive labels in order of the first column of each component
    _, first_idx, col_label = np.unique(col_raw, return_index=True, return_inverse=True)
    order = np.argsort(first_idx)
    relabel = np.empty_like(order)
    relabel[order] = np.arange(order.size)
    col_label = relabel[col_label.reshape(-1)]
    K = order.size
    if K == 1:
        return 1, _spanning_entries(graph, mats, offsets, n_rows, n)
    comp_of_raw = np.full(raw.max() + 1, 0, dtype=np.int64)
    comp_of_raw[col_raw] = col_label  # rows without entries keep component 0
    n_cols = np.bincount(col_label, minlength=K)
    row_comp, counts = [], np.zeros((K, len(mats)), dtype=np.int64)
    for q, (m, *_rest) in enumerate(mats):
        rc = comp_of_raw[raw[offsets[q] : offsets[q] + m]]
        row_comp.append(rc)
        counts[:, q] = np.bincount(rc, minlength=K)
    signature = np.concatenate([n_cols[:, None], counts], axis=1)
    _, sig_first, sig_of = np.unique(signature, axis=0, return_index=True, return_inverse=True)
    sig_of = sig_of.reshape(-1)
    cols_sorted = np.argsort(col_label, kind="stable")
    col_first = np.concatenate([[0], np.cumsum(n_cols)[:-1]])
    row_local = [_rank_within(rc, K) for rc in row_comp]
    groups = []
    for g in np.argsort(sig_first):
        members = np.flatnonzero(sig_of == g)
        B, nb = members.size, int(n_cols[members[0]])
        member_of = np.full(K, -1, dtype=np.int64)
        member_of[members] = np.arange(B)
        cols = cols_sorted[col_first[members][:, None] + np.arange(nb)[None]]
        rows = []
        for q, rc in enumerate(row_comp):
            idx = np.zeros((B, int(counts[members[0], q])), dtype=np.int64)
            mem_row = member_of[rc]
            sel = np.flatnonzero(mem_row >= 0)
            idx[mem_row[sel], row_local[q][sel]] = sel
            rows.append(idx)
        groups.append((cols, rows))
    return K, groups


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


def _gather_sparse(tasks, mats, K, structure, n) -> Blocks:
    """Blocks scattered from the nonzero entries (large sparse levels)."""
    local_col = np.empty(n, dtype=np.int64)
    for cols, _ in structure:
        local_col[cols] = np.arange(cols.shape[1])[None]
    groups = []
    for cols, rows in structure:
        B, nb = cols.shape
        member_of_col = np.full(n, -1, dtype=np.int64)
        member_of_col[cols] = np.arange(B)[:, None]
        levels = []
        for p, t in enumerate(tasks):
            pair = []
            for q, vec in ((2 * p, t.b), (2 * p + 1, t.d)):
                m_rows, nz_row, nz_col, nz_val = mats[q]
                idx = rows[q]
                local_row = np.full(m_rows, -1, dtype=np.int64)
                owner = np.full(m_rows, -1, dtype=np.int64)
                local_row[idx] = np.arange(idx.shape[1])[None]
                owner[idx] = np.arange(B)[:, None]
                block = np.zeros((B, idx.shape[1], nb))
                mem = owner[nz_row]
                keep = (mem >= 0) & (member_of_col[nz_col] == mem)
                block[mem[keep], local_row[nz_row[keep]], local_col[nz_col[keep]]] = nz_val[keep]
                pair += [block, vec[idx]]
            levels.append(tuple(pair))
        groups.append(BlockGroup(cols, levels, rows))
    return Blocks(n=n, n_blocks=K, groups=groups)
