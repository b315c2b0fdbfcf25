"""Curves and the deformers they drive: closest points on piecewise polynomials, frames along them, axial
deformations and wires.

The wire kernels live here rather than in a module of their own because they
evaluate the curves with `_point_and_unit_tangent`: numba caches a kernel with
private copies of the compiled functions it calls and does not invalidate that
copy when another module changes, so a kernel and its compiled callees share a
file (see `lattices._kernels`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import kernel

#: Closest-point candidates whose squared distances differ by at most this fraction
#: are equally close; the one of least parameter wins (`closest_candidates`).
TIE = 1e-12

__all__ = ["PARALLEL", "ROWS", "TIE", "add_blend", "axial_pose", "closest_candidates", "edge_parameters",
           "frame_coordinates", "lookup_cells", "refine_closest", "wire_blend"]

#: Unit tangents whose cross product is shorter than this are parallel or antiparallel (`wire_blend`).
PARALLEL = 1e-12

#: Rows per call when a caller splits a pass of `refine_closest`, `closest_candidates`,
#: `frame_coordinates`, `axial_pose` or `wire_blend` over Python threads
#: (`lattices.threads.thread_map`): enough work per call to dwarf the Python overhead
#: of a call, and a constant, so that the chunks, hence the results, do not depend on
#: the thread count.
ROWS = 1 << 13

# -- curves ------------------------------------------------------------------------------
#
# Curves are ``m`` polynomial pieces in power form, ``coef`` ``(m, p + 1, 3)``; piece
# ``i`` covers ``t`` in ``[i/m, (i+1)/m]`` with local parameter ``u = m t - i``.  The
# kernels below run per point (the Newton iteration stops at a different step for each
# point), on one thread each: the heavy ones release the GIL (``nogil``), and their
# callers run chunks of `ROWS` rows on Python threads (`lattices.threads.thread_map`),
# each chunk writing its own rows.  That costs nothing at compile time, where a
# ``parallel=True`` build compiles several times slower.


@nb.njit(cache=True, boundscheck=False)
def _piece_point(coef, t):  # pragma: no cover - compiled
    """``C(t)`` for ``t`` in [0, 1] by Horner's rule on its piece (the last piece keeps ``t = 1``)."""
    n_pieces = coef.shape[0]
    scaled = t * n_pieces
    piece = min(int(scaled), n_pieces - 1)
    u = scaled - piece
    degree = coef.shape[1] - 1
    x, y, z = coef[piece, degree, 0], coef[piece, degree, 1], coef[piece, degree, 2]
    for k in range(degree - 1, -1, -1):
        x = x * u + coef[piece, k, 0]
        y = y * u + coef[piece, k, 1]
        z = z * u + coef[piece, k, 2]
    return x, y, z


@nb.njit(cache=True, boundscheck=False)
def _piece_derivatives(coef, t, out):  # pragma: no cover - compiled
    """``out[j] = d^j C / du^j`` for ``j = 0, 1, 2`` at ``t`` in [0, 1] (``u`` local to its piece; Horner, one pass)."""
    n_pieces = coef.shape[0]
    scaled = t * n_pieces
    piece = min(int(scaled), n_pieces - 1)
    u = scaled - piece
    degree = coef.shape[1] - 1
    for e in range(3):
        v0 = coef[piece, degree, e]
        v1 = 0.0
        v2 = 0.0
        for k in range(degree - 1, -1, -1):
            v2 = v2 * u + 2.0 * v1
            v1 = v1 * u + v0
            v0 = v0 * u + coef[piece, k, e]
        out[0, e] = v0
        out[1, e] = v1
        out[2, e] = v2


