"""Beyond the paper: an antipodal circle swap, a coupled fleet that must avoid itself.

``N`` robots start evenly spaced on a circle of radius ``R = max(3, 0.25 N)`` m centred at
the origin. A seeded jitter moves each angle by at most 2 degrees (uniform in
``[-2, 2]`` degrees, ``default_rng(seed)``), so the symmetry is not exact. The goal of
each robot is its antipode, minus its start: every straight path crosses the centre.
Fleets: ``omni`` (all omnidirectional) or ``mixed`` (robot ``i`` a unicycle for even ``i``,
omnidirectional for odd ``i``; a unicycle starts facing its goal and plans with the
mid-point model). MPC at 20 Hz (``dt = 0.05`` s, Fig. 7's rate), ``n_c = 4``, plant as in
the other scenarios (10 Euler sub-steps of the continuous model); the rate limits also tie
the first planned input to the last applied one. Default duration
``2 R / (2 m/s) + 10 s``.

Priorities, highest first (``method="hierarchical"``)::

    dynamics > input limits > input-rate limits              (the model levels)
    > terminal rest                                           (remedy 1: safety)
    > collision avoidance: every pair, d_s = 0.5 m            (steps 1..n_c - 1; step n_c is step n_c - 1)
    > approach heading: unicycles within 2 m of their goal    (remedy 4: no orbit)
    > goal of robot 0 > goal of robot 1 > ... > goal of robot N-1   (remedy 2: no deadlock; mixed fleet)
    > goal heading: unicycles farther than 2 m                (remedy 3: a stopped unicycle turns)
    > input minimisation

Each goal is the goal on every horizon step. The omni fleet has one goal level for all
robots instead of the robot order, and no heading levels (they act on unicycles only).
The issue's hierarchy is the model levels, collision avoidance, one goal level for all
robots, then input minimisation. On this swap it lets robots collide, and the mixed fleet
deadlocks. The remedies below fix both, each inside the hierarchy.

**Remedy 1, terminal rest: the collision level stays feasible.** With ``|v| <= 5`` m/s
and rate limits of 0.95 per step a robot needs six steps to brake from full speed, more
than the horizon of four. A plan then runs at full speed into a crowd it sees only
0.2 s ahead. The collision level becomes infeasible (its slack is positive), and the
plant comes closer than ``d_s``: 0.31 m at N = 10 omni. The level
:class:`~hompc.tasks.motion.TerminalRest`, above collision avoidance, makes every plan end
at rest: the inputs that move each robot are zero at the last horizon step. That is
recursive feasibility. Suppose step ``t``'s plan is collision-free and ends at rest. Step
``t + 1``'s nominal (the plan shifted by one step, the last input repeated) then stays at
rest after the plan's last point. For an omnidirectional robot the plant is the model, so
that nominal is exactly the old plan's path, collision-free. The linearised rows accept it
with ``x~ = 0``, because the Taylor form is exact at the nominal. So do the levels above:
the old plan met the limits and rates, and the repeated rest input changes by nothing. So
the collision level is feasible again, step after step, from a feasible start at rest
(measured: its slack stays below 3e-8, round-off). Terminal rest is itself feasible from rest and
stays so, for the same reason. It must sit above collision avoidance: below it could not
restrict the plans that collision avoidance accepts. Its price is speed. A plan that stops
within four steps starts at most ``3 x 0.95 = 2.85`` m/s per axis. With it the last planned
position equals the one before it, so the collision rows of step ``n_c`` would repeat those
of step ``n_c - 1`` exactly. They are left out: repeated active rows are degenerate, and
quadprog's active set cycled on them (one level QP of a 4-robot mixed swap took 17 million
iterations, 60 s).

**Unicycles: a margin for the model error.** A unicycle's plan is the linearised
prediction of its mid-point model; the plant is the continuous model. The first planned
position and the plant's differ by at most ``e_u``. The bound is
:func:`position_error_bound`, 5.2 mm with the default limits. It has two parts: the
second-order terms of the linearisation, for input changes bounded by the rate limits; and
the mid-point model against the 10 Euler sub-steps. The rows of pair ``(i, j)`` therefore
ask for ``d_s + e_i + e_j``, with ``e = 0`` for an omnidirectional robot (its model is
exact). The plant then keeps ``d_s`` wherever the plan's first step keeps its rows.
Recursive feasibility is no longer exact for unicycles (the shifted plan is re-rolled
through the nonlinear model). The collision level then shows slack up to about 1e-3 (row
units, m^2), which the margin covers.

**Remedy 2, robot-ordered goals: no deadlock.** With one goal level for all robots, a
mixed swap meets in the centre and stays there: each robot's way is blocked by others,
and the least-squares goal has nowhere to go. No robot reached its goal at N = 10, 16 and
20 (terminal rest on). Strict priorities between robots are a remedy that only a hierarchy
offers. Robot 0's goal is solved first, with every other robot free to make room
(collision avoidance, above, still binds them all). Robot 1 then gets the best it can
without worsening robot 0, and so on down the order. Every conflict is settled by the order,
so no symmetric standoff can form. What is left is a lower robot held up behind a higher
one: an omnidirectional robot slides around it, and a unicycle needs remedies 3 and 4.
The omni fleet does not stall with one shared goal level. With terminal rest every robot
reached its goal in all 17 measured runs (N = 4 to 30, seeds 0 to 4), and sooner than in
robot order: 4.4 s against 7.7 s at N = 20, where the lower robots wait. N goal levels
also cost N level QPs per step. So ``goal_order="auto"`` (the default) shares the goal
level for the omni fleet and orders it for the mixed one; ``"robot-ordered"`` and
``"shared"`` force either.

**Remedy 3, goal heading for unicycles far from their goal.** While a unicycle is at rest,
its position does not depend on ``omega`` to first order. The goal level therefore cannot
see that turning would help, and a unicycle that was pushed back and stopped facing the
wrong way stays stopped. Without this level, 5 of 20 mixed runs (N = 8 to 20) left one
or two robots 6 to 8 m from their goals. :class:`~hompc.tasks.motion.GoalHeading`, just
above input minimisation, turns it towards its goal. If a neighbour closer than
``d_s + 0.1`` m blocks that direction, it turns to the nearest open direction instead
(clockwise on a tie), so a unicycle behind a robot parked on its path can drive around it. The level uses only what
the goal levels leave free (``omega`` of a robot at rest, the last step's ``omega``), so
it costs the goals nothing.

**Remedy 4, approach heading: no orbit.** A unicycle that passes beside its goal turns at
its full 1 rad/s and keeps driving. The goal on every step makes that myopically best, so
it circles the goal on a slowly shrinking spiral. One robot of a 20-robot mixed swap was
still 0.1 m off after 25 s. Within 2 m of its goal a unicycle gets the heading level
*above* the goals. If it faces more than 0.5 rad away from the goal (or from the open
direction), its moving input ``v`` is also held at zero: it stops, turns in place, then
drives in. It has no rows within 1 cm of the goal, where the bearing is noise. That is
where the unicycle stops (final errors below 1 cm). Facing away from the target heading counts
as facing it (``approach_reverse``): the goal level may drive a unicycle backwards, and one that
backs towards its goal keeps backing in instead of stopping at 2 m to turn by pi (2.5 s at
1 rad/s). In the 50-robot mixed swap (seed 0) a robot low in the goal order, pushed back most of
the way to its start, lost those 2.5 s: with the goal levels solved on their regions
(:func:`hompc.hqp.components.solve_sparse_level`) it came in at 22.6 s, after the default
duration. With ``approach_reverse`` the last robot of seeds 0 to 3 comes in at 20.25, 18.3, 20.95
and 16.75 s.

Weighted baseline (``method="weighted"``): the same tasks, with one goal task for all
robots, in one QP. The model levels are hard. The task at position ``p`` of (terminal rest,
collision avoidance, approach heading, goal, goal heading, input minimisation; the heading
levels only with unicycles) weighs ``kappa^-p``, squared in the cost.

KPIs, from the plant at every control step (0.05 s): ``min_inter_robot_distance_m`` (the
start included), ``goals_reached`` (robots within 0.1 m of their goal at the end),
``time_all_goals_s`` (first sample at which every robot is within 0.1 m of its goal;
``None`` if never), ``max_final_goal_error_m``, and the largest slack of the collision
level (``max_collision_slack``, the norm of its rows' violation; ``collision_slack`` in
the signals, per step). ``goals_reachable`` counts the robots whose goal is at least
``d_s + 2 x 0.1`` m from every other goal: two goals closer than that cannot both be
reached while the robots keep ``d_s``. The 2-degree jitter makes such pairs from about
``N = 80`` on (13 pairs at ``N = 100``, seed 0), so there ``goals_reached`` cannot reach ``N``;
``reachable_goals_reached`` counts the others. Strict priority is checked after every
step (:class:`~hompc.sim.PriorityCheck`): ``priority_checked_steps``, ``priority_failed_steps``.
``timing`` adds to the other scenarios' keys the whole MPC step,
measured state to applied input, over every step of the run: ``step_median_ms``,
``step_p95_ms``, ``step_max_ms``, ``rtf_median``, ``rtf_p95``, ``rtf_max`` (step time / dt)
and ``peak_rss_mb`` (the process's peak resident memory).

Bad input has a defined behaviour. Starts closer than ``d_s``, or on top of each other,
make the collision level infeasible at first; its slack is in the report, the run goes
on, and the level separates them (within 0.2 s in the tests). Coincident robots have no
gradient; :class:`~hompc.tasks.CollisionAvoidance` gives each coincident pair a fixed
direction to separate along. A goal inside another robot's keep-out disc, or a shared
goal, leaves the lower-priority robot as close as collision avoidance lets it (with one
shared goal level, both robots stop short of it). ``N = 1``
has no pair, and its distance KPIs are ``None``. An unknown fleet or goal order, ``N < 1``,
or a malformed ``starts``/``goals`` override is a ``TaskError`` naming the option and the
choices.
"""

