"""``bench rtf --scenario circle-swap``: whole swap runs per case, the promised fields, budgets, the command line."""

import json

import numpy as np
import pytest

from hompc.__main__ import main
from hompc.bench.swap import (
    CROWDED_DEFINITION,
    StepRecorder,
    bench_swap,
    crowded_mask,
    distance_fields,
    growth_fit,
    load_swap,
    swap_case_id,
    swap_cases,
    target_rows,
    write_swap,
)
from hompc.errors import TaskError
from hompc.scenarios import circle_swap as cs
from hompc.sim import simulate

RECORD_FIELDS = {
    "case_id",
    "n_r",
    "n_c",
    "fleet",
    "method",
    "seed",
    "dt",
    "duration_s",
    "steps",
    "step_median_ms",
    "step_p95_ms",
    "step_max_ms",
    "rtf_median",
    "rtf_p95",
    "rtf_max",
    "peak_rss_mb",
    "min_inter_robot_distance_m",
    "goals_reached",
    "time_all_goals_s",
    "max_final_goal_error_m",
    "crowded",
    "collision_rows",
    "priority",
    "machine",
    "versions",
    "status",
    "budget_s",
}


@pytest.fixture(scope="module")
def small_bench():
    """Four omni robots, both methods, 2 s each, in fresh processes."""
    return bench_swap(robots=[4], fleets=["omni"], methods=["hierarchical", "weighted"], duration_s=2.0, workers=2)


def test_swap_records_carry_the_promised_fields(small_bench):
    """Each case gives one record with the step percentiles, KPIs, crowded block, rows, priority check and machine."""
    records, steps = small_bench
    assert [r["method"] for r in records] == ["hierarchical", "weighted"]
    for r in records:
        assert RECORD_FIELDS <= set(r), RECORD_FIELDS - set(r)
        assert r["status"] == "ok" and r["complete"]
        assert (r["n_r"], r["n_c"], r["fleet"], r["dt"]) == (4, 4, "omni", 0.05)
        assert r["steps"] == r["steps_planned"] == 40
        assert r["machine"]["threads"]["OPENBLAS_NUM_THREADS"] == "1"
        assert r["rtf_median"] == pytest.approx(r["step_median_ms"] / 1e3 / r["dt"])
        assert r["step_median_ms"] <= r["step_p95_ms"] <= r["step_max_ms"]
        # 6 pairs x the collision steps 1..3 (terminal rest makes step 4 repeat step 3)
        assert r["collision_rows"]["all_pairs"] == 18
        assert r["collision_rows"]["kept_max"] <= 18
        assert r["crowded"]["definition"] == CROWDED_DEFINITION
        # CPU seconds per wall second of the child over each step: at most one core, and some of it
        assert 0.0 < r["cpu_share"]["p05"] <= r["cpu_share"]["median"] <= 1.05
        ref = r["host_reference"]  # the host's speed around the run (a fixed workload, before and after)
        assert r["host_reference_ms"] == max(ref["before_ms"], ref["after_ms"]) > 0.0
        assert r["runs"] == 1 and r["discarded_host_reference_ms"] == [] and r["retry_slower"] is None
    h, w = records
    assert h["priority"] == {"checked_steps": 40, "passed_every_step": True, "first_failure": None}
    assert w["priority"]["checked_steps"] == 0 and w["priority"]["passed_every_step"] is None
    assert h["min_inter_robot_distance_m"] >= 0.5 - 1e-3


def test_swap_percentiles_come_from_the_per_step_arrays(small_bench):
    """The record's percentiles, crowded block and row counts are those of the stored per-step arrays."""
    records, steps = small_bench
    for r in records:
        a = steps[r["case_id"]]
        assert a["step_s"].shape == a["rows_kept"].shape == a["centre_fraction"].shape == (r["steps"],)
        assert r["step_p95_ms"] == pytest.approx(1e3 * np.percentile(a["step_s"], 95))
        crowd = crowded_mask(a["centre_fraction"])
        assert not crowd[0], "the robots start on the circle, not near the centre"
        assert 0 < r["crowded"]["steps"] == crowd.sum() < r["steps"]
        assert r["crowded"]["step_median_ms"] == pytest.approx(1e3 * np.median(a["step_s"][crowd]))
        # the plant's smallest pair distance after each step; four robots start 4 m apart, so the
        # run's minimum (the KPI, start included) is one of them
        assert r["min_inter_robot_distance_m"] == pytest.approx(a["min_distance_m"].min(), abs=1e-12)


