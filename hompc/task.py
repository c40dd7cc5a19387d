"""Tasks of eq. (3) and priority levels.

A task is a pair of linear systems on the optimisation vector ``x`` (n,)::

    A x - b = 0        (relaxed: minimised in the least-squares sense)
    C x - d <= mu      (relaxed by a non-negative slack mu, minimised)

Either part may be missing. A *level* stacks the rows of several tasks that
share one priority, optionally scaled by relative weights ``w``: the rows of
task ``t`` are multiplied by ``w_t``, so its cost enters the level squared,
``w_t^2 (||A_t x - b_t||^2 + ||mu_t||^2)``.

Matrices may be dense (``numpy``) or sparse (any ``scipy.sparse`` format):
sparse ones are stored as ``scipy.sparse.csr_array`` (``float64``, duplicates
summed, sorted indices), which is what the MPC tasks write for large fleets
(see :data:`hompc.tasks.base.SPARSE_MIN_COLUMNS`). :attr:`Task.is_sparse`
tells which, :meth:`Task.dense` converts. Stored arrays are read-only in both
cases (for sparse: ``data``, ``indices`` and ``indptr``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from hompc.errors import TaskError

__all__ = ["Task", "Level", "as_level", "as_levels"]


def _as_matrix(value, what: str, name: str):
    if sp.issparse(value):
        return _as_sparse(value, what, name)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 0)
    if arr.ndim != 2:
        raise TaskError(f"task {name!r}: {what} must be a 2-D matrix, got shape {arr.shape}")
    return arr


def _as_sparse(value, what: str, name: str) -> sp.csr_array:
    """A canonical ``float64`` CSR copy of a ``scipy.sparse`` matrix (duplicates summed, indices sorted)."""
    if value.ndim != 2:
        raise TaskError(f"task {name!r}: {what} must be a 2-D matrix, got shape {value.shape}")
    M = sp.csr_array(value, dtype=np.float64, copy=True)
    M.sum_duplicates()
    return M


def _as_vector(value, what: str, name: str) -> np.ndarray:
    if sp.issparse(value):
        raise TaskError(f"task {name!r}: {what} must be a dense vector, got a sparse {value.shape} matrix")
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise TaskError(f"task {name!r}: {what} must be a vector, got shape {arr.shape}")
    return arr


def _n_bad(arr) -> int:
    """Number of NaN or infinite entries (stored entries for a sparse matrix)."""
    values = arr.data if sp.issparse(arr) else arr
    return int(np.size(values) - np.count_nonzero(np.isfinite(values)))


def _freeze(value):
    """Make a dense array or a CSR matrix read-only (in place) and return it.

    A sparse matrix that is not a canonical ``csr_array`` is converted first
    (this never copies a canonical ``csr_array``).
    """
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
        return value
    if not isinstance(value, sp.csr_array) or value.dtype != np.float64:
        value = sp.csr_array(value, dtype=np.float64)
    if not value.has_canonical_format:
        value = value.copy()
        value.sum_duplicates()
    for arr in (value.data, value.indices, value.indptr):
        arr.setflags(write=False)
    return value


_EMPTY: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _empty(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Shared read-only zero-row placeholders ``(zeros((0, n)), zeros(0))``."""
    pair = _EMPTY.get(n)
    if pair is None:
        pair = _EMPTY[n] = (_frozen(np.zeros((0, n))), _frozen(np.zeros(0)))
    return pair


