"""Tests of the ``catmull_clark`` back-end (MacCracken & Joy subdivision lattices)."""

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
        lattice = CatmullClark.box(shape, size=size, levels=levels)
        np.testing.assert_array_equal(lattice.rest, reference.rest)
        binding = lattice.bind(points)
        assert binding.inside.all()
        errors.append(float(np.abs(lattice.deform(binding, lattice.rest + displacement) - want).max()))
    print("max error per level 1..3:", ", ".join(f"{e:.2e}" for e in errors))
    # The trilinear finest cell is O(h^2) from the limit: about 4x per level.
    assert all(later < earlier / 3 for earlier, later in zip(errors, errors[1:]))
    assert errors[-1] < 1e-2 * np.abs(displacement).max()


def test_adaptive_is_the_bspline_limit_to_round_off_away_from_subdivided_cells():
    shape, size = (7, 7, 7), 6.0
    reference = uniform_bspline(shape, size)
    lattice = CatmullClark.box(shape, size=size, levels=2, adaptive=True)
    assert len(lattice.regular_cells) == 4 ** 3     # they span [1, 5]^3
    assert len(lattice.limit_cells) == 2 ** 3       # and those all of whose corners are regular: [2, 4]^3
    rng = np.random.default_rng(1)
    ring = lattice.bind(rng.uniform(1.0, 5.0, (400, 3)))
    assert np.all(ring.mode == 2)
    points = rng.uniform(2.0, 4.0, (400, 3))
    binding = lattice.bind(points)
    assert np.all(binding.mode == 2)
    pose = reference.rest + rng.normal(0, 0.2, reference.rest.shape)
    np.testing.assert_allclose(lattice.deform(binding, pose), reference.deform(reference.bind(points), pose),
                               atol=ROUND_OFF)
    np.testing.assert_allclose(binding.weights.toarray(), reference.bind(points).weights.toarray(), atol=ROUND_OFF)


def jittered_grid(shape, levels, jitter, seed):
    """A box lattice with every control point moved by up to ``jitter`` cells (curved rest cells)."""
    mesh = HexMesh.grid(shape, size=np.asarray(shape, dtype=float) - 1.0)
    rng = np.random.default_rng(seed)
    vertices = mesh.vertices + jitter * rng.uniform(-1, 1, mesh.vertices.shape)
    return CatmullClark(vertices, mesh.hexes, levels=levels, adaptive=True), mesh


def owner(lattice, binding):
    """The level-0 cell holding each bound point (-1 outside)."""
    row = np.minimum(binding.cell, len(lattice.regular_cells) - 1)
    level0 = np.where(binding.mode == 2, lattice.regular_cells[row],
                      binding.cell.astype(np.int64) >> (3 * lattice.levels))
    return np.where(binding.inside, level0, -1)


def seam_pairs(lattice, mesh, count, seed, steps=24):
    """Pairs of points a hair apart on either side of a seam between two level-0 cells (bisection)."""
    rng = np.random.default_rng(seed)
    low, high = mesh.vertices.min(axis=0) + 0.6, mesh.vertices.max(axis=0) - 0.6
    a = rng.uniform(low, high, (count, 3))
    direction = rng.normal(size=(count, 3))
    b = a + 0.4 * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    ba, bb = lattice.bind(a), lattice.bind(b)
    keep = (owner(lattice, ba) != owner(lattice, bb)) & ba.inside & bb.inside
    a, b = a[keep], b[keep]
    first = owner(lattice, lattice.bind(a))
    for _ in range(steps):
        mid = 0.5 * (a + b)
        same = owner(lattice, lattice.bind(mid)) == first
        a = np.where(same[:, None], mid, a)
        b = np.where(same[:, None], b, mid)
    return a, b


@pytest.mark.parametrize("shape, levels, jitter, seed", [((5, 5, 5), 2, 0.0, 0), ((6, 5, 7), 1, 0.15, 1),
                                                         ((7, 6, 6), 2, 0.1, 2), ((6, 6, 6), 3, 0.2, 3),
                                                         ((5, 7, 5), 2, 0.25, 4), ((4, 6, 6), 2, 0.1, 5)])
