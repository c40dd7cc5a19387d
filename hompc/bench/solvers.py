"""``bench solvers``: every QP backend, and DAQP's native hierarchical mode, on the same problem sets;
time per hierarchy and per-level agreement with the cvxpy backend."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from hompc.bench.machine import _meta
from hompc.bench.problems import MPC_SETS, problem_set
from hompc.bench.runner import _emit, sweep

#: Backends compared by ``bench solvers`` (cvxpy is the reference).
SOLVER_BACKENDS = ("quadprog", "daqp", "proxsuite", "piqp", "osqp", "clarabel", "cvxpy")
DAQP_HIERARCHICAL = "daqp-hierarchical"


def _no_shortcuts() -> dict:
    """``fast_paths=False`` where :func:`hompc.solve_hierarchical` has closed-form shortcuts: every level
    then goes to the backend being measured."""
    import inspect

    from hompc import solve_hierarchical

    return {"fast_paths": False} if "fast_paths" in inspect.signature(solve_hierarchical).parameters else {}


def _solve_with(backend: str, levels):
    from hompc import solve_hierarchical
    from hompc.backends.daqp_backend import solve_hierarchy_daqp

    if backend == DAQP_HIERARCHICAL:
        return solve_hierarchy_daqp(levels)
    return solve_hierarchical(levels, backend=backend, **_no_shortcuts())


def _weighted_gap(a, b) -> float:
    """Largest per-task residual difference of two weighted solutions, relative to their scale."""
    scale = 1.0 + float(np.linalg.norm(b.x)) + max(max(t.eq_residual, t.ineq_violation) for t in b.tasks)
    return max(
        max(abs(x.eq_residual - y.eq_residual), abs(x.ineq_violation - y.ineq_violation)) / scale
        for x, y in zip(a.tasks, b.tasks)
    )


def _solvers_child(case: dict) -> list[dict]:
    import warnings

    from hompc import solve_weighted
    from hompc.backends import get_backend
    from hompc.check import level_disagreement

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    name = case["problem_set"]
    repeats = int(case.get("repeats", 3))
    problems = problem_set(name, int(case.get("cases", 100)), int(case.get("seed", 0)))
    backends = list(case.get("backends", SOLVER_BACKENDS))
    with_h = case.get("daqp_hierarchical", True)
    names = backends + ([DAQP_HIERARCHICAL] if with_h else [])
    refs = []
    for levels, _ in problems:
        try:
            refs.append(_solve_with("cvxpy", levels))
        except Exception:  # the reference itself failed: the problem is not compared
            refs.append(None)
    ref_w = []
    for levels, weights in problems:
        if weights is None:
            ref_w.append(None)
            continue
        try:
            ref_w.append(solve_weighted(levels, weights, backend="cvxpy"))
        except Exception:
            ref_w.append(None)
    meta = _meta()
    records = []
    for be in names:
        times, gaps, fails, w_times, w_gaps, w_fails = [], [], [], [], [], []
        for (levels, weights), ref, xw in zip(problems, refs, ref_w):
            best = math.inf
            sol = None
            try:
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    sol = _solve_with(be, levels)
                    best = min(best, time.perf_counter() - t0)
            except Exception as exc:
                fails.append(str(exc)[:300])
                continue
            times.append(best)
            if ref is not None:
                gaps.append(level_disagreement(sol, ref))
            if weights is not None and be != DAQP_HIERARCHICAL:
                try:
                    t0 = time.perf_counter()
                    ws = solve_weighted(levels, weights, backend=be)
                    w_times.append(time.perf_counter() - t0)
                    if xw is not None:
                        w_gaps.append(_weighted_gap(ws, xw))
                except Exception as exc:
                    w_fails.append(str(exc)[:300])
        t = np.array(times) if times else np.array([np.nan])
        g = np.array(gaps) if gaps else np.array([np.nan])
        caps = "native hierarchical mode, one call" if be == DAQP_HIERARCHICAL else get_backend(be).capabilities
        rec = {
            "backend": be,
            "problem_set": name,
            "cases": len(problems),
            "compared": len(gaps),
            "failures": len(fails),
            "failure_examples": fails[:3],
            "median_ms": 1e3 * float(np.nanmedian(t)),
            "p90_ms": 1e3 * float(np.nanquantile(t, 0.9)),
            "total_s": float(np.nansum(t)),
            "median_gap": float(np.nanmedian(g)),
            "p90_gap": float(np.nanquantile(g, 0.9)),
            "max_gap": float(np.nanmax(g)),
            "share_gap_above_1e-6": float(np.mean(g > 1e-6)) if gaps else None,
            "capabilities": caps,
            "repeats": repeats,
            "fast_paths": False if _no_shortcuts() else None,
            **meta,
        }
        if any(w is not None for _, w in problems) and be != DAQP_HIERARCHICAL:
            rec.update(
                weighted_median_ms=1e3 * float(np.median(w_times)) if w_times else None,
                weighted_max_gap=float(np.max(w_gaps)) if w_gaps else None,
                weighted_failures=len(w_fails),
            )
        records.append(rec)
        _emit({"backend": be, "done": True})
    return records


def bench_solvers(
    *,
    cases: int = 100,
    seed: int = 0,
    sets: Sequence[str] | None = None,
    backends: Sequence[str] = SOLVER_BACKENDS,
    repeats: int = 3,
    workers: int | None = None,
    scheduler: str | None = None,
) -> list[dict]:
    """Every backend on every problem set: one record per (backend, set); gaps are relative to cvxpy."""
    sets = list(sets) if sets else ["random", "examples", *MPC_SETS]
    specs = [
        {
            "kind": "solvers",
            "problem_set": s,
            "cases": cases,
            "seed": seed,
            "backends": list(backends),
            "repeats": repeats,
        }
        for s in sets
    ]
    outs = sweep(specs, workers=workers, scheduler=scheduler)
    records = []
    for out in outs:
        if out["status"] != "ok":
            records.append(
                {
                    "backend": None,
                    "problem_set": out["case"]["problem_set"],
                    "status": out["status"],
                    "error": out["stderr"][-500:],
                }
            )
            continue
        records.extend(out["records"])
    return records
