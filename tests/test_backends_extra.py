"""The extra QP backends (daqp, proxsuite, piqp, osqp, clarabel) give the cvxpy backend's per-level optimum.

Every backend solves the same hierarchies: random ones from :mod:`hompc.random_tasks`
(adversarial: contradictory, rank-deficient, conflicting levels, Hessians with
eigenvalues down to ``sigma = 1e-6``), the planar example, and hierarchies captured
from closed-loop MPC runs of the scenarios. The measure is
:func:`hompc.check.level_disagreement` against the cvxpy backend: the largest per-level
residual difference relative to the solution scale.

Tolerances were measured (``python -m hompc bench solvers``, ``bench/solvers.json``, and
200 random hierarchies with seed 0) and are set about ten times above the worst case seen:

* daqp (dual active set, like quadprog): worst 2e-9 random, 1e-10 MPC -> 1e-6.
* piqp, clarabel (interior point, stopped at 1e-10): worst 1.4e-5 / 5e-6 random,
  5e-6 / 8e-7 MPC. The level cost is nearly flat in directions only ``sigma``
  regularises, so a gap of 1e-10 in the objective moves the residuals by far more -> 1e-4
  random, 5e-5 MPC. They fail on 1-2 % of the random hierarchies (iteration limit).
* proxsuite (augmented Lagrangian) and osqp (ADMM with polishing): accurate when they
  answer (worst 5e-6 and 7e-8), but they fail on about 10 % of the random hierarchies and
  on some MPC levels with many degenerate held rows (zero-width bands left by higher
  levels): iteration limits. They are tested for "never silently wrong" on the random set
  and for agreement on the well-conditioned problems (planar example, MPC hierarchies),
  where at most one hierarchy in five may fail.
"""

import inspect
import warnings

import numpy as np
import pytest

from hompc import Task, solve_hierarchical, solve_weighted
from hompc.backends import get_backend
from hompc.backends.daqp_backend import DaqpBackend, solve_hierarchy_daqp
from hompc.bench import capture_hierarchies, coverage_mpc, scenario_controller
from hompc.check import level_disagreement
from hompc.errors import SolverError
from hompc.examples import planar_tasks
from hompc.random_tasks import Spec, build, random_spec

EXTRA = ["daqp", "proxsuite", "piqp", "osqp", "clarabel"]

#: backend -> (tolerance on random hierarchies, largest share of them that may fail)
RANDOM = {
    "daqp": (1e-6, 0.0),
    "piqp": (1e-4, 0.05),
    "clarabel": (1e-4, 0.05),
    "proxsuite": (1e-4, 0.2),
    "osqp": (1e-6, 0.2),
}
#: backend -> (tolerance on MPC hierarchies, largest share of them that may fail)
MPC = {
    "daqp": (1e-6, 0.0),
    "piqp": (5e-5, 0.0),
    "clarabel": (5e-5, 0.0),
    "proxsuite": (1e-6, 0.2),
    "osqp": (1e-6, 0.2),
}

#: backend -> tolerance on the weighted baseline's per-task residuals (worst seen: 4e-14, 5e-8, 4e-7, 1.3e-6, 4e-6)
WEIGHTED = {"daqp": 1e-9, "proxsuite": 1e-6, "piqp": 1e-5, "osqp": 2e-5, "clarabel": 5e-5}

# Compare the backends themselves: no level may bypass them through a closed-form shortcut.
NO_SHORTCUTS = {"fast_paths": False} if "fast_paths" in inspect.signature(solve_hierarchical).parameters else {}


def solve(levels, backend):
    return solve_hierarchical(levels, backend=backend, **NO_SHORTCUTS)


@pytest.fixture(autouse=True)
def _quiet_cvxpy():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        yield


@pytest.fixture(scope="module")
def random_cases():
    """80 random hierarchies (seed 0) and their cvxpy solutions."""
    rng = np.random.default_rng(0)
    cases = []
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        for _ in range(80):
            tasks = build(random_spec(rng))
            cases.append((tasks, solve(tasks, "cvxpy")))
    return cases


@pytest.fixture(scope="module")
def mpc_cases():
    """Hierarchies captured from closed-loop MPC runs (V-A1, V-A2, V-B1, V-B2, coverage with 5 omni robots)."""
    out = []
    for name, steps, every in (
        ("conflicting-goals", 40, 8),
        ("multiple-tasks", 40, 8),
        ("coverage-charging", 20, 5),
        ("formation-centroid", 60, 12),
    ):
        mpc, states = scenario_controller(name)
        out += [(name, levels, weights) for levels, weights in capture_hierarchies(mpc, states, steps, every)]
    mpc, states = coverage_mpc(5, 4)
    out += [("coverage 5 omni", levels, weights) for levels, weights in capture_hierarchies(mpc, states, 6, 2)]
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        return [(name, levels, weights, solve(levels, "cvxpy")) for name, levels, weights in out]


@pytest.mark.parametrize("backend", EXTRA)
def test_backend_is_registered_and_says_what_it_supports(backend):
    """Each extra backend is available by name and states its method, accuracy and warm-start support."""
    be = get_backend(backend)
    assert be.name == backend
    assert "warm start" in be.capabilities
    assert inspect.getdoc(type(be)) and inspect.getdoc(inspect.getmodule(type(be)))


@pytest.mark.parametrize("backend", EXTRA)
def test_backend_matches_cvxpy_on_random_hierarchies_or_says_it_failed(backend, random_cases):
    """On adversarial random hierarchies a backend either answers with cvxpy's per-level optimum or raises."""
    tol, allowed = RANDOM[backend]
    failed, worst = 0, 0.0
    for tasks, ref in random_cases:
        try:
            sol = solve(tasks, backend)
        except SolverError:
            failed += 1
            continue
        worst = max(worst, level_disagreement(sol, ref))
    assert worst <= tol, f"{backend}: worst per-level gap to cvxpy {worst:.3g} > {tol:g}"
    assert failed <= allowed * 80, f"{backend}: {failed} of 80 random hierarchies failed (allowed {allowed:.0%})"


