"""Obstacle avoidance, eq. (19), and inter-robot collision avoidance, eq. (20).

Both keep a distance: ``g(r) = ||r - r_o||^2 >= d_s^2``. Linearising the convex
``g`` at the nominal ``r_bar`` (``delta_bar = r_bar - r_o``, ``r~ = r - r_bar``)::

    taylor:  ||delta_bar||^2 + 2 delta_bar^T r~ >= d_s^2            (default)
    paper:   delta_bar^T (delta_bar + r~)       >= d_s^2            (eqs. 19-20 as printed)

The first-order Taylor form lies *below* ``g`` (``g`` is convex), so a plan
satisfying it satisfies the true constraint: it is safe-side. The printed
form is half the gradient: by Cauchy-Schwarz it only gives
``||r - r_o|| >= d_s^2 / ||r_bar - r_o||``, which is less than ``d_s`` when
the nominal is outside the disc, i.e. it can let the plan cut into it. Both
share the fixed point ``r = r_bar`` on the boundary. For a robot pair the
obstacle is the other robot, ``delta_bar = r_bar_i - r_bar_j`` and ``r~ =
r~_i - r~_j``.

As rows of eq. (3) (inequalities ``C x <= d``), with ``alpha = 2`` (taylor) or
``1`` (paper)::

    -alpha delta_bar^T r~ <= ||delta_bar||^2 - d_s^2
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask, Scatter, Selection, all_pairs, cached, resolve_pairs, rows_task, scatter

__all__ = ["ObstacleAvoidance", "CollisionAvoidance", "LINEARISATIONS", "COINCIDENT_M"]

LINEARISATIONS = ("taylor", "paper")

PRUNE_MIN_ROWS = 256
"""Fewer pair rows than this are all written: the reach bound would cost more than it saves."""

#: Robot pairs whose nominal positions are closer than this [m] count as coincident.
COINCIDENT_M = 1e-9
#: Coincident pair ``p`` separates along the angle ``p * GOLDEN_ANGLE`` [rad].
GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def _alpha(form: str, name: str) -> float:
    if form not in LINEARISATIONS:
        raise TaskError(f"task {name!r}: unknown linearisation {form!r}; use one of {LINEARISATIONS}")
    return 2.0 if form == "taylor" else 1.0


class ObstacleAvoidance(FleetTask):
    """Keep robots at least ``radius`` from circular obstacles, eq. (19).

    For every selected robot ``i``, state step ``k`` and obstacle ``o``::

        -alpha (r_bar_{i,k} - c_o)^T r~_{i,k} <= ||r_bar_{i,k} - c_o||^2 - rho_o^2

    Args:
        centres: (n_o, 2) obstacle centres [m], or a callable ``t -> (n_o, 2)``
            for moving obstacles (evaluated at each step's time ``t0 + k dt``).
        radius: keep-out radius ``rho`` [m], a scalar or (n_o,).
        linearisation: ``"taylor"`` (safe side, default) or ``"paper"``.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`.

    Shapes: ``C`` in R^{(m q n_o) x n}, ``d`` in R^{m q n_o}; rows ordered
    robot, step, obstacle. The obstacles can be changed between steps with
    :meth:`set_obstacles`.
    """

    needs_position = True
    default_name = "obstacle avoidance"

    def __init__(
        self,
        centres: np.ndarray | Callable[[float], np.ndarray],
        radius=1.0,
        *,
        linearisation: str = "taylor",
        robots=None,
        steps=None,
        name: str | None = None,
    ) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        self.alpha = _alpha(linearisation, self.name)
        self.linearisation = linearisation
        self.set_obstacles(centres, radius)

    def set_obstacles(self, centres, radius=None) -> None:
        """Replace the obstacles (e.g. from a simulation event)."""
        radius = self.radius if radius is None else radius
        if not callable(centres):
            arr = np.asarray(centres, dtype=float).reshape(-1, 2) if np.size(centres) else np.zeros((0, 2))
            if not np.all(np.isfinite(arr)):
                raise TaskError(f"task {self.name!r}: obstacle centres have NaN or infinite entries")
            centres = arr
        rad = np.asarray(radius, dtype=float)
        if np.any(~np.isfinite(rad)) or np.any(rad < 0):
            raise TaskError(f"task {self.name!r}: obstacle radius must be finite and >= 0, got {radius!r}")
        self.centres = centres
        self.radius = rad

    def centres_at(self, times: np.ndarray) -> np.ndarray:
        """Obstacle centres at the given times, (q, n_o, 2)."""
        if callable(self.centres):
            return np.stack([np.asarray(self.centres(float(t)), dtype=float).reshape(-1, 2) for t in times])
        return np.broadcast_to(self.centres, (len(times), *self.centres.shape))

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        steps = self.select_steps(lay.horizon)
        if callable(self.centres):
            centres = self.centres_at(point.time + steps * point.dt)[None]  # (1, q, n_o, 2)
        else:
            centres = self.centres[None, None]  # (1, 1, n_o, 2): the same at every step
        n_o = centres.shape[2]
        if n_o == 0:
            return Task._rows(self.name, lay.n)
        radius = np.broadcast_to(self.radius, (n_o,))
        pattern, index = cached(self.cache(lay), ("rows", n_o), lambda: self._structure(lay, n_o))
        delta = point.positions[index][:, :, None, :] - centres  # (m, q, n_o, 2)
        C = pattern(-self.alpha * delta)
        d = (np.sum(delta**2, axis=-1) - radius**2).ravel()
        return rows_task(self.name, lay.n, C=C, d=d)

    def _structure(self, lay, n_o: int):
        """Scatter pattern of the rows (robot, step, obstacle) and the index of the selected positions."""
        robots = self.select_robots(lay.fleet)
        steps = self.select_steps(lay.horizon)
        shape = (robots.size, steps.size, n_o, 2)
        cols = np.broadcast_to(lay.position_columns[robots][:, steps, None, :], shape)
        n_rows = shape[0] * shape[1] * n_o
        rows = np.broadcast_to(np.arange(n_rows).reshape(shape[:3])[..., None], shape)
        return Scatter(n_rows, lay.n, rows, cols), (robots[:, None], steps[None, :])


class CollisionAvoidance(FleetTask):
    """Keep robot pairs at least ``distance`` apart, eq. (20).

    For every pair ``(i, j)`` and state step ``k``, with
    ``delta_bar = r_bar_{i,k} - r_bar_{j,k}``::

        -alpha delta_bar^T (r~_{i,k} - r~_{j,k}) <= ||delta_bar||^2 - d_s^2

    Args:
        distance: minimum distance ``d_s`` [m].
        pairs: explicit (P, 2) robot pairs; default all pairs of ``robots``.
        linearisation: ``"taylor"`` (safe side, default) or ``"paper"``.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`.

    A pair whose nominal positions coincide (closer than ``COINCIDENT_M`` = 1e-9 m) has
    no gradient, and its rows would read ``0 <= -d_s^2``. At those steps its rows are
    instead ``u^T (delta_bar + r~) >= d_s``, safe-side as ``||delta|| >= u^T delta``, with
    a fixed unit ``u`` per pair (pair ``p`` in row order at ``p`` times the golden angle),
    so the level separates it.

    Shapes: ``C`` in R^{(P q) x n}, ``d`` in R^{P q}; rows ordered pair, step.

    **Rows that cannot matter** (``prune=True``, the default). Where the linearisation point
    carries a reach bound (:meth:`hompc.linearisation.LinearisationPoint.reach`: the model
    levels of :class:`hompc.HOMPC` sit above this task, so every plan keeps the dynamics, the
    input limits and the rate limits), ``||r~_{i,k}|| <= rho_{i,k}`` for every plan. The row of
    pair ``(i, j)`` at step ``k`` then holds with room to spare for every plan when

        alpha ||delta_bar|| (rho_{i,k} + rho_{j,k}) < ||delta_bar||^2 - d_s^2

    (Cauchy-Schwarz on its left-hand side): it can be neither violated nor active, so leaving
    it out changes no level's optimum, and the rows written are those of the pairs and steps
    that fail this test. The test is on the linearised row itself (the tangent half-plane the
    QP sees, stricter than the disc). Below ``PRUNE_MIN_ROWS`` rows every row is written (the
    bound costs more than it saves there). ``last_rows`` records ``(rows written, rows of all
    pairs)`` of the last call.
    """

    needs_position = True
    default_name = "collision avoidance"

    def __init__(
        self,
        distance: float = 0.5,
        *,
        pairs=None,
        linearisation: str = "taylor",
        prune: bool = True,
        robots=None,
        steps=None,
        name: str | None = None,
    ) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        if not np.isfinite(distance) or distance < 0:
            raise TaskError(f"task {self.name!r}: distance must be finite and >= 0, got {distance!r}")
        self.distance = float(distance)
        self.pairs = pairs
        self.alpha = _alpha(linearisation, self.name)
        self.linearisation = linearisation
        self.prune = bool(prune)
        self.last_rows = (0, 0)

    pairs = Selection("Explicit robot pairs, or ``None`` (all pairs of ``robots``).")

    def select_pairs(self, fleet) -> np.ndarray:
        """The constrained pairs, (P, 2)."""
        if self.pairs is None:
            return all_pairs(self.select_robots(fleet))
        return resolve_pairs(self.pairs, fleet, self.name)

    def check(self, fleet, horizon, robots) -> None:
        pairs = self.select_pairs(fleet)
        for i in np.unique(pairs):
            if fleet[i].position is None:
                raise TaskError(f"task {self.name!r}: robot {i} ({fleet[i].name}) has no planar position")

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        plan = cached(self.cache(lay), "rows", lambda: self._structure(lay))
        if plan is None:
            self.last_rows = (0, 0)
            return Task._rows(self.name, lay.n)
        pattern, index_i, index_j = plan
        delta = point.positions[index_i] - point.positions[index_j]  # (P, q, 2)
        sq = np.sum(delta**2, axis=-1)
        d = sq - self.distance**2  # (P, q)
        coincident = sq < COINCIDENT_M**2
        if np.any(coincident):
            delta, d = self._separate(delta, d, coincident)
        reach = point.reach() if self.prune and d.size >= PRUNE_MIN_ROWS else None
        if reach is not None:
            room = self.alpha * np.sqrt(np.sum(delta**2, axis=-1)) * (reach[index_i] + reach[index_j])
            keep = ~(room < d * (1.0 - 1e-9) - 1e-12)  # NaN (no bound) keeps the row
            self.last_rows = (int(np.count_nonzero(keep)), keep.size)
            if not keep.all():
                return self._kept_rows(lay, plan, delta, d, keep)
        else:
            self.last_rows = (d.size, d.size)
        C = pattern(np.concatenate([(-self.alpha * delta).ravel(), (self.alpha * delta).ravel()]))
        return rows_task(self.name, lay.n, C=C, d=d.ravel())

    def _kept_rows(self, lay, plan, delta, d, keep) -> Task:
        """The rows of the (pair, step) entries in ``keep``, in the usual order (pair, step)."""
        _, index_i, index_j = plan
        cols_i = cached(self.cache(lay), "cols", lambda: self._columns(lay))
        ci, cj = cols_i
        r = int(np.count_nonzero(keep))
        rows = np.broadcast_to(np.arange(r)[:, None], (r, 2))
        a = self.alpha * delta[keep]  # (r, 2)
        C = scatter(
            r,
            lay.n,
            np.concatenate([rows, rows], axis=1),
            np.concatenate([ci[keep], cj[keep]], axis=1),
            np.concatenate([-a, a], axis=1),
        )
        return rows_task(self.name, lay.n, C=C, d=d[keep])

    def _columns(self, lay):
        """The position columns of both robots of every (pair, step): two (P, q, 2) arrays."""
        pairs = self.select_pairs(lay.fleet)
        steps = self.select_steps(lay.horizon)
        return lay.position_columns[pairs[:, 0]][:, steps], lay.position_columns[pairs[:, 1]][:, steps]

    def _separate(self, delta: np.ndarray, d: np.ndarray, coincident: np.ndarray):
        """Rows for coincident pairs, which have no gradient: ``u^T (delta_bar + r~) >= d_s``.

        ``||delta|| >= u^T delta`` for a unit ``u``, so the row is safe-side. Pair ``p``
        (in row order) gets ``u`` at the angle ``p`` times the golden angle, fixed over the
        steps. Written as ``-alpha d_s u^T r~ <= alpha d_s (u^T delta_bar - d_s)``.
        """
        p = np.nonzero(coincident)[0]
        angle = p * GOLDEN_ANGLE
        u = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        along = np.sum(u * delta[coincident], axis=-1)  # u^T delta_bar, below COINCIDENT_M
        delta, d = delta.copy(), d.copy()
        delta[coincident] = self.distance * u
        d[coincident] = self.alpha * self.distance * (along - self.distance)
        return delta, d

    def _structure(self, lay):
        """Scatter pattern of the rows (pair, step) and the indices of the two robots' positions."""
        pairs = self.select_pairs(lay.fleet)
        steps = self.select_steps(lay.horizon)
        if pairs.shape[0] == 0:
            return None
        i, j = pairs[:, 0], pairs[:, 1]
        n_rows = pairs.shape[0] * steps.size
        rows = np.broadcast_to(
            np.arange(n_rows).reshape(pairs.shape[0], steps.size)[..., None], (pairs.shape[0], steps.size, 2)
        )
        cols_i = lay.position_columns[i][:, steps]
        cols_j = lay.position_columns[j][:, steps]
        pattern = Scatter(
            n_rows,
            lay.n,
            np.concatenate([rows.ravel(), rows.ravel()]),
            np.concatenate([cols_i.ravel(), cols_j.ravel()]),
        )
        return pattern, (i[:, None], steps[None, :]), (j[:, None], steps[None, :])
