"""Natural-neighbour (Sibson) and Laplace coordinates, against properties and an
independent clipping oracle of the Voronoi cells."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, Delaunay, HalfspaceIntersection

import lattices as lt
from lattices.errors import DegenerateError, InputError
from lattices.geometry.sibson import NaturalNeighbours

PRECISION = 1e-10
ORACLE = 1e-9


def _cloud(dim, n=80, seed=0, corners=False):
    """Random sites in the unit cube (and optionally the corners of a wider cube) and queries inside."""
    rng = np.random.default_rng(seed)
    sites = rng.uniform(0.0, 1.0, (n, dim))
    if corners:
        sites = np.vstack([sites, np.stack(np.meshgrid(*[[-0.2, 1.2]] * dim, indexing="ij"), axis=-1).reshape(-1, dim)])
    return sites, rng.uniform(0.2, 0.8, (300, dim))


def _natural_neighbours(sites, x):
    """Vertices of the Delaunay simplices whose circumsphere holds ``x`` (brute force)."""
    tri = Delaunay(sites)
    found = set()
    for simplex in tri.simplices:
        corners = sites[simplex]
        edges = corners[1:] - corners[0]
        if abs(np.linalg.det(edges)) < 1e-12:
            continue
        centre = corners[0] + np.linalg.solve(edges, 0.5 * np.sum(edges ** 2, axis=1))
        if np.sum((centre - x) ** 2) < np.sum((centre - corners[0]) ** 2) - 1e-12:
            found.update(int(v) for v in simplex)
    return found


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["sibson", "laplace"])
def test_coordinates_are_a_local_linear_partition_of_unity(dim, kind):
    sites, queries = _cloud(dim)
    weights, outside = lt.sibson_coordinates(sites, queries, coordinates=kind, return_outside=True)
    assert sp.isspmatrix_csr(weights) and weights.shape == (len(queries), len(sites))
    assert not outside.any()
    dense = weights.toarray()
    assert np.isfinite(dense).all() and dense.min() >= 0.0
    np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=PRECISION)
    np.testing.assert_allclose(dense @ sites, queries, atol=PRECISION)
    for row in range(0, len(queries), 30):
        support = set(np.flatnonzero(dense[row] > 0).tolist())
        assert support <= _natural_neighbours(sites, queries[row])
        assert len(support) >= dim + 1


@pytest.mark.parametrize("dim", [2, 3])
def test_lagrange_at_the_sites(dim):
    sites, _ = _cloud(dim)
    for kind in ("sibson", "laplace"):
        weights = lt.sibson_coordinates(sites, sites, coordinates=kind)
        np.testing.assert_array_equal(weights.toarray(), np.eye(len(sites)))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["sibson", "laplace"])
def test_continuous_across_voronoi_faces_and_circumspheres(dim, kind):
    sites, _ = _cloud(dim, n=40, seed=3, corners=True)     # the whole path is inside the hull
    start, end = np.full(dim, 0.21), np.full(dim, 0.79)
    end[0] = 0.3
    nn = NaturalNeighbours(sites)

    def largest_step(samples):
        path = start + np.linspace(0.0, 1.0, samples)[:, None] * (end - start)
        weights, outside = nn.coordinates(path, coordinates=kind, return_outside=True)
        assert not outside.any()
        dense = weights.toarray()
        supports = {tuple(np.flatnonzero(row > 0)) for row in dense}
        return np.abs(np.diff(dense, axis=0)).max(), len(supports)

    coarse, crossings = largest_step(2001)
    fine, _ = largest_step(4001)
    assert crossings > 3                           # the path crosses several circumspheres
    assert fine < 0.65 * coarse                    # steps shrink with the spacing: no jump
    assert coarse < 200 * np.linalg.norm(end - start) / 2000


def _clip(polygon, normal, offset):
    """Sutherland-Hodgman: the part of ``polygon`` with ``normal . y <= offset``."""
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        fa, fb = normal @ a - offset, normal @ b - offset
        if fa <= 0:
            out.append(a)
        if fa * fb < 0:
            out.append(a + fa / (fa - fb) * (b - a))
    return np.array(out)


def _area(polygon):
    x, y = polygon.T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _closer(a, b):
    """Half-space ``|y - a| <= |y - b|`` as ``(normal, offset)``: ``2 (b - a) . y <= |b|^2 - |a|^2``."""
    return 2 * (b - a), b @ b - a @ a


def _stolen_2d(sites, x):
    """Areas of V(x) ∩ V_old(p_i) and the edge lengths of V(x) per neighbour, by clipping."""
    box = np.array([[-5.0, -5.0], [6.0, -5.0], [6.0, 6.0], [-5.0, 6.0]])
    stolen, facets = np.zeros(len(sites)), np.zeros(len(sites))
    cell = box
    for p in sites:
        cell = _clip(cell, *_closer(x, p))
    for i, p in enumerate(sites):
        piece = cell
        for j, q in enumerate(sites):
            if j != i and len(piece):
                piece = _clip(piece, *_closer(p, q))
        stolen[i] = _area(piece) if len(piece) >= 3 else 0.0
        normal, offset = _closer(x, p)
        on = np.abs(cell @ normal - offset) < 1e-9 * np.linalg.norm(normal)
        if on.sum() == 2:
            facets[i] = np.linalg.norm(np.diff(cell[on], axis=0))
    return stolen, facets


def _polytope_volume(halfspaces):
    """Volume of ``{y : A y + b <= 0}`` (rows ``[A, b]``), 0 when it has no interior."""
    a, b = halfspaces[:, :-1], halfspaces[:, -1]
    norms = np.linalg.norm(a, axis=1)
    # Chebyshev centre: the deepest interior point
    res = linprog(np.r_[np.zeros(a.shape[1]), -1.0], A_ub=np.c_[a, norms], b_ub=-b,
                  bounds=[(None, None)] * a.shape[1] + [(0, None)])
    if res.status != 0 or res.x[-1] < 1e-9:
        return 0.0
    vertices = HalfspaceIntersection(halfspaces, res.x[:-1]).intersections
    return ConvexHull(vertices).volume


def _stolen_3d(sites, x):
    def rows(a, others):
        return np.array([np.r_[2 * (b - a), -(b @ b - a @ a)] for b in others])

    cell = rows(x, sites)
    return np.array([_polytope_volume(np.vstack([cell, rows(p, np.delete(sites, i, axis=0))]))
                     for i, p in enumerate(sites)])


def test_stolen_areas_match_explicit_clipping_in_2d():
    sites, queries = _cloud(2, n=25, seed=5, corners=True)
    nn = NaturalNeighbours(sites)
    for x in queries[:6]:
        stolen, facets = _stolen_2d(sites, x)
        np.testing.assert_allclose(nn.coordinates([x]).toarray()[0], stolen / stolen.sum(), atol=ORACLE)
        laplace = facets / np.linalg.norm(sites - x, axis=1)
        np.testing.assert_allclose(nn.coordinates([x], coordinates="laplace").toarray()[0], laplace / laplace.sum(),
                                   atol=ORACLE)


def test_stolen_volumes_match_halfspace_intersection_in_3d():
    sites, queries = _cloud(3, n=30, seed=6, corners=True)
    nn = NaturalNeighbours(sites)
    for x in queries[:3]:
        stolen = _stolen_3d(sites, x)
        np.testing.assert_allclose(nn.coordinates([x]).toarray()[0], stolen / stolen.sum(), atol=ORACLE)


@pytest.mark.parametrize("dim", [2, 3])
def test_cospherical_grid_sites_and_queries_on_faces_stay_finite(dim):
    grid = np.stack(np.meshgrid(*[np.arange(4.0)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    rng = np.random.default_rng(2)
    queries = np.vstack([rng.uniform(0.1, 2.9, (300, dim)),
                         np.round(rng.uniform(0.5, 2.5, (100, dim)) * 2) / 2])   # on Voronoi faces and sites
    for kind in ("sibson", "laplace"):
        weights, outside = lt.sibson_coordinates(grid, queries, coordinates=kind, return_outside=True)
        assert not outside.any()
        dense = weights.toarray()
        assert np.isfinite(dense).all() and dense.min() >= 0
        np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=PRECISION)
        np.testing.assert_allclose(dense @ grid, queries, atol=PRECISION)


def test_outside_queries_get_empty_rows_and_are_reported():
    sites, queries = _cloud(3, n=40)
    far = np.vstack([queries[:5], [[2.0, 0.5, 0.5], [-1.0, -1.0, -1.0]]])
    weights, outside = lt.sibson_coordinates(sites, far, return_outside=True)
    assert outside.tolist() == [False] * 5 + [True, True]
    assert weights.getnnz(axis=1)[5:].tolist() == [0, 0]
    assert lt.sibson_coordinates(sites, far).shape == (7, 40)       # the matrix alone by default


def test_deterministic_and_inputs_untouched():
    sites, queries = _cloud(3)
    queries = np.repeat(queries, 20, axis=0)                        # several blocks of work
    before = sites.copy(), queries.copy()
    first = lt.sibson_coordinates(sites, queries)
    second = lt.sibson_coordinates(sites, queries)
    np.testing.assert_array_equal(first.indptr, second.indptr)
    np.testing.assert_array_equal(first.indices, second.indices)
    np.testing.assert_array_equal(first.data, second.data)
    np.testing.assert_array_equal(sites, before[0])
    np.testing.assert_array_equal(queries, before[1])


@pytest.mark.parametrize("bad, error, words", [
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], float), InputError, "duplicate"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.2, 0]], float), DegenerateError, "coplanar"),
    (np.array([[0, 0], [1, 1], [2, 2], [3, 3]], float), DegenerateError, "collinear"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), InputError, "at least 4"),
    (np.array([[0, 0], [1, 0], [np.nan, 1], [1, 1]], float), InputError, "finite"),
])
def test_bad_sites_are_refused_by_name(bad, error, words):
    with pytest.raises(error, match=words) as caught:
        lt.sibson_coordinates(bad, bad[:1])
    assert "`sites`" in str(caught.value)


def test_bad_queries_and_coordinates_are_refused():
    sites, queries = _cloud(3)
    with pytest.raises(InputError, match="queries"):
        lt.sibson_coordinates(sites, queries[:, :2])
    with pytest.raises(InputError, match="queries"):
        lt.sibson_coordinates(sites, np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="coordinates"):
        lt.sibson_coordinates(sites, queries, coordinates="voronoi")


def test_many_cospherical_sites_grow_the_work_arrays():
    rng = np.random.default_rng(8)
    sphere = rng.normal(size=(300, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    queries = np.vstack([[0.0, 0.0, 0.0], rng.uniform(-0.3, 0.3, (20, 3))])   # the centre: every simplex conflicts
    weights = lt.sibson_coordinates(sphere, queries)
    dense = weights.toarray()
    assert weights.getnnz(axis=1)[0] > 200
    assert np.isfinite(dense).all() and dense.min() >= 0
    np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=PRECISION)
    np.testing.assert_allclose(dense @ sphere, queries, atol=PRECISION)


# -- nearly cospherical sites (issue 26, item 1) ---------------------------------
#: Linear precision on sites within 1e-13 of cospherical: the merged slivers
#: (lattices.geometry.sibson.COSPHERICAL) move a Voronoi vertex by about the
#: sites' distance from cospherical; round-off elsewhere.
NEAR_DEGENERATE = 1e-12
#: Largest change of a coordinate per unit of site noise (relative to the
#: extent).  Sibson coordinates are Lipschitz in the sites; at noise 1e-7,
#: where nothing is merged, the measured constant is 15-20.
LIPSCHITZ = 100.0


def _grid(dim, count):
    return np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, count)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)


def test_the_issue_near_grid_reproduces_linear_functions():
    grid = _grid(3, 3)
    sites = grid + 1e-13 * np.random.default_rng(0).normal(size=grid.shape)
    queries = np.array([[0.3, 0.6, 0.2], [0.71, 0.42, 0.55], [0.12, 0.88, 0.47]])
    weights = lt.sibson_coordinates(sites, queries).toarray()
    np.testing.assert_allclose(weights @ sites, queries, atol=NEAR_DEGENERATE, rtol=0)     # was 0.159
    np.testing.assert_allclose(weights, lt.sibson_coordinates(grid, queries).toarray(), atol=LIPSCHITZ * 1e-13, rtol=0)


@pytest.mark.parametrize("dim, counts", [(2, (3, 4, 6)), (3, (3, 4, 5))])
@pytest.mark.parametrize("noise", [1e-13, 1e-10, 1e-7])
def test_near_grids_give_the_coordinates_of_a_consistent_triangulation(dim, counts, noise):
    worst_linear, worst_change = 0.0, 0.0
    for count in counts:
        grid = _grid(dim, count)
        for seed in range(4):
            rng = np.random.default_rng(seed)
            sites = grid + noise * rng.normal(size=grid.shape)
            queries = rng.uniform(0.02, 0.98, (150, dim))
            for kind in ("sibson", "laplace"):
                weights, outside = lt.sibson_coordinates(sites, queries, coordinates=kind, return_outside=True)
                assert not outside.any()
                dense = weights.toarray()
                assert np.isfinite(dense).all() and dense.min() >= 0.0
                np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=1e-14, rtol=0)
                worst_linear = max(worst_linear, np.abs(dense @ sites - queries).max())
                exact = lt.sibson_coordinates(grid, queries, coordinates=kind).toarray()
                worst_change = max(worst_change, np.abs(dense - exact).max())
    assert worst_linear <= NEAR_DEGENERATE
    assert worst_change <= LIPSCHITZ * noise


@pytest.mark.parametrize("noise", [1e-13, 1e-10])
def test_near_grid_coordinates_match_explicit_clipping(noise):
    # The oracles clip Voronoi cells with half-spaces: no triangulation, so a
    # weight on a site that is not a natural neighbour shows as a mismatch.
    rng = np.random.default_rng(11)
    grid = _grid(2, 4)
    sites = grid + noise * rng.normal(size=grid.shape)
    nn = NaturalNeighbours(sites)
    for x in rng.uniform(0.05, 0.95, (6, 2)):
        stolen, _ = _stolen_2d(sites, x)
        np.testing.assert_allclose(nn.coordinates([x]).toarray()[0], stolen / stolen.sum(), atol=ORACLE, rtol=0)
    grid = _grid(3, 3)
    sites = grid + noise * rng.normal(size=grid.shape)
    nn = NaturalNeighbours(sites)
    for x in rng.uniform(0.05, 0.95, (3, 3)):
        stolen = _stolen_3d(sites, x)
        np.testing.assert_allclose(nn.coordinates([x]).toarray()[0], stolen / stolen.sum(), atol=ORACLE, rtol=0)


@pytest.mark.parametrize("dim", [2, 3])
def test_rotated_and_moved_grids_reproduce_linear_functions(dim):
    # a rotated grid is cospherical up to the rounding of the rotation
    for seed in range(3):
        rng = np.random.default_rng(seed)
        matrix = np.linalg.qr(rng.normal(size=(dim, dim)))[0]
        grid = _grid(dim, 4) @ matrix.T * 3.0 + 100.0
        queries = rng.uniform(0.02, 0.98, (300, dim)) @ matrix.T * 3.0 + 100.0
        weights, outside = lt.sibson_coordinates(grid, queries, return_outside=True)
        assert not outside.any()
        dense = weights.toarray()
        assert dense.min() >= 0.0
        np.testing.assert_allclose(dense @ grid, queries, atol=NEAR_DEGENERATE, rtol=0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("depth", [1e-6, 1e-9])
def test_linear_precision_holds_to_round_off_next_to_hull_facets(dim, depth):
    # The new cell of a query at ``depth`` inside a hull facet reaches ~1/depth
    # out; its faces are summed so that no long sides cancel (was 6e-10 in 3-D).
    rng = np.random.default_rng(1)
    sites = rng.uniform(0.0, 1.0, (60, dim))
    hull = ConvexHull(sites)
    queries = np.vstack([rng.dirichlet(np.ones(dim), 20) @ sites[simplex] - depth * plane[:dim]
                         for plane, simplex in zip(hull.equations, hull.simplices)])
    weights, outside = lt.sibson_coordinates(sites, queries, return_outside=True)
    assert not outside.any()
    dense = weights.toarray()
    np.testing.assert_allclose(dense @ sites, queries, atol=1e-13, rtol=0)
    np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=1e-14, rtol=0)


def test_orientations_agree_with_the_determinants_and_hyperplanes_pass_through_the_sites():
    grid = _grid(3, 4)
    sites = grid + 1e-12 * np.random.default_rng(3).normal(size=grid.shape)
    nn = NaturalNeighbours(sites)
    corners = sites[nn.simplices]
    edges = corners[:, 1:] - corners[:, :1]
    det = np.linalg.det(edges)
    full = np.abs(det) > 1e-3 * np.linalg.norm(edges, axis=2).max(axis=1) ** 3
    assert full.sum() > 100
    np.testing.assert_array_equal(nn.orientation[full], np.sign(det[full]))
    sphere = nn.kinds == 0
    for k in range(4):   # every vertex of a simplex with a sphere is on it (merged ones: nearly)
        offset = corners[sphere, k] - nn.centres[sphere]
        np.testing.assert_allclose(np.sum(offset ** 2, axis=1), nn.radii2[sphere], atol=1e-10, rtol=0)
