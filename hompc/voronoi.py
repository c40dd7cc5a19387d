"""Bounded Voronoi cells of a rectangle and their centroids, eqs. (22)-(23).

The cell of generator ``p_i`` is the rectangle intersected with the half-planes
``(q - (p_i + p_j)/2)^T (p_j - p_i) <= 0`` for every other generator ``j``:
the points at least as close to ``p_i`` as to ``p_j``.

:func:`voronoi_cells` triangulates (Delaunay, qhull via ``scipy.spatial``) the
generators together with four far *sentinel* points. The sentinels are far
enough never to own a point of the rectangle, and every generator lies strictly
inside their convex hull, so every generator's Voronoi cell is a bounded
polygon: the circumcentres of its triangles, sorted by angle around it. All
these polygons are then clipped at once against the four rectangle edges (one
vectorised pass per edge), which also covers generators on the boundary or
outside the rectangle. (Mirroring the generators across the four edges would
bound the cells too, but needs a triangulation of 5n points and makes
co-circular quadruples at every edge; clipping is cheaper.)

If qhull fails or the input is too degenerate to trust the circumcentres
(distinct generators closer than ``1e-10`` of the problem size, a generator
missing from the triangulation, cells that do not tile the rectangle), the call
falls back to :func:`voronoi_cells_reference`: the original construction that
clips the rectangle one half-plane at a time (Sutherland-Hodgman for a convex
polygon), nearest neighbours first, stopping once no farther generator can cut
the cell. Up to ``SMALL_FLEET`` generators the reference is used from the start:
in plain Python floats it takes about 130 us for 6 generators where the
triangulation and its numpy passes take about 280 us (V-B1's fleet; measured on
the AMD EPYC of bench/authors.json). Both paths then drop near-duplicate vertices.

The centroid of eq. (23) with a density ``phi``,
``c = int q phi(q) dq / int phi(q) dq``, is exact for a uniform density (the
polygon centroid); otherwise it is integrated with a degree-2 rule on a
fan triangulation from the cell's first vertex, each triangle subdivided
``resolution^2`` times (so it depends, within the quadrature error, on which
vertex a cell starts with: the fast cells do not start where the reference
cells do). :func:`voronoi_centroids` and :func:`coverage_cost` handle all cells as one flat
vertex array with per-cell vertex counts: areas, centroids and quadrature sums
are reduced per cell with ``np.bincount`` and a density is evaluated once, on
all quadrature nodes of all cells.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np
from scipy.spatial import Delaunay, QhullError

from hompc.errors import TaskError

__all__ = [
    "Rectangle",
    "clip_halfplane",
    "voronoi_cells",
    "voronoi_cells_reference",
    "polygon_area_centroid",
    "cell_centroid",
    "voronoi_centroids",
    "coverage_cost",
]

Density = Callable[[np.ndarray], np.ndarray]

SMALL_FLEET = 10
"""Up to this many generators the cells come from the reference clipping (plain floats): faster there than the
triangulation and its vectorised clipping (measured crossover: 10-12 generators)."""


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
    """Part of a convex polygon (k, 2) with ``normal^T q <= offset``; vertex order is kept.

    A vertex within ``1e-12 * max(1, |offset|)`` of the line counts as inside.
    """
    vertices = [tuple(v) for v in np.asarray(polygon, dtype=float).reshape(-1, 2).tolist()]
    nx, ny = (float(c) for c in np.asarray(normal, dtype=float).reshape(2))
    return np.array(_clip_convex(vertices, nx, ny, float(offset)), dtype=float).reshape(-1, 2)


def voronoi_cells_reference(points: np.ndarray, area) -> list[np.ndarray]:
    """Reference construction of :func:`voronoi_cells`: clip the rectangle one half-plane at a time.

    The ground truth for tests, the fallback for inputs qhull cannot handle, and the cells of
    a few generators (up to ``SMALL_FLEET``, where it is the faster construction). It loops over
    generators in Python, in plain floats, nearest neighbours first, and stops once no
    farther generator can cut the cell (O(n^2) work at worst).

    Returns:
        One convex polygon (k_i, 2) per point, counter-clockwise; empty (0, 2)
        if no part of the rectangle is closest to that point. Coincident generators
        (closer than 1e-12) share one cell. A polygon may repeat a vertex (to rounding)
        where a bisector passes through a vertex, and a cell touching the rectangle only
        along a segment may come out as a polygon without area.
    """
    rect = Rectangle.of(area)
    return [np.array(cell, dtype=float).reshape(-1, 2) for cell in _reference_cells(_generators(points), rect)]


def _reference_cells(points: np.ndarray, rect: Rectangle) -> list[list[tuple[float, float]]]:
    """The cells of :func:`voronoi_cells_reference` as lists of ``(x, y)`` vertices."""
    n = points.shape[0]
    base = [(rect.xmin, rect.ymin), (rect.xmax, rect.ymin), (rect.xmax, rect.ymax), (rect.xmin, rect.ymax)]
    P = points.tolist()
    diff = points[None, :, :] - points[:, None, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    order = np.argsort(dist, axis=1, kind="stable").tolist()
    dist = dist.tolist()
    cells = []
    for i in range(n):
        xi, yi = P[i]
        cell = base
        for j in order[i]:
            dij = dist[i][j]
            if j == i or dij < 1e-12:
                continue
            # cell vertices farther than half the distance to p_j could be cut; otherwise stop
            if not cell or max((x - xi) ** 2 + (y - yi) ** 2 for x, y in cell) <= 0.25 * dij * dij:
                break
            xj, yj = P[j]
            nx, ny = xj - xi, yj - yi
            cell = _clip_convex(cell, nx, ny, (nx * (xi + xj) + ny * (yi + yj)) / 2)
        cells.append(cell)
    return cells


def _clip_convex(cell: list, nx: float, ny: float, offset: float) -> list:
    """:func:`clip_halfplane` on a polygon given as a list of ``(x, y)``, in plain floats (a cell has few vertices)."""
    tol = 1e-12 * max(1.0, abs(offset))
    s = [nx * x + ny * y - offset for x, y in cell]
    inside = [v <= tol for v in s]
    if all(inside):
        return cell
    if not any(inside):
        return []
    out = []
    k = len(cell)
    for a in range(k):
        b = a + 1 if a + 1 < k else 0
        if inside[a]:
            out.append(cell[a])
        if inside[a] != inside[b]:
            t = s[a] / (s[a] - s[b])
            (xa, ya), (xb, yb) = cell[a], cell[b]
            out.append((xa + t * (xb - xa), ya + t * (yb - ya)))
    return out


def _generators(points) -> np.ndarray:
    """Generators as a float (n, 2) array; NaN or inf raises :class:`TaskError`."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(points)):
        bad = np.flatnonzero(~np.all(np.isfinite(points), axis=1))
        raise TaskError(f"Voronoi generators have NaN or infinite entries (rows {bad[:10].tolist()})")
    return points


