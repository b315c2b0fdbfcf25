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
`scipy.spatial.Delaunay`), written with the lifting map ``y -> (y, |y|^2)``
[5]_: a simplex ``T`` with vertex ``o_T`` is a hyperplane of the lifted
points, ``ĥ_T(y) = α_T · (y - o_T) + β_T |y - o_T|^2 = β_T (|y - c_T|^2 -
R_T^2)``, its normal ``(α_T, β_T)`` being the (normalised) cross product of
the lifted edges, signed by the simplex's orientation so that ``ĥ_T > 0``
exactly inside the circumsphere.  Unlike the centre and radius it is
well-conditioned for any simplex whose lifted vertices span a hyperplane:
for a flat simplex (a sliver on the hull, ``R_T`` huge) ``β_T`` goes to zero
and ``ĥ_T`` becomes the distance to the simplex's plane.

1. *Cavity.*  The natural neighbours are the vertices of the simplices whose
   circumsphere holds ``x`` (the Bowyer-Watson cavity), found by a walk to
   the simplex holding ``x`` and a breadth-first search over neighbours
   while ``ĥ_T(x)`` stays positive.  The circumcentre ``c_T`` of a cavity
   simplex lies inside ``V(x)``: it is an old Voronoi vertex that ``x``
   takes over.
2. *Vertices of the new cell.*  Across each boundary facet ``F`` of the
   cavity (between cavity simplex ``T`` and the outside simplex ``N``) the old
   Voronoi edge from ``c_T`` to ``c_N`` crosses the bisector of ``x`` and the
   facet's sites at the centre ``u_F`` of the sphere through ``F`` and ``x``.
   Its lifted hyperplane is the member ``ĥ_N(x) H_T - ĥ_T(x) H_N`` of the
   pencil of the two that holds ``x``, so ::

       u_F = c_T + ν g / (μ β_T + ν β_N),   μ = ĥ_N(x) ≤ 0,  ν = -ĥ_T(x) < 0,
       g = β_N (o_N - c_T) - α_N / 2        (= β_N (c_N - c_T)),

   a sum of terms of one sign, and no centre of ``N`` is formed: a flat
   ``N`` (``β_N → 0``), or the hull (``N``'s hyperplane is the vertical one
   through ``F``: ``u_F`` moves along the outward normal), is no special
   case.  Unlike Watson's formula, no circumcentre of a "fake" simplex
   (``x`` with an interior cavity facet, unbounded when ``x`` is nearly
   coplanar with it) is ever formed.
3. *Faces of the stolen pieces.*  ``Π_i`` is bounded by ``A_i`` (on the
   bisector of ``x`` and ``p_i``) and, for each Delaunay edge ``ij`` of the
   cavity, by ``B_ij``, the part inside ``V(x)`` of the old Voronoi facet of
   ``i`` and ``j``.  Its edges are the old Voronoi edges dual to the cavity
   facets around ``ij``, cut at the ``u_F`` (each cavity simplex contributes
   its half of each edge), plus one edge on the bisector of ``x``.  In 3-D
   its area is a fan of triangles from one of its vertices (a ``u_F`` when
   there is one, so the edge on the bisector adds nothing), each signed by
   the orientation the triangulation gives its edge and computed as
   ``(c - q) × (e - c)`` so that no two long sides cancel when ``q`` is far
   (a query next to a hull facet, whose cell reaches about ``1/depth``
   out); in 2-D ``B_ij`` is a segment, signed the same way.
4. *Volumes.*  By the divergence theorem with apex ``m_i = (x + p_i)/2``,
   which lies in the plane of ``A_i`` (so ``A_i`` adds nothing)::

       vol(Π_i) = (1/d) Σ_j h_ij area(B_ij),   h_ij = (p_j - x)·(p_j - p_i) / (2 |p_j - p_i|),

   ``h_ij`` being the signed distance from ``m_i`` to the bisector of ``p_i``
   and ``p_j``.  The same faces give the Laplace facet by the closed-surface
   identity ``Σ_faces n_f area_f = 0``:
   ``area(A_i) = -Σ_j (n_ij · n_i) area(B_ij)`` with ``n_ij`` the unit vector
   from ``p_i`` to ``p_j`` and ``n_i`` the one from ``x`` to ``p_i``.

