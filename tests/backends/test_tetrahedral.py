"""The tetrahedral back-end: affine precision, C0 across faces, weights, folds, builders, bad cages."""

import os
from itertools import permutations

import numpy as np
import pytest

import lattices as lt
from lattices.backends.tetrahedral import _jacobians_stay_positive
from lattices.errors import DegenerateError, InputError
from lattices.geometry.tetmesh import OUTWARD_FACES, signed_volumes, simplex_indices, tet_edges

DEGREES = (1, 2, 3)
EXACT = 1e-12


def _kuhn_mesh(n=3, jitter=0.08, seed=0):
    """A cube of n^3 cells, each split into the 6 Kuhn tets, inner vertices jittered."""
    axis = np.linspace(0.0, 1.0, n + 1)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    inner = ((grid > 0) & (grid < 1)).all(axis=1)
    grid[inner] += np.random.default_rng(seed).uniform(-jitter, jitter, (inner.sum(), 3)) / n
    number = lambda i, j, k: (i * (n + 1) + j) * (n + 1) + k  # noqa: E731
    tets = []
    for i, j, k in np.ndindex(n, n, n):
        for order in permutations(range(3)):
            corner = np.array([i, j, k])
            path = [number(*corner)]
            for axis_ in order:
                corner = corner + np.eye(3, dtype=int)[axis_]
                path.append(number(*corner))
            tets.append(path)
    tets = np.array(tets)
    flip = signed_volumes(grid, tets) < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return grid, tets


@pytest.fixture(scope="module")
def mesh():
    return _kuhn_mesh()


@pytest.fixture(scope="module")
def lattices_by_degree(mesh):
    return {d: lt.Tetrahedral(*mesh, degree=d) for d in DEGREES}


def _inner_points(n=400, seed=1):
    return np.random.default_rng(seed).uniform(0.02, 0.98, (n, 3))


@pytest.mark.parametrize("degree", DEGREES)
def test_an_affine_pose_reproduces_the_affine_map(lattices_by_degree, degree):
    lattice = lattices_by_degree[degree]
    rng = np.random.default_rng(2)
    matrix, shift = np.eye(3) + rng.normal(0, 0.3, (3, 3)), rng.normal(0, 1, 3)
    points = _inner_points()
    moved = lattice(points, lattice.rest @ matrix.T + shift)
    np.testing.assert_allclose(moved, points @ matrix.T + shift, atol=EXACT)


@pytest.mark.parametrize("degree", DEGREES)
def test_identity_at_rest_and_outside_points_stay(lattices_by_degree, degree):
    lattice = lattices_by_degree[degree]
    points = np.vstack([_inner_points(), [[2.0, 0.5, 0.5], [-0.1, 0.5, 0.5]]])
    binding = lattice.bind(points)
    assert binding.inside[:-2].all() and not binding.inside[-2:].any()
    assert binding.meta["outside"] == 2
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest), points, atol=EXACT)
    pose = lattice.rest + np.random.default_rng(3).normal(0, 0.05, lattice.rest.shape)
    np.testing.assert_array_equal(lattice.deform(binding, pose)[-2:], points[-2:])


