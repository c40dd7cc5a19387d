"""Input minimisation, eq. (26)."""

from __future__ import annotations

import numpy as np

from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, cached, group_selection, rows_task, scatter, use_sparse

__all__ = ["InputMinimisation"]


class InputMinimisation(FleetTask):
    """Drive inputs to zero, eq. (26): ``u_{i,k} = 0`` as equalities.

    For every selected robot ``i`` and input step ``k``::

        u~_{i,k} = -u_bar_{i,k}

    As the lowest level this is the minimum-norm input among the solutions of
    all higher levels; it also makes the plan unique. Shapes: ``A`` in
    R^{(q sum_i nu_i) x n}, ``b`` likewise; rows ordered robot, step, component.
    """

    step_kind = "input"
    default_name = "input minimisation"

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        A, groups = cached(self.cache(lay), ("rows", use_sparse(lay.n)), lambda: self._structure(lay))
        if A is None:
            return self.empty(lay)
        targets = []
        for g, index in groups:
            u = point.groups[g].inputs
            targets.append(-(u if index is None else u[index]).ravel())
        return rows_task(self.name, lay.n, A=A, b=np.concatenate(targets), fixed=True)

    def _structure(self, lay):
        """Constant ``A`` and, per robot type, the index of the selected inputs (``None``: all)."""
        steps = self.select_steps(lay.horizon)
        all_steps = steps.size == lay.horizon
        cols, groups = [], []
        for g, robots, slots in group_selection(lay, self.select_robots(lay.fleet)):
            cols.append(lay.input_columns(robots)[:, steps].ravel())
            if slots is None and all_steps:
                index = None
            else:
                slot_idx = np.arange(robots.size) if slots is None else slots
                index = (slot_idx[:, None], steps[None, :])
            groups.append((g, index))
        if not cols:
            return None, groups
        c = np.concatenate(cols)
        return scatter(c.size, lay.n, np.arange(c.size), c, 1.0), groups
