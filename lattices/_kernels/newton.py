"""Point inversion: one compiled Newton iteration for every tensor-product polynomial cell.

Every cell the library inverts a point in is a tensor-product polynomial map
``X(s, t, u) = sum_ijk b_i(s) b_j(t) b_k(u) P_ijk`` over a net of control
points ``P``: the trilinear cells of a hexahedral mesh (degree 1), the
Bezier cells of an extended lattice and of `lattices.inversion.BezierVolume`
(Bernstein bases of any degree per axis) and the tricubic B-spline blocks of
a Catmull-Clark lattice's regular cells (the uniform cubic B-spline on its
middle span, a cubic polynomial per axis).  So one iteration serves them all,
given per cell

- its net: rows of ``vertices`` named by a ``table`` row, tap ``t`` of the
  net (C order over the ``shape`` of the net) read at column ``taps[t]``, so
  that a hexahedron's VTK corner order or an extended lattice's cells index
  their points in place, without a gathered copy per cell;
- per axis, the form of its basis (`FORMS`): ``"bernstein"`` (the de
  Casteljau triangle, exactly the arithmetic of `lattices.geometry.bases`) or
  ``"power"``, the polynomials ``b_i(x) = sum_k basis[axis, i, k] x^k``
  evaluated by Horner's rule (a B-spline span, any other polynomial basis).

A cell is evaluated by sum factorisation (``sum_i b_i sum_j b_j sum_k b_k
P_ijk``: ``O(l m n)`` per component, the Jacobian alongside).

Two sets of rules keep the behaviour of each caller, each behind entry points
of its own (`invert_damped` and `invert_candidates`, `invert_plain`), so that a
family compiles only the rules it uses; they share the evaluations, the
gather and the 3 x 3 solve:

- *damped* (`lattices.inversion`, the extended lattice): Newton where ``J``
  is well conditioned (Hadamard ratio above ``singular``) and undamped,
  Levenberg-Marquardt otherwise; steps longer than ``max_step`` shortened; a
  step that does not lower ``|X - x|`` halved up to ``halvings`` times;
  damping down 10x after an accepted step, up 10x (from 1e-3) after a
  rejected one, giving up above 1e8; iterates kept in ``[lo, hi]``.  A point
  within the tolerance takes one more (polishing) step if it lowers the
  residual, then stops.  A full step is evaluated with its Jacobian, which
  the next iteration reuses when the step is taken, so ``k`` iterations cost
  ``k`` Jacobian evaluations.  This is the iteration of
  `lattices.inversion`'s vectorised reference, one point at a time;
- *plain* (the hexahedral cells of `lattices.geometry.hexmesh`): full Newton
  steps, shortened to ``max_step``, the parameters clamped to ``[lo, hi]``,
  stopping at the tolerance, after ``max_iter`` steps or at a singular
  Jacobian.

The entry points are serial loops that release the GIL (``nogil``): callers
split the points into chunks of `ROWS` (`run_chunks`) and run them on Python
threads (`lattices.threads.thread_map`).  Each point writes only its own
outputs and the chunk size is a constant, so results do not depend on the
thread count.  A ``parallel=True`` loop compiled several times slower, and
inlining at numba's IR level is kept only for the sum-factorised evaluation
with its basis helpers, where it pays at run time.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..threads import thread_map
from . import kernel

__all__ = ["FORMS", "ROWS", "invert_candidates", "invert_damped", "invert_plain", "run_chunks", "value",
           "value_jacobian"]

#: Basis forms per axis, by index.
FORMS = ("bernstein", "power")
#: Points per call when a caller splits an inversion over Python threads (`run_chunks`): enough work per call to
#: dwarf the Python overhead of a call, and a constant, so that the results do not depend on the thread count.
ROWS = 1 << 12


# -- bases ---------------------------------------------------------------------------------

@nb.njit(cache=True, boundscheck=False, inline="always")
def _bernstein(n, x, work, r):  # pragma: no cover - compiled
    """``work[r, i] = C(n, i) x^i (1 - x)^(n - i)`` by the de Casteljau triangle.

    The basis helpers write rows of one scratch array rather than views of
    it, and are inlined into `_value_jacobian` (see there).
    """
    work[r, 0] = 1.0
    for j in range(1, n + 1):
        saved = 0.0
        for i in range(j):
            temp = work[r, i]
            work[r, i] = saved + (1.0 - x) * temp
            saved = x * temp
        work[r, j] = saved


@nb.njit(cache=True, boundscheck=False, inline="always")
def _bernstein_slopes(n, x, work, r):  # pragma: no cover - compiled
    """Bernstein values ``work[r]`` and derivatives ``work[r + 1] = n (B^{n-1}_{i-1} - B^{n-1}_i)`` of degree ``n``.

    The values are the last row of the triangle whose row ``n - 1`` is kept
    in ``work[7]``: the same arithmetic as `_bernstein` of degree ``n``.
    """
    _bernstein(n - 1, x, work, 7)
    saved = 0.0
    for i in range(n):
        temp = work[7, i]
        work[r, i] = saved + (1.0 - x) * temp
        saved = x * temp
    work[r, n] = saved
    for i in range(n + 1):
        d = 0.0
        if i >= 1:
            d += work[7, i - 1]
        if i <= n - 1:
            d -= work[7, i]
        work[r + 1, i] = n * d


@nb.njit(cache=True, boundscheck=False, inline="always")
def _power_slopes(basis, a, n, x, work, r):  # pragma: no cover - compiled
    """``work[r, i] = sum_k basis[a, i, k] x^k`` (``i, k <= n``) and the derivatives ``work[r + 1, i]``, by Horner's
    rule (one pass)."""
    for i in range(n + 1):
        v = basis[a, i, n]
        d = 0.0
        for k in range(n - 1, -1, -1):
            d = d * x + v
            v = v * x + basis[a, i, k]
        work[r, i] = v
        work[r + 1, i] = d


@nb.njit(cache=True, boundscheck=False)
def _value(net, shape, forms, basis, x, target, work, scratch):  # pragma: no cover - compiled
    """``X(x) - target`` into ``work[6, :3]``, returned as its norm; ``scratch`` ``(3, 3)`` is overwritten.

    ``net`` ``(T, 3)`` holds the cell's taps in C order over ``shape``
    (`_gather`).  It is `_value_jacobian` with its Jacobian written to
    ``scratch``: the value sums of the sum factorisation are the same with
    and without the Jacobian (the same bits), and the inlined evaluation
    then compiles once rather than once per variant, for the few
    evaluations (halvings, polishing, clamping) that need no Jacobian.
    """
    return _value_jacobian(net, shape, forms, basis, x, target, work, scratch)


@nb.njit(cache=True, boundscheck=False, inline="always")
def _axis(forms, basis, a, degree, x, work):  # pragma: no cover - compiled
    """Basis values of axis ``a`` into ``work[2 a]`` and their slopes into ``work[2 a + 1]``."""
    if forms[a] == 0:
        _bernstein_slopes(degree, x, work, 2 * a)
    else:
        _power_slopes(basis, a, degree, x, work, 2 * a)


@nb.njit(cache=True, boundscheck=False)
def _value_jacobian(net, shape, forms, basis, x, target, work, jac):  # pragma: no cover - compiled
    """``X(x) - target`` into ``work[6, :3]`` (its norm returned) and ``dX/dx`` into ``jac`` (columns ``d/ds``,
    ``d/dt``, ``d/du``).

    By sum factorisation, ``X = sum_i b_i (sum_j b_j (sum_k b_k P_ijk))``
    over ``shape`` taps per axis, the Jacobian alongside.  The basis helpers
    are inlined (`_axis`) so that the basis values stay in registers; a
    called evaluation ran markedly slower (see the commit history).  It is
    the one inlined evaluation: `_value` calls it.
    """
    l, m, n = shape[0], shape[1], shape[2]
    _axis(forms, basis, 0, l - 1, x[0], work)
    _axis(forms, basis, 1, m - 1, x[1], work)
    _axis(forms, basis, 2, n - 1, x[2], work)
    x0 = x1 = x2 = 0.0
    s0 = s1 = s2 = t0 = t1 = t2 = u0 = u1 = u2 = 0.0
    t = 0
    for i in range(l):
        b0 = b1 = b2 = 0.0
        bt0 = bt1 = bt2 = bu0 = bu1 = bu2 = 0.0
        for j in range(m):
            a0 = a1 = a2 = 0.0
            au0 = au1 = au2 = 0.0
            for k in range(n):
                bk = work[4, k]
                p0, p1, p2 = net[t, 0], net[t, 1], net[t, 2]
                t += 1
                a0, a1, a2 = a0 + bk * p0, a1 + bk * p1, a2 + bk * p2
                dbk = work[5, k]
                au0, au1, au2 = au0 + dbk * p0, au1 + dbk * p1, au2 + dbk * p2
            bj = work[2, j]
            b0, b1, b2 = b0 + bj * a0, b1 + bj * a1, b2 + bj * a2
            dbj = work[3, j]
            bt0, bt1, bt2 = bt0 + dbj * a0, bt1 + dbj * a1, bt2 + dbj * a2
            bu0, bu1, bu2 = bu0 + bj * au0, bu1 + bj * au1, bu2 + bj * au2
        bi = work[0, i]
        x0, x1, x2 = x0 + bi * b0, x1 + bi * b1, x2 + bi * b2
        dbi = work[1, i]
        s0, s1, s2 = s0 + dbi * b0, s1 + dbi * b1, s2 + dbi * b2
        t0, t1, t2 = t0 + bi * bt0, t1 + bi * bt1, t2 + bi * bt2
        u0, u1, u2 = u0 + bi * bu0, u1 + bi * bu1, u2 + bi * bu2
    jac[0, 0], jac[1, 0], jac[2, 0] = s0, s1, s2
    jac[0, 1], jac[1, 1], jac[2, 1] = t0, t1, t2
    jac[0, 2], jac[1, 2], jac[2, 2] = u0, u1, u2
    r0, r1, r2 = x0 - target[0], x1 - target[1], x2 - target[2]
    work[6, 0], work[6, 1], work[6, 2] = r0, r1, r2
    return np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@nb.njit(cache=True, boundscheck=False)
def _value_jacobian_corners(net, where, x, target, work, jac):  # pragma: no cover - compiled
    """``X(x) - target`` of a degree-1 cell into ``work[6, :3]`` (its norm returned), ``dX/dx`` into ``jac``.

    Corner by corner in the order of the table row: ``net[c]`` is the corner
    of parameters ``where[c]`` (0 or 1 per axis), of weight ``f_s f_t f_u``
    with ``f = x`` or ``1 - x``; the sums start from ``-target``.  The
    arithmetic of a trilinear evaluation over the corners in VTK order.
    """
    s, t, u = x[0], x[1], x[2]
    r0, r1, r2 = -target[0], -target[1], -target[2]
    for e in range(3):
        jac[e, 0] = 0.0
        jac[e, 1] = 0.0
        jac[e, 2] = 0.0
    for c in range(8):
        fs = s if where[c, 0] == 1 else 1.0 - s
        ft = t if where[c, 1] == 1 else 1.0 - t
        fu = u if where[c, 2] == 1 else 1.0 - u
        gs = 1.0 if where[c, 0] == 1 else -1.0
        gt = 1.0 if where[c, 1] == 1 else -1.0
        gu = 1.0 if where[c, 2] == 1 else -1.0
        w = fs * ft * fu
        w0 = gs * ft * fu
        w1 = fs * gt * fu
        w2 = fs * ft * gu
        p0, p1, p2 = net[c, 0], net[c, 1], net[c, 2]
        r0 += w * p0
        r1 += w * p1
        r2 += w * p2
        jac[0, 0] += w0 * p0
        jac[1, 0] += w0 * p1
        jac[2, 0] += w0 * p2
        jac[0, 1] += w1 * p0
        jac[1, 1] += w1 * p1
        jac[2, 1] += w1 * p2
        jac[0, 2] += w2 * p0
        jac[1, 2] += w2 * p1
        jac[2, 2] += w2 * p2
    work[6, 0], work[6, 1], work[6, 2] = r0, r1, r2
    return np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@nb.njit(cache=True, boundscheck=False)
def _gather(vertices, row, taps, net):  # pragma: no cover - compiled
    """``net[t] = vertices[row[taps[t]]]``: a cell's taps in C order, contiguous for the evaluations."""
    for t in range(taps.shape[0]):
        v = row[taps[t]]
        net[t, 0], net[t, 1], net[t, 2] = vertices[v, 0], vertices[v, 1], vertices[v, 2]


