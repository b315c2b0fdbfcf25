"""The re-pose of tensor lattices: each cell's polynomial by nested Horner, or the contraction of basis values.

Re-pose of a 3-D lattice of degree 1 to 7 per axis, when the edit moves
most rows of a cell's controls (`polynomial_kernel`), first writes each
cell's displacement as one polynomial in the cell's centred local
coordinates (`cell_polynomials`, a few thousand flops per cell and re-pose)
and then evaluates it at every point by nested Horner's rule: no basis
values and no weight products, and per row of the last axis only the
point's coordinate and row sums are loaded (cubic last two axes, the common
B-spline, take both in one pass with the accumulators; quartic ones, the
5^3 Bernstein lattice, one coordinate at a time).  Its loops use 512-bit
vectors on AVX-512 (`widest_vectors`): they are bound by fused
multiply-adds, and a wider vector does more of them per instruction.  For
lattices of several cells a parallel task keeps one window's results in
binding order and writes the output rows in increasing order, because
scattered writes wait for their cache lines; each row's place in the
binding (its ``slot``) is computed once per binding.  A re-pose of the bound
points without a fade writes positions (each cell's polynomial plus its
rest position, an affine function of the local coordinates) and does not
read the points, a quarter of its memory traffic.

Sparse edits (and 2-D lattices, wider axes and Jacobians) contract the
per-axis basis values with each segment's displacement block, ``sum_abc
v0[a] v1[b] v2[c] D[i0+a, j0+b, k0+c]`` (`contraction_kernel`): points are
processed in blocks of `REPOSE_BLOCK` rows that share one control block, a
few blocks per parallel task (which allocates its buffers once); a block's
basis values are computed into local buffers
(`lattices._kernels.tensor_basis.block_values`), each row of the sum over
the last axis is written out for its number of taps with its displacements
in registers, and the loops over points are innermost (so they vectorise);
each block writes only its own rows.  Segments hold one window of the
points, so a re-pose writes in cache.

One variant per degree
----------------------
The written-out Horner rows (`_horner1` to `_horner7`, `_horner_square3`,
`_horner_square4`) and contraction rows (`_row3` to `_row5`) hold their
coefficients in registers, so each degree is its own body.  The entry points
that call them are made per degree by a factory (`polynomial_kernel`,
`contraction_kernel`): the degree is a constant of a closure, its branches
are pruned before typing, and the caller picks the variant in Python from
the lattice's degrees, so a process compiles only the degrees it runs, one
specialisation per dtype each.  Numba caches a closure keyed by the values of
its cells (here integers), so every variant loads from the cache in later
processes.  The row bodies stay inlined into their kernel (numba's
``inline="always"``): as separate functions they ran markedly slower.

The contraction calls `lattices._kernels.tensor_basis.block_values`, whose
compiled copy numba keeps inside this module's cache: delete the cache
after editing that module.

Loops over a block index views that start at the block (``x = params[a,
lo:lo + m]`` and then ``x[p]``), never ``params[a, lo + p]``: numba wraps a
negative index around, and since ``lo`` could be negative for all LLVM
knows, that select makes each vector load a gather, one element at a time.
"""

from __future__ import annotations

import functools

import numba as nb
import numpy as np
from numba import prange
from numba.extending import overload
from numba.np.unsafe.ndarray import to_fixed_tuple

from . import FLOAT64, FLOATS, Kernel, kernel
from .intrinsics import fma, widest_vectors
from .tensor_basis import block_values

__all__ = ["EDGE_ROWS", "GROUP_BLOCKS", "HORNER_WIDTH", "LANE_BYTES", "REPOSE_BLOCK", "add_contraction_2d",
           "blocks_of_cells", "cell_polynomials", "contraction_kernel", "on_edge", "polynomial_kernel"]

#: Rows per re-pose block: the block's basis values and accumulators stay in L1 cache.
REPOSE_BLOCK = 256
#: Re-pose blocks per parallel task: a task allocates its buffers once.
GROUP_BLOCKS = 4
#: The polynomial re-pose pads a block to a multiple of this many bytes of one coordinate (8 float64
#: rows, 16 float32 ones), so that its loops run whole (unrolled) vector iterations and no scalar
#: remainder (which cost as much as the block's vector part).  One 512-bit vector of either precision:
#: whole vector iterations with the least padding.
LANE_BYTES = 64
#: Rows per pass of `on_edge` (its flags stay in cache while each axis is read).
EDGE_ROWS = 1 << 16
#: Widest axis of a cell the polynomial re-pose takes (degree 7).
HORNER_WIDTH = 8
#: Row lengths of the contraction written out (quadratic to quartic B-splines and Bernstein axes);
#: longer rows would spill registers and take the general path, four taps at a time.
ROW_TAPS = (3, 4, 5)

