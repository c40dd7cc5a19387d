"""What every task of Section IV shares: robot and step selection, row assembly.

A task is a small object with one job: given the linearisation point of one
MPC step (:class:`~hompc.linearisation.LinearisationPoint`, which carries the
nominal trajectory and the :class:`~hompc.layout.Layout` of ``x``), return the
rows of eq. (3) as a :class:`hompc.Task`::

    A x - b = 0   (least squares)      C x - d <= mu   (slack)

Selection rules shared by all tasks:

* ``robots``: ``None`` (the whole fleet), an index, a sequence of indices, or
  a model name (``"unicycle"``) selecting every robot of that type.
* ``steps``: ``None`` (the whole horizon) or step indices. *State* steps run
  over ``1..nc`` (step 0 is the measured state: it has no variable); *input*
  steps over ``0..nc-1``. Negative indices count from the end (``-1`` is the
  last step).

Selections are checked by :meth:`FleetTask.validate` when the task joins an
MPC, so a wrong index fails early with the task's name in the message.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from hompc.errors import TaskError
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint
from hompc.models import RobotModel
from hompc.task import Task

__all__ = ["FleetTask", "scatter", "all_pairs", "group_slots"]


class FleetTask:
    """Base class of the MPC tasks.

    Subclasses set ``step_kind`` (``"state"`` or ``"input"``), ``needs_position``
    and implement :meth:`rows`.

    Args:
        robots: which robots the task constrains (see module docstring).
        steps: which horizon steps (see module docstring).
        name: label in reports and errors; defaults to the class's ``default_name``.
    """

    step_kind: ClassVar[str] = "state"
    needs_position: ClassVar[bool] = False
    default_name: ClassVar[str] = "task"

    def __init__(self, *, robots=None, steps=None, name: str | None = None) -> None:
        self.robots = robots
        self.steps = steps
        self.name = name if name is not None else self.default_name

    # -- selection -------------------------------------------------------------------
    def select_robots(self, fleet: Sequence[RobotModel]) -> np.ndarray:
        """Fleet indices of the robots this task constrains, (m,)."""
        return resolve_robots(self.robots, fleet, self.name)

    def select_steps(self, horizon: int) -> np.ndarray:
        """Horizon steps this task constrains, increasing, (q,)."""
        return resolve_steps(self.steps, horizon, self.step_kind, self.name)

    def validate(self, fleet: Sequence[RobotModel], horizon: int) -> None:
        """Check the task against a fleet and horizon.

        Raises:
            TaskError: unknown robot index or type, step outside the horizon,
                or a robot whose model cannot carry the task (e.g. no position).
        """
        robots = self.select_robots(fleet)
        self.select_steps(horizon)
        if self.needs_position:
            for i in robots:
                if fleet[i].position is None:
                    raise TaskError(
                        f"task {self.name!r}: robot {i} ({fleet[i].name}) has no planar position "
                        f"(model.position is None), which {type(self).__name__} needs"
                    )
        self.check(fleet, horizon, robots)

    def check(self, fleet: Sequence[RobotModel], horizon: int, robots: np.ndarray) -> None:
        """Task-specific checks (override); ``robots`` is the resolved selection."""

    def rows(self, point: LinearisationPoint) -> Task:
        """The task's rows of eq. (3) at ``point``: a :class:`hompc.Task` with ``n = layout.n``."""
        raise NotImplementedError

    def empty(self, layout: Layout) -> Task:
        """A task with no rows (nothing to do at this step)."""
        return Task(A=np.zeros((0, layout.n)), b=np.zeros(0), name=self.name, n=layout.n)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, robots={self.robots!r}, steps={self.steps!r})"


