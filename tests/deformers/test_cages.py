"""Cage coordinates: mean value (closed form) and harmonic (finite elements)."""

import numpy as np
import pytest
import pyvista as pv

import lattices as lt
from lattices.deformers.cages import check_cage, mean_value_coordinates
from thread_checks import assert_thread_independent as _assert_thread_independent

#: How far below zero discrete harmonic coordinates may dip: the cotangent finite elements keep the
#: maximum principle only on tets without obtuse dihedral angles, and fTetWild's meshes have a few
#: (undershoots of a few 1e-3 seen).
UNDERSHOOT = 0.02
AFFINE = np.array([[1.1, 0.2, -0.1], [0.05, 0.9, 0.1], [0.0, -0.2, 1.2]]), np.array([0.3, -0.1, 0.2])


def _box(level=1):
    mesh = lt.Mesh.from_pyvista(pv.Box(level=level, quads=False).clean())
    faces = mesh.faces
    corners = mesh.vertices[faces]
    if np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum() < 0:
        faces = faces[:, ::-1]
    return np.array(mesh.vertices), np.array(faces)


def _dented_box():
    """A concave cage: the box with the centre of its top face pushed down."""
    vertices, faces = _box(1)
    top = np.flatnonzero(np.all(np.isclose(vertices, [0, 0, 1]), axis=1))[0]
    vertices[top] = [0, 0, 0.3]
    return vertices, faces


def _inside(n, seed=0, scale=0.9):
    return np.random.default_rng(seed).uniform(-scale, scale, (n, 3))


