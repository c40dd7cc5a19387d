"""Where the time of an MPC step goes (:func:`profile_step`) and what the split into blocks and the
solver's fast paths buy (:func:`split_ablation`, :func:`fast_path_ablation`); chapter 7 calls these."""

from __future__ import annotations

import time

import numpy as np

from hompc.bench.problems import capture_hierarchies, coverage_mpc, scenario_controller

WHOLE_SVD_MAX_COLUMNS = 1280
"""Above this many columns the profile does not time the whole-dynamics SVD (it is not used)."""


def profile_step(mpc, states, time_s: float = 0.0) -> dict:
    """Where the time of one MPC step goes, phase by phase (the step is not applied).

    Phases: ``linearise`` (nominal rollout and Jacobians), ``rows`` per task
    family (each task's :meth:`rows`, including the Voronoi partition of
    coverage), ``solve`` (the whole hierarchy) with its ``levels`` (each level's
    QP plus its null-space update), ``blocks`` (independent blocks the solver
    found, :mod:`hompc.blocks`) and ``dynamics_svd`` (one SVD of all dynamics
    rows as a single dense matrix: what solving the fleet whole would pay at
    the first level; ``None`` above ``WHOLE_SVD_MAX_COLUMNS`` columns).

    Returns:
        ``{"linearise_s", "rows_s": {family: s}, "build_s", "solve_s", "levels": [[name, s], ...],
        "dynamics_svd_s", "blocks", "n", "rows"}``.
    """
    from hompc.hqp import null_space

    t0 = time.perf_counter()
    point = mpc.linearise(states, time_s)
    t1 = time.perf_counter()
    rows: dict[str, float] = {}
    for lev in mpc.all_levels:
        for task in lev.tasks:
            family = type(task).__name__
            s = time.perf_counter()
            task.rows(point)
            rows[family] = rows.get(family, 0.0) + time.perf_counter() - s
    t2 = time.perf_counter()
    levels, weights = mpc.build(point)
    t3 = time.perf_counter()
    sol = mpc.solve(levels, weights)
    t4 = time.perf_counter()
    # what one SVD of the whole dynamics block would cost (the split avoids it); skipped when huge
    svd = None
    if mpc.layout.n <= WHOLE_SVD_MAX_COLUMNS:
        A_dyn = levels[0].stacked().dense().A
        s = time.perf_counter()
        null_space(A_dyn, mpc.tau)
        svd = time.perf_counter() - s
    per_level = [[r.name, r.solve_time] for r in getattr(sol, "levels", [])]
    return {
        "linearise_s": t1 - t0,
        "rows_s": rows,
        "rows_total_s": t2 - t1,
        "build_s": t3 - t2,
        "solve_s": t4 - t3,
        "levels": per_level,
        "dynamics_svd_s": svd,
        "blocks": int(getattr(sol, "blocks", 1)),
        "n": int(mpc.layout.n),
        "rows": int(sum(lev.stacked().n_eq + lev.stacked().n_ineq for lev in levels)),
    }


def split_ablation(n_robots: int = 20, horizon: int = 4, steps: int = 3, *, seed: int = 0) -> dict:
    """The Fig. 7 controller solved with and without the split into independent blocks, same steps.

    Runs ``steps`` closed-loop steps (applying the split solution) and solves
    every step's hierarchy both ways (:func:`hompc.solve_hierarchical` with
    ``split=True`` and ``split=False``, quadprog, fast paths on).

    Returns:
        ``{"n_r", "n_c", "n", "blocks", "split_ms", "whole_ms", "max_dx"}``: median solve
        times in ms and the largest difference between the two solutions over the steps.
    """
    from hompc.hqp import solve_hierarchical
    from hompc.sim import plant_step

    mpc, states = coverage_mpc(n_robots, horizon, seed=seed)
    split_t, whole_t, gaps, blocks = [], [], [], 0
    for k in range(steps):
        point = mpc.linearise(states, k * mpc.dt)
        levels, _ = mpc.build(point)
        t0 = time.perf_counter()
        a = solve_hierarchical(levels, split=True, sigma=mpc.sigma, tau=mpc.tau)
        t1 = time.perf_counter()
        b = solve_hierarchical(levels, split=False, sigma=mpc.sigma, tau=mpc.tau)
        t2 = time.perf_counter()
        split_t.append(t1 - t0)
        whole_t.append(t2 - t1)
        gaps.append(float(np.max(np.abs(a.x - b.x))))
        blocks = a.blocks
        res = mpc.step(states, time=k * mpc.dt)
        states = plant_step(mpc, states, res.inputs)
    return {
        "n_r": n_robots,
        "n_c": horizon,
        "n": int(mpc.layout.n),
        "blocks": int(blocks),
        "split_ms": 1e3 * float(np.median(split_t)),
        "whole_ms": 1e3 * float(np.median(whole_t)),
        "max_dx": max(gaps),
    }


def fast_path_ablation(scenario: str = "formation-centroid", steps: int = 100, every: int = 5) -> dict:
    """A scenario's hierarchies solved with the fast paths and without, the same problems.

    Captures every ``every``-th step of a closed loop (:func:`capture_hierarchies`) and
    solves each hierarchy twice with quadprog: as the MPC does (closed forms, the
    first level by blocks and its reused factors, level QPs by constraint generation)
    and with ``fast_paths=False`` (every level's full QP of eqs. 8-12 sent to the
    backend, the reference path).

    Returns:
        ``{"scenario", "hierarchies", "fast_ms", "reference_ms", "max_dx", "max_gap"}``:
        median solve times, the largest entry difference of the two solutions and the
        largest per-level residual gap (:func:`hompc.check.level_disagreement`).
    """
    from hompc.check import level_disagreement
    from hompc.hqp import solve_hierarchical

    mpc, states = scenario_controller(scenario)
    captured = capture_hierarchies(mpc, states, steps, every)
    fast_t, ref_t, dx, gaps = [], [], [], []
    for levels, _ in captured:
        t0 = time.perf_counter()
        a = solve_hierarchical(levels, sigma=mpc.sigma, tau=mpc.tau)
        t1 = time.perf_counter()
        b = solve_hierarchical(levels, sigma=mpc.sigma, tau=mpc.tau, fast_paths=False)
        t2 = time.perf_counter()
        fast_t.append(t1 - t0)
        ref_t.append(t2 - t1)
        dx.append(float(np.max(np.abs(a.x - b.x))))
        gaps.append(level_disagreement(a, b))
    return {
        "scenario": scenario,
        "hierarchies": len(captured),
        "fast_ms": 1e3 * float(np.median(fast_t)),
        "reference_ms": 1e3 * float(np.median(ref_t)),
        "max_dx": max(dx),
        "max_gap": max(gaps),
    }
