"""The hierarchical MPC of Section III-B (HO-MPC).

One control step, from a measured state to the input to apply:

1. **Nominal trajectory.** The previous plan's inputs shifted by one step
   (the last one repeated) are rolled out through each robot's discrete model
   from the measured state: ``(s_bar_{i,0..nc}, u_bar_{i,0..nc-1})``. Before
   the first step the nominal inputs are ``initial_inputs``.
2. **Linearise and write rows.** The optimisation vector is eq. (15),
   ``x = [s~; u~]`` over the whole fleet and horizon (direct multiple shooting:
   states and inputs are both variables); every task writes its rows of eq. (3)
   at the nominal trajectory.
3. **Solve.** Strict priorities (:func:`hompc.solve_hierarchical`) or one
   weighted QP (:func:`hompc.solve_weighted`, infinite weight = hard).
4. **Apply** ``u_{i,0} = u_bar_{i,0} + u~_{i,0}``; keep the plan for the next
   step's nominal. One linearise-and-solve per step (no SQP iterations).

Priorities are data: a list of levels, highest first, each a task, a list of
tasks (one shared level) or a :class:`TaskLevel` (relative weights, and a
weight for weighted mode). By default the model tasks come first, in the
paper's order: dynamics (2), input limits (17), input-rate limits (18). The
list can be replaced between steps (``mpc.levels = ...``), e.g. by the battery
event of :mod:`hompc.sim`.

Example (five mixed robots)::

    fleet = [Unicycle(), Unicycle(), Unicycle(), Omnidirectional(), Omnidirectional()]
    mpc = HOMPC(fleet, [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    result = mpc.step(states)          # result.inputs[i] is robot i's command
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hompc.errors import TaskError
from hompc.hqp import HierarchicalSolution, WeightedSolution, solve_hierarchical, solve_weighted
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint, Plan
from hompc.models import RobotModel
from hompc.task import Level, Task
from hompc.tasks.base import FleetTask
from hompc.tasks.dynamics import Dynamics
from hompc.tasks.limits import InputLimits, InputRateLimits

__all__ = ["HOMPC", "TaskLevel", "StepResult", "as_task_levels", "find_task", "move_above", "move_into", "MODES"]

MODES = ("hierarchical", "weighted")


@dataclass(frozen=True, eq=False)
class TaskLevel:
    """Tasks sharing one priority.

    Attributes:
        tasks: the level's tasks (at least one).
        weights: relative weights inside the level (rows scaled, so squared in
            the cost); default all 1. Used in both modes.
        weight: the level's weight in weighted mode (``inf`` = hard); ignored
            by the hierarchy.
        name: label; defaults to the task names joined by ``+``.
    """

    tasks: tuple[FleetTask, ...]
    weights: tuple[float, ...] = ()
    weight: float = 1.0
    name: str = ""

    def __post_init__(self) -> None:
        tasks = tuple(self.tasks) if not isinstance(self.tasks, FleetTask) else (self.tasks,)
        if not tasks:
            raise TaskError(f"level {self.name!r} has no tasks")
        for t in tasks:
            if not isinstance(t, FleetTask):
                raise TaskError(f"level {self.name!r}: expected MPC tasks (FleetTask), got {type(t).__name__}")
        weights = tuple(float(w) for w in self.weights) if self.weights else (1.0,) * len(tasks)
        if len(weights) != len(tasks):
            raise TaskError(f"level {self.name!r}: {len(tasks)} tasks but {len(weights)} relative weights")
        for t, w in zip(tasks, weights):
            if not (math.isfinite(w) and w > 0):
                raise TaskError(f"level {self.name!r}: task {t.name!r} has relative weight {w}; need 0 < w < inf")
        weight = float(self.weight)
        if math.isnan(weight) or weight <= 0:
            raise TaskError(f"level {self.name!r}: weighted-mode weight {weight} must be positive (inf = hard)")
        object.__setattr__(self, "tasks", tasks)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "weight", weight)
        if not self.name:
            object.__setattr__(self, "name", "+".join(t.name for t in tasks))

    def without(self, task: FleetTask) -> TaskLevel | None:
        """This level minus ``task`` (``None`` if nothing is left)."""
        keep = [(t, w) for t, w in zip(self.tasks, self.weights) if t is not task]
        if not keep:
            return None
        return TaskLevel(tuple(t for t, _ in keep), tuple(w for _, w in keep), self.weight)

    def with_task(self, task: FleetTask, weight: float = 1.0) -> TaskLevel:
        """This level plus ``task``."""
        return TaskLevel((*self.tasks, task), (*self.weights, weight), self.weight)


def as_task_levels(levels) -> list[TaskLevel]:
    """Normalise a priority list: each item a task, a list of tasks or a :class:`TaskLevel`."""
    if isinstance(levels, (FleetTask, TaskLevel)):
        levels = [levels]
    out = []
    for i, item in enumerate(levels):
        if isinstance(item, TaskLevel):
            out.append(item)
        elif isinstance(item, FleetTask):
            out.append(TaskLevel((item,)))
        elif isinstance(item, Sequence) and not isinstance(item, (str, bytes)):
            if len(item) == 0:
                raise TaskError(f"level {i} is an empty list; give at least one task")
            out.append(TaskLevel(tuple(item)))
        else:
            raise TaskError(f"level {i}: expected a task, a list of tasks or a TaskLevel, got {type(item).__name__}")
    return out


def find_task(levels: Sequence[TaskLevel], task: FleetTask) -> int | None:
    """Index of the level holding ``task`` (by identity), or ``None``."""
    for i, lev in enumerate(levels):
        if any(t is task for t in lev.tasks):
            return i
    return None


def _remove(levels: Sequence[TaskLevel], task: FleetTask) -> list[TaskLevel]:
    out = []
    for lev in levels:
        rest = lev.without(task)
        if rest is not None:
            out.append(rest)
    return out


def move_above(levels, task: FleetTask, reference: FleetTask) -> list[TaskLevel]:
    """Priorities with ``task`` in its own level just above the level of ``reference``.

    Raises:
        TaskError: ``reference`` is not in the levels.
    """
    levels = _remove(as_task_levels(levels), task)
    at = find_task(levels, reference)
    if at is None:
        raise TaskError(f"task {reference.name!r} is not in the priority list")
    return [*levels[:at], TaskLevel((task,)), *levels[at:]]


def move_into(levels, task: FleetTask, reference: FleetTask | None = None) -> list[TaskLevel]:
    """Priorities with ``task`` joined to the level of ``reference`` (or a new last level)."""
    levels = _remove(as_task_levels(levels), task)
    at = find_task(levels, reference) if reference is not None else None
    if at is None:
        return [*levels, TaskLevel((task,))]
    levels[at] = levels[at].with_task(task)
    return levels


@dataclass
class StepResult:
    """One HO-MPC step.

    Attributes:
        time: time of the measured state [s].
        inputs: per robot, the input to apply ``u_bar_0 + u~_0`` (nu_i,).
        plan: planned states and inputs over the horizon.
        nominal: the nominal trajectory the step linearised around.
        level_names: names of the levels, highest first (model levels included).
        eq_residual: (L,) norm of each level's (linearised) equality residual.
        ineq_violation: (L,) norm of each level's inequality violation.
        setup_time: seconds from the measured state to the QP data (nominal
            rollout, linearisation, all task rows).
        solve_time: seconds in the solver (hierarchy or weighted QP).
        step_time: seconds of the whole step, from the measured state to the input to
            apply (setup, solve, and reading the plan and the input from the solution);
            the per-level residual report (``eq_residual``, ``ineq_violation``) is
            computed after it, as diagnostics.
        x: the optimisation vector (15).
        solution: the solver's report.
        point: the linearisation point.
    """

    time: float
    inputs: list[np.ndarray]
    plan: Plan
    nominal: Plan
    level_names: tuple[str, ...]
    eq_residual: np.ndarray
    ineq_violation: np.ndarray
    setup_time: float
    solve_time: float
    step_time: float
    x: np.ndarray = field(repr=False)
    solution: HierarchicalSolution | WeightedSolution = field(repr=False)
    point: LinearisationPoint = field(repr=False)


class HOMPC:
    """Hierarchical (or weighted) MPC for a heterogeneous fleet.

    Args:
        fleet: one :class:`~hompc.models.RobotModel` per robot, any mix of types.
        levels: the task priorities below the model tasks, highest first (see
            module docstring). May be empty (only the model tasks).
        horizon: number of control steps ``n_c``.
        dt: control period ``Delta t`` [s].
        mode: ``"hierarchical"`` (strict priorities) or ``"weighted"``.
        model_tasks: prepend dynamics, input limits and rate limits as the three
            highest levels (weight ``inf`` in weighted mode). With ``False`` the
            caller places them (a :class:`~hompc.tasks.Dynamics` task is required).
        tie_first_rate: the rate limit of the first step is taken against the
            last applied input (see :class:`~hompc.tasks.InputRateLimits`).
        initial_inputs: per robot, the input "applied" before the first step
            (default zeros: at rest); also the first nominal input.
        backend, sigma, tau, split: solver settings (:func:`hompc.solve_hierarchical`);
            with ``split`` robots that no task couples are solved as independent
            blocks (exactly the same plan, much faster for large fleets).
        violation_tolerance: :func:`hompc.solve_hierarchical`'s setting for levels of
            inequalities. The nominal of a step is the previous plan, and the levels
            below the input limits (and every other inequality level) were allowed to
            push it past those rows by their hold margins (``1e-9`` relative). With the
            default ``1e-8`` such a level needs no QP until the violation exceeds
            ``1e-8 * max(1, |d|)``; ``0`` removes every violation at every step (a QP per
            robot and level in a fleet that drives at its limits).

    Raises:
        TaskError: empty fleet, bad horizon or dt, unknown mode, a task that
            refers to an unknown robot or one whose type it cannot apply to.
    """

    def __init__(
        self,
        fleet: Sequence[RobotModel],
        levels=(),
        *,
        horizon: int = 4,
        dt: float = 0.1,
        mode: str = "hierarchical",
        model_tasks: bool = True,
        tie_first_rate: bool = True,
        initial_inputs: Sequence | None = None,
        backend="quadprog",
        sigma: float = 1e-6,
        tau: float = 1e-6,
        split="auto",
        violation_tolerance: float = 1e-8,
    ) -> None:
        self.layout = Layout(fleet, horizon)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise TaskError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.mode = mode
        self.backend = backend
        self.sigma = sigma
        self.tau = tau
        self.split = split
        if not (isinstance(violation_tolerance, (int, float)) and 0 <= violation_tolerance < math.inf):
            raise TaskError(f"violation_tolerance must be a non-negative finite number, got {violation_tolerance!r}")
        self.violation_tolerance = float(violation_tolerance)
        self.dynamics = Dynamics()
        self.input_limits = InputLimits()
        self.rate_limits = InputRateLimits(tie_first=tie_first_rate)
        self.model_tasks = bool(model_tasks)
        self._model_levels = [
            TaskLevel((self.dynamics,), weight=math.inf),
            TaskLevel((self.input_limits,), weight=math.inf),
            TaskLevel((self.rate_limits,), weight=math.inf),
        ]
        self.levels = levels
        if initial_inputs is None:
            initial_inputs = [np.zeros(m.n_inputs) for m in self.fleet]
        if len(initial_inputs) != self.layout.n_robots:
            raise TaskError(f"{len(initial_inputs)} initial inputs for {self.layout.n_robots} robots")
        self.initial_inputs = []
        for i, (m, u) in enumerate(zip(self.fleet, initial_inputs)):
            arr = np.asarray(u, dtype=float).reshape(-1)
            if arr.shape != (m.n_inputs,) or not np.all(np.isfinite(arr)):
                raise TaskError(
                    f"robot {i} ({m.name}): initial input must be finite with {m.n_inputs} entries, got {u!r}"
                )
            self.initial_inputs.append(arr)
        self.reset()

    # -- configuration ---------------------------------------------------------------
    @property
    def fleet(self) -> tuple[RobotModel, ...]:
        return self.layout.fleet

    @property
    def horizon(self) -> int:
        return self.layout.horizon

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, value: str) -> None:
        if value not in MODES:
            raise TaskError(f"unknown mode {value!r}; use one of {MODES}")
        self._mode = value

    @property
    def levels(self) -> list[TaskLevel]:
        """The task priorities below the model tasks (assign to change them)."""
        return list(self._levels)

    @levels.setter
    def levels(self, value) -> None:
        levels = as_task_levels(value)
        full = (self._model_levels if self.model_tasks else []) + levels
        seen: dict[int, int] = {}
        for i, lev in enumerate(full):
            for task in lev.tasks:
                if id(task) in seen:
                    hint = (
                        "; the model tasks are added automatically (pass model_tasks=False to place them yourself)"
                        if isinstance(task, (Dynamics, InputLimits, InputRateLimits)) and self.model_tasks
                        else ""
                    )
                    raise TaskError(f"task {task.name!r} appears in levels {seen[id(task)]} and {i}{hint}")
                seen[id(task)] = i
                try:
                    task.validate(self.fleet, self.horizon)
                except TaskError as exc:
                    raise TaskError(f"{self._where(i, lev)}: {exc}") from None
        if not any(isinstance(t, Dynamics) for lev in full for t in lev.tasks):
            raise TaskError("no Dynamics task in the priorities: the plan would ignore the robots' models")
        if self.model_tasks and any(isinstance(t, Dynamics) for lev in levels for t in lev.tasks):
            raise TaskError(
                "a Dynamics task is given but the model tasks are added automatically; pass model_tasks=False"
            )
        self._levels = levels

    def _where(self, index: int, level: TaskLevel) -> str:
        """Name a level for messages: solver index, and position in the user's list."""
        n_model = len(self._model_levels) if self.model_tasks else 0
        if index < n_model:
            return f"level {index} ({level.name!r}, a model level)"
        return f"level {index} ({level.name!r}, item {index - n_model} of the given levels)"

    @property
    def all_levels(self) -> list[TaskLevel]:
        """Every level the solver sees, highest first (model levels included)."""
        return (list(self._model_levels) if self.model_tasks else []) + list(self._levels)

    def reset(self) -> None:
        """Forget the previous plan: the next nominal starts from ``initial_inputs``."""
        nc = self.horizon
        self._nominal_inputs = [np.tile(u, (nc, 1)) for u in self.initial_inputs]
        self.last_inputs: list[np.ndarray] = [u.copy() for u in self.initial_inputs]
        self.last_result: StepResult | None = None
        self._warm: dict = {}  # the sparse steps' working rows from the last step (warm start)

    # -- one step --------------------------------------------------------------------
    def linearise(self, states, time: float = 0.0) -> LinearisationPoint:
        """Nominal trajectory from the measured ``states`` (shifted previous plan, rolled out).

        With the model levels on top (``model_tasks``, with their default selections) the point
        carries the reach bound of :func:`hompc.linearisation.position_reach` (computed if a task
        asks, e.g. collision avoidance to leave out rows no allowed plan can make active).
        """
        point = LinearisationPoint.rollout(
            self.layout, states, self._nominal_inputs, self.dt, time=time, last_inputs=self.last_inputs
        )
        if self.model_tasks and all(
            t.robots is None and t.steps is None for t in (self.dynamics, self.input_limits, self.rate_limits)
        ):
            point.reach_tie_first = self.rate_limits.tie_first
        return point

    def build(self, point: LinearisationPoint) -> tuple[list[Level], list[float]]:
        """Every level's rows of eq. (3) at ``point``: solver levels and weighted-mode weights."""
        n = self.layout.n
        out, weights = [], []
        for i, lev in enumerate(self.all_levels):
            rows = []
            for task in lev.tasks:
                try:
                    t = task.rows(point)
                except TaskError as exc:
                    raise TaskError(f"{self._where(i, lev)}: {exc}") from None
                if not isinstance(t, Task):
                    raise TaskError(
                        f"{self._where(i, lev)}: task {task.name!r} returned {type(t).__name__}, not a Task"
                    )
                if t.n != n:
                    raise TaskError(
                        f"{self._where(i, lev)}: task {task.name!r} returned rows with {t.n} columns, "
                        f"the optimisation vector has {n}"
                    )
                rows.append(t)
            # every part checked: the rows here, the weights and the name by TaskLevel
            out.append(Level._trusted(tuple(rows), lev.weights, lev.name))
            weights.append(lev.weight)
        return out, weights

    def solve(self, levels: list[Level], weights: list[float]) -> HierarchicalSolution | WeightedSolution:
        """Solve the levels in the current mode."""
        if self.mode == "hierarchical":
            return solve_hierarchical(
                levels,
                backend=self.backend,
                sigma=self.sigma,
                tau=self.tau,
                split=self.split,
                warm=self._warm,
                violation_tolerance=self.violation_tolerance,
            )
        return solve_weighted(levels, weights, backend=self.backend, sigma=self.sigma)

    def step(self, states, time: float = 0.0) -> StepResult:
        """One linearise-and-solve step from the measured ``states`` (one (ns_i,) per robot).

        Raises:
            TaskError: wrong number of states, wrong state size or non-finite state.
            SolverError: a level's QP failed (message names the level and tasks).
        """
        t0 = _time.perf_counter()
        point = self.linearise(states, time)  # validates the states (check_states)
        levels, weights = self.build(point)
        t1 = _time.perf_counter()
        solution = self.solve(levels, weights)
        t2 = _time.perf_counter()
        plan = point.plan(solution.x)
        inputs = [u[0].copy() for u in plan.inputs]
        self._nominal_inputs = [np.concatenate([u[1:], u[-1:]], axis=0) for u in plan.inputs]
        self.last_inputs = [u.copy() for u in inputs]
        t3 = _time.perf_counter()  # the input to apply is known
        # the per-level residuals (diagnostics; the solver's other report fields wait for a read)
        eq, ineq = solution.residuals()
        result = StepResult(
            time=float(time),
            inputs=inputs,
            plan=plan,
            nominal=point.nominal,
            level_names=tuple(lev.name for lev in levels),
            eq_residual=eq,
            ineq_violation=ineq,
            setup_time=t1 - t0,
            solve_time=t2 - t1,
            step_time=t3 - t0,
            x=solution.x,
            solution=solution,
            point=point,
        )
        self.last_result = result
        return result

    def __repr__(self) -> str:
        names = " > ".join(lev.name for lev in self.all_levels)
        return (
            f"HOMPC({self.layout.n_robots} robots, horizon={self.horizon}, dt={self.dt}, mode={self.mode!r}: {names})"
        )
