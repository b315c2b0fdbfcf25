"""Solver mesh formats: everything meshio reads and writes, and OpenFOAM's ``polyMesh/points``.

CFD and FEM pipelines keep their meshes in solver formats (Gmsh, Abaqus,
Nastran, Kratos MDPA, SU2, Exodus, Medit, VTU ...); a morphing step reads the
points, moves them and writes the same mesh back with its cells untouched.
`read_meshio` gives a `Mesh` whose ``cells`` hold every cell block of the
file (volume cells included) and whose ``faces`` are its surface triangles;
`write_meshio` writes them back.  OpenFOAM keeps the points of a mesh in an
ASCII ``constant/polyMesh/points`` file (a ``FoamFile`` header, a count and
one ``(x y z)`` per line); `read_openfoam_points` and `write_openfoam_points`
handle it directly, and faces and cells stay in the case's other files.
The writers take the path first, as every writer of the library does.

Exodus needs the ``netCDF4`` package and the HDF5-based formats (MED, XDMF
binary, CGNS, H5M) need ``h5py``: install the ``formats`` extra.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError, as_points

__all__ = ["MESHIO_SUFFIXES", "is_openfoam_points", "read_meshio", "write_meshio", "read_openfoam_points",
           "write_openfoam_points", "surface_triangles"]


def _meshio():
    try:
        import meshio
    except ImportError as error:  # pragma: no cover - a declared dependency
        raise ImportError("solver mesh formats need the meshio package (pip install meshio)") from error
    return meshio


def _suffixes() -> tuple[str, ...]:
    try:
        return tuple(sorted(_meshio().extension_to_filetypes, key=len, reverse=True))
    except ImportError:  # pragma: no cover
        return ()


#: Nastran bulk data files: points are written with 10 significant digits.
NASTRAN_SUFFIXES = (".bdf", ".nas", ".fem")
#: The meshio format written for a suffix that names several: ``.msh`` is Gmsh's (meshio would take the
#: first of its candidates, ANSYS Fluent); both are read, whichever the file holds.
WRITE_FORMATS = {".msh": "gmsh"}
#: File suffixes handed to meshio (longest first, so ``.vol.gz`` wins over ``.gz``).
MESHIO_SUFFIXES = _suffixes()


def meshio_suffix(path) -> str | None:
    """The meshio suffix ``path`` ends in, or None."""
    name = Path(path).name.lower()
    return next((s for s in MESHIO_SUFFIXES if name.endswith(s)), None)


def is_openfoam_points(path) -> bool:
    """Whether ``path`` names an OpenFOAM points file (``points`` or ``points.gz``)."""
    return Path(path).name in ("points", "points.gz")


# -- meshio --------------------------------------------------------------------

_SPLIT = {"triangle": [[0, 1, 2]], "quad": [[0, 1, 2], [0, 2, 3]]}
#: Faces of volume cells (outward for meshio's node orderings), as triangle fans.
_CELL_FACES = {
    "tetra": [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
    "hexahedron": [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]],
    "wedge": [[0, 2, 1], [3, 4, 5], [0, 1, 4, 3], [1, 2, 5, 4], [2, 0, 3, 5]],
    "pyramid": [[0, 3, 2, 1], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
}


def surface_triangles(cells) -> np.ndarray:
    """Triangles of a cell list: its triangle and quad blocks, else the boundary of its volume cells.

    Parameters
    ----------
    cells : sequence of (str, (k, c) int)
        meshio cell blocks ``(type, connectivity)``.

    Returns
    -------
    (m, 3) int
    """
    surface = [np.asarray(data)[:, fan].reshape(-1, 3) for kind, data in cells for fan in [_SPLIT.get(kind)]
               if fan is not None]
    if surface:
        return np.concatenate(surface).astype(np.int64)
    faces = []
    for kind, data in cells:
        for face in _CELL_FACES.get(kind, ()):
            faces.append(np.asarray(data)[:, face])
    if not faces:
        return np.zeros((0, 3), dtype=np.int64)
    triangles, quads = [f for f in faces if f.shape[1] == 3], [f for f in faces if f.shape[1] == 4]
    boundary = []
    for group in (triangles, quads):
        if not group:
            continue
        stacked = np.concatenate(group)
        _, first, counts = np.unique(np.sort(stacked, axis=1), axis=0, return_index=True, return_counts=True)
        outer = stacked[np.sort(first[counts == 1])]
        boundary.append(outer[:, _SPLIT["triangle" if outer.shape[1] == 3 else "quad"]].reshape(-1, 3))
    return np.concatenate(boundary).astype(np.int64)


def read_meshio(path: str | os.PathLike):
    """Read any meshio format into a `Mesh` that keeps every cell block and its data.

    Returns
    -------
    Mesh
        ``vertices`` are the file's points (2-D points get ``z = 0``),
        ``cells`` its cell blocks, ``faces`` its surface triangles
        (`surface_triangles`), ``point_data`` and ``cell_data`` its numeric
        fields (meshio's layout: one cell-data array per block).
    """
    from .mesh import Mesh

    meshio = _meshio()
    printed = io.StringIO()
    try:
        # meshio prints each failed attempt (``.msh`` is tried as ANSYS, then Gmsh) and its final error, then
        # exits: the caller gets one InputError instead.
        with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
            data = meshio.read(str(path))
    except (ImportError, ModuleNotFoundError) as error:
        raise InputError(f"reading {str(path)!r} needs an optional package: {error} "
                         f"(pip install 'lattices-deform[formats]')") from None
    except (Exception, SystemExit) as error:  # meshio raises bare exceptions (or exits) on bad files
        said = [line.strip() for line in printed.getvalue().splitlines() if line.strip()]
        why = re.sub(r"^error:\s*", "", said[-1], flags=re.IGNORECASE) if isinstance(error, SystemExit) and said \
            else f"{type(error).__name__}: {error}"
        raise InputError(f"`path` {str(path)!r} could not be read as {meshio_suffix(path)}: {why}") from None
    points = np.asarray(data.points, dtype=np.float64)
    if points.ndim == 2 and points.shape[1] == 2:
        points = np.hstack([points, np.zeros((len(points), 1))])
    cells = tuple((block.type, np.asarray(block.data, dtype=np.int64)) for block in data.cells)
    point_data = {name: np.asarray(values) for name, values in data.point_data.items()
                  if np.asarray(values).dtype.kind in "biuf"}
    cell_data = {name: tuple(np.asarray(block) for block in blocks) for name, blocks in data.cell_data.items()
                 if all(np.asarray(block).dtype.kind in "biuf" for block in blocks)}
    return Mesh(points, surface_triangles(cells), cells, point_data, cell_data)


def write_meshio(path: str | os.PathLike, mesh) -> None:
    """Write a `Mesh` (its ``cells``, or its triangles when it has none) and its data in any meshio format.

    ``.msh`` is written as Gmsh 4.1 (`WRITE_FORMATS`).

    Raises
    ------
    InputError
        Naming the path, when meshio cannot write the mesh in that format
        (a cell type or field the format does not hold) or needs an optional
        package.
    """
    meshio = _meshio()
    cells = list(mesh.cells) if mesh.cells else [("triangle", np.asarray(mesh.faces))]
    points = np.array(mesh.vertices)
    if meshio_suffix(path) in NASTRAN_SUFFIXES:
        # Nastran's large fields hold 16 characters: 10 significant digits (and meshio checks the width).
        points = np.array([float(f"{value:.9e}") for value in points.ravel()]).reshape(points.shape)
    point_data = {name: np.array(values) for name, values in mesh.point_data.items()}
    cell_data = {name: [np.array(block) for block in blocks] for name, blocks in mesh.cell_data.items()}
    if WRITE_FORMATS.get(meshio_suffix(path)) == "gmsh" and "gmsh:physical" not in cell_data:
        # meshio's Gmsh 4.1 writer builds the optional $Entities section from the node tags and then needs a
        # physical tag per cell block; without physical groups (a file meshio wrote itself) leave the section out.
        point_data.pop("gmsh:dim_tags", None)
    try:
        meshio.write(str(path), meshio.Mesh(points, [(k, np.asarray(c)) for k, c in cells],
                                            point_data=point_data, cell_data=cell_data),
                     file_format=WRITE_FORMATS.get(meshio_suffix(path)))
    except (ImportError, ModuleNotFoundError) as error:
        raise InputError(f"writing {str(path)!r} needs an optional package: {error} "
                         f"(pip install 'lattices-deform[formats]')") from None
    except OSError:
        raise
    except Exception as error:  # meshio's writers raise bare exceptions on what a format cannot hold
        Path(path).unlink(missing_ok=True)          # no half-written file left behind
        raise InputError(f"`path` {str(path)!r}: meshio could not write this mesh as {meshio_suffix(path)}: "
                         f"{type(error).__name__}: {error}") from None


# -- OpenFOAM points -------------------------------------------------------------

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_VECTOR = re.compile(rf"^\(\s*({_NUMBER})\s+({_NUMBER})\s+({_NUMBER})\s*\)$")


def _open_text(path, mode):
    return gzip.open(path, mode + "t") if str(path).endswith(".gz") else open(path, mode)


def _strip_comments(lines):
    """Lines with ``//`` and ``/* */`` comments blanked, numbering kept."""
    inside, out = False, []
    for line in lines:
        text, kept = line, ""
        while text:
            if inside:
                end = text.find("*/")
                if end < 0:
                    text = ""
                else:
                    inside, text = False, text[end + 2:]
            else:
                start, slash = text.find("/*"), text.find("//")
                if slash >= 0 and (start < 0 or slash < start):
                    kept, text = kept + text[:slash], ""
                elif start >= 0:
                    kept, inside, text = kept + text[:start], True, text[start + 2:]
                else:
                    kept, text = kept + text, ""
        out.append(kept.strip())
    return out


def read_openfoam_points(path: str | os.PathLike) -> np.ndarray:
    """Read an OpenFOAM ASCII ``polyMesh/points`` file (optionally ``.gz``).

    Returns
    -------
    (n, 3) float

    Raises
    ------
    InputError
        A malformed file; the message names the path and the line.
    """
    path = Path(path)
    with _open_text(path, "r") as handle:
        lines = _strip_comments(handle.read().splitlines())

    def fail(number, why):
        raise InputError(f"`path` {str(path)!r}, line {number + 1}: {why}")

    row = 0
    while row < len(lines) and not lines[row]:
        row += 1
    if row < len(lines) and lines[row].startswith("FoamFile"):
        header = []
        while row < len(lines) and "}" not in lines[row]:
            header.append(lines[row])
            row += 1
        if row == len(lines):
            fail(row - 1, "the FoamFile header is not closed with '}'")
        row += 1
        text = " ".join(header)
        found = re.search(r"\bformat\s+(\w+)\s*;", text)
        if found and found.group(1) != "ascii":
            fail(row - 1, f"format {found.group(1)!r} is not supported; write the case in ascii (foamFormatConvert)")
    while row < len(lines) and not lines[row]:
        row += 1
    if row == len(lines):
        fail(max(row - 1, 0), "no point count found")
    count_text = lines[row]
    if count_text.isdigit():
        count = int(count_text)
        row += 1
        while row < len(lines) and not lines[row]:
            row += 1
        if row == len(lines) or lines[row] != "(":
            fail(min(row, len(lines) - 1), f"expected '(' after the point count, got {lines[row] if row < len(lines) else 'end of file'!r}")
        row += 1
    else:
        fail(row, f"expected the number of points, got {count_text!r}")
    points = np.empty((count, 3))
    for index in range(count):
        while row < len(lines) and not lines[row]:
            row += 1
        if row == len(lines):
            fail(len(lines) - 1, f"the file ends after {index} of {count} points")
        match = _VECTOR.match(lines[row])
        if match is None:
            fail(row, f"expected a point '(x y z)', got {lines[row]!r}")
        points[index] = [float(v) for v in match.groups()]
        row += 1
    while row < len(lines) and not lines[row]:
        row += 1
    if row == len(lines) or lines[row] != ")":
        fail(min(row, len(lines) - 1), f"expected ')' after {count} points, got "
                                       f"{lines[row] if row < len(lines) else 'end of file'!r}")
    if not np.isfinite(points).all():
        fail(row, "the points must be finite")
    return points


def write_openfoam_points(path: str | os.PathLike, points) -> None:
    """Write ``(n, 3)`` points as an OpenFOAM ASCII ``polyMesh/points`` file (``.gz`` compresses).

    Values are written with 17 significant digits, so a round trip is exact.
    """
    points = as_points(points, "points", dim=3)
    lines = ["FoamFile", "{", "    version     2.0;", "    format      ascii;", "    class       vectorField;",
             '    location    "constant/polyMesh";', "    object      points;", "}", "", str(len(points)), "("]
    lines += [f"({x:.17g} {y:.17g} {z:.17g})" for x, y, z in points]
    lines += [")", ""]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with _open_text(path, "w") as handle:
        handle.write("\n".join(lines))
