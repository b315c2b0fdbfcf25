"""Bernstein and B-spline bases and their derivatives, vectorised over points.

Bernstein polynomials ``B_i^n(s) = C(n, i) s^i (1 - s)^(n - i)`` (Sederberg &
Parry 1986) and B-spline basis functions by the Cox-de Boor recursion
(de Boor 1972; Piegl & Tiller, *The NURBS Book*, algorithms A2.1-A2.3).

Every function takes a 1-D array of parameters and returns one row per
parameter, so a tensor lattice evaluates one axis at a time.

`bezier_extraction` turns a B-spline basis into Bernstein pieces by knot
insertion (Boehm 1980): the Bezier control points of every knot span are a
fixed linear combination of the B-spline control points (Borden et al. 2011).

References
----------
.. [1] W. Boehm, "Inserting new knots into B-spline curves", Computer-Aided
   Design 12(4):199-201, 1980.
.. [2] M. J. Borden, M. A. Scott, J. A. Evans, T. J. R. Hughes, "Isogeometric
   finite element data structures based on Bezier extraction of NURBS",
   International Journal for Numerical Methods in Engineering 87:15-47, 2011.
"""

from __future__ import annotations

import numpy as np
from scipy.special import comb

from ..errors import InputError

__all__ = [
    "bernstein",
    "bspline_basis",
    "span_polynomials",
    "bernstein_polynomials",
    "shifted_polynomials",
    "clamped_knots",
    "cardinal_knots",
    "greville",
    "find_span",
    "bezier_extraction",
]


def bernstein(degree: int, s, derivative: int = 0) -> np.ndarray:
    """Bernstein basis of ``degree`` (or its ``derivative``-th derivative) at ``s``.

    Parameters
    ----------
    degree : int
        Polynomial degree ``n >= 0``.
    s : (m,) float
        Parameters (any real value; the polynomials extrapolate outside [0, 1]).
    derivative : int
        Order of derivative, ``0 <= derivative``.

    Returns
    -------
    (m, degree + 1) float
        ``values[p, i] = d^k/ds^k B_i^n(s[p])``.

    Notes
    -----
    ``d/ds B_i^n = n (B_{i-1}^{n-1} - B_i^{n-1})`` with out-of-range terms zero.

    Examples
    --------
    >>> bernstein(2, [0.5]).round(3).tolist()
    [[0.25, 0.5, 0.25]]
    """
    s = np.asarray(s, dtype=np.float64).reshape(-1)
    if derivative > degree:
        return np.zeros((s.size, degree + 1))
    if derivative == 0:
        i = np.arange(degree + 1)
        return comb(degree, i) * s[:, None] ** i * (1.0 - s[:, None]) ** (degree - i)
    lower = bernstein(degree - 1, s, derivative - 1)
    zero = np.zeros((s.size, 1))
    return degree * (np.hstack([zero, lower]) - np.hstack([lower, zero]))


def clamped_knots(n_controls: int, degree: int) -> np.ndarray:
    """Open uniform knot vector on [0, 1]: ``degree + 1`` fold ends, uniform interior."""
    interior = np.linspace(0.0, 1.0, n_controls - degree + 1)[1:-1]
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def cardinal_knots(n_controls: int, degree: int) -> np.ndarray:
    """Uniform knots in node units such that basis ``i`` is centred on node ``i``.

    Basis ``i`` has support ``[i - (degree + 1) / 2, i + (degree + 1) / 2]``; the
    spline is complete (partition of unity) on
    ``[(degree - 1) / 2, n_controls - 1 - (degree - 1) / 2]``.
    """
    return np.arange(n_controls + degree + 1, dtype=np.float64) - (degree + 1) / 2.0


def greville(knots, degree: int) -> np.ndarray:
    """Greville abscissae ``xi_i = (t_{i+1} + ... + t_{i+p}) / p``.

    Control points placed there reproduce the identity (linear precision).
    """
    knots = np.asarray(knots, dtype=np.float64)
    n_controls = knots.size - degree - 1
    if degree == 0:
        return 0.5 * (knots[:-1] + knots[1:])[:n_controls]
    window = np.lib.stride_tricks.sliding_window_view(knots[1:-1], degree)
    return window.mean(axis=1)[:n_controls]


def find_span(knots: np.ndarray, degree: int, x: np.ndarray) -> np.ndarray:
    """Knot span index ``k`` with ``t_k <= x < t_{k+1}``, clamped to the valid spans.

    The upper end of the domain belongs to the last span, so that a point on
    the lattice's far face is evaluated, not dropped.
    """
    n_controls = knots.size - degree - 1
    span = np.searchsorted(knots, x, side="right") - 1
    return np.clip(span, degree, n_controls - 1)


