"""Sparse task rows: the same rows dense and sparse, Task / Level with scipy.sparse matrices, caches."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hompc import Level, Task, TaskError
from hompc.layout import Layout
from hompc.linearisation import LinearisationPoint
from hompc.models import Omnidirectional, Unicycle
from hompc.mpc import HOMPC, TaskLevel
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
    base,
)

DT = 0.1
NC = 3
DENSE, SPARSE = 10**9, 0  # values of SPARSE_MIN_COLUMNS: never / always sparse


def _fleet():
    """Mixed fleet, types interleaved (group order differs from robot order), one robot with half-open limits."""
    return [
        Unicycle(),
        Omnidirectional(),
        Unicycle(discretisation="midpoint"),
        Omnidirectional(input_max=(np.inf, 2.0), rate_min=(-np.inf, -0.5)),
        Unicycle(),
    ]


def _point(fleet, last="all", seed=7):
    """A nominal that is not a rollout (non-zero shooting defects), robots a few metres apart."""
    rng = np.random.default_rng(seed)
    lay = Layout(fleet, NC)
    states = [
        np.column_stack([rng.uniform(-4, 4, (NC + 1, 2)), rng.uniform(-3, 3, (NC + 1, m.n_states - 2))]) for m in fleet
    ]
    inputs = [rng.uniform(-1.5, 1.5, (NC, m.n_inputs)) for m in fleet]
    lasts = [rng.uniform(-1, 1, m.n_inputs) for m in fleet]
    if last == "some":
        lasts[0] = lasts[2] = None
    return LinearisationPoint.along(lay, states, inputs, DT, time=1.0, last_inputs=None if last == "none" else lasts)


def _tasks():
    """Every task type of hompc.tasks, with whole-fleet and partial selections."""
    return [
        Dynamics(),
        Dynamics(robots="unicycle"),
        InputLimits(),
        InputLimits(robots=[3, 4], steps=[-1]),
        InputRateLimits(),
        InputRateLimits(tie_first=False, robots=[0, 3]),
        InputMinimisation(),
        InputMinimisation(robots="omnidirectional", steps=[0]),
        Goal([1.0, 2.0]),
        Goal([[0.0, 1.0], [2.0, 3.0]], robots=[1, 4], steps=[-1]),
        StateGoal("theta", 0.3, robots="unicycle"),
        StateGoal("y", -1.0, robots=[4, 1], steps=[1]),
        CollisionAvoidance(0.5),
        CollisionAvoidance(0.7, pairs=[(0, 3), (4, 1)], linearisation="paper", steps=[-1]),
        ObstacleAvoidance([[0.0, 0.0], [1.0, -1.0]], radius=[0.5, 1.0]),
        ObstacleAvoidance(lambda t: [[t, 0.0]], 1.0, robots=[1], steps=[-1]),
        Formation({(0, 1): 1.0, (2, 3): 2.0, (4, 0): 0.5}),
        Formation([(0, 1, 1.0), (1, 3, 2.0)], form="squared", steps=[-1]),
        CentroidVelocity((0.5, -0.2)),
        CentroidVelocity((0.1, 0.2), robots=[0, 1, 3], steps=[0]),
        Coverage((-10, 10, -10, 10)),
        Coverage((-10, 10, -10, 10), robots=[0, 1, 2]),
    ]


def _toarray(M):
    return M.toarray() if sp.issparse(M) else np.asarray(M)


def _rows(task, point, monkeypatch, threshold):
    monkeypatch.setattr(base, "SPARSE_MIN_COLUMNS", threshold)
    return task.rows(point)


def _assert_same_rows(expected: Task, got: Task):
    """Same shapes and exactly the same entries (sparse matrices compared via toarray)."""
    assert not expected.is_sparse
    for name in ("A", "C"):
        D, M = getattr(expected, name), getattr(got, name)
        assert isinstance(D, np.ndarray) and M.shape == D.shape
        np.testing.assert_array_equal(_toarray(M), D)
    np.testing.assert_array_equal(got.b, expected.b)
    np.testing.assert_array_equal(got.d, expected.d)
    assert (got.n, got.name) == (expected.n, expected.name)


def _assert_sparse(task: Task):
    """Every matrix with rows is a canonical float64 csr_array (zero-row ones may be dense placeholders)."""
    for M in (task.A, task.C):
        if M.shape[0]:
            assert isinstance(M, sp.csr_array) and M.dtype == np.float64 and M.has_canonical_format
    assert task.is_sparse or task.n_eq + task.n_ineq == 0


@pytest.mark.parametrize("last", ["all", "some", "none"])
def test_every_task_writes_the_same_rows_dense_and_sparse(monkeypatch, last):
    """SPARSE_MIN_COLUMNS = 0 (all sparse) and huge (all dense) give exactly the same A, b, C, d."""
    fleet = _fleet()
    point = _point(fleet, last)
    for task in _tasks():
        # twice per mode on the same task object: cache misses and hits, and the mode switch in between
        dense = [_rows(task, point, monkeypatch, DENSE) for _ in range(2)]
        sparse = [_rows(task, point, monkeypatch, SPARSE) for _ in range(2)]
        for t in (*dense, *sparse):
            _assert_same_rows(dense[0], t)
            _assert_same_rows(dense[0], t.dense())
        for t in sparse:
            _assert_sparse(t)


def test_fresh_tasks_agree_with_cached_ones(monkeypatch):
    """A task built fresh in each mode writes what a task that switched modes wrote."""
    point = _point(_fleet())
    for make, make_again in zip(_tasks(), _tasks()):
        dense = _rows(make, point, monkeypatch, DENSE)
        sparse = _rows(make_again, point, monkeypatch, SPARSE)
        _assert_sparse(sparse)
        _assert_same_rows(dense, sparse)


def test_sparse_rows_are_read_only(monkeypatch):
    """Task arrays cannot be changed, sparse ones included (data, indices, indptr)."""
    t = _rows(Dynamics(), _point(_fleet()), monkeypatch, SPARSE)
    for arr in (t.A.data, t.A.indices, t.A.indptr, t.b):
        with pytest.raises(ValueError):
            arr[0] = 1


def test_default_threshold_switches_at_512_columns():
    """scatter is dense below SPARSE_MIN_COLUMNS columns and a CSR array from there on; duplicates add up."""
    assert base.SPARSE_MIN_COLUMNS == 512
    rows, cols, vals = [0, 0, 1, 1], [3, 3, -1, 2], [1.0, 2.0, 5.0, 4.0]
    D = base.scatter(2, 511, rows, cols, vals)
    S = base.scatter(2, 512, rows, cols, vals)
    assert isinstance(D, np.ndarray) and isinstance(S, sp.csr_array)
    assert D[0, 3] == 3.0 and D[1, 2] == 4.0 and np.count_nonzero(D) == 2
    np.testing.assert_array_equal(S.toarray()[:, :511], D)
    assert S.nnz == 2 and S.has_canonical_format


def test_scatter_pattern_equals_scatter(monkeypatch):
    """A reusable Scatter gives what scatter gives, with duplicates and dropped entries, in both modes."""
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 6, 40)
    cols = rng.integers(-2, 9, 40)
    pattern = base.Scatter(6, 9, rows, cols)
    for threshold in (DENSE, SPARSE):
        monkeypatch.setattr(base, "SPARSE_MIN_COLUMNS", threshold)
        for _ in range(3):
            vals = rng.normal(size=40)
            np.testing.assert_array_equal(_toarray(pattern(vals)), _toarray(base.scatter(6, 9, rows, cols, vals)))
        empty = base.Scatter(0, 9, np.zeros(0, int), np.zeros(0, int))(np.zeros(0))
        assert empty.shape == (0, 9) and empty.dtype == np.float64


def test_stack_rows_is_dense_only_when_every_block_is():
    """stack_rows: np.vstack for dense blocks, a CSR matrix as soon as one block is sparse."""
    a, b = np.eye(3), 2 * np.eye(3)
    dense = base.stack_rows([a, b], 3)
    mixed = base.stack_rows([a, sp.csr_array(b)], 3)
    assert isinstance(dense, np.ndarray) and isinstance(mixed, sp.csr_array)
    np.testing.assert_array_equal(mixed.toarray(), dense)


@pytest.mark.parametrize("weights", [(1.0, 1.0, 1.0), (2.0, 0.5, 3.0)])
def test_level_stacks_sparse_rows_like_dense_rows(monkeypatch, weights):
    """Level.stacked: sparse when a task is sparse (dense pieces converted), same numbers, weights kept."""
    point = _point(_fleet())
    tasks = [Dynamics(), InputLimits(), Goal([1.0, 2.0])]
    dense = [_rows(t, point, monkeypatch, DENSE) for t in tasks]
    sparse = [_rows(t, point, monkeypatch, SPARSE) for t in tasks]
    expected = Level(tuple(dense), weights).stacked()
    assert not expected.is_sparse
    for mix in (sparse, [sparse[0], dense[1], dense[2]], [dense[0], sparse[1], dense[2]]):
        got = Level(tuple(mix), weights).stacked()
        assert isinstance(got.A, sp.csr_array) and isinstance(got.C, sp.csr_array)
        _assert_sparse(got)
        _assert_same_rows(expected, got)


def test_level_stacked_single_sparse_task_is_returned_as_is():
    """One task with weight 1: the level is that task (renamed if needed), still sparse."""
    t = Task(A=sp.eye_array(3, format="coo"), b=np.ones(3), name="t")
    assert Level((t,)).stacked() is t
    renamed = Level((t,), name="L").stacked()
    assert renamed.name == "L" and renamed.is_sparse and renamed.A is t.A


def test_mpc_build_is_the_same_dense_and_sparse(monkeypatch):
    """HOMPC.build writes the same levels in both modes (model levels included)."""
    fleet = _fleet()
    mpc = HOMPC(
        fleet,
        [
            CollisionAvoidance(0.5),
            TaskLevel((Formation({(0, 1): 1.0}), CentroidVelocity((0.3, 0.0))), weights=(1.0, 2.0)),
            Goal([2.0, 2.0]),
            InputMinimisation(),
        ],
        horizon=NC,
        dt=DT,
    )
    states = [np.r_[2.0 * i, 1.0 - i, 0.1 * i][: m.n_states] for i, m in enumerate(fleet)]
    point = mpc.linearise(states)
    monkeypatch.setattr(base, "SPARSE_MIN_COLUMNS", DENSE)
    dense, w_dense = mpc.build(point)
    monkeypatch.setattr(base, "SPARSE_MIN_COLUMNS", SPARSE)
    sparse, w_sparse = mpc.build(point)
    assert w_dense == w_sparse
    for ld, ls in zip(dense, sparse, strict=True):
        assert ls.weights == ld.weights and ls.name == ld.name
        _assert_sparse(ls.stacked())
        _assert_same_rows(ld.stacked(), ls.stacked())


# -- Task with scipy.sparse input ------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["csr_array", "csr_matrix", "coo_array", "csc_array", "lil_matrix", "dok_array"])
def test_task_stores_any_sparse_format_as_canonical_csr(fmt):
    """Any scipy.sparse format becomes a float64 csr_array with duplicates summed; the input is not changed."""
    rows, cols, vals = np.array([0, 0, 2, 1]), np.array([1, 1, 0, 3]), np.array([1.0, 2.0, 3.0, 4.0])
    coo = sp.coo_array((vals, (rows, cols)), shape=(3, 4))
    M = getattr(sp, fmt)(coo)
    t = Task(A=M, b=np.ones(3), C=getattr(sp, fmt)(coo), d=np.ones(3), name="s")
    for mat in (t.A, t.C):
        assert isinstance(mat, sp.csr_array) and mat.dtype == np.float64 and mat.has_canonical_format
        np.testing.assert_array_equal(mat.toarray(), coo.toarray())
    assert t.A.nnz == 3
    assert t.is_sparse and t.n == 4 and t.n_eq == 3 and t.n_ineq == 3
    assert "sparse" in repr(t)
    np.testing.assert_array_equal(_toarray(M), coo.toarray())
    if sp.issparse(M) and hasattr(M, "data") and isinstance(M.data, np.ndarray):
        assert M.data.flags.writeable  # the caller's matrix is copied, not frozen


def test_sparse_task_residuals_and_dense_round_trip():
    """eq_residual, ineq_violation work for sparse rows; dense() gives the same task, dense (itself if dense)."""
    rng = np.random.default_rng(3)
    A = sp.random_array((5, 8), density=0.4, rng=rng, format="csr")
    C = sp.random_array((4, 8), density=0.4, rng=rng, format="coo")
    b, d, x = rng.normal(size=5), rng.normal(size=4), rng.normal(size=8)
    t = Task(A=A, b=b, C=C, d=d, name="sparse")
    td = t.dense()
    assert not td.is_sparse and isinstance(td.A, np.ndarray) and isinstance(td.C, np.ndarray)
    assert td.dense() is td and td.name == "sparse" and td.n == 8
    np.testing.assert_array_equal(td.A, A.toarray())
    np.testing.assert_array_equal(td.C, C.toarray())
    np.testing.assert_allclose(t.eq_residual(x), A.toarray() @ x - b, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(t.ineq_violation(x), np.maximum(C.toarray() @ x - d, 0.0), rtol=1e-14, atol=1e-14)
    back = Task(A=sp.csr_array(td.A), b=td.b, C=sp.csr_array(td.C), d=td.d, name="sparse")
    np.testing.assert_array_equal(back.A.toarray(), t.A.toarray())
    with pytest.raises(ValueError):
        td.A[0, 0] = 1.0


def test_sparse_equalities_only_get_dense_zero_row_placeholders():
    """A missing part stays a dense (0, n) placeholder; only the given matrix is sparse."""
    t = Task(A=sp.eye_array(3), b=np.zeros(3), name="eq")
    assert isinstance(t.C, np.ndarray) and t.C.shape == (0, 3) and t.d.shape == (0,)
    assert t.is_sparse and t.ineq_violation(np.ones(3)).shape == (0,)


def test_trusted_accepts_sparse():
    """Task._trusted keeps a canonical csr_array as is, converts other formats, freezes both."""
    A = sp.csr_array(np.eye(2))
    t = Task._trusted(A, np.zeros(2), sp.coo_array(np.ones((1, 2))), np.zeros(1), "trusted")
    assert t.A is A and isinstance(t.C, sp.csr_array) and t.is_sparse and t.n == 2
    assert not A.data.flags.writeable


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(A=sp.csr_array(np.array([[np.nan, 1.0]])), b=[0.0]), "A (shape (1, 2)) has 1 NaN or infinite entries"),
        (dict(C=sp.coo_array(np.array([[0.0, np.inf], [np.inf, 1.0]])), d=[0.0, 0.0]), "C (shape (2, 2)) has 2 NaN"),
        (dict(A=sp.eye_array(2), b=np.ones(3)), "A has shape (2, 2) but b has shape (3,)"),
        (dict(C=sp.csr_array((3, 2)), d=np.ones(2)), "C has shape (3, 2) but d has shape (2,)"),
        (dict(A=sp.eye_array(2), b=np.ones(2), C=sp.eye_array(3), d=np.ones(3)), "disagree on the number of columns"),
        (dict(A=np.eye(2), b=np.ones(2), C=sp.eye_array(3), d=np.ones(3)), "disagree on the number of columns"),
        (dict(A=sp.eye_array(2), b=sp.csr_array(np.ones((2, 1)))), "b must be a dense vector"),
    ],
)
def test_malformed_sparse_task_raises_naming_task_and_shapes(kwargs, fragment):
    """Sparse matrices are validated like dense ones: TaskError naming the task and the shapes."""
    with pytest.raises(TaskError) as info:
        Task(name="bad sparse", **kwargs)
    assert "'bad sparse'" in str(info.value)
    assert fragment in str(info.value)


# -- non-finite values and caches ------------------------------------------------------------


@pytest.mark.parametrize("threshold", [DENSE, SPARSE])
def test_non_finite_rows_still_raise_naming_the_task(monkeypatch, threshold):
    """Rows are checked for NaN even on the fast path: a moving obstacle at NaN fails with the task's name."""
    point = _point(_fleet())
    task = ObstacleAvoidance(lambda t: [[np.nan, 0.0]], 1.0, name="ghost")
    monkeypatch.setattr(base, "SPARSE_MIN_COLUMNS", threshold)
    with pytest.raises(TaskError, match=r"task 'ghost': C \(shape \(15, \d+\)\) has \d+ NaN or infinite"):
        task.rows(point)


