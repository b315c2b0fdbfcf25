"""Direct manipulation: exact least-norm solves on the weights, constraints, Gauss-Newton."""

import numpy as np
import pytest

import lattices as lt
from lattices.analysis import signed_volume, solve_pose
from lattices.errors import InputError


def _setup(shape=4, n=200, seed=0):
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=shape)
    points = np.random.default_rng(seed).uniform(0.05, 0.95, (n, 3))
    return lat, points, lat.bind(points)


def test_feasible_targets_are_hit_exactly_with_the_least_norm_change():
    lat, points, b = _setup()
    ids = [3, 17, 40, 99]
    targets = points[ids] + np.random.default_rng(1).normal(0, 0.1, (4, 3))
    start = lat.rest + np.random.default_rng(2).normal(0, 0.02, lat.rest.shape)
    pose, info = solve_pose(lat, b, ids, targets, pose=start, return_info=True)
    np.testing.assert_allclose(lat.deform(b, pose)[ids], targets, atol=1e-12)
    assert info.max_residual < 1e-12 and info.converged and info.iterations == 1
    # Oracle: the dense pseudo-inverse of the chosen rows.
    rows = b.weights.toarray()[ids]
    expected = start + np.linalg.pinv(rows) @ (targets - lat.deform(b, start)[ids])
    np.testing.assert_allclose(pose, expected, atol=1e-12)


def test_infeasible_targets_get_the_least_squares_pose_and_report_the_residual():
    lat, points, b = _setup(shape=2)
    ids = np.arange(40)                                 # 40 targets, 8 controls
    targets = points[ids] + np.random.default_rng(3).normal(0, 0.05, (40, 3))
    pose, info = solve_pose(lat, b, ids, targets, return_info=True)
    rows = b.weights.toarray()[ids]
    expected = lat.rest + np.linalg.lstsq(rows, targets - points[ids], rcond=None)[0]
    np.testing.assert_allclose(pose, expected, atol=1e-10)
    residual = np.linalg.norm(lat.deform(b, expected)[ids] - targets, axis=1)
    np.testing.assert_allclose(info.residual, residual, atol=1e-10)
    assert info.max_residual > 1e-3


def test_regularization_trades_residual_for_a_smaller_change():
    lat, points, b = _setup()
    ids, targets = [5, 6], points[[5, 6]] + [0.0, 0.0, 0.2]
    exact = solve_pose(lat, b, ids, targets)
    damped, info = solve_pose(lat, b, ids, targets, regularization=0.1, return_info=True)
    assert np.linalg.norm(damped - lat.rest) < np.linalg.norm(exact - lat.rest)
    assert info.max_residual > 1e-4
    # Oracle: ridge regression on the chosen rows.
    rows = b.weights.toarray()[ids]
    ridge = np.linalg.solve(rows.T @ rows + 0.1 * np.eye(rows.shape[1]), rows.T @ (targets - points[ids]))
    np.testing.assert_allclose(damped, lat.rest + ridge, atol=1e-9)


def test_fixed_controls_stay_and_targets_are_still_met():
    lat, points, b = _setup()
    fixed = np.arange(0, lat.n_controls, 2)
    ids = [10, 20]
    targets = points[ids] + [0.05, 0.0, -0.05]
    pose = solve_pose(lat, b, ids, targets, fixed=fixed)
    np.testing.assert_array_equal(pose[fixed], lat.rest[fixed])
    np.testing.assert_allclose(lat.deform(b, pose)[ids], targets, atol=1e-10)


def test_kept_points_and_barycentre_stay():
    lat, points, b = _setup()
    ids, keep = [10, 20], [30, 31, 32]
    targets = points[ids] + [0.1, 0.05, 0.0]
    pose, info = solve_pose(lat, b, ids, targets, keep=keep, barycentre=True, return_info=True)
    moved = lat.deform(b, pose)
    np.testing.assert_allclose(moved[ids], targets, atol=1e-8)
    np.testing.assert_allclose(moved[keep], points[keep], atol=1e-8)
    np.testing.assert_allclose(moved.mean(axis=0), points.mean(axis=0), atol=1e-8)
    assert info.constraint_residual < 1e-8
    centre = points.mean(axis=0) + [0.0, 0.0, 0.05]
    moved = lat.deform(b, solve_pose(lat, b, ids, targets, barycentre=centre))
    np.testing.assert_allclose(moved.mean(axis=0), centre, atol=1e-8)


