"""Dynamics task, eq. (2): multiple-shooting continuity of every robot's plan."""

from __future__ import annotations

import numpy as np

from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, Scatter, cached, constant_matrix, group_selection, rows_task

__all__ = ["Dynamics"]


class Dynamics(FleetTask):
    """Linearised discrete dynamics of every robot, eq. (2), as equalities.

    With ``s = s_bar + s~`` and ``u = u_bar + u~``, the discrete model
    ``s_{k+1} = F(s_k, u_k)`` linearised along the nominal trajectory gives, for
    each robot ``i`` and step ``k = 0..nc-1``::

        s~_{i,k+1} - A_{i,k} s~_{i,k} - B_{i,k} u~_{i,k} = F(s_bar_{i,k}, u_bar_{i,k}) - s_bar_{i,k+1}

    with ``s~_{i,0} = 0`` (the measured state is fixed), ``A = dF/ds``,
    ``B = dF/du``. The right-hand side is the shooting defect: zero when the
    nominal trajectory is a rollout, non-zero for an arbitrary nominal, which
    the plan then closes (direct multiple shooting: states and inputs are both
    variables, tied by these rows).

    Shapes: ``A`` in R^{(nc sum_i ns_i) x n}, ``b`` in R^{nc sum_i ns_i}; rows
    ordered robot, step, state component. No inequalities.
    """

    default_name = "dynamics"

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        cache = self.cache(lay)
        pattern, groups = cached(cache, "rows", lambda: self._structure(lay))
        if not groups:
            return self.empty(lay)
        sources = tuple(a for g, _, _ in groups for a in (point.groups[g].A, point.groups[g].B))
        A, reused = constant_matrix(cache, "A", sources, lambda: self._matrix(point, pattern, groups))
        targets = [
            (point.groups[g].defects if slots is None else point.groups[g].defects[slots]).reshape(-1)
            for g, slots, _ in groups
        ]
        return rows_task(self.name, lay.n, A=A, b=np.concatenate(targets), fixed=reused)

    @staticmethod
    def _matrix(point, pattern, groups):
        values = []
        for g, slots, ones in groups:
            gp = point.groups[g]
            A, B = (gp.A, gp.B) if slots is None else (gp.A[slots], gp.B[slots])
            values += [ones, -A.ravel(), -B.ravel()]
        return pattern(np.concatenate(values))

    def _structure(self, lay):
        """One scatter pattern for the rows of every selected robot, type by type, and the per-type slots.

        Per type the values are ``[1 (m, nc, ns), -A (m, nc, ns, ns), -B (m, nc, ns, nu)]``.
        """
        nc = lay.horizon
        rows_all, cols_all, groups = [], [], []
        start = 0
        for g, robots, slots in group_selection(lay, self.select_robots(lay.fleet)):
            model = lay.groups[g].model
            m, ns, nu = robots.size, model.n_states, model.n_inputs
            scols = lay.state_columns(robots)  # (m, nc, ns): s~_{k+1}
            ucols = lay.input_columns(robots)  # (m, nc, nu): u~_k
            rows = start + np.arange(m * nc * ns).reshape(m, nc, ns)
            # columns of s~_k for k = 0..nc-1; k = 0 is the measured state (no column: -1)
            prev = np.concatenate([np.full((m, 1, ns), -1), scols[:, :-1]], axis=1)
            rows_all += [
                rows,
                np.broadcast_to(rows[..., None], (m, nc, ns, ns)),
                np.broadcast_to(rows[..., None], (m, nc, ns, nu)),
            ]
            cols_all += [
                scols,
                np.broadcast_to(prev[:, :, None, :], (m, nc, ns, ns)),
                np.broadcast_to(ucols[:, :, None, :], (m, nc, ns, nu)),
            ]
            groups.append((g, slots, np.ones(m * nc * ns)))
            start += m * nc * ns
        if not groups:
            return None, groups
        pattern = Scatter(
            start,
            lay.n,
            np.concatenate([r.ravel() for r in rows_all]),
            np.concatenate([c.ravel() for c in cols_all]),
        )
        return pattern, groups
