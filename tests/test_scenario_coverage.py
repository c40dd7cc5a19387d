"""Section V-B1 (coverage + battery charging, Figs. 3 and 4): the paper's claims as tests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hompc import scenarios
from hompc.errors import TaskError
from hompc.scenarios.coverage_charging import initial_states, lloyd_reference, parameters, run, stations
from hompc.voronoi import coverage_cost, voronoi_centroids

FLEETS = ("6u", "4u2o")
CHARGING = (0, 1)
OTHERS = (2, 3, 4, 5)


@pytest.fixture(scope="module")
def runs():
    """Full 25 s runs through the registry, computed once per (fleet, method, switch)."""
    cache = {}

    def get(fleet="6u", method="hierarchical", switch="battery"):
        key = (fleet, method, switch)
        if key not in cache:
            cache[key] = scenarios.run("coverage-charging", method=method, fleet=fleet, switch=switch)
        return cache[key]

    return get


@pytest.mark.parametrize("fleet", FLEETS)
def test_low_battery_robots_reach_their_stations_by_25_s(runs, fleet):
    """Fig. 3(b)/4(b): robots 0 and 1 are at their charging stations at 25 s (within 0.5 m)."""
    res = runs(fleet)
    for r, d in res.kpis["station_distance_m"].items():
        assert d < 0.5, f"{fleet}: robot {r} ends {d:.3f} m from its station (claim: reached, tolerance 0.5 m)"
        assert res.kpis["time_to_station_s"][r] < 25.0, f"{fleet}: robot {r} never docked"
    q = res.sim.signals["battery"]
    assert np.all(q[-1, list(CHARGING)] > q[int(round(20.0 / res.sim.dt)), list(CHARGING)] - 0.05), (
        f"{fleet}: the docked robots should be recharging, charge {q[-1, :2].round(3)}"
    )


@pytest.mark.parametrize("fleet", FLEETS)
def test_the_other_four_robots_keep_covering_while_two_charge(runs, fleet):
    """'Coverage is still guaranteed by the other four robots': at 25 s they sit at their cell centroids."""
    res = runs(fleet)
    k = res.kpis
    assert k["max_centroid_distance_others_m"] < 1.0, (
        f"{fleet}: a covering robot is {k['max_centroid_distance_others_m']:.2f} m from its centroid (tolerance 1 m)"
    )
    ratio = k["coverage_cost"] / k["coverage_cost_docked_reference"]
    assert ratio < 1.02, (
        f"{fleet}: coverage cost at 25 s is {ratio:.4f} x the best the others can do with robots 0, 1 docked "
        "(tolerance 2 %)"
    )


@pytest.mark.parametrize("fleet", FLEETS)
def test_coverage_is_good_at_10_s_and_no_battery_is_low_yet(runs, fleet):
    """Fig. 3(a)/4(a): at 10 s the cost is within 1 % of Lloyd's optimum and every charge is above the threshold."""
    res = runs(fleet)
    k = int(round(10.0 / res.sim.dt))
    P = res.sim.positions[k]
    centroids, _, _ = voronoi_centroids(P, res.parameters.area)
    worst = np.max(np.linalg.norm(P - centroids, axis=1))
    assert worst < 1.0, f"{fleet}: at 10 s a robot is {worst:.2f} m from its centroid (tolerance 1 m)"
    best = coverage_cost(lloyd_reference(P, res.parameters.area), res.parameters.area)
    assert res.kpis["coverage_cost_10s"] < 1.01 * best, (
        f"{fleet}: cost at 10 s {res.kpis['coverage_cost_10s']:.5g} m^4, Lloyd's optimum from there {best:.5g} (1 %)"
    )
    q = res.sim.signals["battery"][k]
    assert np.all(q > res.parameters.threshold), f"{fleet}: a battery is already low at 10 s: {q.round(3)}"


@pytest.mark.parametrize("fleet", FLEETS)
def test_the_charging_switch_comes_from_the_battery_model(runs, fleet):
    """Switch=battery: robots 0 and 1 cross the threshold near 15 s; the crossing moves charging above coverage."""
    res = runs(fleet)
    q = res.sim.signals["battery"]
    lows = [e for e in res.sim.events if e.kind == "battery low"]
    assert sorted(e.robot for e in lows) == list(CHARGING), f"{fleet}: battery-low events {[e.robot for e in lows]}"
    for e in lows:
        k = int(round(e.time / res.sim.dt))
        first = int(np.flatnonzero(q[:, e.robot] < res.parameters.threshold)[0])
        assert k == first, f"{fleet}: robot {e.robot} switched at step {k} but its charge crossed at step {first}"
        assert abs(e.time - 15.0) <= 1.5, f"{fleet}: robot {e.robot} switched at {e.time:.1f} s (want 15 s +- 1.5)"
        names = res.sim.level_names[k]
        assert names.index(f"charge {e.robot}") < names.index("coverage"), f"{fleet}: priorities at switch {names}"
    assert all(np.min(q[:, r]) > res.parameters.threshold for r in OTHERS), f"{fleet}: another robot ran low"
    assert not any(e.kind == "priority" for e in res.sim.events), "no fixed switch in battery mode"


