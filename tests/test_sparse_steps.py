"""The sparse steps (hompc.hqp.sparse) solve the hierarchy the dense steps solve.

Coupled fleets (collision avoidance between every pair) make one block; the sparse steps keep
the null space sparse and solve each level QP by the independent components of its active rows.
They must give the dense steps' per-level results: on random hierarchies, on hierarchies captured
from antipodal circle swaps, and with or without the collision rows that the reach bound leaves out.
"""

import numpy as np
import pytest

from hompc import HOMPC, Omnidirectional, Task, Unicycle, solve_hierarchical
from hompc.check import solution_scale
from hompc.linearisation import position_reach
from hompc.random_tasks import build, random_spec
from hompc.sim import plant_step
from hompc.tasks import CollisionAvoidance, Goal, InputMinimisation


def _per_level_gap(a, b) -> float:
    """Largest difference of the per-level residuals (at the level and at the end) and of x, relative."""
    diffs = [float(np.max(np.abs(a.x - b.x)))]
    for x, y in zip(a.levels, b.levels):
        diffs += [
            abs(x.eq_residual - y.eq_residual),
            abs(x.ineq_violation - y.ineq_violation),
            abs(x.eq_residual_at_level - y.eq_residual_at_level),
            abs(x.ineq_violation_at_level - y.ineq_violation_at_level),
        ]
        assert x.rank == y.rank and x.nullspace_dim == y.nullspace_dim, (x.name, x.rank, y.rank)
    return max(diffs) / max(solution_scale(a), solution_scale(b))


@pytest.mark.parametrize("seed", range(40))
def test_sparse_steps_equal_the_dense_steps_on_random_hierarchies(seed):
    rng = np.random.default_rng(seed)
    tasks = build(random_spec(rng, max_n=8, max_levels=10))
    dense = solve_hierarchical(tasks, sparse=False, split=False)
    sparse = solve_hierarchical(tasks, sparse=True, split=False)
    sparse.check_priority()
    assert _per_level_gap(sparse, dense) <= 1e-6


def _swap(n_robots: int, fleet: str = "omni", prune: bool = True, ordered: bool = False):
    R = max(3.0, 0.25 * n_robots)
    rng = np.random.default_rng(0)
    ang = 2 * np.pi * np.arange(n_robots) / n_robots + np.deg2rad(rng.uniform(-2, 2, n_robots))
    start = np.stack([R * np.cos(ang), R * np.sin(ang)], axis=1)
    if fleet == "omni":
        models = [Omnidirectional() for _ in range(n_robots)]
        states = [p.copy() for p in start]
    else:
        models = [Unicycle(discretisation="midpoint") if i % 2 == 0 else Omnidirectional() for i in range(n_robots)]
        states = [np.array([*p, np.arctan2(-p[1], -p[0])]) if i % 2 == 0 else p.copy() for i, p in enumerate(start)]
    collision = CollisionAvoidance(0.5, prune=prune)
    rest = InputMinimisation(steps=[-1], name="rest at the horizon end")
    goals = [Goal(-start[i], robots=[i], name=f"goal {i}") for i in range(n_robots)] if ordered else [Goal(-start)]
    levels = [rest, collision, *goals, InputMinimisation()]
    return HOMPC(models, levels, horizon=4, dt=0.05), states, collision


@pytest.mark.parametrize("n_robots, fleet", [(10, "omni"), (20, "omni"), (10, "mixed")])
def test_sparse_steps_equal_the_dense_steps_along_a_circle_swap(n_robots, fleet, monkeypatch):
    """Every fourth step of a 2 s swap: the same per-level results, dense or sparse, pruned or all
    pairs, cold or warm-started from the rows active at the last compared step."""
    import hompc.tasks.collision

    monkeypatch.setattr(hompc.tasks.collision, "PRUNE_MIN_ROWS", 0)  # prune small fleets too
    mpc, states, collision = _swap(n_robots, fleet)
    worst, kept, warm, seeded = 0.0, [], {}, 0
    for k in range(40):
        res = mpc.step(states, time=k * mpc.dt)
        if k % 4 == 0:
            pruned, _ = mpc.build(res.point)
            kept.append(collision.last_rows)
            collision.prune = False
            everything, _ = mpc.build(res.point)
            collision.prune = True
            dense = solve_hierarchical(everything, sparse=False)
            seeded += sum(keys.size for keys in warm.values())
            for levels, store in ((pruned, None), (everything, None), (pruned, warm)):
                sparse = solve_hierarchical(levels, sparse=True, warm=store)
                sparse.check_priority()
                worst = max(worst, _per_level_gap(sparse, dense))
        states = plant_step(mpc, states, res.inputs)
    assert worst <= 1e-6, worst
    assert any(rows < total for rows, total in kept), "the reach bound left no row out"
    assert seeded > 0, "no step was warm-started"


