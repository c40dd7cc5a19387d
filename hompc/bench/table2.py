"""``bench table2``: whole closed-loop runs of the four Table II scenarios, hierarchical and weighted,
with the paper's values and the issue's targets. The authors' implementation is measured beside
hompc, in the same session, by ``bench authors`` (:mod:`hompc.bench.authors`)."""

from __future__ import annotations

import time

import numpy as np

from hompc.bench.machine import _meta, _now, _own_peak_rss_mb, machine_info, package_versions
from hompc.bench.runner import sweep

#: Table II rows: (scenario, options besides ``method``), in the paper's order.
TABLE2_CASES: tuple[tuple[str, dict], ...] = (
    ("conflicting-goals", {}),
    ("multiple-tasks", {}),
    ("coverage-charging", {"fleet": "6u"}),
    ("formation-centroid", {"order": "formation-first"}),
)
TABLE2_LABELS = {
    "conflicting-goals": "V-A1 go-to-goal",
    "multiple-tasks": "V-A2 multiple prioritized",
    "coverage-charging": "V-B1 coverage (6u)",
    "formation-centroid": "V-B2 collision+formation+centroid",
}

#: Table II of the paper (i7-12700H, n_c = 4, whole run) [s].
PAPER_TABLE2 = {
    "conflicting-goals": {"setup_s": 0.106, "hierarchical_solve_s": 0.121, "weighted_solve_s": 0.031},
    "multiple-tasks": {"setup_s": 0.102, "hierarchical_solve_s": 0.174, "weighted_solve_s": 0.056},
    "coverage-charging": {"setup_s": 1.6, "hierarchical_solve_s": 4.19, "weighted_solve_s": 2.72},
    "formation-centroid": {"setup_s": 0.45, "hierarchical_solve_s": 0.74, "weighted_solve_s": 1.05},
}
#: Issue 5 targets: whole closed-loop run, setup plus solve, quadprog, one core [s].
TARGET_TABLE2_RUN_S = {
    "conflicting-goals": 0.15,
    "multiple-tasks": 0.25,
    "coverage-charging": 1.2,
    "formation-centroid": 1.2,
}
#: Issue 5 target: median V-B2 step (5 omni robots, n_c = 4) [ms].
TARGET_VB2_STEP_MS = 1.0


def _table2_child(case: dict) -> dict:
    from hompc import scenarios
    from hompc.scenarios.base import jsonable

    t0 = time.perf_counter()
    res = scenarios.run(case["scenario"], method=case["method"], **case.get("options", {}))
    wall = time.perf_counter() - t0
    timing = res.timing
    step = np.asarray(res.sim.step_time)  # measured state to applied input, the whole step
    return {
        "scenario": case["scenario"],
        "method": case["method"],
        "options": jsonable(res.options),
        "setup_s": timing["setup_s"],
        "solve_s": timing["solve_s"],
        "total_s": timing["setup_s"] + timing["solve_s"],
        "wall_s": wall,
        "steps": timing["steps"],
        "step_median_ms": 1e3 * float(np.median(step)),
        "setup_median_ms": timing["setup_median_ms"],
        "solve_median_ms": timing["solve_median_ms"],
        "kpis": jsonable(res.kpis),
        "repeat": case.get("repeat", 0),
        "peak_rss_mb": _own_peak_rss_mb(),
        **_meta(),
    }


def _median(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def bench_table2(
    *, repeats: int = 3, workers: int | None = None, scheduler: str | None = None, cases=TABLE2_CASES
) -> list[dict]:
    """Table II: whole runs of each scenario, both methods, ``repeats`` times; one record per (scenario, method).

    Each record has the medians over the repeats (``setup_s``, ``solve_s``,
    ``total_s``, ``wall_s``, ``step_median_ms``), the per-repeat values
    (``runs``), ``steps``, the paper's values, the issue's target, and the
    hierarchical / weighted ratios of the same run (``ratio_solve``,
    ``ratio_total``, on both records of a scenario).
    """
    specs = [
        {"kind": "table2", "scenario": name, "method": method, "options": dict(opts), "repeat": r}
        for name, opts in cases
        for method in ("hierarchical", "weighted")
        for r in range(repeats)
    ]
    outs = sweep(specs, workers=workers, scheduler=scheduler)
    records = []
    for name, opts in cases:
        by_method = {}
        for method in ("hierarchical", "weighted"):
            runs = [o for o in outs if o["case"]["scenario"] == name and o["case"]["method"] == method]
            done = [o["records"][0] for o in runs if o["status"] == "ok"]
            paper = PAPER_TABLE2.get(name, {})
            rec = {
                "scenario": name,
                "label": TABLE2_LABELS.get(name, name),
                "method": method,
                "options": done[0]["options"] if done else {"method": method, **opts},
                "status": "ok" if len(done) == len(runs) else f"{len(runs) - len(done)} of {len(runs)} runs failed",
                "errors": [o["stderr"] for o in runs if o["status"] != "ok"],
                "repeats": len(done),
                "steps": done[0]["steps"] if done else None,
                "setup_s": _median(d["setup_s"] for d in done),
                "solve_s": _median(d["solve_s"] for d in done),
                "total_s": _median(d["total_s"] for d in done),
                "wall_s": _median(d["wall_s"] for d in done),
                "step_median_ms": _median(d["step_median_ms"] for d in done),
                "setup_median_ms": _median(d["setup_median_ms"] for d in done),
                "solve_median_ms": _median(d["solve_median_ms"] for d in done),
                "runs": [
                    {k: d[k] for k in ("setup_s", "solve_s", "total_s", "wall_s", "step_median_ms")} for d in done
                ],
                "kpis": done[0]["kpis"] if done else {},
                "paper_setup_s": paper.get("setup_s"),
                "paper_solve_s": paper.get(f"{method}_solve_s"),
                "target_run_s": TARGET_TABLE2_RUN_S.get(name) if method == "hierarchical" else None,
                "peak_rss_mb": max((d["peak_rss_mb"] for d in done), default=None),
                "machine": done[0]["machine"] if done else machine_info(),
                "versions": done[0]["versions"] if done else package_versions(),
                "measured_at": done[0]["measured_at"] if done else _now(),
            }
            by_method[method] = rec
            records.append(rec)
        h, w = by_method["hierarchical"], by_method["weighted"]
        for key, field in (("ratio_solve", "solve_s"), ("ratio_total", "total_s")):
            ratio = h[field] / w[field] if h[field] and w[field] else None
            h[key] = w[key] = ratio
        p = PAPER_TABLE2.get(name)
        paper_ratio = p["hierarchical_solve_s"] / p["weighted_solve_s"] if p else None
        h["paper_ratio_solve"] = w["paper_ratio_solve"] = paper_ratio
    return records
