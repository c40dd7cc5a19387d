"""Dynamics task, eq. (2): multiple-shooting continuity of every robot's plan."""

from __future__ import annotations

import numpy as np

from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, group_slots, scatter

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
        selected = self.select_robots(lay.fleet)
        nc = lay.horizon
        blocks_A, blocks_b = [], []
        for group, gp in zip(lay.groups, point.groups):
            slots = group_slots(gp.robots, selected, lay.n_robots)
            if slots.size == 0:
                continue
            robots = gp.robots[slots]
            m, ns = slots.size, group.model.n_states
            scols = lay.state_columns(robots)  # (m, nc, ns): s~_{k+1}
            ucols = lay.input_columns(robots)  # (m, nc, nu): u~_k
            rows = np.arange(m * nc * ns).reshape(m, nc, ns)
            # columns of s~_k for k = 0..nc-1; k = 0 is the measured state (no column: -1)
            prev = np.concatenate([np.full((m, 1, ns), -1), scols[:, :-1]], axis=1)
            r_all = [
                rows,
                np.broadcast_to(rows[..., None], gp.A[slots].shape),
                np.broadcast_to(rows[..., None], gp.B[slots].shape),
            ]
            c_all = [
                scols,
                np.broadcast_to(prev[:, :, None, :], gp.A[slots].shape),
                np.broadcast_to(ucols[:, :, None, :], gp.B[slots].shape),
            ]
            v_all = [np.ones(rows.shape), -gp.A[slots], -gp.B[slots]]
            blocks_A.append(
                scatter(
                    m * nc * ns,
                    lay.n,
                    np.concatenate([r.ravel() for r in r_all]),
                    np.concatenate([c.ravel() for c in c_all]),
                    np.concatenate([v.ravel() for v in v_all]),
                )
            )
            blocks_b.append(gp.defects[slots].reshape(-1))
        if not blocks_A:
            return self.empty(lay)
        return Task(A=np.vstack(blocks_A), b=np.concatenate(blocks_b), name=self.name)