Nearly cospherical sites (grids, boxes, a rotated or rounded grid).  Qhull
decides the triangulation within its round-off and merges nearly cospherical
facets [6]_, so its output there holds slivers whose spheres the sites do not
determine (four nearly cocircular sites: any sphere of the pencil through
their circle fits them), flat simplices, and simplices that are not Delaunay
by a round-off.  Taken at face value they give a cavity with holes and a
Voronoi diagram that folds over, and coordinates wrong by up to the whole
extent.  So, once per triangulation:

* the simplices are oriented consistently from those whose determinant can
  be trusted, across shared facets (the sign of a sliver's rounded
  determinant means nothing);
* a simplex whose lifted simplex has no volume (``COSPHERICAL``), or a
  sliver (``SLIVER``) that holds a neighbour's far vertex in its sphere, or
  an inverted one, is merged with a neighbour: it takes the hyperplane of
  the neighbour through whose sphere its last vertex passes most closely
  (within ``FIT`` first), or, if it lies in the plane of a hull facet, it
  joins the outside, as every flat simplex on the hull does.  Its sites are
  then cospherical with the neighbour's to about Qhull's round-off, so the
  merge moves a Voronoi vertex by about the sites' distance from
  cospherical, and the (merged) cell is that of a consistent triangulation;
* the faces are summed with signs (step 3), so that where the dual of a
  not-quite-Delaunay triangulation folds, the folds cancel.

Error bounds (measured over near-grids of 3^d to 8^3 sites with noise
1e-16 to 1e-6 of the extent, rotated, scaled and with box sites): linear
precision ``|Σ λ_i p_i - x|`` is within twice the sites' distance from
cospherical where slivers are merged (at most ~4e-13 of the extent there),
and at round-off (1e-14) elsewhere, next to hull facets included; the
coordinates of a grid with noise ``δ`` are within ``~20 δ`` of the exact
grid's, which is the Lipschitz constant of the coordinates in the sites
themselves (it is the same at ``δ = 1e-7``, where nothing is merged).

