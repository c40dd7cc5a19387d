"""Table II and Fig. 7 (Section VI): computation time, from the benchmark records (``bench/*.json``).

Table II (:func:`table2_frame`, :func:`plot_table2`), the authors' implementation
beside hompc on this machine in one session (:func:`authors_frame`,
:func:`plot_authors_walls`, from ``bench authors``), Fig. 7 extended with
memory (:func:`rtf_frame`, :func:`plot_rtf`), the solver comparison and the
per-phase profile of one step. Every function takes the plain records written
by ``python -m hompc bench ...`` (:mod:`hompc.bench`) and returns a pandas
``DataFrame`` or a matplotlib ``Figure``; nothing here measures.
:func:`load_bench` reads the committed files; chapter 7 draws them.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from hompc.figures.common import BENCH_DIR

__all__ = [
    "BENCH_DIR",
    "load_bench",
    "table2_frame",
    "authors_frame",
    "plot_authors_walls",
    "TABLE2_AUTHORS_CASES",
    "rtf_frame",
    "solvers_frame",
    "dense_frame",
    "profile_frame",
    "plot_table2",
    "plot_rtf",
    "plot_solvers",
    "plot_profile",
]

_METHOD_COLORS = {"hierarchical": "tab:blue", "weighted": "tab:orange"}


def load_bench(name: str, folder: str | Path | None = None) -> list[dict]:
    """The records of ``bench/<name>.json`` (``name`` in ``table2``, ``rtf``, ``solvers``, ``dense``, ``authors``)."""
    path = Path(folder or BENCH_DIR) / f"{name}.json"
    return json.loads(path.read_text())


# -- tables ----------------------------------------------------------------------------------


def table2_frame(records: Sequence[dict]) -> pd.DataFrame:
    """Table II, paper and ours side by side: one row per scenario and method (seconds, whole run)."""
    rows = []
    for r in records:
        rows.append(
            {
                "scenario": r["label"],
                "method": r["method"],
                "steps": r["steps"],
                "paper setup [s]": r["paper_setup_s"],
                "paper solve [s]": r["paper_solve_s"],
                "setup [s]": r["setup_s"],
                "solve [s]": r["solve_s"],
                "setup + solve [s]": r["total_s"],
                "step median [ms]": r["step_median_ms"],
                "paper h/w solve": r.get("paper_ratio_solve") if r["method"] == "hierarchical" else np.nan,
                "h/w solve": r.get("ratio_solve") if r["method"] == "hierarchical" else np.nan,
                "h/w setup + solve": r.get("ratio_total") if r["method"] == "hierarchical" else np.nan,
            }
        )
    return pd.DataFrame(rows).set_index(["scenario", "method"])


#: Table II's four scenarios (hierarchical) in ``bench authors``: hompc scenario -> the authors' case.
TABLE2_AUTHORS_CASES = {
    "conflicting-goals": "a1-hierarchical",
    "multiple-tasks": "a2-hierarchical",
    "coverage-charging": "b1-6u-fixed",
    "formation-centroid": "b2-formation-first",
}


def authors_frame(records: Sequence[dict], cases: Sequence[str] | None = None) -> pd.DataFrame:
    """``bench authors``: whole-run walls of both implementations and their ratio, one row per case and formulation."""
    rows = []
    for r in records:
        if cases is not None and r["authors_case"] not in cases:
            continue
        rows.append(
            {
                "case": r["variant"],
                "hompc formulation": r["formulation"],
                "authors' code [s]": r["authors_wall_s"],
                "hompc [s]": r["hompc_wall_s"],
                "authors / hompc": r["ratio"],
                "authors' runs [s]": ", ".join(f"{w:.3f}" for w in r["authors_walls_s"]),
                "hompc runs [s]": ", ".join(f"{w:.3f}" for w in r["hompc_walls_s"]),
                "largest position gap [m]": r["max_position_deviation_m"],
            }
        )
    return pd.DataFrame(rows).set_index(["case", "hompc formulation"])


def plot_authors_walls(records: Sequence[dict], cases: Sequence[str] | None = None):
    """Whole-run walls of the authors' code and of hompc (both formulations) per case, log scale, ratios on top."""
    recs = [r for r in records if cases is None or r["authors_case"] in cases]
    labels = list(dict.fromkeys(r["variant"] for r in recs))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(labels)), 4.2))
    x = np.arange(len(labels))
    width = 0.27
    authors = [next(r["authors_wall_s"] for r in recs if r["variant"] == lab) for lab in labels]
    ax.bar(x - width, authors, width, color="0.35", label="authors' code")
    for off, (form, color) in zip((0.0, width), (("paper", "tab:blue"), ("authors", "tab:red"))):
        walls = [next((r for r in recs if r["variant"] == lab and r["formulation"] == form), None) for lab in labels]
        ax.bar(x + off, [w["hompc_wall_s"] if w else np.nan for w in walls], width, color=color,
               label=f"hompc, {form} formulation")  # fmt: skip
        for xi, w in zip(x, walls):
            if w:
                ax.annotate(f"{w['ratio']:.0f}x", (xi + off, w["hompc_wall_s"]), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [textwrap.fill(lab, 14) for lab in labels], fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("whole closed-loop run [s]")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=7)
    ax.set_title("same machine, same session; labels: authors / hompc", fontsize=9)
    fig.tight_layout()
    return fig


