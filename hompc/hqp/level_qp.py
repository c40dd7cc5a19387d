"""Eq. (8): how one level's QP is solved, behind one call per kind of work.

The cascade (:mod:`hompc.hqp.cascade`) asks for the partial solution ``x_p`` of a level and
gets a :class:`LevelAnswer`. :func:`solve_block_level` (one block) and
:func:`solve_stack_level` (a stack of equal blocks) decide how, always for the same optimum
(the QP's objective is strictly convex, so its minimiser is unique):

1. **closed form** -- a level of equalities is regularised least squares in the free
   coordinates: ``z = -(M^T M + sigma I)^-1 M^T (A x_bar - b)`` with ``M = A_p N_{p-1}``,
   from the factors of ``M`` that eqs. (5)-(7) need anyway: the block-diagonal factors of a
   first level that splits by robot, a certified pivoted QR for large levels, else the SVD
   (:mod:`hompc.hqp.nullspace`). It is the QP's optimum exactly when it also satisfies the
   held rows, which is checked;
2. **constraint generation** (:func:`relaxed`) -- the QP with a working set of rows (those
   violated or active at ``x_bar``), grown by the rows its answer violates until none is:
   then the answer is the optimum of the QP with every row;
3. **the full QP** (:func:`full`) -- eqs. (9)-(12) with every row, through the backend,
   retried with a wider hold margin if the backend calls consistent rows inconsistent.

``fast_paths=False`` goes to 3 directly (the reference path the others are tested against).
:func:`solve_sparse_level` does 1 and 2 for one large sparse block (:mod:`hompc.hqp.sparse`): the
closed form and every round of constraint generation by the independent components of the rows
in play, each a small dense QP.
Eqs. (9)-(12) themselves are assembled in one place, :func:`hompc.qp.level_qp_arrays`, for the
backends, for the direct quadprog calls and for the stacked blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import quadprog
import scipy.sparse as sp

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends.quadprog_backend import QuadprogBackend
from hompc.blocks import find_blocks
from hompc.errors import SolverError
from hompc.hqp import nullspace as ns
from hompc.hqp.held import hold_scale, row_norms_sparse
from hompc.qp import LevelProblem, level_qp_arrays, mv
from hompc.task import Task

__all__ = [
    "LevelAnswer",
    "RELAXED_ROUNDS",
    "full",
    "quadprog_equality_level",
    "relaxed",
    "solve_block_level",
    "solve_sparse_level",
    "solve_stack_level",
    "components_closed_form",
    "solve_components",
]

RELAXED_ROUNDS = 4
"""Rounds of :func:`relaxed` on a working set before it solves the level with every row."""


@dataclass(slots=True)
class LevelAnswer:
    """The partial solution of one block's level and what was learnt on the way.

    Attributes:
        z: (nz,) ``x_p`` of eq. (8) in the coordinates of ``N_{p-1}``.
        tol: the hold margin the answer was computed with (relative, see :mod:`hompc.hqp.held`).
        solver: who answered (``"closed form"``, ``"quadprog"``, a backend's name).
        keep: (h,) the held rows the QP kept (the drop test), when it ran.
        dx: ``N_{p-1} z`` when already computed.
        Cx_new: ``C x`` at the new solution for the rows in play, when already computed.
        checked: the answer was already checked against the held rows' bounds.
        scale: ``max(1, |held bound|)``, when already computed.
    """

    z: np.ndarray
    tol: float
    solver: str
    keep: np.ndarray | None = None
    dx: np.ndarray | None = None
    Cx_new: np.ndarray | None = None
    checked: bool = False
    scale: np.ndarray | None = field(default=None, repr=False)


def solve_block_level(w) -> LevelAnswer:
    """The level QP of one block (:class:`hompc.hqp.block.OneBlock` ``w``): steps 1-3 above.

    Leaves the factors of ``A_p N_{p-1}`` it computed in ``w.factors`` for eqs. (5)-(7).
    """
    opts, A, b, C, d, x, N, h = w.opts, w.A, w.b, w.C, w.d, w.x, w.N, w.h
    held_C, held_bound = w.C_all[:h], w.bound_all[:h]
    keep = None
    seed = None  # held rows the closed form violated: where constraint generation starts
    AN = res = None
    if opts.fast_paths and C.shape[0] == 0:
        if N is None and h == 0 and A.shape[0] >= ns.BLOCKWISE_MIN_ROWS:
            pieces = ns.blockwise_first_level(A, b, x, opts.sigma, opts.tau)
            if pieces is not None:
                w.factors = ("blocks", pieces[1])
                return LevelAnswer(pieces[0], opts.hold_tolerance, "closed form")
        AN = A if N is None else A @ N
        res = A @ x - b
        z = _closed_form(w, AN, res)
        dx = z if N is None else N @ z
        if not h:
            return LevelAnswer(z, opts.hold_tolerance, "closed form", dx=dx)
        Cx_new = held_C @ (x + dx)  # k = 0: the held rows only
        scale = hold_scale(held_bound)
        over = Cx_new > held_bound + opts.hold_tolerance * scale
        if over.any():
            keep = w.drop_test()
            over &= keep  # a dropped row does not count (the QP leaves it out)
        if not over.any():
            return LevelAnswer(z, opts.hold_tolerance, "closed form", keep, dx, Cx_new, True, scale)
        seed = over
    if keep is None:
        keep = w.drop_test()
    Nf = np.eye(w.nb) if N is None else N
    if opts.fast_paths:
        eq_only = (AN, res) if AN is not None else None
        held_x, held_N = w.Cx_all[:h], w.prods.rows(h, N)
        z, tol, solver = relaxed(w.i, A, b, C, d, x, Nf, held_C, held_bound, keep, opts, seed, eq_only, held_x, held_N)
    else:
        z, tol, solver = full(w.i, A, b, C, d, x, Nf, held_C, held_bound, keep, opts)
    return LevelAnswer(z, tol, solver, keep)


def _closed_form(w, AN, res) -> np.ndarray:
    """Step 1 for one block: the certified QR when the level is large and it vouches, else the SVD."""
    qr = ns.qr_factor(AN, w.opts.tau) if min(AN.shape) >= ns.QR_MIN_SIZE else None
    if qr is not None:
        z = ns.qr_closed_form(qr, res, w.opts.sigma)
        if z is not None:
            w.factors = ("qr", qr)
            return z
    factors = ns.svd(AN)
    w.factors = ("svd", factors)
    return ns.svd_closed_form(factors, res, w.opts.sigma)


def solve_stack_level(s) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The level QPs of a stack of equal blocks (:class:`hompc.hqp.stack.BlockStack` ``s``).

    Step 1 batched for a level of equalities (the factors stay in ``s.factors``), then
    quadprog on eqs. (9)-(12) assembled for the whole stack at once, then the full QP with its
    retry ladder for the blocks quadprog refused or when another backend is chosen. Blocks
    with ``s.needs`` false keep ``z = 0``.

    Returns ``(z (B, nz), hold tolerance (B,), solver per block)``.
    """
    opts, A, b, x, N, needs = s.opts, s.A, s.b, s.x, s.N, s.needs
    B, nz = needs.size, N.shape[2]
    tol = np.where(needs, opts.hold_tolerance, 0.0)
    solvers = [""] * B
    z = np.zeros((B, nz))
    qp = needs.copy()
    if opts.fast_paths and s.k == 0:
        if s.i == 0:  # N = I: the factors of the first level's matrix, reused while it is unchanged
            factors = ns.first_level_svd_stack(A, opts.tau)
        else:
            factors = np.linalg.svd(np.matmul(A, N), full_matrices=True)
        s.factors = factors
        U, sv, Vt = factors
        r = mv(A, x) - b
        q = sv.shape[1]
        coef = (sv / (sv * sv + opts.sigma)) * np.einsum("bmq,bm->bq", U[:, :, :q], r)
        z = -np.einsum("bqz,bq->bz", Vt[:, :q, :], coef)
        ok = np.ones(B, dtype=bool)
        if s.h:
            lhs = mv(s.held_C, x + mv(N, z))
            over = lhs > s.held_bound + opts.hold_tolerance * hold_scale(s.held_bound)
            ok = ~np.any(over & s.keep, axis=1)
        qp = needs & ~ok
        for j in np.flatnonzero(needs & ok):
            solvers[j] = "closed form"
    todo = np.flatnonzero(qp)
    if todo.size and type(opts.be) is QuadprogBackend:
        todo = _quadprog_stack(s, todo, z, solvers)
    for j in todo:
        z[j], tol[j], solvers[j] = full(
            s.i, A[j], b[j], s.C[j], s.d[j], x[j], N[j], s.held_C[j], s.held_bound[j], s.keep[j], opts
        )
    return z, tol, solvers


def _quadprog_stack(s, todo, z, solvers) -> np.ndarray:
    """quadprog on the level QPs (8) of the blocks ``todo``, eqs. (9)-(12) assembled for all at once.

    The held rows of each block are those ``s.keep`` kept. Writes ``z``; returns the blocks
    quadprog rejected (the full QP retries them with a wider hold margin, or reports).
    """
    opts = s.opts
    A, b, C, d, xs, Ns = s.A[todo], s.b[todo], s.C[todo], s.d[todo], s.x[todo], s.N[todo]
    nz, k = Ns.shape[2], C.shape[1]
    held_C, bound = s.held_C[todo], s.held_bound[todo]
    Q, p, G, rhs = level_qp_arrays(
        np.matmul(A, Ns),
        mv(A, xs) - b,
        np.matmul(C, Ns),
        d - mv(C, xs),
        np.matmul(held_C, Ns),
        bound + opts.hold_tolerance * hold_scale(bound) - mv(held_C, xs),
        opts.sigma,
    )
    Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    rows = np.ones(G.shape[:2], dtype=bool)
    rows[:, 2 * k :] = s.keep[todo]
    failed = []
    for a, j in enumerate(todo):
        xi = _quadprog(Q[a], p[a], G[a][rows[a]], rhs[a][rows[a]])
        if xi is None:
            failed.append(j)
            continue
        z[j] = xi[:nz]
        solvers[j] = "quadprog"
    return np.asarray(failed, dtype=np.int64)


def quadprog_equality_level(AN, res, WN, lim, Wx, sigma: float) -> np.ndarray | None:
    """quadprog on the QP (8) of a level of equalities, eqs. (9)-(12) with no slack block.

    ``min 1/2 ||AN z + res||^2 + sigma/2 ||z||^2`` s.t. ``W (x_bar + N z) <= lim``, with
    ``WN = W N`` and ``Wx = W x_bar``. Returns ``z``, or ``None`` when quadprog refuses.
    """
    Q, p, C_hat, d_hat = level_qp_arrays(AN, res, np.zeros((0, AN.shape[1])), np.zeros(0), WN, lim - Wx, sigma)
    z = _quadprog(Q, p, C_hat, d_hat)
    return z if z is not None and np.isfinite(z).all() else None


def _quadprog(Q, p, C_hat, d_hat) -> np.ndarray | None:
    """quadprog on ``min 1/2 xi^T Q xi + p^T xi`` s.t. ``C_hat xi <= d_hat``; ``None`` if it refuses."""
    try:
        if C_hat.shape[0] == 0:
            return quadprog.solve_qp(Q, -p)[0]
        return quadprog.solve_qp(Q, -p, np.ascontiguousarray(-C_hat.T), -d_hat, 0)[0]
    except ValueError:
        return None


def full(i, A, b, C, d, x_bar, N, held_C, held_bound, keep, opts):
    """Step 3: one level's QP (8) with every row, through the backend, with the hold-tolerance retry ladder.

    Returns ``(z, hold tolerance used, solver name)``.

    Raises:
        SolverError: the backend failed (after the retries), or returned a non-finite or
            wrongly sized answer; the message names the level, its tasks and the sizes.
    """
    lev = opts.levs[i]
    bound = held_bound[keep]
    n_held = bound.size
    tol_used = opts.hold_tolerance
    nz = N.shape[1]
    while True:
        prob = LevelProblem(
            A=A,
            b=b,
            C=C,
            d=d,
            x_bar=x_bar,
            N=N,
            C_held=held_C[keep],
            held_bound=bound + tol_used * hold_scale(bound),
            sigma=opts.sigma,
            name=lev.name,
            index=i,
        )
        try:
            z, _mu = opts.be.solve_level(prob)
            solver = getattr(opts.be, "last_solver", "") or opts.be_name
            break
        except QPInfeasible as exc:
            # The level QP is feasible by construction (z = 0 with a large
            # slack satisfies every row), so "inconsistent" is round-off:
            # widen the hold margin and try again, up to max_hold_tolerance.
            if n_held and 0 < tol_used and tol_used * 100 <= opts.max_hold_tolerance:
                tol_used *= 100
                continue
            failure = exc
        except QPFailure as exc:
            failure = exc
        raise SolverError(
            f"{failure}; sub-problem had {nz} free variables, {A.shape[0]} equality rows, "
            f"{C.shape[0]} inequality rows and {n_held} held higher-priority rows "
            f"(hold tolerance {tol_used:g})",
            level=i,
            tasks=lev.names,
            backend=opts.be_name,
        )
    z = np.asarray(z, dtype=float).reshape(-1)
    if z.shape != (nz,) or not np.all(np.isfinite(z)):
        raise SolverError(
            f"backend returned x_p of shape {z.shape} with non-finite entries or the wrong size (expected ({nz},))",
            level=i,
            tasks=lev.names,
            backend=opts.be_name,
        )
    return z, tol_used, solver


def relaxed(i, A, b, C, d, x_bar, N, held_C, held_bound, keep, opts, seed=None, eq_only=None, held_x=None, held_N=None):
    """Step 2: the level QP (8) by constraint generation, the same optimum from a few of its rows.

    Most inequality rows of a level and most held rows are far from active. The QP is
    first solved with a working set: the level's own rows that ``x_bar`` violates, the
    held rows active at ``x_bar`` and the held rows in ``seed`` (those the closed form
    violated). Rows outside the set that the answer violates join it and the QP is
    solved again. An answer that satisfies every row left out is the optimum of the
    whole QP: leaving rows out can only lower the optimal cost, and this answer attains
    it with every row in place (an own row it satisfies has slack ``mu = 0``, costing
    nothing). The optimum is unique (the cost is strictly convex), so it is the answer
    of the full QP, not just one of them. After ``RELAXED_ROUNDS`` rounds, or when a
    round fails, the full QP is solved (:func:`full`).

    ``held_x`` is ``held_C x_bar`` and ``held_N`` is ``held_C N`` when the caller has them.
    ``eq_only = (A N, A x_bar - b)`` for a level of equalities already multiplied out by the
    closed form: with the quadprog backend the rounds then call quadprog on eqs. (9)-(12)
    directly (no slack block).

    Returns ``(z, hold tolerance used, solver name)``.
    """
    direct = eq_only is not None and C.shape[0] == 0 and type(opts.be) is QuadprogBackend
    scale = hold_scale(held_bound)
    if held_x is None:
        held_x = held_C @ x_bar
    if held_N is None:
        held_N = held_C @ N
    work_h = keep & (held_x >= held_bound - opts.hold_tolerance * scale)
    if seed is not None:
        work_h |= seed
    work_c = C @ x_bar > d
    total = int(np.count_nonzero(keep)) + C.shape[0]
    for _ in range(RELAXED_ROUNDS):
        if 2 * (int(np.count_nonzero(work_h)) + int(np.count_nonzero(work_c))) > total:
            break  # most rows are in: the full QP costs about the same
        if direct:
            tol_used, solver = opts.hold_tolerance, "quadprog"
            lim = held_bound[work_h] + tol_used * scale[work_h]
            z = quadprog_equality_level(*eq_only, held_N[work_h], lim, held_x[work_h], opts.sigma)
            if z is None:
                break  # quadprog refused: the full QP decides, with its retry ladder
        else:
            try:
                z, tol_used, solver = full(i, A, b, C[work_c], d[work_c], x_bar, N, held_C, held_bound, work_h, opts)
            except SolverError:
                break  # the full QP decides (and reports, if it fails too)
        add_h = keep & ~work_h & (held_x + held_N @ z > held_bound + tol_used * scale)
        add_c = ~work_c & (C @ (x_bar + N @ z) > d)
        if not (add_h.any() or add_c.any()):
            return z, tol_used, solver
        work_h |= add_h
        work_c |= add_c
    return full(i, A, b, C, d, x_bar, N, held_C, held_bound, keep, opts)


SPARSE_ROUNDS = 200
"""Rounds of constraint generation in :func:`solve_sparse_level` before every row is put in."""


def solve_sparse_level(w) -> LevelAnswer:
    """The level QP of one large sparse block (:class:`hompc.hqp.sparse.SparseBlock` ``w``).

    A level of equalities first tries the closed form by components
    (:func:`components_closed_form`), which also gives the factors of eqs. (5)-(7); it is the
    QP's optimum if no held row that can still move rises beyond its margin. Otherwise, and
    for a level of inequalities, constraint generation as in :func:`relaxed`, with every round's
    QP solved by its independent components (:func:`solve_components`). The working set starts
    with the rows the closed form (or ``x_bar``) violates only, not with every row active at
    ``x_bar``: a held collision row is active wherever its level needed slack, and seeding with all
    of them would tie robots that never meet into one component. Which violated rows join
    the working set: those that lie inside one component of the last round, if there are any;
    only when none is left, the rows that join components (e.g. collision rows between robots
    whose own limits already hold). Adding rows in that order keeps the components small. The
    end is the same whatever the order, since the loop stops only when no row left out is
    violated; a component whose rows did not change keeps its answer.
    """
    opts, A, b, C, d, x, N, h, k = w.opts, w.A, w.b, w.C, w.d, w.x, w.N, w.h, w.k
    M = A if N is None else (A @ N).tocsr()
    res = A @ x - b
    nz = w.nz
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
        Cx_new = w.C_all[:h] @ (x + dx)
        over = Cx_new > bound + tol * scale
        if over.any():
            rows = np.flatnonzero(over)
            over[rows[~w.touching(rows)]] = False
        if not over.any():
            return LevelAnswer(z, tol, "closed form", None, dx, Cx_new, True, scale)
    lv = _SparseLevel(w, M, res, tol, scale)
    if k == 0:
        lv.add(over, np.zeros(k, dtype=bool), _labels([lv.base, M], nz))
    lv.work_c |= own_x > d
    for _ in range(SPARSE_ROUNDS):
        z, labels = lv.round()
        dx = z if N is None else N @ z
        add_h = ~lv.work_h & lv.movable & (held_x + w.C_all[:h] @ dx > bound + tol * scale)
        add_c = ~lv.work_c & (own_x + C @ dx > d)
        if not (add_h.any() or add_c.any()):
            return LevelAnswer(z, tol, ", ".join(sorted(lv.solvers)), None, dx)
        lv.add(add_h, add_c, labels)
    lv.work_h = lv.movable.copy()
    lv.work_c[:] = True
    z, _ = lv.round()
    return LevelAnswer(z, tol, ", ".join(sorted(lv.solvers)), None)


class _SparseLevel:
    """The state of :func:`solve_sparse_level` on one level: products with ``N`` and the working sets."""

    def __init__(self, w, M, res, tol, scale) -> None:
        self.w, self.M, self.res, self.tol, self.scale = w, M, res, tol, scale
        N, h = w.N, w.h
        self.base = _pattern(N, w.nz)  # which coordinates z belong together (one robot's block of N)
        self.HN = sp.csr_array(w.C_all[:h] if N is None else w.C_all[:h] @ N)  # held rows in z
        self.CN = sp.csr_array(w.C if N is None else w.C @ N)  # the level's own rows in z
        if w._norms is None:
            w._norms = row_norms_sparse(w.C_all)
        # held rows that still touch a free variable (the drop test, once for the level)
        self.movable = row_norms_sparse(self.HN) > w.opts.drop_tolerance * np.maximum(w._norms[:h], 1e-300)
        self.held_gap = w.bound_all[:h] + tol * scale - w.Cx_all[:h]
        self.gap = w.d - w.Cx_all[h : h + w.k]
        self.work_h = np.zeros(h, dtype=bool)
        self.work_c = np.zeros(w.k, dtype=bool)
        self.memo: dict = {}
        self.solvers: set = set()

    def round(self):
        """The level QP with the working rows, by components; ``(z, component label of each coordinate)``."""
        rows_h, rows_c = np.flatnonzero(self.work_h), np.flatnonzero(self.work_c)
        HN, CN = self.HN[rows_h], self.CN[rows_c]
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
        )
        self.solvers |= used
        return z, _labels([self.base, self.M, CN, HN], self.M.shape[1])

    def add(self, add_h, add_c, labels) -> None:
        """Grow the working sets: violated rows inside one component first."""
        add_h = add_h & self.movable
        _local_first(labels, (self.HN, add_h), (self.CN, add_c))
        self.work_h |= add_h
        self.work_c |= add_c