def _cyclic_next(counts: np.ndarray) -> np.ndarray:
    """Index of the next vertex of the same cell in a flat vertex array (the last one wraps to the first)."""
    ends = np.cumsum(counts)
    nxt = np.arange(1, int(ends[-1]) + 1) if counts.size else np.zeros(0, dtype=int)
    full = counts > 0
    nxt[ends[full] - 1] = ends[full] - counts[full]
    return nxt


def _clip_axis(vertices: np.ndarray, counts: np.ndarray, axis: int, bound: float, upper: bool, tol: float, owner=None):
    """Clip every cell of a flat vertex array to ``q[axis] <= bound`` (``upper``) or ``>= bound``.

    The vectorised form of :func:`clip_halfplane` for an axis-aligned half-plane;
    crossing points get the coordinate ``bound`` exactly. Returns the new flat
    vertices, counts and the cell of every vertex, vertex order kept. ``owner``: the
    cell of every given vertex, if known (``np.repeat(np.arange(counts.size), counts)``).
    """
    s = vertices[:, axis] - bound if upper else bound - vertices[:, axis]
    inside = s <= tol
    if owner is None:
        owner = np.repeat(np.arange(counts.size), counts)
    if inside.all():
        return vertices, counts, owner
    n = s.size
    ends = np.cumsum(counts)
    nxt = np.arange(1, n + 1)  # the next vertex of the same cell (as _cyclic_next)
    full = counts > 0
    nxt[ends[full] - 1] = ends[full] - counts[full]
    crossing = inside != inside[nxt]
    k = crossing.nonzero()[0]
    kn = nxt[k]
    sk = s[k]
    t = sk / (sk - s[kn])
    vk = vertices[k]
    cut = vk + t[:, None] * (vertices[kn] - vk)
    cut[:, axis] = bound
    # per edge: its start vertex (if inside), then the crossing (if any); unselected slots are never read
    pair = np.empty((n, 2, 2))
    pair[:, 0] = vertices
    pair[k, 1] = cut
    keep = np.empty((n, 2), dtype=bool)
    keep[:, 0] = inside
    keep[:, 1] = crossing
    new_owner = np.repeat(owner, keep.sum(axis=1))
    return pair[keep], np.bincount(new_owner, minlength=counts.size), new_owner


