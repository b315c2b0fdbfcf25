"""Compiled bind of extended lattices: candidate cells from a voxel index, Newton in the kernel.

Per point, the cells whose (slightly grown) control-net box holds it are
found through a uniform voxel grid over all boxes; each candidate, the
likeliest first (its affine projection nearest the unit box), is inverted by
the damped Newton / Levenberg-Marquardt iteration of `lattices.inversion`
(the same steps, safeguards and inside/outside classification, one point at
a time) until one takes the point.  The start is the cell's affine
projection, and the nearest of a sample grid of the cell when Newton from
there does not place the point inside.  Each point writes only its own
outputs, so results do not depend on the thread count.

Cost.  A cell is evaluated by sum factorisation (``sum_i B_i sum_j B_j
sum_k B_k P_ijk``: ``O(l m n)`` per component instead of one product per
tap and component, the Jacobian alongside), tricubic cells through loops
with constant bounds; a full Newton step is evaluated with its Jacobian,
which the next iteration reuses, so a point placed in three iterations
costs three Jacobian evaluations and one plain one.  The weight rows use the
structure of the cell's map to the controls: one addition per tap without
an extraction, per-axis factors for B-spline extraction (``(b_s M_s) (x)
(b_t M_t) (x) (b_u M_u)``), a dense map otherwise.  The parallel loops call
plain compiled functions per block of points (numba optimises those better
than the body of a parallel loop).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from .._kernels import BLOCK

__all__ = ["WEIGHT_KINDS", "voxel_index", "newton_bind", "weight_rows"]


def voxel_index(boxes: np.ndarray, margin: float, per_axis: int):
    """Uniform voxel grid over ``boxes`` ``(c, 2, 3)`` (grown by ``margin``): ``(low, size, first, cells)``.

    Voxel ``v`` (C order over ``per_axis^3``) lists the cells
    ``cells[first[v]:first[v + 1]]`` whose grown box meets it, in increasing order.
    """
    low = boxes[:, 0].min(axis=0) - margin
    high = boxes[:, 1].max(axis=0) + margin
    size = np.maximum(high - low, 1e-300) / per_axis
    lists = [[] for _ in range(per_axis ** 3)]
    for c, (lo, hi) in enumerate(boxes):
        a = np.clip(np.floor((lo - margin - low) / size).astype(int), 0, per_axis - 1)
        b = np.clip(np.floor((hi + margin - low) / size).astype(int), 0, per_axis - 1)
        for i in range(a[0], b[0] + 1):
            for j in range(a[1], b[1] + 1):
                for k in range(a[2], b[2] + 1):
                    lists[(i * per_axis + j) * per_axis + k].append(c)
    first = np.zeros(per_axis ** 3 + 1, dtype=np.int64)
    first[1:] = np.cumsum([len(v) for v in lists])
    cells = np.array([c for v in lists for c in v], dtype=np.int64)
    return low, size, first, cells


@nb.njit(cache=True, inline="always")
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


@nb.njit(cache=True, inline="always")
def _basis(n, x, b, db, low):  # pragma: no cover - compiled
    """Bernstein values ``b`` and derivatives ``db = n (B^{n-1}_{i-1} - B^{n-1}_i)`` of degree ``n`` at ``x``.

    ``b`` is the last row of the triangle whose row ``n - 1`` is ``low``: the
    same arithmetic as `_bernstein` of degree ``n``.
    """
    _bernstein(n - 1, x, low)
    saved = 0.0
    for i in range(n):
        temp = low[i]
        b[i] = saved + (1.0 - x) * temp
        saved = x * temp
    b[n] = saved
    for i in range(n + 1):
        d = 0.0
        if i >= 1:
            d += low[i - 1]
        if i <= n - 1:
            d -= low[i]
        db[i] = n * d


@nb.njit(cache=True, boundscheck=False)
def _value(net, x, target, work):  # pragma: no cover - compiled
    """``X(x) - target`` into ``work[6, :3]``, returned as its norm.

    By sum factorisation, ``X = sum_i B_i (sum_j B_j (sum_k B_k P_ijk))``, in
    the same order as `_value_jacobian` (the two agree bit for bit).
    Tricubic cells take a copy of the loops with constant bounds (unrolled
    by the compiler; the same arithmetic).
    """
    l, m, n = net.shape[0] - 1, net.shape[1] - 1, net.shape[2] - 1
    if l == 3 and m == 3 and n == 3:
        return _evaluate(net, x, target, work, work, False, 3, 3, 3)
    return _evaluate(net, x, target, work, work, False, l, m, n)


@nb.njit(cache=True, boundscheck=False)
def _value_jacobian(net, x, target, work, jac):  # pragma: no cover - compiled
    """As `_value`, and ``dX/dx`` into ``jac`` (columns: ``d/ds``, ``d/dt``, ``d/du``)."""
    l, m, n = net.shape[0] - 1, net.shape[1] - 1, net.shape[2] - 1
    if l == 3 and m == 3 and n == 3:
        return _evaluate(net, x, target, work, jac, True, 3, 3, 3)
    return _evaluate(net, x, target, work, jac, True, l, m, n)


@nb.njit(cache=True, boundscheck=False, inline="always")
def _evaluate(net, x, target, work, jac, want, l, m, n):  # pragma: no cover - compiled
    """`_value` (``want`` False) or `_value_jacobian` (True) of degree ``(l, m, n)``; inlined with constant
    ``want`` (and degree), so the compiler drops the unused parts."""
    if want:
        _basis(l, x[0], work[0], work[1], work[7])
        _basis(m, x[1], work[2], work[3], work[7])
        _basis(n, x[2], work[4], work[5], work[7])
    else:
        _bernstein(l, x[0], work[0])
        _bernstein(m, x[1], work[2])
        _bernstein(n, x[2], work[4])
    x0 = x1 = x2 = 0.0
    s0 = s1 = s2 = t0 = t1 = t2 = u0 = u1 = u2 = 0.0
    for i in range(l + 1):
        b0 = b1 = b2 = 0.0
        bt0 = bt1 = bt2 = bu0 = bu1 = bu2 = 0.0
        for j in range(m + 1):
            a0 = a1 = a2 = 0.0
            au0 = au1 = au2 = 0.0
            for k in range(n + 1):
                bk = work[4, k]
                p0, p1, p2 = net[i, j, k, 0], net[i, j, k, 1], net[i, j, k, 2]
                a0, a1, a2 = a0 + bk * p0, a1 + bk * p1, a2 + bk * p2
                if want:
                    dbk = work[5, k]
                    au0, au1, au2 = au0 + dbk * p0, au1 + dbk * p1, au2 + dbk * p2
            bj = work[2, j]
            b0, b1, b2 = b0 + bj * a0, b1 + bj * a1, b2 + bj * a2
            if want:
                dbj = work[3, j]
                bt0, bt1, bt2 = bt0 + dbj * a0, bt1 + dbj * a1, bt2 + dbj * a2
                bu0, bu1, bu2 = bu0 + bj * au0, bu1 + bj * au1, bu2 + bj * au2
        bi = work[0, i]
        x0, x1, x2 = x0 + bi * b0, x1 + bi * b1, x2 + bi * b2
        if want:
            dbi = work[1, i]
            s0, s1, s2 = s0 + dbi * b0, s1 + dbi * b1, s2 + dbi * b2
            t0, t1, t2 = t0 + bi * bt0, t1 + bi * bt1, t2 + bi * bt2
            u0, u1, u2 = u0 + bi * bu0, u1 + bi * bu1, u2 + bi * bu2
    if want:
        jac[0, 0], jac[1, 0], jac[2, 0] = s0, s1, s2
        jac[0, 1], jac[1, 1], jac[2, 1] = t0, t1, t2
        jac[0, 2], jac[1, 2], jac[2, 2] = u0, u1, u2
    r0, r1, r2 = x0 - target[0], x1 - target[1], x2 - target[2]
    work[6, 0], work[6, 1], work[6, 2] = r0, r1, r2
    return np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@nb.njit(cache=True, inline="always")
def _solve3(m, rhs, out):  # pragma: no cover - compiled
    """``m @ out = rhs`` by the adjugate (rows of ``m``); ``out = 0`` when singular."""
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
        return
    out[0] = (c00 * rhs[0] + c10 * rhs[1] + c20 * rhs[2]) / det
    out[1] = (c01 * rhs[0] + c11 * rhs[1] + c21 * rhs[2]) / det
    out[2] = (c02 * rhs[0] + c12 * rhs[1] + c22 * rhs[2]) / det


@nb.njit(cache=True, boundscheck=False)
def _newton(net, target, x, tol, max_iter, singular, max_step, halvings, work, jac, spare, normal, rhs, step,
            trial):  # pragma: no cover - compiled
    """Damped Newton / Levenberg-Marquardt from ``x`` (updated); returns ``(converged, iterations, residual)``.

    The steps of `lattices.inversion`: Newton where ``J`` is well conditioned
    and undamped, else Levenberg-Marquardt; steps longer than ``max_step``
    shortened; a step that does not lower the residual halved up to
    ``halvings`` times; damping down 10x after an accepted step, up 10x
    (from 1e-3) after a rejected one, giving up above 1e8; iterates kept
    within four widths of the box.  A full step is evaluated with its
    Jacobian (into ``spare``), which the next iteration reuses when the step
    is taken; ``residual`` is ``|X(x) - target|`` at the returned ``x``.
    """
    damping = 0.0
    res = _value_jacobian(net, x, target, work, jac)
    r0, r1, r2 = work[6, 0], work[6, 1], work[6, 2]
    fresh = True                                   # jac holds J(x)
    for it in range(max_iter):
        if not fresh:
            res = _value_jacobian(net, x, target, work, jac)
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
        small = res <= tol
        alpha = 1.0
        accepted = False
        carried = False
        for h in range(halvings + 1):
            if h > 0:
                if small:
                    break
                alpha *= 0.5
            for a in range(3):
                trial[a] = min(max(x[a] + alpha * step[a], -4.0), 5.0)
            if h == 0 and not small:               # the likely next iterate: its Jacobian too
                trial_res = _value_jacobian(net, trial, target, work, spare)
            else:
                trial_res = _value(net, trial, target, work)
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
    return res <= tol, max_iter, res


@nb.njit(parallel=True, cache=True)
def newton_bind(points, nets, boxes, margin, origins, inverses, samples, sample_params, tol, boundary, max_iter,
                singular, max_step, halvings, voxel_low, voxel_size, per_axis, voxel_first, voxel_cells,
                cell, params, converged, residual, iterations, inside, attempted):  # pragma: no cover - compiled
    """Invert every point through its candidate cells, the likeliest first, until one takes it.

    ``nets`` ``(c, l+1, m+1, n+1, 3)``; ``boxes`` ``(c, 2, 3)`` (grown by
    ``margin`` here); the affine projection of cell ``c`` is ``(x -
    origins[c]) @ inverses[c].T``; ``samples[c]`` are the cell's points at
    ``sample_params``; ``tol`` ``(c,)`` absolute tolerances.  Outputs as in
    `Extended.bind`'s report: per point the cell that took it (-1: none),
    its parameters, whether Newton converged, the residual, the iterations
    over all candidates, inside, and whether any cell's box held it.  A
    candidate's attempt replaces the current one when it is inside or has a
    smaller residual.
    """
    n = points.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        _bind_points(blk * BLOCK, min(n, (blk + 1) * BLOCK), points, nets, boxes, margin, origins, inverses, samples,
                     sample_params, tol, boundary, max_iter, singular, max_step, halvings, voxel_low, voxel_size,
                     per_axis, voxel_first, voxel_cells, cell, params, converged, residual, iterations, inside,
                     attempted)


@nb.njit(cache=True, boundscheck=False)
def _bind_points(first, last, points, nets, boxes, margin, origins, inverses, samples, sample_params, tol, boundary,
                 max_iter, singular, max_step, halvings, voxel_low, voxel_size, per_axis, voxel_first, voxel_cells,
                 cell, params, converged, residual, iterations, inside, attempted):  # pragma: no cover - compiled
    """Points ``first:last`` of `newton_bind` (a plain loop: compiled apart from the parallel one)."""
    width = max(nets.shape[1], nets.shape[2], nets.shape[3]) + 1
    work = np.empty((8, width))
    jac = np.empty((3, 3))
    spare = np.empty((3, 3))
    normal = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.empty(3)
    trial = np.empty(3)
    x = np.empty(3)
    clamped = np.empty(3)
    target = np.empty(3)
    order = np.empty(nets.shape[0], dtype=np.int64)
    order_key = np.empty(nets.shape[0])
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
        best_res = np.inf
        total = 0
        count = 0
        if not outside_grid:
            # Candidates: the cells whose box holds the point, the likeliest first (the
            # projection nearest the unit box), then, for any left, Newton again from
            # the nearest sample of each.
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
                k = count                      # insertion sort by (away, cell)
                while k > 0 and order_key[k - 1] > away:
                    order[k] = order[k - 1]
                    order_key[k] = order_key[k - 1]
                    k -= 1
                order[k] = c
                order_key[k] = away
                count += 1
            if count:
                attempted[p] = True
        for start in range(2):
            if inside[p]:
                break
            for q in range(count):
                c = order[q]
                net = nets[c]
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
                ok, its, res = _newton(net, target, x, tol[c], max_iter, singular, max_step, halvings, work,
                                       jac, spare, normal, rhs, step, trial)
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
                    clamped_res = _value(net, clamped, target, work)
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


#: How `weight_rows` takes a cell's Bernstein products to its columns (the ``kind`` argument is the index).
WEIGHT_KINDS = ("dense", "slots", "tensor")


@nb.njit(parallel=True, cache=True)
def weight_rows(cell, params, degree, kind, maps, slots, axis0, axis1, axis2, sizes, position, columns, widths,
                indptr, indices, data):  # pragma: no cover - compiled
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
    """
    n = cell.size
    for blk in prange((n + BLOCK - 1) // BLOCK):
        _weight_rows(blk * BLOCK, min(n, (blk + 1) * BLOCK), cell, params, degree, kind, maps, slots, axis0, axis1,
                     axis2, sizes, position, columns, widths, indptr, indices, data)


@nb.njit(cache=True, boundscheck=False)
def _weight_rows(first, last, cell, params, degree, kind, maps, slots, axis0, axis1, axis2, sizes, position, columns,
                 widths, indptr, indices, data):  # pragma: no cover - compiled
    """Rows ``first:last`` of `weight_rows`."""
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


@nb.njit(cache=True, inline="always")
def _apply(values, matrix, width, out):  # pragma: no cover - compiled
    """``out[:width] = values @ matrix[:, :width]``."""
    for a in range(width):
        total = 0.0
        for i in range(values.size):
            total += values[i] * matrix[i, a]
        out[a] = total
