"""Tests of the ``extended`` back-end (Coquillart's extended FFD)."""

import numpy as np
import pytest
from scipy.interpolate import BSpline

import lattices
from lattices import Extended, Parallelepiped
from lattices import viz
from lattices.errors import DegenerateError
from lattices.geometry.bases import bernstein, bezier_extraction, cardinal_knots, clamped_knots

#: Named tolerances.
EXACT = 1e-12
ROUND_TRIP = 1e-9
SEAM_STEP = 1e-7


def bent(shape=(4, 4, 4), amount=0.25):
    box = Parallelepiped([0, 0, 0], np.diag([2.0, 1.0, 1.0]), shape=shape)
    edited = box.rest.copy()
    edited[:, 2] += amount * np.sin(np.pi * edited[:, 0] / 2.0)
    edited[:, 1] += 0.1 * edited[:, 0] ** 2
    return box, Extended.from_edited(box, edited)


def affine_pose(rest, seed=0):
    rng = np.random.default_rng(seed)
    matrix = np.eye(3) + 0.2 * rng.normal(size=(3, 3))
    shift = rng.normal(size=3)
    return rest @ matrix.T + shift, (lambda x: x @ matrix.T + shift)


@pytest.fixture(scope="module")
def cylinder():
    return Extended.cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], radius=1.0, height=2.0, sectors=4, layers=2)


def cylinder_points(n, seed=0, max_radius=0.95):
    rng = np.random.default_rng(seed)
    radius = np.sqrt(rng.uniform(0, max_radius ** 2, n))
    angle = rng.uniform(0, 2 * np.pi, n)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0, 2, n)], axis=1)


# -- registry and contract -------------------------------------------------------------

def test_registered_and_exported():
    assert lattices.available_backends()["extended"] is Extended
    assert "Extended" in lattices.__all__
    lat = lattices.create("extended", control_points=Parallelepiped([0, 0, 0], np.eye(3), 4).rest,
                          cells=np.arange(64).reshape(1, 4, 4, 4))
    assert lat.n_controls == 64


def test_around_contract():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (2000, 3)) * [1.0, 0.6, 0.8]
    lat = Extended.around(points, controls=64)
    assert lat.n_controls == 64
    b = lat.bind(points)
    assert b.inside.all()
    np.testing.assert_array_equal(lat.deform(b, lat.rest), points)
    pose = lat.rest + rng.normal(0, 0.05, lat.rest.shape)
    moved = lat.deform(b, pose)
    assert np.isfinite(moved).all() and np.abs(moved - points).max() > 1e-3
    np.testing.assert_array_equal(moved, lat.deform(b, pose))
    bigger = Extended.around(points, controls=1000)
    assert 300 <= bigger.n_controls <= 3000 and len(bigger.volumes) > 1


# -- an unedited lattice is the parallelepiped back-end -----------------------------------

@pytest.mark.parametrize("shape, axes", [
    ((4, 4, 4), np.eye(3)),
    ((3, 4, 5), np.array([[2.0, 0.3, 0.0], [0.4, 1.0, 0.2], [0.0, -0.5, 1.5]])),
])
def test_unedited_equals_parallelepiped(shape, axes):
    box = Parallelepiped([0.5, -1.0, 0.2], axes, shape=shape)
    lat = Extended.from_edited(box, box.rest)
    rng = np.random.default_rng(1)
    corner, edges = np.array([0.5, -1.0, 0.2]), axes
    points = corner + rng.uniform(-0.2, 1.2, (3000, 3)) @ edges
    pose = box.rest + rng.normal(0, 0.1, box.rest.shape)
    for method in ("newton", "projection", "subdivision"):
        b = lat.bind(points, method=method)
        reference = box.bind(points)
        np.testing.assert_array_equal(b.inside, reference.inside)
        np.testing.assert_allclose(lat.deform(b, pose), box.deform(reference, pose), atol=EXACT, rtol=0)


# -- an edited (curved) lattice ----------------------------------------------------------------

@pytest.mark.parametrize("method", ["newton", "subdivision"])
def test_edited_round_trip_identity_and_affine_precision(method):
    _, lat = bent()
    volume = lat.volumes[0]
    rng = np.random.default_rng(2)
    params = rng.uniform(0, 1, (3000, 3))
    points = np.vstack([volume.evaluate(params), [[10.0, 0.0, 0.0]]])
    b = lat.bind(points, method=method)
    assert b.inside[:-1].all() and not b.inside[-1]
    np.testing.assert_allclose(b.params[:-1], params, atol=ROUND_TRIP)
    assert np.all(b.cell[:-1] == 0) and b.cell[-1] == -1
    np.testing.assert_array_equal(lat.deform(b, lat.rest), points)
    pose, affine = affine_pose(lat.rest)
    moved = lat.deform(b, pose)
    np.testing.assert_allclose(moved[:-1], affine(points[:-1]), atol=1e-9)
    np.testing.assert_array_equal(moved[-1], points[-1])


