"""Tasks of Section IV: every row set against its nonlinear function, selections, errors, Voronoi."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hompc.errors import TaskError
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint
from hompc.models import Omnidirectional, Unicycle
from hompc.tasks import (
    CentroidVelocity,
    CollisionAvoidance,
    Coverage,
    Dynamics,
    Formation,
    Goal,
    InputLimits,
    InputMinimisation,
    InputRateLimits,
    ObstacleAvoidance,
    StateGoal,
)
from hompc.voronoi import cell_centroid, coverage_cost, polygon_area_centroid, voronoi_cells

DT = 0.1
NC = 3


@pytest.fixture(scope="module")
def fleet():
    """Mixed fleet, interleaved types so that group order differs from robot order."""
    return [Unicycle(), Omnidirectional(), Unicycle(discretisation="midpoint"), Omnidirectional(), Unicycle()]


@pytest.fixture(scope="module")
def point(fleet):
    """A nominal that is not a rollout (non-zero shooting defects) with robots a few metres apart."""
    rng = np.random.default_rng(7)
    lay = Layout(fleet, NC)
    states = [
        np.column_stack([rng.uniform(-4, 4, (NC + 1, 2)), rng.uniform(-3, 3, (NC + 1, m.n_states - 2))]) for m in fleet
    ]
    inputs = [rng.uniform(-1.5, 1.5, (NC, m.n_inputs)) for m in fleet]
    last = [rng.uniform(-1, 1, m.n_inputs) for m in fleet]
    return LinearisationPoint.along(lay, states, inputs, DT, time=1.0, last_inputs=last)


def assert_first_order(point, M, offset, g, *, seed=0, eps=1e-6, atol=1e-6):
    """``M x + offset`` is the first-order expansion of ``g(plan(x))`` at ``x = 0``."""
    n = point.layout.n
    np.testing.assert_allclose(offset, g(point.plan(np.zeros(n))), atol=1e-10, err_msg="value at the nominal")
    rng = np.random.default_rng(seed)
    for _ in range(4):
        v = rng.normal(size=n)
        fd = (g(point.plan(eps * v)) - g(point.plan(-eps * v))) / (2 * eps)
        np.testing.assert_allclose(M @ v, fd, atol=atol, err_msg="directional derivative")


def _positions(plan, fleet, robots, steps):
    return np.stack([[plan.states[i][k, list(fleet[i].position)] for k in steps] for i in robots])


def test_layout_orders_states_then_inputs_robot_by_robot(fleet):
    """Eqs. (14)-(15): all state deltas (robot, step 1..nc, component), then all input deltas."""
    lay = Layout(fleet, NC)
    assert lay.n == NC * (3 + 2 + 3 + 2 + 3) + NC * 2 * 5
    assert lay.state_column(0, 1, 0) == 0 and lay.state_column(0, 2, 0) == 3 and lay.state_column(1, 1, 0) == 3 * NC
    assert lay.input_column(0, 0, 0) == lay.n_state_vars
    assert lay.input_column(1, 0, 1) == lay.n_state_vars + 2 * NC + 1
    np.testing.assert_array_equal(lay.position_columns[:, 0], -1)
    cols = np.concatenate(
        [lay.state_columns(i).ravel() for i in range(5)] + [lay.input_columns(i).ravel() for i in range(5)]
    )
    np.testing.assert_array_equal(cols, np.arange(lay.n))
    assert [g.robots.tolist() for g in lay.groups] == [[0, 4], [1, 3], [2]]


def test_dynamics_rows_linearise_the_shooting_defects(fleet, point):
    """Dynamics rows A x - b are the first-order expansion of s_{k+1} - F(s_k, u_k) for every robot."""
    task = Dynamics().rows(point)

    def g(plan):
        out = []
        for group in point.layout.groups:
            for i in group.robots:
                S, U = plan.states[i], plan.inputs[i]
                out += [S[k + 1] - fleet[i].discrete(S[k], U[k], DT) for k in range(NC)]
        return np.concatenate(out)

    assert_first_order(point, task.A, -task.b, g)
    assert task.n_ineq == 0 and task.n_eq == NC * 13


def test_rollout_nominal_has_zero_dynamics_target(fleet):
    """Around a rollout the defects vanish: b = 0."""
    lay = Layout(fleet, NC)
    rng = np.random.default_rng(0)
    pt = LinearisationPoint.rollout(
        lay, [rng.normal(size=m.n_states) for m in fleet], [rng.normal(size=(NC, m.n_inputs)) for m in fleet], DT
    )
    np.testing.assert_allclose(Dynamics().rows(pt).b, 0.0, atol=1e-14)


@pytest.mark.parametrize("form, alpha", [("taylor", 2.0), ("paper", 1.0)])
def test_collision_rows_linearise_the_squared_distance(fleet, point, form, alpha):
    """Taylor rows are the expansion of ||r_i - r_j||^2 - d^2; the printed eq. (20) has half the gradient."""
    task = CollisionAvoidance(0.5, linearisation=form).rows(point)
    pairs = list(combinations(range(5), 2))
    steps = range(1, NC + 1)

    def g(plan):
        P = _positions(plan, fleet, range(5), steps)
        return np.array([np.sum((P[i, k] - P[j, k]) ** 2) - 0.25 for i, j in pairs for k in range(NC)])

    if form == "taylor":
        assert_first_order(point, -task.C, task.d, g)
    else:
        assert_first_order(point, -2.0 / alpha * task.C, task.d, g)


def test_obstacle_rows_linearise_the_squared_distance(fleet, point):
    """Obstacle rows are the expansion of ||r - c_o||^2 - rho_o^2 for every robot, step, obstacle."""
    centres, radii = np.array([[1.0, 0.5], [-2.0, 2.0]]), np.array([1.5, 0.7])
    task = ObstacleAvoidance(centres, radii).rows(point)

    def g(plan):
        P = _positions(plan, fleet, range(5), range(1, NC + 1))
        return np.array(
            [np.sum((P[i, k] - c) ** 2) - r**2 for i in range(5) for k in range(NC) for c, r in zip(centres, radii)]
        )

    assert_first_order(point, -task.C, task.d, g)


def test_moving_obstacles_are_evaluated_at_each_step_time(fleet, point):
    """A callable obstacle centre is read at t0 + k dt for every state step k."""
    fixed = ObstacleAvoidance(lambda t: [[t, 0.0]], 1.0, robots=[1], steps=[2]).rows(point)
    expected = ObstacleAvoidance([[1.0 + 2 * DT, 0.0]], 1.0, robots=[1], steps=[2]).rows(point)
    np.testing.assert_allclose(fixed.C, expected.C)
    np.testing.assert_allclose(fixed.d, expected.d)


@pytest.mark.parametrize("form", ["norm", "squared"])
def test_formation_rows_linearise_the_distance(fleet, point, form):
    """Formation rows (eq. 25) are the expansion of ||r_i - r_j|| - d_ij (or of the squared version)."""
    dist = {(0, 1): 3.0, (1, 3): 2.0, (2, 4): 1.0}
    task = Formation(dist, form=form).rows(point)

    def g(plan):
        P = _positions(plan, fleet, range(5), range(1, NC + 1))
        out = []
        for (i, j), d in dist.items():
            for k in range(NC):
                r = np.linalg.norm(P[i, k] - P[j, k])
                out.append(r - d if form == "norm" else r**2 - d**2)
        return np.array(out)

    assert_first_order(point, task.A, -task.b, g)


def test_centroid_velocity_rows_linearise_the_mean_velocity(fleet, point):
    """Centroid rows are the expansion of mean_i f_i(s_ik, u_ik)[position] - v_r, for k = 0..nc-1."""
    v_r = np.array([1.0, -0.5])
    robots = [0, 1, 2, 3]
    task = CentroidVelocity(v_r, robots=robots).rows(point)

    def g(plan):
        out = []
        for k in range(NC):
            v = np.mean([fleet[i].velocity(plan.states[i][k], plan.inputs[i][k]) for i in robots], axis=0)
            out.append(v - v_r)
        return np.concatenate(out)

    assert_first_order(point, task.A, -task.b, g)


def test_goal_and_state_goal_rows_are_exact(fleet, point):
    """Go-to-goal (21) and partial-state goals are linear: rows equal r - r_goal and s_c - value."""
    goals = np.array([[1.0, 2.0], [3.0, -1.0]])
    goal = Goal(goals, robots=[1, 4], steps=[-1]).rows(point)
    theta = StateGoal("theta", np.pi / 4, robots="unicycle").rows(point)
    rng = np.random.default_rng(5)
    x = rng.normal(size=point.layout.n)
    plan = point.plan(x)
    np.testing.assert_allclose(
        goal.A @ x - goal.b, (_positions(plan, fleet, [1, 4], [NC])[:, 0] - goals).ravel(), atol=1e-12
    )
    expected = [plan.states[i][k, 2] - np.pi / 4 for i in (0, 2, 4) for k in range(1, NC + 1)]
    np.testing.assert_allclose(theta.A @ x - theta.b, expected, atol=1e-12)


def _lookahead(plan, fleet, robots, steps, comps):
    """F_c(s_j, u_{j-1}) of the plan for robots x steps x components (the authors' task expression)."""
    out = []
    for i in robots:
        for j in steps:
            nxt = fleet[i].discrete(plan.states[i][j], plan.inputs[i][j - 1], DT)
            out.extend(nxt[c] for c in (comps(i) if callable(comps) else comps))
    return np.array(out)


def test_lookahead_rows_linearise_the_one_step_prediction(fleet, point):
    """rows="lookahead": Goal, StateGoal and Coverage rows are the expansion of F_c(s_j, u_{j-1}) - target."""
    goals = np.array([[1.0, 2.0], [3.0, -1.0], [-2.0, 0.5]])
    goal = Goal(goals, robots=[0, 1, 2], rows="lookahead").rows(point)
    assert_first_order(
        point,
        goal.A,
        -goal.b,
        lambda plan: (
            _lookahead(plan, fleet, [0, 1, 2], range(1, NC + 1), (0, 1)) - np.repeat(goals, NC, axis=0).ravel()
        ),
    )
    theta = StateGoal("theta", np.pi / 4, robots="unicycle", steps=[1, -1], rows="lookahead").rows(point)
    assert_first_order(
        point, theta.A, -theta.b, lambda plan: _lookahead(plan, fleet, [0, 2, 4], [1, NC], (2,)) - np.pi / 4
    )
    x = StateGoal("x", 5.0, rows="lookahead").rows(point)  # every robot, both types
    assert_first_order(point, x.A, -x.b, lambda plan: _lookahead(plan, fleet, range(5), range(1, NC + 1), (0,)) - 5.0)
    coverage = Coverage((-5.0, 5.0, -5.0, 5.0), rows="lookahead")
    rows = coverage.rows(point)
    targets = np.repeat(coverage.centroids, NC, axis=0).ravel()
    assert_first_order(
        point, rows.A, -rows.b, lambda plan: _lookahead(plan, fleet, range(5), range(1, NC + 1), (0, 1)) - targets
    )


def test_lookahead_is_the_model_step_from_each_horizon_state_computed_on_demand(fleet, point):
    """point.lookahead(g) holds F, dF/ds, dF/du at (s_bar_j, u_bar_{j-1}); only a lookahead task computes it."""
    lay = point.layout
    fresh = LinearisationPoint.along(lay, [point.states(i) for i in range(5)], [point.inputs(i) for i in range(5)], DT)
    StateGoal("x", 5.0).rows(fresh)
    assert fresh._lookahead == {}, "a state-row task computed the lookahead"
    for g, group in enumerate(lay.groups):
        look = point.lookahead(g)
        for a, i in enumerate(group.robots.tolist()):
            model = fleet[i]
            for j in range(1, NC + 1):
                s, u = point.states(i)[j], point.inputs(i)[j - 1]
                A, B = model.jacobians(s, u, DT)
                np.testing.assert_allclose(look.next_states[a, j - 1], model.discrete(s, u, DT), atol=1e-12)
                np.testing.assert_allclose(look.A[a, j - 1], A, atol=1e-12)
                np.testing.assert_allclose(look.B[a, j - 1], B, atol=1e-12)
        assert point.lookahead(g) is look, "computed twice"


@pytest.mark.parametrize("make", [lambda: Goal((1.0, 2.0), rows="next"), lambda: StateGoal("x", 1.0, rows=None),
                                  lambda: Coverage((-1.0, 1.0, -1.0, 1.0), rows="authors")])  # fmt: skip
def test_unknown_row_forms_are_clear_errors(make):
    """A bad rows= value names the task and both choices."""
    with pytest.raises(TaskError, match="unknown rows .*'state'.*'lookahead'"):
        make()


def test_input_minimisation_rows_are_the_planned_inputs(fleet, point):
    """Eq. (26): A x - b equals the planned inputs u_bar + u~, all robots and steps."""
    task = InputMinimisation().rows(point)
    x = np.random.default_rng(6).normal(size=point.layout.n)
    plan = point.plan(x)
    expected = np.concatenate([np.concatenate([plan.inputs[i].ravel() for i in g.robots]) for g in point.layout.groups])
    np.testing.assert_allclose(task.A @ x - task.b, expected, atol=1e-12)


def _rates_hold(plan, fleet, last, tie_first):
    ok = True
    for i, m in enumerate(fleet):
        U = plan.inputs[i]
        du = np.diff(np.vstack([last[i][None], U]) if tie_first else U, axis=0)
        ok &= bool(np.all(du <= m.rate_max + 1e-12) and np.all(du >= m.rate_min - 1e-12))
    return ok


@pytest.mark.parametrize("tie_first", [True, False])
def test_rate_limit_rows_hold_exactly_when_the_planned_rates_do(fleet, point, tie_first):
    """C x <= d for eq. (18) holds iff every planned rate (first step vs the last applied input if tied) is in range."""
    task = InputRateLimits(tie_first=tie_first).rows(point)
    lay = point.layout
    rng = np.random.default_rng(8)
    seen = set()
    for _ in range(300):
        # planned inputs: random walks from the last applied input, rates up to 1.05x the limits
        x = rng.normal(scale=0.3, size=lay.n)
        for i, m in enumerate(fleet):
            du = rng.uniform(-1.05, 1.05, (NC, m.n_inputs)) * m.rate_max
            x[lay.input_columns(i)[0]] = point.last_inputs[i] + np.cumsum(du, axis=0) - point.inputs(i)
        rows_ok = bool(np.all(task.C @ x <= task.d + 1e-12))
        assert rows_ok == _rates_hold(point.plan(x), fleet, point.last_inputs, tie_first)
        seen.add(rows_ok)
    assert len(seen) == 2, "both outcomes should occur among the samples"


def test_input_limit_rows_hold_exactly_when_the_planned_inputs_do(fleet, point):
    """C x <= d for eq. (17) holds iff every planned input is within the model's limits."""
    task = InputLimits().rows(point)
    rng = np.random.default_rng(9)
    seen = set()
    for _ in range(200):
        x = rng.normal(scale=3, size=point.layout.n)
        for i, m in enumerate(fleet):  # planned inputs up to 1.02x the limits
            u = rng.uniform(-1.02, 1.02, (NC, m.n_inputs)) * m.input_max
            x[point.layout.input_columns(i)[0]] = u - point.inputs(i)
        plan = point.plan(x)
        inside = all(
            np.all(plan.inputs[i] <= m.input_max) and np.all(plan.inputs[i] >= m.input_min) for i, m in enumerate(fleet)
        )
        assert bool(np.all(task.C @ x <= task.d)) == inside
        seen.add(inside)
    assert len(seen) == 2


def test_infinite_limits_give_no_rows(point):
    """A model without limits produces empty limit and rate tasks."""
    fleet = [Omnidirectional(input_min=-np.inf, input_max=np.inf, rate_min=-np.inf, rate_max=np.inf)]
    lay = Layout(fleet, NC)
    pt = LinearisationPoint.rollout(lay, [np.zeros(2)], [np.zeros((NC, 2))], DT, last_inputs=[np.zeros(2)])
    assert InputLimits().rows(pt).n_ineq == 0
    assert InputRateLimits().rows(pt).n_ineq == 0


def test_first_rate_step_is_skipped_before_any_input_was_applied(fleet):
    """Without a last applied input only the nc - 1 inner rate steps are constrained."""
    lay = Layout([Omnidirectional()], NC)
    pt = LinearisationPoint.rollout(lay, [np.zeros(2)], [np.zeros((NC, 2))], DT, last_inputs=None)
    assert InputRateLimits().rows(pt).n_ineq == 2 * 2 * (NC - 1)


@settings(max_examples=60, deadline=None)
@given(
    nominal=st.lists(st.floats(-3, 3), min_size=4, max_size=4),
    step=st.lists(st.floats(-3, 3), min_size=4, max_size=4),
    distance=st.floats(0.1, 2.0),
)
def test_taylor_collision_rows_are_on_the_safe_side(nominal, step, distance):
    """Any plan that satisfies a Taylor collision row keeps the pair at least d_s apart."""
    fleet = [Omnidirectional(), Omnidirectional()]
    lay = Layout(fleet, 1)
    s0 = [np.array(nominal[:2]), np.array(nominal[2:])]
    pt = LinearisationPoint.rollout(lay, s0, [np.zeros((1, 2))] * 2, DT)
    task = CollisionAvoidance(distance).rows(pt)
    x = np.zeros(lay.n)
    x[lay.position_columns[0, 1]] = step[:2]
    x[lay.position_columns[1, 1]] = step[2:]
    if task.C[0] @ x <= task.d[0]:
        plan = pt.plan(x)
        assert np.linalg.norm(plan.states[0][1] - plan.states[1][1]) >= distance - 1e-9


def test_printed_obstacle_form_can_cut_into_the_disc():
    """Eq. (19) as printed accepts a point inside the keep-out disc; the Taylor form does not."""
    lay = Layout([Omnidirectional()], 1)
    pt = LinearisationPoint.rollout(lay, [np.array([2.0, 0.0])], [np.zeros((1, 2))], DT)
    x = np.zeros(lay.n)
    x[lay.position_columns[0, 1]] = [-1.5, 0.0]  # plan at (0.5, 0): 0.5 m from the centre, radius 1
    paper = ObstacleAvoidance([[0.0, 0.0]], 1.0, linearisation="paper").rows(pt)
    taylor = ObstacleAvoidance([[0.0, 0.0]], 1.0).rows(pt)
    assert paper.C @ x <= paper.d
    assert not taylor.C @ x <= taylor.d


def test_selections_pick_the_right_robots_and_steps(fleet, point):
    """Robot and step selections (indices, type names, negative steps) constrain only those columns."""
    lay = point.layout
    task = Goal([0.0, 0.0], robots=[3], steps=[1, -1]).rows(point)
    cols = sorted(np.flatnonzero(task.A.any(axis=0)).tolist())
    assert cols == sorted([*lay.position_columns[3, 1].tolist(), *lay.position_columns[3, NC].tolist()])
    omni_min = InputMinimisation(robots="omnidirectional", steps=[0]).rows(point)
    cols = sorted(np.flatnonzero(omni_min.A.any(axis=0)).tolist())
    assert cols == sorted([*lay.input_columns(1)[0, 0].tolist(), *lay.input_columns(3)[0, 0].tolist()])
    pair = CollisionAvoidance(0.5, pairs=[(0, 4)], steps=[2]).rows(point)
    assert pair.n_ineq == 1


@pytest.mark.parametrize(
    "task, message",
    [
        (Goal([0.0, 0.0], robots=[7]), "robot index 7 is not in the fleet"),
        (Goal([0.0, 0.0], steps=[0]), "step 0 is the measured state"),
        (InputMinimisation(steps=[NC]), "input step 3 is outside 0..2"),
        (StateGoal("theta", 1.0), "robot 1 \\(omnidirectional\\) has no state component 'theta'"),
        (Goal([0.0, 0.0], robots="car"), "no robot of type 'car'"),
        (Goal([[0.0, 0.0]] * 3, robots=[0, 1]), "3 goals for 2 selected robots"),
        (CollisionAvoidance(0.5, pairs=[(1, 1)]), "joins a robot with itself"),
        (Formation({(0, 9): 1.0}), "robot index 9"),
    ],
)
def test_bad_task_selections_raise_clear_errors(fleet, task, message):
    """A task that refers to an unknown robot, step or state component fails validation, naming the task."""
    with pytest.raises(TaskError, match=message):
        task.validate(fleet, NC)


def test_voronoi_cells_partition_the_rectangle():
    """Cells cover the rectangle exactly once and every point of a cell is nearest to its generator."""
    rng = np.random.default_rng(11)
    pts = rng.uniform(-20, 20, (12, 2))
    cells = voronoi_cells(pts, (-20, 20, -20, 20))
    assert sum(polygon_area_centroid(c)[0] for c in cells) == pytest.approx(1600.0, rel=1e-9)
    for i, cell in enumerate(cells):
        w = rng.dirichlet(np.ones(len(cell)), size=20)
        q = w @ cell
        nearest = np.argmin(np.linalg.norm(q[:, None] - pts[None], axis=-1), axis=1)
        assert np.all(nearest == i)


def test_uniform_density_centroid_is_the_polygon_centroid():
    """With phi = 1 the centroid of eq. (23) is the polygon centroid; one robot's cell is the whole area."""
    cells = voronoi_cells(np.array([[3.0, -1.0]]), (-2, 4, 0, 2))
    mass, c = cell_centroid(cells[0])
    assert mass == pytest.approx(12.0)
    np.testing.assert_allclose(c, [1.0, 1.0])
    tri = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])
    mass_q, c_q = cell_centroid(tri, density=lambda q: np.ones(len(q)))
    np.testing.assert_allclose([mass_q, *c_q], [4.5, 1.0, 1.0], atol=1e-12)


