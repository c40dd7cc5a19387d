"""The MPC solved as independent blocks (hompc.blocks) gives the plan of the whole problem.

Coverage with charging goals couples no robots: every robot (or axis of an
omnidirectional robot) is its own block. The closed loop with the split must
follow the closed loop without it, step for step, and each step's per-level
optimum must match the paper-like cvxpy backend on the whole problem without
shortcuts. Large fleets also build their rows sparse; that changes nothing.
"""

import numpy as np
import pytest

import hompc.tasks.base as task_base
from hompc.check import level_disagreement
from hompc.hqp import solve_hierarchical
from hompc.models import Omnidirectional, Unicycle
from hompc.mpc import HOMPC, TaskLevel
from hompc.sim import plant_step
from hompc.tasks import CollisionAvoidance, Coverage, Goal, InputMinimisation

AREA = (-6.0, 6.0, -6.0, 6.0)


def _fleet_mpc(split, horizon=4, collision=False):
    fleet = [Unicycle(), Unicycle(), Unicycle(), Omnidirectional(), Omnidirectional(), Omnidirectional()]
    levels = []
    if collision:
        levels.append(TaskLevel((CollisionAvoidance(0.5),)))
    levels += [
        TaskLevel((Coverage(AREA),)),
        TaskLevel((InputMinimisation(),)),
        TaskLevel(tuple(Goal(np.array([[5.0, 5.0 - j]]), robots=[j], name=f"charge {j}") for j in range(2))),
    ]
    mpc = HOMPC(fleet, levels, horizon=horizon, dt=0.1, split=split)
    rng = np.random.default_rng(7)
    states = [np.r_[rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)] for _ in range(3)]
    states += [rng.uniform(-2, 2, 2) for _ in range(3)]
    return mpc, states


def _closed_loop(split, steps=25, **kw):
    mpc, states = _fleet_mpc(split, **kw)
    out = []
    for k in range(steps):
        res = mpc.step(states, time=0.1 * k)
        out.append(res)
        states = plant_step(mpc, states, res.inputs)
    return out


def test_split_closed_loop_follows_the_whole_problem():
    split = _closed_loop(True)
    whole = _closed_loop(False)
    assert all(r.solution.blocks >= 6 for r in split)
    assert all(r.solution.blocks == 1 for r in whole)
    solved_by_qp = 0
    for a, b in zip(split, whole):
        np.testing.assert_allclose(a.x, b.x, atol=1e-8)
        for ra, rb in zip(a.solution.levels, b.solution.levels):
            assert ra.rank == rb.rank and ra.nullspace_dim == rb.nullspace_dim
            # held_rows counts rows held in the QPs that ran; a block with no rows at a level runs none
            assert ra.held_rows <= rb.held_rows + rb.dropped_rows
        solved_by_qp += any(r.solver in ("daqp", "quadprog") for r in a.solution.levels)
    assert solved_by_qp >= 5  # the limits were active: the held-row QPs ran, not only closed forms


def test_split_steps_keep_every_level_optimum_of_the_cvxpy_backend():
    mpc, states = _fleet_mpc(True)
    for k in range(12):
        point = mpc.linearise(states, 0.1 * k)
        levels, _ = mpc.build(point)
        res = mpc.step(states, time=0.1 * k)
        if k % 4 == 3:
            ref = solve_hierarchical(levels, backend="cvxpy", fast_paths=False, split=False)
            assert level_disagreement(res.solution, ref) <= 1e-6
        states = plant_step(mpc, states, res.inputs)


def test_coupling_tasks_merge_blocks_and_keep_the_plan():
    """Collision rows couple robot pairs: fewer blocks, the same closed loop as the whole problem."""
    free = _fleet_mpc(True)[0].step(_fleet_mpc(True)[1]).solution.blocks
    split = _closed_loop(True, steps=15, collision=True)
    whole = _closed_loop(False, steps=15, collision=True)
    assert max(r.solution.blocks for r in split) < free
    for a, b in zip(split, whole):
        np.testing.assert_allclose(a.x, b.x, atol=1e-8)


@pytest.mark.parametrize("split", [True, False])
def test_sparse_rows_give_the_dense_plan(monkeypatch, split):
    dense = _closed_loop(split, steps=8)
    monkeypatch.setattr(task_base, "SPARSE_MIN_COLUMNS", 0)
    sparse = _closed_loop(split, steps=8)
    assert sparse[0].solution is not None
    for a, b in zip(sparse, dense):
        np.testing.assert_allclose(a.x, b.x, atol=1e-9)


def test_weighted_mode_and_the_reference_accept_sparse_rows(monkeypatch):
    """Weighted mode (one dense QP) and the explicit reference densify sparse rows; same answer as dense."""
    from hompc.check import solve_lexicographic

    mpc, states = _fleet_mpc("auto")
    mpc.mode = "weighted"
    dense = mpc.step(states)
    point = mpc.linearise(states)
    dense_levels, _ = mpc.build(point)
    monkeypatch.setattr(task_base, "SPARSE_MIN_COLUMNS", 0)
    mpc2, _ = _fleet_mpc("auto")
    mpc2.mode = "weighted"
    sparse = mpc2.step(states)
    np.testing.assert_allclose(sparse.x, dense.x, atol=1e-9)
    sparse_levels, _ = mpc2.build(mpc2.linearise(states))
    assert any(lev.stacked().is_sparse for lev in sparse_levels)
    x_sparse, _ = solve_lexicographic(sparse_levels[:4])
    x_dense, _ = solve_lexicographic(dense_levels[:4])
    np.testing.assert_allclose(x_sparse, x_dense, atol=1e-7)