def test_strongly_bent_cell_binds_by_newton_with_fallback():
    g = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3, indexing="ij"), axis=-1)
    theta = (g[..., 0] - 0.5) * 3.5                      # a 200 degree arc
    radius = 1.0 + 0.6 * g[..., 2]
    net = np.stack([radius * np.sin(theta), g[..., 1], radius * np.cos(theta)], axis=-1)
    lat = Extended.from_cells(net.reshape(-1, 3), np.arange(64).reshape(1, 4, 4, 4))
    params = np.random.default_rng(13).uniform(0, 1, (4000, 3))
    points = lat.volumes[0].evaluate(params)
    for method in ("newton", "subdivision"):
        b = lat.bind(points, method=method)
        assert b.inside.all(), method
        np.testing.assert_allclose(b.params, params, atol=ROUND_TRIP)


def test_binding_report_and_weights():
    _, lat = bent()
    points = np.vstack([lat.volumes[0].evaluate(np.random.default_rng(3).uniform(0, 1, (200, 3))),
                        [[5.0, 5.0, 5.0]]])
    before = points.copy()
    b = lat.bind(points)
    np.testing.assert_array_equal(points, before)
    for name in ("cell", "params", "converged", "residual", "iterations"):
        assert getattr(b, name).shape[0] == points.shape[0]
        assert not getattr(b, name).flags.writeable
    assert b.meta["method"] == "newton"
    w = b.weights
    assert w.shape == (points.shape[0], lat.n_controls)
    np.testing.assert_allclose(np.asarray(w.sum(axis=1)).ravel()[:-1], 1.0, atol=1e-12)   # partition of unity
    assert w[-1].nnz == 0
    assert not b.converged[-1] and b.residual[-1] > 0
    with pytest.raises(AttributeError):
        b.params = None


def test_binding_save_and_load(tmp_path):
    _, lat = bent()
    points = lat.volumes[0].evaluate(np.random.default_rng(4).uniform(0, 1, (100, 3)))
    b = lat.bind(points, method="subdivision")
    b.save(tmp_path / "b.npz")
    loaded = lattices.Binding.load(tmp_path / "b.npz")
    pose = lat.rest + np.random.default_rng(5).normal(0, 0.1, lat.rest.shape)
    np.testing.assert_array_equal(lat.deform(loaded, pose), lat.deform(b, pose))


def test_folded_edit_is_refused():
    box = Parallelepiped([0, 0, 0], np.eye(3), shape=4)
    edited = box.rest.reshape(4, 4, 4, 3).copy()
    edited[1, ..., 0], edited[2, ..., 0] = 1.5, -0.5
    with pytest.raises(DegenerateError, match="fold"):
        Extended.from_edited(box, edited.reshape(-1, 3))


def test_small_fold_between_sample_points_is_refused():
    # One interior control point pushed off-axis: det J dips below 0 only between the
    # points of a 7 x 7 x 7 grid (see tests/test_inversion.py::small_fold_net).
    box = Parallelepiped([0, 0, 0], np.eye(3), shape=4)
    edited = box.rest.reshape(4, 4, 4, 3).copy()
    edited[1, 2, 2] += 5.5 * np.array([0.42, -0.85, -0.32])
    before = edited.copy()
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 7)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    assert np.linalg.det(lattices.BezierVolume(edited).jacobian(grid)).min() > 0
    with pytest.raises(DegenerateError, match="cell 0 is degenerate.*fold"):
        Extended.from_edited(box, edited.reshape(-1, 3))
    np.testing.assert_array_equal(edited, before)
    edited[1, 2, 2] = box.rest.reshape(4, 4, 4, 3)[1, 2, 2] + 5.2 * np.array([0.42, -0.85, -0.32])
    assert len(Extended.from_edited(box, edited.reshape(-1, 3)).volumes) == 1     # near the fold, not folded


@pytest.mark.parametrize("build", [
    lambda: Extended.cylinder([0, 0, 0], [0, 0, 1], 1.0, 2.0, sectors=3),
    lambda: Extended.cylinder([1, 2, 3], [1, 1, 0], 0.5, 2.0, sectors=8, layers=3),
    lambda: Extended.prism(np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.8, 1.5, 0.0], [0.3, 1.8, 0.0],
                                     [-0.5, 0.8, 0.0]]), [0.0, 0.2, 1.5], layers=2),
    lambda: Extended.box([0, 0, 0], np.eye(3), cells=4),
], ids=["cylinder-3", "cylinder-8x3", "prism", "box-4x4x4"])
def test_valid_lattices_are_certified_without_subdivision(build):
    lat = build()
    for volume in lat.volumes:
        outcome = lattices.inversion.certify_jacobian_sign(
            volume.jacobian_determinant(), lattices.inversion.FOLD_TOLERANCE * volume.size ** 3)
        assert (outcome.sign, outcome.status, outcome.depth) == (1, "certified", 0)


