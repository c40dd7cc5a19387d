"""Go-to-goal, eq. (21), and partial-state goals (Section V-A2).

Two ways to write "state component ``c`` of robot ``i`` equals ``value``" at
state step ``j = 1..nc`` (the keyword ``rows`` of :class:`~hompc.tasks.Goal`,
:class:`~hompc.tasks.StateGoal`, :class:`~hompc.tasks.Coverage` and :func:`position_equality`):

``"state"`` (default, the paper's eqs. 21 and 24)
    on the planned state itself, ``s_{i,j,c} = value``::

        s~_{i,j,c} = value - s_bar_{i,j,c}

``"lookahead"`` (the authors' implementation)
    on the model's one-step prediction from ``s_j`` under the input that led
    to it, ``F_c(s_{i,j}, u_{i,j-1}) = value``, linearised at
    ``(s_bar_j, u_bar_{j-1})`` (:meth:`~hompc.linearisation.LinearisationPoint.lookahead`)::

        dF_c/ds s~_{i,j} + dF_c/du u~_{i,j-1} = value - F_c(s_bar_{i,j}, u_bar_{i,j-1})

    For the mid-point unicycle and ``x = 5`` that is
    ``x_j + dt v_{j-1} cos(theta_j + dt omega_{j-1} / 2) = 5``. The row then
    touches the speed and the heading as well as ``x_j``: away from rest it
    couples ``v`` and ``theta``, which is what lets the strict hierarchy of
    V-A2 turn the robot towards ``y = 10`` (chapter 4). Both forms share the
    fixed point of a robot at rest on the target.
"""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint, gather_indices
from hompc.task import Task
from hompc.tasks.base import FleetTask, Scatter, cached, layout_cache, rows_task, scatter, use_sparse

__all__ = [
    "Goal",
    "StateGoal",
    "position_equality",
    "position_rows",
    "lookahead_equality",
    "ROW_FORMS",
    "check_row_form",
]

#: The values of the ``rows`` keyword: on the state (the paper) or on the one-step prediction (the authors' code).
ROW_FORMS = ("state", "lookahead")


def check_row_form(rows: str, name: str) -> str:
    """``rows`` if it is one of :data:`ROW_FORMS`; a ``TaskError`` naming the task and the choices otherwise."""
    if not isinstance(rows, str) or rows not in ROW_FORMS:
        raise TaskError(
            f"task {name!r}: unknown rows {rows!r}; use 'state' (rows on s_j, the paper's eqs. 21 and 24) "
            "or 'lookahead' (rows on F(s_j, u_{j-1}), the authors' code)"
        )
    return rows


def position_equality(
    point: LinearisationPoint,
    robots: np.ndarray,
    steps: np.ndarray,
    targets: np.ndarray,
    name: str,
    *,
    cache: dict | None = None,
    rows: str = "state",
) -> Task:
    """Rows ``r~_{i,k} = target_i - r_bar_{i,k}`` for robots (m,), steps (q,), targets (m, 2).

    Shapes: ``A`` in R^{(2 m q) x n}, ``b`` in R^{2 m q}; rows ordered robot, step, axis.
    ``A`` is constant for a given layout and selection: it is kept in ``cache``
    (a task's :meth:`~hompc.tasks.base.FleetTask.cache`; default the layout's
    shared :func:`~hompc.tasks.base.layout_cache`), keyed by the selection.
    With ``rows="lookahead"`` the rows are those of :func:`lookahead_equality`
    on the position components (see the module docstring).
    """
    lay = point.layout
    if cache is None:
        cache = layout_cache(lay)
    robots, steps = np.asarray(robots), np.asarray(steps)
    if check_row_form(rows, name) == "lookahead":
        comps = np.array([lay.fleet[i].position for i in robots.tolist()], dtype=int).reshape(robots.size, 2)
        return lookahead_equality(point, robots, steps, comps, targets, name, cache=cache)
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


