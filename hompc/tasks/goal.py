"""Go-to-goal, eq. (21), and partial-state goals (Section V-A2)."""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, cached, layout_cache, rows_task, scatter, use_sparse

__all__ = ["Goal", "StateGoal", "position_equality"]


def position_equality(
    point: LinearisationPoint,
    robots: np.ndarray,
    steps: np.ndarray,
    targets: np.ndarray,
    name: str,
    *,
    cache: dict | None = None,
) -> Task:
    """Rows ``r~_{i,k} = target_i - r_bar_{i,k}`` for robots (m,), steps (q,), targets (m, 2).

    Shapes: ``A`` in R^{(2 m q) x n}, ``b`` in R^{2 m q}; rows ordered robot, step, axis.
    ``A`` is constant for a given layout and selection: it is kept in ``cache``
    (a task's :meth:`~hompc.tasks.base.FleetTask.cache`; default the layout's
    shared :func:`~hompc.tasks.base.layout_cache`), keyed by the selection.
    """
    lay = point.layout
    if cache is None:
        cache = layout_cache(lay)
    robots, steps = np.asarray(robots), np.asarray(steps)
    key = (
        "position equality",
        robots.dtype.char,
        robots.tobytes(),
        steps.dtype.char,
        steps.tobytes(),
        use_sparse(lay.n),
    )
    A, index = cached(cache, key, lambda: _position_structure(lay, robots, steps))
    return _position_rows(point, A, index, targets, name)


def _position_structure(lay, robots: np.ndarray, steps: np.ndarray):
    """Constant ``A`` of :func:`position_equality` and the index of the selected positions."""
    cols = lay.position_columns[robots][:, steps]  # (m, q, 2)
    A = scatter(cols.size, lay.n, np.arange(cols.size), cols.ravel(), 1.0)
    return A, (robots[:, None], steps[None, :])


def _position_rows(point, A, index, targets: np.ndarray, name: str) -> Task:
    b = (targets[:, None, :] - point.positions[index]).ravel()
    return rows_task(name, point.layout.n, A=A, b=b, fixed=True)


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
        lay = point.layout
        robots = self.select_robots(lay.fleet)
        # one goal for all: (1, 2) broadcasts against the (m, q, 2) positions like goals_for's (m, 2)
        targets = self._goal[None] if self._goal.ndim == 1 else self.goals_for(robots)
        cache = self.cache(lay)
        sparse = use_sparse(lay.n)
        entry = cache.get(sparse)
        if entry is None:
            entry = cache[sparse] = _position_structure(lay, robots, self.select_steps(lay.horizon))
        return _position_rows(point, entry[0], entry[1], targets, self.name)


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
        key = ("rows", self.component, use_sparse(lay.n))
        A, gathers = cached(self.cache(lay), key, lambda: self._structure(lay, robots, steps))
        nominal = np.empty((robots.size, steps.size))
        for g, at, index in gathers:
            nominal[at] = point.groups[g].states[index]
        return rows_task(self.name, lay.n, A=A, b=(self.value - nominal).ravel(), fixed=True)

    def _structure(self, lay, robots: np.ndarray, steps: np.ndarray):
        """Constant ``A`` and, per robot type, where the nominal values come from."""
        comps = np.array([lay.fleet[i].state_index(self.component) for i in robots])
        cols = lay.state_start[robots][:, None] + (steps[None] - 1) * lay.n_states[robots][:, None] + comps[:, None]
        A = scatter(cols.size, lay.n, np.arange(cols.size), cols.ravel(), 1.0)
        gathers = []  # (group, rows of the selection, index into the group's states (g, q))
        groups = lay.group_of[robots]
        for g in np.unique(groups):
            at = np.flatnonzero(groups == g)
            slots = lay.slot_of[robots[at]]
            gathers.append((int(g), at, (slots[:, None], steps[None, :], comps[at][:, None])))
        return A, gathers
