"""Chapter 1: the hierarchical QP on a point in the plane, level by level, against the weighted QP.

Every plotting function returns a matplotlib ``Figure``; :func:`make` writes
``hqp_levels``, ``hqp_weighted_points`` and ``hqp_weighted_sweep``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from hompc.examples import planar_tasks
from hompc.figures.common import save_figure
from hompc.hqp import HierarchicalSolution, null_space, solve_hierarchical, solve_weighted
from hompc.task import Task

__all__ = ["plot_planar_levels", "plot_weighted_paths", "plot_weighted_sweep", "make"]

_XLIM = (-1.0, 4.0)
_YLIM = (-0.5, 4.5)


def _draw_task(ax, task: Task, color: str, label: str) -> None:
    """Draw the rows of a task on a point in the plane."""
    xs = np.linspace(*_XLIM, 200)
    if task.n_eq == 2 and np.allclose(task.A, np.eye(2)):
        ax.plot(*task.b, marker="*", ms=16, color=color, ls="none", label=label)
        return
    for a, b in zip(task.A, task.b):
        if abs(a[1]) > 1e-12:
            ax.plot(xs, (b - a[0] * xs) / a[1], color=color, lw=1.5, label=label)
        else:
            ax.axvline(b / a[0], color=color, lw=1.5, label=label)
        label = None
    for c, d in zip(task.C, task.d):
        X, Y = np.meshgrid(np.linspace(*_XLIM, 300), np.linspace(*_YLIM, 300))
        ax.contourf(X, Y, c[0] * X + c[1] * Y - d, levels=[0, 1e9], colors=[color], alpha=0.18)
        ax.contour(X, Y, c[0] * X + c[1] * Y - d, levels=[0], colors=[color], linewidths=1.5)
        ax.plot([], [], color=color, lw=4, alpha=0.4, label=label)
        label = None


def plot_planar_levels(tasks: list[Task], solution: HierarchicalSolution, colors=None):
    """One panel per level: the task, the held rows, the step, the null space.

    Panel ``p`` shows ``x_bar_{p-1}`` (open circle), the projected partial
    solution ``N_{p-1} x_p`` (arrow), ``x_bar_p`` (dot), the inequality rows
    held from higher levels (hatched: forbidden) and the set that
    this level may move in, ``x_bar_{p-1} + range(N_{p-1})`` (dashed line, the
    whole plane, or a point).
    """
    colors = colors or ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange"]
    m = len(tasks)
    fig, axes = plt.subplots(1, m, figsize=(4.2 * m, 4.2), sharey=True)
    axes = np.atleast_1d(axes)
    prev = np.zeros(2)
    N = np.eye(2)
    for p, (ax, task, rep) in enumerate(zip(axes, tasks, solution.levels)):
        for j in range(p):
            t = tasks[j]
            for c, d in zip(t.C, t.d + solution.levels[j].slack):
                X, Y = np.meshgrid(np.linspace(*_XLIM, 300), np.linspace(*_YLIM, 300))
                ax.contourf(X, Y, c[0] * X + c[1] * Y - d, levels=[0, 1e9], colors="none", hatches=["////"])
        _draw_task(ax, task, colors[p % len(colors)], f"T{p + 1}: {task.name}")
        # The set this level may move in: x_bar_{p-1} + range(N_{p-1}).
        if N.shape[1] == 1:
            v = N[:, 0]
            ts = np.array([-10.0, 10.0])
            ax.plot(prev[0] + ts * v[0], prev[1] + ts * v[1], "k--", lw=1, label=r"$\bar x_{p-1}$ + range($N_{p-1}$)")
        elif N.shape[1] == 2:
            ax.text(0.02, 0.02, "free to move in the whole plane", transform=ax.transAxes, fontsize=9)
        else:
            ax.text(0.02, 0.02, "no freedom left", transform=ax.transAxes, fontsize=9)
        cur = rep.x_global
        if np.linalg.norm(cur - prev) > 1e-6:
            ax.annotate("", xy=cur, xytext=prev, arrowprops=dict(arrowstyle="->", lw=1.8, color="k"))
        ax.plot(*prev, "o", mfc="white", mec="k", ms=11, label=r"$\bar x_{p-1}$")
        ax.plot(*cur, "o", color="k", ms=6, label=r"$\bar x_p$")
        if task.n_eq:
            V, _ = null_space(task.A @ N)
            N = N @ V
        ax.set_title(f"level {p + 1}: {task.name}\n" + rf"$\bar x_{p + 1}$ = ({cur[0]:.3f}, {cur[1]:.3f})", fontsize=10)
        ax.set_xlim(*_XLIM)
        ax.set_ylim(*_YLIM)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x")
        ax.legend(loc="upper right", fontsize=8)
        prev = cur
    axes[0].set_ylabel("y")
    fig.tight_layout()
    return fig


def plot_weighted_paths(tasks: list[Task], hierarchical: np.ndarray, weighted: dict[float, np.ndarray]):
    """The hierarchical answer and weighted answers for several kappa values."""
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    for p, task in enumerate(tasks):
        _draw_task(ax, task, ["tab:red", "tab:blue", "tab:green"][p % 3], f"T{p + 1}: {task.name}")
    ax.plot(*hierarchical, "ko", ms=9, label="hierarchical")
    cmap = plt.get_cmap("viridis")
    for i, (kappa, x) in enumerate(sorted(weighted.items())):
        ax.plot(*x, "s", color=cmap(i / max(1, len(weighted) - 1)), ms=6, label=f"weighted, kappa={kappa:g}")
    ax.set_xlim(*_XLIM)
    ax.set_ylim(*_YLIM)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    fig.tight_layout()
    return fig


def plot_weighted_sweep(kappas: np.ndarray, distances: dict[str, np.ndarray]):
    """Distance between the weighted and hierarchical answers against kappa."""
    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    for label, dist in distances.items():
        ax.loglog(kappas, np.maximum(dist, 1e-16), marker=".", label=label)
    ax.set_xlabel(r"$\kappa$ (level $p$ weighted by $\kappa^{-p}$)")
    ax.set_ylabel(r"$\|x_w - x_h\|$")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def make(out: Path) -> list[Path]:
    """The planar hierarchy level by level, and the weighted answers and their sweep over kappa."""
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
