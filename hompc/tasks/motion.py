"""Two motion tasks beyond the paper, for crowded fleets: terminal rest and heading to a goal.

* :class:`TerminalRest`: the inputs that move a robot are zero at the last horizon
  step, so every plan ends at rest. Placed above collision avoidance it makes that
  level recursively feasible (see :mod:`hompc.scenarios.circle_swap`).
* :class:`GoalHeading`: a unicycle's heading points at its goal, or at the open
  direction nearest to it when neighbours block the way; optionally it also stops a
  unicycle that faces too far away, so that it turns in place. Below the goals it only
  uses what they leave free: while a unicycle is at rest its position does not depend
  on ``omega`` to first order, so the goal cannot see that turning helps. Above the
  goals, near its goal, it keeps a unicycle from circling the goal.
"""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.models import RobotModel
from hompc.task import Task
from hompc.tasks.base import FleetTask, cached, group_selection, rows_task, scatter, use_sparse

__all__ = ["TerminalRest", "GoalHeading", "moving_inputs", "open_direction"]


def moving_inputs(model: RobotModel, samples: int = 4, seed: int = 0) -> np.ndarray:
    """Indices of the inputs that move the robot's position: nonzero columns of ``d v / d u``.

    ``v = f(s, u)[position]`` is the planar velocity; its Jacobian is evaluated at a
    few seeded random states and inputs (a unicycle: ``v`` moves it, ``omega`` does not).

    Raises:
        TaskError: the model has no planar position.
    """
    if model.position is None:
        raise TaskError(f"model {model.name!r} has no planar position: no input moves it")
    rng = np.random.default_rng(seed)
    moving = np.zeros(model.n_inputs, dtype=bool)
    for _ in range(samples):
        s, u = rng.standard_normal(model.n_states), rng.standard_normal(model.n_inputs)
        v_u = np.asarray(model.functions.linearise(s, u, 0.0)[5])
        moving |= np.any(np.abs(v_u) > 1e-12, axis=0)
    return np.flatnonzero(moving)


class TerminalRest(FleetTask):
    """Every plan ends at rest: ``u_{i,nc-1,c} = 0`` for the inputs ``c`` that move robot ``i``.

    For every selected robot ``i`` and each input ``c`` in :func:`moving_inputs`
    (both velocities of an omnidirectional robot, ``v`` of a unicycle)::

        u~_{i,nc-1,c} = -u_bar_{i,nc-1,c}

    With ``u_{nc-1} = 0`` the last planned state equals the one before it. The next
    step's nominal (the plan shifted by one step, the last input repeated) then stays
    at rest too, so it is the previous plan's own path: collision-free if that plan
    was. Shapes: ``A`` in R^{r x n}, ``b`` in R^r, one row per robot and moving input.
    """

    step_kind = "input"
    needs_position = True
    default_name = "terminal rest"

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        A, groups = cached(self.cache(lay), ("rows", use_sparse(lay.n)), lambda: self._structure(lay))
        if A is None:
            return self.empty(lay)
        b = np.concatenate([-point.groups[g].inputs[slots, -1][:, comps].ravel() for g, slots, comps in groups])
        return rows_task(self.name, lay.n, A=A, b=b, fixed=True)

    def _structure(self, lay):
        """Constant ``A`` and, per robot type, the slots and input components of its rows."""
        cols, groups = [], []
        for g, robots, slots in group_selection(lay, self.select_robots(lay.fleet)):
            comps = moving_inputs(lay.groups[g].model)
            if comps.size == 0:
                continue
            cols.append(lay.input_columns(robots)[:, -1, comps].ravel())
            groups.append((g, np.arange(robots.size) if slots is None else slots, comps))
        if not cols:
            return None, groups
        c = np.concatenate(cols)
        return scatter(c.size, lay.n, np.arange(c.size), c, 1.0), groups


