"""Property tests over random hierarchies: strict priority holds for every backend.

The hierarchies come from :mod:`hompc.random_tasks`: 1-8 variables, 1-20
levels drawn from conflicting, rank-deficient, contradictory, inequality-only
and empty kinds. Hypothesis draws the structure; a seed draws the numbers.
"""

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from hompc import solve_hierarchical
from hompc.backends.cvxpy_backend import INTERIOR_POINT
from hompc.check import compare_levels, level_disagreement, sigma_limit, solution_scale, solve_lexicographic
from hompc.random_tasks import KINDS, Spec, build

specs = st.builds(
    Spec,
    n=st.integers(1, 8),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=20).map(tuple),
    seed=st.integers(0, 2**31 - 1),
)


@given(specs)
def test_backends_agree_on_every_level(spec):
    """quadprog (matrices of eqs. 9-12) and cvxpy (the level written out) give the same per-level residuals."""
    tasks = build(spec)
    # fast_paths=False: every level goes to the backend, so the two formulations really meet
    a = solve_hierarchical(tasks, backend="quadprog", fast_paths=False)
    b = solve_hierarchical(tasks, backend="cvxpy", fast_paths=False)
    gap = level_disagreement(a, b)
    # Active-set answers agree to round-off; a level that needed the interior-point
    # fallback (see hompc.backends.cvxpy_backend) is accurate to about 1e-5 only.
    used_ipm = any(r.solver in INTERIOR_POINT for r in b.levels)
    tol = 1e-4 if used_ipm else 1e-6
    assert gap <= tol, f"backends disagree by {gap:.3g} (relative) on {spec}; solvers {[r.solver for r in b.levels]}"


@given(specs, st.sampled_from(["quadprog", "cvxpy"]))
def test_fast_paths_keep_every_level_optimum(spec, backend):
    """The closed-form and no-QP shortcuts give the per-level results of the cvxpy backend without them."""
    tasks = build(spec)
    fast = solve_hierarchical(tasks, backend=backend)
    slow = solve_hierarchical(tasks, backend="cvxpy", fast_paths=False)
    used_ipm = any(r.solver in INTERIOR_POINT for r in fast.levels + slow.levels)
    gap = level_disagreement(fast, slow)
    assert gap <= (1e-4 if used_ipm else 1e-6), f"fast paths change the optimum by {gap:.3g} on {spec}"


@given(specs)
def test_matches_explicit_lexicographic_reference(spec):
    """Solving level after level with explicit constraints (no null space) gives the same residuals."""
    tasks = build(spec)
    lim = sigma_limit(tasks)
    assume(lim is not None)  # the sigma -> 0 limit is not reached (a level optimum lies far away)
    _, ref = solve_lexicographic(tasks)
    gap = float(compare_levels(lim, ref).max()) / solution_scale(lim)
    assert gap <= 1e-5, f"hierarchical and reference differ by {gap:.3g} (relative) on {spec}"


@given(specs, st.sampled_from(["quadprog", "cvxpy"]))
def test_lower_levels_never_degrade_higher_ones(spec, backend):
    """No level's residual worsens after it is solved beyond the bound the algorithm guarantees."""
    sol = solve_hierarchical(build(spec), backend=backend)
    sol.check_priority()
    assert sol.priority_drift() <= 1e-7 * solution_scale(sol)


@given(specs, st.integers(1, 19))
def test_appending_levels_leaves_the_prefix_as_it_was(spec, cut):
    """Solving only the first k levels gives the same residuals for them as solving all levels."""
    tasks = build(spec)
    cut = min(cut, len(tasks))
    full = solve_hierarchical(tasks)
    head = solve_hierarchical(tasks[:cut])
    for h, f in zip(head.levels, full.levels):
        np.testing.assert_allclose(h.x_global, f.x_global, rtol=0, atol=0)
        # The guarantee is against the level's own (at-level) residual. Levels inside the prefix
        # may improve a higher level a little below it (its regularised optimum stops O(sigma)
        # short), and the extra levels may take that improvement back, up to the held bound:
        # allowed, so it is added to the bound (found by the explore profile, seed 3779).
        gain_eq = max(0.0, h.eq_residual_at_level - h.eq_residual)
        gain_ineq = max(0.0, h.ineq_violation_at_level - h.ineq_violation)
        assert f.eq_residual - h.eq_residual <= f.drift_bound + gain_eq + 1e-12 * solution_scale(full)
        assert f.ineq_violation - h.ineq_violation <= f.drift_bound + gain_ineq + 1e-12 * solution_scale(full)


@given(specs)
def test_every_level_report_is_consistent(spec):
    """Reports match the tasks: slack = max(Cx - d, 0), null-space dimension never grows, rank adds up."""
    tasks = build(spec)
    sol = solve_hierarchical(tasks)
    dims = [spec.n] + [r.nullspace_dim for r in sol.levels]
    assert all(a >= b for a, b in zip(dims, dims[1:]))
    for t, r in zip(tasks, sol.levels):
        np.testing.assert_array_equal(r.slack, t.ineq_violation(sol.x))
        assert r.eq_residual == np.linalg.norm(t.eq_residual(sol.x))
        assert dims[r.index] - r.rank == r.nullspace_dim