def test_nan_last_input_drops_its_rate_rows_as_before():
    """A NaN last input gives no first-step rate rows for it (the rows are dropped, not an error)."""
    fleet = _fleet()
    good = _point(fleet)
    bad = LinearisationPoint.along(
        good.layout,
        [good.states(i) for i in range(5)],
        [good.inputs(i) for i in range(5)],
        DT,
        time=1.0,
        last_inputs=[np.array([np.nan, 0.0]), *good.last_inputs[1:]],
    )
    task = InputRateLimits()
    full, fewer = task.rows(good), task.rows(bad)
    assert fewer.n_ineq == full.n_ineq - 2  # robot 0, step 0, component v: upper and lower row
    assert np.all(np.isfinite(fewer.d))


def test_caches_follow_selection_and_layout_changes():
    """Assigning robots / steps / pairs, or a point on another layout, rebuilds the cached structure."""
    fleet = _fleet()
    point = _point(fleet)
    goal = Goal([1.0, 2.0])
    assert goal.rows(point).n_eq == 2 * 5 * NC
    goal.robots = [0, 3]
    goal.steps = [-1]
    assert goal.rows(point).n_eq == 2 * 2
    np.testing.assert_array_equal(goal.rows(point).A, Goal([1.0, 2.0], robots=[0, 3], steps=[-1]).rows(point).A)
    pairs = CollisionAvoidance(0.5)
    assert pairs.rows(point).n_ineq == 10 * NC
    pairs.pairs = [(0, 1)]
    assert pairs.rows(point).n_ineq == NC
    small = LinearisationPoint.rollout(Layout(fleet[:2], NC), [np.zeros(3), np.ones(2)], [np.zeros((NC, 2))] * 2, DT)
    for task in (Dynamics(), InputLimits(), InputMinimisation(), CentroidVelocity()):
        big_rows, small_rows = task.rows(point), task.rows(small)
        assert big_rows.n == point.layout.n and small_rows.n == small.layout.n
        _assert_same_rows(type(task)().rows(small), small_rows)


