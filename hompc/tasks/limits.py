"""Input limits, eq. (17), and input-rate limits, eq. (18)."""

from __future__ import annotations

import numpy as np

from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import (
    FleetTask,
    all_finite,
    cached,
    group_selection,
    scatter,
    use_sparse,
)

__all__ = ["InputLimits", "InputRateLimits"]


class InputLimits(FleetTask):
    """Actuator limits of eq. (17) as inequalities on the input deltas.

    For each selected robot ``i``, step ``k`` and input component ``c``::

        u~_{i,k,c} <= u_max_{i,c} - u_bar_{i,k,c}
       -u~_{i,k,c} <= u_bar_{i,k,c} - u_min_{i,c}

    Limits come from each robot's model (``input_min``, ``input_max``);
    infinite limits give no row. Shapes: ``C`` in R^{r x n}, ``d`` in R^r with
    ``r <= 2 nc sum_i nu_i``. No equalities. Steps are input steps ``0..nc-1``.
    """

    step_kind = "input"
    default_name = "input limits"

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        plan = cached(self.cache(lay), ("rows", use_sparse(lay.n)), lambda: self._structure(lay))
        if plan is None:
            return self.empty(lay)
        C, keep, groups = plan
        parts = []
        for g, index, u_max, u_min in groups:
            u = point.groups[g].inputs
            u_bar = (u if index is None else u[index]).ravel()
            parts += [u_max - u_bar, u_bar - u_min]
        bound = np.concatenate(parts)
        d = bound if keep is None else bound[keep]
        return _finite_rows(self.name, lay.n, C, d)

    def _structure(self, lay):
        """Rows with finite limits: constant ``C``, which bounds to keep, per type the input index and limits.

        The bound vector is ``[u_max - u_bar, u_bar - u_min]`` per type, flattened (robot, step, component).
        """
        steps = self.select_steps(lay.horizon)
        all_steps = steps.size == lay.horizon
        groups, cols, coef, finite = [], [], [], []
        for g, robots, slots in group_selection(lay, self.select_robots(lay.fleet)):
            c = lay.input_columns(robots)[:, steps].ravel()  # (m q nu,)
            shape = (robots.size, steps.size, lay.groups[g].model.n_inputs)
            u_max = np.broadcast_to(np.stack([lay.fleet[i].input_max for i in robots])[:, None, :], shape).ravel()
            u_min = np.broadcast_to(np.stack([lay.fleet[i].input_min for i in robots])[:, None, :], shape).ravel()
            if slots is None and all_steps:
                index = None
            else:
                slot_idx = np.arange(robots.size) if slots is None else slots
                index = (slot_idx[:, None], steps[None, :])
            groups.append((g, index, u_max, u_min))
            cols += [c, c]
            coef += [np.ones(c.size), -np.ones(c.size)]
            finite += [np.isfinite(u_max), np.isfinite(u_min)]
        if not groups:
            return None
        keep = np.concatenate(finite)
        r = int(np.count_nonzero(keep))
        C = scatter(r, lay.n, np.arange(r), np.concatenate(cols)[keep], np.concatenate(coef)[keep])
        return C, (None if keep.all() else keep), groups


