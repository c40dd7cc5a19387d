"""Centroid velocity reference (Section V-B2): the fleet's mean velocity follows ``v_r``."""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, Scatter, cached, constant_matrix, group_selection, rows_task

__all__ = ["CentroidVelocity"]


class CentroidVelocity(FleetTask):
    """Mean planar velocity of the selected robots equals ``v_r``, as equalities.

    The velocity of robot ``i`` is ``v_i = f_i(s_i, u_i)[position]`` (for an
    omnidirectional robot ``u`` itself, for a unicycle ``v (cos theta, sin theta)``),
    linearised along the nominal trajectory. For every input step ``k``::

        1/m sum_i (dv_i/ds s~_{i,k} + dv_i/du u~_{i,k}) = v_r - 1/m sum_i v_bar_{i,k}

    with ``s~_{i,0} = 0``. It is the velocity of the fleet centroid: one task
    on the fleet as a whole (a sum over robots), two rows per step.

    Args:
        velocity: ``v_r`` (2,) [m/s]. Mutable: ``task.velocity = ...``.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`.

    Shapes: ``A`` in R^{2q x n}, ``b`` in R^{2q}.
    """

    step_kind = "input"
    needs_position = True
    default_name = "centroid velocity"

    def __init__(self, velocity=(1.0, 0.0), *, robots=None, steps=None, name: str | None = None) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        v = np.asarray(velocity, dtype=float)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise TaskError(f"task {self.name!r}: velocity must be a finite (2,) vector, got {velocity!r}")
        self.velocity = v

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        cache = self.cache(lay)
        pattern, groups, m, index = cached(cache, "rows", lambda: self._structure(lay))
        sources = tuple(a for g, _ in groups for a in (point.groups[g].velocity_ds, point.groups[g].velocity_du))
        A, reused = constant_matrix(cache, "A", sources, lambda: self._matrix(point, pattern, groups, m))
        mean_v = np.add.reduce(point.velocities[index], axis=0) / m  # (q, 2)
        return rows_task(self.name, lay.n, A=A, b=(self.velocity[None] - mean_v).ravel(), fixed=reused)

    @staticmethod
    def _matrix(point, pattern, groups, m: int):
        values = []
        for g, group_index in groups:
            gp = point.groups[g]
            values += [(gp.velocity_ds[group_index] / m).ravel(), (gp.velocity_du[group_index] / m).ravel()]
        return pattern(np.concatenate(values))

    def _structure(self, lay):
        """Scatter pattern of the rows; per type the index of the selected (robot, step) Jacobians.

        Per type the values are ``[dv/ds (g, q, 2, ns) / m, dv/du (g, q, 2, nu) / m]``.
        """
        selected = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        m, q = selected.size, steps.size
        rows_all, cols_all, groups = [], [], []
        # rows: (step index, axis) -> 2 * s + c
        row_of = (2 * np.arange(q))[:, None] + np.arange(2)[None]  # (q, 2)
        for g, robots, slots in group_selection(lay, selected):
            model = lay.groups[g].model
            ns, nu = model.n_states, model.n_inputs
            scols = lay.state_columns(robots)  # (g, nc, ns): s~_{1..nc}
            ucols = lay.input_columns(robots)  # (g, nc, nu)
            prev = np.concatenate([np.full((robots.size, 1, ns), -1), scols[:, :-1]], axis=1)  # s~_k, k = 0..nc-1
            shape_s, shape_u = (robots.size, q, 2, ns), (robots.size, q, 2, nu)
            rows_all += [
                np.broadcast_to(row_of[None, :, :, None], shape_s),
                np.broadcast_to(row_of[None, :, :, None], shape_u),
            ]
            cols_all += [
                np.broadcast_to(prev[:, steps][:, :, None, :], shape_s),
                np.broadcast_to(ucols[:, steps][:, :, None, :], shape_u),
            ]
            slot_idx = np.arange(robots.size) if slots is None else slots
            groups.append((g, (slot_idx[:, None], steps[None, :])))
        pattern = Scatter(
            2 * q,
            lay.n,
            np.concatenate([r.ravel() for r in rows_all]),
            np.concatenate([c.ravel() for c in cols_all]),
        )
        return pattern, groups, m, (selected[:, None], steps[None, :])