@pytest.mark.parametrize("cage", [_box(1), _dented_box()], ids=["box", "dented"])
def test_mean_value_partition_of_unity_and_linear_precision_inside_and_out(cage):
    vertices, faces = cage
    points = np.vstack([_inside(300), np.random.default_rng(1).uniform(-3, 3, (100, 3))])
    lam = mean_value_coordinates(points, vertices, faces)
    np.testing.assert_allclose(lam.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(lam @ vertices, points, atol=1e-10)


#: Linear precision and partition of unity near the cage, relative to its extent: round-off, with room
#: for the few dozen triangles summed.
NEAR_CAGE = 1e-13


def _near_cage_points(vertices, faces, n, seed):
    """Points near each kind of place where mean value coordinates are hard to evaluate.

    Heights ``10^U(-16, -2)`` (either side) over random points of random faces, over points of their
    extended planes outside them (barycentric coordinates in ``[-3, 3]``), and random offsets of the same
    sizes from points on edges and from vertices.
    """
    rng = np.random.default_rng(seed)
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    face = rng.integers(0, len(faces), n)
    height = 10 ** rng.uniform(-16, -2, (n, 1)) * rng.choice([-1, 1], (n, 1))
    inside = rng.dirichlet([1, 1, 1], n)
    plane = rng.uniform(-3, 3, (n, 3))
    plane[:, 2] = 1 - plane[:, :2].sum(axis=1)
    along = rng.uniform(0, 1, n)
    edge = np.column_stack([along, 1 - along, np.zeros(n)])
    return {
        "near a face": np.einsum("nj,njk->nk", inside, corners[face]) + height * normals[face],
        "near a face's extended plane": np.einsum("nj,njk->nk", plane, corners[face]) + height * normals[face],
        "near an edge": np.einsum("nj,njk->nk", edge, corners[face]) + np.abs(height) * rng.normal(size=(n, 3)),
        "near a vertex": corners[face, 0] + np.abs(height) * rng.normal(size=(n, 3)),
    }


@pytest.mark.parametrize("cage", [_box(1), _dented_box()], ids=["box", "dented"])
def test_mean_value_linear_precision_holds_to_round_off_near_faces_edges_vertices_and_planes(cage):
    """Issue 26 item 3: points within ~3e-6 of a face were snapped onto it and nearly coplanar triangles
    dropped, so ``lambda . V`` missed ``x`` by up to the distance (1e-6 at ``[-0.69, 0.19, 1 - 1e-6]``)."""
    vertices, faces = cage
    extent = np.ptp(vertices, axis=0).max()
    for label, points in _near_cage_points(vertices, faces, 1500, seed=7).items():
        lam = mean_value_coordinates(points, vertices, faces)
        assert np.isfinite(lam).all(), label
        assert np.abs(lam.sum(axis=1) - 1).max() < NEAR_CAGE, label
        assert np.abs(lam @ vertices - points).max() < NEAR_CAGE * extent, label
    heights = 10.0 ** -np.arange(1, 14)
    reported = np.array([-0.69, 0.19, 1.0]) - heights[:, None] * [0, 0, 1]
    reported = np.vstack([reported, reported + 2 * heights[:, None] * [0, 0, 1]])      # and just outside
    lam = mean_value_coordinates(reported, vertices, faces)
    assert np.abs(lam @ vertices - reported).max() < NEAR_CAGE * extent


def test_mean_value_linear_precision_far_outside_stays_within_the_documented_bound():
    """Far outside, the weights grow like the distance and cancel: about ``1e-15 (d / L)^3 L`` (module notes;
    1.3e-15 is the largest factor measured over three cages and 1,000 directions)."""
    vertices, faces = _dented_box()
    extent = np.ptp(vertices, axis=0).max()
    directions = np.random.default_rng(5).normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for ratio in (2.0, 10.0, 50.0):
        points = ratio * extent * directions
        lam = mean_value_coordinates(points, vertices, faces)
        error = np.abs(lam @ vertices - points).max()
        assert error < max(3e-15 * ratio ** 3, NEAR_CAGE) * extent, (ratio, error)
    for ratio in (1e5, 1e50):                    # noise there (partition of unity off by 0.5 at 1e50): refused
        with pytest.raises(lt.InputError, match=r"`points` row 1 .* too far from the cage"):
            mean_value_coordinates([[0.1, 0.2, 0.3], ratio * extent * directions[0]], vertices, faces)
        with pytest.raises(lt.InputError, match=r"`points` row 1 "):
            lt.Cage(vertices, faces).bind([[0.1, 0.2, 0.3], ratio * extent * directions[0]])


def test_mean_value_coordinates_do_not_depend_on_the_cage_orientation():
    vertices, faces = _box(1)
    points = _inside(50)
    np.testing.assert_allclose(mean_value_coordinates(points, vertices, faces[:, ::-1]),
                               mean_value_coordinates(points, vertices, faces), atol=1e-13)


def test_mean_value_coordinates_on_the_cage_are_barycentric_and_continuous_across_faces():
    vertices, faces = _dented_box()
    corners = vertices[faces]
    bary = np.array([0.2, 0.3, 0.5])
    on = np.einsum("j,fjk->fk", bary, corners)
    lam = mean_value_coordinates(on, vertices, faces)
    expected = np.zeros_like(lam)
    for row, face in enumerate(faces):
        expected[row, face] = bary
    np.testing.assert_allclose(lam, expected, atol=1e-12)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    previous = None
    for eps in (1e-2, 1e-4, 1e-6):
        gap = max(np.abs(mean_value_coordinates(on + eps * normals, vertices, faces) - expected).max(),
                  np.abs(mean_value_coordinates(on - eps * normals, vertices, faces) - expected).max())
        assert gap < 50 * eps
        if previous is not None:
            assert gap < previous
        previous = gap
    vertex = mean_value_coordinates(vertices[[3]], vertices, faces)
    np.testing.assert_array_equal(vertex[0], np.eye(len(vertices))[3])


def _numerical_mean_value(x, vertices, faces, level=48):
    """``w_i = int_S hat_i(p) / |p - x| dsigma_x(p)``: the projected-sphere integral, by subdivided triangles.

    The solid angle element of a cage triangle seen from ``x`` is
    ``(p - x) . n / |p - x|^3 dA``; each triangle is split into ``level^2``
    pieces evaluated at their centroids.
    """
    i, j = np.meshgrid(np.arange(level), np.arange(level), indexing="ij")
    keep = i + j < level
    up = np.stack([i[keep] + 1 / 3, j[keep] + 1 / 3], axis=1) / level
    keep_down = i + j < level - 1
    down = np.stack([i[keep_down] + 2 / 3, j[keep_down] + 2 / 3], axis=1) / level
    st = np.vstack([up, down])                                # centroids of the level^2 sub-triangles
    bary = np.column_stack([1 - st.sum(axis=1), st])
    weights = np.zeros(len(vertices))
    for face in faces:
        a, b, c = vertices[face]
        normal = np.cross(b - a, c - a)                      # length: twice the area
        p = bary @ vertices[face]
        r = p - x
        distance = np.linalg.norm(r, axis=1)
        element = (r @ normal) / 2 / len(st) / distance ** 3
        weights[face] += (bary * (element / distance)[:, None]).sum(axis=0)
    return weights / weights.sum()


def test_mean_value_coordinates_match_a_numerical_integration_of_the_formula():
    vertices, faces = _dented_box()
    for x in np.array([[0.1, -0.2, 0.0], [-0.5, 0.4, -0.3], [0.3, 0.3, -0.6]]):
        np.testing.assert_allclose(mean_value_coordinates([x], vertices, faces)[0],
                                   _numerical_mean_value(x, vertices, faces), atol=2e-4)


@pytest.mark.parametrize("coordinates", ["mean_value", "harmonic"])
def test_cage_identity_and_affine_poses(coordinates, harmonic_cage):
    cage = harmonic_cage if coordinates == "harmonic" else lt.Cage(*_dented_box())
    points = _inside(400, scale=0.8)
    points = points[~((np.abs(points[:, 0]) < 0.5) & (np.abs(points[:, 1]) < 0.5) & (points[:, 2] > 0.2))]
    binding = cage.bind(points)
    inside = binding.inside
    assert inside.all() if coordinates == "mean_value" else inside.mean() > 0.98   # harmonic: tet-mesh gaps
    np.testing.assert_allclose(cage.deform(binding, cage.rest), points, atol=1e-12)
    matrix, shift = AFFINE
    tolerance = 1e-10 if coordinates == "mean_value" else 1e-3
    np.testing.assert_allclose(cage.deform(binding, cage.rest @ matrix.T + shift)[inside],
                               (points @ matrix.T + shift)[inside], atol=tolerance)


@pytest.fixture(scope="module")
def harmonic_cage():
    return lt.Cage(*_dented_box(), coordinates="harmonic", resolution=0.08)


def test_harmonic_coordinates_are_non_negative_partition_of_unity_with_linear_precision(harmonic_cage):
    tet = harmonic_cage.tet_mesh
    assert tet.values.min() >= -UNDERSHOOT
    np.testing.assert_allclose(tet.values.sum(axis=1), 1.0, atol=1e-12)
    extent = np.ptp(harmonic_cage.rest, axis=0).max()
    assert np.abs(tet.values @ harmonic_cage.rest - tet.vertices).max() < 1e-3 * extent
    points = _inside(500, seed=3, scale=0.95)
    binding = harmonic_cage.bind(points)
    weights = binding.weights.toarray()[binding.inside]
    assert binding.inside.mean() > 0.8
    assert weights.min() >= -UNDERSHOOT
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    assert np.abs(weights @ harmonic_cage.rest - points[binding.inside]).max() < 1e-3 * extent


def test_harmonic_coordinates_respect_the_concavity_more_than_mean_value(harmonic_cage):
    """Under the dent, the dent vertex pulls harder than the far bottom corners; harmonic stays >= 0."""
    vertices, faces = _dented_box()
    point = np.array([[0.6, 0.6, 0.8]])          # beside the dent, near the top rim
    dent = int(np.flatnonzero(np.all(np.isclose(vertices, [0, 0, 0.3]), axis=1))[0])
    harmonic = harmonic_cage.bind(point).weights.toarray()[0]
    mean_value = mean_value_coordinates(point, vertices, faces)[0]
    assert harmonic.min() >= -UNDERSHOOT and mean_value[dent] > harmonic[dent]


def test_harmonic_leaves_points_outside_the_cage_unchanged_and_reuses_a_tet_mesh(harmonic_cage):
    outside = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.8], [0.0, -3.0, 1.0]])     # (0, 0, 0.8) is in the dent
    binding = harmonic_cage.bind(outside)
    assert not binding.inside.any()
    np.testing.assert_array_equal(harmonic_cage.deform(binding, harmonic_cage.rest * 2), outside)
    tet = harmonic_cage.tet_mesh
    again = lt.Cage(*_dented_box(), coordinates="harmonic", tet_mesh=(tet.vertices, tet.cells))
    np.testing.assert_allclose(again.tet_mesh.values, tet.values, atol=1e-12)


