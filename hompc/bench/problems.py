"""What the benchmarks measure: the Fig. 7 controller, the Section V controllers, and the problem sets
of ``bench solvers`` (random hierarchies, the planar examples, hierarchies captured from closed loops)."""

from __future__ import annotations

import numpy as np

#: MPC frequency of Fig. 7 [Hz].
MPC_RATE_HZ = 20.0


#: Covered square of V-B1 [m].
COVERAGE_AREA = (-20.0, 20.0, -20.0, 20.0)
#: Initial positions of the Fig. 7 fleets: uniform in [-b, b]^2 [m] (seeded).
RTF_START_BOX_M = 5.0


def coverage_mpc(n_robots: int, horizon: int, *, seed: int = 0, backend="quadprog"):
    """The Fig. 7 controller: V-B1 with ``n_robots`` omnidirectional robots, MPC at 20 Hz.

    Priorities as in V-B1 before any charging request: dynamics > input limits
    > rate limits > coverage (Lloyd, ``[-20, 20]^2``) > input minimisation >
    charging (one go-to-station goal per robot, one level). Initial positions
    uniform in ``[-5, 5]^2`` (seeded).

    Returns:
        ``(mpc, states)``.
    """
    from hompc import HOMPC, Omnidirectional
    from hompc.mpc import TaskLevel
    from hompc.scenarios.coverage_charging import stations
    from hompc.tasks import Coverage, Goal, InputMinimisation

    fleet = [Omnidirectional() for _ in range(n_robots)]
    st = stations(n_robots)
    charging = tuple(Goal(st[j], robots=[j], name=f"charge {j}") for j in range(n_robots))
    levels = [
        TaskLevel((Coverage(COVERAGE_AREA),)),
        TaskLevel((InputMinimisation(),)),
        TaskLevel(charging, name="charging"),
    ]
    mpc = HOMPC(fleet, levels, horizon=horizon, dt=1.0 / MPC_RATE_HZ, backend=backend)
    rng = np.random.default_rng(seed)
    states = [rng.uniform(-RTF_START_BOX_M, RTF_START_BOX_M, 2) for _ in range(n_robots)]
    return mpc, states


def scenario_controller(name: str):
    """The hierarchical controller of a Section V scenario and its initial states (for captured problems)."""
    if name == "conflicting-goals":
        from hompc.scenarios import conflicting_goals as m

        p = m.Parameters()
        return m.build("hierarchical", 10.0, p), [np.array(p.start)]
    if name == "multiple-tasks":
        from hompc.scenarios import multiple_tasks as m

        p = m.Parameters()
        return m.build("hierarchical", 20.0, 1e-6, p), [np.array(p.start)]
    if name == "coverage-charging":
        from hompc.scenarios import coverage_charging as m

        p = m.Parameters()
        return m.build("hierarchical", 10.0, "6u", "battery", p).mpc, m.initial_states("6u", p)
    if name == "formation-centroid":
        from hompc.scenarios import formation_centroid as m

        p = m.Parameters()
        return m.build("hierarchical", "formation-first", 10.0, p)[0], list(m.initial_positions(p))
    if name.startswith("coverage-omni-"):
        n_r = int(name.rsplit("-", 1)[1])
        return coverage_mpc(n_r, 4)
    raise ValueError(f"no controller for {name!r}")


def capture_hierarchies(mpc, states, steps: int, every: int = 1) -> list[tuple[list, list]]:
    """Run ``mpc`` in closed loop for ``steps`` steps; keep every ``every``-th step's levels and weights.

    Returns:
        ``[(levels, weights), ...]``: the :class:`~hompc.task.Level` list the
        solver saw at that step and the weighted-mode weights (``inf`` = hard).
    """
    from hompc.sim import plant_step

    out = []
    mpc.reset()
    for k in range(steps):
        res = mpc.step(states, time=k * mpc.dt)
        if k % every == 0:
            out.append(mpc.build(res.point))
        states = plant_step(mpc, states, res.inputs)
    return out


#: Problem sets of ``bench solvers``: name -> (scenario, closed-loop steps, keep every).
MPC_SETS = {
    "mpc V-A1": ("conflicting-goals", 100, 10),
    "mpc V-A2": ("multiple-tasks", 100, 10),
    "mpc V-B1 (6u)": ("coverage-charging", 60, 6),
    "mpc V-B2": ("formation-centroid", 100, 10),
    "mpc coverage 20 omni": ("coverage-omni-20", 10, 1),
}


def problem_set(name: str, cases: int = 100, seed: int = 0) -> list[tuple[list, list | None]]:
    """The hierarchies of a problem set: ``[(levels, weights or None), ...]``."""
    if name == "random":
        from hompc.random_tasks import build, random_spec

        rng = np.random.default_rng(seed)
        return [(build(random_spec(rng)), None) for _ in range(cases)]
    if name == "examples":
        from hompc.examples import planar_tasks, zero_margin_tasks

        return [(planar_tasks(), None), (zero_margin_tasks(), None)]
    if name in MPC_SETS:
        scenario, steps, every = MPC_SETS[name]
        mpc, states = scenario_controller(scenario)
        return capture_hierarchies(mpc, states, steps, every)
    raise ValueError(f"unknown problem set {name!r}; known: random, examples, {', '.join(MPC_SETS)}")
