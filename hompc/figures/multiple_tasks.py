"""Fig. 2 (Section V-A2, ``multiple-tasks``): five partial-state tasks for one unicycle.

Writes ``fig2_multiple_tasks`` (Fig. 2, paths), ``fig2_task_completion`` and the
table ``fig2_final_states`` (which tasks each run completes, and the paper's
final state). The sigma effect on weighted kappa = 100 is one of the runs.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from hompc.figures.common import save_figure, write_table
from hompc.scenarios.base import ScenarioResult
from hompc.scenarios.multiple_tasks import PAPER_FINAL_STATE, TASKS, run

__all__ = ["plot_state_paths", "plot_task_completion", "figure_two_runs", "final_state_rows", "make"]

KAPPAS = (5.0, 20.0, 100.0)


def plot_state_paths(runs: dict[str, ScenarioResult], lines=((5.0, "x"), (-12.0, "x"), (10.0, "y"), (-4.0, "y"))):
    """Fig. 2: the robot's path for each run, with the task lines x = 5, x = -12, y = 10, y = -4."""
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    for value, axis in lines:
        if axis == "x":
            ax.axvline(value, color="0.6", lw=1, ls="--")
            ax.text(value, 11.5, f"x = {value:g}", ha="center", fontsize=8, color="0.35")
        else:
            ax.axhline(value, color="0.6", lw=1, ls="--")
            ax.text(-13.5, value + 0.3, f"y = {value:g}", fontsize=8, color="0.35")
    colors = ["k", "tab:red", "tab:green", "tab:blue", "tab:purple", "tab:orange"]
    for (label, res), color in zip(runs.items(), colors):
        s = res.sim.states[0]
        ax.plot(s[:, 0], s[:, 1], color=color, lw=2 if color == "k" else 1.3, label=label)
        tip = s[-1, :2] + 1.0 * np.array([np.cos(s[-1, 2]), np.sin(s[-1, 2])])
        ax.annotate("", tip, s[-1, :2], arrowprops={"arrowstyle": "->", "color": color})
    ax.plot(0, 0, "ko", mfc="white")
    ax.set_xlim(-14, 8)
    ax.set_ylim(-6, 12.5)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return fig


def plot_task_completion(runs: dict[str, ScenarioResult], tasks):
    """Per task, ``|s(t) - target|`` over time for each run (one panel per task)."""
    index = {"x": 0, "y": 1, "theta": 2}
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.0 * len(tasks), 3.0), sharex=True)
    colors = ["k", "tab:red", "tab:green", "tab:blue", "tab:purple", "tab:orange"]
    for ax, (i, (comp, value)) in zip(axes, enumerate(tasks)):
        for (label, res), color in zip(runs.items(), colors):
            s = res.sim.states[0]
            ax.semilogy(res.sim.times, np.maximum(np.abs(s[:, index[comp]] - value), 1e-6), color=color, label=label)
        ax.set_title(f"T{i + 1}: {comp} = {value:.3g}", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("|error| (floor 1e-6)")
    axes[-1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def figure_two_runs() -> dict[str, object]:
    """Hierarchical, weighted kappa = 5, 20, 100 (sigma = 1e-6), and kappa = 100 with sigma = 1e-12."""
    runs = {"prioritized": run("hierarchical")}
    for k in KAPPAS:
        runs[f"weighted, kappa={k:g}"] = run("weighted", k)
    runs["weighted, kappa=100, sigma=1e-12"] = run("weighted", 100.0, sigma=1e-12)
    return runs


def final_state_rows(runs: dict[str, object]) -> list[dict]:
    """Final state of every run and which tasks it completes."""
    rows = []
    for label, res in runs.items():
        x, y, th = res.kpis["final_state"]
        done = [f"T{i + 1}" for i, ok in enumerate(res.kpis["completed"]) if ok]
        rows.append({"run": label, "x [m]": round(x, 3), "y [m]": round(y, 3), "theta [rad]": round(th, 3),
                     "tasks completed": " ".join(done) or "none"})  # fmt: skip
    x, y, th = PAPER_FINAL_STATE
    rows.append({"run": "paper, prioritized (Fig. 2)", "x [m]": x, "y [m]": y, "theta [rad]": round(th, 3),
                 "tasks completed": "T1 T3 T5"})  # fmt: skip
    return rows


def make(out: Path) -> list[Path]:
    """Fig. 2, the completion plot and the final-state table."""
    runs = figure_two_runs()
    paths = []
    fig = plot_state_paths({k: v for k, v in runs.items() if "sigma" not in k})
    paths += save_figure(fig, out / "fig2_multiple_tasks")
    plt.close(fig)
    fig = plot_task_completion(runs, TASKS)
    paths += save_figure(fig, out / "fig2_task_completion")
    plt.close(fig)
    paths += write_table(final_state_rows(runs), out / "fig2_final_states")
    return paths