def rtf_frame(records: Sequence[dict]) -> pd.DataFrame:
    """Fig. 7 as a table: RTF by fleet size (rows) and horizon (columns); ``>`` marks lower bounds."""
    cells = {}
    for r in records:
        rtf = r.get("rtf")
        if rtf is None:
            text = "-"
        else:
            text = f"{rtf:.3g}"
            if r.get("rtf_is_lower_bound"):
                text = "> " + text
            elif r["status"] not in ("ok", "ok (profile stopped by the budget)"):
                text += f" ({r['steps']} steps)"
        cells[(r["n_r"], r["n_c"])] = text
    robots = sorted({k[0] for k in cells})
    horizons = sorted({k[1] for k in cells})
    frame = pd.DataFrame(
        [[cells.get((nr, nc), "") for nc in horizons] for nr in robots],
        index=pd.Index(robots, name="n_r"),
        columns=pd.Index([f"n_c = {nc}" for nc in horizons]),
    )
    return frame


def solvers_frame(records: Sequence[dict]) -> pd.DataFrame:
    """The solver comparison: one row per backend and problem set."""
    rows = []
    for r in records:
        if r.get("backend") is None:
            continue
        rows.append(
            {
                "backend": r["backend"],
                "problems": r["problem_set"],
                "cases": r["cases"],
                "failed": r["failures"],
                "median [ms]": r["median_ms"],
                "p90 [ms]": r["p90_ms"],
                "median gap": r["median_gap"],
                "max gap": r["max_gap"],
            }
        )
    return pd.DataFrame(rows).set_index(["problems", "backend"])


def dense_frame(records: Sequence[dict]) -> pd.DataFrame:
    """``bench dense``: DAQP (with its check of the answer) against quadprog on the same dense QPs, one row per case."""
    rows = []
    for r in records:
        if "qps" not in r:
            continue
        rows.append(
            {
                "case": r["case"],
                "QPs": r["qps"],
                "n (median)": r["n_median"],
                "n (max)": r["n_max"],
                "DAQP declined": r["daqp_declined"],
                "DAQP [ms]": r["daqp_ms"],
                "quadprog [ms]": r["quadprog_ms"],
                "DAQP / quadprog": r["ratio"],
                "gap p99": r["gap_p99"],
                "gap max": r["gap_max"],
            }
        )
    return pd.DataFrame(rows).set_index("case")


def _profile_phases(profile: dict, step_s: float | None) -> dict[str, float]:
    """One step's time by phase [s]: linearise, rows (all tasks), solve per level, other."""
    phases = {"linearise": profile["linearise_s"], "task rows": profile["build_s"]}
    for name, seconds in profile["levels"]:
        label = "solve: " + (name if len(name) <= 24 else name[:21] + "...")
        phases[label] = phases.get(label, 0.0) + seconds
    if step_s is not None:
        phases["other"] = max(step_s - sum(phases.values()), 0.0)
    return phases


