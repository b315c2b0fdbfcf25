"""The basis values of tensor lattices: per axis, the non-zero Bernstein or B-spline functions at the bound parameters.

`block_values` computes one axis's values for one block of rows of one
cell; the re-pose contraction (`lattices._kernels.tensor_repose`) calls it
from compiled code on blocks in cache, and `tensor_values` on every bound
row (the Jacobian and the assembled weights).  Its arguments are one
axis's data (the axis's row of parameters, its degree, its constants), never
the axis number: a constant axis passed from compiled code would compile
one specialisation per axis.
"""

from __future__ import annotations

import numpy as np

from . import FLOATS, kernel
from .intrinsics import fma

__all__ = ["block_values", "tensor_values"]


@kernel(floats=FLOATS, outputs=("u", "saved", "values"), boundscheck=False)
def block_values(x, lo, m, n_knots, degree, binomial, coefficients, lead, shift, u, saved,
                 values):  # pragma: no cover - compiled
    """Non-zero basis values of one axis at parameters ``x[lo:lo + m]`` (one cell) into ``values[:degree + 1, :m]``.

    Bernstein (``n_knots == 0``): ``C(n, i) x^i (1 - x)^(n - i)`` with the
    axis's ``binomial`` row.  B-spline: the cell's span polynomials
    (`lattices.geometry.bases.span_polynomials`), ``coefficients[r, k]``
    the coefficient of ``t^k`` in function ``r``, in the local coordinate
    ``t = x lead - shift``, by Horner's rule with the degree written out,
    so that a point's values stay in registers.  The loops over points are
    innermost, so they vectorise; ``u`` and ``saved`` are ``(m,)`` buffers
    of the values' dtype, and the constants have that dtype too, so that
    float32 values are computed in float32 without conversions.  ``x`` is
    read through a view that starts at the block (see
    `lattices._kernels.tensor_repose`).
    """
    n = degree
    one = binomial[0]                         # C(n, 0) = 1, in the values' dtype
    xs = x[lo:lo + m]
    if n_knots == 0:
        for p in range(m):
            u[p] = xs[p]
            values[0, p] = one
            saved[p] = one
        for i in range(1, n + 1):             # x^i
            for p in range(m):
                values[i, p] = values[i - 1, p] * u[p]
        for i in range(n, -1, -1):            # times C(n, i) (1 - x)^(n - i)
            c = binomial[i]
            for p in range(m):
                values[i, p] *= c * saved[p]
                saved[p] *= one - u[p]
        return
    for p in range(m):
        u[p] = xs[p]                           # in the values' dtype
    for p in range(m):
        u[p] = fma(u[p], lead, -shift)
    for r in range(n + 1):
        h = coefficients[r]
        if n == 1:
            h0, h1 = h[0], h[1]
            for p in range(m):
                values[r, p] = fma(h1, u[p], h0)
        elif n == 2:
            h0, h1, h2 = h[0], h[1], h[2]
            for p in range(m):
                t = u[p]
                values[r, p] = fma(fma(h2, t, h1), t, h0)
        elif n == 3:
            h0, h1, h2, h3 = h[0], h[1], h[2], h[3]
            for p in range(m):
                t = u[p]
                values[r, p] = fma(fma(fma(h3, t, h2), t, h1), t, h0)
        elif n == 4:
            h0, h1, h2, h3, h4 = h[0], h[1], h[2], h[3], h[4]
            for p in range(m):
                t = u[p]
                values[r, p] = fma(fma(fma(fma(h4, t, h3), t, h2), t, h1), t, h0)
        else:
            h0, h1, h2, h3, h4, h5 = h[0], h[1], h[2], h[3], h[4], h[5]
            for p in range(m):
                t = u[p]
                values[r, p] = fma(fma(fma(fma(fma(h5, t, h4), t, h3), t, h2), t, h1), t, h0)


_block_values = block_values.compiled


@kernel(outputs=("v0", "v1", "v2"), boundscheck=False)
def tensor_values(params, cell_start, cell_offset, n_knots, degree, binomial, coefficients, lead, shift, v0, v1,
                  v2):  # pragma: no cover - compiled
    """Every bound row's per-axis basis values, ``v_a`` ``(w_a, m)`` (``v2`` unused in 2-D), segment by segment.

    In float64 (its callers, the Jacobian and the assembled weights, work
    in double precision whatever the binding's).  Each segment's values are computed into C-contiguous buffers and copied
    out, so that `block_values` always gets the arrays the re-pose gives it.
    """
    dim = params.shape[0]
    for c in range(cell_start.shape[0]):
        lo = cell_offset[c]
        m = cell_offset[c + 1] - lo
        u = np.empty(m, v0.dtype)
        saved = np.empty(m, v0.dtype)
        for a in range(dim):
            out = v0 if a == 0 else v1 if a == 1 else v2
            values = np.empty((out.shape[0], m), v0.dtype)
            _block_values(params[a], lo, m, n_knots[a], degree[a], binomial[a], coefficients[a, cell_start[c, a]],
                          lead[a], shift[a, cell_start[c, a]], u, saved, values)
            out[:, lo:lo + m] = values