class InputRateLimits(FleetTask):
    """Input-rate limits of eq. (18), per control step.

    For each selected robot ``i``, step ``k >= 1`` and component ``c``, with
    ``du_bar = u_bar_{i,k} - u_bar_{i,k-1}``::

        u~_{i,k} - u~_{i,k-1} <= du_max_i - du_bar
        u~_{i,k-1} - u~_{i,k} <= du_bar - du_min_i

    and, for ``k = 0`` when ``tie_first`` is set and an input has been applied
    before, the same rows against the last applied input ``u_{i,-1}``
    (``u~_{i,-1} = 0``, ``du_bar = u_bar_{i,0} - u_{i,-1}``). The authors' code
    left the first step free; ``tie_first=False`` reproduces that.

    Limits are ``rate_min``, ``rate_max`` of each robot's model, in input units
    per control step; infinite limits give no row. Shapes: ``C`` in R^{r x n},
    ``d`` in R^r, ``r <= 2 nc sum_i nu_i``. Steps are input steps ``0..nc-1``.
    """

    step_kind = "input"
    default_name = "input rate limits"

    def __init__(self, *, tie_first: bool = True, robots=None, steps=None, name: str | None = None) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        self.tie_first = bool(tie_first)

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        last = point.last_inputs
        steps = self.select_steps(lay.horizon)
        # which robots have no last input matters only for the tied first step
        missing = tuple(i for i, u in enumerate(last) if u is None) if self.tie_first and steps[0] == 0 else ()
        key = ("rows", self.tie_first, missing, use_sparse(lay.n))
        plan = cached(self.cache(lay), key, lambda: self._structure(lay, missing))
        if plan is None:
            return self.empty(lay)
        C, keep, groups = plan
        tied = self.tie_first and steps[0] == 0
        parts = []
        for g, slots, robots, sel, du_max, du_min in groups:
            gp = point.groups[g]
            u_bar = gp.inputs if slots is None else gp.inputs[slots]
            # previous input for every step: k = 0 uses the last applied input (its rows exist only
            # when the first step is tied; otherwise any finite stand-in, never selected, will do)
            u_first = _last_inputs(last, robots, u_bar.shape[2]) if tied else u_bar[:, 0]
            prev_u = np.concatenate([u_first[:, None, :], u_bar[:, :-1]], axis=1)
            du_bar = (u_bar - prev_u).reshape(-1)[sel]
            parts += [du_max - du_bar, du_bar - du_min]
        bound = np.concatenate(parts)
        d = bound if keep is None else bound[keep]
        return _finite_rows(self.name, lay.n, C, d)

    def _structure(self, lay, missing: tuple[int, ...]):
        """Rows with finite limits: constant ``C``, which bounds to keep, and per type the active entries.

        Per type the bound vector is ``[du_max - du_bar, du_bar - du_min]`` over
        the active (robot, step, component) entries, in that order.
        """
        steps = self.select_steps(lay.horizon)
        nc = lay.horizon
        mask = np.zeros(nc, dtype=bool)
        mask[steps] = True
        have_last = np.ones(lay.n_robots, dtype=bool)
        have_last[list(missing)] = False
        groups, cols, coef, finite = [], [], [], []
        for g, robots, slots in group_selection(lay, self.select_robots(lay.fleet)):
            m, nu = robots.size, lay.groups[g].model.n_inputs
            ucols = lay.input_columns(robots)  # (m, nc, nu)
            prev_cols = np.concatenate([np.full((m, 1, nu), -1), ucols[:, :-1]], axis=1)
            active = np.ones((m, nc), dtype=bool)
            active[:, 0] = self.tie_first & have_last[robots]
            active &= mask[None]
            sel = np.flatnonzero(np.broadcast_to(active[:, :, None], ucols.shape))
            du_max = np.broadcast_to(np.stack([lay.fleet[i].rate_max for i in robots])[:, None, :], ucols.shape)
            du_min = np.broadcast_to(np.stack([lay.fleet[i].rate_min for i in robots])[:, None, :], ucols.shape)
            du_max, du_min = du_max.reshape(-1)[sel], du_min.reshape(-1)[sel]
            groups.append((g, slots, robots, sel, du_max, du_min))
            pair_cols = np.stack([ucols.reshape(-1)[sel], prev_cols.reshape(-1)[sel]], axis=1)
            ones = np.broadcast_to(np.array([1.0, -1.0]), pair_cols.shape)
            cols += [pair_cols, pair_cols]
            coef += [ones, -ones]
            finite += [np.isfinite(du_max), np.isfinite(du_min)]
        if not groups:
            return None
        keep = np.concatenate(finite)
        r = int(np.count_nonzero(keep))
        rows = np.broadcast_to(np.arange(r)[:, None], (r, 2))
        C = scatter(r, lay.n, rows, np.concatenate(cols)[keep], np.concatenate(coef)[keep])
        return C, (None if keep.all() else keep), groups


def _finite_rows(name: str, n: int, C, d: np.ndarray) -> Task:
    """The rows ``C x <= d`` whose bound is finite: a non-finite nominal or last input gives no row."""
    if not all_finite(d):
        finite = np.isfinite(d)
        C, d = C[finite], d[finite]
    return Task._rows(name, n, C=C, d=d)


def _last_inputs(last: list, robots: np.ndarray, nu: int) -> np.ndarray:
    """Last applied inputs of the given robots, (m, nu); NaN rows for robots without one."""
    rows = [last[i] for i in robots]
    if any(u is None for u in rows):
        rows = [u if u is not None else np.full(nu, np.nan) for u in rows]
    return np.stack(rows)