class GoalHeading(FleetTask):
    """A unicycle faces its goal, or the open direction nearest to it: ``theta_{i,k} = phi_{i,k}``.

    For every selected robot ``i`` (default: every robot with a ``theta`` state) and state
    step ``k``, ``beta`` is the bearing of the goal from the nominal position ``r_bar_{i,k}``.
    Every other robot ``j`` closer than ``blocking_distance`` blocks the directions that
    point towards it (``e(phi)^T (r_bar_j - r_bar_i) > 0``, with ``e(phi) = (cos phi,
    sin phi)``). The target ``phi`` is ``beta`` if no neighbour blocks it. Otherwise it is
    the open direction nearest to ``beta`` (on a tie the clockwise one, the right-hand
    rule), or ``beta`` if every direction is blocked. The rows are::

        theta~_{i,k} = wrap(phi_{i,k} - theta_bar_{i,k})          (wrap to [-pi, pi))

    Rows exist only where ``near < ||g_i - r_bar_{i,k}|| <= far``: within ``near`` the
    bearing is undefined; ``far`` lets one task act only close to the goal.

    Args:
        goals: (n_r, 2) one goal per robot of the fleet [m] (rows of other robots unused).
        blocking_distance: neighbours closer than this block directions [m]; 0 = none.
        near: no heading row this close to the goal or closer [m].
        far: no heading row farther than this from the goal [m] (default: no limit).
        stop_angle: a robot whose first heading row asks to turn by more than this [rad]
            also gets rows ``u~_{i,k,c} = -u_bar_{i,k,c}`` for its moving inputs ``c``
            (:func:`moving_inputs`) at every step: it stops and turns in place. ``None``: never.
        reverse: the robot may face ``phi`` or ``phi + pi`` (drive in forwards or backwards):
            each row asks for the nearer of the two, so the turn is at most ``pi / 2``.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`.
    """

    needs_position = True
    default_name = "goal heading"

    def __init__(
        self,
        goals,
        *,
        blocking_distance: float = 0.0,
        near: float = 0.05,
        far: float = np.inf,
        stop_angle: float | None = None,
        reverse: bool = False,
        robots=None,
        steps=None,
        name: str | None = None,
    ) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        goals = np.asarray(goals, dtype=float)
        if goals.ndim != 2 or goals.shape[1] != 2 or not np.all(np.isfinite(goals)):
            raise TaskError(f"task {self.name!r}: goals must be a finite (n_r, 2) array, got shape {goals.shape}")
        for what, value in (("near", near), ("blocking_distance", blocking_distance)):
            if not (np.isfinite(value) and value >= 0):
                raise TaskError(f"task {self.name!r}: {what} must be finite and >= 0, got {value!r}")
        if not far > near:
            raise TaskError(f"task {self.name!r}: far ({far!r}) must be greater than near ({near!r})")
        self.goals = goals
        self.near = float(near)
        self.far = float(far)
        self.stop_angle = None if stop_angle is None else float(stop_angle)
        self.reverse = bool(reverse)
        self.blocking_distance = float(blocking_distance)

    def check(self, fleet, horizon, robots) -> None:
        if self.goals.shape[0] != len(fleet):
            raise TaskError(f"task {self.name!r}: {self.goals.shape[0]} goals for a fleet of {len(fleet)} robots")
        for i in robots:
            if "theta" not in fleet[i].state_names:
                raise TaskError(f"task {self.name!r}: robot {i} ({fleet[i].name}) has no heading state 'theta'")

    def select_robots(self, fleet) -> np.ndarray:
        if self.robots is None:
            return np.array([i for i, m in enumerate(fleet) if "theta" in m.state_names], dtype=int)
        return super().select_robots(fleet)

    def targets(self, point: LinearisationPoint) -> tuple[np.ndarray, np.ndarray]:
        """``(phi, distance to goal)``, both (m, q), for the selected robots and steps."""
        lay = point.layout
        robots = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        pos = point.positions[robots[:, None], steps[None, :]]  # (m, q, 2)
        to_goal = self.goals[robots][:, None, :] - pos
        phi = np.arctan2(to_goal[..., 1], to_goal[..., 0])
        if self.blocking_distance > 0 and lay.n_robots > 1:
            every = point.positions[:, steps]  # (n_r, q, 2)
            away = pos[:, None] - every[None]  # (m, n_r, q, 2): from each neighbour to the robot
            dist = np.linalg.norm(away, axis=-1)
            dist[np.arange(robots.size), robots] = np.inf
            for a, k in zip(*np.nonzero(np.any(dist < self.blocking_distance, axis=1))):
                near_ones = np.flatnonzero(dist[a, :, k] < self.blocking_distance)
                centres = np.arctan2(away[a, near_ones, k, 1], away[a, near_ones, k, 0])
                phi[a, k] = open_direction(phi[a, k], centres)
        return phi, np.linalg.norm(to_goal, axis=-1)

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        robots = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        if robots.size == 0:
            return self.empty(lay)
        phi, to_goal = self.targets(point)
        theta = np.stack([point.states(i)[steps, lay.fleet[i].state_index("theta")] for i in robots])
        error = (phi - theta + np.pi) % (2.0 * np.pi) - np.pi
        if self.reverse:  # facing phi + pi is as good: the nearer of the two, in [-pi/2, pi/2)
            error = (error + np.pi / 2) % np.pi - np.pi / 2
        inside = (to_goal > self.near) & (to_goal <= self.far)  # (m, q)
        keep = inside.ravel()
        comps = np.array([lay.fleet[i].state_index("theta") for i in robots])
        cols = lay.state_start[robots][:, None] + (steps[None] - 1) * lay.n_states[robots][:, None] + comps[:, None]
        cols = [cols.ravel()[keep]]
        b = [error.ravel()[keep]]
        if self.stop_angle is not None:
            # a robot facing more than stop_angle away at its first row stops: v~_{i,k} = -v_bar_{i,k}
            first = np.where(inside.any(axis=1), np.abs(error[np.arange(robots.size), inside.argmax(axis=1)]), 0.0)
            for a in np.flatnonzero(first > self.stop_angle):
                i = int(robots[a])
                moving = moving_inputs(lay.fleet[i])
                cols.append(lay.input_columns([i])[0][:, moving].ravel())
                b.append(-point.inputs(i)[:, moving].ravel())
        cols, b = np.concatenate(cols), np.concatenate(b)
        if cols.size == 0:
            return self.empty(lay)
        A = scatter(cols.size, lay.n, np.arange(cols.size), cols, 1.0)
        return rows_task(self.name, lay.n, A=A, b=b, fixed=True)