Other degenerate configurations.  A query within ``SNAP`` (relative to the
sites' extent) of a site gets that site's Lagrange row.  Simplices with
``ĥ_T(x)`` below ``POWER_TOL`` are left out of the cavity: they would add
volume of that order, so the coordinates stay continuous when a query
crosses a circumsphere.  Queries outside the convex hull, or on it (within
``HULL_TOL``, or inside the sphere of a flat simplex), get an empty row and
are reported in the ``outside`` mask.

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
.. [5] K. Q. Brown, "Voronoi diagrams from convex hulls", Information
   Processing Letters 9(5):223-228, 1979; H. Edelsbrunner, R. Seidel,
   "Voronoi diagrams and arrangements", Discrete & Computational Geometry
   1:25-44, 1986.
.. [6] C. B. Barber, D. P. Dobkin, H. Huhdanpaa, "The Quickhull algorithm for
   convex hulls", ACM Transactions on Mathematical Software 22(4):469-483,
   1996.
.. [7] O. Devillers, S. Pion, M. Teillaud, "Walking in a triangulation",
   International Journal of Foundations of Computer Science 13(2):181-199,
   2002 (the visibility walk of `NaturalNeighbours.locate`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, cKDTree

from ..errors import DegenerateError, InputError, as_points, check_choice
from ..threads import get_threads, thread_map
from .._kernels import sibson as kernels

__all__ = ["NaturalNeighbours", "sibson_coordinates", "check_sites", "determinants", "lifted_hyperplanes"]

COORDINATES = ("sibson", "laplace")
#: Queries this close to a site (times the sites' extent) get its Lagrange row.
SNAP = 1e-10
#: Simplices whose lifted hyperplane passes below the lifted query by less than
#: this (relative to the simplex) stay out of the cavity.
POWER_TOL = 1e-13
#: A walk stops in a simplex when each barycentric coordinate of the query is
#: above minus this (in a flat simplex: each facet is nearer than this times
#: the extent).
LOCATE_TOL = 1e-12
#: Queries this close to a hull facet (times the extent) count as outside.
HULL_TOL = 1e-10
#: Sites closer than this (times the extent) are duplicates.
DUPLICATE = 1e-9
#: The sites are flat (coplanar / collinear) when the smallest spread of their
#: cloud falls below this fraction of the largest.
FLATNESS = 1e-9
#: A simplex whose lifted simplex has a normalised volume below this is
#: cospherical with a neighbour (its sphere is not determined by its sites):
#: it takes the neighbour's sphere.
COSPHERICAL = 1e-12
#: A simplex below this lifted volume whose sphere holds a far vertex of a
#: neighbour (Qhull's triangulation is Delaunay to its round-off only) is
#: merged with a neighbour too.
SLIVER = 1e-6
#: A merged simplex takes a neighbour's sphere at once if its last vertex is
#: this close to it (lifted, relative to the neighbour).
FIT = 1e-10
#: A simplex whose sphere's radius exceeds its size over this is flat: no
#: query inside the hull is inside its sphere by more than round-off.
FLAT = 1e-12
#: Simplices at least this full (volume over longest edge^d) orient
#: themselves by their determinant; the others by their neighbours.
RELIABLE = 1e-6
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


#: Simplices per block of the numpy passes over the simplices: a block's arrays stay in cache.
CHUNK = 1 << 14


def _components(sites, simplices):
    """The simplices' vertex coordinates as ``(d + 1, d, m)``: each coordinate of each vertex contiguous over the simplices."""
    m, nv = simplices.shape
    dim = sites.shape[1]
    columns = np.ascontiguousarray(sites.T)
    vertices = np.ascontiguousarray(simplices.T)
    corner = np.empty((nv, dim, m))
    for a in range(dim):
        corner[:, a] = columns[a][vertices]
    return corner


def _blocks(function, simplices, *per_simplex):
    """``function`` over blocks of `CHUNK` simplices (and their rows of ``per_simplex``), results joined."""
    parts = [function(simplices[i:i + CHUNK], *(a[i:i + CHUNK] for a in per_simplex))
             for i in range(0, len(simplices), CHUNK)]
    return tuple(np.concatenate([part[j] for part in parts]) for j in range(len(parts[0])))


def determinants(sites, simplices) -> tuple[np.ndarray, np.ndarray]:
    """``det[v_1 - v_0, ..., v_d - v_0]`` of every simplex and its longest edge from ``v_0``.

    Elementwise over the simplices, each product and sum in the order of the
    scalar formula (cofactors along the first edge in 3-D), so that the
    values do not depend on how many simplices there are (they run in blocks
    of `CHUNK`).
    """
    if len(simplices) > CHUNK:
        return _blocks(lambda block: determinants(sites, block), simplices)
    corner = _components(sites, simplices)
    edge = corner[1:] - corner[:1]
    if sites.shape[1] == 2:
        (a0, a1), (b0, b1) = edge
        longest = np.sqrt(np.maximum(a0 * a0 + a1 * a1, b0 * b0 + b1 * b1))
        return a0 * b1 - a1 * b0, longest
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = edge
    longest = np.sqrt(np.maximum(np.maximum(a0 * a0 + a1 * a1 + a2 * a2, b0 * b0 + b1 * b1 + b2 * b2),
                                 c0 * c0 + c1 * c1 + c2 * c2))
    det = a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
    return det, longest


def _sum_of_products(u, v):
    """``Σ_a u[a] v[a]`` added from zero in the order of the first axis."""
    total = np.zeros(u.shape[1:])
    for a in range(u.shape[0]):
        total += u[a] * v[a]
    return total


def _orthogonalise(lifted, normal):
    """Make each ``normal`` orthogonal to the rows of its ``lifted`` to round-off (in place); returns its length.

    The cross product of a sliver's lifted edges is small (they nearly span a
    plane only), and its rounding errors, of the order of the edges, then
    tilt it off the edges: the hyperplane would miss the sliver's own lifted
    vertices by round-off over its quality.  Gram-Schmidt twice over the rows
    (an orthonormal basis of a space that holds each row to round-off,
    whatever its conditioning) and over the normal removes the tilt; which
    hyperplane of the nearly cospherical sites' pencil it picks is decided by
    round-off, and any one passes through them.  ``lifted`` is ``(d, d+1, k)``,
    ``normal`` ``(d+1, k)``, the simplices last.
    """
    rows = lifted.shape[0]
    basis = lifted.copy()
    for r in range(rows):
        for _ in range(2):
            for p in range(r):
                basis[r] -= _sum_of_products(basis[p], basis[r]) * basis[p]
        basis[r] /= np.sqrt(_sum_of_products(basis[r], basis[r]))
    for _ in range(2):
        for p in range(rows):
            normal -= _sum_of_products(basis[p], normal) * basis[p]
    return np.sqrt(_sum_of_products(normal, normal))


def lifted_hyperplanes(sites, simplices, orientation, cospherical, sliver, flat):
    """Lifted hyperplane and circumcentre of every simplex, before the merges (see `NaturalNeighbours`).

    Returns ``planes (m, 3 d + 1)`` (the vertex ``o_t``, ``α_t``, ``β_t`` and
    the centre of each simplex, see `lattices._kernels.sibson`), ``kinds
    (m,)`` int8 (0: a sphere; 1: flat, its sphere too large to hold a query),
    ``quality (m,)``, the normalised volume of the lifted simplex (zero for
    cospherical sites), and ``done (m,)``: the simplex has a sphere or is
    flat.  The others, cospherical (``quality < cospherical``) or inverted
    against their neighbours, have no hyperplane yet: `kernels.merge_slivers`
    gives them a neighbour's.  Slivers (``quality < sliver``) have their
    normal orthogonalised to their lifted edges (`_orthogonalise`).

    Elementwise over the simplices (each coordinate contiguous over them),
    every value computed in the order of the scalar formula, so that the
    values do not depend on how many simplices there are.  The normal of the
    lifted simplex is the vector of signed minors of its lifted edges, scaled
    by its size: ``normal . u = det[lifted rows; u]``, its last entry
    ``det(e/h)``.  Runs in blocks of `CHUNK` simplices.
    """
    if len(simplices) > CHUNK:
        return _blocks(lambda block, signs: lifted_hyperplanes(sites, block, signs, cospherical, sliver, flat),
                       simplices, orientation)
    m, nv = simplices.shape
    dim = nv - 1
    beta_column, centre = 2 * dim, 2 * dim + 1
    planes = np.zeros((m, 3 * dim + 1))
    kinds = np.zeros(m, dtype=np.int8)
    corner = _components(sites, simplices)
    anchor = corner[0]
    planes[:, :dim] = anchor.T
    edge = corner[1:] - corner[:1]
    size = np.zeros(m)
    for r in range(dim):
        size = np.maximum(size, _sum_of_products(edge[r], edge[r]))
    size = np.sqrt(size)
    with np.errstate(divide="ignore", invalid="ignore"):
        # lifted edges of the simplex scaled by its size: (e/h, |e/h|^2)
        lifted = np.empty((dim, dim + 1, m))
        lifted[:, :dim] = edge / size
        product = np.ones(m)
        for r in range(dim):
            square = _sum_of_products(lifted[r, :dim], lifted[r, :dim])
            lifted[r, dim] = square
            product *= np.sqrt(square + square * square)
        normal = np.empty((dim + 1, m))
        L = lifted
        if dim == 2:
            normal[0] = L[0, 1] * L[1, 2] - L[0, 2] * L[1, 1]
            normal[1] = L[0, 2] * L[1, 0] - L[0, 0] * L[1, 2]
            normal[2] = L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0]
        else:
            for j in range(4):
                c0, c1, c2 = (0 if j > 0 else 1), (1 if j > 1 else 2), (2 if j > 2 else 3)
                minor = (L[0, c0] * (L[1, c1] * L[2, c2] - L[1, c2] * L[2, c1])
                         - L[0, c1] * (L[1, c0] * L[2, c2] - L[1, c2] * L[2, c0])
                         + L[0, c2] * (L[1, c0] * L[2, c1] - L[1, c1] * L[2, c0]))
                normal[j] = minor if j % 2 == 1 else -minor
        length = np.sqrt(_sum_of_products(normal, normal))
        quality = length / product
    keep = ~(quality < cospherical)
    slivers = np.flatnonzero(keep & (quality < sliver))
    if len(slivers):
        bent = normal[:, slivers]
        length[slivers] = _orthogonalise(lifted[:, :, slivers], bent)
        normal[:, slivers] = bent
    rows = np.flatnonzero(keep)
    size, normal, anchor = size[rows], normal[:, rows], anchor[:, rows]
    # inside the sphere <=> ĥ > 0 <=> beta < 0 in a positively oriented simplex
    scale = -orientation[rows] / length[rows]
    alpha = scale * normal[:dim] / size
    planes[rows, dim:2 * dim] = alpha.T
    unit_beta = scale * normal[dim]
    settled = ~(unit_beta > flat)           # the others are inverted against their neighbours: merged later
    flat_rows = settled & (unit_beta > -flat)
    sphere = settled & ~flat_rows
    done = np.zeros(m, dtype=np.bool_)
    done[rows[settled]] = True
    kinds[rows[flat_rows]] = 1
    beta = unit_beta / (size * size)
    planes[rows[settled], beta_column] = beta[settled]
    planes[rows[flat_rows], centre:] = anchor[:, flat_rows].T
    planes[rows[sphere], centre:] = (anchor[:, sphere] - alpha[:, sphere] / (2.0 * beta[sphere])).T
    return planes, kinds, quality, done


class NaturalNeighbours:
    """The Delaunay triangulation of scattered sites, ready for natural-neighbour queries.

    Triangulating and the lifted hyperplanes are computed once; `coordinates`
    then evaluates any number of queries.

    Parameters
    ----------
    sites : (n, d) float
        ``d`` = 2 or 3; at least ``d + 1`` distinct points spanning the space.

    Attributes
    ----------
    sites : (n, d) float
    triangulation : scipy.spatial.Delaunay
        Of the sites less their centroid (Qhull's round-off grows with the
        coordinates); ``simplices`` and ``neighbors`` index the sites.
    orientation : (m,) float
        +1 or -1 per simplex: the sign of its determinant, made consistent
        over the triangulation where the determinant of a sliver cannot be
        trusted.
    kinds : (m,) int8
        0: a simplex with a sphere (its own, or the neighbour's it was merged
        with); 1: flat, its sphere out of reach; 2: a flat simplex on the hull,
        merged into the outside.
    centres : (m, d) float
        Circumcentre of each simplex (merged simplices: their neighbour's;
        kinds 1 and 2: a vertex).
    radii2 : (m,) float
        Squared circumradius of each simplex (``inf`` for kinds 1 and 2).
    """

    def __init__(self, sites):
        sites = check_sites(sites)
        self.sites = sites
        self.dim = sites.shape[1]
        self.extent = float(np.ptp(sites, axis=0).max())
        # the kernels work in units of a power of two near the extent: exact, and
        # the lifted coordinates |y|^2 are of the order of y
        self._unit = float(2.0 ** np.ceil(np.log2(self.extent)))
        self._scaled = sites / self._unit
        # Qhull's round-off grows with the coordinates' magnitude: triangulate about the centroid
        self._centroid = sites.mean(axis=0)
        self.triangulation = Delaunay(sites - self._centroid)
        self.simplices = np.ascontiguousarray(self.triangulation.simplices, dtype=np.int64)
        self.neighbors = np.ascontiguousarray(self.triangulation.neighbors, dtype=np.int64)
        det, longest = determinants(self._scaled, self.simplices)
        self.orientation = kernels.orientations(det, longest, self.simplices, self.neighbors, RELIABLE)
        # one row per simplex (anchor, alpha, beta, centre): see `lattices._kernels.sibson`
        planes, kinds, quality, done = lifted_hyperplanes(self._scaled, self.simplices, self.orientation,
                                                          COSPHERICAL, SLIVER, FLAT)
        own, complete = kernels.merge_slivers(self._scaled, self.simplices, self.neighbors, self.orientation,
                                              planes, kinds, quality, done, SLIVER, FIT)
        if not complete:
            raise DegenerateError("`sites` triangulate into cospherical simplices only")
        d = self.dim
        anchor, centres = planes[:, :d], planes[:, 2 * d + 1:]
        # the outside holds no query: a zero hyperplane keeps it out of every cavity
        planes[kinds == 2, d:2 * d + 1] = 0.0
        self._planes = planes
        self.kinds = kinds
        self.centres = centres * self._unit
        radii2 = np.sum((centres - anchor) ** 2, axis=1) * self._unit ** 2
        radii2[kinds != 0] = np.inf
        self.radii2 = radii2
        # simplices a walk may stop in: not flat, and with a sphere of their own
        self._solid = own
        self._tree = cKDTree(sites)
        self._vertex_simplex = np.empty(len(sites), dtype=np.int64)
        self._vertex_simplex[self.simplices.ravel()] = np.repeat(np.arange(len(self.simplices)), self.dim + 1)

    def locate(self, queries) -> np.ndarray:
        """Index of the simplex holding each query, ``-1`` outside the hull.

        A walk from a simplex at the nearest site, through flat simplices
        too; queries it cannot resolve in `kernels.MAX_WALK` steps go to
        Qhull's own point location.
        """
        _, nearest = self._tree.query(queries, workers=get_threads())
        start = self._vertex_simplex[nearest]
        located = kernels.locate(queries, start, self.sites, self.simplices, self.neighbors, self.orientation,
                                 self._solid, LOCATE_TOL, LOCATE_TOL * self.extent, HULL_TOL * self.extent)
        rest = located == -2
        if rest.any():
            located[rest] = self.triangulation.find_simplex(queries[rest] - self._centroid)
        return located

    def coordinates(self, queries, coordinates: str = "sibson", return_outside: bool = False):
        """Natural-neighbour coordinates of ``queries``: see `sibson_coordinates`."""
        coordinates = check_choice(coordinates, "coordinates", COORDINATES)
        queries = as_points(queries, "queries", dim=self.dim)
        located = self.locate(queries)
        scaled = queries / self._unit
        relative = self.extent / self._unit

        def rows(piece):
            return kernels.natural_neighbour_rows(
                scaled[piece], located[piece], self._scaled, self.simplices, self.neighbors, self.orientation,
                self._planes, self.kinds, (SNAP * relative) ** 2, POWER_TOL, HULL_TOL * relative,
                coordinates == "laplace", DROP)

        # The kernel releases the GIL: blocks of queries run on threads, joined in order.
        threads = get_threads()
        size = max(1024, -(-len(queries) // (4 * threads)))
        parts = thread_map(rows, [slice(start, start + size) for start in range(0, len(queries), size)])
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


def sibson_coordinates(sites, queries, coordinates: str = "sibson", return_outside: bool = False):
    r"""Natural-neighbour coordinates of ``queries`` with respect to ``sites``.

    Computed exactly from the Delaunay triangulation of the sites (stolen
    volumes of the Bowyer-Watson cavity; the construction is in the module
    docstring of `lattices.geometry.sibson`).  Nearly cospherical sites (a
    grid, rotated, rounded or with noise) get the coordinates of a
    consistent triangulation: the slivers Qhull leaves there are merged with
    their neighbours, which moves the coordinates by about the sites'
    distance from cospherical (below 1e-12 of the extent), and the
    coordinates of a grid with noise ``δ`` stay within about ``20 δ`` of the
    grid's, the coordinates' own sensitivity to the sites.

    Parameters
    ----------
    sites : (n, d) float
        The sites ``p_i``, ``d`` = 2 or 3: at least ``d + 1`` distinct points
        spanning the space (else `InputError` / `DegenerateError` naming
        ``sites``).
    queries : (q, d) float
        The points to express.
    coordinates : {"sibson", "laplace"}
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
    return NaturalNeighbours(sites).coordinates(queries, coordinates=coordinates, return_outside=return_outside)