@nb.njit(cache=True, boundscheck=False)
def _gather_corners(vertices, row, net):  # pragma: no cover - compiled
    """``net[c] = vertices[row[c]]``: a degree-1 cell's corners in the order of its table row."""
    for c in range(8):
        v = row[c]
        net[c, 0], net[c, 1], net[c, 2] = vertices[v, 0], vertices[v, 1], vertices[v, 2]


@nb.njit(cache=True, boundscheck=False)
def _where(taps, shape):  # pragma: no cover - compiled
    """``where[taps[t]]`` the tensor index of tap ``t`` (C order over ``shape``): the inverse of ``taps``."""
    where = np.zeros((taps.shape[0], 3), dtype=np.int64)
    m, n = shape[1], shape[2]
    for t in range(taps.shape[0]):
        where[taps[t], 0] = t // (m * n)
        where[taps[t], 1] = (t // n) % m
        where[taps[t], 2] = t % n
    return where


@nb.njit(cache=True, boundscheck=False)
def _solve3(m, rhs, out):  # pragma: no cover - compiled
    """``m @ out = rhs`` by the adjugate (rows of ``m``); ``out = 0`` and False when singular."""
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    c10 = m[2, 1] * m[0, 2] - m[2, 2] * m[0, 1]
    c11 = m[2, 2] * m[0, 0] - m[2, 0] * m[0, 2]
    c12 = m[2, 0] * m[0, 1] - m[2, 1] * m[0, 0]
    c20 = m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]
    c21 = m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]
    c22 = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if not (np.isfinite(det) and det != 0.0):
        out[0] = out[1] = out[2] = 0.0
        return False
    out[0] = (c00 * rhs[0] + c10 * rhs[1] + c20 * rhs[2]) / det
    out[1] = (c01 * rhs[0] + c11 * rhs[1] + c21 * rhs[2]) / det
    out[2] = (c02 * rhs[0] + c12 * rhs[1] + c22 * rhs[2]) / det
    return True


