"""The circle swap (beyond the paper): geometry, KPIs and timing, safety, no deadlock, bad input."""

import json
import math

import numpy as np
import pytest

from hompc import scenarios
from hompc.__main__ import main
from hompc.errors import TaskError
from hompc.models import Omnidirectional, Unicycle
from hompc.mpc import HOMPC
from hompc.scenarios.circle_swap import (
    Parameters,
    goal_positions,
    initial_states,
    position_error_bound,
    radius,
    run,
    start_positions,
)
from hompc.tasks import CollisionAvoidance, Goal
from hompc.tasks.motion import GoalHeading, TerminalRest, moving_inputs, open_direction

SAFETY = 0.5
TOLERANCE = 1e-3
TIMING_KEYS = ("step_median_ms", "step_p95_ms", "step_max_ms", "rtf_median", "rtf_p95", "rtf_max", "peak_rss_mb")
KPI_KEYS = ("min_inter_robot_distance_m", "goals_reached", "time_all_goals_s", "max_final_goal_error_m")


@pytest.fixture(scope="module")
def swaps():
    """Six-robot swaps with the default hierarchy, both fleets (about 1 s each)."""
    return {fleet: run(n_robots=6, fleet=fleet) for fleet in ("omni", "mixed")}


def test_starts_lie_on_the_circle_of_radius_max_3_or_quarter_n():
    """R = max(3, 0.25 N): 3 m up to 12 robots, 10 m for 40; every start is R from the origin."""
    assert radius(4) == radius(12) == 3.0 and radius(40) == 10.0
    for n in (1, 7, 40):
        p = Parameters(n_robots=n)
        assert np.allclose(np.linalg.norm(start_positions(p), axis=1), radius(n))


def test_jitter_is_seeded_and_at_most_two_degrees():
    """Angles differ from 2 pi i / N by at most 2 degrees, not all by zero; the same seed, the same starts."""
    p = Parameters(n_robots=20, seed=3)
    s = start_positions(p)
    nominal = 2 * np.pi * np.arange(20) / 20
    off = (np.arctan2(s[:, 1], s[:, 0]) - nominal + np.pi) % (2 * np.pi) - np.pi
    assert np.all(np.abs(off) <= np.deg2rad(2.0) + 1e-12) and np.any(np.abs(off) > 1e-3)
    assert np.array_equal(s, start_positions(Parameters(n_robots=20, seed=3)))
    assert not np.allclose(s, start_positions(Parameters(n_robots=20, seed=4)))


def test_goals_are_the_antipodes_and_unicycles_face_them():
    """goal = -start; the mixed fleet alternates unicycle (even) and omni, a unicycle heading at its goal."""
    p = Parameters(n_robots=5, fleet="mixed")
    starts, goals = start_positions(p), goal_positions(p)
    assert np.allclose(goals, -starts)
    states = initial_states(p)
    for i, s in enumerate(states):
        if i % 2 == 0:
            assert s.shape == (3,) and math.isclose(s[2], math.atan2(*(goals[i] - starts[i])[::-1]))
        else:
            assert s.shape == (2,)


@pytest.mark.parametrize("fleet", ["omni", "mixed"])
def test_small_swap_keeps_every_pair_apart_and_reaches_every_goal(swaps, fleet):
    """No pair closer than 0.5 m - 1 mm on the plant at any step, and all six robots end within 0.1 m of their goals."""
    k = swaps[fleet].kpis
    assert k["min_inter_robot_distance_m"] >= SAFETY - TOLERANCE, f"{fleet}: pair {k['min_inter_robot_distance_m']} m"
    assert k["goals_reached"] == 6 and k["max_final_goal_error_m"] <= 0.1
    assert k["time_all_goals_s"] is not None and k["time_all_goals_s"] < swaps[fleet].sim.times[-1]


def test_collision_level_stays_feasible_for_omni_robots_with_terminal_rest(swaps):
    """Recursive feasibility: the collision level's slack stays at round-off (< 1e-6) on every step."""
    assert swaps["omni"].kpis["max_collision_slack"] < 1e-6


def test_every_plan_ends_at_rest(swaps):
    """Terminal rest: the moving inputs (omni vx, vy; unicycle v) of every plan's last step are zero."""
    sim = swaps["mixed"].sim
    for i, kind in enumerate(sim.robot_types):
        moving = [0] if kind == "unicycle" else [0, 1]
        assert np.abs(sim.plan_inputs[i][:, -1, moving]).max() < 1e-8


