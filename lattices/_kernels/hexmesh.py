"""Hexahedral lattices: Newton in the blended cells of a Catmull-Clark lattice, and its deformation.

The regular cells of an adaptive `lattices.CatmullClark` lattice map by a
blend of their limit (a tricubic B-spline) and their finest trilinear cells,
which is not one polynomial, so it has its own Newton iteration here
(`invert_blended`), with the plain rules of `lattices._kernels.newton`:
full steps shortened to a longest entry of 1, parameters clamped to
[-2, 3].  Trilinear cells and tricubic blocks, which are polynomials, are
inverted by `lattices._kernels.newton.invert_plain`.

`add_displacements` deforms: per point, the trilinear weights of its finest
cell, or the blend of B-spline and trilinear weights of its regular cell,
times the displacements of their vertices.

Corners are numbered in VTK's hexahedron order (`CORNERS`).  Strict IEEE
arithmetic, as everywhere in the package: a reassociated sum may round
differently in a freshly compiled and a cache-loaded copy of a kernel.  The
entry points are serial loops over a range of points that release the GIL:
callers run chunks of a constant size on Python threads
(`lattices._kernels.newton.run_chunks`); each point writes only its own
outputs, so results do not depend on the thread count.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import kernel

__all__ = ["CORNERS", "CHILD_OF_BITS", "add_displacements", "invert_blended"]

#: Local parameters (s, t, u) of the eight corners, in VTK order.
CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                    [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int64)
#: Child (VTK corner) of a cell that holds parameters whose halves are the bits
#: ``(s, t, u)`` (index ``s + 2 t + 4 u``): child ``8 c + j`` holds corner ``j``.
CHILD_OF_BITS = np.array([int(np.flatnonzero(np.all(CORNERS == (c & 1, (c >> 1) & 1, (c >> 2) & 1), axis=1))[0])
                          for c in range(8)], dtype=np.int64)

_QS = np.ascontiguousarray(CORNERS[:, 0])
_QT = np.ascontiguousarray(CORNERS[:, 1])
_QU = np.ascontiguousarray(CORNERS[:, 2])
_CHILD_OF_BITS = CHILD_OF_BITS


@nb.njit(cache=True, boundscheck=False)
def _newton_step(jac, x, step):  # pragma: no cover - compiled
    """``step = -J^-1 x`` by the adjugate, scaled to a longest entry of at most 1; False if ``J`` is singular."""
    a00, a01, a02 = jac[0, 0], jac[0, 1], jac[0, 2]
    a10, a11, a12 = jac[1, 0], jac[1, 1], jac[1, 2]
    a20, a21, a22 = jac[2, 0], jac[2, 1], jac[2, 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0 or not np.isfinite(det):
        return False
    c10 = a02 * a21 - a01 * a22
    c11 = a00 * a22 - a02 * a20
    c12 = a01 * a20 - a00 * a21
    c20 = a01 * a12 - a02 * a11
    c21 = a02 * a10 - a00 * a12
    c22 = a00 * a11 - a01 * a10
    step[0] = -(c00 * x[0] + c10 * x[1] + c20 * x[2]) / det
    step[1] = -(c01 * x[0] + c11 * x[1] + c21 * x[2]) / det
    step[2] = -(c02 * x[0] + c12 * x[1] + c22 * x[2]) / det
    longest = max(abs(step[0]), abs(step[1]), abs(step[2]))
    if longest > 1.0:
        step[0] /= longest
        step[1] /= longest
        step[2] /= longest
    return True


@nb.njit(cache=True, boundscheck=False)
def _cubic_values(x, values, slopes):  # pragma: no cover - compiled
    y = 1.0 - x
    values[0] = y * y * y / 6.0
    values[1] = (3.0 * x * x * x - 6.0 * x * x + 4.0) / 6.0
    values[2] = (-3.0 * x * x * x + 3.0 * x * x + 3.0 * x + 1.0) / 6.0
    values[3] = x * x * x / 6.0
    slopes[0] = -y * y / 2.0
    slopes[1] = (9.0 * x * x - 12.0 * x) / 6.0
    slopes[2] = (-9.0 * x * x + 6.0 * x + 3.0) / 6.0
    slopes[3] = x * x / 2.0


@nb.njit(cache=True, boundscheck=False)
def _add_tricubic(vertices, block, vs, ds, x, jac):  # pragma: no cover - compiled
    """Add a block's tricubic B-spline point to ``x`` and its parameter derivatives to ``jac``.

    ``vs``/``ds`` are the per-axis basis values and slopes (`_cubic_values`),
    ``block`` the 64 control indices in (i, j, l) C order.
    """
    for i in range(4):
        for j in range(4):
            for l in range(4):
                v = block[16 * i + 4 * j + l]
                w = vs[0, i] * vs[1, j] * vs[2, l]
                w0 = ds[0, i] * vs[1, j] * vs[2, l]
                w1 = vs[0, i] * ds[1, j] * vs[2, l]
                w2 = vs[0, i] * vs[1, j] * ds[2, l]
                for k in range(3):
                    c = vertices[v, k]
                    x[k] += w * c
                    jac[k, 0] += w0 * c
                    jac[k, 1] += w1 * c
                    jac[k, 2] += w2 * c


@kernel(outputs=("params", "residual"), nogil=True, boundscheck=False)
def invert_blended(first, last, vertices, blocks, rows, cells, weights, fine_vertices, fine_hexes, levels, points,
                   params, iterations, tol, residual):  # pragma: no cover - compiled
    """Newton on the blended regular cell of points ``first:last``, from ``params`` (updated); relative residual out.

    The cell of row ``r`` maps by ``X = phi L + (1 - phi) T``: ``L`` the
    uniform tricubic B-spline of its block ``blocks[r]`` (64 vertices, C
    order), ``T`` the trilinear map of the level-``levels`` descendant of
    cell ``cells[r]`` holding the parameters (`lattices.geometry.hexmesh.finest_cells`),
    ``phi`` the trilinear interpolation of the corner ``weights[r]``.  Plain
    Newton on ``X`` and its Jacobian ``phi J_L + (1 - phi) J_T + (L - T)
    grad(phi)^T``: full steps shortened to a longest entry of 1, parameters
    clamped to [-2, 3], at most ``iterations`` steps, stopping at ``tol``
    relative to the block's middle cell (its corners (1,1,1) and (2,2,2))
    or at a singular Jacobian.

    Callers run chunks of points through `lattices._kernels.newton.run_chunks`.
    """
    side = 1 << levels
    prm = np.empty(3)
    vs = np.empty((3, 4))
    ds = np.empty((3, 4))
    xl = np.empty(3)
    xt = np.empty(3)
    jl = np.empty((3, 3))
    jt = np.empty((3, 3))
    grad = np.empty(3)
    x = np.empty(3)
    jac = np.empty((3, 3))
    step = np.empty(3)
    box = np.empty(3, dtype=np.int64)
    q = np.empty(3)
    for p in range(first, last):
        r = rows[p]
        block = blocks[r]
        size = 0.0
        for k in range(3):
            size += (vertices[block[42], k] - vertices[block[21], k]) ** 2  # corners (1,1,1) and (2,2,2)
        size = np.sqrt(size)
        if size == 0.0:
            size = 1.0
        low = 1.0
        high = 0.0
        for j in range(8):
            low = min(low, weights[r, j])
            high = max(high, weights[r, j])
        limit = high > 0.0      # some of the limit B-spline
        subdivided = low < 1.0  # some of the finest trilinear cells
        for a in range(3):
            prm[a] = params[p, a]
        res = np.inf
        for it in range(iterations + 1):
            s, t, u = prm[0], prm[1], prm[2]
            # The blend weight: trilinear over the corner weights.
            phi = 0.0
            grad[0] = 0.0
            grad[1] = 0.0
            grad[2] = 0.0
            for j in range(8):
                fs = s if _QS[j] == 1 else 1.0 - s
                ft = t if _QT[j] == 1 else 1.0 - t
                fu = u if _QU[j] == 1 else 1.0 - u
                gs = 1.0 if _QS[j] == 1 else -1.0
                gt = 1.0 if _QT[j] == 1 else -1.0
                gu = 1.0 if _QU[j] == 1 else -1.0
                w = weights[r, j]
                phi += w * fs * ft * fu
                grad[0] += w * gs * ft * fu
                grad[1] += w * fs * gt * fu
                grad[2] += w * fs * ft * gu
            if not subdivided:
                phi = 1.0
            elif not limit:
                phi = 0.0
            for k in range(3):
                xl[k] = 0.0
                xt[k] = 0.0
                for a in range(3):
                    jl[k, a] = 0.0
                    jt[k, a] = 0.0
            if limit:
                for a in range(3):
                    _cubic_values(prm[a], vs[a], ds[a])
                _add_tricubic(vertices, block, vs, ds, xl, jl)
            if subdivided:
                for a in range(3):
                    b = int(np.floor(prm[a] * side))
                    box[a] = min(max(b, 0), side - 1)
                    q[a] = prm[a] * side - box[a]
                fine = cells[r]
                for level in range(levels):
                    shift = levels - 1 - level
                    code = ((box[0] >> shift) & 1) + 2 * ((box[1] >> shift) & 1) + 4 * ((box[2] >> shift) & 1)
                    fine = 8 * fine + _CHILD_OF_BITS[code]
                for j in range(8):
                    fs = q[0] if _QS[j] == 1 else 1.0 - q[0]
                    ft = q[1] if _QT[j] == 1 else 1.0 - q[1]
                    fu = q[2] if _QU[j] == 1 else 1.0 - q[2]
                    gs = side if _QS[j] == 1 else -side   # d/d(level-0 parameter)
                    gt = side if _QT[j] == 1 else -side
                    gu = side if _QU[j] == 1 else -side
                    w = fs * ft * fu
                    v = fine_hexes[fine, j]
                    for k in range(3):
                        c = fine_vertices[v, k]
                        xt[k] += w * c
                        jt[k, 0] += gs * ft * fu * c
                        jt[k, 1] += fs * gt * fu * c
                        jt[k, 2] += fs * ft * gu * c
            for k in range(3):
                x[k] = phi * xl[k] + (1.0 - phi) * xt[k] - points[p, k]
                for a in range(3):
                    jac[k, a] = phi * jl[k, a] + (1.0 - phi) * jt[k, a]
                    if limit and subdivided:
                        jac[k, a] += (xl[k] - xt[k]) * grad[a]
            res = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) / size
            if res <= tol or it == iterations:
                break
            if not _newton_step(jac, x, step):
                break
            prm[0] = min(max(prm[0] + step[0], -2.0), 3.0)
            prm[1] = min(max(prm[1] + step[1], -2.0), 3.0)
            prm[2] = min(max(prm[2] + step[2], -2.0), 3.0)
        for a in range(3):
            params[p, a] = prm[a]
        residual[p] = res




@kernel(outputs=("out",), fixed={"kind": "int8", "cell": "int32", "fine_hexes": "int32", "blocks": "int32"},
        nogil=True, boundscheck=False)
def add_displacements(first, last, kind, cell, params, fine_hexes, fine, blocks, coarse, regular, limit, levels,
                      out):  # pragma: no cover - compiled
    """``out[p] += sum_j w_j D[v_j]``: the displacement of bound points ``first:last`` of a Catmull-Clark lattice.

    ``kind[p]`` 0 (outside: nothing), 1 (trilinear over the finest cell
    ``cell[p]`` of ``fine_hexes``, displacements ``fine``) or 2 (regular cell
    ``cell[p]``: the blend ``phi`` tricubic B-spline over ``blocks[cell[p]]``
    with level-0 displacements ``coarse`` plus ``(1 - phi)`` trilinear over
    the finest descendant of level-0 cell ``regular[cell[p]]`` holding the
    parameters; ``phi`` from the corner weights ``limit[cell[p]]``, exactly 1
    or 0 when they all are).

    Callers run chunks of points through `lattices._kernels.newton.run_chunks`.
    """
    side = 1 << levels
    bs = np.empty(4)
    bt = np.empty(4)
    bu = np.empty(4)
    for p in range(first, last):
        k = kind[p]
        if k == 0:
            continue
        s, t, u = params[p, 0], params[p, 1], params[p, 2]
        c = cell[p]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        phi = 0.0
        if k == 2:
            low = 1.0
            high = 0.0
            for j in range(8):
                ws = s if (j == 1 or j == 2 or j == 5 or j == 6) else 1.0 - s
                wt = t if (j == 2 or j == 3 or j == 6 or j == 7) else 1.0 - t
                wu = u if j >= 4 else 1.0 - u
                phi += limit[c, j] * ws * wt * wu
                low = min(low, limit[c, j])
                high = max(high, limit[c, j])
            if low == 1.0:
                phi = 1.0
            elif high == 0.0:
                phi = 0.0
        if phi < 1.0:
            f = c
            fs, ft, fu = s, t, u
            if k == 2:
                # The regular cell's finest descendant holding (s, t, u), and the parameters there.
                ks = min(max(int(np.floor(s * side)), 0), side - 1)
                kt = min(max(int(np.floor(t * side)), 0), side - 1)
                ku = min(max(int(np.floor(u * side)), 0), side - 1)
                f = regular[c]
                for level in range(levels):
                    shift = levels - 1 - level
                    f = 8 * f + _CHILD_OF_BITS[((ks >> shift) & 1) + 2 * ((kt >> shift) & 1) + 4 * ((ku >> shift) & 1)]
                fs, ft, fu = s * side - ks, t * side - kt, u * side - ku
            for j in range(8):
                ws = fs if (j == 1 or j == 2 or j == 5 or j == 6) else 1.0 - fs
                wt = ft if (j == 2 or j == 3 or j == 6 or j == 7) else 1.0 - ft
                wu = fu if j >= 4 else 1.0 - fu
                w = ws * wt * wu
                v = fine_hexes[f, j]
                a0 += w * fine[v, 0]
                a1 += w * fine[v, 1]
                a2 += w * fine[v, 2]
            if k == 2:
                a0 *= 1.0 - phi
                a1 *= 1.0 - phi
                a2 *= 1.0 - phi
        if phi > 0.0:
            b0 = 0.0
            b1 = 0.0
            b2 = 0.0
            for axis in range(3):
                x = params[p, axis]
                y = 1.0 - x
                b = bs if axis == 0 else (bt if axis == 1 else bu)
                b[0] = y * y * y / 6.0
                b[1] = (3.0 * x * x * x - 6.0 * x * x + 4.0) / 6.0
                b[2] = (-3.0 * x * x * x + 3.0 * x * x + 3.0 * x + 1.0) / 6.0
                b[3] = x * x * x / 6.0
            for i in range(4):
                for j in range(4):
                    wij = bs[i] * bt[j]
                    for l in range(4):
                        w = wij * bu[l]
                        v = blocks[c, 16 * i + 4 * j + l]
                        b0 += w * coarse[v, 0]
                        b1 += w * coarse[v, 1]
                        b2 += w * coarse[v, 2]
            a0 += phi * b0
            a1 += phi * b1
            a2 += phi * b2
        out[p, 0] += a0
        out[p, 1] += a1
        out[p, 2] += a2