def test_bad_cages_are_refused():
    vertices, faces = _box(1)
    with pytest.raises(lt.DegenerateError, match="not closed"):
        check_cage(vertices, faces[1:])
    flipped = faces.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(lt.DegenerateError, match="oriented"):
        check_cage(vertices, flipped)
    with pytest.raises(lt.DegenerateError, match="not used"):
        check_cage(np.vstack([vertices, [5, 5, 5]]), faces)
    with pytest.raises(lt.UnknownNameError, match="mean_value"):
        lt.Cage(vertices, faces, coordinates="green")
    with pytest.raises(lt.UnknownNameError, match="coordinates"):         # the spelling before the glossary
        lt.Cage(vertices, faces, coordinates="mean-value")
    with pytest.raises(ValueError, match="tet_mesh"):
        lt.Cage(vertices, faces, tet_mesh=(vertices, [[0, 1, 2, 3]]))


@pytest.mark.parametrize("controls", [0, -3, 5, float("nan")])
def test_around_refuses_fewer_controls_than_the_box_corners(controls):
    with pytest.raises(lt.InputError, match="controls"):
        lt.Cage.around(np.random.default_rng(0).random((20, 3)), controls=controls)


@pytest.mark.parametrize("resolution", [None, "fine", 0.0, 1.5, float("nan")])
def test_a_bad_harmonic_resolution_is_refused_by_name(resolution):
    with pytest.raises(lt.InputError, match="resolution"):
        lt.Cage(*_box(1), coordinates="harmonic", resolution=resolution)


