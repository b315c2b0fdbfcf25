"""The triangle-mesh type, loading and saving.

`Mesh` holds read-only ``vertices (n, 3)`` and triangle ``faces (m, 3)``.
Files are read and written through pyvista (OBJ, PLY, STL, VTK, VTP) and
pymeshlab (OFF, and OBJ/PLY/STL when pyvista cannot); polygon faces are
triangulated on load.  Every other format meshio knows (Gmsh, Abaqus,
Nastran, Kratos MDPA, SU2, Exodus, Medit, VTU ...) goes through meshio and
keeps its cells, volume cells included, in ``Mesh.cells``; an OpenFOAM
``polyMesh/points`` file is read and written directly (`lattices.geometry.formats`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, as_array, as_points

__all__ = ["Mesh", "load_mesh", "save_mesh", "MESH_FORMATS"]

#: File suffixes `load_mesh` and `save_mesh` understand.
MESH_FORMATS = (".obj", ".ply", ".stl", ".off", ".vtk", ".vtp")
_PYVISTA = (".obj", ".ply", ".stl", ".vtk", ".vtp")


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh: ``vertices (n, 3) float`` and ``faces (m, 3) int``.

    Both arrays are read-only copies.  Deformers act on ``vertices``;
    ``with_vertices`` makes the deformed mesh.

    Examples
    --------
    >>> import numpy as np
    >>> tri = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> tri.n_vertices, tri.n_faces
    (3, 1)
    >>> tri.with_vertices(tri.vertices + 1).vertices[0].tolist()
    [1.0, 1.0, 1.0]
    """

    vertices: np.ndarray
    faces: np.ndarray
    #: Cell blocks of a solver mesh, ``((type, (k, c) int), ...)`` with meshio's
    #: type names ("tetra", "hexahedron", "triangle" ...); empty for plain surfaces.
    cells: tuple = ()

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
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "cells", _check_cells(self.cells, len(vertices)))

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
        """The same connectivity with new vertex positions."""
        vertices = as_points(vertices, "vertices", dim=3)
        if vertices.shape != self.vertices.shape:
            raise InputError(f"`vertices` must have shape {self.vertices.shape}, got {vertices.shape}")
        return Mesh(vertices, self.faces, self.cells)

    def to_pyvista(self):
        """A ``pyvista.PolyData`` with the same vertices and triangles."""
        import pyvista as pv

        cells = np.hstack([np.full((self.n_faces, 1), 3), self.faces]).ravel()
        return pv.PolyData(np.array(self.vertices), cells)

    @classmethod
    def from_pyvista(cls, dataset) -> "Mesh":
        """Convert a pyvista dataset (its surface, triangulated)."""
        import pyvista as pv

        if not isinstance(dataset, pv.PolyData):
            dataset = dataset.extract_surface()
        dataset = dataset.triangulate()
        faces = dataset.faces.reshape(-1, 4)[:, 1:] if dataset.n_cells else np.zeros((0, 3), np.int64)
        return cls(np.asarray(dataset.points, dtype=np.float64), faces)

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


def _solver_format(path) -> str | None:
    """``"openfoam"`` or ``"meshio"`` for a solver mesh file, None for the surface formats."""
    from .formats import is_openfoam_points, meshio_suffix

    if is_openfoam_points(path):
        return "openfoam"
    if Path(path).suffix.lower() not in MESH_FORMATS and meshio_suffix(path):
        return "meshio"
    return None


def _suffix(path, name) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in MESH_FORMATS:
        raise InputError(f"`{name}` must end in one of {', '.join(MESH_FORMATS)}, a suffix meshio knows, "
                         f"or be an OpenFOAM 'points' file; got {str(path)!r}")
    return suffix


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh: OBJ, PLY, STL, OFF, VTK, VTP, every meshio format, or OpenFOAM points.

    Parameters
    ----------
    path : str or PathLike
        A meshio format (``.msh``, ``.inp``, ``.bdf``, ``.mdpa``, ``.su2``,
        ``.e``, ``.mesh``, ``.vtu`` ...) keeps its cells in ``Mesh.cells``;
        a file named ``points`` (OpenFOAM ``polyMesh/points``) gives the
        points with no faces.  A VTK file holding volume cells is read
        through meshio too.

    Returns
    -------
    Mesh
    """
    kind = _solver_format(path)
    if kind is not None:
        if not Path(path).is_file():
            raise InputError(f"`path` does not name a file: {str(path)!r}")
        from . import formats

        if kind == "openfoam":
            return Mesh(formats.read_openfoam_points(path), np.zeros((0, 3), dtype=np.int64))
        return formats.read_meshio(path)
    suffix = _suffix(path, "path")
    if not Path(path).is_file():
        raise InputError(f"`path` does not name a file: {str(path)!r}")
    if suffix in _PYVISTA:
        import pyvista as pv

        dataset = pv.read(str(path))
        volume = (pv.CellType.TETRA, pv.CellType.VOXEL, pv.CellType.HEXAHEDRON, pv.CellType.WEDGE,
                  pv.CellType.PYRAMID, pv.CellType.QUADRATIC_TETRA, pv.CellType.QUADRATIC_HEXAHEDRON)
        if suffix == ".vtk" and isinstance(dataset, pv.UnstructuredGrid) and np.isin(dataset.celltypes, volume).any():
            from .formats import read_meshio

            return read_meshio(path)
        return Mesh.from_pyvista(dataset)
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.load_new_mesh(str(path))
    loaded = meshes.current_mesh()
    return Mesh(loaded.vertex_matrix(), loaded.face_matrix())


def save_mesh(mesh, path: str | os.PathLike) -> None:
    """Write a mesh (`Mesh`, ``(vertices, faces)`` or pyvista) in any format `load_mesh` reads.

    A `Mesh` with ``cells`` keeps them in meshio formats (and in VTK); an
    OpenFOAM ``points`` file gets the vertices only.
    """
    mesh = Mesh.coerce(mesh)
    kind = _solver_format(path)
    if kind is not None:
        from . import formats

        if kind == "openfoam":
            formats.write_openfoam_points(mesh.vertices, path)
        else:
            formats.write_meshio(mesh, path)
        return
    suffix = _suffix(path, "path")
    folder = Path(path).resolve().parent
    if not folder.is_dir():
        raise InputError(f"`path` is in a folder that does not exist: {str(folder)!r}")
    if suffix == ".vtk" and mesh.cells:
        from .formats import write_meshio

        write_meshio(mesh, path)
        return
    if suffix in _PYVISTA:
        mesh.to_pyvista().save(str(path))
        return
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=np.array(mesh.vertices), face_matrix=np.array(mesh.faces, dtype=np.int32)))
    meshes.save_current_mesh(str(path))
