"""Random hierarchies that stress a strict-priority solver.

Used by the property tests and by ``python -m hompc check``. A hierarchy is
described by a :class:`Spec` (number of variables, the kind of each level, a
seed); :func:`build` turns it into tasks. Kinds:

* ``eq``: 1-3 random equality rows; ``ineq``: 1-4 random inequality rows;
* ``both``: equalities and inequalities in one task;
* ``empty``: a task with zero rows;
* ``rank_deficient``: 2-4 equality rows of rank 1-2;
* ``conflict``: the rows of an earlier equality level with another target
  (an inequality level when there is none yet);
* ``contradictory``: ``c x <= d`` together with ``c x >= d + gap``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hompc.task import Task

__all__ = ["KINDS", "Spec", "build", "random_spec", "block_diagonal"]

KINDS = ("eq", "ineq", "both", "empty", "rank_deficient", "conflict", "contradictory")


@dataclass(frozen=True)
class Spec:
    """Structure of a random hierarchy; values come from ``seed``."""

    n: int
    kinds: tuple[str, ...]
    seed: int


def build(spec: Spec) -> list[Task]:
    """Make the tasks of ``spec``: one task per level, highest priority first."""
    rng = np.random.default_rng(spec.seed)
    n = spec.n
    tasks: list[Task] = []
    eq_pool: list[np.ndarray] = []
    for i, kind in enumerate(spec.kinds):
        name = f"L{i}:{kind}"
        if kind == "eq":
            A = rng.normal(size=(int(rng.integers(1, 4)), n))
            tasks.append(Task(A=A, b=rng.normal(scale=3, size=A.shape[0]), name=name))
        elif kind == "rank_deficient":
            rows, inner = int(rng.integers(2, 5)), int(rng.integers(1, max(2, min(n, 3))))
            A = rng.normal(size=(rows, inner)) @ rng.normal(size=(inner, n))
            tasks.append(Task(A=A, b=rng.normal(scale=3, size=rows), name=name))
        elif kind == "conflict" and eq_pool:
            # the same rows as an earlier equality level, with another target
            A = eq_pool[int(rng.integers(len(eq_pool)))]
            tasks.append(Task(A=A, b=rng.normal(scale=3, size=A.shape[0]), name=name))
        elif kind == "ineq" or kind == "conflict":
            C = rng.normal(size=(int(rng.integers(1, 5)), n))
            tasks.append(Task(C=C, d=rng.normal(scale=2, size=C.shape[0]), name=name))
        elif kind == "contradictory":
            # c x <= d together with c x >= d + gap: no x satisfies both
            c = rng.normal(size=(1, n))
            d = rng.normal(scale=2)
            gap = float(rng.uniform(0.5, 3))
            tasks.append(Task(C=np.vstack([c, -c]), d=np.array([d, -d - gap]), name=name))
        elif kind == "both":
            A = rng.normal(size=(int(rng.integers(1, 3)), n))
            C = rng.normal(size=(int(rng.integers(1, 4)), n))
            tasks.append(
                Task(
                    A=A, b=rng.normal(scale=3, size=A.shape[0]), C=C, d=rng.normal(scale=2, size=C.shape[0]), name=name
                )
            )
        elif kind == "empty":
            tasks.append(Task(A=np.zeros((0, n)), b=np.zeros(0), name=name))
        else:  # pragma: no cover - guarded by KINDS
            raise ValueError(kind)
        if tasks[-1].n_eq:
            eq_pool.append(np.asarray(tasks[-1].A))
    return tasks


def random_spec(rng: np.random.Generator, max_n: int = 8, max_levels: int = 20) -> Spec:
    """Draw a :class:`Spec` with 1..max_n variables and 1..max_levels levels."""
    n = int(rng.integers(1, max_n + 1))
    m = int(rng.integers(1, max_levels + 1))
    return Spec(n, tuple(str(k) for k in rng.choice(KINDS, size=m)), int(rng.integers(1 << 30)))


def block_diagonal(hierarchies: list[list[Task]], seed: int = 0) -> tuple[list[Task], list[dict]]:
    """One hierarchy made of independent ones (for the tests of :mod:`hompc.blocks`).

    Level ``p`` stacks level ``p`` of every hierarchy (a shorter hierarchy
    contributes no rows); the columns of all hierarchies are shuffled together
    and so are the rows of each level, so the blocks are not contiguous.

    Returns:
        ``(tasks, parts)``; ``parts[j]`` has ``"cols"`` (the columns of
        hierarchy ``j``) and, per level, ``"eq"`` / ``"ineq"`` row indices.
    """
    rng = np.random.default_rng(seed)
    sizes = [h[0].n for h in hierarchies]
    n = int(sum(sizes))
    perm = rng.permutation(n)
    parts = []
    start = 0
    for s in sizes:
        parts.append({"cols": np.sort(perm[start : start + s]), "eq": [], "ineq": []})
        start += s
    L = max(len(h) for h in hierarchies)
    tasks = []
    for p in range(L):
        As, bs, Cs, ds, owners_eq, owners_in = [], [], [], [], [], []
        for j, h in enumerate(hierarchies):
            if p >= len(h):
                continue
            t, cols = h[p], parts[j]["cols"]
            A = np.zeros((t.n_eq, n))
            A[:, cols] = t.A
            C = np.zeros((t.n_ineq, n))
            C[:, cols] = t.C
            As.append(A), bs.append(t.b), Cs.append(C), ds.append(t.d)
            owners_eq += [j] * t.n_eq
            owners_in += [j] * t.n_ineq
        A, b = np.vstack([np.zeros((0, n)), *As]), np.concatenate([np.zeros(0), *bs])
        C, d = np.vstack([np.zeros((0, n)), *Cs]), np.concatenate([np.zeros(0), *ds])
        pe, pi = rng.permutation(A.shape[0]), rng.permutation(C.shape[0])
        A, b, C, d = A[pe], b[pe], C[pi], d[pi]
        oe, oi = np.asarray(owners_eq, dtype=int)[pe], np.asarray(owners_in, dtype=int)[pi]
        for j, part in enumerate(parts):
            part["eq"].append(np.flatnonzero(oe == j))
            part["ineq"].append(np.flatnonzero(oi == j))
        tasks.append(Task(A=A, b=b, C=C, d=d, name=f"L{p}"))
    return tasks, parts
