"""Figs. 5 and 6 (Section V-B2, ``formation-centroid``): formation, centroid velocity, collision avoidance.

Writes ``fig5_formation_first`` (Fig. 5) and ``fig6_centroid_first`` (Fig. 6),
the error curves over time ``formation_centroid_errors`` (hierarchical) and
``formation_centroid_weighted``, and the KPI table ``table_formation_centroid``
(the paper's centroid error beside ours). With the committed ``bench authors``
records also ``formation_centroid_authors`` (the authors' formation-first run over
ours, from their starts) and the table ``formation_centroid_authors``.

The plotting functions read :class:`~hompc.scenarios.base.ScenarioResult`
objects of the scenario (their ``extras`` carry the obstacle, the formation
pairs and the error series) and draw on a given ``Axes`` (or a new one) and
return it, or return a new ``Figure``. None calls ``plt.show()``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from hompc.figures.common import (
    AUTHORS_STYLE,
    WHO_LABELS,
    AuthorsBench,
    authors_bench,
    axes_or_new,
    plot_deviation_from_authors,
    plot_paths_beside_authors,
    robot_colors,
    save_figure,
    write_table,
)
from hompc.figures.mpc import plot_pair_distances
from hompc.scenarios.formation_centroid import ORDERS, PAPER, Parameters, formation_distances, run

__all__ = [
    "CENTROID_COLOR",
    "draw_obstacles",
    "draw_formation",
    "plot_fleet_paths",
    "plot_inter_robot_distances",
    "plot_centroid_errors",
    "plot_formation_errors",
    "plot_kappa_sweep",
    "figure_fleet",
    "figure_errors",
    "animation_layers",
    "RUNS",
    "all_runs",
    "kpi_rows",
    "AUTHORS_CASE",
    "authors_figure",
    "authors_rows",
    "make",
]

#: The V-B2 case of ``bench authors``: formation first, the authors' starts.
AUTHORS_CASE = "b2-formation-first"

#: Colour of the centroid path (yellow in the paper's Figs. 5a and 6a).
CENTROID_COLOR = "#e6b800"


def draw_obstacles(ax, obstacles: Sequence[tuple[Sequence[float], float]]) -> list:
    """Keep-out discs ``[(centre, radius), ...]`` in grey with a dashed rim; returns the patches."""
    out = []
    for centre, radius in obstacles:
        out.append(ax.add_patch(Circle(centre, radius, fc="0.85", ec="0.4", ls="--", lw=1, zorder=0)))
    return out


def draw_formation(ax, positions: np.ndarray, pairs: Sequence[tuple[int, int]], *, color="0.35", lw=0.8, **kw) -> list:
    """Thin lines between the formation pairs at one instant; ``positions`` is (n_r, 2). Returns the lines."""
    lines = []
    for i, j in pairs:
        seg = positions[[i, j]]
        lines += ax.plot(seg[:, 0], seg[:, 1], color=color, lw=lw, **kw)
    return lines


def plot_fleet_paths(result, ax=None, *, snapshots: Sequence[float] = (0.0, 4.0, 8.0, 12.0, 20.0), legend=True):
    """Fig. 5a / 6a: robot paths (black), centroid path (yellow), obstacle, formation at a few instants.

    Args:
        result: a ``formation-centroid`` run.
        snapshots: times [s] at which the formation (pair lines) and the robots (coloured dots) are drawn.
    """
    ax = axes_or_new(ax)
    sim = result.sim
    P = sim.positions
    colors = robot_colors(P.shape[1])
    draw_obstacles(ax, result.extras["obstacles"])
    for i in range(P.shape[1]):
        ax.plot(P[:, i, 0], P[:, i, 1], color="k", lw=0.9, label="robots" if i == 0 else None)
    c = result.extras["centroid"]
    ax.plot(c[:, 0], c[:, 1], color=CENTROID_COLOR, lw=2.2, label="centroid")
    pairs = list(result.extras["formation"])
    for t in snapshots:
        k = int(np.argmin(np.abs(sim.times - t)))
        draw_formation(ax, P[k], pairs, alpha=0.7)
        for i in range(P.shape[1]):
            ax.plot(*P[k, i], "o", color=colors[i], ms=5, mec="k", mew=0.5, zorder=3)
        ax.annotate(f"{sim.times[k]:.0f} s", P[k].max(axis=0), fontsize="x-small", xytext=(2, 2),
                    textcoords="offset points")  # fmt: skip
    for i in range(P.shape[1]):
        ax.plot([], [], "o", color=colors[i], ms=5, mec="k", mew=0.5, label=f"robot {i}")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if legend:
        ax.legend(fontsize="x-small", loc="lower right", ncol=2)
    return ax


def plot_inter_robot_distances(result, ax=None, *, targets: bool = True):
    """Fig. 5b / 6b: every pair distance over time, the safety distance (red) and the formation targets (dotted)."""
    ax = axes_or_new(ax)
    p = result.parameters
    plot_pair_distances(result.sim, ax, minimum=p.safety_distance_m)
    if targets:
        for d in sorted(set(np.round(list(result.extras["formation"].values()), 6))):
            ax.axhline(d, color="0.5", ls=":", lw=0.8)
    ax.set_ylim(bottom=0.0)
    return ax


def _shade_settling(ax, settling: float | None) -> None:
    if settling:
        ax.axvspan(0.0, settling, color="0.92", zorder=0, label=f"forming (t < {settling:g} s)")


def plot_centroid_errors(
    results: Mapping[str, object],
    ax=None,
    *,
    paper: Mapping[str, float] | None = None,
    settling: float | None = None,
):
    """``||mean_i u_i - v_r||`` over time for each named run, with the paper's values as dashed lines.

    ``settling`` shades the initial interval that the ``..._after_settling`` KPIs leave out.
    """
    ax = axes_or_new(ax)
    _shade_settling(ax, settling)
    for (label, res), color in zip(results.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
        err = res.extras["centroid_velocity_error"]
        ax.plot(res.sim.times[:-1], err, color=color, lw=1.2, label=label)
    for (label, value), ls in zip((paper or {}).items(), ("--", "-.", ":")):
        ax.axhline(value, color="k", ls=ls, lw=0.9, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("centroid velocity error [m/s]")
    ax.legend(fontsize="x-small")
    return ax


def plot_formation_errors(results: Mapping[str, object], ax=None, *, settling: float | None = None):
    """Largest ``| ||r_i - r_j|| - d_ij |`` over the formation pairs, over time, for each named run."""
    ax = axes_or_new(ax)
    _shade_settling(ax, settling)
    for label, res in results.items():
        err = np.abs(res.extras["formation_errors"]).max(axis=1)
        ax.plot(res.sim.times, err, lw=1.2, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error [m]")
    ax.legend(fontsize="x-small")
    return ax


def plot_kappa_sweep(rows: Sequence[Mapping], ax=None, *, keys: Mapping[str, str] | None = None):
    """KPIs of weighted runs against kappa (log x); ``rows`` hold ``kappa``, ``order`` and the KPI columns."""
    ax = axes_or_new(ax)
    keys = keys or {
        "max_centroid_velocity_error_after_settling_mps": "centroid error after settling [m/s]",
        "max_formation_error_after_settling_m": "formation error after settling [m]",
    }
    for order, marker in (("formation-first", "o-"), ("centroid-first", "s--")):
        sel = [r for r in rows if r["order"] == order]
        kap = [r["kappa"] for r in sel]
        for (key, label), color in zip(keys.items(), ("C0", "C1", "C2", "C3")):
            ax.semilogx(kap, [r[key] for r in sel], marker, color=color, ms=4, label=f"{label}, {order}")
    ax.set_xlabel("kappa (task at position p weighs kappa^-p)")
    ax.legend(fontsize="x-small")
    return ax


def figure_fleet(result, *, title: str | None = None, snapshots=(0.0, 4.0, 8.0, 12.0, 20.0)):
    """Fig. 5 or 6: (a) paths with obstacle and centroid, (b) inter-robot distances over time."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.5, 1]})
    plot_fleet_paths(result, a, snapshots=snapshots)
    a.set_title("(a) trajectories and scenario overview", fontsize="medium")
    plot_inter_robot_distances(result, b)
    b.set_title("(b) inter-robot distances over time", fontsize="medium")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_errors(results: Mapping[str, object], paper: Mapping[str, float] | None = None):
    """Centroid velocity error (left) and formation error (right) over time for the named runs."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 3.8))
    settling = next(iter(results.values())).parameters.settling_time_s if results else None
    plot_centroid_errors(results, a, paper=paper, settling=settling)
    plot_formation_errors(results, b, settling=settling)
    fig.tight_layout()
    return fig


def animation_layers(result):
    """``(background, overlay, title)`` for :func:`hompc.figures.animation.animate_fleet` of a V-B2 run.

    The background draws the obstacle; the overlay draws the formation pair lines
    and the centroid (yellow star with its past path) at each frame; the title
    names the order and the centroid velocity error at that instant.
    """
    sim = result.sim
    P = sim.positions
    pairs = list(result.extras["formation"])
    centroid = result.extras["centroid"]
    err = result.extras["centroid_velocity_error"]
    order = result.options.get("order", "")

    def background(ax):
        draw_obstacles(ax, result.extras["obstacles"])

    def overlay(ax, k):
        artists = draw_formation(ax, P[k], pairs, alpha=0.6)
        artists += ax.plot(centroid[: k + 1, 0], centroid[: k + 1, 1], color=CENTROID_COLOR, lw=1.5)
        artists += ax.plot(*centroid[k], "*", color=CENTROID_COLOR, ms=11, mec="k", mew=0.5)
        return artists

    def title(t):
        k = min(int(round(t / sim.dt)), err.size - 1)
        return f"{order}: t = {t:4.1f} s, centroid error {err[k]:.2f} m/s"

    return background, overlay, title


#: The runs of the section: (method, order) with kappa = 10 for the weighted ones.
RUNS = tuple((method, order) for method in ("hierarchical", "weighted") for order in ORDERS)


def all_runs(kappa: float = 10.0) -> dict[tuple[str, str], object]:
    """The four runs: hierarchical and weighted (``kappa``), formation first and centroid first."""
    return {(method, order): run(method, order, kappa) for method, order in RUNS}


def kpi_rows(runs: dict[tuple[str, str], object]) -> list[dict]:
    """One row per run: the paper's centroid error beside ours, and the other KPIs of V-B2."""
    rows = []
    for (method, order), res in runs.items():
        k = res.kpis
        rows.append(
            {
                "method": "prioritized" if method == "hierarchical" else f"weighted, kappa={res.options['kappa']:g}",
                "order": order,
                "centroid error paper [m/s]": PAPER[order]["max_centroid_velocity_error_mps"]
                if method == "hierarchical"
                else "-",
                "centroid error after settling ours [m/s]": k["max_centroid_velocity_error_after_settling_mps"],
                "centroid error whole run ours [m/s]": k["max_centroid_velocity_error_mps"],
                "formation error after settling [m]": k["max_formation_error_after_settling_m"],
                "final formation error [m]": k["final_formation_error_m"],
                "min inter-robot distance [m]": k["min_inter_robot_distance_m"],
                "min obstacle clearance [m]": k["min_obstacle_clearance_m"],
            }
        )
    return rows


