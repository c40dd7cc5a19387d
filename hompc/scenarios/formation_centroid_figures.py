"""V-B2 outputs: Figs. 5 and 6, the error curves, the weighted contrast and the KPI table (paper beside ours)."""

from __future__ import annotations

from pathlib import Path

from hompc.figures import figure_maker, write_table
from hompc.scenarios.formation_centroid import ORDERS, PAPER, run

__all__ = ["RUNS", "all_runs", "kpi_rows", "make"]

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


@figure_maker("formation-centroid")
def make(out: Path) -> list[Path]:
    """Figs. 5 and 6, the centroid and formation errors over time (both methods) and the KPI table."""
    import matplotlib.pyplot as plt

    from hompc.plots_formation import figure_errors, figure_fleet
    from hompc.plots_hqp import save_figure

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
    return paths
