"""Capture the solver's golden set: hierarchies from every scenario and random ones, with the answers.

Run from the project root with the solver whose answers should become the reference::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python tests/golden/capture.py

It writes ``tests/golden/hierarchies.npz``: every level's stacked rows (dense, or CSR parts
for sparse rows), the solver options of each case, and what :func:`hompc.solve_hierarchical`
returned (``x`` and every field of every :class:`~hompc.LevelReport`). ``test_golden.py``
solves the same hierarchies again and requires the same answers (bit for bit, or to 1e-12).
The set was captured at commit 2c82798, before the solver was rebuilt as :mod:`hompc.hqp`'s
package of named steps (issue 13).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp

HERE = Path(__file__).resolve().parent
OUT = HERE / "hierarchies.npz"

#: Report fields compared: numbers (exactly or to 1e-12), counts and names exactly.
FLOAT_FIELDS = (
    "eq_residual",
    "ineq_violation",
    "eq_residual_at_level",
    "ineq_violation_at_level",
    "drift_bound",
    "hold_tolerance",
)
INT_FIELDS = ("rank", "nullspace_dim", "held_rows", "dropped_rows", "n_eq", "n_ineq")
TEXT_FIELDS = ("name", "solver")

#: Solver settings of the cases: every hierarchy with the defaults; random ones also without
#: shortcuts and without the block split (the reference paths).
VARIANTS = {
    "default": {},
    "no-fast-paths": {"fast_paths": False},
    "no-split": {"split": False},
}


def hierarchies() -> list[tuple[str, list]]:
    """``[(source, stacked level tasks), ...]`` of the golden set."""
    from hompc.bench import MPC_SETS, capture_hierarchies, problem_set, scenario_controller
    from hompc.random_tasks import block_diagonal, build, random_spec
    from hompc.task import as_levels

    out = []
    for name in MPC_SETS:
        sets = problem_set(name)
        if name == "mpc coverage 20 omni":
            sets = sets[::5]  # dense 320-column levels: a few are enough (and keep the file small)
        for levels, _weights in sets:
            out.append((name, [lev.stacked() for lev in as_levels(levels)]))
    # Fig. 7's path: sparse rows of a larger omnidirectional fleet, one batched group per level
    mpc, states = scenario_controller("coverage-omni-60")
    for levels, _weights in capture_hierarchies(mpc, states, steps=4, every=2):
        out.append(("mpc coverage 60 omni", [lev.stacked() for lev in as_levels(levels)]))
    for levels, _ in problem_set("examples"):
        out.append(("examples", [lev.stacked() for lev in as_levels(levels)]))
    for levels, _ in problem_set("random", cases=120, seed=7):
        out.append(("random", [lev.stacked() for lev in as_levels(levels)]))
    rng = np.random.default_rng(11)
    for case in range(40):
        spec = random_spec(rng, max_n=6, max_levels=8)
        copies = [build(spec) for _ in range(int(rng.integers(1, 5)))]
        # perturbed targets: equal shapes, different numbers (one batched group, ranks may split)
        hs = []
        for tasks in copies:
            hs.append([_perturbed(t, rng) for t in tasks])
        hs += [build(random_spec(rng, max_n=5, max_levels=6)) for _ in range(int(rng.integers(0, 3)))]
        tasks, _ = block_diagonal(_padded(hs), seed=case)
        out.append(("blocks", [lev.stacked() for lev in as_levels(tasks)]))
    return out


def _perturbed(t, rng):
    from hompc import Task

    return Task(A=t.A, b=t.b + rng.normal(size=t.n_eq), C=t.C, d=t.d + rng.normal(size=t.n_ineq), name=t.name)


def _padded(hs):
    """Give every hierarchy the same number of levels (empty tasks at the end), as block_diagonal needs."""
    from hompc import Task

    L = max(len(h) for h in hs)
    out = []
    for h in hs:
        n = h[0].n
        out.append(list(h) + [Task(A=np.zeros((0, n)), b=np.zeros(0), name=f"pad {j}") for j in range(len(h), L)])
    return out


def _put_matrix(arrays: dict, key: str, M) -> None:
    if sp.issparse(M):
        M = sp.csr_array(M)
        arrays[key + ".data"] = M.data
        arrays[key + ".indices"] = M.indices
        arrays[key + ".indptr"] = M.indptr
        arrays[key + ".shape"] = np.asarray(M.shape)
    else:
        arrays[key] = np.asarray(M)


def get_matrix(arrays, key: str):
    """A level matrix back from the set: dense, or the CSR array it was."""
    if key in arrays:
        return arrays[key]
    shape = tuple(int(v) for v in arrays[key + ".shape"])
    return sp.csr_array((arrays[key + ".data"], arrays[key + ".indices"], arrays[key + ".indptr"]), shape=shape)


def load_cases(path: Path = OUT):
    """``[(case meta, level tasks), ...]`` and the stored arrays (answers included)."""
    from hompc import Task

    arrays = np.load(path, allow_pickle=False)
    meta = json.loads(str(arrays["meta"]))
    cases = []
    for c in meta["hierarchies"]:
        tasks = []
        for j, name in enumerate(c["levels"]):
            key = f"h{c['index']}.l{j}"
            tasks.append(
                Task(
                    A=get_matrix(arrays, key + ".A"),
                    b=arrays[key + ".b"],
                    C=get_matrix(arrays, key + ".C"),
                    d=arrays[key + ".d"],
                    name=name,
                )
            )
        cases.append((c, tasks))
    return meta, cases, arrays


def fresh_caches() -> None:
    """Forget what earlier solves left behind (the last block split, first-level factors).

    Those caches only save work, but a kept split may be coarser than a fresh search finds
    (still exact, not bit for bit the same numbers), so each case starts from empty caches.
    """
    import hompc.blocks
    import hompc.hqp.nullspace

    hompc.blocks._CACHE.clear()
    hompc.hqp.nullspace.FIRST_LEVEL_CACHE.clear()


def answer(sol) -> dict:
    """What the golden set keeps of a solution."""
    levels = sol.levels
    out = {"x": np.asarray(sol.x), "blocks": sol.blocks, "x_global": np.array([r.x_global for r in levels])}
    for f in FLOAT_FIELDS:
        out[f] = np.array([float(getattr(r, f)) for r in levels])
    for f in INT_FIELDS:
        out[f] = np.array([int(getattr(r, f)) for r in levels])
    for f in TEXT_FIELDS:
        out[f] = [str(getattr(r, f)) for r in levels]
    return out


def main() -> int:
    from hompc import solve_hierarchical

    arrays: dict = {}
    meta = {"hierarchies": [], "variants": VARIANTS}
    for i, (source, tasks) in enumerate(hierarchies()):
        for j, t in enumerate(tasks):
            key = f"h{i}.l{j}"
            _put_matrix(arrays, key + ".A", t.A)
            arrays[key + ".b"] = t.b
            _put_matrix(arrays, key + ".C", t.C)
            arrays[key + ".d"] = t.d
        variants = list(VARIANTS) if source in ("random", "blocks", "examples") else ["default"]
        entry = {"index": i, "source": source, "levels": [t.name for t in tasks], "answers": {}}
        for v in variants:
            fresh_caches()
            sol = solve_hierarchical(tasks, **VARIANTS[v])
            ans = answer(sol)
            for f, value in ans.items():
                if f in TEXT_FIELDS or f == "blocks":
                    entry["answers"].setdefault(v, {})[f] = value
                else:
                    arrays[f"h{i}.{v}.{f}"] = value
            entry["answers"].setdefault(v, {})
        meta["hierarchies"].append(entry)
    import subprocess

    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    meta["captured_at"] = rev
    arrays["meta"] = np.asarray(json.dumps(meta))
    np.savez_compressed(OUT, **arrays)
    counts: dict = {}
    for c in meta["hierarchies"]:
        counts[c["source"]] = counts.get(c["source"], 0) + 1
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e6:.2f} MB): {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