def _pattern(N, nz: int):
    """The rows of ``N`` as a pattern in ``z`` (which coordinates share a variable of ``x``)."""
    return sp.identity(nz, format="csr") if N is None else N


def _labels(mats, nz: int) -> np.ndarray:
    """Connected components of the coordinates ``z`` that some row of ``mats`` joins, (nz,)."""
    from scipy.sparse.csgraph import connected_components

    P = sp.vstack([abs(as_pattern(M)) for M in mats if M.shape[0]], format="csr") if mats else None
    if P is None or P.nnz == 0:
        return np.arange(nz)
    return connected_components(P.T @ P, directed=False)[1]


def as_pattern(M):
    """A sparse matrix with the nonzero pattern of ``M`` (entries 1; its own index arrays, so that
    sorting them cannot reorder ``M``'s behind its values)."""
    M = sp.csr_array(M)
    return sp.csr_array((np.ones(M.nnz), M.indices.copy(), M.indptr.copy()), shape=M.shape)


def _local_first(labels: np.ndarray, *pairs) -> None:
    """Keep only the violated rows that lie inside one component (if there are any), in place.

    ``pairs`` are ``(R, add)``: rows ``R`` in ``z`` and the boolean mask of rows to add.
    """
    picks = []
    for R, add in pairs:
        rows = np.flatnonzero(add)
        if rows.size:
            sub = R[rows]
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


