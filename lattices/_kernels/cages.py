"""Cages: mean value coordinates of points with respect to a closed triangle cage.

The formulas, and the reasons for their form, are in the notes of
`lattices.deformers.cages`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import kernel

__all__ = ["ON_CAGE", "ROWS", "UNDERFLOW", "mean_value_rows"]

#: A point this close to a cage triangle (times the cage's extent) takes its barycentric coordinates on it.
ON_CAGE = 1e-14
#: A triangle whose plane passes within this (times the extent) of a point whose foot is outside the
#: triangle contributes nothing to it: the weight is of order ``t`` there, and ``t^2`` would underflow.
UNDERFLOW = 1e-150
#: Points per call when a caller splits `mean_value_rows` over Python threads
#: (`lattices.threads.thread_map`): every row visits every triangle, so a few hundred
#: rows are milliseconds of work; a constant, so that the results do not depend on the
#: thread count.
ROWS = 1 << 8


@nb.njit(cache=True, boundscheck=False)
def _ratio_atan(z):  # pragma: no cover - compiled
    """``atan(z) / z``, 1 at ``z = 0``."""
    if abs(z) < 1e-8:
        return 1.0 - z * z / 3.0
    return np.arctan(z) / z


@nb.njit(cache=True, boundscheck=False)
def _rho_e(rho, t, c, s0, s1, length, ac):  # pragma: no cover - compiled
    """``rho E``, ``E = int_{s0}^{s1} ds / ((rho^2 + s^2)(rho^2 + t^2 + s^2))``, without cancellation.

    ``|rho| >= |t|``: by ``s = |rho| tan(alpha)``, ``|rho| E = Q(s1) - Q(s0)`` with ``Q = atan(z) / t^2 +
    atan(s / c) / (c (c + |rho|))`` and ``z = t^2 R``, ``R = s / ((c + |rho|)(|rho| c + s^2))``.  Both
    differences are taken in closed form, ``atan(z1) - atan(z0) = atan((z1 - z0) / (1 + z0 z1))`` with
    ``R1 - R0 = length (|rho| c - s0 s1) / ((c + |rho|)(|rho| c + s0^2)(|rho| c + s1^2))`` (``|z| < 0.2``
    here) and ``atan(s1 / c) - atan(s0 / c) = c A(c)``, so nothing cancels but the two terms of ``Q``,
    each bounded by ``1 / rho^2``.  ``|rho| < |t|``: the partial fractions ``(A(|rho|) - A(c)) / t^2``,
    ``A(a) = int ds / (a^2 + s^2)``, cancel by at most ``t^2 / (rho^2 + s^2)``, bounded because the
    edge then passes farther than ``|t|`` from the point's foot.  ``ac`` is ``A(c)``.
    """
    r = abs(rho)
    sign = 1.0 if rho > 0 else -1.0
    if r >= abs(t):
        k = c + r
        rc = r * c
        q0, q1 = rc + s0 * s0, rc + s1 * s1
        slope = length * (rc - s0 * s1) / (k * q0 * q1) / (1.0 + t * t * t * t * s0 * s1 / (k * k * q0 * q1))
        return sign * (slope * _ratio_atan(t * t * slope) + ac / k)
    return (sign * np.arctan2(r * length, r * r + s0 * s1) - rho * ac) / (t * t)


@kernel(outputs=("out",), nogil=True, boundscheck=False)
def mean_value_rows(points, frames, geometry, faces, inverse_scale, out):  # pragma: no cover - compiled
    """Mean value coordinates of each point (rows of ``out``, ``(n, nv)``), triangle by triangle in its plane.

    ``frames (F, 12)`` and ``geometry (F, 3, 6)`` are the triangles' data
    (`lattices.deformers.cages._triangle_frames`), lengths in units of ``1 /
    inverse_scale``.  The notes of `lattices.deformers.cages` give the
    formulas.  One thread per call, without the GIL: callers run chunks
    of `ROWS` rows on Python threads, each writing its own rows (a
    ``parallel=True`` build of this loop compiles much slower).
    """
    n = points.shape[0]
    nf = faces.shape[0]
    rho = np.empty(3)
    s0 = np.empty(3)
    cs = np.empty(3)
    ac = np.empty(3)
    for p in range(n):
        row = out[p]
        row[:] = 0.0
        on_cage = False
        for f in range(nf):
            frame = frames[f]
            d0 = (points[p, 0] - frame[0]) * inverse_scale
            d1 = (points[p, 1] - frame[1]) * inverse_scale
            d2 = (points[p, 2] - frame[2]) * inverse_scale
            x = d0 * frame[3] + d1 * frame[4] + d2 * frame[5]
            y = d0 * frame[6] + d1 * frame[7] + d2 * frame[8]
            t = -(d0 * frame[9] + d1 * frame[10] + d2 * frame[11])      # height of x below the plane
            outside = 0.0                                              # max over the edges of -rho
            for k in range(3):
                g = geometry[f, k]
                dx, dy = g[0] - x, g[1] - y
                rho[k] = dx * g[3] - dy * g[2]                         # inward distance of the foot to edge k
                s0[k] = dx * g[2] + dy * g[3]
                outside = max(outside, -rho[k])
            if abs(t) <= ON_CAGE and outside <= ON_CAGE:               # on the triangle: barycentric
                # Round-off-sized coordinates are zeroed, so that a point on an edge or a vertex gets
                # the same row from every triangle it lies on (a vertex exactly that vertex).
                row[:] = 0.0
                total = 0.0
                for k in range(3):
                    b = rho[k] * geometry[f, k, 5]
                    if abs(b) > ON_CAGE:
                        row[faces[f, k]] = b
                        total += b
                for k in range(3):
                    row[faces[f, k]] /= total
                on_cage = True
                break
            if abs(t) < UNDERFLOW:
                continue
            jx, jy = 0.0, 0.0                                          # J1 = -1/2 sum_e nu_e A_e(c_e)
            inner = 0.0                                                # sum_e rho_e A_e(c_e)
            for k in range(3):
                g = geometry[f, k]
                c = np.sqrt(rho[k] * rho[k] + t * t)
                cs[k] = c
                ac[k] = np.arctan2(c * g[4], c * c + s0[k] * (s0[k] + g[4])) / c
                jx -= 0.5 * g[3] * ac[k]
                jy += 0.5 * g[2] * ac[k]
                inner += rho[k] * ac[k]
            if outside <= abs(t):
                t_j0 = inner / (2.0 * t)                               # t J0, regular kernel
            else:
                total = 0.0
                for k in range(3):
                    length = geometry[f, k, 4]
                    total += _rho_e(rho[k], t, cs[k], s0[k], s0[k] + length, length, ac[k])
                t_j0 = -0.5 * t * total                                # t J0, kernel singular at the foot
            for k in range(3):
                g = geometry[f, k]
                row[faces[f, k]] += g[5] * (rho[k] * t_j0 - t * (g[3] * jx - g[2] * jy))
        if not on_cage:
            total = 0.0
            for j in range(row.shape[0]):
                total += row[j]
            for j in range(row.shape[0]):
                row[j] /= total
