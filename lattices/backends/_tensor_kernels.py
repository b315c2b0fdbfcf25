"""Compiled kernels (numba) of tensor lattices: the fused bind and the re-pose contraction.

A binding stores, per influenced point, its row and its clamped local
parameters, grouped by cell; the basis values are recomputed from the
parameters on every re-pose, block by block in cache (a few dozen flops per
point against hundreds for the contraction), so a binding holds a point's
row and parameters instead of its basis values, several times less memory,
and a bind writes that much less.

Bind is one pass over the points, window by window of rows (`fill_windows`),
with no full-size temporary: each point's local coordinates (cross-product
formula), inside/outside, clamped parameters and cell are computed once into
the window task's buffers (in cache), counted per cell, and then each
influenced point's row, parameters and fade are written at their place in
segment order (a counting sort within the window; a segment is one cell's
points within one window of rows).  Window ``w`` writes from place
``w * window``; `close_gaps` moves the windows together when some points are
not influenced.  One-cell lattices (every Bernstein lattice) write straight
away.  Within a segment, points stay in increasing order; the windows depend
on the point count and the lattice only, so the binding does not depend on
the thread count.  The two passes it replaced (`count_cells`, then
`fill_binding` at positions from the counts) give the same binding and stay
as its reference.  Parameters are computed in float64 for
float32 points too and stored in the points' precision.

Re-pose of a 3-D lattice of degree 1 to 7 per axis, when the edit moves
most rows of a cell's controls (`add_polynomial_3d`), first writes each cell's displacement as one
polynomial in the cell's centred local coordinates (`cell_polynomials`, a
few thousand flops per cell and re-pose) and then evaluates it at every
point by nested Horner's rule: no basis values and no weight products, and
per row of the last axis only the point's coordinate and row sums are
loaded (cubic last two axes, the common B-spline, take both in one pass
with the accumulators: `_horner_square3`; quartic ones, the 5^3 Bernstein
lattice, one coordinate at a time: `_horner_square4`).  Its loops use 512-bit vectors on AVX-512 (`widest_vectors`):
they are bound by fused multiply-adds, and a wider vector does more of them per
instruction.  For lattices of several cells a parallel task keeps one
window's results in binding order and writes the output rows in increasing
order, because scattered writes wait for their cache lines; each row's place
in the binding (its ``slot``) is computed once per binding.  A re-pose
of the bound points without a fade writes positions (each cell's polynomial
plus its rest position, an affine function of the local coordinates) and
does not read the points, a quarter of its memory traffic.

Loops over a block index views that start at the block (``x = params[a,
lo:lo + m]`` and then ``x[p]``), never ``params[a, lo + p]``: numba wraps a
negative index around, and since ``lo`` could be negative for all LLVM
knows, that select makes each vector load a gather, one element at a time.

Sparse edits (and 2-D lattices, wider axes and Jacobians) contract the per-axis
basis values with each segment's displacement block, ``sum_abc v0[a] v1[b]
v2[c] D[i0+a, j0+b, k0+c]``: points are processed in blocks of `REPOSE_BLOCK`
rows that share one control block, a few blocks per parallel task (which
allocates its buffers once); a block's basis values are computed into local
buffers (B-splines by Horner's rule on each span's polynomials), each row of
the sum over the last axis is written out for its number of taps with its
displacements in registers, and the loops over points are innermost (so
they vectorise); each block writes only its own rows.  Segments hold one
window of the points (see `Parallelepiped`), so a re-pose writes in cache.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from .._kernels.intrinsics import fma, widest_vectors

__all__ = ["HORNER_WIDTH", "MODES", "REPOSE_BLOCK", "add_contraction_2d", "add_contraction_3d", "add_polynomial_3d",
           "add_values_3d", "blocks_of_cells", "cell_polynomials", "close_gaps", "count_cells", "fill_binding",
           "fill_windows", "on_edge", "tensor_values"]

#: Outside policies, as the kernels number them.
MODES = {"identity": 0, "clamp": 1, "fade": 2}
#: Rows per re-pose block: the block's basis values and accumulators stay in L1 cache.
REPOSE_BLOCK = 256
#: Re-pose blocks per parallel task: a task allocates its buffers once.
GROUP_BLOCKS = 4
#: The polynomial re-pose pads a block to a multiple of this many bytes of one coordinate (8 float64
#: rows, 16 float32 ones), so that its loops run whole (unrolled) vector iterations and no scalar
#: remainder (which cost as much as the block's vector part).  One 512-bit vector of either precision:
#: whole vector iterations with the least padding.
LANE_BYTES = 64
#: Rows per parallel task of `on_edge`.
BIND_CHUNK_ROWS = 1 << 16
#: Widest axis of a cell the polynomial re-pose takes (degree 7: its Horner rows are written out).
HORNER_WIDTH = 8


def blocks_of_cells(cell_offset: np.ndarray, cell_start: np.ndarray, cells: np.ndarray, block: int = REPOSE_BLOCK):
    """Split the rows of the chosen ``cells`` into blocks of at most ``block`` rows.

    Returns ``(first, last, start)``: block ``b`` covers rows
    ``first[b]:last[b]`` and its control block starts at ``start[b]``.
    """
    counts = cell_offset[cells + 1] - cell_offset[cells]
    per_cell = -(-counts // block)
    owner = np.repeat(cells, per_cell)
    rank = np.arange(owner.size) - np.repeat(np.cumsum(per_cell) - per_cell, per_cell)
    first = cell_offset[owner] + rank * block
    last = np.minimum(first + block, cell_offset[owner + 1])
    return first.astype(np.int64), last.astype(np.int64), np.ascontiguousarray(cell_start[owner], dtype=np.int64)


# -- bind ---------------------------------------------------------------------------------


@nb.njit(cache=True, boundscheck=False, inline="always")
def _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x):  # pragma: no cover - compiled
    """Clamped parameters of point ``p`` into ``x``; returns its fade (0: not influenced).

    ``x = inverse @ (point - origin)``; inside the region (with ``tol``
    slack) the fade is 1; outside it is 0 (``mode`` 0, identity), 1 (clamp)
    or ``smoothstep(1 - |point - (origin + clamped @ axes)| / falloff)``
    (fade; ``falloff`` is the lattice's ``fade_distance``).
    """
    dim = origin.size
    within = True
    if dim == 3:                              # written out: the common case, in registers
        d0 = np.float64(points[p, 0]) - origin[0]
        d1 = np.float64(points[p, 1]) - origin[1]
        d2 = np.float64(points[p, 2]) - origin[2]
        for a in range(3):
            s = inverse[a, 0] * d0 + inverse[a, 1] * d1 + inverse[a, 2] * d2
            if s < low[a] - tol or s > high[a] + tol:
                within = False
            x[a] = min(max(s, low[a]), high[a])
    else:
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
def _span(u, knots, a, n_knots, degree, reciprocal):  # pragma: no cover - compiled
    """Knot span ``k`` of axis ``a`` with ``t_k <= u < t_{k+1}`` (to round-off), clipped to the valid spans.

    The knots of these lattices are evenly spaced between the first and last
    valid span (``reciprocal`` is one over that spacing), so the span follows
    from the spacing.  A point within round-off of an inner knot may get the
    span on either side: the basis is continuous there, so its weights differ
    by round-off only.  (A search that corrects this cost more than the rest
    of the bind of a B-spline lattice.)
    """
    first, last = degree, n_knots - degree - 2
    span = first
    guess = (u - knots[a, first]) * reciprocal
    if guess > 0.0:
        span = first + int(min(guess, last - first))
    return span


@nb.njit(cache=True, boundscheck=False, inline="always")
def _cell_of(x, knots, n_knots, degree, scale, reciprocal, spans, first):  # pragma: no cover - compiled
    """Flat cell index (C order over ``spans``) of clamped parameters ``x``; the first control per axis into ``first``.

    Bernstein axes (``n_knots[a] == 0``) have one cell.  B-spline axes take
    the knot span ``k`` with ``t_k <= scale x < t_{k+1}``, clipped to the
    valid spans (the far end belongs to the last one).
    """
    cell = 0
    for a in range(x.size):
        start = 0
        if n_knots[a] > 0:
            start = _span(scale[a] * x[a], knots, a, n_knots[a], degree[a], reciprocal[a]) - degree[a]
        first[a] = start
        cell = cell * spans[a] + start
    return cell


@nb.njit(parallel=True, cache=True, boundscheck=False)
def count_cells(points, origin, inverse, axes, low, high, tol, mode, falloff, knots, n_knots, degree, scale, reciprocal,
                spans, chunk, inside, counts):  # pragma: no cover - compiled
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
                counts[c, _cell_of(x, knots, n_knots, degree, scale, reciprocal, spans, first)] += 1
            else:
                inside[p] = False


@nb.njit(parallel=True, cache=True, boundscheck=False)
def fill_binding(points, origin, inverse, axes, low, high, tol, mode, falloff, knots, n_knots, degree, scale,
                 reciprocal, spans, chunk, position, index, params, fade):  # pragma: no cover - compiled
    """Pass 2: each influenced point's row, clamped parameters and fade, at its place in segment order.

    ``position[c, cell]`` is where chunk ``c``'s first point of ``cell`` goes
    (advanced in place); ``params`` is ``(d, m)``; ``fade`` is empty unless
    ``mode`` is falloff.
    """
    n = points.shape[0]
    dim = origin.size
    has_fade = fade.size > 0
    for c in prange(position.shape[0]):
        x = np.empty(dim)
        first = np.empty(dim, dtype=np.int64)
        for p in range(c * chunk, min(n, (c + 1) * chunk)):
            weight = _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x)
            if weight <= 0.0:
                continue
            cell = _cell_of(x, knots, n_knots, degree, scale, reciprocal, spans, first)
            q = position[c, cell]
            position[c, cell] = q + 1
            index[q] = p
            if has_fade:
                fade[q] = weight
            for a in range(dim):
                params[a, q] = x[a]


@nb.njit(parallel=True, cache=True, boundscheck=False)
def fill_windows(points, origin, inverse, axes, low, high, tol, mode, falloff, knots, n_knots, degree, scale,
                 reciprocal, spans, window, inside, index, params, fade, counts):  # pragma: no cover - compiled
    """The bind in one pass: window ``w``'s influenced points, sorted by cell, from place ``w * window`` on.

    A window holds points ``w * window`` up to ``(w + 1) * window``; its
    task locates each once, keeps the parameters, fades and cells in its
    own buffers (in cache), counts the points per cell into ``counts[w]``
    and then writes the rows, parameters and fades in cell order (points in
    increasing order within a cell).  One-cell lattices write straight
    away.  `close_gaps` then moves the windows together when some points
    are not influenced.
    """
    n = points.shape[0]
    dim = origin.size
    cells = counts.shape[1]
    has_fade = fade.size > 0
    for w in prange(counts.shape[0]):
        lo = w * window
        hi = min(n, lo + window)
        x = np.empty(dim)
        first = np.empty(dim, dtype=np.int64)
        if cells == 1:
            q = lo
            for p in range(lo, hi):
                weight = _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x)
                inside[p] = weight > 0.0
                if weight > 0.0:
                    index[q] = p
                    if has_fade:
                        fade[q] = weight
                    for a in range(dim):
                        params[a, q] = x[a]
                    q += 1
            counts[w, 0] = q - lo
        else:
            held = np.empty((hi - lo, dim), dtype=params.dtype)        # one point's parameters together
            held_fade = np.empty(hi - lo if has_fade else 0, dtype=fade.dtype)
            cell_of = np.empty(hi - lo, dtype=np.int32)
            for p in range(lo, hi):
                weight = _locate(points, p, origin, inverse, axes, low, high, tol, mode, falloff, x)
                inside[p] = weight > 0.0
                cell = -1
                if weight > 0.0:
                    cell = _cell_of(x, knots, n_knots, degree, scale, reciprocal, spans, first)
                    counts[w, cell] += 1
                    for a in range(dim):
                        held[p - lo, a] = x[a]
                    if has_fade:
                        held_fade[p - lo] = weight
                cell_of[p - lo] = cell
            position = np.empty(cells, dtype=np.int64)
            q = lo
            for c in range(cells):
                position[c] = q
                q += counts[w, c]
            for j in range(hi - lo):
                cell = cell_of[j]
                if cell >= 0:
                    q = position[cell]
                    position[cell] = q + 1
                    index[q] = lo + j
                    for a in range(dim):
                        params[a, q] = held[j, a]
                    if has_fade:
                        fade[q] = held_fade[j]


@nb.njit(cache=True, boundscheck=False)
def close_gaps(window, counts, index, params, fade):  # pragma: no cover - compiled
    """Move window ``w``'s ``counts[w]`` rows (from ``w * window``) to follow the earlier windows'; returns the total.

    Every row moves towards the front, window by window in order, so copying
    forwards in place is safe.
    """
    has_fade = fade.size > 0
    q = 0
    for c in range(counts.size):
        start = c * window
        if q != start:
            for j in range(counts[c]):
                index[q + j] = index[start + j]
                for a in range(params.shape[0]):
                    params[a, q + j] = params[a, start + j]
                if has_fade:
                    fade[q + j] = fade[start + j]
        q += counts[c]
    return q


# -- basis values -------------------------------------------------------------------------


@nb.njit(cache=True, boundscheck=False)
def _block_values(params, lo, m, a, start, n_knots, degree, binomial, coefficients, lead, shift, u, saved,
                  values):  # pragma: no cover - compiled
    """Non-zero basis values of axis ``a`` for rows ``lo:lo + m`` of one cell into ``values[:degree + 1, :m]``.

    Bernstein: ``C(n, i) x^i (1 - x)^(n - i)``.  B-spline: the cell's span
    polynomials (`lattices.geometry.bases.span_polynomials`) in the local
    coordinate ``t = x lead - shift[span]``, by Horner's rule with the
    degree written out, so that a point's values stay in registers.  (Not
    inlined into its callers, which would then each compile five
    written-out degrees per axis.)  The loops over points
    are innermost, so they vectorise; ``u`` and ``saved`` are ``(m,)``
    buffers of the values' dtype, and the constants have that dtype too, so
    that float32 values are computed in float32 without conversions.
    """
    n = degree[a]
    one = binomial[a, 0]                      # C(n, 0) = 1, in the values' dtype
    x = params[a, lo:lo + m]                  # a view: no wrapped index, so vector loads (see add_polynomial_3d)
    if n_knots[a] == 0:
        for p in range(m):
            u[p] = x[p]
            values[0, p] = one
            saved[p] = one
        for i in range(1, n + 1):             # x^i
            for p in range(m):
                values[i, p] = values[i - 1, p] * u[p]
        for i in range(n, -1, -1):            # times C(n, i) (1 - x)^(n - i)
            c = binomial[a, i]
            for p in range(m):
                values[i, p] *= c * saved[p]
                saved[p] *= one - u[p]
        return
    scale = lead[a]
    offset = shift[a, start]
    for p in range(m):
        u[p] = x[p]                            # in the values' dtype
    for p in range(m):
        u[p] = fma(u[p], scale, -offset)
    for r in range(n + 1):
        h = coefficients[a, start, r]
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


@nb.njit(parallel=True, cache=True, boundscheck=False)
def tensor_values(params, cell_start, cell_offset, n_knots, degree, binomial, coefficients, lead, shift, v0, v1,
                  v2):  # pragma: no cover - compiled
    """Every bound row's per-axis basis values, ``v_a`` ``(w_a, m)`` (``v2`` unused in 2-D)."""
    dim = params.shape[0]
    for c in prange(cell_start.shape[0]):
        lo = cell_offset[c]
        m = cell_offset[c + 1] - lo
        u = np.empty(m, v0.dtype)
        saved = np.empty(m, v0.dtype)
        view = v0[:, lo:lo + m]
        _block_values(params, lo, m, 0, cell_start[c, 0], n_knots, degree, binomial, coefficients, lead, shift, u,
                      saved, view)
        view = v1[:, lo:lo + m]
        _block_values(params, lo, m, 1, cell_start[c, 1], n_knots, degree, binomial, coefficients, lead, shift, u,
                      saved, view)
        if dim == 3:
            view = v2[:, lo:lo + m]
            _block_values(params, lo, m, 2, cell_start[c, 2], n_knots, degree, binomial, coefficients, lead, shift,
                          u, saved, view)


