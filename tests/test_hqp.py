"""Strict-priority solver and weighted baseline: worked examples and error paths."""

import numpy as np
import pytest

from hompc import InfeasibleError, Level, SolverError, Task, TaskError, solve_hierarchical, solve_weighted
from hompc.backends import QPFailure, available_backends
from hompc.check import level_disagreement
from hompc.examples import planar_tasks, zero_margin_tasks
from hompc.qp import LevelProblem, level_qp_matrices

BACKENDS = ["quadprog", "cvxpy"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_planar_example_ends_on_the_wall(backend):
    """Wall above line above goal: the point ends at (1, 3), the wall's corner with the line."""
    sol = solve_hierarchical(planar_tasks(), backend=backend)
    # sigma = 1e-6 in eq. (9) shifts the answer by O(sigma): the line residual is 3e-6.
    np.testing.assert_allclose(sol.x, [1.0, 3.0], atol=1e-5)
    assert [r.nullspace_dim for r in sol.levels] == [2, 1, 0]
    assert [r.rank for r in sol.levels] == [0, 1, 1]
    assert sol.levels[0].ineq_violation < 1e-8
    assert sol.levels[1].eq_residual < 1e-5
    assert sol.levels[2].eq_residual == pytest.approx(np.hypot(2.0, 1.0), abs=1e-5)


def test_sigma_effect_shrinks_linearly():
    """The regulariser of eq. (9) biases a satisfiable equality by an amount proportional to sigma."""
    res = [solve_hierarchical(planar_tasks(), sigma=s).levels[1].eq_residual for s in (1e-4, 1e-6, 1e-8)]
    assert res[0] > res[1] > res[2]
    assert res[0] / res[1] == pytest.approx(100, rel=0.05)
    assert res[1] / res[2] == pytest.approx(100, rel=0.05)


@pytest.mark.parametrize("backend", BACKENDS)
def test_lower_equality_cannot_move_higher_equality(backend):
    """x = 1 above x = 2: the lower task is left with residual exactly 1."""
    hi = Task(A=[[1.0, 0.0]], b=[1.0], name="x=1")
    lo = Task(A=[[1.0, 0.0]], b=[2.0], name="x=2")
    sol = solve_hierarchical([hi, lo], backend=backend)
    assert sol.x[0] == pytest.approx(1.0, abs=1e-6)
    assert sol.levels[1].eq_residual == pytest.approx(1.0, abs=1e-6)
    assert sol.levels[1].nullspace_dim == 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_contradictory_inequalities_split_the_violation(backend):
    """x <= 0 and x >= 1 at one level: the slacks split the violation, x = 1/(2 + sigma)."""
    pair = Task(C=[[1.0], [-1.0]], d=[0.0, -1.0], name="pair")
    pull = Task(A=[[1.0]], b=[5.0], name="x=5")
    sigma = 1e-6
    sol = solve_hierarchical([pair, pull], backend=backend, sigma=sigma)
    # min mu1^2 + mu2^2 + sigma x^2 with mu1 = x, mu2 = 1 - x
    x_star = 1.0 / (2.0 + sigma)
    assert sol.x[0] == pytest.approx(x_star, abs=1e-8)
    np.testing.assert_allclose(sol.levels[0].slack, [x_star, 1 - x_star], atol=1e-8)
    assert sol.levels[1].eq_residual == pytest.approx(5 - x_star, abs=1e-8)


def test_same_level_tasks_trade_off_by_weight():
    """Two goals sharing a level with weights 2 and 1 meet at the weighted mean (w^2 = 4 : 1)."""
    a = Task(A=np.eye(2), b=[0.0, 0.0], name="a")
    b = Task(A=np.eye(2), b=[5.0, 0.0], name="b")
    sol = solve_hierarchical([Level((a, b), weights=(2.0, 1.0))])
    np.testing.assert_allclose(sol.x, [1.0, 0.0], atol=1e-5)


def test_level_report_slack_is_actual_violation():
    """The reported slack is max(Cx - d, 0) at the final solution; sigma leaves sigma/(2+sigma) of it."""
    t = Task(C=[[1.0, 1.0], [1.0, -1.0]], d=[-1.0, 3.0], name="two rows")
    sol = solve_hierarchical([t, Task(A=np.eye(2), b=[4.0, 4.0], name="goal")], sigma=1e-6)
    np.testing.assert_allclose(sol.levels[0].slack, t.ineq_violation(sol.x))
    # min (c.z + 1)^2 + sigma ||z||^2 with c = (1, 1) leaves c.z + 1 = sigma / (2 + sigma);
    # the goal below may then use the hold tolerance (1e-9 by default) and no more.
    expected = 1e-6 / (2 + 1e-6)
    assert expected - 1e-12 <= sol.levels[0].slack[0] <= expected + 1e-9 + 1e-12
    assert sol.levels[0].slack[1] == 0.0


def test_eq10_erratum_gradient_uses_A_xbar():
    """p_p of eq. (10) is the gradient of 1/2||A(x_bar + N z) - b||^2 at z = 0 (A x_bar, not A^T x_bar)."""
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(2, 4)), rng.normal(size=2)
    N = np.linalg.qr(rng.normal(size=(4, 3)))[0]
    x_bar = rng.normal(size=4)
    prob = LevelProblem(
        A=A, b=b, C=np.zeros((0, 4)), d=np.zeros(0), x_bar=x_bar, N=N,
        C_held=np.zeros((0, 4)), held_bound=np.zeros(0), sigma=1e-6,
    )  # fmt: skip
    _, p, _, _ = level_qp_matrices(prob)

    def cost(z):
        return 0.5 * np.sum((A @ (x_bar + N @ z) - b) ** 2)

    h = 1e-6
    fd = np.array([(cost(h * e) - cost(-h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(p, fd, rtol=1e-6, atol=1e-8)


def test_zero_margin_trap_is_real_and_avoided(monkeypatch):
    """With no hold margin quadprog rejects some held rows as inconsistent; the default guards never fail.

    DAQP, the default backend's first solver, accepts rows to its primal tolerance and does not
    fall in this trap; with DAQP declining every QP, quadprog alone decides, as it did before DAQP.
    """
    from hompc.backends import quadprog_backend

    angles = np.arange(120.0, 140.0, 0.25)
    for a in angles[::8]:  # DAQP: no trap, and the guarded run agrees
        tasks = zero_margin_tasks(a)
        bare = solve_hierarchical(tasks, hold_tolerance=0.0, drop_tolerance=-1.0)
        assert level_disagreement(bare, solve_hierarchical(tasks)) < 1e-6
    monkeypatch.setattr(quadprog_backend, "_daqp", lambda *args: (None, "daqp: declined (test)"))
    trapped = 0
    for a in angles:
        tasks = zero_margin_tasks(a)
        try:
            solve_hierarchical(tasks, hold_tolerance=0.0, drop_tolerance=-1.0)
        except SolverError as exc:
            trapped += 1
            assert "level 1" in str(exc) and "'x = y'" in str(exc) and "inconsistent" in str(exc)
        sol = solve_hierarchical(tasks)
        assert sol.priority_drift() < 1e-6
    assert trapped >= 3, f"expected the zero-margin trap on several angles, saw {trapped}"


class _Failing:
    name = "failing"

    def solve_level(self, prob):
        raise QPFailure("synthetic failure")


class _NaN:
    name = "nan"

    def solve_level(self, prob):
        return np.full(prob.nz, np.nan), np.zeros(prob.k)


class _Cheater:
    """Ignores the held rows: jumps straight to the unconstrained least-squares point."""

    name = "cheater"

    def solve_level(self, prob):
        AN = prob.A @ prob.N
        if AN.shape[0] == 0:
            return np.zeros(prob.nz), np.zeros(prob.k)
        z = np.linalg.lstsq(AN, prob.b - prob.A @ prob.x_bar, rcond=None)[0]
        return z, np.zeros(prob.k)


def test_backend_failure_names_level_and_task():
    """A backend exception becomes a SolverError that names the level, the task and the backend."""
    # level 0 (the wall) needs no QP: the origin satisfies it; level 1 is the first QP
    with pytest.raises(SolverError, match=r"level 1; tasks 'line x\+y=4'; backend 'failing'.*synthetic failure"):
        solve_hierarchical(planar_tasks(), backend=_Failing())


def test_satisfied_inequality_level_needs_no_qp():
    """A level of inequalities already met by x_bar keeps x_p = 0 without calling the backend."""
    sol = solve_hierarchical(planar_tasks(), backend="quadprog")
    assert sol.levels[0].solver == "" and np.all(sol.levels[0].x_partial == 0)
    assert sol.levels[1].solver == "daqp"  # the default backend's first dense solver


def test_non_finite_answer_is_an_error():
    """A backend returning NaN is caught, not propagated into x."""
    with pytest.raises(SolverError, match="non-finite"):
        solve_hierarchical(planar_tasks(), backend=_NaN())


def test_answer_that_breaks_priority_is_refused():
    """If a backend ignores the held rows, the solver raises instead of returning a degraded answer."""
    with pytest.raises(SolverError, match=r"level 1.*held higher-priority inequality \(level 0"):
        solve_hierarchical(planar_tasks(), backend=_Cheater())


def test_unknown_backend_lists_the_available_ones():
    """An unknown backend name is a ValueError listing the registered names."""
    with pytest.raises(ValueError, match="available: " + ", ".join(available_backends())):
        solve_hierarchical(planar_tasks(), backend="nope")


@pytest.mark.parametrize("sigma", [0.0, -1.0, np.nan])
def test_bad_sigma_is_rejected(sigma):
    """sigma must be positive: eq. (9) needs a positive definite Q_p."""
    with pytest.raises(TaskError, match="sigma"):
        solve_hierarchical(planar_tasks(), sigma=sigma)


@pytest.mark.parametrize("backend", BACKENDS)
def test_weighted_two_goals_meet_at_closed_form(backend):
    """Weighted goals a, b with weights w_a, w_b meet at (w_a^2 a + w_b^2 b) / (w_a^2 + w_b^2)."""
    a, b = np.array([13.0, -16.0]), np.array([-13.0, 15.0])
    ta, tb = Task(A=np.eye(2), b=a, name="a"), Task(A=np.eye(2), b=b, name="b")
    sol = solve_weighted([ta, tb], [1.0, 0.1], backend=backend, sigma=1e-12)
    np.testing.assert_allclose(sol.x, (a + 0.01 * b) / 1.01, atol=1e-8)
    assert sol.tasks[0].eq_residual == pytest.approx(np.linalg.norm(sol.x - a))


@pytest.mark.parametrize("backend", BACKENDS)
def test_weighted_hard_task_holds_exactly(backend):
    """An infinite weight makes a task a hard constraint."""
    line = Task(A=[[1.0, 1.0]], b=[4.0], name="line")
    goal = Task(A=np.eye(2), b=[0.0, 0.0], name="goal")
    wall = Task(C=[[1.0, 0.0]], d=[1.0], name="wall")
    sol = solve_weighted([line, goal, wall], [np.inf, 1.0, np.inf], backend=backend)
    assert abs(sol.x.sum() - 4.0) < 1e-8
    assert sol.x[0] <= 1.0 + 1e-8
    np.testing.assert_allclose(sol.x, [1.0, 3.0], atol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_weighted_infeasible_hard_tasks_raise(backend):
    """Hard tasks that contradict each other raise InfeasibleError naming them."""
    p = Task(A=[[1.0]], b=[1.0], name="x=1")
    q = Task(C=[[1.0]], d=[0.0], name="x<=0")
    with pytest.raises(InfeasibleError, match="'x=1', 'x<=0'"):
        solve_weighted([p, q], [np.inf, np.inf], backend=backend)


def test_weighted_rejects_bad_weights():
    """Weights must be positive, one per task."""
    t = Task(A=[[1.0]], b=[1.0], name="t")
    with pytest.raises(TaskError, match="weight"):
        solve_weighted([t], [0.0])
    with pytest.raises(TaskError, match="1 tasks but 2 weights"):
        solve_weighted([t], [1.0, 2.0])


def test_reports_read_late_equal_reports_read_at_once():
    """Reports are built on first read: solving other hierarchies in between changes nothing in them."""
    from hompc.random_tasks import Spec, build

    first = build(Spec(n=6, kinds=("ineq", "rank_deficient", "both", "eq"), seed=11))
    other = build(Spec(n=6, kinds=("ineq", "rank_deficient", "both", "eq"), seed=12))

    def fields(sol):
        return [
            (
                r.rank,
                r.nullspace_dim,
                r.held_rows,
                r.dropped_rows,
                r.drift_bound,
                r.solver,
                r.eq_residual,
                r.slack.tolist(),
            )
            for r in sol.levels
        ]

    late = solve_hierarchical(first)
    for _ in range(3):
        fields(solve_hierarchical(other))
    assert fields(late) == fields(solve_hierarchical(first))
    late.check_priority()
