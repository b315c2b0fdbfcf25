"""Deformations of `dask.array` point sets: the same deformation, on a Dask cluster.

``lattices.dask.deform(deformer, points, pose)`` takes an ``(n, dim)`` dask
array of points and returns the dask array of deformed points: each block of
rows is bound and deformed where it lives (`lattices.core.deform_chunked`),
and the deformer and pose enter the task graph once, as one shared
dependency, rather than once per block.  Every block's result is the
in-memory result bit for bit, so a deformation outgrows one machine without
changing.  The arguments come in the library's one order for deformation
functions: the deformer, then the points, then the pose (as
`lattices.core.deform_chunked` and ``deformer(points, pose)``).

Dask is an optional dependency (``pip install lattices-deform[dask]``);
importing this module without it raises an `ImportError` that says so.

Examples
--------
>>> import numpy as np, dask.array as da, lattices
>>> import lattices.dask as ldask
>>> twist = lattices.Twist(axis="z", rate=0.5)
>>> points = np.random.default_rng(0).normal(size=(1000, 3))
>>> moved = ldask.deform(twist, da.from_array(points, chunks=(250, 3)))
>>> bool(np.array_equal(moved.compute(scheduler="sync"), twist(points)))
True
"""

from __future__ import annotations

import numpy as np

try:
    import dask
    import dask.array as da
except ImportError as exc:  # pragma: no cover - the extra is missing
    raise ImportError("lattices.dask needs dask: pip install 'lattices-deform[dask]'") from exc

from .core import CHUNK, Deformer, deform_chunked
from .errors import InputError

__all__ = ["deform"]


def _block(points, shipped, size):
    deformer, pose = shipped
    return deform_chunked(deformer, np.asarray(points, dtype=np.float64), pose, size=size)


def deform(deformer, points, pose=None, size: int = CHUNK):
    """Deformed points of a dask array, block by block; lazy (call ``compute`` or ``persist``).

    Parameters
    ----------
    deformer : Deformer
    points : (n, dim) dask.array or array_like
        Chunked along rows; blocks that split the columns are merged first.
    pose : optional
        Any pose the deformer accepts (``None``: its ``pose``); validated now.
    size : int
        Points bound at a time inside a block (bounds each worker's memory).

    Returns
    -------
    (n, dim) float64 dask.array
        Chunked like ``points``.
    """
    if not isinstance(deformer, Deformer):
        raise InputError(f"`deformer` must be a Deformer, got {type(deformer).__name__}")
    if isinstance(pose, da.Array):
        raise InputError("`pose` is a dask array: the order is deform(deformer, points, pose), the points second")
    if not isinstance(points, da.Array):
        points = da.from_array(np.asarray(points), chunks=(CHUNK * 4, -1))
    if points.ndim != 2 or points.shape[1] != deformer.dim:
        raise InputError(f"`points` must have shape (n, {deformer.dim}), got shape {points.shape}")
    if any(np.isnan(c) for c in points.shape) or points.shape[0] == 0:
        raise InputError(f"`points` must have known, non-zero rows, got shape {points.shape}")
    deformer.check_pose(deformer.pose if pose is None else pose)
    if len(points.chunks[1]) != 1:
        points = points.rechunk({1: -1})
    shipped = dask.delayed((deformer, deformer.pose if pose is None else pose), pure=True, traverse=False)
    return da.map_blocks(_block, points, shipped, size, dtype=np.float64, chunks=points.chunks,
                         meta=np.empty((0, deformer.dim)))