from __future__ import annotations

import math
import resource
from dataclasses import dataclass

import numpy as np

from hompc.errors import TaskError
from hompc.models import Omnidirectional, RobotModel, Unicycle
from hompc.mpc import HOMPC, TaskLevel
from hompc.scenarios import register
from hompc.scenarios.base import METHOD, Option, Scenario, ScenarioResult
from hompc.sim import PriorityCheck, SimulationResult, simulate
from hompc.tasks import CollisionAvoidance, Goal, InputMinimisation
from hompc.tasks.motion import GoalHeading, TerminalRest

__all__ = [
    "Parameters",
    "FLEETS",
    "GOAL_ORDERS",
    "radius",
    "start_positions",
    "make_fleet",
    "initial_states",
    "position_error_bound",
    "collision_tasks",
    "build",
    "kpis",
    "SwapResult",
    "run",
    "SCENARIO",
]

#: The fleets: robot ``i``'s type.
FLEETS = ("omni", "mixed")
#: One goal level per robot in robot order, one goal level for all, or ``auto``: shared for
#: an all-omnidirectional fleet, robot-ordered with unicycles (see the module docstring).
GOAL_ORDERS = ("auto", "robot-ordered", "shared")


@dataclass(frozen=True)
class Parameters:
    """The circle swap (beyond the paper; the values are ours).

    Attributes:
        n_robots: ``N``, at least 1.
        fleet: ``"omni"`` or ``"mixed"`` (even robots unicycles).
        seed: seed of the angular jitter.
        jitter_deg: the jitter is uniform in ``[-jitter_deg, jitter_deg]`` degrees.
        radius_m: circle radius; ``None`` gives ``max(3, 0.25 N)``.
        starts: override of the start positions, ``N`` pairs ``(x, y)`` [m] (bad-input tests).
        goals: override of the goals, ``N`` pairs [m]; default the antipodes of the starts.
        safety_distance_m: ``d_s`` of collision avoidance.
        terminal_rest: remedy 1 (a level above collision avoidance).
        goal_order: ``"robot-ordered"`` (remedy 2), ``"shared"``, or ``"auto"``: shared for
            the omni fleet, robot-ordered for the mixed one (:attr:`goal_levels`).
        goal_heading: remedy 3, the heading level below the goals (unicycles only).
        heading_clearance_m: for both heading levels, a neighbour closer than ``d_s`` plus
            this blocks the directions towards it.
        approach_heading_m: remedy 4, the heading level above the goals for unicycles within
            this distance of their goal; 0 turns it off (the lower level then covers all).
        approach_stop_angle: in the approach, a unicycle facing farther than this from its
            target heading [rad] also holds ``v = 0`` (turns in place); ``None``: never.
        approach_near_m: the approach level has no rows this close to the goal.
        approach_reverse: in the approach, facing away from the target heading is as good as
            facing it: a unicycle backing towards its goal keeps backing in.
        model_error_margin: widen the pairs with unicycles by :func:`position_error_bound`.
        speed_limit_mps: a tighter speed bound in every robot's input limits (``|v|``, and
            ``|vx|``, ``|vy|`` of an omnidirectional robot); ``None`` keeps the models' 5 m/s.
            A variant measured against terminal rest, off by default.
        duration_s: ``None`` gives ``2 R / cruise_speed_mps + settle_s``.
        reach_tolerance_m: a robot within this distance of its goal has reached it.
    """

    n_robots: int = 20
    fleet: str = "omni"
    seed: int = 0
    jitter_deg: float = 2.0
    radius_m: float | None = None
    starts: tuple | None = None
    goals: tuple | None = None
    safety_distance_m: float = 0.5
    terminal_rest: bool = True
    goal_order: str = "auto"
    goal_heading: bool = True
    heading_clearance_m: float = 0.1
    approach_heading_m: float = 2.0
    approach_stop_angle: float | None = 0.5
    approach_reverse: bool = True
    approach_near_m: float = 0.01
    model_error_margin: bool = True
    speed_limit_mps: float | None = None
    dt_s: float = 0.05
    horizon: int = 4
    substeps: int = 10
    tie_first_rate: bool = True
    linearisation: str = "taylor"
    duration_s: float | None = None
    cruise_speed_mps: float = 2.0
    settle_s: float = 10.0
    reach_tolerance_m: float = 0.1
    sigma: float = 1e-6

    def __post_init__(self) -> None:
        n = self.n_robots
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise TaskError(f"scenario 'circle-swap': robots must be an integer >= 1, got {n!r}")
        if self.fleet not in FLEETS:
            raise TaskError(f"scenario 'circle-swap': fleet {self.fleet!r} is not one of {', '.join(FLEETS)}")
        if self.goal_order not in GOAL_ORDERS:
            raise TaskError(
                f"scenario 'circle-swap': goal_order {self.goal_order!r} is not one of {', '.join(GOAL_ORDERS)}"
            )
        for name in ("starts", "goals"):
            value = getattr(self, name)
            if value is not None:
                arr = np.asarray(value, dtype=float)
                if arr.shape != (n, 2) or not np.all(np.isfinite(arr)):
                    raise TaskError(
                        f"scenario 'circle-swap': {name} must be {n} finite (x, y) pairs, one per robot; "
                        f"got shape {arr.shape}"
                    )
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise TaskError(f"scenario 'circle-swap': duration must be positive, got {self.duration_s!r}")

    @property
    def goal_levels(self) -> str:
        """The goal order in use: ``goal_order``, with ``auto`` resolved by the fleet."""
        if self.goal_order != "auto":
            return self.goal_order
        return "shared" if self.fleet == "omni" else "robot-ordered"

    @property
    def radius(self) -> float:
        """``R`` [m]."""
        return radius(self.n_robots) if self.radius_m is None else float(self.radius_m)

    @property
    def duration(self) -> float:
        """The simulated time [s]."""
        if self.duration_s is not None:
            return float(self.duration_s)
        return 2.0 * self.radius / self.cruise_speed_mps + self.settle_s


