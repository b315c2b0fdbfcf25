"""Tetrahedral meshes: point location in a uniform grid of tets, and the tetrahedral lattice's deformation.

`bucket_tets` lists the tets whose bounding box meets each cell of a uniform
grid and `locate_in_grid` finds the tet of each point among those of its cell
(`lattices.geometry.tetmesh.locate_points`); `add_linear` and `add_bezier`
deform bound points by the displaced control nets of their tets
(`lattices.backends.tetrahedral`).  Integer grid data (cells, shapes) are
arrays, never constants, so that no ``Literal[int]`` variant compiles.
"""

from __future__ import annotations

import numpy as np

from . import kernel

__all__ = ["add_bezier", "add_linear", "bucket_tets", "locate_in_grid"]


@kernel(boundscheck=False)
def bucket_tets(low_cell, high_cell, shape):  # pragma: no cover - compiled
    """CSR lists ``(start, members)`` of the tets whose bounding box overlaps each grid cell, tets ascending.

    Tet ``t`` covers the cells ``low_cell[t] .. high_cell[t]`` (inclusive, per
    axis) of a grid of ``shape`` cells, numbered in C order.
    """
    m = low_cell.shape[0]
    n_cells = shape[0] * shape[1] * shape[2]
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for t in range(m):
        for i in range(low_cell[t, 0], high_cell[t, 0] + 1):
            for j in range(low_cell[t, 1], high_cell[t, 1] + 1):
                for k in range(low_cell[t, 2], high_cell[t, 2] + 1):
                    start[(i * shape[1] + j) * shape[2] + k + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = np.empty(n_cells, dtype=np.int64)
    for c in range(n_cells):
        fill[c] = start[c]
    members = np.empty(start[n_cells], dtype=np.int64)
    for t in range(m):
        for i in range(low_cell[t, 0], high_cell[t, 0] + 1):
            for j in range(low_cell[t, 1], high_cell[t, 1] + 1):
                for k in range(low_cell[t, 2], high_cell[t, 2] + 1):
                    c = (i * shape[1] + j) * shape[2] + k
                    members[fill[c]] = t
                    fill[c] += 1
    return start, members


@kernel(outputs=("index", "lam"), fixed={"usable": "bool"}, boundscheck=False)
def locate_in_grid(points, low, size, shape, start, members, origin, inverse, usable, tolerance,
                   index, lam):  # pragma: no cover - compiled
    """For each point, the tet of its grid cell it is most inside of (ties: lowest index), into ``index``, ``lam``.

    ``origin[t]`` and ``inverse[t]`` give the barycentric coordinates
    ``l123 = inverse[t] @ (x - origin[t])`` in tet ``t``; tets not ``usable``
    (flat) are skipped.  The first tet that holds the point by more than
    ``tolerance`` ends the search; a point held by none (all coordinates
    above ``-tolerance``) gets ``index = -1`` and its ``lam`` row is left
    as it was.  One thread: a thread pool does not pay for it on two busy cores.
    """
    n = points.shape[0]
    for p in range(n):
        index[p] = -1
        x0 = (points[p, 0] - low[0]) / size[0]
        x1 = (points[p, 1] - low[1]) / size[1]
        x2 = (points[p, 2] - low[2]) / size[2]
        # Points on the bounding box (mesh vertices, boundary faces) belong to its edge cells.
        if (x0 < -1e-9 or x0 > shape[0] + 1e-9 or x1 < -1e-9 or x1 > shape[1] + 1e-9
                or x2 < -1e-9 or x2 > shape[2] + 1e-9):
            continue
        c0 = min(max(int(np.floor(x0)), 0), shape[0] - 1)
        c1 = min(max(int(np.floor(x1)), 0), shape[1] - 1)
        c2 = min(max(int(np.floor(x2)), 0), shape[2] - 1)
        flat = (c0 * shape[1] + c1) * shape[2] + c2
        best = -np.inf
        b0 = b1 = b2 = b3 = 0.0
        for q in range(start[flat], start[flat + 1]):
            t = members[q]
            d0 = points[p, 0] - origin[t, 0]
            d1 = points[p, 1] - origin[t, 1]
            d2 = points[p, 2] - origin[t, 2]
            l1 = inverse[t, 0, 0] * d0 + inverse[t, 0, 1] * d1 + inverse[t, 0, 2] * d2
            l2 = inverse[t, 1, 0] * d0 + inverse[t, 1, 1] * d1 + inverse[t, 1, 2] * d2
            l3 = inverse[t, 2, 0] * d0 + inverse[t, 2, 1] * d1 + inverse[t, 2, 2] * d2
            l0 = 1.0 - l1 - l2 - l3
            score = min(min(l0, l1), min(l2, l3))
            if score > best and usable[t]:
                best = score
                index[p] = t
                b0, b1, b2, b3 = l0, l1, l2, l3
                if score > tolerance:
                    break  # strictly inside: no other tet of a conforming mesh holds the point
        if best >= -tolerance:
            lam[p, 0] = b0
            lam[p, 1] = b1
            lam[p, 2] = b2
            lam[p, 3] = b3
        else:
            index[p] = -1


@kernel(outputs=("out",), fixed={"cell": "int32"}, boundscheck=False)
def add_linear(points, cell, bary, nets, out):  # pragma: no cover - compiled
    """Degree 1 of `add_bezier`: ``out[p] = points[p] + sum_a bary[p,a] nets[cell[p], a]``.

    One thread: the pass is bound by memory, and a thread pool does not pay for it.
    """
    for p in range(points.shape[0]):
        t = cell[p]
        for c in range(3):
            x = points[p, c]
            if t >= 0:
                x += bary[p, 0] * nets[t, 0, c] + bary[p, 1] * nets[t, 1, c] \
                    + bary[p, 2] * nets[t, 2, c] + bary[p, 3] * nets[t, 3, c]
            out[p, c] = x


@kernel(outputs=("out",), fixed={"cell": "int32"}, boundscheck=False)
def add_bezier(points, cell, bary, nets, alpha, coefficient, out):  # pragma: no cover - compiled
    """``out[p] = points[p] + sum_j coefficient[j] prod_a bary[p,a]^alpha[j,a] nets[cell[p], j]``.

    ``nets`` holds the displacement of each tet's ``k`` control points,
    ``(m, k, 3)``, ``alpha`` their multi-indices ``(k, 4)``; rows with
    ``cell = -1`` are copied.  One thread: a thread pool does not pay for it
    on two busy cores.
    """
    n = points.shape[0]
    k = alpha.shape[0]
    degree = alpha[0, 0] + alpha[0, 1] + alpha[0, 2] + alpha[0, 3]
    powers = np.empty((4, degree + 1))
    for p in range(n):
        x0 = points[p, 0]
        x1 = points[p, 1]
        x2 = points[p, 2]
        t = cell[p]
        if t >= 0:
            for a in range(4):
                powers[a, 0] = 1.0
                for e in range(1, degree + 1):
                    powers[a, e] = powers[a, e - 1] * bary[p, a]
            for j in range(k):
                w = coefficient[j] * powers[0, alpha[j, 0]] * powers[1, alpha[j, 1]] \
                    * powers[2, alpha[j, 2]] * powers[3, alpha[j, 3]]
                x0 += w * nets[t, j, 0]
                x1 += w * nets[t, j, 1]
                x2 += w * nets[t, j, 2]
        out[p, 0] = x0
        out[p, 1] = x1
        out[p, 2] = x2
