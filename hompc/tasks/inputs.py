"""Input minimisation, eq. (26)."""

from __future__ import annotations

import numpy as np

from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, scatter, selected_groups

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
        selected = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        cols, targets = [], []
        for gp, slots, robots in selected_groups(point, selected):
            cols.append(lay.input_columns(robots)[:, steps].ravel())
            targets.append(-gp.inputs[slots][:, steps].ravel())
        if not cols:
            return self.empty(lay)
        c = np.concatenate(cols)
        A = scatter(c.size, lay.n, np.arange(c.size), c, 1.0)
        return Task(A=A, b=np.concatenate(targets), name=self.name)
