"""Figs. 3 and 4 (Section V-B1, ``coverage-charging``): coverage with battery charging.

Writes, as PNG and SVG:

* ``coverage_charging_fig3``: six unicycles, snapshots at 10 s and 25 s and the charge (Fig. 3);
* ``coverage_charging_fig4``: four unicycles and two omnidirectional robots (Fig. 4);
* ``coverage_charging_cost``: coverage cost (22) over time, hierarchical against weighted, both fleets;
* ``coverage_charging_switch_6u`` and ``coverage_charging_switch_4u2o``: battery-triggered switch against
  the fixed 15 s switch;

and the tables ``coverage_charging_claims`` (the paper's claims beside our
numbers) and ``coverage_charging_kpis`` (every fleet, method and switch), as CSV
and Markdown. Timings are left out so that a second run writes identical files.
With the committed ``bench authors`` records also ``coverage_charging_authors``
(the authors' run over ours, six unicycles, fixed switch, their starts) and the
table ``coverage_charging_authors``.

The plotting functions read a :class:`~hompc.scenarios.base.ScenarioResult` of
the scenario (its ``sim``, ``extras`` and ``kpis``). Axes-level functions draw
on a given ``Axes`` and return it; figure-level functions return a ``Figure``.
None calls ``plt.show()``.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon, Rectangle

from hompc.figures.animation import animate_fleet
from hompc.figures.common import (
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
from hompc.scenarios.coverage_charging import FLEETS, PAPER, Parameters, run, stations
from hompc.voronoi import coverage_cost, voronoi_centroids

__all__ = [
    "plot_snapshot",
    "plot_charge",
    "plot_coverage_cost",
    "plot_station_distance",
    "snapshot_figure",
    "switch_figure",
    "coverage_animation",
    "all_runs",
    "claims_rows",
    "kpi_rows",
    "AUTHORS_CASE",
    "authors_figure",
    "authors_rows",
    "make",
]

#: The V-B1 case of ``bench authors``: six unicycles, the fixed 15 s switch, the authors' starts.
AUTHORS_CASE = "b1-6u-fixed"

METHODS = ("hierarchical", "weighted")
SWITCHES = ("battery", "fixed")
FLEET_TITLES = {"6u": "six unicycles (Fig. 3)", "4u2o": "four unicycles + two omnidirectional (Fig. 4)"}


def _step(result, t: float) -> int:
    return int(np.clip(round(t / result.sim.dt), 0, result.sim.n_steps))


def _draw_area(ax, result) -> None:
    x0, x1, y0, y1 = result.extras["area"]
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.3", lw=1.2))


def _draw_stations(ax, result) -> None:
    st = np.asarray(result.extras["stations"])
    colors = robot_colors(st.shape[0])
    charging = set(result.extras["charging_robots"])
    for j, s in enumerate(st):
        mine = j in charging
        ax.plot(*s, "s", ms=9 if mine else 6, mfc=colors[j] if mine else "none", mec=colors[j], mew=1.5, zorder=4)
    ax.plot([], [], "s", mfc="0.5", mec="0.5", label="station (low battery)")
    ax.plot([], [], "s", mfc="none", mec="0.5", label="station")


def _cells_at(result, k: int):
    P = result.sim.positions[k]
    centroids, cells, _ = voronoi_centroids(P, result.extras["area"])
    return P, centroids, cells


def _heading_arrows(ax, result, k: int, length: float = 1.8) -> None:
    colors = robot_colors(len(result.sim.states))
    for i, names in enumerate(result.sim.state_names):
        if "theta" not in names:
            continue
        p = result.sim.positions[k, i]
        th = result.sim.states[i][k, names.index("theta")]
        tip = p + length * np.array([np.cos(th), np.sin(th)])
        ax.annotate("", tip, p, arrowprops={"arrowstyle": "-|>", "color": colors[i], "lw": 1.2}, zorder=6)


def plot_snapshot(result, t: float, ax=None, *, battery: bool = True, legend: bool = True):
    """The fleet at time ``t`` as in Figs. 3 and 4.

    Draws the Voronoi cells of the positions at ``t`` (shaded per robot) with
    their centroids (crosses), the trajectories from 0 s to ``t``, the robots
    (unicycles as dots with a heading arrow, omnidirectional robots as diamonds),
    every charging station (filled: the robots with low batteries) and, with
    ``battery``, each robot's charge in percent beside it.
    """
    ax = axes_or_new(ax)
    k = _step(result, t)
    sim = result.sim
    P, centroids, cells = _cells_at(result, k)
    colors = robot_colors(P.shape[0])
    for i, cell in enumerate(cells):
        if len(cell) >= 3:
            ax.add_patch(Polygon(cell, closed=True, fc=colors[i], alpha=0.15, ec="0.35", lw=0.8))
    _draw_area(ax, result)
    _draw_stations(ax, result)
    path = sim.positions[: k + 1]
    for i in range(P.shape[0]):
        ax.plot(path[:, i, 0], path[:, i, 1], color=colors[i], lw=1.3)
        ax.plot(*path[0, i], "o", mfc="none", mec=colors[i], ms=5)
        marker = "o" if "theta" in sim.state_names[i] else "D"
        ax.plot(*P[i], marker, color=colors[i], mec="k", mew=0.7, ms=7, zorder=5)
    _heading_arrows(ax, result, k)
    ax.plot(centroids[:, 0], centroids[:, 1], "x", color="k", ms=6, mew=1.2, label="cell centroid")
    ax.plot([], [], "o", color="0.5", mec="k", label="unicycle")
    if any("theta" not in n for n in sim.state_names):
        ax.plot([], [], "D", color="0.5", mec="k", label="omnidirectional")
    if battery and "battery" in sim.signals:
        q = sim.signals["battery"][k]
        for i in range(P.shape[0]):
            if np.isfinite(q[i]):
                ax.annotate(f"{i}: {100 * q[i]:.0f}%", P[i], xytext=(6, 6), textcoords="offset points",
                            fontsize=7.5, color="k", zorder=7)  # fmt: skip
    x0, x1, y0, y1 = result.extras["area"]
    pad = 1.0
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"t = {sim.times[k]:.0f} s")
    if legend:
        ax.legend(fontsize="x-small", loc="center", framealpha=0.85)
    return ax


def plot_charge(result, ax=None, *, robots=None, style: str = "-", label: str = ""):
    """Battery charge over time with the threshold and the priority-switch times (dotted)."""
    ax = axes_or_new(ax)
    sim = result.sim
    q = sim.signals["battery"]
    robots = range(q.shape[1]) if robots is None else robots
    colors = robot_colors(q.shape[1])
    for i in robots:
        ax.plot(sim.times, q[:, i], style, color=colors[i], lw=1.4, label=f"robot {i}{label}")
    ax.axhline(result.extras["threshold"], color="r", ls="--", lw=1)
    for r, ts in result.kpis["switch_times_s"].items():
        if np.isfinite(ts):
            ax.axvline(ts, color=colors[int(r)], ls=":" if style == "-" else "-.", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("charge")
    ax.set_ylim(0, 1.05)
    return ax


def plot_coverage_cost(results: dict, ax=None):
    """Coverage cost of eq. (22) over time for several runs (``{label: result}``), switch times dotted."""
    ax = axes_or_new(ax)
    for n, (label, res) in enumerate(results.items()):
        line = ax.plot(res.sim.times, res.extras["coverage_cost"] / 1e3, lw=1.5, label=label,
                       ls=("-", "--", "-.", ":")[n % 4])[0]  # fmt: skip
        for ts in sorted(set(res.kpis["switch_times_s"].values())):
            if np.isfinite(ts):
                ax.axvline(ts, color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("coverage cost (22) [$10^3$ m$^4$]")
    ax.legend(fontsize="small")
    return ax


def plot_station_distance(results: dict, ax=None):
    """Distance of each low-battery robot to its station over time (``{label: result}``)."""
    ax = axes_or_new(ax)
    for n, (label, res) in enumerate(results.items()):
        st = np.asarray(res.extras["stations"])
        colors = robot_colors(st.shape[0])
        for r in res.extras["charging_robots"]:
            d = np.linalg.norm(res.sim.positions[:, r] - st[r], axis=1)
            ax.plot(res.sim.times, d, color=colors[r], ls=("-", "--", "-.", ":")[n % 4], lw=1.4,
                    label=f"robot {r}, {label}")  # fmt: skip
    ax.axhline(results[next(iter(results))].parameters.station_radius_m, color="k", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to station [m]")
    ax.legend(fontsize="x-small")
    return ax


def snapshot_figure(result, times=(10.0, 25.0), title: str | None = None):
    """Fig. 3 / Fig. 4 reproduced: snapshots at ``times`` and the battery charge over time (``title`` on top)."""
    fig, axes = plt.subplots(1, len(times) + 1, figsize=(5.2 * len(times) + 4.6, 5.0),
                             gridspec_kw={"width_ratios": [1.0] * len(times) + [0.85]})  # fmt: skip
    for a, (ax, t) in enumerate(zip(axes, times)):
        plot_snapshot(result, t, ax, legend=False)
        ax.set_title(f"({chr(ord('a') + a)}) t = {t:g} s")
    handles, labels = axes[0].get_legend_handles_labels()
    ax = axes[-1]
    plot_charge(result, ax)
    ax.set_title("battery charge (dashed: threshold)")
    ax.legend(fontsize="x-small", loc="lower left", ncol=2)
    ax.set_box_aspect(1.0)
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def switch_figure(battery_result, fixed_result):
    """Battery-triggered switch against the fixed 15 s switch: charge and distance to the station."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.0))
    robots = battery_result.extras["charging_robots"]
    plot_charge(battery_result, ax1, robots=robots, label=" (battery switch)")
    plot_charge(fixed_result, ax1, robots=robots, style="--", label=" (fixed 15 s)")
    ax1.legend(fontsize="x-small")
    ax1.set_title("charge of the low-battery robots")
    plot_station_distance({"battery switch": battery_result, "fixed 15 s": fixed_result}, ax2)
    ax2.set_title("distance to the station")
    fig.tight_layout()
    return fig


