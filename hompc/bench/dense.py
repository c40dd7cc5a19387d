"""``bench dense``: the default backend's two dense solvers, DAQP and quadprog, side by side on the dense
QPs that whole scenario runs hand them.

Each case runs one scenario in a fresh process and keeps every dense QP that
:func:`hompc.backends.quadprog_backend.dense_qp` receives (its DAQP call is watched). Then, in the
same process, each QP is solved again by DAQP (the call ``dense_qp`` makes, with its check of the
answer) and by quadprog (the call the fallback makes, in this process), best of ``repeats``; a QP
DAQP declined is timed for quadprog only. quadprog has no iteration limit: if it cycles on a QP,
the case runs past its budget and is reported as such.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from hompc.bench.machine import _meta
from hompc.bench.runner import sweep

#: Cases of ``bench dense``: (label, scenario, options).
DENSE_CASES: tuple[tuple[str, str, dict], ...] = (
    ("V-A1", "conflicting-goals", {}),
    ("V-B1", "coverage-charging", {}),
    ("V-B2", "formation-centroid", {}),
    ("swap mixed 20", "circle-swap", {"robots": 20, "fleet": "mixed"}),
    ("swap omni 40", "circle-swap", {"robots": 40, "fleet": "omni"}),
)

#: Seconds per case before it is stopped (a quadprog call that cycles never returns).
DENSE_BUDGET_S = 600.0


def _capture(scenario: str, options: dict) -> list[tuple]:
    """Every ``(Q, p, A, upper, meq)`` that the default backend's DAQP call receives in one run."""
    import hompc.scenarios as scenarios
    from hompc.backends import quadprog_backend as qb

    seen: list[tuple] = []
    real = qb._daqp

    def watch(Q, p, A, upper, meq):
        seen.append((Q.copy(), p.copy(), A.copy(), upper.copy(), meq))
        return real(Q, p, A, upper, meq)

    qb._daqp = watch
    try:
        scenarios.run(scenario, **options)
    finally:
        qb._daqp = real
    return seen


def _best(repeats: int, f, *args) -> tuple[float, object]:
    """The shortest time of ``repeats`` calls ``f(*args)``, and the last answer."""
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f(*args)
        best = min(best, time.perf_counter() - t0)
    return best, out


def _by_quadprog(*args):
    """``quadprog.solve_qp(*args)``'s answer, ``None`` when it refuses."""
    import quadprog

    try:
        return quadprog.solve_qp(*args)[0]
    except ValueError:
        return None


def _dense_child(case: dict) -> dict:
    from hompc.backends import quadprog_backend as qb

    repeats = int(case.get("repeats", 3))
    qps = _capture(case["scenario"], case.get("options", {}))
    t_daqp, t_quadprog, answered, gaps = [], [], [], []
    refused = 0
    for Q, p, A, upper, meq in qps:
        td, (x, _note) = _best(repeats, qb._daqp, Q, p, A, upper, meq)
        tq, xq = _best(repeats, _by_quadprog, *qb.quadprog_arguments(Q, p, A, upper, meq))
        t_daqp.append(td)
        t_quadprog.append(tq)
        answered.append(x is not None)
        refused += xq is None
        if x is not None and xq is not None:
            gaps.append(float(np.max(np.abs(x - xq)) / max(1.0, float(np.max(np.abs(xq))))))
    ok = np.array(answered, dtype=bool)
    td, tq = np.array(t_daqp)[ok], np.array(t_quadprog)[ok]  # the QPs DAQP answered
    n = np.array([qp[0].shape[0] for qp in qps])
    gap = np.array(gaps) if gaps else np.zeros(1)
    return {
        "case": case["label"],
        "scenario": case["scenario"],
        "options": case.get("options", {}),
        "qps": len(qps),
        "n_median": float(np.median(n)) if n.size else 0.0,
        "n_max": int(n.max()) if n.size else 0,
        "rows_max": max((int(qp[2].shape[0]) for qp in qps), default=0),
        "daqp_declined": int(np.count_nonzero(~ok)),
        "quadprog_refused": int(refused),
        "daqp_ms": 1e3 * float(td.sum()),
        "quadprog_ms": 1e3 * float(tq.sum()),
        "daqp_median_us": 1e6 * float(np.median(td)) if td.size else None,
        "quadprog_median_us": 1e6 * float(np.median(tq)) if tq.size else None,
        "ratio": float(td.sum() / tq.sum()) if tq.size and tq.sum() > 0 else None,
        "gap_p99": float(np.quantile(gap, 0.99)),
        "gap_max": float(gap.max()),
        "repeats": repeats,
        **_meta(),
    }


def bench_dense(
    cases: Sequence[str] | None = None, *, repeats: int = 3, workers: int | None = 1, budget_s: float = DENSE_BUDGET_S
) -> list[dict]:
    """DAQP against quadprog on each case's dense QPs (:data:`DENSE_CASES`, or those labelled ``cases``).

    Returns one record per case; a case that ran past ``budget_s`` or failed has ``status`` and ``error``.
    """
    chosen = [c for c in DENSE_CASES if cases is None or c[0] in cases]
    unknown = sorted(set(cases or ()) - {c[0] for c in DENSE_CASES})
    if unknown:
        raise ValueError(f"unknown bench dense case(s) {unknown}; choose from {[c[0] for c in DENSE_CASES]}")
    specs = [
        {"kind": "dense", "label": label, "scenario": name, "options": options, "repeats": repeats}
        for label, name, options in chosen
    ]
    records = []
    for out in sweep(specs, workers=workers, budget_s=budget_s):
        if out["status"] != "ok":
            records.append({"case": out["case"]["label"], "status": out["status"], "error": out["stderr"][-500:]})
        else:
            records.extend(out["records"])
    return records


def format_dense(records: Sequence[dict]) -> str:
    """The comparison as a table: QPs, sizes, time of each solver, their ratio and agreement."""
    from tabulate import tabulate

    rows = []
    for r in records:
        if "qps" not in r:
            rows.append([r["case"], r.get("status", ""), "", "", "", "", "", "", ""])
            continue
        rows.append(
            [
                r["case"],
                r["qps"],
                f"{r['n_median']:.0f} / {r['n_max']}",
                r["daqp_declined"],
                f"{r['daqp_ms']:.1f}",
                f"{r['quadprog_ms']:.1f}",
                f"{r['ratio']:.2f}" if r["ratio"] is not None else "",
                f"{r['gap_p99']:.1e}",
                f"{r['gap_max']:.1e}",
            ]
        )
    head = ["case", "QPs", "n med / max", "DAQP declined", "DAQP ms", "quadprog ms", "ratio", "gap p99", "gap max"]
    note = (
        "time: sum over the QPs DAQP answered of the best of repeats (DAQP with its check of the answer, "
        "quadprog on the same QPs); gap: largest difference of the two answers relative to max(1, |x|)"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note