def _from_positions(P: np.ndarray, p: Parameters, dt: float) -> dict:
    """Centroid velocity error (T,), formation error (T+1,), pair gaps (T+1, P) of positions (T+1, n_r, 2).

    For omnidirectional robots the plant holds ``u`` over a period and ``f = u``, so the
    velocity over a period is exactly the applied input: the error from positions is the KPI.
    """
    v = np.diff(P.mean(axis=1), axis=0) / dt
    cerr = np.linalg.norm(v - np.asarray(p.centroid_velocity_mps)[None], axis=1)
    ferr = np.column_stack([np.linalg.norm(P[:, i] - P[:, j], axis=1) - d
                            for (i, j), d in formation_distances(p.square_side_m).items()])  # fmt: skip
    i, j = np.triu_indices(P.shape[1], k=1)
    gaps = np.linalg.norm(P[:, i] - P[:, j], axis=-1)
    return {"centroid": cerr, "formation": np.abs(ferr).max(axis=1), "gaps": gaps}


def authors_figure(bench: AuthorsBench):
    """The authors' V-B2 run over hompc's (both formulations), the gap over time and the centroid error."""
    p = Parameters()
    dt = bench.dt(AUTHORS_CASE)
    fig = plt.figure(figsize=(15.0, 7.0))
    grid = fig.add_gridspec(2, 2, height_ratios=[1.0, 1.0])
    for col, who in enumerate(("hompc_paper", "hompc_authors")):
        ax = fig.add_subplot(grid[0, col])
        draw_obstacles(ax, [(p.obstacle_centre, p.obstacle_radius_m)])
        plot_paths_beside_authors(ax, bench, AUTHORS_CASE, who)
    plot_deviation_from_authors(fig.add_subplot(grid[1, 0]), bench, AUTHORS_CASE)
    ax = fig.add_subplot(grid[1, 1])
    for who in ("hompc_paper", "hompc_authors"):
        err = _from_positions(bench.trajectory(AUTHORS_CASE, who)[:, :, :2], p, dt)["centroid"]
        ax.plot(np.arange(err.size) * dt, err, lw=1.8, label=WHO_LABELS[who])
    err = _from_positions(bench.trajectory(AUTHORS_CASE)[:, :, :2], p, dt)["centroid"]
    ax.plot(np.arange(err.size) * dt, err, **AUTHORS_STYLE, label=WHO_LABELS["authors"])
    ax.axhline(PAPER["formation-first"]["max_centroid_velocity_error_mps"], color="0.5", ls=":", lw=1)
    ax.set(xlabel="t [s]", ylabel="centroid velocity error [m/s]", ylim=(0, 1.2))
    ax.set_title("centroid velocity error (dotted: the paper's 0.7 m/s)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def authors_rows(bench: AuthorsBench) -> list[dict]:
    """The authors' V-B2 run and hompc's, from the committed trajectories: the scenario's KPIs and the gaps."""
    p = Parameters()
    dt = bench.dt(AUTHORS_CASE)
    k0 = int(round(p.settling_time_s / dt))
    rows = []
    for who in ("authors", "hompc_paper", "hompc_authors", "hompc_authors_replayed"):
        if f"{who}__{AUTHORS_CASE}" not in bench.trajectories:
            continue
        P = bench.trajectory(AUTHORS_CASE, who)[:, :, :2]
        m = _from_positions(P, p, dt)
        clearance = np.linalg.norm(P - np.asarray(p.obstacle_centre), axis=-1) - p.obstacle_radius_m
        if who == "authors":
            gap = 0.0
        elif who == "hompc_authors_replayed":
            gap = bench.record(AUTHORS_CASE, "authors")["replay"]["max_position_deviation_m"]
        else:
            gap = bench.record(AUTHORS_CASE, who.split("_", 1)[1])["max_position_deviation_m"]
        rows.append(
            {
                "run": WHO_LABELS[who],
                "centroid error after 2 s, peak [m/s]": float(m["centroid"][k0:].max()),
                "at t [s]": round(float((k0 + np.argmax(m["centroid"][k0:])) * dt), 1),
                "formation error after 2 s, max [m]": float(m["formation"][k0:].max()),
                "final formation error [m]": float(m["formation"][-1]),
                "closest pair after the start [m]": float(m["gaps"][1:].min()),
                "obstacle clearance, min [m]": float(clearance.min()),
                "largest gap to the authors [m]": gap,
            }
        )
    return rows


def make(out: Path) -> list[Path]:
    """Figs. 5 and 6, the centroid and formation errors over time (both methods) and the KPI table."""
    runs = all_runs()
    paths = []
    for order, stem in (("formation-first", "fig5_formation_first"), ("centroid-first", "fig6_centroid_first")):
        fig = figure_fleet(runs[("hierarchical", order)])
        paths += save_figure(fig, out / stem)
        plt.close(fig)
    paper = {f"paper, {o}: {PAPER[o]['max_centroid_velocity_error_mps']:g} m/s": PAPER[o][
        "max_centroid_velocity_error_mps"] for o in ORDERS}  # fmt: skip
    for method, stem in (("hierarchical", "formation_centroid_errors"), ("weighted", "formation_centroid_weighted")):
        fig = figure_errors({order: runs[(method, order)] for order in ORDERS}, paper=paper)
        paths += save_figure(fig, out / stem)
        plt.close(fig)
    paths += write_table(kpi_rows(runs), out / "table_formation_centroid")
    bench = authors_bench()
    if bench is not None:
        fig = authors_figure(bench)
        paths += save_figure(fig, out / "formation_centroid_authors")
        plt.close(fig)
        paths += write_table(authors_rows(bench), out / "formation_centroid_authors")
    return paths
