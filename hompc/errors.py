"""Exceptions raised by hompc.

Every error names what went wrong in terms a user can act on: the task, the
priority level and the shapes involved. Nothing in hompc returns a partial
solution silently; a failed sub-problem raises one of these.
"""

from __future__ import annotations


class HompcError(Exception):
    """Base class of every exception raised by hompc."""


class TaskError(HompcError, ValueError):
    """A task or a level is malformed: wrong shapes, NaN/inf, nothing to do."""


class SolverError(HompcError, RuntimeError):
    """A QP sub-problem could not be solved to the required accuracy.

    Attributes:
        level: index of the priority level (0 = highest), or ``None`` for the
            weighted baseline.
        tasks: names of the tasks in that level.
        backend: name of the backend that failed.
    """

    def __init__(
        self,
        message: str,
        *,
        level: int | None = None,
        tasks: tuple[str, ...] = (),
        backend: str = "",
    ) -> None:
        where = []
        if level is not None:
            where.append(f"level {level}")
        if tasks:
            where.append("tasks " + ", ".join(repr(t) for t in tasks))
        if backend:
            where.append(f"backend {backend!r}")
        prefix = f"[{'; '.join(where)}] " if where else ""
        super().__init__(prefix + message)
        self.level = level
        self.tasks = tasks
        self.backend = backend


class InfeasibleError(SolverError):
    """Hard constraints (weight ``inf`` in the weighted baseline) cannot all hold."""
