"""Tetrahedral meshes: validation, point location, barycentric coordinates, quality.

Pure functions over arrays: ``vertices (n, 3) float`` and ``tets (m, 4) int``
(vertex indices).  A tet ``(a, b, c, d)`` is *positively oriented* when its
signed volume ::

    vol = det[v_b - v_a, v_c - v_a, v_d - v_a] / 6

is positive.  A point ``x`` has barycentric coordinates in a tet [1]_ ::

    [l1 l2 l3]^T = M^{-1} (x - v_a),   M = [v_b - v_a, v_c - v_a, v_d - v_a],
    l0 = 1 - l1 - l2 - l3

and lies in it when every ``l_i >= 0``.  `locate_points` finds the containing
tet of many points through a spatial index: libigl's AABB tree over the tets
(``"aabb"``) or a k-d tree over the tet centroids followed by barycentric tests
(``"kdtree"``).

Quality measures (`dihedral_angles`, `radius_ratios`) follow Shewchuk's survey
[2]_; the radius ratio ``3 r / R`` (inradius over circumradius, times 3) is 1
for the regular tet and 0 for a flat one.

Bernstein polynomials over a tet (`simplex_indices`, `simplex_bernstein`) are
indexed by multi-indices ``alpha`` in ``N^4`` with ``|alpha| = d`` ::

    B_alpha^d(l) = d! / (alpha_0! alpha_1! alpha_2! alpha_3!) prod_i l_i^alpha_i

and `simplex_to_tensor` rewrites them as tensor-product Bernstein polynomials
of degree ``(d, d, d)`` on the unit cube through the collapse ("Duffy") map
``l1 = s, l2 = (1 - s) t, l3 = (1 - s)(1 - t) u``, so that tools for Bezier
volumes (``lattices.inversion``) apply to Bezier tets.

References
----------
.. [1] G. Farin, *Curves and Surfaces for CAGD*, 5th ed., Morgan Kaufmann, 2002,
   ch. 17-18 (barycentric coordinates, Bezier simplices).
.. [2] J. R. Shewchuk, "What is a good linear finite element?  Interpolation,
   conditioning, anisotropy, and quality measures", 2002.
.. [3] M. G. Duffy, "Quadrature over a pyramid or cube of integrands with a
   singularity at a vertex", SIAM J. Numer. Anal. 19(6):1260-1262, 1982.
"""

from __future__ import annotations

from itertools import product
from math import factorial

import numpy as np
from scipy.spatial import cKDTree

from .._kernels import tetmesh as kernels
from ..errors import DegenerateError, InputError, as_array, as_points, check_choice

__all__ = [
    "LOCATE_METHODS",
    "OUTWARD_FACES",
    "check_tets",
    "signed_volumes",
    "barycentric",
    "locate_points",
    "tet_edges",
    "boundary_faces",
    "dihedral_angles",
    "radius_ratios",
    "simplex_indices",
    "simplex_bernstein",
    "simplex_to_tensor",
]

#: Spatial indices `locate_points` can use.
LOCATE_METHODS = ("aabb", "kdtree", "grid")
#: Grid cells per tet of the ``"grid"`` index (about; the grid follows the bounding box).
GRID_CELLS_PER_TET = 1.0
#: The faces of a positively oriented tet, each ordered so that its normal points
#: out of the tet: face ``i`` is opposite vertex ``i``.
OUTWARD_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
#: A tet is degenerate when its volume is below this fraction of its longest edge cubed.
DEGENERACY = 1e-12
#: Barycentric coordinates down to ``-BARYCENTRIC_TOLERANCE`` count as inside:
#: points on shared faces and on the boundary belong to a tet.
BARYCENTRIC_TOLERANCE = 1e-10
#: Nearest centroids tested first by the k-d tree locator.
KDTREE_CANDIDATES = 8


