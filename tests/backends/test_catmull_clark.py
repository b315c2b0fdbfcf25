"""Tests of the ``catmull-clark`` back-end (MacCracken & Joy subdivision lattices)."""

import numpy as np
import pytest

import lattices as lt
from lattices import CatmullClark, HexMesh, Parallelepiped
from lattices.errors import DegenerateError, InputError
from lattices.geometry.hexmesh import trilinear_weights

#: Named tolerances.
ROUND_OFF = 1e-10
#: Step across a cell face, relative to the lattice size.
STEP = 1e-7


def lattices_of_any_topology():
    rng = np.random.default_rng(5)
    branch = HexMesh.branch(2)
    return {"l_shape": HexMesh.l_shape(3, 1),
            "ring": HexMesh.ring(sectors=6, radius=2.0, width=1.0, height=1.0, layers=2),
            "branch": HexMesh(branch.vertices + 0.05 * rng.uniform(-1, 1, branch.vertices.shape), branch.hexes)}


def inside_samples(lattice, count=400, seed=0):
    """Points of the finest rest lattice: random cells, random parameters (inside by construction)."""
    rng = np.random.default_rng(seed)
    fine = lattice.subdivided()
    cells = rng.integers(0, fine.n_cells, count)
    params = rng.uniform(0, 1, (count, 3))
    params[:20] = np.round(params[:20])  # finest-level corners, edges and faces
    params[20:40, 0] = 0.0
    return np.einsum("nj,njk->nk", trilinear_weights(params), fine.vertices[fine.hexes[cells]])


def random_pose(lattice, scale=0.1, seed=1):
    rng = np.random.default_rng(seed)
    return lattice.rest + scale * rng.normal(size=lattice.rest.shape)


# -- convergence to the tricubic B-spline -------------------------------------------

def uniform_bspline(shape, size):
    return Parallelepiped([0, 0, 0], np.diag([size] * 3), shape=shape, basis="bspline", knots="uniform")


def test_regular_lattice_converges_to_the_uniform_cubic_bspline_lattice():
    shape, size = (7, 7, 7), 6.0
    reference = uniform_bspline(shape, size)
    rng = np.random.default_rng(0)
    points = rng.uniform(2.0, 4.0, (300, 3))  # two cells away from the boundary
    displacement = rng.normal(0, 0.15, reference.rest.shape)
    want = reference.deform(reference.bind(points), reference.rest + displacement)
    errors = []
    for levels in range(1, 4):
        lattice = CatmullClark.grid(shape, size=size, levels=levels)
        np.testing.assert_array_equal(lattice.rest, reference.rest)
        binding = lattice.bind(points)
        assert binding.inside.all()
        errors.append(float(np.abs(lattice.deform(binding, lattice.rest + displacement) - want).max()))
    print("max error per level 1..3:", ", ".join(f"{e:.2e}" for e in errors))
    # The trilinear finest cell is O(h^2) from the limit: about 4x per level.
    assert all(later < earlier / 3 for earlier, later in zip(errors, errors[1:]))
    assert errors[-1] < 1e-2 * np.abs(displacement).max()


def test_adaptive_matches_the_bspline_lattice_to_round_off_in_regular_cells():
    shape, size = (7, 7, 7), 6.0
    reference = uniform_bspline(shape, size)
    lattice = CatmullClark.grid(shape, size=size, levels=2, adaptive=True)
    assert len(lattice.regular_cells) == 4 ** 3
    rng = np.random.default_rng(1)
    points = rng.uniform(1.0, 5.0, (400, 3))  # the regular cells span [1, 5]^3
    binding = lattice.bind(points)
    assert np.all(binding.mode == 2)
    pose = reference.rest + rng.normal(0, 0.2, reference.rest.shape)
    np.testing.assert_allclose(lattice.deform(binding, pose), reference.deform(reference.bind(points), pose),
                               atol=ROUND_OFF)
    np.testing.assert_allclose(binding.weights.toarray(), reference.bind(points).weights.toarray(), atol=ROUND_OFF)