@dataclass(frozen=True, eq=False)
class Task:
    """One task of eq. (3): ``A x = b`` (least squares) and ``C x <= d`` (slack).

    Args:
        A: equality matrix, shape (m, n), or ``None``; dense or ``scipy.sparse``.
        b: equality target, shape (m,), required with ``A``.
        C: inequality matrix, shape (k, n), or ``None``; dense or ``scipy.sparse``.
        d: inequality bound, shape (k,), required with ``C``.
        name: label used in reports and error messages.
        n: number of variables; only needed when neither ``A`` nor ``C`` has
            columns to infer it from (a task with zero rows).

    A task with zero rows (e.g. ``A`` of shape (0, n)) is allowed: it is the
    natural "nothing to do right now" of a task in a control loop. A task with
    neither ``A`` nor ``C`` is an error. A missing part becomes a dense
    zero-row placeholder (``np.zeros((0, n))``, ``np.zeros(0)``).

    Sparse matrices are stored as canonical ``scipy.sparse.csr_array``
    (``float64``, duplicates summed); ``b`` and ``d`` are always dense 1-D.
    All stored arrays are read-only.

    Raises:
        TaskError: (a ``ValueError``) on missing pairs, inconsistent shapes, or
            non-finite entries; the message names the task and the shapes.
    """

    A: np.ndarray | sp.csr_array | None = None
    b: np.ndarray | None = None
    C: np.ndarray | sp.csr_array | None = None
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
                bad = _n_bad(arr)
                if bad:
                    raise TaskError(f"task {name!r}: {label} (shape {arr.shape}) has {bad} NaN or infinite entries")
            object.__setattr__(self, mat_name, _freeze(M))
            object.__setattr__(self, vec_name, _freeze(v))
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
            A0, b0 = _empty(n)
            object.__setattr__(self, "A", A0)
            object.__setattr__(self, "b", b0)
        if self.C is None or self.C.shape[1] != n:
            C0, d0 = _empty(n)
            object.__setattr__(self, "C", C0)
            object.__setattr__(self, "d", d0)

    @property
    def n_eq(self) -> int:
        """Number of equality rows."""
        return self.A.shape[0]

    @property
    def n_ineq(self) -> int:
        """Number of inequality rows."""
        return self.C.shape[0]

    @property
    def is_sparse(self) -> bool:
        """True if ``A`` or ``C`` is a ``scipy.sparse.csr_array``."""
        A, C = self.A, self.C
        if type(A) is np.ndarray and type(C) is np.ndarray:  # the common case, without sparse's type check
            return False
        return sp.issparse(A) or sp.issparse(C)

    def dense(self) -> Task:
        """An equivalent task with dense ``A`` and ``C`` (``self`` when already dense)."""
        if not self.is_sparse:
            return self
        A = self.A.toarray() if sp.issparse(self.A) else self.A
        C = self.C.toarray() if sp.issparse(self.C) else self.C
        return Task._trusted(A, self.b, C, self.d, self.name)

    def eq_residual(self, x: np.ndarray) -> np.ndarray:
        """``A x - b``, shape (m,)."""
        return self.A @ x - self.b

    def ineq_violation(self, x: np.ndarray) -> np.ndarray:
        """``max(C x - d, 0)``, shape (k,): the smallest feasible slack."""
        return np.maximum(self.C @ x - self.d, 0.0)

    def __repr__(self) -> str:
        kind = ", sparse" if self.is_sparse else ""
        return f"Task({self.name!r}, n={self.n}, eq={self.n_eq}, ineq={self.n_ineq}{kind})"

    @classmethod
    def _trusted(cls, A, b: np.ndarray, C, d: np.ndarray, name: str) -> Task:
        """Build from arrays that come from validated tasks (no checks, no copies): internal use.

        ``A`` and ``C`` may be dense or sparse (a sparse matrix that is not a
        canonical ``csr_array`` is converted); all four are made read-only.
        """
        task = object.__new__(cls)
        values = task.__dict__  # frozen dataclass: fill the instance dict directly
        for key, value in (("A", A), ("b", b), ("C", C), ("d", d)):
            if type(value) is np.ndarray:
                value.setflags(write=False)
            else:
                value = _freeze(value)
            values[key] = value
        values["name"] = name
        values["n"] = values["A"].shape[1]
        return task

    @classmethod
    def _rows(cls, name: str, n: int, A=None, b=None, C=None, d=None) -> Task:
        """Fast constructor for rows that the caller built itself: internal use.

        The caller guarantees the shapes (``A`` (m, n) with ``b`` (m,), ``C``
        (k, n) with ``d`` (k,), dense ``float64`` or canonical ``csr_array``)
        and that every entry is finite; missing parts get the shared zero-row
        placeholders. Nothing is checked or copied; the arrays are made read-only.
        """
        if A is None:
            A, b = _empty(n)
        if C is None:
            C, d = _empty(n)
        return cls._trusted(A, b, C, d, name)


