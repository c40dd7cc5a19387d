"""``violation_tolerance``: a level of inequalities that ``x_bar`` violates by round-off needs no QP."""

import numpy as np
import pytest
import scipy.sparse as sp

from hompc import HOMPC, Task, TaskError, solve_hierarchical
from hompc.models import Omnidirectional

DENSE_SOLVERS = ("daqp", "quadprog")  # the default backend's two dense solvers (DAQP first)


def _levels(blocks: int, violation: float):
    """Per block: x_0 + x_1 <= -violation (x = 0 violates it by ``violation``), then x_0 + x_1 = 1 (conflicting)."""
    eye = np.eye(blocks)
    wall = Task(C=np.kron(eye, [[1.0, 1.0]]), d=np.full(blocks, -violation), name="wall")
    pull = Task(A=np.kron(eye, [[1.0, 1.0]]), b=np.ones(blocks), name="pull")
    return [wall, pull]


@pytest.mark.parametrize("blocks, split", [(1, False), (3, True)])
def test_a_violation_within_the_tolerance_needs_no_qp(blocks, split):
    """5e-9 over the wall: with tolerance 1e-8 the wall level is skipped, x stays, its rows are held there."""
    sol = solve_hierarchical(_levels(blocks, 5e-9), violation_tolerance=1e-8, split=split)
    wall = sol.levels[0]
    assert wall.solver == "" and np.all(wall.x_partial == 0)
    assert wall.ineq_violation_at_level == pytest.approx(5e-9 * np.sqrt(blocks), rel=1e-6)
    # held where x_bar left it (at C x = 0): the pull raises it by no more than the hold margin
    assert wall.ineq_violation <= (5e-9 + 1.01e-9) * np.sqrt(blocks)
    np.testing.assert_allclose(sol.x, 0.0, atol=2e-9)
    sol.check_priority()


@pytest.mark.parametrize("blocks, split", [(1, False), (3, True)])
def test_without_the_tolerance_the_level_removes_the_violation(blocks, split):
    """The default (0): the same level runs its QP and moves x below the wall."""
    sol = solve_hierarchical(_levels(blocks, 5e-9), split=split)
    wall = sol.levels[0]
    assert wall.solver in DENSE_SOLVERS
    assert wall.ineq_violation_at_level < 1e-13 * np.sqrt(blocks)
    sol.check_priority()


@pytest.mark.parametrize("blocks, split", [(1, False), (3, True)])
def test_a_violation_beyond_the_tolerance_is_solved(blocks, split):
    """1e-6 over the wall is more than 1e-8 * max(1, |d|): the QP runs as without a tolerance."""
    with_tol = solve_hierarchical(_levels(blocks, 1e-6), violation_tolerance=1e-8, split=split)
    without = solve_hierarchical(_levels(blocks, 1e-6), split=split)
    assert with_tol.levels[0].solver in DENSE_SOLVERS
    np.testing.assert_array_equal(with_tol.x, without.x)


def test_the_sparse_steps_skip_the_same_level():
    """The sparse steps (``sparse=True``) share the rule with the dense ones."""
    levels = [Task(A=sp.csr_matrix(t.A), b=t.b, C=sp.csr_matrix(t.C), d=t.d, name=t.name) for t in _levels(4, 5e-9)]
    sol = solve_hierarchical(levels, violation_tolerance=1e-8, split=False, sparse=True)
    assert sol.levels[0].solver == ""
    np.testing.assert_allclose(sol.x, 0.0, atol=2e-9)


@pytest.mark.parametrize("bad", [-1e-9, np.nan, np.inf, "1e-8", None])
def test_a_bad_tolerance_is_a_clear_error(bad):
    with pytest.raises(TaskError, match="violation_tolerance"):
        solve_hierarchical(_levels(1, 0.0), violation_tolerance=bad)
    with pytest.raises(TaskError, match="violation_tolerance"):
        HOMPC([Omnidirectional()], violation_tolerance=bad)


def test_the_mpc_passes_its_tolerance_to_the_solver(monkeypatch):
    """HOMPC uses 1e-8 unless told otherwise, and hands it to every solve."""
    import hompc.mpc as mpc_module

    seen = []
    real = mpc_module.solve_hierarchical

    def spy(levels, **kw):
        seen.append(kw["violation_tolerance"])
        return real(levels, **kw)

    monkeypatch.setattr(mpc_module, "solve_hierarchical", spy)
    for kwargs, expected in (({}, 1e-8), ({"violation_tolerance": 0.0}, 0.0)):
        ctl = HOMPC([Omnidirectional()], **kwargs)
        ctl.step([np.zeros(2)])
        assert seen[-1] == expected
