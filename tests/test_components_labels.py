"""``hompc.hqp.components._labels``: the connected components of the coordinates that rows join.

Checked against a plain union-find on random sparse patterns (empty rows, empty matrices,
isolated coordinates): the same partition, numbered in the order of the lowest coordinate.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from hompc.hqp.components import _join, _labels, _live_region, _rows_with_keys


def _union_find(mats, nz):
    parent = list(range(nz))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for M in mats:
        M = sp.csr_array(M)
        for r in range(M.shape[0]):
            cols = M.indices[M.indptr[r] : M.indptr[r + 1]]
            for c in cols[1:]:
                parent[root(c)] = root(cols[0])
    first = {}
    return np.array([first.setdefault(root(i), len(first)) for i in range(nz)])


@pytest.mark.parametrize("seed", range(25))
def test_labels_equal_a_union_find(seed):
    rng = np.random.default_rng(seed)
    nz = int(rng.integers(1, 80))
    mats = []
    for _ in range(int(rng.integers(0, 4))):
        m = int(rng.integers(0, 40))
        density = float(rng.uniform(0.0, 0.06))
        mats.append(sp.csr_array(sp.random(m, nz, density=density, random_state=int(rng.integers(1 << 30)))))
    np.testing.assert_array_equal(_labels(mats, nz), _union_find(mats, nz))


@pytest.mark.parametrize("seed", range(25))
def test_label_propagation_numbers_as_scipy_does(seed):
    """The propagation and scipy's connected components give the same labels, also with many rows per coordinate."""
    from hompc.hqp.components import _labels_by_scipy

    rng = np.random.default_rng(500 + seed)
    nz = int(rng.integers(1, 300))
    mats = []
    for k in range(int(rng.integers(1, 4))):
        m, density = int(rng.integers(0, 80)), float(rng.uniform(0, 0.08))
        mats.append(sp.csr_array(sp.random(m, nz, density=density, random_state=seed + k)))
    got, want = _labels(mats, nz), _labels_by_scipy([(M.indices, M.indptr) for M in mats if M.shape[0]], nz)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("rounds", [1, None])
def test_a_long_chain_is_labelled_as_one_component(reverse, rounds, monkeypatch):
    """A chain of 3000 coordinates, one row per link, in either order: pointer jumping reaches
    the fixed point within LABEL_ROUNDS; with one round allowed, scipy takes over, alike."""
    import hompc.hqp.components as components

    nz = 3000
    link = np.arange(nz - 1)[::-1] if reverse else np.arange(nz - 1)
    cols = np.stack([link, link + 1], axis=1).ravel()
    M = sp.csr_array((np.ones(cols.size), (np.repeat(np.arange(nz - 1), 2), cols)), shape=(nz - 1, nz))
    calls = []
    by_scipy = components._labels_by_scipy
    monkeypatch.setattr(components, "_labels_by_scipy", lambda *a: calls.append(1) or by_scipy(*a))
    if rounds is not None:
        monkeypatch.setattr(components, "LABEL_ROUNDS", rounds)
    np.testing.assert_array_equal(components._labels([M], nz), np.zeros(nz, dtype=np.int32))
    assert bool(calls) == (rounds is not None)


def test_labels_without_rows_keep_every_coordinate_apart():
    np.testing.assert_array_equal(_labels([sp.csr_array((0, 5))], 5), np.arange(5))
    np.testing.assert_array_equal(_labels([sp.csr_array((3, 5))], 5), np.arange(5))


def _random_mats(rng, nz, count):
    mats = []
    for _ in range(count):
        m = int(rng.integers(0, 30))
        density = float(rng.uniform(0.0, 0.05))
        mats.append(sp.csr_array(sp.random(m, nz, density=density, random_state=int(rng.integers(1 << 30)))))
    return mats


@pytest.mark.parametrize("seed", range(25))
def test_joining_a_partition_by_more_rows_equals_labelling_all_rows(seed):
    """``_join(_labels(first), more)`` is the partition of ``_labels(first + more)`` (numbered apart)."""
    rng = np.random.default_rng(100 + seed)
    nz = int(rng.integers(1, 80))
    first, more = _random_mats(rng, nz, 2), _random_mats(rng, nz, 2)
    joined, direct = _join(_labels(first, nz), more), _labels(first + more, nz)
    pairs = set(zip(joined.tolist(), direct.tolist()))
    assert len(pairs) == len(set(joined.tolist())) == len(set(direct.tolist()))


