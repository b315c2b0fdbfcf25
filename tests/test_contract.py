"""The deformer contract, checked for every registered back-end (through `around`)
and every other deformer listed in `contract_cases.OTHERS`."""

import copy

import numpy as np
import pytest

import lattices as lt
from contract_cases import cases

ROUND_OFF = 1e-9
NAMES = list(lt.available_backends())
CASES = cases()


def _points(seed=0, n=1500):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * [1.0, 0.6, 0.8]


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    """(deformer, points, binding, random_pose(seed), bad_poses)."""
    spec = CASES[request.param]
    points = _points()
    deformer = spec.build(points)
    return (deformer, points, deformer.bind(points),
            lambda seed: spec.random_pose(deformer, np.random.default_rng(seed)), spec.bad_poses(deformer))


def _assert_same(a, b):
    """Equal nested poses (arrays, dicts of arrays, tuples of poses)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same(x, y)
    else:
        np.testing.assert_array_equal(a, b)


def test_registry_is_ordered_and_starts_with_the_foundation():
    assert NAMES[0] == "parallelepiped"
    assert all(lt.available_backends()[name].name == name for name in NAMES)


def test_identity_at_rest_inside_and_outside(case):
    deformer, points, binding, _, _ = case
    assert binding.inside.any()
    np.testing.assert_allclose(deformer.deform(binding, deformer.rest), points, atol=ROUND_OFF, rtol=0)
    far = points * 3.0
    np.testing.assert_allclose(deformer(far, deformer.rest), far, atol=ROUND_OFF, rtol=0)


def test_a_pose_moves_points_finitely_and_deterministically(case):
    deformer, points, binding, random_pose, _ = case
    pose = random_pose(1)
    first, second = deformer.deform(binding, pose), deformer.deform(binding, pose)
    assert np.isfinite(first).all()
    np.testing.assert_array_equal(first, second)
    assert np.abs(first - points)[binding.inside].max() > 1e-4
    np.testing.assert_array_equal(first[~binding.inside], points[~binding.inside])


def test_displacement_form_matches_the_weight_matrix(case):
    deformer, points, binding, random_pose, _ = case
    if not isinstance(deformer, lt.LinearDeformer):
        pytest.skip("not a linear deformer")
    pose = random_pose(2)
    weights = binding.weights
    assert weights.shape == (len(points), deformer.n_controls)
    np.testing.assert_allclose(deformer.deform(binding, pose), points + weights @ (pose - deformer.rest), atol=1e-12)
    assert weights[~binding.inside].nnz == 0 or np.abs(weights[~binding.inside]).max() == 0


def test_inputs_are_not_modified(case):
    deformer, points, _, random_pose, _ = case
    rest = copy.deepcopy(deformer.rest)
    pose = random_pose(4)
    points_copy, pose_copy = points.copy(), copy.deepcopy(pose)
    deformer(points, pose)
    np.testing.assert_array_equal(points, points_copy)
    _assert_same(pose, pose_copy)
    _assert_same(deformer.rest, rest)


def test_bad_points_and_poses_are_refused(case):
    deformer, points, binding, _, bad_poses = case
    nan = points.copy()
    nan[3, 0] = np.nan
    with pytest.raises(ValueError, match="points"):
        deformer.bind(nan)
    with pytest.raises(ValueError, match="points"):
        deformer.bind(points[:0])
    assert bad_poses
    for bad in bad_poses:
        with pytest.raises(ValueError):
            deformer.deform(binding, bad)


def test_bindings_round_trip_through_a_file(case, tmp_path):
    deformer, points, binding, random_pose, _ = case
    path = tmp_path / "binding.npz"
    binding.save(path)
    loaded = lt.Binding.load(path)
    pose = random_pose(3)
    np.testing.assert_array_equal(deformer.deform(loaded, pose), deformer.deform(binding, pose))


def test_create_builds_by_name_and_unknown_names_list_the_valid_ones():
    lattice = lt.create("parallelepiped", origin=[0, 0, 0], axes=np.eye(3), shape=(3, 3, 3))
    assert isinstance(lattice, lt.Parallelepiped)
    with pytest.raises(ValueError, match="parallelepiped") as error:
        lt.create("no-such-lattice")
    assert isinstance(error.value, lt.UnknownNameError)