@pytest.mark.parametrize("shape", [(0, 804), (5, 0), (0, 0)])
def test_empty_levels_become_empty_csr_of_their_shape(shape):
    """A level without rows (an empty ndarray) and a cut with no rows give csr arrays without entries."""
    from hompc.hqp.held import as_csr, take_rows

    got, want = as_csr(np.zeros(shape)), sp.csr_array(np.zeros(shape))
    assert type(got) is sp.csr_array and got.shape == want.shape and got.nnz == 0
    np.testing.assert_array_equal(got.indptr, want.indptr)
    cut = take_rows(np.zeros(shape), np.zeros(0, dtype=int), np.full(shape[1], -1), 3)
    assert type(cut) is sp.csr_array and cut.shape == (0, 3) and cut.nnz == 0
    assert take_rows(sp.csr_array(np.ones((4, 6))), []).shape == (0, 6)


@pytest.mark.parametrize("seed", range(6))
def test_take_rows_equals_scipys_row_and_column_indexing(seed):
    """take_rows gathers M[rows] (and [:, cols]) with the entries, order and shape that scipy's indexing gives."""
    from hompc.hqp.held import take_rows

    rng = np.random.default_rng(seed)
    M = sp.random_array((40, 30), density=0.15, format="csr", rng=rng)
    M.data[::7] = 0.0  # explicit zeros stay where they are stored
    rows = rng.permutation(40)[: int(rng.integers(0, 40))]
    for X in (M, M.toarray()):
        got, want = take_rows(X, rows), sp.csr_array(X)[rows]
        assert got.shape == want.shape
        for name in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    cols = np.sort(rng.permutation(30)[:12])
    position = np.full(30, -1)
    position[cols] = np.arange(cols.size)
    got, want = take_rows(M, rows, position, cols.size), M[rows][:, cols]
    assert got.shape == want.shape
    np.testing.assert_array_equal(got.toarray(), want.toarray())
    assert got.nnz == want.nnz