def open_direction(beta: float, centres: np.ndarray) -> float:
    """The direction nearest to ``beta`` within ``pi / 2`` of every angle in ``centres`` [rad].

    Each centre is the direction away from one neighbour; the directions within ``pi / 2``
    of it do not approach that neighbour. Returns ``beta`` if it is open or if no direction
    is (the centres spread over more than ``pi``); on a tie the clockwise endpoint.
    """
    offsets = (np.asarray(centres, dtype=float) - beta + np.pi) % (2.0 * np.pi) - np.pi  # in [-pi, pi)
    if np.all(np.abs(offsets) <= np.pi / 2):
        return float(beta)
    ref = offsets[0]
    unwrapped = ref + (offsets - ref + np.pi) % (2.0 * np.pi) - np.pi
    lo, hi = unwrapped.max() - np.pi / 2, unwrapped.min() + np.pi / 2
    if lo > hi:
        return float(beta)
    shift = 2.0 * np.pi * np.round((lo + hi) / (4.0 * np.pi))  # bring the open arc next to beta (offset 0)
    lo, hi = lo - shift, hi - shift
    if lo <= 0.0 <= hi:
        return float(beta)
    best = lo if abs(lo) < abs(hi) else hi
    if abs(abs(lo) - abs(hi)) < 1e-12:
        best = min(lo, hi)
    return float(beta + best)
