"""Fig. 2 (Section V-A2, ``multiple-tasks``): five partial-state tasks for one unicycle.

Writes ``fig2_multiple_tasks`` (Fig. 2, paths), ``fig2_task_completion``,
``fig2_formulations`` (the hierarchy in the paper's and the authors' formulation,
with the authors' own run from the committed ``bench authors`` records when
present) and the table ``fig2_final_states`` (which tasks each run completes,
and the paper's final state). The sigma effect on weighted kappa = 100 is one of the runs.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from hompc.figures.common import AUTHORS_STYLE, authors_bench, save_figure, write_table
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint
from hompc.models import Unicycle
from hompc.scenarios.base import ScenarioResult
from hompc.scenarios.multiple_tasks import PAPER_FINAL_STATE, TASKS, run
from hompc.tasks import StateGoal

__all__ = [
    "plot_state_paths",
    "plot_task_completion",
    "figure_two_runs",
    "final_state_rows",
    "FORMULATION_LABELS",
    "formulation_runs",
    "plot_formulations",
    "x_row_on_first_inputs",
    "variant_rows",
    "trajectory_rows",
    "make",
]

#: Legend labels of the two formulations of the hierarchy.
FORMULATION_LABELS = {
    "paper": "hompc, paper formulation (rows on s_k)",
    "authors": "hompc, authors' formulation (rows on F(s_k, u_k-1))",
}
_FORMULATION_COLORS = {"paper": "tab:blue", "authors": "tab:red"}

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
    runs = {
        "prioritized": run("hierarchical"),
        "prioritized, authors' formulation": run("hierarchical", formulation="authors"),
    }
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


def formulation_runs() -> dict[str, ScenarioResult]:
    """The hierarchy of V-A2 in both formulations: ``{"paper": ..., "authors": ...}``."""
    return {f: run("hierarchical", formulation=f) for f in ("paper", "authors")}


def plot_formulations(runs: dict[str, ScenarioResult], authors_code: np.ndarray | None = None):
    """The hierarchy in both formulations: path, ``|x - 5|`` (log), heading and speed over time.

    ``authors_code`` is the authors' own run, (T+1, 1, 3) states, drawn dashed.
    """
    fig, axes = plt.subplots(1, 4, figsize=(15.0, 3.8))
    ax_p, ax_x, ax_th, ax_v = axes
    for axis, value in (("x", 5.0), ("y", 10.0)):
        (ax_p.axvline if axis == "x" else ax_p.axhline)(value, color="0.7", lw=1, ls="--")
    for name, res in runs.items():
        s, t = res.sim.states[0], res.sim.times
        color = _FORMULATION_COLORS.get(name, "k")
        label = FORMULATION_LABELS.get(name, name)
        ax_p.plot(s[:, 0], s[:, 1], color=color, lw=2, label=label)
        ax_x.semilogy(t, np.maximum(np.abs(s[:, 0] - 5.0), 1e-12), color=color, lw=2)
        ax_th.plot(t, s[:, 2], color=color, lw=2)
        ax_v.step(t[:-1], res.sim.inputs[0][:, 0], where="post", color=color, lw=2)
    if authors_code is not None:
        A = authors_code[:, 0]
        t = np.arange(A.shape[0]) * runs[next(iter(runs))].sim.dt
        ax_p.plot(A[:, 0], A[:, 1], **AUTHORS_STYLE, label="authors' code")
        ax_x.semilogy(t, np.maximum(np.abs(A[:, 0] - 5.0), 1e-12), **AUTHORS_STYLE)
        ax_th.plot(t, A[:, 2], **AUTHORS_STYLE)
        ax_v.step(t[:-1], np.linalg.norm(np.diff(A[:, :2], axis=0), axis=1) / (t[1] - t[0]), where="post",
                  **AUTHORS_STYLE)  # fmt: skip
    ax_th.axhline(np.pi / 4, color="0.7", lw=1, ls="--")
    ax_th.axhline(np.pi / 2, color="0.7", lw=1, ls=":")
    ax_p.set(xlabel="x [m]", ylabel="y [m]", title="path", xlim=(-0.5, 6.0), ylim=(-0.5, 11.0))
    ax_x.set(xlabel="t [s]", ylabel="|x - 5| [m]", title="T1: x = 5 (floor 1e-12)", xlim=(0, 8))
    ax_th.set(xlabel="t [s]", ylabel="theta [rad]", title="heading (pi/4 dashed, pi/2 dotted)", xlim=(0, 10))
    ax_v.set(xlabel="t [s]", ylabel="v [m/s]", title="speed (authors: |dr|/dt)", xlim=(0, 8))
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    ax_p.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def _nominal_point(res: ScenarioResult, k: int) -> tuple[LinearisationPoint, np.ndarray]:
    """The linearisation point of MPC step ``k`` of a run: the previous plan shifted, rolled out from s_k."""
    p = res.parameters
    lay = Layout([Unicycle(discretisation=p.discretisation)], p.horizon)
    previous = res.sim.plan_inputs[0][k - 1]
    nominal = np.concatenate([previous[1:], previous[-1:]], axis=0)
    return LinearisationPoint.rollout(lay, [res.sim.states[0][k]], [nominal], res.sim.dt), nominal


def x_row_on_first_inputs(runs: dict[str, ScenarioResult], times=(1.0, 2.0)) -> list[dict]:
    """The ``x = 5`` row of state step 1, both forms, at each run's own nominal, written on ``(v~_0, omega~_0)``.

    With the linearised dynamics ``s~_1 = B_0 u~_0`` (``s_0`` is measured, the nominal
    is a rollout) a row ``a_s s~_1 + a_u u~_0 = b`` reads ``(a_s B_0 + a_u) u~_0 = b``.
    A zero ``omega`` coefficient means the row pins the speed change alone.
    """
    rows = []
    for name, res in runs.items():
        for t in times:
            k = int(round(t / res.sim.dt))
            point, nominal = _nominal_point(res, k)
            lay = point.layout
            B0 = point.groups[0].B[0, 0]
            for form in ("state", "lookahead"):
                task = StateGoal("x", 5.0, steps=[1], rows=form)
                task.validate(lay.fleet, lay.horizon)
                rows_ = task.rows(point)
                a = np.asarray(rows_.A)[0]
                a_s = a[[lay.state_column(0, 1, c) for c in range(3)]]
                a_u = a[[lay.input_column(0, 0, c) for c in range(2)]]
                coef = a_s @ B0 + a_u
                rows.append(
                    {
                        "run": FORMULATION_LABELS.get(name, name),
                        "t [s]": t,
                        "x [m]": float(res.sim.states[0][k, 0]),
                        "v_bar_0 [m/s]": float(nominal[0, 0]),
                        "rows": form,
                        "coefficient of v~_0": float(coef[0]),
                        "coefficient of omega~_0": float(coef[1]),
                        "right-hand side": float(rows_.b[0]),
                    }
                )
    return rows


def variant_rows() -> list[dict]:
    """Final state of the hierarchy for every combination of task rows, model and first rate step."""
    rows = []
    for task_rows in ("state", "lookahead"):
        for disc in ("euler", "midpoint"):
            for tie in (False, True):
                res = run("hierarchical", task_rows=task_rows, discretisation=disc, tie_first_rate=tie)
                x, y, th = res.kpis["final_state"]
                rows.append({"task rows": task_rows, "model": disc, "first rate step tied": tie,
                             "x [m]": round(x, 3), "y [m]": round(y, 3), "theta [rad]": round(th, 3)})  # fmt: skip
    return rows


def trajectory_rows(runs: dict[str, ScenarioResult], authors_code: np.ndarray | None, times) -> list[dict]:
    """States at the given times: the authors' code (if given) and both hompc formulations."""
    series = {}
    if authors_code is not None:
        series["authors' code"] = authors_code[:, 0]
    for name, res in runs.items():
        series[FORMULATION_LABELS.get(name, name)] = res.sim.states[0]
    dt = runs[next(iter(runs))].sim.dt
    rows = []
    for label, S in series.items():
        for c, comp in enumerate(("x", "y", "theta")):
            row = {"run": label, "state": comp}
            row.update({f"{t:g} s": round(float(S[int(round(t / dt)), c]), 3) for t in times})
            rows.append(row)
    return rows


def make(out: Path) -> list[Path]:
    """Fig. 2, the completion plot, the two formulations and the final-state table."""
    runs = figure_two_runs()
    paths = []
    bench = authors_bench()
    code = bench.trajectory("a2-hierarchical") if bench is not None else None
    fig = plot_formulations(formulation_runs(), code)
    paths += save_figure(fig, out / "fig2_formulations")
    plt.close(fig)
    fig = plot_state_paths({k: v for k, v in runs.items() if "sigma" not in k})
    paths += save_figure(fig, out / "fig2_multiple_tasks")
    plt.close(fig)
    fig = plot_task_completion(runs, TASKS)
    paths += save_figure(fig, out / "fig2_task_completion")
    plt.close(fig)
    paths += write_table(final_state_rows(runs), out / "fig2_final_states")
    return paths
