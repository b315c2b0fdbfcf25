"""Mesh files as a user meets them: data fields kept, bad files and swapped arguments refused in one line."""

import numpy as np
import pytest

import lattices as lt
from lattices import data
from lattices.geometry.mesh import Mesh, check_mesh_path, load_mesh, save_mesh

meshio = pytest.importorskip("meshio")

#: Cube [0, 1]^3 as six tets around the main diagonal, and two triangles of its bottom face.
CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
TETS = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])
BOTTOM = np.array([[0, 2, 1], [0, 3, 2]])


def _solver_mesh(gmsh_tags=False):
    """A meshio mesh with a scalar and a vector point field and a cell field on two blocks.

    ``gmsh_tags`` adds the entity tags a Gmsh file has (the bottom nodes on surface 1, the others in volume 1).
    """
    rng = np.random.default_rng(3)
    points = CUBE + rng.uniform(-0.05, 0.05, CUBE.shape)
    point_data = {"T": rng.normal(size=8), "U": rng.normal(size=(8, 3))}
    cell_data = {"region": [np.arange(6, dtype=np.int64) + 10, np.array([1, 2], dtype=np.int64)]}
    if gmsh_tags:
        point_data["gmsh:dim_tags"] = np.array([[2, 1]] * 4 + [[3, 1]] * 4)
        cell_data["gmsh:physical"] = [np.full(6, 5), np.full(2, 6)]
        cell_data["gmsh:geometrical"] = [np.full(6, 1), np.full(2, 1)]
    return meshio.Mesh(points, [("tetra", TETS), ("triangle", BOTTOM)], point_data=point_data, cell_data=cell_data)


@pytest.mark.parametrize("suffix,file_format", [(".vtu", "vtu"), (".msh", "gmsh")])
def test_point_and_cell_data_survive_load_and_save(tmp_path, suffix, file_format):
    source = _solver_mesh(gmsh_tags=file_format == "gmsh")
    meshio.write(tmp_path / f"in{suffix}", source, file_format=file_format)
    mesh = load_mesh(tmp_path / f"in{suffix}")
    np.testing.assert_array_equal(mesh.point_data["T"], source.point_data["T"])
    np.testing.assert_array_equal(mesh.point_data["U"], source.point_data["U"])
    save_mesh(tmp_path / f"out{suffix}", mesh)
    again = meshio.read(tmp_path / f"out{suffix}")                    # read back by meshio, not by lattices
    assert [block.type for block in again.cells] == ["tetra", "triangle"]
    np.testing.assert_array_equal(again.points, source.points)
    for name in source.point_data:
        np.testing.assert_array_equal(again.point_data[name], source.point_data[name])
    for name in source.cell_data:
        for block, expected in zip(again.cell_data[name], source.cell_data[name]):
            np.testing.assert_array_equal(np.asarray(block).ravel(), expected)


def test_a_gmsh_file_is_written_as_gmsh(tmp_path):
    bunny = data.load("bunny_coarse")
    save_mesh(tmp_path / "out.msh", bunny)
    assert (tmp_path / "out.msh").read_bytes().startswith(b"$MeshFormat")   # not meshio's first guess, ANSYS
    np.testing.assert_array_equal(meshio.read(tmp_path / "out.msh", file_format="gmsh").points, bunny.vertices)


def load_mesh_of(source, path):
    meshio.write(path, source)
    return load_mesh(path)


def test_deforming_a_mesh_keeps_its_data_and_drops_stale_normals(tmp_path):
    mesh = load_mesh_of(_solver_mesh(), tmp_path / "in.vtu")
    lattice = lt.Parallelepiped.around(mesh.vertices, shape=3)
    pose = lattice.rest + np.random.default_rng(0).normal(scale=0.02, size=lattice.rest.shape)
    moved = lattice(mesh, pose)
    assert isinstance(moved, Mesh) and not np.array_equal(moved.vertices, mesh.vertices)
    assert moved.cells[0][0] == "tetra" and np.array_equal(moved.cells[0][1], TETS)
    np.testing.assert_array_equal(moved.point_data["T"], mesh.point_data["T"])
    np.testing.assert_array_equal(moved.cell_data["region"][0], mesh.cell_data["region"][0])
    with_normals = Mesh(mesh.vertices, mesh.faces, mesh.cells, dict(mesh.point_data, Normals=np.ones((8, 3))))
    assert "Normals" not in with_normals.with_vertices(moved.vertices).point_data


def test_surface_data_go_through_pyvista_and_vtp(tmp_path):
    bunny = data.load("bunny_coarse")
    heat = np.arange(bunny.n_vertices, dtype=np.float64)
    label = np.arange(bunny.n_faces, dtype=np.int64) % 7
    mesh = Mesh(bunny.vertices, bunny.faces, point_data={"heat": heat}, cell_data={"label": label})
    save_mesh(tmp_path / "s.vtp", mesh)
    again = load_mesh(tmp_path / "s.vtp")
    np.testing.assert_array_equal(again.point_data["heat"], heat)
    np.testing.assert_array_equal(again.cell_data["label"][0], label)


