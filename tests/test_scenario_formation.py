"""Section V-B2 (Figs. 5 and 6): the paper's claims on the formation-centroid scenario, as tests."""

import json

import numpy as np
import pytest

from hompc import scenarios
from hompc.errors import TaskError
from hompc.scenarios.formation_centroid import (
    ORDERS,
    PAPER,
    Parameters,
    formation_distances,
    initial_positions,
    parameters,
    run,
)

SAFETY = Parameters().safety_distance_m


@pytest.fixture(scope="module")
def runs():
    """The hierarchical runs of both orders (about 1 s each)."""
    return {order: run("hierarchical", order) for order in ORDERS}


def test_formation_is_the_square_of_the_facts():
    """Ten pairs: edges 3 m, diagonals 3 sqrt 2 m, robot 4 at 2.12 m from every vertex."""
    d = formation_distances(3.0)
    assert len(d) == 10
    assert all(d[e] == 3.0 for e in [(0, 1), (1, 2), (2, 3), (3, 0)])
    assert d[(0, 2)] == d[(1, 3)] == pytest.approx(3 * np.sqrt(2))
    assert all(d[(i, 4)] == pytest.approx(2.1213, abs=1e-4) for i in range(4))


def test_default_start_is_admissible_and_in_the_box():
    """The seeded start lies in [-1, 1] x [1.5, 3.5] with every pair at least 0.5 m apart."""
    start = initial_positions()
    assert np.all((start[:, 0] >= -1) & (start[:, 0] <= 1) & (start[:, 1] >= 1.5) & (start[:, 1] <= 3.5))
    gaps = [np.linalg.norm(start[i] - start[j]) for i in range(5) for j in range(i + 1, 5)]
    assert min(gaps) >= SAFETY, f"seed {Parameters().seed} starts with a pair {min(gaps):.3f} m apart"


@pytest.mark.parametrize("order", ORDERS)
def test_robots_never_closer_than_safety_distance(runs, order):
    """Inter-robot distance never below 0.5 m - 1e-3 (Figs. 5b, 6b)."""
    d = runs[order].kpis["min_inter_robot_distance_m"]
    assert d >= SAFETY - 1e-3, f"{order}: robots came {d:.4f} m close (< {SAFETY} m)"


def test_collision_avoidance_separates_a_too_close_start():
    """From a start with two robots 5 cm apart (seed 5), every pair is 0.5 m apart from the first step on."""
    res = run("hierarchical", "centroid-first", seed=5)
    _, D = res.sim.pair_distances()
    assert D[0].min() < 0.1
    assert D[1:].min() >= SAFETY - 1e-3, f"after the first step a pair is {D[1:].min():.4f} m apart"


@pytest.mark.parametrize("order", ORDERS)
def test_obstacle_is_never_entered(runs, order):
    """Every robot stays outside the 3 m disc around (10, 0.5) (clearance >= -1e-6 m)."""
    c = runs[order].kpis["min_obstacle_clearance_m"]
    assert c >= -1e-6, f"{order}: a robot entered the obstacle by {-c:.2e} m"


def test_centroid_velocity_is_exact_with_centroid_first(runs):
    """Centroid velocity error at most 1e-3 m/s over the whole run with centroid first (paper: 0 m/s)."""
    e = runs["centroid-first"].kpis["max_centroid_velocity_error_mps"]
    assert e <= 1e-3, f"centroid-first: centroid velocity error reached {e:.2e} m/s"


def test_centroid_error_near_paper_value_with_formation_first(runs):
    """With formation first the centroid error peaks at 0.7 +- 0.2 m/s during the evasion (paper: 0.7 m/s).

    The tolerance is the seed spread: over seeds 0-11 the peak after settling lies in 0.69-0.89 m/s.
    """
    k = runs["formation-first"].kpis
    e = k["max_centroid_velocity_error_after_settling_mps"]
    paper = PAPER["formation-first"]["max_centroid_velocity_error_mps"]
    assert abs(e - paper) <= 0.2, f"formation-first: centroid error peak {e:.3f} m/s, paper {paper} m/s"
    assert 5.0 <= k["centroid_velocity_error_peak_time_s"] <= 12.0, "the peak should come while passing the obstacle"


def test_formation_holds_through_the_evasion_with_formation_first(runs):
    """With formation first the formation error stays below 1 mm once formed (the obstacle is avoided in formation)."""
    e = runs["formation-first"].kpis["max_formation_error_after_settling_m"]
    assert e <= 1e-3, f"formation-first: formation error {e:.2e} m after settling"


def test_formation_breaks_temporarily_with_centroid_first(runs):
    """With centroid first the formation breaks by more than 1 m at the obstacle and is whole again at the end."""
    k = runs["centroid-first"].kpis
    assert k["max_formation_error_after_settling_m"] > 1.0, "centroid-first: the formation never broke"
    assert k["final_formation_error_m"] <= 1e-3, f"centroid-first: formation error {k['final_formation_error_m']} m"


def test_weighted_centroid_first_only_approximates_the_reference():
    """Weighted (kappa = 10), the centroid error with centroid first is well above the hierarchy's 1e-3 m/s."""
    e = run("weighted", "centroid-first", 10.0).kpis["max_centroid_velocity_error_after_settling_mps"]
    assert e > 1e-2, f"weighted centroid-first error {e:.2e} m/s: no compromise visible"


def test_result_json_has_the_required_keys(runs, tmp_path):
    """result.json holds the scenario, options, the four V-B2 KPIs and the timing; the trajectory is beside it."""
    runs["formation-first"].save(tmp_path)
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["scenario"] == "formation-centroid"
    assert data["options"]["order"] == "formation-first" and data["options"]["method"] == "hierarchical"
    for key in (
        "min_inter_robot_distance_m",
        "min_obstacle_clearance_m",
        "max_centroid_velocity_error_mps",
        "max_formation_error_m",
    ):
        assert isinstance(data["kpis"][key], float), f"kpis[{key!r}] missing or not a number"
    assert {"setup_s", "solve_s", "steps"} <= set(data["timing"]) and data["timing"]["steps"] == 200
    assert (tmp_path / "trajectory.npz").exists()


def test_unknown_order_is_an_error_naming_the_choices():
    """An unknown order raises TaskError listing formation-first and centroid-first."""
    with pytest.raises(TaskError, match="formation-first, centroid-first"):
        scenarios.get("formation-centroid").resolve(order="sideways")


def test_authors_formulation_writes_their_rows_and_keeps_the_paper_peak():
    """formulation="authors": collision rows at step 1, squared formation rows at the end; peak 0.7 m/s (+- 0.05)."""
    res = run(formulation="authors")
    p = parameters("authors")
    assert p.collision_steps == (1,) and p.formation_steps == (-1,) and p.formation_form == "squared"
    np.testing.assert_allclose(res.sim.positions[0], initial_positions(p))
    peak = res.kpis["max_centroid_velocity_error_after_settling_mps"]
    assert peak == pytest.approx(PAPER["formation-first"]["max_centroid_velocity_error_mps"], abs=0.05), peak
