"""quadprog's rows are scaled to unit length before every call (``unit_rows``).

quadprog has no iteration limit. On a degenerate level QP captured from the 50-robot mixed circle
swap (72 variables, 63 rows of lengths 0.05 to 1.4) its active set cycled for over 20 minutes with
the rows as they were; scaled, it takes 25 iterations. The QP is solved here in a child process
with a time limit, so that a regression fails instead of hanging the test run.
"""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from hompc.backends.quadprog_backend import unit_rows

CYCLING_QP = Path(__file__).parent / "data" / "quadprog_cycling_qp.npz"


def test_unit_rows_keeps_the_constraints_and_leaves_zero_rows():
    rng = np.random.default_rng(0)
    C = rng.normal(size=(6, 4)) * rng.uniform(0.01, 100, size=(6, 1))
    C[2] = 0.0
    d = rng.normal(size=6)
    Cs, ds = unit_rows(C, d)
    norms = np.linalg.norm(Cs, axis=1)
    np.testing.assert_allclose(norms[[0, 1, 3, 4, 5]], 1.0, rtol=1e-15)
    assert norms[2] == 0.0 and ds[2] == d[2]
    x = rng.normal(size=(4, 50))  # the same points satisfy the scaled and the original rows
    np.testing.assert_array_equal(Cs @ x <= ds[:, None], C @ x <= d[:, None])


def test_the_qp_that_made_quadprog_cycle_is_solved(tmp_path):
    out = tmp_path / "x.npz"
    code = textwrap.dedent(
        f"""
        import numpy as np
        from hompc.backends.quadprog_backend import solve_dense_qp
        from hompc.hqp.level_qp import _quadprog
        f = np.load({str(CYCLING_QP)!r})
        x = _quadprog(f["Q"], f["p"], f["C"], f["d"])
        xi = solve_dense_qp(f["Q"], f["p"], f["C"], f["d"])  # the backend's path scales the rows too
        np.savez({str(out)!r}, x=x, xi=xi)
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    got = np.load(out)
    x, xi = got["x"], got["xi"]
    f = np.load(CYCLING_QP)
    Q, p, C, d = f["Q"], f["p"], f["C"], f["d"]
    assert np.max(C @ x - d) <= 1e-9 * max(1.0, np.abs(d).max())
    # the optimum: the QP with its active rows as equalities has the same minimiser
    active = np.flatnonzero(d - C @ x <= 1e-9 * np.maximum(1.0, np.abs(d)))
    n, m = Q.shape[0], active.size
    K = np.block([[0.5 * (Q + Q.T), C[active].T], [C[active], np.zeros((m, m))]])
    sol = np.linalg.lstsq(K, np.concatenate([-p, d[active]]), rcond=None)[0]
    np.testing.assert_allclose(sol[:n], x, rtol=0, atol=1e-6 * max(1.0, np.abs(x).max()))
    np.testing.assert_allclose(xi, x, rtol=0, atol=1e-9 * max(1.0, np.abs(x).max()))
