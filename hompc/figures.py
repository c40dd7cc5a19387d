"""Every figure and table the project regenerates, in one place.

Figure makers register themselves with :func:`figure_maker`; :func:`make_all`
(what ``python -m hompc figures`` and ``make figures`` call) imports the
modules that hold them and runs every maker. The notebooks call the same
plotting functions. Output is deterministic: PNG and SVG with fixed metadata,
tables as CSV and Markdown.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["figure_maker", "make_all", "write_table", "MAKERS"]

#: name -> function(out_dir) -> list of written paths
MAKERS: dict[str, Callable[[Path], list[Path]]] = {}

#: Modules that define figure makers (imported by :func:`make_all`).
MODULES = (
    "hompc.figures",
    "hompc.scenarios.conflicting_goals_figures",
    "hompc.scenarios.multiple_tasks_figures",
    "hompc.scenarios.coverage_charging_figures",
    "hompc.scenarios.formation_centroid_figures",
)


def figure_maker(name: str):
    """Decorator: register ``fn(out: Path) -> list[Path]`` under ``name``."""

    def wrap(fn):
        MAKERS[name] = fn
        return fn

    return wrap


def write_table(rows: list[dict], stem: Path) -> list[Path]:
    """Write ``rows`` (same keys) as ``stem.csv`` and ``stem.md``; floats with 4 significant digits."""
    import pandas as pd

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    csv = stem.with_suffix(".csv")
    df.to_csv(csv, index=False, float_format="%.6g", lineterminator="\n")
    md = stem.with_suffix(".md")
    md.write_text(df.to_markdown(index=False, floatfmt=".4g") + "\n")
    return [csv, md]


@figure_maker("hqp")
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


def make_all(out: str | Path, only: list[str] | None = None) -> list[Path]:
    """Regenerate every figure and table into ``out`` (or only the makers named); return the files."""
    import matplotlib

    matplotlib.use("Agg")
    for module in MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for name, maker in MAKERS.items():
        if only and name not in only:
            continue
        paths += maker(out)
    return paths