def test_unicycle_plant_stays_within_the_error_bound_of_its_plan(swaps):
    """After every step a unicycle's plant position is within position_error_bound of its planned first position."""
    res = swaps["mixed"]
    bound = position_error_bound(Unicycle(discretisation="midpoint"), res.parameters.dt_s)
    sim = res.sim
    worst = max(
        np.linalg.norm(sim.plan_states[i][:, 1, :2] - sim.states[i][1:, :2], axis=1).max()
        for i, kind in enumerate(sim.robot_types)
        if kind == "unicycle"
    )
    assert 0 < worst <= bound, f"unicycle left its plan by {worst:.2e} m, bound {bound:.2e} m"


def test_error_bound_is_zero_for_omni_and_about_5_mm_for_the_unicycle():
    """The margin: 0 for the exact omni model, 5.2 mm for the default unicycle at 20 Hz; no bound for Euler."""
    assert position_error_bound(Omnidirectional(), 0.05) == 0.0
    assert 5.0e-3 < position_error_bound(Unicycle(discretisation="midpoint"), 0.05) < 5.5e-3
    with pytest.raises(TaskError, match="no bound"):
        position_error_bound(Unicycle(), 0.05)


def test_kpis_and_timing_cover_every_step(swaps):
    """The KPIs are there; timing covers all steps: median <= p95 <= max, RTF = step time / dt, memory positive."""
    res = swaps["omni"]
    assert all(key in res.kpis for key in KPI_KEYS)
    t = res.timing
    assert all(key in t for key in TIMING_KEYS)
    assert t["steps"] == res.sim.n_steps == round(res.parameters.duration / 0.05) == 260
    assert 0 < t["step_median_ms"] <= t["step_p95_ms"] <= t["step_max_ms"]
    assert t["rtf_max"] == pytest.approx(t["step_max_ms"] / 1e3 / 0.05)
    assert t["step_max_ms"] == pytest.approx(1e3 * res.sim.step_time.max())
    assert t["peak_rss_mb"] > 10