@nb.njit(cache=True, boundscheck=False)
def _scale(vertices, row, taps, diagonals):  # pragma: no cover - compiled
    """The cell's length: the longest distance between the tap pairs ``diagonals`` ``(d, 2)``; 1 without pairs
    (or when they coincide)."""
    longest = 0.0
    for q in range(diagonals.shape[0]):
        a, b = row[taps[diagonals[q, 0]]], row[taps[diagonals[q, 1]]]
        d = 0.0
        for e in range(3):
            d += (vertices[a, e] - vertices[b, e]) ** 2
        longest = max(longest, d)
    return np.sqrt(longest) if longest > 0.0 else 1.0


@nb.njit(cache=True, boundscheck=False)
def _newton_plain(net, corners, where, shape, forms, basis, target, x, tol, size, max_iter, lo, hi, max_step, work,
                  jac, rhs, step):  # pragma: no cover - compiled
    """Plain Newton from ``x`` (updated; module notes): ``(converged, steps, residual)``.

    ``residual`` is ``|X(x) - target|`` at the returned ``x``, ``converged``
    whether ``residual / size`` is within ``tol``.  With ``corners`` the
    degree-1 cell is evaluated corner by corner (`_value_jacobian_corners`,
    ``net`` in the table's order, ``where`` the corners' parameters), by sum
    factorisation otherwise.
    """
    res = np.inf
    it = 0
    while True:
        if corners:
            res = _value_jacobian_corners(net, where, x, target, work, jac)
        else:
            res = _value_jacobian(net, shape, forms, basis, x, target, work, jac)
        if res / size <= tol or it == max_iter:
            break
        rhs[0], rhs[1], rhs[2] = -work[6, 0], -work[6, 1], -work[6, 2]
        if not _solve3(jac, rhs, step):
            break
        longest = max(abs(step[0]), abs(step[1]), abs(step[2]))
        if longest > max_step:
            for a in range(3):
                step[a] /= longest / max_step
        for a in range(3):
            x[a] = min(max(x[a] + step[a], lo), hi)
        it += 1
    return res / size <= tol, it, res


