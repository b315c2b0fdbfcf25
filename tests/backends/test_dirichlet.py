"""The ``dirichlet`` back-end: Dirichlet FFD over scattered control points."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import lattices as lt
from lattices.errors import DegenerateError, InputError

PRECISION = 1e-10


def _controls(dim=3, n=120, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, (n, dim)), rng.uniform(0.25, 0.75, (400, dim))


def _affine(dim, seed=1):
    rng = np.random.default_rng(seed)
    return np.eye(dim) + 0.3 * rng.normal(size=(dim, dim)), rng.normal(size=dim)


def _circumballs(sites):
    """Delaunay simplices of ``sites`` with their circumcentres and squared radii (written apart)."""
    tri = Delaunay(sites)
    corners = sites[tri.simplices]
    edges = corners[:, 1:] - corners[:, :1]
    good = np.abs(np.linalg.det(edges)) > 1e-12
    centres = corners[good, 0] + np.linalg.solve(edges[good], 0.5 * np.sum(edges[good] ** 2, axis=2)[..., None])[..., 0]
    return tri.simplices[good], centres, np.sum((centres - corners[good, 0]) ** 2, axis=1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("degree", [1, 2, 3])
def test_affine_pose_reproduces_the_affine_map_inside_the_control_hull(dim, degree):
    controls, points = _controls(dim)
    matrix, shift = _affine(dim)
    dffd = lt.Dirichlet(controls, degree=degree, hull="none")
    binding = dffd.bind(points)
    assert binding.inside.all()
    np.testing.assert_allclose(dffd.deform(binding, dffd.rest), points, atol=PRECISION)
    np.testing.assert_allclose(dffd.deform(binding, dffd.rest @ matrix.T + shift), points @ matrix.T + shift,
                               atol=PRECISION)


@pytest.mark.parametrize("degree", [1, 3])
def test_with_the_fixed_box_an_affine_pose_holds_where_no_box_site_reaches(degree):
    controls, _ = _controls(3, n=200)
    points = np.random.default_rng(7).uniform(0.0, 1.0, (1000, 3))
    matrix, shift = _affine(3)
    dffd = lt.Dirichlet(controls, degree=degree)
    binding = dffd.bind(points)
    coords = dffd.natural_coordinates(points)
    touches_box = np.asarray(coords[:, dffd.n_controls:].sum(axis=1)).ravel() > 0
    if degree > 1:   # the frames of the natural neighbours look one Delaunay ring further
        edges = Delaunay(dffd.sites).vertex_neighbor_vertices
        near_box = np.array([np.any(edges[1][edges[0][i]:edges[0][i + 1]] >= dffd.n_controls)
                             for i in range(dffd.n_controls)])
        touches_box |= np.asarray(coords[:, :dffd.n_controls][:, near_box].sum(axis=1)).ravel() > 0
    assert (~touches_box).sum() > 50
    moved = dffd.deform(binding, dffd.rest @ matrix.T + shift)
    np.testing.assert_allclose(moved[~touches_box], points[~touches_box] @ matrix.T + shift, atol=PRECISION)
    assert np.abs(moved[touches_box] - (points[touches_box] @ matrix.T + shift)).max() > 1e-3


def test_a_moved_control_point_moves_only_its_natural_neighbour_region():
    controls, _ = _controls(3, n=60, seed=4)
    dffd = lt.Dirichlet(controls)
    rng = np.random.default_rng(5)
    points = rng.uniform(-0.2, 1.2, (4000, 3))
    simplices, centres, radii2 = _circumballs(dffd.sites)
    moved_index = 17
    balls = np.any(simplices == moved_index, axis=1)
    depth = radii2[balls][None, :] - np.sum((points[:, None, :] - centres[balls][None]) ** 2, axis=2)
    pose = dffd.rest.copy()
    pose[moved_index] += [0.05, -0.03, 0.02]
    shift = np.linalg.norm(dffd(points, pose) - points, axis=1)
    region = depth.max(axis=1)
    assert np.all(shift[region < -1e-9] == 0.0)          # outside every circumball at the point: still
    assert np.all(shift[region > 1e-6] > 0.0)            # inside one: moved
    assert (region > 1e-6).sum() > 100 and (region < -1e-9).sum() > 100


def test_degree_three_is_c1_at_a_control_point_and_degree_one_is_not():
    controls, _ = _controls(3, n=60, seed=1)
    rng = np.random.default_rng(2)
    pose = controls + rng.normal(0.0, 0.05, controls.shape)
    centre = controls[np.argmin(np.linalg.norm(controls - 0.5, axis=1))]

    def kink(degree, h):
        dffd = lt.Dirichlet(controls, degree=degree, hull="none")
        worst = 0.0
        for axis in np.eye(3):
            f = dffd(centre + np.array([2 * h, h, -h, -2 * h])[:, None] * axis, pose)
            worst = max(worst, np.abs((f[0] - f[1]) / h - (f[2] - f[3]) / h).max())
        return worst

    assert kink(1, 1e-4) > 0.05 and kink(1, 1e-5) > 0.05           # the gradient jumps
    assert kink(3, 1e-5) < 0.2 * kink(3, 1e-4) and kink(3, 1e-5) < 0.01  # the one-sided gradients meet


def test_hidden_box_sites_never_move_and_points_beyond_stay():
    controls, points = _controls(3)
    dffd = lt.Dirichlet(controls, margin=0.5)
    assert dffd.rest.shape == controls.shape and len(dffd.hidden_sites) == 8 + 6
    low, high = dffd.hidden_sites.min(axis=0), dffd.hidden_sites.max(axis=0)
    np.testing.assert_allclose(low, -0.5 * np.ptp(controls, axis=0).max() + controls.min(axis=0))
    far = np.vstack([points, high + 0.1, [low[0] - 1.0, 0.5, 0.5]])
    binding = dffd.bind(far)
    assert binding.inside[:-2].all() and not binding.inside[-2:].any()
    pose = dffd.rest + 0.1
    np.testing.assert_array_equal(dffd.deform(binding, pose)[-2:], far[-2:])
    between = np.array([[1.2, 0.5, 0.5]])                 # outside the controls, inside the box: partly moved
    shift = dffd(between, pose) - between
    assert 0.0 < shift[0, 0] < 0.1


def test_around_encloses_the_points_with_about_the_asked_controls():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(2000, 3)) * [1.0, 0.5, 0.2]
    dffd = lt.Dirichlet.around(points, controls=50, degree=3)
    assert dffd.n_controls == 50 and dffd.degree == 3
    binding = dffd.bind(points)
    assert binding.inside.all()
    inside_controls = lt.Dirichlet(dffd.rest, hull="none").bind(points)
    assert inside_controls.inside.all()                    # every point inside the control points' hull
    flat = lt.Dirichlet.around(np.c_[rng.uniform(size=(100, 2)), np.zeros(100)], controls=20)
    assert flat.n_controls == 20


@pytest.mark.parametrize("dim, degree", [(3, 1), (3, 3), (2, 3)])
def test_a_repose_adds_each_points_weights_in_order_whatever_the_threads(dim, degree):
    # Oracle: the point plus its weights times the displacements, one at a time in CSR order.
    import numba

    controls, points = _controls(dim)
    dffd = lt.Dirichlet(controls, degree=degree)
    binding = dffd.bind(points)
    pose = dffd.rest + np.random.default_rng(5).normal(0.0, 0.02, dffd.rest.shape)
    delta = pose - dffd.rest
    w = binding.weights
    expected = binding.points.copy()
    for i in range(len(points)):
        for k in range(w.indptr[i], w.indptr[i + 1]):
            expected[i] += w.data[k] * delta[w.indices[k]]
    assert np.array_equal(dffd.deform(binding, pose), expected)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        assert np.array_equal(dffd.deform(binding, pose), expected)
    finally:
        numba.set_num_threads(threads)


def test_laplace_coordinates_and_2d():
    controls, points = _controls(2)
    matrix, shift = _affine(2)
    for coordinates in ("sibson", "laplace"):
        dffd = lt.Dirichlet(controls, coordinates=coordinates, hull="none")
        np.testing.assert_allclose(dffd(points, dffd.rest @ matrix.T + shift), points @ matrix.T + shift,
                                   atol=PRECISION)
    assert lt.create("dirichlet", control_points=controls).dim == 2


@pytest.mark.parametrize("degree", [1, 3])
def test_near_grid_control_points_reproduce_affine_poses(degree):
    # issue 26: a 3x3x3 grid with 1e-13 noise missed 2x by 0.159 of the extent
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    controls = grid + 1e-13 * np.random.default_rng(0).normal(size=grid.shape)
    points = np.vstack([[[0.3, 0.6, 0.2], [0.71, 0.42, 0.55], [0.12, 0.88, 0.47]],
                        np.random.default_rng(1).uniform(0.02, 0.98, (300, 3))])
    dffd = lt.Dirichlet(controls, degree=degree, hull="none")
    binding = dffd.bind(points)
    assert binding.inside.all()
    np.testing.assert_allclose(dffd.deform(binding, 2.0 * dffd.rest), 2.0 * points, atol=1e-12, rtol=0)
    matrix, shift = _affine(3)
    np.testing.assert_allclose(dffd.deform(binding, dffd.rest @ matrix.T + shift), points @ matrix.T + shift,
                               atol=1e-11, rtol=0)


@pytest.mark.parametrize("bad, error, words", [
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1]], float), InputError, "duplicate"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.3, 0.3, 0]], float), DegenerateError, "coplanar"),
    (np.array([[0, 0], [1, 2], [2, 4]], float), DegenerateError, "collinear"),
    (np.array([[0, 0], [1, 0]], float), InputError, "at least 3"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0], [0, 0, 1]], float), InputError, "finite"),
])
def test_bad_control_points_are_refused_by_name(bad, error, words):
    with pytest.raises(error, match=words) as caught:
        lt.Dirichlet(bad)
    assert "`control_points`" in str(caught.value)


def test_bad_options_are_refused():
    controls, _ = _controls()
    with pytest.raises(InputError, match="degree"):
        lt.Dirichlet(controls, degree=4)
    with pytest.raises(ValueError, match="hull"):
        lt.Dirichlet(controls, hull="sphere")
    with pytest.raises(ValueError, match="margin"):
        lt.Dirichlet(controls, margin=0.0)
    with pytest.raises(ValueError, match="coordinates"):
        lt.Dirichlet(controls, coordinates="nearest")
    with pytest.raises(TypeError, match="kind"):           # renamed `coordinates`, no alias
        lt.Dirichlet(controls, kind="laplace")


def test_parameters_are_declared_once_and_the_lattice_is_immutable():
    controls, points = _controls()
    dffd = lt.Dirichlet(controls, degree=2, coordinates="laplace", margin=0.25)
    assert repr(dffd) == "Dirichlet(control_points=<(120, 3) float64 array>, degree=2, margin=0.25, coordinates='laplace')"
    fingerprint = dffd.fingerprint
    for name, value in (("coordinates", "sibson"), ("degree", 1), ("sites", None)):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(dffd, name, value)
    assert dffd.fingerprint == fingerprint
    again = lt.Dirichlet.from_params(dffd.to_params())
    assert again == dffd and again.fingerprint == fingerprint
    pose = dffd.rest + np.random.default_rng(3).normal(0.0, 0.05, dffd.rest.shape)
    np.testing.assert_array_equal(again.deform(dffd.bind(points), pose), dffd.deform(dffd.bind(points), pose))
    assert lt.Dirichlet(controls).fingerprint != lt.Dirichlet(controls, coordinates="laplace").fingerprint


def test_around_takes_a_mesh_a_pyvista_surface_and_a_trimesh_like_their_vertices():
    mesh = lt.data.load("bunny_coarse")
    expected = lt.Dirichlet.around(mesh.vertices, controls=40, degree=3)
    assert lt.Dirichlet.around(mesh, controls=40, degree=3) == expected
    assert lt.Dirichlet.around(mesh.to_pyvista(), controls=40, degree=3) == expected
    trimesh = pytest.importorskip("trimesh")
    assert lt.Dirichlet.around(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), controls=40,
                               degree=3) == expected
    assert len(lt.Dirichlet.around(mesh.vertices).rest) == lt.glossary.DEFAULT_CONTROLS


@pytest.mark.parametrize("name", ["Dirichlet-laplace", "dirichlet"])
def test_a_version_1_rig_with_kind_loads_as_coordinates(name):
    from pathlib import Path

    from lattices import rig

    folder = Path(__file__).parents[1] / "data" / "rigs_v1"
    deformers, poses = rig.load(folder / f"{name}.json")
    assert deformers[0].coordinates == ("laplace" if name == "Dirichlet-laplace" else "sibson")
    np.testing.assert_array_equal(rig.apply(deformers, poses, np.load(folder / "points.npy")),
                                  np.load(folder / f"{name}.npy"))