def test_from_edited_refuses_what_it_cannot_represent():
    box = Parallelepiped([0, 0, 0], np.eye(3), shape=4)
    with pytest.raises(ValueError, match="`moved_control_points`"):
        Extended.from_edited(Parallelepiped([0, 0, 0], np.eye(3), shape=6, basis="bspline"), np.zeros((215, 3)))
    with pytest.raises(ValueError, match="`lattice`.*identity"):
        Extended.from_edited(Parallelepiped([0, 0, 0], np.eye(3), shape=6, basis="bspline", outside="fade"),
                             np.zeros((216, 3)))
    with pytest.raises(ValueError, match="`lattice`.*identity"):
        Extended.from_edited(Parallelepiped([0, 0, 0], np.eye(3), shape=4, outside="clamp"), box.rest)
    with pytest.raises(ValueError, match="`lattice`.*3-D"):
        Extended.from_edited(Parallelepiped([0, 0], np.eye(2), shape=4), np.zeros((16, 2)))
    with pytest.raises(ValueError, match="`lattice`"):
        Extended.from_edited("box", box.rest)
    with pytest.raises(ValueError, match="`moved_control_points`"):
        Extended.from_edited(box, box.rest[:-1])


# -- B-spline lattices through Bezier extraction ---------------------------------------------

SHEARED = np.array([[2.0, 0.3, 0.0], [0.4, 1.0, 0.2], [0.0, -0.5, 1.5]])


def knot_vector(box, axis):
    """The knot vector of ``box`` along ``axis`` in lattice parameters, written out from its definition.

    Clamped: open uniform on [0, 1]; uniform: cardinal, basis ``i`` centred on
    the grid node ``i / (n - 1)``.
    """
    n, degree = box.shape[axis], box.degree[axis]
    if box.knots == "clamped":
        return np.r_[np.zeros(degree), np.linspace(0.0, 1.0, n - degree + 1), np.ones(degree)]
    return (np.arange(n + degree + 1) - (degree + 1) / 2.0) / (n - 1.0)


def scipy_basis(box, axis, params):
    """``(n, n_a)`` B-spline basis of ``box`` along ``axis`` at lattice parameters, by scipy."""
    knots, degree = knot_vector(box, axis), box.degree[axis]
    n = knots.size - degree - 1
    return BSpline(knots, np.eye(n), degree, extrapolate=False)(params)


def scipy_map(box, net, params):
    """The B-spline volume ``sum N_i N_j N_k net_ijk`` at lattice parameters ``params`` (n, 3)."""
    n0, n1, n2 = (scipy_basis(box, a, params[:, a]) for a in range(3))
    return np.einsum("pi,pj,pk,ijkd->pd", n0, n1, n2, net.reshape(*box.shape, 3))


def breaks(box, axis):
    """Distinct knots of the region along ``axis``, in lattice parameters."""
    knots, degree = knot_vector(box, axis), box.degree[axis]
    n = knots.size - degree - 1
    return np.unique(knots[(knots >= knots[degree]) & (knots <= knots[n])])


def cell_and_local(box, params):
    """Knot cell (C order) and the cell's local Bezier parameters of lattice parameters."""
    spans, local = [], []
    for a in range(3):
        edges = breaks(box, a)
        span = np.clip(np.searchsorted(edges, params[:, a], side="right") - 1, 0, edges.size - 2)
        spans.append(span)
        local.append((params[:, a] - edges[span]) / (edges[span + 1] - edges[span]))
    counts = tuple(breaks(box, a).size - 1 for a in range(3))
    return np.ravel_multi_index(tuple(spans), counts), np.stack(local, axis=1), np.stack(spans, axis=1)


def lattice_params(box, cell, local):
    counts = tuple(breaks(box, a).size - 1 for a in range(3))
    spans = np.unravel_index(cell, counts)
    out = np.empty_like(local)
    for a in range(3):
        edges = breaks(box, a)
        out[:, a] = edges[spans[a]] + local[:, a] * (edges[spans[a] + 1] - edges[spans[a]])
    return out


def bent_bspline(degree=3, knots="clamped", shape=(6, 5, 5)):
    box = Parallelepiped([0, 0, 0], np.diag([2.0, 1.0, 1.0]), shape=shape, basis="bspline", degree=degree,
                         knots=knots)
    edited = box.rest.copy()
    edited[:, 2] += 0.25 * np.sin(np.pi * edited[:, 0] / 2.0)
    edited[:, 1] += 0.1 * edited[:, 0] ** 2
    return box, edited, Extended.from_edited(box, edited)


def region_params(box, n, seed):
    rng = np.random.default_rng(seed)
    region = box.region
    return region[:, 0] + rng.uniform(0, 1, (n, 3)) * (region[:, 1] - region[:, 0])


