"""The level QP by constraint generation (hompc.hqp.level_qp.relaxed): the optimum of the full QP.

The relaxed QP starts from a few rows and adds the ones its answer violates.
These tests compare it with the full QP (every row, the reference path) and
with cvxpy, on random levels and on one built so that the first working set
misses a row the optimum needs.
"""

import numpy as np
import pytest

from hompc import Task, solve_hierarchical
from hompc.check import level_disagreement
from hompc.hqp import level_qp


def _full_qp_only(monkeypatch):
    full = level_qp.full
    monkeypatch.setattr(
        level_qp,
        "relaxed",
        lambda i, A, b, C, d, x, N, hc, hb, keep, opts, *extra: full(i, A, b, C, d, x, N, hc, hb, keep, opts),
    )


def _random_levels(seed, n=12):
    rng = np.random.default_rng(seed)
    box = Task(C=np.vstack([np.eye(n), -np.eye(n)]), d=rng.uniform(0.2, 2.0, 2 * n), name="box")
    cuts = Task(C=rng.normal(size=(40, n)), d=rng.uniform(0.5, 3.0, 40), name="cuts")
    goal = Task(A=rng.normal(size=(n // 2, n)), b=3.0 * rng.normal(size=n // 2), name="goal")
    reach = Task(C=-np.eye(n)[:3], d=-np.ones(3), name="reach")  # x_0..2 >= 1: may lie beyond the box
    last = Task(A=np.eye(n), b=rng.normal(size=n), name="last")
    return [box, cuts, goal, reach, last]


@pytest.mark.parametrize("seed", range(8))
def test_relaxed_level_qp_equals_the_full_qp(seed, monkeypatch):
    levels = _random_levels(seed)
    relaxed = solve_hierarchical(levels)
    relaxed.check_priority()
    ref = solve_hierarchical(levels, backend="cvxpy", fast_paths=False)
    assert level_disagreement(relaxed, ref) <= 1e-6
    _full_qp_only(monkeypatch)
    whole = solve_hierarchical(levels)
    np.testing.assert_allclose(relaxed.x, whole.x, atol=1e-9)


def _capped_goal(n=12):
    far = Task(C=np.vstack([np.eye(n), -np.eye(n)]), d=np.full(2 * n, 10.0), name="far box")  # never active
    cap = np.zeros((2, n))
    cap[0, 0] = 1.0
    cap[1, [0, 1]] = [-1.0, 1.0]
    caps = Task(C=cap, d=np.array([0.3, 1.0]), name="caps")
    goal = Task(A=np.r_[1.0, 1.0, np.zeros(n - 2)][None], b=np.array([5.0]), name="goal")
    return [far, caps, goal]


@pytest.mark.parametrize("backend", ["quadprog", "cvxpy"])
def test_rows_the_first_answer_violates_join_the_working_set(backend, monkeypatch):
    """x_0 <= 0.3 is seeded (the closed form breaks it); x_1 - x_0 <= 1 is not, but the first answer breaks it.

    The default backend answers the rounds of an equality level directly (``equality_level_qp``),
    other backends through the general level QP (``full``): both paths are watched.
    """
    levels = _capped_goal()
    rounds = []
    general, direct = level_qp.full, level_qp.equality_level_qp

    def spy_general(i, A, b, C, d, x, N, held_C, held_bound, keep, opts):
        if i == 2:
            rounds.append(held_C[keep].tolist())
        return general(i, A, b, C, d, x, N, held_C, held_bound, keep, opts)

    def spy_direct(AN, res, WN, lim, Wx, sigma):
        rounds.append(WN.tolist())  # W N = W here: no equality level above, N = I
        return direct(AN, res, WN, lim, Wx, sigma)

    monkeypatch.setattr(level_qp, "full", spy_general)
    monkeypatch.setattr(level_qp, "equality_level_qp", spy_direct)
    sol = solve_hierarchical(levels, backend=backend)
    cap = levels[1].C.tolist()
    assert rounds == [[cap[0]], cap]  # the x_0 cap first, then also the cap on x_1 - x_0
    np.testing.assert_allclose(sol.x[:2], [0.3, 1.3], atol=1e-6)
    ref = solve_hierarchical(levels, backend="cvxpy", fast_paths=False)
    assert level_disagreement(sol, ref) <= 1e-6


def test_a_working_set_with_most_rows_solves_the_full_qp(monkeypatch):
    """When the start set holds more than half the rows, the full QP is solved at once (one call)."""
    n = 4
    box = Task(C=np.eye(n), d=np.full(n, 0.1), name="caps")
    goal = Task(A=np.eye(n), b=np.full(n, 5.0), name="goal")  # the closed form breaks every cap
    calls = []
    full = level_qp.full

    def spy(i, A, b, C, d, x, N, held_C, held_bound, keep, opts):
        calls.append(int(np.count_nonzero(keep)))
        return full(i, A, b, C, d, x, N, held_C, held_bound, keep, opts)

    monkeypatch.setattr(level_qp, "full", spy)
    monkeypatch.setattr(level_qp, "equality_level_qp", None)  # never called here
    sol = solve_hierarchical([box, goal])
    assert calls == [n]
    np.testing.assert_allclose(sol.x, 0.1, atol=1e-6)


def test_a_failed_round_falls_back_to_the_full_qp(monkeypatch):
    """A working-set QP that fails is not the last word: the full QP is solved, and its failure would raise."""
    from hompc.errors import SolverError

    levels = _random_levels(2)
    expected = solve_hierarchical(levels)
    full = level_qp.full
    seen = []

    def flaky(i, A, b, C, d, x, N, held_C, held_bound, keep, opts):
        seen.append(bool(np.all(keep)) and C.shape[0] == levels[i].n_ineq)
        if not seen[-1]:
            raise SolverError("working set trouble", level=i, tasks=("x",), backend="quadprog")
        return full(i, A, b, C, d, x, N, held_C, held_bound, keep, opts)

    monkeypatch.setattr(level_qp, "full", flaky)
    monkeypatch.setattr(
        level_qp, "equality_level_qp", lambda *args: (None, "")
    )  # the dense solvers "refuse" every round
    sol = solve_hierarchical(levels)
    assert False in seen  # some round ran on a working set and failed
    np.testing.assert_allclose(sol.x, expected.x, atol=1e-9)