# -- re-pose ------------------------------------------------------------------------------


@nb.njit(cache=True, boundscheck=False, inline="always")
def _row3(v0, v1, v2, a, b, m, g, k, acc0, acc1, acc2):  # pragma: no cover - compiled
    """Row ``(a, b)`` of 3 taps: ``acc_e += v0[a] v1[b] sum_c v2[c] g[k + c, e]`` (nothing if all zero)."""
    x0, y0, z0 = g[k, 0], g[k, 1], g[k, 2]
    x1, y1, z1 = g[k + 1, 0], g[k + 1, 1], g[k + 1, 2]
    x2, y2, z2 = g[k + 2, 0], g[k + 2, 1], g[k + 2, 2]
    if not (x0 != 0.0 or y0 != 0.0 or z0 != 0.0 or x1 != 0.0 or y1 != 0.0 or z1 != 0.0 or x2 != 0.0 or
            y2 != 0.0 or z2 != 0.0):
        return
    for p in range(m):
        w = v0[a, p] * v1[b, p]
        u0, u1, u2 = v2[0, p], v2[1, p], v2[2, p]
        acc0[p] = fma(w, fma(u2, x2, fma(u1, x1, u0 * x0)), acc0[p])
        acc1[p] = fma(w, fma(u2, y2, fma(u1, y1, u0 * y0)), acc1[p])
        acc2[p] = fma(w, fma(u2, z2, fma(u1, z1, u0 * z0)), acc2[p])