def test_density_centroid_matches_a_fine_grid():
    """A non-uniform density shifts the centroid to where a brute-force grid integral puts it."""

    def phi(q):
        return np.exp(-0.1 * np.sum((q - np.array([3.0, 1.0])) ** 2, axis=1))

    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    _, c = cell_centroid(square, density=phi, resolution=8)
    g = (np.arange(800) + 0.5) / 200
    X, Y = np.meshgrid(g, g)
    Q = np.column_stack([X.ravel(), Y.ravel()])
    w = phi(Q)
    np.testing.assert_allclose(c, (w[:, None] * Q).sum(0) / w.sum(), atol=1e-4)


def test_lloyd_step_reduces_the_coverage_cost():
    """Moving every generator to its centroid does not increase the cost of eq. (22)."""
    rng = np.random.default_rng(12)
    pts = rng.uniform(-5, 5, (6, 2))
    area = (-20, 20, -20, 20)
    task = Coverage(area)
    centroids, _ = task.partition(pts)
    assert coverage_cost(centroids, area) < coverage_cost(pts, area)


def test_coverage_targets_are_the_voronoi_centroids_of_the_measured_positions(fleet, point):
    """Coverage rows pull each robot to its cell centroid, computed from the measured positions."""
    task = Coverage((-10, 10, -10, 10), robots=[0, 1, 2])
    rows = task.rows(point)
    np.testing.assert_allclose(task.generators, point.positions[[0, 1, 2], 0])
    # x that moves every position exactly onto its centroid zeroes the residual
    x = np.zeros(point.layout.n)
    for a, i in enumerate([0, 1, 2]):
        for k in range(1, NC + 1):
            x[point.layout.position_columns[i, k]] = task.centroids[a] - point.positions[i, k]
    np.testing.assert_allclose(rows.A @ x - rows.b, 0.0, atol=1e-12)


