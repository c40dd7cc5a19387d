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

Dense or sparse rows: every row matrix has ``n = layout.n`` columns (the
whole fleet's vector). Below :data:`SPARSE_MIN_COLUMNS` columns the tasks
write dense ``numpy`` matrices, from there on ``scipy.sparse.csr_array``
(:func:`scatter`, :func:`stack_rows`): a task touches a handful of columns per
row, so for a large fleet the dense matrices are almost all zeros.

Speed: the index arrays of a task's rows depend only on the layout and the
selection, so tasks keep them (and constant matrices) in a per-task cache
(:meth:`FleetTask.cache`) that is dropped when the layout changes, and
resolved selections are cached per fleet and horizon (dropped when
``robots`` or ``steps`` is assigned; tasks keep selections as read-only copies,
so they cannot change in place behind the caches). The rows are then built with
:meth:`Task._rows <hompc.task.Task>` through :func:`rows_task`, which skips
the shape checks (the task code guarantees the shapes) but still rejects
non-finite values with the usual :class:`~hompc.errors.TaskError`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import ClassVar
from weakref import WeakKeyDictionary

import numpy as np
import scipy.sparse as sp

from hompc.errors import TaskError
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint
from hompc.models import RobotModel
from hompc.task import Task

__all__ = [
    "FleetTask",
    "SPARSE_MIN_COLUMNS",
    "use_sparse",
    "Scatter",
    "scatter",
    "stack_rows",
    "rows_task",
    "all_finite",
    "layout_cache",
    "all_pairs",
    "group_slots",
    "group_selection",
]

#: Row matrices with at least this many columns are ``scipy.sparse.csr_array``,
#: narrower ones dense ``numpy`` arrays (read at every call: tests may change it).
SPARSE_MIN_COLUMNS = 512

#: Entries kept per cache (per task, or per layout for :func:`layout_cache`) before it is emptied.
_CACHE_LIMIT = 64


def use_sparse(n_cols: int) -> bool:
    """Whether rows with ``n_cols`` columns are written sparse (``n_cols >= SPARSE_MIN_COLUMNS``)."""
    return n_cols >= SPARSE_MIN_COLUMNS


class Selection:
    """A task attribute that selects robots, steps or pairs (a descriptor).

    Stored by :func:`frozen_selection` (a read-only copy, so it cannot change in place behind
    the task's caches); assigning a new value drops the caches (:meth:`FleetTask.clear_cache`).
    """

    def __init__(self, doc: str) -> None:
        self.__doc__ = doc + " Assigning it drops the caches; it cannot change in place."

    def __set_name__(self, owner, name: str) -> None:
        self.slot = "_" + name

    def __get__(self, task, owner=None):
        return self if task is None else task.__dict__[self.slot]

    def __set__(self, task, value) -> None:
        task.__dict__[self.slot] = frozen_selection(value)
        task.clear_cache()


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
    robots = Selection("The robot selection (see module docstring), ``None``, a type name, or the indices.")
    steps = Selection("The step selection, ``None`` or the step indices.")

    def clear_cache(self) -> None:
        """Forget cached selections and row structures (done whenever a selection is assigned)."""
        self._robot_sel = None
        self._step_sel = None
        self._row_cache = None

    def select_robots(self, fleet: Sequence[RobotModel]) -> np.ndarray:
        """Fleet indices of the robots this task constrains, (m,), read-only.

        Cached for a fleet given as a tuple (as :attr:`Layout.fleet <hompc.layout.Layout>` is).
        """
        hit = self.__dict__.get("_robot_sel")
        if hit is not None and hit[0] is fleet:
            return hit[1]
        idx = resolve_robots(self._robots, fleet, self.name)
        idx.setflags(write=False)
        if isinstance(fleet, tuple):
            self._robot_sel = (fleet, idx)
        return idx

    def select_steps(self, horizon: int) -> np.ndarray:
        """Horizon steps this task constrains, increasing, (q,), read-only (cached per horizon)."""
        hit = self.__dict__.get("_step_sel")
        if hit is not None and hit[0] == horizon:
            return hit[1]
        steps = resolve_steps(self._steps, horizon, self.step_kind, self.name)
        steps.setflags(write=False)
        self._step_sel = (horizon, steps)
        return steps

    def cache(self, layout: Layout) -> dict:
        """This task's cache of row structures for ``layout`` (emptied when the layout changes).

        Keys must hold everything the cached value depends on besides the
        layout and the (cached) selections, e.g. the number of obstacles.
        """
        entry = self.__dict__.get("_row_cache")
        if entry is None or entry[0] is not layout or len(entry[1]) > _CACHE_LIMIT:
            entry = self._row_cache = (layout, {})
        return entry[1]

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
        return Task._rows(self.name, layout.n)

    def __repr__(self) -> str:
        def shown(sel):
            return sel.tolist() if isinstance(sel, np.ndarray) else sel

        return f"{type(self).__name__}(name={self.name!r}, robots={shown(self.robots)!r}, steps={shown(self.steps)!r})"


def frozen_selection(value):
    """A selection as stored by a task: ``None`` and type names as they are, anything else as a
    read-only array copy, so that it cannot change behind the task's caches (the values are
    checked when the task joins an MPC, :meth:`FleetTask.validate`)."""
    if value is None or isinstance(value, str):
        return value
    arr = np.array(value)
    arr.setflags(write=False)
    return arr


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


class Scatter:
    """Fixed coordinates of an (n_rows, n_cols) matrix, filled with new values at every call.

    ``Scatter(n_rows, n_cols, rows, cols)(values)`` equals
    ``scatter(n_rows, n_cols, rows, cols, values)``: entries with ``col < 0``
    are dropped, duplicate coordinates add up, the result is dense below
    :data:`SPARSE_MIN_COLUMNS` columns and a canonical ``csr_array`` otherwise.
    The index work (dropping, flattening, sorting into CSR order) is done
    once, so a task can keep the object in its cache and only pass new values.

    Args:
        rows, cols: integer coordinates, broadcast to one shape; ``values``
            passed at call time are flattened in the same (C) order.
    """

    __slots__ = ("n_rows", "n_cols", "size", "keep", "flat", "_csr")

    def __init__(self, n_rows: int, n_cols: int, rows, cols) -> None:
        rows, cols = np.broadcast_arrays(np.asarray(rows), np.asarray(cols))
        rows, cols = rows.ravel(), cols.ravel()
        keep = cols >= 0
        self.n_rows, self.n_cols, self.size = int(n_rows), int(n_cols), cols.size
        if keep.all():
            self.keep = None
        else:
            self.keep = keep
            rows, cols = rows[keep], cols[keep]
        self.flat = rows.astype(np.int64) * self.n_cols + cols
        self._csr = None

    @property
    def nnz(self) -> int:
        """Number of kept coordinates (before duplicates are summed)."""
        return self.flat.size

    def __call__(self, values) -> np.ndarray | sp.csr_array:
        values = np.asarray(values, dtype=float)
        if values.shape != (self.size,):
            values = np.broadcast_to(values, (self.size,)) if values.ndim == 0 else values.reshape(self.size)
        if self.keep is not None:
            values = values[self.keep]
        if use_sparse(self.n_cols):
            return self._sparse(values)
        if not self.flat.size:  # (bincount of nothing is an integer array)
            return np.zeros((self.n_rows, self.n_cols))
        return np.bincount(self.flat, weights=values, minlength=self.n_rows * self.n_cols).reshape(
            self.n_rows, self.n_cols
        )

    def _sparse(self, values: np.ndarray) -> sp.csr_array:
        if self._csr is None:
            order = np.argsort(self.flat, kind="stable")
            flat = self.flat[order]
            first = np.ones(flat.size, dtype=bool)
            first[1:] = flat[1:] != flat[:-1]
            starts = np.flatnonzero(first)
            unique = flat[starts]
            index_dtype = np.int32 if max(self.n_cols, unique.size) < 2**31 - 1 else np.int64
            indices = (unique % self.n_cols).astype(index_dtype)
            indptr = np.zeros(self.n_rows + 1, dtype=index_dtype)
            np.cumsum(np.bincount(unique // self.n_cols, minlength=self.n_rows), out=indptr[1:])
            indices.setflags(write=False)
            indptr.setflags(write=False)
            self._csr = (order, None if starts.size == flat.size else starts, indices, indptr)
        order, starts, indices, indptr = self._csr
        data = values[order]
        if starts is not None and data.size:
            data = np.add.reduceat(data, starts)
        M = sp.csr_array((data, indices, indptr), shape=(self.n_rows, self.n_cols), copy=False)
        M.has_canonical_format = True
        return M


def scatter(n_rows: int, n_cols: int, rows, cols, values) -> np.ndarray | sp.csr_array:
    """(n_rows, n_cols) matrix from coordinate triplets; entries with ``col < 0`` are dropped.

    Duplicate coordinates add up. ``rows``, ``cols`` and ``values`` broadcast to
    one shape. The result is a dense ``numpy`` array when ``n_cols <
    SPARSE_MIN_COLUMNS`` and a canonical ``scipy.sparse.csr_array`` otherwise.
    For rows rebuilt at every step with the same coordinates, keep a
    :class:`Scatter` instead.
    """
    rows, cols, values = np.broadcast_arrays(np.asarray(rows), np.asarray(cols), np.asarray(values, dtype=float))
    return Scatter(n_rows, n_cols, rows, cols)(values.ravel())


def stack_rows(blocks: Sequence, n: int) -> np.ndarray | sp.csr_array:
    """Stack row blocks of width ``n``: ``np.vstack`` when all are dense, else a CSR ``scipy.sparse.vstack``."""
    if len(blocks) == 1:
        return blocks[0]
    if not blocks:
        return np.zeros((0, n))
    if any(sp.issparse(M) for M in blocks):
        return sp.vstack([M if sp.issparse(M) else sp.csr_array(M) for M in blocks], format="csr")
    return np.vstack(blocks)


def all_finite(arr) -> bool:
    """True if every entry (every stored entry of a sparse matrix) is finite.

    One reduction: a non-finite entry makes the sum non-finite. A sum that
    overflows although every entry is finite gives a false ``False``; callers
    then take the checking path, which is slower but still correct.
    """
    values = arr if type(arr) is np.ndarray else arr.data if sp.issparse(arr) else np.asarray(arr)
    return math.isfinite(np.add.reduce(values, axis=None))


def rows_task(name: str, n: int, *, A=None, b=None, C=None, d=None, fixed: bool = False) -> Task:
    """The task a :meth:`FleetTask.rows` built, without re-checking the shapes its code guarantees.

    The values are still checked: if any entry of ``b``, ``d`` (and of ``A``,
    ``C`` unless ``fixed``, i.e. constant matrices built from validated data)
    is NaN or infinite, the rows go through the validating :class:`~hompc.Task`
    constructor, which raises the usual ``TaskError`` naming the task.
    """
    for arr in (b, d) if fixed else (A, b, C, d):
        if arr is not None and not all_finite(arr):
            return Task(A=A, b=b, C=C, d=d, name=name, n=n)
    return Task._rows(name, n, A, b, C, d)


_LAYOUT_CACHES: WeakKeyDictionary = WeakKeyDictionary()


def layout_cache(layout: Layout) -> dict:
    """A cache of row structures shared by everything that writes rows for ``layout``.

    For helpers without a task object (e.g. :func:`~hompc.tasks.goal.position_equality`
    called by another task); keys must hold everything the value depends on
    besides the layout. Entries die with the layout.
    """
    cache = _LAYOUT_CACHES.get(layout)
    if cache is None or len(cache) > _CACHE_LIMIT:
        cache = _LAYOUT_CACHES[layout] = {}
    return cache


def cached(cache: dict, key, build: Callable[[], object]):
    """``cache[key]``, computed by ``build()`` on a miss."""
    try:
        return cache[key]
    except KeyError:
        value = cache[key] = build()
        return value


def constant_matrix(cache: dict, key, sources: tuple, build: Callable[[], object]):
    """``build()``, reused while it is built from the very same read-only ``sources``.

    For rows whose coefficients are model Jacobians that do not depend on the state or
    input (affine models: :meth:`hompc.models._ModelFunctions.affine_jacobians` hands out
    the same read-only arrays at every step). The cache keeps the sources alive, so an
    identical object is the same data; a source that is writeable (a Jacobian computed
    for this step) is never reused. Returns ``(matrix, reused)``.
    """
    hit = cache.get(key)
    if hit is not None and len(hit[0]) == len(sources) and all(a is b for a, b in zip(hit[0], sources)):
        return hit[1], True
    value = build()
    if all(not _writeable(a) for a in sources):
        cache[key] = (sources, value)
    return value, False


def _writeable(arr: np.ndarray) -> bool:
    """True if ``arr`` or any array it views can be written."""
    while isinstance(arr, np.ndarray):
        if arr.flags.writeable:
            return True
        arr = arr.base
    return False


def selected_groups(point, selected: np.ndarray):
    """Yield ``(group point, slots, robots)`` for every robot-type group with selected robots.

    ``slots`` are positions within the group's arrays, ``robots`` the fleet indices (both (m,)).
    """
    for gp in point.groups:
        slots = group_slots(gp.robots, selected, point.layout.n_robots)
        if slots.size:
            yield gp, slots, gp.robots[slots]


def group_selection(layout: Layout, selected: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray | None]]:
    """``(group index, robots, slots)`` for every robot-type group with selected robots.

    ``robots`` are the selected fleet indices of the group, ``slots`` their
    positions within the group's arrays, or ``None`` when the whole group is
    selected (then the group's arrays are used as they are, without indexing).
    """
    out = []
    for g, group in enumerate(layout.groups):
        slots = group_slots(group.robots, selected, layout.n_robots)
        if slots.size:
            out.append((g, group.robots[slots], None if slots.size == group.robots.size else slots))
    return out


def group_slots(group_robots: np.ndarray, selected: np.ndarray, n_robots: int) -> np.ndarray:
    """Positions within a group's arrays of the group robots that are in ``selected``."""
    mask = np.zeros(n_robots, dtype=bool)
    mask[selected] = True
    return np.flatnonzero(mask[group_robots])