@pytest.mark.parametrize("knots", ["clamped", "uniform"])
@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_bezier_extraction_reproduces_scipy_bspline(degree, knots):
    n = degree + 4
    vector = clamped_knots(n, degree) if knots == "clamped" else cardinal_knots(n, degree)
    matrix, edges = bezier_extraction(vector, degree)
    spans = edges.size - 1
    assert spans == n - degree
    assert matrix.shape == (spans * degree + 1, n)
    np.testing.assert_allclose(matrix.sum(axis=1), 1.0, atol=EXACT)
    assert matrix.min() >= 0.0
    x = np.random.default_rng(degree).uniform(edges[0], edges[-1], 500)
    span = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, spans - 1)
    local = (x - edges[span]) / (edges[span + 1] - edges[span])
    rows = matrix[span[:, None] * degree + np.arange(degree + 1)]          # (m, p+1, n) Bezier nets
    values = np.einsum("mr,mrn->mn", bernstein(degree, local), rows)
    np.testing.assert_allclose(values, BSpline(vector, np.eye(n), degree)(x), atol=EXACT, rtol=0)
    with pytest.raises(ValueError, match="`knots`"):
        bezier_extraction(vector[:degree + 2], degree)


@pytest.mark.parametrize("degree, shape, knots", [
    (1, (3, 4, 5), "clamped"),
    (2, (4, 5, 3), "clamped"),
    (3, (5, 4, 6), "clamped"),
    ((1, 2, 3), (4, 5, 6), "clamped"),
    ((4, 5, 2), (5, 7, 4), "clamped"),
    (3, (6, 5, 5), "uniform"),
    (2, (5, 4, 6), "uniform"),
])
def test_unedited_bspline_equals_parallelepiped(degree, shape, knots):
    origin = np.array([0.5, -1.0, 0.2])
    box = Parallelepiped(origin, SHEARED, shape=shape, basis="bspline", degree=degree, knots=knots)
    rest = box.rest.copy()
    lat = Extended.from_edited(box, rest)
    np.testing.assert_array_equal(rest, box.rest)
    np.testing.assert_array_equal(lat.rest, box.rest)
    assert lat.degree == box.degree
    assert len(lat.volumes) == np.prod([n - p for n, p in zip(box.shape, box.degree)])
    rng = np.random.default_rng(1)
    points = origin + rng.uniform(-0.2, 1.2, (3000, 3)) @ SHEARED
    pose = box.rest + rng.normal(0, 0.1, box.rest.shape)
    reference = box.bind(points)
    assert 0 < reference.inside.sum() < len(points)
    for method in ("newton", "subdivision"):
        b = lat.bind(points, method=method)
        np.testing.assert_array_equal(b.inside, reference.inside)
        np.testing.assert_allclose(lat.deform(b, pose), box.deform(reference, pose), atol=EXACT, rtol=0)
    np.testing.assert_allclose(b.weights.toarray(), reference.weights.toarray(), atol=EXACT, rtol=0)


@pytest.mark.parametrize("degree, knots", [(3, "clamped"), (2, "clamped"), ((1, 2, 3), "clamped"), (3, "uniform")])
def test_edited_bspline_cells_are_the_bspline_volume(degree, knots):
    box, edited, lat = bent_bspline(degree, knots)
    params = region_params(box, 2000, seed=14)
    cell, local, _ = cell_and_local(box, params)
    bezier = np.empty((len(params), 3))
    for c in np.unique(cell):
        bezier[cell == c] = lat.volumes[c].evaluate(local[cell == c])
    np.testing.assert_allclose(bezier, scipy_map(box, edited, params), atol=EXACT, rtol=0)
    np.testing.assert_allclose(lat.bezier_points(), lat.extraction @ edited, atol=0, rtol=0)


@pytest.mark.parametrize("degree, knots", [(3, "clamped"), (2, "uniform")])
def test_edited_bspline_round_trip_identity_and_translation(degree, knots):
    box, edited, lat = bent_bspline(degree, knots)
    params = region_params(box, 3000, seed=15)
    points = np.vstack([scipy_map(box, edited, params), [[10.0, 0.0, 0.0]]])
    b = lat.bind(points)
    assert b.inside[:-1].all() and not b.inside[-1]
    recovered = lattice_params(box, b.cell[:-1], b.params[:-1])
    np.testing.assert_allclose(recovered, params, atol=ROUND_TRIP)
    np.testing.assert_array_equal(lat.deform(b, lat.rest), points)
    shift = np.array([0.3, -0.2, 0.5])
    moved = lat.deform(b, lat.rest + shift)
    np.testing.assert_allclose(moved[:-1], points[:-1] + shift, atol=EXACT)
    np.testing.assert_array_equal(moved[-1], points[-1])
    pose, affine = affine_pose(lat.rest, seed=3)
    np.testing.assert_allclose(lat.deform(b, pose)[:-1], affine(points[:-1]), atol=1e-9)


