"""Parametric curves, closest points and rotation-minimising frames.

Three curve types share one interface (`Curve`): `Polyline`, centripetal
`CatmullRom` and `BSplineCurve`.  Each is piecewise polynomial: ``m`` pieces
of equal parameter length on ``t in [0, 1]`` (piece ``i`` covers
``[i/m, (i+1)/m]``), stored as power-basis coefficients in the piece's local
parameter, so evaluation and derivatives are one vectorised Horner pass.
Closed curves wrap ``t`` modulo 1; open curves refuse ``t`` outside [0, 1].

* ``evaluate(t)``, ``tangent(t)`` (the derivative ``dC/dt``, not unit) and
  ``unit_tangent(t)``;
* ``length``, ``arclength(t)`` and ``t_from_arclength(s)`` (Gauss-Legendre
  on each sample interval, inverted by Newton);
* ``closest(points)``: libigl's ``point_mesh_squared_distance`` against a
  polyline sampling (edges as the element list), safeguarded Newton steps on
  the true curve, then Newton again from every chord whose deviation bound
  (``chord_deviation``) lets it hold a closer point, so the answer is global;
* ``frames(t)``: rotation-minimising frames by the double-reflection method,
  computed once on the dense sampling and interpolated.

References
----------
.. [1] W. Wang, B. Juttler, D. Zheng, Y. Liu, "Computation of rotation
   minimizing frames", ACM Transactions on Graphics 27(1), 2008.
.. [2] C. Yuksel, S. Schaefer, J. Keyser, "Parameterization and applications
   of Catmull-Rom curves", Computer-Aided Design 43(7):747-755, 2011.
.. [3] L. Piegl, W. Tiller, *The NURBS Book*, 2nd ed., Springer, 1997.
"""

from __future__ import annotations

import abc

import numpy as np

from ..arrays import read_only
from ..declared import Declared, Param
from ..errors import DegenerateError, InputError, as_array, as_count, as_points, as_positive, check_choice
from .bases import bspline_basis, clamped_knots

__all__ = ["Curve", "Polyline", "CatmullRom", "BSplineCurve", "RotationMinimisingFrames", "CURVE_KINDS",
           "curve_of_kind", "principal_axis", "principal_axis_curve"]

#: Consecutive points closer than this fraction of the curve's extent are coincident.
COINCIDENT = 1e-12
#: Parameters this far outside [0, 1] still count as on an open curve.
PARAMETER_TOLERANCE = 1e-12
#: Most Newton steps of `Curve.closest` after the polyline search.
NEWTON_STEPS = 12
#: Newton stops for a point once its step is below this fraction of a sample gap.
CONVERGED = 1e-12
#: Search chords are made short enough that their a-priori deviation from the curve
#: is at most this fraction of the curve's extent (see `Curve.search_per_piece`).
SEARCH_DEVIATION = 1e-2
#: Most search samples per piece, whatever the deviation.
MAX_SEARCH_SAMPLES = 64
#: Sub-samples per search chord at which the chord's deviation from the curve is measured.
DEVIATION_SAMPLES = 32
#: Relative inflation of the measured chord deviations, against rounding.
DEVIATION_SAFETY = 1e-6
#: Chords per leaf of the tree that the candidate search of `Curve.closest` walks.
LEAF_CHORDS = 4
#: Samples per curve piece on which rotation-minimising frames are transported.
FRAME_SAMPLES = 16
#: Grid cells per culling band of `Curve.closest_within` (finer: tighter cull, bigger grid).
GRID_CELLS_PER_BAND = 6
#: Most cells of a `Curve.closest_within` culling grid (coarser cells beyond).
GRID_MAX_CELLS = 1 << 22
#: Gauss-Legendre nodes per sample interval for arc length.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(5)


def _horner(coef, u, order=0):
    """Value (or ``order``-th ``u``-derivative) of per-row polynomials.

    ``coef`` is ``(n, p+1, 3)`` (rows gathered per point) and ``u`` is ``(n,)``.
    """
    degree = coef.shape[1] - 1
    if order:
        k = np.arange(degree + 1)
        factor = np.ones(degree + 1)
        for j in range(order):
            factor = factor * (k - j)
        coef = (coef * factor[None, :, None])[:, order:]
        degree -= order
        if degree < 0:
            return np.zeros((u.shape[0], 3))
    out = coef[:, degree].copy()
    for k in range(degree - 1, -1, -1):
        out *= u[:, None]
        out += coef[:, k]
    return out


def _cross(a, b):
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