@pytest.mark.parametrize("fleet", ["mixed", "omni"])
def test_robot_ordered_goals_solved_on_their_region_equal_the_dense_steps(fleet, monkeypatch):
    """One goal level per robot (the mixed swap's remedy 2): a level that needs a QP is solved on the
    coordinates it can move (``_solve_local``). Every fourth step of a 2 s swap of 10 robots gives
    the dense steps' per-level results, cold and warm-started, and the whole-block steps' too."""
    import hompc.hqp.components as components
    import hompc.tasks.collision

    monkeypatch.setattr(hompc.tasks.collision, "PRUNE_MIN_ROWS", 0)
    answered = []
    real = components._solve_local

    def spy(w, *args):
        out = real(w, *args)
        answered.append(out is not None and out.solver != "closed form")
        return out

    monkeypatch.setattr(components, "_solve_local", spy)
    share = components.LOCAL_SHARE
    mpc, states, _ = _swap(10, fleet, ordered=True)
    worst, warm = 0.0, {}
    for k in range(40):
        res = mpc.step(states, time=k * mpc.dt)
        if k % 4 == 0:
            levels, _ = mpc.build(res.point)
            dense = solve_hierarchical(levels, sparse=False)
            for store in (None, warm):
                local = solve_hierarchical(levels, sparse=True, warm=store)
                local.check_priority()
                worst = max(worst, _per_level_gap(local, dense))
            monkeypatch.setattr(components, "LOCAL_SHARE", -1.0)  # the whole-block steps only
            whole = solve_hierarchical(levels, sparse=True)
            monkeypatch.setattr(components, "LOCAL_SHARE", share)
            worst = max(worst, _per_level_gap(local, whole))
        states = plant_step(mpc, states, res.inputs)
    assert worst <= 1e-6, worst
    assert sum(answered) >= 10, f"only {sum(answered)} of {len(answered)} goal levels solved on their region"


def test_the_reach_bound_holds_for_random_plans_within_the_limits():
    """Plans drawn inside the input box and the rate limits never leave the reach bound."""
    mpc, states, _ = _swap(6, "mixed")
    rng = np.random.default_rng(3)
    for k in range(6):
        res = mpc.step(states, time=k * mpc.dt)
        point = res.point
        reach = position_reach(point, tie_first=True)
        for i, model in enumerate(mpc.fleet):
            gp, slot = point.group_point(i)
            A, B = gp.A[slot], gp.B[slot]
            u_bar = gp.inputs[slot]
            for _ in range(50):
                u = np.empty_like(u_bar)
                prev = point.last_inputs[i]
                for step in range(u.shape[0]):
                    lo = np.maximum(model.input_min, prev + model.rate_min)
                    hi = np.minimum(model.input_max, prev + model.rate_max)
                    u[step] = rng.uniform(lo, hi)
                    prev = u[step]
                s = np.zeros(model.n_states)
                for step in range(u.shape[0]):
                    s = A[step] @ s + B[step] @ (u[step] - u_bar[step])
                    assert np.linalg.norm(s[list(model.position)]) <= reach[i, step + 1] + 1e-12
        states = plant_step(mpc, states, res.inputs)


def test_sparse_steps_report_what_the_dense_steps_report():
    """Held and dropped rows, ranks and drift bounds are diagnostics of the same computation."""
    tasks = [
        Task(A=np.eye(6)[:3], b=[1.0, 2.0, 3.0], name="eq"),
        Task(C=np.vstack([np.eye(6), -np.eye(6)]), d=np.full(12, 0.5), name="box"),
        Task(A=np.ones((1, 6)), b=[10.0], name="sum"),
    ]
    a, b = solve_hierarchical(tasks, sparse=True), solve_hierarchical(tasks, sparse=False)
    assert [r.held_rows for r in a.levels] == [r.held_rows for r in b.levels]
    assert [r.dropped_rows for r in a.levels] == [r.dropped_rows for r in b.levels]
    bounds_a, bounds_b = [r.drift_bound for r in a.levels], [r.drift_bound for r in b.levels]
    np.testing.assert_allclose(bounds_a, bounds_b, rtol=1e-6, atol=1e-15)
    a.check_priority()