@pytest.mark.parametrize("degree", DEGREES)
def test_c0_across_shared_faces(mesh, lattices_by_degree, degree):
    vertices, tets = mesh
    lattice = lattices_by_degree[degree]
    rng = np.random.default_rng(4)
    faces = np.sort(tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3), axis=1)
    unique, counts = np.unique(faces, axis=0, return_counts=True)
    shared = unique[counts == 2]
    assert len(shared) > 50
    weights = rng.dirichlet(np.ones(3), len(shared))
    on_face = np.einsum("fi,fij->fj", weights, vertices[shared])
    a, b, c = (vertices[shared[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    below, above = on_face - 0.5e-9 * normal, on_face + 0.5e-9 * normal
    first, second = lattice.bind(below), lattice.bind(above)
    assert first.inside.all() and second.inside.all()
    assert (first.cell != second.cell).mean() > 0.9          # the pairs straddle the faces
    pose = lattice.rest + rng.normal(0, 0.05, lattice.rest.shape)
    np.testing.assert_allclose(lattice.deform(first, pose), lattice.deform(second, pose), atol=1e-8)


@pytest.mark.parametrize("degree", DEGREES)
def test_weights_are_a_partition_of_unity_and_nonnegative_at_degree_one(lattices_by_degree, degree):
    lattice = lattices_by_degree[degree]
    points = np.vstack([_inner_points(), lattice.vertices, [[3.0, 3.0, 3.0]]])
    weights = lattice.bind(points).weights
    assert weights.shape == (len(points), lattice.n_controls)
    sums = np.asarray(weights.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums[:-1], 1.0, atol=1e-14)
    assert sums[-1] == 0.0
    assert weights.getnnz(axis=1)[:len(_inner_points())].max() <= len(simplex_indices(degree))
    if degree == 1:
        assert weights.data.min() >= 0.0
        # Vertices get themselves only.
        rows = weights[len(_inner_points()):-1].toarray()
        np.testing.assert_allclose(rows, np.eye(len(lattice.vertices)), atol=1e-12)


@pytest.mark.parametrize("degree", (2, 3))
def test_a_degree_elevated_linear_pose_gives_the_linear_deformation(mesh, lattices_by_degree, degree):
    """P_alpha = sum_a alpha_a / d P_a (the linear net) must reproduce degree 1 exactly."""
    linear, lattice = lattices_by_degree[1], lattices_by_degree[degree]
    rng = np.random.default_rng(5)
    corners = linear.rest + rng.normal(0, 0.05, linear.rest.shape)
    alpha = simplex_indices(degree)
    pose = np.zeros_like(lattice.rest)
    for t, tet in enumerate(mesh[1]):
        pose[lattice.cell_controls[t]] = alpha @ corners[tet] / degree
    points = _inner_points(seed=6)
    np.testing.assert_allclose(lattice(points, pose), linear(points, corners), atol=EXACT)
    np.testing.assert_array_equal(lattice.folds(pose), linear.folds(corners))


def test_control_points_are_shared_between_neighbours(mesh, lattices_by_degree):
    vertices, tets = mesh
    n_edges = len(tet_edges(tets))
    n_faces = len(np.unique(np.sort(tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3), axis=1),
                            axis=0))
    assert lattices_by_degree[1].n_controls == len(vertices)
    assert lattices_by_degree[2].n_controls == len(vertices) + n_edges
    assert lattices_by_degree[3].n_controls == len(vertices) + 2 * n_edges + n_faces
    for degree, lattice in lattices_by_degree.items():
        np.testing.assert_array_equal(lattice.rest[:len(vertices)], vertices)
        # Every rest control point is where the linear net puts it.
        alpha = simplex_indices(degree)
        for t in (0, 17, len(tets) - 1):
            np.testing.assert_allclose(lattice.rest[lattice.cell_controls[t]], alpha @ vertices[tets[t]] / degree,
                                       atol=EXACT)


def test_control_edges_draw_the_bezier_net(mesh, lattices_by_degree):
    vertices, tets = mesh
    np.testing.assert_array_equal(lattices_by_degree[1].control_edges, tet_edges(tets))
    mesh_lengths = np.linalg.norm(np.diff(vertices[tet_edges(tets)], axis=1)[:, 0], axis=1)
    for degree in (2, 3):
        lattice = lattices_by_degree[degree]
        edges = lattice.control_edges
        lengths = np.linalg.norm(np.diff(lattice.rest[edges], axis=1)[:, 0], axis=1)
        # At rest each net edge is a mesh edge (or a parallel copy of it) divided by the degree.
        assert np.isin(np.round(lengths * degree, 9), np.round(mesh_lengths, 9)).all()
        assert len(np.unique(edges)) == lattice.n_controls


def test_folds_at_degree_one_are_the_inverted_tets(mesh, lattices_by_degree):
    lattice = lattices_by_degree[1]
    vertices, tets = mesh
    assert lattice.folds(lattice.rest).size == 0
    pose = lattice.rest.copy()
    inner = int(np.flatnonzero(((vertices > 0.01) & (vertices < 0.99)).all(axis=1))[0])
    pose[inner] += [0.6, 0.0, 0.0]
    expected = [t for t, tet in enumerate(tets)
                if np.linalg.det(np.column_stack([pose[tet[i]] - pose[tet[0]] for i in (1, 2, 3)])) <= 0]
    assert expected
    np.testing.assert_array_equal(lattice.folds(pose), expected)


def _sampled_det_j(lattice, tet, pose, steps=14):
    """det J of one Bezier tet on a dense barycentric grid, by central differences of the deformation."""
    corners = lattice.vertices[lattice.cells[tet]]
    grid = [(i, j, k) for i in range(steps + 1) for j in range(steps + 1 - i) for k in range(steps + 1 - i - j)]
    lam = np.array([[1 - (i + j + k) / steps, i / steps, j / steps, k / steps] for i, j, k in grid])
    lam = 0.98 * lam + 0.005                                # stay strictly inside the tet
    x = lam @ corners
    h = 1e-6
    columns = [(lattice(x + h * e, pose) - lattice(x - h * e, pose)) / (2 * h) for e in np.eye(3)]
    return np.linalg.det(np.stack(columns, axis=2))


def test_folds_at_degree_two_see_a_fold_inside_a_tet():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    lattice = lt.Tetrahedral(vertices, [[0, 1, 2, 3]], degree=2)
    alpha = simplex_indices(2)
    edge_01 = int(lattice.cell_controls[0][np.flatnonzero((alpha == [1, 1, 0, 0]).all(axis=1))[0]])
    for push, folds in ((0.2, False), (1.2, True)):
        pose = lattice.rest.copy()
        pose[edge_01] += [push, 0.0, 0.0]     # corners fixed: every corner volume stays positive
        sampled = _sampled_det_j(lattice, 0, pose)
        assert (sampled.min() <= 0) == folds
        assert lattice.folds(pose).tolist() == ([0] if folds else [])


@pytest.mark.parametrize("degree", (2, 3))
def test_folds_agree_with_sampled_det_j_on_random_poses(lattices_by_degree, degree):
    lattice = lattices_by_degree[degree]
    rng = np.random.default_rng(7)
    for noise in (0.005, 0.03):
        pose = lattice.rest + rng.normal(0, noise, lattice.rest.shape)
        folded = set(lattice.folds(pose).tolist())
        quick = _jacobians_stay_positive(pose[lattice.cell_controls], degree, simplex_indices(degree))
        if noise < 0.01:
            assert quick.sum() > 0
        else:
            assert folded
        for tet in rng.choice(lattice.n_tets, 10, replace=False):
            low = _sampled_det_j(lattice, tet, pose).min()
            if low <= 0:
                assert tet in folded and not quick[tet]      # a sampled fold is always reported
            if quick[tet]:
                assert low > 0                               # what the quick test passes has det J > 0


def test_quality_reports_angles_and_radius_ratios():
    regular = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    report = lt.Tetrahedral(regular, [[1, 0, 2, 3]]).quality()
    assert report["min_dihedral"] == pytest.approx(np.degrees(np.arccos(1 / 3)))
    assert report["max_dihedral"] == pytest.approx(np.degrees(np.arccos(1 / 3)))
    assert report["min_radius_ratio"] == pytest.approx(1.0)
    corner = lt.Tetrahedral([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 1, 2, 3]]).quality()
    assert corner["max_dihedral"] == pytest.approx(90.0) and corner["min_radius_ratio"] < 1.0


def test_quality_points_to_the_options_that_remove_slivers():
    regular = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    good = lt.Tetrahedral(regular, [[1, 0, 2, 3]]).quality()
    assert good["slivers"] == 0 and good["advice"] == ""
    # A regular tet and a sliver on its face (0, 1, 2): a fourth vertex just off the face's centre.
    centre = regular[[1, 0, 2]].mean(axis=0)
    normal = np.cross(regular[0] - regular[1], regular[2] - regular[1])
    normal /= np.linalg.norm(normal)
    vertices = np.vstack([regular, centre + 0.02 * normal * np.sign(normal @ (centre - regular[3]))])
    tets = np.array([[1, 0, 2, 3], [0, 1, 2, 4]])
    tets[signed_volumes(vertices, tets) < 0] = tets[signed_volumes(vertices, tets) < 0][:, [1, 0, 2, 3]]
    poor = lt.Tetrahedral(vertices, tets).quality()
    assert poor["min_dihedral"] < 10.0
    assert poor["slivers"] == 1
    assert "1 of 2 tets" in poor["advice"]
    for option in ("mesher", "stop_energy", "iterations", "coarsen", "edge_length"):
        assert option in poor["advice"]


@pytest.mark.parametrize("degree", (1, 3))
def test_binding_round_trips_with_its_weights(lattices_by_degree, degree, tmp_path):
    lattice = lattices_by_degree[degree]
    binding = lattice.bind(_inner_points(50))
    binding.save(tmp_path / "b.npz")
    loaded = lt.Binding.load(tmp_path / "b.npz")
    pose = lattice.rest + np.random.default_rng(8).normal(0, 0.05, lattice.rest.shape)
    np.testing.assert_array_equal(lattice.deform(loaded, pose), lattice.deform(binding, pose))
    np.testing.assert_array_equal(loaded.weights.toarray(), binding.weights.toarray())


def test_both_spatial_indices_bind_the_same(mesh):
    points = np.vstack([_inner_points(), [[1.5, 0.2, 0.2]]])
    pose_noise = np.random.default_rng(9).normal(0, 0.05, (len(mesh[0]), 3))
    results = []
    for locate in ("grid", "aabb", "kdtree"):
        lattice = lt.Tetrahedral(*mesh, locate=locate)
        results.append(lattice(points, lattice.rest + pose_noise))
    for other in results[1:]:
        np.testing.assert_allclose(other, results[0], atol=EXACT)


def test_constructor_refuses_bad_meshes(mesh):
    vertices, tets = mesh
    with pytest.raises(DegenerateError, match="row 5 is negatively oriented"):
        bad = tets.copy()
        bad[5] = bad[5][[0, 2, 1, 3]]
        lt.Tetrahedral(vertices, bad)
    with pytest.raises(InputError, match="must index"):
        lt.Tetrahedral(vertices, np.vstack([tets, [[0, 1, 2, len(vertices)]]]))
    nan = vertices.copy()
    nan[4, 2] = np.nan
    with pytest.raises(InputError, match="finite"):
        lt.Tetrahedral(nan, tets)
    with pytest.raises(InputError, match="degree"):
        lt.Tetrahedral(vertices, tets, degree=4)
    with pytest.raises(lt.UnknownNameError, match="aabb"):
        lt.Tetrahedral(vertices, tets, locate="walk")


def _cube_surface():
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    faces = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    return corners, faces


@pytest.fixture
def no_tetwild(monkeypatch):
    """Fail if pytetwild is reached: bad cages must be refused before meshing."""
    import pytetwild

    def refuse(*args, **kwargs):
        raise AssertionError("pytetwild was called on a bad cage")

    monkeypatch.setattr(pytetwild, "tetrahedralize", refuse)


def test_bad_cages_are_refused_before_meshing(no_tetwild):
    corners, faces = _cube_surface()
    flat = corners.copy()
    flat[:, 2] = 0.0
    with pytest.raises(DegenerateError, match="flat"):
        lt.Tetrahedral.from_surface(flat, faces)
    with pytest.raises(DegenerateError, match="open"):
        lt.Tetrahedral.from_surface(corners, faces[1:])
    # A closed tet surface hinged on the cube's edge (0, 1): that edge is in four faces.
    extra = np.vstack([corners, [[-1.0, -0.5, 0.5], [-0.5, -1.0, 0.5]]])
    tet = np.array([0, 1, 8, 9]) if signed_volumes(extra, [[0, 1, 8, 9]])[0] > 0 else np.array([1, 0, 8, 9])
    hinged = np.vstack([faces, tet[OUTWARD_FACES]])
    with pytest.raises(InputError, match="non-manifold"):
        lt.Tetrahedral.from_surface(extra, hinged)
    with pytest.raises(InputError, match="must index"):
        lt.Tetrahedral.from_surface(corners, np.vstack([faces[:-1], [[0, 1, 8]]]))
    nan = corners.copy()
    nan[3, 1] = np.nan
    with pytest.raises(InputError, match="vertices.*finite"):
        lt.Tetrahedral.from_surface(nan, faces)
    flipped = faces.copy()
    flipped[0] = flipped[0][::-1]
    with pytest.raises(InputError, match="consistently oriented"):
        lt.Tetrahedral.from_surface(corners, flipped)
    with pytest.raises(InputError, match="unknown `mesher`"):
        lt.Tetrahedral.from_surface(corners, faces, mesher={"edge_len": 0.1})
    with pytest.raises(InputError, match=r"mesher\['epsilon'\]"):
        lt.Tetrahedral.from_surface(corners, faces, mesher={"epsilon": -1.0})
    with pytest.raises(TypeError, match="mesher="):                   # mesher settings are not constructor options
        lt.Tetrahedral.from_surface(corners, faces, epsilon=0.1)
    with pytest.raises(InputError, match="degree"):                   # refused before meshing
        lt.Tetrahedral.from_surface(corners, faces, degree=4)


def test_pyvista_round_trip_and_files(mesh, tmp_path):
    import meshio

    lattice = lt.Tetrahedral(*mesh)
    again = lt.Tetrahedral.from_pyvista(lattice.to_pyvista())
    np.testing.assert_array_equal(again.vertices, lattice.vertices)
    np.testing.assert_array_equal(again.cells, lattice.cells)
    lattice.to_pyvista().save(tmp_path / "cage.vtu")
    from_vtu = lt.Tetrahedral.from_pyvista(tmp_path / "cage.vtu")
    np.testing.assert_array_equal(from_vtu.cells, lattice.cells)
    # A gmsh file with inverted tets, boundary triangles and an unused vertex.
    vertices, tets = mesh
    points = np.vstack([vertices, [[9.0, 9.0, 9.0]]])
    meshio.write(tmp_path / "cage.msh", meshio.Mesh(points, [("triangle", tets[:4, :3]),
                                                             ("tetra", tets[:, [0, 2, 1, 3]])]),
                 file_format="gmsh22", binary=False)
    from_msh = lt.Tetrahedral.from_pyvista(tmp_path / "cage.msh")
    assert from_msh.n_tets == len(tets) and len(from_msh.vertices) == len(vertices)
    points_in = _inner_points(30)
    pose = lambda lat: lat.rest @ np.diag([1.1, 0.9, 1.0]) + 0.1  # noqa: E731
    np.testing.assert_allclose(from_msh(points_in, pose(from_msh)), lattice(points_in, pose(lattice)), atol=EXACT)


def test_from_pyvista_refuses_other_cells():
    import pyvista as pv

    with pytest.raises(InputError, match="no tetrahedra"):
        lt.Tetrahedral.from_pyvista(pv.Sphere())
    with pytest.raises(InputError, match="linear tetrahedra only"):
        lt.Tetrahedral.from_pyvista(pv.ImageData(dimensions=(3, 3, 3)).cast_to_unstructured_grid()
                                    .triangulate().merge(pv.ImageData(dimensions=(2, 2, 2)).cast_to_unstructured_grid()
                                                         .extract_cells([0])))
    with pytest.raises(InputError, match="pyvista"):
        lt.Tetrahedral.from_pyvista(np.zeros((4, 3)))


@pytest.mark.slow
def test_from_surface_fills_the_cube():
    corners, faces = _cube_surface()
    lattice = lt.Tetrahedral.from_surface(corners, faces, mesher={"edge_length": 0.3})
    volume = signed_volumes(lattice.vertices, lattice.cells).sum()
    assert volume == pytest.approx(1.0, rel=0.02)
    inside = lattice.bind(np.random.default_rng(10).uniform(0.05, 0.95, (200, 3))).inside
    assert inside.all()


def test_the_mesher_leaves_the_working_folder_as_it_found_it(tmp_path, monkeypatch):
    # fTetWild writes __tracked_surface.stl into the working folder; it must not reach the caller's.
    monkeypatch.chdir(tmp_path)
    corners, faces = _cube_surface()
    lattice = lt.Tetrahedral.from_surface(corners, faces, mesher={"edge_length": 0.5})
    assert lattice.n_tets > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    assert os.path.samefile(os.getcwd(), tmp_path)


def test_the_working_folder_is_restored_when_the_mesher_fails(tmp_path, monkeypatch):
    import pytetwild

    def fail(*args, **kwargs):
        open("__tracked_surface.stl", "w").close()  # what fTetWild leaves, then a failure
        raise RuntimeError("mesher failed")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(pytetwild, "tetrahedralize", fail)
    corners, faces = _cube_surface()
    with pytest.raises(RuntimeError, match="mesher failed"):
        lt.Tetrahedral.from_surface(corners, faces)
    assert os.path.samefile(os.getcwd(), tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("name", lt.data.names())
def test_every_vertex_of_each_bundled_model_is_inside_around(name):
    model = lt.data.load(name)
    lattice = lt.Tetrahedral.around(model, controls=200)
    assert lattice.bind(model.vertices).inside.all()
    assert lattice.n_tets <= 2000


@pytest.mark.slow
def test_around_the_hull_of_a_model_holds_every_vertex():
    model = lt.data.load("bunny_coarse")
    lattice = lt.Tetrahedral.around(model.vertices, controls=100, padding=0.0)
    assert lattice.bind(model.vertices).inside.all()


def test_parameters_are_declared_once_and_the_lattice_is_immutable(mesh):
    vertices, cells = mesh
    lattice = lt.Tetrahedral(vertices, cells.astype(np.int32), degree=2, locate="aabb")
    assert repr(lattice) == ("Tetrahedral(vertices=<(64, 3) float64 array>, cells=<(162, 4) int64 array>, degree=2, "
                             "locate='aabb')")
    assert lattice == lt.Tetrahedral(vertices.tolist(), cells, degree=2, locate="aabb")   # as checked
    fingerprint = lattice.fingerprint
    for name in ("cells", "degree", "vertices", "_rest"):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(lattice, name, None)
    assert lattice.fingerprint == fingerprint
    again = lt.Tetrahedral.from_params(lattice.to_params())
    assert again == lattice and again.fingerprint == fingerprint
    points = _inner_points(100)
    pose = lattice.rest + np.random.default_rng(4).normal(0.0, 0.02, lattice.rest.shape)
    np.testing.assert_array_equal(again.deform(lattice.bind(points), pose), lattice(points, pose))
    with pytest.raises(TypeError, match="cells|tets"):                # renamed `cells`, no alias
        lt.Tetrahedral(vertices, tets=cells)
    with pytest.raises(InputError, match="cells"):
        lt.Tetrahedral(vertices, cells[:, :3])


@pytest.mark.parametrize("name", ["Tetrahedral-2", "tetrahedral"])
def test_a_version_1_rig_with_tets_loads_as_cells(name):
    from pathlib import Path

    from lattices import rig

    folder = Path(__file__).parents[1] / "data" / "rigs_v1"
    deformers, poses = rig.load(folder / f"{name}.json")
    assert deformers[0].cells.shape[1] == 4
    np.testing.assert_array_equal(rig.apply(deformers, poses, np.load(folder / "points.npy")),
                                  np.load(folder / f"{name}.npy"))


class _Meshed(Exception):
    """Raised in place of meshing: what `around` would have offset."""


@pytest.fixture
def captured_cage(monkeypatch):
    """Record the cage `around` builds (offset surface or hull) and stop before pytetwild."""
    from lattices.backends import tetrahedral

    seen = {}

    def offset(points, surface, *args):
        seen.update(kind="surface", points=points, surface=surface)
        raise _Meshed

    def hull(points, *args):
        seen.update(kind="hull", points=points)
        raise _Meshed

    monkeypatch.setattr(tetrahedral, "_offset_cage", offset)
    monkeypatch.setattr(tetrahedral, "_hull_cage", hull)
    return seen


def test_around_offsets_the_surface_of_a_mesh_a_pyvista_surface_or_a_trimesh(captured_cage):
    model = lt.data.load("bunny_coarse")
    trimesh = pytest.importorskip("trimesh")
    for given in (model, model.to_pyvista(), trimesh.Trimesh(model.vertices, model.faces, process=False)):
        with pytest.raises(_Meshed):
            lt.Tetrahedral.around(given, controls=64)
        assert captured_cage["kind"] == "surface"
        np.testing.assert_array_equal(captured_cage["points"], model.vertices)
        np.testing.assert_array_equal(captured_cage["surface"].vertices, model.vertices)
        np.testing.assert_array_equal(np.asarray(captured_cage["surface"].faces), model.faces)
    for given in (model.vertices, model.vertices.tolist()):
        with pytest.raises(_Meshed):
            lt.Tetrahedral.around(given)
        assert captured_cage["kind"] == "hull"
        np.testing.assert_array_equal(captured_cage["points"], model.vertices)


def test_around_takes_mesher_settings_in_mesher_and_checks_options_before_meshing(captured_cage):
    points = np.random.default_rng(5).uniform(size=(50, 3))
    with pytest.raises(TypeError, match="mesher="):
        lt.Tetrahedral.around(points, epsilon=0.01)
    with pytest.raises(InputError, match="unknown `mesher`"):
        lt.Tetrahedral.around(points, mesher={"edge_len": 0.1})
    with pytest.raises(InputError, match="mesher"):
        lt.Tetrahedral.around(points, mesher=0.1)
    with pytest.raises(lt.UnknownNameError, match="locate"):
        lt.Tetrahedral.around(points, locate="walk")
    assert captured_cage == {}                                          # nothing reached the mesher
    with pytest.raises(_Meshed):
        lt.Tetrahedral.around(points, mesher={"epsilon": 0.02, "iterations": 5}, degree=2)