class Curve(Declared, abc.ABC):
    """A piecewise polynomial curve on ``t in [0, 1]`` (see the module notes).

    Subclasses declare their parameters (`lattices.declared`), set
    ``self.closed``, ``self.control_points`` and the piece coefficients
    through ``_setup(coefficients)``.  A curve is immutable once built; the
    search structures and frame field it builds on first use live in its
    cache (`Declared._cache`).
    """

    #: Dense samples per piece for arc length.
    samples_per_piece: int = 4
    #: Fewest samples per piece of the polyline that `closest` searches before Newton.
    search_samples_per_piece: int = 2

    def _setup(self, coefficients: np.ndarray, scale: float):
        self._coef = read_only(coefficients, dtype=np.float64)
        self.n_pieces = coefficients.shape[0]
        self.degree = coefficients.shape[1] - 1
        q = self.samples_per_piece
        count = self.n_pieces * q
        self._dense_t = read_only(np.arange(count + (0 if self.closed else 1)) / count)
        dense = self.evaluate(self._dense_t)
        speed = np.linalg.norm(self.tangent(self._dense_t), axis=1)
        self._dense = read_only(dense, dtype=np.float64)
        # Enough search samples per piece that the a-priori chord deviation bound
        # h^2 / 8 max|C''(u)| (chord span h in u) is at most SEARCH_DEVIATION of the extent.
        k = np.arange(self.degree + 1)
        second = float((np.linalg.norm(self._coef, axis=2) * (k * (k - 1))[None, :]).sum(axis=1).max())
        target = SEARCH_DEVIATION * max(float(np.ptp(dense, axis=0).max()), 1e-300)
        needed = int(np.ceil(np.sqrt(second / (8.0 * target)))) if second > 0 else 1
        self.search_per_piece = int(min(max(self.search_samples_per_piece, needed), MAX_SEARCH_SAMPLES))
        search = self.n_pieces * self.search_per_piece
        self._search_t = read_only(np.arange(search + (0 if self.closed else 1)) / search)
        self._search = self._dense if search == count else read_only(self.evaluate(self._search_t), dtype=np.float64)
        first = np.arange(search)
        self._edges = np.c_[first, (first + 1) % self._search_t.size].astype(np.int64)
        self._edges.flags.writeable = False
        # Arc length at the dense samples (Gauss-Legendre on each interval).
        ends = np.r_[self._dense_t, 1.0] if self.closed else self._dense_t
        pieces = self._interval_lengths(ends[:-1], ends[1:])
        self._dense_s = read_only(np.r_[0.0, np.cumsum(pieces)], dtype=np.float64)
        self.length = float(self._dense_s[-1])
        if not self.length > COINCIDENT * max(scale, 1e-300) or not np.isfinite(self.length):
            raise DegenerateError(f"`control_points` describe a curve of zero length (length {self.length:.3g})")
        if speed.min() <= COINCIDENT * self.length:
            bad = int(np.argmin(speed))
            raise DegenerateError(f"`control_points` give a curve with a zero tangent (a cusp) at "
                                  f"t = {self._dense_t[bad]:.6g}; move coincident control points apart")

    # -- parameters --------------------------------------------------------------
    def _parameters(self, t, name="t"):
        t = as_array(t, name, allow_empty=True).reshape(-1)
        if self.closed:
            return t - np.floor(t)
        if t.size and (t.min() < -PARAMETER_TOLERANCE or t.max() > 1 + PARAMETER_TOLERANCE):
            bad = t[(t < 0) | (t > 1)][0]
            raise InputError(f"`{name}` must lie in [0, 1] on an open curve, got {bad}")
        return np.clip(t, 0.0, 1.0)

    def _locate(self, t):
        """Piece index and local parameter ``u in [0, 1]`` of parameters ``t`` in [0, 1]."""
        scaled = t * self.n_pieces
        piece = np.minimum(scaled.astype(np.int64), self.n_pieces - 1)
        return piece, scaled - piece

    def _eval(self, piece, u, order=0):
        return _horner(self._coef[piece], u, order) * float(self.n_pieces) ** order

    # -- evaluation ----------------------------------------------------------------
    def evaluate(self, t, derivative: int = 0) -> np.ndarray:
        """Points ``C(t)`` (or the ``derivative``-th derivative w.r.t. ``t``).

        Parameters
        ----------
        t : (n,) float
            Parameters in [0, 1] (any real value on a closed curve, wrapped).
        derivative : int
            0 for points, 1 for ``dC/dt``, 2 for ``d2C/dt2`` ...

        Returns
        -------
        (n, 3) float
        """
        t = self._parameters(t)
        return self._eval(*self._locate(t), int(derivative))

    def tangent(self, t) -> np.ndarray:
        """``dC/dt``, the derivative with respect to the parameter (not unit length), ``(n, 3)``."""
        return self.evaluate(t, 1)

    def unit_tangent(self, t) -> np.ndarray:
        """``dC/dt / |dC/dt|``, ``(n, 3)``."""
        d = self.tangent(t)
        return d / np.linalg.norm(d, axis=1)[:, None]

    # -- arc length ------------------------------------------------------------------
    def _interval_lengths(self, a, b):
        """Arc length of ``C`` over ``[a, b]`` (both in [0, 1]), 5-point Gauss-Legendre."""
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        total = np.zeros(a.shape[0])
        for node, weight in zip(_GL_NODES, _GL_WEIGHTS):
            x = np.clip(mid + half * node, 0.0, 1.0)
            total += weight * np.linalg.norm(self._eval(*self._locate(x), 1), axis=1)
        return total * half

    def _arclength(self, t):
        count = self._dense_s.size - 1
        j = np.minimum((t * count).astype(np.int64), count - 1)
        return self._dense_s[j] + self._interval_lengths(j / count, t)

    def arclength(self, t) -> np.ndarray:
        """Arc length from ``C(0)`` to ``C(t)``, ``(n,)`` (``t`` wrapped on closed curves)."""
        return self._arclength(self._parameters(t))

    def t_from_arclength(self, s) -> np.ndarray:
        """Parameters at arc lengths ``s`` from ``C(0)``: the arc-length reparameterisation.

        Parameters
        ----------
        s : (n,) float
            Arc lengths in ``[0, length]`` (wrapped modulo ``length`` on closed curves).

        Returns
        -------
        (n,) float
            ``t`` in [0, 1] with ``arclength(t) = s`` (to about 1e-12 relative).

        Examples
        --------
        >>> import lattices
        >>> line = lattices.Polyline([[0, 0, 0], [1, 0, 0], [3, 0, 0]])
        >>> line.t_from_arclength([1.0, 2.0]).tolist()
        [0.5, 0.75]
        """
        s = as_array(s, "s", allow_empty=True).reshape(-1)
        if self.closed:
            s = s - np.floor(s / self.length) * self.length
        elif s.size and (s.min() < -PARAMETER_TOLERANCE * self.length
                         or s.max() > self.length * (1 + PARAMETER_TOLERANCE)):
            raise InputError(f"`s` must lie in [0, length = {self.length:.6g}] on an open curve")
        s = np.clip(s, 0.0, self.length)
        grid = np.r_[self._dense_t, 1.0] if self.closed else self._dense_t
        t = np.interp(s, self._dense_s, grid)
        for _ in range(3):
            speed = np.linalg.norm(self._eval(*self._locate(t), 1), axis=1)
            t = np.clip(t - (self._arclength(t) - s) / speed, 0.0, 1.0)
        return t

    # -- closest points ----------------------------------------------------------------
    def closest(self, points):
        """Closest points on the curve to many points at once.

        Three passes, each compiled, over the points:

        1. A polyline sampling of the curve (``search_per_piece`` vertices
           per piece, at least ``search_samples_per_piece``, more where the
           pieces bend: see `SEARCH_DEVIATION`) is searched with libigl's AABB tree
           (``igl.point_mesh_squared_distance`` with the sample edges as
           elements): ``d0``, the distance to the nearest chord.
        2. From the foot on that chord, at most `NEWTON_STEPS` safeguarded
           Newton steps on ``f(t) = |C(t) - p|^2 / 2`` (kept within one piece
           of the start, clamped to [0, 1] on open curves, wrapped on closed
           ones; the parameter of least distance seen is kept, the start
           included, so a step that does not lower the distance is refused).
        3. The candidate search.  Over the parameter span of chord ``j`` the
           curve is within ``delta_j`` of the chord (``C(t)`` against the
           chord point at the same fraction; see `chord_deviation`).  So the
           distance found in pass 2 is at most ``d0 + delta`` (``delta = max
           delta_j``), and a chord can hold a closer curve point only if
           ``dist(p, chord_j) - delta_j`` is at most the current distance.
           Every such chord is found (blocks of consecutive chords inside
           bounding balls are skipped when the whole ball is too far, all
           others are tested one by one) and Newton runs again from the foot
           on it; the closest result wins, ties to the lowest ``t``.

        The answer is therefore the global closest point up to the Newton
        tolerance: no chord that could hold a closer point is left out, and
        the distance is never larger than ``|p - C(t0)|`` at the foot
        parameter ``t0`` of any chord tried.  It is a local minimum of ``f``
        reached from the chord that holds the global one; when two branches
        are equally close (``p`` on the medial set) either may be returned,
        at equal distance.  A `Polyline` is its own sampling, so pass 1 is
        exact and the others are skipped.

        Parameters
        ----------
        points : (n, 3) float
            Query points (never modified).

        Returns
        -------
        t : (n,) float
            Parameters of the closest points.
        closest_points : (n, 3) float
            ``C(t)``.
        distances : (n,) float
            ``|points - C(t)|``.

        Examples
        --------
        >>> import lattices
        >>> line = lattices.Polyline([[0, 0, 0], [2, 0, 0]])
        >>> t, c, d = line.closest([[1.0, 1.0, 0.0], [3.0, 0.0, 0.0]])
        >>> t.tolist(), d.tolist()
        ([0.5, 1.0], [1.0, 1.0])
        """
        points = as_points(points, "points")
        squared, t, foot, edge = self._search_closest(points)
        if self.degree <= 1:          # the sampling is the curve itself
            return t, foot, np.sqrt(squared)
        return self._refine_closest(points, t, edge)

    def closest_within(self, points, reach: float):
        """`closest` for the points that can lie within ``reach`` of the curve only.

        A grid of cells marked around the search polyline drops most far
        points first (`_near_cells`, conservative); the libigl pass of
        `closest` runs on the rest, and a point whose distance to the search
        polyline is at least ``reach`` plus the largest `chord_deviation` is
        farther than ``reach`` from the curve and is dropped before the
        Newton passes.  What is kept may still lie
        a little beyond ``reach``: compare ``distances`` with it.  Unlike
        `closest`, the candidate search runs on a `Polyline` too, so that
        points equally close to several parts of the curve (squared
        distances within ``TIE`` of each other, relative) get the least
        parameter.

        Parameters
        ----------
        points : (n, 3) float
            Query points (never modified).
        reach : float
            Distance of interest (> 0).

        Returns
        -------
        index : (k,) int
            Rows of ``points`` kept, increasing.
        t, closest_points, distances : (k,) float, (k, 3) float, (k,) float
            As `closest` returns them, for the kept rows.

        Examples
        --------
        >>> import lattices
        >>> line = lattices.Polyline([[0, 0, 0], [2, 0, 0]])
        >>> index, t, c, d = line.closest_within([[1.0, 1.0, 0.0], [1.0, 3.0, 0.0]], reach=2.0)
        >>> index.tolist(), t.tolist(), d.tolist()
        ([0], [0.5], [1.0])
        """
        return self._closest_within(as_points(points, "points"), as_positive(reach, "reach"))

    def _closest_within(self, points, reach):
        """`closest_within` on validated points (a C-ordered float64 ``(n, 3)`` array)."""
        deviation = float(self.chord_deviation.max()) if self.degree > 1 else 0.0
        cull = float(reach) + deviation + 1e-9 * self.length
        near = np.flatnonzero(self._near_cells(cull, points))
        squared, t, foot, edge = self._search_closest(points[near])
        keep = squared < cull * cull
        index = near[keep]
        return (index, *self._refine_closest(points[index], t[keep], edge[keep]))

    def _near_cells(self, band, points):
        """Which ``points`` lie in grid cells that come within ``band`` of the search polyline.

        A conservative pre-cull for `closest_within` (no point within
        ``band`` of the polyline is dropped): cells of about ``band /
        GRID_CELLS_PER_BAND`` are marked around samples of the chords
        (spaced at most one cell apart) wherever a cell box can come within
        ``band + cell / 2`` of the sample's cell box, so a point's cell is
        one integer lookup.
        """
        grids = self._cache.setdefault("grids", {})
        grid = grids.get(band)
        if grid is None:
            grid = grids[band] = self._cell_grid(band)
        from .._kernels.curves import lookup_cells

        low, cell, shape, occupied = grid
        out = np.empty(points.shape[0], dtype=bool)
        lookup_cells(points, low, 1.0 / cell, shape, occupied, out)
        return out

    def _cell_grid(self, band):
        chords = self._search[self._edges]
        cell = band / GRID_CELLS_PER_BAND
        low = chords.reshape(-1, 3).min(axis=0) - band - cell
        high = chords.reshape(-1, 3).max(axis=0) + band + cell
        cells = float(np.prod(np.ceil((high - low) / cell)))
        if cells > GRID_MAX_CELLS:
            cell *= (cells / GRID_MAX_CELLS) ** (1.0 / 3.0)
        shape = np.ceil((high - low) / cell).astype(np.int64) + 1
        length = np.linalg.norm(chords[:, 1] - chords[:, 0], axis=1)
        count = np.ceil(length / cell).astype(np.int64) + 1
        chord = np.repeat(np.arange(chords.shape[0]), count)
        fraction = (np.arange(chord.size) - np.repeat(np.cumsum(count) - count, count)) / np.repeat(count - 1, count)
        samples = chords[chord, 0] + fraction[:, None] * (chords[chord, 1] - chords[chord, 0])
        seeds = np.unique(np.floor((samples - low) / cell).astype(np.int64), axis=0)
        # Cell offsets whose boxes come within band + cell / 2 of the seed cell's box.
        k = int(np.ceil((band + 0.5 * cell) / cell)) + 1
        axis = np.arange(-k, k + 1)
        offsets = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
        gap = np.maximum(np.abs(offsets) - 1, 0) * cell
        offsets = offsets[np.sqrt((gap * gap).sum(axis=1)) <= band + 0.5 * cell]
        marked = (seeds[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        marked = marked[np.all((marked >= 0) & (marked < shape), axis=1)]
        occupied = np.zeros(int(np.prod(shape)), dtype=bool)
        occupied[(marked[:, 0] * shape[1] + marked[:, 1]) * shape[2] + marked[:, 2]] = True
        return low, cell, shape, read_only(occupied, copy=False)

    @property
    def chord_deviation(self) -> np.ndarray:
        """Bound ``delta_j`` on the distance between the curve and each search chord, ``(m,)``.

        Chord ``j`` joins the search vertices at ``t_j`` and ``t_{j+1}``;
        ``L_j(t)`` is the chord point at the same fraction of the span.  The
        error ``e = C - L_j`` is a polynomial with ``e'' = C''``, so between
        `DEVIATION_SAMPLES` evenly spaced sub-samples (spacing ``h`` in the
        piece parameter ``u``) ``|e|`` exceeds the larger of its two sample
        values by at most ``h^2 / 8 max |C''(u)|`` (linear interpolation
        error; the interpolant of ``e`` is bounded by its end values), and
        ``max |C''(u)| <= sum_k k (k - 1) |c_k|`` on ``u in [0, 1]`` for the
        power-basis coefficients ``c_k`` of the piece.  The bound is the
        largest sample value plus that term, inflated by `DEVIATION_SAFETY`
        (relative) and ``1e-12`` of the curve's extent against rounding.
        Every curve point over the span is within ``delta_j`` of chord ``j``
        and every chord point within ``delta_j`` of the curve.  Read-only.
        """
        return self._candidate_search()[2]

    def _candidate_search(self):
        """Chords, their start parameters, deviations and blocks for `closest` (computed once)."""
        cached = self._cache.get("candidates")
        if cached is not None:
            return cached
        per_piece = self.search_per_piece
        chords = self._search[self._edges]                       # (m, 2, 3)
        count = chords.shape[0]
        chord = np.arange(count)
        fraction = np.arange(DEVIATION_SAMPLES + 1) / DEVIATION_SAMPLES
        piece = np.repeat(chord // per_piece, fraction.size)
        u = ((chord % per_piece)[:, None] + fraction[None, :]).reshape(-1) / per_piece
        curve = _horner(self._coef[piece], u).reshape(count, fraction.size, 3)
        line = chords[:, :1] + fraction[None, :, None] * (chords[:, 1:] - chords[:, :1])
        sampled = np.linalg.norm(curve - line, axis=2).max(axis=1)
        k = np.arange(self.degree + 1)
        second = (np.linalg.norm(self._coef, axis=2) * (k * (k - 1))[None, :]).sum(axis=1)
        h = 1.0 / (per_piece * DEVIATION_SAMPLES)
        extent = self.length + float(np.abs(self._search).max())
        deviation = (sampled + h * h / 8.0 * second[chord // per_piece]) * (1.0 + DEVIATION_SAFETY) + 1e-12 * extent
        # A binary tree over runs of consecutive chords, each node with a ball holding
        # its chords and, grown by their deviation, the curve over their spans.
        ranges = [np.arange(0, count, LEAF_CHORDS)]
        ranges[0] = np.c_[ranges[0], np.minimum(ranges[0] + LEAF_CHORDS, count)]
        while ranges[-1].shape[0] > 1:
            below = ranges[-1]
            pairs = np.arange(0, below.shape[0], 2)
            last = np.minimum(pairs + 1, below.shape[0] - 1)
            ranges.append(np.c_[below[pairs, 0], below[last, 1]])
        ranges = ranges[::-1]                                    # root first
        offsets = np.cumsum([0] + [r.shape[0] for r in ranges])
        span = np.vstack(ranges).astype(np.int64)
        child = np.full((span.shape[0], 2), -1, dtype=np.int64)
        for level in range(len(ranges) - 1):
            size = ranges[level + 1].shape[0]
            for i in range(ranges[level].shape[0]):
                for c in range(2):
                    if 2 * i + c < size:
                        child[offsets[level] + i, c] = offsets[level + 1] + 2 * i + c
        center = np.empty((span.shape[0], 3))
        reach = np.empty(span.shape[0])
        for k, (lo, hi) in enumerate(span):
            ends = chords[lo:hi].reshape(-1, 3)
            center[k] = 0.5 * (ends.min(axis=0) + ends.max(axis=0))
            reach[k] = np.linalg.norm(ends - center[k], axis=1).max() + deviation[lo:hi].max() + 1e-12 * extent
        cached = self._cache["candidates"] = tuple(read_only(array) for array in (
            chords, self._search_t[:count], deviation, center, reach, span[:, 0], span[:, 1], child))
        return cached

    def _search_closest(self, points):
        """Squared distances, curve parameters, feet and chord indices on the search polyline (libigl)."""
        import igl

        from .._kernels.curves import edge_parameters

        vertices = self._search
        squared, edge, foot = igl.point_mesh_squared_distance(points, vertices, self._edges)
        t = np.empty(points.shape[0])
        edge_parameters(vertices, self._search_t, np.ascontiguousarray(edge, dtype=np.int64),
                        np.ascontiguousarray(foot, dtype=np.float64), self.closed, t)
        return squared, t, foot, edge

    def _refine_closest(self, points, start, edge=None):
        """``(t, C(t), |points - C(t)|)``: Newton from ``start``, then the candidate search of `closest`.

        ``edge`` (optional) is the search chord ``start`` lies on; the search
        does not start Newton from it again.  Both passes are per point: runs
        of ``ROWS`` points (`lattices._kernels.curves.ROWS`, a constant) go
        through `thread_map`, each writing its own rows, so the bits do not
        depend on the thread count.
        """
        from .._kernels import curves as kernels
        from ..threads import thread_map

        n = points.shape[0]
        step = 1.0 / (self.n_pieces * self.search_per_piece)
        window = max(2 * step, 1.0 / self.n_pieces)
        steps = NEWTON_STEPS if self.degree > 1 else 0
        points = np.ascontiguousarray(points)
        start = np.ascontiguousarray(start)
        skip = np.full(n, -1, dtype=np.int64) if edge is None else np.ascontiguousarray(edge, dtype=np.int64)
        search = self._candidate_search()
        t, closest, distance = np.empty(n), np.empty((n, 3)), np.empty(n)

        def run(rows):
            kernels.refine_closest(points[rows], start[rows], self._coef, self.closed, window, steps,
                                   CONVERGED * step, t[rows], closest[rows], distance[rows])
            kernels.closest_candidates(points[rows], skip[rows], *search, self._coef, self.closed, step, window,
                                       steps, CONVERGED * step, t[rows], closest[rows], distance[rows])

        size = kernels.ROWS
        thread_map(run, [slice(begin, min(n, begin + size)) for begin in range(0, max(n, 1), size)])
        return t, closest, distance

    # -- frames --------------------------------------------------------------------------
    def frames(self, t) -> np.ndarray:
        """Rotation-minimising frames at ``t``: ``(n, 3, 3)``, rows tangent, normal, binormal.

        Uses a frame field built once per curve with the default initial
        normal and no twist; build a `RotationMinimisingFrames` for others.
        """
        field = self._cache.get("frames")
        if field is None:
            field = self._cache["frames"] = RotationMinimisingFrames(self)
        return field(t)

    def with_control_points(self, control_points) -> "Curve":
        """A curve of the same type and options through other control points."""
        return self._like(control_points)

    def coefficients_for(self, control_points, name: str = "control_points") -> np.ndarray:
        """Piece coefficients of `with_control_points` without building the curve.

        For callers that only evaluate the moved curve at known parameters
        (a wire's deformed curve on every deform): the control points are
        checked for shape, finiteness and coincident neighbours, but not for
        cusps, and no arc length or search structure is made.

        Parameters
        ----------
        control_points : (m, 3) float
            As many as this curve has.
        name : str
            The argument's name in error messages.

        Returns
        -------
        (pieces, degree + 1, 3) float
            Power-basis coefficients per piece, as this curve stores them.
        """
        return self._coefficients(self.check_control_points(control_points, name))

    def check_control_points(self, control_points, name: str = "control_points") -> np.ndarray:
        """Control points for `with_control_points`, checked: as many as this curve's, finite, no coincident neighbours.

        Parameters
        ----------
        control_points : (m, 3) float
        name : str
            The argument's name in error messages.

        Returns
        -------
        (m, 3) float
            A new float64 array.

        Raises
        ------
        InputError
            A wrong shape or a non-finite value.
        DegenerateError
            Coincident consecutive points, or all points the same.
        """
        points = as_array(control_points, name, shape=self.control_points.shape)
        _check_distinct(points, self.closed, name)
        return points

    @abc.abstractmethod
    def _coefficients(self, points) -> np.ndarray:
        ...

    def _like(self, control_points) -> "Curve":
        options = {name: value for name, value in self.to_params().items() if name != "control_points"}
        return type(self)(control_points, **options)


def _check_distinct(points, closed, name):
    step = np.diff(np.vstack([points, points[:1]]) if closed else points, axis=0)
    extent = float(np.ptp(points, axis=0).max())
    gap = np.linalg.norm(step, axis=1)
    if extent == 0 or gap.max() == 0:
        raise DegenerateError(f"`{name}` are all the same point: the curve has zero length")
    bad = np.flatnonzero(gap <= COINCIDENT * extent)
    if bad.size:
        i = int(bad[0])
        j = (i + 1) % points.shape[0]
        raise DegenerateError(f"`{name}` has coincident consecutive points {i} and {j} ({points[i].tolist()})")
    return extent


def _as_flag(value, name):
    """A bool argument (a NumPy bool too), checked."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"`{name}` must be True or False, got {value!r}")
    return bool(value)


def _spline_degree(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= int(value) <= 5:
        raise InputError(f"`{name}` must be an integer from 1 to 5, got {value!r}")
    return int(value)


#: The parameters every curve type shares (after its control points).
_CLOSED = Param("closed", "flag", False, check=_as_flag, doc="the curve closes on itself")


def _curve_points(points, name, closed, minimum):
    points = as_points(points, name)
    if points.shape[0] < minimum:
        raise InputError(f"`{name}` must hold at least {minimum} points for a{' closed' if closed else 'n open'} "
                         f"curve, got {points.shape[0]}")
    return points, _check_distinct(points, bool(closed), name)


class Polyline(Curve):
    """A polyline through ``control_points``; vertex ``i`` sits at ``t = i / m`` (``m`` segments).

    Parameters
    ----------
    control_points : (n, 3) float
        Vertices, ``n >= 2`` (``n >= 3`` when closed), no two consecutive equal.
    closed : bool
        Join the last vertex to the first.

    Notes
    -----
    The parameter is uniform per segment, not arc length (use
    `t_from_arclength` for that), so moving vertices keeps ``t`` attached to
    the same segment.  ``tangent`` is constant on each segment and takes the
    value of the segment that starts at a vertex.

    Examples
    --------
    >>> import lattices
    >>> line = lattices.Polyline([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    >>> line.evaluate([0.25, 0.75]).tolist(), round(line.length, 12)
    ([[0.5, 0.0, 0.0], [1.0, 0.5, 0.0]], 2.0)
    """

    parameters = (Param("control_points", "points", check=as_points, formerly=("points",),
                        doc="the vertices, in order"), _CLOSED)
    samples_per_piece = 1
    search_samples_per_piece = 1

    def __init__(self, control_points, closed: bool = False):
        points, extent = _curve_points(control_points, "control_points", closed, 3 if closed else 2)
        self.closed = closed
        self.control_points = read_only(points, dtype=np.float64)
        self._setup(self._coefficients(points), extent)

    def _coefficients(self, points):
        ends = np.vstack([points, points[:1]]) if self.closed else points
        return np.stack([ends[:-1], ends[1:] - ends[:-1]], axis=1)


class CatmullRom(Curve):
    """A centripetal Catmull-Rom spline through ``control_points``.

    Segment ``i`` runs from ``P_i`` to ``P_{i+1}`` for ``t`` in
    ``[i/m, (i+1)/m]``; inside it the curve is the cubic with the
    centripetal (alpha = 1/2) knot spacing ``t_{j+1} - t_j = |P_{j+1} - P_j|^(1/2)``,
    written as the cubic Hermite segment with end derivatives (w.r.t. the
    knot parameter)::

        m_1 = (P_1 - P_0)/(t_1 - t_0) - (P_2 - P_0)/(t_2 - t_0) + (P_2 - P_1)/(t_2 - t_1)

    and symmetrically ``m_2`` (Yuksel et al. 2011).  It has no cusps or
    self-intersections within a segment.  Open curves use the phantom end
    points ``2 P_0 - P_1`` and ``2 P_{n-1} - P_{n-2}``.

    Parameters
    ----------
    control_points : (n, 3) float
        Points to interpolate, ``n >= 2`` (``n >= 3`` when closed).
    closed : bool
        A closed loop through all points.

    References
    ----------
    .. [1] C. Yuksel, S. Schaefer, J. Keyser, "Parameterization and
       applications of Catmull-Rom curves", Computer-Aided Design 43(7), 2011.

    Examples
    --------
    >>> import lattices
    >>> c = lattices.CatmullRom([[0, 0, 0], [1, 1, 0], [2, 0, 0]])
    >>> c.evaluate([0.0, 0.5, 1.0]).tolist()
    [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 0.0, 0.0]]
    """

    parameters = (Param("control_points", "points", check=as_points, formerly=("points",),
                        doc="the points the curve interpolates, in order"), _CLOSED)

    def __init__(self, control_points, closed: bool = False):
        points, extent = _curve_points(control_points, "control_points", closed, 3 if closed else 2)
        self.closed = closed
        self.control_points = read_only(points, dtype=np.float64)
        self._setup(self._coefficients(points), extent)

    def _coefficients(self, points):
        if self.closed:
            ext = np.vstack([points[-1:], points, points[:2]])
        else:
            ext = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
        p0, p1, p2, p3 = ext[:-3], ext[1:-2], ext[2:-1], ext[3:]
        d01, d12, d23 = (np.linalg.norm(b - a, axis=1) ** 0.5 for a, b in ((p0, p1), (p1, p2), (p2, p3)))
        d01, d12, d23 = d01[:, None], d12[:, None], d23[:, None]
        m1 = (p1 - p0) / d01 - (p2 - p0) / (d01 + d12) + (p2 - p1) / d12
        m2 = (p2 - p1) / d12 - (p3 - p1) / (d12 + d23) + (p3 - p2) / d23
        m1, m2 = m1 * d12, m2 * d12
        # Hermite -> power basis in the local parameter u.
        return np.stack([p1, m1, 3 * (p2 - p1) - 2 * m1 - m2, 2 * (p1 - p2) + m1 + m2], axis=1)


class BSplineCurve(Curve):
    """A B-spline curve of ``degree`` with uniform knots.

    Open curves use clamped (open uniform) knots, so they interpolate the
    first and last control points; closed curves are periodic (uniform knots,
    the first ``degree`` control points repeated).  Each knot span is one
    piece of equal parameter length.

    Parameters
    ----------
    control_points : (n, 3) float
        Control polygon; ``n >= degree + 1``, no two consecutive equal.
    degree : int
        1 to 5.
    closed : bool
        A periodic closed curve.

    References
    ----------
    .. [1] L. Piegl, W. Tiller, *The NURBS Book*, 2nd ed., Springer, 1997
       (Cox-de Boor evaluation, algorithm A2.2).

    Examples
    --------
    >>> import lattices
    >>> c = lattices.BSplineCurve([[0, 0, 0], [1, 2, 0], [3, 2, 0], [4, 0, 0]])
    >>> c.evaluate([0.0, 0.5, 1.0]).tolist()
    [[0.0, 0.0, 0.0], [2.0, 1.5, 0.0], [4.0, 0.0, 0.0]]
    """

    parameters = (Param("control_points", "points", check=as_points, doc="the control polygon"),
                  Param("degree", "count", 3, check=_spline_degree, doc="the spline degree, 1 to 5"), _CLOSED)

    def __init__(self, control_points, degree: int = 3, closed: bool = False):
        points, extent = _curve_points(control_points, "control_points", closed, max(degree + 1, 3 if closed else 2))
        self.closed = closed
        self.control_points = read_only(points, dtype=np.float64)
        self.degree = degree
        self._setup(self._coefficients(points), extent)

    def _coefficients(self, points):
        p = self.degree
        n = points.shape[0]
        if self.closed:
            knots = np.arange(n + 2 * p + 1, dtype=np.float64)
            controls = np.vstack([points, points[:p]])
            spans = np.arange(n) + p
        else:
            knots = clamped_knots(n, p)
            controls = points
            spans = np.arange(p, n)
        # Power-basis coefficients of every span: the Taylor expansion at the span's
        # start, c_k = h^k / k! * d^k C / dx^k (h the span width in knot units).
        low, width = knots[spans], knots[spans + 1] - knots[spans]
        coef = np.empty((spans.size, p + 1, 3))
        factorial = 1.0
        for k in range(p + 1):
            factorial *= max(k, 1)
            start, values = bspline_basis(knots, p, low, derivative=k, span=spans)
            index = start[:, None] + np.arange(p + 1)
            coef[:, k] = np.einsum("ij,ijk->ik", values, controls[index]) * (width ** k / factorial)[:, None]
        return coef


#: The curve types a builder can put through points, by name (`curve_of_kind`).
CURVE_KINDS = ("catmull_rom", "bspline", "polyline")


def curve_of_kind(points, kind: str = "catmull_rom", closed: bool = False) -> Curve:
    """A curve of ``kind`` through (or, for ``"bspline"``, controlled by) ``points``.

    Parameters
    ----------
    points : (n, 3) float
        The control points, in order.
    kind : {"catmull_rom", "bspline", "polyline"}
        `CatmullRom` (interpolating), `BSplineCurve` of degree ``min(3, n - 1)``
        (approximating) or `Polyline`.
    closed : bool

    Returns
    -------
    Curve
    """
    kind = check_choice(kind, "kind", CURVE_KINDS)
    if kind == "catmull_rom":
        return CatmullRom(points, closed=closed)
    if kind == "bspline":
        return BSplineCurve(points, degree=min(3, np.shape(points)[0] - 1), closed=closed)
    return Polyline(points, closed=closed)


def principal_axis(points, padding: float = 0.0):
    """The segment along the principal axis of a point set that spans it, and the farthest point's distance from it.

    The axis is the line through the centroid along the eigenvector of the
    largest eigenvalue of the points' scatter matrix (the direction of
    greatest spread), oriented so that its largest component is positive.
    The segment covers the points' projections onto it, extended by
    ``padding`` times its length at each end.

    Parameters
    ----------
    points : (n, 3) float
    padding : float
        The margin at each end, a fraction of the projections' span (>= 0).

    Returns
    -------
    start, end : (3,) float
        The segment's ends.
    reach : float
        The largest distance of a point from the axis line.

    Raises
    ------
    DegenerateError
        All points are one point (no axis).

    Examples
    --------
    >>> import numpy as np
    >>> start, end, reach = principal_axis(np.array([[0, 0, 0], [4, 1, 0], [8, 0, 0], [4, -1, 0.0]]))
    >>> start.round(12).tolist(), end.round(12).tolist(), round(reach, 12)
    ([0.0, 0.0, 0.0], [8.0, 0.0, 0.0], 1.0)
    """
    points = as_points(points, "points")
    padding = as_positive(padding, "padding", allow_zero=True)
    centre = points.mean(axis=0)
    centred = points - centre
    _, vectors = np.linalg.eigh(centred.T @ centred)
    direction = vectors[:, -1]
    if direction[int(np.argmax(np.abs(direction)))] < 0:
        direction = -direction
    along = centred @ direction
    low, high = float(along.min()), float(along.max())
    span = high - low
    if not span > COINCIDENT * max(float(np.abs(points).max()), 1e-300):
        raise DegenerateError("`points` are all one point: there is no axis to fit a curve along")
    reach = float(np.linalg.norm(centred - along[:, None] * direction, axis=1).max())
    return centre + (low - padding * span) * direction, centre + (high + padding * span) * direction, reach


def principal_axis_curve(points, controls: int, padding: float = 0.0, kind: str = "catmull_rom"):
    """A straight curve along the principal axis of a point set (`principal_axis`), and the farthest point's distance.

    Parameters
    ----------
    points : (n, 3) float
    controls : int
        Its control points, >= 2, evenly spaced from end to end.
    padding : float
        As for `principal_axis`.
    kind : {"catmull_rom", "bspline", "polyline"}
        As for `curve_of_kind`.

    Returns
    -------
    curve : Curve
    reach : float
        The largest distance of a point from the curve's line.
    """
    count = as_count(controls, "controls", minimum=2)
    start, end, reach = principal_axis(points, padding)
    return curve_of_kind(start + np.linspace(0.0, 1.0, count)[:, None] * (end - start), kind), reach


def _rotate_about(vectors, axes, angle):
    """Rotate ``vectors`` about unit ``axes`` (both (n, 3)) by ``angle`` (Rodrigues)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    dot = np.einsum("ij,ij->i", axes, vectors)[:, None]
    return vectors * c + np.cross(axes, vectors) * s + axes * dot * (1 - c)


def _carry(vectors, a, b):
    """Rotate ``vectors`` by the smallest rotations taking unit ``a`` to unit ``b`` (rows)."""
    k = _cross(a, b)
    c = _dot(a, b)
    return c[:, None] * vectors + _cross(k, vectors) + (_dot(k, vectors) / (1.0 + c))[:, None] * k


def _twist_function(twist, name="twist"):
    """``None``, a callable of ``t``, or (k,) angles at evenly spaced ``t`` (piecewise linear)."""
    if twist is None or callable(twist):
        return twist
    values = as_array(twist, name).reshape(-1)
    if values.size == 1:
        return lambda t: np.full_like(t, values[0])
    grid = np.linspace(0.0, 1.0, values.size)
    return lambda t: np.interp(t, grid, values)


def _as_curve(value, name):
    if not isinstance(value, Curve):
        raise InputError(f"`{name}` must be a Curve, got {type(value).__name__}")
    return value


def _as_vector(value, name):
    return as_array(value, name, shape=(3,))


class RotationMinimisingFrames(Declared):
    """Rotation-minimising frames along a curve, by double reflection.

    The frames are computed once at 16 samples per curve piece with the
    double-reflection method of Wang et al. (2008), starting from
    ``normal`` projected perpendicular to the first tangent.  At a parameter
    ``t`` the frame is interpolated: the tangent is the curve's exact unit
    tangent; the normal is the previous sample's normal carried by the
    smallest rotation from that sample's tangent to this one, then turned
    about the tangent by the fraction of the gap times the residual angle to
    the next sample's normal (continuous, and exact at the samples); the
    binormal is ``tangent x normal``.  On a closed curve the holonomy (the angle between
    the transported and the initial normal after one loop) is removed by a
    counter-rotation growing linearly with arc length, so the frames close up.
    An optional ``twist`` profile then rotates normal and binormal about the
    tangent by ``phi(t)``.

    Parameters
    ----------
    curve : Curve
    normal : (3,) float, optional
        Initial normal direction at ``t = 0`` (not parallel to the tangent);
        default: the coordinate axis least aligned with the tangent.
    twist : callable or (k,) float, optional
        Extra rotation ``phi`` in radians: a function of ``t``, or ``k``
        angles at evenly spaced ``t`` in [0, 1] interpolated linearly.

    Notes
    -----
    ``frames[n]`` rows are ``(tangent, normal, binormal)``: ``frames[n] @ v``
    gives the frame coordinates of a world vector ``v``, and
    ``frames[n].T @ c`` maps frame coordinates back.

    References
    ----------
    .. [1] W. Wang, B. Juttler, D. Zheng, Y. Liu, "Computation of rotation
       minimizing frames", ACM Transactions on Graphics 27(1), 2008.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> line = lattices.Polyline([[0, 0, 0], [0, 0, 1]])
    >>> line.frames([0.5]).round(12).tolist()
    [[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]
    """

    parameters = (Param("curve", "curve", check=_as_curve, doc="the curve the frames follow"),
                  Param("normal", "vector", None, check=_as_vector, doc="the initial normal at t = 0"),
                  Param("twist", "scalar", None,
                        doc="an extra rotation about the tangent in radians: a callable of t, or angles at evenly "
                            "spaced t"))

    def __init__(self, curve: Curve, normal=None, twist=None):
        self.curve = curve
        count = curve.n_pieces * FRAME_SAMPLES
        t = np.arange(count + (0 if curve.closed else 1)) / count
        x = curve.evaluate(t)
        tangents = curve.unit_tangent(t)
        if normal is None:
            normal = np.eye(3)[int(np.argmin(np.abs(tangents[0])))]
        r = normal - np.dot(normal, tangents[0]) * tangents[0]
        if np.linalg.norm(r) <= 1e-9 * max(np.linalg.norm(normal), 1e-300):
            raise InputError(f"`normal` must not be parallel to the tangent at t = 0 {tangents[0].tolist()}, "
                             f"got {normal.tolist()}")
        normals = self._transport(x, tangents, r / np.linalg.norm(r))
        angle = np.zeros(t.size)
        if curve.closed:
            # Transport once more across the closing interval to measure the holonomy.
            back = self._transport(np.vstack([x[-1], x[0]]), np.vstack([tangents[-1], tangents[0]]), normals[-1])[-1]
            binormal0 = np.cross(tangents[0], normals[0])
            holonomy = np.arctan2(np.dot(back, binormal0), np.dot(back, normals[0]))
            self._holonomy = float(holonomy)
            angle = -holonomy * curve.arclength(t) / curve.length
        else:
            self._holonomy = 0.0
        normals = _rotate_about(normals, tangents, angle)
        self._t = t
        self._normals = read_only(normals, dtype=np.float64)
        self._tangents = read_only(tangents, dtype=np.float64)
        # Angle, about the next tangent, between the next sample normal and this one carried
        # there by the smallest rotation: interpolation spreads it linearly over the gap.
        nxt = np.r_[np.arange(1, t.size), 0] if curve.closed else np.r_[np.arange(1, t.size), t.size - 1]
        carried = _carry(normals, tangents, tangents[nxt])
        self._residual = read_only(np.arctan2(_dot(_cross(tangents[nxt], carried), normals[nxt]),
                                            _dot(carried, normals[nxt])))
        self._twist = _twist_function(twist)
        if self._twist is not None:
            check = np.asarray(self._twist(np.linspace(0, 1, 5)), dtype=np.float64)
            if check.shape != (5,) or not np.isfinite(check).all():
                raise InputError("`twist` must return one finite angle per parameter")

    @staticmethod
    def _transport(x, tangents, r0):
        """Double reflection (Wang et al. 2008, algorithm 'double reflection')."""
        n = x.shape[0]
        normals = np.empty((n, 3))
        normals[0] = r0
        r = r0
        for i in range(n - 1):
            v1 = x[i + 1] - x[i]
            c1 = v1 @ v1
            if c1 <= 1e-300:
                normals[i + 1] = r
                continue
            r_l = r - (2.0 / c1) * (v1 @ r) * v1
            t_l = tangents[i] - (2.0 / c1) * (v1 @ tangents[i]) * v1
            v2 = tangents[i + 1] - t_l
            c2 = v2 @ v2
            r = r_l if c2 <= 1e-300 else r_l - (2.0 / c2) * (v2 @ r_l) * v2
            # Keep exactly perpendicular and unit (matters only for long chains).
            r = r - (r @ tangents[i + 1]) * tangents[i + 1]
            r = r / np.sqrt(r @ r)
            normals[i + 1] = r
        return normals

    @property
    def holonomy(self) -> float:
        """Angle (radians) by which plain transport fails to close a closed curve (0 if open)."""
        return self._holonomy

    def _sample_index(self, t):
        count = self._t.size - (0 if self.curve.closed else 1)
        scaled = t * count
        j = np.minimum(scaled.astype(np.int64), count - 1)
        return j, scaled - j

    def _assemble(self, t, tangent, j, f, twist=None, stack=True):
        """Frames from unit tangents and sample positions ``(j, f)``.

        Returns ``(n, 3, 3)`` rows (tangent, normal, binormal), or the
        ``(normal, binormal)`` pair with ``stack=False``.
        """
        n = _carry(self._normals[j], self._tangents[j], tangent)
        alpha = f * self._residual[j]
        c, s = np.cos(alpha)[:, None], np.sin(alpha)[:, None]
        n = c * n + s * _cross(tangent, n)
        n -= _dot(n, tangent)[:, None] * tangent
        n /= np.sqrt(_dot(n, n))[:, None]
        b = _cross(tangent, n)
        twist = self._twist if twist is None else twist
        if twist is not None:
            phi = np.asarray(twist(t), dtype=np.float64)
            c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
            n, b = c * n + s * b, c * b - s * n
        if not stack:
            return n, b
        return np.stack([tangent, n, b], axis=1)

    def __call__(self, t) -> np.ndarray:
        """Frames at ``t``, ``(n, 3, 3)`` with rows (tangent, normal, binormal)."""
        t = self.curve._parameters(t)
        return self._assemble(t, self.curve.unit_tangent(t), *self._sample_index(t))

    frames = __call__
