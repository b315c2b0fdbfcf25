r"""The ``dirichlet`` back-end: Dirichlet free-form deformation over scattered control points.

The control points ``p_i`` have no lattice topology: the "lattice" is their
Voronoi diagram (Dirichlet tessellation).  A point ``x`` is bound to its
natural-neighbour (Sibson) coordinates ``λ_i(x)`` with respect to the
control points and the hidden box sites (`lattices.sibson_coordinates`), and
deforms, in displacement form, as ::

    F(x) = x + Σ_i w_i(x) (P_i - p_i),

with ``w = λ`` for ``degree=1`` (Moccozet & Magnenat-Thalmann [1]_).

Smoothing (``degree`` 2 and 3).  The coordinates are taken as barycentric
coordinates of a Bezier simplex over the natural neighbours (Farin [2]_)::

    F(x) = Σ_{|α|=d} d!/(α_1!...α_N!) λ_1^α_1 ... λ_N^α_N b_α.

The ordinates come from the control points and from a *frame* ``A_i`` per
control point (a 3x3 / 2x2 linear map, the local Jacobian of the pose):

* ``b_{d e_i} = P_i``;
* tangent ordinates, next to vertex ``i``:
  ``b_{(d-1) e_i + e_j} = P_i + A_i (b°_{(d-1) e_i + e_j} - p_i)``, where ``b°``
  is the degree-elevated rest net ``b°_α = Σ_i (α_i/d) p_i``;
* ``degree=2``: ``b_{e_i+e_j}`` is next to both ends and takes the mean of
  the two predictions ``P_i + A_i (p_j - p_i)/2`` and ``P_j + A_j (p_i - p_j)/2``;
* ``degree=3`` (Farin's cubic): ``b_{e_i+e_j+e_k} = (3/2) a - (1/2) c`` with
  ``a`` the mean of the six tangent ordinates of ``i, j, k`` and ``c`` the mean
  of the three vertex ordinates.

At rest (``A_i = I``, ``P = p``) the net is the degree elevation of the
linear one, so ``F`` is the identity.  Near a control point the cubic is
``P_i + A_i (x - p_i) + O(|x - p_i|^2)``: it is C1 there too, where Sibson's
coordinates themselves are only C0 (the quadratic keeps their C0 at the
control points, since its mixed ordinates blend two frames).

Frames.  ``A_i`` is the least-squares fit of the pose's motion over the
Delaunay neighbours ``j`` of ``i``,
``A_i = argmin Σ_j |A (p_j - p_i) - (P_j - P_i)|^2 / |p_j - p_i|^2``, which is
linear in the pose: the identity at rest, the linear part of the map under an
affine pose (so affine poses are reproduced exactly where every natural
neighbour and its Delaunay neighbours are control points), and a rotation
where the pose turns a neighbourhood.  The hidden box sites keep ``A = I``.
Because the net is linear in the pose, so is ``F``: every degree keeps the
sparse-weights contract ``F = P + W (pose - rest)``; a row of ``W`` spans the
natural neighbours and, for degrees 2 and 3, their Delaunay neighbours.

Outside the hull.  With ``hull="box"`` the box ``margin`` times the control
points' extent beyond them carries fixed sites (its corners and face
centres) that are never posed and are not part of ``rest``; points inside the
box deform (their weights on the box sites multiply a zero displacement) and
points beyond it, or beyond the control points' hull with ``hull="none"``,
stay put (``inside`` False).

References
----------
.. [1] L. Moccozet, N. Magnenat-Thalmann, "Dirichlet free-form deformations
   and their application to hand simulation", Computer Animation '97, IEEE,
   93-102, 1997.
.. [2] G. Farin, "Surfaces over Dirichlet tessellations", Computer Aided
   Geometric Design 7(1-4):281-292, 1990.
.. [3] R. Sibson, "A brief description of natural neighbour interpolation",
   in Interpreting Multivariate Data, Wiley, 21-36, 1981.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp

from .._kernels import sibson as kernels
from ..core import LinearDeformer
from ..declared import Param
from ..errors import InputError, as_positive
from ..geometry.points import padded_box
from ..geometry.sibson import COORDINATES, NaturalNeighbours, check_sites
from ..glossary import DEFAULT_CONTROLS
from . import register

__all__ = ["Dirichlet"]

HULLS = ("box", "none")
DEGREES = (1, 2, 3)


def _check_degree(value, name):
    """A degree of `DEGREES` as an int (a bool is refused, not read as 0 or 1)."""
    if isinstance(value, (bool, np.bool_)) or value not in DEGREES:
        raise InputError(f"`{name}` must be one of {DEGREES}, got {value!r}")
    return int(value)


def _check_margin(value, name):
    return as_positive(value, name)


def farthest_point_samples(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` points spread over ``points`` (greedy farthest-point order).

    Deterministic: starts at the point nearest the centroid.
    """
    count = min(count, len(points))
    first = int(np.argmin(np.sum((points - points.mean(axis=0)) ** 2, axis=1)))
    chosen = [first]
    distance = np.sum((points - points[first]) ** 2, axis=1)
    for _ in range(count - 1):
        best = int(np.argmax(distance))
        if distance[best] == 0:
            break
        chosen.append(best)
        distance = np.minimum(distance, np.sum((points - points[best]) ** 2, axis=1))
    return np.asarray(chosen, dtype=np.int64)