@pytest.mark.parametrize("degree, knots", [(3, "clamped"), (2, "clamped"), (3, "uniform")])
def test_edited_bspline_locality(degree, knots):
    box, edited, lat = bent_bspline(degree, knots, shape=(7, 6, 6))
    params = region_params(box, 4000, seed=16)
    points = scipy_map(box, edited, params)
    b = lat.bind(points)
    assert b.inside.all()
    _, _, spans = cell_and_local(box, params)
    control = (3, 2, 4)
    index = np.ravel_multi_index(control, box.shape)
    pose = lat.rest.copy()
    delta = np.array([0.05, 0.1, -0.2])
    pose[index] += delta
    moved = np.any(lat.deform(b, pose) != points, axis=1)
    # Control i influences the knot spans i - p .. i along each axis.
    support = np.all([(spans[:, a] >= control[a] - box.degree[a]) & (spans[:, a] <= control[a])
                      for a in range(3)], axis=0)
    assert 0 < support.sum() < len(points)
    np.testing.assert_array_equal(b.weights[:, [index]].toarray().ravel() > 0, support)
    assert not moved[~support].any() and moved[support].mean() > 0.99   # a weight below round-off moves nothing
    weight = np.prod([scipy_basis(box, a, params[:, a])[:, control[a]] for a in range(3)], axis=0)
    np.testing.assert_allclose(lat.deform(b, pose) - points, weight[:, None] * delta, atol=EXACT)


def test_bspline_extended_is_c1_by_construction():
    box, edited, _ = bent_bspline(3)
    lat = Extended.from_edited(box, edited, continuity="C1")
    assert lat.constraints.shape[0] > 0
    pose = lat.rest + np.random.default_rng(17).normal(0, 0.1, lat.rest.shape)
    assert lat.continuity_defect(pose) < 1e-12
    np.testing.assert_array_equal(lat.constrain(pose), pose)
    linear_box, linear_edited, linear = bent_bspline(1)
    pose = linear.rest + np.random.default_rng(18).normal(0, 0.1, linear.rest.shape)
    assert linear.continuity_defect(pose) > 1e-3
    fixed = linear.constrain(pose)
    assert linear.continuity_defect(fixed) < 1e-9


def test_extraction_and_edges_bad_input_names_argument():
    rest = Parallelepiped([0, 0, 0], np.eye(3), 4).rest
    cells = np.arange(64).reshape(1, 4, 4, 4)
    with pytest.raises(ValueError, match="`extraction`.*shape"):
        Extended(rest, cells, extraction=np.eye(64)[:, :10])
    with pytest.raises(ValueError, match="`extraction`.*sum to 1"):
        Extended(rest, cells, extraction=2.0 * np.eye(64))
    with pytest.raises(ValueError, match="`extraction`"):
        Extended(rest, cells, extraction="identity")
    with pytest.raises(ValueError, match="`control_edges`"):
        Extended(rest, cells, control_edges=np.zeros((3, 3), dtype=int))
    with pytest.raises(ValueError, match="`control_edges`"):
        Extended(rest, cells, control_edges=[[0, 64]])
    same = Extended(rest, cells, extraction=np.eye(64))
    points = same.volumes[0].evaluate(np.random.default_rng(19).uniform(0, 1, (50, 3)))
    plain = Extended(rest, cells)
    pose = rest + np.random.default_rng(20).normal(0, 0.1, rest.shape)
    np.testing.assert_allclose(same(points, pose), plain(points, pose), atol=EXACT)
    assert same.fingerprint != plain.fingerprint


# -- control net edges -------------------------------------------------------------------------

def test_control_edges_of_known_lattices(cylinder):
    block = Extended.box([0, 0, 0], np.eye(3), cells=(2, 1, 1))
    edges = block.control_edges
    assert edges.shape == (6 * 4 * 4 + 7 * 3 * 4 + 7 * 4 * 3, 2)            # a 7 x 4 x 4 grid
    assert not edges.flags.writeable
    lengths = np.linalg.norm(block.rest[edges[:, 0]] - block.rest[edges[:, 1]], axis=1)
    # Neighbours along one axis only: 96 steps of 1/6 along x, 168 of 1/3 along y and z.
    assert np.sum(np.isclose(lengths, 1 / 6)) == 96 and np.sum(np.isclose(lengths, 1 / 3)) == 168
    # Cylinder, 4 wedges, 1 layer: 144 radial, 144 angular (none on the axis), 111 axial.
    wedges = Extended.cylinder([0, 0, 0], [0, 0, 1], 1.0, 2.0, sectors=4, layers=1)
    edges = wedges.control_edges
    assert edges.shape == (399, 2)
    assert np.all(edges[:, 0] < edges[:, 1])
    assert len(np.unique(edges, axis=0)) == len(edges)
    box = Parallelepiped([0, 0, 0], np.eye(3), shape=(3, 4, 5))
    assert {tuple(sorted(e)) for e in Extended.from_edited(box, box.rest).control_edges.tolist()} == \
        {tuple(sorted(e)) for e in box.control_edges.tolist()}
    spline, _, lat = bent_bspline(3)
    np.testing.assert_array_equal(lat.control_edges, spline.control_edges)
    net = viz.lattice_lines(lat)
    assert net.n_lines == len(spline.control_edges) and net.n_points == lat.n_controls