def coverage_animation(result, *, every: int = 5, dpi: int = 66, figsize=(5.0, 5.0)):
    """The fleet moving with its Voronoi cells, stations and charges; the title says who charges first."""
    sim = result.sim
    colors = robot_colors(len(sim.states))
    charging_names = {f"charge {r}": r for r in range(len(sim.states))}

    def background(ax):
        _draw_area(ax, result)
        _draw_stations(ax, result)

    def overlay(ax, k):
        P, centroids, cells = _cells_at(result, k)
        artists = [ax.add_patch(Polygon(c, closed=True, fc=colors[i], alpha=0.15, ec="0.35", lw=0.8))
                   for i, c in enumerate(cells) if len(c) >= 3]  # fmt: skip
        artists += ax.plot(centroids[:, 0], centroids[:, 1], "kx", ms=5)
        q = sim.signals.get("battery")
        if q is not None:
            for i in range(P.shape[0]):
                artists.append(ax.annotate(f"{100 * q[k, i]:.0f}%", P[i], xytext=(5, 5), textcoords="offset points",
                                           fontsize=7))  # fmt: skip
        return artists

    def title(t):
        k = min(int(round(t / sim.dt)), sim.n_steps - 1)
        names = sim.level_names[k]
        top = []
        for name in names:
            if name == "coverage":
                break
            top += [charging_names[n] for n in name.split("+") if n in charging_names]
        first = f"charging first: {', '.join(map(str, top))}" if top else "coverage first"
        return f"t = {t:.1f} s, {first}"

    x0, x1, y0, y1 = result.extras["area"]
    return animate_fleet(sim, every=every, background=background, overlay=overlay, title=title,
                         extent=(x0 - 1, x1 + 1, y0 - 1, y1 + 1), trail=None, figsize=figsize, dpi=dpi)  # fmt: skip


