"""The triangle-mesh type, loading and saving.

`Mesh` holds read-only ``vertices (n, 3)`` and triangle ``faces (m, 3)``,
and, when the file had them, solver ``cells`` and named ``point_data`` and
``cell_data`` fields.  Files are read and written through pyvista (OBJ, PLY,
STL, VTK, VTP) and pymeshlab (OFF, and OBJ/PLY/STL when pyvista cannot);
polygon faces are triangulated on load.  Every other format meshio knows
(Gmsh, Abaqus, Nastran, Kratos MDPA, SU2, Exodus, Medit, VTU ...) goes
through meshio and keeps its cells, volume cells included, in
``Mesh.cells``, with their data; an OpenFOAM ``polyMesh/points`` file is
read and written directly (`lattices.geometry.formats`).  `check_mesh_path`
says whether a path names one of these formats.  Writers take the path
first, ``save_mesh(path, mesh)``, as every function of the library that
writes a file does (`lattices.rig.save`, `lattices.viz.render`).

A file that cannot be read is an `InputError` naming the path, never VTK's
console output: readers run with VTK's messages silenced and an empty result
counts as a failure.
"""

from __future__ import annotations

import contextlib
import os
import types
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, as_array, as_points

__all__ = ["Mesh", "load_mesh", "save_mesh", "check_mesh_path", "mesh_format", "MESH_FORMATS"]

#: File suffixes of the surface formats `load_mesh` and `save_mesh` understand (meshio's are added to these).
MESH_FORMATS = (".obj", ".ply", ".stl", ".off", ".vtk", ".vtp")
_PYVISTA = (".obj", ".ply", ".stl", ".vtk", ".vtp")
#: Surface formats whose files store coordinates as float32 (checked on save: no value may overflow it).
FLOAT32_FORMATS = (".ply", ".stl")
#: Data fields that describe the surface's shape; `Mesh.with_vertices` drops them, since they no
#: longer hold for moved vertices (compute them again from the moved mesh).
SHAPE_FIELDS = ("Normals",)
_FORMATS_TEXT = ("a surface mesh (" + ", ".join(MESH_FORMATS) + "), a format meshio reads (.msh, .vtu, .inp, "
                 ".bdf, .mesh, .su2, .e ...) or an OpenFOAM 'points' file")


