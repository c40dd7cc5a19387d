"""Running benchmark cases: each in a fresh process, spread over joblib workers or a Dask cluster.

The parent side (:func:`run_case`, :func:`sweep`) starts ``python -m hompc.bench
_case JSON`` and reads the JSON lines the child prints with :func:`_emit`.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence

from hompc.bench.machine import THREAD_ENV, _peak_rss_mb_of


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
    cases: Sequence[dict],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    budget_s=None,
    on_result: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run ``cases`` with :func:`run_case`, in parallel: joblib processes, or a Dask cluster.

    Args:
        cases: case descriptions (JSON-able dicts with a ``"kind"``).
        workers: joblib worker processes (default: the number of cores); with a
            scheduler, the number of tasks in flight (default: all).
        scheduler: address of a ``dask.distributed`` scheduler (``tcp://host:8786``);
            the same joblib code then runs on the cluster's workers.
        budget_s: per-case time budget, or ``None``.
        on_result: called with each output as soon as its case ends (in the order they end),
            e.g. to save finished cases while others still run.

    Returns:
        The outputs of :func:`run_case`, in the order of ``cases``.
    """
    import joblib

    for key, value in THREAD_ENV.items():  # worker processes inherit these
        os.environ[key] = value
    if on_result is not None:
        return _sweep_as_they_end(cases, workers, scheduler, budget_s, on_result)
    jobs = [joblib.delayed(run_case)(case, budget_s) for case in cases]
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler), joblib.parallel_config(backend="dask"):
            return list(joblib.Parallel(n_jobs=workers or -1)(jobs))
    n_jobs = workers or os.cpu_count() or 1
    # threads are enough: each case is its own process, the worker only waits for it
    return list(joblib.Parallel(n_jobs=n_jobs, prefer="threads")(jobs))


def _indexed_case(index: int, case: dict, budget_s) -> tuple[int, dict]:
    return index, run_case(case, budget_s)


def _sweep_as_they_end(cases, workers, scheduler, budget_s, on_result) -> list[dict]:
    """:func:`sweep` that hands each output to ``on_result`` when its case ends."""
    import joblib

    jobs = [joblib.delayed(_indexed_case)(i, case, budget_s) for i, case in enumerate(cases)]
    outs: list = [None] * len(cases)

    def collect(results) -> list[dict]:
        for i, out in results:
            outs[i] = out
            on_result(out)
        return outs

    if scheduler:
        from dask.distributed import Client

        with Client(scheduler), joblib.parallel_config(backend="dask"):
            return collect(joblib.Parallel(n_jobs=workers or -1, return_as="generator_unordered")(jobs))
    n_jobs = workers or os.cpu_count() or 1
    return collect(joblib.Parallel(n_jobs=n_jobs, prefer="threads", return_as="generator_unordered")(jobs))


#: When this module was imported (a child's imports come before it; they count against the budget too).
_PROCESS_START_S = time.perf_counter()


def _emit(obj: dict) -> None:
    print(json.dumps(obj), flush=True)