def test_adaptive_is_continuous_across_every_seam_under_random_poses(shape, levels, jitter, seed):
    # Seams between the blended regular cells and subdivided ones, and between regular cells, found by
    # bisection on the cell that binds: the jump across must be of the order of the points' distance.
    lattice, mesh = jittered_grid(shape, levels, jitter, seed)
    a, b = seam_pairs(lattice, mesh, 200, seed)
    modes = {tuple(sorted(m)) for m in zip(lattice.bind(a).mode.tolist(), lattice.bind(b).mode.tolist())}
    assert (1, 2) in modes and len(a) > 50
    gap = np.linalg.norm(a - b, axis=1)
    assert gap.max() < 3e-8
    rng = np.random.default_rng(seed + 100)
    worst = 0.0
    for _ in range(8):
        pose = lattice.rest + rng.uniform(0.05, 0.3) * rng.normal(size=lattice.rest.shape)
        jump = np.linalg.norm(lattice(a, pose) - lattice(b, pose), axis=1)
        worst = max(worst, float((jump / gap).max()))
    # Lipschitz across the seam (uniform subdivision gives about 1.3 on the same pairs); a crack of the
    # discretisation error, 1e-3 here, over a gap of 2e-8 would be a ratio of 5e4.  Much smaller gaps
    # would measure the binding's round-off (parameters within `BOUNDARY` of a face are clipped onto it).
    print(f"largest jump / gap: {worst:.3g}")
    assert worst < 10.0, worst


def test_the_adaptive_seam_of_the_issue_does_not_tear():
    lattice = CatmullClark.box((5, 5, 5), size=4.0, levels=2, adaptive=True)
    uniform = CatmullClark.box((5, 5, 5), size=4.0, levels=2)
    pose = lattice.rest + 0.2 * np.random.default_rng(0).normal(size=lattice.rest.shape)
    a, b = [[1 - 1e-9, 1.7, 2.3]], [[1 + 1e-9, 1.7, 2.3]]
    assert lattice.bind(a).mode[0] != lattice.bind(b).mode[0]   # one subdivided, one regular cell
    assert np.linalg.norm(lattice(a, pose) - lattice(b, pose)) < 10 * 2e-9
    # The face a regular cell shares with a subdivided one is evaluated as the finest cells from both sides.
    np.testing.assert_allclose(lattice([[1.0, 1.7, 2.3]], pose), uniform([[1.0, 1.7, 2.3]], pose), atol=1e-12)


@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_adaptive_keeps_the_contract_and_equals_uniform_in_subdivided_cells(jitter):
    lattice, mesh = jittered_grid((6, 6, 6), 2, jitter, 7)
    uniform = CatmullClark(lattice.rest, mesh.hexes, levels=2)
    points = inside_samples(uniform, 1500, seed=8)
    binding, reference = lattice.bind(points), uniform.bind(points)
    np.testing.assert_array_equal(binding.inside, reference.inside)   # the same region, no gaps at rest
    assert {1, 2} <= set(np.unique(binding.mode).tolist())
    weights = binding.weights
    np.testing.assert_allclose(np.asarray(weights.sum(axis=1)).ravel()[binding.inside], 1.0, atol=1e-12)
    np.testing.assert_allclose((weights @ lattice.rest)[binding.inside], points[binding.inside], atol=ROUND_OFF)
    rng = np.random.default_rng(9)
    pose = random_pose(lattice, 0.2, seed=10)
    moved = lattice.deform(binding, pose)
    np.testing.assert_allclose(moved, points + weights @ (pose - lattice.rest), atol=1e-12)
    matrix, shift = np.eye(3) + rng.normal(0, 0.2, (3, 3)), rng.normal(0, 1, 3)
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest @ matrix.T + shift), points @ matrix.T + shift,
                               atol=1e-9)
    # Points in subdivided cells are bound and deformed as uniform subdivision does (a point on a face
    # shared by two finest cells may be held by either).
    fine = binding.mode == 1
    np.testing.assert_allclose(moved[fine], uniform.deform(reference, pose)[fine], atol=1e-12)