def resolve_robots(spec, fleet: Sequence[RobotModel], name: str) -> np.ndarray:
    """Turn a robot selection into sorted, unique fleet indices (see module docstring)."""
    nr = len(fleet)
    if spec is None:
        return np.arange(nr)
    if isinstance(spec, str):
        idx = np.array([i for i, m in enumerate(fleet) if m.name == spec], dtype=int)
        if idx.size == 0:
            types = sorted({m.name for m in fleet})
            raise TaskError(f"task {name!r}: no robot of type {spec!r} in the fleet (types: {', '.join(types)})")
        return idx
    values = np.atleast_1d(np.asarray(spec))
    if values.size == 0:
        raise TaskError(f"task {name!r}: the robot selection is empty")
    if values.dtype.kind not in "iu":
        raise TaskError(f"task {name!r}: robots must be integer indices or a type name, got {spec!r}")
    bad = values[(values < 0) | (values >= nr)]
    if bad.size:
        raise TaskError(f"task {name!r}: robot index {int(bad[0])} is not in the fleet (robots 0..{nr - 1})")
    idx = np.unique(values.astype(int))
    if idx.size != values.size:
        raise TaskError(f"task {name!r}: robot indices {values.tolist()} contain duplicates")
    return idx


def resolve_steps(spec, horizon: int, kind: str, name: str) -> np.ndarray:
    """Turn a step selection into sorted, unique step indices of the given kind."""
    lo, hi = (1, horizon) if kind == "state" else (0, horizon - 1)
    if spec is None:
        return np.arange(lo, hi + 1)
    values = np.atleast_1d(np.asarray(spec))
    if values.size == 0:
        raise TaskError(f"task {name!r}: the step selection is empty")
    if values.dtype.kind not in "iu":
        raise TaskError(f"task {name!r}: steps must be integers, got {spec!r}")
    values = values.astype(int)
    # negative indices count from the end of the valid range
    values = np.where(values < 0, hi + 1 + values, values)
    bad = values[(values < lo) | (values > hi)]
    if bad.size:
        extra = " (step 0 is the measured state and has no variable)" if kind == "state" and bad[0] == 0 else ""
        raise TaskError(f"task {name!r}: {kind} step {int(bad[0])} is outside {lo}..{hi} for horizon {horizon}{extra}")
    return np.unique(values)


def all_pairs(robots: np.ndarray) -> np.ndarray:
    """All unordered pairs ``(i, j)``, ``i < j``, of the given robots: (P, 2)."""
    i, j = np.triu_indices(robots.size, k=1)
    return np.stack([robots[i], robots[j]], axis=1)


def resolve_pairs(pairs, fleet: Sequence[RobotModel], name: str) -> np.ndarray:
    """Validate explicit robot pairs, (P, 2) ints with distinct members."""
    arr = np.asarray(pairs)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=int)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.dtype.kind not in "iu":
        raise TaskError(f"task {name!r}: pairs must be (i, j) integer index pairs, got shape {arr.shape}")
    resolve_robots(np.unique(arr), fleet, name)
    same = arr[arr[:, 0] == arr[:, 1]]
    if same.size:
        raise TaskError(f"task {name!r}: pair ({int(same[0, 0])}, {int(same[0, 1])}) joins a robot with itself")
    return arr.astype(int)


def scatter(n_rows: int, n_cols: int, rows, cols, values) -> np.ndarray:
    """Dense (n_rows, n_cols) matrix from coordinate triplets; entries with ``col < 0`` are dropped.

    Duplicate coordinates add up. ``rows``, ``cols`` and ``values`` broadcast to one shape.
    """
    rows, cols, values = np.broadcast_arrays(np.asarray(rows), np.asarray(cols), np.asarray(values, dtype=float))
    rows, cols, values = rows.ravel(), cols.ravel(), values.ravel()
    keep = cols >= 0
    flat = rows[keep] * n_cols + cols[keep]
    return np.bincount(flat, weights=values[keep], minlength=n_rows * n_cols).reshape(n_rows, n_cols)


def selected_groups(point, selected: np.ndarray):
    """Yield ``(group point, slots, robots)`` for every robot-type group with selected robots.

    ``slots`` are positions within the group's arrays, ``robots`` the fleet indices (both (m,)).
    """
    for gp in point.groups:
        slots = group_slots(gp.robots, selected, point.layout.n_robots)
        if slots.size:
            yield gp, slots, gp.robots[slots]


def group_slots(group_robots: np.ndarray, selected: np.ndarray, n_robots: int) -> np.ndarray:
    """Positions within a group's arrays of the group robots that are in ``selected``."""
    mask = np.zeros(n_robots, dtype=bool)
    mask[selected] = True
    return np.flatnonzero(mask[group_robots])
