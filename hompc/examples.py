"""Small hierarchies used by the notebooks, the figures and the tests.

Each function returns plain :class:`~hompc.task.Task` objects on a point
``p = (x, y)`` in the plane, so every step of eqs. (3)-(13) can be drawn.
"""

from __future__ import annotations

import numpy as np

from hompc.task import Task

__all__ = ["planar_tasks", "PLANAR_GOAL", "zero_margin_tasks"]

#: Goal of the lowest task of :func:`planar_tasks`.
PLANAR_GOAL = np.array([3.0, 2.0])


def planar_tasks() -> list[Task]:
    """Three conflicting tasks on a point in the plane, highest priority first.

    * ``wall``: stay left of the wall, ``x <= 1`` (one inequality row);
    * ``line``: stay on the line ``x + y = 4`` (one equality row);
    * ``goal``: be at ``(3, 2)`` (two equality rows).

    The line's least-norm point (2, 2) is beyond the wall, and the goal's
    closest point on the line, (2.5, 1.5), is beyond it too, so the wall
    decides where the point ends: (1, 3).
    """
    wall = Task(C=np.array([[1.0, 0.0]]), d=np.array([1.0]), name="wall x<=1")
    line = Task(A=np.array([[1.0, 1.0]]), b=np.array([4.0]), name="line x+y=4")
    goal = Task(A=np.eye(2), b=PLANAR_GOAL.copy(), name="goal (3,2)")
    return [wall, line, goal]


def zero_margin_tasks(angle_deg: float = 130.5) -> list[Task]:
    """A hierarchy that trips dense solvers when held rows get no margin.

    The top level is a contradictory pair ``c.p <= 1`` and ``c.p >= 2`` with
    ``c = (cos a, sin a)``: its optimum splits the violation, ``c.p = 1.5``,
    and holding both rows at that value leaves a zero-width band. With
    ``hold_tolerance=0`` and no row dropping, round-off in the next level's QP
    (``x = y``) makes quadprog report inconsistent constraints for this angle.
    """
    a = np.deg2rad(angle_deg)
    c = np.array([np.cos(a), np.sin(a)])
    pair = Task(C=np.vstack([c, -c]), d=np.array([1.0, -2.0]), name="contradictory pair")
    diagonal = Task(A=np.array([[1.0, -1.0]]), b=np.array([0.0]), name="x = y")
    goal = Task(A=np.eye(2), b=np.array([3.0, 0.5]), name="goal (3,0.5)")
    return [pair, diagonal, goal]
