"""`bench authors`: the driver protocol on a stand-in for the authors' packages, the records, the replay,
and the committed records checked against their own trajectories. None of it needs the authors' checkout."""

from __future__ import annotations

import ast
import json
import os
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hompc.__main__ import main
from hompc.bench.authors import (
    AUTHORS_CASES,
    DRIVER,
    AuthorsBenchError,
    ReplayCascadeEnds,
    bench_authors,
    check_authors_result,
    compare,
    hompc_run,
    run_authors_driver,
)
from hompc.bench.tables import format_authors

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "bench" / "authors.json"
TRAJECTORIES = ROOT / "bench" / "authors_trajectories.npz"

#: A stand-in for the authors' two packages: same module names and entry points, trivial dynamics.
FAKE_TOY = """
import numpy as np

def evolve(s, u_star, dt):
    return [[x + dt * np.array([1.0, 0.5, 0.0]) for x in s[0]], []]

def exp(initial_state, hierarchical=True, solver=None, visual_method=None, weights=None, s_histories=()):
    import hierarchical_qp.hierarchical_qp as hq
    s = initial_state
    for k in range(200):
        print(k, s)
        hq.HierarchicalQP()._solve_qp(None, None, None, None, 3 if k == 5 else 4)
        s = evolve(s, None, 0.1)
    print("Time to reach the goal: 4.04 s")
"""
FAKE_QP = """
class HierarchicalQP:
    def _solve_qp(self, H, p, C, d, priority):
        return None if priority == 3 else [0.0]
"""


@pytest.fixture(scope="module")
def fake_authors(tmp_path_factory) -> str:
    root = tmp_path_factory.mktemp("fake_authors")
    for pkg, modules in (
        ("hierarchical_optimization_mpc", {"toy_problem_1": FAKE_TOY}),
        ("hierarchical_qp", {"hierarchical_qp": FAKE_QP}),
    ):
        (root / pkg).mkdir()
        (root / pkg / "__init__.py").write_text("")
        for name, text in modules.items():
            (root / pkg / f"{name}.py").write_text(textwrap.dedent(text))
    return str(root)


def test_driver_imports_only_the_stdlib_numpy_and_the_authors_packages():
    """The driver runs in the authors' environment: no hompc, nothing but stdlib, numpy and their two packages."""
    tree = ast.parse(DRIVER.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    allowed = set(sys.stdlib_module_names) | {"numpy", "hierarchical_optimization_mpc", "hierarchical_qp"}
    assert names <= allowed, f"the driver imports {sorted(names - allowed)}"
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "attr", "") == "import_module"]
    assert calls, "the scenario modules are imported by name"


def test_driver_records_the_trajectory_the_failed_levels_and_the_walls(fake_authors):
    """The driver, run by another interpreter, reports the plant states, [step, priority] failures and timed runs."""
    seen = []
    data = run_authors_driver(sys.executable, fake_authors, ["a1-hierarchical"], repeats=2, progress=seen.append)
    (case,) = data["cases"]
    S = np.asarray(case["states"])
    assert S.shape == (201, 1, 3)
    np.testing.assert_allclose(S[-1, 0], [20.0, 10.0, 0.0], atol=1e-9)
    assert case["failed_level_qps"] == [[5, 3]] and case["level_qps"] == 200
    assert len(case["walls_s"]) == 2 and [p["repeat"] for p in seen] == [0, 1]
    assert case["printed"] == ["Time to reach the goal: 4.04 s"]
    assert case["arguments"] == {"hierarchical": True}


