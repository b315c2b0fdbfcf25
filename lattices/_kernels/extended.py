"""Extended lattices: the candidate cells of each point, and the rows of the weight matrix.

Binding an extended lattice inverts each point in the cells whose (slightly
grown) control-net box holds it, the likeliest first: `candidate_cells`
finds them through a uniform voxel grid over all boxes and orders them by
how far the cell's affine projection of the point lies outside the unit box;
the inversion itself is the shared Newton iteration,
`lattices._kernels.newton.invert_candidates`.  `weight_rows` then writes the
Bernstein products of each bound point mapped to the controls, using the
structure of the cell's map to the controls: one addition per tap without
an extraction, per-axis factors for B-spline extraction (``(b_s M_s) (x)
(b_t M_t) (x) (b_u M_u)``), a dense map otherwise.

The entry points are serial loops over a range of points that release the
GIL: callers run chunks of a constant size on Python threads
(`lattices._kernels.newton.run_chunks`); each point writes only its own
outputs, so results do not depend on the thread count.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import kernel

__all__ = ["WEIGHT_KINDS", "candidate_cells", "weight_rows"]


@nb.njit(cache=True, boundscheck=False)
def _bernstein(n, x, out):  # pragma: no cover - compiled
    """``out[i] = C(n, i) x^i (1 - x)^(n - i)`` by the de Casteljau triangle."""
    out[0] = 1.0
    for j in range(1, n + 1):
        saved = 0.0
        for i in range(j):
            temp = out[i]
            out[i] = saved + (1.0 - x) * temp
            saved = x * temp
        out[j] = saved


@kernel(outputs=("count", "order"), nogil=True, boundscheck=False)
def candidate_cells(first, last, points, boxes, margin, origins, inverses, voxel_low, voxel_size, per_axis,
                    voxel_first, voxel_cells, count, order):  # pragma: no cover - compiled
    """The cells whose box (grown by ``margin``) holds each point, the likeliest first.

    Voxel ``v`` of the grid (``per_axis^3`` voxels of ``voxel_size`` from
    ``voxel_low``, C order) lists the cells ``voxel_cells[voxel_first[v]:
    voxel_first[v + 1]]`` whose grown box meets it.  Point ``p`` gets
    ``count[p]`` candidates in ``order[p, :count[p]]`` (``order`` is ``(n,
    k)`` with ``k`` the longest voxel list), sorted by the distance of the
    cell's affine projection ``(x - origins[c]) @ inverses[c].T`` outside the
    unit box, then by cell (a stable insertion sort).

    Points ``first:last``; callers run chunks of points through `lattices._kernels.newton.run_chunks`.
    """
    key = np.empty(max(order.shape[1], 1))
    target = np.empty(3)
    for p in range(first, last):
        target[0], target[1], target[2] = points[p, 0], points[p, 1], points[p, 2]
        v = 0
        outside_grid = False
        for a in range(3):
            g = int(np.floor((target[a] - voxel_low[a]) / voxel_size[a]))
            if g < 0 or g >= per_axis:
                if g == per_axis and target[a] <= voxel_low[a] + per_axis * voxel_size[a]:
                    g = per_axis - 1
                else:
                    outside_grid = True
            v = v * per_axis + min(max(g, 0), per_axis - 1)
        found = 0
        if not outside_grid:
            for q in range(voxel_first[v], voxel_first[v + 1]):
                c = voxel_cells[q]
                held = True
                for a in range(3):
                    if target[a] < boxes[c, 0, a] - margin or target[a] > boxes[c, 1, a] + margin:
                        held = False
                if not held:
                    continue
                away = 0.0
                for a in range(3):
                    s = 0.0
                    for j in range(3):
                        s += inverses[c, a, j] * (target[j] - origins[c, j])
                    away += max(0.0, -s, s - 1.0)
                k = found                      # insertion sort by (away, cell)
                while k > 0 and key[k - 1] > away:
                    order[p, k] = order[p, k - 1]
                    key[k] = key[k - 1]
                    k -= 1
                order[p, k] = c
                key[k] = away
                found += 1
        count[p] = found


#: How `weight_rows` takes a cell's Bernstein products to its columns (the ``kind`` argument is the index).
WEIGHT_KINDS = ("dense", "slots", "tensor")


@kernel(outputs=("indices", "data"), fixed={"indptr": "int32", "indices": "int32"}, nogil=True,
        boundscheck=False)
def weight_rows(first, last, cell, params, degree, kind, maps, slots, axis0, axis1, axis2, sizes, position, columns,
                widths, indptr, indices, data):  # pragma: no cover - compiled
    """CSR rows of ``W``: row ``p`` holds the Bernstein products at ``params[p]`` mapped to cell ``cell[p]``'s columns.

    Cell ``c``'s columns are ``columns[c, :widths[c]]`` (``indptr`` is
    given); ``kind`` (an index into `WEIGHT_KINDS`) says how its products
    reach them, and only that kind's arrays are read:

    * ``"dense"``: times ``maps[c]`` ``(taps, k)`` (the extraction of the
      cell's Bezier points);
    * ``"slots"``: tap ``t`` adds to column ``slots[c, t]`` (cells that index
      the controls themselves; several taps share a column where a face is
      collapsed; the sums of ``"dense"`` with 0/1 maps, bit for bit);
    * ``"tensor"``: ``(b_s M0) (x) (b_t M1) (x) (b_u M2)`` with the per-axis
      Bernstein values ``b`` and ``M0 = axis0[c, :, :sizes[c, 0]]`` (and so
      on); entry ``q`` of the Kronecker product (C order) goes to position
      ``position[c, q]`` of the row.

    Points ``first:last``; callers run chunks of points through `lattices._kernels.newton.run_chunks`.
    """
    l, m, o = degree[0], degree[1], degree[2]
    b0 = np.empty(l + 1)
    b1 = np.empty(m + 1)
    b2 = np.empty(o + 1)
    product = np.empty((l + 1) * (m + 1) * (o + 1))
    acc = np.empty(maps.shape[2])
    v0 = np.empty(axis0.shape[2])
    v1 = np.empty(axis1.shape[2])
    v2 = np.empty(axis2.shape[2])
    for p in range(first, last):
        c = cell[p]
        if c < 0:
            continue
        _bernstein(l, params[p, 0], b0)
        _bernstein(m, params[p, 1], b1)
        _bernstein(o, params[p, 2], b2)
        start = indptr[p]
        k = widths[c]
        for q in range(k):
            indices[start + q] = columns[c, q]
        if kind == 1:
            for q in range(k):
                data[start + q] = 0.0
            t = 0
            for i in range(l + 1):
                for j in range(m + 1):
                    w = b0[i] * b1[j]
                    for d in range(o + 1):
                        data[start + slots[c, t]] += w * b2[d]
                        t += 1
        elif kind == 2:
            _apply(b0, axis0[c], sizes[c, 0], v0)
            _apply(b1, axis1[c], sizes[c, 1], v1)
            _apply(b2, axis2[c], sizes[c, 2], v2)
            q = 0
            for a in range(sizes[c, 0]):
                for b in range(sizes[c, 1]):
                    w = v0[a] * v1[b]
                    for d in range(sizes[c, 2]):
                        data[start + position[c, q]] = w * v2[d]
                        q += 1
        else:
            t = 0
            for i in range(l + 1):
                for j in range(m + 1):
                    w = b0[i] * b1[j]
                    for d in range(o + 1):
                        product[t] = w * b2[d]
                        t += 1
            for q in range(k):
                acc[q] = 0.0
            for t in range(product.size):
                w = product[t]
                if w == 0.0:
                    continue
                for q in range(k):
                    acc[q] += w * maps[c, t, q]
            for q in range(k):
                data[start + q] = acc[q]


@nb.njit(cache=True, boundscheck=False)
def _apply(values, matrix, width, out):  # pragma: no cover - compiled
    """``out[:width] = values @ matrix[:, :width]``."""
    for a in range(width):
        total = 0.0
        for i in range(values.size):
            total += values[i] * matrix[i, a]
        out[a] = total
