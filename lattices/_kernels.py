"""Compiled kernels (numba) for the hot loops of tensor lattices.

The tensor contraction ``sum_abc v0[a] v1[b] v2[c] D[i0+a, j0+b, k0+c]`` is
fused here: points are processed in blocks whose rows share one control block,
the loops over points are innermost (so they vectorise), and blocks run in
parallel.  Each block writes only its own rows, so results do not depend on
thread scheduling.
"""

from __future__ import annotations

from contextlib import contextmanager

import numba as nb
import numpy as np
from numba import prange

__all__ = ["BLOCK", "SERIAL_BLOCKS", "add_contraction_2d", "add_contraction_3d", "blocks_of_cells",
           "bernstein_rows", "bspline_rows", "counting_order", "serial_below"]

#: Rows per block: small enough that a block's accumulators stay in L1 cache.
BLOCK = 256
#: Below this many blocks a kernel runs on one thread: waking the pool costs
#: more than it saves, and much more when the other cores are busy.
SERIAL_BLOCKS = 64


@contextmanager
def serial_below(blocks: int, threshold: int):
    """Run the enclosed kernel call on one thread when ``blocks < threshold``."""
    if blocks >= threshold or nb.get_num_threads() == 1:
        yield
        return
    previous = nb.get_num_threads()
    nb.set_num_threads(1)
    try:
        yield
    finally:
        nb.set_num_threads(previous)


def blocks_of_cells(cell_offset: np.ndarray, cell_start: np.ndarray, cells: np.ndarray):
    """Split the rows of the chosen ``cells`` into blocks of at most `BLOCK` rows.

    Returns ``(first, start)``: block ``b`` covers rows ``first[b]:last[b]`` with
    ``last = first + counts``, and its control block starts at ``start[b]``.
    """
    counts = cell_offset[cells + 1] - cell_offset[cells]
    per_cell = -(-counts // BLOCK)
    owner = np.repeat(cells, per_cell)
    rank = np.arange(owner.size) - np.repeat(np.cumsum(per_cell) - per_cell, per_cell)
    first = cell_offset[owner] + rank * BLOCK
    last = np.minimum(first + BLOCK, cell_offset[owner + 1])
    return first.astype(np.int64), last.astype(np.int64), np.ascontiguousarray(cell_start[owner], dtype=np.int64)


@nb.njit(parallel=True, cache=True, fastmath=True, boundscheck=False)
def add_contraction_3d(v0, v1, v2, first, last, start, grid, rows, fade, out):  # pragma: no cover - compiled
    """``out[rows[p]] += fade[p] * sum_abc v0[a,p] v1[b,p] v2[c,p] grid[i0+a, j0+b, k0+c]``.

    ``v*`` are ``(w, m)`` basis values, ``grid`` is ``(n0, n1, n2, 3)`` and
    ``fade`` is empty when there is no fade.  Zero displacements are skipped.
    """
    w0, w1, w2 = v0.shape[0], v1.shape[0], v2.shape[0]
    for blk in prange(first.size):
        lo = first[blk]
        hi = last[blk]
        m = hi - lo
        i0, j0, k0 = start[blk, 0], start[blk, 1], start[blk, 2]
        acc0 = np.zeros(m)
        acc1 = np.zeros(m)
        acc2 = np.zeros(m)
        in0 = np.empty(m)
        in1 = np.empty(m)
        in2 = np.empty(m)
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
                    if not touched:
                        in0[:] = 0.0
                        in1[:] = 0.0
                        in2[:] = 0.0
                        touched = True
                    vc = v2[c, lo:hi]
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
        for p in range(m):
            scale = fade[lo + p] if fade.size else 1.0
            r = rows[lo + p]
            out[r, 0] += scale * acc0[p]
            out[r, 1] += scale * acc1[p]
            out[r, 2] += scale * acc2[p]


@nb.njit(parallel=True, cache=True, fastmath=True, boundscheck=False)
def add_contraction_2d(v0, v1, first, last, start, grid, rows, fade, out):  # pragma: no cover - compiled
    """The 2-D version of `add_contraction_3d` (``grid`` is ``(n0, n1, e)``)."""
    w0, w1 = v0.shape[0], v1.shape[0]
    e_dim = grid.shape[2]
    for blk in prange(first.size):
        lo = first[blk]
        m = last[blk] - lo
        i0, j0 = start[blk, 0], start[blk, 1]
        acc = np.zeros((e_dim, m))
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
                out[rows[lo + p], e] += acc[e, p]


@nb.njit(parallel=True, cache=True, boundscheck=False)
def bernstein_rows(x, rows, degree, binomial, out):  # pragma: no cover - compiled
    """``out[i, p] = C(n, i) x^i (1 - x)^(n - i)`` at ``x[rows[p]]``; ``out`` is ``(n + 1, m)``."""
    for p in prange(rows.size):
        s = x[rows[p]]
        r = 1.0 - s
        power = 1.0
        for i in range(degree + 1):
            out[i, p] = binomial[i] * power
            power *= s
        power = 1.0
        for i in range(degree, -1, -1):
            out[i, p] *= power
            power *= r


@nb.njit(parallel=True, cache=True, boundscheck=False)
def bspline_rows(x, rows, knots, degree, span, out):  # pragma: no cover - compiled
    """Cox-de Boor: ``out[r, p] = N_{span[p] - degree + r}(x[rows[p]])``; ``out`` is ``(degree + 1, m)``."""
    for p in prange(rows.size):
        u = x[rows[p]]
        k = span[p]
        left = np.empty(degree + 1)
        right = np.empty(degree + 1)
        values = np.empty(degree + 1)
        values[0] = 1.0
        for q in range(1, degree + 1):
            left[q] = u - knots[k + 1 - q]
            right[q] = knots[k + q] - u
            saved = 0.0
            for r in range(q):
                temp = values[r] / (right[r + 1] + left[q - r])
                values[r] = saved + right[r + 1] * temp
                saved = left[q - r] * temp
            values[q] = saved
        for r in range(degree + 1):
            out[r, p] = values[r]


@nb.njit(cache=True)
def counting_order(keys, n_keys):  # pragma: no cover - compiled
    """Stable order of small non-negative integer ``keys`` and the offsets of each key."""
    counts = np.zeros(n_keys + 1, dtype=np.int64)
    for key in keys:
        counts[key + 1] += 1
    for k in range(n_keys):
        counts[k + 1] += counts[k]
    offsets = counts.copy()
    order = np.empty(keys.size, dtype=np.int64)
    for i in range(keys.size):
        order[counts[keys[i]]] = i
        counts[keys[i]] += 1
    return order, offsets
