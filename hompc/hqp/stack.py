"""The steps of the cascade on a stack of equal blocks: arrays of shape ``(blocks, rows, columns)``.

Independent blocks with the same shape (:mod:`hompc.blocks`; e.g. one per robot when no task
couples robots, as in Fig. 7's coverage fleets) go through the cascade together:
:class:`BlockStack` implements the same named steps as :class:`hompc.hqp.block.OneBlock` with
one batched numpy call per step for all blocks, and a QP call per block only where a level
needs one. When the blocks' ranks differ at some level, their null spaces have different
widths: the stack splits into one stack per rank and each goes on through the cascade alone.

Why two implementations of the steps and not one (measured, quadprog, ``OPENBLAS_NUM_THREADS=1``,
2-core VM, medians per hierarchy, at commit 2c82798 where both paths existed as they are here):
the V-B2 hierarchies (one block of 5 robots) through the stacked steps with one block took
1.39 ms against 0.56 ms through the 2-D steps (2.5x); Fig. 7's coverage hierarchies
(200 omnidirectional robots, n_c = 4, 200 equal blocks) through the 2-D steps block by block
took 52.8 ms against 11.2 ms stacked (4.7x). Either single path would cost far more than the
10 % the project allows, so both stay, behind one cascade.
"""

from __future__ import annotations

import time

import numpy as np

from hompc.hqp import level_qp
from hompc.hqp.held import hold_scale, priority_lost, satisfied_below
from hompc.qp import mv


def _norms(x: np.ndarray, axis: int) -> np.ndarray:
    """``np.linalg.norm(x, axis=axis)`` of a real array, the same operations without its dispatch."""
    return np.sqrt(np.add.reduce(x * x, axis=axis))