def _empty_rows(nz: int):
    return sp.csr_array((0, nz)), np.zeros(0)


def components_closed_form(M, res: np.ndarray, sigma: float, tau: float):
    """Closed form and null space of an equality level ``min ||M z + res||^2 + sigma ||z||^2``, by blocks.

    ``M`` (m, nz) is sparse; the connected components of its row-column graph are independent
    blocks, each factored by a dense SVD (blocks of equal shape batched). Columns no row touches
    get ``z = 0`` and stay free.

    Returns:
        ``(z, (V, rank))``: the minimiser (nz,), the sparse orthonormal basis ``V`` (nz, nz - rank) of
        the null space of ``M`` (block diagonal up to the order of columns) and its rank (eq. 7).
    """
    nz = M.shape[1]
    z = np.zeros(nz)
    if M.shape[0] == 0 or M.nnz == 0:
        return z, (sp.identity(nz, format="csr"), 0)
    empty_C, empty_d = _empty_rows(nz)
    blocks = find_blocks([Task._trusted(M, -res, empty_C, empty_d, "")])
    if blocks is None:
        groups = [(np.arange(nz)[None], M.toarray()[None], res[None])]
    else:
        groups = [(g.cols, g.levels[0][0], -g.levels[0][1]) for g in blocks.groups]
    rows_V, cols_V, vals_V = [], [], []
    rank = 0
    width = 0
    for cols, Ms, rs in groups:
        B, m_b, n_b = Ms.shape
        if m_b == 0:  # columns no row touches: z = 0, free
            rows_V.append(cols.ravel())
            cols_V.append(width + np.arange(cols.size))
            vals_V.append(np.ones(cols.size))
            width += cols.size
            continue
        U, s, Vt = np.linalg.svd(Ms, full_matrices=True)
        q = s.shape[1]
        coef = (s / (s * s + sigma)) * np.einsum("bmq,bm->bq", U[:, :, :q], rs)
        z[cols] = -np.einsum("bqz,bq->bz", Vt[:, :q, :], coef)
        ranks = np.count_nonzero(s > tau, axis=1)
        rank += int(ranks.sum())
        for j in range(B):
            basis = Vt[j, ranks[j] :, :].T  # (n_b, n_b - r_j)
            f = basis.shape[1]
            if f == 0:
                continue
            rows_V.append(np.repeat(cols[j], f))
            cols_V.append(width + np.tile(np.arange(f), n_b))
            vals_V.append(basis.ravel())
            width += f
    V = (
        sp.csr_array((np.concatenate(vals_V), (np.concatenate(rows_V), np.concatenate(cols_V))), shape=(nz, width))
        if rows_V
        else sp.csr_array((nz, 0))
    )
    return z, (V, rank)