def _closed_form_by_every_component(M, res, sigma, tau):
    """The closed form walking every component, the free columns one at a time (the layout
    ``components_closed_form`` keeps while it handles the free columns all at once). Each group of
    equal blocks is factored by the same SVD, ``block_minimisers`` and ``_null_entries``: what is
    compared is the grouping and layout."""
    from hompc.hqp.components import _null_entries, _Parts
    from hompc.hqp.nullspace import block_minimisers

    nz = M.shape[1]
    z = np.zeros(nz)
    labels = _labels([M], nz)
    parts = _Parts(labels, np.arange(int(labels.max()) + 1))
    rows, blocks = parts.split(M)
    shapes: dict = {}
    for c, block in enumerate(blocks):
        shapes.setdefault(block.shape, []).append(c)
    rows_V, cols_V, vals_V, rank, width = [], [], [], 0, 0
    for (m_b, _), members in shapes.items():
        cols = np.stack([parts.cols[c] for c in members])
        if m_b == 0:
            rows_V.append(cols.ravel())
            cols_V.append(width + np.arange(cols.size))
            vals_V.append(np.ones(cols.size))
            width += cols.size
            continue
        Ms = np.stack([blocks[c] for c in members])
        rs = np.stack([res[rows[c]] for c in members])
        U, s, Vt = np.linalg.svd(Ms, full_matrices=True)
        z[cols] = block_minimisers(U, s, Vt, rs, sigma)
        r, width = _null_entries(U, s, Vt, cols, tau, width, (rows_V, cols_V, vals_V))
        rank += r
    V = sp.csr_array((np.concatenate(vals_V), (np.concatenate(rows_V), np.concatenate(cols_V))), shape=(nz, width))
    return z, V, rank


@pytest.mark.parametrize("seed", range(20))
def test_closed_form_by_components_handles_free_columns_at_once(seed):
    """Free columns (no row touches them) interleaved with blocks of several shapes: the same z, V and
    rank, entry for entry, as walking every component; and z is the dense regularised least squares."""
    from hompc.hqp.components import components_closed_form

    rng = np.random.default_rng(seed)
    nz = int(rng.integers(4, 120))
    blocks, r0 = [], 0
    col = int(rng.integers(0, 3))
    while col < nz - 1:
        width = int(rng.integers(1, min(4, nz - col) + 1))
        height = int(rng.integers(1, 4))
        cols = np.arange(col, col + width)
        for r in range(height):
            blocks.append((np.full(width, r0 + r), cols, rng.standard_normal(width)))
        r0 += height
        col += width + int(rng.integers(0, 6))  # free columns between blocks
    if seed % 5 == 0:  # a rank-deficient block: one row twice
        rr, cc, vv = blocks[0]
        blocks.append((np.full(cc.size, r0), cc, vv))
        r0 += 1
    rows, cols, vals = (np.concatenate(p) for p in zip(*blocks))
    M = sp.csr_array((vals, (rows, cols)), shape=(r0, nz))
    res = rng.standard_normal(r0)
    z, (V, rank) = components_closed_form(M, res, 1e-6, 1e-6)
    z_ref, V_ref, rank_ref = _closed_form_by_every_component(M, res, 1e-6, 1e-6)
    assert rank == rank_ref
    np.testing.assert_array_equal(z, z_ref)
    assert V.shape == V_ref.shape
    np.testing.assert_array_equal(V.toarray(), V_ref.toarray())
    D = M.toarray()
    np.testing.assert_allclose(z, -np.linalg.solve(D.T @ D + 1e-6 * np.eye(nz), D.T @ res), atol=1e-9)
    np.testing.assert_allclose(D @ V.toarray(), 0.0, atol=1e-9)
    np.testing.assert_allclose((V.T @ V).toarray(), np.eye(V.shape[1]), atol=1e-12)


def _goal_like_level(rng, nz: int = 60):
    """A sparse equality level of a few random blocks in ``nz`` columns (its rows touch some of them)."""
    M = sp.random(9, nz, density=0.08, format="csr", random_state=rng)
    M.data[:] = rng.standard_normal(M.nnz)
    return sp.csr_array(M)


