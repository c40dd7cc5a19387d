"""Random hierarchies for the property tests (shared by several test modules)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hompc import Task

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
                Task(A=A, b=rng.normal(scale=3, size=A.shape[0]), C=C, d=rng.normal(scale=2, size=C.shape[0]), name=name)
            )
        elif kind == "empty":
            tasks.append(Task(A=np.zeros((0, n)), b=np.zeros(0), name=name))
        else:  # pragma: no cover - guarded by KINDS
            raise ValueError(kind)
        if tasks[-1].n_eq:
            eq_pool.append(np.asarray(tasks[-1].A))
    return tasks