# -- cylindrical lattice ---------------------------------------------------------------------------

def test_cylinder_identity_at_rest_and_coverage(cylinder):
    points = np.vstack([cylinder_points(3000), [[0, 0, 0], [0, 0, 2], [0, 0, 1.3], [3.0, 0, 1], [0, 0, 2.5]]])
    b = cylinder.bind(points)
    np.testing.assert_array_equal(cylinder.deform(b, cylinder.rest), points)
    assert b.inside[:-2].all() and not b.inside[-2:].any()
    assert cylinder.continuity_defect(cylinder.rest) < 1e-12


@pytest.mark.parametrize("method", ["newton", "subdivision"])
def test_cylinder_axis_binds(cylinder, method):
    z = np.linspace(0.0, 2.0, 41)
    on_axis = np.stack([0 * z, 0 * z, z], axis=1)
    b = cylinder.bind(on_axis, method=method)
    assert b.inside.all()
    assert np.isfinite(b.params).all()
    assert np.all(b.params[:, 0] <= 1e-9)          # s = 0: the collapsed face


def test_cylinder_surface_points_bind(cylinder):
    # Points on the lateral surface, the top and the bottom of the lattice itself.
    rng = np.random.default_rng(6)
    params = rng.uniform(0, 1, (600, 3))
    params[:200, 0] = 1.0
    params[200:400, 2] = rng.integers(0, 2, 200)
    params[400:, 1] = rng.integers(0, 2, 200)          # exactly on the angular seams
    points = np.vstack([volume.evaluate(params) for volume in cylinder.volumes])
    b = cylinder.bind(points)
    assert b.inside.all()


def _jump(lat, pose, points, direction):
    plus = lat(points + SEAM_STEP * direction, pose)
    minus = lat(points - SEAM_STEP * direction, pose)
    return np.abs(plus - minus).max()


def test_cylinder_c0_across_seams_and_axis(cylinder):
    rng = np.random.default_rng(7)
    pose = cylinder.rest + rng.normal(0, 0.1, cylinder.rest.shape)
    radius = rng.uniform(0.05, 0.9, 300)
    height = rng.uniform(0.01, 1.99, 300)
    jumps = []
    for angle in np.arange(4) * np.pi / 2:          # the angular seams, including the closing one
        radial = np.array([np.cos(angle), np.sin(angle), 0.0])
        tangent = np.array([-np.sin(angle), np.cos(angle), 0.0])
        seam = radius[:, None] * radial + height[:, None] * [0, 0, 1]
        jumps.append(_jump(cylinder, pose, seam, tangent))
    layer_face = np.column_stack([radius * np.cos(height), radius * np.sin(height), np.ones(300)])
    jumps.append(_jump(cylinder, pose, layer_face, np.array([0.0, 0.0, 1.0])))
    assert max(jumps) < 100 * SEAM_STEP
    # Around the axis: every direction leads to the same deformed point.
    axis = np.column_stack([np.zeros(300), np.zeros(300), height])
    around = [cylinder(axis + SEAM_STEP * np.array([np.cos(a), np.sin(a), 0.0]), pose)
              for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)]
    assert max(np.abs(v - around[0]).max() for v in around) < 100 * SEAM_STEP
    # An unconstrained random pose does break C1 (the measurement can fail).
    assert cylinder.continuity_defect(pose) > 1e-3


def test_cylinder_c1_constraints():
    lat = Extended.cylinder([1.0, 2.0, 3.0], [1.0, 1.0, 0.0], radius=0.5, height=1.0, sectors=3,
                            continuity="C1")
    assert lat.constraints.shape[0] > 0
    pose = lat.rest + np.random.default_rng(8).normal(0, 0.05, lat.rest.shape)
    with pytest.raises(ValueError, match="`pose`.*C1"):
        lat.deform(lat.bind([[1.0, 2.0, 3.2]]), pose)
    fixed = lat.constrain(pose)
    assert lat.continuity_defect(fixed) < 1e-9
    np.testing.assert_allclose(lat.constrain(fixed), fixed, atol=1e-9)
    assert np.isfinite(lat.deform(lat.bind([[1.0, 2.0, 3.2]]), fixed)).all()
    # The derivative across a seam no longer jumps under the constrained pose.
    seam_point = lat.volumes[0].evaluate([[0.5, 1.0, 0.5]])
    tangent = lat.volumes[0].jacobian([[0.5, 1.0, 0.5]])[0][:, 1]
    tangent /= np.linalg.norm(tangent)
    h = 1e-4
    samples = lat(seam_point + np.outer([-2 * h, -h, h, 2 * h], tangent), fixed)
    left, right = (samples[1] - samples[0]) / h, (samples[3] - samples[2]) / h
    assert np.abs(left - right).max() < 1e-2


