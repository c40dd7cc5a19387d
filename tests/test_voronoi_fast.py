"""The Delaunay-based Voronoi cells and the vectorised centroids against the clipping reference."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from hompc import voronoi
from hompc.errors import TaskError
from hompc.voronoi import (
    Rectangle,
    cell_centroid,
    coverage_cost,
    voronoi_cells,
    voronoi_cells_reference,
    voronoi_centroids,
)

RECTS = {"square": Rectangle(-20, 20, -20, 20), "offset": Rectangle(-3.0, 7.0, 1.0, 5.5)}
KINDS = ("inside", "boundary", "outside", "collinear", "duplicates")
SIZES = (1, 2, 3, 5, 20, 200)
SEEDS = (0, 1, 2)
TOL = 1e-9


def bump(q: np.ndarray) -> np.ndarray:
    """A Gaussian bump on a floor, positive everywhere."""
    return 0.2 + 3.0 * np.exp(-0.08 * np.sum((q - np.array([4.0, 2.0])) ** 2, axis=1))


def make_points(kind: str, n: int, seed: int, rect: Rectangle) -> np.ndarray:
    """Generators of one kind: uniform inside, some on the boundary, some outside, collinear or duplicated."""
    rng = np.random.default_rng(1000 * seed + n)
    lo, hi = np.array([rect.xmin, rect.ymin]), np.array([rect.xmax, rect.ymax])
    p = lo + (hi - lo) * rng.uniform(0.05, 0.95, (n, 2))
    if kind == "boundary":
        k = max(1, n // 4)
        axis = rng.integers(0, 2, k)
        p[np.arange(k), axis] = np.where(rng.random(k) < 0.5, lo[axis], hi[axis])
        if n >= 3:
            p[-1] = [rect.xmax, rect.ymin]  # a corner
    elif kind == "outside":
        k = max(1, min(3, n // 3))
        p[:k] = lo + (hi - lo) * rng.uniform(-0.4, 1.4, (k, 2))
        p[0] = hi + 0.3 * (hi - lo)  # surely outside
    elif kind == "collinear":
        t = np.sort(rng.uniform(0.05, 0.95, n))
        p = lo + (hi - lo) * np.column_stack([t, 0.2 + 0.6 * t])
        if seed == 1:
            p[:, 1] = 0.5 * (lo[1] + hi[1])  # parallel to an edge, through the centre
    elif kind == "duplicates" and n >= 2:
        k = max(1, n // 5)
        p[n - k :] = p[rng.integers(0, n - k, k)]
    return p


CASES = [(kind, n, seed) for kind in KINDS for n in SIZES for seed in SEEDS]


@cache
def reference(kind: str, n: int, seed: int, rect: str = "square"):
    points = make_points(kind, n, seed, RECTS[rect])
    return points, voronoi_cells_reference(points, RECTS[rect])


def area(polygon: np.ndarray) -> float:
    """Signed shoelace area (positive counter-clockwise)."""
    if len(polygon) < 3:
        return 0.0
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def clean(polygon: np.ndarray) -> np.ndarray:
    """A polygon without consecutive near-duplicate vertices; a polygon without area is empty."""
    polygon = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(polygon) and abs(area(polygon)) > 1e-12:
        polygon = polygon[np.max(np.abs(polygon - np.roll(polygon, -1, axis=0)), axis=1) > TOL]
        return polygon
    return polygon[:0]


def aligned(reference_cell: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """The cleaned reference cell rotated to start at the vertex nearest to ``cell[0]``."""
    ref = clean(reference_cell)
    if len(ref) == 0 or len(cell) == 0:
        return ref
    return np.roll(ref, -int(np.argmin(np.abs(ref - cell[0]).max(axis=1))), axis=0)


def assert_same_polygon(cell: np.ndarray, reference_cell: np.ndarray, what: str) -> None:
    """Same vertices, same cyclic order, up to the starting vertex, to TOL."""
    ref = aligned(reference_cell, cell)
    assert cell.shape == ref.shape, f"{what}: {len(cell)} vertices, reference {len(ref)}:\n{cell}\n{ref}"
    np.testing.assert_allclose(cell, ref, atol=TOL, rtol=0, err_msg=what)


@pytest.mark.parametrize(("kind", "n", "seed"), CASES)
def test_cells_equal_the_reference_polygons(kind, n, seed):
    """Every fast cell is the reference cell (same vertices, counter-clockwise), without taking the fallback."""
    points, ref = reference(kind, n, seed)
    rect = RECTS["square"]
    flat = voronoi._fast_cells(points, rect)
    assert flat is not None, "this input should not need the reference fallback"
    cells = voronoi._split(*flat)  # the fast path itself, also where few generators take the reference
    assert len(cells) == n
    for i, (cell, r) in enumerate(zip(cells, ref)):
        assert cell.ndim == 2 and cell.shape[1] == 2
        assert cell.shape[0] == 0 or (cell.shape[0] >= 3 and area(cell) > 0), f"cell {i} is not counter-clockwise"
        assert_same_polygon(cell, r, f"{kind} n={n} seed={seed} cell {i}")


@pytest.mark.parametrize("kind", KINDS)
def test_cells_in_an_offset_rectangle(kind):
    """The same in a non-square rectangle away from the origin."""
    for n in (3, 20):
        points, ref = reference(kind, n, 0, "offset")
        for i, (cell, r) in enumerate(zip(voronoi_cells(points, RECTS["offset"]), ref)):
            assert_same_polygon(cell, r, f"{kind} n={n} cell {i}")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n", SIZES)
def test_cells_tile_the_rectangle_and_are_convex(kind, n):
    """The cells of distinct generators cover the rectangle once: areas sum to its area; every cell is convex."""
    points, _ = reference(kind, n, 0)
    cells = voronoi_cells(points, RECTS["square"])
    _, first = np.unique(points, axis=0, return_index=True)
    assert sum(area(cells[i]) for i in first) == pytest.approx(1600.0, rel=1e-12)
    for cell in cells:
        if len(cell):
            e = np.roll(cell, -1, axis=0) - cell
            turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
            assert np.all(turn > 0), "a cell has a reflex or straight vertex"


def test_coincident_generators_share_one_cell():
    """A repeated generator gets (a copy of) the cell its position has when the copy is removed."""
    p = np.array([[1.0, 2.0], [-4.0, 3.0], [1.0, 2.0], [5.0, -6.0], [1.0, 2.0]])
    cells = voronoi_cells(p, RECTS["square"])
    alone = voronoi_cells(p[:2].tolist() + [p[3]], RECTS["square"])
    for i in (0, 2, 4):
        np.testing.assert_array_equal(cells[i], alone[0])
    assert cells[0] is not cells[2]
    np.testing.assert_array_equal(cells[3], alone[2])
    everything_here = voronoi_cells([[1.0, 1.0]] * 3, RECTS["square"])
    assert all(area(c) == pytest.approx(1600.0) for c in everything_here)


def test_nearly_coincident_generators_fall_back_to_the_reference():
    """Distinct generators 1e-13 apart are too close for the circumcentres: the reference clipping is used."""
    p = np.array([[0.0, 0.0], [1e-13, 0.0], [5.0, 5.0], [-7.0, 2.0]])
    assert voronoi._fast_cells(p, RECTS["square"]) is None
    for cell, ref in zip(voronoi_cells(p, RECTS["square"]), voronoi_cells_reference(p, RECTS["square"])):
        assert_same_polygon(cell, ref, "fallback")


def test_no_generators_and_far_away_generators():
    """No generator gives no cells; a generator far outside gets an empty cell and its clipped position."""
    assert voronoi_cells(np.zeros((0, 2)), RECTS["square"]) == []
    centroids, cells, masses = voronoi_centroids([[0.0, 0.0], [1e6, 3.0]], RECTS["square"])
    assert cells[1].shape == (0, 2) and masses[1] == 0.0
    np.testing.assert_array_equal(centroids[1], [20.0, 3.0])
    assert masses[0] == pytest.approx(1600.0) and np.allclose(centroids[0], 0.0, atol=1e-12)


def reference_centroids(points, ref_cells, rect, density):
    """The loop of the reference implementation: ``cell_centroid`` cell by cell, empty cells keep the generator."""
    masses, centroids = np.zeros(len(points)), np.zeros((len(points), 2))
    for i, cell in enumerate(ref_cells):
        masses[i], c = cell_centroid(cell, density)
        centroids[i] = c if masses[i] > 0 else rect.clip(points[i])
    return masses, centroids


@pytest.mark.parametrize(("kind", "n", "seed"), [c for c in CASES if c[2] == 0])
@pytest.mark.parametrize("density", [None, bump], ids=["uniform", "bump"])
def test_centroids_and_masses_equal_the_reference_loop(kind, n, seed, density):
    """Vectorised centroids and masses equal ``cell_centroid`` on each reference cell (1e-9 relative).

    A non-uniform density is integrated on the fan from the first vertex, so the
    reference cells are compared starting at the same vertex as the fast cells.
    """
    points, ref = reference(kind, n, seed)
    rect = RECTS["square"]
    centroids, cells, masses = voronoi_centroids(points, rect, density)
    ref_cells = ref if density is None else [aligned(r, c) for r, c in zip(ref, cells)]
    ref_masses, ref_centroids = reference_centroids(points, ref_cells, rect, density)
    np.testing.assert_allclose(masses, ref_masses, rtol=TOL, atol=1e-12)
    np.testing.assert_allclose(centroids, ref_centroids, rtol=TOL, atol=TOL * 40)


def test_non_uniform_centroids_match_the_unaligned_reference_within_the_quadrature_error():
    """Without aligning the fans the two differ only by the quadrature error (here < 1e-3 relative)."""
    points, ref = reference("inside", 20, 0)
    centroids, _, masses = voronoi_centroids(points, RECTS["square"], bump)
    ref_masses, ref_centroids = reference_centroids(points, ref, RECTS["square"], bump)
    np.testing.assert_allclose(masses, ref_masses, rtol=1e-3)
    np.testing.assert_allclose(centroids, ref_centroids, atol=1e-2)


def test_the_density_is_called_once_and_checked():
    """One call of the density with all nodes; a wrong shape or a negative value raises TaskError."""
    points, _ = reference("inside", 20, 1)
    calls = []

    def counted(q):
        calls.append(q.shape)
        return bump(q)

    voronoi_centroids(points, RECTS["square"], counted)
    assert len(calls) == 1 and calls[0][1] == 2 and calls[0][0] > 20
    with pytest.raises(TaskError, match="density must map"):
        voronoi_centroids(points, RECTS["square"], lambda q: np.ones(3))
    with pytest.raises(TaskError, match="non-negative"):
        voronoi_centroids(points, RECTS["square"], lambda q: -np.ones(len(q)))


def test_zero_density_cells_keep_their_generator_inside_the_rectangle():
    """Where the density vanishes the mass is zero and the target is the generator, moved into the rectangle."""
    points = np.array([[-10.0, 0.0], [10.0, 0.0], [25.0, 30.0]])
    centroids, _, masses = voronoi_centroids(points, RECTS["square"], lambda q: (q[:, 0] > 0).astype(float))
    assert masses[0] == 0.0 and masses[1] > 0 and masses[2] >= 0
    np.testing.assert_array_equal(centroids[0], points[0])
    if masses[2] == 0:
        np.testing.assert_array_equal(centroids[2], [20.0, 20.0])


def reference_cost(points, ref_cells, density, resolution=6):
    """The loop of the reference ``coverage_cost``."""
    total = 0.0
    for p, cell in zip(points, ref_cells):
        if len(cell) < 3:
            continue
        nodes, weights = voronoi._quadrature(cell, resolution if density is not None else 1)
        phi = np.ones(len(nodes)) if density is None else density(nodes)
        total += float(np.sum(weights * phi * np.sum((nodes - p) ** 2, axis=1)))
    return total


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n", (1, 5, 200))
def test_coverage_cost_equals_the_reference_loop(kind, n):
    """Eq. (22) for all cells at once equals the reference loop (uniform exactly; the bump with aligned fans)."""
    points, ref = reference(kind, n, 2)
    rect = RECTS["square"]
    assert coverage_cost(points, rect) == pytest.approx(reference_cost(points, ref, None), rel=TOL)
    cells = voronoi_cells(points, rect)
    aligned_ref = [aligned(r, c) for r, c in zip(ref, cells)]
    assert coverage_cost(points, rect, bump) == pytest.approx(reference_cost(points, aligned_ref, bump), rel=TOL)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_generators_raise(bad):
    """NaN or inf in the generators raises TaskError naming the problem, in every entry point."""
    p = np.array([[0.0, 0.0], [1.0, bad], [3.0, 2.0]])
    for f in (voronoi_cells, voronoi_centroids, coverage_cost):
        with pytest.raises(TaskError, match="NaN or infinite"):
            f(p, RECTS["square"])


def test_few_generators_take_the_reference_clipping(monkeypatch):
    """Up to SMALL_FLEET generators the cells are the reference's; from one more on, the triangulation's."""
    calls = []
    real = voronoi._fast_cells
    monkeypatch.setattr(voronoi, "_fast_cells", lambda *a, **k: calls.append(1) or real(*a, **k))
    for n, expected in ((voronoi.SMALL_FLEET, 0), (voronoi.SMALL_FLEET + 1, 1)):
        points = make_points("inside", n, 0, RECTS["square"])
        calls.clear()
        cells = voronoi_cells(points, RECTS["square"])
        assert len(calls) == expected, f"n = {n}"
        for i, (cell, r) in enumerate(zip(cells, voronoi_cells_reference(points, RECTS["square"]))):
            assert_same_polygon(cell, r, f"n={n} cell {i}")


def test_clip_halfplane_keeps_the_part_on_the_allowed_side():
    """The unit square cut at x <= 0.5: the left half, in order; all in or all out; the line's tolerance."""
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(
        voronoi.clip_halfplane(square, [1.0, 0.0], 0.5), [[0.0, 0.0], [0.5, 0.0], [0.5, 1.0], [0.0, 1.0]]
    )
    np.testing.assert_array_equal(voronoi.clip_halfplane(square, [1.0, 0.0], 2.0), square)
    assert voronoi.clip_halfplane(square, [1.0, 0.0], -0.1).shape == (0, 2)
    np.testing.assert_array_equal(voronoi.clip_halfplane(square, [1.0, 0.0], 1.0 - 1e-13), square)  # on the line