def all_runs(kappa: float = 10.0) -> dict[tuple[str, str, str], object]:
    """Every (fleet, method, switch) run of V-B1 with the default parameters."""
    return {
        (fleet, method, switch): run(method, kappa, fleet, switch)
        for fleet, method, switch in itertools.product(FLEETS, METHODS, SWITCHES)
    }


def _pair(d: dict) -> str:
    return " / ".join(f"{v:.3g}" for v in d.values())


def claims_rows(runs) -> list[dict]:
    """The paper's (qualitative) claims of V-B1 beside the reproduced numbers (hierarchical, battery switch)."""
    rows = []
    for fleet in FLEETS:
        k = runs[(fleet, "hierarchical", "battery")].kpis
        robots = ", ".join(k["station_distance_m"])
        rows += [
            {
                "fleet": fleet,
                "claim": "charging requested from 15 s onwards",
                "paper": f"{PAPER['switch_time_s']:g} s",
                "reproduced": f"battery low at {_pair(k['switch_times_s'])} s (robots {robots})",
            },
            {
                "fleet": fleet,
                "claim": "good coverage at 10 s, batteries above the threshold",
                "paper": "yes (Fig. a)",
                "reproduced": f"cost (22) {k['coverage_cost_10s']:.4g} m^4; charge "
                + " / ".join(f"{q:.2f}" for q in runs[(fleet, "hierarchical", "battery")].sim.signals["battery"][100]),
            },
            {
                "fleet": fleet,
                "claim": "low-battery robots at their stations at 25 s",
                "paper": "reached (Fig. b)",
                "reproduced": f"{_pair(k['station_distance_m'])} m away; docked at {_pair(k['time_to_station_s'])} s",
            },
            {
                "fleet": fleet,
                "claim": "coverage still guaranteed by the other four robots",
                "paper": "yes (Fig. b)",
                "reproduced": f"others within {k['max_centroid_distance_others_m']:.2f} m of their cell centroids",
            },
        ]
    return rows