@dataclass(frozen=True, eq=False, repr=False)
class Mesh:
    """A triangle mesh: ``vertices (n, 3) float`` and ``faces (m, 3) int``, with optional cells and data.

    Every array is a read-only copy.  Deformers act on ``vertices``;
    ``with_vertices`` makes the deformed mesh, with the same faces, cells and
    data.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Triangles indexing ``vertices`` (may be empty).
    cells : sequence of (str, (k, c) int), optional
        Cell blocks of a solver mesh with meshio's type names ("tetra",
        "hexahedron", "triangle" ...); empty for plain surfaces.
    point_data : mapping of str to (n, ...) array, optional
        Named per-vertex fields (temperature, displacement, ids ...).
    cell_data : mapping of str to sequence of arrays, optional
        Named per-cell fields in meshio's layout: one array per block of
        ``cells``, each with that block's row count first; for a mesh
        without ``cells``, one array over ``faces`` (a bare array is taken
        as that one block).

    Examples
    --------
    >>> import numpy as np
    >>> tri = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], point_data={"T": [1.0, 2.0, 3.0]})
    >>> tri.n_vertices, tri.n_faces
    (3, 1)
    >>> tri
    Mesh(n_vertices=3, n_faces=1, point_data=[T (3,)])
    >>> moved = tri.with_vertices(tri.vertices + 1)
    >>> moved.vertices[0].tolist(), moved.point_data["T"].tolist()
    ([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])
    """

    vertices: np.ndarray
    faces: np.ndarray
    cells: tuple = ()
    point_data: Mapping = field(default_factory=dict)
    cell_data: Mapping = field(default_factory=dict)

    def __post_init__(self):
        vertices = as_points(self.vertices, "vertices", dim=3)
        faces = as_array(self.faces, "faces", dtype=np.int64, allow_empty=True)
        if faces.size == 0:
            faces = faces.reshape(0, 3)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise InputError(f"`faces` must have shape (m, 3) (triangles), got shape {faces.shape}")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise InputError(f"`faces` must index the {len(vertices)} vertices, found indices "
                             f"{int(faces.min())}..{int(faces.max())}")
        vertices.flags.writeable = False
        faces.flags.writeable = False
        cells = _check_cells(self.cells, len(vertices))
        blocks = [len(data) for _, data in cells] if cells else [len(faces)]
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "point_data", _check_point_data(self.point_data, len(vertices)))
        object.__setattr__(self, "cell_data", _check_cell_data(self.cell_data, blocks, bool(cells)))

    def __repr__(self) -> str:
        # A summary: the arrays themselves run to tens of thousands of entries.
        parts = [f"n_vertices={self.n_vertices}", f"n_faces={self.n_faces}"]
        if self.cells:
            parts.append("cells=[" + ", ".join(f"{kind} {data.shape}" for kind, data in self.cells) + "]")
        if self.point_data:
            parts.append("point_data=[" + ", ".join(f"{name} {data.shape}" for name, data in self.point_data.items())
                         + "]")
        if self.cell_data:
            parts.append("cell_data=[" + ", ".join(self.cell_data) + "]")
        return f"Mesh({', '.join(parts)})"

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 3)``: the lowest and highest corner of the bounding box."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def with_vertices(self, vertices) -> "Mesh":
        """The same faces, cells and data with new vertex positions.

        Fields named in `SHAPE_FIELDS` (``Normals``) are dropped: they
        describe the old shape, not the moved one.
        """
        vertices = as_points(vertices, "vertices", dim=3)
        if vertices.shape != self.vertices.shape:
            raise InputError(f"`vertices` must have shape {self.vertices.shape}, got {vertices.shape}")
        return Mesh(vertices, self.faces, self.cells,
                    {k: v for k, v in self.point_data.items() if k not in SHAPE_FIELDS},
                    {k: v for k, v in self.cell_data.items() if k not in SHAPE_FIELDS})

    def to_pyvista(self, data: bool = True):
        """A ``pyvista.PolyData`` with the same vertices and triangles.

        With ``data``, the point data go along, and so does the cell data of
        a mesh without ``cells`` (then it is per triangle); fields of more
        than two axes are flattened to ``(n, -1)``, as VTK arrays are.
        """
        import pyvista as pv

        cells = np.hstack([np.full((self.n_faces, 1), 3), self.faces]).ravel()
        surface = pv.PolyData(np.array(self.vertices), cells)
        if data:
            for name, values in self.point_data.items():
                surface.point_data[name] = np.array(values.reshape(len(values), -1) if values.ndim > 2 else values)
            if not self.cells:
                for name, (values,) in self.cell_data.items():
                    surface.cell_data[name] = np.array(values.reshape(len(values), -1) if values.ndim > 2 else values)
        return surface

    @classmethod
    def from_pyvista(cls, dataset) -> "Mesh":
        """Convert a pyvista dataset (its surface, triangulated), with its numeric point and cell data.

        Cell data is kept when every cell of the triangulated surface is a
        triangle (a surface that also holds lines or vertices keeps its
        point data only); string arrays are not numeric data and are left out.
        """
        import pyvista as pv

        if not isinstance(dataset, pv.PolyData):
            dataset = dataset.extract_surface(pass_pointid=False, pass_cellid=False)
        dataset = dataset.triangulate()
        faces = dataset.faces.reshape(-1, 4)[:, 1:] if dataset.n_cells else np.zeros((0, 3), np.int64)
        point_data = _numeric(dataset.point_data)
        cell_data = {name: (values,) for name, values in _numeric(dataset.cell_data).items()} \
            if len(faces) == dataset.n_cells else {}
        return cls(np.asarray(dataset.points, dtype=np.float64), faces, (), point_data, cell_data)

    @classmethod
    def coerce(cls, mesh, name: str = "mesh") -> "Mesh":
        """Accept a `Mesh`, a ``(vertices, faces)`` pair, a pyvista dataset or an object with ``vertices`` and ``faces``."""
        if isinstance(mesh, Mesh):
            return mesh
        if isinstance(mesh, tuple) and len(mesh) == 2:
            return cls(*mesh)
        if hasattr(mesh, "points") and hasattr(mesh, "n_cells"):
            return cls.from_pyvista(mesh)
        if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
            return cls(mesh.vertices, mesh.faces)
        raise InputError(f"`{name}` must be a Mesh, a (vertices, faces) pair, a pyvista mesh or an object with "
                         f"vertices and faces, got {type(mesh).__name__}")


