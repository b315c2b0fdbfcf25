"""Deformer calls on pyvista and trimesh meshes: same type, faces, point and cell data; normals follow."""

import numpy as np
import pytest

import lattices as lt
from lattices import data

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def bunny():
    return data.load("bunny_coarse")


def _deformers(mesh):
    lattice = lt.Parallelepiped.around(mesh.vertices, shape=3)
    pose = lattice.rest.copy()
    pose[lattice.index(2, 2, 1)] += [0.05, 0.1, 0.0]
    return {"twist (analytic Jacobian)": (lt.Twist(axis="y", rate=2.0), None),
            "lattice (basis Jacobian)": (lattice, pose),
            "IDW (no Jacobian: recomputed)": (lt.IDW.around(mesh.vertices, controls=20), None)}


def _area_normals(vertices, faces):
    """Vertex normals as the sum of the incident faces' area vectors (an independent estimate)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    area = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], area)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


@pytest.mark.parametrize("label", list(_deformers(data.load("bunny_coarse"))))
def test_trimesh_meshes_keep_faces_and_attributes_and_normals_follow(bunny, label):
    deformer, pose = _deformers(bunny)[label]
    mesh = trimesh.Trimesh(bunny.vertices, bunny.faces, process=False)
    mesh.vertex_attributes["heat"] = np.arange(len(bunny.vertices), dtype=float)
    mesh.face_attributes["label"] = np.arange(len(bunny.faces))
    before = mesh.vertices.copy()
    out = deformer(mesh, pose)
    assert isinstance(out, trimesh.Trimesh)
    assert np.array_equal(out.faces, bunny.faces) and np.array_equal(mesh.vertices, before)
    assert np.array_equal(out.vertices, deformer(bunny.vertices, pose))
    assert np.array_equal(out.vertex_attributes["heat"], mesh.vertex_attributes["heat"])
    assert np.array_equal(out.face_attributes["label"], mesh.face_attributes["label"])
    agreement = np.einsum("ij,ij->i", out.vertex_normals, _area_normals(out.vertices, out.faces))
    assert np.median(agreement) > 0.995 and agreement.min() > 0.5       # trimesh weights faces by angle


def test_jacobian_normals_are_the_cofactor_transform_of_the_input_normals(bunny):
    twist = lt.Twist(axis="y", rate=2.0)
    mesh = trimesh.Trimesh(bunny.vertices, bunny.faces, process=False)
    out = twist(mesh)
    jac = twist.jacobian(twist.bind(bunny.vertices))
    expected = np.einsum("pji,pj->pi", np.linalg.inv(jac), np.asarray(mesh.vertex_normals))   # J^-T n
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(out.vertex_normals, expected, atol=1e-10)


@pytest.mark.parametrize("label", list(_deformers(data.load("bunny_coarse"))))
def test_pyvista_meshes_keep_data_and_their_normals_follow(bunny, label):
    deformer, pose = _deformers(bunny)[label]
    surface = bunny.to_pyvista().compute_normals(split_vertices=False, cell_normals=True, auto_orient_normals=False,
                                                 consistent_normals=False)
    surface.point_data["heat"] = np.arange(surface.n_points, dtype=float)
    surface.cell_data["label"] = np.arange(surface.n_cells)
    out = deformer(surface, pose)
    assert np.array_equal(out.points, deformer(bunny.vertices, pose))
    assert np.array_equal(out.point_data["heat"], surface.point_data["heat"])
    assert np.array_equal(out.cell_data["label"], surface.cell_data["label"])
    faces = out.faces.reshape(-1, 4)[:, 1:]
    agreement = np.einsum("ij,ij->i", out.point_data["Normals"], _area_normals(np.asarray(out.points), faces))
    assert np.median(agreement) > 0.995          # vtk weights the faces differently from the area sum
    a, b, c = (np.asarray(out.points)[faces[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    np.testing.assert_allclose(out.cell_data["Normals"], face, atol=1e-5)