def lookahead_equality(
    point: LinearisationPoint,
    robots: np.ndarray,
    steps: np.ndarray,
    components: np.ndarray,
    targets,
    name: str,
    *,
    cache: dict | None = None,
) -> Task:
    """Rows ``F_c(s_{i,j}, u_{i,j-1}) = target_{i,c}`` linearised at ``(s_bar_j, u_bar_{j-1})``.

    For robots (m,), state steps (q,), ``components`` (m, r) state indices per
    robot and ``targets`` broadcastable to (m, r)::

        A_c s~_{i,j} + B_c u~_{i,j-1} = target_{i,c} - F_c(s_bar_{i,j}, u_bar_{i,j-1})

    with ``F``, ``A = dF/ds`` and ``B = dF/du`` from
    :meth:`~hompc.linearisation.LinearisationPoint.lookahead`. Shapes: ``A`` in
    R^{(m q r) x n}, ``b`` in R^{m q r}; rows ordered robot, step, component (as
    :func:`position_equality`). The index structure is kept in ``cache``.
    """
    lay = point.layout
    if cache is None:
        cache = layout_cache(lay)
    robots, steps, components = np.asarray(robots), np.asarray(steps), np.asarray(components, dtype=int)
    key = (
        "lookahead equality",
        robots.dtype.char,
        robots.tobytes(),
        steps.dtype.char,
        steps.tobytes(),
        components.tobytes(),
        components.shape,
        use_sparse(lay.n),
    )
    structure = cached(cache, key, lambda: _lookahead_structure(lay, robots, steps, components))
    return _lookahead_rows(point, structure, targets, name)


def _lookahead_rows(point: LinearisationPoint, structure, targets, name: str) -> Task:
    """The rows of :func:`lookahead_equality` from its cached structure (:func:`_lookahead_structure`)."""
    pattern, gathers, n_rows, shape, takes = structure
    target = np.asarray(targets, dtype=float)
    if target.shape != shape:
        target = np.broadcast_to(target, shape)
    b = np.empty(n_rows)
    values = []
    for g, at, rows_g, index_f, index_a in gathers:
        look = point.lookahead(g)
        if look.packed is None:
            values += [look.A[index_a].ravel(), look.B[index_a].ravel()]
            nxt = look.next_states[index_f]
        else:  # the same entries, gathered from the packed vector the arrays are views of
            flat, views = look.packed
            hit = takes.get(g)
            if hit is None or hit[0] is not views:
                where = gather_indices(views)
                ab = np.concatenate([where["A"][index_a].ravel(), where["B"][index_a].ravel()])
                hit = takes[g] = (views, ab, where["next_states"][index_f])
            values.append(flat.take(hit[1]))
            nxt = flat.take(hit[2])
        b[rows_g] = (target[at][:, None, :] - nxt).ravel()
    A = pattern(np.concatenate(values) if len(values) > 1 else values[0] if values else np.zeros(0))
    return rows_task(name, point.layout.n, A=A, b=b)


def position_rows(task: FleetTask, point: LinearisationPoint, robots: np.ndarray, targets, rows: str) -> Task:
    """:func:`position_equality` for ``task``'s robots (its selection) and steps, the structure in the task's cache.

    The same rows; the structure is looked up by the row form only (the task's cache is
    dropped when its selection changes).
    """
    lay = point.layout
    cache = task.cache(lay)
    key = ("position rows", rows, use_sparse(lay.n))
    entry = cache.get(key)
    if entry is None:
        steps = task.select_steps(lay.horizon)
        if rows == "lookahead":
            comps = np.array([lay.fleet[i].position for i in robots.tolist()], dtype=int).reshape(robots.size, 2)
            entry = _lookahead_structure(lay, robots, steps, comps)
        else:
            entry = _position_structure(lay, robots, steps)
        cache[key] = entry
    if rows == "lookahead":
        return _lookahead_rows(point, entry, targets, task.name)
    return _position_rows(point, entry[0], entry[1], targets, task.name)


