"""Section V-A2: one unicycle, five partially conflicting partial-state tasks (Fig. 2).

Tasks in decreasing priority: ``x = 5``, ``x = -12``, ``y = 10``, ``y = -4``,
``theta = pi/4``, each an equality on every horizon step. The paper expects the
final configuration ``(5, 10, pi/4)``. Weighted: task ``i`` (from 0) has weight
``kappa^-i`` (squared in the cost); the paper shows kappa = 5, 20, 100.

KPIs: ``final_state``, ``task_errors`` (final ``|s - target|`` per task) and
``completed`` (which tasks end within 0.05 of their target).

Option ``formulation`` (:data:`~hompc.scenarios.base.FORMULATIONS`):

* ``paper`` (default): every task written on the planned state, ``s~_{k,c} =
  value - s_bar_{k,c}`` (as eq. 21 reads), forward-Euler model (eq. 16), first
  rate step free. The hierarchy then stops at ``(5, 0.47, pi/4)``: at rest on
  ``x = 5`` the ``x`` rows fix ``dv = 0`` and leave ``y`` no first-order lever
  (chapter 4).
* ``authors``: as the authors' code, each task written on the one-step prediction
  ``F_c(s_k, u_{k-1}) = value`` (``rows="lookahead"``), mid-point unicycle model,
  first rate step free (:data:`AUTHORS`); in weighted mode the input-limit and
  rate-limit levels weigh 100 (soft) as in the authors' ``main()``. The hierarchy
  reaches ``(5, 10, pi/4)`` as in Fig. 2. Left out because it changes nothing
  here: their sixth task ``theta = -pi/8`` below ``theta = pi/4``.

Any field of :class:`Parameters` passed to :func:`run` overrides what the
formulation sets (e.g. ``formulation="authors", discretisation="euler"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hompc.models import Unicycle
from hompc.mpc import HOMPC, TaskLevel
from hompc.scenarios import register
from hompc.scenarios.base import (
    FORMULATION,
    METHOD,
    Option,
    Scenario,
    ScenarioResult,
    check_formulation,
    model_levels,
)
from hompc.sim import simulate
from hompc.tasks import StateGoal

__all__ = ["Parameters", "PAPER_FINAL_STATE", "TASKS", "AUTHORS", "parameters", "build", "run", "SCENARIO"]

#: The five tasks of V-A2 as (state component, target), highest priority first.
TASKS: tuple[tuple[str, float], ...] = (("x", 5.0), ("x", -12.0), ("y", 10.0), ("y", -4.0), ("theta", np.pi / 4))

#: The configuration the paper expects (and draws in Fig. 2) for the hierarchy.
PAPER_FINAL_STATE = (5.0, 10.0, np.pi / 4)


@dataclass(frozen=True)
class Parameters:
    """V-A2 as in the paper and the reproduction facts.

    Attributes:
        task_rows: how each task is written, ``"state"`` (the paper) or
            ``"lookahead"`` (the authors' code); see :mod:`hompc.tasks.goal`.
    """

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration_s: float = 20.0
    dt_s: float = 0.1
    horizon: int = 4
    discretisation: str = "euler"
    tie_first_rate: bool = False
    task_rows: str = "state"
    limit_weight: float = math.inf
    completion_tolerance: float = 0.05


#: What ``formulation="authors"`` sets: the authors' task rows, model, free first rate step, limit weights.
AUTHORS: dict = {"task_rows": "lookahead", "discretisation": "midpoint", "tie_first_rate": False, "limit_weight": 100.0}


def parameters(formulation: str = "paper", **overrides) -> Parameters:
    """The :class:`Parameters` of a formulation, with ``overrides`` on top."""
    base = AUTHORS if check_formulation(formulation, "multiple-tasks") == "authors" else {}
    return Parameters(**{**base, **overrides})


def build(method: str, kappa: float, sigma: float, p: Parameters) -> HOMPC:
    """The controller of V-A2: one level per task."""
    levels = [
        TaskLevel((StateGoal(c, v, name=f"T{i + 1}: {c} = {v:.4g}", rows=p.task_rows),), weight=kappa**-i)
        for i, (c, v) in enumerate(TASKS)
    ]
    return HOMPC(
        [Unicycle(discretisation=p.discretisation)],
        model_levels(p.tie_first_rate, p.limit_weight) + levels,
        horizon=p.horizon,
        dt=p.dt_s,
        mode=method,
        model_tasks=False,
        tie_first_rate=p.tie_first_rate,
        sigma=sigma,
    )


def run(
    method: str = "hierarchical",
    kappa: float = 20.0,
    sigma: float = 1e-6,
    progress: bool = False,
    formulation: str = "paper",
    events=(),
    closed_loop_only: bool = False,
    **overrides,
) -> ScenarioResult:
    """Run V-A2 in a ``formulation`` (see the module docstring).

    ``events`` are extra :class:`~hompc.sim.Event` objects for the closed loop;
    ``overrides`` replace fields of :class:`Parameters`.
    ``closed_loop_only``: build the controller and run the closed loop, nothing after it: the
    result has no KPIs and no extras (what ``bench authors`` times).
    """
    p = parameters(formulation, **overrides)
    mpc = build(method, kappa, sigma, p)
    sim = simulate(mpc, [np.array(p.start)], p.duration_s, events=list(events), progress=progress)
    options = {
        "method": method,
        "kappa": kappa if method == "weighted" else None,
        "sigma": sigma,
        "formulation": formulation,
    }
    if closed_loop_only:
        return ScenarioResult("multiple-tasks", options, p, sim, {}, {})
    final = sim.states[0][-1]
    index = {"x": 0, "y": 1, "theta": 2}
    errors = [float(abs(final[index[c]] - v)) for c, v in TASKS]
    kpis = {
        "final_state": final.tolist(),
        "task_errors": errors,
        "completed": [e <= p.completion_tolerance for e in errors],
    }
    return ScenarioResult("multiple-tasks", options, p, sim, kpis, {"tasks": TASKS})


SCENARIO = register(
    Scenario(
        name="multiple-tasks",
        section="V-A2",
        summary="one unicycle, x = 5 > x = -12 > y = 10 > y = -4 > theta = pi/4 (Fig. 2)",
        options=(
            METHOD,
            Option("kappa", 20.0, kind=float, help="weighted mode: task i weighted kappa^-i"),
            Option("sigma", 1e-6, kind=float, help="regularisation of eq. (9) / the weighted QP"),
            FORMULATION,
        ),
        runner=lambda method, kappa, sigma, formulation: run(method, kappa, sigma, formulation=formulation),
    )
)
