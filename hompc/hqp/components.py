"""Eq. (8) for one large sparse block: level QPs solved by their independent components.

:func:`solve_sparse_level` is the level-QP step of :class:`hompc.hqp.sparse.SparseBlock`. It
does what :mod:`hompc.hqp.level_qp` does for one dense block (closed form, then constraint
generation), with every piece split into the independent components of the rows in play:

* :func:`components_closed_form`: the closed form and null space of an equality level, by the
  independent blocks of ``A_p N_{p-1}`` (a dense SVD each, equal shapes batched; the factors
  are kept for the next level with an equal matrix, :func:`level_factors`);
* :func:`solve_components`: the QP of a working set of rows, by the components that no row of
  the set couples: most dense (eqs. 9-12 by :func:`hompc.qp.level_qp_arrays`, DAQP or quadprog), the
  large ones (many robots in a jam) sparse, PIQP naming the active rows and one sparse KKT solve
  on them making the answer exact (``_piqp_polished``).

Across MPC steps each level remembers its final working rows by :func:`row_keys` (a warm
start; ``warm`` of :func:`hompc.solve_hierarchical`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hompc.backends.quadprog_backend import QuadprogBackend
from hompc.hqp.held import as_csr, hold_scale, take_rows
from hompc.hqp.level_qp import LevelAnswer, _dense_qp, full
from hompc.hqp.nullspace import block_minimisers
from hompc.qp import level_qp_arrays

__all__ = [
    "SPARSE_ROUNDS",
    "solve_sparse_level",
    "row_keys",
    "components_closed_form",
    "level_factors",
    "LevelFactors",
    "solve_components",
]

SPARSE_ROUNDS = 200
"""Rounds of constraint generation in :func:`solve_sparse_level` before every row is put in."""

NEAR_ROWS = 0.05
"""Held rows within this (relative to ``max(1, |bound|)``) of their bounds at a round's answer join
the working set with the violated ones, if they touch a component that PIQP solved in that round
(see :func:`solve_sparse_level`)."""


def solve_sparse_level(w) -> LevelAnswer:
    """The level QP of one large sparse block (:class:`hompc.hqp.sparse.SparseBlock` ``w``).

    A level of equalities first tries the closed form by components
    (:func:`components_closed_form`), which also gives the factors of eqs. (5)-(7); it is the
    QP's optimum if no held row that can still move rises beyond its margin. Otherwise, and
    for a level of inequalities, constraint generation as in :func:`hompc.hqp.level_qp.relaxed`, with every round's
    QP solved by its independent components (:func:`solve_components`). The working set starts
    with the rows the closed form (or ``x_bar``) violates only, not with every row active at
    ``x_bar``: a held collision row is active wherever its level needed slack, and seeding with all
    of them would tie robots that never meet into one component. Which violated rows join
    the working set: those that lie inside one component of the last round, if there are any;
    only when none is left, the rows that join components (e.g. collision rows between robots
    whose own limits already hold). Adding rows in that order keeps the components small. The
    end is the same whatever the order, since the loop stops only when no row left out is
    violated; a component whose rows did not change keeps its answer. A large component is
    solved again from scratch by PIQP in every round its rows change, so with the violated rows
    the held rows that touch it and lie within ``NEAR_ROWS`` of their bounds join too: they are
    the likely violations of the next round. Measured side by side on the omni swaps (``bench
    versus`` against 7926190, with the whole-QP fallback of ``_piqp_polished``): p95 step 0.83
    (40 robots), 0.90 (100) and 0.82 (200); the 50-robot mixed swap, whose components are small,
    1.04 (noise). Joining every near row, not only those of PIQP's components, doubled its p95.

    **Warm start** (``opts.warm``, a dict kept across MPC steps): the final working rows are
    remembered under the level, by :func:`row_keys`; the next call seeds the working set with
    the rows of the same keys. Only the order in which rows join changes, not the end.
    """
    opts, A, b, C, d, x, N, h, k = w.opts, w.A, w.b, w.C, w.d, w.x, w.N, w.h, w.k
    M = A if N is None else (A @ N).tocsr()
    res = A @ x - b
    tol = opts.hold_tolerance
    bound = w.bound_all[:h]
    scale = hold_scale(bound)
    held_x = w.Cx_all[:h]
    own_x = w.Cx_all[h : h + k]
    if k == 0:
        z, w.factors = components_closed_form(M, res, opts.sigma, opts.tau)
        dx = z if N is None else N @ z
        if not h:
            return LevelAnswer(z, tol, "closed form", dx=dx)
        Cx_new = w.held(h) @ (x + dx)
        over = Cx_new > bound + tol * scale
        closed = LevelAnswer(z, tol, "closed form", None, dx, Cx_new, True, scale)
        if over.any():
            local = _solve_local(w, M, res, tol, scale, np.flatnonzero(over), closed)
            if local is not None:
                return local
            lv = _SparseLevel(w, M, res, tol, scale)  # its products with N: the drop test of every held row
            over &= lv.movable
        if not over.any():
            return closed
        lv.add(over, np.zeros(k, dtype=bool), ())
    else:
        lv = _SparseLevel(w, M, res, tol, scale)
    lv.work_c |= own_x > d
    keys = lv.warm_start()
    for _ in range(SPARSE_ROUNDS):
        z, rows = lv.round()
        dx = z if N is None else N @ z
        Hx = held_x + w.held(h) @ dx
        add_h = ~lv.work_h & lv.movable & (Hx > bound + tol * scale)
        add_c = ~lv.work_c & (own_x + C @ dx > d)
        if not (add_h.any() or add_c.any()):
            lv.remember(keys)
            return LevelAnswer(z, tol, ", ".join(sorted(lv.solvers)), None, dx)
        lv.add(add_h, add_c, rows)
        lv.add_near(Hx > bound - NEAR_ROWS * scale)
    lv.work_h = lv.movable.copy()
    lv.work_c[:] = True
    z, _ = lv.round()
    return LevelAnswer(z, tol, ", ".join(sorted(lv.solvers)), None)


LOCAL_SHARE = 0.25
"""An equality level whose rows touch at most this share of the coordinates ``z`` is solved on a
region of them first (:func:`_solve_local`)."""


def _solve_local(w, M, res, tol, scale, over: np.ndarray, closed: LevelAnswer) -> LevelAnswer | None:
    """The QP of an equality level that touches a few coordinates, on the coordinates it can move.

    A goal level of one robot in a fleet (the mixed swap has one per robot) has rows on that robot
    only. Its QP is ``min 1/2 ||M z + res||^2 + sigma/2 ||z||^2`` s.t. the held rows ``H z <=
    held_gap``, and constraint generation needs only the held rows it violates: the working set
    ``W``, which starts with the rows the closed form violates (``over``, a mask's indices) and the
    rows the last MPC step ended with (``opts.warm``). The QP with the rows ``W`` splits into the
    components that the rows of ``M`` and ``W`` join (:func:`_live_region`); outside those of
    ``M``'s columns its optimum is ``z = 0``, since the cost there is ``sigma/2 ||z||^2`` alone and
    every held row holds at ``z = 0``. So one dense QP on those components' coordinates ``Z`` (the
    dense solvers of :func:`hompc.backends.quadprog_backend.dense_qp`) answers the round, with no
    product of ``N`` with every held row and no components of every coordinate, which is what the
    whole-block steps (:class:`_SparseLevel`) pay in every level. Rows the answer violates join
    ``W`` until none does. Then the answer, zero outside ``Z``, is the optimum of the whole level
    QP: every held row holds, the rows outside the QP carry no multiplier, and the gradient outside
    ``Z`` is zero. A held row that no longer touches a free variable (the drop test) never joins,
    as in :func:`solve_sparse_level`.

    Measured on two captured crowded steps of the 50-robot mixed swap (one QP of this kind per goal
    level, the two paths interleaved in one process, ``LOCAL_SHARE = -1`` turning this one off):
    0.75 and 0.77 of the whole-block steps' time for the step (medians of 6 runs each; fastest
    runs 0.73 and 0.76).

    Returns the level's answer (``closed``, the closed form's, when no violated row passes the
    drop test); ``None`` when this does not apply (no ``N`` yet, ``M`` touching more than
    ``LOCAL_SHARE`` of the coordinates, a backend other than the default), when the QP on ``Z``
    is one the whole-block steps would give PIQP (``n^2 m >= SPARSE_QP_MIN_WORK``), or when the
    dense solvers refuse it: the whole-block steps then decide.
    """
    N, h, nz, opts = w.N, w.h, w.nz, w.opts
    cols_M = np.unique(M.indices)
    if N is None or cols_M.size > LOCAL_SHARE * nz or type(opts.be) is not QuadprogBackend:
        return None
    keys, seen = _remembered(w, h)
    rows = over
    if seen is not None:
        seen[over] = True
        rows = np.flatnonzero(seen)
    W, H, keep = _movable_rows(w, rows)
    if not keep[np.searchsorted(rows, over)].any():  # no row the closed form violates can move
        return closed
    blocks = [H]
    held_x = w.Cx_all[:h]
    limit = w.bound_all[:h] + tol * scale
    held_gap = limit - held_x
    working = np.zeros(h, dtype=bool)
    working[W] = True
    solvers = set()
    for _ in range(SPARSE_ROUNDS):
        ptr, ind, dat = _stacked(blocks)
        Z, live = _live_region(cols_M, ptr, ind, nz)
        if float(Z.size) ** 2 * np.count_nonzero(live) >= SPARSE_QP_MIN_WORK:
            return None  # a component the whole-block steps give PIQP
        position = np.full(nz, -1, dtype=np.int64)
        position[Z] = np.arange(Z.size)
        Mz = _dense_rows(M.indptr, M.indices, M.data, position, Z.size)
        Hz = _dense_rows(ptr, ind, dat, position, Z.size, live)
        Q, p, G, rhs = level_qp_arrays(Mz, res, np.zeros((0, Z.size)), np.zeros(0), Hz, held_gap[W[live]], opts.sigma)
        xi, solver = _dense_qp(Q, p, G, rhs)
        if xi is None:
            return None
        solvers.add(solver)
        z = np.zeros(nz)
        z[Z] = xi
        dx = N @ z
        new = np.flatnonzero(~working & (held_x + w.held(h) @ dx > limit))
        if new.size:
            new, H, _ = _movable_rows(w, new)
        if not new.size:
            if keys is not None:
                opts.warm[w.i] = keys[W]
            return LevelAnswer(z, tol, ", ".join(sorted(solvers)), None, dx)
        working[new] = True
        W = np.concatenate([W, new])
        blocks.append(H)
    return None


def _movable_rows(w, rows: np.ndarray):
    """Of the held ``rows``, those that pass the drop test, their ``C N`` (CSR) and the test's mask."""
    H, keep = w.in_z(rows)
    return rows[keep], (H if keep.all() else take_rows(H, np.flatnonzero(keep))), keep