def radius(n_robots: int) -> float:
    """``R = max(3, 0.25 N)`` [m]: neighbours on the circle at least ``2 pi R / N >= 1.57`` m apart."""
    return max(3.0, 0.25 * n_robots)


def start_positions(p: Parameters) -> np.ndarray:
    """(N, 2) starts: angle ``2 pi i / N`` plus the seeded jitter, on the circle of radius ``R``."""
    if p.starts is not None:
        return np.asarray(p.starts, dtype=float).copy()
    rng = np.random.default_rng(p.seed)
    jitter = np.deg2rad(rng.uniform(-p.jitter_deg, p.jitter_deg, p.n_robots))
    angle = 2.0 * np.pi * np.arange(p.n_robots) / p.n_robots + jitter
    return p.radius * np.column_stack([np.cos(angle), np.sin(angle)])


def goal_positions(p: Parameters) -> np.ndarray:
    """(N, 2) goals: the antipodes of the starts, unless overridden."""
    if p.goals is not None:
        return np.asarray(p.goals, dtype=float).copy()
    return -start_positions(p)


def make_fleet(p: Parameters) -> list[RobotModel]:
    """The robot models: all omnidirectional, or (``mixed``) unicycles (mid-point model) at even indices."""
    v = p.speed_limit_mps

    def omni() -> Omnidirectional:
        return Omnidirectional() if v is None else Omnidirectional(input_min=(-v, -v), input_max=(v, v))

    def unicycle() -> Unicycle:
        if v is None:
            return Unicycle(discretisation="midpoint")
        return Unicycle(discretisation="midpoint", input_min=(-v, -1.0), input_max=(v, 1.0))

    if p.fleet == "omni":
        return [omni() for _ in range(p.n_robots)]
    return [unicycle() if i % 2 == 0 else omni() for i in range(p.n_robots)]