@nb.njit(cache=True, boundscheck=False)
def _newton_damped(net, shape, forms, basis, target, x, tol, size, max_iter, lo, hi, singular, max_step, halvings, work,
                   jac, spare, normal, rhs, step, trial):  # pragma: no cover - compiled
    """Damped Newton / Levenberg-Marquardt from ``x`` (updated; module notes): ``(converged, iterations, residual)``.

    ``residual`` is ``|X(x) - target|`` at the returned ``x``, ``converged``
    whether ``residual / size`` is within ``tol``; ``net`` is the cell's
    gathered net (`_gather`).
    """
    damping = 0.0
    res = _value_jacobian(net, shape, forms, basis, x, target, work, jac)
    r0, r1, r2 = work[6, 0], work[6, 1], work[6, 2]
    fresh = True                                   # jac holds J(x)
    for it in range(max_iter):
        if not fresh:
            res = _value_jacobian(net, shape, forms, basis, x, target, work, jac)
            r0, r1, r2 = work[6, 0], work[6, 1], work[6, 2]
            fresh = True
        det = (jac[0, 0] * (jac[1, 1] * jac[2, 2] - jac[1, 2] * jac[2, 1])
               - jac[0, 1] * (jac[1, 0] * jac[2, 2] - jac[1, 2] * jac[2, 0])
               + jac[0, 2] * (jac[1, 0] * jac[2, 1] - jac[1, 1] * jac[2, 0]))
        hadamard = 1.0
        for e in range(3):
            hadamard *= np.sqrt(jac[e, 0] ** 2 + jac[e, 1] ** 2 + jac[e, 2] ** 2)
        if damping == 0.0 and abs(det) > singular * hadamard and hadamard > 0.0:
            rhs[0], rhs[1], rhs[2] = -r0, -r1, -r2
            _solve3(jac, rhs, step)
        else:
            trace = 0.0
            for a in range(3):
                for b in range(3):
                    normal[a, b] = jac[0, a] * jac[0, b] + jac[1, a] * jac[1, b] + jac[2, a] * jac[2, b]
                trace += normal[a, a]
            lam = max(damping, 1e-10) * trace / 3.0 + 1e-300
            for a in range(3):
                normal[a, a] += lam
                rhs[a] = -(jac[0, a] * r0 + jac[1, a] * r1 + jac[2, a] * r2)
            _solve3(normal, rhs, step)
        longest = max(abs(step[0]), abs(step[1]), abs(step[2]))
        if longest > max_step:
            for a in range(3):
                step[a] *= max_step / longest
        small = res / size <= tol
        alpha = 1.0
        accepted = False
        carried = False
        trial_res = res
        for h in range(halvings + 1):
            if h > 0:
                if small:
                    break
                alpha *= 0.5
            for a in range(3):
                trial[a] = min(max(x[a] + alpha * step[a], lo), hi)
            if h == 0 and not small:               # the likely next iterate: its Jacobian too
                trial_res = _value_jacobian(net, shape, forms, basis, trial, target, work, spare)
            else:
                trial_res = _value(net, shape, forms, basis, trial, target, work, spare)  # spare: not carried
            if trial_res < res:
                accepted = True
                carried = h == 0 and not small
                break
        if accepted:
            for a in range(3):
                x[a] = trial[a]
            res = trial_res
            r0, r1, r2 = work[6, 0], work[6, 1], work[6, 2]
            if carried:
                for e in range(3):
                    for a in range(3):
                        jac[e, a] = spare[e, a]
            else:
                fresh = False
            damping *= 0.1
            if damping < 1e-9:
                damping = 0.0
        elif not small:
            damping = max(damping * 10.0, 1e-3)
        if small:
            return True, it + 1, res
        if not accepted and damping > 1e8:
            return False, it + 1, res
    return res / size <= tol, max_iter, res


