"""Section V-B1: coverage of a square with battery charging requests (Figs. 3 and 4).

Six robots cover the square ``[-20, 20]^2`` (uniform density) with Lloyd's rule,
eq. (24): each robot's target is the centroid of its bounded Voronoi cell,
recomputed every control step from the measured positions. Every robot ``j`` has
a charging station at a corner, ``((2 ((j // 2) mod 2) - 1) 19, (2 (j mod 2) - 1) 19)``,
and a charging task there (a go-to-goal, eq. 21). Priorities, highest first::

    dynamics > input limits > rate limits > coverage > input minimisation > charging

When robot ``j`` needs charging its charging task moves to its own level just
above coverage; the other robots keep covering and their Voronoi cells adapt to
the moving robot, which stays a generator. Robots 0 and 1 need charging.

Two ways to trigger the switch (option ``switch``):

* ``battery`` (the paper's description, default): a :class:`~hompc.sim.Battery`
  per robot drains with time and distance travelled,
  ``q <- q - dt idle_drain - motion_drain ||r(t + dt) - r(t)||``; below the
  threshold the charging task moves above coverage, at the station it recharges.
  Robots 0 and 1 start at 60 %, the others full; the threshold is 30 %. The
  drain rates are tuned so that robots 0 and 1 reach the threshold near 15 s
  (between 14.6 and 15.9 s with the default seed, both fleets); the others stay
  above it for the whole run. See :class:`Parameters`.
* ``fixed`` (the authors' implementation): the same two tasks move above coverage
  at exactly 15 s. The battery is still simulated, with no threshold, so its
  charge can be plotted and compared.

Weighted baseline (``method="weighted"``): the same tasks in one QP; the model
tasks are hard and the task levels get weights ``kappa^-i`` by priority rank
``i`` (coverage 1, input minimisation ``1/kappa``, charging ``1/kappa^2``; squared
in the cost). The weights follow the switch: promoted charging levels share rank
0 and every lower level moves down one rank. See :func:`rank_weights`.

KPIs: ``coverage_cost`` (eq. 22 at 25 s), ``coverage_cost_10s``,
``min_inter_robot_distance_m``, ``switch_times_s`` and ``battery_low_s`` (per
charging robot), ``station_distance_m`` (at 25 s), ``time_to_station_s`` (first
time within the station radius), ``max_centroid_distance_others_m`` (robots that
do not charge, at 25 s), ``coverage_cost_docked_reference`` (eq. 22 after Lloyd's
iteration converges from the final positions with the charging robots held at
their stations: what the others can best do), ``battery_final``, ``max_input_limit_violation`` and
``max_rate_limit_violation`` (applied inputs from rest, and within every plan).

Option ``formulation`` (:data:`~hompc.scenarios.base.FORMULATIONS`):

* ``paper`` (default): coverage and charging written on the planned positions
  (eqs. 21, 24), forward-Euler model (eq. 16), first rate step tied to the last
  applied input, a charging task for every robot, the battery switch, initial
  states from ``numpy.random.default_rng(seed)``.
* ``authors`` (:data:`AUTHORS`): as the authors' code, coverage and charging
  written on the one-step prediction ``F(s_k, u_{k-1})`` (``rows="lookahead"``),
  mid-point unicycle model, first rate step free, charging tasks only for the
  robots that need charging (0 and 1, one shared level at the bottom), the fixed
  switch at 15 s (``switch`` defaults to ``fixed``), and the initial states their
  script draws (:func:`initial_states` with ``initial_draw="authors"``).
  Left out because it changes nothing: their input minimisation writes its rows
  twice.

Any field of :class:`Parameters` passed to :func:`run` overrides what the
formulation sets; an explicit ``switch`` overrides its default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hompc.errors import TaskError
from hompc.models import Omnidirectional, RobotModel, Unicycle
from hompc.mpc import HOMPC, TaskLevel, move_above
from hompc.scenarios import register
from hompc.scenarios.base import (
    FORMULATION,
    METHOD,
    Option,
    Scenario,
    ScenarioResult,
    check_formulation,
    time_to_reach,
)
from hompc.sim import Battery, Event, EventRecord, PriorityChange, SimulationResult, simulate
from hompc.tasks import Coverage, Goal, InputMinimisation
from hompc.voronoi import coverage_cost, voronoi_centroids

__all__ = [
    "Parameters",
    "FLEETS",
    "PAPER",
    "AUTHORS",
    "SWITCHES",
    "CHARGING_TASKS",
    "INITIAL_DRAWS",
    "parameters",
    "stations",
    "initial_states",
    "rank_weights",
    "RankWeights",
    "build",
    "run",
    "coverage_cost_series",
    "CoverageCells",
    "lloyd_reference",
    "SCENARIO",
]

#: The two fleets of the paper, robot types in fleet order.
FLEETS: dict[str, tuple[str, ...]] = {
    "6u": ("unicycle",) * 6,
    "4u2o": ("unicycle",) * 4 + ("omnidirectional",) * 2,
}

#: What the paper says about V-B1 (it gives no numbers for this scenario).
PAPER = {
    "switch_time_s": 15.0,
    "snapshot_times_s": (10.0, 25.0),
    "at_10s": "good coverage of the area; batteries above the charging threshold",
    "at_25s": "the charging stations have been reached by the two robots with low batteries",
    "others": "coverage is still guaranteed by the other four robots",
    "heterogeneous": "robust to robot heterogeneity (Fig. 4)",
}


@dataclass(frozen=True)
class Parameters:
    """V-B1 as in the paper and the reproduction facts; battery values are ours (the paper gives none).

    Attributes:
        seed: seed of the initial-state generator.
        unicycle_box_m, omni_box_m: half-widths of the initial position squares
            (unicycle headings uniform in ``[0, 2 pi)``).
        area: ``(xmin, xmax, ymin, ymax)`` of the covered square [m].
        station_offset_m: stations sit at ``(+-offset, +-offset)``.
        charging_robots: robots whose battery runs low.
        initial_charge: per robot, the charge at 0 s (1 = full).
        threshold: charge below which charging moves above coverage.
        idle_drain_per_s, motion_drain_per_m: drain with time [1/s] and with distance travelled [1/m].
        charge_rate_per_s: recharge at the station [1/s]; slow enough that no robot is full again before 25 s.
        station_radius_m: distance to the station that counts as docked.
        fixed_switch_s: time of the authors' fixed switch.
        tie_first_rate: the rate limits (18) also bind the first planned input to
            the last applied one. On by default: eq. (18) is a limit on the robot's
            input changes. The authors' code left the first step free (``False``);
            here that lets the applied inputs jump by several times the limit from
            one step to the next, and a unicycle whose centroid is beside it then
            chatters in place instead of turning (see notebook 05).
        snapshot_times_s: times of the Fig. 3 / Fig. 4 panels.
        task_rows: ``"state"`` (the paper) or ``"lookahead"`` (the authors' code),
            for coverage and charging; see :mod:`hompc.tasks.goal`.
        charging_tasks: ``"all"`` (every robot carries a charging task, below
            input minimisation) or ``"needed"`` (only ``charging_robots``, on one
            shared level, as the authors' code; the fixed switch moves that level).
        initial_draw: ``"generator"`` (``numpy.random.default_rng(seed)``, robot by
            robot) or ``"authors"`` (the draws of the authors' script; see
            :func:`initial_states`).
    """

    seed: int = 0
    unicycle_box_m: float = 5.0
    omni_box_m: float = 1.0
    area: tuple[float, float, float, float] = (-20.0, 20.0, -20.0, 20.0)
    station_offset_m: float = 19.0
    charging_robots: tuple[int, ...] = (0, 1)
    initial_charge: tuple[float, ...] = (0.6, 0.6, 1.0, 1.0, 1.0, 1.0)
    threshold: float = 0.3
    idle_drain_per_s: float = 0.015
    motion_drain_per_m: float = 0.005
    charge_rate_per_s: float = 0.05
    station_radius_m: float = 0.5
    fixed_switch_s: float = 15.0
    duration_s: float = 25.0
    dt_s: float = 0.1
    horizon: int = 4
    discretisation: str = "euler"
    tie_first_rate: bool = True
    snapshot_times_s: tuple[float, ...] = field(default=(10.0, 25.0))
    task_rows: str = "state"
    charging_tasks: str = "all"
    initial_draw: str = "generator"


#: The values of the ``switch`` option.
SWITCHES = ("battery", "fixed")
#: The values of :attr:`Parameters.charging_tasks`.
CHARGING_TASKS = ("all", "needed")
#: The values of :attr:`Parameters.initial_draw`.
INITIAL_DRAWS = ("generator", "authors")

#: What ``formulation="authors"`` sets (and ``switch`` then defaults to ``fixed``).
AUTHORS: dict = {
    "task_rows": "lookahead",
    "discretisation": "midpoint",
    "tie_first_rate": False,
    "charging_tasks": "needed",
    "initial_draw": "authors",
}


def parameters(formulation: str = "paper", **overrides) -> Parameters:
    """The :class:`Parameters` of a formulation, with ``overrides`` on top (values checked)."""
    base = AUTHORS if check_formulation(formulation, "coverage-charging") == "authors" else {}
    p = Parameters(**{**base, **overrides})
    for value, choices, what in (
        (p.charging_tasks, CHARGING_TASKS, "charging_tasks"),
        (p.initial_draw, INITIAL_DRAWS, "initial_draw"),
    ):
        if value not in choices:
            raise TaskError(f"scenario 'coverage-charging': {what} {value!r} is not one of {', '.join(choices)}")
    return p


def stations(n_robots: int, offset: float = 19.0) -> np.ndarray:
    """Charging station of each robot, (n_r, 2): robot ``j`` at ``((2((j//2) mod 2)-1) o, (2(j mod 2)-1) o)``."""
    j = np.arange(n_robots)
    return offset * np.stack([2 * ((j // 2) % 2) - 1, 2 * (j % 2) - 1], axis=1).astype(float)


def make_fleet(fleet: str, p: Parameters) -> list[RobotModel]:
    """The robot models of ``fleet`` (``"6u"`` or ``"4u2o"``)."""
    models = {"unicycle": lambda: Unicycle(discretisation=p.discretisation), "omnidirectional": Omnidirectional}
    return [models[kind]() for kind in FLEETS[fleet]]


def initial_states(fleet: str, p: Parameters) -> list[np.ndarray]:
    """Seeded initial states, robot by robot: unicycles in ``[-5, 5]^2 x [0, 2 pi)``, omni in ``[-1, 1]^2``.

    ``p.initial_draw == "generator"``: ``numpy.random.default_rng(seed)``, the
    draws in fleet order, so the four unicycles of ``4u2o`` start where the
    first four of ``6u`` do.

    ``p.initial_draw == "authors"``: the draws of the authors' script, from
    numpy's legacy generator seeded with ``seed`` (``numpy.random.RandomState``):
    first two uniform draws per robot (their placeholder coverage targets,
    discarded), then for each unicycle three draws ``(x, y, theta)`` scaled to
    ``[-5, 5]^2 x [0, 2 pi)``, then for each omnidirectional robot two draws
    scaled to ``[-1, 1]^2``.
    """
    if p.initial_draw == "authors":
        legacy = np.random.RandomState(p.seed)
        legacy.random_sample(2 * len(FLEETS[fleet]))
        kinds = FLEETS[fleet]
        uni = [legacy.random_sample(3) * np.array([10.0, 10.0, 2.0 * math.pi]) - np.array([5.0, 5.0, 0.0])
               for k in kinds if k == "unicycle"]  # fmt: skip
        omni = [legacy.random_sample(2) * 2.0 - 1.0 for k in kinds if k == "omnidirectional"]
        drawn = {"unicycle": iter(uni), "omnidirectional": iter(omni)}
        return [next(drawn[k]) for k in kinds]
    rng = np.random.default_rng(p.seed)
    out = []
    for kind in FLEETS[fleet]:
        if kind == "unicycle":
            xy = rng.uniform(-p.unicycle_box_m, p.unicycle_box_m, 2)
            out.append(np.r_[xy, rng.uniform(0.0, 2.0 * math.pi)])
        else:
            out.append(rng.uniform(-p.omni_box_m, p.omni_box_m, 2))
    return out


def rank_weights(levels, kappa: float, charging: set[int]) -> list[TaskLevel]:
    """Weighted-mode weights ``kappa^-rank`` by priority position.

    Ranks count the levels from the top; consecutive levels that hold only
    charging tasks (ids in ``charging``) share one rank, so two robots sent to
    charge are weighted alike whatever the order in which they were promoted.
    """
    out, rank, previous_charging = [], -1, False
    for lev in levels:
        only_charging = all(id(t) in charging for t in lev.tasks)
        if not (only_charging and previous_charging):
            rank += 1
        previous_charging = only_charging
        out.append(TaskLevel(lev.tasks, lev.weights, weight=kappa**-rank, name=lev.name))
    return out


class RankWeights(Event):
    """Keep the weighted-mode level weights at ``kappa^-rank`` after every priority change (runs after the switch)."""

    def __init__(self, kappa: float, charging_tasks) -> None:
        self.kappa = float(kappa)
        self.charging = {id(t) for t in charging_tasks}

    def before_step(self, t, states, mpc) -> list[EventRecord]:
        levels = mpc.levels
        wanted = rank_weights(levels, self.kappa, self.charging)
        if [lev.weight for lev in levels] != [lev.weight for lev in wanted]:
            mpc.levels = wanted
            text = ", ".join(f"{lev.name} {lev.weight:.3g}" for lev in wanted)
            return [EventRecord(t, "weights", f"weights: {text}")]
        return []


@dataclass
class Controller:
    """What :func:`build` returns: the MPC, its tasks and the events of one run."""

    mpc: HOMPC
    coverage: Coverage
    charging: list[Goal]
    battery: Battery
    events: list[Event]
    stations: np.ndarray


def build(method: str, kappa: float, fleet: str, switch: str, p: Parameters) -> Controller:
    """The controller and events of V-B1."""
    if switch not in SWITCHES:
        raise TaskError(f"scenario 'coverage-charging': switch {switch!r} is not one of {', '.join(SWITCHES)}")
    models = make_fleet(fleet, p)
    n = len(models)
    st = stations(n, p.station_offset_m)
    coverage = Coverage(p.area, rows=p.task_rows)
    owners = range(n) if p.charging_tasks == "all" else [j for j in p.charging_robots if j < n]
    charging = [Goal(st[j], robots=[j], name=f"charge {j}", rows=p.task_rows) for j in owners]
    by_robot = dict(zip(owners, charging))
    levels = [TaskLevel((coverage,)), TaskLevel((InputMinimisation(),)), TaskLevel(tuple(charging))]
    mpc = HOMPC(models, levels, horizon=p.horizon, dt=p.dt_s, mode=method, tie_first_rate=p.tie_first_rate)
    if method == "weighted":
        mpc.levels = rank_weights(mpc.levels, kappa, {id(t) for t in charging})
    # the battery is always simulated; with the fixed switch it only records the charge (threshold 0 never fires)
    battery = Battery(
        by_robot,
        above=coverage,
        initial=[p.initial_charge[j] for j in owners],
        threshold=p.threshold if switch == "battery" else 0.0,
        idle_drain=p.idle_drain_per_s,
        motion_drain=p.motion_drain_per_m,
        charge_rate=p.charge_rate_per_s,
        station_radius=p.station_radius_m,
    )
    events: list[Event] = [battery]
    if switch == "fixed":
        switched = mpc.levels
        if p.charging_tasks == "all":
            for j in p.charging_robots:
                switched = move_above(switched, by_robot[j], coverage)
        else:  # the one charging level moves above coverage, as in the authors' code
            switched = [switched[2], switched[0], switched[1]]
        label = f"fixed switch: {', '.join(f'charge {j}' for j in p.charging_robots)} above coverage"
        events.append(PriorityChange(p.fixed_switch_s, switched, label=label))
    if method == "weighted":
        events.append(RankWeights(kappa, charging))
    return Controller(mpc, coverage, charging, battery, events, st)


def coverage_cost_series(sim: SimulationResult, area, cells: list | None = None) -> np.ndarray:
    """The coverage cost of eq. (22) at every sample, (T+1,) [m^4].

    ``cells``: per sample, ``(generators, cells)`` already computed (:class:`CoverageCells`),
    used where the generators are exactly the sample's positions.
    """
    out = []
    for k, P in enumerate(sim.positions):
        known = cells[k] if cells is not None and k < len(cells) else None
        if known is not None and np.array_equal(known[0], P):
            out.append(coverage_cost(P, area, cells=known[1]))
        else:
            out.append(coverage_cost(P, area))
    return np.array(out)


class CoverageCells(Event):
    """Keeps, step by step, the generators and Voronoi cells the coverage task computed.

    The coverage task partitions the measured positions of every step, the positions of
    the run's sample before the step: :func:`coverage_cost_series` reads the cells from
    here instead of computing them a second time (a step whose task did not run, or ran on
    other generators, is computed again there).
    """

    def __init__(self, coverage: Coverage) -> None:
        self.coverage = coverage

    def start(self, mpc, states, t0) -> None:
        self.cells: list = []
        self._seen = None

    def after_step(self, t, dt, states, inputs, new_states, mpc) -> list[EventRecord]:
        cov = self.coverage
        fresh = cov.cells is not self._seen  # the task wrote new cells at this step
        self._seen = cov.cells
        self.cells.append((cov.generators, cov.cells) if fresh else None)
        return []


def lloyd_reference(points: np.ndarray, area, fixed=(), iterations: int = 2000, tol: float = 1e-6) -> np.ndarray:
    """Lloyd's iteration to convergence with the robots in ``fixed`` held in place: a centroidal reference.

    From ``points`` (n, 2), every free point moves to its cell centroid until no
    point moves more than ``tol`` [m]. Returns the final points (n, 2).
    """
    P = np.array(points, dtype=float)
    free = np.setdiff1d(np.arange(P.shape[0]), np.asarray(fixed, dtype=int))
    for _ in range(iterations):
        centroids, _, _ = voronoi_centroids(P, area)
        step = np.max(np.linalg.norm(centroids[free] - P[free], axis=1)) if free.size else 0.0
        P[free] = centroids[free]
        if step < tol:
            break
    return P


def _first_below(times: np.ndarray, values: np.ndarray, level: float) -> float:
    below = np.flatnonzero(values < level)
    return float(times[below[0]]) if below.size else math.nan


def _kpis(sim: SimulationResult, ctl: Controller, switch: str, p: Parameters, cost: np.ndarray) -> dict:
    P = sim.positions
    times = sim.times
    robots = list(p.charging_robots)
    others = [i for i in range(P.shape[1]) if i not in robots]
    charge = sim.signals["battery"]
    if switch == "battery":
        switch_times = {r: next((e.time for e in sim.events if e.kind == "battery low" and e.robot == r), math.nan)
                        for r in robots}  # fmt: skip
    else:
        k = next((e.time for e in sim.events if e.kind == "priority"), math.nan)
        switch_times = {r: k for r in robots}
    centroids, _, _ = voronoi_centroids(P[-1], p.area)
    station_dist = {r: np.linalg.norm(P[:, r] - ctl.stations[r], axis=1) for r in robots}
    k10 = int(round(10.0 / sim.dt))
    input_violation, rate_violation = 0.0, 0.0
    for i, m in enumerate(ctl.mpc.fleet):
        U, plans = sim.inputs[i], sim.plan_inputs[i]
        for V in (U, plans):
            input_violation = max(input_violation, float(np.max(np.maximum(V - m.input_max, m.input_min - V))))
        applied = np.diff(np.vstack([ctl.mpc.initial_inputs[i], U]), axis=0)  # from rest at 0 s
        for dV in (applied, np.diff(plans, axis=1)):
            rate_violation = max(rate_violation, float(np.max(np.maximum(dV - m.rate_max, m.rate_min - dV))))
    return {
        "coverage_cost": float(cost[-1]),
        "coverage_cost_10s": float(cost[k10]),
        "min_inter_robot_distance_m": float(sim.pair_distances()[1].min()),
        "switch_times_s": {str(r): round(float(t), 9) for r, t in switch_times.items()},
        "battery_low_s": {str(r): round(_first_below(times, charge[:, r], p.threshold), 9) for r in robots},
        "station_distance_m": {str(r): float(d[-1]) for r, d in station_dist.items()},
        "time_to_station_s": {str(r): time_to_reach(times, d, p.station_radius_m) for r, d in station_dist.items()},
        "max_centroid_distance_others_m": float(np.max(np.linalg.norm(P[-1, others] - centroids[others], axis=1))),
        "coverage_cost_docked_reference": float(coverage_cost(lloyd_reference(P[-1], p.area, robots), p.area)),
        "battery_final": [float(q) for q in charge[-1]],
        "max_input_limit_violation": max(input_violation, 0.0),
        "max_rate_limit_violation": max(rate_violation, 0.0),
    }


def _snapshots(sim: SimulationResult, area, times_s) -> dict:
    out = {}
    for t in times_s:
        k = int(round(t / sim.dt))
        P = sim.positions[k]
        centroids, cells, _ = voronoi_centroids(P, area)
        out[float(t)] = {"step": k, "generators": P, "centroids": centroids, "cells": cells}
    return out


def run(
    method: str = "hierarchical",
    kappa: float = 10.0,
    fleet: str = "6u",
    switch: str | None = "auto",
    progress: bool = False,
    formulation: str = "paper",
    initial: list | None = None,
    events=(),
    closed_loop_only: bool = False,
    **overrides,
) -> ScenarioResult:
    """Run V-B1 in a ``formulation`` (see the module docstring).

    Args:
        switch: ``"battery"`` or ``"fixed"``; ``"auto"`` (or ``None``) is ``battery``
            in the paper's formulation and ``fixed`` in the authors'.
        initial: per robot, the initial state; default :func:`initial_states`.
        events: extra :class:`~hompc.sim.Event` objects, run after the scenario's own.
        closed_loop_only: build the controller and run the closed loop, nothing after it: the
            result has no KPIs and no extras (what ``bench authors`` times).
        overrides: fields of :class:`Parameters` (e.g. ``seed=3``, ``threshold=0.25``).
    """
    p = parameters(formulation, **overrides)
    if switch in (None, "auto"):
        switch = "fixed" if formulation == "authors" else "battery"
    ctl = build(method, kappa, fleet, switch, p)
    start = initial_states(fleet, p) if initial is None else [np.asarray(x, dtype=float) for x in initial]
    cells = CoverageCells(ctl.coverage)
    sim = simulate(ctl.mpc, start, p.duration_s, events=[*ctl.events, *events, cells], progress=progress)
    options = {
        "method": method,
        "kappa": kappa if method == "weighted" else None,
        "fleet": fleet,
        "switch": switch,
        "formulation": formulation,
    }
    if closed_loop_only:
        return ScenarioResult("coverage-charging", options, p, sim, {}, {})
    cost = coverage_cost_series(sim, p.area, cells.cells)
    sim.signals["coverage_cost"] = cost
    kpis = _kpis(sim, ctl, switch, p, cost)
    extras = {
        "area": p.area,
        "stations": ctl.stations,
        "charging_robots": p.charging_robots,
        "threshold": p.threshold,
        "coverage_cost": cost,
        "snapshots": _snapshots(sim, p.area, p.snapshot_times_s),
    }
    return ScenarioResult("coverage-charging", options, p, sim, kpis, extras)


SCENARIO = register(
    Scenario(
        name="coverage-charging",
        section="V-B1",
        summary="six robots cover a square; robots 0 and 1 leave to charge (Figs. 3, 4)",
        options=(
            METHOD,
            Option("kappa", 10.0, kind=float, help="weighted mode: level weights kappa^-rank"),
            Option("fleet", "6u", tuple(FLEETS), help="6u: six unicycles (Fig. 3); 4u2o: four unicycles + two omni"),
            Option(
                "switch",
                "auto",
                ("auto", *SWITCHES),
                help="battery threshold (paper) or fixed 15 s (code); auto: battery, fixed with --formulation authors",
            ),
            FORMULATION,
        ),
        runner=lambda method, kappa, fleet, switch, formulation: run(
            method, kappa, fleet, switch, formulation=formulation
        ),
    )
)