def initial_states(p: Parameters, fleet: list[RobotModel] | None = None) -> list[np.ndarray]:
    """Start states: the positions, and for a unicycle the heading towards its goal (0 if on it)."""
    fleet = make_fleet(p) if fleet is None else fleet
    starts, goals = start_positions(p), goal_positions(p)
    out = []
    for model, s, g in zip(fleet, starts, goals):
        if "theta" in model.state_names:
            d = g - s
            out.append(np.r_[s, math.atan2(d[1], d[0]) if np.any(d) else 0.0])
        else:
            out.append(s.copy())
    return out


def position_error_bound(model: RobotModel, dt: float, substeps: int = 10, tie_first_rate: bool = True) -> float:
    """Bound on ``||plant position - planned position||`` after one control step [m].

    * Omnidirectional: 0. The model ``s+ = s + dt u`` is linear and the plant integrates
      ``f = u`` exactly.
    * Unicycle with the mid-point model ``p+ = p + dt v e(theta + dt omega / 2)``, with
      ``e(phi) = (cos phi, sin phi)``. The planned first position is that model
      linearised at the nominal ``(v_bar, omega_bar)``. Its error for input changes
      ``(dv, domega)`` is at most ``dt (|v_bar| dphi^2 / 2 + |dv| dphi)``, with
      ``dphi = dt |domega| / 2``. With the first step tied to the last applied input
      (and the nominal one rate step away from it), ``|dv| <= 2 dv_max`` and
      ``|domega| <= 2 domega_max``; both are also at most the width of the input range.
      The plant's ``n`` Euler sub-steps differ from the mid-point step by at most
      ``|v| |omega| dt^2 / (2 n) + |v| omega^2 dt^3 / 8``.

    Raises:
        TaskError: a model other than these two, or a unicycle with the Euler model.
    """
    if isinstance(model, Omnidirectional):
        return 0.0
    if not isinstance(model, Unicycle) or model.discretisation != "midpoint":
        raise TaskError(
            f"position_error_bound: no bound for {model!r}; known: Omnidirectional, Unicycle(discretisation='midpoint')"
        )
    v_max = float(max(abs(model.input_min[0]), abs(model.input_max[0])))
    w_max = float(max(abs(model.input_min[1]), abs(model.input_max[1])))
    width_v = float(model.input_max[0] - model.input_min[0])
    width_w = float(model.input_max[1] - model.input_min[1])
    rate_v = float(max(abs(model.rate_min[0]), abs(model.rate_max[0])))
    rate_w = float(max(abs(model.rate_min[1]), abs(model.rate_max[1])))
    dv = min(2.0 * rate_v, width_v) if tie_first_rate else width_v
    dw = min(2.0 * rate_w, width_w) if tie_first_rate else width_w
    dphi = 0.5 * dt * dw
    linearisation = dt * (v_max * dphi**2 / 2.0 + dv * dphi)
    plant = v_max * w_max * dt**2 / (2.0 * substeps) + v_max * w_max**2 * dt**3 / 8.0
    return linearisation + plant