def check_tets(vertices, tets, *, vertices_name: str = "vertices", tets_name: str = "tets",
               degeneracy: float = DEGENERACY) -> tuple[np.ndarray, np.ndarray]:
    """Validate a tet mesh: finite vertices, in-range indices, positive conforming tets.

    Parameters
    ----------
    vertices : (n, 3) float
    tets : (m, 4) int
        Vertex indices of each tet, positively oriented.
    vertices_name, tets_name : str
        Argument names used in error messages.
    degeneracy : float
        A tet whose volume is at most ``degeneracy * longest_edge ** 3`` is degenerate.

    Returns
    -------
    vertices : (n, 3) float
        A new array.
    tets : (m, 4) int64
        A new array.

    Raises
    ------
    InputError
        NaN/inf vertices, wrong shapes, indices out of range, a tet repeating a
        vertex, a face shared by more than two tets.
    DegenerateError
        A flat tet or a negatively oriented one; the message names its index.

    Examples
    --------
    >>> v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    >>> check_tets(v, [[0, 2, 1, 3]])
    Traceback (most recent call last):
    ...
    lattices.errors.DegenerateError: `tets` row 0 is negatively oriented (signed volume -0.1667); ...
    """
    vertices = as_points(vertices, vertices_name, dim=3)
    raw = np.asarray(tets)
    if raw.dtype.kind == "f" and not np.all(np.isfinite(raw)):
        raise InputError(f"`{tets_name}` must hold vertex indices, found non-finite values")
    if raw.size and raw.dtype.kind not in "iub" and not np.all(raw == np.round(raw)):
        raise InputError(f"`{tets_name}` must hold integer vertex indices, got dtype {raw.dtype}")
    tets = as_array(raw, tets_name, shape=(None, 4), dtype=np.int64)
    low, high = int(tets.min()), int(tets.max())
    if low < 0 or high >= len(vertices):
        row = int(np.flatnonzero((tets < 0).any(axis=1) | (tets >= len(vertices)).any(axis=1))[0])
        raise InputError(f"`{tets_name}` must index the {len(vertices)} `{vertices_name}` (0..{len(vertices) - 1}); "
                         f"row {row} is {tets[row].tolist()}")
    ordered = np.sort(tets, axis=1)
    repeats = np.flatnonzero((np.diff(ordered, axis=1) == 0).any(axis=1))
    if repeats.size:
        raise DegenerateError(f"`{tets_name}` row {int(repeats[0])} repeats a vertex: {tets[repeats[0]].tolist()}")
    volumes = signed_volumes(vertices, tets)
    corners = vertices[tets]
    longest = np.linalg.norm(corners[:, _EDGES[:, 1]] - corners[:, _EDGES[:, 0]], axis=2).max(axis=1)
    flat = np.flatnonzero(np.abs(volumes) <= degeneracy * longest ** 3)
    if flat.size:
        raise DegenerateError(f"`{tets_name}` row {int(flat[0])} is a flat tet (signed volume {volumes[flat[0]]:.3g}, "
                              f"longest edge {longest[flat[0]]:.3g}); {flat.size} flat tet(s) in all")
    negative = np.flatnonzero(volumes < 0)
    if negative.size:
        hint = ("all tets are negatively oriented: swap two columns of `%s`" % tets_name
                if negative.size == len(tets) else f"{negative.size} of {len(tets)} tets are inverted")
        raise DegenerateError(f"`{tets_name}` row {int(negative[0])} is negatively oriented (signed volume "
                              f"{volumes[negative[0]]:.4g}); {hint}")
    faces = np.sort(tets[:, OUTWARD_FACES].reshape(-1, 3), axis=1)
    _, inverse, counts = np.unique(faces, axis=0, return_inverse=True, return_counts=True)
    crowded = np.flatnonzero(counts[inverse.reshape(-1)] > 2)
    if crowded.size:
        owners = sorted({int(i) // 4 for i in crowded[:6]})
        raise InputError(f"`{tets_name}` is not a manifold mesh: face {faces[crowded[0]].tolist()} is shared by "
                         f"{int(counts[inverse.reshape(-1)[crowded[0]]])} tets (rows {owners} among them)")
    return vertices, tets


def signed_volumes(vertices, tets) -> np.ndarray:
    """Signed volume of every tet, ``det[v1 - v0, v2 - v0, v3 - v0] / 6``.

    Parameters
    ----------
    vertices : (n, 3) float
    tets : (m, 4) int

    Returns
    -------
    (m,) float

    Examples
    --------
    >>> signed_volumes([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 1, 2, 3]]).round(4).tolist()
    [0.1667]
    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(tets)]
    a, b, c, d = (corners[:, i] for i in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def _inverse_frames(vertices, tets):
    """``(origin, inverse)``: ``l123 = inverse[t] @ (x - origin[t])``; zero rows for flat tets."""
    corners = vertices[tets]
    origin = np.ascontiguousarray(corners[:, 0])
    frames = np.transpose(corners[:, 1:] - origin[:, None], (0, 2, 1))
    det = np.linalg.det(frames)
    scale = np.abs(frames).max(axis=(1, 2)) ** 3
    good = np.abs(det) > DEGENERACY * np.maximum(scale, np.finfo(float).tiny)
    inverse = np.zeros_like(frames)
    inverse[good] = np.linalg.inv(frames[good])
    return origin, inverse


def _barycentric(origin, inverse, index, points):
    rest = np.einsum("nij,nj->ni", inverse[index], points - origin[index])
    return np.column_stack([1.0 - rest.sum(axis=1), rest])


def barycentric(vertices, tets, tet_index, points) -> np.ndarray:
    """Barycentric coordinates of ``points[i]`` in tet ``tet_index[i]``.

    Parameters
    ----------
    vertices : (n, 3) float
    tets : (m, 4) int
    tet_index : (p,) int
        One tet per point.
    points : (p, 3) float

    Returns
    -------
    (p, 4) float
        ``l`` with ``sum(l) = 1`` and ``sum_i l_i v_i = x`` (negative entries
        outside the tet).

    Examples
    --------
    >>> v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    >>> barycentric(v, [[0, 1, 2, 3]], [0], [[0.25, 0.25, 0.25]]).tolist()
    [[0.25, 0.25, 0.25, 0.25]]
    """
    vertices = as_points(vertices, "vertices", dim=3)
    tets = as_array(tets, "tets", shape=(None, 4), dtype=np.int64)
    points = as_points(points, "points", dim=3)
    index = as_array(tet_index, "tet_index", shape=(len(points),), dtype=np.int64)
    if index.min() < 0 or index.max() >= len(tets):
        raise InputError(f"`tet_index` must index the {len(tets)} tets, got {int(index.min())}..{int(index.max())}")
    origin, inverse = _inverse_frames(vertices, tets)
    return _barycentric(origin, inverse, index, points)


def _first_inside(origin, inverse, points, candidates, tolerance):
    """For each point, the candidate tet (``-1`` = none) it is most inside of, and its coordinates.

    ``candidates`` is ``(p, k)``; entries ``-1`` are skipped.  The tie-break on
    shared faces (largest smallest coordinate, then lowest candidate column) is
    deterministic.
    """
    p, k = candidates.shape
    safe = np.where(candidates < 0, 0, candidates)
    rest = np.einsum("pkij,pkj->pki", inverse[safe], points[:, None, :] - origin[safe])
    lam = np.concatenate([1.0 - rest.sum(axis=2, keepdims=True), rest], axis=2)
    score = lam.min(axis=2)
    score[(candidates < 0) | ~inverse[safe].any(axis=(2, 3))] = -np.inf
    best = np.argmax(score, axis=1)
    rows = np.arange(p)
    found = score[rows, best] >= -tolerance
    return np.where(found, candidates[rows, best], -1), lam[rows, best]


def _grid(vertices, tets, cells_per_tet=GRID_CELLS_PER_TET):
    """A uniform grid over the mesh's bounding box with the tets listed per cell."""
    corners = vertices[tets]
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = np.maximum(high - low, 1e-12 * max(float((high - low).max()), 1.0))
    side = (np.prod(extent) / max(1.0, cells_per_tet * len(tets))) ** (1.0 / 3.0)
    shape = np.clip(np.ceil(extent / side), 1, 256).astype(np.int64)
    size = extent / shape
    low_cell = np.clip(np.floor((corners.min(axis=1) - low) / size), 0, shape - 1).astype(np.int64)
    high_cell = np.clip(np.floor((corners.max(axis=1) - low) / size), 0, shape - 1).astype(np.int64)
    start, members = kernels.bucket_tets(low_cell, high_cell, shape)
    return low, size, shape, start, members


def locate_points(vertices, tets, points, method: str = "grid", tolerance: float = BARYCENTRIC_TOLERANCE,
                  chunk: int = 1 << 16) -> tuple[np.ndarray, np.ndarray]:
    """The tet containing each point and the point's barycentric coordinates.

    Parameters
    ----------
    vertices : (n, 3) float
    tets : (m, 4) int
        The mesh (any orientation; flat tets never contain a point).
    points : (p, 3) float
    method : {"grid", "aabb", "kdtree"}
        ``"grid"``: a uniform grid over the bounding box (about
        `GRID_CELLS_PER_TET` cells per tet) listing the tets whose bounding
        box meets each cell, then compiled barycentric tests of those;
        ``"aabb"``: libigl's AABB tree over the tets (``igl.in_element``);
        ``"kdtree"``: a k-d tree over the tet centroids, barycentric tests on
        the ``KDTREE_CANDIDATES`` nearest, then on every tet whose centroid is
        within the largest centroid-to-vertex distance (which always holds the
        containing tet).  All give the same tets up to ties on shared faces.
    tolerance : float
        Smallest barycentric coordinate still counted as inside is ``-tolerance``.
    chunk : int
        Points processed per step (bounds temporaries).

    Returns
    -------
    tet_index : (p,) int64
        Containing tet, ``-1`` for points in no tet.
    barycentric : (p, 4) float
        Coordinates in that tet (clipped to ``>= 0`` and renormalised for
        points within the tolerance); zeros for points in no tet.

    Examples
    --------
    >>> v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]
    >>> index, lam = locate_points(v, [[0, 1, 2, 3], [1, 2, 3, 4]], [[0.1, 0.1, 0.1], [0.9, 0.9, 0.9], [2, 0, 0]])
    >>> index.tolist()
    [0, 1, -1]
    >>> lam[0].round(3).tolist()
    [0.7, 0.1, 0.1, 0.1]
    """
    vertices = as_points(vertices, "vertices", dim=3)
    tets = as_array(tets, "tets", shape=(None, 4), dtype=np.int64)
    points = as_points(points, "points", dim=3)
    check_choice(method, "method", LOCATE_METHODS)
    if tets.min() < 0 or tets.max() >= len(vertices):
        raise InputError(f"`tets` must index the {len(vertices)} vertices, got {int(tets.min())}..{int(tets.max())}")
    origin, inverse = _inverse_frames(vertices, tets)
    index = np.full(len(points), -1, dtype=np.int64)
    lam = np.zeros((len(points), 4))
    if method == "grid":
        low, size, shape, start, members = _grid(vertices, tets)
        usable = inverse.any(axis=(1, 2))                  # flat tets have a zero inverse
        for sl in _slices(len(points), chunk):
            kernels.locate_in_grid(points[sl], low, size, shape, start, members, origin, inverse, usable,
                                   float(tolerance), index[sl], lam[sl])
    elif method == "aabb":
        import igl

        tree = igl.AABB()
        tree.init(vertices, tets)
        for sl in _slices(len(points), chunk):
            hit = np.asarray(igl.in_element(vertices, tets, points[sl], tree), dtype=np.int64)
            candidates = hit[:, None]
            index[sl], lam[sl] = _first_inside(origin, inverse, points[sl], candidates, tolerance)
    else:
        centroids = vertices[tets].mean(axis=1)
        reach = float(np.linalg.norm(vertices[tets] - centroids[:, None], axis=2).max())
        tree = cKDTree(centroids)
        for sl in _slices(len(points), chunk):
            rows = np.arange(sl.start, sl.stop)
            for k in (KDTREE_CANDIDATES, 8 * KDTREE_CANDIDATES):
                distance, near = tree.query(points[rows], k=min(k, len(tets)))
                near = near.reshape(len(rows), -1)
                index[rows], lam[rows] = _first_inside(origin, inverse, points[rows], near, tolerance)
                distance = distance.reshape(len(rows), -1)[:, 0]
                keep = (index[rows] < 0) & (distance <= reach)
                rows = rows[keep]
                if k >= len(tets) or not rows.size:
                    break
            missing = rows - sl.start
            if missing.size:
                groups = tree.query_ball_point(points[sl][missing], reach)
                width = max(len(g) for g in groups)
                candidates = np.full((missing.size, width), -1, dtype=np.int64)
                for row, group in enumerate(groups):
                    candidates[row, :len(group)] = sorted(group)
                rows = np.arange(sl.start, sl.stop)[missing]
                index[rows], lam[rows] = _first_inside(origin, inverse, points[rows], candidates, tolerance)
    inside = index >= 0
    lam[~inside] = 0.0
    clipped = np.clip(lam[inside], 0.0, None)
    lam[inside] = clipped / clipped.sum(axis=1, keepdims=True)
    return index, lam


def _slices(n, size):
    return [slice(start, min(n, start + size)) for start in range(0, n, size)]


def tet_edges(tets) -> np.ndarray:
    """The unique edges of a tet mesh, ``(e, 2)`` sorted pairs in lexicographic order.

    Examples
    --------
    >>> tet_edges([[0, 1, 2, 3]]).tolist()
    [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    """
    tets = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    return np.unique(np.sort(tets[:, _EDGES].reshape(-1, 2), axis=1), axis=0)


def boundary_faces(tets) -> np.ndarray:
    """Faces that belong to one tet only, ordered with outward normals (for positive tets).

    Returns
    -------
    (f, 3) int64

    Examples
    --------
    >>> boundary_faces([[0, 1, 2, 3], [1, 2, 3, 4]]).shape
    (6, 3)
    """
    tets = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    faces = tets[:, OUTWARD_FACES].reshape(-1, 3)
    _, inverse, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inverse.reshape(-1)] == 1]


