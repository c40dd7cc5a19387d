"""Input limits, eq. (17), and input-rate limits, eq. (18)."""

from __future__ import annotations

import numpy as np

from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, scatter, selected_groups

__all__ = ["InputLimits", "InputRateLimits"]


def _inequality(n: int, cols: np.ndarray, coef: np.ndarray, bound: np.ndarray):
    """Rows ``sum coef * x[cols] <= bound`` for entries with a finite bound.

    ``cols`` and ``coef`` have shape (r, w) (w entries per row), ``bound`` (r,).
    """
    keep = np.isfinite(bound)
    cols, coef, bound = cols[keep], coef[keep], bound[keep]
    rows = np.broadcast_to(np.arange(bound.size)[:, None], cols.shape)
    return scatter(bound.size, n, rows, cols, coef), bound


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
        selected = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        Cs, ds = [], []
        for gp, slots, robots in selected_groups(point, selected):
            cols = lay.input_columns(robots)[:, steps]  # (m, q, nu)
            u_bar = gp.inputs[slots][:, steps]
            u_max = np.stack([lay.fleet[i].input_max for i in robots])[:, None, :]
            u_min = np.stack([lay.fleet[i].input_min for i in robots])[:, None, :]
            c = cols.reshape(-1, 1)
            cols2 = np.concatenate([c, c])
            coef = np.concatenate([np.ones_like(c, dtype=float), -np.ones_like(c, dtype=float)])
            bound = np.concatenate([(u_max - u_bar).ravel(), (u_bar - u_min).ravel()])
            C, d = _inequality(lay.n, cols2, coef, bound)
            Cs.append(C)
            ds.append(d)
        if not Cs:
            return self.empty(lay)
        return Task(C=np.vstack(Cs), d=np.concatenate(ds), name=self.name)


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
        selected = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        Cs, ds = [], []
        for gp, slots, robots in selected_groups(point, selected):
            m, nu = robots.size, gp.inputs.shape[2]
            cols = lay.input_columns(robots)  # (m, nc, nu)
            u_bar = gp.inputs[slots]
            last = [point.last_inputs[i] for i in robots]
            have_last = np.array([u is not None for u in last])
            u_last = np.stack([u if u is not None else np.full(nu, np.nan) for u in last])
            # previous input and its column for every step: k = 0 uses the last applied input (no column)
            prev_u = np.concatenate([u_last[:, None, :], u_bar[:, :-1]], axis=1)
            prev_cols = np.concatenate([np.full((m, 1, nu), -1), cols[:, :-1]], axis=1)
            active = np.ones((m, lay.horizon), dtype=bool)
            active[:, 0] = self.tie_first & have_last
            mask = np.zeros(lay.horizon, dtype=bool)
            mask[steps] = True
            active &= mask[None]
            du_bar = u_bar - prev_u
            du_max = np.stack([lay.fleet[i].rate_max for i in robots])[:, None, :]
            du_min = np.stack([lay.fleet[i].rate_min for i in robots])[:, None, :]
            sel = np.broadcast_to(active[:, :, None], cols.shape)
            c_now, c_prev = cols[sel], prev_cols[sel]
            upper = (du_max - du_bar)[sel]
            lower = (du_bar - du_min)[sel]
            pair_cols = np.stack([c_now, c_prev], axis=1)
            ones = np.broadcast_to(np.array([1.0, -1.0]), pair_cols.shape)
            C, d = _inequality(
                lay.n,
                np.concatenate([pair_cols, pair_cols]),
                np.concatenate([ones, -ones]),
                np.concatenate([upper, lower]),
            )
            Cs.append(C)
            ds.append(d)
        if not Cs:
            return self.empty(lay)
        return Task(C=np.vstack(Cs), d=np.concatenate(ds), name=self.name)
