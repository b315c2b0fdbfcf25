r"""Natural-neighbour (Sibson) and Laplace coordinates over scattered sites, 2-D and 3-D.

Insert a query ``x`` into the Voronoi diagram of the sites ``p_i``.  Its new
cell ``V(x)`` takes a piece ``Π_i = V(x) ∩ V_old(p_i)`` from the old cell of
each natural neighbour; the Sibson coordinates are the shares [1]_ ::

    λ_i(x) = vol(Π_i) / vol(V(x)),

and the Laplace (non-Sibsonian) coordinates [4]_ weigh the facet ``A_i``
that ``V(x)`` shares with the new cell of ``p_i`` by the inverse distance::

    λ_i(x) ∝ area(A_i) / |x - p_i|.

Both are non-negative, sum to one, reproduce linear functions
(``Σ λ_i p_i = x``), are Lagrange at the sites (``λ_i(p_j) = δ_ij``) and are
non-zero exactly on the natural neighbours.  Sibson's are C1 away from the
sites (C0 at them), Laplace's only C0 across the Delaunay circumspheres.

Exact computation from the Delaunay triangulation (Qhull, via
`scipy.spatial.Delaunay`):

1. *Cavity.*  The natural neighbours are the vertices of the simplices whose
   circumsphere holds ``x`` (the Bowyer-Watson cavity), found by a walk to
   the simplex holding ``x`` and a breadth-first search over neighbours
   while the power ``R_T^2 - |c_T - x|^2`` stays positive.  The circumcentre
   ``c_T`` of a cavity simplex lies inside ``V(x)``: it is an old Voronoi
   vertex that ``x`` takes over.
2. *Vertices of the new cell.*  Across each boundary facet ``F`` of the
   cavity (between cavity simplex ``T`` and the outside simplex ``N``) the old
   Voronoi edge from ``c_T`` to ``c_N`` crosses the bisector of ``x`` and the
   facet's sites where the power, linear along that edge, vanishes:
   ``u_F = c_T + s (c_N - c_T)``, ``s = p_T / (p_T - p_N)``, which is never an
   ill-conditioned division (``p_T > 0 ≥ p_N``).  On a hull facet the old
   edge is the ray from ``c_T`` along the outward normal ``n`` and
   ``s = p_T / (2 n·(v - x))``.  Unlike Watson's formula, no circumcentre of a
   "fake" simplex (``x`` with an interior cavity facet, unbounded when ``x``
   is nearly coplanar with it) is ever formed.
3. *Faces of the stolen pieces.*  ``Π_i`` is bounded by ``A_i`` (on the
   bisector of ``x`` and ``p_i``) and, for each Delaunay edge ``ij`` of the
   cavity, by ``B_ij``, the part inside ``V(x)`` of the old Voronoi facet of
   ``i`` and ``j``.  ``B_ij`` is convex; its edges are the old Voronoi edges
   dual to the cavity facets around ``ij``, cut at the ``u_F`` (each cavity
   simplex contributes its half of each edge), plus one edge on the bisector
   of ``x``.  In 3-D its area is a fan of absolute triangle areas from one
   of its vertices (a ``u_F`` when there is one, so the edge on the bisector
   adds nothing); in 2-D ``B_ij`` is a segment.
4. *Volumes.*  By the divergence theorem with apex ``m_i = (x + p_i)/2``,
   which lies in the plane of ``A_i`` (so ``A_i`` adds nothing)::

       vol(Π_i) = (1/d) Σ_j h_ij area(B_ij),   h_ij = (p_j - x)·(p_j - p_i) / (2 |p_j - p_i|),

   ``h_ij`` being the signed distance from ``m_i`` to the bisector of ``p_i``
   and ``p_j``.  The same faces give the Laplace facet by the closed-surface
   identity ``Σ_faces n_f area_f = 0``:
   ``area(A_i) = -Σ_j (n_ij · n_i) area(B_ij)`` with ``n_ij`` the unit vector
   from ``p_i`` to ``p_j`` and ``n_i`` the one from ``x`` to ``p_i``.

Degenerate configurations.  A query within ``SNAP`` (relative to the sites'
extent) of a site gets that site's Lagrange row.  Simplices with a power
below ``POWER_TOL · R^2`` are left out of the cavity: they would add volume of
that order, so the coordinates stay continuous when a query crosses a
circumsphere.  Qhull triangulates cospherical sites (grids, boxes) with flat
simplices; each takes the circumsphere of a non-flat neighbour (its four
cocircular sites lie on that sphere), so the Voronoi vertex they stand for is
the neighbour's.  Queries outside the convex hull, or on it, get an empty row
and are reported in the ``outside`` mask.

References
----------
.. [1] R. Sibson, "A brief description of natural neighbour interpolation",
   in V. Barnett (ed.), Interpreting Multivariate Data, Wiley, 21-36, 1981.
.. [2] D. F. Watson, Contouring: A Guide to the Analysis and Display of
   Spatial Data, Pergamon, 1992 (the Bowyer-Watson cavity).
.. [3] G. Farin, "Surfaces over Dirichlet tessellations", Computer Aided
   Geometric Design 7(1-4):281-292, 1990.
.. [4] N. H. Christ, R. Friedberg, T. D. Lee, "Weights of links and plaquettes
   in a random lattice", Nuclear Physics B 210(3):337-346, 1982; V. V. Belikov
   et al., "The non-Sibsonian interpolation", Comput. Math. Math. Phys. 37(1),
   1997; K. Sugihara, "Surface interpolation based on new local coordinates",
   Computer-Aided Design 31(1):51-58, 1999.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, cKDTree

from ..errors import DegenerateError, InputError, as_points, check_choice
from . import _sibson_kernels as kernels

__all__ = ["NaturalNeighbours", "sibson_coordinates", "check_sites"]

KINDS = ("sibson", "laplace")
#: Queries this close to a site (times the sites' extent) get its Lagrange row.
SNAP = 1e-10
#: Simplices whose power at the query is below this fraction of R^2 stay out of the cavity.
POWER_TOL = 1e-13
#: Queries this close to a hull facet (times the extent) count as outside.
HULL_TOL = 1e-10
#: Sites closer than this (times the extent) are duplicates.
DUPLICATE = 1e-9
#: The sites are flat (coplanar / collinear) when the smallest spread of their
#: cloud falls below this fraction of the largest.
FLATNESS = 1e-9
#: A simplex is flat when its volume is below this fraction of its longest edge^d.
FLAT_SIMPLEX = 1e-10
#: Threads that evaluate blocks of queries.
THREADS = max(1, min(8, os.cpu_count() or 1))
#: Weights below this fraction of the row's sum are dropped.
DROP = 1e-14


def check_sites(sites, name: str = "sites") -> np.ndarray:
    """Validate scattered sites: finite ``(n, 2)`` or ``(n, 3)``, at least ``d + 1``,
    no duplicates, not all on one line (2-D) or plane (3-D).

    Returns a new float64 array.
    """
    sites = as_points(sites, name, dim=None)
    n, dim = sites.shape
    if n < dim + 1:
        raise InputError(f"`{name}` must hold at least {dim + 1} points in {dim}-D, got {n}")
    extent = float(np.ptp(sites, axis=0).max())
    if extent == 0:
        raise DegenerateError(f"`{name}` are all the same point {sites[0].tolist()}")
    pairs = cKDTree(sites).query_pairs(DUPLICATE * extent, output_type="ndarray")
    if len(pairs):
        i, j = (int(v) for v in pairs[np.lexsort(pairs.T[::-1])][0])
        raise InputError(f"`{name}` has duplicate points: rows {i} and {j} are both {sites[i].tolist()}")
    spread = np.linalg.svd(sites - sites.mean(axis=0), compute_uv=False)
    if spread[-1] <= FLATNESS * spread[0]:
        shape = "collinear" if dim == 2 else "coplanar (or collinear)"
        raise DegenerateError(f"`{name}` are {shape}: the {dim}-D sites must span a {dim}-D region")
    return sites


class NaturalNeighbours:
    """The Delaunay triangulation of scattered sites, ready for natural-neighbour queries.

    Triangulating and the circumspheres are computed once; `coordinates` then
    evaluates any number of queries.

    Parameters
    ----------
    sites : (n, d) float
        ``d`` = 2 or 3; at least ``d + 1`` distinct points spanning the space.

    Attributes
    ----------
    sites : (n, d) float
    triangulation : scipy.spatial.Delaunay
    centres : (m, d) float
        Circumcentre of each simplex (flat simplices: a neighbour's).
    radii2 : (m,) float
        Squared circumradius of each simplex.
    """

    def __init__(self, sites):
        sites = check_sites(sites)
        self.sites = sites
        self.dim = sites.shape[1]
        self.extent = float(np.ptp(sites, axis=0).max())
        self.triangulation = Delaunay(sites)
        self.simplices = np.ascontiguousarray(self.triangulation.simplices, dtype=np.int64)
        self.neighbors = np.ascontiguousarray(self.triangulation.neighbors, dtype=np.int64)
        self.centres, self.radii2 = self._circumspheres()
        self._tree = cKDTree(sites)
        self._vertex_simplex = np.empty(len(sites), dtype=np.int64)
        self._vertex_simplex[self.simplices.ravel()] = np.repeat(np.arange(len(self.simplices)), self.dim + 1)

    def _circumspheres(self):
        corners = self.sites[self.simplices]
        edges = corners[:, 1:] - corners[:, :1]
        longest = np.linalg.norm(edges, axis=2).max(axis=1)
        volume = np.abs(np.linalg.det(edges))
        flat = volume <= FLAT_SIMPLEX * longest ** self.dim
        centres = np.zeros((len(edges), self.dim))
        good = ~flat
        rhs = 0.5 * np.einsum("mkd,mkd->mk", edges[good], edges[good])
        centres[good] = corners[good, 0] + np.linalg.solve(edges[good], rhs[..., None])[..., 0]
        # Flat simplices of cospherical sites stand for the Voronoi vertex of a
        # non-flat neighbour: take its circumsphere (spread until all have one).
        while flat.any():
            neighbours = self.neighbors[flat]
            ok = (neighbours >= 0) & ~flat[np.maximum(neighbours, 0)]
            has = ok.any(axis=1)
            if not has.any():
                raise DegenerateError("`sites` triangulate into flat simplices only")
            rows = np.flatnonzero(flat)[has]
            source = neighbours[has, np.argmax(ok[has], axis=1)]
            centres[rows] = centres[source]
            flat[rows] = False
        radii2 = np.sum((centres - corners[:, 0]) ** 2, axis=1)
        return centres, radii2

    def locate(self, queries) -> np.ndarray:
        """Index of the simplex holding each query, ``-1`` outside the hull.

        A walk from a simplex at the nearest site; queries it cannot resolve
        (flat simplices on the way) go to Qhull's own point location.
        """
        _, nearest = self._tree.query(queries, workers=THREADS)
        start = self._vertex_simplex[nearest]
        located = kernels.locate(queries, start, self.triangulation.transform, self.neighbors, 1e-12)
        rest = located == -2
        if rest.any():
            located[rest] = self.triangulation.find_simplex(queries[rest])
        return located

    def coordinates(self, queries, kind: str = "sibson", return_outside: bool = False):
        """Natural-neighbour coordinates of ``queries``: see `sibson_coordinates`."""
        kind = check_choice(kind, "kind", KINDS)
        queries = as_points(queries, "queries", dim=self.dim)
        located = self.locate(queries)
        interior = self.sites.mean(axis=0)

        def rows(piece):
            return kernels.natural_neighbour_rows(
                queries[piece], located[piece], self.sites, interior, self.simplices, self.neighbors, self.centres,
                self.radii2, (SNAP * self.extent) ** 2, POWER_TOL, HULL_TOL * self.extent, kind == "laplace", DROP)

        # The kernel releases the GIL: blocks of queries run on threads, joined in order.
        size = max(1024, -(-len(queries) // (4 * THREADS)))
        pieces = [slice(start, start + size) for start in range(0, len(queries), size)]
        if len(pieces) > 1 and THREADS > 1:
            with ThreadPoolExecutor(THREADS) as pool:
                parts = list(pool.map(rows, pieces))
        else:
            parts = [rows(piece) for piece in pieces]
        offsets = np.cumsum([0] + [len(part[1]) for part in parts])
        indptr = np.concatenate([[0]] + [part[0][1:] + offset for part, offset in zip(parts, offsets)])
        indices = np.concatenate([part[1] for part in parts])
        data = np.concatenate([part[2] for part in parts])
        outside = np.concatenate([part[3] for part in parts])
        weights = sp.csr_matrix((data, indices, indptr), shape=(len(queries), len(self.sites)))
        return (weights, outside) if return_outside else weights

    def delaunay_neighbours(self) -> tuple[np.ndarray, np.ndarray]:
        """``(indptr, indices)``: the sites joined to each site by a Delaunay edge."""
        indptr, indices = self.triangulation.vertex_neighbor_vertices
        return indptr.astype(np.int64), indices.astype(np.int64)


def sibson_coordinates(sites, queries, kind: str = "sibson", return_outside: bool = False):
    r"""Natural-neighbour coordinates of ``queries`` with respect to ``sites``.

    Computed exactly from the Delaunay triangulation of the sites (stolen
    volumes of the Bowyer-Watson cavity; the construction is in the module
    docstring of `lattices.geometry.sibson`).

    Parameters
    ----------
    sites : (n, d) float
        The sites ``p_i``, ``d`` = 2 or 3: at least ``d + 1`` distinct points
        spanning the space (else `InputError` / `DegenerateError` naming
        ``sites``).
    queries : (q, d) float
        The points to express.
    kind : {"sibson", "laplace"}
        Sibson's stolen-volume coordinates ``λ_i = vol(V(x) ∩ V(p_i)) / vol(V(x))``,
        or the Laplace (non-Sibsonian) coordinates ``λ_i ∝ area(A_i)/|x - p_i|``
        (only C0 across circumspheres).  Both come from the same face areas
        here, so Laplace costs about as much as Sibson.
    return_outside : bool
        Also return the per-query mask of queries outside the convex hull of
        the sites (their rows are empty).

    Returns
    -------
    weights : scipy.sparse.csr_matrix, (q, n)
        Row ``k`` holds the coordinates of query ``k``: non-negative, summing
        to one, ``weights @ sites = queries`` inside the hull, non-zero only
        on natural neighbours; a query on a site gets that site's unit row.
    outside : (q,) bool
        Only with ``return_outside=True``.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> sites = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [0.4, 0.6]])
    >>> w, outside = lattices.sibson_coordinates(sites, [[0.5, 0.5], [2.0, 0.0]], return_outside=True)
    >>> outside.tolist(), w.getnnz(axis=1).tolist()
    ([False, True], [4, 0])
    >>> bool(np.allclose(w[0] @ sites, [0.5, 0.5])), round(float(w[0].sum()), 12)
    (True, 1.0)
    """
    return NaturalNeighbours(sites).coordinates(queries, kind=kind, return_outside=return_outside)