SPARSE_QP_MIN_COLUMNS = 48
"""Components of a round with at least this many coordinates go to PIQP's sparse solver, smaller ones to quadprog."""

SPARSE_QP_EPS = 1e-9
"""Absolute tolerance of PIQP on a large component (enough to name its active rows; see :func:`_piqp_polished`)."""


def solve_components(i, M, res, CN, gap, HN, held_gap, opts, memo=None, ids=None):
    """The level QP (8) in the free coordinates ``z``, solved by its independent components.

    ``min 1/2 ||M z + res||^2 + sigma/2 ||z||^2 + 1/2 ||mu||^2`` s.t. ``CN z - mu <= gap``,
    ``mu >= 0``, ``HN z <= held_gap``. Coordinates that no row couples are separate QPs. Each
    is eqs. (9)-(12) by :func:`hompc.qp.level_qp_arrays`: a small component (dense, components
    of equal shape stacked) by quadprog; a large one (``SPARSE_QP_MIN_COLUMNS`` coordinates or
    more: robots in contact, a jam) sparse, by PIQP's sparse interior point, whose active rows
    quadprog then solves exactly (``_piqp_polished``). If the solvers refuse, the full QP
    of that component goes through the backend with the retry ladder (:func:`full`).

    ``memo`` (a dict) keeps each component's answer under its columns and the row ids ``ids =
    (own row ids, held row ids)``: a component met again with the same rows keeps its answer.

    Returns ``(z, the names of the solvers that answered)``.
    """
    nz = M.shape[1]
    z = np.zeros(nz)
    used = set()
    labels = _labels([M, CN, HN], nz)
    sizes = np.bincount(labels)
    big = np.flatnonzero(sizes >= SPARSE_QP_MIN_COLUMNS)
    if big.size:
        is_big = np.isin(labels, big)
        for c in big:
            cols = np.flatnonzero(labels == c)
            _solve_big(i, M, res, CN, gap, HN, held_gap, opts, cols, z, used, memo, ids)
        small_cols = np.flatnonzero(~is_big)
        if not small_cols.size:
            return z, used
        sub = [_rows_on(X, small_cols) for X in (M, CN, HN)]
        (Ms, rm), (Cs_, rc), (Hs_, rh) = sub
        res_s, gap_s, hg_s = res[rm], gap[rc], held_gap[rh]
        ids_s = None if ids is None else (ids[0][rc], ids[1][rh])
        zs = np.zeros(small_cols.size)
        _solve_small(i, Ms, res_s, Cs_, gap_s, Hs_, hg_s, opts, zs, used, memo, ids_s, small_cols)
        z[small_cols] = zs
        return z, used
    _solve_small(i, M, res, CN, gap, HN, held_gap, opts, z, used, memo, ids, np.arange(nz))
    return z, used


