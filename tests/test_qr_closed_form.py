"""The certified QR in place of the SVD of eqs. (6)-(7) (hompc.hqp.nullspace.qr_factor, qr_closed_form).

A large equality level's closed form and null space come from a pivoted QR of
``A_p N_{p-1}`` when its rank can be certified to be the SVD's (``#{sigma_i >
tau}``) and the matrix is rank deficient to working precision. These tests
compare it with the SVD (rank, null-space projector, regularised least
squares), check that it refuses the cases it cannot certify, and that a
hierarchy solved through it equals the reference path and cvxpy.
"""

import numpy as np
import pytest

from hompc import Task, solve_hierarchical
from hompc.check import level_disagreement
from hompc.hqp import nullspace

TAU = 1e-6
SIGMA = 1e-6


def _low_rank(rng, m, n, r, scale=1.0):
    return scale * (rng.normal(size=(m, r)) @ rng.normal(size=(r, n)))


def _svd_reference(M, res):
    U, s, Vt = np.linalg.svd(M, full_matrices=True)
    q = s.size
    z = -(Vt[:q].T @ ((s / (s * s + SIGMA)) * (U[:, :q].T @ res)))
    r = int(np.count_nonzero(s > TAU))
    return z, Vt[r:].T, r


def _spectrum(rng, m, n, s):
    """U diag(s) V^T with random orthogonal U (m, m), V (n, n); s padded with zeros."""
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    S = np.zeros((m, n))
    S[: len(s), : len(s)] = np.diag(s)
    return U @ S @ V.T


def _check_against_svd(M, res, f):
    m, n = M.shape
    z_svd, V_svd, r_svd = _svd_reference(M, res)
    assert f.rank == r_svd
    V = f.null_basis()
    assert V.shape == (n, n - r_svd)
    np.testing.assert_allclose(V.T @ V, np.eye(n - r_svd), atol=1e-13)
    np.testing.assert_allclose(V @ V.T, V_svd @ V_svd.T, atol=1e-12)  # the same subspace
    z = nullspace.qr_closed_form(f, res, SIGMA)
    if z is not None:
        # both are the regularised least squares; the SVD's own terms from the round-off
        # singular values (about eps ||M|| / sigma) bound how far they can agree
        noise = 1e3 * np.finfo(float).eps * np.linalg.norm(M) / SIGMA * np.linalg.norm(res)
        assert np.abs(z - z_svd).max() <= 1e-10 * max(1.0, np.abs(z_svd).max()) + noise
    return z


@pytest.mark.parametrize("seed", range(30))
def test_certified_factor_has_the_svd_rank_null_space_and_closed_form(seed):
    """Singular values in [0.1, 1] times a scale, the rest exactly zero: certified and solved."""
    rng = np.random.default_rng(seed)
    m, n = (int(v) for v in rng.integers(16, 48, size=2))
    r = int(rng.integers(0, min(m, n) + 1))
    M = _spectrum(rng, m, n, 10.0 ** rng.uniform(-1, 1) * rng.uniform(0.1, 1.0, r))
    f = nullspace.qr_factor(M, TAU)
    assert f is not None, "an exactly low-rank, well-conditioned matrix is certified"
    assert f.rank == r
    assert _check_against_svd(M, rng.normal(size=m), f) is not None


@pytest.mark.parametrize("seed", range(30))
def test_whatever_is_certified_agrees_with_the_svd(seed):
    """Random low-rank products (wide spectra, any scale): accepted answers equal the SVD's."""
    rng = np.random.default_rng(100 + seed)
    m, n = (int(v) for v in rng.integers(16, 48, size=2))
    r = int(rng.integers(0, min(m, n) + 1))
    M = _low_rank(rng, m, n, r, scale=10.0 ** rng.uniform(-3, 3))
    f = nullspace.qr_factor(M, TAU)
    if f is not None:
        _check_against_svd(M, rng.normal(size=m), f)


def test_full_rank_square_and_wide_and_tall_shapes():
    rng = np.random.default_rng(7)
    for m, n in [(20, 20), (16, 40), (40, 16)]:
        M = rng.normal(size=(m, n))
        f = nullspace.qr_factor(M, TAU)
        assert f is not None and f.rank == min(m, n)
        assert f.null_basis().shape == (n, n - min(m, n))
        res = rng.normal(size=m)
        np.testing.assert_allclose(nullspace.qr_closed_form(f, res, SIGMA), _svd_reference(M, res)[0], atol=1e-11)


