"""``bench rtf``: the real-time factor of Fig. 7 over fleet size and horizon, one fresh process per cell,
cells over budget reported with what they managed."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from hompc.bench.ablation import profile_step
from hompc.bench.machine import _meta, _now, _own_peak_rss_mb, machine_info, package_versions
from hompc.bench.problems import MPC_RATE_HZ, coverage_mpc
from hompc.bench.runner import _PROCESS_START_S, _emit, sweep

#: Fleet sizes and horizons of the default Fig. 7 sweep.
RTF_ROBOTS = (5, 10, 20, 40, 100, 200)
RTF_HORIZONS = (1, 2, 4, 8)


#: The authors' implementation in the Fig. 7 setting (issue 5): (n_r, n_c) -> RTF (low, high).
AUTHORS_RTF = {(40, 1): (1.0, 1.0), (40, 4): (30.0, 40.0)}
#: Issue 5 targets for Fig. 7.
TARGET_RTF = {"n_r": 200, "n_c": 4, "rtf_below": 1.0, "peak_rss_mb_below": 2048.0}


def _rtf_child(case: dict) -> dict:
    from hompc.sim import plant_step

    n_r, n_c = int(case["n_r"]), int(case["n_c"])
    steps, warmup = int(case.get("steps", 10)), int(case.get("warmup", 1))
    mpc, states = coverage_mpc(n_r, n_c, seed=int(case.get("seed", 0)), backend=case.get("backend", "quadprog"))
    dt = mpc.dt
    _emit({"ready": True, "n": int(mpc.layout.n), "peak_rss_mb": _own_peak_rss_mb()})
    step_s, setup_s, solve_s = [], [], []
    for k in range(warmup + steps):
        t0 = time.perf_counter()
        res = mpc.step(states, time=k * dt)
        elapsed = time.perf_counter() - t0
        states = plant_step(mpc, states, res.inputs)
        timed = k >= warmup
        if timed:
            step_s.append(elapsed)
            setup_s.append(res.setup_time)
            solve_s.append(res.solve_time)
        _emit(
            {
                "k": k,
                "timed": timed,
                "step_s": elapsed,
                "setup_s": res.setup_time,
                "solve_s": res.solve_time,
                "peak_rss_mb": _own_peak_rss_mb(),
            }
        )
    med = float(np.median(step_s))
    record = {
        "n_r": n_r,
        "n_c": n_c,
        "n": int(mpc.layout.n),
        "status": "ok",
        "rtf": med * MPC_RATE_HZ,
        "rtf_mean": float(np.mean(step_s)) * MPC_RATE_HZ,
        "rtf_max": float(np.max(step_s)) * MPC_RATE_HZ,
        "step_median_s": med,
        "setup_median_s": float(np.median(setup_s)),
        "solve_median_s": float(np.median(solve_s)),
        "steps": steps,
        "steps_planned": steps,
        "warmup": warmup,
        "step_s": step_s,
        "profile": None,
        "peak_rss_mb": _own_peak_rss_mb(),
        **_meta(),
    }
    _emit({"partial": [record]})
    budget = case.get("budget_s")
    # a profile costs about two steps; skip it when that would not fit in the budget
    # (1 s allowed for the interpreter start before hompc.bench.runner was imported)
    elapsed = time.perf_counter() - _PROCESS_START_S + 1.0
    if case.get("profile", True) and (budget is None or elapsed + 3 * max(step_s) < budget):
        record["profile"] = profile_step(mpc, states, (warmup + steps) * dt)
        record["peak_rss_mb"] = _own_peak_rss_mb()
    return record


def _rtf_record(out: dict) -> dict:
    """One Fig. 7 record from a :func:`run_case` output, whether the cell finished or not."""
    case = out["case"]
    if out["status"] == "ok" or (out["status"] == "over budget" and out["partial"]):
        rec = dict((out["records"] or out["partial"])[0])
        if out["status"] != "ok":
            rec["status"] = "ok (profile stopped by the budget)"
        rec["peak_rss_mb"] = out["peak_rss_mb"] or rec.get("peak_rss_mb")
        rec["elapsed_s"] = out["elapsed_s"]
        rec["budget_s"] = case.get("budget_s")
        rec["worker_pid"] = out["worker_pid"]
        return rec
    steps_done = [p for p in out["progress"] if "step_s" in p]
    timed = [p for p in steps_done if p["timed"]]
    rec = {
        "n_r": case["n_r"],
        "n_c": case["n_c"],
        "n": next((p["n"] for p in out["progress"] if "n" in p), None),
        "status": out["status"],
        "steps": len(timed),
        "steps_planned": int(case.get("steps", 10)),
        "warmup": int(case.get("warmup", 1)),
        "steps_finished": len(steps_done),
        "elapsed_s": out["elapsed_s"],
        "budget_s": case.get("budget_s"),
        "peak_rss_mb": out["peak_rss_mb"],
        "error": out["stderr"][-500:] if out["status"] == "error" else "",
        "profile": None,
        "worker_pid": out["worker_pid"],
        "machine": machine_info(),
        "versions": package_versions(),
        "measured_at": _now(),
    }
    if timed:
        med = float(np.median([p["step_s"] for p in timed]))
        rec.update(rtf=med * MPC_RATE_HZ, step_median_s=med, rtf_is_lower_bound=False)
        rec["solve_median_s"] = float(np.median([p["solve_s"] for p in timed]))
        rec["setup_median_s"] = float(np.median([p["setup_s"] for p in timed]))
    else:
        # No timed step finished. The step running when the cell was stopped started when the
        # last line arrived (the "ready" line, or the previous step's), so it took at least this:
        started = [p["arrived_s"] for p in out["progress"]]
        pending = out["elapsed_s"] - max(started) if started else None
        candidates = [p["step_s"] for p in steps_done] + ([pending] if pending is not None else [])
        longest = max(candidates) if candidates else None
        rec.update(
            rtf=None if longest is None else longest * MPC_RATE_HZ,
            step_median_s=None,
            rtf_is_lower_bound=True,
            unfinished_step_s=pending,
        )
    return rec


def bench_rtf(
    *,
    robots: Sequence[int] = RTF_ROBOTS,
    horizons: Sequence[int] = RTF_HORIZONS,
    steps: int = 10,
    warmup: int = 1,
    budget_s: float = 60.0,
    workers: int | None = None,
    scheduler: str | None = None,
    backend: str = "quadprog",
    seed: int = 0,
) -> list[dict]:
    """Fig. 7: one record per cell ``(n_r, n_c)``, largest cells first (they set the wall time)."""
    cells = sorted(((int(r), int(c)) for r in robots for c in horizons), key=lambda rc: -rc[0] * rc[1])
    cases = [
        {
            "kind": "rtf",
            "n_r": r,
            "n_c": c,
            "steps": steps,
            "warmup": warmup,
            "budget_s": budget_s,
            "backend": backend,
            "seed": seed,
        }
        for r, c in cells
    ]
    outs = sweep(cases, workers=workers, scheduler=scheduler, budget_s=budget_s)
    records = [_rtf_record(o) for o in outs]
    for rec in records:
        rec["rate_hz"] = MPC_RATE_HZ
        rec["backend"] = backend
        authors = AUTHORS_RTF.get((rec["n_r"], rec["n_c"]))
        rec["authors_rtf"] = list(authors) if authors else None
    return sorted(records, key=lambda r: (r["n_c"], r["n_r"]))
