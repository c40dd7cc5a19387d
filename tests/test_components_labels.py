"""``hompc.hqp.components._labels``: the connected components of the coordinates that rows join.

Checked against a plain union-find on random sparse patterns (empty rows, empty matrices,
isolated coordinates): the same partition, numbered in the order of the lowest coordinate.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from hompc.hqp.components import _join, _labels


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
