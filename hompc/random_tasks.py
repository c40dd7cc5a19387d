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

__all__ = ["KINDS", "Spec", "build", "random_spec"]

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
