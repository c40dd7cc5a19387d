"""Figures of the single-robot scenarios of Section V-A (Figs. 1 and 2).

Every function returns a matplotlib ``Figure`` built from
:class:`~hompc.scenarios.base.ScenarioResult` objects.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from hompc.scenarios.base import ScenarioResult

__all__ = [
    "plot_goal_paths",
    "plot_goal_distance",
    "plot_kappa_sweep",
    "plot_state_paths",
    "plot_task_completion",
]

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