def dihedral_angles(vertices, tets) -> np.ndarray:
    """The six interior dihedral angles of every tet, in radians.

    Column ``j`` is the angle at edge ``j`` of ``(01, 02, 03, 12, 13, 23)``.

    Returns
    -------
    (m, 6) float

    Examples
    --------
    >>> v = [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]     # regular
    >>> np.degrees(dihedral_angles(v, [[0, 1, 2, 3]])).round(2).tolist()
    [[70.53, 70.53, 70.53, 70.53, 70.53, 70.53]]
    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(tets, dtype=np.int64)]
    normals = []
    for face in OUTWARD_FACES:
        a, b, c = (corners[:, i] for i in face)
        n = np.cross(b - a, c - a)
        normals.append(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.finfo(float).tiny))
    normals = np.stack(normals, axis=1)
    # Edge (i, j) is shared by the faces opposite the two other vertices.
    others = np.array([[k for k in range(4) if k not in edge] for edge in _EDGES])
    cosine = -np.einsum("mej,mej->me", normals[:, others[:, 0]], normals[:, others[:, 1]])
    return np.arccos(np.clip(cosine, -1.0, 1.0))


def radius_ratios(vertices, tets) -> np.ndarray:
    """``3 r / R`` of every tet (inradius over circumradius): 1 regular, 0 flat.

    ``r = 3 V / A`` (``A`` the total face area) and ``R`` is the radius of the
    circumscribed sphere.

    Returns
    -------
    (m,) float

    Examples
    --------
    >>> v = [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]
    >>> radius_ratios(v, [[0, 1, 2, 3]]).round(6).tolist()
    [1.0]
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    corners = vertices[tets]
    volume = np.abs(signed_volumes(vertices, tets))
    area = np.zeros(len(tets))
    for face in OUTWARD_FACES:
        a, b, c = (corners[:, i] for i in face)
        area += 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    inradius = 3.0 * volume / np.maximum(area, np.finfo(float).tiny)
    # Circumcentre c solves 2 (v_i - v_0) . c = |v_i|^2 - |v_0|^2 in the frame at v_0.
    edges = corners[:, 1:] - corners[:, :1]
    rhs = 0.5 * np.einsum("mij,mij->mi", edges, edges)
    ratio = np.zeros(len(tets))
    good = volume > 0
    if good.any():
        centre = np.linalg.solve(edges[good], rhs[good][..., None])[..., 0]
        ratio[good] = 3.0 * inradius[good] / np.linalg.norm(centre, axis=1)
    return ratio


