"""The HO-MPC of Section III-B: plan consistency, priorities, behaviour claims, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hompc import Task
from hompc.errors import TaskError
from hompc.models import Omnidirectional, Unicycle
from hompc.mpc import HOMPC, TaskLevel, move_above, move_into
from hompc.sim import simulate
from hompc.tasks import (
    CentroidVelocity,
    CollisionAvoidance,
    Dynamics,
    FleetTask,
    Formation,
    Goal,
    InputMinimisation,
    StateGoal,
)

DT = 0.1


def _mixed_fleet(discretisation: str = "euler"):
    return [Unicycle(discretisation=discretisation)] * 3 + [Omnidirectional()] * 2


def _circle_swap():
    """Five robots on a 3 m circle heading for the opposite point (paths cross in the centre)."""
    ang = np.linspace(0, 2 * np.pi, 6)[:5]
    P = 3 * np.column_stack([np.cos(ang), np.sin(ang)])
    states = [np.r_[P[i], ang[i] + np.pi] for i in range(3)] + [P[3], P[4]]
    return states, -P


def test_applied_input_is_the_first_input_of_the_plan():
    """u_0 = u_bar_0 + u~_0 is returned, and the plan starts at the measured state."""
    states, goals = _circle_swap()
    mpc = HOMPC(_mixed_fleet(), [Goal(goals), InputMinimisation()])
    res = mpc.step(states)
    for i in range(5):
        np.testing.assert_allclose(res.inputs[i], res.plan.inputs[i][0])
        np.testing.assert_allclose(res.plan.states[i][0], states[i])
        lay = mpc.layout
        np.testing.assert_allclose(res.plan.inputs[i], res.nominal.inputs[i] + res.x[lay.input_columns(i)[0]])
        np.testing.assert_array_equal(
            res.plan.states[i][1:], res.nominal.states[i][1:] + res.x[lay.state_columns(i)[0]]
        )
    # the step's time covers its parts: setup, solve, and reading the plan from the solution
    assert res.step_time >= res.setup_time + res.solve_time > 0


def test_plan_states_follow_the_linearised_dynamics_and_nearly_the_nonlinear_ones():
    """The plan satisfies eq. (2) exactly and the nonlinear model up to the second-order linearisation error."""
    fleet = _mixed_fleet()
    states, goals = _circle_swap()
    mpc = HOMPC(fleet, [Goal(goals), InputMinimisation()])
    for k in range(3):  # a few steps so the nominal is a shifted plan, not zeros
        res = mpc.step(states, time=k * DT)
        states = [m.plant_step(s, u, DT)[0] for m, s, u in zip(fleet, states, res.inputs)]
    assert res.eq_residual[0] < 1e-9, "dynamics level residual"
    for i, m in enumerate(fleet):
        S, U = res.plan.states[i], res.plan.inputs[i]
        S_bar = res.nominal.states[i]
        for k in range(mpc.horizon):
            A, B = m.jacobians(S_bar[k], res.nominal.inputs[i][k], DT)
            linear = (
                m.discrete(S_bar[k], res.nominal.inputs[i][k], DT)
                + A @ (S[k] - S_bar[k])
                + B @ (U[k] - res.nominal.inputs[i][k])
            )
            np.testing.assert_allclose(S[k + 1], linear, atol=1e-8)
            gap = np.linalg.norm(S[k + 1] - m.discrete(S[k], U[k], DT))
            step = np.linalg.norm(np.r_[S[k] - S_bar[k], U[k] - res.nominal.inputs[i][k]])
            assert gap <= 0.05 * step**2 + 1e-9, f"robot {i} step {k}: nonlinear gap {gap:.2e} vs delta {step:.2e}"


def test_next_nominal_is_the_previous_plan_shifted_by_one_step():
    """The next step linearises around the previous plan's inputs shifted by one (last one repeated)."""
    fleet = _mixed_fleet()
    states, goals = _circle_swap()
    mpc = HOMPC(fleet, [Goal(goals), InputMinimisation()])
    first = mpc.step(states)
    moved = [m.plant_step(s, u, DT)[0] for m, s, u in zip(fleet, states, first.inputs)]
    second = mpc.step(moved, time=DT)
    for i, m in enumerate(fleet):
        U = first.plan.inputs[i]
        np.testing.assert_allclose(second.nominal.inputs[i], np.vstack([U[1:], U[-1:]]))
        np.testing.assert_allclose(second.nominal.states[i], m.rollout(moved[i], second.nominal.inputs[i], DT))


def test_higher_priority_residuals_are_unaffected_by_adding_lower_tasks():
    """Adding lower levels leaves every higher level's residual and violation unchanged at the same step."""
    fleet = _mixed_fleet()
    states, goals = _circle_swap()
    base = [CollisionAvoidance(0.5), Goal(goals)]
    extra = [
        Formation({(0, 1): 1.0, (3, 4): 2.0}),
        StateGoal("theta", 0.3, robots="unicycle"),
        CentroidVelocity((1.0, 0.0)),
    ]
    ref = HOMPC(fleet, base).step(states)
    for k in range(1, len(extra) + 1):
        res = HOMPC(fleet, base + extra[:k] + [InputMinimisation()]).step(states)
        n = len(ref.level_names)
        np.testing.assert_allclose(res.eq_residual[:n], ref.eq_residual, atol=1e-6)
        np.testing.assert_allclose(res.ineq_violation[:n], ref.ineq_violation, atol=1e-6)


