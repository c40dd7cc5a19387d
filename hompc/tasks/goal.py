"""Go-to-goal, eq. (21), and partial-state goals (Section V-A2)."""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, scatter

__all__ = ["Goal", "StateGoal", "position_equality"]


def position_equality(
    point: LinearisationPoint, robots: np.ndarray, steps: np.ndarray, targets: np.ndarray, name: str
) -> Task:
    """Rows ``r~_{i,k} = target_i - r_bar_{i,k}`` for robots (m,), steps (q,), targets (m, 2).

    Shapes: ``A`` in R^{(2 m q) x n}, ``b`` in R^{2 m q}; rows ordered robot, step, axis.
    """
    lay = point.layout
    cols = lay.position_columns[robots][:, steps]  # (m, q, 2)
    A = scatter(cols.size, lay.n, np.arange(cols.size), cols.ravel(), 1.0)
    b = (targets[:, None, :] - point.positions[robots][:, steps]).ravel()
    return Task(A=A, b=b, name=name)


class Goal(FleetTask):
    """Go to a goal position, eq. (21): ``r_{i,k} = r_goal`` as equalities.

    For every selected robot ``i`` and state step ``k``::

        r~_{i,k} = r_goal_i - r_bar_{i,k}

    Args:
        goal: (2,) one goal for all selected robots, or (m, 2) one per selected
            robot (in increasing robot order). Mutable: ``task.goal = ...``.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`.

    Shapes: ``A`` in R^{(2 m q) x n}, ``b`` in R^{2 m q}. No inequalities. A
    charging task is a ``Goal`` at the robot's station.
    """

    needs_position = True
    default_name = "goal"

    def __init__(self, goal, *, robots=None, steps=None, name: str | None = None) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        self.goal = goal

    @property
    def goal(self) -> np.ndarray:
        return self._goal

    @goal.setter
    def goal(self, value) -> None:
        arr = np.asarray(value, dtype=float)
        if arr.shape[-1:] != (2,) or arr.ndim > 2 or not np.all(np.isfinite(arr)):
            raise TaskError(f"task {self.name!r}: goal must be a finite (2,) or (m, 2) array, got shape {arr.shape}")
        self._goal = arr

    def goals_for(self, robots: np.ndarray) -> np.ndarray:
        """One goal per selected robot, (m, 2)."""
        if self._goal.ndim == 1:
            return np.broadcast_to(self._goal, (robots.size, 2))
        if self._goal.shape[0] != robots.size:
            raise TaskError(
                f"task {self.name!r}: {self._goal.shape[0]} goals for {robots.size} selected robots {robots.tolist()}"
            )
        return self._goal

    def check(self, fleet, horizon, robots) -> None:
        self.goals_for(robots)

    def rows(self, point: LinearisationPoint) -> Task:
        robots = self.select_robots(point.layout.fleet)
        steps = self.select_steps(point.layout.horizon)
        return position_equality(point, robots, steps, self.goals_for(robots), self.name)


class StateGoal(FleetTask):
    """Partial-state goal: one state component equals a value, e.g. ``x = 5`` or ``theta = pi/4``.

    For every selected robot ``i`` and state step ``k``::

        s~_{i,k,c} = value - s_bar_{i,k,c}

    Args:
        component: the state component, by name (``"x"``, ``"theta"``) or index.
        value: target value (state units, e.g. m or rad).
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`; the
            default name is ``"<component> = <value>"``.

    Shapes: ``A`` in R^{(m q) x n}, ``b`` in R^{m q}. Angles are not wrapped:
    ``theta = pi/4`` means exactly that value, as in Section V-A2.
    """

    def __init__(self, component: str | int, value: float, *, robots=None, steps=None, name: str | None = None) -> None:
        super().__init__(robots=robots, steps=steps, name=name if name is not None else f"{component} = {value:g}")
        if not np.isfinite(value):
            raise TaskError(f"task {self.name!r}: value must be finite, got {value!r}")
        self.component = component
        self.value = float(value)

    def check(self, fleet, horizon, robots) -> None:
        for i in robots:
            try:
                fleet[i].state_index(self.component)
            except KeyError:
                model = fleet[i]
                raise TaskError(
                    f"task {self.name!r}: robot {i} ({model.name}) has no state component {self.component!r} "
                    f"(states: {', '.join(model.state_names)})"
                ) from None

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        robots = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        comps = np.array([lay.fleet[i].state_index(self.component) for i in robots])
        cols = lay.state_start[robots][:, None] + (steps[None] - 1) * lay.n_states[robots][:, None] + comps[:, None]
        nominal = np.stack([point.states(i)[steps, c] for i, c in zip(robots, comps)])
        A = scatter(cols.size, lay.n, np.arange(cols.size), cols.ravel(), 1.0)
        return Task(A=A, b=(self.value - nominal).ravel(), name=self.name)