def simplex_indices(degree: int) -> np.ndarray:
    """Multi-indices ``alpha`` in ``N^4`` with ``|alpha| = degree``, in a fixed order.

    The order is lexicographic descending (``(d, 0, 0, 0)`` first), so the four
    corners ``d e_i`` come at known rows.

    Returns
    -------
    ((d+1)(d+2)(d+3)/6, 4) int64

    Examples
    --------
    >>> simplex_indices(1).tolist()
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    >>> len(simplex_indices(3))
    20
    """
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 0:
        raise InputError(f"`degree` must be an integer >= 0, got {degree!r}")
    rows = [alpha for alpha in product(range(degree, -1, -1), repeat=4) if sum(alpha) == degree]
    return np.array(rows, dtype=np.int64).reshape(-1, 4)


def simplex_bernstein(degree: int, bary) -> np.ndarray:
    """Bernstein polynomials of ``degree`` over a tet at barycentric coordinates ``bary``.

    Parameters
    ----------
    degree : int
    bary : (n, 4) float

    Returns
    -------
    (n, k) float
        Column ``j`` is ``B_alpha^d`` for ``alpha = simplex_indices(degree)[j]``;
        rows sum to ``(sum bary)^d`` (1 for barycentric coordinates).

    Examples
    --------
    >>> simplex_bernstein(2, [[0.5, 0.5, 0.0, 0.0]])[0].round(3).tolist()
    [0.25, 0.5, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0]
    """
    alpha = simplex_indices(degree)
    bary = np.asarray(bary, dtype=np.float64).reshape(-1, 4)
    coefficient = np.array([factorial(degree) / np.prod([factorial(int(a)) for a in row]) for row in alpha])
    values = np.ones((len(bary), len(alpha)))
    for i in range(4):
        values *= bary[:, i:i + 1] ** alpha[:, i]
    return values * coefficient


