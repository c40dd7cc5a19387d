"""The steps of the cascade on one block: plain 2-D arrays.

:class:`OneBlock` holds the state of eqs. (4)-(13) for one block of variables (the whole
``x``, or one independent block, :mod:`hompc.blocks`) and implements each step the cascade
(:func:`hompc.hqp.cascade.cascade`) names. It is written for small problems, where what
counts is the number of array operations per level:

* the inequality rows of all levels are stacked once (``C_all``); the rows held at level
  ``p`` are its first ``off[p]`` rows, since eq. (13) holds levels in order;
* ``C x`` of those rows is computed once per new ``x`` and kept (``Cx_all``); every product's
  shape depends only on the levels solved so far, so a hierarchy and its prefix compute the
  prefix bit for bit alike;
* ``C N`` for the drop test and the QPs follows the null-space chain
  (:class:`hompc.hqp.held.HeldProducts`);
* the held and dropped counts and the drift bounds are diagnostics: each step records what it
  needs and :meth:`OneBlock.settle` computes them when the reports are first read.
"""

from __future__ import annotations

import math
import time
from itertools import accumulate

import numpy as np

from hompc.hqp import level_qp
from hompc.hqp import nullspace as ns
from hompc.hqp.held import HeldProducts, drop_test, hold_scale, priority_lost, row_norms, satisfied_below
from hompc.hqp.level_qp import LevelAnswer


def _without_rows(levels) -> list[bool]:
    """Per level ``(A, b, C, d)``: whether it has neither equality nor inequality rows (``skip_empty``)."""
    return [lev[0].shape[0] == 0 and lev[2].shape[0] == 0 for lev in levels]