def test_the_timed_runs_of_both_sides_alternate(fake_authors, monkeypatch):
    """Per repeat one driver process (their warm-up and one timed run), then hompc's timed run: walls in pairs."""
    import hompc.bench.authors as authors_module

    order = []
    real_driver, real_run = authors_module.run_authors_driver, authors_module.hompc_run

    def driver(python, pythonpath, cases, repeats=3, **kw):
        order.append(("authors", tuple(cases), repeats))
        return real_driver(python, pythonpath, cases, repeats, **kw)

    def run(scenario, options, formulation, *args, closed_loop_only=False, **kw):
        order.append(("hompc", options.get("method"), "timed" if closed_loop_only else "recorded"))
        return real_run(scenario, options, formulation, *args, closed_loop_only=closed_loop_only, **kw)

    monkeypatch.setattr(authors_module, "run_authors_driver", driver)
    monkeypatch.setattr(authors_module, "hompc_run", run)
    records, _ = bench_authors(
        sys.executable,
        fake_authors,
        cases=["a1-hierarchical", "a1-weighted-10"],
        formulations=("paper",),
        repeats=2,
        progress=None,
    )
    pairs = []
    for case, method in (("a1-hierarchical", "hierarchical"), ("a1-weighted-10", "weighted")):
        pairs += [
            ("authors", (case,), 1),
            ("hompc", method, "recorded"),
            ("hompc", method, "timed"),
            ("authors", (case,), 1),
            ("hompc", method, "timed"),
        ]
    assert order == pairs
    assert [r["authors_case"] for r in records] == ["a1-hierarchical", "a1-weighted-10"]
    for r in records:
        assert len(r["authors_walls_s"]) == len(r["hompc_walls_s"]) == 2
        assert r["ratio"] == pytest.approx(np.median(r["authors_walls_s"]) / np.median(r["hompc_walls_s"]))


def test_driver_failures_and_malformed_answers_are_clear_errors(fake_authors, tmp_path):
    """A missing interpreter, a crashing driver or an answer off the protocol raise AuthorsBenchError."""
    with pytest.raises(AuthorsBenchError, match="does not exist"):
        run_authors_driver(str(tmp_path / "no-python"), fake_authors, ["a1-hierarchical"])
    with pytest.raises(AuthorsBenchError, match="exited with code"):
        run_authors_driver(sys.executable, str(tmp_path), ["a1-hierarchical"], repeats=0)  # no packages there
    good = {"case": "a1-hierarchical", "states": [[[0, 0, 0]], [[1, 0, 0]]], "initial_states": [[0, 0, 0]],
            "walls_s": [1.0], "failed_level_qps": [], "level_qps": 0}  # fmt: skip
    check_authors_result({"cases": [good]}, ["a1-hierarchical"], 1)
    with pytest.raises(AuthorsBenchError, match="asked for"):
        check_authors_result({"cases": [good]}, ["a2-hierarchical"], 1)
    with pytest.raises(AuthorsBenchError, match="positive walls"):
        check_authors_result({"cases": [good]}, ["a1-hierarchical"], 3)
    with pytest.raises(AuthorsBenchError, match="does not start"):
        check_authors_result({"cases": [{**good, "initial_states": [[9, 9, 9]]}]}, ["a1-hierarchical"], 1)


def test_bench_command_writes_records_and_trajectories(fake_authors, tmp_path, capsys):
    """`bench authors` with the stand-in: records with the promised fields, ratio and deviation, npz written."""
    out = tmp_path / "authors.json"
    argv = ["bench", "authors", "--python", sys.executable, "--pythonpath", fake_authors]
    assert main([*argv, "--cases", "a1-hierarchical", "--repeats", "1", "--json", str(out)]) == 0
    records = json.loads(out.read_text())
    traj = np.load(tmp_path / "authors_trajectories.npz")
    assert [r["formulation"] for r in records] == ["paper", "authors"]
    for r in records:
        for key in ("scenario", "variant", "authors_wall_s", "hompc_wall_s", "ratio", "max_position_deviation_m",
                    "final_state_authors", "final_state_hompc", "machine", "versions", "authors_versions",
                    "hompc_wall_covers", "authors_wall_covers", "source"):  # fmt: skip
            assert key in r, key
        assert r["scenario"] == "V-A1" and r["ratio"] == pytest.approx(r["authors_wall_s"] / r["hompc_wall_s"])
        H, A = traj[f"hompc_{r['formulation']}__a1-hierarchical"], traj["authors__a1-hierarchical"]
        assert r["max_position_deviation_m"] == pytest.approx(np.linalg.norm(H[:, 0, :2] - A[:, 0, :2], axis=1).max())
        np.testing.assert_allclose(r["final_state_authors"], [[20.0, 10.0, 0.0]], atol=1e-9)
        assert r["time_to_goal_authors_printed_s"] == 4.04 and r["authors_cascade_ends"] == {"5": 3}
    assert records[1]["replay"]["replayed_steps"] == 1
    assert "hompc_authors_replayed__a1-hierarchical" in traj
    assert "ratio" in capsys.readouterr().out and "V-A1 prioritized" in format_authors(records)