def _lookahead_structure(lay, robots: np.ndarray, steps: np.ndarray, components: np.ndarray):
    """Scatter pattern of :func:`lookahead_equality` and, per robot type, where its values come from."""
    m, r = components.shape
    q = steps.size
    n_rows = m * q * r
    k = steps - 1  # array index of state step j in the lookahead arrays
    groups = lay.group_of[robots]
    rows_all, cols_all, gathers = [], [], []
    for g in np.unique(groups).tolist():
        at = np.flatnonzero(groups == g)
        model = lay.groups[g].model
        ns, nu = model.n_states, model.n_inputs
        robots_g, slots = robots[at], lay.slot_of[robots[at]]
        comps = components[at]  # (m_g, r)
        rows_g = (at[:, None, None] * q + np.arange(q)[None, :, None]) * r + np.arange(r)[None, None, :]
        s_cols = lay.state_start[robots_g][:, None, None] + k[None, :, None] * ns + np.arange(ns)[None, None, :]
        u_cols = lay.input_start[robots_g][:, None, None] + k[None, :, None] * nu + np.arange(nu)[None, None, :]
        shape_s, shape_u = (at.size, q, r, ns), (at.size, q, r, nu)
        rows_all += [
            np.broadcast_to(rows_g[..., None], shape_s).ravel(),
            np.broadcast_to(rows_g[..., None], shape_u).ravel(),
        ]
        cols_all += [
            np.broadcast_to(s_cols[:, :, None, :], shape_s).ravel(),
            np.broadcast_to(u_cols[:, :, None, :], shape_u).ravel(),
        ]
        index_f = (slots[:, None, None], k[None, :, None], comps[:, None, :])  # -> (m_g, q, r)
        # A[index] (m_g, q, r, ns), B[index] (m_g, q, r, nu); b at the rows rows_g (flat)
        gathers.append((g, at, rows_g.ravel(), index_f, index_f))
    pattern = Scatter(n_rows, lay.n, np.concatenate(rows_all), np.concatenate(cols_all))
    return pattern, gathers, n_rows, (m, r), {}  # {}: per group, gather indices into a packed lookahead


class Goal(FleetTask):
    """Go to a goal position, eq. (21): ``r_{i,k} = r_goal`` as equalities.

    For every selected robot ``i`` and state step ``k``::

        r~_{i,k} = r_goal_i - r_bar_{i,k}

    or, with ``rows="lookahead"`` (the authors' code), the same goal for the
    one-step prediction ``F(s_k, u_{k-1})`` (see the module docstring).

    Args:
        goal: (2,) one goal for all selected robots, or (m, 2) one per selected
            robot (in increasing robot order). Mutable: ``task.goal = ...``.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`.
        rows: ``"state"`` (eq. 21, default) or ``"lookahead"``.

    Shapes: ``A`` in R^{(2 m q) x n}, ``b`` in R^{2 m q}. No inequalities. A
    charging task is a ``Goal`` at the robot's station.
    """

    needs_position = True
    default_name = "goal"

    def __init__(self, goal, *, robots=None, steps=None, name: str | None = None, rows: str = "state") -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        self.goal = goal
        self.row_form = check_row_form(rows, self.name)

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
        return position_rows(self, point, robots, targets, self.row_form)


class StateGoal(FleetTask):
    """Partial-state goal: one state component equals a value, e.g. ``x = 5`` or ``theta = pi/4``.

    For every selected robot ``i`` and state step ``k``::

        s~_{i,k,c} = value - s_bar_{i,k,c}

    or, with ``rows="lookahead"`` (the authors' code), ``F_c(s_k, u_{k-1}) = value``
    linearised (see the module docstring).

    Args:
        component: the state component, by name (``"x"``, ``"theta"``) or index.
        value: target value (state units, e.g. m or rad).
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`; the
            default name is ``"<component> = <value>"``.
        rows: ``"state"`` (default, as eq. 21 reads) or ``"lookahead"``.

    Shapes: ``A`` in R^{(m q) x n}, ``b`` in R^{m q}. Angles are not wrapped:
    ``theta = pi/4`` means exactly that value, as in Section V-A2.
    """

    def __init__(
        self,
        component: str | int,
        value: float,
        *,
        robots=None,
        steps=None,
        name: str | None = None,
        rows: str = "state",
    ) -> None:
        super().__init__(robots=robots, steps=steps, name=name if name is not None else f"{component} = {value:g}")
        if not np.isfinite(value):
            raise TaskError(f"task {self.name!r}: value must be finite, got {value!r}")
        self.component = component
        self.value = float(value)
        self.row_form = check_row_form(rows, self.name)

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
        if self.row_form == "lookahead":
            cache = self.cache(lay)
            key = ("lookahead rows", self.component, use_sparse(lay.n))
            structure = cache.get(key)
            if structure is None:
                comps = np.array([[lay.fleet[i].state_index(self.component)] for i in robots.tolist()], dtype=int)
                structure = cache[key] = _lookahead_structure(lay, robots, steps, comps)
            # the rows of lookahead_equality(point, robots, steps, comps, self.value, ...)
            return _lookahead_rows(point, structure, np.full(structure[3], self.value), self.name)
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