@kernel(outputs=("out",), boundscheck=False)
def edge_parameters(vertices, dense_t, edge, foot, closed, out):  # pragma: no cover - compiled
    """Curve parameters of feet on the edges of a dense polyline sampling.

    Edge ``e`` runs from ``vertices[e]`` to ``vertices[(e + 1) % count]`` and
    starts at ``t = dense_t[e]``; the foot's fraction along it, clipped to
    [0, 1], interpolates ``t`` over one sample gap ``1 / len(dense_t)`` (closed)
    or ``1 / (len(dense_t) - 1)`` (open).  ``out`` is ``(n,)``, wrapped to [0, 1)
    on closed curves and clipped to [0, 1] on open ones.
    """
    count = vertices.shape[0]
    step = 1.0 / (count if closed else count - 1)
    n = edge.size
    for p in range(n):
        e = edge[p]
        f = (e + 1) % count
        ax, ay, az = vertices[e, 0], vertices[e, 1], vertices[e, 2]
        bx, by, bz = vertices[f, 0] - ax, vertices[f, 1] - ay, vertices[f, 2] - az
        lam = ((foot[p, 0] - ax) * bx + (foot[p, 1] - ay) * by + (foot[p, 2] - az) * bz) / (
            bx * bx + by * by + bz * bz)
        lam = min(max(lam, 0.0), 1.0)
        t = dense_t[e] + lam * step
        if closed:
            t -= np.floor(t)
        else:
            t = min(max(t, 0.0), 1.0)
        out[p] = t


@kernel(outputs=("out",), boundscheck=False)
def lookup_cells(points, low, inverse_cell, shape, occupied, out):  # pragma: no cover - compiled
    """``out[p]``: whether the grid cell of ``points[p]`` is marked in ``occupied`` (False off the grid).

    The grid starts at ``low``, has cells of ``1 / inverse_cell`` and
    ``shape`` (int64, ``(3,)``) cells per axis; ``occupied`` is flat in C
    order.  One thread: a cell lookup per point is bound by memory traffic.
    """
    n = points.shape[0]
    for p in range(n):
        i = np.floor((points[p, 0] - low[0]) * inverse_cell)
        j = np.floor((points[p, 1] - low[1]) * inverse_cell)
        k = np.floor((points[p, 2] - low[2]) * inverse_cell)
        if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
            out[p] = False
        else:
            out[p] = occupied[(int(i) * shape[1] + int(j)) * shape[2] + int(k)]


@nb.njit(cache=True, boundscheck=False)
def _newton_closest(px, py, pz, t0, coef, closed, window, steps, tolerance, der):  # pragma: no cover - compiled
    """Safeguarded Newton for one point (see `refine_closest`).

    Returns ``(t, squared distance, x, y, z)`` of the best parameter seen,
    ``t`` wrapped to [0, 1) on closed curves; ``der`` is a ``(3, 3)`` buffer.
    """
    n_pieces = coef.shape[0]
    scale = float(n_pieces)
    s2 = scale * scale
    cx, cy, cz = _piece_point(coef, t0)
    best = t0
    best_d = (cx - px) ** 2 + (cy - py) ** 2 + (cz - pz) ** 2
    bx, by, bz = cx, cy, cz
    now = t0
    for _ in range(steps):
        wrapped = now - np.floor(now) if closed else now
        _piece_derivatives(coef, wrapped, der)
        dx, dy, dz = der[0, 0] - px, der[0, 1] - py, der[0, 2] - pz
        gx, gy, gz = der[1, 0] * scale, der[1, 1] * scale, der[1, 2] * scale
        hx, hy, hz = der[2, 0] * s2, der[2, 1] * s2, der[2, 2] * s2
        speed = gx * gx + gy * gy + gz * gz
        hess = speed + dx * hx + dy * hy + dz * hz
        if not hess > 0.0:
            hess = speed
        new = now - (dx * gx + dy * gy + dz * gz) / hess
        new = min(max(new, t0 - window), t0 + window)
        if not closed:
            new = min(max(new, 0.0), 1.0)
        wrapped = new - np.floor(new) if closed else new
        cx, cy, cz = _piece_point(coef, wrapped)
        dist = (cx - px) ** 2 + (cy - py) ** 2 + (cz - pz) ** 2
        if dist < best_d:
            best, best_d, bx, by, bz = new, dist, cx, cy, cz
        moved = abs(new - now)
        now = new
        if not moved > tolerance:
            break
    if closed:
        best -= np.floor(best)
    return best, best_d, bx, by, bz