def _level_name(tasks) -> str:
    """The default name of a level: its task names joined by ``+``."""
    return "+".join(t.name or "<unnamed>" for t in tasks)


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _scaled(M, w: float):
    return M if w == 1.0 else w * M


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
        tasks = self.tasks if type(self.tasks) is tuple else tuple(self.tasks)
        if not tasks:
            raise TaskError(f"level {self.name!r} has no tasks")
        for t in tasks:
            if not isinstance(t, Task):
                raise TaskError(f"level {self.name!r}: expected Task objects, got {type(t).__name__}")
        weights = tuple(map(float, self.weights)) if self.weights else (1.0,) * len(tasks)
        if len(weights) != len(tasks):
            raise TaskError(f"level {self.name!r}: {len(tasks)} tasks but {len(weights)} weights")
        for t, w in zip(tasks, weights):
            if not (math.isfinite(w) and w > 0):
                raise TaskError(f"level {self.name!r}: task {t.name!r} has weight {w}; need 0 < w < inf")
        n0 = tasks[0].n
        for t in tasks:
            if t.n != n0:
                detail = ", ".join(f"{t.name!r}: n={t.n}" for t in tasks)
                raise TaskError(f"level {self.name!r}: tasks disagree on the number of variables ({detail})")
        values = self.__dict__  # frozen dataclass: fill the instance dict directly
        values["tasks"] = tasks
        values["weights"] = weights
        if not self.name:
            values["name"] = _level_name(tasks)

    @classmethod
    def _trusted(cls, tasks: tuple[Task, ...], weights: tuple[float, ...], name: str = "") -> Level:
        """Build from checked parts (Task objects of one ``n``, one positive finite weight each)
        without checking them again: internal use (:meth:`hompc.HOMPC.build`)."""
        level = object.__new__(cls)
        values = level.__dict__  # frozen dataclass: fill the instance dict directly
        values["tasks"] = tasks
        values["weights"] = weights
        values["name"] = name or _level_name(tasks)
        return level

    @property
    def n(self) -> int:
        return self.tasks[0].n

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tasks)

    @property
    def is_sparse(self) -> bool:
        """True if any task of the level has sparse rows (then :meth:`stacked` is sparse)."""
        return any(t.is_sparse for t in self.tasks)

    def stacked(self) -> Task:
        """The level as one task: weighted rows of all its tasks, in order.

        Dense when every task is dense; otherwise ``A`` and ``C`` are
        ``scipy.sparse.csr_array`` (dense pieces are converted).
        """
        tasks, weights = self.tasks, self.weights
        if len(tasks) == 1 and weights[0] == 1.0:
            t = tasks[0]
            return t if t.name == self.name else Task._trusted(t.A, t.b, t.C, t.d, self.name)
        b = np.concatenate([_scaled(t.b, w) for t, w in zip(tasks, weights)])
        d = np.concatenate([_scaled(t.d, w) for t, w in zip(tasks, weights)])
        if self.is_sparse:
            A = _sparse_vstack([_scaled(t.A, w) for t, w in zip(tasks, weights)], self.n)
            C = _sparse_vstack([_scaled(t.C, w) for t, w in zip(tasks, weights)], self.n)
        else:
            A = np.vstack([_scaled(t.A, w) for t, w in zip(tasks, weights)])
            C = np.vstack([_scaled(t.C, w) for t, w in zip(tasks, weights)])
        return Task._trusted(A, b, C, d, self.name)


def _sparse_vstack(blocks, n: int) -> sp.csr_array:
    """Stack dense and sparse row blocks of width ``n`` into one CSR matrix."""
    blocks = [M if sp.issparse(M) else sp.csr_array(M) for M in blocks if M.shape[0]]
    if not blocks:
        return sp.csr_array((0, n))
    if len(blocks) == 1:
        return blocks[0]
    return sp.vstack(blocks, format="csr")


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
