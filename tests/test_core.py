"""The contract's base classes, the registry, validators and the public namespace."""

import importlib
import pkgutil
import types

import numpy as np
import pytest
import scipy.sparse as sp

import lattices as lt
from lattices import errors


class Shift(lt.LinearDeformer):
    """A one-control deformer that translates every point: a minimal linear deformer."""

    dim = 3

    @property
    def rest(self):
        return np.zeros((1, 3))

    def _bind(self, points):
        return self._linear_binding(points, np.ones(len(points), bool), weights=sp.csr_matrix(np.ones((len(points), 1))))


def test_the_default_linear_deform_is_the_displacement_form():
    points = np.random.default_rng(0).normal(size=(10, 3))
    shift = Shift()
    np.testing.assert_allclose(shift(points, [[1.0, 2.0, 3.0]]), points + [1, 2, 3])
    np.testing.assert_array_equal(shift(points), points)


def test_bindings_are_frozen_and_saved_with_their_weights(tmp_path):
    points = np.random.default_rng(1).normal(size=(10, 3))
    shift = Shift()
    binding = shift.bind(points)
    with pytest.raises(AttributeError):
        binding.points = points
    with pytest.raises(ValueError):
        binding.points[0, 0] = 1.0
    assert binding.points is not points
    binding.save(tmp_path / "b.npz")
    loaded = lt.Binding.load(tmp_path / "b.npz")
    assert isinstance(loaded, lt.LinearBinding)
    np.testing.assert_array_equal(loaded.weights.toarray(), binding.weights.toarray())
    np.testing.assert_allclose(shift.deform(loaded, [[1.0, 0, 0]]), points + [1, 0, 0])


def test_a_binding_from_another_deformer_is_refused():
    points = np.zeros((4, 3)) + 0.5
    a = lt.Parallelepiped([0, 0, 0], np.eye(3), (3, 3, 3))
    b = lt.Parallelepiped([0, 0, 0], 2 * np.eye(3), (3, 3, 3))
    with pytest.raises(ValueError, match="binding"):
        b.deform(a.bind(points), b.rest)
    same = lt.Parallelepiped([0, 0, 0], np.eye(3), (3, 3, 3))
    np.testing.assert_array_equal(same.deform(a.bind(points), same.rest), points)


def test_the_backends_subpackage_is_not_shadowed_by_the_registry():
    import lattices.backends.parallelepiped

    assert isinstance(lt.backends, types.ModuleType) and lt.backends.__name__ == "lattices.backends"
    assert lattices.backends.parallelepiped.Parallelepiped is lt.Parallelepiped
    assert lattices.backends.parallelepiped.__name__ == "lattices.backends.parallelepiped"
    assert "backends" in dir(lt) and callable(lt.available_backends)


def test_the_registry_survives_importing_every_submodule():
    for module in pkgutil.walk_packages(lt.__path__, "lattices."):
        if module.name != "lattices.__main__":
            importlib.import_module(module.name)
    assert isinstance(lt.backends, types.ModuleType)
    assert list(lt.available_backends()) == ["parallelepiped", "extended", "tetrahedral", "catmull_clark", "dirichlet"]
    assert all(cls.name == name for name, cls in lt.available_backends().items())


def test_backend_names_are_lower_case_words_joined_by_underscores():
    from lattices.backends import register

    with pytest.raises(ValueError, match="underscores"):
        register("catmull-clark")
    with pytest.raises(lt.UnknownNameError, match="'catmull_clark'"):
        lt.create("catmull-clark")


def test_public_names_exist_and_are_sorted():
    assert list(lt.__all__) == sorted(lt.__all__)
    for name in lt.__all__:
        assert hasattr(lt, name), name


@pytest.mark.parametrize("call,message", [
    (lambda: errors.as_points(np.zeros((3, 4))), r"\(n, 3\)"),
    (lambda: errors.as_points([[0, 0, np.nan]], name="vertices"), "vertices"),
    (lambda: errors.as_array(np.zeros(3), "pose", shape=(None, 3)), r"pose.*\(n, 3\)"),
    (lambda: errors.as_array([[0, 1.5, 2]], "faces", dtype=np.int64), r"faces.*integers.*1\.5"),
    (lambda: errors.as_array([[0, np.nan, 2]], "faces", dtype=np.int64), r"faces.*integers.*nan"),
    (lambda: lt.Mesh(np.eye(3), [[0, 1, 2.5]]), r"faces.*integers"),
    (lambda: errors.as_positive(-1, "radius"), "radius"),
    (lambda: errors.as_positive(float("nan"), "radius"), "radius"),
    (lambda: errors.as_shape((2, 1, 2), "shape", 3), "shape"),
    (lambda: errors.check_choice("x", "basis", ("a", "b")), "'a', 'b'"),
])
def test_validators_name_the_argument(call, message):
    with pytest.raises(errors.InputError, match=message):
        call()


def test_validators_copy_their_input():
    points = np.zeros((2, 3))
    checked = errors.as_points(points)
    checked[0, 0] = 1.0
    assert points[0, 0] == 0.0


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("layout", ["C", "F", "strided"])
def test_large_point_arrays_take_the_compiled_check_with_the_same_answers(dtype, layout):
    from lattices.geometry.points import FAST_COPY, checked_points

    n = FAST_COPY + 1000
    rng = np.random.default_rng(0)
    base = rng.normal(size=(n, 6)).astype(dtype)
    points = {"C": np.ascontiguousarray(base[:, :3]), "F": np.asfortranarray(base[:, :3]), "strided": base[:, ::2]}[layout]
    checked = checked_points(points, float32=True)
    assert checked.dtype == dtype and checked.flags.c_contiguous
    assert np.array_equal(checked, points) and not np.shares_memory(checked, points)
    assert np.array_equal(checked, errors.as_points(points, float32=True))
    for row in (0, n // 2, n - 1):
        bad = points.copy()
        bad[row, 1] = np.nan
        if row < n - 1:
            bad[n - 1, 2] = np.inf                      # a later bad row is not the one reported
        for check in (checked_points, errors.as_points):
            with pytest.raises(errors.InputError, match=rf"`points` must be finite, row {row} is "):
                check(bad, float32=True)
