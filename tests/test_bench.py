"""The benchmark commands: records with the promised fields, budgets honoured, the same sweep on Dask."""

import json
import os

import numpy as np
import pytest

from hompc.__main__ import main
from hompc.bench import (
    MPC_RATE_HZ,
    bench_rtf,
    bench_solvers,
    bench_table2,
    fast_path_ablation,
    format_rtf,
    format_solvers,
    format_table2,
    run_case,
)


def test_rtf_sweep_runs_unchanged_on_a_local_dask_cluster():
    """`--scheduler` sends the same cases to a Dask cluster (2 worker processes) and gets the same records."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        records = bench_rtf(robots=[3], horizons=[1, 2], steps=2, warmup=1, scheduler=cluster.scheduler_address)
    assert sorted((r["n_r"], r["n_c"]) for r in records) == [(3, 1), (3, 2)]
    for r in records:
        assert r["status"] == "ok"
        assert r["rtf"] == pytest.approx(r["step_median_s"] * MPC_RATE_HZ)
        assert r["peak_rss_mb"] > 10
        assert r["machine"]["threads"]["OPENBLAS_NUM_THREADS"] == "1"
        assert r["versions"]["daqp"]
        assert r["worker_pid"] != os.getpid()  # the case was picked up by a Dask worker process
    assert "n_r" in format_rtf(records)


def test_cell_over_budget_is_reported_not_dropped():
    """A cell that cannot finish in its time budget is stopped and comes back marked as such."""
    (rec,) = bench_rtf(robots=[200], horizons=[8], steps=100, warmup=1, budget_s=1.0, workers=1)
    assert rec["status"] == "over budget"
    assert rec["steps"] < rec["steps_planned"]
    assert rec["elapsed_s"] < 10.0
    assert "over budget" in format_rtf([rec])


def test_child_process_failure_is_an_error_record():
    """A case that crashes its process is reported with status 'error' and the process's last words."""
    out = run_case({"kind": "no such kind"})
    assert out["status"] == "error"
    assert "no such kind" in out["stderr"]


def test_table2_records_carry_medians_paper_values_and_the_ratio():
    """`bench table2` gives one record per scenario and method with setup, solve, steps and h/w ratios."""
    records = bench_table2(repeats=1, cases=[("conflicting-goals", {})], workers=2)
    assert [r["method"] for r in records] == ["hierarchical", "weighted"]
    h, w = records
    for r in records:
        assert r["status"] == "ok"
        assert r["steps"] == 200
        assert 0 < r["setup_s"] and 0 < r["solve_s"]
        assert r["total_s"] == pytest.approx(r["setup_s"] + r["solve_s"])
        assert r["paper_setup_s"] == 0.106
    assert h["ratio_solve"] == pytest.approx(h["solve_s"] / w["solve_s"])
    assert h["kpis"]["position_error_m"] < 0.05
    assert "V-A1" in format_table2(records)


def test_solvers_bench_compares_backends_with_cvxpy():
    """`bench solvers` reports time and per-level gap to cvxpy for each backend and problem set."""
    records = bench_solvers(sets=["examples"], backends=["quadprog", "daqp", "cvxpy"], repeats=1, workers=1)
    names = [r["backend"] for r in records]
    assert names == ["quadprog", "daqp", "cvxpy", "daqp-hierarchical"]
    for r in records:
        assert r["cases"] == 2 and r["median_ms"] > 0
    assert max(r["max_gap"] for r in records if r["backend"] != "daqp-hierarchical") <= 1e-9
    assert "daqp" in format_solvers(records)


def test_bench_command_prints_a_table_and_writes_json(tmp_path, capsys):
    """`python -m hompc bench rtf --robots 3 --horizons 1 --json OUT` prints the table and writes the records."""
    out = tmp_path / "rtf.json"
    assert main(["bench", "rtf", "--robots", "3", "--horizons", "1", "--steps", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RTF" in text and "wrote" in text
    (rec,) = json.loads(out.read_text())
    assert {"n_r", "n_c", "rtf", "peak_rss_mb"} <= set(rec)


def test_fast_path_ablation_solves_the_same_problems_both_ways():
    """The MPC's fast paths and the reference path (every level's full QP) give the same solutions."""
    out = fast_path_ablation("formation-centroid", steps=30, every=10)
    assert out["hierarchies"] == 3
    assert out["max_dx"] < 1e-9 and out["max_gap"] < 1e-9
    assert out["fast_ms"] > 0 and out["reference_ms"] > 0


def test_bench_dense_times_both_solvers_on_the_same_qps():
    from hompc.bench.dense import bench_dense, format_dense

    (record,) = bench_dense(["V-A1"], repeats=1)
    assert record["scenario"] == "conflicting-goals" and record["qps"] > 100
    assert record["daqp_ms"] > 0 and record["quadprog_ms"] > 0
    assert record["ratio"] == pytest.approx(record["daqp_ms"] / record["quadprog_ms"])
    assert record["gap_max"] < 1e-6  # the same optima
    assert "V-A1" in format_dense([record])
    with pytest.raises(ValueError, match="unknown bench dense case"):
        bench_dense(["V-Z9"])


def test_the_committed_dense_record_reads_as_a_table():
    """Chapter 7 reads bench/dense.json: every case measured, DAQP's time over quadprog's, the same optima."""
    from hompc.bench.dense import DENSE_CASES
    from hompc.figures.computation_time import dense_frame, load_bench

    frame = dense_frame(load_bench("dense"))
    assert list(frame.index) == [label for label, _, _ in DENSE_CASES]
    np.testing.assert_allclose(frame["DAQP / quadprog"], frame["DAQP [ms]"] / frame["quadprog [ms]"])
    assert (frame["gap max"] < 1e-6).all()