def _box_sites(low, high) -> np.ndarray:
    """Corners and face centres of the box ``[low, high]``."""
    dim = len(low)
    corners = np.array(list(itertools.product(*zip(low, high))), dtype=np.float64)
    centre = (low + high) / 2
    faces = []
    for axis in range(dim):
        for end in (low, high):
            point = centre.copy()
            point[axis] = end[axis]
            faces.append(point)
    return np.vstack([corners, faces])


@register("dirichlet")
class Dirichlet(LinearDeformer):
    """Dirichlet free-form deformation: scattered control points, Sibson coordinates.

    Parameters
    ----------
    control_points : (K, d) float
        The rest control points ``p_i`` (d = 2 or 3): at least ``d + 1``,
        distinct, not all on one line (2-D) or plane (3-D).
    degree : {1, 2, 3}
        1: the plain DFFD ``F = Σ λ_i P_i`` (C0 at the control points, C1
        elsewhere); 2, 3: Bernstein smoothing in the coordinates with
        per-control-point frames (3 is Farin's cubic, C1 everywhere).  See
        the module docstring.
    hull : {"box", "none"}
        ``"box"``: fixed hidden sites on a box ``margin`` beyond the control
        points, so that every point inside that box is inside the hull;
        ``"none"``: only the control points' own convex hull is deformed.
    margin : float
        Gap between the control points' bounding box and the hidden box, as a
        fraction of the control points' largest extent (default 0.5; used
        with ``hull="box"``).
    coordinates : {"sibson", "laplace"}
        The natural-neighbour coordinates ``λ`` (`lattices.sibson_coordinates`):
        Sibson's or the Laplace (non-Sibsonian) coordinates.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> rng = np.random.default_rng(0)
    >>> controls = rng.uniform(0, 1, (30, 3))
    >>> dffd = lattices.Dirichlet(controls)
    >>> points = rng.uniform(0.2, 0.8, (5, 3))
    >>> b = dffd.bind(points)
    >>> bool(np.allclose(dffd.deform(b, dffd.rest), points))
    True
    >>> moved = dffd.deform(b, dffd.rest + [0.1, 0.0, 0.0])  # every control point shifted
    >>> bool(np.all(moved[:, 0] > points[:, 0]))
    True
    """

    parameters = (
        Param("control_points", "points", check=check_sites),
        Param("degree", "count", 1, check=_check_degree),
        Param("hull", "choice", "box", choices=HULLS),
        Param("margin", "fraction", 0.5, check=_check_margin),
        Param("coordinates", "choice", "sibson", choices=COORDINATES, formerly=("kind",)),
    )

    def __init__(self, control_points, degree: int = 1, hull: str = "box", margin: float = 0.5,
                 coordinates: str = "sibson"):
        controls = control_points              # a new float64 array from `check_sites`
        self.degree = degree
        self.hull = hull
        self.margin = margin
        self.coordinates = coordinates
        self.dim = controls.shape[1]
        self._rest = controls
        self._rest.flags.writeable = False
        sites = controls
        if self.hull == "box":
            low, high = controls.min(axis=0), controls.max(axis=0)
            gap = self.margin * float((high - low).max())
            sites = np.vstack([controls, _box_sites(low - gap, high + gap)])
        self.sites = sites
        self.sites.flags.writeable = False
        self._neighbours = NaturalNeighbours(sites)
        self._frames = self._frame_operator() if self.degree > 1 else None

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05,
               **constructor_options) -> "Dirichlet":
        """Control points in and around ``points``.

        The corners of the box padded by ``padding`` (so that every point is
        inside the control points' hull) plus about ``controls - 2^d``
        points of the model spread over it by farthest-point sampling (on a
        mesh's vertices these are samples of the surface).

        Parameters
        ----------
        points : (n, d) float, Mesh, pyvista dataset or trimesh
            The points to enclose (a mesh's vertices).
        controls : int, optional
            About how many control points (default
            `lattices.glossary.DEFAULT_CONTROLS`, 64): the ``2^d`` corners
            and at least ``d + 1`` samples.
        padding : float
            Margin of the corner box, as a fraction of the largest extent.
        **constructor_options
            ``degree``, ``hull``, ``margin``, ``coordinates`` (as in `Dirichlet`).
        """
        points, low, extent = padded_box(points, padding, dim=None)
        dim = points.shape[1]
        count = DEFAULT_CONTROLS if controls is None else int(round(as_positive(controls, "controls")))
        corners = np.array(list(itertools.product(*zip(low, low + extent))), dtype=np.float64)
        samples = points[farthest_point_samples(points, max(count - len(corners), dim + 1))]
        return cls(np.vstack([corners, samples]), **constructor_options)

    # -- the contract -----------------------------------------------------------
    @property
    def rest(self) -> np.ndarray:
        """Rest control points ``(K, d)`` (the hidden box sites are not included)."""
        return self._rest

    @property
    def hidden_sites(self) -> np.ndarray:
        """The fixed box sites ``(B, d)`` (empty with ``hull="none"``)."""
        return self.sites[self.n_controls:]

    @property
    def control_edges(self) -> np.ndarray:
        """``(E, 2)`` Delaunay edges between control points (the implied lattice)."""
        indptr, indices = self._neighbours.delaunay_neighbours()
        heads = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
        keep = (heads < indices) & (indices < self.n_controls)
        return np.stack([heads[keep], indices[keep]], axis=1)

    def picture_net(self, pose=None) -> dict:
        """What pictures draw (`lattices.viz.net_of`): the control points, without the Delaunay net."""
        return {"points": self.rest if pose is None else self.check_pose(pose)}

    def natural_coordinates(self, points, return_outside: bool = False):
        """The natural-neighbour coordinates ``λ`` of ``points`` over the control points and box sites.

        Returns the CSR matrix ``(n, K + B)`` (box columns last) and, with
        ``return_outside``, the mask of points beyond the hull.
        """
        return self._neighbours.coordinates(points, coordinates=self.coordinates, return_outside=return_outside)

    def _bind(self, points):
        coords = self.natural_coordinates(points)
        if self.degree == 1:
            weights = coords[:, :self.n_controls]
        else:
            weights = self._smoothed(points, coords)
        weights.eliminate_zeros()
        inside = weights.getnnz(axis=1) > 0
        return self._linear_binding(points, inside, weights=weights,
                                    meta={"degree": self.degree, "coordinates": self.coordinates})

    # -- smoothing ----------------------------------------------------------------
    def _frame_operator(self):
        """The frame fit as data: ``A_m v = Σ_j (g_mj · v)(P_j - P_m)`` over the Delaunay neighbours.

        ``g_mj = ω_j M_m^{-1} e_j`` with ``e_j = p_j - p_m``, ``ω_j = 1 / |e_j|^2`` and
        ``M_m = Σ_j ω_j e_j e_j^T`` (the normal equations of the weighted
        least-squares fit).  Returns ``(indptr, neighbours, g)`` for the control
        points (rows ``0..K-1``).
        """
        indptr, indices = self._neighbours.delaunay_neighbours()
        count = self.n_controls
        indptr = indptr[:count + 1]
        heads = np.repeat(np.arange(count), np.diff(indptr))
        tails = indices[:indptr[-1]]
        offsets = self.sites[tails] - self.sites[heads]
        omega = 1.0 / np.sum(offsets ** 2, axis=1)
        moments = np.zeros((count, self.dim, self.dim))
        np.add.at(moments, heads, omega[:, None, None] * offsets[:, :, None] * offsets[:, None, :])
        g = omega[:, None] * np.linalg.solve(moments[heads], offsets[..., None])[..., 0]
        return np.ascontiguousarray(indptr), np.ascontiguousarray(tails), np.ascontiguousarray(g)

    def _smoothed(self, points, coords) -> sp.csr_matrix:
        """Weights ``(n, K)`` of the degree 2 / 3 Bezier simplex (see the module docstring).

        ``F = Σ_m c_m P_m + Σ_m A_m v_m`` with, for the cubic,
        ``c_m = λ_m^3 + 3 λ_m^2 (1 - λ_m) + 2 λ_m e_m`` and
        ``v_m = λ_m^2 (x - p_m) + (λ_m/2) [(1 - λ_m)(x - λ_m p_m) - Σ_{j≠m} λ_j^2 p_j - 2 e_m p_m]``,
        ``e_m = Σ_{j<k; j,k≠m} λ_j λ_k`` (collected from the ordinates), and for
        the quadratic ``c_m = λ_m``, ``v_m = λ_m (x - p_m) / 2``.  With the frames
        linear in the pose, the displacement weights are ``c_m`` on ``m`` plus
        ``g_mj · v_m`` on each Delaunay neighbour ``j`` of ``m`` and minus their
        sum on ``m``.
        """
        coords = sp.csr_matrix(coords)
        indptr, neighbours, g = self._frames
        row_ptr, cols, values = kernels.smoothed_rows(points, coords.indptr.astype(np.int64),
                                                      coords.indices.astype(np.int64), coords.data, self.sites,
                                                      self.n_controls, self.degree, indptr, neighbours, g)
        weights = sp.csr_matrix((values, cols, row_ptr), shape=(len(points), self.n_controls))
        weights.sort_indices()
        return weights

    def _deform(self, binding, pose):
        weights = binding.weights
        displacement = pose - self.rest
        if weights.indices.dtype != np.int32 or weights.indptr.dtype != np.int32:
            # scipy keeps int32 indices up to 2^31 entries: only a larger matrix comes here
            return binding.points + weights @ displacement
        out = np.empty(binding.points.shape)
        kernels.add_weighted(binding.points, weights.indptr, weights.indices, weights.data, displacement, out)
        return out
