"""Compiled (numba) inner loops of `lattices.geometry.sibson`.

`locate` walks the Delaunay triangulation to the simplex holding each query;
`natural_neighbour_rows` builds, per query, the Bowyer-Watson cavity and the
exact stolen volumes (or the Laplace facet areas).  The derivation is in the
docstring of `lattices.geometry.sibson`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

#: Walk steps before a query is handed to Qhull's own point location.
MAX_WALK = 4096
#: Edges of a tetrahedron / triangle (pairs of vertex positions) and, per edge,
#: the other positions: the facets opposite them are the facets holding the edge.
EDGES = (np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]),
         np.array([[0, 1], [0, 2], [1, 2]]))
OTHERS = (np.array([[2, 3], [1, 3], [1, 2], [0, 3], [0, 2], [0, 1]]),
          np.array([[2, 2], [1, 1], [0, 0]]))
EDGES3, OTHERS3 = EDGES[0], OTHERS[0]
EDGES2, OTHERS2 = EDGES[1], OTHERS[1]


@nb.njit(cache=True, boundscheck=False, nogil=True)
def locate(queries, start, transform, neighbors, eps):
    """Simplex holding each query by a visibility walk (-1 outside, -2 unresolved).

    ``start`` is a simplex near each query; ``transform`` is Qhull's
    barycentric transform (NaN rows for flat simplices).
    """
    n, dim = queries.shape
    out = np.empty(n, dtype=np.int64)
    bary = np.empty(dim + 1)
    for q in range(n):
        t = start[q]
        found = -2
        for _ in range(MAX_WALK):
            if not np.isfinite(transform[t, dim, 0]):
                break
            last = 1.0
            for a in range(dim):
                value = 0.0
                for b in range(dim):
                    value += transform[t, a, b] * (queries[q, b] - transform[t, dim, b])
                bary[a] = value
                last -= value
            bary[dim] = last
            worst, k = -eps, -1
            for a in range(dim + 1):
                if bary[a] < worst:
                    worst, k = bary[a], a
            if k < 0:
                found = t
                break
            t = neighbors[t, k]
            if t < 0:
                found = -1
                break
        out[q] = found
    return out


@nb.njit(cache=True, boundscheck=False, inline="always")
def _power(centres, radii2, t, x):
    """``R^2 - |c - x|^2``: positive when ``x`` is inside the circumsphere of ``t``."""
    value = radii2[t]
    for a in range(x.shape[0]):
        diff = centres[t, a] - x[a]
        value -= diff * diff
    return value


@nb.njit(cache=True, boundscheck=False, inline="always")
def _triangle_area(face_q, f, centres, t, ends, c, k):
    """Area of the triangle (face_q[f], centres[t], ends[c, k]) in 3-D."""
    q0, q1, q2 = face_q[f, 0], face_q[f, 1], face_q[f, 2]
    u0, u1, u2 = centres[t, 0] - q0, centres[t, 1] - q1, centres[t, 2] - q2
    v0, v1, v2 = ends[c, k, 0] - q0, ends[c, k, 1] - q1, ends[c, k, 2] - q2
    c0 = u1 * v2 - u2 * v1
    c1 = u2 * v0 - u0 * v2
    c2 = u0 * v1 - u1 * v0
    return 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)


@nb.njit(cache=True, boundscheck=False)
def _query_row(x, t0, sites, interior, simplices, neighbors, centres, radii2, power_tol, hull_tol, laplace,
               mark, cavity, powers, ends, local, faces, face_q, face_has, face_area, face_ends,
               verts, vol, lv, cav_face, bnd, stamp):
    """Natural-neighbour weights of one query into ``verts[:K]``, ``vol[:K]``.

    Returns ``K`` (number of neighbours), ``-1`` if the hull is touched
    (``x`` on the convex hull: reported outside) or ``-2`` if a scratch
    array is too small (the caller grows them and retries).
    """
    dim = sites.shape[1]
    nv = dim + 1
    cap = cavity.shape[0]
    # -- the Bowyer-Watson cavity: simplices whose circumsphere holds x ------
    n_cav = 1
    cavity[0] = t0
    powers[0] = max(_power(centres, radii2, t0, x), 0.0)
    mark[t0] = stamp
    head = 0
    while head < n_cav:
        t = cavity[head]
        head += 1
        for k in range(nv):
            nb_ = neighbors[t, k]
            if nb_ < 0 or mark[nb_] == stamp or mark[nb_] == -stamp:
                continue
            p = _power(centres, radii2, nb_, x)
            if p > power_tol * radii2[nb_]:
                if n_cav >= cap:
                    return -2
                mark[nb_] = stamp
                cavity[n_cav] = nb_
                powers[n_cav] = p
                n_cav += 1
            else:
                mark[nb_] = -stamp
    # -- local vertex numbering -------------------------------------------
    n_loc = 0
    kcap = verts.shape[0]
    for c in range(n_cav):
        t = cavity[c]
        for k in range(nv):
            v = simplices[t, k]
            if local[v, 0] != stamp:
                if n_loc >= kcap:
                    return -2
                local[v, 0] = stamp
                local[v, 1] = n_loc
                verts[n_loc] = v
                n_loc += 1
            lv[c, k] = local[v, 1]
    # -- vertices of the new cell on the old Voronoi edges leaving the cavity --
    for c in range(n_cav):
        t = cavity[c]
        for k in range(nv):
            nb_ = neighbors[t, k]
            bnd[c, k] = not (nb_ >= 0 and mark[nb_] == stamp)
            if not bnd[c, k]:
                for a in range(dim):
                    ends[c, k, a] = 0.5 * (centres[t, a] + centres[nb_, a])
                continue
            if nb_ >= 0:
                # the edge from c_T to c_N meets the bisector of x where the power vanishes
                p_n = _power(centres, radii2, nb_, x)
                s = powers[c] / (powers[c] - min(p_n, 0.0)) if powers[c] > 0.0 else 0.0
                s = min(max(s, 0.0), 1.0)
                for a in range(dim):
                    ends[c, k, a] = centres[t, a] + s * (centres[nb_, a] - centres[t, a])
            else:
                # a hull facet: the old edge is the ray from c_T along the outward normal
                f0 = simplices[t, (k + 1) % nv]
                f1 = simplices[t, (k + 2) % nv]
                if dim == 2:
                    n0 = sites[f1, 1] - sites[f0, 1]
                    n1 = sites[f0, 0] - sites[f1, 0]
                    n2 = 0.0
                else:
                    f2 = simplices[t, (k + 3) % nv]
                    u0, u1, u2 = sites[f1, 0] - sites[f0, 0], sites[f1, 1] - sites[f0, 1], sites[f1, 2] - sites[f0, 2]
                    w0, w1, w2 = sites[f2, 0] - sites[f0, 0], sites[f2, 1] - sites[f0, 1], sites[f2, 2] - sites[f0, 2]
                    n0 = u1 * w2 - u2 * w1
                    n1 = u2 * w0 - u0 * w2
                    n2 = u0 * w1 - u1 * w0
                length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                n0, n1, n2 = n0 / length, n1 / length, n2 / length
                # outward: away from a point inside the (convex) hull; flat simplices
                # on the hull have no opposite vertex off the facet's plane
                side = n0 * (interior[0] - sites[f0, 0]) + n1 * (interior[1] - sites[f0, 1])
                distance = n0 * (sites[f0, 0] - x[0]) + n1 * (sites[f0, 1] - x[1])
                if dim == 3:
                    side += n2 * (interior[2] - sites[f0, 2])
                    distance += n2 * (sites[f0, 2] - x[2])
                if side > 0.0:
                    n0, n1, n2, distance = -n0, -n1, -n2, -distance
                if distance <= hull_tol:
                    return -1
                s = powers[c] / (2.0 * distance)
                ends[c, k, 0] = centres[t, 0] + s * n0
                ends[c, k, 1] = centres[t, 1] + s * n1
                if dim == 3:
                    ends[c, k, 2] = centres[t, 2] + s * n2
    # -- faces B_ij of the stolen regions: one per Delaunay edge of the cavity --
    if dim == 3:
        edges, others = EDGES3, OTHERS3
    else:
        edges, others = EDGES2, OTHERS2
    n_edges = edges.shape[0]
    n_face = 0
    fcap = face_area.shape[0]
    for c in range(n_cav):
        for e in range(n_edges):
            a = lv[c, edges[e, 0]]
            b = lv[c, edges[e, 1]]
            if a > b:
                a, b = b, a
            f = faces[a, b]
            if f < 0:
                if n_face >= fcap:
                    for g in range(n_face):
                        faces[face_ends[g, 0], face_ends[g, 1]] = -1
                    return -2
                f = n_face
                faces[a, b] = f
                face_ends[f, 0] = a
                face_ends[f, 1] = b
                face_has[f] = False
                face_area[f] = 0.0
                n_face += 1
            cav_face[c, e] = f
    if dim == 3:
        # fan centre of each face: a vertex of it on the new cell if there is one,
        # so that the closing edge on the bisector of x adds nothing
        for c in range(n_cav):
            for e in range(n_edges):
                f = cav_face[c, e]
                if face_has[f]:
                    continue
                for side in range(2):
                    k = others[e, side]
                    if bnd[c, k]:
                        face_has[f] = True
                        face_q[f, 0] = ends[c, k, 0]
                        face_q[f, 1] = ends[c, k, 1]
                        face_q[f, 2] = ends[c, k, 2]
                        break
        for c in range(n_cav):
            t = cavity[c]
            for e in range(n_edges):
                f = cav_face[c, e]
                if not face_has[f]:
                    face_has[f] = True
                    face_q[f, 0] = centres[t, 0]
                    face_q[f, 1] = centres[t, 1]
                    face_q[f, 2] = centres[t, 2]
        # area of B_ij: fan of |triangles| over the (half) Voronoi edges around edge ij
        for c in range(n_cav):
            t = cavity[c]
            for e in range(n_edges):
                f = cav_face[c, e]
                face_area[f] += (_triangle_area(face_q, f, centres, t, ends, c, others[e, 0])
                                 + _triangle_area(face_q, f, centres, t, ends, c, others[e, 1]))
    else:
        for c in range(n_cav):
            t = cavity[c]
            for e in range(n_edges):
                k = others[e, 0]
                d0 = ends[c, k, 0] - centres[t, 0]
                d1 = ends[c, k, 1] - centres[t, 1]
                face_area[cav_face[c, e]] += np.sqrt(d0 * d0 + d1 * d1)
    # -- stolen volumes (cones from the midpoint of x and p_i) or Laplace areas --
    for i in range(n_loc):
        vol[i] = 0.0
    for f in range(n_face):
        a, b = face_ends[f, 0], face_ends[f, 1]
        faces[a, b] = -1
        area = face_area[f]
        if area == 0.0:
            continue
        ia, ib = verts[a], verts[b]
        gap2 = 0.0
        along_a = 0.0   # (p_b - p_a).(p_b - x)
        along_b = 0.0   # (p_a - p_b).(p_a - x)
        for e in range(dim):
            g = sites[ib, e] - sites[ia, e]
            gap2 += g * g
            along_a += g * (sites[ib, e] - x[e])
            along_b -= g * (sites[ia, e] - x[e])
        gap = np.sqrt(gap2)
        if laplace:
            # -(n_ab . n_a) with n_a from x to p_a: (p_b - p_a).(p_a - x) = gap2 - along_a
            vol[a] += area * (gap2 - along_a) / gap
            vol[b] += area * (gap2 - along_b) / gap
        else:
            vol[a] += area * along_a / (2.0 * gap * dim)
            vol[b] += area * along_b / (2.0 * gap * dim)
    if laplace:
        for i in range(n_loc):
            d2 = 0.0
            for e in range(dim):
                d2 += (sites[verts[i], e] - x[e]) ** 2
            # area(A_i) / |x - p_i|, with the 1/|x - p_i| of n_i folded in
            vol[i] = max(vol[i], 0.0) / d2
    return n_loc


@nb.njit(cache=True)
def _scratch(cap, kcap, fcap, dim):
    """Work arrays of `_query_row` for ``cap`` cavity simplices, ``kcap`` neighbours, ``fcap`` faces."""
    nv = dim + 1
    return (np.empty(cap, dtype=np.int64), np.empty(cap), np.empty((cap, nv, dim)),
            -np.ones((kcap, kcap), dtype=np.int64), np.empty((fcap, dim)), np.zeros(fcap, dtype=np.bool_),
            np.empty(fcap), np.empty((fcap, 2), dtype=np.int64), np.empty(kcap, dtype=np.int64), np.empty(kcap),
            np.empty((cap, nv), dtype=np.int64), np.empty((cap, 6), dtype=np.int64), np.empty((cap, nv), dtype=np.bool_))


@nb.njit(cache=True, boundscheck=False, nogil=True)
def natural_neighbour_rows(queries, located, sites, interior, simplices, neighbors, centres, radii2,
                           snap2, power_tol, hull_tol, laplace, drop):
    """CSR pieces ``(indptr, indices, data)`` and the outside mask of every query."""
    n, dim = queries.shape
    nv = dim + 1
    m = simplices.shape[0]
    mark = np.zeros(m, dtype=np.int64)
    local = np.zeros((sites.shape[0], 2), dtype=np.int64)
    cap, kcap, fcap = 64, 64, 256
    (cavity, powers, ends, faces, face_q, face_has, face_area, face_ends, verts, vol, lv, cav_face,
     bnd) = _scratch(cap, kcap, fcap, dim)
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices = np.empty(max(16, n * (4 * dim)), dtype=np.int64)
    data = np.empty(indices.shape[0])
    outside = np.zeros(n, dtype=np.bool_)
    used = 0
    for q in range(n):
        x = queries[q]
        t0 = located[q]
        count = 0
        if t0 < 0:
            outside[q] = True
        else:
            nearest, best = -1, np.inf
            for k in range(nv):
                v = simplices[t0, k]
                d2 = 0.0
                for e in range(dim):
                    d2 += (sites[v, e] - x[e]) ** 2
                if d2 < best:
                    nearest, best = v, d2
            if best <= snap2:
                count = -3
            else:
                while True:
                    count = _query_row(x, t0, sites, interior, simplices, neighbors, centres, radii2, power_tol, hull_tol,
                                       laplace, mark, cavity, powers, ends, local, faces, face_q, face_has,
                                       face_area, face_ends, verts, vol, lv, cav_face, bnd, q + 1)
                    if count != -2:
                        break
                    cap, kcap, fcap = 2 * cap, 2 * kcap, 2 * fcap
                    (cavity, powers, ends, faces, face_q, face_has, face_area, face_ends, verts, vol, lv,
                     cav_face, bnd) = _scratch(cap, kcap, fcap, dim)
                    mark[:] = 0
                    local[:, 0] = 0
            if count == -1:
                outside[q] = True
                count = 0
        need = used + max(count, 1)
        if need > indices.shape[0]:
            grown = max(need, 2 * indices.shape[0])
            indices2 = np.empty(grown, dtype=np.int64)
            data2 = np.empty(grown)
            indices2[:used] = indices[:used]
            data2[:used] = data[:used]
            indices, data = indices2, data2
        if count == -3:
            indices[used] = nearest
            data[used] = 1.0
            used += 1
        elif count > 0:
            total = 0.0
            for i in range(count):
                if vol[i] > 0.0:
                    total += vol[i]
            kept_total = 0.0
            for i in range(count):
                if vol[i] > drop * total:
                    kept_total += vol[i]
            for i in range(count):
                if vol[i] > drop * total:
                    indices[used] = verts[i]
                    data[used] = vol[i] / kept_total
                    used += 1
        indptr[q + 1] = used
    return indptr, indices[:used], data[:used], outside
