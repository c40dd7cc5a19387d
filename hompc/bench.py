"""Benchmarks of Section VI: Table II, the real-time factor of Fig. 7, and the QP backends.

Three commands (``python -m hompc bench ...``), each printing a table and,
with ``--json OUT``, writing a list of plain records:

* ``table2``: the four Table II scenarios (V-A1, V-A2, V-B1 with six unicycles,
  V-B2 formation first), hierarchical and weighted, whole closed-loop runs.
  ``setup_s`` and ``solve_s`` are the sums over the run of
  :attr:`hompc.mpc.StepResult.setup_time` (everything from the measured state
  to the QP data: nominal rollout, linearisation, every task's rows) and
  :attr:`~hompc.mpc.StepResult.solve_time` (the hierarchy or the weighted QP).
  This is the honest split: the authors' "setup" timer left out building the task
  matrices. ``step_median_ms`` is the median of
  :attr:`~hompc.mpc.StepResult.step_time`, the whole step from the measured state
  to the applied input (setup, solve, and the plan read from the solution).
  Medians over ``--repeats`` runs; the paper's values, the authors'
  implementation and the issue's targets are printed beside them.
* ``rtf``: Fig. 7 extended. Coverage (V-B1) with omnidirectional robots in
  ``[-20, 20]^2``, MPC at 20 Hz; for each cell ``(n_r, n_c)`` a closed loop of
  ``--warmup`` untimed steps and ``--steps`` timed ones. RTF = median time of
  one :meth:`hompc.HOMPC.step` (measured state to applied input) / 0.05 s.
  Peak RSS is the high-water mark of the fresh process that ran the cell. A
  cell that exceeds ``--budget`` seconds is stopped and reported as
  ``over budget`` with what it managed (never dropped).
* ``solvers``: every registered backend, plus DAQP's native hierarchical mode
  (:func:`hompc.backends.daqp_backend.solve_hierarchy_daqp`), on the same
  problem sets (random hierarchies, the planar examples, hierarchies captured
  from closed-loop MPC runs of each scenario): time per hierarchy and per-level
  agreement with the cvxpy backend (:func:`hompc.check.level_disagreement`).

Every case runs in a fresh Python process started by the worker that picked it
up, with ``OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=OMP_NUM_THREADS=1``: timings do
not depend on what ran before, peak memory is per case, and a case over budget
can be stopped by its process id. Cases are spread over ``--workers`` joblib
processes, or, with ``--scheduler ADDRESS``, over a Dask cluster through
joblib's Dask backend (same code path). Each record carries the machine and
the package versions of the process that measured it.
"""

from __future__ import annotations

import json
import math
import os
import platform
import queue
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

__all__ = [
    "THREAD_ENV",
    "MPC_RATE_HZ",
    "RTF_ROBOTS",
    "RTF_HORIZONS",
    "TABLE2_CASES",
    "PAPER_TABLE2",
    "AUTHORS_TABLE2_RUN_S",
    "TARGET_TABLE2_RUN_S",
    "AUTHORS_RTF",
    "machine_info",
    "package_versions",
    "run_case",
    "sweep",
    "bench_table2",
    "bench_rtf",
    "bench_solvers",
    "coverage_mpc",
    "capture_hierarchies",
    "scenario_controller",
    "profile_step",
    "split_ablation",
    "format_table2",
    "format_rtf",
    "format_solvers",
    "main",
]

#: Single-threaded BLAS in every process that measures (2 BLAS threads on 2 cores are slower).
THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}