def test_a_harmonic_resolution_too_fine_to_mesh_is_refused_before_meshing(monkeypatch):
    from lattices.deformers import cages
    from lattices.geometry import harmonic

    def never(*args, **kwargs):
        raise AssertionError("the mesher ran before the size check")

    monkeypatch.setattr(harmonic, "harmonic_coordinates", never)
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    with pytest.raises(lt.InputError, match="`resolution` must be at least"):
        lt.Cage(vertices, faces, coordinates="harmonic", resolution=cages.MIN_RESOLUTION / 2)
    # Mean-value cages never mesh, so the bound does not apply to them.
    assert lt.Cage(vertices, faces, resolution=cages.MIN_RESOLUTION / 2).resolution == cages.MIN_RESOLUTION / 2


# -- the declared model -----------------------------------------------------------
def test_a_harmonic_cage_rebuilds_from_its_params_with_its_solution_bit_for_bit(harmonic_cage):
    params = harmonic_cage.to_params()
    assert params["tet_mesh"] is harmonic_cage.tet_mesh                  # the solution, not the None it was given
    again = lt.Cage.from_params(params)
    assert again.tet_mesh is harmonic_cage.tet_mesh
    assert again == harmonic_cage and again.fingerprint == harmonic_cage.fingerprint
    assert hash(again) == hash(harmonic_cage)
    points = _inside(300, seed=8)
    pose = harmonic_cage.rest + np.random.default_rng(9).normal(0, 0.05, harmonic_cage.rest.shape)
    assert np.array_equal(again(points, pose), harmonic_cage(points, pose))
    loaded, _ = lt.rig.from_json(lt.rig.to_json(harmonic_cage))
    assert loaded[0].fingerprint == harmonic_cage.fingerprint
    assert np.array_equal(loaded[0](points, pose), harmonic_cage(points, pose))


