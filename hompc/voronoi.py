"""Bounded Voronoi cells of a rectangle and their centroids, eqs. (22)-(23).

The cell of generator ``p_i`` is the rectangle intersected with the half-planes
``(q - (p_i + p_j)/2)^T (p_j - p_i) <= 0`` for every other generator ``j``:
the points at least as close to ``p_i`` as to ``p_j``. Cells are built by
clipping the rectangle one half-plane at a time (Sutherland-Hodgman for a
convex polygon), nearest neighbours first, stopping once no farther generator
can cut the cell. No geometry library is needed.

The centroid of eq. (23) with a density ``phi``,
``c = int q phi(q) dq / int phi(q) dq``, is exact for a uniform density (the
polygon centroid); otherwise it is integrated with a degree-2 rule on a
fan triangulation, each triangle subdivided ``resolution^2`` times.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np

from hompc.errors import TaskError

__all__ = [
    "Rectangle",
    "clip_halfplane",
    "voronoi_cells",
    "polygon_area_centroid",
    "cell_centroid",
    "voronoi_centroids",
    "coverage_cost",
]

Density = Callable[[np.ndarray], np.ndarray]


class Rectangle:
    """Axis-aligned rectangle ``[xmin, xmax] x [ymin, ymax]`` [m]."""

    def __init__(self, xmin: float, xmax: float, ymin: float, ymax: float) -> None:
        values = np.array([xmin, xmax, ymin, ymax], dtype=float)
        if not np.all(np.isfinite(values)) or xmin >= xmax or ymin >= ymax:
            raise TaskError(f"area must be a finite rectangle with xmin < xmax and ymin < ymax, got {values.tolist()}")
        self.xmin, self.xmax, self.ymin, self.ymax = (float(v) for v in values)

    @classmethod
    def of(cls, area) -> Rectangle:
        """Accept a :class:`Rectangle` or ``(xmin, xmax, ymin, ymax)``."""
        if isinstance(area, Rectangle):
            return area
        values = tuple(np.asarray(area, dtype=float).reshape(-1))
        if len(values) != 4:
            raise TaskError(f"area must be (xmin, xmax, ymin, ymax), got {area!r}")
        return cls(*values)

    @property
    def polygon(self) -> np.ndarray:
        """Vertices counter-clockwise, (4, 2)."""
        return np.array(
            [[self.xmin, self.ymin], [self.xmax, self.ymin], [self.xmax, self.ymax], [self.xmin, self.ymax]]
        )

    def clip(self, points: np.ndarray) -> np.ndarray:
        """Nearest points inside the rectangle, same shape as ``points``."""
        return np.stack(
            [np.clip(points[..., 0], self.xmin, self.xmax), np.clip(points[..., 1], self.ymin, self.ymax)], axis=-1
        )

    def __repr__(self) -> str:
        return f"Rectangle({self.xmin:g}, {self.xmax:g}, {self.ymin:g}, {self.ymax:g})"


def clip_halfplane(polygon: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Part of a convex polygon (k, 2) with ``normal^T q <= offset``; vertex order is kept."""
    if polygon.shape[0] == 0:
        return polygon
    s = polygon @ normal - offset
    inside = s <= 1e-12 * max(1.0, abs(offset))
    if inside.all():
        return polygon
    if not inside.any():
        return polygon[:0]
    nxt = np.roll(np.arange(polygon.shape[0]), -1)
    crossing = inside != inside[nxt]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crossing, s / (s - s[nxt]), 0.0)
    cut = polygon + t[:, None] * (polygon[nxt] - polygon)
    points = np.stack([polygon, cut], axis=1)  # per edge: its start vertex, then the crossing
    keep = np.stack([inside, crossing], axis=1)
    return points[keep]


def voronoi_cells(points: np.ndarray, area) -> list[np.ndarray]:
    """Bounded Voronoi cells of ``points`` (n, 2) in a rectangle.

    Returns:
        One convex polygon (k_i, 2) per point, counter-clockwise; empty (0, 2)
        if no part of the rectangle is closest to that point. Coincident
        generators share one cell.
    """
    rect = Rectangle.of(area)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(points)):
        raise TaskError("Voronoi generators have NaN or infinite entries")
    base = rect.polygon
    diff = points[None, :, :] - points[:, None, :]
    dist = np.linalg.norm(diff, axis=-1)
    cells = []
    for i in range(points.shape[0]):
        cell = base
        for j in np.argsort(dist[i]):
            if j == i or dist[i, j] < 1e-12:
                continue
            # cell vertices farther than half the distance to p_j could be cut; otherwise stop
            if cell.shape[0] == 0 or np.max(np.linalg.norm(cell - points[i], axis=1)) <= 0.5 * dist[i, j]:
                break
            normal = diff[i, j]
            cell = clip_halfplane(cell, normal, float(normal @ (points[i] + points[j]) / 2))
        cells.append(cell)
    return cells