@kernel(outputs=("out_t", "out_c", "out_d"), nogil=True, boundscheck=False)
def refine_closest(points, start, coef, closed, window, steps, tolerance,
                   out_t, out_c, out_d):  # pragma: no cover - compiled
    """Safeguarded Newton on ``f(t) = |C(t) - p|^2 / 2`` from ``start``, per point.

    Each step is ``t - f'(t) / f''(t)`` (with ``f''`` replaced by ``|C'|^2``
    where it is not positive), clipped to ``start +- window`` and, on open
    curves, to [0, 1]; parameters are wrapped modulo 1 to evaluate on closed
    curves.  At most ``steps`` steps; a point stops once its step is at most
    ``tolerance``.  The best parameter seen (least distance, ``start``
    included) is returned: ``out_t`` (wrapped to [0, 1) on closed curves),
    ``out_c = C(out_t)`` and ``out_d = |p - out_c|``.
    """
    n = points.shape[0]
    der = np.empty((3, 3))
    for p in range(n):
        t, d2, bx, by, bz = _newton_closest(points[p, 0], points[p, 1], points[p, 2], start[p], coef, closed,
                                            window, steps, tolerance, der)
        out_t[p] = t
        out_c[p, 0], out_c[p, 1], out_c[p, 2] = bx, by, bz
        out_d[p] = np.sqrt(d2)


@kernel(outputs=("out_t", "out_c", "out_d"), nogil=True, boundscheck=False)
def closest_candidates(points, skip, chords, chord_t, chord_deviation, node_center, node_reach, node_first,
                       node_last, node_child, coef, closed, step, window, steps, tolerance,
                       out_t, out_c, out_d):  # pragma: no cover - compiled
    """Make per-point closest points global: Newton from every chord that can beat them.

    On entry ``out_t, out_c, out_d`` hold a closest-point candidate per
    point, found from chord ``skip[p]`` (updated in place; ``-1`` skips
    none).  Chord ``j`` (``chords[j] = (a, b)``, starting at ``t =
    chord_t[j]`` and spanning ``step`` in ``t``) is within
    ``chord_deviation[j]`` of the curve over its span, so the curve there is
    no closer to ``p`` than ``dist(p, chord_j) - chord_deviation[j]``.  Every
    chord whose bound is at most the current distance is refined by
    `_newton_closest` from the foot of ``p`` on it (and again from either
    end of the chord when that end, a curve point, is closer than the
    result); a result replaces the current one when it is closer, or
    equally close (squared distances within `TIE`, relative) at a lower ``t``.

    The chords are found through a binary tree over chord ranges: node ``k``
    holds chords ``node_first[k]:node_last[k]`` inside the ball
    ``node_center[k] +- node_reach[k]`` (grown by their largest deviation),
    its children are ``node_child[k]`` (``(2,)``, ``-1`` where absent; a
    leaf has none), node 0 is the root.  A node whose ball is
    farther than the current distance is skipped whole.
    """
    n = points.shape[0]
    der = np.empty((3, 3))
    stack = np.empty(256, dtype=np.int64)
    for p in range(n):
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        best_t = out_t[p]
        best_d = out_d[p]
        best2 = best_d * best_d
        bx, by, bz = out_c[p, 0], out_c[p, 1], out_c[p, 2]
        top = 1
        stack[0] = 0
        while top > 0:
            top -= 1
            k = stack[top]
            cx, cy, cz = px - node_center[k, 0], py - node_center[k, 1], pz - node_center[k, 2]
            reach = best_d + node_reach[k]
            if cx * cx + cy * cy + cz * cz > reach * reach:
                continue
            if node_child[k, 0] >= 0:
                for c in range(2):
                    if node_child[k, c] >= 0:
                        stack[top] = node_child[k, c]
                        top += 1
                continue
            for j in range(node_first[k], node_last[k]):
                if j == skip[p]:
                    continue
                ax, ay, az = chords[j, 0, 0], chords[j, 0, 1], chords[j, 0, 2]
                ex, ey, ez = chords[j, 1, 0] - ax, chords[j, 1, 1] - ay, chords[j, 1, 2] - az
                wx, wy, wz = px - ax, py - ay, pz - az
                lam = (wx * ex + wy * ey + wz * ez) / (ex * ex + ey * ey + ez * ez)
                lam = min(max(lam, 0.0), 1.0)
                dx, dy, dz = wx - lam * ex, wy - lam * ey, wz - lam * ez
                bound = best_d + chord_deviation[j]
                if dx * dx + dy * dy + dz * dz > bound * bound:
                    continue
                t0 = chord_t[j] + lam * step
                if closed:
                    t0 -= np.floor(t0)
                else:
                    t0 = min(max(t0, 0.0), 1.0)
                t, d2, x, y, z = _newton_closest(px, py, pz, t0, coef, closed, window, steps, tolerance, der)
                # The chord's ends are curve points: a closer end (an end minimum of an
                # open curve, or another local minimum) restarts Newton there.
                for end in range(2):
                    ex, ey, ez = px - chords[j, end, 0], py - chords[j, end, 1], pz - chords[j, end, 2]
                    if ex * ex + ey * ey + ez * ez < d2:
                        t1 = chord_t[j] + end * step
                        if closed:
                            t1 -= np.floor(t1)
                        else:
                            t1 = min(max(t1, 0.0), 1.0)
                        t, d2, x, y, z = _newton_closest(px, py, pz, t1, coef, closed, window, steps,
                                                         tolerance, der)
                tie = TIE * best2
                if d2 < best2 - tie or (d2 <= best2 + tie and t < best_t):
                    best_t, best2, bx, by, bz = t, d2, x, y, z
                    best_d = np.sqrt(d2)
        out_t[p] = best_t
        out_c[p, 0], out_c[p, 1], out_c[p, 2] = bx, by, bz
        out_d[p] = best_d


