"""Independent blocks (hompc.blocks): solving them apart is solving the whole hierarchy.

Random hierarchies are glued block-diagonally (columns and rows shuffled) and
solved with and without the split; each block's per-level residuals must equal
those of the block solved alone, and the per-level results must equal the
cvxpy backend on the whole problem without any shortcut.
"""

import warnings

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from hompc import Task, solve_hierarchical
from hompc.backends.cvxpy_backend import INTERIOR_POINT
from hompc.blocks import find_blocks
from hompc.check import level_disagreement, sigma_limit, solution_scale
from hompc.errors import SolverError, TaskError
from hompc.random_tasks import KINDS, Spec, block_diagonal, build

specs = st.builds(
    Spec,
    n=st.integers(1, 6),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=8).map(tuple),
    seed=st.integers(0, 2**31 - 1),
)


def _copies(spec: Spec, count: int, seed: int) -> list[list[Task]]:
    """``count`` hierarchies with the shapes of ``spec`` and perturbed targets (one batched group)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        tasks = []
        for t in build(spec):
            tasks.append(
                Task(A=t.A, b=t.b + rng.normal(size=t.n_eq), C=t.C, d=t.d + rng.normal(size=t.n_ineq), name=t.name)
            )
        out.append(tasks)
    return out


def _block_residuals(sol, tasks, part, level):
    A, b, C, d = tasks[level].A, tasks[level].b, tasks[level].C, tasks[level].d
    eq = A[part["eq"][level]] @ sol.x - b[part["eq"][level]]
    viol = np.maximum(C[part["ineq"][level]] @ sol.x - d[part["ineq"][level]], 0)
    return float(np.linalg.norm(eq)), float(np.linalg.norm(viol))


@given(specs, st.integers(1, 4), st.lists(specs, max_size=2), st.integers(0, 2**31 - 1))
# found by the explore profile: every held row of a level dropped (||c N|| = 0) and the QP's answer
# 4e-16 above one of them; a dropped row is not checked against its bound (it cannot move)
@example(
    spec=Spec(n=1, kinds=("eq", "eq"), seed=0),
    copies=1,
    others=[
        Spec(n=2, kinds=("rank_deficient", "both"), seed=639),
        Spec(n=3, kinds=("rank_deficient", "eq", "eq"), seed=4128),
    ],
    seed=0,
)
def test_split_equals_each_block_alone_and_the_whole(spec, copies, others, seed):
    hierarchies = _copies(spec, copies, seed) + [build(s) for s in others]
    tasks, parts = block_diagonal(hierarchies, seed)
    split = solve_hierarchical(tasks, split=True)
    assert split.blocks >= len(hierarchies)
    split.check_priority()
    scale = solution_scale(split)
    # every block, level by level, as if solved alone
    for h, part in zip(hierarchies, parts):
        alone = solve_hierarchical(h, split=False)
        for p, rep in enumerate(alone.levels):
            eq, viol = _block_residuals(split, tasks, part, p)
            assert abs(eq - rep.eq_residual) <= 1e-6 * scale
            assert abs(viol - rep.ineq_violation) <= 1e-6 * scale
    # the whole problem without split or shortcuts: the same computation, to round-off
    whole = solve_hierarchical(tasks, backend="quadprog", fast_paths=False, split=False)
    assert level_disagreement(split, whole) <= 1e-6
    # the batched QPs of every level, without shortcuts, agree with the whole problem too
    split_qp = solve_hierarchical(tasks, backend="quadprog", fast_paths=False, split=True)
    assert level_disagreement(split_qp, whole) <= 1e-6
    # and the paper-like backend on the whole problem, where it is a trustworthy referee: its
    # active-set answer, not flagged inaccurate, and a hierarchy whose result does not hinge on
    # sigma (hompc.check.sigma_limit). Its fallbacks are not: the explore profile found a glued
    # problem where the Clarabel fallback is 1 % off while quadprog matches the explicit
    # lexicographic reference to 1e-6. Those cases rest on the two checks above.
    if sigma_limit(tasks) is None:
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ref = solve_hierarchical(tasks, backend="cvxpy", fast_paths=False, split=False)
        except SolverError:
            return
    if any(ipm in r.solver for ipm in INTERIOR_POINT for r in ref.levels) or any(
        "inaccurate" in str(w.message) for w in caught
    ):
        return
    gap = level_disagreement(split, ref)
    assert gap <= 1e-6, f"split and cvxpy differ by {gap:.3g}"


def test_blocks_of_equal_shape_are_batched_and_ranks_may_differ():
    """Three omni-like blocks of equal shape; one has a rank-deficient level, so the batch splits by rank."""
    rng = np.random.default_rng(3)
    hierarchies = []
    for j in range(3):
        A1 = rng.normal(size=(2, 4))
        if j == 1:
            A1[1] = 2 * A1[0]  # rank 1 instead of 2
        C2 = np.vstack([np.eye(4), -np.eye(4)])
        hierarchies.append(
            [
                Task(A=A1, b=rng.normal(size=2), name="eq"),
                Task(C=C2, d=np.full(8, 0.3), name="box"),
                Task(A=rng.normal(size=(3, 4)), b=rng.normal(size=3) * 5, name="goal"),
            ]
        )
    tasks, parts = block_diagonal(hierarchies, seed=1)
    blocks = find_blocks(tasks)
    assert blocks.n_blocks == 3 and len(blocks.groups) == 1 and blocks.groups[0].size == 3
    split = solve_hierarchical(tasks, split=True)
    whole = solve_hierarchical(tasks, split=False)
    assert split.levels[0].rank == whole.levels[0].rank == 5
    assert [r.nullspace_dim for r in split.levels] == [r.nullspace_dim for r in whole.levels]
    np.testing.assert_allclose(split.x, whole.x, atol=1e-9)
    for a, b in zip(split.levels, whole.levels):
        np.testing.assert_allclose(a.x_global, b.x_global, atol=1e-9)
        assert a.held_rows == b.held_rows and a.dropped_rows == b.dropped_rows
        # the whole step moves every block, so its bound also counts the held rows of blocks whose
        # own level had nothing to do: never below the split's (per-block l2 norms combined)
        assert a.drift_bound <= b.drift_bound * (1 + 1e-12)
    assert any(r.drift_bound > 0 for r in whole.levels)
    ref = solve_hierarchical(tasks, backend="cvxpy", fast_paths=False, split=False)
    assert level_disagreement(split, ref) <= 1e-6


def test_one_block_is_not_split_and_free_columns_stay_zero():
    A = np.array([[1.0, 1.0, 0.0]])
    assert find_blocks([Task(A=A, b=np.ones(1))]) is not None  # column 2 is untouched: its own block
    assert find_blocks([Task(A=np.ones((1, 3)), b=np.ones(1))]) is None
    sol = solve_hierarchical([Task(A=A, b=np.ones(1))], split=True)
    assert sol.blocks == 2 and sol.x[2] == 0.0
    np.testing.assert_allclose(sol.x[:2], 0.5, atol=1e-5)


def test_zero_rows_are_kept_in_the_report():
    """A row with no entries cannot be met or moved; it still counts in the level residual."""
    A = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    sol = solve_hierarchical([Task(A=A, b=np.array([1.0, 2.0, 3.0]))], split=True)
    assert sol.blocks == 2
    assert sol.levels[0].eq_residual == pytest.approx(3.0, abs=1e-5)


def test_bad_split_option():
    with pytest.raises(TaskError, match="split"):
        solve_hierarchical([Task(A=np.eye(2), b=np.ones(2))], split="yes")


class _LyingBackend:
    """Answers every level QP with a large step: the solver layer must catch it, block or not."""

    name = "liar"

    def solve_level(self, prob):
        return np.full(prob.nz, 10.0), np.zeros(prob.k)


class _FailingBackend:
    name = "failing"

    def solve_level(self, prob):
        from hompc.backends import QPFailure

        raise QPFailure("numerical trouble")


def _two_boxed_blocks():
    box = Task(C=np.vstack([np.eye(4), -np.eye(4)]), d=np.ones(8), name="box")
    goal = Task(A=np.eye(4), b=np.array([5.0, 0.0, -5.0, 0.0]), name="goal")
    return [box, goal]


@pytest.mark.parametrize("backend", [_LyingBackend(), _FailingBackend()])
def test_a_bad_block_answer_is_never_silent(backend):
    """Four independent 1-variable blocks, batched: a wrong or failed level QP raises, naming the level."""
    levels = _two_boxed_blocks()
    assert find_blocks(levels).n_blocks == 4
    with pytest.raises(SolverError) as err:
        solve_hierarchical(levels, backend=backend, split=True)
    assert err.value.level == 1 and err.value.tasks == ("goal",)
    message = str(err.value)
    assert "strict priority would be lost" in message or "numerical trouble" in message


def test_a_remembered_split_is_dropped_when_new_rows_couple_its_blocks():
    """Same shapes, new coupling: the cached split no longer fits, the blocks are searched again."""
    rng = np.random.default_rng(5)
    A = np.zeros((4, 80))
    A[0, :40] = rng.normal(size=40)
    A[1, 40:] = rng.normal(size=40)
    A[2, :40] = rng.normal(size=40)
    A[3, 40:] = rng.normal(size=40)
    C = np.vstack([np.eye(80), -np.eye(80)])
    levels = [Task(A=A, b=np.ones(4), name="eq"), Task(C=C, d=np.full(160, 0.5), name="box")]
    assert find_blocks(levels).n_blocks == 2
    coupled = A.copy()
    coupled[3, 0] = 1.0  # row 3 now ties the two halves together
    levels2 = [Task(A=coupled, b=np.ones(4), name="eq"), levels[1]]
    assert find_blocks(levels2) is None
    a = solve_hierarchical(levels2, split=True)
    b = solve_hierarchical(levels2, split=False)
    assert a.blocks == 1
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)


def test_first_level_solved_by_blocks_when_only_later_levels_couple(monkeypatch):
    """Dynamics-like first level (block diagonal), a coupling second level: the per-block closed form
    and null space of the first level give the results of one SVD, level by level."""
    from hompc.hqp import nullspace

    rng = np.random.default_rng(11)
    blocks = [rng.normal(size=(6, 10)) for _ in range(5)]
    A1 = np.zeros((30, 50))
    for j, Bj in enumerate(blocks):
        A1[6 * j : 6 * j + 6, 10 * j : 10 * j + 10] = Bj
    A1[5] = 0.0  # a zero row in one block: rank 5 there, 6 elsewhere
    couple = rng.normal(size=(8, 50))  # every block in every row
    box = np.vstack([np.eye(50), -np.eye(50)])
    levels = [
        Task(A=A1, b=rng.normal(size=30), name="dynamics-like"),
        Task(C=box, d=np.full(100, 2.0), name="box"),
        Task(A=couple, b=10 * rng.normal(size=8), name="coupling"),
    ]
    assert find_blocks(levels) is None  # the hierarchy is one block
    with_blocks = solve_hierarchical(levels)
    assert with_blocks.levels[0].rank == 29
    monkeypatch.setattr(nullspace, "BLOCKWISE_MIN_ROWS", 10**9)
    one_svd = solve_hierarchical(levels)
    np.testing.assert_allclose(with_blocks.x, one_svd.x, atol=1e-10)
    assert [r.nullspace_dim for r in with_blocks.levels] == [r.nullspace_dim for r in one_svd.levels]
    ref = solve_hierarchical(levels, backend="cvxpy", fast_paths=False)
    assert level_disagreement(with_blocks, ref) <= 1e-6


def test_sparse_rows_of_one_block_are_solved_whole():
    """A coupled hierarchy given as scipy.sparse rows is one block: solved whole, as its dense copy."""
    import scipy.sparse as sp

    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 60))
    C = np.vstack([np.eye(60), -np.eye(60)])
    dense = [Task(A=A, b=rng.normal(size=3), name="eq"), Task(C=C, d=np.full(120, 0.1), name="box")]
    sparse = [Task(A=sp.csr_array(t.A), b=t.b, C=sp.csr_array(t.C), d=t.d, name=t.name) for t in dense]
    assert find_blocks([t for t in sparse]) is None
    a, b = solve_hierarchical(sparse), solve_hierarchical(dense)
    assert a.blocks == 1
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)


def test_a_remembered_single_block_is_searched_again_when_its_links_vanish():
    """Same shapes as a connected hierarchy, but the rows that linked the halves are gone: two blocks."""
    rng = np.random.default_rng(8)
    A = rng.normal(size=(4, 60))
    levels = [Task(A=A, b=np.ones(4), name="eq")]
    assert find_blocks(levels) is None  # remembered as one block, with the entries that prove it
    apart = np.zeros_like(A)
    apart[:2, :30] = A[:2, :30]
    apart[2:, 30:] = A[2:, 30:]
    split = find_blocks([Task(A=apart, b=np.ones(4), name="eq")])
    assert split is not None and split.n_blocks == 2


def test_first_level_factors_are_reused_only_for_the_same_rows():
    """The block-diagonal first level is factorised once per distinct matrix; a changed matrix is refactorised."""
    from hompc.hqp import nullspace

    rng = np.random.default_rng(4)

    def levels(A1):
        couple = np.ones((2, 50))
        return [Task(A=A1, b=np.arange(30.0), name="dyn"), Task(A=couple, b=np.array([1.0, 2.0]), name="couple")]

    A1 = np.zeros((30, 50))
    for j in range(5):
        A1[6 * j : 6 * j + 6, 10 * j : 10 * j + 10] = rng.normal(size=(6, 10))
    first = solve_hierarchical(levels(A1))
    again = solve_hierarchical(levels(A1.copy()))
    np.testing.assert_array_equal(first.x, again.x)
    _, (_, N, _) = nullspace.FIRST_LEVEL_CACHE[("blocks", A1.shape, 1e-6)]
    assert not N.flags.writeable  # the shared null-space basis cannot be changed in place
    A2 = A1.copy()
    A2[0, 0] += 1.0
    changed = solve_hierarchical(levels(A2))
    fresh = solve_hierarchical(levels(A2), split=False, fast_paths=False)
    assert level_disagreement(changed, fresh) <= 1e-8
    assert not np.allclose(changed.x, first.x)


def test_batched_first_level_factors_are_reused_only_for_the_same_rows(monkeypatch):
    """Equal independent blocks (batched): their first level is factorised once per distinct stack."""
    from hompc.hqp import nullspace

    rng = np.random.default_rng(6)
    svds = []
    real_svd = np.linalg.svd
    monkeypatch.setattr(nullspace.np.linalg, "svd", lambda M, **kw: svds.append(M.shape) or real_svd(M, **kw))

    def levels(A1):
        goal = np.kron(np.eye(6), np.ones((1, 4)))  # one row per block, no coupling
        box = np.vstack([np.eye(24), -np.eye(24)])
        return [
            Task(A=A1, b=np.arange(12.0), name="dyn"),
            Task(C=box, d=np.full(48, 0.3), name="box"),
            Task(A=goal, b=np.arange(6.0), name="goal"),
        ]

    A1 = np.kron(np.eye(6), rng.normal(size=(2, 4)))  # six equal-shape blocks of 2 x 4
    first = solve_hierarchical(levels(A1), split=True)
    assert first.blocks == 6
    n_first = len(svds)
    again = solve_hierarchical(levels(A1.copy()), split=True)
    np.testing.assert_array_equal(first.x, again.x)
    assert len(svds) - n_first == n_first - 1  # the first level's batched SVD was reused
    A2 = A1.copy()
    A2[0, 0] += 1.0
    changed = solve_hierarchical(levels(A2), split=True)
    fresh = solve_hierarchical(levels(A2), split=False, fast_paths=False)
    assert level_disagreement(changed, fresh) <= 1e-8
    assert not np.allclose(changed.x, first.x)


def test_the_one_block_witness_keeps_only_rows_that_link_columns():
    """Box rows touch one column each: they link nothing, so the remembered proof of one block skips them."""
    import hompc.blocks as blocks

    rng = np.random.default_rng(9)
    box = Task(C=np.vstack([np.eye(60), -np.eye(60)]), d=np.ones(120), name="box")
    chain = np.zeros((59, 60))
    chain[np.arange(59), np.arange(59)] = 1.0
    chain[np.arange(59), np.arange(1, 60)] = rng.normal(size=59)  # row j links columns j and j + 1
    levels = [box, Task(A=chain, b=np.ones(59), name="chain")]
    blocks._CACHE.clear()
    assert find_blocks(levels) is None
    ((kind, witness),) = blocks._CACHE.values()
    assert kind is blocks._connected and set(witness) == {2}  # only the chain's A (matrix 2)
    assert sum(len(v) for v in witness.values()) == 2 * 59  # both entries of every chain row


@given(specs, st.integers(1, 4), st.lists(specs, max_size=3), st.integers(0, 2**31 - 1))
def test_sparse_and_dense_rows_give_the_same_blocks(spec, copies, others, seed):
    """The sparse search (one pass per matrix over all groups) cuts the blocks the dense search cuts.

    Several groups of equal shape, zero rows and empty levels included; the same columns, row
    indices and entries, bit for bit, in the same order; also for blocks cut out on demand.
    """
    import scipy.sparse as sp

    import hompc.blocks

    stacked, _ = block_diagonal(_copies(spec, copies, seed) + [build(s) for s in others], seed=seed)
    zero = stacked[0]  # a zero row: it touches no column and goes with the first block
    stacked[0] = Task(
        A=np.vstack([zero.A, np.zeros((1, zero.n))]), b=np.append(zero.b, 1.0), C=zero.C, d=zero.d, name=zero.name
    )
    sparse = [Task(A=sp.csr_array(t.A), b=t.b, C=sp.csr_array(t.C), d=t.d, name=t.name) for t in stacked]
    hompc.blocks._CACHE.clear()
    want = find_blocks(stacked)
    hompc.blocks._CACHE.clear()
    wide = hompc.blocks.DENSE_ON_DEMAND_COLUMNS
    for on_demand in (wide, 0):  # 0: every group of one block is cut out when first read
        hompc.blocks.DENSE_ON_DEMAND_COLUMNS = on_demand
        try:
            got = find_blocks(sparse)
        finally:
            hompc.blocks.DENSE_ON_DEMAND_COLUMNS = wide
        if want is None:
            assert got is None
            return
        assert (got.n, got.n_blocks, len(got.groups)) == (want.n, want.n_blocks, len(want.groups))
        for g, w in zip(got.groups, want.groups):
            assert np.array_equal(g.cols, w.cols)
            assert all(np.array_equal(a, b) for a, b in zip(g.rows, w.rows))
            for lg, lw in zip(g.levels, w.levels):
                for a, b in zip(lg, lw):
                    assert a.shape == b.shape and np.array_equal(a, b)


def test_levels_without_rows_in_a_block_are_recorded_without_being_solved(monkeypatch):
    """A block skips the levels that have no rows in it (first, middle and last levels here); the
    per-level record is the one the full steps write, bit for bit (and the whole problem's, to round-off)."""
    from hompc.hqp.block import OneBlock

    rng = np.random.default_rng(7)
    n, width = 12, 4  # three blocks of four columns

    def rows(block: int, m: int) -> np.ndarray:
        M = np.zeros((m, n))
        M[:, block * width : (block + 1) * width] = rng.normal(size=(m, width))
        return M

    def eq(*blocks, m=2):
        A = np.vstack([rows(j, m) for j in blocks])
        return {"A": A, "b": rng.normal(size=A.shape[0])}

    def ineq(*blocks, m=3):
        C = np.vstack([rows(j, m) for j in blocks])
        return {"C": C, "d": rng.normal(size=C.shape[0]) - 1.0}

    levels = [
        Task(**eq(0, 1), name="first: blocks 0 and 1"),  # block 2 starts with an empty level
        Task(**ineq(0), name="limits of block 0"),
        Task(**eq(1, m=1), name="goal of block 1"),
        Task(**eq(2), **ineq(0), name="goal of block 2, limits of block 0"),
        Task(**eq(0, m=1), name="goal of block 0"),  # the last level: empty for blocks 1 and 2
    ]
    begun = []
    real_begin = OneBlock.begin
    monkeypatch.setattr(OneBlock, "begin", lambda self, i: (begun.append((int(self.cols[0]), i)), real_begin(self, i)))
    split = solve_hierarchical(levels, split=True)
    assert split.blocks == 3
    assert sorted(begun) == [(0, 0), (0, 1), (0, 3), (0, 4), (4, 0), (4, 2), (8, 3)]
    # every level through the full steps: the same record, bit for bit
    monkeypatch.setattr(OneBlock, "skip_empty", lambda self, p: p)
    full = solve_hierarchical(levels, split=True)
    assert len(begun) == 7 + 3 * 5
    for a, b in zip(split.levels, full.levels):
        assert np.array_equal(a.x_global, b.x_global), a.name
        fields = ("rank", "nullspace_dim", "held_rows", "dropped_rows", "hold_tolerance", "drift_bound", "solver")
        assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields], a.name
    monkeypatch.undo()
    split.check_priority()
    # and the whole problem, not split (to round-off: its QPs hold other blocks' rows too)
    assert level_disagreement(split, solve_hierarchical(levels, split=False)) <= 1e-6
