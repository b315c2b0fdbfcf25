"""Point sets in every form a user holds them, and the box that builders enclose them in.

`as_point_source` takes an array, a `lattices.Mesh`, a pyvista dataset, a
trimesh mesh or an object with ``vertices``/``points`` and returns a
`PointSource`: the validated ``(n, dim)`` points and a way to rebuild an
object of the input's type around moved points.  Deformers bind and call
through it, so ``d(mesh, pose)`` returns a mesh with the same faces.

`padded_box` is the axis-aligned box the ``around`` builders of lattices,
cages and scattered-data deformers enclose a point set in.

Large point arrays are copied and checked in one compiled pass
(`lattices._kernels.arrays.finite_copy`), the same answers as
`lattices.errors.as_points` (which stays pure NumPy, so that validating an
argument never starts a compiled kernel) with one trip through memory.
"""

from __future__ import annotations

import copy

import numpy as np

from ..errors import MAX_COORDINATE, as_points, as_positive, point_row_error

__all__ = ["PointSource", "as_point_source", "checked_points", "padded_box", "FAST_COPY"]

#: Point arrays of at least this many rows are copied and checked by a compiled pass.
FAST_COPY = 1 << 14


def checked_points(points, name: str = "points", dim=3, float32: bool = False,
                   limit: float = MAX_COORDINATE) -> np.ndarray:
    """`lattices.errors.as_points`, with large arrays copied and checked by one compiled pass.

    Same arguments, result and errors as `lattices.errors.as_points`; a
    C- or otherwise-ordered ``(n, dim)`` array of at least `FAST_COPY` rows
    in the target precision is copied and checked for finiteness and
    ``limit`` in one pass, so that the copy and the check share their memory
    traffic.
    """
    keep = float32 and getattr(points, "dtype", None) == np.float32
    dtype = np.float32 if keep else np.float64
    allowed = (2, 3) if dim is None else ((dim,) if isinstance(dim, int) else tuple(dim))
    if not (isinstance(points, np.ndarray) and points.dtype == dtype and points.ndim == 2
            and points.shape[0] >= FAST_COPY and points.shape[1] in allowed):
        return as_points(points, name, dim=dim, float32=float32, limit=limit)
    from .._kernels.arrays import finite_copy

    array = np.empty(points.shape, dtype=dtype)
    row = int(finite_copy(points, array, float(limit)))
    if row >= 0:
        raise point_row_error(name, row, array[row], limit)
    return array


class PointSource:
    """Points taken from an array, a `Mesh`, a pyvista dataset, a trimesh mesh or an object with ``vertices``/``points``.

    ``points`` is a fresh validated ``(n, dim)`` float64 array;
    ``with_points(moved, normals=None)`` returns an object of the input's
    type carrying ``moved`` instead (the same faces, cells, point and cell
    data), or the array itself for array input.  ``has_normals`` says whether
    the input carries point normals; ``normals`` is then a callable mapping
    them to the deformed ones (from the deformer's Jacobian), and without it
    the normals are recomputed from the deformed surface.  Built by
    `as_point_source`.
    """

    def __init__(self, points: np.ndarray, rebuild=None, has_normals: bool = False):
        self.points = points
        self._rebuild = rebuild
        self.has_normals = has_normals

    def with_points(self, moved: np.ndarray, normals=None):
        """The input with its points replaced by ``moved`` (never modifying the input)."""
        if self._rebuild is None:
            return moved
        return self._rebuild(moved, normals if self.has_normals else None)


def _is_trimesh(value) -> bool:
    return type(value).__module__.split(".")[0] == "trimesh" and hasattr(value, "vertices") and hasattr(value, "faces")


