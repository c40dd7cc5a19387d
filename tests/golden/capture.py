"""Capture the solver's golden set: hierarchies from every scenario and random ones, with the answers.

Run from the project root with the solver whose answers should become the reference::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python tests/golden/capture.py

It writes ``tests/golden/hierarchies.npz``: every level's stacked rows (dense, or CSR parts
for sparse rows), the solver options of each case, and what :func:`hompc.solve_hierarchical`
returned (``x`` and every field of every :class:`~hompc.LevelReport`). ``test_golden.py``
solves the same hierarchies again and requires the same answers (bit for bit, or to 1e-12).
The set was captured at commit 2c82798, before the solver was rebuilt as :mod:`hompc.hqp`'s
package of named steps (issue 13), on an "Intel(R) Xeon(R) Processor" machine (the CPU every
benchmark record of those sessions names; its BLAS kernel was not recorded).

**One reference per kind of machine.** The last bits of an answer depend on the CPU: OpenBLAS
picks its kernels by CPU, and numpy its SIMD loops, so sums are taken in another order. On an
AMD EPYC machine (OpenBLAS "Haswell" kernels, no AVX-512), 1,569 of the 4,240 arrays came out
bit-identical to the Intel capture; the rest differ by up to 8e-8 relative (ill-conditioned random
hierarchies, where ``sigma = 1e-6`` magnifies round-off), and 18 levels flipped between "closed
form" and "quadprog" (a held row within round-off of its margin). Counts matched everywhere. So
a machine can get its own reference, solved from the same hierarchies::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python tests/golden/capture.py --this-machine

writes ``tests/golden/answers-<key>.npz`` with this machine's answers and :func:`machine`.
``test_golden.py`` compares strictly with the reference of the machine it runs on, and across
machines (to ``CROSS_MACHINE_RTOL``) where it has none.
"""

from __future__ import annotations

import ctypes
import glob
import hashlib
import json
import os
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

#: The CPU of the machine the set in ``hierarchies.npz`` was captured on (see the module docstring).
CAPTURE_CPU = "Intel(R) Xeon(R) Processor"

#: Where a machine has no reference of its own: numbers to this (relative to ``max(1, |value|)``),
#: counts exactly, solver names free. Eight times the largest difference measured between two CPUs
#: (8.1e-8, see the module docstring) and the project's tolerance for "the same optimum".
CROSS_MACHINE_RTOL = 1e-6

#: The version of the solver's answers a reference holds. A change that moves the answers by
#: round-off (not a bug: the same optima) raises it. Only a reference of the current version is
#: compared strictly on its machine; an older one stays in the set and is used across machines
#: (``CROSS_MACHINE_RTOL``) until it is captured again on its kind of machine (``--this-machine``),
#: so such a change does not need every kind of machine at hand. 1: the answers of every
#: reference captured up to commit 26158f3 (a reference without a version is of version 1).
#: 2: the default backend's dense QPs solved by DAQP first, quadprog behind it.
ANSWERS_VERSION = 2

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


def machine() -> dict:
    """What decides the last bits of an answer here: the CPU, OpenBLAS's kernels, numpy's SIMD."""
    import numpy
    import scipy

    from hompc.bench.machine import _cpu_model  # what the benchmark records name the CPU by

    kernels = []
    for pkg in (numpy, scipy):
        for lib in sorted(glob.glob(os.path.dirname(pkg.__file__) + ".libs/libscipy_openblas*.so")):
            for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename"):
                fn = getattr(ctypes.CDLL(lib), symbol, None)
                if fn is not None:
                    fn.restype = ctypes.c_char_p
                    kernels.append(fn().decode())
                    break
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # a numpy without it: the CPU and the kernels still tell machines apart
        __cpu_features__ = {}
    simd = [f for f in ("AVX512_SKX", "AVX512F", "AVX2", "FMA3", "AVX") if __cpu_features__.get(f)]
    return {"cpu": _cpu_model(), "blas_kernels": sorted(set(kernels)), "simd": simd}


def machine_key(m: dict) -> str:
    """A short name of :func:`machine`'s answer, for the reference file."""
    return hashlib.sha256(json.dumps(m, sort_keys=True).encode()).hexdigest()[:10]


