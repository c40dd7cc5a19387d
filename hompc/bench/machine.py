"""Where a measurement ran: machine, package versions, time stamp and peak memory of a process."""

from __future__ import annotations

import os
import platform
import resource
import time
from datetime import UTC, datetime
from pathlib import Path

#: Single-threaded BLAS in every process that measures (2 BLAS threads on 2 cores are slower).
THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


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


def source_revision() -> dict | None:
    """The git commit of the checkout this hompc was imported from, and whether tracked files differ.

    ``None`` outside a git checkout (an installed copy) or without git.
    """
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        diff = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "hompc"],
                              capture_output=True, text=True, timeout=10)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": head.stdout.strip(), "hompc_modified": bool(diff.stdout.strip())}


_REVISION = source_revision()  # read when the measuring process imports hompc.bench, not when it reports


REFERENCE_WORKLOAD = (
    "200 DAQP solves of a fixed 40-variable QP with 60 rows, 200 products of a fixed 80 x 800 "
    "sparse matrix with an 800 x 200 one, 200 SVDs of a fixed 30 x 30 matrix"
)
"""What :func:`host_reference` times: the kinds of call a crowded swap step makes, none of hompc's code."""


def host_reference(repeats: int = 5) -> dict:
    """How fast this host runs a fixed workload now (:data:`REFERENCE_WORKLOAD`), median of ``repeats`` [ms].

    The workload calls numpy, scipy and DAQP only, so it does not change when hompc does: two
    records with different references were measured on a host running at different speeds (a
    shared machine drifts by 1.5-3x between sessions), and their step times differ by that too.
    """
    import daqp
    import numpy as np
    import scipy.sparse as sp

    rng = np.random.default_rng(20261224)
    L = rng.standard_normal((40, 40))
    H = L @ L.T + 40.0 * np.eye(40)
    f = rng.standard_normal(40)
    A = rng.standard_normal((60, 40))
    upper = rng.uniform(0.1, 1.0, 60)
    lower = np.full(60, -1e30)
    sense = np.zeros(60, dtype=np.int32)
    S = sp.random_array((80, 800), density=0.005, format="csr", rng=rng)
    T = sp.random_array((800, 200), density=0.01, format="csr", rng=rng)
    D = rng.standard_normal((30, 30))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(200):
            daqp.solve(H, f, A, upper, lower, sense)
            _ = S @ T
            np.linalg.svd(D)
        times.append(time.perf_counter() - t0)
    return {"workload": REFERENCE_WORKLOAD, "ms": round(1e3 * float(np.median(times)), 2), "repeats": repeats}


def _meta() -> dict:
    return {"machine": machine_info(), "versions": package_versions(), "source": _REVISION, "measured_at": _now()}
