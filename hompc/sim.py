"""Closed-loop simulation: plant, events, logging.

The plant is each robot's *continuous* model (eq. 1) integrated with
``substeps`` forward-Euler sub-steps per control period (default 10), with
the input held constant; it is separate from the MPC's discrete model, so the
loop sees the discretisation error a real robot would cause.

Events run before each control step (and see the step's outcome after it):

* :class:`At` -- call any function at a given time (an obstacle appears, a
  goal moves, ...);
* :class:`PriorityChange` -- replace the MPC's priorities at a given time;
* :class:`Battery` -- a charge per robot that drains with time and motion;
  below ``threshold`` the robot's charging task moves above a reference task
  (coverage), at its station it recharges, and once full the charging task
  goes back where it was.

:func:`~hompc.simulate` returns a :class:`SimulationResult` of plain arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from hompc.errors import SolverError, TaskError
from hompc.linearisation import check_states
from hompc.models import RobotModel
from hompc.mpc import HOMPC, as_task_levels, find_task, move_above, move_into
from hompc.tasks.base import FleetTask
from hompc.tasks.goal import Goal

__all__ = [
    "EventRecord",
    "Event",
    "At",
    "PriorityChange",
    "PriorityCheck",
    "Battery",
    "SimulationResult",
    "simulate",
    "plant_step",
]


@dataclass
class EventRecord:
    """Something that happened during a run."""

    time: float
    kind: str
    message: str
    robot: int | None = None


class Event:
    """Base class of simulation events; override the hooks you need."""

    def start(self, mpc: HOMPC, states: list[np.ndarray], t0: float) -> None:
        """Called once before the first step."""

    def before_step(self, t: float, states: list[np.ndarray], mpc: HOMPC) -> list[EventRecord]:
        """Called before the MPC step at time ``t``; may change the MPC."""
        return []

    def after_step(
        self,
        t: float,
        dt: float,
        states: list[np.ndarray],
        inputs: list[np.ndarray],
        new_states: list[np.ndarray],
        mpc: HOMPC,
    ) -> list[EventRecord]:
        """Called after the plant moved from ``states`` to ``new_states`` under ``inputs``."""
        return []

    def signals(self) -> dict[str, np.ndarray]:
        """Time series to store in the result (e.g. battery charge)."""
        return {}


class At(Event):
    """Call ``action(mpc)`` at the first step with ``t >= time``.

    Args:
        time: when [s].
        action: a function of the :class:`~hompc.mpc.HOMPC` (e.g. moving an obstacle).
        label: text of the event record.
    """

    def __init__(self, time: float, action: Callable[[HOMPC], None], label: str = "action") -> None:
        self.time = float(time)
        self.action = action
        self.label = label
        self.done = False

    def start(self, mpc, states, t0) -> None:
        self.done = False

    def before_step(self, t, states, mpc) -> list[EventRecord]:
        if self.done or t < self.time - 1e-9:
            return []
        self.done = True
        self.action(mpc)
        return [EventRecord(t, "action", self.label)]


class PriorityChange(At):
    """Replace the MPC's priorities (``mpc.levels``) at a given time."""

    def __init__(self, time: float, levels, label: str | None = None) -> None:
        levels = as_task_levels(levels)
        text = label or "priorities: " + " > ".join(lev.name for lev in levels)

        def apply(mpc: HOMPC) -> None:
            mpc.levels = levels

        super().__init__(time, apply, text)

    def before_step(self, t, states, mpc) -> list[EventRecord]:
        recs = super().before_step(t, states, mpc)
        for r in recs:
            r.kind = "priority"
        return recs


class PriorityCheck(Event):
    """Check strict priority after every step: :meth:`hompc.HierarchicalSolution.check_priority`.

    The check runs outside the timed step. A step that fails it is recorded (kind
    ``"priority"``, with the solver's message) and the run goes on; the signal
    ``priority_ok`` (T,) is 1 where the check passed, 0 where it failed, NaN where the step
    was not hierarchical (weighted mode has no priorities to check).
    """

    def start(self, mpc, states, t0) -> None:
        self.ok: list[float] = []

    def after_step(self, t, dt, states, inputs, new_states, mpc) -> list[EventRecord]:
        solution = mpc.last_result.solution if mpc.last_result is not None else None
        if not hasattr(solution, "check_priority"):
            self.ok.append(float("nan"))
            return []
        try:
            solution.check_priority()
        except SolverError as exc:
            self.ok.append(0.0)
            return [EventRecord(t, "priority", f"check_priority failed: {exc}")]
        self.ok.append(1.0)
        return []

    def signals(self) -> dict[str, np.ndarray]:
        return {"priority_ok": np.asarray(self.ok, dtype=float)}


