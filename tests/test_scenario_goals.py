"""Claims of Section V-A (Table I, Fig. 2) as tests with tolerances."""

import json

import numpy as np
import pytest

from hompc.__main__ import main
from hompc.errors import TaskError
from hompc.scenarios import get
from hompc.scenarios.conflicting_goals import run as run_va1
from hompc.scenarios.conflicting_goals import weighted_equilibrium
from hompc.scenarios.multiple_tasks import run as run_va2


@pytest.fixture(scope="module")
def table_one():
    runs = {"hierarchical": run_va1("hierarchical")}
    for k in (10.0, 100.0, 1000.0):
        runs[k] = run_va1("weighted", k)
    return runs


def test_prioritized_position_error_is_zero(table_one):
    """Table I: the prioritized robot ends at T_a (paper 0.00 m; below 0.01 m)."""
    err = table_one["hierarchical"].kpis["position_error_m"]
    assert err < 0.01, f"prioritized position error {err:.4f} m"


def test_weighted_kappa_10_error_is_062(table_one):
    """Table I: weighted kappa = 10 ends 0.62 m from T_a (+- 0.01)."""
    err = table_one[10.0].kpis["position_error_m"]
    assert err == pytest.approx(0.62, abs=0.01), f"weighted kappa=10 error {err:.4f} m"


def test_closed_form_equilibrium_gives_062():
    """The weighted equilibrium (a + k^-2 (b + c)) / (1 + 2 k^-2) is 0.62 m from T_a for kappa = 10."""
    gap = np.linalg.norm(weighted_equilibrium(10.0) - np.array([13.0, -16.0]))
    assert round(gap, 2) == 0.62


def test_weighted_kappa_100_error_is_001(table_one):
    """Table I: weighted kappa = 100 ends 0.01 m from T_a (+- 0.005)."""
    err = table_one[100.0].kpis["position_error_m"]
    assert err == pytest.approx(0.01, abs=0.005), f"kappa=100: {err:.4f} m vs paper 0.01 m"


def test_weighted_kappa_1000_matches_the_hierarchy(table_one):
    """Table I: at kappa = 1000 the weighted results match the prioritized ones (error within 2 mm, time 0.01 s)."""
    h, w = table_one["hierarchical"].kpis, table_one[1000.0].kpis
    assert abs(w["position_error_m"] - h["position_error_m"]) < 0.002
    assert abs(w["time_to_goal_s"] - h["time_to_goal_s"]) < 0.01


@pytest.mark.parametrize("key", ["hierarchical", 10.0, 100.0, 1000.0])
def test_time_to_goal_is_405(table_one, key):
    """Table I: time-to-goal 4.05 s +- 0.15 for every method."""
    ttg = table_one[key].kpis["time_to_goal_s"]
    assert ttg == pytest.approx(4.05, abs=0.15), f"{key}: time-to-goal {ttg:.3f} s"


def test_weighted_kappa_10_is_slowest(table_one):
    """Table I: the weighted kappa = 10 robot reaches 1 m of T_a last (paper 4.09 s vs 4.05 s)."""
    ttg = {k: r.kpis["time_to_goal_s"] for k, r in table_one.items()}
    assert ttg[10.0] > max(ttg["hierarchical"], ttg[100.0], ttg[1000.0])


def test_inputs_respect_the_limits(table_one):
    """Applied inputs stay inside |v| <= 5 m/s and |omega| <= 1 rad/s in every run."""
    for key, res in table_one.items():
        u = res.sim.inputs[0]
        assert np.all(np.abs(u[:, 0]) <= 5 + 1e-6) and np.all(np.abs(u[:, 1]) <= 1 + 1e-6), key


@pytest.fixture(scope="module")
def figure_two():
    return {
        "hierarchical": run_va2("hierarchical"),
        5.0: run_va2("weighted", 5.0),
        20.0: run_va2("weighted", 20.0),
        100.0: run_va2("weighted", 100.0),
        "sigma": run_va2("weighted", 100.0, sigma=1e-12),
    }


def test_hierarchy_completes_x_and_theta_exactly(figure_two):
    """Fig. 2: the prioritized robot ends at x = 5 and theta = pi/4 (within 1e-3)."""
    x, _, th = figure_two["hierarchical"].kpis["final_state"]
    assert x == pytest.approx(5.0, abs=1e-3) and th == pytest.approx(np.pi / 4, abs=1e-3)


def test_hierarchy_cannot_move_y_once_at_rest(figure_two):
    """Once T1 holds with the robot at rest, the linearised hierarchy leaves y where it is (see chapter 4)."""
    s = figure_two["hierarchical"].sim.states[0]
    assert np.ptp(s[50:, 1]) < 1e-6, "y moved after 5 s"


@pytest.mark.xfail(
    strict=True,
    reason=(
        "paper formulation (task rows on the planned state, as eqs. 21 and 24 read): the robot reaches x = 5 "
        "exactly and at rest, where the x rows fix dv = 0 and leave y no first-order lever, so it stops at "
        "y = 0.47; Fig. 2's y = 10 needs the authors' rows on F(s_k, u_{k-1}) (chapter 4)"
    ),
)
def test_paper_hierarchy_reaches_y_10(figure_two):
    """Fig. 2 as published: the prioritized robot ends at (5, 10, pi/4)."""
    assert figure_two["hierarchical"].kpis["final_state"][1] == pytest.approx(10.0, abs=0.05)