def test_a_small_but_nonzero_singular_value_below_tau_is_refused():
    """sigma_{r+1} = 1e-8 < tau: the SVD puts that direction in the null space, the QR's would tilt."""
    rng = np.random.default_rng(3)
    assert nullspace.qr_factor(_spectrum(rng, 20, 20, np.r_[np.linspace(1.0, 0.5, 10), 1e-8]), TAU) is None


@pytest.mark.parametrize("near", [0.5e-6, 1e-6, 1.01e-6])
def test_a_singular_value_at_tau_is_refused(near):
    """Where round-off decides the SVD's rank test, the QR cannot vouch for it."""
    rng = np.random.default_rng(4)
    s = np.r_[np.linspace(1.0, 0.5, 10), near]
    assert nullspace.qr_factor(_spectrum(rng, 20, 20, s), TAU) is None


def test_a_singular_value_just_above_tau_counts_when_certified():
    rng = np.random.default_rng(4)
    M = _spectrum(rng, 20, 20, np.r_[np.linspace(1.0, 0.5, 10), 2e-6])
    f = nullspace.qr_factor(M, TAU)
    assert f is not None and f.rank == 11
    _check_against_svd(M, rng.normal(size=20), f)


def test_ill_conditioned_normal_equations_are_left_to_the_svd():
    rng = np.random.default_rng(5)
    s = np.r_[1e3, np.linspace(1.0, 0.5, 8), 1e-4]  # certified rank 10, kappa(normal equations) ~ 1e14
    f = nullspace.qr_factor(_spectrum(rng, 20, 20, s), TAU)
    assert f is not None and f.rank == 10
    assert nullspace.qr_closed_form(f, rng.normal(size=20), SIGMA) is None


def test_non_finite_input_is_refused():
    M = np.ones((20, 20))
    M[3, 4] = np.nan
    assert nullspace.qr_factor(M, TAU) is None


def _formation_like(seed, n=40):
    """A first level that splits into blocks, then one large rank-deficient equality level."""
    rng = np.random.default_rng(seed)
    blocks = np.kron(np.eye(n // 8), rng.normal(size=(2, 8)))  # (n/4, n): 5 independent blocks
    first = Task(A=blocks, b=rng.normal(size=n // 4), name="first")
    limits = Task(C=np.vstack([np.eye(n), -np.eye(n)]), d=np.full(2 * n, 4.0), name="limits")
    big = Task(A=_low_rank(rng, 24, n, 14), b=rng.normal(size=24), name="big")
    last = Task(A=np.eye(n), b=rng.normal(size=n), name="last")
    return [first, limits, big, last]


@pytest.mark.parametrize("seed", range(6))
def test_hierarchy_through_the_qr_equals_the_reference_and_cvxpy(seed, monkeypatch):
    levels = _formation_like(seed)
    used = []
    factor = nullspace.qr_factor
    monkeypatch.setattr(nullspace, "qr_factor", lambda M, tau: used.append(factor(M, tau)) or used[-1])
    sol = solve_hierarchical(levels)
    assert any(f is not None for f in used), "the large level took the certified QR"
    sol.check_priority()
    assert sol.levels[2].rank == 14
    ref = solve_hierarchical(levels, fast_paths=False)  # SVD and the full QP at every level
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-9)
    assert [r.rank for r in sol.levels] == [r.rank for r in ref.levels]
    assert [r.nullspace_dim for r in sol.levels] == [r.nullspace_dim for r in ref.levels]
    assert level_disagreement(sol, solve_hierarchical(levels, backend="cvxpy", fast_paths=False)) <= 1e-6


def test_a_refused_factor_falls_back_to_the_svd(monkeypatch):
    levels = _formation_like(0)
    monkeypatch.setattr(nullspace, "qr_factor", lambda M, tau: None)
    sol = solve_hierarchical(levels)
    ref = solve_hierarchical(levels, fast_paths=False)
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-9)
    assert [r.rank for r in sol.levels] == [r.rank for r in ref.levels]
