"""Blends of overlapping deformers: the three modes against their definitions."""

import numpy as np
import pytest

import lattices as lt
from lattices.analysis import boundary_continuity, jumps
from lattices.analysis.blend import MODES
from lattices.errors import InputError


def _pair(**options):
    left = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3, **options)
    right = lt.Parallelepiped([0.6, 0.1, 0], np.eye(3), shape=3, **options)
    return left, right


def _points(n=300, seed=0):
    return np.random.default_rng(seed).uniform(-0.1, 1.7, (n, 3)) * [1.0, 0.7, 0.7]


def _pose(deformer, seed=1):
    return deformer.rest + np.random.default_rng(seed).normal(0, 0.05, deformer.rest.shape)


@pytest.mark.parametrize("mode", MODES)
def test_identity_at_rest_and_unchanged_outside(mode):
    both = lt.blend(_pair(), mode=mode)
    points = _points()
    b = both.bind(points)
    np.testing.assert_allclose(both.deform(b, both.rest), points, atol=1e-12)
    moved = both.deform(b, _pose(both))
    np.testing.assert_array_equal(moved[~b.inside], points[~b.inside])
    assert np.abs(moved - points)[b.inside].max() > 1e-3


def test_additive_is_the_sum_of_displacements():
    left, right = _pair()
    both = lt.blend([left, right], mode="additive")
    points, pose = _points(), _pose(both)
    p_left, p_right = both.split(pose)
    expected = points + (left(points, p_left) - points) + (right(points, p_right) - points)
    np.testing.assert_allclose(both(points, pose), expected, atol=1e-12)
    b = both.bind(points)
    np.testing.assert_allclose(both.deform(b, pose), points + b.weights @ (pose - both.rest), atol=1e-12)


def test_compose_binds_each_to_the_previous_output():
    left, right = _pair()
    both = lt.blend([left, right], mode="compose")
    points, pose = _points(), _pose(both)
    p_left, p_right = both.split(pose)
    np.testing.assert_allclose(both(points, pose), right(left(points, p_left), p_right), atol=1e-12)
    reverse = lt.blend([right, left], mode="compose")
    swapped = np.concatenate([p_right, p_left])
    assert np.abs(reverse(points, swapped) - both(points, pose)).max() > 1e-4    # order matters


def test_normalized_is_a_partition_of_unity_in_overlaps():
    both = lt.blend(_pair(), mode="normalized")
    points = _points(2000)
    weights = both.influence(points)
    coefficients = both.coefficients(points)
    overlap = weights.sum(axis=1) >= 1.0
    assert overlap.sum() > 100 and (weights > 0).all(axis=1).sum() > 50
    np.testing.assert_allclose(coefficients[overlap].sum(axis=1), 1.0, atol=1e-12)
    assert (coefficients.sum(axis=1) <= 1.0 + 1e-12).all()
    # A common translation of every lattice moves overlap points by exactly that translation.
    shift = np.array([0.02, -0.03, 0.05])
    moved = both(points, both.rest + shift)
    np.testing.assert_allclose(moved[overlap], points[overlap] + shift, atol=1e-12)


def test_normalized_seam_is_smooth_where_additive_jumps():
    left, right = _pair()
    pose = _pose(lt.blend([left, right]))
    results = {}
    for mode in ("additive", "normalized"):
        results[mode] = boundary_continuity(lt.blend([left, right], mode=mode), pose, count=80).summary()
    assert results["additive"]["e0_max"] > 1e-3
    assert results["additive"]["e1_max"] > 1e-2
    assert results["normalized"]["e0_max"] < 1e-8 and results["normalized"]["e1_max"] < 1e-3


def test_blend_with_a_non_linear_deformer_round_trips(tmp_path):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    both = lt.blend([lattice, lt.Twist("z", 0.0)], mode="additive")
    points = _points(50)
    b = both.bind(points)
    pose = (_pose(lattice), {"rate": 0.5})
    expected = points + (lattice(points, pose[0]) - points) + (lt.Twist("z", 0.0)(points, pose[1]) - points)
    np.testing.assert_allclose(both.deform(b, pose), expected, atol=1e-12)
    b.save(tmp_path / "blend.npz")
    np.testing.assert_array_equal(both.deform(lt.Binding.load(tmp_path / "blend.npz"), pose), both.deform(b, pose))


def test_seams_of_a_compose_blend_match_the_lattice_alone_outside_the_other():
    left, right = _pair()
    both = lt.blend([left, right], mode="compose")
    pose = np.concatenate([_pose(left), right.rest])
    points = np.array([[0.0, 0.5, 0.5]])                 # on the left face, outside `right`
    normals = np.array([[-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(jumps(both, pose, points, normals).e0 * both_size(both) / both_size(left),
                               jumps(left, pose[:27], points, normals).e0, rtol=1e-6)


def both_size(deformer):
    return np.linalg.norm(np.ptp(deformer.rest, axis=0))


def test_bad_blends():
    left, right = _pair()
    with pytest.raises(InputError, match="mode"):
        lt.blend([left, right], mode="max")
    with pytest.raises(InputError, match="deformers"):
        lt.blend([])
    with pytest.raises(InputError, match="dimension"):
        lt.blend([left, lt.Parallelepiped([0, 0], np.eye(2), shape=2)])
    with pytest.raises(InputError, match="pose"):
        lt.blend([left, right]).deform(lt.blend([left, right]).bind(_points(3)), left.rest)
    with pytest.raises(InputError, match="influence"):
        lt.blend([left, right], influence=[None])
    with pytest.raises(InputError, match="influence"):
        lt.blend([left, right], influence=[None, "box"])
    with pytest.raises(InputError, match="width"):
        lt.blend([left, right], width=0.75)


@pytest.mark.parametrize("mode", MODES)
def test_a_blend_is_immutable_and_rebuilds_from_its_parameters_bit_for_bit(mode):
    left, right = _pair()
    both = lt.blend([left, lt.Extended.box([0.6, 0.1, 0.0], np.eye(3)), right], mode=mode, width=0.2)
    with pytest.raises(AttributeError, match="immutable"):
        both.width = 0.1
    again = type(both).from_params(both.to_params())
    loaded = lt.rig.from_json(lt.rig.to_json([both]))[0][0]
    points, pose = _points(), _pose(both)
    binding = both.bind(points)
    for rebuilt in (again, loaded):
        assert rebuilt == both and rebuilt.fingerprint == both.fingerprint
        assert np.array_equal(rebuilt.deform(binding, pose), both.deform(binding, pose))


def test_a_rig_refuses_influence_functions_by_name():
    left, right = _pair()
    both = lt.blend([left, right], influence=[lt.analysis.box_influence(left), None])
    assert type(both).from_params(both.to_params()).fingerprint == both.fingerprint
    with pytest.raises(InputError, match="influence.*function.*data only"):
        lt.rig.to_json([both])


def test_the_smooth_influence_comes_from_the_parameter_box_a_lattice_offers():
    """Any deformer with `local_coordinates` and a (dim, 2) `region` gets the C2 bump; others `inside`."""
    from lattices.analysis.blend import has_parameter_box, lattice_influence

    left, right = _pair()
    cage = lt.Extended.box([0.6, 0.1, 0.0], np.eye(3))
    assert has_parameter_box(left) and not has_parameter_box(cage)
    both = lt.blend([left, cage], width=0.3)
    points = _points()
    weights = both.influence(points)
    np.testing.assert_array_equal(weights[:, 0], lattice_influence(left, points, 0.3))
    np.testing.assert_array_equal(weights[:, 1], cage.bind(points).inside.astype(float))