@nb.njit(cache=True, boundscheck=False)
def _point_and_unit_tangent(coef, t):  # pragma: no cover - compiled
    """``C(t)`` and ``C'(t) / |C'(t)|`` for ``t`` in [0, 1]."""
    n_pieces = coef.shape[0]
    scaled = t * n_pieces
    piece = min(int(scaled), n_pieces - 1)
    u = scaled - piece
    degree = coef.shape[1] - 1
    x, y, z = coef[piece, degree, 0], coef[piece, degree, 1], coef[piece, degree, 2]
    dx, dy, dz = 0.0, 0.0, 0.0
    for k in range(degree - 1, -1, -1):
        dx = dx * u + x
        dy = dy * u + y
        dz = dz * u + z
        x = x * u + coef[piece, k, 0]
        y = y * u + coef[piece, k, 1]
        z = z * u + coef[piece, k, 2]
    length = np.sqrt(dx * dx + dy * dy + dz * dz)
    return x, y, z, dx / length, dy / length, dz / length


@nb.njit(cache=True, boundscheck=False)
def _frame_normal(t, tx, ty, tz, normals, tangents, residual, closed):  # pragma: no cover - compiled
    """Interpolated rotation-minimising normal and binormal at ``t`` (unit tangent ``tx, ty, tz``).

    The normal of the sample ``j`` before ``t`` is carried by the smallest
    rotation from that sample's tangent to this one, turned about the tangent
    by ``f residual[j]`` (``f`` the fraction of the sample gap), made
    perpendicular and unit; the binormal is ``tangent x normal``.
    """
    count = normals.shape[0] - (0 if closed else 1)
    scaled = t * count
    j = min(int(scaled), count - 1)
    f = scaled - j
    ax, ay, az = tangents[j, 0], tangents[j, 1], tangents[j, 2]
    vx, vy, vz = normals[j, 0], normals[j, 1], normals[j, 2]
    kx, ky, kz = ay * tz - az * ty, az * tx - ax * tz, ax * ty - ay * tx
    c = ax * tx + ay * ty + az * tz
    kv = (kx * vx + ky * vy + kz * vz) / (1.0 + c)
    nx = c * vx + (ky * vz - kz * vy) + kv * kx
    ny = c * vy + (kz * vx - kx * vz) + kv * ky
    nz = c * vz + (kx * vy - ky * vx) + kv * kz
    alpha = f * residual[j]
    ca, sa = np.cos(alpha), np.sin(alpha)
    nx, ny, nz = (ca * nx + sa * (ty * nz - tz * ny), ca * ny + sa * (tz * nx - tx * nz),
                  ca * nz + sa * (tx * ny - ty * nx))
    d = nx * tx + ny * ty + nz * tz
    nx, ny, nz = nx - d * tx, ny - d * ty, nz - d * tz
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / length, ny / length, nz / length
    return nx, ny, nz, ty * nz - tz * ny, tz * nx - tx * nz, tx * ny - ty * nx


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def frame_coordinates(coef, t, vectors, normals, tangents, residual, closed, out):  # pragma: no cover - compiled
    """``out[p] = (T.v, N.v, B.v)``: ``vectors[p]`` in the rotation-minimising frame at ``t[p]``.

    ``normals``, ``tangents`` and ``residual`` are the frame field's samples
    (see `RotationMinimisingFrames`); the tangent is the curve's own.
    """
    n = t.size
    for p in range(n):
        _, _, _, tx, ty, tz = _point_and_unit_tangent(coef, t[p])
        nx, ny, nz, bx, by, bz = _frame_normal(t[p], tx, ty, tz, normals, tangents, residual, closed)
        vx, vy, vz = vectors[p, 0], vectors[p, 1], vectors[p, 2]
        out[p, 0] = tx * vx + ty * vy + tz * vz
        out[p, 1] = nx * vx + ny * vy + nz * vz
        out[p, 2] = bx * vx + by * vy + bz * vz


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def axial_pose(coef, t, coords, weight, index, points, normals, tangents, residual, closed,
               twist, scale, out):  # pragma: no cover - compiled
    """Axial re-pose: ``out[index[p]] = P + w (A(t) + sc ((x, y) in the twisted N, B) + z T - P)``.

    ``coords[p] = (z, x, y)`` are the frame coordinates from binding, ``P =
    points[index[p]]``; ``twist`` (angles) and ``scale`` hold one value per
    row, or are empty for none.  Rows not in ``index`` are left as they are.
    A binding's ``index`` is increasing, so calls on disjoint runs of the
    rows write disjoint rows of ``out`` (the caller runs such runs on
    threads).
    """
    n = t.size
    has_twist = twist.size > 0
    has_scale = scale.size > 0
    for p in range(n):
        tt = t[p]
        cx, cy, cz, tx, ty, tz = _point_and_unit_tangent(coef, tt)
        nx, ny, nz, bx, by, bz = _frame_normal(tt, tx, ty, tz, normals, tangents, residual, closed)
        if has_twist:
            c, s = np.cos(twist[p]), np.sin(twist[p])
            nx, ny, nz, bx, by, bz = (c * nx + s * bx, c * ny + s * by, c * nz + s * bz,
                                      c * bx - s * nx, c * by - s * ny, c * bz - s * nz)
        z, x, y = coords[p, 0], coords[p, 1], coords[p, 2]
        ox, oy, oz = x * nx + y * bx, x * ny + y * by, x * nz + y * bz
        if has_scale:
            ox, oy, oz = ox * scale[p], oy * scale[p], oz * scale[p]
        r = index[p]
        w = weight[p]
        out[r, 0] = points[r, 0] + w * (cx + ox + z * tx - points[r, 0])
        out[r, 1] = points[r, 1] + w * (cy + oy + z * ty - points[r, 1])
        out[r, 2] = points[r, 2] + w * (cz + oz + z * tz - points[r, 2])



