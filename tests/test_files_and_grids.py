"""Binding files, mesh files into missing folders, and grid-shaped poses and indexing."""

import numpy as np
import pytest

import lattices as lt


# -- files ---------------------------------------------------------------------------

def test_binding_save_and_load_agree_on_the_name(tmp_path):
    points = np.random.default_rng(0).uniform(0, 1, (30, 3))
    lattice = lt.Parallelepiped.around(points, shape=(3, 3, 3))
    binding = lattice.bind(points)
    for name in ("x.bin", "plain", "y.npz"):
        binding.save(tmp_path / name)
        assert (tmp_path / name).is_file()
        loaded = lt.Binding.load(str(tmp_path / name))
        pose = lattice.rest + 0.1
        np.testing.assert_array_equal(lattice.deform(loaded, pose), lattice.deform(binding, pose))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain", "x.bin", "y.npz"]


def test_missing_files_and_folders_are_input_errors_naming_path(tmp_path):
    binding = lt.Twist("z", 1.0).bind([[0.0, 0.0, 0.0]])
    with pytest.raises(lt.InputError, match="`path` does not name a file"):
        lt.Binding.load(tmp_path / "missing.npz")
    with pytest.raises(lt.InputError, match="`path` is in a folder that does not exist"):
        binding.save(tmp_path / "no" / "such" / "b.npz")
    mesh = lt.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    for suffix in (".ply", ".off"):
        with pytest.raises(lt.InputError, match="`path` is in a folder that does not exist") as error:
            lt.save_mesh(tmp_path / "absent" / f"tri{suffix}", mesh)
        assert "\n" not in str(error.value)


# -- grids -----------------------------------------------------------------------------

@pytest.mark.parametrize("shape, basis", [((3, 4, 5), "bernstein"), ((5, 4, 6), "bspline"), ((4, 3), "bernstein")])
def test_grid_poses_equal_their_flattened_form(shape, basis):
    rng = np.random.default_rng(2)
    dim = len(shape)
    points = rng.uniform(0, 1, (200, dim))
    lattice = lt.Parallelepiped.around(points, shape=shape, basis=basis)
    assert lattice.grid_shape == shape
    flat = lattice.rest + rng.normal(0, 0.05, lattice.rest.shape)
    grid = flat.reshape(*shape, dim)
    binding = lattice.bind(points)
    np.testing.assert_array_equal(lattice.deform(binding, grid), lattice.deform(binding, flat))
    np.testing.assert_array_equal(lattice(points, grid), lattice(points, flat))
    before = flat.copy()
    view = lattice.grid(flat)
    assert view.shape == (*shape, dim)
    view[(1,) * dim] += 1.0                                    # editing the grid edits the pose
    changed = np.flatnonzero(np.any(flat != before, axis=1))
    assert changed.tolist() == [lattice.index(*(1,) * dim)] == [int(np.ravel_multi_index((1,) * dim, shape))]


def test_index_is_the_documented_c_order_and_names_the_control_there():
    origin, axes, shape = np.array([1.0, -2.0, 0.5]), np.diag([2.0, 3.0, 4.0]), (3, 4, 5)
    lattice = lt.Parallelepiped(origin, axes, shape)
    for i, j, k in [(0, 0, 0), (2, 3, 4), (1, 2, 3), (2, 0, 1)]:
        row = lattice.index(i, j, k)
        assert row == (i * shape[1] + j) * shape[2] + k
        expected = origin + i / 2 * axes[0] + j / 3 * axes[1] + k / 4 * axes[2]    # the Bernstein rest grid
        np.testing.assert_allclose(lattice.rest[row], expected, atol=1e-12)
        np.testing.assert_array_equal(lattice.grid()[i, j, k], lattice.rest[row])
    assert lattice.index(-1, -1, -1) == lattice.n_controls - 1
    for bad in [(3, 0, 0), (0, 0), (0.5, 0, 0)]:
        with pytest.raises(lt.InputError, match="`position`"):
            lattice.index(*bad)
    with pytest.raises(lt.InputError, match="shape"):
        lattice.deform(lattice.bind([[1.5, 0.0, 2.0]]), np.zeros((3, 4, 4, 3)))