def test_adaptive_binds_the_whole_lattice_and_stays_continuous_at_the_seams():
    lattice = CatmullClark.grid((6, 6, 6), size=5.0, levels=3, adaptive=True)
    uniform = CatmullClark.grid((6, 6, 6), size=5.0, levels=3)
    rng = np.random.default_rng(2)
    points = rng.uniform(0.3, 4.7, (3000, 3))
    binding = lattice.bind(points)
    np.testing.assert_array_equal(binding.inside, uniform.bind(points).inside)
    assert {1, 2} <= set(np.unique(binding.mode).tolist())
    pose = random_pose(lattice, 0.1)
    # Across the faces between regular (limit) cells and subdivided ones: x = 1 and x = 4.
    on_seam = np.column_stack([np.full(200, 1.0), rng.uniform(1.2, 3.8, (200, 2))])
    below, above = on_seam - [STEP * 5, 0, 0], on_seam + [STEP * 5, 0, 0]
    jump = np.abs(lattice(below, pose) - lattice(above, pose)).max()
    # The seam joins the limit to the level-3 trilinear cells: a jump of at most the discretisation error.
    uniform_error = np.abs(uniform(on_seam, pose) - lattice(on_seam, pose)).max()
    assert jump <= 2 * uniform_error + 1e-6
    np.testing.assert_allclose(np.asarray(binding.weights.sum(axis=1)).ravel()[binding.inside], 1.0, atol=1e-12)


# -- the contract on lattices of any topology -----------------------------------------

@pytest.mark.parametrize("name", ["l_shape", "ring", "branch"])
def test_every_point_inside_is_bound_and_reproduced_at_rest(name):
    mesh = lattices_of_any_topology()[name]
    lattice = CatmullClark(mesh.vertices, mesh.hexes, levels=2)
    points = inside_samples(lattice)
    binding = lattice.bind(points)
    assert binding.inside.all()
    weights = binding.weights
    np.testing.assert_allclose(np.asarray(weights.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    np.testing.assert_allclose(weights @ lattice.rest, points, atol=ROUND_OFF)  # position form: identity at rest
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest), points, atol=ROUND_OFF)


@pytest.mark.parametrize("name", ["l_shape", "ring", "branch"])
def test_an_affine_pose_reproduces_the_affine_map(name):
    mesh = lattices_of_any_topology()[name]
    lattice = CatmullClark(mesh.vertices, mesh.hexes, levels=2)
    points = inside_samples(lattice, seed=4)
    matrix = np.array([[1.1, 0.2, -0.1], [0.0, 0.9, 0.3], [0.2, 0.0, 1.2]])
    shift = np.array([0.5, -1.0, 2.0])
    moved = lattice.deform(lattice.bind(points), lattice.rest @ matrix.T + shift)
    np.testing.assert_allclose(moved, points @ matrix.T + shift, atol=1e-9)


@pytest.mark.parametrize("name", ["l_shape", "ring", "branch"])
def test_the_deformation_is_continuous_across_cells(name):
    mesh = lattices_of_any_topology()[name]
    lattice = CatmullClark(mesh.vertices, mesh.hexes, levels=2)
    fine = lattice.subdivided()
    inner = np.flatnonzero(~fine.boundary_face)
    rng = np.random.default_rng(3)
    faces = fine.faces[rng.choice(inner, 300, replace=False)]
    quad = fine.vertices[faces]
    centre = quad.mean(axis=1)
    normal = np.cross(quad[:, 2] - quad[:, 0], quad[:, 3] - quad[:, 1])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    size = np.ptp(lattice.rest, axis=0).max()
    pose = random_pose(lattice, 0.1)
    before = lattice(centre - STEP * size * normal, pose)
    after = lattice(centre + STEP * size * normal, pose)
    # Lipschitz across the face: the jump is of the order of the step, not of the discretisation error.
    assert np.abs(after - before).max() < 50 * STEP * size
    assert lattice.bind(np.vstack([centre - STEP * size * normal, centre + STEP * size * normal])).inside.all()