def _rows_on(X, cols: np.ndarray):
    """The rows of ``X`` whose entries all lie in ``cols``, restricted to those columns: ``(X_sub, row ids)``."""
    X = sp.csr_array(X)
    inside = np.zeros(X.shape[1], dtype=bool)
    inside[cols] = True
    counts = np.diff(X.indptr)
    bad = np.bincount(np.repeat(np.arange(X.shape[0]), counts), weights=~inside[X.indices], minlength=X.shape[0])
    rows = np.flatnonzero((bad == 0) & (counts > 0))
    return X[rows][:, cols], rows


def _solve_big(i, M, res, CN, gap, HN, held_gap, opts, cols, z, used, memo, ids) -> None:
    """One large component: its rows, eqs. (9)-(12) sparse, PIQP (or the full QP if PIQP fails)."""
    (Mc, rm), (Cc, rc), (Hc, rh) = (_rows_on(X, cols) for X in (M, CN, HN))
    key = None
    if memo is not None and ids is not None:
        key = (cols.tobytes(), ids[0][rc].tobytes(), ids[1][rh].tobytes())
        if key in memo:
            z[cols] = memo[key]
            return
    Q, p, G, rhs = level_qp_arrays(Mc, res[rm], Cc, gap[rc], Hc, held_gap[rh], opts.sigma)
    nb = cols.size
    xi, solver = _piqp_polished(Q, p, G, rhs), "piqp (sparse) + quadprog"
    if xi is not None:
        zc = xi[:nb]
    else:
        keep = np.ones(rh.size, bool)
        zc, _tol, solver = full(
            i,
            Mc.toarray(),
            -res[rm],
            Cc.toarray(),
            gap[rc],
            np.zeros(nb),
            np.eye(nb),
            Hc.toarray(),
            held_gap[rh],
            keep,
            opts,
        )
    z[cols] = zc
    used.add(solver)
    if key is not None:
        memo[key] = zc