def references() -> list[dict]:
    """The stored references: ``{"machine", "label", "answers" (meta per case), "arrays"}``.

    The first is the set in ``hierarchies.npz`` (its machine: only ``CAPTURE_CPU`` is known); the
    others are the ``answers-*.npz`` files of :func:`capture_this_machine`.
    """
    meta, _, arrays = load_cases()
    refs = [
        {
            "machine": {"cpu": CAPTURE_CPU},
            "label": f"the capture at {meta['captured_at']} ({CAPTURE_CPU})",
            "answers": {c["index"]: c["answers"] for c in meta["hierarchies"]},
            "arrays": arrays,
            "version": int(meta.get("answers_version", 1)),
        }
    ]
    for path in sorted(HERE.glob("answers-*.npz")):
        stored = np.load(path, allow_pickle=False)
        info = json.loads(str(stored["meta"]))
        refs.append(
            {
                "machine": info["machine"],
                "label": f"{path.name} (captured at {info['captured_at']}, {info['machine']['cpu']})",
                "answers": {int(k): v for k, v in info["answers"].items()},
                "arrays": stored,
                "version": int(info.get("answers_version", 1)),
            }
        )
    return refs


def reference_for(here: dict, refs: list[dict]) -> dict | None:
    """The reference of the current ``ANSWERS_VERSION`` captured on this kind of machine: the same
    :func:`machine`, or for the first set (whose kernels were not recorded) the same CPU when no
    file matches. ``None`` if none (an older reference of this machine does not count)."""
    for ref in refs[1:]:
        if ref["machine"] == here:
            return ref if ref["version"] == ANSWERS_VERSION else None
    first = refs[0]
    return first if here["cpu"] == first["machine"]["cpu"] and first["version"] == ANSWERS_VERSION else None


def cross_reference(refs: list[dict]) -> dict:
    """What a machine without a reference of its own is compared with: a reference of the current
    version if there is one, else the first set."""
    return next((r for r in refs if r["version"] == ANSWERS_VERSION), refs[0])


def _solve_into(i: int, tasks, variants, arrays: dict) -> dict:
    """Case ``i`` solved with each of ``variants``: its numbers into ``arrays``, returns the rest
    (names, solvers, blocks) per variant."""
    from hompc import solve_hierarchical

    answers: dict = {}
    for v in variants:
        fresh_caches()
        answers[v] = {}
        for f, value in answer(solve_hierarchical(tasks, **VARIANTS[v])).items():
            if f in TEXT_FIELDS or f == "blocks":
                answers[v][f] = value
            else:
                arrays[f"h{i}.{v}.{f}"] = value
    return answers


def _revision() -> str:
    import subprocess

    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()


def capture_this_machine() -> Path:
    """Solve the stored hierarchies here and write this machine's reference ``answers-<key>.npz``."""
    _, cases, _ = load_cases()
    arrays: dict = {}
    answers = {c["index"]: _solve_into(c["index"], tasks, c["answers"], arrays) for c, tasks in cases}
    here = machine()
    info = {"machine": here, "captured_at": _revision(), "answers": answers, "answers_version": ANSWERS_VERSION}
    arrays["meta"] = np.asarray(json.dumps(info))
    path = HERE / f"answers-{machine_key(here)}.npz"
    np.savez_compressed(path, **arrays)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB) for {here}")
    return path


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
    if sys.argv[1:] == ["--this-machine"]:
        capture_this_machine()
        return 0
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
        levels = [t.name for t in tasks]
        answers = _solve_into(i, tasks, variants, arrays)
        meta["hierarchies"].append({"index": i, "source": source, "levels": levels, "answers": answers})
    meta["captured_at"] = _revision()
    meta["answers_version"] = ANSWERS_VERSION
    arrays["meta"] = np.asarray(json.dumps(meta))
    np.savez_compressed(OUT, **arrays)
    counts: dict = {}
    for c in meta["hierarchies"]:
        counts[c["source"]] = counts.get(c["source"], 0) + 1
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e6:.2f} MB): {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
