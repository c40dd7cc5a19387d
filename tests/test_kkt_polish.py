"""The exact answer of a large sparse component: PIQP names the active rows, one KKT solve makes it exact.

Checked against quadprog's dense active set on random strictly convex QPs, on degenerate vertices
(more active rows than variables), on a degenerate QP captured from a circle-swap jam, and on a
wrong face, which the check must refuse.
"""

from pathlib import Path

import numpy as np
import pytest
import quadprog
import scipy.sparse as sp

from hompc.hqp.components import KKT_DELTA, KKT_TIGHT, _kkt_face, _kkt_polish, _kkt_upper, _piqp_polished


def _quadprog(Q, p, G, rhs):
    """quadprog's optimum of ``min 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= rhs`` (the reference)."""
    return quadprog.solve_qp(0.5 * (Q + Q.T), -p, np.ascontiguousarray(-G.T), -rhs, 0)[0]


def _random_qp(seed: int, robots: int = 12, duplicates: int = 0):
    """A level QP shaped like a jam: a 6 x 6 block of ``Q`` per robot, box rows on each
    coordinate, and rows coupling random pairs of robots; ``p`` pushes most boxes to a vertex."""
    rng = np.random.default_rng(seed)
    blocks = []
    for _ in range(robots):
        M = rng.normal(size=(8, 6))
        blocks.append(M.T @ M + 1e-6 * np.eye(6))
    Q = sp.block_diag(blocks, format="csc")
    n = 6 * robots
    p = rng.normal(size=n) * 5
    box = sp.vstack([sp.identity(n), -sp.identity(n)])
    pairs = rng.choice(robots, size=(3 * robots, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    r = np.arange(pairs.shape[0])
    cols = 6 * pairs[:, :, None] + rng.integers(0, 6, size=(pairs.shape[0], 2, 2))
    vals = rng.normal(size=(pairs.shape[0], 2, 2))
    coupling = sp.csr_array(
        (vals.reshape(r.size, 4).ravel(), (np.repeat(r, 4), cols.reshape(r.size, 4).ravel())), shape=(r.size, n)
    )
    G = sp.vstack([box, coupling]).tocsr()
    rhs = np.concatenate([np.full(2 * n, 0.3), rng.uniform(0.0, 0.2, r.size)])
    if duplicates:  # repeated rows: a degenerate vertex has more active rows than variables
        G = sp.vstack([G, G[:duplicates]]).tocsr()
        rhs = np.concatenate([rhs, rhs[:duplicates]])
    return Q, p, G, rhs


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("duplicates", [0, 40])
def test_polished_answer_equals_quadprog(seed, duplicates):
    Q, p, G, rhs = _random_qp(seed, duplicates=duplicates)
    exact = _quadprog(Q.toarray(), p, G.toarray(), rhs)
    xi, solver = _piqp_polished(Q, p, G, rhs, floor=1e-6)
    assert solver.startswith("piqp (sparse) + ")
    assert np.max(G @ xi - rhs) <= 1e-9
    np.testing.assert_allclose(xi, exact, rtol=0, atol=1e-8 * max(1.0, np.abs(exact).max()))


def test_a_degenerate_vertex_is_solved_by_the_kkt_step():
    Q, p, G, rhs = _random_qp(3, duplicates=80)
    exact = _quadprog(Q.toarray(), p, G.toarray(), rhs)
    active = int(np.count_nonzero(rhs - G @ exact <= 1e-9))
    xi, solver = _piqp_polished(Q, p, G, rhs, floor=1e-6)
    assert solver == "piqp (sparse) + KKT"
    assert active > 0
    np.testing.assert_allclose(xi, exact, atol=1e-8)


def test_a_wrong_face_is_refused():
    """A face with an inactive row on it gives a point that is not optimal: refused. From the same
    wrong multipliers the polish still ends at the optimum, by the rows tight at its start."""
    Q, p, G, rhs = _random_qp(5)
    G = sp.csr_array(G)
    exact = _quadprog(Q.toarray(), p, G.toarray(), rhs)
    slack = rhs - G @ exact
    inactive = int(np.argmax(slack))
    assert slack[inactive] > 1e-3
    wrong = np.zeros(G.shape[0], dtype=bool)
    wrong[inactive] = True  # the face minimiser moves onto this row, away from the optimum
    out, _ = _kkt_face(Q, p, G, rhs, wrong, exact, 1e-6)
    assert out is None
    lam = np.zeros(G.shape[0])
    lam[inactive] = 1.0  # multipliers that name only the wrong row
    tight = slack <= KKT_TIGHT[0] * np.maximum(1.0, np.abs(rhs))
    assert tight.any() and not tight[inactive]
    xi = _kkt_polish(Q, p, G, rhs, exact, lam, 1e-6)
    assert xi is not None
    np.testing.assert_allclose(xi, exact, rtol=0, atol=1e-8 * max(1.0, np.abs(exact).max()))


def _captured_jam_qp():
    """A component QP captured from a crowded step of the 40-robot omni swap: 108 variables, 439
    rows, 118 of them tight at the optimum (a degenerate vertex)."""
    f = np.load(Path(__file__).parent / "data" / "degenerate_jam_qp.npz")
    Q = sp.csr_array((f["Q_data"], f["Q_indices"], f["Q_indptr"]), shape=tuple(f["Q_shape"]))
    G = sp.csr_array((f["G_data"], f["G_indices"], f["G_indptr"]), shape=tuple(f["G_shape"]))
    return Q, f["p"], G, f["rhs"], float(f["floor"])


def test_a_captured_degenerate_jam_is_solved_by_the_kkt_step():
    """Where it was captured (AMD EPYC), the faces from PIQP's multipliers failed on this QP and
    quadprog polished; the face of the rows PIQP leaves tight is taken instead, and it is the optimum."""
    Q, p, G, rhs, floor = _captured_jam_qp()
    exact = _quadprog(Q.toarray(), p, G.toarray(), rhs)
    xi, solver = _piqp_polished(Q, p, G, rhs, floor=floor)
    assert solver == "piqp (sparse) + KKT"
    assert np.max((G @ xi - rhs) / np.maximum(1.0, np.abs(rhs))) <= 1e-9
    np.testing.assert_allclose(xi, exact, rtol=0, atol=1e-8 * max(1.0, np.abs(exact).max()))


@pytest.mark.parametrize("duplicates", [0, 60])
def test_where_every_face_fails_the_dense_solvers_decide(duplicates, monkeypatch):
    """No KKT face accepted: with at most SPARSE_QP_ROW_HEAVY rows per variable the whole QP goes
    to the dense solvers, with more they start from the rows PIQP found active; both end at the optimum."""
    import hompc.hqp.components as components

    Q, p, G, rhs = _random_qp(4, duplicates=duplicates)
    heavy = G.shape[0] > components.SPARSE_QP_ROW_HEAVY * Q.shape[0]
    assert heavy == bool(duplicates)
    calls = []
    real_polish = components._polish

    def spy(*args, **kwargs):
        calls.append(1)
        return real_polish(*args, **kwargs)

    monkeypatch.setattr(components, "_kkt_polish", lambda *args: None)
    monkeypatch.setattr(components, "_polish", spy)
    exact = _quadprog(Q.toarray(), p, G.toarray(), rhs)
    xi, solver = _piqp_polished(Q, p, G, rhs, floor=1e-6)
    assert solver == "piqp (sparse) + daqp"
    assert len(calls) == int(heavy)
    np.testing.assert_allclose(xi, exact, rtol=0, atol=1e-8 * max(1.0, np.abs(exact).max()))


def test_the_kkt_upper_triangle_is_that_of_bmat():
    """``_kkt_upper`` assembles the entries directly: the very arrays of scipy's triu of the whole
    matrix that bmat builds, and QDLDL's solve with it solves the whole matrix (backward stable)."""
    Q, _, G, _, _ = _captured_jam_qp()
    Q = sp.csr_array((Q + Q.T) / 2)  # QDLDL reads the upper triangle: the reference is symmetric
    rows = np.flatnonzero(np.random.default_rng(0).random(G.shape[0]) < 0.3)
    GW = G[rows]
    n, m = Q.shape[0], rows.size
    K_ref = sp.bmat([[sp.csc_array(Q), GW.T], [GW, -KKT_DELTA * sp.identity(m)]], format="csc")
    got = _kkt_upper(Q, GW)
    ref = sp.triu(K_ref, format="csc")
    for field in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
    import qdldl

    b = np.random.default_rng(1).normal(size=n + m)
    x = qdldl.Solver(got, upper=True).solve(b)
    K = K_ref.toarray()  # a random subset of rows can be nearly dependent: the backward error is what counts
    assert np.linalg.norm(K @ x - b) <= 1e-9 * (np.linalg.norm(K, 2) * np.linalg.norm(x) + np.linalg.norm(b))
