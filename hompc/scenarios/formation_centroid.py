"""Section V-B2: collision avoidance, formation and centroid velocity (Figs. 5 and 6).

Five omnidirectional robots start at seeded positions, uniform in
``[-1, 1] x [1.5, 3.5]`` m. Below the model levels (dynamics, input limits,
rate limits) the priorities are::

    formation-first (Fig. 5):  obstacle > inter-robot collision > formation > centroid velocity > input minimisation
    centroid-first  (Fig. 6):  obstacle > inter-robot collision > centroid velocity > formation > input minimisation

* obstacle: disc of radius 3 m centred at (10, 0.5), eq. (19);
* inter-robot collision: every pair at least 0.5 m apart, eq. (20); both use
  the safe-side Taylor expansion of the squared distance by default;
* formation: a square of side 3 m on robots 0-3 (edges 0-1, 1-2, 2-3, 3-0 at
  3 m, diagonals 0-2 and 1-3 at 3 sqrt 2 m) with robot 4 in its centre
  (3 / sqrt 2 = 2.12 m to each vertex), eq. (25): ten pair distances;
* centroid velocity: the mean robot velocity equals ``v_r = (1, 0)`` m/s.

Weighted mode (for contrast) puts the same five tasks in one QP: the task at
position ``p`` of the list above (``p = 0`` for the obstacle) gets the weight
``kappa^-p``, squared in the cost (so ``kappa^-2p``); the model levels stay
hard. The paper gives no weights for this scenario; this is the scheme of its
Section V-A2.

KPIs (:func:`kpis`), measured on the closed-loop plant samples (every 0.1 s):

* ``min_inter_robot_distance_m``: smallest pair distance over the run,
  including the (uncontrolled) initial positions;
* ``min_obstacle_clearance_m``: smallest ``||r_i - c|| - rho``;
* ``max_centroid_velocity_error_mps``: largest ``||mean_i u_i - v_r||`` over
  the *applied inputs* of the run. For an omnidirectional robot ``f = u`` and
  the plant holds ``u`` over the period, so this equals the plant's centroid
  velocity exactly (to round-off);
* ``max_formation_error_m``: largest ``| ||r_i - r_j|| - d_ij |`` over the ten
  pairs and the run; the robots start in a cluster, so this is the initial
  error. The ``..._after_settling`` variants start at ``settling_time_s``
  (2 s, once the formation has formed and before the obstacle), which is where
  the paper's discussion looks: the centroid error during the evasive
  manoeuvre and how far the formation breaks.

Option ``formulation`` (:data:`~hompc.scenarios.base.FORMULATIONS`):

* ``paper`` (default): collision and formation rows on every horizon step,
  formation in the norm form of eq. (25), first rate step free, initial
  positions from ``numpy.random.default_rng(1)``.
* ``authors`` (:data:`AUTHORS`): as the authors' code, collision rows at state
  step 1 only, formation rows in the squared-distance form at the last step
  only, and the initial positions their script draws (legacy generator seeded
  0, see :func:`initial_positions`). The obstacle, centroid-velocity and
  input-minimisation rows are the same in both (to 1e-7); the robots are
  omnidirectional, so the lookahead rows and the mid-point model of the other
  scenarios change nothing here.

Any field of :class:`Parameters` passed to :func:`run` overrides what the
formulation sets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hompc.errors import TaskError
from hompc.models import Omnidirectional
from hompc.mpc import HOMPC, TaskLevel
from hompc.scenarios import register
from hompc.scenarios.base import FORMULATION, METHOD, Option, Scenario, ScenarioResult, check_formulation
from hompc.sim import SimulationResult, simulate
from hompc.tasks import CentroidVelocity, CollisionAvoidance, Formation, InputMinimisation, ObstacleAvoidance

__all__ = [
    "Parameters",
    "PAPER",
    "ORDERS",
    "AUTHORS",
    "parameters",
    "initial_positions",
    "formation_distances",
    "build",
    "centroid_velocity_error",
    "formation_errors",
    "kpis",
    "run",
    "SCENARIO",
]

#: The two priority orders of V-B2 (the ``order`` option).
ORDERS = ("formation-first", "centroid-first")


@dataclass(frozen=True)
class Parameters:
    """V-B2 as in the paper and the reproduction facts.

    ``seed`` 1 is the first seed whose draw keeps every pair at least 0.5 m
    apart at the start and whose formation-first run settles in the square
    (not in a twisted local minimum); notebook 06 shows the other seeds.

    Attributes:
        collision_steps, formation_steps: the state steps of the collision and
            formation rows, ``None`` for every step (negative counts from the end).
        initial_draw: ``"generator"`` (``default_rng(seed)``) or ``"authors"``
            (the authors' draw, see :func:`initial_positions`).
    """

    n_robots: int = 5
    seed: int = 1
    start_box: tuple[float, float, float, float] = (-1.0, 1.0, 1.5, 3.5)
    duration_s: float = 20.0
    dt_s: float = 0.1
    horizon: int = 4
    obstacle_centre: tuple[float, float] = (10.0, 0.5)
    obstacle_radius_m: float = 3.0
    safety_distance_m: float = 0.5
    square_side_m: float = 3.0
    centroid_velocity_mps: tuple[float, float] = (1.0, 0.0)
    linearisation: str = "taylor"
    formation_form: str = "norm"
    settling_time_s: float = 2.0
    formed_tolerance_m: float = 0.01
    tie_first_rate: bool = False
    sigma: float = 1e-6
    collision_steps: tuple[int, ...] | None = None
    formation_steps: tuple[int, ...] | None = None
    initial_draw: str = "generator"


#: What ``formulation="authors"`` sets.
AUTHORS: dict = {
    "collision_steps": (1,),
    "formation_form": "squared",
    "formation_steps": (-1,),
    "initial_draw": "authors",
    "seed": 0,
}


def parameters(formulation: str = "paper", **overrides) -> Parameters:
    """The :class:`Parameters` of a formulation, with ``overrides`` on top."""
    base = AUTHORS if check_formulation(formulation, "formation-centroid") == "authors" else {}
    p = Parameters(**{**base, **overrides})
    if p.initial_draw not in ("generator", "authors"):
        raise TaskError(
            f"scenario 'formation-centroid': initial_draw {p.initial_draw!r} is not one of generator, authors"
        )
    return p


#: The paper's numbers (Section V-B2 c), the largest 2-norm of the centroid velocity error [m/s] per order.
PAPER = {
    "formation-first": {"max_centroid_velocity_error_mps": 0.7},
    "centroid-first": {"max_centroid_velocity_error_mps": 0.0},
}


def initial_positions(p: Parameters = Parameters()) -> np.ndarray:
    """(n_r, 2) start positions, uniform in ``start_box``.

    ``initial_draw == "generator"``: all x then all y from ``default_rng(seed)``.
    ``initial_draw == "authors"``: as the authors' script, from numpy's legacy
    generator (``numpy.random.RandomState(seed)``), robot by robot, two draws
    ``(x, y)`` each.
    """
    x0, x1, y0, y1 = p.start_box
    if p.initial_draw == "authors":
        legacy = np.random.RandomState(p.seed)
        low, width = np.array([x0, y0]), np.array([x1 - x0, y1 - y0])
        return np.array([low + width * legacy.random_sample(2) for _ in range(p.n_robots)])
    rng = np.random.default_rng(p.seed)
    return np.column_stack([rng.uniform(x0, x1, p.n_robots), rng.uniform(y0, y1, p.n_robots)])


def formation_distances(side: float = 3.0) -> dict[tuple[int, int], float]:
    """The ten desired pair distances [m]: square 0-1-2-3 of ``side``, robot 4 in the centre."""
    diagonal = side * math.sqrt(2.0)
    out = {(0, 1): side, (1, 2): side, (2, 3): side, (3, 0): side, (0, 2): diagonal, (1, 3): diagonal}
    out.update({(i, 4): diagonal / 2.0 for i in range(4)})
    return out


def build(method: str, order: str, kappa: float, p: Parameters) -> tuple[HOMPC, dict]:
    """The controller of V-B2 and its tasks by name (``obstacle``, ``collision``, ``formation``, ...).

    Raises:
        TaskError: ``order`` is not one of :data:`ORDERS`.
    """
    if order not in ORDERS:
        raise TaskError(f"scenario 'formation-centroid': order {order!r} is not one of {', '.join(ORDERS)}")
    tasks = {
        "obstacle": ObstacleAvoidance([p.obstacle_centre], p.obstacle_radius_m, linearisation=p.linearisation),
        "collision": CollisionAvoidance(p.safety_distance_m, linearisation=p.linearisation, steps=p.collision_steps),
        "formation": Formation(formation_distances(p.square_side_m), form=p.formation_form, steps=p.formation_steps),
        "centroid": CentroidVelocity(p.centroid_velocity_mps),
        "inputs": InputMinimisation(),
    }
    middle = ["formation", "centroid"] if order == "formation-first" else ["centroid", "formation"]
    ordered = [tasks[k] for k in ("obstacle", "collision", *middle, "inputs")]
    if method == "hierarchical":
        levels = [TaskLevel((t,)) for t in ordered]
    else:
        levels = [TaskLevel((t,), weight=kappa**-rank) for rank, t in enumerate(ordered)]
    mpc = HOMPC(
        [Omnidirectional() for _ in range(p.n_robots)],
        levels,
        horizon=p.horizon,
        dt=p.dt_s,
        mode=method,
        tie_first_rate=p.tie_first_rate,
        sigma=p.sigma,
    )
    return mpc, tasks


def centroid_velocity_error(sim: SimulationResult, reference) -> np.ndarray:
    """(T,) ``||mean_i u_i(t_k) - v_r||`` of the applied inputs at each control step [m/s]."""
    mean_u = np.mean(np.stack(sim.inputs, axis=1), axis=1)
    return np.linalg.norm(mean_u - np.asarray(reference, dtype=float)[None], axis=1)


def formation_errors(sim: SimulationResult, distances: dict[tuple[int, int], float]) -> np.ndarray:
    """(T+1, P) ``||r_i - r_j|| - d_ij`` per formation pair, in the order of ``distances`` [m]."""
    P = sim.positions
    return np.column_stack([np.linalg.norm(P[:, i] - P[:, j], axis=1) - d for (i, j), d in distances.items()])


def kpis(sim: SimulationResult, p: Parameters) -> dict:
    """The KPIs of V-B2 (see the module docstring)."""
    _, D = sim.pair_distances()
    clearance = np.linalg.norm(sim.positions - np.asarray(p.obstacle_centre)[None, None], axis=-1) - p.obstacle_radius_m
    cerr = centroid_velocity_error(sim, p.centroid_velocity_mps)
    ferr = np.abs(formation_errors(sim, formation_distances(p.square_side_m))).max(axis=1)
    settled = sim.times >= p.settling_time_s - 1e-9
    k_peak = int(np.argmax(np.where(settled[:-1], cerr, -np.inf)))
    return {
        "min_inter_robot_distance_m": float(D.min()),
        "initial_min_inter_robot_distance_m": float(D[0].min()),
        "min_obstacle_clearance_m": float(clearance.min()),
        "max_centroid_velocity_error_mps": float(cerr.max()),
        "max_centroid_velocity_error_after_settling_mps": float(cerr[k_peak]),
        "centroid_velocity_error_peak_time_s": float(sim.times[k_peak]),
        "max_formation_error_m": float(ferr.max()),
        "max_formation_error_after_settling_m": float(ferr[settled].max()),
        "final_formation_error_m": float(ferr[-1]),
        "formation_reached": bool(ferr[-1] <= p.formed_tolerance_m),
        "settling_time_s": float(p.settling_time_s),
    }


def run(
    method: str = "hierarchical",
    order: str = "formation-first",
    kappa: float = 10.0,
    progress: bool = False,
    formulation: str = "paper",
    initial: np.ndarray | None = None,
    events=(),
    closed_loop_only: bool = False,
    **overrides,
) -> ScenarioResult:
    """Run V-B2 in a ``formulation`` (see the module docstring).

    Args:
        initial: (n_r, 2) initial positions; default :func:`initial_positions`.
        events: extra :class:`~hompc.sim.Event` objects for the closed loop.
        closed_loop_only: build the controller and run the closed loop, nothing after it: the
            result has no KPIs and no extras (what ``bench authors`` times).
        overrides: fields of :class:`Parameters` (e.g. ``seed=3``).
    """
    p = parameters(formulation, **overrides)
    mpc, tasks = build(method, order, kappa, p)
    start = initial_positions(p) if initial is None else np.asarray(initial, dtype=float)
    sim = simulate(mpc, list(start), p.duration_s, events=list(events), progress=progress)
    options = {
        "method": method,
        "order": order,
        "kappa": kappa if method == "weighted" else None,
        "formulation": formulation,
    }
    if closed_loop_only:
        return ScenarioResult("formation-centroid", options, p, sim, {}, {})
    extras = {
        "obstacles": [(p.obstacle_centre, p.obstacle_radius_m)],
        "formation": formation_distances(p.square_side_m),
        "reference": np.asarray(p.centroid_velocity_mps),
        "centroid": sim.positions.mean(axis=1),
        "centroid_velocity_error": centroid_velocity_error(sim, p.centroid_velocity_mps),
        "formation_errors": formation_errors(sim, formation_distances(p.square_side_m)),
        "levels": [lev.name for lev in mpc.all_levels],
        "paper": PAPER[order],
    }
    return ScenarioResult("formation-centroid", options, p, sim, kpis(sim, p), extras)


SCENARIO = register(
    Scenario(
        name="formation-centroid",
        section="V-B2",
        summary="five omni robots: obstacle and collision avoidance, square formation, centroid velocity (Figs. 5, 6)",
        options=(
            METHOD,
            Option("order", "formation-first", ORDERS, help="formation above centroid (Fig. 5) or below (Fig. 6)"),
            Option("kappa", 10.0, kind=float, help="weighted mode: the task at position p weighs kappa^-p"),
            FORMULATION,
        ),
        runner=lambda method, order, kappa, formulation: run(method, order, kappa, formulation=formulation),
    )
)