def test_adaptive_bindings_round_trip_and_refuse_the_uniform_lattice(tmp_path):
    lattice, mesh = jittered_grid((6, 6, 6), 2, 0.1, 11)
    points = inside_samples(lattice, 300, seed=12)
    binding = lattice.bind(points)
    binding.save(tmp_path / "binding.npz")
    loaded = lt.Binding.load(tmp_path / "binding.npz")
    pose = random_pose(lattice, 0.2, seed=13)
    np.testing.assert_array_equal(lattice.deform(loaded, pose), lattice.deform(binding, pose))
    np.testing.assert_array_equal(loaded.weights.toarray(), binding.weights.toarray())
    with pytest.raises(ValueError, match="fingerprint"):
        CatmullClark(lattice.rest, mesh.hexes, levels=2).deform(binding, pose)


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
    lattice = CatmullClark.box((3, 3, 3), levels=2)
    pose = random_pose(lattice)
    mesh = lattice.subdivided(pose)
    assert mesh.n_cells == 8 * 64
    np.testing.assert_allclose(mesh.vertices, lt.catmull_clark_subdivide(pose, lattice.cells, 2)[0])


def test_bad_lattices_and_options_are_refused():
    mesh = HexMesh.grid((3, 2, 2))
    hexes = mesh.hexes.copy()
    hexes[1] = hexes[1][[4, 5, 6, 7, 0, 1, 2, 3]]
    with pytest.raises(DegenerateError, match="cell 1"):
        CatmullClark(mesh.vertices, hexes)
    with pytest.raises(InputError, match="cells"):
        CatmullClark(mesh.vertices, mesh.hexes[:, :6])
    with pytest.raises(TypeError, match="cells|hexes"):               # renamed `cells`, no alias
        CatmullClark(mesh.vertices, hexes=mesh.hexes)
    with pytest.raises(InputError, match="levels"):
        CatmullClark(mesh.vertices, mesh.hexes, levels=-1)
    with pytest.raises(InputError, match="adaptive"):
        CatmullClark(mesh.vertices, mesh.hexes, adaptive="yes")
    with pytest.raises(InputError, match="vertices"):
        CatmullClark(np.full((12, 3), np.nan), mesh.hexes)


def test_levels_are_checked_before_anything_is_subdivided(monkeypatch):
    import importlib

    from lattices.errors import MAX_ELEMENTS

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
    assert lt.available_backends()["catmull_clark"] is CatmullClark
    lattice = lt.create("catmull_clark", vertices=HexMesh.grid(3).vertices, cells=HexMesh.grid(3).hexes)
    from lattices.backends.catmull_clark import LEVELS

    assert lattice.levels == LEVELS


def test_subdivided_past_the_lattice_levels_continues_its_subdivision():
    mesh = HexMesh.grid((4, 4, 4), size=3.0)
    vertices = mesh.vertices + 0.1 * np.random.default_rng(4).uniform(-1, 1, mesh.vertices.shape)
    lattice = CatmullClark(vertices, mesh.hexes, levels=1)
    want = HexMesh(vertices, mesh.hexes).subdivide(2)
    got = lattice.subdivided(levels=2)
    np.testing.assert_array_equal(got.hexes, want.hexes)
    np.testing.assert_allclose(got.vertices, want.vertices, rtol=0, atol=1e-12)


def test_parameters_are_declared_once_and_the_lattice_is_immutable():
    mesh = lattices_of_any_topology()["branch"]
    lattice = CatmullClark(mesh.vertices, mesh.hexes.astype(np.int32), levels=1, adaptive=True)
    assert repr(lattice).startswith("CatmullClark(vertices=<(") and repr(lattice).endswith("levels=1, adaptive=True)")
    assert lattice == CatmullClark(mesh.vertices.tolist(), mesh.hexes, levels=1, adaptive=True)
    fingerprint = lattice.fingerprint
    for name in ("levels", "mesh", "adaptive", "_matrices"):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(lattice, name, None)
    assert lattice.fingerprint == fingerprint
    again = CatmullClark.from_params(lattice.to_params())
    assert again == lattice and again.fingerprint == fingerprint
    points = np.random.default_rng(8).uniform(mesh.vertices.min(axis=0), mesh.vertices.max(axis=0), (300, 3))
    pose = lattice.rest + np.random.default_rng(9).normal(0.0, 0.05, lattice.rest.shape)
    np.testing.assert_array_equal(again.deform(lattice.bind(points), pose), lattice(points, pose))
    assert CatmullClark(mesh.vertices, mesh.hexes, levels=1).fingerprint != fingerprint