def _numeric(arrays) -> dict:
    """The numeric arrays of a pyvista data mapping, as plain numpy arrays."""
    out = {}
    for name in arrays.keys():
        values = np.asarray(arrays[name])
        if values.dtype.kind in "biuf":
            out[name] = values
    return out


def _check_cells(cells, n_vertices: int) -> tuple:
    """Read-only ``(type, connectivity)`` blocks indexing the vertices."""
    checked = []
    for index, block in enumerate(cells or ()):
        if not (isinstance(block, (tuple, list)) and len(block) == 2 and isinstance(block[0], str)):
            raise InputError(f"`cells` entry {index} must be a (type, connectivity) pair, got {type(block).__name__}")
        data = as_array(block[1], f"cells[{index}]", dtype=np.int64)
        if data.ndim != 2 or data.min() < 0 or data.max() >= n_vertices:
            raise InputError(f"`cells[{index}]` ({block[0]}) must be a 2-D array indexing the {n_vertices} vertices")
        data.flags.writeable = False
        checked.append((block[0], data))
    return tuple(checked)


def _field(values, name: str, rows: int, what: str) -> np.ndarray:
    """A read-only numeric copy of one data field with ``rows`` rows."""
    try:
        array = np.array(values, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be a numeric array, got {type(values).__name__}: {exc}") from None
    if array.dtype.kind not in "biuf":
        raise InputError(f"`{name}` must hold numbers, got dtype {array.dtype}")
    if array.ndim == 0 or len(array) != rows:
        raise InputError(f"`{name}` must have one row per {what} ({rows}), got shape {array.shape}")
    array.flags.writeable = False
    return array


def _check_point_data(point_data, n_vertices: int):
    if not isinstance(point_data, Mapping):
        raise InputError(f"`point_data` must be a mapping of names to arrays, got {type(point_data).__name__}")
    checked = {}
    for name, values in point_data.items():
        if not isinstance(name, str):
            raise InputError(f"`point_data` names must be strings, got {name!r}")
        checked[name] = _field(values, f"point_data[{name!r}]", n_vertices, "vertex")
    return types.MappingProxyType(checked)


def _check_cell_data(cell_data, blocks: list[int], has_cells: bool):
    if not isinstance(cell_data, Mapping):
        raise InputError(f"`cell_data` must be a mapping of names to arrays, got {type(cell_data).__name__}")
    what = "cell" if has_cells else "face"
    checked = {}
    for name, values in cell_data.items():
        if not isinstance(name, str):
            raise InputError(f"`cell_data` names must be strings, got {name!r}")
        if isinstance(values, np.ndarray) and len(blocks) == 1:
            values = (values,)
        if not isinstance(values, (list, tuple)) or len(values) != len(blocks):
            raise InputError(f"`cell_data[{name!r}]` must hold one array per "
                             f"{'block of `cells`' if has_cells else 'mesh (over its faces)'} ({len(blocks)}), "
                             f"got {type(values).__name__}"
                             f"{f' of length {len(values)}' if isinstance(values, (list, tuple)) else ''}")
        checked[name] = tuple(_field(block, f"cell_data[{name!r}][{i}]", rows, what)
                              for i, (block, rows) in enumerate(zip(values, blocks)))
    return types.MappingProxyType(checked)


def check_mesh_path(path, name: str = "path", write: bool = False) -> str:
    """Check that ``path`` names a mesh file `load_mesh` reads (or, with ``write``, one `save_mesh` may write).

    Parameters
    ----------
    path : str or PathLike
    name : str
        The argument's name in the message.
    write : bool
        False: the file must exist.  True: it must not be a folder, and its
        folder must exist (an OpenFOAM ``points`` file's folders are created).

    Returns
    -------
    str
        ``"surface"`` (pyvista or pymeshlab), ``"meshio"`` or ``"openfoam"``.

    Raises
    ------
    InputError
        Naming ``name``: an unknown suffix, a missing file or folder, a folder
        where a file should be.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"`{name}` must be a file path, got {type(path).__name__}")
    path = Path(path)
    kind = mesh_format(path)
    if kind is None:
        raise InputError(f"`{name}` must be {_FORMATS_TEXT}; got {str(path)!r}")
    if path.is_dir():
        raise InputError(f"`{name}` names a folder, not a mesh file: {str(path)!r}")
    if write:
        folder = path.resolve().parent
        if kind != "openfoam" and not folder.is_dir():
            raise InputError(f"`{name}` is in a folder that does not exist: {str(folder)!r}")
    elif not path.is_file():
        raise InputError(f"`{name}` does not name a file: {str(path)!r}")
    return kind


def mesh_format(path) -> str | None:
    """Which reader `load_mesh` uses for ``path``, from its name alone: ``"surface"``, ``"meshio"``,
    ``"openfoam"``, or None for a name no reader knows (`check_mesh_path` also checks the file)."""
    kind = _solver_format(path)
    if kind is None and Path(path).suffix.lower() in MESH_FORMATS:
        kind = "surface"
    return kind


def _solver_format(path) -> str | None:
    """``"openfoam"`` or ``"meshio"`` for a solver mesh file, None for the surface formats."""
    from .formats import is_openfoam_points, meshio_suffix

    if is_openfoam_points(path):
        return "openfoam"
    if Path(path).suffix.lower() not in MESH_FORMATS and meshio_suffix(path):
        return "meshio"
    return None


@contextlib.contextmanager
def _quiet_vtk():
    """Silence VTK's console messages (a bad file prints ~20 lines of them); failures are detected by the caller."""
    from vtkmodules.vtkCommonCore import vtkObject

    try:
        from vtkmodules.vtkCommonCore import vtkLogger
    except ImportError:  # pragma: no cover - older VTK: its warning display is all there is to silence
        vtkLogger = None
    display = vtkObject.GetGlobalWarningDisplay()
    verbosity = None if vtkLogger is None else vtkLogger.GetCurrentVerbosityCutoff()
    vtkObject.GlobalWarningDisplayOff()
    if vtkLogger is not None:
        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # pyvista repeats VTK's errors as warnings
            yield
    finally:
        vtkObject.SetGlobalWarningDisplay(display)
        if vtkLogger is not None:
            vtkLogger.SetStderrVerbosity(verbosity)


def _unreadable(path, suffix: str, why: str) -> InputError:
    return InputError(f"`path` {str(path)!r} could not be read as {suffix.lstrip('.').upper()}: {why}")


def _read_surface(path, suffix: str) -> Mesh:
    """A surface file through pyvista or pymeshlab, quietly; an `InputError` naming the path if it fails."""
    if suffix in _PYVISTA:
        import pyvista as pv

        try:
            with _quiet_vtk():
                dataset = pv.read(str(path))
        except Exception as exc:           # pyvista and VTK raise bare RuntimeErrors and the like on bad files
            raise _unreadable(path, suffix, " ".join(str(exc).split()) or type(exc).__name__) from None
        if dataset is None or dataset.n_points == 0:
            raise _unreadable(path, suffix, "no points found (not such a file, or an empty one)")
        volume = (pv.CellType.TETRA, pv.CellType.VOXEL, pv.CellType.HEXAHEDRON, pv.CellType.WEDGE,
                  pv.CellType.PYRAMID, pv.CellType.QUADRATIC_TETRA, pv.CellType.QUADRATIC_HEXAHEDRON)
        if suffix == ".vtk" and isinstance(dataset, pv.UnstructuredGrid) and np.isin(dataset.celltypes, volume).any():
            from .formats import read_meshio

            return read_meshio(path)
        return Mesh.from_pyvista(dataset)
    import pymeshlab

    try:
        meshes = pymeshlab.MeshSet()
        meshes.load_new_mesh(str(path))
        loaded = meshes.current_mesh()
        vertices, faces = loaded.vertex_matrix(), loaded.face_matrix()
    except Exception as exc:                # pymeshlab raises its own exception type
        raise _unreadable(path, suffix, " ".join(str(exc).split()) or type(exc).__name__) from None
    if len(vertices) == 0:
        raise _unreadable(path, suffix, "no points found (not such a file, or an empty one)")
    return Mesh(vertices, faces)


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh: OBJ, PLY, STL, OFF, VTK, VTP, every meshio format, or OpenFOAM points.

    Parameters
    ----------
    path : str or PathLike
        A meshio format (``.msh``, ``.inp``, ``.bdf``, ``.mdpa``, ``.su2``,
        ``.e``, ``.mesh``, ``.vtu`` ...) keeps its cells in ``Mesh.cells``
        and its point and cell data in ``Mesh.point_data`` and
        ``Mesh.cell_data``; a VTK/VTP surface keeps its numeric point and
        cell data; a file named ``points`` (OpenFOAM ``polyMesh/points``)
        gives the points with no faces.  A VTK file holding volume cells is
        read through meshio too.

    Returns
    -------
    Mesh

    Raises
    ------
    InputError
        Naming the path: a suffix no reader knows, a missing file, or a file
        that could not be read (garbage, empty, or holding non-finite
        coordinates).
    """
    kind = check_mesh_path(path, "path")
    try:
        if kind == "openfoam":
            from . import formats

            return Mesh(formats.read_openfoam_points(path), np.zeros((0, 3), dtype=np.int64))
        if kind == "meshio":
            from .formats import read_meshio

            return read_meshio(path)
        return _read_surface(path, Path(path).suffix.lower())
    except InputError as exc:
        if str(path) in str(exc):
            raise
        # A file that reads but holds no valid mesh (inf coordinates, faces past the vertices ...).
        raise InputError(f"`path` {str(path)!r} holds no valid mesh: {exc}") from None


def save_mesh(path: str | os.PathLike, mesh) -> None:
    """Write a mesh (`Mesh`, ``(vertices, faces)`` or pyvista) in any format `load_mesh` reads.

    The path comes first, ``save_mesh(path, mesh)``, as in every function of
    the library that writes a file (`numpy.save`, ``meshio.write``,
    `lattices.rig.save`, `lattices.viz.render`).  A `Mesh` with
    ``cells`` keeps them, and its point and cell data, in meshio formats (and
    in VTK); a surface format gets the point data where it stores them (VTK,
    VTP; PLY, STL, OBJ and OFF keep the geometry alone); an OpenFOAM
    ``points`` file gets the vertices only.

    PLY and STL files store float32 coordinates: vertices beyond float32's
    range are refused (an `InputError` naming the first such row) rather
    than written as ``inf``; VTK, VTP and the meshio formats keep float64.
    Nothing is written when the mesh or path is refused.
    """
    if isinstance(mesh, (str, os.PathLike)) and not isinstance(path, (str, os.PathLike)):
        raise InputError(f"`path` must be the file and `mesh` the mesh: the order is save_mesh(path, mesh); "
                         f"got the path {os.fspath(mesh)!r} as `mesh`")
    mesh = Mesh.coerce(mesh)
    kind = check_mesh_path(path, "path", write=True)
    suffix = Path(path).suffix.lower()
    if kind == "surface" and suffix in FLOAT32_FORMATS:
        with np.errstate(over="ignore"):
            overflow = np.isinf(mesh.vertices.astype(np.float32)).any(axis=1)
        if overflow.any():
            row = int(np.argmax(overflow))
            raise InputError(f"`mesh` vertex row {row} {mesh.vertices[row].tolist()} overflows the float32 "
                             f"coordinates of {suffix} files; write .vtp, .vtk or .vtu to keep float64")
    from . import formats

    if kind == "openfoam":
        formats.write_openfoam_points(path, mesh.vertices)
    elif kind == "meshio" or (suffix == ".vtk" and mesh.cells):
        formats.write_meshio(path, mesh)
    elif suffix in _PYVISTA:
        mesh.to_pyvista().save(str(path))
    else:
        import pymeshlab

        meshes = pymeshlab.MeshSet()
        meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=np.array(mesh.vertices),
                                       face_matrix=np.array(mesh.faces, dtype=np.int32)))
        meshes.save_current_mesh(str(path))
