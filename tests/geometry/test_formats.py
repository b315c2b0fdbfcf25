"""Solver mesh formats: meshio round trips with cells kept, OpenFOAM points files."""

import gzip
import importlib.util
import re

import numpy as np
import pytest

import lattices as lt
from lattices.geometry.formats import read_openfoam_points, surface_triangles, write_openfoam_points

#: Cube [0, 1]^3 split into six positive tets around the main diagonal.
CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
TETS = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])
HEXES = np.array([[0, 1, 2, 3, 4, 5, 6, 7]])


def _tet_mesh():
    points = CUBE + np.random.default_rng(0).uniform(-0.05, 0.05, CUBE.shape)   # digits that must survive
    return lt.Mesh(points, surface_triangles((("tetra", TETS),)), (("tetra", TETS),))


#: Formats and the precision their files keep (Nastran's large fields hold 10 significant digits).
FORMATS = {".msh": 0, ".inp": 0, ".bdf": 1e-9, ".mdpa": 0, ".su2": 0, ".mesh": 0, ".vtu": 0, ".vtk": 0}
OPTIONAL = {".e": "netCDF4", ".med": "h5py"}


@pytest.mark.parametrize("suffix", list(FORMATS) + list(OPTIONAL))
def test_volume_meshes_round_trip_with_their_cells(suffix, tmp_path):
    if suffix in OPTIONAL and importlib.util.find_spec(OPTIONAL[suffix]) is None:
        pytest.skip(f"{suffix} needs {OPTIONAL[suffix]} (the formats extra)")
    mesh = _tet_mesh()
    path = tmp_path / f"volume{suffix}"
    lt.save_mesh(path, mesh)
    loaded = lt.load_mesh(path)
    np.testing.assert_allclose(loaded.vertices, mesh.vertices, rtol=FORMATS.get(suffix, 0), atol=0)
    assert [kind for kind, _ in loaded.cells] == ["tetra"]
    np.testing.assert_array_equal(loaded.cells[0][1], TETS)
    np.testing.assert_array_equal(np.sort(np.sort(loaded.faces, axis=1), axis=0),
                                  np.sort(np.sort(mesh.faces, axis=1), axis=0))


@pytest.mark.parametrize("suffix", [".msh", ".vtu", ".inp"])
def test_hexahedral_and_surface_meshes_round_trip(suffix, tmp_path):
    hexes = lt.Mesh(CUBE, surface_triangles((("hexahedron", HEXES),)), (("hexahedron", HEXES),))
    assert hexes.n_faces == 12
    lt.save_mesh(tmp_path / f"hex{suffix}", hexes)
    loaded = lt.load_mesh(tmp_path / f"hex{suffix}")
    np.testing.assert_array_equal(loaded.cells[0][1], HEXES)
    surface = lt.data.load("bunny_coarse")
    lt.save_mesh(tmp_path / f"surface{suffix}", surface)
    loaded = lt.load_mesh(tmp_path / f"surface{suffix}")
    np.testing.assert_array_equal(loaded.faces, surface.faces)
    np.testing.assert_allclose(loaded.vertices, surface.vertices, rtol=1e-15)


def test_volume_boundary_is_a_closed_outward_surface():
    faces = surface_triangles((("tetra", TETS),))
    assert len(faces) == 12
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    assert len({tuple(e) for e in edges.tolist()}) == len(edges)              # each directed edge once
    corners = CUBE[faces]
    volume = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum() / 6
    assert volume == pytest.approx(1.0)


