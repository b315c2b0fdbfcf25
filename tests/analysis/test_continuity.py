"""Jumps at region boundaries, frozen layers, and interior continuity of B-splines."""

import numpy as np
import pytest
from scipy.special import comb

import lattices as lt
from lattices.analysis import NoBoundary, boundary_continuity, boundary_samples, freeze_boundary, jumps
from lattices.errors import InputError

SHAPE = (6, 6, 6)


def _posed(lattice, seed=0, scale=0.05):
    return lattice.rest + np.random.default_rng(seed).normal(0, scale, lattice.rest.shape)


def _frozen(lattice, pose, k):
    pose = pose.copy()
    mask = freeze_boundary(lattice, k)
    pose[mask] = lattice.rest[mask]
    return pose


def _face_samples(n=40, seed=1):
    """Points on the face s = 0 of the unit cube (normal -x)."""
    tu = np.random.default_rng(seed).uniform(0.05, 0.95, (n, 2))
    return np.column_stack([np.zeros(n), tu]), np.tile([-1.0, 0.0, 0.0], (n, 1))


def _bernstein(degree, x):
    i = np.arange(degree + 1)
    return comb(degree, i) * x[:, None] ** i * (1 - x[:, None]) ** (degree - i)


def test_moved_boundary_layer_jumps_by_the_analytic_amount():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=SHAPE)
    pose = _posed(lat)
    points, normals = _face_samples()
    measured = jumps(lat, pose, points, normals)
    # on the face s = 0 of a Bernstein lattice: jump_0(t, u) = sum_jk (P_0jk - P°_0jk) B_j(t) B_k(u)
    layer = (pose - lat.rest).reshape(*SHAPE, 3)[0]
    expected = np.einsum("pj,pk,jkd->pd", _bernstein(5, points[:, 1]), _bernstein(5, points[:, 2]), layer)
    np.testing.assert_allclose(measured.e0 * np.sqrt(3), np.linalg.norm(expected, axis=1), rtol=1e-6, atol=1e-10)
    assert measured.e0.min() > 1e-4


def test_frozen_outer_layer_is_c0_and_its_derivative_jump_is_analytic():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=SHAPE)
    pose = _frozen(lat, _posed(lat), 0)
    points, normals = _face_samples()
    measured = jumps(lat, pose, points, normals)
    assert measured.e0.max() < 1e-9
    # jump_1 = l sum_jk [(P_1jk - P_0jk) - (P°_1jk - P°_0jk)] B_j B_k, with P_0 at rest
    layer = (pose - lat.rest).reshape(*SHAPE, 3)[1]
    expected = 5 * np.einsum("pj,pk,jkd->pd", _bernstein(5, points[:, 1]), _bernstein(5, points[:, 2]), layer)
    np.testing.assert_allclose(measured.e1, np.linalg.norm(expected, axis=1), rtol=1e-4, atol=1e-8)
    assert measured.e1.min() > 1e-3


def test_two_frozen_layers_give_c1_on_every_face():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=SHAPE)
    summary = boundary_continuity(lat, _frozen(lat, _posed(lat), 1), count=120).summary()
    assert summary["e0_max"] < 1e-9 and summary["e1_max"] < 1e-6
    assert summary["e2_max"] > 1e-2                       # second derivative still jumps
    moved = boundary_continuity(lat, _posed(lat), count=120).summary()
    assert moved["e0_max"] > 1e-3 and moved["e1_max"] > 1e-2


def test_freeze_boundary_counts_layers():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=(5, 6, 7))
    for k in range(3):
        free = np.prod([max(0, n - 2 * (k + 1)) for n in (5, 6, 7)])
        assert int((~freeze_boundary(lat, k)).sum()) == free
    grid = freeze_boundary(lat, 0).reshape(5, 6, 7)
    assert grid[0].all() and grid[-1].all() and not grid[1:-1, 1:-1, 1:-1].any()
    # A uniform cubic spline overlaps each face with three layers.
    cubic = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=8, basis="bspline", knots="uniform")
    assert int((~freeze_boundary(cubic, 2)).sum()) == 2 ** 3
    with pytest.raises(InputError, match="k"):
        freeze_boundary(lat, -1)


def test_uniform_cubic_bspline_is_c2_across_interior_knots_and_quadratic_is_not():
    results = {}
    for degree in (2, 3):
        lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=9, basis="bspline", degree=degree, knots="uniform")
        pose = _posed(lat, seed=4)
        # Knot planes x = const in the interior of the region (knots sit at nodes for odd degree,
        # half-way between for even degree).
        offset = 0.0 if degree % 2 else 0.5
        planes = (np.arange(3, 6) + offset) / 8.0
        tu = np.random.default_rng(5).uniform(0.4, 0.6, (30, 2))
        points = np.column_stack([np.repeat(planes, 10), tu])
        normals = np.tile([1.0, 0.0, 0.0], (30, 1))
        results[degree] = jumps(lat, pose, points, normals, step=1e-5).summary()
    assert results[3]["e0_max"] < 1e-9 and results[3]["e1_max"] < 1e-5 and results[3]["e2_max"] < 1e-2
    assert results[2]["e1_max"] < 1e-5 and results[2]["e2_max"] > 0.1


def test_fade_policy_is_continuous_at_the_faces():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=4, outside="fade", fade_distance=0.3)
    summary = boundary_continuity(lat, _posed(lat), count=60).summary()
    assert summary["e0_max"] < 1e-8


def test_ray_samples_lie_on_an_axial_deformers_radius():
    axis = lt.Polyline([[-1.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0]])
    radius = 0.3
    axial = lt.AxialDeformer(axis, radius=radius, falloff="none")
    points, normals = boundary_samples(axial, count=40, extent=[[-1.0, -0.5, -0.5], [1.0, 0.5, 0.5]])
    side = np.abs(points[:, 0]) < 0.9                # away from the rounded ends
    assert side.sum() > 5
    np.testing.assert_allclose(np.linalg.norm(points[side, 1:], axis=1), radius, atol=1e-9)
    radial = np.column_stack([np.zeros(side.sum()), points[side, 1:] / radius])
    np.testing.assert_allclose(np.abs(np.sum(normals[side] * radial, axis=1)), 1.0, atol=1e-3)
    # A hard cut with a moved axis jumps; the smooth falloff does not.
    moved = axis.control_points + [0.0, 0.05, 0.0]
    assert jumps(axial, moved, points, normals).e0.max() > 1e-3
    smooth = lt.AxialDeformer(axis, radius=radius)
    assert boundary_continuity(smooth, moved, count=30).e0.max() < 1e-8


def test_a_deformer_without_a_region_has_no_boundary():
    with pytest.raises(NoBoundary):
        boundary_samples(lt.Twist("z", 1.0), extent=[[0, 0, 0], [1, 1, 1]])