def collision_tasks(fleet: list[RobotModel], p: Parameters) -> tuple[CollisionAvoidance, ...]:
    """Collision avoidance for every pair, as one task per distinct pair distance.

    Pair ``(i, j)`` keeps ``d_s + e_i + e_j`` with ``e`` from :func:`position_error_bound`
    (``e = 0`` everywhere without ``model_error_margin``). The omni fleet has one task.

    With terminal rest the rows cover the states ``1..n_c - 1``: the last state equals the one
    before it (its moving inputs are zero), so its rows would repeat those of step ``n_c - 1``
    exactly. Repeated active rows are degenerate: quadprog's active set can cycle on them
    (one level QP of the mixed swap took 17 million iterations, 60 s).
    """
    n = len(fleet)
    steps = list(range(1, p.horizon)) if p.terminal_rest and p.horizon > 1 else None
    if n < 2:
        return (CollisionAvoidance(p.safety_distance_m, pairs=np.zeros((0, 2), dtype=int), steps=steps),)
    if p.model_error_margin:
        e = np.array([position_error_bound(m, p.dt_s, p.substeps, p.tie_first_rate) for m in fleet])
    else:
        e = np.zeros(n)
    i, j = np.triu_indices(n, k=1)
    need = np.round(p.safety_distance_m + e[i] + e[j], 12)
    tasks = []
    for value in np.unique(need):
        at = need == value
        name = "collision avoidance" if value == p.safety_distance_m else f"collision avoidance {value * 1e3:.1f} mm"
        tasks.append(
            CollisionAvoidance(
                float(value),
                pairs=np.stack([i[at], j[at]], axis=1),
                linearisation=p.linearisation,
                steps=steps,
                name=name,
            )
        )
    return tuple(tasks)


