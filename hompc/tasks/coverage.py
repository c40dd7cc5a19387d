"""Coverage by Lloyd's rule, eqs. (22)-(24)."""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import FleetTask
from hompc.tasks.goal import check_row_form, position_rows
from hompc.voronoi import Density, Rectangle, voronoi_centroids

__all__ = ["Coverage"]


class Coverage(FleetTask):
    """Move each robot to the centroid of its bounded Voronoi cell, eq. (24).

    At every control step the cells ``V_i`` of the selected robots' *measured*
    positions are computed in the rectangle ``area``; their centroids under the
    density ``phi`` (eq. 23) become equality targets for every state step::

        r~_{i,k} = c_{V_i} - r_bar_{i,k}

    Moving every robot to its centroid is the gradient step that locally
    minimises the coverage cost of eq. (22). With ``rows="lookahead"`` (the
    authors' code) the targets hold for the one-step prediction
    ``F(s_k, u_{k-1})`` instead (see :mod:`hompc.tasks.goal`).

    Args:
        area: ``(xmin, xmax, ymin, ymax)`` [m] or a :class:`~hompc.voronoi.Rectangle`.
        density: ``phi``: callable mapping (M, 2) points to (M,) non-negative
            values; ``None`` is uniform (centroids are polygon centroids).
        resolution: subdivision of the quadrature for a non-uniform density.
        robots, steps, name: see :class:`~hompc.tasks.base.FleetTask`; only the
            selected robots generate cells.
        rows: ``"state"`` (eq. 24, default) or ``"lookahead"``.

    After :meth:`rows`, ``cells``, ``centroids`` and ``generators`` hold the
    last partition (for plots). Shapes: ``A`` in R^{(2 m q) x n}, ``b`` in R^{2 m q}.
    """

    needs_position = True
    default_name = "coverage"

    def __init__(
        self,
        area,
        *,
        density: Density | None = None,
        resolution: int = 6,
        robots=None,
        steps=None,
        name: str | None = None,
        rows: str = "state",
    ) -> None:
        super().__init__(robots=robots, steps=steps, name=name)
        self.row_form = check_row_form(rows, self.name)
        self.area = Rectangle.of(area)
        if density is not None and not callable(density):
            raise TaskError(f"task {self.name!r}: density must be callable (M, 2) -> (M,) or None")
        self.density = density
        self.resolution = int(resolution)
        self.cells: list[np.ndarray] = []
        self.centroids = np.zeros((0, 2))
        self.generators = np.zeros((0, 2))

    def partition(self, positions: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Centroids (m, 2) and cells of the given generator positions (m, 2)."""
        centroids, cells, _ = voronoi_centroids(positions, self.area, self.density, self.resolution)
        return centroids, cells

    def rows(self, point: LinearisationPoint) -> Task:
        robots = self.select_robots(point.layout.fleet)
        generators = point.positions[robots, 0]
        centroids, cells = self.partition(generators)
        self.generators, self.centroids, self.cells = generators, centroids, cells
        return position_rows(self, point, robots, centroids, self.row_form)
