"""Fig. 1 and Table I (Section V-A1, ``conflicting-goals``): three conflicting goals for one unicycle.

Writes ``fig1_conflicting_goals`` (Fig. 1, paths), ``fig1_distance_to_goal``,
``fig1_kappa_sweep`` and the table ``table1`` (Table I, paper beside ours); with the
committed ``bench authors`` records also ``fig1_authors`` (their paths over ours) and
``table1_authors`` (Table I from their runs and ours in both formulations).
The plotting functions return a matplotlib ``Figure`` built from
:class:`~hompc.scenarios.base.ScenarioResult` objects.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from hompc.figures.common import AUTHORS_STYLE, AuthorsBench, authors_bench, save_figure, write_table
from hompc.scenarios.base import ScenarioResult
from hompc.scenarios.conflicting_goals import PAPER, Parameters, run, weighted_equilibrium

__all__ = [
    "plot_goal_paths",
    "plot_goal_distance",
    "plot_kappa_sweep",
    "table_one_runs",
    "table_one_rows",
    "kappa_sweep",
    "AUTHORS_TABLE_ONE_CASES",
    "authors_table_one_rows",
    "plot_authors_paths",
    "make",
]

#: Table I rows of ``bench authors``: (method, kappa) -> the authors' case.
AUTHORS_TABLE_ONE_CASES = {
    ("hierarchical", None): "a1-hierarchical",
    ("weighted", 10.0): "a1-weighted-10",
    ("weighted", 100.0): "a1-weighted-100",
    ("weighted", 1000.0): "a1-weighted-1000",
}

KAPPAS = (10.0, 100.0, 1000.0)

_GOAL_COLORS = {"T_a": "tab:red", "T_b": "tab:blue", "T_c": "tab:green"}


def plot_goal_paths(runs: dict[str, ScenarioResult], goals: dict[str, tuple[float, float]]):
    """Fig. 1: the robot's path for each run, with the three goals."""
    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    styles = ["k-", "C1--", "C4-.", "C2:"]
    for (label, res), style in zip(runs.items(), styles * 3):
        P = res.sim.positions[:, 0]
        ax.plot(P[:, 0], P[:, 1], style, lw=2 if style == "k-" else 1.4, label=label)
        th = res.sim.states[0][-1, 2]
        ax.annotate("", P[-1] + 1.2 * np.array([np.cos(th), np.sin(th)]), P[-1], arrowprops={"arrowstyle": "->"})
    for name, g in goals.items():
        ax.plot(*g, "*", ms=16, color=_GOAL_COLORS.get(name, "k"), label=name, ls="none")
        ax.add_patch(plt.Circle(g, 1.0, fill=False, ls=":", color=_GOAL_COLORS.get(name, "k")))
    ax.plot(0, 0, "ko", mfc="white", label="start")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def plot_goal_distance(runs: dict[str, ScenarioResult], goal, radius: float = 1.0):
    """Distance to the highest-priority goal over time, with the 1 m time-to-goal radius."""
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 3.6))
    for label, res in runs.items():
        d = np.linalg.norm(res.sim.positions[:, 0] - np.asarray(goal), axis=1)
        for ax in axes:
            ax.plot(res.sim.times, d, label=label)
    axes[0].axhline(radius, color="0.4", ls=":", lw=1)
    axes[0].set_ylabel(r"$\|p - T_a\|$ [m]")
    axes[1].set_yscale("log")
    axes[1].set_xlim(3.0, None)
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    axes[1].set_title("log scale, after 3 s", fontsize=9)
    fig.tight_layout()
    return fig