def simplex_to_tensor(degree: int) -> np.ndarray:
    """The matrix taking a Bezier tet's net to the tensor Bezier net of the same map.

    With the collapse map ``l1 = s``, ``l2 = (1 - s) t``, ``l3 = (1 - s)(1 - t) u``,
    ``l0 = (1 - s)(1 - t)(1 - u)`` of the unit cube onto the tet [3]_, a
    polynomial of degree ``d`` in ``l`` is a tensor polynomial of degree
    ``(d, d, d)`` in ``(s, t, u)``.  Row ``(i, j, k)`` (C order) of the result
    holds the weights of the simplex control points in tensor control point
    ``P_ijk``.  The Jacobian of the collapse map is ``(1 - s)^2 (1 - t) >= 0``,
    so the tensor volume has the sign of ``det J`` of the tet inside the cube.

    Returns
    -------
    ((d+1)^3, k) float

    Examples
    --------
    >>> simplex_to_tensor(1)[[0, 7]].tolist()      # P_000 = v0, P_111 = v1
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    """
    from .bases import bernstein

    nodes = np.linspace(0.0, 1.0, degree + 1)
    s, t, u = (g.ravel() for g in np.meshgrid(nodes, nodes, nodes, indexing="ij"))
    l1 = s
    l2 = (1.0 - s) * t
    l3 = (1.0 - s) * (1.0 - t) * u
    bary = np.column_stack([1.0 - l1 - l2 - l3, l1, l2, l3])
    samples = simplex_bernstein(degree, bary)             # values of B_alpha at the grid
    collocation = np.linalg.inv(bernstein(degree, nodes))  # 1-D interpolation, per axis
    tensor = np.kron(np.kron(collocation, collocation), collocation)
    result = tensor @ samples
    result[np.abs(result) < 1e-13] = 0.0
    return result