def test_goals_closer_than_the_safety_distance_are_counted_unreachable():
    """The 2-degree jitter brings neighbours' goals closer than d_s + 0.2 m from about N = 80 on."""
    from hompc.scenarios.circle_swap import reachable_goals

    assert reachable_goals(Parameters(n_robots=1)).tolist() == [True]
    assert reachable_goals(Parameters(n_robots=60)).all()
    reach = reachable_goals(Parameters(n_robots=100))
    goals = goal_positions(Parameters(n_robots=100))
    D = np.linalg.norm(goals[:, None] - goals[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    assert np.array_equal(reach, D.min(axis=1) >= 0.7)
    assert 0 < np.count_nonzero(~reach) < 100


def test_strict_priority_is_checked_and_holds_on_every_step(swaps):
    """check_priority() runs after every step of a hierarchical swap (outside the timed step) and passes."""
    for res in swaps.values():
        ok = res.sim.signals["priority_ok"]
        assert ok.shape == (res.sim.n_steps,) and np.all(ok == 1.0)
        assert res.kpis["priority_checked_steps"] == res.sim.n_steps
        assert res.kpis["priority_failed_steps"] == 0


def test_without_terminal_rest_robots_come_closer_than_the_safety_distance():
    """The issue's hierarchy (no terminal rest) lets ten omni robots come below 0.45 m: the remedy is needed."""
    res = run(n_robots=10, terminal_rest=False, goal_order="shared", duration_s=2.0)
    assert res.kpis["min_inter_robot_distance_m"] < 0.45
    assert res.kpis["max_collision_slack"] > 1e-3


def test_cli_writes_result_and_trajectory(tmp_path, capsys):
    """``run circle-swap --robots 3 --seed 1`` prints the KPIs and writes result.json and trajectory.npz."""
    assert main(["run", "circle-swap", "--robots", "3", "--seed", "1", "--out", str(tmp_path)]) == 0
    assert "min_inter_robot_distance_m" in capsys.readouterr().out
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["scenario"] == "circle-swap" and data["options"]["robots"] == 3 and data["options"]["seed"] == 1
    assert all(key in data["kpis"] for key in KPI_KEYS) and all(key in data["timing"] for key in TIMING_KEYS)
    traj = np.load(tmp_path / "trajectory.npz")
    assert traj["states_2"].shape == (data["timing"]["steps"] + 1, 2)


def test_cli_names_the_fleets_for_an_unknown_one(tmp_path, capsys):
    """``--fleet tank`` exits with 2 and a message listing omni and mixed."""
    assert main(["run", "circle-swap", "--fleet", "tank", "--out", str(tmp_path)]) == 2
    assert "omni, mixed" in capsys.readouterr().err


@pytest.mark.parametrize("robots", [0, -3])
def test_fewer_than_one_robot_is_an_error(robots):
    """N < 1 is a TaskError naming the option."""
    with pytest.raises(TaskError, match="robots must be an integer >= 1"):
        scenarios.run("circle-swap", robots=robots)


def test_bad_overrides_are_errors():
    """A non-integer N, an unknown goal order or starts of the wrong shape name the option."""
    with pytest.raises(TaskError, match="robots"):
        scenarios.run("circle-swap", robots="many")
    with pytest.raises(TaskError, match="robot-ordered, shared"):
        Parameters(goal_order="random")
    with pytest.raises(TaskError, match="starts must be 3 finite"):
        Parameters(n_robots=3, starts=[(0.0, 0.0)])


def test_a_single_robot_drives_to_its_antipode():
    """N = 1: no pair (distance KPI None), the robot reaches its goal."""
    k = run(n_robots=1, fleet="mixed", duration_s=4.0).kpis
    assert k["min_inter_robot_distance_m"] is None and k["goals_reached"] == 1


def test_robots_starting_too_close_are_separated_and_the_run_goes_on():
    """Two robots 0.2 m apart: the collision level reports its slack; 0.5 m apart within 0.2 s; all goals reached."""
    starts = [(-1.0, 0.0), (-0.8, 0.0), (2.0, 2.0)]
    res = run(n_robots=3, starts=starts, goals=[(3.0, 0.0), (-3.0, 0.0), (-2.0, -2.0)], duration_s=5.0)
    _, D = res.sim.pair_distances()
    assert res.kpis["initial_min_inter_robot_distance_m"] == pytest.approx(0.2)
    assert res.kpis["max_collision_slack"] > 0.1
    assert D[4:].min() >= SAFETY - TOLERANCE
    assert res.kpis["goals_reached"] == 3


@pytest.mark.parametrize("fleet", ["omni", "mixed"])
def test_robots_on_top_of_each_other_are_separated(fleet):
    """Robots 0 and 1 at one point (so one antipodal goal): 0.5 m apart within 0.2 s.

    Robot 0 (higher priority) gets the goal, robot 1 waits 0.5 m off it.
    """
    starts = [(-1.0, 0.0), (-1.0, 0.0), (2.0, 2.0)]
    res = run(n_robots=3, fleet=fleet, starts=starts, goal_order="robot-ordered", duration_s=5.0)
    _, D = res.sim.pair_distances()
    assert D[0].min() == 0.0 and D[4:].min() >= SAFETY - TOLERANCE
    assert res.kpis["max_collision_slack"] > 0.1
    error = np.linalg.norm(res.sim.positions[-1, :2] - (1.0, 0.0), axis=1)
    assert error[0] < 0.1 and error[1] == pytest.approx(SAFETY, abs=0.02)


def test_goal_inside_another_robots_keep_out_disc_leaves_the_lower_robot_outside():
    """Robot 1's goal is 0.2 m from robot 0's: robot 0 (higher priority) reaches it, robot 1 stops 0.5 m off."""
    starts, goals = [(-3.0, 0.0), (3.0, 0.0)], [(1.0, 0.0), (1.2, 0.0)]
    res = run(n_robots=2, starts=starts, goals=goals, goal_order="robot-ordered", duration_s=5.0)
    k = res.kpis
    assert k["goals_reached"] == 1 and k["min_inter_robot_distance_m"] >= SAFETY - TOLERANCE
    assert np.linalg.norm(res.sim.positions[-1, 0] - (1.0, 0.0)) < 1e-6
    assert k["max_final_goal_error_m"] == pytest.approx(0.3, abs=1e-3)


def test_goal_order_auto_shares_the_goal_for_omni_and_orders_it_for_mixed():
    """``auto``: one goal level for the omni fleet, one per robot (in robot order) for the mixed fleet."""
    assert Parameters(fleet="omni").goal_levels == "shared" and Parameters(fleet="mixed").goal_levels == "robot-ordered"
    omni = run(n_robots=3, duration_s=0.1).extras["levels"]
    mixed = run(n_robots=3, fleet="mixed", duration_s=0.1).extras["levels"]
    assert "goal" in omni and "goal 0" not in omni
    assert mixed.index("approach heading") < mixed.index("goal 0") < mixed.index("goal 1") < mixed.index("goal 2")
    assert mixed.index("goal 2") < mixed.index("goal heading") < mixed.index("input minimisation")


def test_weighted_baseline_runs_with_the_same_kpis():
    """``method="weighted"`` runs one shared goal task in one QP and reports the same KPIs (kappa recorded)."""
    res = scenarios.run("circle-swap", method="weighted", robots=3)
    assert res.options["kappa"] == 10.0 and all(key in res.kpis for key in KPI_KEYS)
    assert res.extras["levels"][3:] == ["terminal rest", "collision avoidance", "goal", "input minimisation"]


def test_coincident_pair_rows_push_along_a_fixed_direction():
    """Two robots at one point: the collision rows ask u^T (r_0 - r_1) >= d_s (no zero rows)."""
    task = CollisionAvoidance(0.5)
    mpc = HOMPC([Omnidirectional(), Omnidirectional()], [task], horizon=2, dt=0.05)
    rows = task.rows(mpc.linearise([np.zeros(2), np.zeros(2)]))
    C = np.asarray(rows.C.todense() if hasattr(rows.C, "todense") else rows.C)
    assert np.all(np.linalg.norm(C, axis=1) > 0.9) and np.allclose(rows.d, -1.0 * 0.5)


def test_open_direction_is_the_goal_unless_a_neighbour_blocks_it():
    """Open ahead: the bearing; a neighbour straight ahead: the clockwise side (-pi/2); surrounded: the bearing."""
    assert open_direction(0.3, [0.3]) == 0.3
    assert open_direction(0.0, [np.pi]) == pytest.approx(-np.pi / 2)
    assert open_direction(0.0, [np.pi / 2 + 0.1, -np.pi / 2 - 0.1]) == pytest.approx(np.pi - 0.1)
    assert open_direction(1.0, [0.0, 2 * np.pi / 3, -2 * np.pi / 3]) == 1.0


def test_motion_tasks_select_what_moves_and_what_turns():
    """Terminal rest zeroes v of a unicycle and both velocities of an omni robot; goal heading only takes unicycles."""
    assert moving_inputs(Unicycle()).tolist() == [0] and moving_inputs(Omnidirectional()).tolist() == [0, 1]
    fleet = [Unicycle(), Omnidirectional()]
    rest, heading = TerminalRest(), GoalHeading(np.zeros((2, 2)))
    HOMPC(fleet, [rest, heading], horizon=3)
    assert heading.select_robots(tuple(fleet)).tolist() == [0]
    with pytest.raises(TaskError, match="no heading state"):
        HOMPC(fleet, [GoalHeading(np.zeros((2, 2)), robots=[1])], horizon=3)


def test_unicycle_backing_towards_a_near_goal_keeps_backing_in_with_reverse():
    """Approach heading with ``reverse``: facing away from a goal 1 m behind is aligned already, so
    the unicycle does not stop to turn by pi but backs in (v < 0), turning by almost nothing."""
    goal = np.array([[1.0, 0.0]])
    approach = GoalHeading(goal, far=2.0, stop_angle=0.5, reverse=True)
    mpc = HOMPC([Unicycle(discretisation="midpoint")], [approach, Goal(goal)], horizon=4, dt=0.05)
    res = mpc.step([np.array([0.0, 0.0, np.pi])])
    assert res.inputs[0][0] < -0.5 and abs(res.inputs[0][1]) < 1e-6
    assert Parameters().approach_reverse  # the swap's default


def test_unicycle_facing_away_from_a_near_goal_turns_in_place():
    """Approach heading, stop angle 0.5 rad: a unicycle facing away from a goal 1 m off keeps v = 0 and turns."""
    goal = np.array([[1.0, 0.0]])
    approach = GoalHeading(goal, far=2.0, stop_angle=0.5)
    mpc = HOMPC([Unicycle(discretisation="midpoint")], [approach, Goal(goal)], horizon=4, dt=0.05)
    res = mpc.step([np.array([0.0, 0.0, np.pi])])
    assert abs(res.inputs[0][0]) < 1e-9 and abs(res.inputs[0][1]) > 0.5
