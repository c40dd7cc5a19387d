"""The dense QPs of the default backend: DAQP first, quadprog behind it in a child with a time limit.

quadprog has no iteration limit. On a degenerate level QP captured from the 50-robot mixed circle
swap (72 variables, 63 rows of lengths 0.05 to 1.4; ``tests/data/quadprog_cycling_qp.npz``) its
active set cycles without end. DAQP solves it; quadprog alone on it is cut off and reported.
"""

import os
import time
from pathlib import Path

import numpy as np
import pytest
import quadprog

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends import quadprog_backend as qb

CYCLING_QP = Path(__file__).parent / "data" / "quadprog_cycling_qp.npz"


def _cycling_qp():
    f = np.load(CYCLING_QP)
    return f["Q"], f["p"], f["C"], f["d"]


def _random_qp(seed: int, n: int = 12, mi: int = 20, me: int = 3):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n + 2, n))
    Q = M.T @ M + 1e-6 * np.eye(n)
    p = rng.normal(size=n) * 3
    G = rng.normal(size=(mi, n)) * rng.uniform(0.05, 2.0, size=(mi, 1))
    h = rng.uniform(0.0, 0.5, size=mi)
    E = rng.normal(size=(me, n))
    f = rng.normal(size=me) * 0.1
    return Q, p, G, h, E, f


def _quadprog_reference(Q, p, G, h, E, f):
    C = np.vstack([E, -G]).T
    b = np.concatenate([f, -h])
    return quadprog.solve_qp(0.5 * (Q + Q.T), -p, np.ascontiguousarray(C), b, E.shape[0])[0]


@pytest.mark.parametrize("seed", range(8))
def test_daqp_answers_with_quadprogs_optimum(seed):
    Q, p, G, h, E, f = _random_qp(seed)
    xi, solver = qb.dense_qp(Q, p, G, h, E, f)
    assert solver == "daqp"
    exact = _quadprog_reference(Q, p, G, h, E, f)
    np.testing.assert_allclose(xi, exact, rtol=0, atol=1e-8 * max(1.0, np.abs(exact).max()))
    assert np.max(G @ xi - h) <= 1e-9 and np.max(np.abs(E @ xi - f)) <= 1e-9


def test_the_qp_that_made_quadprog_cycle_is_solved_by_daqp():
    Q, p, C, d = _cycling_qp()
    xi, solver = qb.dense_qp(Q, p, C, d)
    assert solver == "daqp"
    assert np.max(C @ xi - d) <= 1e-9 * max(1.0, np.abs(d).max())
    # the optimum: the QP with its active rows as equalities has the same minimiser
    active = np.flatnonzero(d - C @ xi <= 1e-9 * np.maximum(1.0, np.abs(d)))
    n, m = Q.shape[0], active.size
    K = np.block([[0.5 * (Q + Q.T), C[active].T], [C[active], np.zeros((m, m))]])
    sol = np.linalg.lstsq(K, np.concatenate([-p, d[active]]), rcond=None)[0]
    np.testing.assert_allclose(sol[:n], xi, rtol=0, atol=1e-6 * max(1.0, np.abs(xi).max()))
    assert np.all(sol[n:] >= -1e-6)  # and its multipliers are those of an optimum


def test_quadprog_cycling_on_it_is_cut_off_and_reported():
    """quadprog alone on the captured QP does not finish: its child is killed at the limit."""
    Q, p, C, d = _cycling_qp()
    args = (0.5 * (Q + Q.T), -p, np.ascontiguousarray(-C.T), -d, 0)
    start = time.perf_counter()
    kind, message = qb._quadprog_limited(args, 1.0)
    assert time.perf_counter() - start < 10.0
    assert kind == "error" and "did not finish within 1 s" in message and "cycling" in message


def test_after_a_cut_off_the_next_quadprog_call_gets_a_new_worker():
    Q, p, C, d = _cycling_qp()
    kind, _ = qb._quadprog_limited((0.5 * (Q + Q.T), -p, np.ascontiguousarray(-C.T), -d, 0), 0.5)
    assert kind == "error" and qb._WORKER.pid is None  # the worker was killed
    kind, x = qb._quadprog_limited((np.eye(2), np.array([1.0, 2.0])), 5.0)
    assert kind == "x"
    np.testing.assert_array_equal(x, [1.0, 2.0])
    first = qb._WORKER.pid
    kind, message = qb._quadprog_limited((np.eye(1), np.zeros(1), np.array([[1.0, -1.0]]), np.ones(2), 0), 5.0)
    assert kind == "error" and "inconsistent" in message  # x >= 1 and x <= -1 (quadprog's own message)
    assert qb._WORKER.pid == first  # a refusal leaves the worker in place


