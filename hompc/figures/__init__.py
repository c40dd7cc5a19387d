"""The paper's figures and tables: where each is drawn, and :func:`make_all`, which writes them.

=========================  ===================================================  ======================
module                     draws                                                ``make_all`` group
=========================  ===================================================  ======================
``hqp``                    chapter 1: the planar hierarchy, weighted answers    ``hqp``
``mpc``                    chapter 2: paths, layout, task rows, shooting, ...   (notebook only)
``conflicting_goals``      Fig. 1, Table I, the kappa sweep (V-A1)              ``conflicting-goals``
``multiple_tasks``         Fig. 2, the final states (V-A2)                      ``multiple-tasks``
``coverage_charging``      Figs. 3 and 4, coverage cost, KPI tables (V-B1)      ``coverage-charging``
``formation_centroid``     Figs. 5 and 6, error curves, KPI table (V-B2)        ``formation-centroid``
``computation_time``       Table II, Fig. 7, solvers, profile (Section VI)      (notebook only)
``coupled``                chapter 8, beyond the paper: the circle swap's       ``coupled``
                           scaling, collision rows, hierarchical vs weighted,
                           its animation
``animation``              animations of runs for the book                      (notebook only)
``common``                 axes, colours, deterministic PNG/SVG, CSV/Markdown   -
=========================  ===================================================  ======================

The module of a group holds its plotting functions and ``make(out)``, which
writes the group's files. Table II and Fig. 7 are measurements
(``python -m hompc bench``): chapter 7 draws them from the committed records
``bench/*.json``, and ``make_all`` leaves them out. The ``coupled`` group draws the
committed swap records (``bench/rtf_swap.json``) and runs a small swap live; it measures nothing. Figure modules read
:mod:`hompc.scenarios` and :mod:`hompc.sim`; apart from the command line
(``python -m hompc figures``), no module outside this package imports it.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["make_all"]


def _makers() -> dict:
    """Group name -> ``make(out)``, in the order ``make_all`` runs them."""
    from hompc.figures import conflicting_goals, coupled, coverage_charging, formation_centroid, hqp, multiple_tasks

    return {
        "hqp": hqp.make,
        "conflicting-goals": conflicting_goals.make,
        "multiple-tasks": multiple_tasks.make,
        "coverage-charging": coverage_charging.make,
        "formation-centroid": formation_centroid.make,
        "coupled": coupled.make,
    }


def make_all(out: str | Path, only: list[str] | None = None) -> list[Path]:
    """Regenerate every figure and table into ``out`` (or only the groups named); return the files."""
    import matplotlib

    matplotlib.use("Agg")
    makers = _makers()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for name, make in makers.items():
        if only and name not in only:
            continue
        paths += make(out)
    return paths