def test_a_solver_mesh_is_morphed_and_written_back_with_its_cells(tmp_path):
    mesh = _tet_mesh()
    lt.save_mesh(tmp_path / "case.msh", mesh)
    loaded = lt.load_mesh(tmp_path / "case.msh")
    rbf = lt.RBF(CUBE, kernel="thin_plate_spline", length_scale=1.0)
    pose = CUBE.copy()
    pose[6] += [0.2, 0.1, 0.0]
    moved = loaded.with_vertices(rbf(loaded.vertices, pose))
    assert all(a[0] == b[0] and np.array_equal(a[1], b[1]) for a, b in zip(moved.cells, loaded.cells))
    lt.save_mesh(tmp_path / "morphed.su2", moved)
    again = lt.load_mesh(tmp_path / "morphed.su2")
    np.testing.assert_allclose(again.vertices, moved.vertices, rtol=1e-15)
    np.testing.assert_array_equal(again.cells[0][1], TETS)


@pytest.mark.parametrize("name", ["points", "points.gz"])
def test_openfoam_points_round_trip_exactly(name, tmp_path):
    points = np.random.default_rng(1).normal(size=(50, 3)) * [1e-3, 1.0, 1e4]
    path = tmp_path / "constant" / "polyMesh" / name
    lt.save_mesh(path, lt.Mesh(points, np.zeros((0, 3), int)))
    np.testing.assert_array_equal(lt.load_mesh(path).vertices, points)
    np.testing.assert_array_equal(read_openfoam_points(path), points)
    if name.endswith(".gz"):
        assert gzip.open(path, "rt").read().startswith("FoamFile")


def test_openfoam_points_as_openfoam_writes_them(tmp_path):
    text = """/*--------------------------------*- C++ -*----------------------------------*\\
  =========                 |
  \\\\      /  F ield         | OpenFOAM
\\*---------------------------------------------------------------------------*/
FoamFile
{
    version     2.0;
    format      ascii;
    class       vectorField;
    location    "constant/polyMesh";
    object      points;
}
// * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * //


3
(
(0 0 0)
(1e-3 -2.5 3)   // a comment
(.5 1. -7E+2)
)


// ************************************************************************* //
"""
    path = tmp_path / "points"
    path.write_text(text)
    np.testing.assert_array_equal(read_openfoam_points(path), [[0, 0, 0], [1e-3, -2.5, 3], [0.5, 1.0, -700.0]])


@pytest.mark.parametrize("body, line, what", [
    ("3\n(\n(0 0 0)\n(1 1)\n(2 2 2)\n)\n", 4, "expected a point"),
    ("3\n(\n(0 0 0)\n(1 1 1)\n", 4, "ends after 2 of 3"),
    ("2\n(\n(0 0 0)\n(1 1 1)\n(2 2 2)\n)\n", 5, "expected ')'"),
    ("two\n(\n(0 0 0)\n)\n", 1, "number of points"),
    ("1\n(0 0 0)\n", 2, "expected '('"),
])
def test_malformed_openfoam_points_name_the_path_and_line(body, line, what, tmp_path):
    path = tmp_path / "points"
    path.write_text(body)
    with pytest.raises(lt.InputError, match=rf"points'?, line {line}: .*{re.escape(what)}") as error:
        lt.load_mesh(path)
    assert str(path) in str(error.value)


def test_binary_openfoam_and_unknown_or_broken_files_are_refused(tmp_path):
    path = tmp_path / "points"
    path.write_text("FoamFile\n{\n    format      binary;\n}\n2\n(\n")
    with pytest.raises(lt.InputError, match="line 4: format 'binary'"):
        read_openfoam_points(path)
    with pytest.raises(lt.InputError, match="meshio"):
        lt.load_mesh(tmp_path / "mesh.unknown")
    broken = tmp_path / "broken.msh"
    broken.write_text("this is not gmsh\n")
    with pytest.raises(lt.InputError, match="broken.msh"):
        lt.load_mesh(broken)
    with pytest.raises(ValueError, match="points"):
        write_openfoam_points(tmp_path / "nan" / "points", np.full((2, 3), np.nan))


def test_cells_are_validated_and_kept_read_only():
    with pytest.raises(lt.InputError, match="cells"):
        lt.Mesh(CUBE, np.zeros((0, 3), int), (("tetra", TETS + 8),))
    mesh = _tet_mesh()
    assert not mesh.cells[0][1].flags.writeable
