"""Tasks of eq. (3) and priority levels.

A task is a pair of linear systems on the optimisation vector ``x`` (n,)::

    A x - b = 0        (relaxed: minimised in the least-squares sense)
    C x - d <= mu      (relaxed by a non-negative slack mu, minimised)

Either part may be missing. A *level* stacks the rows of several tasks that
share one priority, optionally scaled by relative weights ``w``: the rows of
task ``t`` are multiplied by ``w_t``, so its cost enters the level squared,
``w_t^2 (||A_t x - b_t||^2 + ||mu_t||^2)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hompc.errors import TaskError

__all__ = ["Task", "Level", "as_level", "as_levels"]


def _as_matrix(value, what: str, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 0)
    if arr.ndim != 2:
        raise TaskError(f"task {name!r}: {what} must be a 2-D matrix, got shape {arr.shape}")
    return arr


def _as_vector(value, what: str, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise TaskError(f"task {name!r}: {what} must be a vector, got shape {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Task:
    """One task of eq. (3): ``A x = b`` (least squares) and ``C x <= d`` (slack).

    Args:
        A: equality matrix, shape (m, n), or ``None``.
        b: equality target, shape (m,), required with ``A``.
        C: inequality matrix, shape (k, n), or ``None``.
        d: inequality bound, shape (k,), required with ``C``.
        name: label used in reports and error messages.
        n: number of variables; only needed when neither ``A`` nor ``C`` has
            columns to infer it from (a task with zero rows).

    A task with zero rows (e.g. ``A`` of shape (0, n)) is allowed: it is the
    natural "nothing to do right now" of a task in a control loop. A task with
    neither ``A`` nor ``C`` is an error.

    Raises:
        TaskError: (a ``ValueError``) on missing pairs, inconsistent shapes, or
            non-finite entries; the message names the task and the shapes.
    """

    A: np.ndarray | None = None
    b: np.ndarray | None = None
    C: np.ndarray | None = None
    d: np.ndarray | None = None
    name: str = ""
    n: int | None = field(default=None)

    def __post_init__(self) -> None:
        name = self.name or "<unnamed>"
        if (self.A is None) != (self.b is None):
            missing = "b" if self.b is None else "A"
            raise TaskError(f"task {name!r}: A and b go together; {missing} is missing")
        if (self.C is None) != (self.d is None):
            missing = "d" if self.d is None else "C"
            raise TaskError(f"task {name!r}: C and d go together; {missing} is missing")
        if self.A is None and self.C is None:
            raise TaskError(f"task {name!r} is empty: give equalities (A, b), inequalities (C, d) or both")
        widths = []
        for mat_name, vec_name in (("A", "b"), ("C", "d")):
            mat = getattr(self, mat_name)
            if mat is None:
                continue
            M = _as_matrix(mat, mat_name, name)
            v = _as_vector(getattr(self, vec_name), vec_name, name)
            if v.shape[0] != M.shape[0]:
                raise TaskError(
                    f"task {name!r}: {mat_name} has shape {M.shape} but {vec_name} has "
                    f"shape {v.shape}; {vec_name} needs {M.shape[0]} entries"
                )
            for label, arr in ((mat_name, M), (vec_name, v)):
                if not np.all(np.isfinite(arr)):
                    bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
                    raise TaskError(f"task {name!r}: {label} (shape {arr.shape}) has {bad} NaN or infinite entries")
            M.setflags(write=False)
            v.setflags(write=False)
            object.__setattr__(self, mat_name, M)
            object.__setattr__(self, vec_name, v)
            if M.shape[0] > 0 or M.shape[1] > 0:
                widths.append((mat_name, M.shape))
        ns = {shape[1] for _, shape in widths}
        if self.n is not None:
            ns.add(int(self.n))
        if len(ns) > 1:
            shapes = ", ".join(f"{m} {s}" for m, s in widths)
            extra = f", n={self.n}" if self.n is not None else ""
            raise TaskError(f"task {name!r}: matrices disagree on the number of columns: {shapes}{extra}")
        if not ns:
            raise TaskError(
                f"task {name!r}: cannot infer the number of variables; pass n= or give matrices with columns"
            )
        n = ns.pop()
        object.__setattr__(self, "n", n)
        # Zero-row placeholders so that every task has all four arrays.
        if self.A is None or self.A.shape[1] != n:
            object.__setattr__(self, "A", _frozen(np.zeros((0, n))))
            object.__setattr__(self, "b", _frozen(np.zeros(0)))
        if self.C is None or self.C.shape[1] != n:
            object.__setattr__(self, "C", _frozen(np.zeros((0, n))))
            object.__setattr__(self, "d", _frozen(np.zeros(0)))

    @property
    def n_eq(self) -> int:
        """Number of equality rows."""
        return self.A.shape[0]

    @property
    def n_ineq(self) -> int:
        """Number of inequality rows."""
        return self.C.shape[0]

    def eq_residual(self, x: np.ndarray) -> np.ndarray:
        """``A x - b``, shape (m,)."""
        return self.A @ x - self.b

    def ineq_violation(self, x: np.ndarray) -> np.ndarray:
        """``max(C x - d, 0)``, shape (k,): the smallest feasible slack."""
        return np.maximum(self.C @ x - self.d, 0.0)

    def __repr__(self) -> str:
        return f"Task({self.name!r}, n={self.n}, eq={self.n_eq}, ineq={self.n_ineq})"

    @classmethod
    def _trusted(cls, A: np.ndarray, b: np.ndarray, C: np.ndarray, d: np.ndarray, name: str) -> Task:
        """Build from arrays that come from validated tasks (no checks, no copies): internal use."""
        task = object.__new__(cls)
        for key, value in (("A", A), ("b", b), ("C", C), ("d", d)):
            value.setflags(write=False)
            object.__setattr__(task, key, value)
        object.__setattr__(task, "name", name)
        object.__setattr__(task, "n", A.shape[1])
        return task


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Level:
    """Tasks sharing one priority, stacked with relative weights.

    Args:
        tasks: the tasks of the level (at least one).
        weights: one positive finite weight per task (default all 1). Rows are
            scaled by the weight, so the weight enters the cost squared.
        name: label of the level; defaults to the task names joined by ``+``.
    """

    tasks: tuple[Task, ...]
    weights: tuple[float, ...] = ()
    name: str = ""

    def __post_init__(self) -> None:
        tasks = tuple(self.tasks)
        if not tasks:
            raise TaskError(f"level {self.name!r} has no tasks")
        for t in tasks:
            if not isinstance(t, Task):
                raise TaskError(f"level {self.name!r}: expected Task objects, got {type(t).__name__}")
        weights = tuple(float(w) for w in self.weights) if self.weights else (1.0,) * len(tasks)
        if len(weights) != len(tasks):
            raise TaskError(f"level {self.name!r}: {len(tasks)} tasks but {len(weights)} weights")
        for t, w in zip(tasks, weights):
            if not np.isfinite(w) or w <= 0:
                raise TaskError(f"level {self.name!r}: task {t.name!r} has weight {w}; need 0 < w < inf")
        ns = {t.n for t in tasks}
        if len(ns) > 1:
            detail = ", ".join(f"{t.name!r}: n={t.n}" for t in tasks)
            raise TaskError(f"level {self.name!r}: tasks disagree on the number of variables ({detail})")
        object.__setattr__(self, "tasks", tasks)
        object.__setattr__(self, "weights", weights)
        if not self.name:
            object.__setattr__(self, "name", "+".join(t.name or "<unnamed>" for t in tasks))

    @property
    def n(self) -> int:
        return self.tasks[0].n

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tasks)

    def stacked(self) -> Task:
        """The level as one task: weighted rows of all its tasks, in order."""
        if len(self.tasks) == 1 and self.weights[0] == 1.0:
            t = self.tasks[0]
            return t if t.name == self.name else Task._trusted(t.A, t.b, t.C, t.d, self.name)
        A = np.vstack([w * t.A for t, w in zip(self.tasks, self.weights)])
        b = np.concatenate([w * t.b for t, w in zip(self.tasks, self.weights)])
        C = np.vstack([w * t.C for t, w in zip(self.tasks, self.weights)])
        d = np.concatenate([w * t.d for t, w in zip(self.tasks, self.weights)])
        return Task._trusted(A, b, C, d, self.name)


def as_level(item, index: int | None = None) -> Level:
    """Turn a ``Task``, a sequence of ``Task`` or a ``Level`` into a ``Level``."""
    if isinstance(item, Level):
        return item
    if isinstance(item, Task):
        return Level((item,))
    if isinstance(item, Sequence) and not isinstance(item, (str, bytes)):
        if len(item) == 0:
            where = f"level {index}" if index is not None else "a level"
            raise TaskError(f"{where} is an empty list; give at least one Task")
        return Level(tuple(item))
    where = f"level {index}" if index is not None else "a level"
    raise TaskError(f"{where}: expected a Task, a list of Tasks or a Level, got {type(item).__name__}")


def as_levels(levels) -> list[Level]:
    """Normalise a priority list and check that all levels agree on ``n``."""
    if isinstance(levels, (Task, Level)):
        levels = [levels]
    out = []
    for i, item in enumerate(levels):
        try:
            out.append(as_level(item, i))
        except TaskError as exc:
            if str(exc).startswith("level "):
                raise
            raise TaskError(f"level {i}: {exc}") from None
    if not out:
        raise TaskError("no levels given: the hierarchy needs at least one task")
    n0 = out[0].n
    for i, lev in enumerate(out):
        if lev.n != n0:
            raise TaskError(
                f"level {i} ({lev.name!r}) has n={lev.n} variables but level 0 ({out[0].name!r}) has n={n0}"
            )
    return out