def _piqp_polished(Q, p, G, rhs) -> np.ndarray | None:
    """The exact optimum of a large component: PIQP finds the active rows, quadprog solves with them.

    An interior point stops at a tolerance, and the regulariser ``sigma`` of eq. (9) makes the
    optimum sensitive to it (a dual residual ``eps`` moves ``z`` by about ``eps / sigma``). So
    PIQP's answer only names the rows that are active (or nearly); quadprog then solves the QP
    with those rows exactly, and rows its answer violates join, as in constraint generation:
    an answer that satisfies every row is the optimum of the whole QP. ``None`` if either fails.
    """
    xi = _piqp_sparse(Q, p, G, rhs)
    if xi is None:
        return None
    if G.shape[0] == 0:
        return xi
    G = sp.csr_array(G)
    return _polish(Q.toarray(), p, G, rhs, rhs - G @ xi <= 1e-6 * np.maximum(1.0, np.abs(rhs)))


def _polish(Q: np.ndarray, p, G, rhs, active: np.ndarray, rounds: int = 20) -> np.ndarray | None:
    """quadprog with the rows ``active`` of ``G xi <= rhs``, violated rows added until none is (or ``None``)."""
    scale = np.maximum(1.0, np.abs(rhs))
    active = active.copy()
    for _ in range(rounds):
        rows = np.flatnonzero(active)
        exact = _quadprog(Q, p, G[rows].toarray(), rhs[rows])
        if exact is None or not np.isfinite(exact).all():
            return None
        over = ~active & (G @ exact > rhs + 1e-12 * scale)
        if not over.any():
            return exact
        active |= over
    return None


