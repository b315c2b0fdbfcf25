"""The bind of tensor lattices (`lattices.backends.parallelepiped`): each point's cell and clamped parameters, in one pass.

A binding stores, per influenced point, its row and its clamped local
parameters, grouped by cell; the basis values are recomputed from the
parameters on every re-pose (`lattices._kernels.tensor_repose`), so a bind
writes a point's row and parameters, several times less than its basis
values.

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
the thread count.  Parameters are computed in float64 for float32 points
too and stored in the points' precision.

The per-point helpers (`_locate`, `_span`, `_cell_of`) are inlined into the
bind at numba's level: as calls, each point passes every array of the
lattice (several dozen arguments), which costs more than the bind's
arithmetic; inlined, the bind of 10^6 points takes about half the time, for
no longer compile.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from . import FLOATS, kernel

__all__ = ["MODES", "close_gaps", "fill_windows"]

#: Outside policies, as the kernels number them.
MODES = {"identity": 0, "clamp": 1, "fade": 2}

#: The lattice's constants the bind takes in float64 whatever the points' precision.
_LATTICE_FLOATS = {name: "float64" for name in ("origin", "inverse", "axes", "low", "high", "knots", "scale",
                                                "reciprocal")}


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
def _span(u, knots, n_knots, degree, reciprocal):  # pragma: no cover - compiled
    """Knot span ``k`` of one axis (``knots``) with ``t_k <= u < t_{k+1}`` (to round-off), clipped to the valid spans.

    The knots of these lattices are evenly spaced between the first and last
    valid span (``reciprocal`` is one over that spacing), so the span follows
    from the spacing.  A point within round-off of an inner knot may get the
    span on either side: the basis is continuous there, so its weights differ
    by round-off only.  (A search that corrects this cost more than the rest
    of the bind of a B-spline lattice.)
    """
    first, last = degree, n_knots - degree - 2
    span = first
    guess = (u - knots[first]) * reciprocal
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
            start = _span(scale[a] * x[a], knots[a], n_knots[a], degree[a], reciprocal[a]) - degree[a]
        first[a] = start
        cell = cell * spans[a] + start
    return cell


@kernel(floats=FLOATS, outputs=("inside", "index", "params", "fade", "counts"), fixed=_LATTICE_FLOATS,
        parallel=True, boundscheck=False)
def fill_windows(points, origin, inverse, axes, low, high, tol, mode, falloff, knots, n_knots, degree, scale,
                 reciprocal, spans, window, inside, index, params, fade, counts):  # pragma: no cover - compiled
    """The bind in one pass: window ``w``'s influenced points, sorted by cell, from place ``w * window`` on.

    A window holds points ``w * window`` up to ``(w + 1) * window``; its
    task locates each once, keeps the parameters, fades and cells in its
    own buffers (in cache), counts the points per cell into ``counts[w]``
    and then writes the rows, parameters and fades in cell order (points in
    increasing order within a cell).  One-cell lattices write straight
    away.  `close_gaps` then moves the windows together when some points
    are not influenced.  ``params`` is ``(d, n)``; ``fade`` is empty unless
    ``mode`` is fade.  The lattice's constants are float64 whatever the
    points' precision.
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


@kernel(floats=FLOATS, outputs=("index", "params", "fade"), boundscheck=False)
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
