"""Every figure and table the project regenerates, in one place.

:func:`make_all` is what ``python -m hompc figures`` and ``make figures`` call;
the notebooks call the same plotting functions. Output is deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["make_all", "hqp_figures"]


def hqp_figures(out: Path) -> list[Path]:
    """Chapter 1: the planar hierarchy level by level, and the weighted sweep."""
    import matplotlib.pyplot as plt

    from hompc.examples import planar_tasks
    from hompc.hqp import solve_hierarchical, solve_weighted
    from hompc.plots_hqp import plot_planar_levels, plot_weighted_paths, plot_weighted_sweep, save_figure

    tasks = planar_tasks()
    sol = solve_hierarchical(tasks)
    paths = []
    fig = plot_planar_levels(tasks, sol)
    paths += save_figure(fig, out / "hqp_levels")
    plt.close(fig)
    weighted = {k: solve_weighted(tasks, [1.0, 1 / k, 1 / k**2]).x for k in (2, 10, 100)}
    fig = plot_weighted_paths(tasks, sol.x, weighted)
    paths += save_figure(fig, out / "hqp_weighted_points")
    plt.close(fig)
    kappas = np.logspace(0, 4, 33)
    sweep = {
        f"sigma = {s:g}": np.array(
            [np.linalg.norm(solve_weighted(tasks, [1.0, 1 / k, 1 / k**2], sigma=s).x - sol.x) for k in kappas]
        )
        for s in (1e-6, 1e-12)
    }
    fig = plot_weighted_sweep(kappas, sweep)
    paths += save_figure(fig, out / "hqp_weighted_sweep")
    plt.close(fig)
    return paths


def make_all(out: str | Path) -> list[Path]:
    """Regenerate every figure and table into ``out``; return the files written."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return hqp_figures(out)