def kpi_rows(runs) -> list[dict]:
    """One row of KPIs per (fleet, method, switch)."""
    rows = []
    for (fleet, method, switch), res in runs.items():
        k = res.kpis
        rows.append(
            {
                "fleet": fleet,
                "method": method if method == "hierarchical" else f"weighted (kappa {res.options['kappa']:g})",
                "switch": switch,
                "switch time [s]": _pair(k["switch_times_s"]),
                "battery low [s]": _pair(k["battery_low_s"]),
                "docked at [s]": _pair(k["time_to_station_s"]),
                "station distance at 25 s [m]": _pair(k["station_distance_m"]),
                "others to centroid at 25 s [m]": k["max_centroid_distance_others_m"],
                "coverage cost 10 s [m^4]": k["coverage_cost_10s"],
                "coverage cost 25 s [m^4]": k["coverage_cost"],
                "min distance [m]": k["min_inter_robot_distance_m"],
            }
        )
    return rows


def authors_figure(bench: AuthorsBench):
    """The authors' V-B1 run over hompc's (both formulations), and the position gap over time."""
    p = Parameters()
    fig, axes = plt.subplots(1, 3, figsize=(15.0, 5.0), gridspec_kw={"width_ratios": [1, 1, 1.2]})
    st = stations(6, p.station_offset_m)
    for ax, who in zip(axes[:2], ("hompc_paper", "hompc_authors")):
        x0, x1, y0, y1 = p.area
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.3", lw=1.2))
        ax.plot(st[list(p.charging_robots), 0], st[list(p.charging_robots), 1], "P", color="k", ms=10)
        plot_paths_beside_authors(ax, bench, AUTHORS_CASE, who)
        ax.set_xlim(x0 - 1, x1 + 1)
        ax.set_ylim(y0 - 1, y1 + 1)
    plot_deviation_from_authors(axes[2], bench, AUTHORS_CASE)
    axes[2].axvline(p.fixed_switch_s, color="0.5", ls=":", lw=1)
    axes[2].set_title("gap to the authors' run (dotted: the 15 s switch)", fontsize=9)
    fig.tight_layout()
    return fig