def polygon_area_centroid(polygon: np.ndarray) -> tuple[float, np.ndarray]:
    """Area and centroid of a simple polygon (k, 2) by the shoelace formula."""
    if polygon.shape[0] < 3:
        return 0.0, np.full(2, np.nan)
    x, y = polygon[:, 0], polygon[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    if abs(area) < 1e-14:
        return 0.0, polygon.mean(axis=0)
    cx = ((x + xn) * cross).sum() / (6 * area)
    cy = ((y + yn) * cross).sum() / (6 * area)
    return abs(float(area)), np.array([cx, cy])


@cache
def _triangle_rule(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric nodes (Q, 3) and weights (Q,) (summing to 1) of a subdivided degree-2 rule."""
    r = resolution
    tris = []
    for a in range(r):
        for b in range(r - a):
            tris.append([(a, b), (a + 1, b), (a, b + 1)])
            if a + b < r - 1:
                tris.append([(a + 1, b), (a + 1, b + 1), (a, b + 1)])
    nodes = []
    for tri in tris:
        v = np.array([[1 - (p + q) / r, p / r, q / r] for p, q in tri])
        nodes.extend([(v[0] + v[1]) / 2, (v[1] + v[2]) / 2, (v[2] + v[0]) / 2])
    nodes = np.array(nodes)
    weights = np.full(nodes.shape[0], 1.0 / nodes.shape[0])
    return nodes, weights


def _quadrature(polygon: np.ndarray, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (M, 2) and area weights (M,) integrating degree-2 polynomials exactly on a convex polygon."""
    tri = np.stack([np.repeat(polygon[:1], polygon.shape[0] - 2, axis=0), polygon[1:-1], polygon[2:]], axis=1)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    areas = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    bary, w = _triangle_rule(resolution)
    nodes = np.einsum("qv,tvd->tqd", bary, tri).reshape(-1, 2)
    weights = (areas[:, None] * w[None]).reshape(-1)
    return nodes, weights


def _density_values(density: Density, nodes: np.ndarray) -> np.ndarray:
    values = np.asarray(density(nodes), dtype=float).reshape(-1)
    if values.shape != (nodes.shape[0],):
        raise TaskError(
            f"density must map (M, 2) points to (M,) values; got shape {values.shape} for M={nodes.shape[0]}"
        )
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise TaskError("density must be finite and non-negative")
    return values


def cell_centroid(polygon: np.ndarray, density: Density | None = None, resolution: int = 6) -> tuple[float, np.ndarray]:
    """Mass ``int phi`` and centroid (eq. 23) of a convex polygon (k, 2).

    ``density=None`` is uniform ``phi = 1``: the exact polygon area and centroid.
    A zero-mass cell returns ``(0.0, NaN)``.
    """
    if polygon.shape[0] < 3:
        return 0.0, np.full(2, np.nan)
    if density is None:
        area, centroid = polygon_area_centroid(polygon)
        return (area, centroid) if area > 0 else (0.0, np.full(2, np.nan))
    nodes, weights = _quadrature(polygon, resolution)
    w = weights * _density_values(density, nodes)
    mass = float(w.sum())
    if mass <= 0:
        return 0.0, np.full(2, np.nan)
    return mass, (w[:, None] * nodes).sum(axis=0) / mass


def voronoi_centroids(
    points: np.ndarray, area, density: Density | None = None, resolution: int = 6
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Centroids of the bounded Voronoi cells of ``points`` (n, 2): the Lloyd targets of eq. (24).

    Returns:
        ``(centroids (n, 2), cells, masses (n,))``. A cell with no mass (empty,
        or zero density) gets the generator itself, moved into the rectangle.
    """
    rect = Rectangle.of(area)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    cells = voronoi_cells(points, rect)
    centroids = np.empty_like(points)
    masses = np.empty(points.shape[0])
    for i, cell in enumerate(cells):
        mass, c = cell_centroid(cell, density, resolution)
        masses[i] = mass
        centroids[i] = c if mass > 0 else rect.clip(points[i])
    return centroids, cells, masses


def coverage_cost(points: np.ndarray, area, density: Density | None = None, resolution: int = 6) -> float:
    """The coverage cost of eq. (22), ``sum_i int_{V_i} ||q - p_i||^2 phi(q) dq`` [m^4 for phi = 1]."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    total = 0.0
    for p, cell in zip(points, voronoi_cells(points, area)):
        if cell.shape[0] < 3:
            continue
        nodes, weights = _quadrature(cell, resolution if density is not None else 1)
        phi = np.ones(nodes.shape[0]) if density is None else _density_values(density, nodes)
        total += float(np.sum(weights * phi * np.sum((nodes - p) ** 2, axis=1)))
    return total
