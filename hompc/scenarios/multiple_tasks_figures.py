"""V-A2 outputs: Fig. 2 (paths), per-task completion, and the sigma effect on weighted kappa = 100."""

from __future__ import annotations

from pathlib import Path

from hompc.figures import figure_maker, write_table
from hompc.scenarios.multiple_tasks import PAPER_FINAL_STATE, TASKS, run

__all__ = ["figure_two_runs", "final_state_rows", "make"]

KAPPAS = (5.0, 20.0, 100.0)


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


@figure_maker("multiple-tasks")
def make(out: Path) -> list[Path]:
    """Fig. 2, the completion plot and the final-state table."""
    import matplotlib.pyplot as plt

    from hompc.plots_goals import plot_state_paths, plot_task_completion
    from hompc.plots_hqp import save_figure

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