def test_data_fields_are_validated_read_only_copies():
    values = np.arange(3.0)
    tri = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], point_data={"T": values})
    values[0] = 99.0
    assert tri.point_data["T"][0] == 0.0 and not tri.point_data["T"].flags.writeable
    with pytest.raises(TypeError):
        tri.point_data["new"] = values                            # the mapping itself is read-only
    with pytest.raises(lt.InputError, match=r"point_data\['T'\].*one row per vertex \(3\)"):
        Mesh(tri.vertices, tri.faces, point_data={"T": [1.0, 2.0]})
    with pytest.raises(lt.InputError, match=r"cell_data\['c'\].*one array per block"):
        Mesh(CUBE, np.zeros((0, 3), int), (("tetra", TETS),), cell_data={"c": [np.zeros(6), np.zeros(6)]})
    with pytest.raises(lt.InputError, match=r"point_data\['s'\].*numbers"):
        Mesh(tri.vertices, tri.faces, point_data={"s": ["a", "b", "c"]})


def test_repr_summarises_instead_of_printing_the_arrays(tmp_path):
    bunny = data.load("bunny")
    text = repr(bunny)
    assert text == f"Mesh(n_vertices={bunny.n_vertices}, n_faces={bunny.n_faces})"
    solver = load_mesh_of(_solver_mesh(), tmp_path / "in.vtu")
    text = repr(solver)
    assert len(text) < 200 and "tetra (6, 4)" in text and "T (8,)" in text and "U (8, 3)" in text
    assert "region" in text and "array" not in text


def test_swapped_save_arguments_say_the_order(tmp_path):
    with pytest.raises(lt.InputError, match=r"save_mesh\(path, mesh\)"):
        save_mesh(data.load("bunny_coarse"), str(tmp_path / "x.ply"))
    assert not (tmp_path / "x.ply").exists()


GARBAGE = b"solid? no: \x00\x01\x02 garbage \xff\xfe" * 8


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj", ".vtk", ".vtp", ".off", ".vtu", ".msh"])
@pytest.mark.parametrize("content", [GARBAGE, b""], ids=["garbage", "empty"])
def test_unreadable_files_are_one_input_error_naming_the_path_and_print_nothing(tmp_path, suffix, content, capfd):
    path = tmp_path / f"bad{suffix}"
    path.write_bytes(content)
    capfd.readouterr()
    with pytest.raises(lt.InputError) as error:
        load_mesh(path)
    message = str(error.value)
    assert str(path) in message and "could not be read" in message and "at least one point" not in message
    printed = capfd.readouterr()                       # VTK's C++ output too, not only Python's
    assert printed.out == "" and printed.err == ""


@pytest.mark.parametrize("suffix", [".ply", ".stl"])
def test_float32_formats_refuse_coordinates_they_cannot_hold(tmp_path, suffix):
    limit = float(np.finfo(np.float32).max)
    fits = Mesh([[0, 0, 0], [0.99 * limit, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    save_mesh(tmp_path / f"fits{suffix}", fits)
    assert np.isfinite(load_mesh(tmp_path / f"fits{suffix}").vertices).all()
    huge = Mesh([[0, 0, 0], [0, 1, 0], [1e39, 0, 0]], [[0, 1, 2]])
    with pytest.raises(lt.InputError, match=r"row 2 .*float32"):
        save_mesh(tmp_path / f"huge{suffix}", huge)
    assert not (tmp_path / f"huge{suffix}").exists()
    save_mesh(tmp_path / "huge.vtp", huge)                        # float64 formats keep it
    assert load_mesh(tmp_path / "huge.vtp").vertices[2, 0] == 1e39


def test_paths_are_checked_before_anything_is_read_or_written(tmp_path):
    (tmp_path / "folder.ply").mkdir()
    bunny = data.load("bunny_coarse")
    with pytest.raises(lt.InputError, match="folder"):
        save_mesh(tmp_path / "folder.ply", bunny)
    with pytest.raises(lt.InputError, match="folder"):
        load_mesh(tmp_path / "folder.ply")
    with pytest.raises(lt.InputError, match="does not exist"):
        save_mesh(tmp_path / "none" / "x.vtu", bunny)
    assert check_mesh_path(tmp_path / "x.vtu", write=True) == "meshio"
    assert check_mesh_path(tmp_path / "x.ply", write=True) == "surface"
    assert check_mesh_path(tmp_path / "points", write=True) == "openfoam"
    with pytest.raises(lt.InputError, match=r"`MESH` must be .*meshio"):
        check_mesh_path(tmp_path / "x.docx", "MESH")


@pytest.mark.parametrize("name", [name for name in lt.available_backends() if name != "tetrahedral"])
def test_around_a_mesh_is_around_its_vertices(name):
    # (Tetrahedral.around offsets a mesh's surface instead of the points' hull: tests/backends.)
    bunny = data.load("bunny_coarse")
    cls = lt.available_backends()[name]
    expected = cls.around(bunny.vertices)
    assert cls.around(bunny) == expected and cls.around(bunny.to_pyvista()) == expected


@pytest.mark.parametrize("name", ["RBF", "IDW", "Cage", "Wrap"])
def test_around_a_mesh_is_around_its_vertices_for_the_other_deformers(name):
    bunny = data.load("bunny_coarse")
    cls = getattr(lt, name)
    expected = cls.around(bunny.vertices)
    assert cls.around(bunny) == expected and cls.around(bunny.to_pyvista()) == expected