def as_point_source(value, name: str = "points", dim=3, float32: bool = False) -> PointSource:
    """Accept points in every form a user holds them; see `PointSource`.

    Parameters
    ----------
    value : (n, dim) array_like, Mesh, pyvista dataset, trimesh mesh, or object with ``vertices`` or ``points``
        Pyvista datasets (``PolyData``, ``UnstructuredGrid``, ...) keep their
        cells, point and cell data; a ``"Normals"`` point array is
        transformed (or recomputed, see `PointSource`) and cell normals are
        recomputed.  Trimesh meshes (the optional ``trimesh`` extra) keep
        their faces and vertex and face attributes; their vertex normals are
        transformed, their face normals recomputed.  Other objects are
        rebuilt by their ``with_vertices`` method, or by a shallow copy with
        the attribute replaced.
    name : str
        The argument's name in error messages.
    dim : int or tuple of int or None
        As in `lattices.errors.as_points`.
    float32 : bool
        Keep float32 points float32 (else every input becomes float64).

    Returns
    -------
    PointSource

    Examples
    --------
    >>> import lattices
    >>> tri = lattices.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> source = as_point_source(tri)
    >>> moved = source.with_points(source.points + 1)
    >>> type(moved).__name__, moved.faces.tolist(), moved.vertices[0].tolist()
    ('Mesh', [[0, 1, 2]], [1.0, 1.0, 1.0])
    """
    from .mesh import Mesh

    if isinstance(value, Mesh):
        return PointSource(checked_points(value.vertices, f"{name}.vertices", dim=dim, float32=float32),
                           lambda moved, normals: value.with_vertices(moved))
    if isinstance(value, np.ndarray) or isinstance(value, (list, tuple)):
        return PointSource(checked_points(value, name, dim=dim, float32=float32))
    if _is_trimesh(value):
        def rebuild_trimesh(moved, normals):        # faces, vertex and face attributes kept
            out = value.copy()
            out.vertices = moved
            if normals is not None:
                out.vertex_normals = normals(np.asarray(value.vertex_normals, dtype=np.float64))
            return out
        return PointSource(checked_points(value.vertices, f"{name}.vertices", dim=dim, float32=float32),
                           rebuild_trimesh, True)
    if hasattr(value, "points") and hasattr(value, "n_cells") and hasattr(value, "copy"):
        given = value.point_data.get("Normals") if hasattr(value, "point_data") else None

        def rebuild_dataset(moved, normals):          # pyvista: cells, point and cell data kept
            out = value.copy(deep=True)
            out.points = moved
            cell_normals = hasattr(out, "cell_data") and "Normals" in out.cell_data
            if given is not None or cell_normals:
                fresh = None
                if hasattr(out, "compute_normals") and (normals is None or cell_normals):
                    bare = out.copy(deep=True)            # stale normal arrays would be passed through
                    bare.clear_data()
                    fresh = bare.compute_normals(point_normals=given is not None, cell_normals=cell_normals,
                                                 split_vertices=False, consistent_normals=False,
                                                 auto_orient_normals=False)
                if given is not None:
                    out.point_data["Normals"] = normals(np.asarray(given, dtype=np.float64)) if normals is not None \
                        else fresh.point_data["Normals"]
                if cell_normals and fresh is not None:
                    out.cell_data["Normals"] = fresh.cell_data["Normals"]
            return out
        return PointSource(checked_points(value.points, f"{name}.points", dim=dim, float32=float32), rebuild_dataset,
                           given is not None)
    for attribute in ("vertices", "points"):
        if hasattr(value, attribute) and not callable(getattr(value, attribute)):
            def rebuild(moved, normals, attribute=attribute):
                if attribute == "vertices" and hasattr(value, "with_vertices"):
                    return value.with_vertices(moved)
                out = value.copy() if hasattr(value, "copy") else copy.copy(value)
                setattr(out, attribute, moved)
                return out
            return PointSource(checked_points(getattr(value, attribute), f"{name}.{attribute}", dim=dim,
                                              float32=float32), rebuild)
    return PointSource(checked_points(value, name, dim=dim, float32=float32))


def padded_box(points, padding: float, dim=3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The axis-aligned box that ``around`` builders enclose ``points`` in.

    Each side is pushed out by ``padding`` times the largest extent; a flat
    direction gets at least 1e-3 of the largest extent, so the box never has
    zero volume.

    Parameters
    ----------
    points : (n, d) array_like, Mesh, pyvista dataset or trimesh mesh
        The point set (a mesh's vertices; see `as_point_source`).
    padding : float
        The margin, as a fraction of the largest extent (``>= 0``).
    dim : int or tuple of int or None
        As in `lattices.errors.as_points`.

    Returns
    -------
    points : (n, d) float
        The validated points.
    low : (d,) float
        Lowest corner of the padded box.
    extent : (d,) float
        Its edge lengths.

    Examples
    --------
    >>> points, low, extent = padded_box([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0]], 0.5)
    >>> low.tolist(), extent.tolist()
    ([-1.0, -1.0, -1.0], [3.0, 4.0, 2.002])
    """
    points = as_point_source(points, "points", dim=dim).points
    padding = as_positive(padding, "padding", allow_zero=True)
    low, high = points.min(axis=0), points.max(axis=0)
    extent = high - low
    biggest = float(extent.max())
    if biggest == 0:
        biggest = max(1.0, float(np.abs(low).max()))
    extent = np.maximum(extent, 1e-3 * biggest)
    return points, low - padding * biggest, extent + 2 * padding * biggest