def plot_kappa_sweep(kappas, simulated, closed_form, max_deviation):
    """Weighted position error against kappa: simulated, closed form, and the gap to the hierarchy over time."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.loglog(kappas, closed_form, "k-", label="closed-form equilibrium error")
    ax.loglog(kappas, simulated, "o", ms=4, label="simulated error at 20 s")
    ax.loglog(kappas, max_deviation, "s-", ms=4, label=r"max over time of $\|p_w(t) - p_h(t)\|$")
    ax.set_xlabel(r"$\kappa$ ($w_b = w_c = 1/\kappa$)")
    ax.set_ylabel("[m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def table_one_runs() -> dict[str, object]:
    """The four runs of Table I, keyed ``"hierarchical"`` and ``"weighted, kappa=K"``."""
    runs = {"hierarchical": run("hierarchical")}
    for k in KAPPAS:
        runs[f"weighted, kappa={k:g}"] = run("weighted", k)
    return runs


def table_one_rows(runs: dict[str, object]) -> list[dict]:
    """Table I: method, kappa, time-to-goal and position error, paper and reproduced."""
    rows = []
    for res in runs.values():
        method = res.options["method"]
        kappa = res.options["kappa"]
        paper = PAPER[(method, kappa)]
        rows.append(
            {
                "method": "prioritized" if method == "hierarchical" else "weighted",
                "kappa": "/" if kappa is None else f"{kappa:g}",
                "time-to-goal paper [s]": paper[0],
                "time-to-goal ours [s]": round(res.kpis["time_to_goal_s"], 3),
                "position error paper [m]": paper[1],
                "position error ours [m]": round(res.kpis["position_error_m"], 4),
                "closed-form error [m]": (
                    round(float(np.linalg.norm(weighted_equilibrium(kappa) - np.array(Parameters().goal_a))), 4)
                    if kappa is not None
                    else 0.0
                ),
            }
        )
    return rows


def kappa_sweep(kappas, hierarchical=None) -> dict[str, np.ndarray]:
    """For each kappa: simulated final error, closed-form error, and max over time of the gap to the hierarchy."""
    h = hierarchical or run("hierarchical")
    a = np.array(Parameters().goal_a)
    ph = h.sim.positions[:, 0]
    sim_err, closed, gap = [], [], []
    for k in kappas:
        w = run("weighted", float(k))
        sim_err.append(w.kpis["position_error_m"])
        closed.append(float(np.linalg.norm(weighted_equilibrium(float(k)) - a)))
        gap.append(float(np.max(np.linalg.norm(w.sim.positions[:, 0] - ph, axis=1))))
    return {"kappa": np.asarray(kappas, float), "simulated": np.array(sim_err), "closed_form": np.array(closed),
            "max_gap": np.array(gap)}  # fmt: skip


def authors_table_one_rows(bench: AuthorsBench) -> list[dict]:
    """Table I from the committed side-by-side runs: the paper, the authors' code, hompc in both formulations.

    The authors' time-to-goal is given twice: measured on their trajectory like ours
    (first 1 m crossing, interpolated on the sample times), and as their script prints it.
    """
    a = np.array(Parameters().goal_a)
    rows = []
    for (method, kappa), case in AUTHORS_TABLE_ONE_CASES.items():
        paper = PAPER[(method, kappa)]
        rec_p, rec_a = bench.record(case, "paper"), bench.record(case, "authors")

        def error(final) -> float:
            return float(np.linalg.norm(np.asarray(final)[0, :2] - a))

        rows.append(
            {
                "method": "prioritized" if method == "hierarchical" else "weighted",
                "kappa": "/" if kappa is None else f"{kappa:g}",
                "paper: time [s]": paper[0],
                "authors' code, printed [s]": rec_p["time_to_goal_authors_printed_s"],
                "authors' code, crossing [s]": rec_p["time_to_goal_authors_s"],
                "hompc paper formulation [s]": rec_p["time_to_goal_hompc_s"],
                "hompc authors' formulation [s]": rec_a["time_to_goal_hompc_s"],
                "paper: error [m]": paper[1],
                "authors' code: error [m]": error(rec_p["final_state_authors"]),
                "hompc paper formulation: error [m]": error(rec_p["final_state_hompc"]),
                "hompc authors' formulation: error [m]": error(rec_a["final_state_hompc"]),
                "largest gap to the authors, paper formulation [m]": rec_p["max_position_deviation_m"],
                "largest gap to the authors, authors' formulation [m]": rec_a["max_position_deviation_m"],
            }
        )
    return rows


def plot_authors_paths(bench: AuthorsBench, goals: dict[str, tuple[float, float]]):
    """The authors' paths (dashed) over hompc's in both formulations, prioritized and weighted kappa = 10."""
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 5.2), sharey=True)
    for ax, (case, title) in zip(
        axes, (("a1-hierarchical", "prioritized"), ("a1-weighted-10", "weighted, kappa = 10"))
    ):
        for who, color, label in (("hompc_paper", "tab:blue", "hompc, paper formulation"),
                                  ("hompc_authors", "tab:red", "hompc, authors' formulation")):  # fmt: skip
            P = bench.trajectory(case, who)[:, 0]
            ax.plot(P[:, 0], P[:, 1], color=color, lw=2.2, label=label)
        A = bench.trajectory(case)[:, 0]
        ax.plot(A[:, 0], A[:, 1], **AUTHORS_STYLE, label="authors' code")
        for name, g in goals.items():
            ax.plot(*g, "*", ms=14, color=_GOAL_COLORS.get(name, "k"), ls="none")
            ax.add_patch(plt.Circle(g, 1.0, fill=False, ls=":", color=_GOAL_COLORS.get(name, "k")))
        ax.plot(0, 0, "ko", mfc="white")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("y [m]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def make(out: Path) -> list[Path]:
    """Fig. 1, the distance plot, Table I, the kappa sweep, and the authors' runs beside ours."""
    runs = table_one_runs()
    goals = runs["hierarchical"].extras["goals"]
    paths = []
    fig = plot_goal_paths(
        {"prioritized": runs["hierarchical"], "weighted, kappa=10": runs["weighted, kappa=10"]}, goals
    )
    paths += save_figure(fig, out / "fig1_conflicting_goals")
    plt.close(fig)
    fig = plot_goal_distance(runs, goals["T_a"])
    paths += save_figure(fig, out / "fig1_distance_to_goal")
    plt.close(fig)
    paths += write_table(table_one_rows(runs), out / "table1")
    sweep = kappa_sweep(np.logspace(0.5, 3.5, 13), runs["hierarchical"])
    fig = plot_kappa_sweep(sweep["kappa"], sweep["simulated"], sweep["closed_form"], sweep["max_gap"])
    paths += save_figure(fig, out / "fig1_kappa_sweep")
    plt.close(fig)
    bench = authors_bench()
    if bench is not None:
        fig = plot_authors_paths(bench, goals)
        paths += save_figure(fig, out / "fig1_authors")
        plt.close(fig)
        paths += write_table(authors_table_one_rows(bench), out / "table1_authors")
    return paths