class _Allowances:
    """The drift allowances of a stack's blocks, ``row_allow`` (B, h) and ``eq_allow`` (B, levels).

    Diagnostics (the reports' drift bounds): the steps that change them are recorded as the
    cascade runs and applied when first needed (:meth:`arrays`), with the same operations in
    the same order. A stack split off another (:meth:`BlockStack.restrict_null_space`) starts
    from its parent's allowances at the split, rows ``sub``.
    """

    def __init__(self, B: int, n_levels: int, parent: tuple[_Allowances, np.ndarray] | None = None) -> None:
        self.B, self.n_levels, self.parent = B, n_levels, parent
        self.ops: list[tuple] = []
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(row_allow, eq_allow)`` after every recorded step."""
        if self._arrays is None:
            if self.parent is None:
                row_allow, eq_allow = np.zeros((self.B, 0)), np.zeros((self.B, self.n_levels))
            else:
                allow, sub = self.parent
                rows, eqs = allow.arrays()
                row_allow, eq_allow = rows[sub], eqs[sub]
            for op in self.ops:
                if op[0] == "grow":
                    row_allow = np.concatenate([row_allow, np.zeros((self.B, op[1]))], axis=1)
                    continue
                _, dx, eq_held, h, keep, row_norm, counted, allowed, tau, drop_tolerance = op
                step = _norms(dx, 1)
                for j in eq_held:
                    eq_allow[:, j] += tau * step
                if h:
                    dropped = np.where(keep, 0.0, drop_tolerance * row_norm * step[:, None])
                    row_allow = row_allow + dropped
                    row_allow = row_allow + np.where(counted, allowed, 0.0)
            self._arrays = (row_allow, eq_allow)
            self.ops = []
        return self._arrays


class BlockStack:
    """Eqs. (4)-(13) on the blocks ``members`` of ``group`` (a ``hompc.blocks.BlockGroup``).

    State between levels, one row per block: ``x`` (B, nb), ``N`` (B, nb, nz), the held rows
    ``held_C`` (B, h, nb) with bounds ``held_bound`` (B, h), and the drift allowances
    (``_Allowances``, computed when the reports are read) accumulated step by step.
    """

    def __init__(self, group, members, opts, out, state=None) -> None:
        self.group, self.members, self.opts, self.out = group, members, opts, out
        self.n_levels = len(group.levels)
        self.cols = group.cols[members]
        self.whole = members.size == group.size  # every member: the stacked arrays as they are
        B, nb = self.cols.shape
        if state is None:  # the start: x = 0, N = I, nothing held
            state = (
                np.zeros((B, nb)),
                np.broadcast_to(np.eye(nb), (B, nb, nb)),
                np.zeros((B, 0, nb)),
                np.zeros((B, 0)),
                _Allowances(B, self.n_levels),
                [],
                [],
                np.zeros((B, 0)),
            )
        self.x, self.N, self.held_C, self.held_bound, self.allow, eq_held, held_of, self.held_norm = state
        self.Hx_new = None  # held_C x at the new x, when check_held computed it
        self.eq_held, self.held_of = list(eq_held), list(held_of)  # (level, first row, end) of each held level

    def skip_empty(self, p: int) -> int:
        """A stack takes every level (its blocks have rows of the same shape in each): ``p``."""
        return p

    def begin(self, i: int) -> None:
        """Level ``i``: the blocks' rows of it."""
        self.i = i
        self.t0 = time.perf_counter()
        lev = self.group.levels[i]
        self.A, self.b, self.C, self.d = lev if self.whole else (a[self.members] for a in lev)
        self.m, self.k = self.A.shape[1], self.C.shape[1]
        self.nz, self.h = self.N.shape[2], self.held_C.shape[1]
        B = self.members.size
        self.factors = None
        self.tol = np.zeros(B)
        self.keep = np.ones((B, self.h), dtype=bool)
        self.solvers = [""] * B

    def needs_qp(self) -> bool:
        """Which blocks the level can move (``self.needs``, (B,)); whether any can.

        See :meth:`hompc.hqp.block.OneBlock.needs_qp`.
        """
        B = self.members.size
        if self.m:
            needs = np.ones(B, dtype=bool)
        elif self.k:
            needs = np.any(mv(self.C, self.x) > satisfied_below(self.d, self.opts.violation_tolerance), axis=1)
        else:
            needs = np.zeros(B, dtype=bool)
        if self.nz == 0:
            needs[:] = False
        self.needs = needs
        return bool(needs.any())

    def solve_level_qp(self) -> np.ndarray:
        """Eq. (8) for every block that needs it: the drop test, then :func:`hompc.hqp.level_qp.solve_stack_level`."""
        if self.h:
            self.row_norm = self.held_norm  # ||c|| of every held row, kept as rows are held (the same values)
            limit = self.opts.drop_tolerance * np.maximum(self.row_norm, 1e-300)
            self.keep = _norms(np.matmul(self.held_C, self.N), 2) > limit
        z, self.tol, self.solvers = level_qp.solve_stack_level(self)
        return z

    def check_held(self, z: np.ndarray) -> None:
        """Strict priority: no block's answer raises a kept held row beyond its hold margin."""
        self.dx = mv(self.N, z)
        self.x_new = self.x + self.dx
        if not self.h:
            return
        self.Hx_new = mv(self.held_C, self.x_new)
        excess = self.Hx_new - self.held_bound
        self.allowed = (self.tol[:, None] + 1e-7) * hold_scale(self.held_bound)
        self.counted = self.keep & self.needs[:, None]
        bad = self.counted & (excess > self.allowed)
        if bad.any():
            j, row = np.argwhere(bad)[0]
            priority_lost(self.i, int(row), excess[j, row], self.allowed[j, row], self.held_of, self.cols[j], self.opts)

    def update_solution(self, z: np.ndarray) -> None:
        """Eq. (4) for every block; what the step may cost the higher levels is recorded (the drift bounds)."""
        opts, h = self.opts, self.h
        self.allow.ops.append(
            (
                "step",
                self.dx,
                tuple(self.eq_held),
                h,
                self.keep,
                self.row_norm if h else None,
                self.counted if h else None,
                self.allowed if h else None,
                opts.tau,
                opts.drop_tolerance,
            )
        )
        self.x = self.x_new

    def hold(self) -> None:
        """Eq. (13): re-read the held bounds from the actual ``x``, then hold this level's rows at ``max(d, C x)``."""
        if self.h:
            # held_C x: from check_held when x moved at this level (x is that x_new), else now
            Hx = self.Hx_new if self.Hx_new is not None else mv(self.held_C, self.x)
            self.held_bound = np.maximum(self.held_bound, Hx)
        self.Hx_new = None
        if self.k:
            h, k = self.h, self.k
            self.held_C = np.concatenate([self.held_C, self.C], axis=1)
            self.held_norm = np.concatenate([self.held_norm, _norms(self.C, 2)], axis=1)
            self.held_bound = np.concatenate([self.held_bound, np.maximum(self.d, mv(self.C, self.x))], axis=1)
            self.held_of.append((self.i, h, h + k))
            self.allow.ops.append(("grow", k))

    def restrict_null_space(self) -> list:
        """Eqs. (5)-(7) for every block; blocks whose ranks differ go on as one stack per rank.

        Returns the stacks to continue with, or ``[]`` when this one goes on as it is.
        """
        B = self.members.size
        self.rank = np.zeros(B, dtype=np.int64)
        self.parts = []
        if not (self.m and self.nz > 0):
            self.width = B * self.N.shape[2]
            return []
        f = self.factors
        if f is None:
            f = np.linalg.svd(np.matmul(self.A, self.N), full_matrices=True)
        rank = self.rank = np.count_nonzero(f[1] > self.opts.tau, axis=1)
        self.eq_held.append(self.i)
        if np.all(rank == rank[0]):
            self.N = np.matmul(self.N, np.swapaxes(f[2][:, rank[0] :, :], 1, 2))
            self.width = B * self.N.shape[2]
            return []
        self.width = 0
        for r in np.unique(rank):
            sub = np.flatnonzero(rank == r)
            Ns = np.matmul(self.N[sub], np.swapaxes(f[2][sub][:, r:, :], 1, 2))
            self.width += sub.size * Ns.shape[2]
            state = (
                self.x[sub],
                Ns,
                self.held_C[sub],
                self.held_bound[sub],
                _Allowances(sub.size, self.n_levels, (self.allow, sub)),
                self.eq_held,
                self.held_of,
                self.held_norm[sub],
            )
            self.parts.append(BlockStack(self.group, self.members[sub], self.opts, self.out, state))
        return self.parts

    def record(self) -> None:
        """The level's results, summed over the blocks, in the global columns of the record."""
        out, i = self.out, self.i
        out.x_global[i][self.cols] = self.x
        out.rank[i] += self.rank.sum()
        out.stack_counts.append((i, self.needs, self.keep, self.h))  # held and dropped rows, counted by settle
        out.tol[i] = max(out.tol[i], float(self.tol.max(initial=0.0)))
        out.solver(i, self.solvers)
        out.nullspace_dim[i] += self.width
        out.time[i] += time.perf_counter() - self.t0

    def finish(self) -> None:
        """The cascade reached the last level: the counts and drift bounds wait for the reports (:meth:`settle`)."""
        self.out.pending_stacks.append(self.settle)

    def settle(self) -> None:
        """The drift bounds of these blocks, combined over blocks as an l2 norm (the level's residual is one).

        Run when the reports are first read, stacks in the order they finished and before the
        single blocks' :meth:`hompc.hqp.block.OneBlock.settle` (the order the bounds add up in).
        """
        out = self.out
        row_allow, eq_allow = self.allow.arrays()
        B = self.members.size
        bound = np.zeros((B, self.n_levels))
        for lvl, lo, hi in self.held_of:
            bound[:, lvl] += _norms(row_allow[:, lo:hi], 1)
        for j in self.eq_held:
            bound[:, j] += eq_allow[:, j]
        out.bound_sq += np.sum(bound * bound, axis=0)


__all__ = ["BlockStack"]
