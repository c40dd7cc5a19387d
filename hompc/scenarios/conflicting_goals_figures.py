"""V-A1 outputs: Fig. 1, Table I (paper beside ours) and the kappa sweep."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hompc.figures import figure_maker, write_table
from hompc.scenarios.conflicting_goals import PAPER, Parameters, run, weighted_equilibrium

__all__ = ["table_one_runs", "table_one_rows", "kappa_sweep", "make"]

KAPPAS = (10.0, 100.0, 1000.0)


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


@figure_maker("conflicting-goals")
def make(out: Path) -> list[Path]:
    """Fig. 1, the distance plot, Table I and the kappa sweep."""
    import matplotlib.pyplot as plt

    from hompc.plots_goals import plot_goal_distance, plot_goal_paths, plot_kappa_sweep
    from hompc.plots_hqp import save_figure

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
    return paths
