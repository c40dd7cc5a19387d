"""Closed-loop simulation: limits in the loop, plant, events, results."""

from __future__ import annotations

import numpy as np
import pytest

from hompc.errors import TaskError
from hompc.models import Omnidirectional, Unicycle
from hompc.mpc import HOMPC, find_task
from hompc.sim import At, Battery, PriorityChange, simulate
from hompc.tasks import CollisionAvoidance, Coverage, Goal, InputMinimisation, ObstacleAvoidance

DT = 0.1


def _five_mixed():
    fleet = [Unicycle(), Unicycle(), Unicycle(), Omnidirectional(), Omnidirectional()]
    states = [
        np.array([0.0, 0.0, 0.0]),
        np.array([0.0, 2.0, 1.0]),
        np.array([2.0, -2.0, 3.0]),
        np.array([-2.0, 0.0]),
        np.array([1.0, 1.0]),
    ]
    goals = np.array([[15.0, 10.0], [-12.0, 8.0], [10.0, -14.0], [14.0, 0.0], [-9.0, -9.0]])
    return fleet, states, goals


def test_input_and_rate_limits_hold_at_every_step_of_a_closed_loop_run():
    """Far goals saturate the actuators; every applied input and every step change stays within the model limits."""
    fleet, states, goals = _five_mixed()
    mpc = HOMPC(fleet, [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    res = simulate(mpc, states, 4.0, progress=False)
    tol = 1e-6
    saturated = False
    for i, m in enumerate(fleet):
        U = res.inputs[i]
        assert np.all(U <= m.input_max + tol) and np.all(U >= m.input_min - tol), f"robot {i} input limits"
        du = np.diff(np.vstack([np.zeros(m.n_inputs), U]), axis=0)  # the first step starts from rest
        assert np.all(du <= m.rate_max + tol) and np.all(du >= m.rate_min - tol), f"robot {i} rate limits"
        saturated |= bool(np.any(np.isclose(np.abs(U), m.input_max, atol=1e-6)))
        P = res.plan_inputs[i]  # every plan respects them over the whole horizon too
        assert np.all(P <= m.input_max + tol) and np.all(P >= m.input_min - tol)
    assert saturated, "the run should reach an input limit"


def test_plant_with_one_substep_is_the_euler_model():
    """With substeps=1 the plant equals the MPC's Euler step; with 10 it is the sub-stepped continuous model."""
    fleet, states, goals = _five_mixed()
    mpc = HOMPC(fleet, [Goal(goals)])
    for substeps in (1, 10):
        res = simulate(mpc, states, 0.5, substeps=substeps, progress=False)
        for i, m in enumerate(fleet):
            for k in range(res.n_steps):
                expected = m.plant_step(res.states[i][k], res.inputs[i][k], DT, substeps)[0]
                np.testing.assert_allclose(res.states[i][k + 1], expected, atol=1e-12)
                if substeps == 1:
                    np.testing.assert_allclose(expected, m.discrete(res.states[i][k], res.inputs[i][k], DT), atol=1e-12)


def test_low_battery_moves_the_charging_task_above_coverage_and_back_when_full():
    """Below the threshold a robot's charging task jumps above coverage; at the station it recharges and drops back."""
    fleet = [Omnidirectional(), Omnidirectional(), Omnidirectional()]
    cov = Coverage((-5, 5, -5, 5))
    charge = [
        Goal([-4.5, -4.5], robots=[0], name="charge 0"),
        Goal([4.5, 4.5], robots=[1], name="charge 1"),
        Goal([4.5, -4.5], robots=[2], name="charge 2"),
    ]
    mpc = HOMPC(fleet, [cov, InputMinimisation(), charge])
    battery = Battery(dict(enumerate(charge)), above=cov, initial=[0.32, 1.0, 1.0], threshold=0.3, charge_rate=0.5)
    states = [np.array([0.0, 0.5]), np.array([0.5, 0.0]), np.array([-0.5, -0.5])]
    res = simulate(mpc, states, 6.0, events=[battery], progress=False)
    kinds = [(e.kind, e.robot) for e in res.events]
    assert ("battery low", 0) in kinds and ("battery full", 0) in kinds
    low = next(e.time for e in res.events if e.kind == "battery low")
    full = next(e.time for e in res.events if e.kind == "battery full")
    k_low = int(round(low / DT))
    assert res.level_names[k_low][3:5] == ("charge 0", "coverage"), "charging moved above coverage"
    assert np.linalg.norm(res.positions[int(round(full / DT)), 0] - [-4.5, -4.5]) < 0.5, "robot 0 reached its station"
    assert res.level_names[-1][3:] == ("coverage", "input minimisation", "charge 1+charge 2+charge 0")
    charge0 = res.signals["battery"][:, 0]
    assert charge0.min() < 0.3 and charge0.max() == pytest.approx(1.0)
    assert np.all(np.diff(res.signals["battery"][:, 1]) < 0), "the others drain"


def test_priority_change_applies_at_its_time():
    """A PriorityChange event swaps the levels from the first step at or after its time."""
    a, b = Goal([5.0, 0.0], name="a"), Goal([0.0, 5.0], name="b")
    mpc = HOMPC([Omnidirectional()], [a, b])
    res = simulate(mpc, [np.zeros(2)], 1.0, events=[PriorityChange(0.5, [b, a])], progress=False)
    assert res.level_names[4][3:] == ("a", "b") and res.level_names[5][3:] == ("b", "a")
    assert [e.kind for e in res.events] == ["priority"] and res.events[0].time == pytest.approx(0.5)


def test_an_obstacle_can_appear_during_a_run():
    """An At event that adds an obstacle in the robot's path makes it keep out and drive around."""
    obstacle = ObstacleAvoidance(np.zeros((0, 2)), 1.0)
    # 1 m/s (as in V-B2): with nc = 4 and no terminal constraint a fast robot cannot always brake in time
    mpc = HOMPC([Omnidirectional(input_min=-1, input_max=1)], [obstacle, Goal([6.0, 0.0])])
    event = At(0.3, lambda m: obstacle.set_obstacles([[3.0, 0.3]], 1.0), "obstacle at (3, 0.3)")
    res = simulate(mpc, [np.zeros(2)], 8.0, events=[event], progress=False)
    dist = np.linalg.norm(res.positions[:, 0] - [3.0, 0.3], axis=1)
    assert dist.min() >= 1.0 - 1e-6
    np.testing.assert_allclose(res.positions[-1, 0], [6.0, 0.0], atol=1e-3)
    assert res.events[0].message == "obstacle at (3, 0.3)" and res.events[0].time == pytest.approx(0.3)


def test_results_are_plain_arrays_with_levels_and_timings():
    """A run returns times, states, inputs, plans, per-level residuals and the setup / solve timing split."""
    fleet, states, goals = _five_mixed()
    mpc = HOMPC(fleet, [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    res = simulate(mpc, states, 1.0, progress=False)
    T = 10
    assert res.times.shape == (T + 1,) and res.positions.shape == (T + 1, 5, 2)
    assert res.states[0].shape == (T + 1, 3) and res.inputs[3].shape == (T, 2)
    assert res.plan_states[0].shape == (T, mpc.horizon + 1, 3) and res.plan_inputs[4].shape == (T, mpc.horizon, 2)
    assert len(res.level_names) == T and res.eq_residuals[0].shape == (6,)
    eq, ineq = res.level_series("goal")
    assert eq.shape == (T,) and np.all(eq > 0) and np.all(ineq == 0)
    assert np.all(res.setup_time > 0) and np.all(res.solve_time > 0)
    assert set(res.timing()) == {"setup_median", "solve_median", "setup_total", "solve_total"}


def test_progress_bar_can_be_switched_off(capsys):
    """progress=False writes nothing to the terminal."""
    fleet, states, goals = _five_mixed()
    simulate(HOMPC(fleet, [Goal(goals)]), states, 0.3, progress=False)
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_bad_simulation_input_raises_clear_errors():
    """A wrong initial state or a battery for a robot outside the fleet is refused."""
    mpc = HOMPC([Omnidirectional()], [Goal([1.0, 1.0])])
    with pytest.raises(TaskError, match="state has 3 entries, expected 2"):
        simulate(mpc, [np.zeros(3)], 1.0, progress=False)
    cov = Coverage((-1, 1, -1, 1))
    mpc = HOMPC([Omnidirectional()], [cov])
    with pytest.raises(TaskError, match="not in the priorities"):
        simulate(mpc, [np.zeros(2)], 1.0, events=[Battery({0: Goal([1.0, 1.0])}, above=cov)], progress=False)


def test_five_mixed_robots_with_collision_avoidance_goals_and_input_minimisation():
    """The issue's example: three unicycles and two omni robots reach their goals without collisions."""
    fleet, states, goals = _five_mixed()
    mpc = HOMPC(fleet, [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    res = simulate(mpc, states, 8.0, progress=False)
    _, dist = res.pair_distances()
    assert dist.min() >= 0.45
    assert np.all(np.linalg.norm(res.positions[-1] - goals, axis=1) < 0.05)
    assert find_task(mpc.levels, mpc.levels[1].tasks[0]) == 1


def test_two_charging_robots_both_return_to_the_shared_charging_level():
    """When two robots charge at once, each charging task goes back to the bottom level, not to the other's level."""
    fleet = [Omnidirectional()] * 3
    cov = Coverage((-5, 5, -5, 5))
    charge = [
        Goal([-4.5, -4.5], robots=[0], name="charge 0"),
        Goal([4.5, 4.5], robots=[1], name="charge 1"),
        Goal([4.5, -4.5], robots=[2], name="charge 2"),
    ]
    mpc = HOMPC(fleet, [cov, InputMinimisation(), charge])
    battery = Battery(dict(enumerate(charge)), above=cov, initial=[0.31, 0.32, 1.0], threshold=0.3, charge_rate=0.5)
    states = [np.array([0.0, 0.5]), np.array([0.5, 0.0]), np.array([-0.5, -0.5])]
    res = simulate(mpc, states, 8.0, events=[battery], progress=False)
    kinds = [(e.kind, e.robot) for e in res.events]
    assert {("battery low", 0), ("battery low", 1), ("battery full", 0), ("battery full", 1)} <= set(kinds)
    assert len(res.level_names[-1]) == 6
    assert set(res.level_names[-1][-1].split("+")) == {"charge 0", "charge 1", "charge 2"}


def test_priority_check_records_a_failing_step_and_the_run_goes_on(monkeypatch):
    """PriorityCheck calls check_priority after every step; a failure is an event, not a stop."""
    from hompc.errors import SolverError
    from hompc.hqp.reports import HierarchicalSolution
    from hompc.sim import PriorityCheck

    fleet, states, goals = _five_mixed()
    mpc = HOMPC(fleet, [CollisionAvoidance(0.5), Goal(goals), InputMinimisation()])
    calls = []
    real = HierarchicalSolution.check_priority

    def flaky(self, slack=1e-12):
        calls.append(1)
        if len(calls) == 3:
            raise SolverError("made up for the test", level=1)
        return real(self, slack)

    monkeypatch.setattr(HierarchicalSolution, "check_priority", flaky)
    res = simulate(mpc, states, 0.5, events=[PriorityCheck()], progress=False)
    ok = res.signals["priority_ok"]
    assert len(calls) == res.n_steps == ok.size == 5
    assert ok.tolist() == [1.0, 1.0, 0.0, 1.0, 1.0]
    failed = [e for e in res.events if e.kind == "priority"]
    assert len(failed) == 1 and "made up for the test" in failed[0].message
