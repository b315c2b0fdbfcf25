"""The analytic deformers' per-point loop: affine maps of rows."""

from __future__ import annotations

from . import kernel
from .intrinsics import fma

__all__ = ["affine_rows"]


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def affine_rows(points, matrix, offset, out):  # pragma: no cover - compiled
    """``out[p] = matrix @ points[p] + offset`` for ``(n, d)`` rows, one thread (callers chunk it).

    Each row is ``offset[i]`` plus the products in column order, each added by
    one `fma`: as fast as compiler-chosen contraction, and the same bits in
    every compiled variant.  Double precision only: the analytic deformers
    compute in float64 whatever their input.
    """
    d = points.shape[1]
    for p in range(points.shape[0]):
        for i in range(d):
            acc = offset[i]
            for j in range(d):
                acc = fma(matrix[i, j], points[p, j], acc)
            out[p, i] = acc