class Battery(Event):
    """Battery of each robot with charging tasks that change priority.

    The charge ``q_i`` (a fraction, 1 = full) evolves each control period as::

        q_i <- q_i - dt * idle_drain - motion_drain * ||r_i(t + dt) - r_i(t)||   (away from the station)
        q_i <- min(1, q_i + dt * charge_rate)                                    (within station_radius)

    When ``q_i < threshold`` robot ``i``'s charging task (a :class:`~hompc.tasks.Goal`
    at its station) moves to its own level just above the level of ``above``
    (e.g. coverage). When it is full again the task returns to the level it
    came from (or the bottom, if that level is gone).

    Args:
        charging_tasks: ``{robot: Goal}``; the goal is the station.
        above: the task the charging tasks move above.
        initial: initial charge, scalar or one per robot in ``charging_tasks`` order.
        threshold: charge below which charging is prioritised.
        idle_drain: drain per second [1/s]; motion_drain: drain per metre [1/m].
        charge_rate: recharge per second at the station [1/s].
        station_radius: distance to the station that counts as docked [m].
    """

    def __init__(
        self,
        charging_tasks: dict[int, Goal],
        above: FleetTask,
        *,
        initial=1.0,
        threshold: float = 0.3,
        idle_drain: float = 0.005,
        motion_drain: float = 0.01,
        charge_rate: float = 0.1,
        station_radius: float = 0.5,
    ) -> None:
        if not charging_tasks:
            raise TaskError("Battery: no charging tasks given")
        for robot, task in charging_tasks.items():
            if not isinstance(task, Goal):
                raise TaskError(f"Battery: robot {robot}'s charging task must be a Goal, got {type(task).__name__}")
        self.charging_tasks = dict(charging_tasks)
        self.robots = [int(r) for r in sorted(self.charging_tasks)]
        self.above = above
        self.initial = np.broadcast_to(np.asarray(initial, dtype=float), (len(self.robots),)).copy()
        self.threshold = float(threshold)
        self.idle_drain = float(idle_drain)
        self.motion_drain = float(motion_drain)
        self.charge_rate = float(charge_rate)
        self.station_radius = float(station_radius)

    def start(self, mpc, states, t0) -> None:
        for r in self.robots:
            if not 0 <= r < mpc.layout.n_robots:
                raise TaskError(f"Battery: robot {r} is not in the fleet (robots 0..{mpc.layout.n_robots - 1})")
            if mpc.fleet[r].position is None:
                raise TaskError(f"Battery: robot {r} ({mpc.fleet[r].name}) has no position to reach a station")
            if find_task(mpc.levels, self.charging_tasks[r]) is None:
                raise TaskError(
                    f"Battery: robot {r}'s charging task {self.charging_tasks[r].name!r} is not in the priorities"
                )
        if find_task(mpc.levels, self.above) is None:
            raise TaskError(f"Battery: task {self.above.name!r} is not in the priorities")
        self.charge = self.initial.copy()
        # per charging robot: its position entries (a slice when they are adjacent) and its station
        self._where = []
        for r in self.robots:
            pos = mpc.fleet[r].position
            self._where.append(slice(pos[0], pos[0] + 2) if pos[1] == pos[0] + 1 else list(pos))
        self.charging = np.zeros(len(self.robots), dtype=bool)
        self._home: dict[int, tuple[FleetTask, ...]] = {}
        self._history = [self.charge.copy()]
        self._n_robots = mpc.layout.n_robots

    def _station(self, robot: int) -> np.ndarray:
        goal = self.charging_tasks[robot].goal
        return goal if goal.ndim == 1 else goal[0]

    def before_step(self, t, states, mpc) -> list[EventRecord]:
        records = []
        for a, r in enumerate(self.robots):
            task = self.charging_tasks[r]
            if not self.charging[a] and self.charge[a] < self.threshold:
                self.charging[a] = True
                at = find_task(mpc.levels, task)
                self._home[r] = tuple(x for x in mpc.levels[at].tasks if x is not task) if at is not None else ()
                mpc.levels = move_above(mpc.levels, task, self.above)
                records.append(
                    EventRecord(
                        t,
                        "battery low",
                        f"robot {r}: charge {self.charge[a]:.3f} < {self.threshold:g}, "
                        f"{task.name!r} moves above {self.above.name!r}",
                        r,
                    )
                )
            elif self.charging[a] and self.charge[a] >= 1.0:
                self.charging[a] = False
                home = self._home.pop(r, ())
                # rejoin a former level-mate that is still where it was (not itself promoted for charging)
                promoted = {id(self.charging_tasks[q]) for b, q in enumerate(self.robots) if self.charging[b]}
                ref = next((x for x in home if id(x) not in promoted and find_task(mpc.levels, x) is not None), None)
                mpc.levels = move_into(mpc.levels, task, ref)
                records.append(
                    EventRecord(t, "battery full", f"robot {r}: charged, {task.name!r} back to its level", r)
                )
        return records

    def after_step(self, t, dt, states, inputs, new_states, mpc) -> list[EventRecord]:
        for a, r in enumerate(self.robots):
            pos = self._where[a]
            now = new_states[r][pos]
            moved = float(np.linalg.norm(now - states[r][pos]))
            if np.linalg.norm(now - self._station(r)) <= self.station_radius:
                self.charge[a] = min(1.0, self.charge[a] + dt * self.charge_rate)
            else:
                self.charge[a] = max(0.0, self.charge[a] - dt * self.idle_drain - self.motion_drain * moved)
        self._history.append(self.charge.copy())
        return []

    def signals(self) -> dict[str, np.ndarray]:
        out = np.full((len(self._history), self._n_robots), np.nan)
        out[:, self.robots] = np.array(self._history)
        return {"battery": out}


