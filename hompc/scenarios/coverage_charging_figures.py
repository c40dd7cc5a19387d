"""Figures and tables of Section V-B1 (``coverage-charging``) for ``python -m hompc figures``.

Writes, as PNG and SVG:

* ``coverage_charging_fig3``: six unicycles, snapshots at 10 s and 25 s and the charge (Fig. 3);
* ``coverage_charging_fig4``: four unicycles and two omnidirectional robots (Fig. 4);
* ``coverage_charging_cost``: coverage cost (22) over time, hierarchical against weighted, both fleets;
* ``coverage_charging_switch_6u`` and ``coverage_charging_switch_4u2o``: battery-triggered switch against
  the fixed 15 s switch;

and the tables ``coverage_charging_claims`` (the paper's claims beside our
numbers) and ``coverage_charging_kpis`` (every fleet, method and switch), as CSV
and Markdown. Timings are left out so that a second run writes identical files.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.pyplot as plt

from hompc.figures import figure_maker, write_table
from hompc.plots_coverage import plot_coverage_cost, snapshot_figure, switch_figure
from hompc.plots_hqp import save_figure
from hompc.scenarios.coverage_charging import FLEETS, PAPER, run

__all__ = ["all_runs", "claims_rows", "kpi_rows", "coverage_charging_figures"]

METHODS = ("hierarchical", "weighted")
SWITCHES = ("battery", "fixed")
FLEET_TITLES = {"6u": "six unicycles (Fig. 3)", "4u2o": "four unicycles + two omnidirectional (Fig. 4)"}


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


@figure_maker("coverage-charging")
def coverage_charging_figures(out: Path) -> list[Path]:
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
    return paths