# -- prismatic and composite lattices ----------------------------------------------------------------

def test_prism_and_affine_precision():
    base = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.8, 1.5, 0.0], [0.3, 1.8, 0.0], [-0.5, 0.8, 0.0]])
    lat = Extended.prism(base, [0.0, 0.2, 1.5], layers=2)
    assert len(lat.volumes) == 10
    rng = np.random.default_rng(9)
    points = np.vstack([v.evaluate(rng.uniform(0, 1, (150, 3))) for v in lat.volumes])
    b = lat.bind(points)
    assert b.inside.all()
    np.testing.assert_array_equal(lat.deform(b, lat.rest), points)
    pose, affine = affine_pose(lat.rest, seed=1)
    np.testing.assert_allclose(lat.deform(b, pose), affine(points), atol=1e-9)


def test_box_of_cells_binds_shared_faces_without_seam():
    lat = Extended.box([0.0, 0.0, 0.0], np.diag([2.0, 2.0, 1.0]), cells=(2, 2, 1))
    rng = np.random.default_rng(10)
    plane = np.column_stack([np.full(500, 1.0), rng.uniform(0, 2, 500), rng.uniform(0, 1, 500)])
    edge = np.column_stack([np.ones(50), np.ones(50), np.linspace(0, 1, 50)])
    outer = np.column_stack([rng.uniform(0, 2, 100), np.full(100, 2.0), rng.uniform(0, 1, 100)])
    points = np.vstack([plane, edge, outer])
    b = lat.bind(points)
    assert b.inside.all()
    pose = lat.rest + rng.normal(0, 0.1, lat.rest.shape)
    assert _jump(lat, pose, plane, np.array([1.0, 0.0, 0.0])) < 100 * SEAM_STEP
    affine, mapping = affine_pose(lat.rest, seed=2)
    np.testing.assert_allclose(lat.deform(b, affine), mapping(points), atol=1e-9)


def test_from_cells_bad_input_names_argument():
    rest = Parallelepiped([0, 0, 0], np.eye(3), 4).rest
    cells = np.arange(64).reshape(1, 4, 4, 4)
    with pytest.raises(ValueError, match="`cells`"):
        Extended.from_cells(rest, cells.reshape(4, 4, 4))
    with pytest.raises(ValueError, match="`cells`"):
        Extended.from_cells(rest, cells + 1)
    with pytest.raises(ValueError, match="`control_points`"):
        Extended.from_cells(rest[:, :2], cells)
    with pytest.raises(ValueError, match="`continuity`"):
        Extended.from_cells(rest, cells, continuity="G1")
    flat = rest.copy()
    flat[:, 2] = 0.0
    with pytest.raises(DegenerateError, match="cell 0"):
        Extended.from_cells(flat, cells)
    mirrored = rest * [-1.0, 1.0, 1.0] + [3.0, 0.0, 0.0]
    with pytest.raises(DegenerateError, match="mirrored"):
        Extended.from_cells(np.vstack([rest, mirrored]), np.concatenate([cells, cells + 64]))