#: MPC frequency of Fig. 7 [Hz].
MPC_RATE_HZ = 20.0
#: Fleet sizes and horizons of the default Fig. 7 sweep.
RTF_ROBOTS = (5, 10, 20, 40, 100, 200)
RTF_HORIZONS = (1, 2, 4, 8)
#: Covered square of V-B1 [m].
COVERAGE_AREA = (-20.0, 20.0, -20.0, 20.0)
#: Initial positions of the Fig. 7 fleets: uniform in [-b, b]^2 [m] (seeded).
RTF_START_BOX_M = 5.0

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
#: The authors' public implementation on this machine kind (issue 5): whole run [s], (low, high).
AUTHORS_TABLE2_RUN_S = {
    "conflicting-goals": (3.3, 3.3),
    "multiple-tasks": (4.7, 4.7),
    "coverage-charging": (23.5, 23.5),
    "formation-centroid": (23.0, 28.0),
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
#: The authors' implementation in the Fig. 7 setting (issue 5): (n_r, n_c) -> RTF (low, high).
AUTHORS_RTF = {(40, 1): (1.0, 1.0), (40, 4): (30.0, 40.0)}
#: Issue 5 targets for Fig. 7.
TARGET_RTF = {"n_r": 200, "n_c": 4, "rtf_below": 1.0, "peak_rss_mb_below": 2048.0}

#: Backends compared by ``bench solvers`` (cvxpy is the reference).
SOLVER_BACKENDS = ("quadprog", "daqp", "proxsuite", "piqp", "osqp", "clarabel", "cvxpy")
DAQP_HIERARCHICAL = "daqp-hierarchical"

_PACKAGES = (
    "numpy",
    "scipy",
    "casadi",
    "quadprog",
    "cvxpy",
    "daqp",
    "proxsuite",
    "piqp",
    "osqp",
    "clarabel",
    "joblib",
    "dask",
    "distributed",
)


# -- machine and versions ------------------------------------------------------------------


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _memory_gb() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def machine_info() -> dict:
    """Where a measurement ran: CPU, cores, memory, OS, Python, BLAS threads, load average (1, 5, 15 min)."""
    return {
        "host": platform.node(),
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "memory_gb": _memory_gb(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "threads": {k: os.environ.get(k) for k in THREAD_ENV},
        "load_average": [round(v, 2) for v in os.getloadavg()] if hasattr(os, "getloadavg") else None,
    }


def package_versions() -> dict:
    """Versions of hompc and of the numerical packages it measures with."""
    from importlib import metadata

    out = {}
    for name in ("hompc", *_PACKAGES):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


# -- running one case in a fresh process ---------------------------------------------------


def _peak_rss_mb_of(pid: int) -> float | None:
    """High-water RSS of a live process (Linux ``VmHWM``) [MB]."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        pass
    return None


def _own_peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_case(case: dict, budget_s: float | None = None) -> dict:
    """Run one benchmark case in a fresh Python process and collect its output.

    The child (``python -m hompc.bench _case``) prints one JSON object per line:
    progress (e.g. one per MPC step), possibly ``{"partial": [...records]}``
    (the measurement, before optional extras such as a profile), and finally
    ``{"result": [...records]}``.
    If the child is still running after ``budget_s`` seconds it is stopped (by
    its process id) and the case is reported as ``over budget`` with the
    progress it printed.

    Returns:
        ``{"case", "status" ("ok", "over budget", "error"), "records", "progress",
        "elapsed_s", "peak_rss_mb", "stderr"}``.
    """
    env = dict(os.environ, **THREAD_ENV, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "hompc.bench", "_case", json.dumps(case)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines: queue.Queue = queue.Queue()
    err_chunks: list[str] = []

    def pump_out() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    def pump_err() -> None:
        err_chunks.append(proc.stderr.read())

    threads = [threading.Thread(target=pump_out, daemon=True), threading.Thread(target=pump_err, daemon=True)]
    for th in threads:
        th.start()
    progress: list[dict] = []  # each with "arrived_s": seconds after the start when the line came
    result = None
    partial = None  # records a child reports before optional extra work (e.g. a profile)
    status = "ok"
    peak = None
    deadline = None if budget_s is None else t0 + float(budget_s)
    while True:
        timeout = None if deadline is None else max(0.0, deadline - time.perf_counter())
        try:
            line = lines.get(timeout=timeout)
        except queue.Empty:
            peak = _peak_rss_mb_of(proc.pid)
            proc.kill()
            status = "over budget"
            break
        if line is None:
            break
        line = line.strip()
        if not line.startswith("{"):
            continue
        obj = json.loads(line)
        if "result" in obj:
            result = obj["result"]
        elif "partial" in obj:
            partial = obj["partial"]
        else:
            obj["arrived_s"] = time.perf_counter() - t0
            progress.append(obj)
    proc.wait()
    for th in threads:
        th.join(timeout=5.0)
    elapsed = time.perf_counter() - t0
    stderr = "".join(err_chunks)
    if status == "ok" and (proc.returncode != 0 or result is None):
        status = "error"
    if peak is None:
        peaks = [p["peak_rss_mb"] for p in progress if "peak_rss_mb" in p]
        peak = max(peaks) if peaks else None
        if result:
            peaks = [r.get("peak_rss_mb") for r in result if r.get("peak_rss_mb") is not None]
            peak = max(peaks + ([peak] if peak is not None else [])) if peaks else peak
    return {
        "case": case,
        "status": status,
        "records": result or [],
        "partial": partial or [],
        "progress": progress,
        "elapsed_s": elapsed,
        "peak_rss_mb": peak,
        "stderr": stderr[-2000:] if status != "ok" else "",
        "worker_pid": os.getpid(),
    }


def sweep(
    cases: Sequence[dict], *, workers: int | None = None, scheduler: str | None = None, budget_s=None
) -> list[dict]:
    """Run ``cases`` with :func:`run_case`, in parallel: joblib processes, or a Dask cluster.

    Args:
        cases: case descriptions (JSON-able dicts with a ``"kind"``).
        workers: joblib worker processes (default: the number of cores); with a
            scheduler, the number of tasks in flight (default: all).
        scheduler: address of a ``dask.distributed`` scheduler (``tcp://host:8786``);
            the same joblib code then runs on the cluster's workers.
        budget_s: per-case time budget, or ``None``.

    Returns:
        The outputs of :func:`run_case`, in the order of ``cases``.
    """
    import joblib

    for key, value in THREAD_ENV.items():  # worker processes inherit these
        os.environ[key] = value
    jobs = [joblib.delayed(run_case)(case, budget_s) for case in cases]
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler), joblib.parallel_config(backend="dask"):
            return list(joblib.Parallel(n_jobs=workers or -1)(jobs))
    n_jobs = workers or os.cpu_count() or 1
    # threads are enough: each case is its own process, the worker only waits for it
    return list(joblib.Parallel(n_jobs=n_jobs, prefer="threads")(jobs))


# -- the child side ----------------------------------------------------------------------


#: When this module was imported (a child's imports come before it; they count against the budget too).
_PROCESS_START_S = time.perf_counter()


def _emit(obj: dict) -> None:
    print(json.dumps(obj), flush=True)


def _meta() -> dict:
    return {"machine": machine_info(), "versions": package_versions(), "measured_at": _now()}


def _child(case: dict) -> list[dict]:
    kind = case["kind"]
    if kind == "table2":
        return [_table2_child(case)]
    if kind == "rtf":
        return [_rtf_child(case)]
    if kind == "solvers":
        return _solvers_child(case)
    raise ValueError(f"unknown benchmark case kind {kind!r}")


# -- Table II ------------------------------------------------------------------------------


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
    (``runs``), ``steps``, the paper's values, the authors' whole-run time, the
    issue's target, and the hierarchical / weighted ratios of the same run
    (``ratio_solve``, ``ratio_total``, on both records of a scenario).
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
                "authors_run_s": list(AUTHORS_TABLE2_RUN_S[name]) if name in AUTHORS_TABLE2_RUN_S else None,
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


def _range_text(pair) -> str:
    """``(3.3, 3.3)`` -> "3.3", ``(23, 28)`` -> "23-28", ``None`` -> "-"."""
    if not pair:
        return "-"
    low, high = pair
    return f"{low:g}" if low == high else f"{low:g}-{high:g}"


def _fmt(value, spec: str = ".3f", missing: str = "-") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    return format(value, spec)


def format_table2(records: Sequence[dict]) -> str:
    """Table II, paper and ours side by side (times in seconds, whole run)."""
    from tabulate import tabulate

    rows = []
    for r in records:
        authors_text = _range_text(r.get("authors_run_s"))
        rows.append(
            [
                r["label"],
                r["method"][:4],
                r["steps"],
                _fmt(r["paper_setup_s"]),
                _fmt(r["paper_solve_s"]),
                _fmt(r["setup_s"]),
                _fmt(r["solve_s"]),
                _fmt(r["total_s"]),
                _fmt(r["step_median_ms"], ".2f"),
                authors_text if r["method"] == "hierarchical" else "",
                _fmt(r.get("target_run_s"), "g", ""),
                _fmt(r.get("paper_ratio_solve"), ".2f") if r["method"] == "hierarchical" else "",
                _fmt(r.get("ratio_solve"), ".2f") if r["method"] == "hierarchical" else "",
                _fmt(r.get("ratio_total"), ".2f") if r["method"] == "hierarchical" else "",
                r["status"],
            ]
        )
    head = [
        "scenario",
        "method",
        "steps",
        "paper setup",
        "paper solve",
        "setup",
        "solve",
        "setup+solve",
        "step ms (med)",
        "authors' run",
        "target",
        "paper h/w",
        "h/w solve",
        "h/w total",
        "status",
    ]
    note = (
        "times in s for the whole run (medians of repeats); setup = measured state -> QP matrices "
        "(the paper's setup left out the task matrices); step = one whole MPC step, measured state -> "
        "applied input (setup, solve and reading the input from the solution); "
        "h/w = hierarchical / weighted in the same run"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


# -- Fig. 7: real-time factor --------------------------------------------------------------


def coverage_mpc(n_robots: int, horizon: int, *, seed: int = 0, backend="quadprog"):
    """The Fig. 7 controller: V-B1 with ``n_robots`` omnidirectional robots, MPC at 20 Hz.

    Priorities as in V-B1 before any charging request: dynamics > input limits
    > rate limits > coverage (Lloyd, ``[-20, 20]^2``) > input minimisation >
    charging (one go-to-station goal per robot, one level). Initial positions
    uniform in ``[-5, 5]^2`` (seeded).

    Returns:
        ``(mpc, states)``.
    """
    from hompc import HOMPC, Omnidirectional
    from hompc.mpc import TaskLevel
    from hompc.scenarios.coverage_charging import stations
    from hompc.tasks import Coverage, Goal, InputMinimisation

    fleet = [Omnidirectional() for _ in range(n_robots)]
    st = stations(n_robots)
    charging = tuple(Goal(st[j], robots=[j], name=f"charge {j}") for j in range(n_robots))
    levels = [
        TaskLevel((Coverage(COVERAGE_AREA),)),
        TaskLevel((InputMinimisation(),)),
        TaskLevel(charging, name="charging"),
    ]
    mpc = HOMPC(fleet, levels, horizon=horizon, dt=1.0 / MPC_RATE_HZ, backend=backend)
    rng = np.random.default_rng(seed)
    states = [rng.uniform(-RTF_START_BOX_M, RTF_START_BOX_M, 2) for _ in range(n_robots)]
    return mpc, states


WHOLE_SVD_MAX_COLUMNS = 1280
"""Above this many columns the profile does not time the whole-dynamics SVD (it is not used)."""


def profile_step(mpc, states, time_s: float = 0.0) -> dict:
    """Where the time of one MPC step goes, phase by phase (the step is not applied).

    Phases: ``linearise`` (nominal rollout and Jacobians), ``rows`` per task
    family (each task's :meth:`rows`, including the Voronoi partition of
    coverage), ``solve`` (the whole hierarchy) with its ``levels`` (each level's
    QP plus its null-space update), ``blocks`` (independent blocks the solver
    found, :mod:`hompc.blocks`) and ``dynamics_svd`` (one SVD of all dynamics
    rows as a single dense matrix: what solving the fleet whole would pay at
    the first level; ``None`` above ``WHOLE_SVD_MAX_COLUMNS`` columns).

    Returns:
        ``{"linearise_s", "rows_s": {family: s}, "build_s", "solve_s", "levels": [[name, s], ...],
        "dynamics_svd_s", "blocks", "n", "rows"}``.
    """
    from hompc.hqp import null_space

    t0 = time.perf_counter()
    point = mpc.linearise(states, time_s)
    t1 = time.perf_counter()
    rows: dict[str, float] = {}
    for lev in mpc.all_levels:
        for task in lev.tasks:
            family = type(task).__name__
            s = time.perf_counter()
            task.rows(point)
            rows[family] = rows.get(family, 0.0) + time.perf_counter() - s
    t2 = time.perf_counter()
    levels, weights = mpc.build(point)
    t3 = time.perf_counter()
    sol = mpc.solve(levels, weights)
    t4 = time.perf_counter()
    # what one SVD of the whole dynamics block would cost (the split avoids it); skipped when huge
    svd = None
    if mpc.layout.n <= WHOLE_SVD_MAX_COLUMNS:
        A_dyn = levels[0].stacked().dense().A
        s = time.perf_counter()
        null_space(A_dyn, mpc.tau)
        svd = time.perf_counter() - s
    per_level = [[r.name, r.solve_time] for r in getattr(sol, "levels", [])]
    return {
        "linearise_s": t1 - t0,
        "rows_s": rows,
        "rows_total_s": t2 - t1,
        "build_s": t3 - t2,
        "solve_s": t4 - t3,
        "levels": per_level,
        "dynamics_svd_s": svd,
        "blocks": int(getattr(sol, "blocks", 1)),
        "n": int(mpc.layout.n),
        "rows": int(sum(lev.stacked().n_eq + lev.stacked().n_ineq for lev in levels)),
    }


def split_ablation(n_robots: int = 20, horizon: int = 4, steps: int = 3, *, seed: int = 0) -> dict:
    """The Fig. 7 controller solved with and without the split into independent blocks, same steps.

    Runs ``steps`` closed-loop steps (applying the split solution) and solves
    every step's hierarchy both ways (:func:`hompc.solve_hierarchical` with
    ``split=True`` and ``split=False``, quadprog, fast paths on).

    Returns:
        ``{"n_r", "n_c", "n", "blocks", "split_ms", "whole_ms", "max_dx"}``: median solve
        times in ms and the largest difference between the two solutions over the steps.
    """
    from hompc.hqp import solve_hierarchical
    from hompc.sim import plant_step

    mpc, states = coverage_mpc(n_robots, horizon, seed=seed)
    split_t, whole_t, gaps, blocks = [], [], [], 0
    for k in range(steps):
        point = mpc.linearise(states, k * mpc.dt)
        levels, _ = mpc.build(point)
        t0 = time.perf_counter()
        a = solve_hierarchical(levels, split=True, sigma=mpc.sigma, tau=mpc.tau)
        t1 = time.perf_counter()
        b = solve_hierarchical(levels, split=False, sigma=mpc.sigma, tau=mpc.tau)
        t2 = time.perf_counter()
        split_t.append(t1 - t0)
        whole_t.append(t2 - t1)
        gaps.append(float(np.max(np.abs(a.x - b.x))))
        blocks = a.blocks
        res = mpc.step(states, time=k * mpc.dt)
        states = plant_step(mpc, states, res.inputs)
    return {
        "n_r": n_robots,
        "n_c": horizon,
        "n": int(mpc.layout.n),
        "blocks": int(blocks),
        "split_ms": 1e3 * float(np.median(split_t)),
        "whole_ms": 1e3 * float(np.median(whole_t)),
        "max_dx": max(gaps),
    }


def fast_path_ablation(scenario: str = "formation-centroid", steps: int = 100, every: int = 5) -> dict:
    """A scenario's hierarchies solved with the fast paths and without, the same problems.

    Captures every ``every``-th step of a closed loop (:func:`capture_hierarchies`) and
    solves each hierarchy twice with quadprog: as the MPC does (closed forms, the
    first level by blocks and its reused factors, level QPs by constraint generation)
    and with ``fast_paths=False`` (every level's full QP of eqs. 8-12 sent to the
    backend, the reference path).

    Returns:
        ``{"scenario", "hierarchies", "fast_ms", "reference_ms", "max_dx", "max_gap"}``:
        median solve times, the largest entry difference of the two solutions and the
        largest per-level residual gap (:func:`hompc.check.level_disagreement`).
    """
    from hompc.check import level_disagreement
    from hompc.hqp import solve_hierarchical

    mpc, states = scenario_controller(scenario)
    captured = capture_hierarchies(mpc, states, steps, every)
    fast_t, ref_t, dx, gaps = [], [], [], []
    for levels, _ in captured:
        t0 = time.perf_counter()
        a = solve_hierarchical(levels, sigma=mpc.sigma, tau=mpc.tau)
        t1 = time.perf_counter()
        b = solve_hierarchical(levels, sigma=mpc.sigma, tau=mpc.tau, fast_paths=False)
        t2 = time.perf_counter()
        fast_t.append(t1 - t0)
        ref_t.append(t2 - t1)
        dx.append(float(np.max(np.abs(a.x - b.x))))
        gaps.append(level_disagreement(a, b))
    return {
        "scenario": scenario,
        "hierarchies": len(captured),
        "fast_ms": 1e3 * float(np.median(fast_t)),
        "reference_ms": 1e3 * float(np.median(ref_t)),
        "max_dx": max(dx),
        "max_gap": max(gaps),
    }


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
    # (1 s allowed for the interpreter start before this module was imported)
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


def format_rtf(records: Sequence[dict]) -> str:
    """Fig. 7 as a table: RTF per cell, peak memory, status."""
    from tabulate import tabulate

    rows = []
    for r in records:
        rtf = r.get("rtf")
        rtf_text = _fmt(rtf, ".3g")
        if r.get("rtf_is_lower_bound"):
            rtf_text = "> " + rtf_text
        rows.append(
            [
                r["n_r"],
                r["n_c"],
                r.get("n") or "-",
                rtf_text,
                "yes" if (rtf is not None and rtf < 1 and not r.get("rtf_is_lower_bound")) else "no",
                _fmt(1e3 * r["setup_median_s"] if r.get("setup_median_s") is not None else None, ".1f"),
                _fmt(1e3 * r["solve_median_s"] if r.get("solve_median_s") is not None else None, ".1f"),
                f"{r.get('steps', 0)}/{r.get('steps_planned', r.get('steps', 0))}",
                _fmt(r.get("peak_rss_mb"), ".0f"),
                _fmt(r.get("elapsed_s"), ".1f"),
                _range_text(r.get("authors_rtf")),
                r["status"],
            ]
        )
    head = ["n_r", "n_c", "n vars", "RTF", "real time", "setup ms", "solve ms", "steps", "peak MB", "cell s"]
    head += ["authors' RTF", "status"]
    note = (
        f"RTF = median step time x {MPC_RATE_HZ:g} Hz; '> x' = no timed step finished within the budget "
        "(lower bound from the step that was running)"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


# -- solver comparison ---------------------------------------------------------------------


def scenario_controller(name: str):
    """The hierarchical controller of a Section V scenario and its initial states (for captured problems)."""
    if name == "conflicting-goals":
        from hompc.scenarios import conflicting_goals as m

        p = m.Parameters()
        return m.build("hierarchical", 10.0, p), [np.array(p.start)]
    if name == "multiple-tasks":
        from hompc.scenarios import multiple_tasks as m

        p = m.Parameters()
        return m.build("hierarchical", 20.0, 1e-6, p), [np.array(p.start)]
    if name == "coverage-charging":
        from hompc.scenarios import coverage_charging as m

        p = m.Parameters()
        return m.build("hierarchical", 10.0, "6u", "battery", p).mpc, m.initial_states("6u", p)
    if name == "formation-centroid":
        from hompc.scenarios import formation_centroid as m

        p = m.Parameters()
        return m.build("hierarchical", "formation-first", 10.0, p)[0], list(m.initial_positions(p))
    if name.startswith("coverage-omni-"):
        n_r = int(name.rsplit("-", 1)[1])
        return coverage_mpc(n_r, 4)
    raise ValueError(f"no controller for {name!r}")


def capture_hierarchies(mpc, states, steps: int, every: int = 1) -> list[tuple[list, list]]:
    """Run ``mpc`` in closed loop for ``steps`` steps; keep every ``every``-th step's levels and weights.

    Returns:
        ``[(levels, weights), ...]``: the :class:`~hompc.task.Level` list the
        solver saw at that step and the weighted-mode weights (``inf`` = hard).
    """
    from hompc.sim import plant_step

    out = []
    mpc.reset()
    for k in range(steps):
        res = mpc.step(states, time=k * mpc.dt)
        if k % every == 0:
            out.append(mpc.build(res.point))
        states = plant_step(mpc, states, res.inputs)
    return out


#: Problem sets of ``bench solvers``: name -> (scenario, closed-loop steps, keep every).
MPC_SETS = {
    "mpc V-A1": ("conflicting-goals", 100, 10),
    "mpc V-A2": ("multiple-tasks", 100, 10),
    "mpc V-B1 (6u)": ("coverage-charging", 60, 6),
    "mpc V-B2": ("formation-centroid", 100, 10),
    "mpc coverage 20 omni": ("coverage-omni-20", 10, 1),
}


def problem_set(name: str, cases: int = 100, seed: int = 0) -> list[tuple[list, list | None]]:
    """The hierarchies of a problem set: ``[(levels, weights or None), ...]``."""
    if name == "random":
        from hompc.random_tasks import build, random_spec

        rng = np.random.default_rng(seed)
        return [(build(random_spec(rng)), None) for _ in range(cases)]
    if name == "examples":
        from hompc.examples import planar_tasks, zero_margin_tasks

        return [(planar_tasks(), None), (zero_margin_tasks(), None)]
    if name in MPC_SETS:
        scenario, steps, every = MPC_SETS[name]
        mpc, states = scenario_controller(scenario)
        return capture_hierarchies(mpc, states, steps, every)
    raise ValueError(f"unknown problem set {name!r}; known: random, examples, {', '.join(MPC_SETS)}")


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


def format_solvers(records: Sequence[dict]) -> str:
    """The solver comparison: time per hierarchy and per-level gap to cvxpy, per problem set."""
    from tabulate import tabulate

    rows = []
    for r in records:
        if r.get("backend") is None:
            rows.append(["-", r["problem_set"], "", "", "", "", "", "", r.get("status", "")])
            continue
        rows.append(
            [
                r["backend"],
                r["problem_set"],
                r["cases"],
                r["failures"],
                _fmt(r["median_ms"], ".3g"),
                _fmt(r["p90_ms"], ".3g"),
                _fmt(r["median_gap"], ".1e"),
                _fmt(r["max_gap"], ".1e"),
                _fmt(r.get("weighted_median_ms"), ".3g", ""),
                _fmt(r.get("weighted_max_gap"), ".1e", ""),
            ]
        )
    head = ["backend", "problems", "cases", "failed", "ms (med)", "ms (p90)", "gap med", "gap max"]
    head += ["weighted ms", "weighted gap"]
    note = (
        "gap = largest per-level residual difference to the cvxpy backend, relative to the solution scale "
        "(hompc.check.level_disagreement); time per hierarchy, best of repeats"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


# -- command line --------------------------------------------------------------------------


def _write_json(records, path: str | None) -> None:
    if not path:
        return
    from hompc.scenarios.base import jsonable

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(jsonable(list(records)), indent=1) + "\n")
    print(f"wrote {out}")


def add_parser(sub) -> None:
    """Add the ``bench`` command (with ``table2``, ``rtf``, ``solvers``) to an argparse sub-parser set."""
    p = sub.add_parser("bench", help="benchmarks of Section VI: table2, rtf (Fig. 7), solvers")
    bsub = p.add_subparsers(dest="bench", required=True)

    def common(q) -> None:
        q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
        q.add_argument("--workers", type=int, help="parallel cases (default: number of cores)")
        q.add_argument("--scheduler", metavar="ADDRESS", help="run the cases on this Dask scheduler")

    q = bsub.add_parser("table2", help="Table II: whole runs, hierarchical and weighted")
    q.add_argument("--repeats", type=int, default=3)
    common(q)
    q = bsub.add_parser("rtf", help="Fig. 7: real-time factor over fleet size and horizon")
    q.add_argument("--robots", type=int, nargs="+", default=list(RTF_ROBOTS))
    q.add_argument("--horizons", type=int, nargs="+", default=list(RTF_HORIZONS))
    q.add_argument("--steps", type=int, default=10, help="timed MPC steps per cell")
    q.add_argument("--warmup", type=int, default=1, help="untimed MPC steps first")
    q.add_argument("--budget", type=float, default=60.0, help="seconds per cell before it is stopped")
    q.add_argument("--backend", default="quadprog")
    common(q)
    q = bsub.add_parser("solvers", help="every QP backend on the same problems: speed and per-level accuracy")
    q.add_argument("--cases", type=int, default=100, help="random hierarchies")
    default_sets = " ".join(repr(s) for s in ("random", "examples", *MPC_SETS))
    q.add_argument("--sets", nargs="+", help=f"problem sets (default: {default_sets})")
    q.add_argument("--repeats", type=int, default=3)
    common(q)
    p.set_defaults(func=run_command)


def run_command(args) -> int:
    """Run ``python -m hompc bench ...`` from parsed arguments."""
    t0 = time.perf_counter()
    if args.bench == "table2":
        records = bench_table2(repeats=args.repeats, workers=args.workers, scheduler=args.scheduler)
        text = format_table2(records)
    elif args.bench == "rtf":
        records = bench_rtf(
            robots=args.robots,
            horizons=args.horizons,
            steps=args.steps,
            warmup=args.warmup,
            budget_s=args.budget,
            workers=args.workers,
            scheduler=args.scheduler,
            backend=args.backend,
        )
        text = format_rtf(records)
    else:
        records = bench_solvers(
            cases=args.cases, sets=args.sets, repeats=args.repeats, workers=args.workers, scheduler=args.scheduler
        )
        text = format_solvers(records)
    print(text)
    print(f"bench {args.bench}: {time.perf_counter() - t0:.1f} s")
    _write_json(records, args.json)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m hompc.bench _case JSON`` runs one case (internal); anything else goes to ``hompc bench``."""
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_case":
        _emit({"result": _child(json.loads(argv[1]))})
        return 0
    from hompc.__main__ import main as cli

    return cli(["bench", *argv])


if __name__ == "__main__":
    sys.exit(main())