def build(method: str, kappa: float, p: Parameters) -> tuple[HOMPC, dict]:
    """The controller and its tasks by role (``rest``, ``collision``, ``goals``, ``heading``, ``inputs``)."""
    fleet = make_fleet(p)
    goals = goal_positions(p)
    collision = collision_tasks(fleet, p)
    has_unicycle = any("theta" in m.state_names for m in fleet)
    approach = has_unicycle and p.approach_heading_m > p.approach_near_m
    blocking = p.safety_distance_m + p.heading_clearance_m
    tasks: dict = {
        "rest": TerminalRest() if p.terminal_rest else None,
        "collision": collision,
        "approach": (
            GoalHeading(
                goals,
                blocking_distance=blocking,
                near=p.approach_near_m,
                far=p.approach_heading_m,
                stop_angle=p.approach_stop_angle,
                reverse=p.approach_reverse,
                name="approach heading",
            )
            if approach
            else None
        ),
        "heading": (
            GoalHeading(goals, blocking_distance=blocking, near=p.approach_heading_m if approach else 0.05)
            if p.goal_heading and has_unicycle
            else None
        ),
        "inputs": InputMinimisation(),
    }
    if method == "hierarchical" and p.goal_levels == "robot-ordered":
        tasks["goals"] = tuple(Goal(goals[i], robots=[i], name=f"goal {i}") for i in range(p.n_robots))
    else:
        tasks["goals"] = (Goal(goals, name="goal"),)
    levels: list[TaskLevel] = []
    if tasks["rest"] is not None:
        levels.append(TaskLevel((tasks["rest"],)))
    levels.append(TaskLevel(collision, name="collision avoidance"))
    if tasks["approach"] is not None:
        levels.append(TaskLevel((tasks["approach"],)))
    levels += [TaskLevel((g,)) for g in tasks["goals"]]
    if tasks["heading"] is not None:
        levels.append(TaskLevel((tasks["heading"],)))
    levels.append(TaskLevel((tasks["inputs"],)))
    if method == "weighted":
        levels = [
            TaskLevel(lev.tasks, lev.weights, weight=kappa**-rank, name=lev.name) for rank, lev in enumerate(levels)
        ]
    mpc = HOMPC(
        fleet,
        levels,
        horizon=p.horizon,
        dt=p.dt_s,
        mode=method,
        tie_first_rate=p.tie_first_rate,
        sigma=p.sigma,
    )
    return mpc, tasks