def test_higher_priority_trajectory_is_unchanged_by_a_conflicting_lower_goal():
    """When a goal fixes the plan, a conflicting lower goal and input minimisation change nothing in closed loop."""
    fleet = [Omnidirectional(), Omnidirectional()]
    start = [np.zeros(2), np.array([3.0, 0.0])]
    goal = Goal([[2.0, 2.0], [5.0, -1.0]])
    alone = simulate(HOMPC(fleet, [goal]), start, 2.0, progress=False)
    both = simulate(
        HOMPC(fleet, [goal, Goal([[-4.0, 0.0], [0.0, 0.0]]), InputMinimisation()]), start, 2.0, progress=False
    )
    for i in range(2):
        np.testing.assert_allclose(both.states[i], alone.states[i], atol=1e-6)


def test_collision_avoidance_keeps_every_pair_half_a_metre_apart():
    """With collision avoidance as the highest task level, crossing robots stay >= 0.5 m apart (1 mm tolerance)."""
    states, goals = _circle_swap()
    # mid-point unicycles: the model the plant follows to O(dt^3), so the plant keeps the planned distances
    mpc = HOMPC(_mixed_fleet("midpoint"), [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    res = simulate(mpc, states, 6.0, progress=False)
    _, dist = res.pair_distances()
    assert dist.min() >= 0.5 - 1e-3, f"closest pair {dist.min():.4f} m"
    assert np.median(np.linalg.norm(res.positions[-1] - goals, axis=1)) < 0.05, "most robots arrive"


def test_planned_distances_respect_collision_avoidance_with_the_euler_model():
    """With the Euler model every planned pair distance stays >= 0.5 m; the plant deviates by the model error only."""
    states, goals = _circle_swap()
    mpc = HOMPC(_mixed_fleet(), [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    res = simulate(mpc, states, 6.0, progress=False)
    plans = np.stack([res.plan_states[i][:, 1:, :2] for i in range(5)], axis=1)  # (T, robot, k, 2)
    i, j = np.triu_indices(5, k=1)
    planned = np.linalg.norm(plans[:, i] - plans[:, j], axis=-1)
    assert planned.min() >= 0.5 - 1e-3
    _, dist = res.pair_distances()
    # Euler vs the sub-stepped plant: each robot deviates by <= v omega dt^2 / 2 = 2.5 cm per step, a pair by twice that
    assert dist.min() >= 0.5 - 0.05


@pytest.mark.parametrize("robot", ["omnidirectional", "unicycle"])
def test_robot_reaches_an_unobstructed_goal(robot):
    """A single robot driven by go-to-goal (21) ends within 1 cm of the goal (the V-A1 goal for the unicycle)."""
    model = Unicycle() if robot == "unicycle" else Omnidirectional()
    goal = np.array([13.0, -16.0])
    mpc = HOMPC([model], [Goal(goal), InputMinimisation()])
    res = simulate(mpc, [np.zeros(model.n_states)], 8.0, progress=False)
    assert np.linalg.norm(res.positions[-1, 0] - goal) < 0.01


def test_partial_state_goals_follow_their_priorities():
    """Section V-A2 in short: x = 5 holds exactly against the lower x = -12, and theta = pi/4 is reached."""
    levels = [
        StateGoal("x", 5.0),
        StateGoal("x", -12.0),
        StateGoal("y", 10.0),
        StateGoal("y", -4.0),
        StateGoal("theta", math.pi / 4),
    ]
    mpc = HOMPC([Unicycle()], levels)
    res = simulate(mpc, [np.zeros(3)], 6.0, progress=False)
    final = res.states[0][-1]
    assert abs(final[0] - 5.0) < 1e-3
    assert abs(final[2] - math.pi / 4) < 1e-3
    # y = 10 is not reached: once the unicycle stops at x = 5, the linearisation at v_bar = 0 has no way to move
    # y without moving x (see the notebook); the y-level only acts while the robot is still moving.


def test_weighted_mode_runs_the_same_tasks_with_hard_dynamics():
    """mode='weighted' solves one QP with the model tasks hard; the dynamics residual stays zero."""
    states, goals = _circle_swap()
    levels = [TaskLevel((Goal(goals),), weight=1.0), TaskLevel((InputMinimisation(),), weight=1e-3)]
    mpc = HOMPC(_mixed_fleet(), levels, mode="weighted")
    res = mpc.step(states)
    assert res.eq_residual[0] < 1e-8
    assert len(res.level_names) == 5
    hier = HOMPC(_mixed_fleet(), levels).step(states)
    for a, b in zip(res.inputs, hier.inputs):
        np.testing.assert_allclose(a, b, atol=0.05)


def test_priorities_can_be_reordered_between_steps():
    """Assigning mpc.levels changes the hierarchy for the next step; move_above / move_into edit it."""
    fleet = [Omnidirectional()]
    a, b = Goal([5.0, 0.0], name="a"), Goal([0.0, 5.0], name="b")
    mpc = HOMPC(fleet, [a, b])
    first = mpc.step([np.zeros(2)])
    mpc.levels = move_above(mpc.levels, b, a)
    assert [lev.name for lev in mpc.levels] == ["b", "a"]
    second = mpc.step([np.zeros(2)])
    assert first.inputs[0][0] > 0 and second.inputs[0][1] > 0
    mpc.levels = move_into(mpc.levels, b, a)
    assert [lev.name for lev in mpc.levels] == ["a+b"]


def test_tasks_in_one_level_trade_off_by_relative_weights():
    """Two conflicting goals in one level meet at the weighted mean of the targets (weights squared)."""
    fleet = [Omnidirectional()]
    level = TaskLevel((Goal([4.0, 0.0]), Goal([0.0, 0.0])), weights=(1.0, 2.0))
    res = simulate(HOMPC(fleet, [level]), [np.zeros(2)], 6.0, progress=False)
    np.testing.assert_allclose(res.positions[-1, 0], [4.0 / 5.0, 0.0], atol=1e-3)


def test_user_task_plugs_in_without_changing_the_mpc():
    """A FleetTask subclass that returns rows of eq. (3) joins the hierarchy like a built-in one."""

    class KeepLeftOfLine(FleetTask):
        default_name = "x <= 1"
        needs_position = True

        def rows(self, point):
            lay = point.layout
            cols = lay.position_columns[0, 1:, 0]
            C = np.zeros((cols.size, lay.n))
            C[np.arange(cols.size), cols] = 1.0
            return Task(C=C, d=1.0 - point.positions[0, 1:, 0], name=self.name)

    res = simulate(HOMPC([Omnidirectional()], [KeepLeftOfLine(), Goal([3.0, 1.0])]), [np.zeros(2)], 4.0, progress=False)
    assert res.positions[:, 0, 0].max() <= 1.0 + 1e-6
    np.testing.assert_allclose(res.positions[-1, 0], [1.0, 1.0], atol=1e-3)


def test_a_user_task_returning_something_else_than_rows_is_named():
    """rows() must return a Task; anything else is reported with the level and the task."""

    class Broken(FleetTask):
        default_name = "broken"

        def rows(self, point):
            return {"C": np.zeros((1, point.layout.n))}

    mpc = HOMPC([Omnidirectional()], [Broken(), Goal([1.0, 0.0])])
    with pytest.raises(TaskError, match="task 'broken' returned dict, not a Task"):
        mpc.step([np.zeros(2)])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: HOMPC([], []), "fleet is empty"),
        (lambda: HOMPC([Unicycle()], [], horizon=0), "horizon must be a positive integer"),
        (lambda: HOMPC([Unicycle()], [], dt=0.0), "dt must be a positive"),
        (
            lambda: HOMPC([Unicycle()], [Goal([0.0, 0.0], robots=[3])]),
            "level 3 \\('goal', item 0 of the given levels\\): task 'goal': robot index 3",
        ),
        (
            lambda: HOMPC([Omnidirectional()], [StateGoal("theta", 1.0)]),
            "robot 0 \\(omnidirectional\\) has no state component 'theta'",
        ),
        (lambda: HOMPC([Unicycle()], [Dynamics()]), "model tasks are added automatically"),
        (lambda: HOMPC([Unicycle()], [Goal([0.0, 0.0])], model_tasks=False), "no Dynamics task"),
        (lambda: HOMPC([Unicycle()], [], mode="lexicographic"), "unknown mode"),
        (lambda: HOMPC([Unicycle()], [[]]), "level 0 is an empty list"),
        (lambda: HOMPC([Unicycle()], ["goal"]), "expected a task"),
    ],
)
def test_bad_configurations_raise_clear_errors(make, message):
    """Empty fleet, horizon 0, unknown robot, a task a robot type cannot carry... each raises TaskError."""
    with pytest.raises(TaskError, match=message):
        make()


@pytest.mark.parametrize(
    "states, message",
    [
        ([np.zeros(3), np.zeros(3)], "robot 1 \\(omnidirectional\\): state has 3 entries, expected 2 \\(x, y\\)"),
        ([np.zeros(3)], "got 1 states for a fleet of 2 robots"),
        ([np.array([0.0, np.nan, 0.0]), np.zeros(2)], "NaN"),
    ],
)
def test_bad_measured_states_raise_clear_errors(states, message):
    """A wrong number of states, a wrong state size or a NaN state raises TaskError naming the robot."""
    mpc = HOMPC([Unicycle(), Omnidirectional()], [Goal([0.0, 0.0])])
    with pytest.raises(TaskError, match=message):
        mpc.step(states)