class OneBlock:
    """Eqs. (4)-(13) on one block; ``cols`` are its global columns (``None``: the whole ``x``).

    State between levels: ``x`` (eq. 4), ``N`` (eq. 5; ``None`` while it is the identity),
    the stacked inequality rows ``C_all`` with their held bounds ``bound_all`` (eq. 13).
    """

    def __init__(self, levels, cols, opts, out) -> None:
        self.levels, self.cols, self.opts, self.out = levels, cols, opts, out
        self.n_levels = len(levels)
        self.nb = levels[0][0].shape[1]
        self.x = np.zeros(self.nb)
        self.N = None  # identity until the first equality level
        self.off = list(accumulate((lev[2].shape[0] for lev in levels), initial=0))
        self.empty = _without_rows(levels)
        total = self.off[-1]
        self.C_all = np.vstack([lev[2] for lev in levels]) if total else np.zeros((0, self.nb))
        self.drops: list = []  # row norms and drop limits, computed when first needed
        self.prods = HeldProducts(self.C_all)
        self.Cx_all = np.zeros(total)  # C x at the current x for the first `valid` rows
        self.valid = total  # x = 0: every C x is zero
        self.bound_all = np.zeros(total)  # held bounds of the rows held so far
        self.held_of: list[tuple[int, int, int]] = []  # (level, first row, end) of each held level
        self.eq_held: list[int] = []  # levels whose equalities N keeps
        self.steps: list[tuple] = []  # what each step may cost the higher levels (for settle)

    def skip_empty(self, p: int) -> int:
        """The first level from ``p`` on with rows in this block; the levels before it are recorded.

        A level with neither equality nor inequality rows here solves nothing (``x_p = 0``),
        holds nothing and keeps ``N``: its record is the current ``x`` and null-space dimension,
        as the full steps would write it. The time spent is shared among those levels.
        """
        q, L, empty = p, self.n_levels, self.empty
        if q >= L or not empty[q]:  # the common case: level p has rows here
            return q
        while q < L and empty[q]:
            q += 1
        t0 = time.perf_counter()
        out = self.out
        if self.cols is None:
            out.x_global[p:q] = self.x
        else:
            out.x_global[p:q, self.cols] = self.x
        dim = self.nb if self.N is None else self.N.shape[1]
        share = (time.perf_counter() - t0) / (q - p)
        for i in range(p, q):
            out.nullspace_dim[i] += dim
            out.time[i] += share
        return q

    def begin(self, i: int) -> None:
        """Level ``i``: its rows, and ``C x`` of every row in play at the current ``x``."""
        self.i = i
        self.t0 = time.perf_counter()
        self.A, self.b, self.C, self.d = self.levels[i]
        self.m, self.k, self.h = self.A.shape[0], self.C.shape[0], self.off[i]
        self.nz = self.nb if self.N is None else self.N.shape[1]
        self.factors = None  # factors of A_p N_{p-1} the level QP computed, for eqs. (5)-(7)
        self.answer = None  # the level QP's answer, once x moved by it
        end = self.h + self.k
        if self.valid < end:
            self.Cx_all[self.valid : end] = self.C_all[self.valid : end] @ self.x
            self.valid = end

    def needs_qp(self) -> bool:
        """Whether the level can move ``x``: it has equalities, or inequalities ``x_bar`` violates.

        Otherwise ``x_p = 0, mu_p = 0`` is its unique optimum (the cost
        ``sigma/2 ||x_p||^2 + 1/2 ||mu_p||^2`` is zero there), and no QP is solved. A
        violation within ``violation_tolerance`` (see :func:`hompc.solve_hierarchical`)
        does not count.
        """
        h, k = self.h, self.k
        if self.nz == 0 or (self.m == 0 and k == 0):
            return False
        if self.m > 0:
            return True
        return bool((self.Cx_all[h : h + k] > satisfied_below(self.d, self.opts.violation_tolerance)).any())

    solve_level_qp = level_qp.solve_block_level
    """Eq. (8): :func:`hompc.hqp.level_qp.solve_block_level` (returns a :class:`~hompc.hqp.level_qp.LevelAnswer`)."""

    def drop_test(self) -> np.ndarray:
        """(h,) the held rows that still touch a free variable (:func:`hompc.hqp.held.drop_test`)."""
        return drop_test(self.C_all, self.h, self.N, self.drops, self.opts.drop_tolerance, self.prods)

    def check_held(self, a: LevelAnswer) -> None:
        """Strict priority: the answer may raise a kept held row by its hold margin at most."""
        if self._answer_at(a):
            self._check_rows(a)

    def _answer_at(self, a: LevelAnswer) -> bool:
        """Complete ``a`` (``dx``, ``C x`` at the new ``x``, the hold scale); whether held rows need a check."""
        h = self.h
        if a.dx is None:
            a.dx = a.z if self.N is None else self.N @ a.z
        self.x_new = self.x + a.dx
        if a.Cx_new is None:
            a.Cx_new = self.C_all[: h + self.k] @ self.x_new
        if not h:
            return False
        if a.scale is None:
            a.scale = hold_scale(self.bound_all[:h])
        return not a.checked

    def _check_rows(self, a: LevelAnswer) -> None:
        """Raise if a kept held row rose beyond its margin (the QP's drop test set ``a.keep``)."""
        h = self.h
        if a.keep.any():
            allowed = np.where(a.keep, (a.tol + 1e-7) * a.scale, 0.0)
            excess = a.Cx_new[:h] - self.bound_all[:h]
            worst = int(np.argmax(np.where(a.keep, excess - allowed, -np.inf)))
            if excess[worst] > allowed[worst]:
                priority_lost(self.i, worst, excess[worst], allowed[worst], self.held_of, self.cols, self.opts)

    def update_solution(self, a: LevelAnswer) -> None:
        """Eq. (4): ``x_bar_p = x_bar_{p-1} + N_{p-1} x_p``; what the step may cost, for :meth:`settle`."""
        self.answer = a
        h, end = self.h, self.h + self.k
        step = math.sqrt(float(a.dx @ a.dx))
        self.steps.append((self.i, h, a.keep, self.N, a.scale, a.tol, step, len(self.eq_held)))
        self.x = self.x_new
        self.Cx_all[:end] = a.Cx_new
        self.valid = end

    def hold(self) -> None:
        """Eq. (13): re-read the held bounds from the actual ``x``, then hold this level's rows at ``max(d, C x)``.

        (The bounds can only rise where ``x`` moved: they are ``max(bound, C x)`` already.)
        """
        h, k = self.h, self.k
        if h and self.answer is not None:
            np.maximum(self.bound_all[:h], self.Cx_all[:h], out=self.bound_all[:h])
        if k:
            self.bound_all[h : h + k] = np.maximum(self.d, self.Cx_all[h : h + k])
            self.held_of.append((self.i, h, h + k))

    def restrict_null_space(self) -> None:
        """Eqs. (5)-(7): ``N_p = N_{p-1} Null(A_p N_{p-1})``, from the level QP's factors when it left them."""
        self.rank = 0
        if not (self.m and self.nz > 0):
            return
        kind, f = self.factors if self.factors is not None else ("svd", None)
        if kind == "blocks":
            self.N, self.rank = f
        else:
            if kind == "qr":
                self.rank, V = f.rank, f.null_basis()
            else:
                if f is None:
                    f = ns.svd(self.A if self.N is None else self.A @ self.N)
                self.rank, V = ns.svd_null_basis(f, self.opts.tau)
            self.N = V if self.N is None else self.N @ V
            self.prods.moved(V, self.N)
        self.eq_held.append(self.i)

    def record(self) -> None:
        """The level's results in the global columns of the record."""
        out, i, a = self.out, self.i, self.answer
        if self.cols is None:
            out.x_global[i] = self.x
        else:
            out.x_global[i][self.cols] = self.x
        out.rank[i] += self.rank
        out.nullspace_dim[i] += self.nb if self.N is None else self.N.shape[1]
        out.tol[i] = max(out.tol[i], a.tol if a is not None else 0.0)
        if a is not None:
            out.solver(i, (a.solver,))
        out.time[i] += time.perf_counter() - self.t0

    def finish(self) -> list:
        """The cascade reached the last level: leave the diagnostics for when the reports are read."""
        self.out.pending.append(self.settle)
        return []

    def settle(self) -> None:
        """Held and dropped rows per level and the drift bounds of this block.

        Computed when the reports are first read, from what each step recorded: a step
        ``dx`` after an equality level may cost it ``tau ||dx||``; a held row, the margin it
        was held with (``(tol + 1e-7) max(1, |bound|)``), or ``drop_tolerance ||c|| ||dx||``
        while dropped. The drop test is the solver's own (same arrays), so the counts are
        those of the QPs that ran. Blocks combine the bounds as an l2 norm.
        """
        opts, out, C_all = self.opts, self.out, self.C_all
        row_allow = np.zeros(C_all.shape[0])
        eq_allow = np.zeros(self.n_levels)
        for i, h, keep, N, scale, tol_used, step, n_eq in self.steps:
            for j in self.eq_held[:n_eq]:
                eq_allow[j] += opts.tau * step
            if not h:
                continue
            keep = self._held_kept(h, N, keep)
            n_held = int(np.count_nonzero(keep))
            if n_held < h:
                norm = self._held_norms(h)
                row_allow[:h][~keep] += opts.drop_tolerance * norm[~keep] * step
            if n_held:
                row_allow[:h] += np.where(keep, (tol_used + 1e-7) * scale, 0.0)
            out.held[i] += n_held
            out.dropped[i] += h - n_held
        bound = eq_allow
        for lvl, lo, hi in self.held_of:
            seg = row_allow[lo:hi]
            bound[lvl] += math.sqrt(float(seg @ seg))
        out.bound_sq += bound * bound

    def _held_kept(self, h: int, N, keep):
        """For :meth:`settle`: the first ``h`` held rows the step's QP kept (its drop test, rerun if it did not run)."""
        return keep if keep is not None else drop_test(self.C_all, h, N, self.drops, self.opts.drop_tolerance)

    def _held_norms(self, h: int) -> np.ndarray:
        """For :meth:`settle`: ``||c||`` of the first ``h`` held rows."""
        return row_norms(self.C_all, self.drops, self.opts.drop_tolerance)[0][:h]


__all__ = ["OneBlock"]