def test_extended_boxes_and_edited_lattices_index_like_their_grid():
    box = lt.Parallelepiped([0, 0, 0], np.eye(3), (4, 4, 4))
    edited = lt.Extended.from_edited(box, box.rest)
    block = lt.Extended.box([0, 0, 0], np.eye(3), cells=(2, 1, 1), degree=2)
    assert edited.grid_shape == (4, 4, 4) and block.grid_shape == (5, 3, 3)
    assert edited.index(1, 2, 3) == box.index(1, 2, 3)
    np.testing.assert_allclose(block.rest[block.index(4, 2, 1)], [1.0, 1.0, 0.5], atol=1e-12)
    points = np.random.default_rng(3).uniform(0.1, 0.9, (50, 3))
    pose = edited.rest + 0.02 * np.random.default_rng(4).normal(size=edited.rest.shape)
    binding = edited.bind(points)
    np.testing.assert_array_equal(edited.deform(binding, pose.reshape(4, 4, 4, 3)), edited.deform(binding, pose))


@pytest.mark.parametrize("sectors, layers", [(4, 1), (5, 2)])
def test_cylinder_sector_ring_layer_indexing(sectors, layers):
    center, radius, height = np.array([0.5, -1.0, 2.0]), 1.5, 3.0
    lattice = lt.Extended.cylinder(center, [0, 0, 1], radius, height, sectors=sectors, layers=layers)
    assert lattice.grid_shape == (3 * sectors, 4, 3 * layers + 1)
    start = lattice.rest[lattice.index(0, 3, 0)] - center
    angle0 = np.arctan2(start[1], start[0])
    for q in range(sectors):
        for ring in range(4):
            for level in range(3 * layers + 1):
                p = lattice.rest[lattice.index(3 * q, ring, level)] - center
                # Straight radial lines at the wedge boundaries: ring / 3 of the radius, at angle 2 pi q / sectors.
                np.testing.assert_allclose(np.hypot(p[0], p[1]), ring / 3 * radius, atol=1e-12)
                np.testing.assert_allclose(p[2], level / (3 * layers) * height, atol=1e-12)
                if ring:
                    turn = (np.arctan2(p[1], p[0]) - angle0 - 2 * np.pi * q / sectors + np.pi) % (2 * np.pi) - np.pi
                    assert abs(turn) < 1e-9
    # Ring 0 is the one axis control per height, shared by every sector.
    assert len({lattice.index(a, 0, 2) for a in range(3 * sectors)}) == 1
    # The grid is periodic around the axis: every control appears, a grid pose round-trips.
    pose = lattice.rest + 0.01 * np.random.default_rng(5).normal(size=lattice.rest.shape)
    np.testing.assert_array_equal(lattice.check_pose(lattice.grid(pose)), pose)
    points = center + np.random.default_rng(6).uniform(-0.8, 0.8, (40, 3)) * [1, 1, 0] + [0, 0, 1.0]
    binding = lattice.bind(points)
    np.testing.assert_array_equal(lattice.deform(binding, lattice.grid(pose)), lattice.deform(binding, pose))
    torn = lattice.grid(pose)
    torn[1, 0, 0] += 0.1                                    # one copy of a shared axis control moved alone
    with pytest.raises(lt.InputError, match="share one control"):
        lattice.check_pose(torn)


def test_prism_sectors_start_at_the_base_vertices():
    base = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    lattice = lt.Extended.prism(base, [0.0, 0.0, 1.5], layers=2)
    assert lattice.grid_shape == (12, 4, 7)
    for q, vertex in enumerate(base):
        np.testing.assert_allclose(lattice.rest[lattice.index(3 * q, 3, 0)], vertex, atol=1e-12)
        np.testing.assert_allclose(lattice.rest[lattice.index(3 * q, 3, 6)], vertex + [0, 0, 1.5], atol=1e-12)
    np.testing.assert_allclose(lattice.rest[lattice.index(0, 0, 3)], [1.0, 0.5, 0.75], atol=1e-12)


def test_deformers_without_a_grid_say_so():
    corners = np.stack(np.meshgrid([0.0, 1.0], [0.0, 1.0], [0.0, 1.0], indexing="ij"), axis=-1).reshape(-1, 3)
    lattice = lt.Extended.from_cells(corners, np.arange(8).reshape(1, 2, 2, 2))
    assert lattice.grid_shape is None
    with pytest.raises(lt.InputError, match="not on a grid"):
        lattice.index(0, 0, 0)
