"""Compiled kernels (numba) of tensor lattices: the fused bind and the re-pose contraction.

Bind is two passes over the points, neither with a full-size temporary:

1. `count_cells`: local coordinates (cross-product formula), inside/outside,
   and the cell of each influenced point, counted per chunk of points;
2. `fill_binding`: the same per-point work again (a dozen flops, cheaper than
   storing and re-reading it) and each point's basis values written straight
   into their place in the binding, grouped by cell (a counting sort whose
   write positions come from the counts of pass 1).

Within a cell, points stay in increasing order, so the binding does not depend
on the chunking or the thread count.  Parameters are computed in float64 for
float32 points too; basis values are stored in the points' precision.

Re-pose (`add_contraction_3d`, `add_contraction_2d`) contracts the per-axis
basis values with each cell's displacement block, ``sum_abc v0[a] v1[b] v2[c]
D[i0+a, j0+b, k0+c]``: points are processed in blocks whose rows share one
control block, the loops over points are innermost (so they vectorise), and
each block writes only its own rows.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from .._kernels import BLOCK

__all__ = ["BLOCK", "MODES", "add_contraction_2d", "add_contraction_3d", "blocks_of_cells", "count_cells",
           "fill_binding"]

#: Outside policies, as the kernels number them.
MODES = {"identity": 0, "clamp": 1, "falloff": 2}


def blocks_of_cells(cell_offset: np.ndarray, cell_start: np.ndarray, cells: np.ndarray):
    """Split the rows of the chosen ``cells`` into blocks of at most `BLOCK` rows.

    Returns ``(first, last, start)``: block ``b`` covers rows
    ``first[b]:last[b]`` and its control block starts at ``start[b]``.
    """
    counts = cell_offset[cells + 1] - cell_offset[cells]
    per_cell = -(-counts // BLOCK)
    owner = np.repeat(cells, per_cell)
    rank = np.arange(owner.size) - np.repeat(np.cumsum(per_cell) - per_cell, per_cell)
    first = cell_offset[owner] + rank * BLOCK
    last = np.minimum(first + BLOCK, cell_offset[owner + 1])
    return first.astype(np.int64), last.astype(np.int64), np.ascontiguousarray(cell_start[owner], dtype=np.int64)


# -- bind ---------------------------------------------------------------------------------


@nb.njit(cache=True, boundscheck=False, inline="always")
def _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x):  # pragma: no cover - compiled
    """Clamped parameters of point ``p`` into ``x``; returns its fade (0: not influenced).

    ``x = inverse @ (point - origin)``; inside the region (with ``tol``
    slack) the fade is 1; outside it is 0 (``mode`` 0, identity), 1 (clamp)
    or ``smoothstep(1 - |point - (origin + clamped @ axes)| / falloff)``
    (falloff).
    """
    dim = origin.size
    within = True
    for a in range(dim):
        s = 0.0
        for j in range(dim):
            s += inverse[a, j] * (np.float64(points[p, j]) - origin[j])
        if s < low[a] - tol or s > high[a] + tol:
            within = False
        x[a] = min(max(s, low[a]), high[a])
    if within or mode == 1:
        return 1.0
    if mode == 0:
        return 0.0
    squared = 0.0
    for j in range(dim):
        corner = origin[j]
        for a in range(dim):
            corner += x[a] * axes[a, j]
        squared += (np.float64(points[p, j]) - corner) ** 2
    t = min(max(1.0 - np.sqrt(squared) / falloff, 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


@nb.njit(cache=True, boundscheck=False, inline="always")
def _cell_of(x, knots, n_knots, degree, scale, spans, first):  # pragma: no cover - compiled
    """Flat cell index (C order over ``spans``) of clamped parameters ``x``; the first control per axis into ``first``.

    Bernstein axes (``n_knots[a] == 0``) have one cell.  B-spline axes take
    the knot span ``k`` with ``t_k <= scale x < t_{k+1}``, clipped to the
    valid spans (the far end belongs to the last one).
    """
    cell = 0
    for a in range(x.size):
        start = 0
        if n_knots[a] > 0:
            u = scale[a] * x[a]
            lo, hi = 0, n_knots[a]          # first knot > u, by bisection
            while lo < hi:
                mid = (lo + hi) // 2
                if knots[a, mid] <= u:
                    lo = mid + 1
                else:
                    hi = mid
            span = min(max(lo - 1, degree[a]), n_knots[a] - degree[a] - 2)
            start = span - degree[a]
        first[a] = start
        cell = cell * spans[a] + start
    return cell


@nb.njit(parallel=True, cache=True, boundscheck=False)
def count_cells(points, origin, inverse, axes, low, high, tol, mode, falloff, knots, n_knots, degree, scale, spans,
                chunk, inside, counts):  # pragma: no cover - compiled
    """Pass 1: ``inside[p]`` (influenced) and ``counts[c, cell]``, influenced points per chunk and cell.

    Chunk ``c`` holds points ``c * chunk`` up to ``(c + 1) * chunk``.
    """
    n = points.shape[0]
    dim = origin.size
    for c in prange(counts.shape[0]):
        x = np.empty(dim)
        first = np.empty(dim, dtype=np.int64)
        for p in range(c * chunk, min(n, (c + 1) * chunk)):
            weight = _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x)
            if weight > 0.0:
                inside[p] = True
                counts[c, _cell_of(x, knots, n_knots, degree, scale, spans, first)] += 1
            else:
                inside[p] = False


@nb.njit(cache=True, boundscheck=False, inline="always")
def _basis(x, a, knots, n_knots, degree, scale, binomial, span, left, right, values):  # pragma: no cover - compiled
    """Non-zero basis values of axis ``a`` at ``x`` into ``values[:degree + 1]``.

    Bernstein: ``C(n, i) x^i (1 - x)^(n - i)``; B-spline: Cox-de Boor at
    ``scale x`` in knot span ``span`` (``left``, ``right`` are buffers).
    """
    p = degree[a]
    if n_knots[a] == 0:
        r = 1.0 - x
        power = 1.0
        for i in range(p + 1):
            values[i] = binomial[a, i] * power
            power *= x
        power = 1.0
        for i in range(p, -1, -1):
            values[i] *= power
            power *= r
        return
    u = scale[a] * x
    values[0] = 1.0
    for q in range(1, p + 1):
        left[q] = u - knots[a, span + 1 - q]
        right[q] = knots[a, span + q] - u
        saved = 0.0
        for r in range(q):
            temp = values[r] / (right[r + 1] + left[q - r])
            values[r] = saved + right[r + 1] * temp
            saved = left[q - r] * temp
        values[q] = saved


@nb.njit(parallel=True, cache=True, boundscheck=False)
def fill_binding(points, origin, inverse, axes, low, high, tol, mode, falloff, knots, n_knots, degree, scale, spans,
                 binomial, chunk, position, index, v0, v1, v2, fade):  # pragma: no cover - compiled
    """Pass 2: each influenced point's row, basis values and fade, at its place in cell order.

    ``position[c, cell]`` is where chunk ``c``'s first point of ``cell`` goes
    (advanced in place); ``v0, v1, v2`` are the ``(degree + 1, m)`` basis
    values per axis (``v2`` unused in 2-D); ``fade`` is empty unless ``mode``
    is falloff.
    """
    n = points.shape[0]
    dim = origin.size
    has_fade = fade.size > 0
    for c in prange(position.shape[0]):
        x = np.empty(dim)
        first = np.empty(dim, dtype=np.int64)
        width = binomial.shape[1]
        buffer = np.empty(width)
        left = np.empty(width)
        right = np.empty(width)
        for p in range(c * chunk, min(n, (c + 1) * chunk)):
            weight = _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x)
            if weight <= 0.0:
                continue
            cell = _cell_of(x, knots, n_knots, degree, scale, spans, first)
            q = position[c, cell]
            position[c, cell] = q + 1
            index[q] = p
            if has_fade:
                fade[q] = weight
            _basis(x[0], 0, knots, n_knots, degree, scale, binomial, first[0] + degree[0], left, right, buffer)
            for i in range(v0.shape[0]):
                v0[i, q] = buffer[i]
            _basis(x[1], 1, knots, n_knots, degree, scale, binomial, first[1] + degree[1], left, right, buffer)
            for i in range(v1.shape[0]):
                v1[i, q] = buffer[i]
            if dim == 3:
                _basis(x[2], 2, knots, n_knots, degree, scale, binomial, first[2] + degree[2], left, right, buffer)
                for i in range(v2.shape[0]):
                    v2[i, q] = buffer[i]


# -- re-pose ------------------------------------------------------------------------------


@nb.njit(parallel=True, cache=True, fastmath=True, boundscheck=False)
def add_contraction_3d(v0, v1, v2, first, last, start, grid, rows, fade, base, out):  # pragma: no cover - compiled
    """``out[rows[p]] = base[rows[p]] + fade[p] * sum_abc v0[a,p] v1[b,p] v2[c,p] grid[i0+a, j0+b, k0+c]``.

    ``v*`` are ``(w, m)`` basis values, ``grid`` is ``(n0, n1, n2, 3)`` (of
    their dtype: float32 bindings accumulate in float32) and ``fade`` is
    empty when there is no fade.  ``base`` may be ``out`` itself (then this
    adds).  Zero displacements are skipped.
    """
    w0, w1, w2 = v0.shape[0], v1.shape[0], v2.shape[0]
    dtype = v0.dtype
    for blk in prange(first.size):
        lo = first[blk]
        hi = last[blk]
        m = hi - lo
        i0, j0, k0 = start[blk, 0], start[blk, 1], start[blk, 2]
        acc0 = np.zeros(m, dtype)
        acc1 = np.zeros(m, dtype)
        acc2 = np.zeros(m, dtype)
        in0 = np.empty(m, dtype)
        in1 = np.empty(m, dtype)
        in2 = np.empty(m, dtype)
        for a in range(w0):
            va = v0[a, lo:hi]
            for b in range(w1):
                vb = v1[b, lo:hi]
                touched = False
                for c in range(w2):
                    d0 = grid[i0 + a, j0 + b, k0 + c, 0]
                    d1 = grid[i0 + a, j0 + b, k0 + c, 1]
                    d2 = grid[i0 + a, j0 + b, k0 + c, 2]
                    if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
                        continue
                    vc = v2[c, lo:hi]
                    if not touched:
                        for p in range(m):
                            in0[p] = vc[p] * d0
                            in1[p] = vc[p] * d1
                            in2[p] = vc[p] * d2
                        touched = True
                        continue
                    for p in range(m):
                        in0[p] += vc[p] * d0
                        in1[p] += vc[p] * d1
                        in2[p] += vc[p] * d2
                if touched:
                    for p in range(m):
                        w = va[p] * vb[p]
                        acc0[p] += w * in0[p]
                        acc1[p] += w * in1[p]
                        acc2[p] += w * in2[p]
        if fade.size:
            for p in range(m):
                acc0[p] *= fade[lo + p]
                acc1[p] *= fade[lo + p]
                acc2[p] *= fade[lo + p]
        for p in range(m):
            r = rows[lo + p]
            out[r, 0] = base[r, 0] + acc0[p]
            out[r, 1] = base[r, 1] + acc1[p]
            out[r, 2] = base[r, 2] + acc2[p]


@nb.njit(parallel=True, cache=True, fastmath=True, boundscheck=False)
def add_contraction_2d(v0, v1, first, last, start, grid, rows, fade, base, out):  # pragma: no cover - compiled
    """The 2-D version of `add_contraction_3d` (``grid`` is ``(n0, n1, e)``)."""
    w0, w1 = v0.shape[0], v1.shape[0]
    e_dim = grid.shape[2]
    for blk in prange(first.size):
        lo = first[blk]
        m = last[blk] - lo
        i0, j0 = start[blk, 0], start[blk, 1]
        acc = np.zeros((e_dim, m), v0.dtype)
        for a in range(w0):
            for b in range(w1):
                for e in range(e_dim):
                    d = grid[i0 + a, j0 + b, e]
                    if d == 0.0:
                        continue
                    for p in range(m):
                        acc[e, p] += v0[a, lo + p] * v1[b, lo + p] * d
        if fade.size:
            for e in range(e_dim):
                for p in range(m):
                    acc[e, p] *= fade[lo + p]
        for p in range(m):
            for e in range(e_dim):
                out[rows[lo + p], e] = base[rows[lo + p], e] + acc[e, p]