@pytest.mark.parametrize("call, name", [
    (lambda: Extended.cylinder([0, 0, 0], [0, 0, 0], 1.0, 1.0), "axis"),
    (lambda: Extended.cylinder([0, 0, 0], [0, 0, 1], -1.0, 1.0), "radius"),
    (lambda: Extended.cylinder([0, 0, 0], [0, 0, 1], 1.0, 1.0, sectors=2), "sectors"),
    (lambda: Extended.cylinder([0, 0, np.nan], [0, 0, 1], 1.0, 1.0), "center"),
    (lambda: Extended.prism(np.zeros((2, 3)), [0, 0, 1]), "base"),
    (lambda: Extended.around(np.zeros((5, 2))), "points"),
])
def test_constructor_errors_name_argument(call, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        call()


def test_bind_and_deform_errors(cylinder):
    with pytest.raises(ValueError, match="`method`"):
        cylinder.bind([[0.0, 0.0, 1.0]], method="guess")
    with pytest.raises(ValueError, match="`points`"):
        cylinder.bind([[0.0, np.nan, 1.0]])
    b = cylinder.bind([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="`pose`"):
        cylinder.deform(b, cylinder.rest[:-1])
    rest = cylinder.rest.copy()
    cylinder.deform(b, cylinder.rest + 0.1)
    np.testing.assert_array_equal(rest, cylinder.rest)


# -- large batches -----------------------------------------------------------------------------------

def _large_cylinder_bind(cylinder, n, method):
    points = cylinder_points(n, seed=12)
    b = cylinder.bind(points, method=method)
    assert b.inside.all() and b.converged.all()
    chosen = np.stack([cylinder.volumes[c].evaluate(p[None])[0] for c, p in
                       zip(b.cell[:200], b.params[:200])])
    np.testing.assert_allclose(chosen, points[:200], atol=1e-9)
    np.testing.assert_array_equal(cylinder.deform(b, cylinder.rest), points)


@pytest.mark.parametrize("method", ["newton", "subdivision"])
def test_cylinder_bind_twenty_thousand(cylinder, method):
    _large_cylinder_bind(cylinder, 20_000, method)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["newton", "subdivision"])
def test_cylinder_bind_a_hundred_thousand(cylinder, method):
    _large_cylinder_bind(cylinder, 100_000, method)


# -- the declared model: immutability, the rig round trip, builders ------------------------------

def test_a_lattice_is_immutable_and_its_lazy_net_lives_in_the_cache():
    lat = Extended.box([0, 0, 0], np.eye(3), cells=2)
    edges = lat.control_edges
    assert lat.control_edges is edges
    with pytest.raises(AttributeError, match="immutable"):
        lat.tol = 1e-3
    with pytest.raises(AttributeError, match="immutable"):
        lat._extraction = None


@pytest.mark.parametrize("build", [
    lambda: Extended.around(np.random.default_rng(3).uniform(-1, 1, (200, 3)), controls=200),
    lambda: bent_bspline(2, "uniform", shape=(5, 4, 6))[2],
    lambda: Extended.cylinder([0, 0, 0], [0, 0, 1], radius=1.0, height=2.0, continuity="C1"),
], ids=["box", "bspline-extraction", "cylinder"])
def test_from_params_rebuilds_the_lattice_bit_for_bit(build):
    lat = build()
    again = type(lat).from_params(lat.to_params())
    assert again == lat and again.fingerprint == lat.fingerprint and repr(again) == repr(lat)
    document = lattices.rig.to_json([lat])
    loaded = lattices.rig.from_json(document)[0][0]
    assert loaded.fingerprint == lat.fingerprint                 # the extraction enters by its entries
    rng = np.random.default_rng(4)
    low, high = lat.rest.min(axis=0), lat.rest.max(axis=0)
    points = low + rng.uniform(0, 1, (300, 3)) * (high - low)
    pose = lat.constrain(lat.rest + rng.normal(0, 0.02, lat.rest.shape))
    binding = lat.bind(points)
    assert np.array_equal(loaded.deform(binding, pose), lat.deform(binding, pose))
    assert np.array_equal(again.bind(points).weights.toarray(), binding.weights.toarray())


def test_equal_extractions_built_apart_give_one_fingerprint():
    box = Parallelepiped([0, 0, 0], np.eye(3), shape=(5, 4, 4), basis="bspline", degree=2)
    first, second = Extended.from_edited(box, box.rest), Extended.from_edited(box, box.rest)
    assert first.extraction is not second.extraction
    assert first.fingerprint == second.fingerprint and first == second
    assert not first.extraction.data.flags.writeable


def test_around_takes_a_mesh_and_its_degree_explicitly():
    points = np.random.default_rng(5).uniform(-1, 1, (300, 3)) * [1.0, 0.7, 0.4]
    faces = np.arange(300).reshape(-1, 3)
    expected = Extended.around(points)
    assert expected.n_controls == lattices.glossary.DEFAULT_CONTROLS            # one tricubic cell
    assert Extended.around(lattices.Mesh(points, faces)) == expected
    pyvista = pytest.importorskip("pyvista")
    dataset = pyvista.PolyData(points, np.hstack([np.full((100, 1), 3), faces]).ravel())
    assert Extended.around(dataset) == expected
    quadratic = Extended.around(points, degree=2, controls=100)
    assert quadratic.degree == (2, 2, 2) and quadratic.bind(points).inside.all()
    assert Extended.around(points, degree=1).grid_shape == (4, 4, 4)           # three linear cells per axis
    with pytest.raises(TypeError, match="degree"):
        Extended(expected.rest, expected.cells, degree=3)


def test_bezier_cells_are_the_cells_nets():
    lat = Extended.cylinder([0, 0, 0], [0, 0, 1], radius=1.0, height=1.0)
    pose = lat.rest + np.random.default_rng(6).normal(0, 0.02, lat.rest.shape)
    nets = lat.bezier_cells(pose)
    assert nets.shape == (len(lat.volumes), 4, 4, 4, 3)
    assert np.array_equal(nets, lat.bezier_points(pose)[lat.cells])
    assert np.array_equal(lat.bezier_cells()[0], lat.volumes[0].control_points)