def authors_rows(bench: AuthorsBench) -> list[dict]:
    """The authors' V-B1 run and hompc's, from the committed trajectories: cost, stations, gaps, frozen robots."""
    p = Parameters()
    st = stations(6, p.station_offset_m)
    dt = bench.dt(AUTHORS_CASE)
    k10, k15 = int(round(10.0 / dt)), int(round(p.fixed_switch_s / dt))
    ends = {int(k): v for k, v in bench.record(AUTHORS_CASE, "authors")["authors_cascade_ends"].items()}
    rows = []
    for who in ("authors", "hompc_paper", "hompc_authors", "hompc_authors_replayed"):
        if f"{who}__{AUTHORS_CASE}" not in bench.trajectories:
            continue
        P = bench.trajectory(AUTHORS_CASE, who)[:, :, :2]
        speed = np.linalg.norm(np.diff(P, axis=0), axis=2) / dt  # (T, n_r)
        others = [i for i in range(P.shape[1]) if i not in p.charging_robots]
        still = speed[:, others].max(axis=1) < 0.02
        still_after_switch = np.flatnonzero(still[k15:]) + k15
        rec = None if who == "authors" else bench.record(AUTHORS_CASE, "authors" if "authors" in who else "paper")
        row = {
            "run": WHO_LABELS[who],
            "coverage cost at 10 s [m^4]": coverage_cost(P[k10], p.area),
            "coverage cost at 25 s [m^4]": coverage_cost(P[-1], p.area),
            "robot 0 to station at 25 s [m]": float(np.linalg.norm(P[-1, 0] - st[0])),
            "robot 1 to station at 25 s [m]": float(np.linalg.norm(P[-1, 1] - st[1])),
            "steps after 15 s with robots 2-5 below 2 cm/s": int(still_after_switch.size),
        }
        if who == "authors":
            row["largest gap to the authors [m]"] = 0.0
            row["their cascade ended at coverage, steps"] = sum(1 for k, v in ends.items() if k >= k15 and v == 4)
        elif who == "hompc_authors_replayed":
            row["largest gap to the authors [m]"] = rec["replay"]["max_position_deviation_m"]
        else:
            row["largest gap to the authors [m]"] = rec["max_position_deviation_m"]
        rows.append(row)
    return rows


def make(out: Path) -> list[Path]:
    """Section V-B1: Figs. 3 and 4, coverage cost, battery against fixed switch, claims and KPI tables."""
    out = Path(out)
    runs = all_runs()
    paths: list[Path] = []
    for fleet, stem in (("6u", "coverage_charging_fig3"), ("4u2o", "coverage_charging_fig4")):
        fig = snapshot_figure(runs[(fleet, "hierarchical", "battery")], title=FLEET_TITLES[fleet])
        paths += save_figure(fig, out / stem)
        plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0), sharey=True)
    for ax, fleet in zip(axes, FLEETS):
        plot_coverage_cost({m: runs[(fleet, m, "battery")] for m in METHODS}, ax)
        ax.set_title(FLEET_TITLES[fleet])
    fig.tight_layout()
    paths += save_figure(fig, out / "coverage_charging_cost")
    plt.close(fig)
    for fleet in FLEETS:
        fig = switch_figure(runs[(fleet, "hierarchical", "battery")], runs[(fleet, "hierarchical", "fixed")])
        fig.suptitle(FLEET_TITLES[fleet], y=1.02)
        paths += save_figure(fig, out / f"coverage_charging_switch_{fleet}")
        plt.close(fig)
    paths += write_table(claims_rows(runs), out / "coverage_charging_claims")
    paths += write_table(kpi_rows(runs), out / "coverage_charging_kpis")
    bench = authors_bench()
    if bench is not None:
        fig = authors_figure(bench)
        paths += save_figure(fig, out / "coverage_charging_authors")
        plt.close(fig)
        paths += write_table(authors_rows(bench), out / "coverage_charging_authors")
    return paths