def test_level_factors_are_kept_for_an_equal_level_and_computed_for_another():
    """An equal ``M`` (new arrays, the same entries) gets the kept factors: the same ``V`` object and
    a ``z`` equal to a fresh computation's; a changed entry or another ``tau`` computes them again."""
    import hompc.hqp.components as components

    rng = np.random.default_rng(7)
    M = _goal_like_level(rng)
    res = rng.standard_normal(M.shape[0])
    components._KEPT_FACTORS.clear()
    z1, (V1, rank1) = components.components_closed_form(M, res, 1e-6, 1e-6)
    same = sp.csr_array((M.data.copy(), M.indices.copy(), M.indptr.copy()), shape=M.shape)
    res2 = rng.standard_normal(M.shape[0])
    z2, (V2, rank2) = components.components_closed_form(same, res2, 1e-6, 1e-6)
    assert V2 is V1 and rank2 == rank1
    components._KEPT_FACTORS.clear()
    z_fresh, (V_fresh, _) = components.components_closed_form(same, res2, 1e-6, 1e-6)
    np.testing.assert_array_equal(z2, z_fresh)
    np.testing.assert_array_equal(V2.toarray(), V_fresh.toarray())
    with pytest.raises(ValueError):  # shared between calls: read-only
        V1.data[0] = 1.0
    changed = same.copy()
    changed.data[0] += 1.0
    _, (V3, _) = components.components_closed_form(changed, res, 1e-6, 1e-6)
    assert V3 is not V_fresh
    np.testing.assert_allclose(changed.toarray() @ V3.toarray(), 0.0, atol=1e-12)
    _, (V4, _) = components.components_closed_form(changed, res, 1e-6, 1e-3)
    assert V4 is not V3


def test_level_factors_keep_only_the_most_recent():
    import hompc.hqp.components as components

    rng = np.random.default_rng(8)
    components._KEPT_FACTORS.clear()
    first = _goal_like_level(rng, nz=40)
    _, (V_first, _) = components.components_closed_form(first, np.ones(9), 1e-6, 1e-6)
    for nz in range(41, 41 + components.LEVEL_FACTORS_KEPT):  # other shapes push it out
        components.components_closed_form(_goal_like_level(rng, nz=nz), np.ones(9), 1e-6, 1e-6)
    assert len(components._KEPT_FACTORS) == components.LEVEL_FACTORS_KEPT
    _, (V_again, _) = components.components_closed_form(first, np.ones(9), 1e-6, 1e-6)
    assert V_again is not V_first
    np.testing.assert_array_equal(V_again.toarray(), V_first.toarray())


@pytest.mark.parametrize("seed", range(20))
def test_the_live_region_is_the_union_find_components_of_the_goal_columns(seed):
    # the goal level's columns (a robot's) and the working rows: the coordinates reached are those
    # of the components holding a goal column, the live rows those inside them
    rng = np.random.default_rng(100 + seed)
    nz = int(rng.integers(8, 90))
    W = sp.random_array(
        (int(rng.integers(1, 50)), nz), density=float(rng.uniform(0.02, 0.08)), random_state=rng, format="csr"
    )
    W = sp.csr_array(W[np.diff(W.indptr) > 0])  # every working row has an entry (the drop test)
    cols_M = np.unique(rng.integers(0, nz, size=int(rng.integers(1, 6))))
    Z, live = _live_region(cols_M, W.indptr, W.indices, nz)
    labels = _union_find([W], nz)
    want = np.isin(labels, labels[cols_M])
    assert np.array_equal(Z, np.flatnonzero(want))
    assert np.array_equal(live, want[W.indices[W.indptr[:-1]]])


@pytest.mark.parametrize("seed", range(10))
def test_rows_with_keys_equal_isin_with_repeated_keys(seed):
    rng = np.random.default_rng(seed)
    keys = rng.integers(0, 40, size=int(rng.integers(1, 200)))  # repeats: equal rows share a key
    order = np.argsort(keys, kind="stable")
    wanted = rng.integers(0, 50, size=int(rng.integers(1, 30)))  # repeats and keys no row has
    assert np.array_equal(_rows_with_keys(keys[order], order, wanted), np.isin(keys, wanted))