def test_authors_formulation_reaches_the_fig_2_configuration():
    """Fig. 2, authors' formulation (lookahead rows, mid-point model): the robot ends at (5, 10, pi/4) +- 1e-3."""
    final = run_va2("hierarchical", formulation="authors").kpis["final_state"]
    np.testing.assert_allclose(final, [5.0, 10.0, np.pi / 4], atol=1e-3, err_msg="authors' formulation, V-A2")


def test_lookahead_rows_alone_reach_y_10_with_either_model():
    """The lookahead rows decide Fig. 2: with the Euler model too the robot reaches y = 10 (+- 1e-3)."""
    final = run_va2("hierarchical", formulation="authors", discretisation="euler").kpis["final_state"]
    assert final[1] == pytest.approx(10.0, abs=1e-3), f"Euler + lookahead ends at {final}"


def test_lookahead_success_is_fragile_to_a_tied_first_rate_step():
    """Euler + lookahead rows + first rate step tied to the last input stops short of y = 10 (at y = 0.31)."""
    final = run_va2("hierarchical", formulation="authors", discretisation="euler", tie_first_rate=True).kpis
    assert final["final_state"][1] < 1.0, final


def test_authors_formulation_gives_their_table_one_row():
    """V-A1, authors' formulation: time-to-goal 4.144 s (their run crosses at 4.144 s) and an error below 1e-5 m."""
    kpis = run_va1("hierarchical", formulation="authors").kpis
    assert kpis["time_to_goal_s"] == pytest.approx(4.144, abs=2e-3)
    assert kpis["position_error_m"] < 1e-5


@pytest.mark.parametrize("scenario", ["conflicting-goals", "multiple-tasks", "coverage-charging", "formation-centroid"])
def test_unknown_formulations_are_clear_errors(scenario):
    """A bad formulation is refused with the scenario's name and both choices, through the registry and directly."""
    with pytest.raises(TaskError, match="formulation 'code' is not one of paper, authors"):
        get(scenario).run(formulation="code")
    runner = get(scenario).runner
    with pytest.raises(TaskError, match="paper, authors"):
        runner(**{**get(scenario).resolve(), "formulation": "code"})


def test_weighted_kappa_5_completes_no_position_task(figure_two):
    """Fig. 2: with kappa = 5 neither x = 5 nor y = 10 is met (paper: fails all tasks)."""
    done = figure_two[5.0].kpis["completed"]
    assert not done[0] and not done[2]


def test_weighted_kappa_20_compromises(figure_two):
    """Fig. 2: with kappa = 20 x and y come within 0.1 of 5 and 10, but theta = pi/4 is lost."""
    err = figure_two[20.0].kpis["task_errors"]
    assert err[0] < 0.1 and err[2] < 0.1 and err[4] > 0.5


def test_weighted_kappa_100_completes_only_x(figure_two):
    """Fig. 2: with kappa = 100 (sigma = 1e-6) only T1 holds; y stays far from 10."""
    done = figure_two[100.0].kpis["completed"]
    assert done[0] and not done[2]


def test_sigma_explains_kappa_100(figure_two):
    """With sigma = 1e-12 the kappa = 100 run also reaches y = 10 (within 0.05)."""
    assert figure_two["sigma"].kpis["task_errors"][2] < 0.05


def test_run_command_writes_result_json(tmp_path):
    """`python -m hompc run conflicting-goals` writes result.json with kpis and timing, and the trajectory."""
    assert main(["run", "conflicting-goals", "--method", "weighted", "--kappa", "10", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["scenario"] == "conflicting-goals" and data["options"] == {
        "method": "weighted",
        "kappa": 10.0,
        "formulation": "paper",
    }
    assert {"time_to_goal_s", "position_error_m", "final_state"} <= set(data["kpis"])
    assert {"setup_s", "solve_s", "steps"} <= set(data["timing"]) and data["timing"]["steps"] == 200
    assert (tmp_path / "trajectory.npz").exists()


def test_run_command_takes_the_formulation(tmp_path, capsys):
    """`python -m hompc run multiple-tasks --formulation authors` records the formulation and reaches y = 10."""
    assert main(["run", "multiple-tasks", "--formulation", "authors", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["options"]["formulation"] == "authors" and data["kpis"]["final_state"][1] == pytest.approx(10, abs=1e-3)
    assert main(["run", "multiple-tasks", "--formulation", "code", "--out", str(tmp_path)]) == 2
    assert "paper, authors" in capsys.readouterr().err


def test_unknown_options_and_scenarios_are_clear_errors(capsys):
    """A wrong scenario name or option is refused with the valid choices."""
    assert main(["run", "no-such-scenario"]) == 2
    assert "known:" in capsys.readouterr().err
    with pytest.raises(ValueError, match="has no option fleet"):
        get("conflicting-goals").run(fleet="6u")