# -- entry points --------------------------------------------------------------------------

@kernel(outputs=("work",), boundscheck=False)
def value(vertices, row, taps, shape, forms, basis, x, target, work):  # pragma: no cover - compiled
    """``|X(x) - target|`` of one cell, the residual vector into ``work[6, :3]`` (see `_value`).

    The arithmetic of the Newton iteration, for tests: ``row`` is the cell's
    table row, ``work`` ``(8, max(shape) + 1)`` scratch.
    """
    net = np.empty((taps.shape[0], 3))
    _gather(vertices, row, taps, net)
    return _value(net, shape, forms, basis, x, target, work, np.empty((3, 3)))


@kernel(outputs=("work", "jac"), boundscheck=False)
def value_jacobian(vertices, row, taps, shape, forms, basis, x, target, work, jac):  # pragma: no cover - compiled
    """`value` and the Jacobian ``dX/dx`` into ``jac`` ``(3, 3)``; for tests."""
    net = np.empty((taps.shape[0], 3))
    _gather(vertices, row, taps, net)
    return _value_jacobian(net, shape, forms, basis, x, target, work, jac)


def run_chunks(function, n: int, *args) -> None:
    """``function(first, last, *args)`` over the chunks ``[first, last)`` of `ROWS` points out of ``n``.

    On Python threads (`lattices.threads.thread_map`); one chunk runs in the
    calling thread.  The entry points take the whole arrays with the chunk's
    bounds, so no slice of an output is made and every chunk writes its own
    rows.
    """
    chunks = [(first, min(n, first + ROWS)) for first in range(0, n, ROWS)]
    thread_map(lambda chunk: function(chunk[0], chunk[1], *args), chunks)


