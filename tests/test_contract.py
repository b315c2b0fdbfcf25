"""The deformer contract, checked for every registered back-end through `around`."""

import numpy as np
import pytest

import lattices as lt

ROUND_OFF = 1e-9
NAMES = list(lt.backends())


def _points(seed=0, n=1500):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * [1.0, 0.6, 0.8]


@pytest.fixture(scope="module", params=NAMES)
def case(request):
    points = _points()
    lattice = lt.backends()[request.param].around(points, controls=64)
    return lattice, points, lattice.bind(points)


def test_registry_is_ordered_and_starts_with_the_foundation():
    assert NAMES[0] == "parallelepiped"
    assert all(lt.backends()[name].name == name for name in NAMES)


def test_identity_at_rest_inside_and_outside(case):
    lattice, points, binding = case
    assert binding.inside.any()
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest), points, atol=ROUND_OFF, rtol=0)
    far = points * 3.0
    np.testing.assert_allclose(lattice(far, lattice.rest), far, atol=ROUND_OFF, rtol=0)


def test_a_pose_moves_points_finitely_and_deterministically(case):
    lattice, points, binding = case
    pose = lattice.rest + np.random.default_rng(1).normal(0, 0.05, np.shape(lattice.rest))
    first, second = lattice.deform(binding, pose), lattice.deform(binding, pose)
    assert np.isfinite(first).all()
    np.testing.assert_array_equal(first, second)
    assert np.abs(first - points)[binding.inside].max() > 1e-4
    np.testing.assert_array_equal(first[~binding.inside], points[~binding.inside])


def test_displacement_form_matches_the_weight_matrix(case):
    lattice, points, binding = case
    if not isinstance(lattice, lt.LinearDeformer):
        pytest.skip("not a linear deformer")
    pose = lattice.rest + np.random.default_rng(2).normal(0, 0.05, np.shape(lattice.rest))
    weights = binding.weights
    assert weights.shape == (len(points), lattice.n_controls)
    np.testing.assert_allclose(lattice.deform(binding, pose), points + weights @ (pose - lattice.rest), atol=1e-12)
    assert weights[~binding.inside].nnz == 0 or np.abs(weights[~binding.inside]).max() == 0


def test_inputs_are_not_modified(case):
    lattice, points, _ = case
    rest = np.array(lattice.rest, copy=True)
    pose = rest + 0.01
    points_copy, pose_copy = points.copy(), pose.copy()
    lattice(points, pose)
    np.testing.assert_array_equal(points, points_copy)
    np.testing.assert_array_equal(pose, pose_copy)
    np.testing.assert_array_equal(lattice.rest, rest)


def test_bad_points_and_poses_are_refused(case):
    lattice, points, binding = case
    nan = points.copy()
    nan[3, 0] = np.nan
    with pytest.raises(ValueError, match="points"):
        lattice.bind(nan)
    with pytest.raises(ValueError, match="points"):
        lattice.bind(points[:0])
    with pytest.raises(ValueError, match="pose"):
        lattice.deform(binding, np.asarray(lattice.rest)[:-1])
    with pytest.raises(ValueError, match="pose"):
        lattice.deform(binding, np.full(np.shape(lattice.rest), np.inf))


def test_bindings_round_trip_through_a_file(case, tmp_path):
    lattice, points, binding = case
    path = tmp_path / "binding.npz"
    binding.save(path)
    loaded = lt.Binding.load(path)
    pose = lattice.rest + np.random.default_rng(3).normal(0, 0.05, np.shape(lattice.rest))
    np.testing.assert_array_equal(lattice.deform(loaded, pose), lattice.deform(binding, pose))


def test_create_builds_by_name_and_unknown_names_list_the_valid_ones():
    lattice = lt.create("parallelepiped", origin=[0, 0, 0], axes=np.eye(3), shape=(3, 3, 3))
    assert isinstance(lattice, lt.Parallelepiped)
    with pytest.raises(ValueError, match="parallelepiped") as error:
        lt.create("no-such-lattice")
    assert isinstance(error.value, lt.UnknownNameError)
