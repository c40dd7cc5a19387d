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
:func:`hompc.hqp.components.solve_sparse_level` does 1 and 2 for one large sparse block
(:mod:`hompc.hqp.sparse`): the closed form and every round of constraint generation by the
independent components of the rows in play.
Eqs. (9)-(12) themselves are assembled in one place, :func:`hompc.qp.level_qp_arrays`, for the
backends, for the direct dense calls and for the stacked blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends.quadprog_backend import QuadprogBackend, dense_qp
from hompc.errors import SolverError
from hompc.hqp import nullspace as ns
from hompc.hqp.held import hold_scale
from hompc.qp import LevelProblem, level_qp_arrays, mv

__all__ = [
    "LevelAnswer",
    "RELAXED_ROUNDS",
    "equality_level_qp",
    "full",
    "relaxed",
    "solve_block_level",
    "solve_stack_level",
]

RELAXED_ROUNDS = 4
"""Rounds of :func:`relaxed` on a working set before it solves the level with every row."""


@dataclass(slots=True)
class LevelAnswer:
    """The partial solution of one block's level and what was learnt on the way.

    Attributes:
        z: (nz,) ``x_p`` of eq. (8) in the coordinates of ``N_{p-1}``.
        tol: the hold margin the answer was computed with (relative, see :mod:`hompc.hqp.held`).
        solver: who answered (``"closed form"``, ``"daqp"``, ``"quadprog"``, a backend's name).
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

    Step 1 batched for a level of equalities (the factors stay in ``s.factors``), then the dense
    solvers (DAQP, quadprog behind it) on eqs. (9)-(12) assembled for the whole stack at once, then
    the full QP with its retry ladder for the blocks they refused or when another backend is chosen. Blocks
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
        todo = _dense_stack(s, todo, z, solvers)
    for j in todo:
        z[j], tol[j], solvers[j] = full(
            s.i, A[j], b[j], s.C[j], s.d[j], x[j], N[j], s.held_C[j], s.held_bound[j], s.keep[j], opts
        )
    return z, tol, solvers


def _dense_stack(s, todo, z, solvers) -> np.ndarray:
    """The dense solvers (:func:`hompc.backends.quadprog_backend.dense_qp`) on the level QPs (8) of the
    blocks ``todo``, eqs. (9)-(12) assembled for all at once.

    The held rows of each block are those ``s.keep`` kept. Writes ``z``; returns the blocks
    the solvers rejected (the full QP retries them with a wider hold margin, or reports).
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
    )  # dense_qp makes each block's Q symmetric
    rows = np.ones(G.shape[:2], dtype=bool)
    rows[:, 2 * k :] = s.keep[todo]
    failed = []
    for a, j in enumerate(todo):
        xi, solver = _dense_qp(Q[a], p[a], G[a][rows[a]], rhs[a][rows[a]])
        if xi is None:
            failed.append(j)
            continue
        z[j] = xi[:nz]
        solvers[j] = solver
    return np.asarray(failed, dtype=np.int64)


def equality_level_qp(AN, res, WN, lim, Wx, sigma: float) -> tuple[np.ndarray | None, str]:
    """The QP (8) of a level of equalities, eqs. (9)-(12) with no slack block, by the dense solvers.

    ``min 1/2 ||AN z + res||^2 + sigma/2 ||z||^2`` s.t. ``W (x_bar + N z) <= lim``, with
    ``WN = W N`` and ``Wx = W x_bar``. Returns ``(z, solver)``, ``(None, "")`` when they refuse.
    """
    Q, p, C_hat, d_hat = level_qp_arrays(AN, res, np.zeros((0, AN.shape[1])), np.zeros(0), WN, lim - Wx, sigma)
    return _dense_qp(Q, p, C_hat, d_hat)


def _dense_qp(Q, p, C_hat, d_hat) -> tuple[np.ndarray | None, str]:
    """``min 1/2 xi^T Q xi + p^T xi`` s.t. ``C_hat xi <= d_hat`` by
    :func:`hompc.backends.quadprog_backend.dense_qp`: ``(xi, solver)``, ``(None, "")`` if it refuses."""
    try:
        return dense_qp(Q, p, C_hat, d_hat)
    except QPFailure:
        return None, ""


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
    closed form: with the default (quadprog) backend the rounds then call the dense solvers on
    eqs. (9)-(12) directly (no slack block, :func:`equality_level_qp`).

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
            tol_used = opts.hold_tolerance
            lim = held_bound[work_h] + tol_used * scale[work_h]
            z, solver = equality_level_qp(*eq_only, held_N[work_h], lim, held_x[work_h], opts.sigma)
            if z is None:
                break  # the dense solvers refused: the full QP decides, with its retry ladder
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