def _clean(vertices: np.ndarray, counts: np.ndarray, tol: float, owner=None):
    """Drop vertices within ``tol`` (max-norm) of the next one; cells left with < 3 vertices become empty.

    ``owner``: the cell of every vertex, if known; with it, the cells of the kept vertices
    are returned as a third value.
    """
    given = owner is not None
    if vertices.shape[0] == 0:
        return (vertices, counts, owner) if given else (vertices, counts)
    nxt = _cyclic_next(counts)
    keep = np.max(np.abs(vertices - vertices[nxt]), axis=1) > tol
    if owner is None:
        owner = np.repeat(np.arange(counts.size), counts)
    counts = np.bincount(owner[keep], minlength=counts.size)
    keep &= counts[owner] >= 3
    counts = np.where(counts >= 3, counts, 0)
    return (vertices[keep], counts, owner[keep]) if given else (vertices[keep], counts)


def _split(vertices: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    """Flat vertices and counts -> list of (k_i, 2) polygons."""
    ends = np.cumsum(counts).tolist()
    return [vertices[e - k : e] for e, k in zip(ends, counts.tolist())]


def _flatten(cells: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """List of (k_i, 2) polygons -> flat vertices (N, 2) and counts (n,)."""
    counts = np.array([c.shape[0] for c in cells], dtype=int)
    vertices = np.concatenate([np.asarray(c, dtype=float).reshape(-1, 2) for c in cells]) if cells else np.zeros((0, 2))
    return vertices, counts


def _tolerance(rect: Rectangle) -> float:
    """Length below which two vertices are the same point: ``1e-10`` of the rectangle size."""
    return 1e-10 * max(rect.xmax - rect.xmin, rect.ymax - rect.ymin)


def _fast_cells(points: np.ndarray, rect: Rectangle, areas: list | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Flat bounded Voronoi cells (vertices (N, 2), counts (n,)) from a Delaunay triangulation.

    Returns ``None`` when the input is too degenerate for this path (see the module docstring).
    The cells' :func:`_area_centroid`, computed to check the tiling, is appended to ``areas``
    (if given) when it is that of the returned cells.
    """
    n = points.shape[0]
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    width, height = rect.xmax - rect.xmin, rect.ymax - rect.ymin
    centre = np.array([rect.xmin + width / 2, rect.ymin + height / 2])
    local = points - centre  # circumcentres are computed near the origin
    # every point of the rectangle is within 2 h of a generator and at least 3 h from a sentinel
    h = max(float(np.max(np.abs(local).sum(axis=1))), 0.5 * (width + height))
    angles = 0.3 + 0.5 * np.pi * np.arange(4)  # a rotated square of radius 4 h contains the disc of radius 2.8 h
    sentinels = 4.0 * h * np.column_stack([np.cos(angles), np.sin(angles)])
    sites = np.vstack([local, sentinels])
    try:
        tri = Delaunay(sites)
    except (QhullError, ValueError):
        return None
    simplices = tri.simplices
    # coincident generators: qhull leaves all but one out as "coplanar"; they share that one's cell
    alias = None
    if tri.coplanar.shape[0]:
        dropped, nearest = tri.coplanar[:, 0], tri.coplanar[:, 2]
        if np.any(dropped >= n) or np.any(nearest >= n) or np.any(points[dropped] != points[nearest]):
            return None
        alias = np.arange(n)
        alias[dropped] = nearest
    # every other generator must be a vertex, and no two of them nearly coincident
    corners = simplices.reshape(-1)
    is_generator = corners < n
    owner = corners[is_generator]
    present = np.bincount(owner, minlength=n) > 0
    if alias is not None:
        present[tri.coplanar[:, 0]] = True
    if not present.all():
        return None
    edges = simplices[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edges = edges[(edges < n).all(axis=1)]
    if edges.shape[0] and np.min(np.abs(sites[edges[:, 0]] - sites[edges[:, 1]]).max(axis=1)) < max(
        1e-12, 1e-10 * 2 * h
    ):
        return None
    # circumcentres of all triangles, relative to their first corner
    a = sites[simplices[:, 0]]
    b, c = sites[simplices[:, 1]] - a, sites[simplices[:, 2]] - a
    bb, cc = (b**2).sum(axis=1), (c**2).sum(axis=1)
    det = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        centres = a + np.column_stack([c[:, 1] * bb - b[:, 1] * cc, b[:, 0] * cc - c[:, 0] * bb]) / det[:, None]
    # cell of generator i: the circumcentres of its triangles, counter-clockwise around it
    triangle = np.repeat(np.arange(simplices.shape[0]), 3)[is_generator]
    rel = centres[triangle] - local[owner]
    order = np.lexsort((np.arctan2(rel[:, 1], rel[:, 0]), owner))
    vertices = centres[triangle[order]] + centre
    if not np.all(np.isfinite(vertices)):
        return None
    counts = np.bincount(owner, minlength=n)
    tol = 1e-12 * max(width, height)
    owner = None
    for axis, bound, upper in (
        (0, rect.xmin, False),
        (0, rect.xmax, True),
        (1, rect.ymin, False),
        (1, rect.ymax, True),
    ):
        vertices, counts, owner = _clip_axis(vertices, counts, axis, bound, upper, tol, owner)
    vertices, counts, owner = _clean(vertices, counts, _tolerance(rect), owner)
    area, centroid = _area_centroid(vertices, counts, owner)
    if abs(area.sum() - width * height) > 1e-9 * width * height:
        return None
    if alias is None and areas is not None:
        areas.append((area, centroid))
    if alias is not None:  # copy the shared cells to the coincident generators
        starts = np.cumsum(counts) - counts
        counts = counts[alias]
        index = np.repeat(starts[alias] - (np.cumsum(counts) - counts), counts) + np.arange(counts.sum())
        vertices = vertices[index]
    return vertices, counts


def _flat_cells(points: np.ndarray, rect: Rectangle, areas: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Flat cells: of few generators from the reference, else from the fast path or, when it declines, the reference.

    ``areas``: see :func:`_fast_cells`; the reference's cells leave it empty.
    """
    flat = _fast_cells(points, rect, areas) if points.shape[0] > SMALL_FLEET else None
    if flat is None:
        flat = _clean(*_flatten_lists(_reference_cells(points, rect)), _tolerance(rect))
    return flat


def _flatten_lists(cells: list[list[tuple[float, float]]]) -> tuple[np.ndarray, np.ndarray]:
    """Cells as lists of ``(x, y)`` -> flat vertices (N, 2) and counts (n,)."""
    counts = np.array([len(c) for c in cells], dtype=int)
    flat = [v for c in cells for v in c]
    return (np.array(flat, dtype=float) if flat else np.zeros((0, 2))), counts


def voronoi_cells(points: np.ndarray, area) -> list[np.ndarray]:
    """Bounded Voronoi cells of ``points`` (n, 2) in a rectangle.

    Computed from a Delaunay triangulation and clipped to the rectangle in one
    vectorised pass per edge; degenerate inputs fall back to
    :func:`voronoi_cells_reference` (see the module docstring). Vertices closer
    than ``1e-10`` of the rectangle size to the next one are dropped.

    Returns:
        One convex polygon (k_i, 2) per point, counter-clockwise; empty (0, 2)
        if no part of the rectangle is closest to that point (or only a
        segment or a single point is). Coincident generators share one cell:
        each gets a copy of the cell computed as if the other copies were absent.

    Raises:
        TaskError: a generator has NaN or infinite coordinates.
    """
    rect = Rectangle.of(area)
    return _split(*_flat_cells(_generators(points), rect))


def _area_centroid(vertices: np.ndarray, counts: np.ndarray, owner=None) -> tuple[np.ndarray, np.ndarray]:
    """Shoelace areas (n,) and centroids (n, 2) of all flat cells; as :func:`cell_centroid` with ``density=None``.

    A cell with fewer than 3 vertices or (nearly) no area gets area 0 and a NaN centroid.
    ``owner``: the cell of every vertex, if known.
    """
    n = counts.size
    area = np.zeros(n)
    centroid = np.full((n, 2), np.nan)
    if vertices.shape[0] == 0:
        return area, centroid
    if owner is None:
        owner = np.repeat(np.arange(n), counts)
    starts = np.cumsum(counts) - counts
    origin = vertices[starts[owner]]  # each cell relative to its first vertex, for accuracy
    x, y = (vertices - origin).T
    nxt = _cyclic_next(counts)
    xn, yn = x[nxt], y[nxt]
    cross = x * yn - xn * y
    signed = 0.5 * np.bincount(owner, cross, minlength=n)
    ok = (counts >= 3) & (np.abs(signed) >= 1e-14)
    sx = np.bincount(owner, (x + xn) * cross, minlength=n)
    sy = np.bincount(owner, (y + yn) * cross, minlength=n)
    area[ok] = np.abs(signed[ok])
    centroid[ok] = vertices[starts[ok]] + np.column_stack([sx[ok], sy[ok]]) / (6 * signed[ok, None])
    return area, centroid


def _fan_quadrature(vertices: np.ndarray, counts: np.ndarray, resolution: int):
    """:func:`_quadrature` of all flat cells at once, grouped by fan triangle.

    Returns:
        ``(nodes (T, Q, 2), weights (T, Q), cell (T,))``: the nodes and area
        weights of the ``T`` fan triangles ``(v_0, v_k, v_k+1)`` of all cells and
        the cell of each triangle. Cells with fewer than 3 vertices get none.
    """
    owner = np.repeat(np.arange(counts.size), counts)
    starts = np.cumsum(counts) - counts
    position = np.arange(vertices.shape[0]) - starts[owner]
    k = np.flatnonzero((position >= 1) & (position <= counts[owner] - 2))
    tri = np.stack([vertices[starts[owner[k]]], vertices[k], vertices[k + 1]], axis=1)  # (T, 3, 2)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    areas = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    bary, w = _triangle_rule(resolution)
    nodes = np.stack([tri[:, :, 0] @ bary.T, tri[:, :, 1] @ bary.T], axis=-1)
    return nodes, areas[:, None] * w[None], owner[k]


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


def _masses_centroids(
    vertices: np.ndarray, counts: np.ndarray, density: Density | None, resolution: int
) -> tuple[np.ndarray, np.ndarray]:
    """Masses (n,) and centroids (n, 2) of all flat cells, as :func:`cell_centroid` cell by cell (NaN if no mass)."""
    if density is None:
        return _area_centroid(vertices, counts)
    n = counts.size
    mass = np.zeros(n)
    centroid = np.full((n, 2), np.nan)
    nodes, weights, cell = _fan_quadrature(vertices, counts, resolution)
    if cell.size == 0:
        return mass, centroid
    # one call of the density for all nodes of all cells
    w = weights * _density_values(density, nodes.reshape(-1, 2)).reshape(weights.shape)
    total = np.bincount(cell, w.sum(axis=1), minlength=n)
    moment = (w[:, None, :] @ nodes)[:, 0]  # (T, 2): sum_q w_tq nodes_tq
    moment = np.column_stack(
        [np.bincount(cell, moment[:, 0], minlength=n), np.bincount(cell, moment[:, 1], minlength=n)]
    )
    ok = total > 0
    mass[ok] = total[ok]
    centroid[ok] = moment[ok] / total[ok, None]
    return mass, centroid


def voronoi_centroids(
    points: np.ndarray, area, density: Density | None = None, resolution: int = 6
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Centroids of the bounded Voronoi cells of ``points`` (n, 2): the Lloyd targets of eq. (24).

    Equal to :func:`cell_centroid` applied to every cell of :func:`voronoi_cells`,
    computed for all cells at once (a density is called once, on all nodes).
    For ``density=None`` this is also the reference result to rounding; for a
    non-uniform density it differs from ``cell_centroid`` on the reference cells
    by the quadrature error, since the fan starts at another vertex.

    Returns:
        ``(centroids (n, 2), cells, masses (n,))``. A cell with no mass (empty,
        or zero density) gets the generator itself, moved into the rectangle.
    """
    rect = Rectangle.of(area)
    points = _generators(points)
    known: list = []
    vertices, counts = _flat_cells(points, rect, known if density is None else None)
    if known:  # uniform density: the areas and centroids the fast path computed for its check
        masses, centroids = known[0]
    else:
        masses, centroids = _masses_centroids(vertices, counts, density, resolution)
    empty = ~(masses > 0)
    centroids[empty] = rect.clip(points[empty])
    masses[empty] = 0.0
    return centroids, _split(vertices, counts), masses


def coverage_cost(
    points: np.ndarray, area, density: Density | None = None, resolution: int = 6, *, cells=None
) -> float:
    """The coverage cost of eq. (22), ``sum_i int_{V_i} ||q - p_i||^2 phi(q) dq`` [m^4 for phi = 1].

    Uniform density: exact (the degree-2 rule on every fan triangle); otherwise the
    quadrature of :func:`cell_centroid` with ``resolution``. Coincident generators
    each count their (shared) cell. ``cells``: the cells of these ``points`` in this
    ``area`` as :func:`voronoi_cells` (or :func:`voronoi_centroids`) returned them, when
    already at hand (the same cost, without computing them again).
    """
    rect = Rectangle.of(area)
    points = _generators(points)
    if cells is None:
        vertices, counts = _flat_cells(points, rect)
    else:
        if len(cells) != points.shape[0]:
            raise TaskError(f"coverage_cost: {len(cells)} cells for {points.shape[0]} generators")
        vertices, counts = _flatten(cells)
    nodes, weights, cell = _fan_quadrature(vertices, counts, resolution if density is not None else 1)
    if cell.size == 0:
        return 0.0
    if density is not None:
        weights = weights * _density_values(density, nodes.reshape(-1, 2)).reshape(weights.shape)
    return float(np.sum(weights * np.sum((nodes - points[cell][:, None]) ** 2, axis=2)))
