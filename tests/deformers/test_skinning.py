"""Linear blend skinning: partition of unity, rigid bones, forward kinematics, the collapsing elbow."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lattices as lt
from lattices.errors import DegenerateError, InputError

JOINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])


def chain():
    return lt.LinearBlendSkinning(np.stack([JOINTS[:-1], JOINTS[1:]], axis=1), exponent=3.0, bones_per_point=2)


def points(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([0.0, -0.4, -0.4], [3.0, 0.4, 0.4], (n, 3))


def test_weights_are_a_partition_of_unity_and_nearest_bone_dominates():
    skin = chain()
    P = points()
    W = skin.weights(P).toarray()
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-12)
    assert (W >= 0).all() and ((W > 0).sum(axis=1) <= 2).all()
    # Independent oracle: distance to each bone along x (the bones are on the x axis).
    closest = np.clip(P[:, :1], JOINTS[:-1, 0], JOINTS[1:, 0])
    distance = np.hypot(P[:, :1] - closest, np.hypot(P[:, 1], P[:, 2])[:, None])
    assert (W.argmax(axis=1) == distance.argmin(axis=1)).all()


def test_rest_is_identity_and_a_common_rigid_motion_is_exact():
    skin = chain()
    P = points()
    binding = skin.bind(P)
    np.testing.assert_allclose(skin.deform(binding, skin.rest), P, atol=1e-12)
    R = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
    pose = np.tile(np.hstack([R, [[0.5], [-1.0], [2.0]]]), (3, 1, 1))
    np.testing.assert_allclose(skin.deform(binding, pose), P @ R.T + [0.5, -1.0, 2.0], atol=1e-12)


def test_points_on_a_bone_follow_it_rigidly():
    skin = chain()
    on_last = np.array([[2.2, 0.0, 0.0], [2.9, 0.0, 0.0]])
    pose = lt.chain_transforms(JOINTS, [np.eye(3), np.eye(3), Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix()])
    np.testing.assert_allclose(skin(on_last, pose), [[2.0, 0.2, 0.0], [2.0, 0.9, 0.0]], atol=1e-12)


def test_chain_transforms_compose_parent_turns():
    quarter = Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix()
    T = lt.chain_transforms(JOINTS, [quarter, quarter, np.eye(3)])
    tips = np.einsum("bij,bj->bi", T[:, :, :3], JOINTS[1:]) + T[:, :, 3]
    # The first joint turns everything by 90 degrees, the second by 90 more: the chain folds back.
    np.testing.assert_allclose(tips, [[0.0, 1.0, 0.0], [-1.0, 1.0, 0.0], [-2.0, 1.0, 0.0]], atol=1e-12)


def test_a_bent_joint_loses_volume_between_the_bones():
    """The collapsing elbow: a point beside the joint moves towards the bones' blend, off the circle."""
    skin = lt.LinearBlendSkinning([JOINTS[:2], JOINTS[1:3]], exponent=2.0)
    beside = np.array([[1.0, 0.3, 0.0]])           # equidistant from both bones: weights 1/2, 1/2
    pose = lt.chain_transforms(JOINTS[:3], [np.eye(3), Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix()])
    moved = skin(beside, pose)
    # Each bone alone would keep it at 0.3 from the joint; the blend of the two images is closer.
    assert np.linalg.norm(moved - JOINTS[1]) == pytest.approx(0.3 * np.cos(np.pi / 4))


def test_binding_round_trips(tmp_path):
    skin = chain()
    binding = skin.bind(points(50))
    binding.save(tmp_path / "b.npz")
    pose = lt.chain_transforms(JOINTS, Rotation.from_rotvec([[0, 0, 0.3], [0, 0.2, 0], [0.1, 0, 0]]).as_matrix())
    np.testing.assert_array_equal(skin.deform(lt.Binding.load(tmp_path / "b.npz"), pose), skin.deform(binding, pose))


def test_bad_input_is_refused():
    with pytest.raises(DegenerateError, match="bones"):
        lt.LinearBlendSkinning([[[0, 0, 0], [0, 0, 0]]])
    with pytest.raises(InputError, match="bones_per_point"):
        lt.LinearBlendSkinning([[[0, 0, 0], [1, 0, 0]]], bones_per_point=0)
    with pytest.raises(InputError, match="exponent"):
        lt.LinearBlendSkinning([[[0, 0, 0], [1, 0, 0]]], exponent=-1)
    with pytest.raises(InputError, match="pose"):
        chain().deform(chain().bind(points(5)), np.zeros((2, 3, 4)))


def test_the_old_names_of_the_parameters_are_gone():
    for old in ({"power": 3.0}, {"influences": 1}):
        with pytest.raises(TypeError, match=next(iter(old))):
            lt.LinearBlendSkinning(np.stack([JOINTS[:-1], JOINTS[1:]], axis=1), **old)


def test_one_bone_works_with_the_default_and_more_bones_per_point_are_clamped():
    bone = [[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]
    P = points(30)
    pose = np.hstack([Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix(), [[0.1], [0.2], [0.3]]])[None]
    rigid = P @ pose[0, :, :3].T + pose[0, :, 3]
    for skin in (lt.LinearBlendSkinning(bone), lt.LinearBlendSkinning(bone, bones_per_point=7)):
        np.testing.assert_array_equal(skin.weights(P).toarray(), np.ones((30, 1)))
        np.testing.assert_allclose(skin(P, pose), rigid, atol=1e-12)
    assert lt.LinearBlendSkinning(bone, bones_per_point=7).bones_per_point == 7     # as given, used as 1


def test_deformation_is_linear_in_the_pose_displacement():
    """Not a LinearDeformer (its pose is transforms), but linear all the same: displacements add."""
    skin = chain()
    binding = skin.bind(points())
    P = binding.points
    rng = np.random.default_rng(1)
    first, second = rng.normal(0.0, 0.1, skin.rest.shape), rng.normal(0.0, 0.1, skin.rest.shape)

    def moved(delta):
        return skin.deform(binding, skin.rest + delta) - P

    np.testing.assert_allclose(moved(first + second), moved(first) + moved(second), atol=1e-12)
    np.testing.assert_allclose(moved(2.5 * first), 2.5 * moved(first), atol=1e-12)
    assert not isinstance(skin, lt.LinearDeformer)


def test_declared_parameters_freeze_and_rebuild_it_bit_for_bit():
    skin = chain()
    assert repr(skin) == "LinearBlendSkinning(bones=<(3, 2, 3) float64 array>, exponent=3)"
    assert skin.to_params()["bones_per_point"] == 2 and skin.exponent == 3.0
    with pytest.raises(AttributeError, match="immutable"):
        skin.exponent = 1.0
    again = lt.LinearBlendSkinning.from_params(skin.to_params())
    assert again == skin and again.fingerprint == skin.fingerprint
    pose = lt.chain_transforms(JOINTS, Rotation.from_rotvec([[0, 0, 0.3], [0, 0.2, 0], [0.1, 0, 0]]).as_matrix())
    P = points(60)
    assert np.array_equal(again(P, pose), skin(P, pose))
    assert lt.LinearBlendSkinning(skin.bones, exponent=2.0).fingerprint != skin.fingerprint
