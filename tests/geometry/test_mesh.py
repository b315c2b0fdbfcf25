"""Mesh type, file formats and bundled models."""

import numpy as np
import pytest

import lattices as lt
from lattices import data
from lattices.geometry.mesh import MESH_FORMATS, Mesh, load_mesh, save_mesh


@pytest.fixture(scope="module")
def bunny():
    return data.load("bunny_coarse")


@pytest.mark.parametrize("suffix", MESH_FORMATS)
def test_every_format_round_trips_the_triangles(bunny, tmp_path, suffix):
    path = tmp_path / f"model{suffix}"
    save_mesh(path, bunny)
    loaded = load_mesh(path)
    assert loaded.n_faces == bunny.n_faces
    # STL keeps no shared vertices and stores float32: compare the triangles themselves.
    np.testing.assert_allclose(loaded.vertices[loaded.faces], bunny.vertices[bunny.faces], atol=1e-6)


def test_bundled_models_are_real_meshes():
    assert set(data.names()) >= {"bunny", "cow"}
    bunny = data.load("bunny")
    assert bunny.n_vertices > 20_000 and bunny.n_faces > 50_000
    edges = np.sort(bunny.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.mean(counts == 2) > 0.99          # almost every edge shared by two triangles
    with pytest.raises(ValueError, match="name"):
        data.load("teapot")


def test_pyvista_conversion_round_trips(bunny):
    again = Mesh.from_pyvista(bunny.to_pyvista())
    np.testing.assert_array_equal(again.vertices, bunny.vertices)
    np.testing.assert_array_equal(again.faces, bunny.faces)
    assert Mesh.coerce((bunny.vertices, bunny.faces)).n_faces == bunny.n_faces


def test_mesh_is_read_only_and_validated():
    tri = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError):
        tri.vertices[0, 0] = 5.0
    with pytest.raises(ValueError, match="faces"):
        Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]])
    with pytest.raises(ValueError, match="faces"):
        Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1]])
    with pytest.raises(ValueError, match="vertices"):
        Mesh([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="path"):
        load_mesh("model.xyz")
    with pytest.raises(ValueError, match="mesh"):
        Mesh.coerce("bunny")


def test_a_lattice_deforms_a_bundled_mesh(bunny):
    lattice = lt.Parallelepiped.around(bunny.vertices, shape=(3, 3, 3))
    moved = bunny.with_vertices(lattice(bunny.vertices, lattice.rest * 2.0))
    np.testing.assert_allclose(moved.vertices, bunny.vertices * 2.0, atol=1e-12)