@dataclass
class SimulationResult:
    """A closed-loop run, as plain arrays (``T`` control steps).

    Attributes:
        times: (T+1,) time of each state sample [s].
        dt: control period [s].
        robot_types: model name of each robot.
        states: per robot, (T+1, ns_i) plant states.
        inputs: per robot, (T, nu_i) applied inputs.
        plan_states: per robot, (T, nc+1, ns_i) the plan of every step.
        plan_inputs: per robot, (T, nc, nu_i).
        level_names: per step, the level names (priorities may change).
        eq_residuals: per step, (L_t,) equality residual norm of each level.
        ineq_violations: per step, (L_t,) inequality violation norm of each level.
        events: what happened (priority changes, battery...).
        setup_time: (T,) seconds from measured state to QP data.
        solve_time: (T,) seconds in the solver.
        step_time: (T,) seconds of the whole step, measured state to applied input
            (setup, solve, and the plan and input read from the solution).
        signals: extra time series from events, e.g. ``"battery"`` (T+1, n_r).
        position_indices: per robot, the state indices of its position (or ``None``).
        state_names: per robot, the names of its state components.
    """

    times: np.ndarray
    dt: float
    robot_types: list[str]
    states: list[np.ndarray]
    inputs: list[np.ndarray]
    plan_states: list[np.ndarray] = field(repr=False)
    plan_inputs: list[np.ndarray] = field(repr=False)
    level_names: list[tuple[str, ...]] = field(repr=False)
    eq_residuals: list[np.ndarray] = field(repr=False)
    ineq_violations: list[np.ndarray] = field(repr=False)
    events: list[EventRecord]
    setup_time: np.ndarray = field(repr=False)
    solve_time: np.ndarray = field(repr=False)
    step_time: np.ndarray = field(default=None, repr=False)
    signals: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    position_indices: list[tuple[int, int] | None] = field(default_factory=list, repr=False)
    state_names: list[tuple[str, ...]] = field(default_factory=list, repr=False)

    @property
    def n_steps(self) -> int:
        return self.times.size - 1

    @property
    def positions(self) -> np.ndarray:
        """(T+1, n_r, 2) planar positions (NaN for robots without one)."""
        out = np.full((self.times.size, len(self.states), 2), np.nan)
        for i, (s, pos) in enumerate(zip(self.states, self.position_indices)):
            if pos is not None:
                out[:, i] = s[:, list(pos)]
        return out

    def pair_distances(self) -> tuple[np.ndarray, np.ndarray]:
        """``(pairs (P, 2), distances (T+1, P))`` between all robot pairs."""
        P = self.positions
        i, j = np.triu_indices(P.shape[1], k=1)
        return np.stack([i, j], axis=1), np.linalg.norm(P[:, i] - P[:, j], axis=-1)

    def level_series(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(eq_residual (T,), ineq_violation (T,))`` of the level called ``name`` (NaN where absent)."""
        eq = np.full(self.n_steps, np.nan)
        ineq = np.full(self.n_steps, np.nan)
        for t, names in enumerate(self.level_names):
            if name in names:
                k = names.index(name)
                eq[t], ineq[t] = self.eq_residuals[t][k], self.ineq_violations[t][k]
        return eq, ineq

    def timing(self) -> dict[str, float]:
        """Median and total of setup and solve time per step [s]."""
        return {
            "setup_median": float(np.median(self.setup_time)),
            "solve_median": float(np.median(self.solve_time)),
            "setup_total": float(np.sum(self.setup_time)),
            "solve_total": float(np.sum(self.solve_time)),
        }


def plant_step(mpc: HOMPC, states: list[np.ndarray], inputs: list[np.ndarray], substeps: int = 10) -> list[np.ndarray]:
    """Advance every robot's continuous model by one control period (one mapped call per type)."""
    out: list[np.ndarray | None] = [None] * len(states)
    for group in mpc.layout.groups:
        idx = group.robots.tolist()
        model = group.model
        if type(model).plant_step is RobotModel.plant_step:
            # the model's own plant function, without the shape checks of RobotModel.plant_step:
            # the states and inputs of a closed loop have the model's sizes (the same call)
            plant = model.functions.plant_evaluator(int(substeps), len(idx))
            flat = plant(np.concatenate([states[i] for i in idx]), np.concatenate([inputs[i] for i in idx]), mpc.dt)
            new = flat.reshape(len(idx), model.n_states)
        else:
            new = model.plant_step(
                np.stack([states[i] for i in idx]), np.stack([inputs[i] for i in idx]), mpc.dt, substeps
            )
        for a, i in enumerate(idx):
            out[i] = new[a]
    return out


def simulate(
    mpc: HOMPC,
    initial_states: Sequence,
    duration: float,
    *,
    substeps: int = 10,
    events: Sequence[Event] = (),
    t0: float = 0.0,
    progress: bool = True,
    reset: bool = True,
) -> SimulationResult:
    """Run the HO-MPC in closed loop with the continuous plant.

    Args:
        mpc: the controller (its priorities may be changed by events).
        initial_states: one (ns_i,) state per robot.
        duration: simulated time [s]; ``round(duration / dt)`` control steps.
        substeps: forward-Euler sub-steps of the plant per control period.
        events: :class:`~hompc.sim.Event` objects, run in order before / after each step.
        t0: start time [s].
        progress: show a tqdm bar (it appears only if the run takes over 2 s).
        reset: forget the MPC's previous plan first.

    Returns:
        A :class:`~hompc.sim.SimulationResult`.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise TaskError(f"duration must be positive, got {duration!r}")
    if int(substeps) < 1:
        raise TaskError(f"substeps must be >= 1, got {substeps!r}")
    states = check_states(mpc.layout, initial_states)
    n_steps = int(round(duration / mpc.dt))
    if reset:
        mpc.reset()
    for ev in events:
        ev.start(mpc, states, t0)
    nr, nc = mpc.layout.n_robots, mpc.horizon
    S = [np.empty((n_steps + 1, m.n_states)) for m in mpc.fleet]
    U = [np.empty((n_steps, m.n_inputs)) for m in mpc.fleet]
    PS = [np.empty((n_steps, nc + 1, m.n_states)) for m in mpc.fleet]
    PU = [np.empty((n_steps, nc, m.n_inputs)) for m in mpc.fleet]
    for i in range(nr):
        S[i][0] = states[i]
    names, eqs, ineqs, records = [], [], [], []
    setup = np.empty(n_steps)
    solve = np.empty(n_steps)
    whole = np.empty(n_steps)
    bar = tqdm(total=n_steps, disable=not progress, delay=2.0, desc="HO-MPC", unit="step", leave=False)
    try:
        for k in range(n_steps):
            t = t0 + k * mpc.dt
            for ev in events:
                records += ev.before_step(t, states, mpc)
            res = mpc.step(states, time=t)
            new_states = plant_step(mpc, states, res.inputs, int(substeps))
            for ev in events:
                records += ev.after_step(t, mpc.dt, states, res.inputs, new_states, mpc)
            states = new_states
            for i in range(nr):
                S[i][k + 1] = states[i]
                U[i][k] = res.inputs[i]
                PS[i][k] = res.plan.states[i]
                PU[i][k] = res.plan.inputs[i]
            names.append(res.level_names)
            eqs.append(res.eq_residual)
            ineqs.append(res.ineq_violation)
            setup[k], solve[k], whole[k] = res.setup_time, res.solve_time, res.step_time
            bar.update()
    finally:
        bar.close()
    signals: dict[str, np.ndarray] = {}
    for ev in events:
        signals.update(ev.signals())
    return SimulationResult(
        times=t0 + mpc.dt * np.arange(n_steps + 1),
        dt=mpc.dt,
        robot_types=[m.name for m in mpc.fleet],
        states=S,
        inputs=U,
        plan_states=PS,
        plan_inputs=PU,
        level_names=names,
        eq_residuals=eqs,
        ineq_violations=ineqs,
        events=records,
        setup_time=setup,
        solve_time=solve,
        step_time=whole,
        signals=signals,
        position_indices=[m.position for m in mpc.fleet],
        state_names=[m.state_names for m in mpc.fleet],
    )