def test_a_large_block_of_a_split_hierarchy_takes_the_sparse_steps(monkeypatch):
    """A jam that is one block among others (a robot far away that the reach bound leaves apart)
    is solved by the sparse steps as a whole hierarchy would be, with the dense steps' results."""
    import hompc.hqp.cascade as cascade_module
    import hompc.tasks.collision

    monkeypatch.setattr(hompc.tasks.collision, "PRUNE_MIN_ROWS", 0)
    n_robots = 20
    rng = np.random.default_rng(1)
    start = rng.uniform(-1.5, 1.5, size=(n_robots, 2)) * np.array([[1.0, 0.3]])
    start = np.vstack([start, [[100.0, 100.0]]])  # one robot far from the rest
    models = [Omnidirectional() for _ in range(n_robots + 1)]
    levels = [CollisionAvoidance(0.2), Goal(-start), InputMinimisation()]
    mpc = HOMPC(models, levels, horizon=4, dt=0.05)
    res = mpc.step([p.copy() for p in start])
    hierarchy, _ = mpc.build(res.point)
    made = []
    real = cascade_module.SparseBlock

    def counting(*args, **kwargs):
        made.append(args[3] if len(args) > 3 else kwargs.get("cols"))
        return real(*args, **kwargs)

    monkeypatch.setattr(cascade_module, "SparseBlock", counting)
    split = solve_hierarchical(hierarchy)
    monkeypatch.setattr(cascade_module, "SparseBlock", real)
    dense = solve_hierarchical(hierarchy, sparse=False)
    assert split.blocks >= 2
    assert len(made) == 1 and made[0] is not None and made[0].size >= cascade_module.SPARSE_MIN_COLUMNS
    split.check_priority()
    assert _per_level_gap(split, dense) <= 1e-6


def test_warm_must_be_a_dict():
    from hompc.errors import TaskError

    with pytest.raises(TaskError, match="warm must be a dict"):
        solve_hierarchical([Task(A=np.eye(2), b=[1.0, 2.0])], warm=[1, 2])


def _jam(n_robots: int = 20):
    """A one-step hierarchy of robots packed closer than they may be: collision rows couple them all."""
    rng = np.random.default_rng(1)
    start = rng.uniform(-1.5, 1.5, size=(n_robots, 2)) * np.array([[1.0, 0.3]])
    levels = [CollisionAvoidance(0.2), Goal(-start), InputMinimisation()]
    mpc = HOMPC([Omnidirectional() for _ in range(n_robots)], levels)
    res = mpc.step([p.copy() for p in start])
    return mpc.build(res.point)[0]


def test_components_fall_back_to_the_backend_with_the_same_optimum(monkeypatch):
    """If PIQP refuses a jam and the backend is not quadprog itself, each component's QP goes through
    the backend's retry ladder (hompc.hqp.level_qp.full); the optimum is the dense steps' one."""
    import hompc.hqp.components as components
    from hompc.backends.quadprog_backend import QuadprogBackend

    class Wrapped(QuadprogBackend):  # not quadprog's own type: the direct quadprog calls are skipped
        pass

    hierarchy = _jam()
    dense = solve_hierarchical(hierarchy, sparse=False)
    work = []  # n^2 m of each component QP that went to the backend
    real_full = components._full_qp

    def counting(i, M, res, CN, gap, HN, *args):
        n, k = M.shape[1] + CN.shape[0], CN.shape[0]
        work.append(n * n * (2 * k + HN.shape[0]))
        return real_full(i, M, res, CN, gap, HN, *args)

    monkeypatch.setattr(components, "_piqp_sparse", lambda *args: None)
    monkeypatch.setattr(components, "_full_qp", counting)
    monkeypatch.setattr(components, "SPARSE_QP_MIN_WORK", 1e6)  # the jam's big components count as large
    sparse = solve_hierarchical(hierarchy, sparse=True, backend=Wrapped())
    sparse.check_priority()
    assert _per_level_gap(sparse, dense) <= 1e-6
    assert max(work) >= components.SPARSE_QP_MIN_WORK, "no large component went to the backend"
    assert min(work) < components.SPARSE_QP_MIN_WORK, "no small component went to the backend"


def test_held_rows_near_their_bounds_join_around_piqp_components(monkeypatch):
    """After a round with a large (PIQP) component, held rows within NEAR_ROWS of their bounds that
    touch it join the working set early; the optimum stays the dense steps' one."""
    import hompc.hqp.components as components

    hierarchy = _jam()
    dense = solve_hierarchical(hierarchy, sparse=False)
    monkeypatch.setattr(components, "SPARSE_QP_MIN_WORK", 1e5)  # the jam's components count as large
    monkeypatch.setattr(components, "SPARSE_QP_ROW_HEAVY_WORK", 1e5)
    joined = []
    real_add_near = components._SparseLevel.add_near

    def counting(self, near):
        before = int(np.count_nonzero(self.work_h))
        real_add_near(self, near)
        joined.append(int(np.count_nonzero(self.work_h)) - before)

    monkeypatch.setattr(components._SparseLevel, "add_near", counting)
    sparse = solve_hierarchical(hierarchy, sparse=True)
    sparse.check_priority()
    assert _per_level_gap(sparse, dense) <= 1e-6
    assert sum(joined) > 0, "no near row joined"