@nb.njit(cache=True, boundscheck=False)
def _begin(taps, shape):  # pragma: no cover - compiled
    """The scratch of a loop over points: the net ``(T, 3)`` and ``work`` ``(8, max(shape) + 1)``."""
    return np.empty((taps.shape[0], 3)), np.empty((8, max(shape[0], shape[1], shape[2]) + 1))


@kernel(outputs=("params", "residual", "converged", "iterations"), nogil=True, boundscheck=False)
def invert_damped(first, last, vertices, table, taps, shape, forms, basis, diagonals, rows, points, tol, max_iter, lo,
                  hi, singular, max_step, halvings, params, residual, converged,
                  iterations):  # pragma: no cover - compiled
    """Damped Newton for points ``first:last``, each in its own cell, from ``params`` (updated in place).

    Point ``p`` lies in cell ``rows[p]``, whose net is ``vertices[table[rows[p],
    taps]]`` in C order over ``shape`` ``(3,)``; ``forms`` ``(3,)`` indexes
    `FORMS` per axis, ``basis`` ``(3, w, w)`` the power-form matrices (read
    for ``"power"`` axes only).  ``tol`` is relative to the cell's length
    (`_scale` of the tap pairs ``diagonals`` ``(d, 2)``; absolute without
    pairs) and ``residual`` is reported in the same unit.  The damped rules
    (module notes); ``iterations`` counts Jacobian evaluations.  Callers run
    chunks of points through `run_chunks`.
    """
    net, work = _begin(taps, shape)
    jac = np.empty((3, 3))
    spare = np.empty((3, 3))
    normal = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.empty(3)
    trial = np.empty(3)
    x = np.empty(3)
    target = np.empty(3)
    for p in range(first, last):
        row = table[rows[p]]
        size = _scale(vertices, row, taps, diagonals)
        _gather(vertices, row, taps, net)
        for a in range(3):
            target[a] = points[p, a]
            x[a] = params[p, a]
        ok, its, res = _newton_damped(net, shape, forms, basis, target, x, tol, size, max_iter, lo, hi, singular,
                                      max_step, halvings, work, jac, spare, normal, rhs, step, trial)
        for a in range(3):
            params[p, a] = x[a]
        residual[p] = res / size
        converged[p] = ok
        iterations[p] = its


@kernel(outputs=("params", "residual", "converged", "iterations"), nogil=True, boundscheck=False)
def invert_plain(first, last, vertices, table, taps, shape, forms, basis, diagonals, rows, points, tol, max_iter,
                 direct, lo, hi, max_step, params, residual, converged, iterations):  # pragma: no cover - compiled
    """Plain Newton for points ``first:last``, as `invert_damped` with the plain rules (module notes).

    ``iterations`` counts steps.  ``direct`` evaluates a degree-1 cell (a
    trilinear cell's 8 corners) tap by tap in the order of its table row
    instead of by sum factorisation: the arithmetic of a corner-by-corner
    evaluation over the table's columns.
    """
    corners = direct and shape[0] == 2 and shape[1] == 2 and shape[2] == 2
    where = _where(taps, shape) if corners else np.zeros((0, 3), dtype=np.int64)
    net, work = _begin(taps, shape)
    jac = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.empty(3)
    x = np.empty(3)
    target = np.empty(3)
    for p in range(first, last):
        row = table[rows[p]]
        size = _scale(vertices, row, taps, diagonals)
        if corners:
            _gather_corners(vertices, row, net)
        else:
            _gather(vertices, row, taps, net)
        for a in range(3):
            target[a] = points[p, a]
            x[a] = params[p, a]
        ok, its, res = _newton_plain(net, corners, where, shape, forms, basis, target, x, tol, size, max_iter, lo, hi,
                                     max_step, work, jac, rhs, step)
        for a in range(3):
            params[p, a] = x[a]
        residual[p] = res / size
        converged[p] = ok
        iterations[p] = its