# -- wires -------------------------------------------------------------------------------
#
# A wire (`lattices.deformers.wires`) displaces each bound point by its reference and
# deformed curves at the point's parameter; several wires accumulate into running sums
# per point (`wire_blend`), added to the points at the end (`add_blend`).


@nb.njit(cache=True, boundscheck=False)
def _rotate(ax, ay, az, angle, vx, vy, vz):  # pragma: no cover - compiled
    """``v`` rotated by ``angle`` about unit ``a`` (Rodrigues)."""
    c, s = np.cos(angle), np.sin(angle)
    d = (ax * vx + ay * vy + az * vz) * (1.0 - c)
    return (vx * c + (ay * vz - az * vy) * s + ax * d,
            vy * c + (az * vx - ax * vz) * s + ay * d,
            vz * c + (ax * vy - ay * vx) * s + az * d)


@kernel(outputs=("num", "den", "top"), nogil=True, boundscheck=False)
def wire_blend(slot, t, offset, tangent, weight, scale, twist, strength, rotation,
               coef, reference, mode, exponent, num, den, top):  # pragma: no cover - compiled
    """One wire's displacements ``dP``, accumulated into a running weighted sum.

    Row ``p`` is a bound point (offset ``offset[p] = P - R(p_R)``,
    unit reference tangent ``tangent[p]``, influence ``weight[p] = F``); its
    sums live at ``slot[p]``.  ``scale`` and ``twist`` hold one value per row
    or one for all; ``strength`` multiplies ``s - 1`` and the twist.
    ``coef`` and ``reference`` are the piece coefficients of ``W`` and
    ``R``: the translation is ``F (W(p_R) - R(p_R))`` with both evaluated
    the same way, so it is exactly zero where ``W = R``.  ``mode`` 0 adds
    ``dP`` to ``num``; 1 weights it by ``|dP|^exponent`` and 2 by
    ``|F|^exponent``, kept as ``num = sum w dP / e^top``, ``den = sum w /
    e^top`` with ``top`` the largest log-weight so far, so that large
    exponents neither overflow nor underflow (a zero weight adds nothing).
    Where ``W' = 0`` (a cusp of the deformed wire) the rotation is skipped.
    A wire's slots are increasing, so calls on disjoint runs of its rows
    update disjoint slots (the caller runs such runs on threads; the wires
    of a blend follow one another).
    """
    n = t.size
    varying_scale = scale.size > 1
    varying_twist = twist.size > 1
    for p in range(n):
        ox, oy, oz = offset[p, 0], offset[p, 1], offset[p, 2]
        f = weight[p]
        s = scale[p] if varying_scale else scale[0]
        k = 1.0 + strength * (s - 1.0) * f
        qx, qy, qz = ox * k, oy * k, oz * k
        ax, ay, az = tangent[p, 0], tangent[p, 1], tangent[p, 2]
        tau = (twist[p] if varying_twist else twist[0]) * strength * f
        if tau != 0.0:
            qx, qy, qz = _rotate(ax, ay, az, tau, qx, qy, qz)
        wx, wy, wz, bx, by, bz = _point_and_unit_tangent(coef, t[p])
        hx, hy, hz, _, _, _ = _point_and_unit_tangent(reference, t[p])
        if rotation > 0.0 and bx * bx + by * by + bz * bz > 0.5:      # else W' = 0 here: no rotation
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            sine = np.sqrt(cx * cx + cy * cy + cz * cz)
            cosine = ax * bx + ay * by + az * bz
            angle = 0.0
            if sine > PARALLEL:
                cx, cy, cz = cx / sine, cy / sine, cz / sine
                angle = np.arctan2(sine, cosine)
            elif cosine < 0.0:
                # Antiparallel: a half turn about the axis perpendicular to t_R and to
                # the coordinate axis least aligned with it.
                ux, uy, uz = 0.0, 0.0, 0.0
                if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
                    ux = 1.0
                elif abs(ay) <= abs(az):
                    uy = 1.0
                else:
                    uz = 1.0
                cx, cy, cz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
                length = np.sqrt(cx * cx + cy * cy + cz * cz)
                cx, cy, cz = cx / length, cy / length, cz / length
                angle = np.pi
            angle *= rotation * f
            if angle != 0.0:
                qx, qy, qz = _rotate(cx, cy, cz, angle, qx, qy, qz)
        dx = qx - ox + f * (wx - hx)
        dy = qy - oy + f * (wy - hy)
        dz = qz - oz + f * (wz - hz)
        q = slot[p]
        if mode == 0:
            num[q, 0] += dx
            num[q, 1] += dy
            num[q, 2] += dz
            continue
        if mode == 1:
            size = np.sqrt(dx * dx + dy * dy + dz * dz)
        else:
            size = abs(f)
        if exponent == 0.0:
            log_weight = 0.0
        elif size > 0.0:
            log_weight = exponent * np.log(size)
        else:
            continue
        if log_weight > top[q]:
            shrink = np.exp(top[q] - log_weight)
            num[q, 0] *= shrink
            num[q, 1] *= shrink
            num[q, 2] *= shrink
            den[q] *= shrink
            top[q] = log_weight
        w = np.exp(log_weight - top[q])
        num[q, 0] += w * dx
        num[q, 1] += w * dy
        num[q, 2] += w * dz
        den[q] += w


@kernel(outputs=("out",), boundscheck=False)
def add_blend(rows, num, den, normalise, out):  # pragma: no cover - compiled
    """``out[rows[q]] += num[q] / den[q]`` (``num[q]`` alone unless ``normalise``; nothing where ``den[q] = 0``).

    One thread: a pass this light is bound by memory traffic.
    """
    for q in range(rows.size):
        scale = 1.0
        if normalise:
            if not den[q] > 0.0:
                continue
            scale = 1.0 / den[q]
        r = rows[q]
        out[r, 0] += num[q, 0] * scale
        out[r, 1] += num[q, 1] * scale
        out[r, 2] += num[q, 2] * scale