def test_volume_is_preserved_when_asked():
    import pyvista as pv

    sphere = lt.Mesh.from_pyvista(pv.Sphere(radius=0.4, center=(0.5, 0.5, 0.5), theta_resolution=16,
                                            phi_resolution=12).clean())
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=4)
    b = lat.bind(sphere.vertices)
    top = int(np.argmax(sphere.vertices[:, 2]))
    targets = sphere.vertices[[top]] + [0.0, 0.0, 0.25]
    volume0 = signed_volume(sphere.vertices, sphere.faces)
    free = lat.deform(b, solve_pose(lat, b, [top], targets))
    assert abs(signed_volume(free, sphere.faces) / volume0 - 1.0) > 1e-2
    pose, info = solve_pose(lat, b, [top], targets, volume=sphere.faces, return_info=True)
    kept = lat.deform(b, pose)
    assert abs(signed_volume(kept, sphere.faces) / volume0 - 1.0) < 1e-8
    assert abs(info.volume_change) < 1e-8 and info.iterations >= 2
    np.testing.assert_allclose(kept[top], targets[0], atol=1e-6)


def test_gauss_newton_recovers_barr_parameters():
    points = np.random.default_rng(4).uniform(-1, 1, (100, 3))
    bend = lt.Bend(axis="z", toward="x", rate=0.0)
    b = bend.bind(points)
    ids = [1, 2, 3, 4]
    targets = bend.deform(b, {"rate": 0.4})[ids]
    pose, info = solve_pose(bend, b, ids, targets, return_info=True)
    assert pose["rate"] == pytest.approx(0.4, abs=1e-8)
    assert info.max_residual < 1e-9 and info.converged


def test_gauss_newton_on_an_axial_deformer():
    axis = lt.CatmullRom(np.linspace([-1.0, 0, 0], [1.0, 0, 0], 4))
    axial = lt.AxialDeformer(axis, radius=0.6)
    points = np.random.default_rng(5).uniform(-0.8, 0.8, (40, 3)) * [1.0, 0.3, 0.3]
    b = axial.bind(points)
    moved = axial.rest + np.outer(np.sin(np.linspace(0, np.pi, 4)), [0.0, 0.2, 0.0])
    ids = np.flatnonzero(b.inside)[:5]
    targets = axial.deform(b, moved)[ids]
    pose, info = solve_pose(axial, b, ids, targets, return_info=True)
    np.testing.assert_allclose(axial.deform(b, pose)[ids], targets, atol=1e-7)
    assert np.linalg.norm(pose - axial.rest) <= np.linalg.norm(moved - axial.rest) + 1e-9


def test_bad_requests():
    lat, points, b = _setup(shape=2, n=10)
    with pytest.raises(InputError, match="point_ids"):
        solve_pose(lat, b, [1, 1], points[[1, 1]])
    with pytest.raises(InputError, match="targets"):
        solve_pose(lat, b, [1], points[[1, 2]])
    with pytest.raises(InputError, match="targets"):
        solve_pose(lat, b, [1], [[np.nan, 0, 0]])
    with pytest.raises(InputError, match="point_ids"):
        solve_pose(lat, b, [10], points[[1]])
    with pytest.raises(InputError, match="volume|faces"):
        solve_pose(lat, b, [1], points[[1]], volume=[[0, 1, 2]])


def test_gauss_newton_on_a_compound_pose():
    compound = lt.Compose([lt.Twist("z", 0.0), lt.Bend(axis="z", toward="x", rate=0.0)])
    points = np.random.default_rng(6).uniform(-1, 1, (50, 3))
    b = compound.bind(points)
    targets = compound.deform(b, ({"rate": 0.5}, {"rate": 0.3}))[:6]
    pose = solve_pose(compound, b, np.arange(6), targets)
    assert isinstance(pose, tuple)
    assert pose[0]["rate"] == pytest.approx(0.5, abs=1e-8) and pose[1]["rate"] == pytest.approx(0.3, abs=1e-8)
