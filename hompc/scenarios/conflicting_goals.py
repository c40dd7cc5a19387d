"""Section V-A1: one unicycle, three conflicting persistent go-to-goal tasks (Fig. 1, Table I).

Hierarchy: ``T_a`` above ``T_b`` and ``T_c``, which share one level. Weighted:
``w_a = 1``, ``w_b = w_c = 1 / kappa`` (squared in the cost). Every goal is an
equality ``r_k = goal`` on every horizon step.

KPIs: ``time_to_goal_s``, the first time the distance to ``T_a`` drops below
1 m (linear interpolation between samples), and ``position_error_m``, the
distance to ``T_a`` at the end (20 s). The weighted equilibrium has a closed
form (:func:`weighted_equilibrium`): ``p = (a + kappa^-2 (b + c)) / (1 + 2 kappa^-2)``.

Option ``formulation`` (:data:`~hompc.scenarios.base.FORMULATIONS`):

* ``paper`` (default): goals written on the planned positions (eq. 21),
  forward-Euler model (eq. 16), first rate step free, ``T_b`` and ``T_c`` on one
  shared level (the paper's hierarchy).
* ``authors`` (:data:`AUTHORS`): as the authors' code, goals written on the
  one-step prediction ``F(s_k, u_{k-1})`` (``rows="lookahead"``), mid-point
  unicycle model, first rate step free, ``T_b`` and ``T_c`` on two levels (this
  last one changes nothing: ``T_a`` leaves no freedom below it). In weighted
  mode the input-limit and rate-limit levels get the weights of the authors'
  ``main()``: hard for ``kappa = 10``, weight 100 (soft) otherwise
  (``limit_weight``; the paper's formulation keeps them hard).

The authors' script prints a time-to-goal one step early: the state after
step ``k`` is the state at ``(k + 1) dt``, their formula interpolates from
``(k - 1) dt``. :func:`run` measures on the sample times.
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
    time_to_reach,
)
from hompc.sim import simulate
from hompc.tasks import Goal

__all__ = ["Parameters", "PAPER", "AUTHORS", "parameters", "build", "run", "weighted_equilibrium", "SCENARIO"]


@dataclass(frozen=True)
class Parameters:
    """V-A1 as in the paper and the reproduction facts."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal_a: tuple[float, float] = (13.0, -16.0)
    goal_b: tuple[float, float] = (-13.0, 15.0)
    goal_c: tuple[float, float] = (-12.0, -9.0)
    duration_s: float = 20.0
    dt_s: float = 0.1
    horizon: int = 4
    reach_radius_m: float = 1.0
    discretisation: str = "euler"
    tie_first_rate: bool = False
    task_rows: str = "state"
    shared_level: bool = True
    limit_weight: float = math.inf


#: What ``formulation="authors"`` sets (``limit_weight`` depends on kappa: see :func:`parameters`).
AUTHORS: dict = {"task_rows": "lookahead", "discretisation": "midpoint", "tie_first_rate": False, "shared_level": False}


def parameters(formulation: str = "paper", kappa: float = 10.0, **overrides) -> Parameters:
    """The :class:`Parameters` of a formulation, with ``overrides`` on top.

    ``authors`` also sets ``limit_weight`` as the authors' ``main()``: infinite
    (hard) for ``kappa = 10``, 100 for the other kappas.
    """
    base = {}
    if check_formulation(formulation, "conflicting-goals") == "authors":
        base = {**AUTHORS, "limit_weight": math.inf if kappa == 10.0 else 100.0}
    return Parameters(**{**base, **overrides})


#: Table I of the paper, (time-to-goal [s], position error [m]) per method / kappa.
PAPER = {
    ("hierarchical", None): (4.05, 0.00),
    ("weighted", 10.0): (4.09, 0.62),
    ("weighted", 100.0): (4.05, 0.01),
    ("weighted", 1000.0): (4.05, 0.00),
}