def test_the_shared_inversion_layer_recovers_finest_cell_parameters():
    mesh = lattices_of_any_topology()["branch"]
    lattice = CatmullClark(mesh.vertices, mesh.hexes, levels=1)
    fine = lattice.subdivided()
    rng = np.random.default_rng(6)
    cells = rng.integers(0, fine.n_cells, 30)
    params = rng.uniform(0, 1, (30, 3))
    points = np.einsum("nj,njk->nk", trilinear_weights(params), fine.vertices[fine.hexes[cells]])
    found, distance = lattice._invert_finest(points, cells)
    np.testing.assert_allclose(found, params, atol=1e-8)
    assert np.all(distance == 0)


def test_points_outside_the_lattice_are_unchanged():
    mesh = lattices_of_any_topology()["ring"]
    lattice = CatmullClark(mesh.vertices, mesh.hexes, levels=2)
    outside = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.2], [10.0, 0.0, 0.0]])  # the hole and far away
    binding = lattice.bind(outside)
    assert not binding.inside.any()
    np.testing.assert_array_equal(lattice.deform(binding, random_pose(lattice)), outside)


def test_around_binds_every_point():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (2000, 3)) * [1.0, 0.6, 0.8]
    for options in ({}, {"adaptive": True}, {"levels": 1}):
        lattice = CatmullClark.around(points, controls=64, **options)
        assert lattice.bind(points).inside.all()
    lattice = CatmullClark.around(points, shape=(5, 4, 4))
    assert lattice.n_controls == 80


def test_the_subdivided_lattice_follows_the_pose():
    lattice = CatmullClark.grid((3, 3, 3), levels=2)
    pose = random_pose(lattice)
    mesh = lattice.subdivided(pose)
    assert mesh.n_cells == 8 * 64
    np.testing.assert_allclose(mesh.vertices, lt.catmull_clark_subdivide(pose, lattice.hexes, 2)[0])


def test_bad_lattices_and_options_are_refused():
    mesh = HexMesh.grid((3, 2, 2))
    hexes = mesh.hexes.copy()
    hexes[1] = hexes[1][[4, 5, 6, 7, 0, 1, 2, 3]]
    with pytest.raises(DegenerateError, match="cell 1"):
        CatmullClark(mesh.vertices, hexes)
    with pytest.raises(InputError, match="hexes"):
        CatmullClark(mesh.vertices, mesh.hexes[:, :6])
    with pytest.raises(InputError, match="levels"):
        CatmullClark(mesh.vertices, mesh.hexes, levels=-1)
    with pytest.raises(InputError, match="adaptive"):
        CatmullClark(mesh.vertices, mesh.hexes, adaptive="yes")
    with pytest.raises(InputError, match="vertices"):
        CatmullClark(np.full((12, 3), np.nan), mesh.hexes)


def test_levels_are_checked_before_anything_is_subdivided(monkeypatch):
    import importlib

    from lattices.rig import MAX_ELEMENTS

    module = importlib.import_module(CatmullClark.__module__)

    def refuse(*args, **kwargs):
        raise AssertionError("subdivided before the size check")

    mesh = HexMesh.grid((5, 5, 5))
    monkeypatch.setattr(module, "subdivision_step", refuse)
    for levels in (9, module.MAX_LEVELS + 1, 10 ** 30, 2.0, True):
        with pytest.raises(InputError, match="`levels`"):
            CatmullClark(mesh.vertices, mesh.hexes, levels=levels)
    # In range, but 64 cells * 8^6 = 16.8 million cells: their corner table exceeds the element limit.
    assert 64 * 8 ** 6 * 8 > MAX_ELEMENTS
    with pytest.raises(InputError, match=r"`levels`=6 would subdivide the 64 cells into 16,777,216 cells"):
        CatmullClark(mesh.vertices, mesh.hexes, levels=6)
    monkeypatch.undo()
    lattice = CatmullClark(mesh.vertices, mesh.hexes, levels=1)
    monkeypatch.setattr(module.HexMesh, "subdivide", refuse)
    with pytest.raises(InputError, match="`levels`"):
        lattice.subdivided(levels=9)


def test_registered_and_default_levels():
    assert lt.backends()["catmull-clark"] is CatmullClark
    lattice = lt.create("catmull-clark", vertices=HexMesh.grid(3).vertices, hexes=HexMesh.grid(3).hexes)
    from lattices.backends.catmull_clark import LEVELS

    assert lattice.levels == LEVELS