def _piqp_sparse(Q, p, G, rhs) -> np.ndarray | None:
    """PIQP sparse on ``min 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= rhs``; ``None`` unless solved and feasible."""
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
    return xi


def _solve_small(i, M, res, CN, gap, HN, held_gap, opts, z, used, memo, ids, col_ids) -> None:
    """Small components: gathered dense and stacked by shape (:func:`hompc.blocks.find_blocks`), quadprog each."""
    nz = M.shape[1]
    tasks = [
        Task._trusted(sp.csr_array(M), -res, sp.csr_array(CN), gap, "level"),
        Task._trusted(sp.csr_array((0, nz)), np.zeros(0), sp.csr_array(HN), held_gap, "held"),
    ]
    blocks = find_blocks(tasks)
    if blocks is None:
        dense = [(t.A.toarray()[None], t.b[None], t.C.toarray()[None], t.d[None]) for t in tasks]
        groups = [(np.arange(nz)[None], dense, None)]
    else:
        groups = [(g.cols, g.levels, g.rows) for g in blocks.groups]
    for cols, (own, held), rows in groups:
        As, bs, Cs, ds = own
        Hs, hs = held[2], held[3]
        B, nb = cols.shape
        k = Cs.shape[1]
        if As.shape[1] == 0 and k == 0 and Hs.shape[1] == 0:
            continue  # no row touches these columns: z = 0 is their optimum
        keys = [None] * B
        if memo is not None and ids is not None:
            own_ids, held_ids = ids
            if rows is None:
                rows = [None, np.arange(own_ids.size)[None], None, np.arange(held_ids.size)[None]]
            keys = [
                (col_ids[cols[j]].tobytes(), own_ids[rows[1][j]].tobytes(), held_ids[rows[3][j]].tobytes())
                for j in range(B)
            ]
        todo = [j for j in range(B) if keys[j] is None or keys[j] not in memo]
        for j in range(B):
            if j not in todo:
                z[cols[j]] = memo[keys[j]]
        if not todo:
            continue
        Q, p, G, rhs = level_qp_arrays(As, -bs, Cs, ds, Hs, hs, opts.sigma)
        Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
        for j in todo:
            xi = _quadprog(Q[j], p[j], G[j], rhs[j]) if type(opts.be) is QuadprogBackend else None
            if xi is not None and np.isfinite(xi).all():
                zj, solver = xi[:nb], "quadprog"
            else:
                keep = np.ones(hs.shape[1], bool)
                zj, _tol, solver = full(
                    i, As[j], bs[j], Cs[j], ds[j], np.zeros(nb), np.eye(nb), Hs[j], hs[j], keep, opts
                )
            z[cols[j]] = zj
            used.add(solver)
            if keys[j] is not None:
                memo[keys[j]] = zj