def collision_slack(sim: SimulationResult) -> np.ndarray:
    """(T,) the collision level's inequality violation (norm of its rows' slack) at each step."""
    return sim.level_series("collision avoidance")[1]


def reachable_goals(p: Parameters) -> np.ndarray:
    """(N,) whether robot ``i``'s goal is at least ``d_s + 2 reach_tolerance`` from every other goal.

    Two goals closer than that cannot both be reached while their robots keep ``d_s`` apart.
    """
    goals = goal_positions(p)
    if goals.shape[0] < 2:
        return np.ones(goals.shape[0], dtype=bool)
    G = np.linalg.norm(goals[:, None] - goals[None], axis=-1)
    np.fill_diagonal(G, np.inf)
    return G.min(axis=1) >= p.safety_distance_m + 2 * p.reach_tolerance_m


def kpis(sim: SimulationResult, p: Parameters) -> dict:
    """The KPIs of the swap (see the module docstring)."""
    goals = goal_positions(p)
    error = np.linalg.norm(sim.positions - goals[None], axis=-1)  # (T+1, N)
    inside = np.all(error <= p.reach_tolerance_m, axis=1)
    first = np.flatnonzero(inside)
    out = {
        "min_inter_robot_distance_m": None,
        "initial_min_inter_robot_distance_m": None,
        "goals_reached": int(np.count_nonzero(error[-1] <= p.reach_tolerance_m)),
        "robots": int(p.n_robots),
        "time_all_goals_s": float(sim.times[first[0]]) if first.size else None,
        "max_final_goal_error_m": float(error[-1].max()),
    }
    reachable = reachable_goals(p)
    out["goals_reachable"] = int(np.count_nonzero(reachable))
    out["reachable_goals_reached"] = int(np.count_nonzero(reachable & (error[-1] <= p.reach_tolerance_m)))
    if p.n_robots > 1:
        _, D = sim.pair_distances()
        out["min_inter_robot_distance_m"] = float(D.min())
        out["initial_min_inter_robot_distance_m"] = float(D[0].min())
    ok = sim.signals.get("priority_ok")
    if ok is not None:
        out["priority_checked_steps"] = int(np.count_nonzero(np.isfinite(ok)))
        out["priority_failed_steps"] = int(np.count_nonzero(ok == 0))
    slack = collision_slack(sim)
    out["max_collision_slack"] = float(np.nanmax(slack)) if slack.size else 0.0
    out["steps_with_collision_slack"] = int(np.count_nonzero(slack > 1e-6))
    return out


