"""Scattered-data interpolation: the row passes of the RBF weights and displacements.

`lattices.deformers.scattered` builds the systems; these kernels apply them
row by row, each output summed in a fixed order.  Each call runs on one
thread without the GIL (``nogil``): callers run chunks of `ROWS` rows on
Python threads (`lattices.threads.thread_map`), each writing its own rows.
That costs nothing at compile time, where a ``parallel=True`` build compiles
several times slower.
"""

from __future__ import annotations

from . import kernel

__all__ = ["ROWS", "contract_rows", "dense_rows", "gather_sum"]

#: Rows per call when a caller splits `dense_rows` or `gather_sum` over Python
#: threads (`lattices.threads.thread_map`): enough work per call to dwarf the
#: Python overhead of a call, a multiple of four (`dense_rows` sums rows four at a
#: time), and a constant, so that the results do not depend on the thread count.
ROWS = 1 << 13


@kernel(outputs=("out",), fixed={"group": "int32", "stencils": "int32"}, nogil=True, boundscheck=False)
def gather_sum(group, stencils, weights, delta, out):  # pragma: no cover - compiled
    """``out[i] = sum_j weights[i, j] delta[stencils[group[i], j]]``."""
    n, k = weights.shape
    dim = delta.shape[1]
    for i in range(n):
        g = group[i]
        for c in range(dim):
            total = 0.0
            for j in range(k):
                total += weights[i, j] * delta[stencils[g, j], c]
            out[i, c] = total


@kernel(outputs=("out",), fixed={"group": "int32"}, nogil=True, boundscheck=False)
def contract_rows(basis, group, operators, out):  # pragma: no cover - compiled
    """``out[i, j] = sum_a basis[i, a] operators[group[i], a, j]`` (no gathered copy of the operators)."""
    n, width = basis.shape
    k = out.shape[1]
    for i in range(n):
        g = group[i]
        for j in range(k):
            out[i, j] = 0.0
        for a in range(width):
            value = basis[i, a]
            for j in range(k):
                out[i, j] += value * operators[g, a, j]


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def dense_rows(matrix, coefficients, out):  # pragma: no cover - compiled
    """``out = matrix @ coefficients`` for a tall ``matrix`` and a thin ``coefficients``, row by row.

    Each output is summed over ``j`` in order from 0 (the same bits
    whatever the chunks).  With three columns, four rows are
    summed together: twelve independent sums instead of three, each of
    which would wait for its previous addition.
    """
    n, m = matrix.shape
    dim = coefficients.shape[1]
    quads = n // 4 if dim == 3 else 0
    for q in range(quads):
        rows = matrix[4 * q:4 * q + 4]             # a view: its indices are not wrapped around
        a0 = a1 = a2 = b0 = b1 = b2 = c0 = c1 = c2 = d0 = d1 = d2 = 0.0
        for j in range(m):
            k0, k1, k2 = coefficients[j, 0], coefficients[j, 1], coefficients[j, 2]
            v = rows[0, j]
            a0 += v * k0
            a1 += v * k1
            a2 += v * k2
            v = rows[1, j]
            b0 += v * k0
            b1 += v * k1
            b2 += v * k2
            v = rows[2, j]
            c0 += v * k0
            c1 += v * k1
            c2 += v * k2
            v = rows[3, j]
            d0 += v * k0
            d1 += v * k1
            d2 += v * k2
        block = out[4 * q:4 * q + 4]
        block[0, 0], block[0, 1], block[0, 2] = a0, a1, a2
        block[1, 0], block[1, 1], block[1, 2] = b0, b1, b2
        block[2, 0], block[2, 1], block[2, 2] = c0, c1, c2
        block[3, 0], block[3, 1], block[3, 2] = d0, d1, d2
    for i in range(4 * quads, n):
        for c in range(dim):
            total = 0.0
            for j in range(m):
                total += matrix[i, j] * coefficients[j, c]
            out[i, c] = total