def test_a_cage_on_another_solution_of_the_same_cage_differs(harmonic_cage):
    tet = harmonic_cage.tet_mesh
    moved = lt.geometry.harmonic.HarmonicCoordinates(tet.vertices, tet.cells, tet.values * (1 + 1e-12))
    other = lt.Cage(*_dented_box(), coordinates="harmonic", resolution=0.08, tet_mesh=moved)
    assert other != harmonic_cage and other.fingerprint != harmonic_cage.fingerprint


def test_harmonic_coordinates_are_immutable_and_checked():
    from lattices.geometry.harmonic import HarmonicCoordinates

    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    solution = HarmonicCoordinates(vertices, [[0, 1, 2, 3]], np.eye(4))
    with pytest.raises(AttributeError, match="immutable"):
        solution.values = np.zeros((4, 4))
    with pytest.raises(ValueError, match="read-only"):
        solution.values[0, 0] = 2.0
    assert HarmonicCoordinates.from_params(solution.to_params()) == solution
    with pytest.raises(lt.InputError, match="values"):
        HarmonicCoordinates(vertices, [[0, 1, 2, 3]], np.eye(3))
    with pytest.raises(lt.InputError, match="cells"):
        HarmonicCoordinates(vertices, [[0, 1, 2]], np.eye(4))
    with pytest.raises(lt.InputError, match="tet_mesh.values"):     # one column per cage vertex
        lt.Cage(vertices, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], coordinates="harmonic",
                tet_mesh=HarmonicCoordinates(vertices, [[0, 1, 2, 3]], np.eye(4)[:, :3]))


def test_a_mean_value_cage_is_immutable_and_rebuilds_bit_for_bit():
    cage = lt.Cage(*_dented_box())
    with pytest.raises(AttributeError, match="immutable"):
        cage.coordinates = "harmonic"
    again = lt.Cage.from_params(cage.to_params())
    points = _inside(200, seed=10)
    pose = cage.rest * 1.1
    assert again == cage and np.array_equal(again(points, pose), cage(points, pose))
    assert repr(cage) == "Cage(vertices=<(26, 3) float64 array>, faces=<(48, 3) int64 array>)"


def test_around_takes_a_mesh_and_gives_the_cage_of_its_vertices():
    import pyvista as pv

    bunny = lt.data.load("bunny_coarse")
    expected = lt.Cage.around(bunny.vertices)
    assert len(expected.rest) == 56                                  # the box nearest DEFAULT_CONTROLS = 64
    polydata = pv.PolyData(np.array(bunny.vertices), np.hstack([np.full((bunny.n_faces, 1), 3),
                                                                bunny.faces]).ravel())
    for mesh in (bunny, polydata):
        cage = lt.Cage.around(mesh)
        assert cage == expected and cage.fingerprint == expected.fingerprint


# -- threads -----------------------------------------------------------------------------------


@pytest.mark.skipif(lt.threads.max_threads() < 2, reason="a pool of one thread")
def test_mean_value_bind_and_deform_give_the_same_bits_on_one_and_two_threads_in_any_chunks(monkeypatch):
    import lattices._kernels.cages as family

    points = np.random.default_rng(8).uniform(-0.45, 0.45, (1500, 3))
    cage = lt.Cage.around(points)

    def run():
        binding = cage.bind(points)
        return [binding, cage.deform(binding, cage.rest * 1.1), mean_value_coordinates(points, cage.rest, cage.faces)]

    _assert_thread_independent(run, monkeypatch, {(family, "ROWS"): 16})