def profile_frame(records: Sequence[dict], horizon: int | None = None) -> pd.DataFrame:
    """Per-phase time of one step [ms] for every profiled cell (optionally one horizon): rows = cells."""
    rows = {}
    for r in records:
        if not r.get("profile") or (horizon is not None and r["n_c"] != horizon):
            continue
        phases = _profile_phases(r["profile"], None)
        rows[(r["n_r"], r["n_c"])] = {k: 1e3 * v for k, v in phases.items()}
    frame = pd.DataFrame.from_dict(rows, orient="index").fillna(0.0)
    frame.index = pd.MultiIndex.from_tuples(frame.index, names=["n_r", "n_c"])
    return frame.sort_index()


# -- figures ---------------------------------------------------------------------------------


def plot_table2(records: Sequence[dict]):
    """Table II as bars: setup and solve per scenario and method, the paper's (hatched) beside ours."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in records))
    labels = {r["scenario"]: r["label"] for r in records}
    fig, ax = plt.subplots(figsize=(10.0, 4.2))
    width = 0.2
    x = np.arange(len(scenarios))
    offsets = {
        ("paper", "hierarchical"): -1.5,
        ("ours", "hierarchical"): -0.5,
        ("paper", "weighted"): 0.5,
        ("ours", "weighted"): 1.5,
    }
    for (who, method), off in offsets.items():
        setup, solve = [], []
        for sc in scenarios:
            r = next(r for r in records if r["scenario"] == sc and r["method"] == method)
            if who == "paper":
                setup.append(r["paper_setup_s"] or np.nan)
                solve.append(r["paper_solve_s"] or np.nan)
            else:
                setup.append(r["setup_s"] or np.nan)
                solve.append(r["solve_s"] or np.nan)
        color = _METHOD_COLORS[method]
        hatch = "//" if who == "paper" else None
        pos = x + off * width
        ax.bar(pos, setup, width, color="white", edgecolor=color, hatch=hatch, label=f"{who}, {method}: setup")
        ax.bar(
            pos,
            solve,
            width,
            bottom=setup,
            color=color,
            alpha=0.55 if who == "paper" else 0.9,
            hatch=hatch,
            label=f"{who}, {method}: solve",
        )
    ax.set_xticks(x, [labels[s] for s in scenarios], fontsize=8)
    ax.set_ylabel("whole run [s] (white: setup, filled: solve)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=7, ncols=4, loc="upper left")
    ax.set_ylim(None, ax.get_ylim()[1] * 4)
    ax.set_title("Table II: paper (hatched, i7-12700H) and ours (this machine)", fontsize=10)
    fig.tight_layout()
    return fig


def plot_rtf(records: Sequence[dict], authors: dict | None = None):
    """Fig. 7 extended: RTF against fleet size per horizon (left), peak memory per cell (right).

    Open triangles are lower bounds (cells stopped by the time budget before a timed
    step finished). ``authors`` maps ``(n_r, n_c)`` to the authors' RTF range.
    """
    fig, (ax, ax_mem) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    horizons = sorted({r["n_c"] for r in records})
    colors = {nc: f"C{i}" for i, nc in enumerate(horizons)}
    for nc in horizons:
        cells = sorted((r for r in records if r["n_c"] == nc and r.get("rtf") is not None), key=lambda r: r["n_r"])
        exact = [r for r in cells if not r.get("rtf_is_lower_bound")]
        bound = [r for r in cells if r.get("rtf_is_lower_bound")]
        ax.plot([r["n_r"] for r in exact], [r["rtf"] for r in exact], "o-", color=colors[nc], label=f"n_c = {nc}")
        if bound:
            ax.plot([r["n_r"] for r in bound], [r["rtf"] for r in bound], "^", mfc="none", color=colors[nc], ms=9)
        mem = sorted((r for r in records if r["n_c"] == nc and r.get("peak_rss_mb")), key=lambda r: r["n_r"])
        ax_mem.plot(
            [r["n_r"] for r in mem], [r["peak_rss_mb"] for r in mem], "o-", color=colors[nc], label=f"n_c = {nc}"
        )
    for (nr, nc), (low, high) in (authors or {}).items():
        ax.errorbar(
            [nr],
            [(low + high) / 2],
            yerr=[[(high - low) / 2], [(high - low) / 2]],
            fmt="s",
            mfc="white",
            color=colors.get(nc, "k"),
            ms=8,
            capsize=3,
            label=f"authors' code, n_c = {nc}",
        )
    ax.axhline(1.0, color="k", lw=1, ls="--")
    ax.annotate("real time (RTF = 1)", xy=(0.01, 1.0), xycoords=("axes fraction", "data"), fontsize=8, va="bottom")
    for a in (ax, ax_mem):
        a.set_xscale("log")
        a.set_yscale("log")
        a.set_xlabel("number of robots n_r")
        a.grid(alpha=0.3, which="both")
    ax.set_ylabel("real-time factor at 20 Hz")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 7, extended (triangles: lower bounds, over budget)", fontsize=10)
    ax_mem.axhline(2048, color="k", lw=1, ls="--")
    ax_mem.set_ylabel("peak RSS of the cell's process [MB]")
    ax_mem.set_title("peak memory (dashed: 2 GB)", fontsize=10)
    ax_mem.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_solvers(records: Sequence[dict]):
    """Solver comparison: median time per hierarchy (left) and worst per-level gap to cvxpy (right)."""
    recs = [r for r in records if r.get("backend") is not None]
    sets = list(dict.fromkeys(r["problem_set"] for r in recs))
    backends = list(dict.fromkeys(r["backend"] for r in recs))
    fig, (ax_t, ax_g) = plt.subplots(1, 2, figsize=(12.0, 4.4), sharey=True)
    height = 0.8 / len(backends)
    y = np.arange(len(sets))
    for i, be in enumerate(backends):
        t = [next((r["median_ms"] for r in recs if r["backend"] == be and r["problem_set"] == s), np.nan) for s in sets]
        g = [next((r["max_gap"] for r in recs if r["backend"] == be and r["problem_set"] == s), np.nan) for s in sets]
        g = [max(v, 1e-17) if np.isfinite(v) else np.nan for v in g]  # exact zeros (the reference) drawn at 1e-17
        pos = y + (i - (len(backends) - 1) / 2) * height
        ax_t.barh(pos, t, height, color=f"C{i}", label=be)
        ax_g.barh(pos, g, height, color=f"C{i}")
    ax_t.set_yticks(y, sets, fontsize=8)
    ax_t.invert_yaxis()
    ax_t.set_xscale("log")
    ax_t.set_xlabel("median time per hierarchy [ms]")
    ax_g.set_xscale("log")
    ax_g.set_xlabel("worst per-level gap to cvxpy (relative)")
    ax_g.axvline(1e-6, color="k", ls="--", lw=1)
    for a in (ax_t, ax_g):
        a.grid(alpha=0.3, axis="x", which="both")
    handles, names = ax_t.get_legend_handles_labels()
    fig.legend(handles, names, fontsize=8, ncols=len(backends), loc="lower center")
    ax_g.set_title("exact zeros (the reference itself) drawn at 1e-17", fontsize=8)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def plot_profile(records: Sequence[dict], horizon: int = 4):
    """Where one step's time goes, for the profiled cells of one horizon: stacked shares per phase."""
    frame = profile_frame(records, horizon)
    if frame.empty:
        fig, ax = plt.subplots(figsize=(6.0, 2.0))
        ax.text(0.5, 0.5, f"no profiled cell with n_c = {horizon}", ha="center", va="center")
        ax.set_axis_off()
        return fig
    shares = frame.div(frame.sum(axis=1), axis=0)
    fig, ax = plt.subplots(figsize=(10.0, 0.6 * len(frame) + 1.8))
    left = np.zeros(len(frame))
    labels = [f"n_r = {nr}, n_c = {nc}\n{frame.loc[(nr, nc)].sum():.3g} ms" for nr, nc in frame.index]
    for i, col in enumerate(frame.columns):
        ax.barh(labels, shares[col], left=left, color=plt.cm.tab20(i % 20), label=col)
        left += shares[col].to_numpy()
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of one MPC step (profiled phases)")
    ax.invert_yaxis()
    ax.legend(fontsize=7, ncols=3, loc="upper center", bbox_to_anchor=(0.5, -0.25))
    fig.tight_layout()
    return fig
