"""Wraps: distances from points to polygons, face frames, the bind grid and the re-pose of a wrap's points.

A wrap's control mesh (`lattices.deformers.wraps`) is given as flat polygons:
face ``f`` has the corners ``corners[offsets[f]:offsets[f + 1]]``.  A binding
holds, per (point, face) pair, the face and the pair's weighted frame
coordinates; pairs are sorted by point, and point ``i``'s pairs are
``offsets[i]:offsets[i + 1]``.

Each kernel call runs on one thread.  The heavy passes release the GIL
(``nogil``): a bind runs its chunks of points on Python threads
(`lattices.threads.thread_map`), and a re-pose splits `wrap_deform` into
chunks of `ROWS` points, each writing its own rows.  That costs nothing at
compile time, where a ``parallel=True`` build compiles several times slower.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import kernel

__all__ = ["ROWS", "face_frames", "grid_candidates", "grid_fill", "pair_coefficients", "pair_distances", "wrap_deform"]

#: Points per call when a caller splits `wrap_deform` over Python threads
#: (`lattices.threads.thread_map`): enough work per call to dwarf the Python
#: overhead of a call, and a constant, so that the results do not depend on the
#: thread count.
ROWS = 1 << 13


@nb.njit(cache=True, boundscheck=False)
def _segment_sq(px, py, pz, a, b):  # pragma: no cover - compiled
    """Squared distance from P to the segment ab."""
    ex, ey, ez = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    qx, qy, qz = px - a[0], py - a[1], pz - a[2]
    length = ex * ex + ey * ey + ez * ez
    t = 0.0 if length <= 0.0 else min(1.0, max(0.0, (qx * ex + qy * ey + qz * ez) / length))
    dx, dy, dz = qx - t * ex, qy - t * ey, qz - t * ez
    return dx * dx + dy * dy + dz * dz


@nb.njit(cache=True, boundscheck=False)
def _triangle_sq(px, py, pz, a, b, c):  # pragma: no cover - compiled
    """Squared distance from P to triangle abc by region classification (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bpx * bpx + bpy * bpy + bpz * bpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return _segment_sq(px, py, pz, a, b)
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cpx * cpx + cpy * cpy + cpz * cpz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return _segment_sq(px, py, pz, a, c)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return _segment_sq(px, py, pz, b, c)
    total = va + vb + vc
    if total <= 0.0:  # a sliver of a polygon's fan: the nearest edge
        return min(_segment_sq(px, py, pz, a, b), _segment_sq(px, py, pz, b, c), _segment_sq(px, py, pz, a, c))
    v, w = vb / total, vc / total
    dx = apx - v * abx - w * acx
    dy = apy - v * aby - w * acy
    dz = apz - v * abz - w * acz
    return dx * dx + dy * dy + dz * dz


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def pair_distances(points, point, face, vertices, offsets, corners, out):  # pragma: no cover - compiled
    """``out[j]`` = distance from ``points[point[j]]`` to polygon ``face[j]`` (the least over its fan of triangles)."""
    for j in range(point.size):
        px, py, pz = points[point[j], 0], points[point[j], 1], points[point[j], 2]
        start, stop = offsets[face[j]], offsets[face[j] + 1]
        apex = vertices[corners[start]]
        best = np.inf
        for k in range(start + 1, stop - 1):
            best = min(best, _triangle_sq(px, py, pz, apex, vertices[corners[k]], vertices[corners[k + 1]]))
        out[j] = np.sqrt(best)


@kernel(outputs=("out", "flags"), fixed={"flags": "int8"}, boundscheck=False)
def face_frames(vertices, offsets, corners, cos, sin, rigid, min_area, min_det, out, flags):  # pragma: no cover - compiled
    """``out[f] = [o | a | b | n]`` for every face (see `lattices.deformers.wraps.Wrap`).

    ``cos`` and ``sin`` are the corners' Fourier weights; ``rigid`` makes
    ``a`` unit in the face plane and ``b = n x a``.  ``flags[f]`` is 1 where
    the area is at most ``min_area``, 2 where ``|det [a | b | n]|`` is at
    most ``min_det |a| |b|``, 0 otherwise.
    """
    for f in range(offsets.size - 1):
        start, stop = offsets[f], offsets[f + 1]
        size = stop - start
        ox = oy = oz = 0.0
        for c in range(start, stop):
            ox += vertices[corners[c], 0]
            oy += vertices[corners[c], 1]
            oz += vertices[corners[c], 2]
        ox, oy, oz = ox / size, oy / size, oz / size
        nx = ny = nz = ax = ay = az = bx = by = bz = 0.0
        for c in range(start, stop):
            following = corners[start + (c - start + 1) % size]
            px, py, pz = vertices[corners[c], 0] - ox, vertices[corners[c], 1] - oy, vertices[corners[c], 2] - oz
            qx, qy, qz = vertices[following, 0] - ox, vertices[following, 1] - oy, vertices[following, 2] - oz
            nx += 0.5 * (py * qz - pz * qy)
            ny += 0.5 * (pz * qx - px * qz)
            nz += 0.5 * (px * qy - py * qx)
            ax += cos[c] * px
            ay += cos[c] * py
            az += cos[c] * pz
            bx += sin[c] * px
            by += sin[c] * py
            bz += sin[c] * pz
        area = np.sqrt(nx * nx + ny * ny + nz * nz)
        flags[f] = 0
        if area <= min_area:
            flags[f] = 1
            area = 1.0
        nx, ny, nz = nx / area, ny / area, nz / area
        if rigid:
            along = ax * nx + ay * ny + az * nz
            ax, ay, az = ax - along * nx, ay - along * ny, az - along * nz
            length = np.sqrt(ax * ax + ay * ay + az * az)
            if length > 0:
                ax, ay, az = ax / length, ay / length, az / length
            bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
        det = ax * (by * nz - bz * ny) - ay * (bx * nz - bz * nx) + az * (bx * ny - by * nx)
        scale = np.sqrt((ax * ax + ay * ay + az * az) * (bx * bx + by * by + bz * bz))
        if flags[f] == 0 and not abs(det) > min_det * scale:
            flags[f] = 2
        out[f, 0, 0], out[f, 1, 0], out[f, 2, 0] = ox, oy, oz
        out[f, 0, 1], out[f, 1, 1], out[f, 2, 1] = ax, ay, az
        out[f, 0, 2], out[f, 1, 2], out[f, 2, 2] = bx, by, bz
        out[f, 0, 3], out[f, 1, 3], out[f, 2, 3] = nx, ny, nz


@kernel(outputs=("cell_start", "entries"), boundscheck=False)
def grid_fill(low, high, origin, cell, dims, cell_start, entries):  # pragma: no cover - compiled
    """Write every face index into the cells its box ``[low, high]`` overlaps.

    A first pass with an empty ``entries`` counts each cell's faces into
    ``cell_start[c + 1]``; after a cumulative sum, a second pass writes them,
    cell ``c`` holding ``entries[cell_start[c]:cell_start[c + 1]]`` in face
    order.  The grid starts at ``origin``, has cubes of side ``cell`` and
    ``dims`` cells per axis.
    """
    count = entries.size == 0
    cursor = cell_start[:-1].copy()
    for f in range(low.shape[0]):
        i0 = max(0, int((low[f, 0] - origin[0]) / cell))
        j0 = max(0, int((low[f, 1] - origin[1]) / cell))
        k0 = max(0, int((low[f, 2] - origin[2]) / cell))
        i1 = min(dims[0] - 1, int((high[f, 0] - origin[0]) / cell))
        j1 = min(dims[1] - 1, int((high[f, 1] - origin[1]) / cell))
        k1 = min(dims[2] - 1, int((high[f, 2] - origin[2]) / cell))
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    c = (i * dims[1] + j) * dims[2] + k
                    if count:
                        cell_start[c + 1] += 1
                    else:
                        entries[cursor[c]] = f
                        cursor[c] += 1


@kernel(outputs=("offsets", "faces"), nogil=True, boundscheck=False)
def grid_candidates(points, origin, cell, dims, cell_start, entries, low, high, offsets, faces):  # pragma: no cover - compiled
    """The faces whose box ``[low, high]`` holds each point, in face order, from the grid of `grid_fill`.

    A first pass with an empty ``faces`` counts them into ``offsets[p + 1]``;
    after a cumulative sum, a second pass writes point ``p``'s faces into
    ``faces[offsets[p]:offsets[p + 1]]``.
    """
    count = faces.size == 0
    for p in range(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        fi, fj, fk = (x - origin[0]) / cell, (y - origin[1]) / cell, (z - origin[2]) / cell
        if not (0.0 <= fi < dims[0] and 0.0 <= fj < dims[1] and 0.0 <= fk < dims[2]):
            continue                                   # outside every grown face box (checked before int())
        i, j, k = int(fi), int(fj), int(fk)
        c = (i * dims[1] + j) * dims[2] + k
        slot = 0 if count else offsets[p]
        for e in range(cell_start[c], cell_start[c + 1]):
            f = entries[e]
            if low[f, 0] <= x <= high[f, 0] and low[f, 1] <= y <= high[f, 1] and low[f, 2] <= z <= high[f, 2]:
                if not count:
                    faces[slot] = f
                slot += 1
        if count:
            offsets[p + 1] = slot


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def pair_coefficients(points, point, face, weight, origins, inverses, out):  # pragma: no cover - compiled
    """``out[j] = weight[j] * (1, L)`` with ``L = M^-1 (P - o)`` in the frame of ``face[j]``."""
    for j in range(point.size):
        f = face[j]
        dx = points[point[j], 0] - origins[f, 0]
        dy = points[point[j], 1] - origins[f, 1]
        dz = points[point[j], 2] - origins[f, 2]
        w = weight[j]
        out[j, 0] = w
        for a in range(3):
            out[j, a + 1] = w * (inverses[f, a, 0] * dx + inverses[f, a, 1] * dy + inverses[f, a, 2] * dz)


# No fastmath here: with it LLVM vectorises the gathers, which this access pattern runs slower.
@kernel(outputs=("out",), fixed={"face": "int32"}, nogil=True, boundscheck=False)
def wrap_deform(points, offsets, face, coefficients, transforms, out):  # pragma: no cover - compiled
    """``out[i] = sum_j transforms[face[j]] @ coefficients[j]`` over point ``i``'s pairs; unbound rows copied."""
    for i in range(points.shape[0]):
        start, stop = offsets[i], offsets[i + 1]
        if start == stop:
            out[i, 0], out[i, 1], out[i, 2] = points[i, 0], points[i, 1], points[i, 2]
            continue
        x = y = z = 0.0
        for j in range(start, stop):
            t = transforms[face[j]]
            c0, c1, c2, c3 = coefficients[j, 0], coefficients[j, 1], coefficients[j, 2], coefficients[j, 3]
            x += t[0, 0] * c0 + t[0, 1] * c1 + t[0, 2] * c2 + t[0, 3] * c3
            y += t[1, 0] * c0 + t[1, 1] * c1 + t[1, 2] * c2 + t[1, 3] * c3
            z += t[2, 0] * c0 + t[2, 1] * c1 + t[2, 2] * c2 + t[2, 3] * c3
        out[i, 0], out[i, 1], out[i, 2] = x, y, z