@kernel(outputs=("cell", "params", "converged", "residual", "iterations", "inside"), nogil=True, boundscheck=False)
def invert_candidates(begin, end, vertices, table, taps, shape, forms, basis, points, first, candidates, origins,
                      inverses, samples, sample_params, tol, boundary, max_iter, lo, hi, singular, max_step, halvings,
                      cell, params, converged, residual, iterations, inside):  # pragma: no cover - compiled
    """Invert points ``begin:end`` through their candidate cells in order, until one takes it (damped rules).

    Point ``p``'s candidates are ``candidates[first[p]:first[p + 1]]``, cells
    as in `invert_damped` on the unit parameter box.  Each is tried from its
    affine projection ``(x - origins[c]) @ inverses[c].T``; if none takes the
    point, each again from the nearest of its ``samples[c]`` (the cell's
    points at ``sample_params``).  ``tol`` ``(c,)`` are absolute tolerances.
    A converged point is inside when its parameters lie in the box up to
    ``boundary`` or when clamping them onto the box keeps the residual
    within the tolerance; it is then clamped wherever that keeps the
    tolerance.  An attempt replaces the current one when it is inside or has
    a smaller residual.  Outputs per point: the cell that took it (-1: none),
    its parameters, converged, the residual, the iterations over all
    attempts and inside.  Callers run chunks of points through `run_chunks`.
    """
    net, work = _begin(taps, shape)
    jac = np.empty((3, 3))
    spare = np.empty((3, 3))
    normal = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.empty(3)
    trial = np.empty(3)
    x = np.empty(3)
    clamped = np.empty(3)
    target = np.empty(3)
    for p in range(begin, end):
        target[0], target[1], target[2] = points[p, 0], points[p, 1], points[p, 2]
        best_res = np.inf
        total = 0
        for start in range(2):
            if inside[p]:
                break
            for q in range(first[p], first[p + 1]):
                c = candidates[q]
                _gather(vertices, table[c], taps, net)
                if start == 0:
                    for a in range(3):
                        s = 0.0
                        for j in range(3):
                            s += inverses[c, a, j] * (target[j] - origins[c, j])
                        x[a] = s
                else:                          # the nearest sample of the cell
                    nearest, near_d = 0, np.inf
                    for k in range(samples.shape[1]):
                        d = ((samples[c, k, 0] - target[0]) ** 2 + (samples[c, k, 1] - target[1]) ** 2
                             + (samples[c, k, 2] - target[2]) ** 2)
                        if d < near_d:
                            nearest, near_d = k, d
                    for a in range(3):
                        x[a] = sample_params[nearest, a]
                ok, its, res = _newton_damped(net, shape, forms, basis, target, x, tol[c], 1.0, max_iter, lo, hi,
                                              singular, max_step, halvings, work, jac, spare, normal, rhs, step,
                                              trial)
                total += its
                # Inside/outside: clamp onto the box where that keeps the tolerance.
                within = True
                moved = False
                for a in range(3):
                    if x[a] < -boundary or x[a] > 1.0 + boundary:
                        within = False
                    clamped[a] = min(max(x[a], 0.0), 1.0)
                    if clamped[a] != x[a]:
                        moved = True
                clamped_res = res
                if ok and moved:
                    clamped_res = _value(net, shape, forms, basis, clamped, target, work, spare)
                took = ok and (within or clamped_res <= tol[c])
                if took and clamped_res <= tol[c]:
                    for a in range(3):
                        x[a] = clamped[a]
                    res = clamped_res
                if took or res < best_res:
                    cell[p] = c if took else -1
                    params[p, 0], params[p, 1], params[p, 2] = x[0], x[1], x[2]
                    converged[p] = ok
                    residual[p] = res
                    inside[p] = took
                    best_res = res
                if took:
                    break
        iterations[p] = total