@pytest.mark.parametrize("backend", EXTRA)
def test_backend_matches_cvxpy_on_mpc_hierarchies(backend, mpc_cases):
    """On hierarchies of the paper's MPC problems every level agrees with the cvxpy backend."""
    tol, allowed = MPC[backend]
    failed, worst, where = 0, 0.0, ""
    for name, levels, _, ref in mpc_cases:
        try:
            sol = solve(levels, backend)
        except SolverError:
            failed += 1
            continue
        gap = level_disagreement(sol, ref)
        if gap > worst:
            worst, where = gap, name
    assert worst <= tol, f"{backend}: per-level gap to cvxpy {worst:.3g} > {tol:g} on {where}"
    assert failed <= allowed * len(mpc_cases), f"{backend}: {failed} of {len(mpc_cases)} MPC hierarchies failed"


@pytest.mark.parametrize("backend", EXTRA)
def test_planar_example_ends_on_the_wall_with_every_backend(backend):
    """Wall above line above goal: every backend puts the point at (1, 3), the wall's corner with the line."""
    sol = solve(planar_tasks(), backend)
    np.testing.assert_allclose(sol.x, [1.0, 3.0], atol=1e-5)


@pytest.mark.parametrize("backend", EXTRA)
def test_weighted_baseline_matches_quadprog(backend, mpc_cases):
    """The weighted QP (dynamics hard, tasks weighted) has the same per-task residuals with every backend."""
    worst = 0.0
    failed = 0
    for _, levels, weights, _ in mpc_cases[::3]:
        ref = solve_weighted(levels, weights, backend="quadprog")
        try:
            sol = solve_weighted(levels, weights, backend=backend)
        except SolverError:
            failed += 1
            continue
        scale = 1.0 + np.linalg.norm(ref.x) + max(max(t.eq_residual, t.ineq_violation) for t in ref.tasks)
        for a, b in zip(sol.tasks, ref.tasks):
            worst = max(
                worst, abs(a.eq_residual - b.eq_residual) / scale, abs(a.ineq_violation - b.ineq_violation) / scale
            )
    assert failed == 0, f"{backend}: {failed} weighted problems failed"
    assert worst <= WEIGHTED[backend], f"{backend}: weighted per-task residuals differ by {worst:.3g} (relative)"


def test_daqp_warm_start_keeps_every_level_optimum():
    """Warm-starting DAQP from the previous MPC step's active set gives the same levels as a cold start."""
    mpc, states = scenario_controller("formation-centroid")
    warm = DaqpBackend(warm_start=True)
    for levels, _ in capture_hierarchies(mpc, states, 8, 1):
        cold = solve(levels, "daqp")
        hot = solve(levels, warm)
        assert level_disagreement(hot, cold) <= 1e-9


def test_answers_that_break_their_constraints_are_refused():
    """A backend's answer is checked, not trusted: a solver stopped early fails instead of returning it."""
    from hompc.backends.osqp_backend import OsqpBackend

    stopped = OsqpBackend(max_iter=1)
    with pytest.raises(SolverError, match="osqp"):
        solve(planar_tasks(), stopped)


def test_daqp_hierarchical_mode_reports_true_residuals_of_its_answer():
    """The one-call DAQP hierarchy reports each level's residuals at its own answer, and solves the planar example."""
    res = solve_hierarchy_daqp(planar_tasks())
    np.testing.assert_allclose(res.x, [1.0, 3.0], atol=1e-6)
    for lev, task in zip(res.levels, planar_tasks()):
        assert lev.eq_residual == pytest.approx(np.linalg.norm(task.eq_residual(res.x)))
        assert lev.ineq_violation == pytest.approx(np.linalg.norm(task.ineq_violation(res.x)))


def test_daqp_hierarchical_mode_minimises_plain_least_squares():
    """DAQP scales rows to unit norm; auxiliary residual variables restore ||Ax - b||, not a row-weighted norm."""
    A = np.array([[-3.24387998, -0.04197113], [-0.30977311, -0.27672505], [-0.20268807, 1.0540686]])
    b = np.array([-0.23245802, -0.10355777, -5.13483758])
    res = solve_hierarchy_daqp([Task(A=A, b=b, name="three rows, two unknowns")])
    x_ls = np.linalg.lstsq(A, b, rcond=None)[0]
    np.testing.assert_allclose(res.x, x_ls, atol=1e-6)
    assert res.n_aux == 3


def test_daqp_hierarchical_mode_on_go_to_goal_mpc(mpc_cases):
    """On V-A1 (goal above conflicting goals) the one-call DAQP hierarchy matches the exact levels to 1e-5."""
    worst = max(
        level_disagreement(solve_hierarchy_daqp(levels), ref)
        for name, levels, _, ref in mpc_cases
        if name == "conflicting-goals"
    )
    assert worst <= 1e-5


@pytest.mark.xfail(
    strict=True,
    reason="measured: DAQP's hierarchical mode stops using a free direction after a "
    "violated level whose rows repeat a higher level's (see bench/solvers.json)",
)
def test_daqp_hierarchical_mode_after_a_conflicting_level():
    """x-direction fixed, then the same row with another target, then two rows: DAQP's one call should match."""
    tasks = build(Spec(2, ("eq", "conflict", "eq"), 118987080))
    assert level_disagreement(solve_hierarchy_daqp(tasks), solve(tasks, "quadprog")) <= 1e-6