@nb.njit(cache=True, boundscheck=False, inline="always")
def _row4(v0, v1, v2, a, b, m, g, k, acc0, acc1, acc2):  # pragma: no cover - compiled
    """Row ``(a, b)`` of 4 taps: ``acc_e += v0[a] v1[b] sum_c v2[c] g[k + c, e]`` (nothing if all zero)."""
    x0, y0, z0 = g[k, 0], g[k, 1], g[k, 2]
    x1, y1, z1 = g[k + 1, 0], g[k + 1, 1], g[k + 1, 2]
    x2, y2, z2 = g[k + 2, 0], g[k + 2, 1], g[k + 2, 2]
    x3, y3, z3 = g[k + 3, 0], g[k + 3, 1], g[k + 3, 2]
    if not (x0 != 0.0 or y0 != 0.0 or z0 != 0.0 or x1 != 0.0 or y1 != 0.0 or z1 != 0.0 or x2 != 0.0 or
            y2 != 0.0 or z2 != 0.0 or x3 != 0.0 or y3 != 0.0 or z3 != 0.0):
        return
    for p in range(m):
        w = v0[a, p] * v1[b, p]
        u0, u1, u2, u3 = v2[0, p], v2[1, p], v2[2, p], v2[3, p]
        acc0[p] = fma(w, fma(u3, x3, fma(u2, x2, fma(u1, x1, u0 * x0))), acc0[p])
        acc1[p] = fma(w, fma(u3, y3, fma(u2, y2, fma(u1, y1, u0 * y0))), acc1[p])
        acc2[p] = fma(w, fma(u3, z3, fma(u2, z2, fma(u1, z1, u0 * z0))), acc2[p])


@nb.njit(cache=True, boundscheck=False, inline="always")
def _row5(v0, v1, v2, a, b, m, g, k, acc0, acc1, acc2):  # pragma: no cover - compiled
    """Row ``(a, b)`` of 5 taps: ``acc_e += v0[a] v1[b] sum_c v2[c] g[k + c, e]`` (nothing if all zero)."""
    x0, y0, z0 = g[k, 0], g[k, 1], g[k, 2]
    x1, y1, z1 = g[k + 1, 0], g[k + 1, 1], g[k + 1, 2]
    x2, y2, z2 = g[k + 2, 0], g[k + 2, 1], g[k + 2, 2]
    x3, y3, z3 = g[k + 3, 0], g[k + 3, 1], g[k + 3, 2]
    x4, y4, z4 = g[k + 4, 0], g[k + 4, 1], g[k + 4, 2]
    if not (x0 != 0.0 or y0 != 0.0 or z0 != 0.0 or x1 != 0.0 or y1 != 0.0 or z1 != 0.0 or x2 != 0.0 or
            y2 != 0.0 or z2 != 0.0 or x3 != 0.0 or y3 != 0.0 or z3 != 0.0 or x4 != 0.0 or y4 != 0.0 or
            z4 != 0.0):
        return
    for p in range(m):
        w = v0[a, p] * v1[b, p]
        u0, u1, u2, u3, u4 = v2[0, p], v2[1, p], v2[2, p], v2[3, p], v2[4, p]
        acc0[p] = fma(w, fma(u4, x4, fma(u3, x3, fma(u2, x2, fma(u1, x1, u0 * x0)))), acc0[p])
        acc1[p] = fma(w, fma(u4, y4, fma(u3, y3, fma(u2, y2, fma(u1, y1, u0 * y0)))), acc1[p])
        acc2[p] = fma(w, fma(u4, z4, fma(u3, z3, fma(u2, z2, fma(u1, z1, u0 * z0)))), acc2[p])


@nb.njit(cache=True, boundscheck=False, inline="always")
def _row(v0, v1, v2, a, b, m, g, k, w2, acc0, acc1, acc2):  # pragma: no cover - compiled
    """Row ``(a, b)`` of a block by the written-out kernel of ``w2`` taps; False when there is none for ``w2``."""
    if w2 == 3:
        _row3(v0, v1, v2, a, b, m, g, k, acc0, acc1, acc2)
    elif w2 == 4:
        _row4(v0, v1, v2, a, b, m, g, k, acc0, acc1, acc2)
    elif w2 == 5:
        _row5(v0, v1, v2, a, b, m, g, k, acc0, acc1, acc2)
    else:
        return False
    return True


