"""What every deformer inherits from the base: mesh-aware calls, a readable
repr, read-only rest poses, clear binding mismatches and pictures.  Runs over
the same cases as the contract suite (`contract_cases.cases`)."""

import numpy as np
import pytest
import pyvista as pv

import lattices as lt
from contract_cases import cases
from lattices import viz

CASES = cases()
ROUND_OFF = 1e-12


def _solid():
    """A tetrahedral and hexahedral grid in the box the contract cases are built around, with point data."""
    grid = pv.ImageData(dimensions=(4, 3, 3), spacing=(0.5, 0.4, 0.5), origin=(-0.75, -0.4, -0.5))
    hexes = grid.cast_to_unstructured_grid()
    hexes.point_data["label"] = np.arange(hexes.n_points)
    return hexes


def _surface():
    sphere = pv.Sphere(radius=0.5, theta_resolution=12, phi_resolution=8)
    sphere.point_data["label"] = np.arange(sphere.n_points)
    return sphere


class Holder:
    """A stand-in for another library's mesh type: ``vertices``, ``faces`` and ``copy``."""

    def __init__(self, vertices, faces):
        self.vertices, self.faces = vertices, faces

    def copy(self):
        return Holder(self.vertices.copy(), self.faces.copy())


@pytest.fixture(scope="module", params=list(CASES))
def built(request):
    surface = _surface()
    points = np.vstack([np.asarray(surface.points), np.asarray(_solid().points)])
    spec = CASES[request.param]
    deformer = spec.build(points)
    return deformer, spec.random_pose(deformer, np.random.default_rng(0))


def test_mesh_aware_calls_return_the_same_type_faces_and_point_data(built):
    deformer, pose = built
    surface, solid = _surface(), _solid()
    mesh = lt.Mesh.from_pyvista(surface)
    for given in (mesh, surface, solid, Holder(mesh.vertices.copy(), mesh.faces.copy())):
        before = given.copy() if not isinstance(given, lt.Mesh) else given
        points = np.array(given.vertices if hasattr(given, "vertices") else given.points)
        expected = deformer(points, pose)
        out = deformer(given, pose)
        assert type(out) is type(given)
        if isinstance(given, pv.DataSet):
            assert out.n_cells == given.n_cells and np.array_equal(out.celltypes if hasattr(out, "celltypes")
                                                                   else out.faces, given.celltypes
                                                                   if hasattr(given, "celltypes") else given.faces)
            np.testing.assert_array_equal(out.point_data["label"], given.point_data["label"])
            np.testing.assert_allclose(out.points, expected, atol=ROUND_OFF)
            np.testing.assert_array_equal(given.points, before.points)       # the input is untouched
        else:
            np.testing.assert_array_equal(out.faces, given.faces)
            np.testing.assert_allclose(out.vertices, expected, atol=ROUND_OFF)
            np.testing.assert_array_equal(given.vertices, before.vertices)
        binding = deformer.bind(given)
        np.testing.assert_allclose(deformer.deform(binding, pose), expected, atol=ROUND_OFF)


def test_complex_points_are_refused(built):
    deformer, _ = built
    with pytest.raises(lt.InputError, match="complex"):
        deformer.bind(np.ones((4, 3)) * (1 + 1j))


def test_ragged_points_and_poses_are_refused_with_the_argument_named(built):
    deformer, _ = built
    with pytest.raises(lt.InputError, match="`points`"):
        deformer.bind([[0.0, 0.0, 0.0], [1.0]])
    with pytest.raises(lt.InputError):
        deformer.check_pose([None, []])


def test_repr_shows_the_class_and_its_parameters(built):
    deformer, _ = built
    text = repr(deformer)
    assert text.startswith(f"{type(deformer).__name__}(") and text.endswith(")") and " at 0x" not in text
    required = [p.name for p in type(deformer).parameters if p.required]
    assert all(f"{name}=" in text for name in required)
    binding = deformer.bind(np.zeros((2, 3)))
    assert f"kind={type(deformer).__name__!r}" in repr(binding) and "n_points=2" in repr(binding)


def test_array_rest_poses_are_read_only_and_say_how_to_move(built):
    deformer, _ = built
    rest = deformer.rest
    if not isinstance(rest, np.ndarray):
        pytest.skip("a pose of parameters")
    for write in (lambda r: r.__setitem__(0, 0.0), lambda r: r.__iadd__(1.0), lambda r: r[0].__imul__(2.0)):
        with pytest.raises(ValueError, match="immutable.*rest.copy()"):
            write(deformer.rest)
    pose = deformer.rest.copy()
    pose[0] += 1.0                                  # a copy is a plain, writable pose
    assert type(pose) is np.ndarray and type(deformer.rest + 1.0) is np.ndarray
    assert not np.array_equal(pose, deformer.rest)


def test_a_binding_of_another_deformer_of_the_same_class_says_what_differs():
    points = np.random.default_rng(1).uniform(-1, 1, (20, 3))
    first = lt.Parallelepiped.around(points, shape=(4, 4, 4))
    second = lt.Parallelepiped.around(points, shape=(4, 4, 5))
    with pytest.raises(lt.InputError, match="another Parallelepiped whose rest state or parameters differ"):
        second.deform(first.bind(points))
    with pytest.raises(lt.InputError, match=r"different deformer \(Parallelepiped, not Twist\)"):
        lt.Twist("z", 1.0).deform(first.bind(points))


def test_every_deformer_has_a_picture(built, tmp_path):
    deformer, pose = built
    mesh = lt.Mesh.from_pyvista(_surface())
    path = viz.before_after(tmp_path / "picture.png", mesh, deformer(mesh, pose), deformer, pose,
                            window_size=(240, 120), color_by="displacement")
    pixels = np.asarray(pv.read(str(path)).point_data.active_scalars, dtype=np.float64)[:, :3]
    assert (np.abs(pixels - 255).sum(axis=1) > 30).mean() > 0.01        # not blank