class SwapResult(ScenarioResult):
    """A :class:`~hompc.scenarios.base.ScenarioResult` whose ``timing`` has the step percentiles and RTF."""

    @property
    def timing(self) -> dict:
        """The base timing plus the whole step over every step of the run (see the module docstring)."""
        out = dict(super().timing)
        step = np.asarray(self.sim.step_time, dtype=float)
        dt = float(self.sim.dt)
        ms = {"median": np.median(step), "p95": np.percentile(step, 95), "max": np.max(step)}
        for key, value in ms.items():
            out[f"step_{key}_ms"] = 1e3 * float(value)
        for key, value in ms.items():
            out[f"rtf_{key}"] = float(value) / dt
        out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        return out

    def summary(self) -> str:
        t = self.timing
        return (
            super().summary() + f"\n  step: median {t['step_median_ms']:.2f} ms, p95 {t['step_p95_ms']:.2f} ms, max "
            f"{t['step_max_ms']:.2f} ms; RTF median {t['rtf_median']:.3g}, p95 {t['rtf_p95']:.3g}, max "
            f"{t['rtf_max']:.3g}; peak RSS {t['peak_rss_mb']:.0f} MB"
        )


def run(method: str = "hierarchical", kappa: float = 10.0, progress: bool = False, **overrides) -> SwapResult:
    """Run the swap; ``overrides`` replace fields of :class:`Parameters` (``n_robots=10``, ``fleet="mixed"``, ...)."""
    p = Parameters(**overrides)
    mpc, tasks = build(method, kappa, p)
    check = [PriorityCheck()] if method == "hierarchical" else []
    sim = simulate(
        mpc, initial_states(p, list(mpc.fleet)), p.duration, substeps=p.substeps, events=check, progress=progress
    )
    sim.signals["collision_slack"] = collision_slack(sim)
    options = {
        "method": method,
        "robots": p.n_robots,
        "fleet": p.fleet,
        "seed": p.seed,
        "kappa": kappa if method == "weighted" else None,
        "goal_order": p.goal_levels if method == "hierarchical" else "shared",
    }
    extras = {
        "starts": start_positions(p),
        "goals": goal_positions(p),
        "radius_m": p.radius,
        "levels": [lev.name for lev in mpc.all_levels],
        "pair_distances_m": {t.name: t.distance for t in tasks["collision"]},
    }
    return SwapResult("circle-swap", options, p, sim, kpis(sim, p), extras)


SCENARIO = register(
    Scenario(
        name="circle-swap",
        section="beyond",
        summary="beyond the paper: N robots swap to their antipodes on a circle, all pairs avoid each other",
        options=(
            METHOD,
            Option("robots", 20, kind=int, help="number of robots N >= 1; circle radius max(3, 0.25 N) m"),
            Option("fleet", "omni", FLEETS, help="all omnidirectional, or unicycles and omni alternating"),
            Option("seed", 0, kind=int, help="seed of the angular jitter (at most 2 degrees)"),
            Option("kappa", 10.0, kind=float, help="weighted mode: the task at position p weighs kappa^-p"),
            Option("goal_order", "auto", GOAL_ORDERS, help="goal levels: auto = shared (omni), robot-ordered (mixed)"),
        ),
        runner=lambda method, robots, fleet, seed, kappa, goal_order: run(
            method, kappa, n_robots=robots, fleet=fleet, seed=seed, goal_order=goal_order
        ),
    )
)