def test_the_reach_bound_keeps_fewer_rows_than_all_pairs_while_robots_are_apart():
    """At 14 robots on the circle (273 pair rows, above the bound's threshold) most rows are ruled out."""
    p = cs.Parameters(n_robots=14, duration_s=0.3)
    mpc, tasks = cs.build("hierarchical", 10.0, p)
    rec = StepRecorder(tasks["collision"], p.radius)
    simulate(mpc, cs.initial_states(p, list(mpc.fleet)), p.duration, events=[rec], progress=False)
    assert len(rec.rows) == 6
    for row in rec.rows:
        assert row["rows_all"] == 91 * 3
        assert row["rows_kept"] < row["rows_all"] / 2
        assert row["priority_ok"] is True
        assert row["centre_fraction"] == 0.0


def test_swap_case_over_budget_is_reported_with_what_it_managed():
    """A 100-robot run stopped after a few seconds comes back 'over budget' with the steps it finished.

    (100 robots: a 40-robot run can finish all its steps within the budget on a fast machine.)
    """
    (rec,), steps = bench_swap(robots=[100], methods=["hierarchical"], budget_s=6.0, workers=1)
    assert rec["status"] == "over budget" and not rec["complete"]
    assert rec["steps"] < rec["steps_planned"]
    assert rec["elapsed_s"] < 20.0
    assert rec["step_max_is_lower_bound"] is True
    assert rec["goals_reached"] is None  # unknown: the run did not end
    a = steps[rec["case_id"]]
    assert a["step_s"].size == rec["steps"]
    if rec["steps"]:
        assert rec["step_median_ms"] == pytest.approx(1e3 * np.median(a["step_s"]))
    (row,) = [t for t in target_rows([rec]) if t["case_id"] == rec["case_id"] and "rtf_p95" in t["target"]]
    assert row["met"] is False and row["note"].startswith(f"stopped by the budget after {rec['steps']}/")


def test_growth_fit_recovers_a_known_power_law():
    """Crowded medians of c N^1.5 give the slope 1.5; one fleet size gives no fit."""
    recs = [
        {
            "n_r": n,
            "fleet": "omni",
            "method": "hierarchical",
            "complete": True,
            "step_median_ms": 1.0,
            "crowded": {"step_median_ms": 0.2 * n**1.5},
        }
        for n in (10, 20, 40, 100)
    ]
    fit = growth_fit(recs)
    assert fit["slope"] == pytest.approx(1.5) and fit["robots"] == [10, 20, 40, 100]
    assert np.exp(fit["intercept"]) == pytest.approx(0.2)
    assert growth_fit(recs[:1]) is None
    partial = [dict(recs[-1], complete=False, n_r=200, crowded={"step_median_ms": 1e6})]
    assert growth_fit(recs + partial)["robots"] == [10, 20, 40, 100], "a cut run is left out by default"


def test_bad_swap_options_name_the_value_and_the_choices():
    """An unknown fleet or method, or N < 1, is a TaskError that lists the choices."""
    with pytest.raises(TaskError, match="fleet 'tank' is not one of omni, mixed"):
        swap_cases(robots=[4], fleets=["tank"])
    with pytest.raises(TaskError, match="method 'greedy' is not one of hierarchical, weighted"):
        swap_cases(robots=[4], methods=["greedy"])
    with pytest.raises(TaskError, match="robots must be integers >= 1, got 0"):
        swap_cases(robots=[0])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "circle-swap", "--fleet", "tank"], "invalid choice: 'tank' (choose from 'omni', 'mixed')"),
        (["--scenario", "swap"], "invalid choice: 'swap' (choose from 'coverage', 'circle-swap')"),
        (["--scenario", "circle-swap", "--methods", "greedy"], "invalid choice: 'greedy'"),
    ],
)
def test_rtf_command_rejects_unknown_choices(argv, message, capsys):
    """argparse stops on an unknown scenario, fleet or method and lists the choices."""
    with pytest.raises(SystemExit):
        main(["bench", "rtf", *argv])
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "circle-swap", "--robots", "0"], "--robots must be integers >= 1, got 0"),
        (["--scenario", "circle-swap", "--steps", "3"], "--steps applies to --scenario coverage only"),
        (["--fleet", "omni"], "--fleet applies to --scenario circle-swap only"),
        (["--scenario", "circle-swap", "--merge"], "--merge needs --json"),
    ],
)
def test_rtf_command_rejects_options_of_the_other_scenario(argv, message):
    """Options that do not apply, or N < 1, stop the command with a message saying why."""
    with pytest.raises(SystemExit, match=message):
        main(["bench", "rtf", *argv])