def test_replay_leaves_out_the_failed_level_and_those_below_for_that_step_only():
    """ReplayCascadeEnds: at step 2 only the levels above the failed one are solved; the next step has them all."""
    res = hompc_run("multiple-tasks", {"method": "hierarchical"}, "authors", events=[ReplayCascadeEnds({2: 4})])
    names = res.sim.level_names
    assert len(names[2]) == 4 and names[2][-1].startswith("T1") and len(names[1]) == len(names[3]) == 8
    plain = hompc_run("multiple-tasks", {"method": "hierarchical"}, "authors")
    np.testing.assert_array_equal(res.sim.states[0][:3], plain.sim.states[0][:3])
    with pytest.raises(AuthorsBenchError, match="model level"):
        hompc_run("multiple-tasks", {"method": "hierarchical"}, "authors", events=[ReplayCascadeEnds({0: 2})])


@pytest.mark.parametrize("scenario", ["conflicting-goals", "multiple-tasks", "coverage-charging", "formation-centroid"])
def test_closed_loop_only_runs_the_same_loop_without_the_kpis(scenario):
    """The timed runs (closed_loop_only=True): the same closed loop, nothing computed after it.

    After a warm-up run, as in the benchmark (V-B1's first run in a process differs from the
    later ones by round-off).
    """
    options = {"method": "hierarchical", **{"coverage-charging": {"fleet": "6u", "switch": "fixed"}}.get(scenario, {})}
    hompc_run(scenario, options, "authors", closed_loop_only=True)
    full = hompc_run(scenario, options, "authors")
    loop = hompc_run(scenario, options, "authors", closed_loop_only=True)
    assert full.kpis and not loop.kpis and not loop.extras and loop.options == full.options
    for a, b in zip(full.sim.states, loop.sim.states):
        np.testing.assert_array_equal(a, b)


def test_compare_measures_the_largest_position_gap():
    """compare(): the largest distance over samples and robots, where and when it is."""
    A = np.zeros((3, 2, 2))
    H = A.copy()
    H[1, 1] = [3.0, 4.0]
    out = compare(A, H, 0.1)
    assert out["max_position_deviation_m"] == 5.0 and out["max_deviation_robot"] == 1
    assert out["max_deviation_time_s"] == 0.1 and out["final_position_deviation_m"] == 0.0
    with pytest.raises(AuthorsBenchError, match="cannot be compared"):
        compare(A, H[:2], 0.1)


def test_unknown_cases_are_refused():
    """bench_authors names the known cases."""
    with pytest.raises(AuthorsBenchError, match="known: a1-hierarchical"):
        bench_authors("python", "", cases=["a3"], progress=None)


# -- the committed records ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def committed():
    if not RECORDS.exists():
        pytest.skip("bench/authors.json not committed yet")
    return json.loads(RECORDS.read_text()), np.load(TRAJECTORIES)


def test_committed_records_cover_every_case_in_both_formulations(committed):
    """bench/authors.json: every case of the issue, paper and authors formulations, ratios from the walls."""
    records, _ = committed
    assert sorted({(r["authors_case"], r["formulation"]) for r in records}) == sorted(
        (c, f) for c in AUTHORS_CASES for f in ("paper", "authors")
    )
    for r in records:
        assert r["ratio"] == pytest.approx(r["authors_wall_s"] / r["hompc_wall_s"])
        assert r["authors_wall_s"] == pytest.approx(np.median(r["authors_walls_s"]))
        assert r["repeats"] >= 3 and len(r["hompc_walls_s"]) == r["repeats"]
        assert r["machine"]["threads"]["OPENBLAS_NUM_THREADS"] == "1"