@nb.njit(cache=True, boundscheck=False, inline="always")
def _contract_block(v0, v1, v2, m, i0, j0, k0, grid, wab, acc0, acc1, acc2):  # pragma: no cover - compiled
    """``acc_e[p] = sum_abc v0[a,p] v1[b,p] v2[c,p] grid[i0+a, j0+b, k0+c, e]`` for one block.

    Rows of three to five taps (quadratic to quartic B-splines and
    Bernstein axes) go through `_row`: the row's displacements are scalars
    and a point's whole row sum stays in registers, so each point costs one
    load and one store of its sums per row.  Other rows run four taps at a
    time (then one at a time for the rest): longer written-out rows spill
    registers, and each one written out lengthens the kernel's first
    compilation.  The loops over points are innermost,
    so they vectorise.  Rows (and taps) of zero displacement are skipped.
    Explicit fused multiply-adds (no compiler reassociation) make a point's
    result independent of its place in the block.
    """
    w2 = v2.shape[0]
    for p in range(m):
        acc0[p] = 0.0
        acc1[p] = 0.0
        acc2[p] = 0.0
    for a in range(v0.shape[0]):
        for b in range(v1.shape[0]):
            g = grid[i0 + a, j0 + b]
            if _row(v0, v1, v2, a, b, m, g, k0, w2, acc0, acc1, acc2):
                continue
            for p in range(m):
                wab[p] = v0[a, p] * v1[b, p]
            c = 0
            while c + 4 <= w2:
                k = k0 + c
                x0, y0, z0 = g[k, 0], g[k, 1], g[k, 2]
                x1, y1, z1 = g[k + 1, 0], g[k + 1, 1], g[k + 1, 2]
                x2, y2, z2 = g[k + 2, 0], g[k + 2, 1], g[k + 2, 2]
                x3, y3, z3 = g[k + 3, 0], g[k + 3, 1], g[k + 3, 2]
                if (x0 != 0.0 or y0 != 0.0 or z0 != 0.0 or x1 != 0.0 or y1 != 0.0 or z1 != 0.0
                        or x2 != 0.0 or y2 != 0.0 or z2 != 0.0 or x3 != 0.0 or y3 != 0.0 or z3 != 0.0):
                    for p in range(m):
                        u0, u1, u2, u3 = v2[c, p], v2[c + 1, p], v2[c + 2, p], v2[c + 3, p]
                        w = wab[p]
                        acc0[p] = fma(w, fma(u3, x3, fma(u2, x2, fma(u1, x1, u0 * x0))), acc0[p])
                        acc1[p] = fma(w, fma(u3, y3, fma(u2, y2, fma(u1, y1, u0 * y0))), acc1[p])
                        acc2[p] = fma(w, fma(u3, z3, fma(u2, z2, fma(u1, z1, u0 * z0))), acc2[p])
                c += 4
            while c < w2:
                k = k0 + c
                x0, y0, z0 = g[k, 0], g[k, 1], g[k, 2]
                if x0 != 0.0 or y0 != 0.0 or z0 != 0.0:
                    for p in range(m):
                        w = wab[p] * v2[c, p]
                        acc0[p] = fma(w, x0, acc0[p])
                        acc1[p] = fma(w, y0, acc1[p])
                        acc2[p] = fma(w, z0, acc2[p])
                c += 1


@nb.njit(cache=True, boundscheck=False, inline="always")
def _consecutive(r):  # pragma: no cover - compiled
    """Whether the rows ``r`` (not empty) are ``r[0], r[0] + 1, ...``: then they are written through a view."""
    gaps = 0
    for p in range(r.size):
        gaps += r[p] != r[0] + p
    return gaps == 0


@nb.njit(cache=True, boundscheck=False, inline="always")
def _write_rows(lo, m, rows, fade, base, out, acc0, acc1, acc2):  # pragma: no cover - compiled
    """``out[rows[lo + p]] = base[rows[lo + p]] + fade[lo + p] * acc[p]`` (no fade when ``fade`` is empty).

    When the rows are consecutive (every point of a one-cell lattice bound)
    they are written through views, which vectorise (see `add_polynomial_3d`).
    """
    if m == 0:
        return
    r = rows[lo:lo + m]
    if _consecutive(r):
        o = out[r[0]:r[0] + m]
        b = base[r[0]:r[0] + m]
        if fade.size == 0:
            for p in range(m):
                o[p, 0] = b[p, 0] + acc0[p]
                o[p, 1] = b[p, 1] + acc1[p]
                o[p, 2] = b[p, 2] + acc2[p]
            return
        f = fade[lo:lo + m]
        for p in range(m):
            o[p, 0] = b[p, 0] + f[p] * acc0[p]
            o[p, 1] = b[p, 1] + f[p] * acc1[p]
            o[p, 2] = b[p, 2] + f[p] * acc2[p]
        return
    if fade.size == 0:
        for p in range(m):
            k = r[p]
            out[k, 0] = base[k, 0] + acc0[p]
            out[k, 1] = base[k, 1] + acc1[p]
            out[k, 2] = base[k, 2] + acc2[p]
        return
    f = fade[lo:lo + m]
    for p in range(m):
        k = r[p]
        out[k, 0] = base[k, 0] + f[p] * acc0[p]
        out[k, 1] = base[k, 1] + f[p] * acc1[p]
        out[k, 2] = base[k, 2] + f[p] * acc2[p]


@nb.njit(cache=True, boundscheck=False, inline="always")
def _put_rows(lo, m, rows, out, acc0, acc1, acc2):  # pragma: no cover - compiled
    """``out[rows[lo + p]] = acc[p]``: `_write_rows` for results that are positions, not displacements."""
    if m == 0:
        return
    r = rows[lo:lo + m]
    if _consecutive(r):
        o = out[r[0]:r[0] + m]
        for p in range(m):
            o[p, 0] = acc0[p]
            o[p, 1] = acc1[p]
            o[p, 2] = acc2[p]
        return
    for p in range(m):
        k = r[p]
        out[k, 0] = acc0[p]
        out[k, 1] = acc1[p]
        out[k, 2] = acc2[p]


@nb.njit(cache=True, boundscheck=False, inline="always")
def _largest_block(first, last):  # pragma: no cover - compiled
    """Rows of the largest block (0 when there are none): the size of a task's buffers."""
    size = 0
    for blk in range(first.size):
        size = max(size, last[blk] - first[blk])
    return size