def weighted_equilibrium(kappa: float, p: Parameters = Parameters()) -> np.ndarray:
    """Where the weighted robot comes to rest: ``(a + kappa^-2 (b + c)) / (1 + 2 kappa^-2)``."""
    a, b, c = (np.asarray(g, dtype=float) for g in (p.goal_a, p.goal_b, p.goal_c))
    w = kappa**-2.0
    return (a + w * (b + c)) / (1.0 + 2.0 * w)


def build(method: str, kappa: float, p: Parameters) -> HOMPC:
    """The controller of V-A1.

    The model levels are written here (``model_tasks=False``) so that weighted
    mode can give the limit levels ``p.limit_weight``; the dynamics stay hard.
    """
    ta = Goal(p.goal_a, name="T_a", rows=p.task_rows)
    tb = Goal(p.goal_b, name="T_b", rows=p.task_rows)
    tc = Goal(p.goal_c, name="T_c", rows=p.task_rows)
    if method == "hierarchical":
        levels = [TaskLevel((ta,)), TaskLevel((tb, tc))] if p.shared_level else [ta, tb, tc]
    else:
        levels = [
            TaskLevel((ta,), weight=1.0),
            TaskLevel((tb,), weight=1.0 / kappa),
            TaskLevel((tc,), weight=1.0 / kappa),
        ]
    return HOMPC(
        [Unicycle(discretisation=p.discretisation)],
        model_levels(p.tie_first_rate, p.limit_weight) + levels,
        horizon=p.horizon,
        dt=p.dt_s,
        mode=method,
        model_tasks=False,
        tie_first_rate=p.tie_first_rate,
    )


def run(
    method: str = "hierarchical",
    kappa: float = 10.0,
    progress: bool = False,
    formulation: str = "paper",
    events=(),
    closed_loop_only: bool = False,
    **overrides,
) -> ScenarioResult:
    """Run V-A1 in a ``formulation`` (see the module docstring).

    ``events`` are extra :class:`~hompc.sim.Event` objects for the closed loop;
    ``overrides`` replace fields of :class:`Parameters` (e.g. ``tie_first_rate=True``).
    ``closed_loop_only``: build the controller and run the closed loop, nothing after it: the
    result has no KPIs and no extras (what ``bench authors`` times).
    """
    p = parameters(formulation, kappa, **overrides)
    mpc = build(method, kappa, p)
    sim = simulate(mpc, [np.array(p.start)], p.duration_s, events=list(events), progress=progress)
    options = {"method": method, "kappa": kappa if method == "weighted" else None, "formulation": formulation}
    if closed_loop_only:
        return ScenarioResult("conflicting-goals", options, p, sim, {}, {})
    a = np.array(p.goal_a)
    dist = np.linalg.norm(sim.positions[:, 0] - a, axis=1)
    kpis = {
        "time_to_goal_s": time_to_reach(sim.times, dist, p.reach_radius_m),
        "position_error_m": float(dist[-1]),
        "final_state": sim.states[0][-1].tolist(),
    }
    extras = {"goals": {"T_a": p.goal_a, "T_b": p.goal_b, "T_c": p.goal_c}}
    if method == "weighted":
        eq = weighted_equilibrium(kappa, p)
        extras["equilibrium"] = eq
        kpis["equilibrium_error_m"] = float(np.linalg.norm(eq - a))
    return ScenarioResult("conflicting-goals", options, p, sim, kpis, extras)


SCENARIO = register(
    Scenario(
        name="conflicting-goals",
        section="V-A1",
        summary="one unicycle, goal T_a above goals T_b and T_c (Fig. 1, Table I)",
        options=(
            METHOD,
            Option("kappa", 10.0, kind=float, help="weighted mode: w_a = 1, w_b = w_c = 1/kappa"),
            FORMULATION,
        ),
        runner=lambda method, kappa, formulation: run(method, kappa, formulation=formulation),
    )
)