def _stacked(blocks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR matrices ``blocks`` stacked: ``(indptr, indices, data)``."""
    if len(blocks) == 1:
        B = blocks[0]
        return B.indptr, B.indices, B.data
    ends = np.cumsum([B.indptr[-1] for B in blocks])
    ptr = np.concatenate([blocks[0].indptr] + [B.indptr[1:] + e for B, e in zip(blocks[1:], ends[:-1])])
    return ptr, np.concatenate([B.indices for B in blocks]), np.concatenate([B.data for B in blocks])


def _live_region(cols_M: np.ndarray, ptr: np.ndarray, ind: np.ndarray, nz: int):
    """The coordinates of the working rows' QP that can move, and which working rows lie there.

    The QP's coordinates split into the components that the rows of ``M`` and the working rows
    (``ptr``, ``ind``: their CSR structure in ``z``) join. In a component without a column of
    ``M`` the cost is ``sigma/2 ||z||^2`` alone and every working row holds at ``z = 0`` (its gap
    is at least the hold margin), so ``z = 0`` there. The components of ``M``'s columns are
    reached from those columns: each round takes in the working rows that touch a reached
    coordinate and then their coordinates, until no row joins (a few rounds: a goal level's
    robot and its neighbours in contact). Returns ``(the coordinates reached, increasing; a mask
    of the working rows inside them)``.
    """
    m = ptr.size - 1
    ind = ind[ptr[0] : ptr[-1]]
    row_of = np.repeat(np.arange(m), np.diff(ptr))  # the row of each entry
    reached = np.zeros(nz, dtype=bool)
    reached[cols_M] = True
    live = np.zeros(m, dtype=bool)
    while True:
        new = np.zeros(m, dtype=bool)
        new[row_of[reached[ind]]] = True
        new &= ~live
        if not new.any():
            return np.flatnonzero(reached), live
        live |= new
        reached[ind[new[row_of]]] = True


def _dense_rows(ptr, ind, dat, position: np.ndarray, width: int, rows: np.ndarray | None = None) -> np.ndarray:
    """The rows of a CSR matrix (``ptr``, ``ind``, ``dat``), those of the mask ``rows`` if given, as
    a dense array in the columns that ``position`` maps theirs to (no repeated entries)."""
    entry_row = np.repeat(np.arange(ptr.size - 1), np.diff(ptr))
    ind, dat = ind[ptr[0] : ptr[-1]], dat[ptr[0] : ptr[-1]]
    if rows is None:
        out = np.zeros((ptr.size - 1, width))
        out[entry_row, position[ind]] = dat
        return out
    new_row = np.cumsum(rows) - 1
    inside = rows[entry_row]
    out = np.zeros((int(np.count_nonzero(rows)), width))
    out[new_row[entry_row[inside]], position[ind[inside]]] = dat[inside]
    return out


class _SparseLevel:
    """The state of :func:`solve_sparse_level` on one level: products with ``N`` and the working sets."""

    def __init__(self, w, M, res, tol, scale) -> None:
        self.w, self.M, self.res, self.tol, self.scale = w, M, res, tol, scale
        N, h = w.N, w.h
        self.base = _pattern(N, w.nz)  # which coordinates z belong together (one robot's block of N)
        self.HN = as_csr(w.held(h) if N is None else w.held(h) @ N)  # held rows in z
        if w.C.shape[0] == 0:  # a level of equalities (no product to form)
            self.CN = sp.csr_array((0, w.nz))
        else:
            self.CN = as_csr(w.C if N is None else w.C @ N)  # the level's own rows in z
        # held rows that still touch a free variable (the drop test, once for the level)
        self.movable = w.still_touch(self.HN, w.row_norms()[:h])
        self.held_gap = w.bound_all[:h] + tol * scale - w.Cx_all[:h]
        self.gap = w.d - w.Cx_all[h : h + w.k]
        self.work_h = np.zeros(h, dtype=bool)
        self.work_c = np.zeros(w.k, dtype=bool)
        self.memo: dict = {}
        self.solvers: set = set()
        self._fixed = None  # labels of the coordinates by N and M (see joined)
        self.big = np.zeros(w.nz, dtype=bool)  # the coordinates of the last round's PIQP components

    def round(self):
        """The level QP with the working rows, by components; ``(z, the working rows in z: (CN, HN))``."""
        rows_h, rows_c = np.flatnonzero(self.work_h), np.flatnonzero(self.work_c)
        HN, CN = take_rows(self.HN, rows_h), take_rows(self.CN, rows_c)
        z, used = solve_components(
            self.w.i,
            self.M,
            self.res,
            CN,
            self.gap[rows_c],
            HN,
            self.held_gap[rows_h],
            self.w.opts,
            self.memo,
            (rows_c, rows_h),
            big=self.big,
        )
        self.solvers |= used
        return z, (CN, HN)

    def joined(self, *rows):
        """A component label per coordinate of ``z`` for :meth:`add`: the coordinates that share a
        variable of ``x``, a row of ``M`` or one of ``rows`` are together.

        The partition by ``N`` and ``M`` is found once per level; each round only joins its parts
        by the working rows (their columns mapped to those parts).
        """
        if self._fixed is None:
            self._fixed = _labels([self.base, self.M], self.M.shape[1])
        return _join(self._fixed, rows)

    def warm_start(self) -> np.ndarray | None:
        """Seed the working sets with the last call's final working rows (``opts.warm``).

        Returns the keys of this call's rows (``None`` without a warm store).
        """
        w = self.w
        keys, seen = _remembered(w, w.h + w.k)
        if seen is not None:
            self.work_h |= seen[: w.h] & self.movable
            self.work_c |= seen[w.h :]
        return keys

    def remember(self, keys) -> None:
        """Keep the keys of the final working rows (for :meth:`warm_start`).

        The whole working set, not only the rows active at the answer: the rows that an
        intermediate answer violated come back at the next step too. Measured on the crowded
        first 250 steps of a 100-robot omni swap (CPU time per step): p95 335 -> 188 ms, max
        624 -> 304 ms against the active rows only (20 mixed robots: median 60 -> 55 ms, p95
        139 -> 152 ms).
        """
        if keys is None:
            return
        self.w.opts.warm[self.w.i] = keys[np.concatenate([self.work_h, self.work_c])]

    def add(self, add_h, add_c, rows) -> None:
        """Grow the working sets: violated rows inside one component first.

        The components are those of the last round's working ``rows`` (:meth:`joined`), found
        here: a round after which no row joins does not need them.
        """
        add_h = add_h & self.movable
        _local_first(self.joined(*rows), (self.HN, add_h), (self.CN, add_c))
        self.work_h |= add_h
        self.work_c |= add_c

    def add_near(self, near: np.ndarray) -> None:
        """Held rows ``near`` their bounds join the working set if they touch a component PIQP solved."""
        if not self.big.any():
            return
        rows = np.flatnonzero(near & ~self.work_h & self.movable)
        if rows.size:
            sub = take_rows(self.HN, rows)
            touches = np.bincount(
                np.repeat(np.arange(rows.size), np.diff(sub.indptr)), weights=self.big[sub.indices], minlength=rows.size
            )
            self.work_h[rows[touches > 0]] = True


def _remembered(w, count: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The keys of the first ``count`` stacked rows and which of them the last call of this level
    ended with (``opts.warm``): ``(keys, mask)``; ``(None, None)`` without a warm store, ``(keys,
    None)`` when it holds no rows for the level."""
    warm = w.opts.warm
    if warm is None:
        return None, None
    keys = w.row_keys()[:count]
    last = warm.get(w.i)
    if last is None or not last.size:
        return keys, None
    return keys, _rows_with_keys(*w.sorted_keys(), last)[:count]


def _rows_with_keys(ordered: np.ndarray, rows: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """A mask of the rows whose key is one of ``wanted``: ``np.isin(keys, wanted)``, from the keys
    sorted once (``ordered = keys[rows]``). A binary search per wanted key (a level remembers a
    few hundred) where ``np.isin`` or a search per row would go through all 1,000-2,000 keys."""
    lo = np.searchsorted(ordered, wanted, side="left")
    counts = np.searchsorted(ordered, wanted, side="right") - lo
    at = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
    mask = np.zeros(ordered.size, dtype=bool)
    mask[rows[at]] = True
    return mask


_KEY_WEIGHTS = np.random.default_rng(20250101).integers(1, 2**62, size=4096, dtype=np.int64)


def row_keys(C, off) -> np.ndarray:
    """A key per row of ``C`` (sparse, CSR) that names the row from one MPC step to the next.

    The key hashes the row's columns, the signs of its entries and the level it came from
    (``off``: the first row of each level). Columns and signs are what stays when the
    linearisation moves: a collision row keeps the position columns of its pair and step, a
    rate limit its two inputs and its side. Equal keys for different rows only make a warm
    start less apt; the answer does not depend on it.
    """
    C = sp.csr_array(C)
    m = C.shape[0]
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    weights = _KEY_WEIGHTS[C.indices % _KEY_WEIGHTS.size] * (C.indices // _KEY_WEIGHTS.size + 1)
    signed = weights * np.where(C.data > 0, 1, 3)
    keys = np.zeros(m, dtype=np.int64)
    rows = np.flatnonzero(np.diff(C.indptr))
    if rows.size:
        keys[rows] = np.add.reduceat(signed, C.indptr[rows])
    level = np.searchsorted(np.asarray(off), np.arange(m), side="right") - 1
    return keys + level * 1000003


def _pattern(N, nz: int):
    """The rows of ``N`` as a pattern in ``z`` (which coordinates share a variable of ``x``)."""
    return sp.identity(nz, format="csr") if N is None else N


LABEL_ROUNDS = 12
"""Rounds of label propagation in :func:`_labels` before it leaves the graph to scipy's connected components."""


def _labels(mats, nz: int) -> np.ndarray:
    """Connected components of the coordinates ``z`` that some row of ``mats`` joins, (nz,).

    Numbered in the order of their lowest coordinate. Each coordinate starts with its own
    index as label; a round gives every row the least label of its columns, every column the
    least label of its rows, then follows each label to the label of the coordinate it names
    (pointer jumping). Labels only fall and always name a coordinate of the same component,
    so at the fixed point each component carries its lowest coordinate. The rows of a level
    join a few robots each: one to three rounds, a few numpy calls each, where scipy's
    connected components cost three to five times as much in validation and a transpose. After
    ``LABEL_ROUNDS`` rounds without a fixed point (a long chain) scipy's takes over
    (:func:`_labels_by_scipy`, the same numbering).
    """
    return _row_labels([(M.indices, M.indptr) for M in map(as_csr, mats) if M.shape[0]], nz)


def _row_labels(rows, nz: int) -> np.ndarray:
    """:func:`_labels` of rows given by their CSR structure only: ``(columns, indptr)`` pairs."""
    if not rows:
        return np.arange(nz)
    if len(rows) == 1:
        ((c, p),) = rows
        cols, counts = c[p[0] : p[-1]], np.diff(p)
    else:
        cols = np.concatenate([c[p[0] : p[-1]] for c, p in rows])
        counts = np.concatenate([np.diff(p) for _, p in rows])
    if not cols.size:
        return np.arange(nz)
    counts = counts[counts > 0]
    starts = np.zeros(counts.size, dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    row_of = np.repeat(np.arange(counts.size), counts)  # the row of each entry
    order = np.argsort(cols, kind="stable")  # the entries column by column
    by_col = cols[order]
    first = np.flatnonzero(np.concatenate(([True], by_col[1:] != by_col[:-1])))
    touched = by_col[first]
    lab = np.arange(nz)
    for _ in range(LABEL_ROUNDS):
        row_min = np.minimum.reduceat(lab[cols], starts)
        col_min = np.minimum.reduceat(row_min[row_of][order], first)
        new = lab.copy()
        new[touched] = np.minimum(lab[touched], col_min)
        new = new[new]
        if np.array_equal(new, lab):
            roots = lab == np.arange(nz)
            return (np.cumsum(roots) - 1)[lab].astype(np.int32)
        lab = new
    return _labels_by_scipy(rows, nz)


def _labels_by_scipy(rows, nz: int) -> np.ndarray:
    """:func:`_row_labels` by scipy's connected components of the bipartite graph (one node per
    coordinate, then one per row, an edge from each row to each of its columns: the stacked
    rows' CSR structure as it is). Coordinates come first, so the components are numbered in
    the order of their lowest coordinate."""
    from scipy.sparse.csgraph import connected_components

    rows = [(c[p[0] : p[-1]], p - p[0]) for c, p in rows]
    if not rows or not sum(c.size for c, _ in rows):
        return np.arange(nz)
    ends = np.cumsum([c.size for c, _ in rows])
    indptr = np.concatenate([np.zeros(nz + 1, dtype=np.int64)] + [p[1:] + e - c.size for (c, p), e in zip(rows, ends)])
    indices = np.concatenate([c for c, _ in rows])
    n = indptr.size - 1
    graph = sp.csr_array((np.ones(indices.size), indices, indptr), shape=(n, n))
    return connected_components(graph, directed=False)[1][:nz]


def _join(labels: np.ndarray, rows) -> np.ndarray:
    """The partition ``labels`` of the coordinates, with the parts that some row of ``rows`` touches joined.

    Labels each part, not each coordinate, by :func:`_labels`: the rows' columns mapped to their
    parts. The same partition as :func:`_labels` of the rows that gave ``labels`` and ``rows`` together.
    """
    parts = int(labels.max()) + 1
    mapped = [(labels[R.indices], R.indptr) for R in map(as_csr, rows) if R.shape[0]]
    return _row_labels(mapped, parts)[labels]


class _Parts:
    """The components ``wanted`` of ``labels`` (coordinates ``z``), and matrices cut into them.

    ``cols[c]`` are the coordinates of the ``c``-th wanted component, increasing;
    :meth:`split` gives the rows of a matrix that lie in each component and the dense block of
    each. Every row must lie inside one component (``labels`` come from these rows).
    """

    def __init__(self, labels: np.ndarray, wanted: np.ndarray) -> None:
        self.index = np.full(int(labels.max()) + 1, -1)
        self.index[wanted] = np.arange(wanted.size)
        self.col_part = self.index[labels]  # per coordinate: its wanted component, or -1
        inside = np.flatnonzero(self.col_part >= 0)
        order = inside[np.argsort(self.col_part[inside], kind="stable")]
        self.width = np.bincount(self.col_part[inside], minlength=wanted.size)
        starts = np.concatenate([[0], np.cumsum(self.width)])
        self.cols = [order[starts[c] : starts[c + 1]] for c in range(wanted.size)]
        self.local = np.zeros(labels.size, dtype=np.int64)
        self.local[order] = np.arange(order.size) - starts[self.col_part[order]]

    def split(self, X):
        """``(rows, blocks)``: per component, the row indices of ``X`` in it and their dense block."""
        X = as_csr(X)
        m, K = X.shape[0], self.width.size
        if m == 0:
            none = np.zeros(0, dtype=np.int64)
            return [none] * K, [np.zeros((0, int(w))) for w in self.width]
        counts = np.diff(X.indptr)
        part = np.full(m, -1)
        has = counts > 0
        part[has] = self.col_part[X.indices[X.indptr[:-1][has]]]
        sel = np.flatnonzero(part >= 0)
        rows_sorted = sel[np.argsort(part[sel], kind="stable")]
        height = np.bincount(part[sel], minlength=K)
        starts = np.concatenate([[0], np.cumsum(height)])
        local_row = np.zeros(m, dtype=np.int64)
        local_row[rows_sorted] = np.arange(rows_sorted.size) - starts[part[rows_sorted]]
        offset = np.concatenate([[0], np.cumsum(height * self.width)])
        entry_row = np.repeat(np.arange(m), counts)
        entry_part = part[entry_row]
        keep = entry_part >= 0
        ep, er, ec = entry_part[keep], entry_row[keep], X.indices[keep]
        flat_index = offset[ep] + local_row[er] * self.width[ep] + self.local[ec]
        flat = np.zeros(int(offset[-1]))
        if flat_index.size:
            flat += np.bincount(flat_index, weights=X.data[keep], minlength=flat.size)
        rows = [rows_sorted[starts[c] : starts[c + 1]] for c in range(K)]
        blocks = [flat[offset[c] : offset[c + 1]].reshape(height[c], self.width[c]) for c in range(K)]
        return rows, blocks


def _local_first(labels: np.ndarray, *pairs) -> None:
    """Keep only the violated rows that lie inside one component (if there are any), in place.

    ``pairs`` are ``(R, add)``: rows ``R`` in ``z`` and the boolean mask of rows to add.
    """
    picks = []
    for R, add in pairs:
        rows = np.flatnonzero(add)
        if rows.size:
            sub = take_rows(R, rows)
            counts = np.diff(sub.indptr)
            lab = labels[sub.indices]
            local = np.ones(rows.size, dtype=bool)
            has = counts > 0
            if lab.size:
                starts = sub.indptr[:-1][has]
                local[has] = np.minimum.reduceat(lab, starts) == np.maximum.reduceat(lab, starts)
            picks.append((add, rows, local))
    if any(local.any() for _, _, local in picks):
        for add, rows, local in picks:
            add[rows[~local]] = False


def components_closed_form(M, res: np.ndarray, sigma: float, tau: float):
    """Closed form and null space of an equality level ``min ||M z + res||^2 + sigma ||z||^2``, by blocks.

    ``M`` (m, nz) is sparse; the connected components of its row-column graph are independent
    blocks, each factored by a dense SVD (blocks of equal shape batched). Columns no row touches
    get ``z = 0`` and stay free. The factors depend on ``M`` and ``tau`` only, and are kept
    for the next call with an equal ``M`` (:func:`level_factors`); ``res`` and ``sigma`` enter
    the minimiser only.

    Returns:
        ``(z, (V, rank))``: the minimiser (nz,), the sparse orthonormal basis ``V`` (nz, nz - rank) of
        the null space of ``M`` (block diagonal up to the order of columns) and its rank (eq. 7).
    """
    nz = M.shape[1]
    z = np.zeros(nz)
    if M.shape[0] == 0 or M.nnz == 0:
        return z, (sp.identity(nz, format="csr"), 0)
    f = level_factors(M, tau)
    for cols, rows, U, s, Vt in f.blocks:
        z[cols] = block_minimisers(U, s, Vt, res[rows], sigma)
    return z, (f.V, f.rank)


class LevelFactors:
    """The factors of a sparse equality level ``M`` (see :func:`level_factors`).

    ``blocks`` holds, per group of equal-shape blocks, ``(cols, rows, U, s, Vt)``: the columns
    (B, n_b) and rows (B, m_b) of each block in ``M`` and the SVD of the stack of blocks;
    ``V`` is the sparse null-space basis (read-only: it is shared between calls) and ``rank``
    the level's rank (eq. 7).
    """

    __slots__ = ("blocks", "V", "rank")

    def __init__(self, blocks: list, V: sp.csr_array, rank: int) -> None:
        self.blocks, self.V, self.rank = blocks, V, rank


LEVEL_FACTORS_KEPT = 64
"""How many sparse equality levels' factors :func:`level_factors` keeps (the most recently used)."""

_KEPT_FACTORS: dict = {}  # (shape, tau) -> (M's indptr, indices, data), LevelFactors; oldest first


def level_factors(M: sp.csr_array, tau: float) -> LevelFactors:
    """The factors of the equality level ``M`` (nonzero) by its independent blocks, kept for an equal ``M``.

    An MPC step solves the same equality levels again and again: the dynamics of a linear model,
    terminal rest and the goals of omnidirectional robots give the same ``M = A_p N_{p-1}`` at
    every step while the block's robots stay the same (measured over whole omni swaps: 279 of
    288 calls with 40 robots, 912 of 978 with 100; 2,153 of 7,085 in the 20-robot mixed swap,
    whose unicycles' linearisation changes). So the factors are kept under ``M``'s shape and
    ``tau`` for the ``LEVEL_FACTORS_KEPT`` most recent ones, and handed out again when ``M``'s
    arrays are equal entry by entry: the same numbers as computing them again.
    """
    key = (M.shape, tau)
    kept = _KEPT_FACTORS.pop(key, None)
    if kept is not None and all(np.array_equal(a, b) for a, b in zip(kept[0], (M.indptr, M.indices, M.data))):
        _KEPT_FACTORS[key] = kept  # the most recently used last
        return kept[1]
    f = _level_factors(M, tau)
    for a in (f.V.data, f.V.indices, f.V.indptr):
        a.flags.writeable = False
    if len(_KEPT_FACTORS) >= LEVEL_FACTORS_KEPT:
        _KEPT_FACTORS.pop(next(iter(_KEPT_FACTORS)))
    _KEPT_FACTORS[key] = ((M.indptr.copy(), M.indices.copy(), M.data.copy()), f)
    return f


def _level_factors(M: sp.csr_array, tau: float) -> LevelFactors:
    """:func:`level_factors` computed: the components, cut into dense blocks, factored by shape."""
    nz = M.shape[1]
    labels = _labels([M], nz)
    K = int(labels.max()) + 1
    touched = np.zeros(K, dtype=bool)
    touched[labels[M.indices]] = True
    # The components some row touches are cut into dense blocks; every other one is a single
    # column that no row touches (z = 0, free), and they are handled all at once (a level of a
    # large fleet touches a few robots: hundreds of free columns). The shapes are taken in the
    # order their first component appears, the columns of V are laid out in that order.
    wanted = np.flatnonzero(touched)
    parts = _Parts(labels, wanted)
    rows, blocks = parts.split(M)
    groups: dict = {}  # shape -> (first component, members: positions in `wanted`)
    free = np.flatnonzero(~touched)
    if free.size:
        column_of = np.empty(K, dtype=np.int64)
        column_of[labels] = np.arange(nz)  # a free component is one column
        groups[(0, 1)] = (int(free[0]), column_of[free])
    for j, block in enumerate(blocks):
        groups.setdefault(block.shape, (int(wanted[j]), []))[1].append(j)
    rows_V, cols_V, vals_V = [], [], []
    factored = []
    rank = 0
    width = 0
    for (m_b, _), (_, members) in sorted(groups.items(), key=lambda item: item[1][0]):
        if m_b == 0:  # columns no row touches: z = 0, free
            rows_V.append(members)
            cols_V.append(width + np.arange(members.size))
            vals_V.append(np.ones(members.size))
            width += members.size
            continue
        cols = np.stack([parts.cols[c] for c in members])
        Ms = np.stack([blocks[c] for c in members])
        U, s, Vt = np.linalg.svd(Ms, full_matrices=True)
        factored.append((cols, np.stack([rows[c] for c in members]), U, s, Vt))
        r, width = _null_entries(U, s, Vt, cols, tau, width, (rows_V, cols_V, vals_V))
        rank += r
    if not rows_V:
        return LevelFactors(factored, sp.csr_array((nz, 0)), rank)
    # V in CSR directly: the entries by coordinate (a stable sort keeps each coordinate's columns
    # increasing), what the COO constructor would make of them, without its conversions
    r = np.concatenate(rows_V)
    order = np.argsort(r, kind="stable")
    indptr = np.zeros(nz + 1, dtype=np.int64)
    np.cumsum(np.bincount(r, minlength=nz), out=indptr[1:])
    V = sp.csr_array((np.concatenate(vals_V)[order], np.concatenate(cols_V)[order], indptr), shape=(nz, width))
    return LevelFactors(factored, V, rank)


def _null_entries(U, s, Vt, cols, tau: float, width: int, entries) -> tuple[int, int]:
    """The null-space basis of a stack of equal-shape blocks from their SVD ``U, s, Vt`` (B blocks of n_b columns).

    Appends the (row, column, value) entries of each block's basis, columns from ``width`` on, to
    the three lists ``entries``; ``cols`` (B, n_b) are the blocks' columns. Returns ``(the blocks'
    total rank, the next free column)``.
    """
    rows_V, cols_V, vals_V = entries
    B, n_b = Vt.shape[0], Vt.shape[2]
    ranks = np.count_nonzero(s > tau, axis=1)
    # block j's basis is Vt[j, r_j:, :].T; its entries in the order (block, coordinate i, basis
    # vector t), basis vector t of block j in column width + (free columns of the blocks before) + t
    k = np.arange(n_b)
    keep = np.broadcast_to((k[None, :] >= ranks[:, None])[:, None, :], (B, n_b, n_b))  # (j, i, k)
    free = n_b - ranks
    if not free.any():
        return int(ranks.sum()), width
    first = width + np.cumsum(free) - free  # the first column of each block
    rows_V.append(np.broadcast_to(cols[:, :, None], keep.shape)[keep])
    cols_V.append(np.broadcast_to((first - ranks)[:, None, None] + k[None, None, :], keep.shape)[keep])
    vals_V.append(np.swapaxes(Vt, 1, 2)[keep])
    return int(ranks.sum()), width + int(free.sum())


SPARSE_QP_MIN_WORK = 1e7
"""A component's QP with ``n`` variables and ``m`` rows goes to PIQP's sparse solver (with the KKT
polish) when ``n^2 m`` reaches this, or ``SPARSE_QP_ROW_HEAVY_WORK`` if it has more than
``SPARSE_QP_ROW_HEAVY`` rows per variable; otherwise to the dense solvers (DAQP, quadprog behind it:
:func:`hompc.backends.quadprog_backend.dense_qp`) with all of its rows.

``n^2 m`` models the cost of quadprog's dual active set (about 1.7 ns per unit here). Measured on
the crowded steps of the 20- and 40-robot omni swaps and the 50-robot mixed swap (captured
component QPs, CPU time of both solvers on each): quadprog takes 1 ms on 54 variables and 211 rows
(PIQP 2-3 ms), 12 ms on 120 and 480 (PIQP 4 ms), 59 ms on 190 and 810 (PIQP 6 ms) and 220 ms on 240
and 1,070 (PIQP 8 ms). Those are the omni jams: many rows per variable, and the KKT polish
succeeds. The mixed fleet's goal levels have 100-175 variables and 40-250 rows, a quarter to a
third of them active, many with tiny multipliers (degenerate). The KKT polish fails there, and PIQP and its
fallback take 2-45 ms where quadprog takes 0.5-6 ms. quadprog is exact where it runs. (These limits were
measured with quadprog alone; DAQP, which now comes first, is exact too and takes 1.03 and 0.64 of its
time on the dense QPs of the 20-robot mixed and 40-robot omni swaps: ``bench/dense.json``.)
"""

SPARSE_QP_ROW_HEAVY = 3
"""Rows per variable above which a component QP counts as row-heavy (see ``SPARSE_QP_MIN_WORK``)."""

SPARSE_QP_ROW_HEAVY_WORK = 2e6
"""``n^2 m`` from which a row-heavy component QP goes to PIQP (see ``SPARSE_QP_MIN_WORK``)."""

SPARSE_QP_EPS = 1e-9
"""Absolute tolerance of PIQP on a large component (enough to name its active rows; see :func:`_piqp_polished`)."""


def solve_components(i, M, res, CN, gap, HN, held_gap, opts, memo=None, ids=None, big=None):
    """The level QP (8) in the free coordinates ``z``, solved by its independent components.

    ``min 1/2 ||M z + res||^2 + sigma/2 ||z||^2 + 1/2 ||mu||^2`` s.t. ``CN z - mu <= gap``,
    ``mu >= 0``, ``HN z <= held_gap``. Coordinates that no row couples are separate QPs. Each
    is eqs. (9)-(12) by :func:`hompc.qp.level_qp_arrays`: a component dense, by DAQP (quadprog
    behind it) with all of its rows, unless it is large (``n^2 m`` for ``n`` variables and ``m`` rows at least
    ``SPARSE_QP_MIN_WORK``, or ``SPARSE_QP_ROW_HEAVY_WORK`` with many rows per variable: many
    robots in a jam); a large one sparse, by PIQP's sparse interior point, made exact by
    ``_piqp_polished``. If
    the solvers refuse, the full QP of that component goes through the backend with the retry
    ladder (:func:`hompc.hqp.level_qp.full`).

    ``memo`` (a dict) keeps each component's answer under its columns and the row ids ``ids =
    (own row ids, held row ids)``: a component met again with the same rows keeps its answer.
    ``big`` (bool, (nz,)), if given, is set where the coordinates of a large component lie.

    Returns ``(z, the names of the solvers that answered)``.
    """
    nz = M.shape[1]
    z = np.zeros(nz)
    used = set()
    labels = _labels([M, CN, HN], nz)
    sizes = np.bincount(labels)
    moving = _moving(labels, sizes.size, ((M, res != 0), (CN, gap < 0), (HN, held_gap < 0)))
    own = _per_component(labels, sizes.size, CN)
    variables = sizes + own  # z and the slacks mu of the component's own rows
    rows = 2 * own + _per_component(labels, sizes.size, HN)  # CN z - mu <= gap, mu >= 0, held rows
    work = variables.astype(float) ** 2 * rows
    heavy = rows > SPARSE_QP_ROW_HEAVY * variables
    large = work >= np.where(heavy, SPARSE_QP_ROW_HEAVY_WORK, SPARSE_QP_MIN_WORK)
    if big is not None:
        big[:] = False
    for c in np.flatnonzero(moving & large):
        cols = np.flatnonzero(labels == c)
        if big is not None:
            big[cols] = True
        _solve_big(i, M, res, CN, gap, HN, held_gap, opts, cols, z, used, memo, ids)
    small = np.flatnonzero(moving & ~large)
    if small.size:
        _solve_small(i, M, res, CN, gap, HN, held_gap, opts, z, used, memo, ids, _Parts(labels, small))
    return z, used


def _moving(labels: np.ndarray, K: int, pairs) -> np.ndarray:
    """(K,) the components whose QP can move ``z``: some row of ``pairs`` ``(R, mask)`` with ``mask`` set lies in them.

    Elsewhere every residual of the level is zero and every row holds at ``z = 0`` (gaps ``>= 0``),
    so ``z = 0`` is the component's optimum: the cost is ``sigma/2 ||z||^2`` alone.
    """
    out = np.zeros(K, dtype=bool)
    for R, mask in pairs:
        rows = np.flatnonzero(mask)
        if rows.size:
            R = sp.csr_array(R)
            starts = R.indptr[rows]
            has = R.indptr[rows + 1] > starts
            out[labels[R.indices[starts[has]]]] = True
    return out


def _per_component(labels: np.ndarray, K: int, X) -> np.ndarray:
    """(K,) how many rows of ``X`` lie in each component (every row lies inside one: ``labels`` come from them)."""
    X = as_csr(X)
    starts = X.indptr[:-1][np.diff(X.indptr) > 0]
    return np.bincount(labels[X.indices[starts]], minlength=K)


def _rows_on(X, cols: np.ndarray):
    """The rows of ``X`` whose entries all lie in ``cols`` (increasing), restricted to those columns:
    ``(X_sub, row ids)``; rows and columns cut in one pass (:func:`hompc.hqp.held.take_rows`), the
    arrays of scipy's ``X[rows][:, cols]``."""
    X = as_csr(X)
    inside = np.zeros(X.shape[1], dtype=bool)
    inside[cols] = True
    counts = np.diff(X.indptr)
    bad = np.bincount(np.repeat(np.arange(X.shape[0]), counts), weights=~inside[X.indices], minlength=X.shape[0])
    rows = np.flatnonzero((bad == 0) & (counts > 0))
    position = np.full(X.shape[1], -1, dtype=np.int64)
    position[cols] = np.arange(cols.size)
    return take_rows(X, rows, position, cols.size), rows


def _solve_big(i, M, res, CN, gap, HN, held_gap, opts, cols, z, used, memo, ids) -> None:
    """One large component: its rows, eqs. (9)-(12) sparse, PIQP (or the full QP if PIQP fails)."""
    (Mc, rm), (Cc, rc), (Hc, rh) = (_rows_on(X, cols) for X in (M, CN, HN))
    key = _memo_key(memo, ids, cols, rc, rh)
    if key is not None and key in memo:
        z[cols] = memo[key]
        return
    Q, p, G, rhs = level_qp_arrays(Mc, res[rm], Cc, gap[rc], Hc, held_gap[rh], opts.sigma)
    nb = cols.size
    xi, solver = _piqp_polished(Q, p, G, rhs, floor=min(opts.sigma, 1.0))
    if xi is not None:
        zc = xi[:nb]
    else:
        zc, solver = _full_qp(i, Mc.toarray(), res[rm], Cc.toarray(), gap[rc], Hc.toarray(), held_gap[rh], opts)
    _keep(z, cols, zc, used, solver, memo, key)


def _memo_key(memo, ids, cols: np.ndarray, own_rows: np.ndarray, held_rows: np.ndarray):
    """The memo's key of a component: its columns and the ids of its own and held working rows
    (``None`` without a memo or without row ids)."""
    if memo is None or ids is None:
        return None
    return (cols.tobytes(), ids[0][own_rows].tobytes(), ids[1][held_rows].tobytes())


def _keep(z, cols, zc, used, solver, memo, key) -> None:
    """A component's answer into ``z``, its solver's name into ``used``, and into the memo."""
    z[cols] = zc
    used.add(solver)
    if key is not None:
        memo[key] = zc


def _full_qp(i, M, res, CN, gap, HN, held_gap, opts):
    """One component's QP (dense arrays) through the backend with the retry ladder of
    :func:`hompc.hqp.level_qp.full`, when the direct solvers refused: ``(z, solver name)``."""
    nb = M.shape[1]
    keep = np.ones(held_gap.size, bool)
    z, _tol, solver = full(i, M, -res, CN, gap, np.zeros(nb), np.eye(nb), HN, held_gap, keep, opts)
    return z, solver


def _piqp_polished(Q, p, G, rhs, *, floor: float) -> tuple[np.ndarray | None, str]:
    """The exact optimum of a large component: PIQP finds the active rows, a KKT solve makes it exact.

    An interior point stops at a tolerance, and the regulariser ``sigma`` of eq. (9) makes the
    optimum sensitive to it (a dual residual ``eps`` moves ``z`` by about ``eps / sigma``). So
    PIQP's answer only names the active rows ``W`` (positive multipliers). The optimum of the
    QP with ``W`` held as equalities is then one sparse KKT solve (:func:`_kkt_polish`), taken
    if it passes that function's check: every row holds, and its negative multipliers are too
    small to move the optimum by more than ``KKT_NEAR`` (``floor``: a lower bound on the
    eigenvalues of ``Q``, ``min(sigma, 1)`` for eq. 9), or, at a degenerate vertex, it lies
    within ``KKT_NEAR`` of PIQP's answer. If the check fails, the dense solvers decide. With at
    most ``SPARSE_QP_ROW_HEAVY`` rows per variable they solve the whole QP. Such a failure means
    that PIQP's answer was poor (measured: 1e-4 to 3e-3 off in the flat directions that only
    ``sigma`` curves, on components of 240-280 variables and 270-400 rows of the 200-robot omni
    swap), so its active rows are a poor start: quadprog took 14-27 ms on the whole QP against
    45-79 ms from them. With more rows per variable they solve with the rows PIQP found active,
    and rows their answer violates join, as in constraint generation (:func:`_polish`).

    Returns ``(xi, the solvers that answered)``, ``xi = None`` if PIQP and the dense solvers fail.
    """
    found = _piqp_sparse(Q, p, G, rhs)
    if found is None:
        return None, "piqp (sparse)"
    xi, lam = found
    if G.shape[0] == 0:
        return xi, "piqp (sparse)"
    G = sp.csr_array(G)
    exact = _kkt_polish(Q, p, G, rhs, xi, lam, floor)
    if exact is not None:
        return exact, "piqp (sparse) + KKT"
    if G.shape[0] <= SPARSE_QP_ROW_HEAVY * Q.shape[0]:  # few rows per variable: the whole QP, dense
        whole, solver = _dense_qp(Q.toarray(), p, G.toarray(), rhs)
        return whole, f"piqp (sparse) + {solver or 'dense'}"
    active = rhs - G @ xi <= 1e-6 * np.maximum(1.0, np.abs(rhs))
    exact, solver = _polish(Q.toarray(), p, G, rhs, active)
    return exact, f"piqp (sparse) + {solver}"


KKT_DELTA = 1e-10
"""Regulariser of the KKT solve in :func:`_kkt_polish` (rows of ``W`` may be linearly dependent)."""


KKT_TRIES = 3
"""Faces tried by :func:`_kkt_polish` from each start, rows the last try violated joining."""

KKT_HOLD = 1e-9
"""Every row must hold on the face's minimiser to this (relative to ``max(1, |rhs|)``), as held rows do."""

KKT_NEAR = 1e-6
"""How far (relative) a face's minimiser may lie from the optimum by its multipliers' bound, or from PIQP's answer."""

KKT_TIGHT = (1e-9, 1e-8)
"""Slacks (relative to ``max(1, |rhs|)``): the rows PIQP's answer leaves within one make a last face to try."""


def _kkt_polish(Q, p, G, rhs, xi: np.ndarray, lam: np.ndarray, floor: float) -> np.ndarray | None:
    """The minimiser of ``1/2 xi^T Q xi + p^T xi`` with the rows ``W`` of ``G xi <= rhs`` active.

    ``xi`` and ``lam`` are PIQP's answer and multipliers. ``W`` starts as the rows whose
    multiplier exceeds their slack ``rhs - G xi`` (at an interior point's end one of the two
    is about zero) and ``1e-6`` of the largest multiplier. Rows the face's minimiser violates
    join ``W`` and the face is solved again (``KKT_TRIES`` times); if that fails, the rows with a
    smaller multiplier (weakly active: both about zero) join and the search starts once more.
    The last starts are the rows that PIQP's answer leaves within a slack of ``KKT_TIGHT``
    (``1e-9``, then ``1e-8``) of their bounds, whatever their multipliers: at a degenerate vertex
    an interior point spreads the multipliers over all tight rows, so a row the optimum needs can
    carry less than ``1e-6`` of the largest one (the first start misses it), while the second
    start's extra rows make the face inconsistent by more than ``KKT_HOLD``. The smaller slack
    comes first: a row ``1e-8`` from its bound at PIQP's answer may be ``1e-9`` from it at the
    optimum, and holding it as an equality then moves the face off the optimum by more than
    ``KKT_HOLD``. Seen in the 100-robot omni swap: jams of 378-504 variables and 1,600-2,300
    rows, 400-520 of them tight at the optimum, whose first two starts failed: with quadprog
    deciding, the polish took 110-255 ms; with the tight rows' faces it takes 12-24 ms (PIQP
    included), within 4e-9 (relative) of quadprog's optimum of the whole QP.

    The answer ``x`` is returned only if every row holds on it (``KKT_HOLD``, relative) and
    either of:

    * the KKT solve's own multipliers bound its distance to the optimum. ``x`` is (to the
      solve's round-off) the optimum of the QP whose linear term is ``p + G_W^T nu``, ``nu`` the negative part of
      the multipliers (the positive part is then a valid set of them), and the optimum of a
      QP whose ``Q`` has every eigenvalue ``>= floor`` moves by at most ``||dp|| / floor`` when
      ``p`` moves by ``dp``. So ``||G_W^T nu|| <= KKT_NEAR floor max(1, |x|)`` keeps ``x``
      within ``KKT_NEAR`` (relative) of the optimum; with nonnegative multipliers it is the
      optimum. (Without ``floor``, a multiplier of ``-1e-9`` once let through a face 1e-3
      away: ``sigma = 1e-6`` magnifies a multiplier's error a millionfold.)
    * at a degenerate vertex (more active rows than free directions, multipliers not unique,
      the solve's own ones of mixed sign) it lies within ``KKT_NEAR`` (relative) of PIQP's
      answer. This is not a proof: PIQP stops at ``SPARSE_QP_EPS`` on its residuals, not on
      ``x``. It is what the omni jams need (250 rows active on 240 variables), measured
      against quadprog on their captured QPs: within 5e-8 (relative) on all 76 of those taken.
    """
    slack = rhs - G @ xi
    top = max(1.0, float(lam.max()))
    strong = lam > np.maximum(slack, 1e-6 * top)
    weak = lam > np.maximum(slack, 1e-12 * top)
    scale = np.maximum(1.0, np.abs(rhs))
    starts = [strong]
    for W in [weak] + [slack <= t * scale for t in KKT_TIGHT]:
        if not any(np.array_equal(W, S) for S in starts):
            starts.append(W)
    Q = sp.coo_array(Q)  # once for every face
    for W in starts:
        W = W.copy()
        for _ in range(KKT_TRIES):
            out, over = _kkt_face(Q, p, G, rhs, W, xi, floor)
            if out is not None:
                return out
            if over is None or not over.any():
                break
            W |= over
    return None


def _kkt_face(Q, p, G, rhs, W: np.ndarray, start: np.ndarray, floor: float):
    """One try of :func:`_kkt_polish` with the face ``W`` (boolean mask of rows).

    One sparse LDL^T factorisation of the quasi-definite ``K = [[Q, G_W^T], [G_W, -delta I]]``
    (QDLDL, with its AMD ordering, from the upper triangle: :func:`_kkt_upper`) and three steps of
    iterative refinement on the exact system, whose matrix ``K0`` has ``0`` for ``-delta I``
    (``delta = KKT_DELTA``: a degenerate vertex has more active rows than free directions).
    Quasi-definite (``Q`` positive definite, ``-delta I`` negative definite) means that an
    ``LDL^T`` exists for every symmetric ordering, so no pivoting is needed. Measured on the
    first face of each of the 525 polishes of whole 40- and 100-robot omni swaps: the answers
    equal those of SciPy's SuperLU with partial pivoting to 1.6e-12 (relative), and the
    factorisation of the whole matrix with the four solves takes 0.64 against 1.08 ms per face
    (the 100-robot swap; 0.88 against 1.89 ms on its 60 costliest faces), less from the upper
    triangle. Returns ``(xi, None)`` if it passes the check of
    :func:`_kkt_polish`, else ``(None, the rows outside W it violates)`` (``None`` if there are
    none: a face whose own rows do not hold, or a failed solve).
    """
    import qdldl

    rows = np.flatnonzero(W)
    n, m = Q.shape[0], rows.size
    GW = take_rows(G, rows)
    b = np.concatenate([-p, rhs[rows]])
    try:
        ldl = qdldl.Solver(_kkt_upper(Q, GW), upper=True)
    except RuntimeError:  # a zero pivot (exactly singular): let the dense solvers decide
        return None, None
    sol = ldl.solve(b)
    GWt = GW.T
    for _ in range(3):  # the residual of K0: [[Q, G_W^T], [G_W, 0]] applied blockwise
        x_part, w_part = sol[:n], sol[n:]
        sol = sol + ldl.solve(b - np.concatenate([Q @ x_part + GWt @ w_part, GW @ x_part]))
    if not np.isfinite(sol).all():
        return None, None
    xi, mult = sol[:n], sol[n:]
    over = G @ xi - rhs > KKT_HOLD * np.maximum(1.0, np.abs(rhs))
    if over.any():  # rows of W count too: dependent rows may not hold exactly on the face
        return None, (over & ~W if (over & ~W).any() else None)
    scale = max(1.0, float(np.max(np.abs(xi))))
    if m == 0 or np.linalg.norm(GWt @ np.minimum(mult, 0.0)) <= KKT_NEAR * floor * scale:
        return xi, None
    if np.max(np.abs(xi - start)) <= KKT_NEAR * max(1.0, float(np.max(np.abs(start)))):  # see _kkt_polish
        return xi, None
    return None, None


def _kkt_upper(Q, GW) -> sp.csc_array:
    """The upper triangle of ``K = [[Q, G_W^T], [G_W, -delta I]]`` (``delta = KKT_DELTA``), CSC:
    what QDLDL factors. ``Q`` is symmetric; its entries on and above the diagonal are used.

    Assembled from the entries directly: the same arrays as ``scipy.sparse.triu`` of the whole
    matrix built by ``scipy.sparse.bmat`` (checked).
    """
    n, m = Q.shape[0], GW.shape[0]
    Qc, Gc = sp.coo_array(Q), sp.coo_array(GW)
    up = Qc.row <= Qc.col
    d = n + np.arange(m)
    r = np.concatenate([Qc.row[up], Gc.col, d])
    c = np.concatenate([Qc.col[up], Gc.row + n, d])
    v = np.concatenate([Qc.data[up], Gc.data, np.full(m, -KKT_DELTA)])
    return sp.csc_array((v, (r, c)), shape=(n + m, n + m))


def _polish(Q: np.ndarray, p, G, rhs, active: np.ndarray, rounds: int = 20) -> tuple[np.ndarray | None, str]:
    """The dense solvers with the rows ``active`` of ``G xi <= rhs``, violated rows added until none is.

    Returns ``(xi, solver)``, ``(None, "dense")`` if they refuse or rows are still violated after ``rounds``.
    """
    scale = np.maximum(1.0, np.abs(rhs))
    active = active.copy()
    for _ in range(rounds):
        rows = np.flatnonzero(active)
        exact, solver = _dense_qp(Q, p, G[rows].toarray(), rhs[rows])
        if exact is None:
            return None, "dense"
        over = ~active & (G @ exact > rhs + 1e-12 * scale)
        if not over.any():
            return exact, solver
        active |= over
    return None, "dense"


def _piqp_sparse(Q, p, G, rhs) -> tuple[np.ndarray, np.ndarray] | None:
    """PIQP sparse on ``min 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= rhs``: ``(xi, multipliers of the rows)``,
    ``None`` unless solved and feasible."""
    import piqp

    solver = piqp.SparseSolver()
    st = solver.settings
    st.verbose = False
    st.eps_abs, st.eps_rel = SPARSE_QP_EPS, 0.0
    st.eps_duality_gap_abs, st.eps_duality_gap_rel = SPARSE_QP_EPS, 0.0
    m = G.shape[0]
    solver.setup(
        sp.csc_matrix(Q),
        p,
        None,
        None,
        sp.csc_matrix(G) if m else None,
        np.full(m, -np.inf) if m else None,
        rhs if m else None,
    )
    if solver.solve() != piqp.PIQP_SOLVED:
        return None
    xi = np.array(solver.result.x)
    if not np.isfinite(xi).all() or (m and np.max(G @ xi - rhs) > 1e-9 * max(1.0, float(np.max(np.abs(rhs))))):
        return None
    return xi, (np.array(solver.result.z_u) if m else np.zeros(0))


def _solve_small(i, M, res, CN, gap, HN, held_gap, opts, z, used, memo, ids, parts: _Parts) -> None:
    """The small components ``parts``: each one's rows cut out dense (:class:`_Parts`), the dense solvers on each.

    A component met before with the same rows (``memo``) keeps its answer; one without rows
    keeps ``z = 0``.
    """
    (rows_m, blocks_m), (rows_c, blocks_c), (rows_h, blocks_h) = (parts.split(X) for X in (M, CN, HN))
    direct = type(opts.be) is QuadprogBackend
    for c, cols in enumerate(parts.cols):
        rm, rc, rh = rows_m[c], rows_c[c], rows_h[c]
        if not (rm.size or rc.size or rh.size):
            continue  # no row touches these columns: z = 0 is their optimum
        key = _memo_key(memo, ids, cols, rc, rh)
        if key is not None and key in memo:
            z[cols] = memo[key]
            continue
        nb = cols.size
        Q, p, G, rhs = level_qp_arrays(
            blocks_m[c], res[rm], blocks_c[c], gap[rc], blocks_h[c], held_gap[rh], opts.sigma
        )
        xi, solver = _dense_qp(Q, p, G, rhs) if direct else (None, "")
        if xi is not None:
            zc = xi[:nb]
        else:
            zc, solver = _full_qp(i, blocks_m[c], res[rm], blocks_c[c], gap[rc], blocks_h[c], held_gap[rh], opts)
        _keep(z, cols, zc, used, solver, memo, key)