@pytest.mark.parametrize("model", [Omnidirectional(), Unicycle()])
def test_constant_rows_of_affine_models_are_reused_and_equal_a_fresh_build(model):
    """Dynamics and centroid rows of an affine model are built once per layout; others every step."""
    from hompc.tasks.base import constant_matrix

    fleet = [model, type(model)(), type(model)()]
    lay = Layout(fleet, NC)
    rng = np.random.default_rng(3)
    dyn, cen = Dynamics(), CentroidVelocity((0.5, 0.2))
    built = []
    for _ in range(3):
        states = [rng.uniform(-2, 2, m.n_states) for m in fleet]
        inputs = [rng.uniform(-1, 1, (NC, m.n_inputs)) for m in fleet]
        point = LinearisationPoint.rollout(lay, states, inputs, DT)
        rows = [dyn.rows(point), cen.rows(point)]
        # a fresh task object has an empty cache: its rows are built from this step's Jacobians
        fresh = [Dynamics().rows(point), CentroidVelocity((0.5, 0.2)).rows(point)]
        for r, f in zip(rows, fresh):
            np.testing.assert_array_equal(r.A, f.A)
            np.testing.assert_array_equal(r.b, f.b)
        built.append([r.A for r in rows])
    affine = model.functions.affine
    assert affine == isinstance(model, Omnidirectional)
    for k in range(2):
        assert (built[1][k] is built[0][k]) == affine and (built[2][k] is built[0][k]) == affine
    # a writeable source (or one viewing writeable data) is never reused
    cache: dict = {}
    base = np.ones(4)
    view = base[:2]
    view.setflags(write=False)
    assert constant_matrix(cache, "A", (view,), lambda: 1)[1] is False
    assert constant_matrix(cache, "A", (view,), lambda: 2) == (2, False)


def test_selections_cannot_change_in_place_behind_the_caches(fleet, point):
    """A selection is kept as a read-only copy: editing the caller's list changes nothing, editing
    the task's copy raises, and assigning a new selection gives the new rows."""
    chosen = [0, 1]
    task = CentroidVelocity((1.0, 0.0), robots=chosen, steps=[0, 1])
    before = task.rows(point).A.copy()
    chosen.append(2)  # the caller's list: not the task's selection
    np.testing.assert_array_equal(task.rows(point).A, before)
    with pytest.raises(ValueError, match="read-only"):
        task.robots[0] = 3
    task.robots = [0, 1, 2]
    np.testing.assert_array_equal(
        task.rows(point).A, CentroidVelocity((1.0, 0.0), robots=[0, 1, 2], steps=[0, 1]).rows(point).A
    )
    assert "robots=[0, 1, 2]" in repr(task)
    pairs = CollisionAvoidance(0.5, pairs=[(0, 1)])
    with pytest.raises(ValueError, match="read-only"):
        pairs.pairs[0, 0] = 2