def test_a_box_lattice_has_a_grid_and_other_topologies_refuse_grid_poses():
    lattice = CatmullClark.box((3, 4, 5), origin=(1.0, 2.0, 3.0), size=(2.0, 3.0, 4.0), levels=1)
    assert lattice.grid_shape == (3, 4, 5)
    pose = lattice.rest + np.random.default_rng(10).normal(0.0, 0.05, lattice.rest.shape)
    view = lattice.grid(pose)
    assert view.shape == (3, 4, 5, 3) and np.shares_memory(view, pose)
    np.testing.assert_array_equal(lattice.grid()[2, 3, 4], [3.0, 5.0, 7.0])
    assert lattice.index(2, 3, 4) == 59 and lattice.index(1, 0, 2) == 22
    before = pose[lattice.index(1, 2, 3)].copy()
    view[1, 2, 3] += [0.0, 0.1, 0.0]                         # edits the pose: row index(1, 2, 3)
    np.testing.assert_array_equal(pose[lattice.index(1, 2, 3)], before + [0.0, 0.1, 0.0])
    points = np.random.default_rng(11).uniform([1.5, 2.5, 3.5], [2.5, 4.5, 6.5], (50, 3))
    np.testing.assert_array_equal(lattice(points, view), lattice(points, pose))   # a grid-shaped pose
    assert CatmullClark.around(points, controls=64).grid_shape is not None
    assert CatmullClark(*(lambda m: (m.vertices, m.hexes))(HexMesh.grid((3, 4, 5))), levels=0).grid_shape == (3, 4, 5)
    for mesh in lattices_of_any_topology().values():
        other = CatmullClark(mesh.vertices, mesh.hexes, levels=1)
        assert other.grid_shape is None
        with pytest.raises(InputError, match="not on a grid"):
            other.grid(other.rest)
    reordered = HexMesh.grid((3, 3, 3))                      # a box whose vertices are not in C order
    order = np.random.default_rng(12).permutation(reordered.n_vertices)
    inverse = np.argsort(order)
    shuffled = CatmullClark(reordered.vertices[order], inverse[reordered.hexes], levels=0)
    assert shuffled.grid_shape is None


@pytest.mark.parametrize("name", ["CatmullClark-1", "catmull-clark"])
def test_a_version_1_rig_with_hexes_loads_as_cells(name):
    from pathlib import Path

    from lattices import rig

    folder = Path(__file__).parents[1] / "data" / "rigs_v1"
    deformers, poses = rig.load(folder / f"{name}.json")
    assert deformers[0].cells.shape[1] == 8
    np.testing.assert_array_equal(rig.apply(deformers, poses, np.load(folder / "points.npy")),
                                  np.load(folder / f"{name}.npy"))


def test_around_takes_a_mesh_a_pyvista_surface_and_a_trimesh_like_their_vertices():
    mesh = lt.data.load("bunny_coarse")
    expected = CatmullClark.around(mesh.vertices, controls=48, levels=1)
    assert CatmullClark.around(mesh, controls=48, levels=1) == expected
    assert CatmullClark.around(mesh.to_pyvista(), controls=48, levels=1) == expected
    trimesh = pytest.importorskip("trimesh")
    assert CatmullClark.around(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), controls=48,
                               levels=1) == expected
    cube = CatmullClark.around(np.random.default_rng(13).uniform(size=(100, 3)), padding=0.0)
    assert cube.grid_shape == (4, 4, 4) and cube.n_controls == lt.glossary.DEFAULT_CONTROLS