_block_values = block_values.compiled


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


# -- writing a block's rows -----------------------------------------------------------------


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
    they are written through views, which vectorise.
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


# -- re-pose by each cell's polynomial ------------------------------------------------------


@kernel(floats=FLOATS, outputs=("out",), boundscheck=False)
def on_edge(params, low, high, out):  # pragma: no cover - compiled
    """``out[p]``: whether a parameter of row ``p`` equals its axis's ``low`` or ``high`` (one pass, no temporaries)."""
    dim, n = params.shape
    for chunk in range(-(-n // EDGE_ROWS)):
        lo = chunk * EDGE_ROWS
        m = min(n, lo + EDGE_ROWS) - lo
        o = out[lo:lo + m]
        for p in range(m):
            o[p] = False
        for a in range(dim):
            x = params[a, lo:lo + m]
            l, h = low[a], high[a]
            for p in range(m):
                o[p] |= (x[p] == l) | (x[p] == h)


@kernel(floats=FLOAT64, outputs=("out",), boundscheck=False)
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
    for i in range(n0):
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
    for i in range(n0):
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
    for c in range(starts.shape[0]):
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

    the row-by-row pass and the update of ``acc`` at once, with all 16 coefficients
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

    the row-by-row pass and the update of ``acc`` at once for the 5^3 Bernstein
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


@functools.cache
def polynomial_kernel(w1: int, w2: int) -> Kernel:
    """`add_polynomial_3d` for cells of ``w1`` by ``w2`` coefficients on the last two axes (``w2`` 2 to 8).

    Square cubic and quartic last axes take the fused passes
    (`_horner_square3`, `_horner_square4`), the others the row-by-row pass
    of ``w2`` taps (`_horner1` to `_horner7`); ``w1`` matters only for that
    choice.  One
    entry point per variant, built on first use.
    """
    if not 2 <= w2 <= HORNER_WIDTH:
        raise ValueError(f"the polynomial re-pose takes 2 to {HORNER_WIDTH} coefficients on the last axis, got {w2}")
    fused = 3 if w1 == w2 == 4 else 1 if w1 == w2 == 5 else 0
    taps = w2

    def add_polynomial_3d(params, first, last, groups, cell, poly, lead, center, rows, fade, base, out, absolute,
                          window, slot, misplaced):  # pragma: no cover - compiled
        """``out[rows[p]] = base[rows[p]] + fade[p] * P_c(s)``: the re-pose from each cell's polynomial.

        Block ``b`` (rows ``first[b]:last[b]``) lies in cell ``cell[b]``,
        whose displacement is ``P_c(s) = sum_ijk poly[c, i, j, k]
        s0^i s1^j s2^k`` (`cell_polynomials`, in the binding's dtype) in the centred local coordinates
        ``s_a = params[a] lead[a] - center[c, a]`` (in [-1/2, 1/2]).  Nested
        Horner's rule: no basis values, and per row of the last axis one
        load of each coordinate and of the row sums.  A parallel task takes
        the blocks ``groups[g]:groups[g + 1]``, one window of the binding's
        rows, so that no two threads write rows of one window (their cache
        lines) at once, and allocates its buffers once.  With ``window > 0``
        (the binding's rows per window; lattices of several cells, whose
        blocks' rows interleave) a task keeps its window's results in
        binding order and then writes ``out`` row by row in increasing
        order, looking each row up: scattered stores each wait for their
        cache line, and cost about as much as the contraction.  The place of
        row ``r`` is ``slot[r]`` when ``slot`` (int32) is given (every
        segment: -1 for rows not bound), else the task inverts its blocks'
        rows.  Either
        way a row gets the same bits.  A group with rows outside the window
        of its first row (which the caller rules out) is flagged in
        ``misplaced`` and those rows are not written.  Blocks are padded
        with zero coordinates to whole multiples of `LANE_BYTES` of rows.
        ``base`` may be ``out`` itself (then this adds).

        With ``absolute`` the polynomials give positions, not displacements
        (the caller has added each cell's rest position, an affine function
        of ``s``): then ``out[rows[p]] = P_c(s)``, ``base`` is not read and
        ``fade`` must be empty.  That saves reading the points, a quarter of
        the bytes a re-pose moves.
        """
        dtype = poly.dtype
        w0, w1 = poly.shape[1], poly.shape[2]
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
                    if fused == 3:
                        _horner_square3(q, a, padded, t0, t1, t2, acc0, acc1, acc2)
                    elif fused == 1:
                        _horner_square4(q[a], 0, padded, t0, t1, t2, acc0)
                        _horner_square4(q[a], 1, padded, t0, t1, t2, acc1)
                        _horner_square4(q[a], 2, padded, t0, t1, t2, acc2)
                    else:
                        for p in range(padded):
                            s0[p] = 0.0
                            s1[p] = 0.0
                            s2[p] = 0.0
                        for b in range(w1 - 1, -1, -1):
                            g = q[a, b]
                            if taps == 2:                 # a constant of the closure: one branch compiles
                                _horner1(g, padded, t1, t2, s0, s1, s2)
                            elif taps == 3:
                                _horner2(g, padded, t1, t2, s0, s1, s2)
                            elif taps == 4:
                                _horner3(g, padded, t1, t2, s0, s1, s2)
                            elif taps == 5:
                                _horner4(g, padded, t1, t2, s0, s1, s2)
                            elif taps == 6:
                                _horner5(g, padded, t1, t2, s0, s1, s2)
                            elif taps == 7:
                                _horner6(g, padded, t1, t2, s0, s1, s2)
                            else:
                                _horner7(g, padded, t1, t2, s0, s1, s2)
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

    return Kernel(add_polynomial_3d, floats=FLOATS, outputs=("out", "misplaced"), fixed={"slot": "int32"},
                  parallel=True, boundscheck=False)


# -- re-pose by the basis values ------------------------------------------------------------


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


def _contract_row(v0, v1, v2, a, b, m, g, k0, wab, acc0, acc1, acc2, taps):  # pragma: no cover - compiled only
    """Row ``(a, b)`` of a block's contraction: ``acc_e += v0[a] v1[b] sum_c v2[c] g[k0 + c, e]`` (see `_contract_row_of`)."""
    raise NotImplementedError("compiled code only")


@overload(_contract_row, jit_options={"boundscheck": False}, inline="always")
def _contract_row_of(v0, v1, v2, a, b, m, g, k0, wab, acc0, acc1, acc2, taps):
    """`_contract_row` by `_row3` to `_row5` for ``taps`` (a tuple of 3 to 5 zeros), or the general row for ``()``.

    Written out, the row's displacements are scalars and a point's whole
    row sum stays in registers, so each point costs one load and one store
    of its sums per row.  The general row runs four taps at a time (then one
    at a time for the rest).  Rows (and taps) of zero displacement are
    skipped.  Explicit fused multiply-adds (no compiler reassociation) make
    a point's result independent of its place in the block.
    """
    n = taps.count

    def row3(v0, v1, v2, a, b, m, g, k0, wab, acc0, acc1, acc2, taps):  # pragma: no cover - compiled
        _row3(v0, v1, v2, a, b, m, g, k0, acc0, acc1, acc2)

    def row4(v0, v1, v2, a, b, m, g, k0, wab, acc0, acc1, acc2, taps):  # pragma: no cover - compiled
        _row4(v0, v1, v2, a, b, m, g, k0, acc0, acc1, acc2)

    def row5(v0, v1, v2, a, b, m, g, k0, wab, acc0, acc1, acc2, taps):  # pragma: no cover - compiled
        _row5(v0, v1, v2, a, b, m, g, k0, acc0, acc1, acc2)

    def general(v0, v1, v2, a, b, m, g, k0, wab, acc0, acc1, acc2, taps):  # pragma: no cover - compiled
        w2 = v2.shape[0]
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

    return {3: row3, 4: row4, 5: row5}.get(n, general)


@nb.njit(cache=True, boundscheck=False, inline="always")
def _contract_block(v0, v1, v2, m, i0, j0, k0, grid, wab, acc0, acc1, acc2, taps):  # pragma: no cover - compiled
    """``acc_e[p] = sum_abc v0[a,p] v1[b,p] v2[c,p] grid[i0+a, j0+b, k0+c, e]`` for one block, row by row."""
    for p in range(m):
        acc0[p] = 0.0
        acc1[p] = 0.0
        acc2[p] = 0.0
    for a in range(v0.shape[0]):
        for b in range(v1.shape[0]):
            _contract_row(v0, v1, v2, a, b, m, grid[i0 + a, j0 + b], k0, wab, acc0, acc1, acc2, taps)


def contraction_kernel(w2: int) -> Kernel:
    """`add_contraction_3d` for cells of ``w2`` controls on the last axis (rows of `ROW_TAPS` written out).

    One entry point per row length written out and one for all the others
    (the general row), built on first use.
    """
    return _contraction_kernel(w2 if w2 in ROW_TAPS else 0)


@functools.cache
def _contraction_kernel(taps: int) -> Kernel:
    """`contraction_kernel` with rows of ``taps`` taps written out (0: the general row)."""

    def add_contraction_3d(params, first, last, start, grid, rows, fade, base, out, n_knots, degree, binomial,
                           coefficients, lead, shift, given0, given1, given2):  # pragma: no cover - compiled
        """``out[rows[p]] = base[rows[p]] + fade[p] * sum_abc v0[a,p] v1[b,p] v2[c,p] grid[i0+a, j0+b, k0+c]``.

        The basis values ``v_a`` are computed from the stored ``params``
        block by block, or, when ``given0`` is not empty, copied from the
        given ``(w_a, m)`` values (the Jacobian's derivatives).  ``grid`` is
        ``(n0, n1, n2, 3)``, in the binding's dtype (float32 bindings
        accumulate in float32); ``fade`` is empty when there is no fade.
        ``base`` may be ``out`` itself (then this adds).  Zero displacements
        are skipped.  Blocks are taken in groups of `GROUP_BLOCKS`, and a
        group allocates its buffers once.
        """
        dtype = grid.dtype
        w0, w1, w2 = degree[0] + 1, degree[1] + 1, degree[2] + 1
        size = _largest_block(first, last)
        n_groups = -(-first.size // GROUP_BLOCKS)
        marker = to_fixed_tuple(np.zeros(taps, np.int64), taps)
        computed = given0.shape[1] == 0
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
                if computed:
                    _block_values(params[0], lo, m, n_knots[0], degree[0], binomial[0], coefficients[0, i0], lead[0],
                                  shift[0, i0], wab, saved, v0)
                    _block_values(params[1], lo, m, n_knots[1], degree[1], binomial[1], coefficients[1, j0], lead[1],
                                  shift[1, j0], wab, saved, v1)
                    _block_values(params[2], lo, m, n_knots[2], degree[2], binomial[2], coefficients[2, k0], lead[2],
                                  shift[2, k0], wab, saved, v2)
                else:
                    # Contiguous copies of a block's values: the contraction's loops vectorise on them.
                    v0[:, :m] = given0[:, lo:lo + m]
                    v1[:, :m] = given1[:, lo:lo + m]
                    v2[:, :m] = given2[:, lo:lo + m]
                _contract_block(v0, v1, v2, m, i0, j0, k0, grid, wab, acc0, acc1, acc2, marker)
                _write_rows(lo, m, rows, fade, base, out, acc0, acc1, acc2)

    return Kernel(add_contraction_3d, floats=FLOATS, outputs=("out",), parallel=True, boundscheck=False)


@kernel(floats=FLOATS, outputs=("out",), parallel=True, boundscheck=False)
def add_contraction_2d(params, first, last, start, grid, rows, fade, base, out, n_knots, degree, binomial,
                       coefficients, lead, shift, given0, given1):  # pragma: no cover - compiled
    """The 2-D version of `contraction_kernel`'s (``grid`` is ``(n0, n1, e)``).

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
            _block_values(params[0], lo, m, n_knots[0], degree[0], binomial[0], coefficients[0, i0], lead[0],
                          shift[0, i0], u, saved, v0)
            _block_values(params[1], lo, m, n_knots[1], degree[1], binomial[1], coefficients[1, j0], lead[1],
                          shift[1, j0], u, saved, v1)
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
