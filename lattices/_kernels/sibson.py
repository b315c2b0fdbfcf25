"""Natural neighbours: Sibson and Laplace coordinates over a Delaunay triangulation, and the Dirichlet deformer.

Once per triangulation, `orientations` orients the simplices consistently
from their determinants and `merge_slivers` merges the slivers of nearly
cospherical sites with their neighbours (the determinants and the lifted
hyperplanes of the simplices are computed in numpy beforehand, by
`lattices.geometry.sibson`: a pass per simplex compiles into no less code
than it runs, and numpy needs no compile); per query, `locate` walks to the simplex holding it
and `natural_neighbour_rows` builds the Bowyer-Watson cavity and the exact
stolen volumes (or the Laplace facet areas).  The derivation is in the
docstring of `lattices.geometry.sibson`.  `smoothed_rows` and `add_weighted`
are the Dirichlet deformer's (`lattices.backends.dirichlet`): its degree 2 / 3
weights, and ``points + W @ displacement`` for its sparse weights.

Every simplex's lifted hyperplane and circumcentre are one row of ``planes``,
``(m, 3 d + 1)``: the anchor vertex ``o_t`` (columns ``0 .. d-1``), ``α_t``
(``d .. 2d-1``), ``β_t`` (``2d``) and the centre ``c_t`` (``2d+1 .. 3d``).
The queries visit simplices in no order, and one row serves each visit from
one cache line or two.

Every kernel serves both dimensions (``d = 2, 3``) in one specialisation, the
dimension being read from the arrays' shapes.  Compiled helpers receive their
sizes as variables (``np.int64`` values or array shapes), never as constants,
so that numba compiles no ``Literal[int]`` variant of them.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import kernel

__all__ = ["DEGENERATE_FACET", "MAX_WALK", "add_weighted", "locate", "merge_slivers", "natural_neighbour_rows",
           "orientations", "smoothed_rows"]

#: A facet whose area is below this times its longest edge^2 has no normal.
DEGENERATE_FACET = 1e-12
#: Walk steps before a query is handed to Qhull's own point location.
MAX_WALK = 4096
#: Edges of a tetrahedron / triangle (pairs of vertex positions) and, per edge,
#: the other positions: the facets opposite them are the facets holding the edge.
EDGES = (np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]),
         np.array([[0, 1], [0, 2], [1, 2]]))
OTHERS = (np.array([[2, 3], [1, 3], [1, 2], [0, 3], [0, 2], [0, 1]]),
          np.array([[2, 2], [1, 1], [0, 0]]))
EDGES3, OTHERS3 = EDGES[0], OTHERS[0]
#: Parity of the permutation (edge, others) of a tetrahedron's positions, per edge.
EDGE_PARITY3 = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
EDGES2, OTHERS2 = EDGES[1], OTHERS[1]


@kernel(fixed={"solid": "bool"}, boundscheck=False, nogil=True)
def locate(queries, start, sites, simplices, neighbors, orientation, solid, eps, flat_eps, reach):
    """Simplex holding each query by a visibility walk (-1 outside, -2 unresolved).

    ``start`` is a simplex near each query.  The walk crosses the facet the
    query is farthest beyond, measured along the facets' outward normals,
    which the consistent ``orientation`` gives even where a simplex has no
    volume (Qhull triangulates cospherical sites with flat simplices, and
    the rounded determinant of a sliver may have either sign).  It stops in
    a ``solid`` simplex whose barycentric coordinates of the query are all
    above ``-eps`` (a flat one is left by a facet the query is beyond by
    more than ``flat_eps``, else by any but the way in); it never turns back into the simplex it came from
    while another way is open, and leaves the hull only from a ``solid``
    simplex (Qhull may fold a flat one so that its hull facet faces inward)
    and only when the query is more than ``reach`` beyond it.
    """
    n, dim = queries.shape
    nv = dim + 1
    out = np.empty(n, dtype=np.int64)
    normal = np.empty(dim)
    for q in range(n):
        t = start[q]
        previous = -1
        found = -2
        for _ in range(MAX_WALK):
            # In a solid simplex the unnormalised outward normals (all twice a
            # facet area) rank the facets as the barycentric coordinates do, and
            # the query is inside when every side is within eps times the volume.
            # Flat ones are crossed by distances, along unit normals.
            solid_t = solid[t]
            # np.int64, not the constant -1: a literal would compile a variant of `_outward`
            beyond, k_out, farthest, k, back, k_back, volume = (-np.inf, np.int64(-1), -np.inf, np.int64(-1),
                                                                -np.inf, np.int64(-1), 0.0)
            for j in range(nv):
                _outward(sites, simplices, orientation, t, j, normal, not solid_t)
                f = simplices[t, (j + 1) % nv]
                distance = 0.0
                for a in range(dim):
                    distance += normal[a] * (queries[q, a] - sites[f, a])
                if solid_t and j == 0:
                    for a in range(dim):
                        volume -= normal[a] * (sites[simplices[t, 0], a] - sites[f, a])
                if neighbors[t, j] < 0:
                    if solid_t and distance > beyond:
                        beyond, k_out = distance, j
                elif neighbors[t, j] == previous:
                    back, k_back = distance, j
                elif distance > farthest:
                    farthest, k = distance, j
            tolerance = eps * volume if solid_t else flat_eps
            if beyond > tolerance:
                _outward(sites, simplices, orientation, t, k_out, normal, np.bool_(True))
                f = simplices[t, (k_out + 1) % nv]
                distance = 0.0
                for a in range(dim):
                    distance += normal[a] * (queries[q, a] - sites[f, a])
                if distance > reach:
                    found = -1
                    break
            if farthest <= tolerance:
                if back > tolerance:
                    k = k_back
                elif solid_t:
                    found = t
                    break
                elif k < 0:
                    k = k_back
            if k < 0:
                break
            previous = t
            t = neighbors[t, k]
        out[q] = found
    return out


@nb.njit(cache=True, boundscheck=False)
def _lifted(planes, t, x):
    """``ĥ_t(x) = α_t · (x - o_t) + β_t |x - o_t|^2``: positive when ``x`` is inside the circumsphere of ``t``.

    Compiled twice, by design: for the writable ``planes`` that `merge_slivers`
    completes and for the read-only ones that the queries receive.
    """
    dim = x.shape[0]
    value = 0.0
    square = 0.0
    for a in range(dim):
        diff = x[a] - planes[t, a]
        value += planes[t, dim + a] * diff
        square += diff * diff
    return value + planes[t, 2 * dim] * square


@nb.njit(cache=True, boundscheck=False)
def _outward(sites, simplices, orientation, t, k, normal, unit):
    """Outward normal of the facet of ``t`` opposite its vertex ``k`` into ``normal``: of unit length if
    ``unit`` (zero for a facet of collinear sites, which has no plane, so that no side of it is beyond),
    else of length twice the facet's area (3-D) or its length (2-D).

    ``∇_{v_k} det[v_1 - v_0, ..., v_d - v_0]`` points from the facet towards
    ``v_k`` in a positively oriented simplex; it is ``(-1)^k perp(a_1 - a_0)``
    in 2-D and ``(-1)^(k+1) (a_1 - a_0) × (a_2 - a_0)`` in 3-D, ``a`` being
    the facet's vertices in their order in the simplex.  Built from the
    facet alone and the simplex's orientation, so it is right for flat
    simplices too.  Returns the facet's size (its longest edge from ``a_0``).

    Callers pass ``unit`` as a variable (``np.bool_(True)``), never the
    constant ``True``, which would compile a ``Literal[bool]`` variant.
    """
    dim = sites.shape[1]
    # the facet's positions in increasing order
    a0 = simplices[t, 1 if k == 0 else 0]
    a1 = simplices[t, 2 if k <= 1 else 1]
    a2 = simplices[t, (3 if k <= 2 else 2) if dim == 3 else 0]
    sign = orientation[t] * (1.0 if k % 2 == 0 else -1.0)     # outward = -gradient
    if dim == 2:
        u0 = sites[a1, 0] - sites[a0, 0]
        u1 = sites[a1, 1] - sites[a0, 1]
        normal[0], normal[1] = sign * u1, -sign * u0          # -(-1)^k perp(u), perp(u) = (-u1, u0)
        size = np.sqrt(u0 * u0 + u1 * u1)
    else:
        u0, u1, u2 = sites[a1, 0] - sites[a0, 0], sites[a1, 1] - sites[a0, 1], sites[a1, 2] - sites[a0, 2]
        w0, w1, w2 = sites[a2, 0] - sites[a0, 0], sites[a2, 1] - sites[a0, 1], sites[a2, 2] - sites[a0, 2]
        normal[0] = sign * (u1 * w2 - u2 * w1)
        normal[1] = sign * (u2 * w0 - u0 * w2)
        normal[2] = sign * (u0 * w1 - u1 * w0)
        size = max(np.sqrt(u0 * u0 + u1 * u1 + u2 * u2), np.sqrt(w0 * w0 + w1 * w1 + w2 * w2))
    if unit:
        length = 0.0
        for a in range(dim):
            length += normal[a] * normal[a]
        length = np.sqrt(length)
        scale = length if length > DEGENERATE_FACET * size ** (dim - 1) else np.inf
        for a in range(dim):
            normal[a] /= scale
    return size


@kernel(boundscheck=False)
def orientations(det, longest, simplices, neighbors, reliable):
    """Orientation (+1 / -1) of every simplex, consistent over the triangulation.

    ``det`` is ``det[v_1 - v_0, ..., v_d - v_0]`` of every simplex and
    ``longest`` its longest edge from ``v_0`` (computed in numpy by
    `lattices.geometry.sibson`).  Simplices whose volume is at least
    ``reliable`` times their longest edge^d take the sign of their determinant; the others (flat or nearly so, where
    the sign of a rounded determinant means nothing) take the sign their
    neighbours imply: across a shared facet two consistently oriented
    simplices list their vertices as an odd permutation of each other after
    the two opposite vertices are exchanged.
    """
    m, nv = simplices.shape
    dim = nv - 1
    sign = np.zeros(m)
    queue = np.empty(m, dtype=np.int64)
    tail = 0
    for t in range(m):
        if abs(det[t]) >= reliable * longest[t] ** dim:
            sign[t] = 1.0 if det[t] > 0.0 else -1.0
            queue[tail] = t
            tail += 1
    if tail == 0:
        # no simplex can be trusted: start from the one of largest relative volume
        best, t_best = -1.0, 0
        for t in range(m):
            if longest[t] > 0.0 and abs(det[t]) / longest[t] ** dim > best:
                best, t_best = abs(det[t]) / longest[t] ** dim, t
        sign[t_best] = 1.0 if det[t_best] >= 0.0 else -1.0
        queue[0] = t_best
        tail = 1
    listed = np.empty(nv, dtype=np.int64)
    head = 0
    while head < tail:
        t = queue[head]
        head += 1
        for k in range(nv):
            n = neighbors[t, k]
            if n < 0 or sign[n] != 0.0:
                continue
            # the vertex of n across the facet, in place of vertex k of t
            for j in range(nv):
                listed[j] = simplices[t, j]
            for j in range(nv):
                v = simplices[n, j]
                shared = False
                for i in range(nv):
                    if i != k and simplices[t, i] == v:
                        shared = True
                if not shared:
                    listed[k] = v
            # parity of the permutation taking `listed` to the vertex list of n
            inversions = 0
            for i in range(nv):
                for j in range(i + 1, nv):
                    pi, pj = 0, 0
                    for r in range(nv):
                        if listed[r] == simplices[n, i]:
                            pi = r
                        if listed[r] == simplices[n, j]:
                            pj = r
                    if pi > pj:
                        inversions += 1
            parity = 1.0 if inversions % 2 == 0 else -1.0
            sign[n] = -parity * sign[t]
            queue[tail] = n
            tail += 1
    for t in range(m):
        if sign[t] == 0.0:
            sign[t] = 1.0
    return sign


@kernel(outputs=("planes", "kinds", "done"), fixed={"kinds": "int8", "done": "bool"}, boundscheck=False)
def merge_slivers(sites, simplices, neighbors, orientation, planes, kinds, quality, done, sliver, fit):
    """Merge the simplices without a sphere of their own with a neighbour; returns ``(own, complete)``.

    ``planes``, ``kinds``, ``quality`` and ``done`` (the simplex has a sphere
    or is flat) are the per-simplex hyperplanes of
    `lattices.geometry.sibson.lifted_hyperplanes` (see the module docstring
    for the row layout); ``planes``, ``kinds`` and ``done`` are updated in
    place.  Returns ``own (m,)`` (the simplex keeps a sphere of its own) and
    whether every simplex was settled.
    """
    m = simplices.shape[0]
    dim = sites.shape[1]
    nv = dim + 1
    normal = np.empty(dim + 1)
    # A sliver that Qhull kept although it is not locally Delaunay with a
    # neighbour (a far vertex inside the other's sphere, tested both ways:
    # Qhull decides within its round-off, and the sphere of a sliver of nearly
    # cospherical sites is not determined by them to that precision) is not a
    # Voronoi vertex of the sites: it is merged like a cospherical one.  The
    # far vertex misses the neighbour's sphere by that round-off only.
    suspect = np.zeros(m, dtype=np.bool_)
    for t in range(m):
        if not done[t] or quality[t] >= sliver:
            continue
        for k in range(nv):
            n = neighbors[t, k]
            if n < 0:
                continue
            # the same test from the neighbour's side, where its sphere is well
            # determined: the sliver's own vertex across the facet inside it
            if done[n] and _lifted(planes, n, sites[simplices[t, k]]) > 0.0:
                suspect[t] = True
            for j in range(nv):
                v = simplices[n, j]
                if v == simplices[t, 0] or v == simplices[t, 1] or v == simplices[t, 2] or v == simplices[t, nv - 1]:
                    continue
                if _lifted(planes, t, sites[v]) > 0.0:
                    suspect[t] = True
    for t in range(m):
        if suspect[t]:
            done[t] = False
            kinds[t] = 0
    own = np.empty(m, dtype=np.bool_)
    for t in range(m):
        own[t] = done[t] and kinds[t] == 0
    # Cospherical simplices (flat, their sites on one circle) have no sphere of
    # their own: each takes the hyperplane of the neighbour through whose
    # sphere its last vertex passes most closely, or, on the hull, the facet's
    # plane (then it belongs to the outside).  First every one that lies in
    # the plane of a hull facet or of the outside joins the outside, and so
    # does every flat one there (a flat simplex on the hull is no Voronoi
    # vertex, and Qhull may fold it so that its own facets face the wrong
    # way); then those that fit a settled
    # neighbour within `fit`, in index order; when none does, the closest fit
    # of all, so that a sliver never takes a poorly fitting sphere while a
    # better one is still to be settled.
    # The pending simplices of a phase, in index order: those not settled and,
    # in the outside phase, the flat ones too.
    pending = np.empty(m, dtype=np.int64)
    for phase in range(2):
        outside = phase == 0
        n_pending = 0
        for t in range(m):
            if not done[t] or (outside and kinds[t] == 1):
                pending[n_pending] = t
                n_pending += 1
        while n_pending:
            progressed = False
            # np.int64, not the constant: a literal would compile a variant of `_adopt`
            best, best_t, best_k = np.inf, np.int64(-1), np.int64(-1)
            for i in range(n_pending):
                t = pending[i]
                # the settled neighbour across facet k (or the hull) whose hyperplane passes
                # closest to the lifted vertex k of t (with `outside` only the hull and the
                # neighbours merged into the outside count); k = -1 if none is settled (np.int64:
                # the constant would compile a Literal[int] variant of `_adopt` and `_outward`)
                miss, k = np.inf, np.int64(-1)
                for j in range(nv):
                    n = neighbors[t, j]
                    v = simplices[t, j]
                    if n >= 0:
                        if not done[n] or (outside and kinds[n] != 2):
                            continue
                        fit_j = abs(_lifted(planes, n, sites[v]))
                    else:
                        size = _outward(sites, simplices, orientation, t, j, normal, np.bool_(True))
                        if normal[0] == 0.0 and normal[1] == 0.0 and normal[dim - 1] == 0.0:
                            continue          # a facet of collinear sites: no plane to merge into
                        f = simplices[t, (j + 1) % nv]
                        fit_j = 0.0
                        for a in range(dim):
                            fit_j += normal[a] * (sites[v, a] - sites[f, a])
                        fit_j = abs(fit_j) / size
                    if fit_j < miss:
                        miss, k = fit_j, j
                if k < 0:
                    continue
                if miss <= fit:
                    _adopt(sites, simplices, neighbors, orientation, planes, kinds, t, k, normal)
                    done[t] = True
                    own[t] = False
                    progressed = True
                elif miss < best:
                    best, best_t, best_k = miss, t, k
            if not progressed:
                if outside:
                    break
                if best_t < 0:
                    return own, False
                _adopt(sites, simplices, neighbors, orientation, planes, kinds, best_t, best_k, normal)
                done[best_t] = True
            kept = 0
            for i in range(n_pending):
                t = pending[i]
                if not done[t] or (outside and kinds[t] == 1):
                    pending[kept] = t
                    kept += 1
            n_pending = kept
    return own, True


@nb.njit(cache=True, boundscheck=False)
def _adopt(sites, simplices, neighbors, orientation, planes, kinds, t, k, normal):
    """Give ``t`` the hyperplane of its neighbour across facet ``k`` (the facet's plane on the hull)."""
    dim = sites.shape[1]
    nv = dim + 1
    n = neighbors[t, k]
    if n >= 0:
        kinds[t] = kinds[n]
        for a in range(planes.shape[1]):
            planes[t, a] = planes[n, a]
    else:
        size = _outward(sites, simplices, orientation, t, k, normal, np.bool_(True))
        planes[t, 2 * dim] = 0.0
        kinds[t] = 2
        for a in range(dim):
            planes[t, a] = sites[simplices[t, (k + 1) % nv], a]
            planes[t, dim + a] = normal[a] / size
            planes[t, 2 * dim + 1 + a] = planes[t, a]


@kernel(fixed={"kinds": "int8"}, boundscheck=False, nogil=True)
def natural_neighbour_rows(queries, located, sites, simplices, neighbors, orientation, planes, kinds, snap2, power_tol,
                           hull_tol, laplace, drop):
    """CSR pieces ``(indptr, indices, data)`` and the outside mask of every query.

    The geometry (``sites``, ``queries``, the ``planes`` of `merge_slivers`) is
    in the same units; ``snap2`` and ``hull_tol`` are in those units too.
    Releases the GIL: blocks of queries may run on threads.

    Per query: the Bowyer-Watson cavity (the simplices whose circumsphere
    holds it), a local numbering of its vertices, the vertices of the new
    cell on the old Voronoi edges leaving the cavity, the faces ``B_ij`` of
    the stolen regions and from them the stolen volumes (or the Laplace
    areas).  A query on the convex hull stops with ``status = -1`` (reported
    outside); one that needs more room than the work arrays have (``cap``
    cavity simplices, ``kcap`` neighbours, ``fcap`` faces) stops with
    ``status = -2``, and is computed again with arrays twice as large.  The
    query loop is one function, not a loop calling a per-query function: a
    compiled callee is compiled on its own and again into every caller.
    """
    n, dim = queries.shape
    nv = dim + 1
    m = simplices.shape[0]
    beta_column = 2 * dim
    centre = 2 * dim + 1
    if dim == 3:
        edges, others = EDGES3, OTHERS3
    else:
        edges, others = EDGES2, OTHERS2
    n_edges = edges.shape[0]
    mark = np.zeros(m, dtype=np.int64)
    local = np.zeros((sites.shape[0], 2), dtype=np.int64)
    normal = np.empty(dim)
    point = np.empty(dim)
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices = np.empty(max(16, n * (4 * dim)), dtype=np.int64)
    data = np.empty(indices.shape[0])
    outside = np.zeros(n, dtype=np.bool_)
    used = 0
    cap, kcap, fcap = 64, 64, 256
    q = 0
    while q < n:
        # work arrays for cap cavity simplices, kcap neighbours, fcap faces
        cavity, powers, ends = np.empty(cap, dtype=np.int64), np.empty(cap), np.empty((cap, nv, dim))
        faces = np.empty((kcap, kcap), dtype=np.int64)
        for i in range(kcap):
            for j in range(kcap):
                faces[i, j] = -1
        face_q, face_has, face_area = np.empty((fcap, dim)), np.zeros(fcap, dtype=np.bool_), np.empty(fcap)
        face_ends, face_n = np.empty((fcap, 2), dtype=np.int64), np.empty((fcap, dim))
        verts, vol = np.empty(kcap, dtype=np.int64), np.empty(kcap)
        lv, cav_face = np.empty((cap, nv), dtype=np.int64), np.empty((cap, 6), dtype=np.int64)
        bnd = np.empty((cap, nv), dtype=np.bool_)
        while q < n:
            x = queries[q]
            t0 = located[q]
            stamp = q + 1
            status = 0
            if t0 < 0:
                status = -1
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
                    status = -3
                elif kinds[t0] != 0:
                    status = -1         # in a sliver of the hull
            if status == 0:
                # -- the Bowyer-Watson cavity: simplices whose circumsphere holds x ------
                n_cav = 1
                cavity[0] = t0
                powers[0] = max(_lifted(planes, t0, x), 0.0)
                mark[t0] = stamp
                head = 0
                while head < n_cav and status == 0:
                    t = cavity[head]
                    head += 1
                    for k in range(nv):
                        nb_ = neighbors[t, k]
                        if nb_ < 0 or mark[nb_] == stamp or mark[nb_] == -stamp:
                            continue
                        p = _lifted(planes, nb_, x)     # 0 on the outside (kind 2)
                        if p > power_tol:
                            if kinds[nb_] == 1:
                                status = -1   # inside a sphere of a flat simplex: x is on the hull
                                break
                            if n_cav >= cap:
                                status = -2
                                break
                            mark[nb_] = stamp
                            cavity[n_cav] = nb_
                            powers[n_cav] = p
                            n_cav += 1
                        else:
                            mark[nb_] = -stamp
                # -- local vertex numbering -------------------------------------------
                n_loc = 0
                for c in range(n_cav if status == 0 else 0):
                    t = cavity[c]
                    for k in range(nv):
                        v = simplices[t, k]
                        if local[v, 0] != stamp:
                            if n_loc >= kcap:
                                status = -2
                                break
                            local[v, 0] = stamp
                            local[v, 1] = n_loc
                            verts[n_loc] = v
                            n_loc += 1
                        lv[c, k] = local[v, 1]
                    if status != 0:
                        break
                # -- vertices of the new cell on the old Voronoi edges leaving the cavity --
                for c in range(n_cav if status == 0 else 0):
                    t = cavity[c]
                    for k in range(nv):
                        nb_ = neighbors[t, k]
                        bnd[c, k] = not (nb_ >= 0 and mark[nb_] == stamp)
                        if not bnd[c, k]:
                            for a in range(dim):
                                ends[c, k, a] = 0.5 * (planes[t, centre + a] + planes[nb_, centre + a])
                            continue
                        # The new vertex u is the centre of the sphere through the facet's sites
                        # and x: its lifted hyperplane is the member of the pencil of those of t
                        # and of the outside neighbour n that holds x, h_n(x) H_t - h_t(x) H_n,
                        # so u = c_t + nu g / (mu b_t + nu b_n) with mu = h_n(x), nu = -h_t(x)
                        # and g = b_n (o_n - c_t) - a_n / 2 (= b_n (c_n - c_t) for a sphere).  It
                        # needs no centre of n: a flat neighbour, or the hull (n's hyperplane is
                        # the vertical one through the facet, b_n = 0), is no special case.
                        if nb_ >= 0 and kinds[nb_] != 2:
                            mu = min(_lifted(planes, nb_, x), 0.0)
                            b_n = planes[nb_, beta_column]
                            for a in range(dim):
                                normal[a] = planes[nb_, dim + a]
                                point[a] = planes[nb_, a]
                        else:
                            # the hull, or a flat simplex merged into the outside: the facet's
                            # own plane (a flat outside simplex may face either way)
                            _outward(sites, simplices, orientation, t, k, normal, np.bool_(True))
                            o = simplices[t, (k + 1) % nv]
                            for a in range(dim):
                                point[a] = sites[o, a]
                            mu = 0.0
                            for a in range(dim):
                                mu += normal[a] * (x[a] - point[a])
                            if mu >= -hull_tol:
                                status = -1
                                break
                            b_n = 0.0
                        nu = -powers[c]
                        if nu == 0.0:
                            for a in range(dim):
                                ends[c, k, a] = planes[t, centre + a]
                            continue
                        denominator = mu * planes[t, beta_column] + nu * b_n
                        if not denominator > 0.0:
                            status = -1
                            break
                        ratio = nu / denominator
                        for a in range(dim):
                            c_a = planes[t, centre + a]
                            ends[c, k, a] = c_a + ratio * (b_n * (point[a] - c_a) - 0.5 * normal[a])
                    if status != 0:
                        break
                # -- faces B_ij of the stolen regions: one per Delaunay edge of the cavity --
                n_face = 0
                for c in range(n_cav if status == 0 else 0):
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
                                status = -2
                                break
                            f = n_face
                            faces[a, b] = f
                            face_ends[f, 0] = a
                            face_ends[f, 1] = b
                            face_has[f] = False
                            face_area[f] = 0.0
                            for g in range(dim):
                                face_n[f, g] = sites[verts[b], g] - sites[verts[a], g]
                            n_face += 1
                        cav_face[c, e] = f
                    if status != 0:
                        break
                if status == 0:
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
                                    face_q[f, 0] = planes[t, centre]
                                    face_q[f, 1] = planes[t, centre + 1]
                                    face_q[f, 2] = planes[t, centre + 2]
                        # Area of B_ij times |p_j - p_i|: fan of signed triangles over the (half)
                        # Voronoi edges around edge ij, about p_j - p_i, each signed by the
                        # orientation the triangulation gives it (for a positively oriented
                        # (i, j, k, l) the half edge from c_T to the facet opposite k turns
                        # positively about p_j - p_i, the one to the facet opposite l
                        # negatively).  Where Qhull's triangulation of nearly cospherical sites
                        # is not quite Delaunay the dual polygon folds back on itself, and the
                        # folds cancel instead of adding.
                        for c in range(n_cav):
                            t = cavity[c]
                            for e in range(n_edges):
                                f = cav_face[c, e]
                                n0, n1, n2 = face_n[f, 0], face_n[f, 1], face_n[f, 2]
                                sign = orientation[t] * EDGE_PARITY3[e]
                                if lv[c, edges[e, 0]] > lv[c, edges[e, 1]]:
                                    sign = -sign
                                # signed areas about n of the triangles (q_f, c_t, u) to the ends u
                                # of the two half edges, as (c - q) × (u - c) rather than
                                # (c - q) × (u - q): the apex q may be a far vertex of the new cell
                                # (a query near a hull facet), and two long, nearly parallel sides
                                # would cancel in the product
                                c0, c1, c2 = planes[t, centre], planes[t, centre + 1], planes[t, centre + 2]
                                u0, u1, u2 = c0 - face_q[f, 0], c1 - face_q[f, 1], c2 - face_q[f, 2]
                                first, second = 0.0, 0.0
                                for side in range(2):
                                    k = others[e, side]
                                    v0, v1, v2 = ends[c, k, 0] - c0, ends[c, k, 1] - c1, ends[c, k, 2] - c2
                                    triangle = 0.5 * (n0 * (u1 * v2 - u2 * v1) + n1 * (u2 * v0 - u0 * v2)
                                                      + n2 * (u0 * v1 - u1 * v0))
                                    if side == 0:
                                        first = triangle
                                    else:
                                        second = triangle
                                face_area[f] += sign * (first - second)
                    else:
                        # length of B_ij times |p_j - p_i|, signed the same way: along the
                        # outward normal of edge ij, perp(p_j - p_i) up to its orientation
                        for c in range(n_cav):
                            t = cavity[c]
                            for e in range(n_edges):
                                k = others[e, 0]
                                f = cav_face[c, e]
                                sign = orientation[t] * (1.0 if k % 2 == 0 else -1.0)
                                if lv[c, edges[e, 0]] > lv[c, edges[e, 1]]:
                                    sign = -sign
                                face_area[f] += sign * ((ends[c, k, 0] - planes[t, centre]) * face_n[f, 1]
                                                        - (ends[c, k, 1] - planes[t, centre + 1]) * face_n[f, 0])
                    # -- stolen volumes (cones from the midpoint of x and p_i) or Laplace areas --
                    for i in range(n_loc):
                        vol[i] = 0.0
                    for f in range(n_face):
                        a, b = face_ends[f, 0], face_ends[f, 1]
                        faces[a, b] = -1
                        area = face_area[f]         # times |p_b - p_a|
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
                        if laplace:
                            # -(n_ab . n_a) with n_a from x to p_a: (p_b - p_a).(p_a - x) = gap2 - along_a
                            vol[a] += area * (gap2 - along_a) / gap2
                            vol[b] += area * (gap2 - along_b) / gap2
                        else:
                            vol[a] += area * along_a / (2.0 * gap2 * dim)
                            vol[b] += area * along_b / (2.0 * gap2 * dim)
                    if laplace:
                        for i in range(n_loc):
                            d2 = 0.0
                            for e in range(dim):
                                d2 += (sites[verts[i], e] - x[e]) ** 2
                            # area(A_i) / |x - p_i|, with the 1/|x - p_i| of n_i folded in
                            vol[i] = max(vol[i], 0.0) / d2
                    status = n_loc
            if status == -2:
                break               # grow the work arrays and compute this query again
            count = status
            if count == -1:
                outside[q] = True
                count = 0
            need = used + max(count, 1)
            if need > indices.shape[0]:
                grown = max(need, 2 * indices.shape[0])
                indices2 = np.empty(grown, dtype=np.int64)
                data2 = np.empty(grown)
                for i in range(used):
                    indices2[i] = indices[i]
                    data2[i] = data[i]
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
            q += 1
        if q < n:
            cap, kcap, fcap = 2 * cap, 2 * kcap, 2 * fcap
            for t in range(m):
                mark[t] = 0
            for v in range(local.shape[0]):
                local[v, 0] = 0
    return indptr, indices[:used], data[:used], outside


# -- the Dirichlet deformer ---------------------------------------------------------------


@kernel(boundscheck=False)
def smoothed_rows(points, indptr, indices, data, sites, count, degree, frame_ptr, frame_idx, frame_g):
    """CSR pieces of the degree 2 / 3 displacement weights (see `lattices.backends.dirichlet.Dirichlet._smoothed`).

    ``(indptr, indices, data)`` are the natural-neighbour coordinates of the
    ``points`` over the ``sites``, of which the first ``count`` are control
    points (the others are the fixed box sites); ``frame_*`` is the frame fit
    of the control points as data.
    """
    n, dim = points.shape
    acc = np.zeros(sites.shape[0])
    touched = np.zeros(sites.shape[0], dtype=np.bool_)
    cols = np.empty(sites.shape[0], dtype=np.int64)
    v = np.empty(dim)
    q = np.empty(dim)
    out_ptr = np.zeros(n + 1, dtype=np.int64)
    out_idx = np.empty(max(16, 64 * n), dtype=np.int64)
    out_val = np.empty(out_idx.shape[0])
    used = 0
    for i in range(n):
        x = points[i]
        start, stop = indptr[i], indptr[i + 1]
        sum2 = 0.0
        for a in range(dim):
            q[a] = 0.0
        for k in range(start, stop):
            lam = data[k]
            sum2 += lam * lam
            for a in range(dim):
                q[a] += lam * lam * sites[indices[k], a]
        n_cols = 0
        for k in range(start, stop):
            m, lam = indices[k], data[k]
            if degree == 2:
                c = lam
                for a in range(dim):
                    v[a] = 0.5 * lam * (x[a] - sites[m, a])
            else:
                rest = 1.0 - lam
                e2 = 0.5 * (rest * rest - (sum2 - lam * lam))
                c = lam ** 3 + 3.0 * lam * lam * rest + 2.0 * lam * e2
                for a in range(dim):
                    p = sites[m, a]
                    v[a] = lam * lam * (x[a] - p) + 0.5 * lam * (
                        rest * (x[a] - lam * p) - (q[a] - lam * lam * p) - 2.0 * e2 * p)
            if m >= count:
                continue          # a box site: fixed, and its frame stays the identity
            if not touched[m]:
                touched[m] = True
                cols[n_cols] = m
                n_cols += 1
            acc[m] += c
            for r in range(frame_ptr[m], frame_ptr[m + 1]):
                j = frame_idx[r]
                dot = 0.0
                for a in range(dim):
                    dot += frame_g[r, a] * v[a]
                acc[m] -= dot
                if j < count:
                    if not touched[j]:
                        touched[j] = True
                        cols[n_cols] = j
                        n_cols += 1
                    acc[j] += dot
        if used + n_cols > out_idx.shape[0]:
            grown = max(used + n_cols, 2 * out_idx.shape[0])
            idx2 = np.empty(grown, dtype=np.int64)
            val2 = np.empty(grown)
            for r in range(used):
                idx2[r] = out_idx[r]
                val2[r] = out_val[r]
            out_idx, out_val = idx2, val2
        for r in range(n_cols):
            j = cols[r]
            if acc[j] != 0.0:
                out_idx[used] = j
                out_val[used] = acc[j]
                used += 1
            acc[j] = 0.0
            touched[j] = False
        out_ptr[i + 1] = used
    return out_ptr, out_idx[:used], out_val[:used]


@kernel(outputs=("out",), fixed={"indptr": "int32", "indices": "int32"}, boundscheck=False)
def add_weighted(points, indptr, indices, data, displacement, out):
    """``out = points + W @ displacement`` for the CSR ``W`` of scipy (int32 ``indptr``, ``indices``).

    A row's sums stay in registers (3-D) while its weights are added in
    order: the bits of adding them into ``out`` in place, without a store
    and reload per weight.  The control index is read as unsigned, so that
    no index is wrapped around.  One thread: the pass is bound by memory,
    and a thread pool does not pay for it.
    """
    dim = points.shape[1]
    for i in range(points.shape[0]):
        lo, hi = indptr[i], indptr[i + 1]
        if dim == 3:
            s0, s1, s2 = points[i, 0], points[i, 1], points[i, 2]
            for k in range(lo, hi):
                j, w = np.uint64(indices[k]), data[k]
                s0 += w * displacement[j, 0]
                s1 += w * displacement[j, 1]
                s2 += w * displacement[j, 2]
            out[i, 0], out[i, 1], out[i, 2] = s0, s1, s2
            continue
        for a in range(dim):
            out[i, a] = points[i, a]
        for k in range(lo, hi):
            j, w = indices[k], data[k]
            for a in range(dim):
                out[i, a] += w * displacement[j, a]