@nb.njit(parallel=True, cache=True, boundscheck=False)
def add_contraction_3d(params, first, last, start, grid, rows, fade, base, out, n_knots, degree, binomial,
                       coefficients, lead, shift):  # pragma: no cover - compiled
    """``out[rows[p]] = base[rows[p]] + fade[p] * sum_abc v0[a,p] v1[b,p] v2[c,p] grid[i0+a, j0+b, k0+c]``.

    The basis values ``v_a`` are computed from the stored ``params`` block by
    block.  ``grid`` is ``(n0, n1, n2, 3)``, in the binding's dtype (float32 bindings accumulate in float32); ``fade`` is
    empty when there is no fade.  ``base`` may be ``out`` itself (then this
    adds).  Zero displacements are skipped.  Blocks are taken in groups of
    `GROUP_BLOCKS`, and a group allocates its buffers once.
    """
    dtype = grid.dtype
    w0, w1, w2 = degree[0] + 1, degree[1] + 1, degree[2] + 1
    size = _largest_block(first, last)
    n_groups = -(-first.size // GROUP_BLOCKS)
    for group in prange(n_groups):
        widest_vectors()
        wab = np.empty(size, dtype)
        saved = np.empty(size, dtype)
        v0 = np.empty((w0, size), dtype)
        v1 = np.empty((w1, size), dtype)
        v2 = np.empty((w2, size), dtype)
        acc0 = np.empty(size, dtype)
        acc1 = np.empty(size, dtype)
        acc2 = np.empty(size, dtype)
        for blk in range(group * GROUP_BLOCKS, min(first.size, (group + 1) * GROUP_BLOCKS)):
            lo = first[blk]
            m = last[blk] - lo
            i0, j0, k0 = start[blk, 0], start[blk, 1], start[blk, 2]
            _block_values(params, lo, m, 0, i0, n_knots, degree, binomial, coefficients, lead, shift, wab, saved, v0)
            _block_values(params, lo, m, 1, j0, n_knots, degree, binomial, coefficients, lead, shift, wab, saved, v1)
            _block_values(params, lo, m, 2, k0, n_knots, degree, binomial, coefficients, lead, shift, wab, saved, v2)
            _contract_block(v0, v1, v2, m, i0, j0, k0, grid, wab, acc0, acc1, acc2)
            _write_rows(lo, m, rows, fade, base, out, acc0, acc1, acc2)


# -- re-pose by each cell's polynomial ------------------------------------------------------


@nb.njit(parallel=True, cache=True, boundscheck=False)
def on_edge(params, low, high, out):  # pragma: no cover - compiled
    """``out[p]``: whether a parameter of row ``p`` equals its axis's ``low`` or ``high`` (one pass, no temporaries)."""
    dim, n = params.shape
    for chunk in prange(-(-n // BIND_CHUNK_ROWS)):
        lo = chunk * BIND_CHUNK_ROWS
        m = min(n, lo + BIND_CHUNK_ROWS) - lo
        o = out[lo:lo + m]
        for p in range(m):
            o[p] = False
        for a in range(dim):
            x = params[a, lo:lo + m]
            l, h = low[a], high[a]
            for p in range(m):
                o[p] |= (x[p] == l) | (x[p] == h)


@nb.njit(parallel=True, cache=True, boundscheck=False)
def cell_polynomials(grid, starts, monomials, out):  # pragma: no cover - compiled
    """Each cell's displacement as a polynomial: ``out[c, i, j, k]`` multiplies ``s0^i s1^j s2^k``.

    Cell ``c``'s controls start at ``starts[c]``; ``monomials[a, start, r,
    k]`` is the coefficient of ``s^k`` in basis function ``r`` of the axis-
    ``a`` span whose controls start at ``start``.  Sum-factorised, one axis
    at a time, in float64, each sum in increasing ``r``.  The first two
    stages depend on fewer indices than a cell has (the last axis's span,
    then the last two axes' spans), so they are computed once for all the
    cells that share them, only where a requested cell needs them: for an
    8^3 cubic lattice about half the work of stage-by-stage per cell, and
    no allocation per cell.
    """
    n0, n1, n2, e_dim = grid.shape
    w0, w1, w2 = out.shape[1], out.shape[2], out.shape[3]
    spans1, spans2 = n1 - w1 + 1, n2 - w2 + 1
    need2 = np.zeros((n0, spans1, spans2), np.bool_)       # second stage at (i, j0, k0)
    for c in range(starts.shape[0]):
        for a in range(w0):
            need2[starts[c, 0] + a, starts[c, 1], starts[c, 2]] = True
    need1 = np.zeros((n0, n1, spans2), np.bool_)           # first stage at (i, j, k0)
    for i in range(n0):
        for j0 in range(spans1):
            for k0 in range(spans2):
                if need2[i, j0, k0]:
                    for b in range(w1):
                        need1[i, j0 + b, k0] = True
    # first[i, j, k0, k, e] = sum_r m2[k0][r, k] grid[i, j, k0 + r, e]
    first = np.zeros((n0, n1, spans2, w2, e_dim))
    for i in prange(n0):
        for j in range(n1):
            for k0 in range(spans2):
                if need1[i, j, k0]:
                    m2 = monomials[2, k0]
                    f = first[i, j, k0]
                    for r in range(w2):
                        g = grid[i, j, k0 + r]
                        for k in range(w2):
                            for e in range(e_dim):
                                f[k, e] += m2[r, k] * g[e]
    # second[i, j0, k0, j, k, e] = sum_r m1[j0][r, j] first[i, j0 + r, k0, k, e]
    second = np.zeros((n0, spans1, spans2, w1, w2, e_dim))
    for i in prange(n0):
        for j0 in range(spans1):
            m1 = monomials[1, j0]
            for k0 in range(spans2):
                if need2[i, j0, k0]:
                    h = second[i, j0, k0]
                    for r in range(w1):
                        f = first[i, j0 + r, k0]
                        for j in range(w1):
                            for k in range(w2):
                                for e in range(e_dim):
                                    h[j, k, e] += m1[r, j] * f[k, e]
    # out[c, i, j, k, e] = sum_r m0[i0][r, i] second[i0 + r, j0, k0, j, k, e]
    for c in prange(starts.shape[0]):
        i0, j0, k0 = starts[c, 0], starts[c, 1], starts[c, 2]
        m0 = monomials[0, i0]
        o = out[c]
        for i in range(w0):
            for j in range(w1):
                for k in range(w2):
                    for e in range(e_dim):
                        total = 0.0
                        for r in range(w0):
                            total += m0[r, i] * second[i0 + r, j0, k0, j, k, e]
                        o[i, j, k, e] = total


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner1(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 1, the coefficients in registers."""
    x0, x1 = g[0, 0], g[1, 0]
    y0, y1 = g[0, 1], g[1, 1]
    z0, z1 = g[0, 2], g[1, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(x1, t, x0))
        s1[p] = fma(s1[p], v, fma(y1, t, y0))
        s2[p] = fma(s2[p], v, fma(z1, t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner2(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 2, the coefficients in registers."""
    x0, x1, x2 = g[0, 0], g[1, 0], g[2, 0]
    y0, y1, y2 = g[0, 1], g[1, 1], g[2, 1]
    z0, z1, z2 = g[0, 2], g[1, 2], g[2, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(fma(x2, t, x1), t, x0))
        s1[p] = fma(s1[p], v, fma(fma(y2, t, y1), t, y0))
        s2[p] = fma(s2[p], v, fma(fma(z2, t, z1), t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner3(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 3, the coefficients in registers."""
    x0, x1, x2, x3 = g[0, 0], g[1, 0], g[2, 0], g[3, 0]
    y0, y1, y2, y3 = g[0, 1], g[1, 1], g[2, 1], g[3, 1]
    z0, z1, z2, z3 = g[0, 2], g[1, 2], g[2, 2], g[3, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(fma(fma(x3, t, x2), t, x1), t, x0))
        s1[p] = fma(s1[p], v, fma(fma(fma(y3, t, y2), t, y1), t, y0))
        s2[p] = fma(s2[p], v, fma(fma(fma(z3, t, z2), t, z1), t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner4(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 4, the coefficients in registers."""
    x0, x1, x2, x3, x4 = g[0, 0], g[1, 0], g[2, 0], g[3, 0], g[4, 0]
    y0, y1, y2, y3, y4 = g[0, 1], g[1, 1], g[2, 1], g[3, 1], g[4, 1]
    z0, z1, z2, z3, z4 = g[0, 2], g[1, 2], g[2, 2], g[3, 2], g[4, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(fma(fma(fma(x4, t, x3), t, x2), t, x1), t, x0))
        s1[p] = fma(s1[p], v, fma(fma(fma(fma(y4, t, y3), t, y2), t, y1), t, y0))
        s2[p] = fma(s2[p], v, fma(fma(fma(fma(z4, t, z3), t, z2), t, z1), t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner5(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 5, the coefficients in registers."""
    x0, x1, x2, x3, x4, x5 = g[0, 0], g[1, 0], g[2, 0], g[3, 0], g[4, 0], g[5, 0]
    y0, y1, y2, y3, y4, y5 = g[0, 1], g[1, 1], g[2, 1], g[3, 1], g[4, 1], g[5, 1]
    z0, z1, z2, z3, z4, z5 = g[0, 2], g[1, 2], g[2, 2], g[3, 2], g[4, 2], g[5, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(fma(fma(fma(fma(x5, t, x4), t, x3), t, x2), t, x1), t, x0))
        s1[p] = fma(s1[p], v, fma(fma(fma(fma(fma(y5, t, y4), t, y3), t, y2), t, y1), t, y0))
        s2[p] = fma(s2[p], v, fma(fma(fma(fma(fma(z5, t, z4), t, z3), t, z2), t, z1), t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner6(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 6, the coefficients in registers."""
    x0, x1, x2, x3, x4, x5, x6 = g[0, 0], g[1, 0], g[2, 0], g[3, 0], g[4, 0], g[5, 0], g[6, 0]
    y0, y1, y2, y3, y4, y5, y6 = g[0, 1], g[1, 1], g[2, 1], g[3, 1], g[4, 1], g[5, 1], g[6, 1]
    z0, z1, z2, z3, z4, z5, z6 = g[0, 2], g[1, 2], g[2, 2], g[3, 2], g[4, 2], g[5, 2], g[6, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(fma(fma(fma(fma(fma(x6, t, x5), t, x4), t, x3), t, x2), t, x1), t, x0))
        s1[p] = fma(s1[p], v, fma(fma(fma(fma(fma(fma(y6, t, y5), t, y4), t, y3), t, y2), t, y1), t, y0))
        s2[p] = fma(s2[p], v, fma(fma(fma(fma(fma(fma(z6, t, z5), t, z4), t, z3), t, z2), t, z1), t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner7(g, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = s_e t1 + sum_k g[k, e] t2^k`` for degree 7, the coefficients in registers."""
    x0, x1, x2, x3, x4, x5, x6, x7 = g[0, 0], g[1, 0], g[2, 0], g[3, 0], g[4, 0], g[5, 0], g[6, 0], g[7, 0]
    y0, y1, y2, y3, y4, y5, y6, y7 = g[0, 1], g[1, 1], g[2, 1], g[3, 1], g[4, 1], g[5, 1], g[6, 1], g[7, 1]
    z0, z1, z2, z3, z4, z5, z6, z7 = g[0, 2], g[1, 2], g[2, 2], g[3, 2], g[4, 2], g[5, 2], g[6, 2], g[7, 2]
    for p in range(m):
        t, v = t2[p], t1[p]
        s0[p] = fma(s0[p], v, fma(fma(fma(fma(fma(fma(fma(x7, t, x6), t, x5), t, x4), t, x3), t, x2), t, x1), t, x0))
        s1[p] = fma(s1[p], v, fma(fma(fma(fma(fma(fma(fma(y7, t, y6), t, y5), t, y4), t, y3), t, y2), t, y1), t, y0))
        s2[p] = fma(s2[p], v, fma(fma(fma(fma(fma(fma(fma(z7, t, z6), t, z5), t, z4), t, z3), t, z2), t, z1), t, z0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner_square3(q, a, m, t0, t1, t2, acc0, acc1, acc2):  # pragma: no cover - compiled
    """``acc_e = acc_e t0 + sum_jk q[a, j, k, e] t1^j t2^k`` for cubic last two axes, in one pass.

    `_horner_rows` and the update of ``acc`` at once, with all 16 coefficients
    per coordinate in registers: the same operations in the same order (so
    the same bits), without storing and reloading the row sums.
    """
    x00, x01, x02, x03 = q[a, 0, 0, 0], q[a, 0, 1, 0], q[a, 0, 2, 0], q[a, 0, 3, 0]
    x10, x11, x12, x13 = q[a, 1, 0, 0], q[a, 1, 1, 0], q[a, 1, 2, 0], q[a, 1, 3, 0]
    x20, x21, x22, x23 = q[a, 2, 0, 0], q[a, 2, 1, 0], q[a, 2, 2, 0], q[a, 2, 3, 0]
    x30, x31, x32, x33 = q[a, 3, 0, 0], q[a, 3, 1, 0], q[a, 3, 2, 0], q[a, 3, 3, 0]
    y00, y01, y02, y03 = q[a, 0, 0, 1], q[a, 0, 1, 1], q[a, 0, 2, 1], q[a, 0, 3, 1]
    y10, y11, y12, y13 = q[a, 1, 0, 1], q[a, 1, 1, 1], q[a, 1, 2, 1], q[a, 1, 3, 1]
    y20, y21, y22, y23 = q[a, 2, 0, 1], q[a, 2, 1, 1], q[a, 2, 2, 1], q[a, 2, 3, 1]
    y30, y31, y32, y33 = q[a, 3, 0, 1], q[a, 3, 1, 1], q[a, 3, 2, 1], q[a, 3, 3, 1]
    z00, z01, z02, z03 = q[a, 0, 0, 2], q[a, 0, 1, 2], q[a, 0, 2, 2], q[a, 0, 3, 2]
    z10, z11, z12, z13 = q[a, 1, 0, 2], q[a, 1, 1, 2], q[a, 1, 2, 2], q[a, 1, 3, 2]
    z20, z21, z22, z23 = q[a, 2, 0, 2], q[a, 2, 1, 2], q[a, 2, 2, 2], q[a, 2, 3, 2]
    z30, z31, z32, z33 = q[a, 3, 0, 2], q[a, 3, 1, 2], q[a, 3, 2, 2], q[a, 3, 3, 2]
    for p in range(m):
        t, v, u = t2[p], t1[p], t0[p]
        h3 = fma(fma(fma(x33, t, x32), t, x31), t, x30)
        h2 = fma(fma(fma(x23, t, x22), t, x21), t, x20)
        h1 = fma(fma(fma(x13, t, x12), t, x11), t, x10)
        h0 = fma(fma(fma(x03, t, x02), t, x01), t, x00)
        acc0[p] = fma(acc0[p], u, fma(fma(fma(h3, v, h2), v, h1), v, h0))
        h3 = fma(fma(fma(y33, t, y32), t, y31), t, y30)
        h2 = fma(fma(fma(y23, t, y22), t, y21), t, y20)
        h1 = fma(fma(fma(y13, t, y12), t, y11), t, y10)
        h0 = fma(fma(fma(y03, t, y02), t, y01), t, y00)
        acc1[p] = fma(acc1[p], u, fma(fma(fma(h3, v, h2), v, h1), v, h0))
        h3 = fma(fma(fma(z33, t, z32), t, z31), t, z30)
        h2 = fma(fma(fma(z23, t, z22), t, z21), t, z20)
        h1 = fma(fma(fma(z13, t, z12), t, z11), t, z10)
        h0 = fma(fma(fma(z03, t, z02), t, z01), t, z00)
        acc2[p] = fma(acc2[p], u, fma(fma(fma(h3, v, h2), v, h1), v, h0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner_square4(g, e, m, t0, t1, t2, acc):  # pragma: no cover - compiled
    """``acc = acc t0 + sum_jk g[j, k, e] t1^j t2^k`` for quartic last two axes, coordinate ``e``, in one pass.

    `_horner_rows` and the update of ``acc`` at once for the 5^3 Bernstein
    lattice, with the coordinate's 25 coefficients in registers (one
    coordinate per pass: the three would not fit): the same operations in
    the same order (so the same bits), in one pass instead of one per row,
    so that ``acc`` is loaded and stored once.
    """
    x00, x01, x02, x03, x04 = g[0, 0, e], g[0, 1, e], g[0, 2, e], g[0, 3, e], g[0, 4, e]
    x10, x11, x12, x13, x14 = g[1, 0, e], g[1, 1, e], g[1, 2, e], g[1, 3, e], g[1, 4, e]
    x20, x21, x22, x23, x24 = g[2, 0, e], g[2, 1, e], g[2, 2, e], g[2, 3, e], g[2, 4, e]
    x30, x31, x32, x33, x34 = g[3, 0, e], g[3, 1, e], g[3, 2, e], g[3, 3, e], g[3, 4, e]
    x40, x41, x42, x43, x44 = g[4, 0, e], g[4, 1, e], g[4, 2, e], g[4, 3, e], g[4, 4, e]
    for p in range(m):
        t, v = t2[p], t1[p]
        h4 = fma(fma(fma(fma(x44, t, x43), t, x42), t, x41), t, x40)
        h3 = fma(fma(fma(fma(x34, t, x33), t, x32), t, x31), t, x30)
        h2 = fma(fma(fma(fma(x24, t, x23), t, x22), t, x21), t, x20)
        h1 = fma(fma(fma(fma(x14, t, x13), t, x12), t, x11), t, x10)
        h0 = fma(fma(fma(fma(x04, t, x03), t, x02), t, x01), t, x00)
        acc[p] = fma(acc[p], t0[p], fma(fma(fma(fma(h4, v, h3), v, h2), v, h1), v, h0))


@nb.njit(cache=True, boundscheck=False, inline="always")
def _horner_rows(q, a, w1, m, t1, t2, s0, s1, s2):  # pragma: no cover - compiled
    """``s_e = sum_j t1^j sum_k q[a, j, k, e] t2^k`` by Horner's rule over ``j`` (rows written out per degree)."""
    n2 = q.shape[2] - 1
    for p in range(m):
        s0[p] = 0.0
        s1[p] = 0.0
        s2[p] = 0.0
    for b in range(w1 - 1, -1, -1):
        g = q[a, b]
        if n2 == 1:
            _horner1(g, m, t1, t2, s0, s1, s2)
        elif n2 == 2:
            _horner2(g, m, t1, t2, s0, s1, s2)
        elif n2 == 3:
            _horner3(g, m, t1, t2, s0, s1, s2)
        elif n2 == 4:
            _horner4(g, m, t1, t2, s0, s1, s2)
        elif n2 == 5:
            _horner5(g, m, t1, t2, s0, s1, s2)
        elif n2 == 6:
            _horner6(g, m, t1, t2, s0, s1, s2)
        else:
            _horner7(g, m, t1, t2, s0, s1, s2)


@nb.njit(parallel=True, cache=True, boundscheck=False)
def add_polynomial_3d(params, first, last, groups, cell, poly, lead, center, rows, fade, base, out, absolute, window,
                      slot, misplaced):  # pragma: no cover - compiled
    """``out[rows[p]] = base[rows[p]] + fade[p] * P_c(s)``: the re-pose from each cell's polynomial.

    Block ``b`` (rows ``first[b]:last[b]``) lies in cell ``cell[b]``, whose
    displacement is ``P_c(s) = sum_ijk poly[c, i, j, k] s0^i s1^j s2^k``
    (`cell_polynomials`, in the binding's dtype) in the centred local
    coordinates ``s_a = params[a] lead[a] - center[c, a]`` (in [-1/2, 1/2]).
    Nested Horner's rule: no basis values, and per row of the last axis one
    load of each coordinate and of the row sums.  The last axis's degree is
    1 to 7 (`HORNER_WIDTH`).  A parallel task takes the blocks
    ``groups[g]:groups[g + 1]``, one window of the binding's rows, so that
    no two threads write rows of one window (their cache lines) at once, and
    allocates its buffers once.  With ``window > 0`` (the binding's rows per
    window; lattices of several cells, whose blocks' rows interleave) a task
    keeps its window's results in binding order and then writes ``out`` row
    by row in increasing order, looking each row up: scattered stores each
    wait for their cache line, and cost about as much as the contraction.
    The place of row ``r`` is ``slot[r]`` when ``slot`` is given (every
    segment: -1 for rows not bound, see `Parallelepiped._polynomial_plan`),
    else the task inverts its blocks' rows.  Either way a row gets the same
    bits.  A group with rows outside the window of its first row (which the
    caller rules out) is flagged in ``misplaced`` and those rows are not
    written.  Blocks are padded with zero coordinates to whole multiples of
    `LANE_BYTES` of rows.  ``base`` may be ``out`` itself (then this adds).

    With ``absolute`` the polynomials give positions, not displacements
    (the caller has added each cell's rest position, an affine function of
    ``s``): then ``out[rows[p]] = P_c(s)``, ``base`` is not read and
    ``fade`` must be empty.  That saves reading the points, a quarter of
    the bytes a re-pose moves.

    Loops over a block read and write through views that start at the
    block (``params[a, lo:lo + m]``, not ``params[a, lo + p]``): an index
    that might be negative is wrapped around, which turns the vector loads
    into gathers, one element at a time.
    """
    dtype = poly.dtype
    w0, w1, w2 = poly.shape[1], poly.shape[2], poly.shape[3]
    lanes = LANE_BYTES // params.itemsize
    size = -(-_largest_block(first, last) // lanes) * lanes
    gather = window > 0
    span = window if gather else 0
    for group in prange(groups.size - 1):
        widest_vectors()
        g_first, g_last = groups[group], groups[group + 1]
        q_lo = first[g_first] if g_last > g_first else 0
        q_hi = last[g_last - 1] if g_last > g_first else 0
        held = np.empty((q_hi - q_lo if gather else 0, 3), dtype)     # the window's results, in binding order
        where = np.full(span if slot.size == 0 else 0, -1, np.int64)  # row - r_lo -> place in `held`
        r_lo = (rows[q_lo] // window) * window if gather and g_last > g_first else 0
        t0 = np.empty(size, dtype)
        t1 = np.empty(size, dtype)
        t2 = np.empty(size, dtype)
        s0 = np.empty(size, dtype)
        s1 = np.empty(size, dtype)
        s2 = np.empty(size, dtype)
        acc0 = np.empty(size, dtype)
        acc1 = np.empty(size, dtype)
        acc2 = np.empty(size, dtype)
        r_hi = min(r_lo + span, out.shape[0])
        for blk in range(g_first, g_last):
            lo = first[blk]
            m = last[blk] - lo
            padded = -(-m // lanes) * lanes       # whole vector iterations: no scalar remainder
            c = cell[blk]
            q = poly[c]
            l0, l1, l2 = lead[0], lead[1], lead[2]
            h0, h1, h2 = center[c, 0], center[c, 1], center[c, 2]
            x0, x1, x2 = params[0, lo:lo + m], params[1, lo:lo + m], params[2, lo:lo + m]
            for p in range(m):
                t0[p] = fma(x0[p], l0, -h0)
                t1[p] = fma(x1[p], l1, -h1)
                t2[p] = fma(x2[p], l2, -h2)
                acc0[p] = 0.0
                acc1[p] = 0.0
                acc2[p] = 0.0
            for p in range(m, padded):
                t0[p] = 0.0
                t1[p] = 0.0
                t2[p] = 0.0
                acc0[p] = 0.0
                acc1[p] = 0.0
                acc2[p] = 0.0
            for a in range(w0 - 1, -1, -1):
                if w1 == 4 and w2 == 4:
                    _horner_square3(q, a, padded, t0, t1, t2, acc0, acc1, acc2)
                    continue
                if w1 == 5 and w2 == 5:
                    _horner_square4(q[a], 0, padded, t0, t1, t2, acc0)
                    _horner_square4(q[a], 1, padded, t0, t1, t2, acc1)
                    _horner_square4(q[a], 2, padded, t0, t1, t2, acc2)
                    continue
                _horner_rows(q, a, w1, padded, t1, t2, s0, s1, s2)
                for p in range(padded):
                    u = t0[p]
                    acc0[p] = fma(acc0[p], u, s0[p])
                    acc1[p] = fma(acc1[p], u, s1[p])
                    acc2[p] = fma(acc2[p], u, s2[p])
            if not gather:
                if absolute:
                    _put_rows(lo, m, rows, out, acc0, acc1, acc2)
                else:
                    _write_rows(lo, m, rows, fade, base, out, acc0, acc1, acc2)
                continue
            if fade.size > 0:
                f = fade[lo:lo + m]
                for p in range(m):
                    acc0[p] *= f[p]
                    acc1[p] *= f[p]
                    acc2[p] *= f[p]
            kept = held[lo - q_lo:lo - q_lo + m]
            for p in range(m):
                kept[p, 0] = acc0[p]
                kept[p, 1] = acc1[p]
                kept[p, 2] = acc2[p]
            if slot.size > 0:
                continue
            r = rows[lo:lo + m]
            for p in range(m):
                k = r[p] - r_lo
                if 0 <= k < span:
                    where[k] = lo - q_lo + p
                else:
                    misplaced[group] = True
        if not gather:
            continue
        o = out[r_lo:r_hi]
        b = base[r_lo:r_hi]
        if slot.size > 0:
            places = slot[r_lo:r_hi]
            kept_rows = q_hi - q_lo
            for k in range(r_hi - r_lo if absolute else 0):         # no point read
                j = places[k] - q_lo
                if 0 <= j < kept_rows:
                    o[k, 0] = held[j, 0]
                    o[k, 1] = held[j, 1]
                    o[k, 2] = held[j, 2]
                elif places[k] >= 0:
                    misplaced[group] = True
            for k in range(0 if absolute else r_hi - r_lo):
                j = places[k] - q_lo
                if 0 <= j < kept_rows:
                    o[k, 0] = b[k, 0] + held[j, 0]
                    o[k, 1] = b[k, 1] + held[j, 1]
                    o[k, 2] = b[k, 2] + held[j, 2]
                elif places[k] >= 0:
                    misplaced[group] = True
            continue
        for k in range(r_hi - r_lo):
            j = where[k]
            if j >= 0 and absolute:
                o[k, 0] = held[j, 0]
                o[k, 1] = held[j, 1]
                o[k, 2] = held[j, 2]
            elif j >= 0:
                o[k, 0] = b[k, 0] + held[j, 0]
                o[k, 1] = b[k, 1] + held[j, 1]
                o[k, 2] = b[k, 2] + held[j, 2]


@nb.njit(parallel=True, cache=True, boundscheck=False)
def add_values_3d(v0, v1, v2, first, last, start, grid, rows, fade, base, out):  # pragma: no cover - compiled
    """`add_contraction_3d` with given per-axis values ``v_a`` ``(w_a, m)`` (the Jacobian's derivatives)."""
    dtype = grid.dtype
    size = _largest_block(first, last)
    n_groups = -(-first.size // GROUP_BLOCKS)
    for group in prange(n_groups):
        widest_vectors()
        # Contiguous copies of a block's values: the contraction's loops vectorise on them.
        b0 = np.empty((v0.shape[0], size), dtype)
        b1 = np.empty((v1.shape[0], size), dtype)
        b2 = np.empty((v2.shape[0], size), dtype)
        wab = np.empty(size, dtype)
        acc0 = np.empty(size, dtype)
        acc1 = np.empty(size, dtype)
        acc2 = np.empty(size, dtype)
        for blk in range(group * GROUP_BLOCKS, min(first.size, (group + 1) * GROUP_BLOCKS)):
            lo = first[blk]
            m = last[blk] - lo
            b0[:, :m] = v0[:, lo:lo + m]
            b1[:, :m] = v1[:, lo:lo + m]
            b2[:, :m] = v2[:, lo:lo + m]
            _contract_block(b0, b1, b2, m, start[blk, 0], start[blk, 1], start[blk, 2], grid, wab, acc0, acc1, acc2)
            _write_rows(lo, m, rows, fade, base, out, acc0, acc1, acc2)


@nb.njit(parallel=True, cache=True, boundscheck=False)
def add_contraction_2d(params, first, last, start, grid, rows, fade, base, out, n_knots, degree, binomial,
                       coefficients, lead, shift, given0, given1):  # pragma: no cover - compiled
    """The 2-D version of `add_contraction_3d` (``grid`` is ``(n0, n1, e)``).

    With non-empty ``given0``, ``given1`` (``(w_a, m)``) those values are
    used instead of the basis values of ``params`` (the Jacobian's
    derivatives).
    """
    e_dim = grid.shape[2]
    dtype = grid.dtype
    w0 = degree[0] + 1
    w1 = degree[1] + 1
    for blk in prange(first.size):
        lo = first[blk]
        m = last[blk] - lo
        i0, j0 = start[blk, 0], start[blk, 1]
        v0 = np.empty((w0, m), dtype)
        v1 = np.empty((w1, m), dtype)
        if given0.shape[1] > 0:
            v0[:, :] = given0[:, lo:lo + m]
            v1[:, :] = given1[:, lo:lo + m]
        else:
            u = np.empty(m, dtype)
            saved = np.empty(m, dtype)
            _block_values(params, lo, m, 0, i0, n_knots, degree, binomial, coefficients, lead, shift, u, saved, v0)
            _block_values(params, lo, m, 1, j0, n_knots, degree, binomial, coefficients, lead, shift, u, saved, v1)
        acc = np.zeros((e_dim, m), dtype)
        for a in range(w0):
            for b in range(w1):
                for e in range(e_dim):
                    d = grid[i0 + a, j0 + b, e]
                    if d == 0.0:
                        continue
                    for p in range(m):
                        acc[e, p] += v0[a, p] * v1[b, p] * d
        r = rows[lo:lo + m]
        for p in range(m):
            f = fade[lo + p] if fade.size else 1.0
            for e in range(e_dim):
                out[r[p], e] = base[r[p], e] + f * acc[e, p]