def _table(knots, degree, span, x):
    """Cox-de Boor triangle: ``table[q][:, r] = N_{span - q + r, q}(x)``."""
    n = x.size
    table = [np.ones((n, 1))]
    left = np.empty((n, degree + 1))
    right = np.empty((n, degree + 1))
    for q in range(1, degree + 1):
        left[:, q] = x - knots[span + 1 - q]
        right[:, q] = knots[span + q] - x
        prev = table[-1]
        new = np.empty((n, q + 1))
        saved = np.zeros(n)
        for r in range(q):
            temp = prev[:, r] / (right[:, r + 1] + left[:, q - r])
            new[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, q - r] * temp
        new[:, q] = saved
        table.append(new)
    return table


def _derivative(knots, q, order, span, table):
    """``order``-th derivative of the degree-``q`` functions ``span - q .. span``."""
    if order == 0:
        return table[q]
    if order > q:
        return np.zeros_like(table[q])
    lower = _derivative(knots, q - 1, order - 1, span, table)   # functions span-q+1 .. span
    zero = np.zeros((span.size, 1))
    first = np.hstack([zero, lower])                             # N_{i, q-1}, i = span-q .. span
    second = np.hstack([lower, zero])                            # N_{i+1, q-1}
    i = span[:, None] - q + np.arange(q + 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(knots[i + q] > knots[i], first / (knots[i + q] - knots[i]), 0.0)
        b = np.where(knots[i + q + 1] > knots[i + 1], second / (knots[i + q + 1] - knots[i + 1]), 0.0)
    return q * (a - b)


def bspline_basis(knots, degree: int, x, derivative: int = 0, span=None):
    """Non-zero B-spline basis functions (or a derivative) at ``x``.

    Parameters
    ----------
    knots : (m,) float
        Non-decreasing knot vector; ``m - degree - 1`` basis functions.
    degree : int
        Degree ``p >= 0``.
    x : (n,) float
        Parameters inside the domain ``[t_p, t_{m-p-1}]`` (callers clamp).
    derivative : int
        Order of derivative.
    span : (n,) int, optional
        Precomputed spans (from `find_span`).

    Returns
    -------
    start : (n,) int
        Index of the first non-zero function, ``span - degree``.
    values : (n, degree + 1) float
        ``values[k, r]`` is function ``start[k] + r`` (or its derivative) at ``x[k]``.

    Examples
    --------
    >>> start, values = bspline_basis(clamped_knots(4, 3), 3, [0.5])
    >>> start.tolist(), values.round(3).tolist()
    ([0], [[0.125, 0.375, 0.375, 0.125]])
    """
    knots = np.asarray(knots, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if span is None:
        span = find_span(knots, degree, x)
    table = _table(knots, degree, span, x)
    return span - degree, _derivative(knots, degree, derivative, span, table)


def span_polynomials(knots: np.ndarray, degree: int, scale: float):
    """Each knot span's non-zero B-spline functions as polynomials in the span's local coordinate.

    Returns ``(coefficients, lead, shift)``: in span ``s`` (knots ``t_{s+p}``
    to ``t_{s+p+1}``) a lattice parameter ``x`` has local coordinate
    ``t = x lead - shift[s]`` in [0, 1], and function ``s + r`` is
    ``sum_k coefficients[s, r, k] t^k``.  The coefficients are fitted
    exactly (a square Vandermonde system at Chebyshev nodes) to the
    Cox-de Boor values of `bspline_basis`.  The knots must be evenly spaced
    between the first and last valid span (clamped and cardinal knots are),
    so that ``lead`` is one number.
    """
    knots = np.asarray(knots, dtype=np.float64)
    width = degree + 1
    n_spans = knots.size - 2 * degree - 1
    spacing = knots[degree + 1] - knots[degree]
    inner = np.diff(knots[degree:degree + n_spans + 1])
    if not np.allclose(inner, spacing, rtol=1e-12, atol=0.0):
        raise ValueError("`knots` must be evenly spaced between the first and last valid span")
    nodes = 0.5 - 0.5 * np.cos(np.pi * (np.arange(width) + 0.5) / width)
    vandermonde = nodes[:, None] ** np.arange(width)
    coefficients = np.empty((n_spans, width, width))
    for s in range(n_spans):
        span = s + degree
        u = knots[span] + nodes * spacing
        _, values = bspline_basis(knots, degree, u, span=np.full(width, span))
        coefficients[s] = np.linalg.solve(vandermonde, values).T
    lead = scale / spacing
    shift = knots[degree:degree + n_spans] / spacing
    return coefficients, lead, shift


def bernstein_polynomials(degree: int) -> np.ndarray:
    """Monomial coefficients of the Bernstein polynomials: ``B_i^n(s) = sum_k out[i, k] s^k``.

    From the binomial expansion ``C(n, i) s^i (1 - s)^(n - i) = sum_k
    C(n, i) C(n - i, k - i) (-1)^(k - i) s^k``; exact integers below degree 50.
    """
    n = int(degree)
    i, k = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    signs = np.where((k - i) % 2 == 0, 1.0, -1.0)
    return np.where(k >= i, comb(n, i) * comb(n - i, k - i) * signs, 0.0)


def shifted_polynomials(coefficients, offset: float) -> np.ndarray:
    """Coefficients in ``s = t - offset`` of polynomials given by their coefficients in ``t`` (last axis).

    ``sum_k c_k t^k = sum_j d_j s^j`` with ``d_j = sum_{k >= j} c_k C(k, j)
    offset^(k - j)`` (a Taylor shift).  Centring a span's polynomials on its
    midpoint (offset 1/2) keeps their coefficients small: for degree ``n``
    the sum of ``|d_j| / 2^j`` is at most ``2^n`` times the largest function
    value, against about ``3^n`` without the shift, so Horner's rule loses
    fewer bits.
    """
    c = np.asarray(coefficients, dtype=np.float64)
    width = c.shape[-1]
    k, j = np.meshgrid(np.arange(width), np.arange(width), indexing="ij")
    taylor = np.where(k >= j, comb(k, j) * float(offset) ** np.maximum(k - j, 0), 0.0)
    return c @ taylor


def _insert_knot(knots, degree, rows, x):
    """Boehm insertion of ``x`` once: new knots and new control rows (linear maps of the old)."""
    n = rows.shape[0]
    # The span [t_k, t_k+1] holding x; at the domain's upper end, the last one.
    k = min(int(np.searchsorted(knots, x, side="right")) - 1, n - 1)
    out = np.empty((n + 1, rows.shape[1]))
    out[:k - degree + 1] = rows[:k - degree + 1]
    out[k + 1:] = rows[k:]
    i = np.arange(k - degree + 1, k + 1)
    alpha = ((x - knots[i]) / (knots[i + degree] - knots[i]))[:, None]
    out[i] = alpha * rows[i] + (1.0 - alpha) * rows[i - 1]
    return np.insert(knots, k + 1, x), out


def bezier_extraction(knots, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Bezier control points of every knot span as linear maps of the B-spline control points.

    Every distinct knot of the domain ``[t_p, t_n]`` is inserted (Boehm's
    algorithm, applied to the identity) until it has multiplicity ``p``; the
    B-spline on each span is then a Bezier curve whose control points are
    consecutive rows of the refined control polygon, adjacent spans sharing
    their end point.

    Parameters
    ----------
    knots : (n + p + 1,) float
        Non-decreasing knot vector of ``n`` basis functions (clamped or not).
    degree : int
        Degree ``p >= 1``.

    Returns
    -------
    matrix : (e p + 1, n) float
        Bezier points ``Q = matrix @ P``: span ``s`` (``0 <= s < e``) is the
        Bezier curve of degree ``p`` with control points ``Q[s p : s p + p + 1]``.
        Rows sum to 1.
    breaks : (e + 1,) float
        The span boundaries (distinct knots of the domain), in knot units:
        span ``s`` maps its Bezier parameter ``v`` in [0, 1] to
        ``breaks[s] + v (breaks[s + 1] - breaks[s])``.

    References
    ----------
    .. [1] W. Boehm, "Inserting new knots into B-spline curves", Computer-Aided
       Design 12(4):199-201, 1980.
    .. [2] M. J. Borden et al., "Isogeometric finite element data structures
       based on Bezier extraction of NURBS", Int. J. Numer. Meth. Engng
       87:15-47, 2011.

    Examples
    --------
    >>> matrix, breaks = bezier_extraction(clamped_knots(4, 2), 2)
    >>> breaks.tolist()
    [0.0, 0.5, 1.0]
    >>> matrix.tolist()
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.5, 0.5, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    """
    knots = np.asarray(knots, dtype=np.float64).reshape(-1)
    n_controls = knots.size - degree - 1
    if degree < 1 or n_controls < degree + 1:
        raise InputError(f"`knots` must hold at least 2 (degree + 1) = {2 * degree + 2} values for degree "
                         f"{degree} >= 1, got {knots.size}")
    low, high = knots[degree], knots[n_controls]
    breaks = np.unique(knots[(knots >= low) & (knots <= high)])
    rows = np.eye(n_controls)
    refined = knots
    for value in breaks:
        missing = degree - int(np.count_nonzero(refined == value))
        for _ in range(max(missing, 0)):
            refined, rows = _insert_knot(refined, degree, rows, value)
    first = int(np.searchsorted(refined, low, side="right")) - 1 - degree
    count = (breaks.size - 1) * degree + 1
    return rows[first:first + count], breaks
