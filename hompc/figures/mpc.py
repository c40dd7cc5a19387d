"""Chapter 2: generic plots of HO-MPC runs and of their parts.

Paths, the layout of the optimisation vector, task rows, multiple shooting,
inputs and states, pair distances (reused for Figs. 5b and 6b), the linearised
keep-out constraint, Voronoi cells, centroid velocity, level residuals, battery
and timing. Every function draws on a given matplotlib ``Axes`` (or a new one)
and returns it; none calls ``plt.show()``. They read the plain results of
:mod:`hompc.sim`, :mod:`hompc.mpc` and :mod:`hompc.voronoi`.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon, Rectangle

from hompc.figures.common import axes_or_new, robot_colors
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint, Plan
from hompc.sim import SimulationResult
from hompc.task import Task

__all__ = [
    "plot_trajectories",
    "plot_paths",
    "plot_layout",
    "plot_task_rows",
    "plot_shooting",
    "plot_inputs",
    "plot_states",
    "plot_pair_distances",
    "plot_distance_linearisation",
    "plot_voronoi",
    "plot_centroid_velocity",
    "plot_level_residuals",
    "plot_battery",
    "plot_timing",
]


def plot_trajectories(
    result: SimulationResult,
    ax=None,
    *,
    goals=None,
    obstacles: Sequence[tuple[Sequence[float], float]] = (),
    area=None,
    every: int = 0,
    labels: bool = True,
):
    """Robot paths of a run: start (circle), end (filled), heading arrows for unicycles.

    Args:
        goals: (m, 2) goal markers (crosses).
        obstacles: ``[(centre, radius), ...]`` drawn as grey discs.
        area: ``(xmin, xmax, ymin, ymax)`` drawn as a frame.
        every: draw the robots' positions every ``every`` steps (0: never).
    """
    ax = axes_or_new(ax)
    P = result.positions
    colors = robot_colors(P.shape[1])
    for c, r in obstacles:
        ax.add_patch(Circle(c, r, color="0.8", zorder=0))
    if area is not None:
        x0, x1, y0, y1 = area
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.5", lw=1))
    for i in range(P.shape[1]):
        ax.plot(
            P[:, i, 0], P[:, i, 1], color=colors[i], lw=1.5, label=f"{i}: {result.robot_types[i]}" if labels else None
        )
        ax.plot(*P[0, i], "o", mfc="none", color=colors[i])
        ax.plot(*P[-1, i], "o", color=colors[i])
        if every:
            ax.plot(P[::every, i, 0], P[::every, i, 1], ".", color=colors[i], ms=3)
        if "theta" in result.state_names[i]:
            th = result.states[i][-1, result.state_names[i].index("theta")]
            tip = P[-1, i] + 0.6 * np.array([np.cos(th), np.sin(th)])
            ax.annotate("", tip, P[-1, i], arrowprops={"arrowstyle": "->", "color": colors[i]})
    if goals is not None:
        g = np.atleast_2d(goals)
        ax.plot(g[:, 0], g[:, 1], "kx", ms=8, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if labels:
        ax.legend(fontsize="small", loc="best")
    return ax


def plot_paths(paths: dict[str, np.ndarray], ax=None, *, marker: str = ".-"):
    """Named (T, 2+) paths on one plot (first two columns are x, y)."""
    ax = axes_or_new(ax)
    for name, p in paths.items():
        p = np.asarray(p)
        ax.plot(p[:, 0], p[:, 1], marker, label=name, ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize="small")
    return ax


def plot_layout(layout: Layout, ax=None):
    """The optimisation vector of eqs. (14)-(15) as a bar of column blocks, one per robot and kind."""
    ax = axes_or_new(ax)
    colors = robot_colors(layout.n_robots)
    for kind, robot, start, stop in layout.blocks():
        ax.barh(0, stop - start, left=start, color=colors[robot], alpha=0.9 if kind == "s" else 0.45, ec="k", lw=0.5)
        ax.text((start + stop) / 2, 0, f"{kind}{robot}", ha="center", va="center", fontsize=8)
    ax.axvline(layout.n_state_vars, color="k", lw=2)
    ax.set_yticks([])
    ax.set_xlim(0, layout.n)
    ax.set_xlabel(f"column of x (n = {layout.n}; states | inputs)")
    return ax


def plot_task_rows(task: Task, layout: Layout, ax=None, *, title: str | None = None):
    """The rows of one task of eq. (3): ``[A | b]`` above ``[C | d]``, column blocks of the layout marked."""
    ax = axes_or_new(ax)
    top = np.hstack([task.A, task.b[:, None]])
    bottom = np.hstack([task.C, task.d[:, None]])
    M = np.vstack([top, bottom])
    if M.shape[0] == 0:
        M = np.zeros((1, layout.n + 1))
    lim = max(np.abs(M).max(), 1e-12)
    ax.imshow(M, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto", interpolation="nearest")
    for _, _, start, _ in layout.blocks():
        ax.axvline(start - 0.5, color="0.7", lw=0.5)
    ax.axvline(layout.n_state_vars - 0.5, color="k", lw=1)
    ax.axvline(layout.n - 0.5, color="k", lw=1)
    if task.n_eq and task.n_ineq:
        ax.axhline(task.n_eq - 0.5, color="k", lw=1)
    kind = []
    if task.n_eq:
        kind.append(f"A {task.A.shape}")
    if task.n_ineq:
        kind.append(f"C {task.C.shape}")
    ax.set_title(title or f"{task.name}: {', '.join(kind) or 'no rows'}", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def plot_shooting(point: LinearisationPoint, plan: Plan, robot: int = 0, ax=None, *, model=None):
    """Direct multiple shooting for one robot: nominal nodes, their one-step predictions (gaps) and the plan.

    ``model`` (default the robot's) is used to roll the plan's inputs out through
    the nonlinear discrete model for comparison.
    """
    ax = axes_or_new(ax)
    model = model or point.layout.fleet[robot]
    pos = list(model.position)
    S = point.states(robot)
    gp, a = point.group_point(robot)
    nxt = gp.next_states[a]
    ax.plot(S[:, pos[0]], S[:, pos[1]], "o", color="0.5", label="nominal nodes $\\bar s_k$")
    for k in range(S.shape[0] - 1):
        ax.annotate("", nxt[k, pos], S[k, pos], arrowprops={"arrowstyle": "->", "color": "0.5"})
        ax.plot(
            [nxt[k, pos[0]], S[k + 1, pos[0]]],
            [nxt[k, pos[1]], S[k + 1, pos[1]]],
            "r:",
            lw=1.5,
            label="defect" if k == 0 else None,
        )
    P = plan.states[robot]
    ax.plot(P[:, pos[0]], P[:, pos[1]], "o-", color="C0", label="plan $\\bar s + \\tilde s$")
    roll = model.rollout(P[0], plan.inputs[robot], point.dt)
    ax.plot(roll[:, pos[0]], roll[:, pos[1]], "x--", color="C1", label="rollout of planned inputs")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize="small")
    return ax


def plot_inputs(result: SimulationResult, robot: int, model, axes=None, *, rates: bool = True):
    """Applied inputs of one robot with its limits (17); optionally the per-step changes with the rate limits (18)."""
    nu = model.n_inputs
    rows = 2 if rates else 1
    if axes is None:
        _, axes = plt.subplots(rows, nu, figsize=(4 * nu, 2.6 * rows), squeeze=False, sharex=True)
    axes = np.atleast_2d(axes)
    t = result.times[:-1]
    U = result.inputs[robot]
    dU = np.diff(np.vstack([np.zeros(nu), U]), axis=0)
    for c in range(nu):
        ax = axes[0, c]
        ax.step(t, U[:, c], where="post")
        for lim in (model.input_min[c], model.input_max[c]):
            if np.isfinite(lim):
                ax.axhline(lim, color="r", ls="--", lw=1)
        ax.set_ylabel(model.input_names[c])
        if rates:
            ax = axes[1, c]
            ax.step(t, dU[:, c], where="post", color="C2")
            for lim in (model.rate_min[c], model.rate_max[c]):
                if np.isfinite(lim):
                    ax.axhline(lim, color="r", ls="--", lw=1)
            ax.set_ylabel(f"$\\Delta${model.input_names[c]} per step")
        axes[-1, c].set_xlabel("t [s]")
    return axes


def plot_states(result: SimulationResult, robot: int, model, ax=None, *, targets: dict[str, float] | None = None):
    """State components of one robot over time, with optional target lines (partial-state goals)."""
    ax = axes_or_new(ax)
    for c, name in enumerate(model.state_names):
        line = ax.plot(result.times, result.states[robot][:, c], label=name)[0]
        if targets and name in targets:
            ax.axhline(targets[name], color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.legend(fontsize="small")
    return ax


def plot_pair_distances(result: SimulationResult, ax=None, *, minimum: float | None = None, pairs=None):
    """Inter-robot distances over time (as in Figs. 5b and 6b), with the safety distance."""
    ax = axes_or_new(ax)
    all_pairs, D = result.pair_distances()
    for p, (i, j) in enumerate(all_pairs):
        if pairs is not None and (i, j) not in {tuple(q) for q in pairs}:
            continue
        ax.plot(result.times, D[:, p], lw=1, label=f"{i}-{j}")
    if minimum is not None:
        ax.axhline(minimum, color="r", ls="--", lw=1, label=f"{minimum} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.legend(fontsize="x-small", ncol=3)
    return ax


def plot_distance_linearisation(r_bar, centre, radius: float, ax=None, *, extent: float = 3.0):
    """Keep-out disc and the two linearisations of ``||r - c||^2 >= rho^2`` at ``r_bar`` (eq. 19).

    Taylor: ``2 (r_bar - c)^T (r - c) - ||r_bar - c||^2 >= rho^2``; printed form:
    ``(r_bar - c)^T (r - c) >= rho^2``. Each is a half-plane; the Taylor one lies
    outside the disc (safe side), the printed one cuts into it.
    """
    ax = axes_or_new(ax)
    r_bar, centre = np.asarray(r_bar, float), np.asarray(centre, float)
    g = r_bar - centre
    ax.add_patch(Circle(centre, radius, color="0.8", label="keep-out disc"))
    ax.plot(*r_bar, "ko", label="nominal $\\bar r$")
    t = np.linspace(-extent, extent, 2)
    normal = g / np.linalg.norm(g)
    tangent = np.array([-normal[1], normal[0]])
    forms = {"Taylor (safe side)": (np.linalg.norm(g) ** 2 + radius**2) / 2, "as printed (19)": radius**2}
    for (name, level), color in zip(forms.items(), ("C0", "C3")):
        # boundary: g^T (r - c) = level  ->  r = c + level / ||g|| * normal + t * tangent
        base = centre + level / np.linalg.norm(g) * normal
        line = base[None] + t[:, None] * tangent[None]
        ax.plot(line[:, 0], line[:, 1], color=color, label=name)
        ax.annotate("", base + 0.4 * normal, base, arrowprops={"arrowstyle": "->", "color": color})
    ax.set_aspect("equal")
    ax.set_xlim(centre[0] - extent, centre[0] + extent)
    ax.set_ylim(centre[1] - extent, centre[1] + extent)
    ax.legend(fontsize="small", loc="lower left")
    return ax


def plot_voronoi(cells, generators, centroids, area, ax=None, *, density=None):
    """Bounded Voronoi cells (22), generators (dots) and centroids (crosses, eq. 23); optional density shading."""
    ax = axes_or_new(ax)
    x0, x1, y0, y1 = area
    if density is not None:
        X, Y = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(y0, y1, 120))
        Z = np.asarray(density(np.column_stack([X.ravel(), Y.ravel()]))).reshape(X.shape)
        ax.imshow(Z, extent=(x0, x1, y0, y1), origin="lower", cmap="Greens", alpha=0.6)
    colors = robot_colors(len(cells))
    for i, cell in enumerate(cells):
        if len(cell) >= 3:
            ax.add_patch(Polygon(cell, closed=True, fc=colors[i], alpha=0.2, ec="k", lw=0.8))
    g, c = np.asarray(generators), np.asarray(centroids)
    ax.plot(g[:, 0], g[:, 1], "ko", ms=4, label="robot")
    ax.plot(c[:, 0], c[:, 1], "rx", ms=6, label="cell centroid")
    for a, b in zip(g, c):
        ax.annotate("", b, a, arrowprops={"arrowstyle": "->", "color": "r", "lw": 0.8})
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.legend(fontsize="small", loc="upper right")
    return ax


def plot_centroid_velocity(result: SimulationResult, reference, robots=None, ax=None):
    """Norm of the centroid velocity error ``||mean_i v_i - v_r||`` over time."""
    ax = axes_or_new(ax)
    P = result.positions
    idx = np.arange(P.shape[1]) if robots is None else np.asarray(robots)
    centroid = P[:, idx].mean(axis=1)
    v = np.diff(centroid, axis=0) / result.dt
    err = np.linalg.norm(v - np.asarray(reference)[None], axis=1)
    ax.plot(result.times[:-1], err)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("centroid velocity error [m/s]")
    return ax


def plot_level_residuals(result: SimulationResult, ax=None, *, names: Sequence[str] | None = None):
    """Per-level residual (equality) and violation (inequality) norms over time, log scale."""
    ax = axes_or_new(ax)
    if names is None:
        names = []
        for step in result.level_names:
            for n in step:
                if n not in names:
                    names.append(n)
    t = result.times[:-1]
    for name in names:
        eq, ineq = result.level_series(name)
        total = np.sqrt(np.nan_to_num(eq) ** 2 + np.nan_to_num(ineq) ** 2)
        total[np.isnan(eq)] = np.nan
        ax.semilogy(t, np.maximum(total, 1e-12), label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("level residual (linearised)")
    ax.legend(fontsize="x-small")
    return ax


def plot_battery(result: SimulationResult, ax=None, *, threshold: float | None = None):
    """Battery charge of each robot (from a :class:`~hompc.sim.Battery` event) with events marked."""
    ax = axes_or_new(ax)
    q = result.signals["battery"]
    colors = robot_colors(q.shape[1])
    for i in range(q.shape[1]):
        if np.all(np.isnan(q[:, i])):
            continue
        ax.plot(result.times, q[:, i], color=colors[i], label=f"robot {i}")
    if threshold is not None:
        ax.axhline(threshold, color="r", ls="--", lw=1, label="threshold")
    for e in result.events:
        if e.kind.startswith("battery"):
            ax.axvline(e.time, color="0.6", ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("charge")
    ax.legend(fontsize="x-small", ncol=2)
    return ax


def plot_timing(result: SimulationResult, ax=None):
    """Setup and solve time per step [ms]."""
    ax = axes_or_new(ax)
    t = result.times[:-1]
    ax.plot(t, 1e3 * result.setup_time, label="setup (state -> QP data)")
    ax.plot(t, 1e3 * result.solve_time, label="solve")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ms per step")
    ax.legend(fontsize="small")
    return ax
