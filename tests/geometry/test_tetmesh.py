"""Tet-mesh kernels: location against a brute-force oracle, volumes, quality, Bezier tets."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from lattices.errors import DegenerateError, InputError
from lattices.geometry.bases import bernstein
from lattices.geometry.tetmesh import (LOCATE_METHODS, barycentric, boundary_faces, check_tets, dihedral_angles,
                                       locate_points, radius_ratios, signed_volumes, simplex_bernstein,
                                       simplex_indices, simplex_to_tensor, tet_edges)

CORNER = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
REGULAR = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])


@pytest.fixture(scope="module")
def mesh():
    """A Delaunay mesh of random points, every tet positively oriented."""
    rng = np.random.default_rng(3)
    vertices = rng.uniform(-1, 1, (60, 3))
    tets = Delaunay(vertices).simplices.astype(np.int64)
    flip = signed_volumes(vertices, tets) < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return vertices, tets


def _oracle(vertices, tets, points, tol=1e-10):
    """Every (point, tet) pair by a linear solve: the set of tets containing each point."""
    owners = [set() for _ in points]
    for t, tet in enumerate(tets):
        a, b, c, d = vertices[tet]
        lam = np.linalg.solve(np.column_stack([b - a, c - a, d - a]), (points - a).T).T
        for i in np.flatnonzero(np.minimum(lam.min(axis=1), 1 - lam.sum(axis=1)) >= -tol):
            owners[i].add(t)
    return owners


@pytest.mark.parametrize("method", LOCATE_METHODS)
def test_locate_points_agrees_with_a_brute_force_oracle(mesh, method):
    vertices, tets = mesh
    rng = np.random.default_rng(4)
    points = np.vstack([rng.uniform(-1.1, 1.1, (300, 3)), vertices[:10], vertices[tets[:5, :3]].mean(axis=1)])
    index, lam = locate_points(vertices, tets, points, method=method)
    owners = _oracle(vertices, tets, points)
    for i, found in enumerate(owners):
        if found:
            assert index[i] in found
        else:
            assert index[i] == -1
    inside = index >= 0
    assert inside.sum() > 60 and (~inside).sum() > 50
    np.testing.assert_allclose(np.einsum("pi,pij->pj", lam[inside], vertices[tets[index[inside]]]),
                               points[inside], atol=1e-12)
    np.testing.assert_allclose(lam[inside].sum(axis=1), 1.0, atol=1e-14)
    assert (lam >= 0).all() and (lam[~inside] == 0).all()


@pytest.mark.parametrize("method", ["kdtree", "grid"])
def test_every_locator_gives_the_coordinates_of_the_aabb_tree_with_small_chunks(mesh, method):
    vertices, tets = mesh
    points = np.random.default_rng(5).uniform(-1, 1, (500, 3))
    first = locate_points(vertices, tets, points, method="aabb", chunk=37)
    second = locate_points(vertices, tets, points, method=method, chunk=64)
    np.testing.assert_array_equal(first[0] >= 0, second[0] >= 0)
    # Interior points (away from shared faces) have one owner.
    clear = (first[0] >= 0) & (first[1].min(axis=1) > 1e-6)
    np.testing.assert_array_equal(first[0][clear], second[0][clear])
    np.testing.assert_allclose(first[1][clear], second[1][clear], atol=1e-12)


def test_grid_locator_on_one_tet_and_far_points():
    index, lam = locate_points(CORNER, [[0, 1, 2, 3]], [[0.1, 0.2, 0.3], [5.0, 5.0, 5.0], [0.6, 0.6, 0.6]],
                               method="grid")
    assert index.tolist() == [0, -1, -1]
    np.testing.assert_allclose(lam[0], [0.4, 0.1, 0.2, 0.3], atol=1e-15)
    # A tet listed from another corner (a permuted frame), located at its corners and on a face.
    index, lam = locate_points(CORNER, [[1, 2, 3, 0]], np.vstack([CORNER, [[1 / 3, 1 / 3, 1 / 3]]]), method="grid")
    assert index.tolist() == [0] * 5
    np.testing.assert_allclose(lam[:4], np.eye(4)[[3, 0, 1, 2]], atol=1e-15)
    np.testing.assert_allclose(lam[4], [1 / 3, 1 / 3, 1 / 3, 0.0], atol=1e-15)


def test_locate_points_does_not_modify_its_inputs(mesh):
    vertices, tets = mesh
    points = np.random.default_rng(6).uniform(-1, 1, (50, 3))
    copies = vertices.copy(), tets.copy(), points.copy()
    for method in LOCATE_METHODS:
        locate_points(vertices, tets, points, method=method)
    for a, b in zip((vertices, tets, points), copies):
        np.testing.assert_array_equal(a, b)


def test_barycentric_reproduces_points_also_outside(mesh):
    vertices, tets = mesh
    rng = np.random.default_rng(7)
    index = rng.integers(0, len(tets), 40)
    points = rng.normal(size=(40, 3))
    lam = barycentric(vertices, tets, index, points)
    np.testing.assert_allclose(lam.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("pi,pij->pj", lam, vertices[tets[index]]), points, atol=1e-10)


def test_signed_volumes_match_the_closed_form_and_the_hull(mesh):
    np.testing.assert_allclose(signed_volumes(CORNER * [2, 3, 5], [[0, 1, 2, 3]]), [5.0])
    np.testing.assert_allclose(signed_volumes(CORNER, [[0, 2, 1, 3]]), [-1 / 6])
    vertices, tets = mesh
    assert (signed_volumes(vertices, tets) > 0).all()
    np.testing.assert_allclose(signed_volumes(vertices, tets).sum(), ConvexHull(vertices).volume, rtol=1e-12)


def test_quality_of_known_tets():
    np.testing.assert_allclose(np.degrees(dihedral_angles(REGULAR, [[0, 1, 2, 3]])), np.degrees(np.arccos(1 / 3)))
    angles = np.degrees(dihedral_angles(CORNER, [[0, 1, 2, 3]]))[0]
    np.testing.assert_allclose(angles[:3], 90.0)                       # edges along the axes
    np.testing.assert_allclose(angles[3:], np.degrees(np.arccos(1 / np.sqrt(3))))
    np.testing.assert_allclose(radius_ratios(REGULAR * 7.0 + 3.0, [[0, 1, 2, 3]]), [1.0])
    # Corner tet: r = 1 / (3 + sqrt 3), R = sqrt(3) / 2.
    np.testing.assert_allclose(radius_ratios(CORNER, [[0, 1, 2, 3]]), [3 / (3 + np.sqrt(3)) / (np.sqrt(3) / 2)])
    flat = CORNER.copy()
    flat[3] = [0.3, 0.3, 0.0]
    assert radius_ratios(flat, [[0, 1, 2, 3]])[0] == 0.0


def test_boundary_faces_are_the_closed_outward_hull(mesh):
    vertices, tets = mesh
    faces = boundary_faces(tets)
    assert len(faces) == len(ConvexHull(vertices).simplices)
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), (a + b + c) / 3 - vertices.mean(axis=0))
    assert (outward > 0).all()


def test_euler_characteristic_of_the_mesh(mesh):
    vertices, tets = mesh
    faces = np.unique(np.sort(tets[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1), axis=0)
    assert len(vertices) - len(tet_edges(tets)) + len(faces) - len(tets) == 1     # a ball


def test_check_tets_names_the_bad_row():
    vertices = np.vstack([CORNER, [[1.0, 1, 1]]])
    good = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    check_tets(vertices, good)
    with pytest.raises(DegenerateError, match="row 1 is negatively oriented"):
        check_tets(vertices, [[0, 1, 2, 3], [1, 3, 2, 4]])
    with pytest.raises(DegenerateError, match="swap two columns"):
        check_tets(vertices, good[:, [0, 2, 1, 3]])
    with pytest.raises(InputError, match="row 1 is \\[1, 2, 3, 5\\]"):
        check_tets(vertices, [[0, 1, 2, 3], [1, 2, 3, 5]])
    with pytest.raises(InputError, match="row 0"):
        check_tets(vertices, [[-1, 1, 2, 3]])
    flat = vertices.copy()
    flat[4] = [0.3, 0.3, 0.4]                    # on the face (1, 2, 3)
    with pytest.raises(DegenerateError, match="row 1 is a flat tet"):
        check_tets(flat, [[0, 1, 2, 3], [1, 2, 3, 4]])
    with pytest.raises(DegenerateError, match="repeats a vertex"):
        check_tets(vertices, [[0, 1, 1, 3]])
    nan = vertices.copy()
    nan[2, 1] = np.nan
    with pytest.raises(InputError, match="vertices.*finite"):
        check_tets(nan, good)
    with pytest.raises(InputError, match="shape"):
        check_tets(vertices, [[0, 1, 2]])
    with pytest.raises(InputError, match="integer"):
        check_tets(vertices, [[0, 1, 2, 3.5]])


def test_check_tets_refuses_a_face_shared_by_three_tets():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, 1], [0.2, 0.2, -1], [0.3, 0.3, 2]])
    tets = np.array([[0, 1, 2, 3], [0, 2, 1, 4], [0, 1, 2, 5]])
    assert (signed_volumes(vertices, tets) > 0).all()
    with pytest.raises(InputError, match="not a manifold"):
        check_tets(vertices, tets)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_simplex_bernstein_partition_of_unity_and_linear_precision(degree):
    lam = np.random.default_rng(8).dirichlet(np.ones(4), 30)
    values = simplex_bernstein(degree, lam)
    alpha = simplex_indices(degree)
    assert values.shape == (30, (degree + 1) * (degree + 2) * (degree + 3) // 6)
    np.testing.assert_allclose(values.sum(axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(values @ (alpha / degree), lam, atol=1e-14)
    assert (values >= 0).all()
    # Corners interpolate: B_{d e_i}(e_i) = 1.
    np.testing.assert_allclose(simplex_bernstein(degree, np.eye(4))[:, (alpha == degree).any(axis=1)], np.eye(4))


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_simplex_to_tensor_is_the_same_map_on_the_collapsed_cube(degree):
    rng = np.random.default_rng(9)
    net = rng.normal(size=(len(simplex_indices(degree)), 3))
    tensor = (simplex_to_tensor(degree) @ net).reshape(degree + 1, degree + 1, degree + 1, 3)
    s, t, u = rng.uniform(0, 1, (3, 25))
    lam = np.column_stack([(1 - s) * (1 - t) * (1 - u), s, (1 - s) * t, (1 - s) * (1 - t) * u])
    expected = simplex_bernstein(degree, lam) @ net
    bs, bt, bu = (bernstein(degree, x) for x in (s, t, u))
    got = np.einsum("pi,pj,pk,ijkc->pc", bs, bt, bu, tensor)
    np.testing.assert_allclose(got, expected, atol=1e-12)