def test_committed_deviations_are_those_of_the_committed_trajectories(committed):
    """Each record's max deviation and final states are recomputed from bench/authors_trajectories.npz."""
    records, traj = committed
    for r in records:
        A, H = traj[f"authors__{r['authors_case']}"], traj[f"hompc_{r['formulation']}__{r['authors_case']}"]
        dev = np.linalg.norm(A[:, :, :2] - H[:, :, :2], axis=2).max()
        assert r["max_position_deviation_m"] == pytest.approx(dev, rel=1e-12, abs=1e-15), r["variant"]
        np.testing.assert_allclose(r["final_state_authors"], A[-1])
        np.testing.assert_allclose(r["final_state_hompc"], H[-1])


def test_committed_fig_2_runs_the_authors_reach_and_ours_per_formulation(committed):
    """Committed V-A2: the authors' robot and hompc's authors formulation end at (5, 10, pi/4); the paper's y 0.47."""
    records, _ = committed
    a2 = {r["formulation"]: r for r in records if r["authors_case"] == "a2-hierarchical"}
    target = [5.0, 10.0, np.pi / 4]
    np.testing.assert_allclose(a2["authors"]["final_state_authors"][0], target, atol=1e-3)
    np.testing.assert_allclose(a2["authors"]["final_state_hompc"][0], target, atol=1e-3)
    assert a2["paper"]["final_state_hompc"][0][1] == pytest.approx(0.47, abs=0.01)


def test_committed_starts_are_the_authors_draws(committed):
    """The authors' V-B1 and V-B2 runs start where initial_draw="authors" puts the robots."""
    from hompc.scenarios import coverage_charging, formation_centroid

    records, _ = committed
    starts = {r["authors_case"]: np.asarray(r["initial_states"]) for r in records}
    b1 = coverage_charging.initial_states("6u", coverage_charging.parameters("authors"))
    np.testing.assert_allclose(starts["b1-6u-fixed"], b1, atol=1e-12)
    b2 = formation_centroid.initial_positions(formation_centroid.parameters("authors"))
    np.testing.assert_allclose(starts["b2-formation-first"], b2, atol=1e-12)


def test_intro_row_of_chapter_7_quotes_the_committed_ratios(committed):
    """book/intro.md gives, per scenario, the lowest and highest ratio of bench/authors.json (both formulations)."""
    records, _ = committed
    row = next(line for line in (ROOT / "book" / "intro.md").read_text().splitlines() if "07_computation_time" in line)
    ratios = [r["ratio"] for r in records]
    assert f"whole runs {round(min(ratios))}-{round(max(ratios))}x faster" in row
    for scenario in sorted({r["scenario"] for r in records}):
        got = [r["ratio"] for r in records if r["scenario"] == scenario]
        assert f"{scenario} {round(min(got))}-{round(max(got))}x" in row, scenario


def test_committed_time_to_goal_is_printed_one_step_early(committed):
    """V-A1: the authors' script prints the 1 m crossing of their own trajectory 0.1 s (one step) early."""
    records, _ = committed
    for r in records:
        if r["authors_case"] == "a1-hierarchical":
            gap = r["time_to_goal_authors_s"] - r["time_to_goal_authors_printed_s"]
            assert gap == pytest.approx(0.1, abs=0.006), gap  # printed with 2 decimals


@pytest.mark.skipif(
    not os.environ.get("HOMPC_AUTHORS_PYTHON"), reason="set HOMPC_AUTHORS_PYTHON and HOMPC_AUTHORS_PYTHONPATH"
)
def test_the_authors_code_reaches_fig_2():
    """With the authors' checkout: their V-A2 run ends at (5, 10, pi/4) and hompc's authors formulation follows."""
    records, traj = bench_authors(
        os.environ["HOMPC_AUTHORS_PYTHON"],
        os.environ.get("HOMPC_AUTHORS_PYTHONPATH", ""),
        cases=["a2-hierarchical"],
        formulations=("authors",),
        repeats=1,
        progress=None,
    )
    np.testing.assert_allclose(records[0]["final_state_authors"][0], [5.0, 10.0, np.pi / 4], atol=1e-3)
    assert records[0]["final_position_deviation_m"] < 1e-4