def test_swap_command_writes_the_document_and_merges_by_case(tmp_path, capsys):
    """`bench rtf --scenario circle-swap --json OUT` writes records and per-step arrays; --merge keeps other cases."""
    out = tmp_path / "swap.json"
    base = ["bench", "rtf", "--scenario", "circle-swap", "--robots", "2", "--duration", "0.5", "--json", str(out)]
    assert main([*base, "--methods", "hierarchical"]) == 0
    text = capsys.readouterr().out
    assert "crowd" in text and "wrote" in text
    assert main([*base, "--methods", "weighted", "--merge"]) == 0
    doc, steps = load_swap(out)
    ids = [r["case_id"] for r in doc["records"]]
    assert ids == [swap_case_id(2, "omni", "hierarchical"), swap_case_id(2, "omni", "weighted")]
    assert set(steps) == set(ids) and steps[ids[0]]["step_s"].size == 10
    assert doc["crowded_definition"] == CROWDED_DEFINITION
    assert json.loads(out.read_text())["steps_file"] == "swap_steps.npz"
    # merging the same case again replaces it instead of adding a second record
    write_swap(out, doc["records"][:1], {ids[0]: steps[ids[0]]}, merge=True)
    assert [r["case_id"] for r in load_swap(out)[0]["records"]] == ids


def test_skip_done_runs_only_the_cases_missing_from_the_record(tmp_path, capsys):
    """`--merge --skip-done` leaves recorded complete cases alone and adds the missing ones."""
    out = tmp_path / "swap.json"
    base = ["bench", "rtf", "--scenario", "circle-swap", "--robots", "2", "--duration", "0.5", "--json", str(out)]
    assert main([*base, "--methods", "hierarchical"]) == 0
    first = load_swap(out)[0]["records"][0]
    capsys.readouterr()
    assert main([*base, "--merge", "--skip-done"]) == 0
    text = capsys.readouterr().out
    assert f"skipped {first['case_id']}: already recorded" in text
    records = load_swap(out)[0]["records"]
    assert [r["method"] for r in records] == ["hierarchical", "weighted"]
    assert records[0]["measured_at"] == first["measured_at"] and records[0]["worker_pid"] == first["worker_pid"]
    with pytest.raises(SystemExit, match="--skip-done needs --merge"):
        main([*base, "--skip-done"])


def test_each_finished_case_is_handed_over_as_it_ends():
    """`on_record` sees every case when it ends, so a sweep stopped later keeps the finished cases."""
    seen = []

    def note(rec, arrays):
        seen.append((rec["case_id"], arrays["step_s"].size))

    records, _ = bench_swap(robots=[2, 3], methods=["hierarchical"], duration_s=0.3, workers=2, on_record=note)
    assert sorted(seen) == sorted((r["case_id"], r["steps"]) for r in records)
    assert len(seen) == 2


def test_starts_closer_than_d_s_are_judged_from_when_the_fleet_is_separated():
    """A run whose starts overlap is separated at the first sample >= d_s - 1 mm, and judged from there."""
    d = np.array([0.2, 0.45, 0.4995, 0.52, 0.6])
    out = distance_fields(d, 0.1, 0.05, 0.5)
    assert out == {
        "initial_min_inter_robot_distance_m": 0.1,
        "separated_at_s": pytest.approx(0.15),
        "min_distance_once_separated_m": pytest.approx(0.4995),
    }
    assert distance_fields(d[:2], 0.1, 0.05, 0.5)["separated_at_s"] is None, "never separated"
    apart = distance_fields(np.array([0.7, 0.51]), 1.2, 0.05, 0.5)
    assert apart["separated_at_s"] == 0.0 and apart["min_distance_once_separated_m"] == pytest.approx(0.51)
    rec = {
        "case_id": "omni-n100-c4-hierarchical-s0", "n_r": 100, "fleet": "omni", "method": "hierarchical",
        "complete": True, "status": "ok", "steps": 5, "steps_planned": 5, "goals_reached": 100, "peak_rss_mb": 100.0,
        "min_inter_robot_distance_m": 0.1, "priority": {"passed_every_step": True}, **out,
    }  # fmt: skip
    (row,) = [t for t in target_rows([rec]) if t["case_id"] == rec["case_id"] and "distance" in t["target"]]
    assert row["met"] and "starts are 0.100 m apart" in row["note"] and "separated at 0.15 s" in row["note"]
    (row,) = [t for t in target_rows([dict(rec, min_distance_once_separated_m=0.45)]) if "distance" in t["target"]]
    assert not row["met"] and "min distance 0.4500 m after separating" in row["note"]