def _quadprog_in_a_child() -> tuple[str, list, bool]:
    kind, x = qb._quadprog_limited((np.eye(2), np.array([3.0, -1.0])), 5.0)
    return kind, list(x), qb._WORKER.owner == os.getpid()


def test_a_forked_process_gets_its_own_worker():
    """A process forked after the worker started (e.g. a benchmark's pool) does not share it: its
    first call forks a worker of its own, and the parent's worker still answers."""
    import multiprocessing

    assert qb._quadprog_limited((np.eye(1), np.ones(1)), 5.0)[0] == "x"  # the parent's worker runs
    parent_worker = qb._WORKER.pid
    with multiprocessing.get_context("fork").Pool(1) as pool:
        kind, x, own = pool.apply(_quadprog_in_a_child)
    assert kind == "x" and x == [3.0, -1.0] and own
    assert qb._quadprog_limited((np.eye(1), np.ones(1)), 5.0)[0] == "x" and qb._WORKER.pid == parent_worker


def test_when_daqp_declines_quadprog_answers(monkeypatch):
    Q, p, G, h, E, f = _random_qp(3)
    monkeypatch.setattr(qb, "_daqp", lambda *args: (None, "daqp: declined (test)"))
    xi, solver = qb.dense_qp(Q, p, G, h, E, f)
    assert solver == "quadprog"
    np.testing.assert_array_equal(xi, _quadprog_reference(Q, p, G, h, E, f))  # the same call, in a child


def test_both_failing_is_an_error_that_names_both(monkeypatch):
    Q, p, C, d = _cycling_qp()
    monkeypatch.setattr(qb, "_daqp", lambda *args: (None, "daqp: declined (test)"))
    monkeypatch.setattr(qb, "quadprog_seconds", lambda n, m: 0.5)
    with pytest.raises(
        QPFailure,
        match=r"daqp: declined \(test\); quadprog: did not finish within 0.5 s.*n=72, 0 equalities, 63 inequalities",
    ):
        qb.dense_qp(Q, p, C, d)


def test_an_answer_beyond_a_short_rows_bound_goes_to_quadprog():
    """A level QP of the 20-robot mixed swap (4 variables, 16 rows): three held rows of norm 4e-9 bound
    x_0 from below. DAQP left them out of account: it violated them by only 4e-10, within the relative
    check, but lay 0.1 beyond their bounds, 13 % from the optimum. The distance check refuses it."""
    f = np.load(Path(__file__).parent / "data" / "short_rows_qp.npz")
    Q, p, A, u = f["Q"], f["p"], f["A"], f["u"]
    norms = np.linalg.norm(A, axis=1)
    assert norms.min() < 1e-8  # the short rows
    x, note = qb._daqp(0.5 * (Q + Q.T), p, np.ascontiguousarray(A), u, 0)
    assert x is None and "beyond it relative to max(1, |x|)" in note
    xi, solver = qb.dense_qp(Q, p, A, u)
    assert solver == "quadprog"
    exact = _quadprog_reference(Q, p, A, u, np.zeros((0, 4)), np.zeros(0))
    np.testing.assert_array_equal(xi, exact)
    assert np.max((A @ xi - u) / norms) <= 1e-9  # within 1e-9 of every bound, short rows too


def test_inconsistent_rows_are_infeasible_and_say_so():
    Q, p = np.eye(2), np.zeros(2)
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    h = np.array([-1.0, -1.0])  # x_0 <= -1 and x_0 >= 1
    with pytest.raises(
        QPInfeasible, match=r"daqp: exit flag -1 \(infeasible\).*quadprog: constraints are inconsistent"
    ):
        qb.dense_qp(Q, p, G, h)


def test_a_near_singular_hessian_goes_to_quadprog():
    """Eigenvalues of Q from 1e-12 to 1 (V-A2's weighted QP with sigma = 1e-12): DAQP refuses it
    (no proximal regularisation, whose answer was far off), quadprog answers."""
    rng = np.random.default_rng(1)
    U = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    Q = U @ np.diag([1e-12, 1e-12, 1e-3, 0.1, 0.5, 1.0]) @ U.T
    p = rng.normal(size=6)
    G, h = rng.normal(size=(4, 6)), rng.uniform(0.1, 1.0, size=4)
    E, f = rng.normal(size=(1, 6)), np.zeros(1)
    xi, solver = qb.dense_qp(Q, p, G, h, E, f)
    assert solver == "quadprog"
    np.testing.assert_array_equal(xi, _quadprog_reference(Q, p, G, h, E, f))


def test_the_backend_reports_who_answered():
    from hompc import solve_hierarchical
    from hompc.examples import planar_tasks

    sol = solve_hierarchical(planar_tasks(), backend="quadprog")
    assert {lev.solver for lev in sol.levels} <= {"", "closed form", "daqp", "quadprog"}
    assert "daqp" in {lev.solver for lev in sol.levels}
