"""Chapter 8's figures read the committed swap records, and the book's text agrees with them."""

import re
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from hompc.figures.computation_time import load_bench
from hompc.figures.coupled import (
    decoupled_rtf,
    load_swap_bench,
    plot_min_distance,
    plot_scaling,
    plot_steps_over_run,
    scaling_frame,
)

matplotlib.use("Agg")

INTRO = Path(__file__).resolve().parents[1] / "book" / "intro.md"


@pytest.fixture(scope="module")
def bench():
    return load_swap_bench()


def test_committed_swap_record_has_per_step_arrays_for_every_case(bench):
    """Every record of bench/rtf_swap.json has its per-step arrays, as long as its finished steps."""
    assert bench.records
    for r in bench.records:
        a = bench.steps[r["case_id"]]
        assert a["step_s"].size == r["steps"] == a["rows_kept"].size
        assert r["step_median_ms"] == pytest.approx(1e3 * np.median(a["step_s"]), rel=1e-5)  # float32 in the .npz
        assert np.all(a["rows_kept"] <= a["rows_all"])


def test_decoupled_rtf_is_fig7s_median_at_the_same_horizon():
    """The decoupled curve of the scaling figure is Fig. 7's n_c = 4 column (median step x 20 Hz)."""
    frame = decoupled_rtf(n_c=4)
    for r in load_bench("rtf"):
        if r["n_c"] == 4 and r.get("step_s"):
            assert frame.loc[r["n_r"], "rtf_median"] == pytest.approx(r["rtf"])
            assert frame.loc[r["n_r"], "rtf_p95"] >= frame.loc[r["n_r"], "rtf_median"]


def test_figures_draw_the_recorded_numbers(bench):
    """The scaling figure has both panels; the step figure plots the recorded step times and rows."""
    fig = plot_scaling(bench)
    assert len(fig.axes) == 2 and all(ax.get_xscale() == "log" for ax in fig.axes)
    r = min((r for r in bench.records if r["method"] == "hierarchical"), key=lambda r: r["n_r"])
    fig = plot_steps_over_run(bench, [(r["n_r"], r["fleet"], "hierarchical")])
    top, bottom = fig.axes
    a = bench.steps[r["case_id"]]
    assert np.allclose(top.lines[0].get_ydata(), 1e3 * a["step_s"])
    assert np.array_equal(bottom.lines[0].get_ydata(), a["rows_kept"])
    t = np.arange(5) * 0.05
    fig = plot_min_distance({"hierarchical": (t, np.full(5, 0.5)), "weighted": (t, np.linspace(1, 0.3, 5))})
    assert "lowest 0.300 m" in fig.axes[0].get_legend().get_texts()[1].get_text()
    assert len(scaling_frame(bench.records)) == len(bench.records)


def test_intro_status_row_of_chapter_8_matches_the_record(bench):
    """The numbers that book/intro.md states for the coupled swap are those of bench/rtf_swap.json."""
    row = next(line for line in INTRO.read_text().splitlines() if "08_coupled_fleets" in line)
    omni = [r for r in bench.records if r["fleet"] == "omni" and r["method"] == "hierarchical"]
    largest = max(r["n_r"] for r in omni if r["complete"])
    assert f"at {largest} omnidirectional robots" in row, "the largest finished omni run is stated"
    for r in omni:
        if f"at {r['n_r']} omnidirectional robots" not in row:
            continue
        assert r["complete"], f"N = {r['n_r']} was cut by its budget: say so instead"
        assert f"at {r['n_r']} omnidirectional robots RTF median {r['rtf_median']:.2f}, p95 {r['rtf_p95']:.3g}" in row
        if r["goals_reached"] < r["n_r"]:
            assert f"{r['goals_reached']} of {r['n_r']} robots at their goals" in row
    weighted = min(r["min_inter_robot_distance_m"] for r in bench.records if r["method"] == "weighted")
    assert f"{weighted:.2f} m" in row
    for n in re.findall(r"N = ([\d, ]+)", row):
        for size in n.replace(" ", "").strip(",").split(","):
            assert any(r["n_r"] == int(size) for r in bench.records), f"N = {size} is not in the record"


def test_before_after_frame_pairs_the_hierarchical_cases_of_both_records():
    from hompc.figures.coupled import before_after_frame

    def rec(case, method, median, p95, top, complete=True):
        return {"case_id": case, "method": method, "fleet": "omni", "n_r": int(case.split("-n")[1].split("-")[0]),
                "step_median_ms": median, "step_p95_ms": p95, "step_max_ms": top, "complete": complete}  # fmt: skip

    before = [rec("omni-n40-h", "hierarchical", 8.0, 100.0, 300.0), rec("omni-n40-w", "weighted", 1.0, 1.0, 1.0)]
    now = [rec("omni-n40-h", "hierarchical", 4.0, 25.0, 100.0), rec("omni-n100-h", "hierarchical", 1.0, 1.0, 1.0)]
    frame = before_after_frame(now, before)
    assert list(frame.index) == [("omni", 40)]
    row = frame.loc[("omni", 40)]
    assert row["median before / now"] == 2.0 and row["p95 before / now"] == 4.0 and row["max before / now"] == 3.0
    assert row["machine before / now"] == "? / ?"  # records that do not name their CPU
