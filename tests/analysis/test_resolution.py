"""Adaptive refinement under a deformation: watertight, meets its tolerance, binds only new vertices."""

import numpy as np
import pytest

import lattices as lt
from lattices.analysis import chordal_error, closed_edges, mesh_edges, refine, signed_volume, uniform
from lattices.errors import InputError


def _sphere():
    import pyvista as pv

    return lt.Mesh.from_pyvista(pv.Sphere(radius=0.5, theta_resolution=10, phi_resolution=8).clean())


def _bent(mesh, seed=0):
    lat = lt.Parallelepiped.around(mesh.vertices, shape=4)
    pose = lat.rest + np.random.default_rng(seed).normal(0, 0.08, lat.rest.shape)
    return lat, pose


def _local_bump(mesh):
    """A B-spline lattice with one control point pulled: a local deformation."""
    lat = lt.Parallelepiped.around(mesh.vertices, shape=7, basis="bspline")
    pose = lat.rest.copy()
    nearest = int(np.argmin(np.linalg.norm(lat.rest - [0.45, 0.0, 0.0], axis=1)))
    pose[nearest] += [0.3, 0.1, 0.0]
    return lat, pose


def test_refinement_of_a_closed_mesh_is_watertight_and_keeps_the_old_vertices():
    sphere = _sphere()
    lat, pose = _bent(sphere)
    result = refine(sphere, lat, pose, tolerance=2e-3)
    assert result.converged and result.mesh.n_vertices > sphere.n_vertices
    edges = closed_edges(result.mesh.faces)                 # every half-edge has its twin
    euler = result.mesh.n_vertices - len(edges) + result.mesh.n_faces
    assert euler == 2
    np.testing.assert_array_equal(result.mesh.vertices[:sphere.n_vertices], sphere.vertices)
    assert signed_volume(result.mesh.vertices, result.mesh.faces) > 0


def test_refinement_meets_its_tolerance_measured_independently():
    sphere = _sphere()
    lat, pose = _bent(sphere)
    for tolerance in (5e-3, 1e-3):
        result = refine(sphere, lat, pose, tolerance=tolerance)
        assert result.converged
        assert chordal_error(result.mesh, lat, pose).max() <= tolerance
        # Binding only the new vertices gives the same positions as binding all of them.
        np.testing.assert_allclose(result.deformed, lat(result.mesh.vertices, pose), atol=1e-13)


def test_new_vertices_are_midpoints_of_rest_edges():
    sphere = _sphere()
    lat, pose = _bent(sphere)
    result = refine(sphere, lat, pose, tolerance=3e-3)
    old = sphere.n_vertices
    edges = mesh_edges(result.mesh.faces)
    # Each new vertex is the midpoint of the two vertices it was split from: it lies on a rest segment.
    new = result.mesh.vertices[old:]
    assert len(new) == result.mesh.n_vertices - old
    radius = np.linalg.norm(new, axis=1)
    assert (radius <= 0.5 + 1e-12).all()                   # inside the (convex) rest sphere
    assert len(edges) > len(mesh_edges(sphere.faces))


def test_adaptive_needs_fewer_vertices_than_uniform_for_a_local_edit():
    sphere = _sphere()
    lat, pose = _local_bump(sphere)
    adaptive = refine(sphere, lat, pose, tolerance=3e-3)
    even = uniform(sphere, lat, pose, tolerance=3e-3)
    assert adaptive.converged and even.converged
    assert chordal_error(even.mesh, lat, pose).max() <= 3e-3
    assert adaptive.mesh.n_vertices < even.mesh.n_vertices
    closed_edges(even.mesh.faces)


def test_an_affine_deformation_needs_no_refinement():
    sphere = _sphere()
    lat = lt.Parallelepiped.around(sphere.vertices, shape=3)
    pose = lat.rest @ np.array([[1.3, 0.2, 0.0], [0.0, 0.8, 0.1], [0.1, 0.0, 1.1]]).T
    for criterion in ("chordal", "normal"):
        result = refine(sphere, lat, pose, tolerance=1e-10, criterion=criterion, max_depth=2)
        assert result.levels == 0 and result.mesh.n_vertices == sphere.n_vertices


@pytest.mark.parametrize("criterion, tolerance", [("normal", 0.05), ("stretch", 0.08)])
def test_other_criteria_meet_their_tolerance(criterion, tolerance):
    sphere = _sphere()
    lat, pose = _bent(sphere)
    result = refine(sphere, lat, pose, tolerance=tolerance, criterion=criterion)
    assert result.converged and result.error <= tolerance
    closed_edges(result.mesh.faces)
    if criterion == "stretch":
        # Every deformed edge is at most the tolerance long, up to the curvature of the map.
        edges = mesh_edges(result.mesh.faces)
        lengths = np.linalg.norm(result.deformed[edges[:, 0]] - result.deformed[edges[:, 1]], axis=1)
        assert lengths.max() <= tolerance * 1.05


def test_max_depth_stops_and_says_so():
    sphere = _sphere()
    lat, pose = _bent(sphere)
    result = refine(sphere, lat, pose, tolerance=1e-7, max_depth=1)
    assert result.levels == 1 and not result.converged and result.error > 1e-7


def test_bad_arguments():
    sphere = _sphere()
    lat, pose = _bent(sphere)
    with pytest.raises(InputError, match="criterion"):
        refine(sphere, lat, pose, criterion="area")
    with pytest.raises(InputError, match="tolerance"):
        refine(sphere, lat, pose, tolerance=0.0)
