"""Layout of the MPC optimisation vector, eqs. (14)-(15).

For a fleet of ``n_r`` robots and a horizon of ``n_c`` steps the vector is::

    x = [ s~_{1,1} .. s~_{1,nc}  ..  s~_{nr,1} .. s~_{nr,nc}     (state deltas, eq. 14)
          u~_{1,0} .. u~_{1,nc-1} .. u~_{nr,0} .. u~_{nr,nc-1} ]  (input deltas)

robot by robot, step by step, component by component. The measured state
``s_{i,0}`` is fixed, so it has no column. Robots may have different state and
input sizes (heterogeneous fleets); :class:`Layout` turns ``(robot, step,
component)`` into a column index, for one robot or for a whole group of robots
of one type at once (numpy index arrays, no Python loops in the tasks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hompc.errors import TaskError
from hompc.models import RobotModel

__all__ = ["Layout", "Group"]


@dataclass(frozen=True)
class Group:
    """Robots of one type (same vector field and discretisation).

    Attributes:
        model: the model of the first robot of the group (dynamics shared by all).
        robots: (m,) fleet indices of the group's robots, increasing.
    """

    model: RobotModel
    robots: np.ndarray


class Layout:
    """Column indices of the optimisation vector (14)-(15).

    Args:
        fleet: one :class:`~hompc.models.RobotModel` per robot (at least one).
        horizon: number of control steps ``n_c`` (at least one).

    Attributes:
        n: length of ``x``.
        n_state_vars: length of ``s~`` (the inputs start at this column).
        state_start: (n_r,) first column of each robot's state block.
        input_start: (n_r,) first column of each robot's input block.
        position_columns: (n_r, n_c + 1, 2) columns of ``r~_{i,k}``; ``-1`` at
            ``k = 0`` (measured, no variable) and for robots without a position.
        groups: robots grouped by type, for vectorised linearisation.
    """

    def __init__(self, fleet: Sequence[RobotModel], horizon: int) -> None:
        fleet = tuple(fleet)
        if not fleet:
            raise TaskError("the fleet is empty: give at least one RobotModel")
        for i, model in enumerate(fleet):
            if not isinstance(model, RobotModel):
                raise TaskError(f"robot {i}: expected a RobotModel, got {type(model).__name__}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise TaskError(f"horizon must be a positive integer number of control steps, got {horizon!r}")
        nc = int(horizon)
        self.fleet = fleet
        self.horizon = nc
        self.n_robots = len(fleet)
        self.n_states = np.array([m.n_states for m in fleet])
        self.n_inputs = np.array([m.n_inputs for m in fleet])
        self.state_start = np.concatenate([[0], np.cumsum(nc * self.n_states)[:-1]]).astype(int)
        self.n_state_vars = int(nc * self.n_states.sum())
        self.input_start = self.n_state_vars + np.concatenate([[0], np.cumsum(nc * self.n_inputs)[:-1]]).astype(int)
        self.n = self.n_state_vars + int(nc * self.n_inputs.sum())
        self.has_position = np.array([m.position is not None for m in fleet])
        cols = np.full((self.n_robots, nc + 1, 2), -1, dtype=int)
        for i, model in enumerate(fleet):
            if model.position is not None:
                steps = np.arange(nc)[:, None]
                cols[i, 1:] = self.state_start[i] + steps * model.n_states + np.asarray(model.position)[None]
        self.position_columns = cols
        groups: dict[int, list[int]] = {}
        for i, model in enumerate(fleet):
            groups.setdefault(model.group_key, []).append(i)
        self.groups = tuple(Group(fleet[idx[0]], np.array(idx)) for idx in groups.values())
        self.group_of = np.empty(self.n_robots, dtype=int)
        self.slot_of = np.empty(self.n_robots, dtype=int)
        for g, group in enumerate(self.groups):
            self.group_of[group.robots] = g
            self.slot_of[group.robots] = np.arange(group.robots.size)

    def state_columns(self, robots) -> np.ndarray:
        """Columns of ``s~_{i,1..nc}`` for robots of equal state size: (m, nc, ns)."""
        robots = np.atleast_1d(np.asarray(robots, dtype=int))
        ns = self._common(self.n_states, robots, "state")
        return self.state_start[robots][:, None, None] + np.arange(self.horizon * ns).reshape(self.horizon, ns)[None]

    def input_columns(self, robots) -> np.ndarray:
        """Columns of ``u~_{i,0..nc-1}`` for robots of equal input size: (m, nc, nu)."""
        robots = np.atleast_1d(np.asarray(robots, dtype=int))
        nu = self._common(self.n_inputs, robots, "input")
        return self.input_start[robots][:, None, None] + np.arange(self.horizon * nu).reshape(self.horizon, nu)[None]

    def group_columns(self, g: int) -> tuple[np.ndarray, np.ndarray]:
        """State and input columns of group ``g`` (:attr:`groups`): (m, nc, ns) and (m, nc, nu), cached."""
        cache = self.__dict__.setdefault("_group_columns", {})
        if g not in cache:
            robots = self.groups[g].robots
            cache[g] = (self.state_columns(robots), self.input_columns(robots))
        return cache[g]

    def state_column(self, robot: int, step: int, component: int) -> int:
        """Column of component ``component`` of ``s~_{robot,step}``, ``1 <= step <= nc``."""
        if not 1 <= step <= self.horizon:
            raise TaskError(f"state step {step} is outside 1..{self.horizon} (step 0 is the measured state)")
        return int(self.state_start[robot] + (step - 1) * self.n_states[robot] + component)

    def input_column(self, robot: int, step: int, component: int) -> int:
        """Column of component ``component`` of ``u~_{robot,step}``, ``0 <= step < nc``."""
        if not 0 <= step < self.horizon:
            raise TaskError(f"input step {step} is outside 0..{self.horizon - 1}")
        return int(self.input_start[robot] + step * self.n_inputs[robot] + component)

    def blocks(self) -> list[tuple[str, int, int, int]]:
        """``(kind, robot, start, stop)`` of each state (``"s"``) and input (``"u"``) block, in column order."""
        out = []
        for i, model in enumerate(self.fleet):
            start = int(self.state_start[i])
            out.append(("s", i, start, start + self.horizon * model.n_states))
        for i, model in enumerate(self.fleet):
            start = int(self.input_start[i])
            out.append(("u", i, start, start + self.horizon * model.n_inputs))
        return out

    def column_labels(self) -> list[str]:
        """A label per column, e.g. ``s[2,k=1].theta`` or ``u[0,k=0].v``."""
        labels = [""] * self.n
        for i, model in enumerate(self.fleet):
            for k in range(self.horizon):
                for c, nm in enumerate(model.state_names):
                    labels[self.state_column(i, k + 1, c)] = f"s[{i},k={k + 1}].{nm}"
                for c, nm in enumerate(model.input_names):
                    labels[self.input_column(i, k, c)] = f"u[{i},k={k}].{nm}"
        return labels

    def _common(self, sizes: np.ndarray, robots: np.ndarray, what: str) -> int:
        if robots.size == 0:
            raise TaskError(f"no robots given for the {what} columns")
        values = np.unique(sizes[robots])
        if values.size != 1:
            raise TaskError(f"robots {robots.tolist()} have different {what} sizes {sizes[robots].tolist()}")
        return int(values[0])

    def __repr__(self) -> str:
        return f"Layout(n_robots={self.n_robots}, horizon={self.horizon}, n={self.n})"
