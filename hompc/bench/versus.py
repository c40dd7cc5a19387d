"""``python -m hompc bench versus --against REV``: this checkout's solver beside another commit's.

This machine's speed drifts between sessions: the same code can step 40% slower an hour later.
So two records taken at different times do not show what a change to the solver gained. This
benchmark runs both sides at the same time instead, one process per core: the checkout that
imports this module, as it is on disk (uncommitted changes included), and the commit ``REV`` of
its git repository, checked out into a temporary worktree (removed afterwards). Each process
runs the closed loop of the circle swap (:mod:`hompc.scenarios.circle_swap`, hierarchical, the
plain loop of ``mpc.step`` and ``plant_step``, no events) and times every ``mpc.step`` by CPU
time (``time.process_time``), with ``OPENBLAS_NUM_THREADS=1``. ``REV`` must have the same
scenario API (``Parameters``, ``build``, ``initial_states`` and :func:`hompc.sim.plant_step`).

One record per case: ``n_r``, ``fleet``, ``steps``, ``repeats``, ``pinned``, ``against_rev`` and
``against_commit``, and per side (``this``, ``against``) the median, p95 and max CPU ms per step
(medians over the repeats, each repeat under ``runs``) and the file its ``hompc`` was imported
from. Run with the same commit on both sides, this machine showed p95 ratios of 0.85 and 1.04:
differences within about 15% are noise.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from hompc.errors import HompcError

__all__ = ["bench_versus", "DRIVER"]

#: The closed loop each side runs: ``python -c DRIVER N FLEET STEPS`` (``STEPS`` 0: the whole run).
DRIVER = r"""
import json, sys, time
import hompc
from hompc.scenarios import circle_swap as cs
from hompc.sim import plant_step
n, fleet, steps = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
p = cs.Parameters(n_robots=n, fleet=fleet)
mpc, _ = cs.build("hierarchical", 10.0, p)
states = cs.initial_states(p, list(mpc.fleet))
mpc.reset()
cpu = []
for k in range(steps if steps > 0 else int(round(p.duration / mpc.dt))):
    t0 = time.process_time()
    res = mpc.step(states, time=k * mpc.dt)
    cpu.append(time.process_time() - t0)
    states = plant_step(mpc, states, res.inputs, p.substeps)
print(json.dumps({"file": hompc.__file__, "cpu_s": cpu}))
"""


def _git(root: Path, *args: str) -> str:
    out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise HompcError(f"bench versus: git {' '.join(args)} failed in {root}: {out.stderr.strip()}")
    return out.stdout.strip()


def _side(tree: Path, n: int, fleet: str, steps: int, core: int | None = None) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-c", DRIVER, str(n), fleet, str(steps)]
    if core is not None:
        cmd = ["taskset", "-c", str(core), *cmd]
    return subprocess.Popen(cmd, env=env, cwd=str(tree), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _summary(proc: subprocess.Popen, out: str, err: str, tree: Path, label: str) -> dict:
    if proc.returncode != 0:
        raise HompcError(f"bench versus: the {label} side ({tree}) failed:\n{err.strip()[-2000:]}")
    result = json.loads(out.strip().splitlines()[-1])
    if not Path(result["file"]).resolve().is_relative_to(tree.resolve()):
        raise HompcError(f"bench versus: the {label} side imported hompc from {result['file']}, not from {tree}")
    ms = 1e3 * np.asarray(result["cpu_s"])
    return {
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "hompc_file": result["file"],
    }


def bench_versus(against: str, cases, steps: int = 0, repeats: int = 1) -> list[dict]:
    """Run every ``(n_r, fleet)`` of ``cases`` on both sides at once, ``repeats`` times; the records.

    With ``taskset`` and two cores or more, each side is pinned to a core, and the sides swap
    cores from one repeat to the next (the cores of a shared machine need not be equally fast).
    Each statistic of a side is the median over the repeats (see the module docstring).
    """
    if repeats < 1:
        raise HompcError(f"bench versus: repeats must be >= 1, got {repeats}")
    pin = shutil.which("taskset") is not None and (os.cpu_count() or 1) >= 2
    root = Path(__file__).resolve().parents[2]
    top = Path(_git(root, "rev-parse", "--show-toplevel"))
    commit = _git(top, "rev-parse", "--verify", f"{against}^{{commit}}")
    records = []
    with tempfile.TemporaryDirectory(prefix="hompc-versus-") as tmp:
        tree = Path(tmp) / "against"
        _git(top, "worktree", "add", "--detach", str(tree), commit)
        try:
            for n, fleet in cases:
                runs: dict = {"this": [], "against": []}
                for r in range(repeats):
                    cores = ((0, 1) if r % 2 == 0 else (1, 0)) if pin else (None, None)
                    procs = {
                        "this": (_side(top, n, fleet, steps, cores[0]), top),
                        "against": (_side(tree, n, fleet, steps, cores[1]), tree),
                    }
                    outputs = {label: proc.communicate() for label, (proc, _) in procs.items()}  # both end first
                    for label, (proc, where) in procs.items():
                        runs[label].append(_summary(proc, *outputs[label], where, label))
                rec = {"n_r": int(n), "fleet": fleet, "steps": int(steps), "repeats": repeats, "pinned": pin}
                rec.update(against_rev=against, against_commit=commit)
                for label, sides in runs.items():
                    rec[label] = {k: float(np.median([s[k] for s in sides])) for k in ("median_ms", "p95_ms", "max_ms")}
                    rec[label]["hompc_file"] = sides[0]["hompc_file"]
                    rec[label]["runs"] = sides
                records.append(rec)
        finally:
            _git(top, "worktree", "remove", "--force", str(tree))
    return records


def format_versus(records: list[dict]) -> str:
    """The records as a plain-text table (CPU ms per step, this checkout / the other commit)."""
    head = f"{'fleet':<6} {'N':>4} {'median ms':>16} {'p95 ms':>18} {'max ms':>18} {'p95 ratio':>9}"
    lines = [head, "-" * len(head)]
    for r in records:
        a, b = r["this"], r["against"]
        lines.append(
            f"{r['fleet']:<6} {r['n_r']:>4} {a['median_ms']:>7.1f} / {b['median_ms']:<7.1f}"
            f" {a['p95_ms']:>8.1f} / {b['p95_ms']:<8.1f} {a['max_ms']:>8.1f} / {b['max_ms']:<8.1f}"
            f" {a['p95_ms'] / b['p95_ms']:>9.2f}"
        )
    if records:
        r = records[0]
        rev = f"{r['against_rev']} ({r['against_commit'][:7]})"
        lines.append(f"this checkout / {rev}: both at once, CPU time per mpc.step")
    return "\n".join(lines)