def test_the_fixed_switch_happens_at_15_s_regardless_of_the_battery(runs):
    """With switch=fixed the charging tasks move above coverage at exactly 15 s and the battery only records."""
    res = runs("6u", switch="fixed")
    assert not any(e.kind == "battery low" for e in res.sim.events), "the passive battery must not switch"
    (switch,) = [e for e in res.sim.events if e.kind == "priority"]
    assert switch.time == pytest.approx(15.0), f"fixed switch at {switch.time} s"
    k = int(round(15.0 / res.sim.dt))
    assert "coverage" in res.sim.level_names[k - 1][3], "coverage is the first task level before 15 s"
    assert res.sim.level_names[k][3:6] == ("charge 0", "charge 1", "coverage"), res.sim.level_names[k]
    assert all(d < 0.5 for d in res.kpis["station_distance_m"].values()), res.kpis["station_distance_m"]


@pytest.mark.parametrize(("fleet", "method"), [("6u", "hierarchical"), ("4u2o", "hierarchical"), ("6u", "weighted")])
def test_input_and_rate_limits_hold_for_every_robot(runs, fleet, method):
    """Eqs. (17)-(18): applied inputs (from rest) and every plan stay within the input and rate limits (1e-6)."""
    res = runs(fleet, method)
    assert res.kpis["max_input_limit_violation"] < 1e-6, f"{fleet} {method}: {res.kpis['max_input_limit_violation']}"
    assert res.kpis["max_rate_limit_violation"] < 1e-6, f"{fleet} {method}: {res.kpis['max_rate_limit_violation']}"
    saturated = any(np.any(np.isclose(np.abs(u[:, 0]), 5.0, atol=1e-6)) for u in res.sim.inputs)
    assert saturated, f"{fleet} {method}: the run should reach the 5 m/s limit at least once"


def test_weighted_charging_robot_settles_off_its_station_by_the_closed_form(runs):
    """Weighted (charging 1, coverage 1/kappa): the robot rests |c - s| / (1 + kappa^2) from its station (+-25 %)."""
    res = runs("6u", "weighted")
    kappa = res.options["kappa"]
    P = res.sim.positions[-1]
    centroids, _, _ = voronoi_centroids(P, res.parameters.area)
    st = stations(6)
    for r in CHARGING:
        predicted = np.linalg.norm(centroids[r] - st[r]) / (1 + kappa**2)
        got = res.kpis["station_distance_m"][str(r)]
        assert got == pytest.approx(predicted, rel=0.25), f"robot {r}: {got:.4f} m, closed form {predicted:.4f} m"
        hierarchical = runs("6u").kpis["station_distance_m"][str(r)]
        assert hierarchical < 0.5 * got, f"robot {r}: the hierarchy docks closer ({hierarchical:.4f} m)"


def test_result_json_holds_scenario_options_kpis_and_timing(runs, tmp_path):
    """``result.json`` carries the scenario, its options, the KPIs and the timing; the trajectory goes beside it."""
    paths = runs("4u2o").save(tmp_path)
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["scenario"] == "coverage-charging"
    assert data["options"] == {
        "method": "hierarchical",
        "kappa": None,
        "fleet": "4u2o",
        "switch": "battery",
        "formulation": "paper",
    }
    for key in (
        "coverage_cost",
        "min_inter_robot_distance_m",
        "switch_times_s",
        "station_distance_m",
        "time_to_station_s",
        "max_centroid_distance_others_m",
        "battery_final",
    ):
        assert key in data["kpis"], f"missing KPI {key}"
    assert data["timing"]["steps"] == 250 and data["timing"]["setup_s"] > 0 and data["timing"]["solve_s"] > 0
    traj = np.load(paths[1])
    assert traj["signal_battery"].shape == (251, 6) and traj["signal_coverage_cost"].shape == (251,)


def test_stations_sit_at_the_corners_and_options_are_checked():
    """Robot j charges at ((2((j//2) mod 2)-1) 19, (2(j mod 2)-1) 19); an unknown fleet names the choices."""
    np.testing.assert_array_equal(stations(6)[:4], [[-19, -19], [-19, 19], [19, -19], [19, 19]])
    with pytest.raises(TaskError, match="6u, 4u2o"):
        scenarios.get("coverage-charging").resolve(fleet="3u")


def test_authors_formulation_charges_robots_0_and_1_after_the_fixed_switch():
    """formulation="authors": fixed 15 s switch, charging tasks only for robots 0 and 1, both docked at 25 s."""
    res = run(formulation="authors")
    assert res.options["switch"] == "fixed" and res.options["formulation"] == "authors"
    assert [e.time for e in res.sim.events if e.kind == "priority"] == [15.0]
    assert {n for names in res.sim.level_names for n in names} >= {"charge 0+charge 1"}
    assert all(d < 1e-3 for d in res.kpis["station_distance_m"].values()), res.kpis["station_distance_m"]


def test_authors_initial_draw_is_the_legacy_generator_order():
    """initial_draw="authors": 2 draws per robot skipped, then (x, y, theta) per unicycle from RandomState(0)."""
    legacy = np.random.RandomState(0)
    legacy.random_sample(12)
    expected = [legacy.random_sample(3) * [10, 10, 2 * np.pi] - [5, 5, 0] for _ in range(6)]
    np.testing.assert_allclose(initial_states("6u", parameters("authors")), expected, atol=0)