def test_the_host_reference_times_a_fixed_workload_that_does_not_depend_on_hompc():
    """The reference repeats the same numpy, scipy and DAQP calls: its median is positive and says what it timed."""
    from hompc.bench.machine import REFERENCE_WORKLOAD, host_reference

    ref = host_reference(repeats=2)
    assert ref["workload"] == REFERENCE_WORKLOAD and ref["repeats"] == 2
    assert 0.0 < ref["ms"] < 5000.0


def _fake_sweep(monkeypatch, references: dict, step_ms: dict):
    """bench_swap with every run faked: case ``c``'s k-th run has host reference ``references[c][k]``."""
    import hompc.bench.swap as swap

    calls = {c: 0 for c in references}

    def record(out):
        c = out["case"]["case_id"]
        k = calls[c]
        calls[c] += 1
        rec = {"case_id": c, "fleet": "omni", "method": "hierarchical", "n_c": 4, "n_r": out["case"]["n_r"],
               "seed": 0, "host_reference_ms": references[c][k], "runs": 1, "discarded_host_reference_ms": [],
               "step_p95_ms": step_ms[c][k]}  # fmt: skip
        return rec, {"step_s": np.zeros(1)}

    def sweep(cases, *, on_result, **_):
        for case in cases:
            on_result({"case": case})

    monkeypatch.setattr(swap, "_swap_record", record)
    monkeypatch.setattr(swap, "sweep", sweep)
    return calls


def test_slow_cases_run_again_and_the_run_the_host_ran_fastest_is_kept(monkeypatch):
    """A case over F times the sweep's lowest reference runs again; the kept run is chosen by its reference only."""
    ids = {n: swap_case_id(n, "omni", "hierarchical") for n in (10, 20, 40)}
    refs = {ids[10]: [40.0], ids[20]: [80.0, 44.0], ids[40]: [90.0, 95.0, 100.0]}
    # the step times favour the runs the host ran slower: the choice must not look at them
    steps = {ids[10]: [5.0], ids[20]: [1.0, 9.0], ids[40]: [9.0, 2.0, 1.0]}
    calls = _fake_sweep(monkeypatch, refs, steps)
    seen = []
    records, _ = bench_swap(robots=[10, 20, 40], methods=["hierarchical"], retry_slower=1.25,
                            on_record=lambda r, a: seen.append((r["case_id"], r["runs"])))  # fmt: skip
    by = {r["case_id"]: r for r in records}
    assert calls == {ids[10]: 1, ids[20]: 2, ids[40]: 3}  # 40 ms is the lowest: 50 ms is the limit
    assert (by[ids[10]]["runs"], by[ids[10]]["host_reference_ms"]) == (1, 40.0)
    assert by[ids[20]]["host_reference_ms"] == 44.0 and by[ids[20]]["step_p95_ms"] == 9.0
    assert by[ids[20]]["runs"] == 2 and by[ids[20]]["discarded_host_reference_ms"] == [80.0]
    assert by[ids[40]]["host_reference_ms"] == 90.0 and by[ids[40]]["step_p95_ms"] == 9.0
    assert by[ids[40]]["runs"] == 3 and by[ids[40]]["discarded_host_reference_ms"] == [95.0, 100.0]
    assert seen[-1] == (ids[40], 3)  # the kept record is handed over again with its count of runs


def test_without_retry_slower_every_case_runs_once(monkeypatch):
    ids = [swap_case_id(n, "omni", "hierarchical") for n in (10, 20)]
    calls = _fake_sweep(monkeypatch, {ids[0]: [40.0], ids[1]: [400.0]}, {ids[0]: [1.0], ids[1]: [1.0]})
    records, _ = bench_swap(robots=[10, 20], methods=["hierarchical"])
    assert calls == {ids[0]: 1, ids[1]: 1} and all(r["runs"] == 1 for r in records)
    with pytest.raises(TaskError, match="retry_slower must be at least 1, got 0.5"):
        bench_swap(robots=[10], methods=["hierarchical"], retry_slower=0.5)
