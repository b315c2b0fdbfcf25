"""The ``parallelepiped`` back-end: tensor-product FFD on a parallelepiped.

A lattice with origin ``X0`` and edge vectors ``S, T, U`` (the rows of
``axes``) carries a grid of ``(l+1) x (m+1) x (n+1)`` control points.  A point
``X = X0 + s S + t T + u U`` gets its local coordinates by the cross-product
formula of Sederberg & Parry (1986)::

    s = (T x U).(X - X0) / ((T x U).S)
    t = (S x U).(X - X0) / ((S x U).T)
    u = (S x T).(X - X0) / ((S x T).U)

and deforms, in displacement form, as ::

    F(X) = X + sum_ijk  b_i(s) b_j(t) b_k(u) (P_ijk - P°_ijk)

with ``b`` the Bernstein basis of degree ``(l, m, n)`` (Sederberg & Parry) or a
B-spline basis of chosen degree (Griessmair & Purgathofer 1989), on clamped
(open uniform) or uniform (cardinal) knots.  Degree 1 is the piecewise
trilinear (in 2-D bilinear) grid deformation.  Everything works in 2-D too.

Binding stores, per influenced point, the non-zero basis values of each axis,
grouped by lattice cell; deforming contracts them with the displacement block
of each cell (a matrix product per cell), touching only cells whose control
points moved.

References
----------
.. [1] T. W. Sederberg, S. R. Parry, "Free-form deformation of solid geometric
   models", SIGGRAPH '86, Computer Graphics 20(4):151-160, 1986.
.. [2] J. Griessmair, W. Purgathofer, "Deformation of solids with trivariate
   B-splines", Eurographics '89, 137-148, 1989.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.special import comb

from ..arrays import read_only
from ..core import LinearBinding, LinearDeformer
from ..declared import Param
from ..errors import MAX_ELEMENTS, DegenerateError, InputError, as_array, as_count, as_points, as_positive, as_shape
from ..geometry.bases import (bernstein, bernstein_polynomials, bezier_extraction, bspline_basis, cardinal_knots,
                              clamped_knots, greville, shifted_polynomials, span_polynomials)
from ..glossary import DEFAULT_CONTROLS
from ..geometry.points import padded_box
from ..threads import dynamic_blocks
from . import register
from .._kernels.tensor_basis import tensor_values
from .._kernels.tensor_bind import MODES, close_gaps, fill_windows
from .._kernels.tensor_repose import (HORNER_WIDTH, add_contraction_2d, blocks_of_cells, cell_polynomials,
                                      contraction_kernel, on_edge, polynomial_kernel)

__all__ = ["Parallelepiped", "TensorBinding"]

BASES = ("bernstein", "bspline")
KNOTS = ("clamped", "uniform")
#: The outside policies a parallelepiped supports (of `lattices.glossary.OUTSIDE`).
OUTSIDE = ("identity", "clamp", "fade")
#: Control points per axis of `Parallelepiped.around` without ``controls``: ``DEFAULT_CONTROLS``
#: spread evenly over the axes (4 per axis in 3-D, 8 in 2-D).
DEFAULT_PER_AXIS = {dim: int(round(DEFAULT_CONTROLS ** (1.0 / dim))) for dim in (2, 3)}

#: Points per chunk of the bind passes (at least; more when the lattice has many cells).
BIND_CHUNK = 1 << 12
#: Rows per window of a binding: its points are grouped by cell window by window, so
#: that a re-pose writes (and reads) one window's rows, in cache, at a time.
BIND_WINDOW = 1 << 14
#: Chunks times cells at most: bounds the per-chunk cell counts of bind.
BIND_COUNTS = 1 << 21
#: Below this many bind chunks (or re-pose blocks of `REPOSE_BLOCK` points) the
#: kernels run on one thread: waking the pool costs more than it saves, much more
#: when other processes keep a core busy (crossover measured by
#: ``experiments/benchmark.py``).
SERIAL_CHUNKS = 4
SERIAL_BLOCKS = 64
#: A 3-D re-pose evaluates a cell's polynomial (`add_polynomial_3d`) when at least this
#: fraction of the cell's rows of controls (along the last axis) moved; sparser edits
#: contract the basis values, skipping the unmoved rows (`add_contraction_3d`).
DENSE_ROWS = 0.5
#: Points this far outside the region (in parameter units) still count as inside:
#: a lattice fitted tightly around a model must move every vertex.
BOUNDARY_TOLERANCE = 1e-9
#: The basis constants a binding keeps, in the order the basis kernels take them
#: (``n_knots`` is zero on Bernstein axes; the last three are B-spline span polynomials).
BASIS_KEYS = ("n_knots", "degree", "binomial", "coefficients", "lead", "shift")
#: Of those, the ones cast to the binding's float type.
FLOAT_KEYS = ("binomial", "coefficients", "lead", "shift")
#: A parallelepiped is degenerate when |det(axes)| falls below this fraction of
#: the cube of its longest edge (flat, or one edge vanishingly short).
DEGENERACY = 1e-10


class TensorBinding(LinearBinding):
    """Binding of a tensor lattice: per-point rows and clamped parameters, grouped by cell.

    The grouping is window by window (about `BIND_WINDOW` rows, whole bind
    chunks; ``meta["window"]`` holds the number): a segment holds the points
    of one window in one cell, in increasing order, and a cell has a segment
    in every window that has points in it.

    The basis values are not stored: a re-pose evaluates each cell's
    displacement polynomial at the parameters (or recomputes the basis
    values from them block by block, for sparse edits), which saves the
    memory traffic of storing them (a bind writes a point's row and
    parameters, not its basis values).

    Arrays
    ------
    index : (m,) int64
        Rows of the influenced points, by segment.
    params : (d, m) float
        Their local parameters, clamped to the region (one row per axis, so
        that the kernels read them contiguously).
    cell_start : (c, d) int
        First control index of each segment's cell block, per axis.
    cell_offset : (c + 1,) int64
        Points ``cell_offset[c]:cell_offset[c+1]`` (of ``index``) form segment ``c``.
    fade : (m,) float, optional
        Fade weight of each point (``outside="fade"`` only).
    n_knots, degree, binomial, coefficients, lead, shift : small arrays
        The basis per axis, as the kernels take it: knot counts (zero on
        Bernstein axes), degrees, binomial coefficients, and each knot
        span's B-spline functions as polynomials in the span's local
        coordinate (`lattices.geometry.bases.span_polynomials`).
    """

    def basis_values(self, dtype=np.float64) -> list[np.ndarray]:
        """Per-axis non-zero basis values of the bound rows, ``(w_a, m)`` each, computed from ``params`` in float64.

        ``dtype`` is float64 (the only one the kernel serves: its callers work in
        double precision); float32 parameters convert exactly.
        """
        missing = [key for key in BASIS_KEYS if key not in self.arrays]
        if missing:
            raise InputError(f"this binding lacks the basis constants {missing} (saved by an earlier version of "
                             "lattices, which kept knots instead of span polynomials); bind the points again")
        params = self.params
        dtype = np.dtype(dtype)
        widths = self.degree + 1
        values = [np.empty((w, params.shape[1]), dtype=dtype) for w in widths]
        tensor_values(params.astype(dtype, copy=False), self.cell_start, self.cell_offset,
                      *_basis_constants(self.arrays, dtype), *values, *(() if len(values) == 3 else (values[0],)))
        return values

    def _assemble_weights(self):
        shape = tuple(self.meta["shape"])
        dim = len(shape)
        values = self.basis_values(np.float64)
        widths = [v.shape[0] for v in values]
        rows, cols, vals = [], [], []
        offsets = self.cell_offset
        for c, start in enumerate(self.cell_start):
            sl = slice(offsets[c], offsets[c + 1])
            product = values[0][:, sl].T
            for a in range(1, dim):
                product = (product[:, :, None] * values[a][:, sl].T[:, None, :]).reshape(product.shape[0], -1)
            grids = np.meshgrid(*[start[a] + np.arange(widths[a]) for a in range(dim)], indexing="ij")
            columns = np.ravel_multi_index(tuple(g.ravel() for g in grids), shape)
            if "fade" in self.arrays:
                product = product * self.fade[sl, None]
            rows.append(np.repeat(self.index[sl], product.shape[1]))
            cols.append(np.tile(columns, product.shape[0]))
            vals.append(product.ravel())
        if rows:
            rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_points, self.n_controls))


def _basis_constants(constants, dtype):
    """``constants[BASIS_KEYS]`` as the basis kernels take them, the floats in ``dtype`` (from a lattice or a binding)."""
    return tuple(constants[key].astype(dtype) if key in FLOAT_KEYS else constants[key] for key in BASIS_KEYS)


def _as_vector(value, name):
    """A float vector argument (its length is checked against the axes by the constructor)."""
    vector = as_array(value, name)
    if vector.ndim != 1:
        raise InputError(f"`{name}` must be a vector (shape (2,) or (3,)), got shape {vector.shape}")
    return vector


def _as_axes(value, name):
    """The edge vectors of a non-degenerate parallelepiped, one per row: ``(2, 2)`` or ``(3, 3)`` float."""
    axes = as_array(value, name)
    if axes.ndim != 2 or axes.shape[0] != axes.shape[1] or axes.shape[0] not in (2, 3):
        raise InputError(f"`{name}` must have shape (2, 2) or (3, 3) (rows are the edge vectors), got shape {axes.shape}")
    lengths = np.linalg.norm(axes, axis=1)
    volume = float(np.linalg.det(axes))
    if np.any(lengths == 0) or abs(volume) <= DEGENERACY * lengths.max() ** axes.shape[0]:
        raise DegenerateError(f"`{name}` span a degenerate parallelepiped (det {volume:.3g}, edge lengths "
                              f"{np.round(lengths, 6).tolist()}); the edge vectors must be linearly independent")
    return axes


def _smoothstep(t):
    """``3t^2 - 2t^3`` on [0, 1] (C1 with zero end slopes) and its derivative."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t)


@register("parallelepiped")
class Parallelepiped(LinearDeformer):
    """Tensor-product FFD lattice on a parallelepiped, in 2-D or 3-D.

    Parameters
    ----------
    origin : (d,) float
        Corner ``X0`` of the parallelepiped.
    axes : (d, d) float
        Rows are the edge vectors ``S, T[, U]``; any non-degenerate
        parallelepiped (rotated, sheared) is allowed.
    shape : int or (d,) int
        Control points per axis ``(l+1, m+1[, n+1])``, at least 2 each (at
        least ``degree + 1`` for B-splines).
    basis : {"bernstein", "bspline"}
        Trivariate Bernstein of degree ``shape - 1`` (Sederberg & Parry), or
        B-splines of ``degree``.
    degree : int or (d,) int, optional
        B-spline degree per axis, 1 to 5 (default 3).  For Bernstein the degree
        is ``shape - 1`` and may be given only as that.
    knots : {"clamped", "uniform"}
        ``"clamped"``: open uniform knots; the corners are interpolated and the
        rest control points sit at the Greville abscissae (not evenly spaced
        near the ends), which gives linear precision.  ``"uniform"``: cardinal
        B-splines, each centred on its own evenly spaced grid node; the region
        deformed is the inner part where every needed control point exists
        (for cubic, one node in from each face).
    outside : {"identity", "clamp", "fade"}
        Points beyond the region (policies of `lattices.glossary.OUTSIDE`):
        unchanged (``inside`` False; the classic method), moved by the
        displacement of the nearest boundary point (constant extrapolation,
        as DCC tools do), or moved by that displacement faded to zero over
        ``fade_distance`` with a C1 smoothstep.  The distance is measured
        from the point to its parameter-space clamp mapped back to space
        (the true distance for rectangular boxes).
    fade_distance : float, optional
        The distance of the fade for ``outside="fade"`` (default: 10 % of
        the longest edge).

    Notes
    -----
    What the analysis tools (`lattices.analysis`) read, all public:
    `local_coordinates` and `region` (the parameter box, for the smooth
    influence of a blend), `axis_basis` (the basis of each axis, for the
    control layers a ``C^k`` join must freeze), `extraction_matrices` and
    `bezier_cells` (the Bezier volumes, for the fold certificate),
    `boundary_samples` (points on the region's faces with their normals) and
    `jacobian` (analytic, from the basis derivatives).

    Examples
    --------
    >>> import numpy as np, lattices
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=(3, 3, 3))
    >>> points = np.array([[0.5, 0.5, 0.5], [2.0, 0.0, 0.0]])
    >>> b = lat.bind(points)
    >>> bool(np.allclose(lat.deform(b, lat.rest), points))
    True
    >>> pose = lat.rest + [0.1, 0.0, 0.0]        # translate every control point
    >>> lat.deform(b, pose).round(3).tolist()   # the outside point stays put
    [[0.6, 0.5, 0.5], [2.0, 0.0, 0.0]]
    >>> lat.deform(lat.bind(points.astype(np.float32)), pose).dtype    # float32 in, float32 out
    dtype('float32')
    """

    parameters = (
        Param("origin", "vector", check=_as_vector, doc="the corner X0"),
        Param("axes", "matrix", check=_as_axes, doc="the edge vectors S, T[, U], one per row"),
        Param("shape", "shape", doc="control points per axis (at least 2; degree + 1 for B-splines)"),
        Param("basis", "choice", "bernstein", choices=BASES),
        Param("degree", "shape", None, doc="B-spline degree per axis, 1 to 5 (Bernstein: shape - 1)"),
        Param("knots", "choice", "clamped", choices=KNOTS),
        Param("outside", "choice", "identity", choices=OUTSIDE, formerly_choices={"falloff": "fade"}),
        Param("fade_distance", "distance", None, check=as_positive, formerly=("falloff",)),
    )

    float32 = True

    def __init__(self, origin, axes, shape, basis: str = "bernstein", degree=None, knots: str = "clamped",
                 outside: str = "identity", fade_distance: float | None = None):
        dim = axes.shape[0]
        origin = as_array(origin, "origin", shape=(dim,))
        lengths = np.linalg.norm(axes, axis=1)
        self.basis = basis
        self.knots = knots
        self.outside = outside
        # Checked from the parameters: at most MAX_ELEMENTS control coordinates are ever built.
        shape = as_shape(shape, "shape", dim, minimum=2, max_elements=MAX_ELEMENTS // dim)
        if self.basis == "bernstein":
            degrees = tuple(s - 1 for s in shape)
            if degree is not None and as_shape(degree, "degree", dim, minimum=1) != degrees:
                raise InputError(f"`degree` of a Bernstein lattice is shape - 1 = {degrees}; got {degree!r}")
            if knots != "clamped":
                raise InputError(f"`knots` applies to basis='bspline' only; got knots={knots!r} with basis='bernstein'")
        else:
            degrees = as_shape(3 if degree is None else degree, "degree", dim, minimum=1)
            if max(degrees) > 5:
                raise InputError(f"`degree` must be 1 to 5 per axis, got {degrees}")
            if any(s < p + 1 for s, p in zip(shape, degrees)):
                raise InputError(f"`shape` must be at least degree + 1 = {tuple(p + 1 for p in degrees)} per axis, got {shape}")
        if fade_distance is None and outside == "fade":
            fade_distance = 0.1 * float(lengths.max())
        self.dim = dim
        self.origin = origin
        self.axes = axes
        self.shape = shape
        self.degree = degrees
        self.fade_distance = fade_distance
        for array in (self.origin, self.axes):
            array.flags.writeable = False
        # Per axis: knot vector, parameter scale (lattice parameter -> knot units),
        # rest abscissae in lattice parameter, and the region deformed.
        self._knots, self._scale, self._region, nodes = [], [], [], []
        for n, p in zip(shape, degrees):
            if self.basis == "bernstein":
                self._knots.append(None)
                self._scale.append(1.0)
                nodes.append(np.linspace(0.0, 1.0, n))
                self._region.append((0.0, 1.0))
            elif self.knots == "clamped":
                knots_a = clamped_knots(n, p)
                self._knots.append(knots_a)
                self._scale.append(1.0)
                nodes.append(greville(knots_a, p))
                self._region.append((0.0, 1.0))
            else:
                self._knots.append(cardinal_knots(n, p))
                self._scale.append(float(n - 1))
                nodes.append(np.arange(n) / (n - 1.0))
                margin = (p - 1) / 2.0 / (n - 1.0)
                self._region.append((margin, 1.0 - margin))
        self._region = np.array(self._region)
        grids = np.meshgrid(*nodes, indexing="ij")
        params = np.stack([g.ravel() for g in grids], axis=1)
        rest = origin + params @ axes
        rest.flags.writeable = False
        self._rest = rest
        # Rows of `_inverse` are the cross products over the triple products.
        if dim == 3:
            S, T, U = axes
            self._inverse = np.stack([np.cross(T, U) / np.dot(np.cross(T, U), S),
                                      np.cross(S, U) / np.dot(np.cross(S, U), T),
                                      np.cross(S, T) / np.dot(np.cross(S, T), U)])
        else:
            S, T = axes
            perp_T, perp_S = np.array([-T[1], T[0]]), np.array([-S[1], S[0]])
            self._inverse = np.stack([perp_T / np.dot(perp_T, S), perp_S / np.dot(perp_S, T)])
        self._widths = tuple(p + 1 for p in degrees)
        self._spans = tuple(1 if self.basis == "bernstein" else n - p for n, p in zip(shape, degrees))

    def _canonical_arguments(self, values):
        # One spelling per lattice: a count is its shape per axis, a Bernstein degree is implied by the shape,
        # and the default fade distance is the one computed, so equal lattices have equal fingerprints.
        return {**values, "shape": self.shape, "degree": None if self.basis == "bernstein" else self.degree,
                "fade_distance": self.fade_distance}

    # -- construction helpers ---------------------------------------------------
    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, shape=None, **options):
        """An axis-aligned lattice enclosing ``points``.

        Parameters
        ----------
        points : (n, d) float, Mesh, pyvista dataset or trimesh mesh
            Points to enclose (d = 2 or 3; a mesh's vertices).
        controls : int, optional
            About how many control points in all; they are shared among the axes
            in proportion to the box's extents.  Default: `DEFAULT_CONTROLS`
            (`lattices.glossary`) spread evenly over the axes, `DEFAULT_PER_AXIS`
            (4 per axis in 3-D, 8 in 2-D), for every basis; B-splines get at
            least ``degree + 1`` per axis.
        padding : float
            Margin on each side, as a fraction of the box's largest extent.
        shape : (d,) int, optional
            Exact control points per axis (overrides ``controls``).
        **options
            The other constructor arguments: ``basis``, ``degree``, ``knots``,
            ``outside``, ``fade_distance``.

        Examples
        --------
        >>> import lattices
        >>> tetrahedron = lattices.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        ...                             [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        >>> lattices.Parallelepiped.around(tetrahedron).shape        # a mesh: its vertices
        (4, 4, 4)
        """
        points, low, extent = padded_box(points, padding, dim=None)
        dim = points.shape[1]
        basis = options.get("basis", "bernstein")
        degree = options.get("degree")
        degrees = np.broadcast_to(np.asarray(3 if degree is None else degree), (dim,)) if basis == "bspline" else None
        minimum = 2 if degrees is None else degrees + 1
        if shape is None:
            if controls is None:
                shape = np.full(dim, DEFAULT_PER_AXIS[dim])
            else:
                controls = as_positive(controls, "controls")
                scale = (controls / np.prod(extent)) ** (1.0 / dim)
                shape = np.round(scale * extent).astype(int)
            shape = np.maximum(shape, minimum)
        shape = as_shape(shape, "shape", dim, minimum=minimum)
        if basis == "bspline" and options.get("knots", "clamped") == "uniform":
            # The deformed region is the inner part: grow the grid by the margin.
            margins = (np.asarray(degrees) - 1) / 2.0
            spacing = extent / (np.asarray(shape) - 1 - 2 * margins)
            low = low - margins * spacing
            extent = spacing * (np.asarray(shape) - 1)
        return cls(low, np.diag(extent), shape, **options)

    # -- the contract -----------------------------------------------------------
    @property
    def rest(self) -> np.ndarray:
        """Rest control points, ``(K, d)`` in C order over ``(i, j[, k])``."""
        return self._rest

    @property
    def control_edges(self) -> np.ndarray:
        """``(E, 2)`` indices of neighbouring control points: the lines of the control net."""
        index = np.arange(self.n_controls).reshape(self.shape)
        edges = []
        for axis in range(self.dim):
            head = np.take(index, np.arange(self.shape[axis] - 1), axis=axis).ravel()
            tail = np.take(index, np.arange(1, self.shape[axis]), axis=axis).ravel()
            edges.append(np.stack([head, tail], axis=1))
        return np.concatenate(edges)

    @property
    def region(self) -> np.ndarray:
        """``(d, 2)`` parameter interval per axis that the lattice deforms."""
        return self._region.copy()

    def _grid_index(self):
        return np.arange(int(np.prod(self.shape))).reshape(self.shape)

    def local_coordinates(self, points) -> np.ndarray:
        """Lattice coordinates ``(s, t[, u])`` by the cross-product formula.

        Parameters
        ----------
        points : (n, d) float

        Returns
        -------
        (n, d) float
            ``X = X0 + s S + t T + u U``; inside the box iff all lie in [0, 1].
        """
        points = as_points(points, "points", dim=self.dim)
        return (points - self.origin) @ self._inverse.T

    def boundary_samples(self, count: int = 256, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Random points on the faces of the deformed region, with outward unit normals.

        An equal share of about ``count`` points on each of the ``2 d``
        faces of `region`, uniform in the face's lattice parameters; the
        normal of a face ``s_a = constant`` is the gradient of ``s_a`` (row
        ``a`` of the inverse of ``axes`` transposed, by the cross-product
        formula), normalised and pointing out.  This is what
        `lattices.analysis.boundary_samples` measures continuity at.

        Parameters
        ----------
        count : int
            About how many samples (rounded up to a multiple of ``2 d``).
        seed : int
            Seed of the random positions on the faces.

        Returns
        -------
        points : (m, d) float
        normals : (m, d) float
        """
        count = as_count(count, "count", 1)
        rng = np.random.default_rng(seed)
        dim = self.dim
        region = self._region
        per_face = max(1, -(-count // (2 * dim)))
        points, normals = [], []
        for axis in range(dim):
            gradient = self._inverse[axis] / np.linalg.norm(self._inverse[axis])
            for side, sign in ((0, -1.0), (1, 1.0)):
                params = region[:, 0] + rng.random((per_face, dim)) * (region[:, 1] - region[:, 0])
                params[:, axis] = region[axis, side]
                points.append(self.origin + params @ self.axes)
                normals.append(np.broadcast_to(sign * gradient, (per_face, dim)))
        return np.concatenate(points), np.concatenate(normals)

    def axis_basis(self, axis: int, x, derivative: int = 0, span=None) -> tuple[np.ndarray, np.ndarray]:
        """The basis functions of one axis that are non-zero at lattice parameters ``x``, or their derivatives.

        Parameters
        ----------
        axis : int
            ``0 .. dim - 1``.
        x : (n,) float
            Lattice parameters along ``axis`` (within `region`).
        derivative : int
            The order of the derivative with respect to the lattice parameter (0: the values).
        span : (n,) int, optional
            The knot span of each parameter (B-spline axes; default: located from ``x``).

        Returns
        -------
        start : (n,) int
            The first control layer along ``axis`` whose function is non-zero at each parameter.
        values : (n, degree[axis] + 1) float
            The functions of layers ``start .. start + degree[axis]`` (Bernstein of degree
            ``shape - 1``, or the B-spline basis on the lattice's knots).
        """
        axis = as_count(axis, "axis", 0, self.dim - 1)
        derivative = as_count(derivative, "derivative")
        x = np.asarray(x, dtype=np.float64)
        if self.basis == "bernstein":
            return np.zeros(x.size, dtype=np.int64), bernstein(self.degree[axis], x, derivative)
        scale = self._scale[axis]
        start, values = bspline_basis(self._knots[axis], self.degree[axis], x * scale, derivative, span)
        return start, values * scale ** derivative

    def extraction_matrices(self) -> tuple[np.ndarray, ...]:
        """Per axis, the matrix taking the controls along it to the Bezier points of its cells.

        Returns
        -------
        tuple of (b_a, shape[a]) float
            For Bernstein, identities (the lattice is one Bezier volume of degree
            ``shape - 1``); for B-splines, the Bezier extraction of each axis's
            knot vector (Boehm's knot insertion, Borden et al. 2011;
            `lattices.geometry.bases.bezier_extraction`), ``b_a = spans_a degree_a + 1``
            rows, the spans of the region in order.  The Bezier points of the
            whole lattice are their tensor (Kronecker) product applied to the controls.
        """
        if self.basis == "bernstein":
            return tuple(np.eye(n) for n in self.shape)
        return tuple(bezier_extraction(knots, degree)[0] for knots, degree in zip(self._knots, self.degree))

    def bezier_cells(self, pose=None) -> np.ndarray:
        """The Bezier nets of the lattice's cells at ``pose`` (default: rest).

        A Bernstein lattice is one Bezier volume (in 2-D a patch); a B-spline
        lattice is one per knot cell of its region, by the extraction along
        each axis (`extraction_matrices`), cell ``c`` being knot cell
        ``numpy.unravel_index(c, spans)`` in C order.  Over lattice parameters
        they are the deformation's map, so the sign of ``det J`` on each
        (`lattices.inversion.certify_jacobian_sign`) certifies folds.

        Parameters
        ----------
        pose : (K, d) float or grid-shaped, optional
            Never modified.

        Returns
        -------
        (c, l+1, m+1[, n+1], d) float
        """
        pose = self.check_pose(self._rest if pose is None else pose)
        grid = pose.reshape(*self.shape, self.dim)
        if self.basis == "bernstein":
            return grid[None]
        for axis, matrix in enumerate(self.extraction_matrices()):
            grid = np.moveaxis(np.tensordot(matrix, grid, axes=([1], [axis])), 0, axis)
        p = self.degree
        spans = [(grid.shape[a] - 1) // p[a] for a in range(self.dim)]
        nets = [grid[tuple(slice(i * p[a], i * p[a] + p[a] + 1) for a, i in enumerate(cell))]
                for cell in np.ndindex(*spans)]
        return np.stack(nets)

    def _bind(self, points):
        # One fused pass (`fill_windows`): per window of rows, locate each point once and write
        # its row and parameters into their place in segment order.
        n, dim = points.shape
        dtype = points.dtype          # float32 points give a float32 binding
        kernel = self._kernel_constants()
        cells = int(np.prod(self._spans))
        chunk, window_rows = self._chunk_and_window(n)
        n_chunks = -(-n // chunk)
        inside = np.empty(n, dtype=bool)
        common = (points, self.origin, self._inverse, self.axes, kernel["low"], kernel["high"],
                  BOUNDARY_TOLERANCE, MODES[self.outside], self.fade_distance or 1.0, kernel["knots"], kernel["n_knots"],
                  kernel["degree"], kernel["scale"], kernel["reciprocal"], kernel["spans"])
        # Segments: the points of one window of rows and one cell, window by window.  A
        # re-pose then writes one window's rows at a time.
        counts = np.zeros((-(-n // window_rows), cells), dtype=np.int64)
        index = np.empty(n, dtype=np.int64)
        params = np.empty((dim, n), dtype=dtype)
        fading = self.outside == "fade"
        fade = np.empty(n if fading else 0, dtype=dtype)
        with dynamic_blocks(n_chunks, SERIAL_CHUNKS, chunk=1):
            fill_windows(*common, window_rows, inside, index, params, fade, counts)
        per_window = counts.sum(axis=1)
        m = int(per_window.sum())
        if m < n:
            close_gaps(window_rows, per_window, index, params, fade)
            index, params, fade = index[:m].copy(), params[:, :m].copy(), fade[:m].copy() if fading else fade
        return self._tensor_binding(points, inside, index, params, fade, counts, window_rows)

    def _tensor_binding(self, points, inside, index, params, fade, per_segment, window_rows):
        """The `TensorBinding` of bind's arrays; ``per_segment[w, cell]`` counts window ``w``'s points of ``cell``."""
        counts = per_segment.ravel()
        present = np.flatnonzero(counts)
        cell_offset = np.r_[0, np.cumsum(counts)[present]].astype(np.int64)
        cell_start = np.stack(np.unravel_index(present % per_segment.shape[1], self._spans), axis=1)
        arrays = {"index": index, "params": params, "cell_start": cell_start.astype(np.int64).reshape(-1, self.dim),
                  "cell_offset": cell_offset}
        if self.outside == "fade":
            arrays["fade"] = fade
        kernel = self._kernel_constants()
        arrays.update({key: kernel[key] for key in BASIS_KEYS})
        return self._linear_binding(points, inside, arrays=arrays, cls=TensorBinding,
                                    meta={"shape": list(self.shape), "window": int(window_rows)})

    def _chunk_and_window(self, n):
        """Points per bind chunk and per window (whole chunks) for a bind of ``n`` points."""
        chunk = max(BIND_CHUNK, -(-n * int(np.prod(self._spans)) // BIND_COUNTS))
        return chunk, chunk * max(1, BIND_WINDOW // chunk)

    def _kernel_constants(self):
        """Per-axis knots (padded), degrees, scales, spans and binomials, as the bind kernels take them."""
        cached = self._cache.get("kernel_constants")
        if cached is None:
            dim = self.dim
            lengths = [0 if k is None else k.size for k in self._knots]
            knots = np.zeros((dim, max(1, *lengths)))
            for a, k in enumerate(self._knots):
                if k is not None:
                    knots[a, :k.size] = k
            binomial = np.zeros((dim, max(self._widths)))
            for a, w in enumerate(self._widths):
                binomial[a, :w] = comb(w - 1, np.arange(w))
            # One over the interior knot spacing per axis (the knots are evenly spaced there).
            reciprocal = np.array([0.0 if k is None else 1.0 / (k[q + 1] - k[q]) for k, q in zip(self._knots, self.degree)])
            # Each span's B-spline functions as polynomials in its local coordinate (Horner in the re-pose).
            width = max(self._widths)
            coefficients = np.zeros((dim, max(self._spans), width, width))
            lead, shift = np.zeros(dim), np.zeros((dim, max(self._spans)))
            for a, k in enumerate(self._knots):
                if k is not None:
                    polynomials, lead[a], shifts = span_polynomials(k, self.degree[a], self._scale[a])
                    coefficients[a, :shifts.size, :self._widths[a], :self._widths[a]] = polynomials
                    shift[a, :shifts.size] = shifts
            # The same functions centred on each span's midpoint, and Bernstein axes as one span
            # (the polynomial re-pose: s = x poly_lead - center).
            monomials = np.zeros_like(coefficients)
            poly_lead, center = np.ones(dim), np.full((dim, max(self._spans)), 0.5)
            for a, w in enumerate(self._widths):
                if self._knots[a] is None:
                    monomials[a, 0, :w, :w] = shifted_polynomials(bernstein_polynomials(w - 1), 0.5)
                else:
                    monomials[a] = shifted_polynomials(coefficients[a], 0.5)
                    poly_lead[a], center[a] = lead[a], shift[a] + 0.5
            cached = {"low": np.ascontiguousarray(self._region[:, 0]), "high": np.ascontiguousarray(self._region[:, 1]),
                      "knots": knots, "n_knots": np.array(lengths, dtype=np.int64), "reciprocal": reciprocal,
                      "degree": np.array(self.degree, dtype=np.int64), "scale": np.array(self._scale, dtype=np.float64),
                      "spans": np.array(self._spans, dtype=np.int64), "binomial": binomial,
                      "coefficients": coefficients, "lead": lead, "shift": shift, "monomials": monomials,
                      "poly_lead": poly_lead, "center": center}
            self._cache["kernel_constants"] = cached
        return cached

    def _add_displacement(self, binding, displacement, out, values=None, rows=None, fade=True, base=None):
        """``out[rows] = base[rows] + W @ displacement`` with the fused kernel, skipping unmoved cells.

        ``base`` defaults to ``out`` (then this adds).  ``out=None`` makes a
        new array: left unfilled when the kernels write every row (every
        point bound, every segment's cell moved), else a copy of ``base``.
        ``values`` replaces the stored per-axis basis values (the Jacobian
        passes derivatives); ``rows`` defaults to the bound point indices.
        Returns ``out``, or None when no bound point moves (``out`` untouched).
        """
        dtype = binding.params.dtype if values is None else values[0].dtype
        moved = np.any(displacement.reshape(*self.shape, displacement.shape[-1]) != 0, axis=-1)
        if not moved.any() or binding.index.size == 0:
            return None
        lo = binding.cell_start
        if moved.all():
            active = np.arange(len(lo))
        else:
            # A cell is active when any control point of its block moved: a box sum over the moved grid.
            summed = np.pad(moved.astype(np.int64), [(1, 0)] * self.dim)
            for axis in range(self.dim):
                summed = np.cumsum(summed, axis=axis)
            hi = lo + np.asarray(self._widths)
            corners = np.array(np.meshgrid(*[[0, 1]] * self.dim, indexing="ij")).reshape(self.dim, -1).T
            count = np.zeros(len(lo), dtype=np.int64)
            for corner in corners:
                index = tuple(np.where(corner[a], hi[:, a], lo[:, a]) for a in range(self.dim))
                count += (-1) ** (self.dim - int(corner.sum())) * summed[index]
            active = np.flatnonzero(count > 0)
        weight = binding.fade if fade and "fade" in binding.arrays else np.zeros(0, dtype=dtype)
        # The kernels may write positions instead of adding displacements to the points (`_add_polynomials`).
        positions = out is None and base is binding.points and weight.size == 0
        if out is None:
            # Every row written by the kernels: no copy of the points first.
            every_row = binding.index.size == binding.n_points and active.size == len(lo)
            out = np.empty_like(base) if every_row else base.copy()
            base = base if every_row else out
        base = out if base is None else base
        if (self.dim == 3 and values is None and rows is None and 2 <= min(self._widths)
                and max(self._widths) <= HORNER_WIDTH):
            dense = np.ones(active.size, dtype=bool) if moved.all() else self._dense_cells(moved, lo[active])
            self._add_polynomials(binding, displacement, active[dense], weight, base, out, positions)
            active = active[~dense]
            if active.size == 0:
                return out
        rows = binding.index if rows is None else rows
        first, last, start = blocks_of_cells(binding.cell_offset, lo, active)
        constants = _basis_constants(self._kernel_constants(), dtype)
        grid = np.ascontiguousarray(displacement.reshape(*self.shape, displacement.shape[-1]), dtype=dtype)
        given = values or [np.zeros((w, 0), dtype=dtype) for w in self._widths]
        params = binding.params if values is None else np.zeros((self.dim, 0), dtype=dtype)    # not read
        with dynamic_blocks(first.size, SERIAL_BLOCKS):
            if self.dim == 3:
                contraction_kernel(self._widths[2])(params, first, last, start, grid, rows, weight, base, out,
                                                    *constants, *given)
            else:
                add_contraction_2d(params, first, last, start, grid, rows, weight, base, out, *constants, *given)
        return out

    def _dense_cells(self, moved, starts):
        """Which cells (by their first controls ``starts``) have at least `DENSE_ROWS` of their rows moved."""
        w0, w1, w2 = self._widths
        row_moved = np.lib.stride_tricks.sliding_window_view(moved, w2, axis=2).any(axis=-1)
        per_cell = np.lib.stride_tricks.sliding_window_view(row_moved, (w0, w1), axis=(0, 1)).sum(axis=(-2, -1))
        return per_cell[starts[:, 0], starts[:, 1], starts[:, 2]] >= DENSE_ROWS * w0 * w1

    def _add_polynomials(self, binding, displacement, segments, weight, base, out, positions=False):
        """`_add_displacement` over the chosen ``segments`` by each cell's polynomial (`add_polynomial_3d`).

        A cell's displacement is one trivariate polynomial in its centred local
        coordinates, computed here once per re-pose from its block of
        displacements (`cell_polynomials`, in float64, then in the binding's
        dtype).  Centred monomials lose at most about ``2^degree`` times more
        bits per axis than the basis values do (`shifted_polynomials`);
        measured at degree 7, float32 re-poses of an adversarial sign pattern
        stay within 2.1e-7 of float64, relative to the coordinates.

        With ``positions`` (``base`` holds the bound points and there is no
        fade) each polynomial also gets its cell's rest position, an affine
        function of the local coordinates, and the kernel writes positions
        without reading the points (a quarter less memory traffic).  A
        result then carries the round-off of the rest position rebuilt from
        the parameters (a few units in the last place of the coordinates)
        instead of the point's own bits.  Points whose parameters were
        clamped (`_clamped_places`) are not at that rest position; they get
        their point plus the difference afterwards.  When they are more
        than 1/16 of the rows (``outside="clamp"``, many points out), the
        displacements are added to the points instead.
        """
        if segments.size == 0:
            return
        dtype = binding.params.dtype
        first, last, groups, cell, starts, center, window, slot = self._polynomial_plan(binding, segments)
        grid = np.ascontiguousarray(displacement.reshape(*self.shape, displacement.shape[-1]), dtype=np.float64)
        poly = np.empty((starts.shape[0], *self._widths, grid.shape[-1]))
        cell_polynomials(grid, starts, self._kernel_constants()["monomials"], poly)
        lead = self._kernel_constants()["poly_lead"].astype(dtype)
        clamped = self._clamped_places(binding) if positions else None
        positions = positions and clamped.size <= binding.index.size // 16
        if positions:
            # x = origin + params @ axes with params_a = (s_a + center_a) / lead_a: constant and linear terms.
            scaled = self.axes / lead.astype(np.float64)[:, None]
            poly[:, 0, 0, 0] += self.origin + center.astype(np.float64) @ scaled
            poly[:, 1, 0, 0] += scaled[0]
            poly[:, 0, 1, 0] += scaled[1]
            poly[:, 0, 0, 1] += scaled[2]
        misplaced = np.zeros(groups.size - 1, dtype=bool)
        with dynamic_blocks(first.size, SERIAL_BLOCKS, chunk=1):
            polynomial_kernel(*self._widths[1:])(binding.params, first, last, groups, cell, poly.astype(dtype, copy=False),
                                                 lead, center, binding.index, weight, base, out, positions, window, slot,
                                                 misplaced)
        if misplaced.any():
            raise InputError("`binding`: its rows do not increase within its segments; bind the points again")
        if positions and clamped.size:
            if segments.size < len(binding.cell_start):
                owner = np.searchsorted(binding.cell_offset, clamped, side="right") - 1
                clamped = clamped[np.isin(owner, segments)]
            rows = binding.index[clamped]
            rest = self.origin + binding.params[:, clamped].T.astype(np.float64) @ self.axes
            out[rows] = binding.points[rows] + (out[rows] - rest)

    def _clamped_places(self, binding):
        """Places in ``binding`` of the points with a parameter on the region's edge (clamped there, or on it).

        Computed once per binding (kept in ``binding.cache``).
        """
        cached = binding.cache.get("clamped_places")
        if cached is None:
            params = binding.params
            low, high = np.ascontiguousarray(self._region.T, dtype=params.dtype)
            flags = np.empty(params.shape[1], dtype=bool)
            on_edge(params, low, high, flags)
            cached = read_only(np.flatnonzero(flags), copy=False)
            binding.cache["clamped_places"] = cached
        return cached

    def _polynomial_plan(self, binding, segments):
        """The blocks of `_add_polynomials` over ``segments``; in ``binding.cache`` when they are all of them.

        Returns ``(first, last, groups, cell, starts, center, window, slot)``:
        block ``b`` covers rows ``first[b]:last[b]`` of cell ``cell[b]``, whose
        controls start at ``starts[cell[b]]`` and whose centre (in the
        kernel's coordinates) is ``center[cell[b]]``; a parallel task takes
        the blocks ``groups[g]:groups[g + 1]`` (one window of rows), and
        ``window`` is the binding's rows per window when the tasks write their
        rows in order (several cells), else 0.  With every segment and
        ``window``, ``slot[r]`` is point ``r``'s place in the binding (-1 when
        it is not bound; int32, 4 bytes per point), which the tasks read
        instead of building the inverse of the window's rows on every re-pose;
        else ``slot`` is empty.  Every re-pose that moves the whole lattice
        reuses one plan (it depends on the binding only).
        """
        every = segments.size == len(binding.cell_start)
        cached = binding.cache.get("polynomial_plan") if every else None
        if cached is not None:
            return cached
        first, last, start = blocks_of_cells(binding.cell_offset, binding.cell_start, segments)
        cells_shape = tuple(n - w + 1 for n, w in zip(self.shape, self._widths))
        keys, cell = np.unique(np.ravel_multi_index(start.T, cells_shape), return_inverse=True)
        starts = np.stack(np.unravel_index(keys, cells_shape), axis=1).astype(np.int64)
        center = self._kernel_constants()["center"][np.arange(self.dim), starts].astype(binding.params.dtype)
        # One parallel task per window of rows (blocks are in window order); with several
        # cells, whose blocks' rows interleave within a window, the task writes row by row.
        # (A block's rows increase, so its first and last rows tell whether it lies in one window.)
        window_rows = int(binding.meta.get("window", BIND_WINDOW))     # bindings saved before it: a guess
        window = binding.index[first] // window_rows
        in_order = keys.size > 1 and np.array_equal(window, binding.index[last - 1] // window_rows)
        groups = np.r_[np.flatnonzero(np.r_[True, window[1:] != window[:-1]]), first.size].astype(np.int64)
        slot = np.zeros(0, dtype=np.int32)
        if every and in_order and binding.index.size < 2**31:       # else each task inverts its rows
            slot = np.full(binding.n_points, -1, dtype=np.int32)
            slot[binding.index] = np.arange(binding.index.size)
        arrays = (first, last, groups, cell.astype(np.int64).ravel(), starts, center)
        plan = (*(read_only(a, copy=False) for a in arrays), window_rows if in_order else 0, read_only(slot, copy=False))
        if every:
            binding.cache["polynomial_plan"] = plan
        return plan

    def _deform(self, binding, pose):
        out = self._add_displacement(binding, pose - self._rest, None, base=binding.points)
        return binding.points.copy() if out is None else out

    def jacobian(self, binding, pose=None) -> np.ndarray:
        """Jacobian of the deformation at the bound points, from the basis derivatives.

        Parameters
        ----------
        binding : TensorBinding
            From ``self.bind``.
        pose : (K, d) float, optional
            Control points (default: rest).

        Returns
        -------
        (n, d, d) float
            ``J[p, i, j] = dF_i / dx_j``; the identity for points not influenced.
            Along an axis where ``outside="clamp"`` or ``"fade"`` clamped a
            point's parameter, the displacement does not vary.
        """
        if not isinstance(binding, TensorBinding) or binding.fingerprint != self.fingerprint:
            raise InputError("`binding` must come from this lattice's bind")
        pose = self.check_pose(self.rest if pose is None else pose)
        displacement = pose - self._rest
        dim = self.dim
        index = binding.index
        points = binding.points[index].astype(np.float64)
        params = (points - self.origin) @ self._inverse.T
        clamped = np.clip(params, self._region[:, 0], self._region[:, 1])
        free = (params >= self._region[:, 0] - BOUNDARY_TOLERANCE) & (params <= self._region[:, 1] + BOUNDARY_TOLERANCE)
        derivative = np.zeros((index.size, dim, dim))     # d(displacement_i) / d(param_a)
        starts = np.repeat(binding.cell_start, np.diff(binding.cell_offset), axis=0)
        local_rows = np.arange(index.size)
        stored = binding.basis_values(np.float64)        # float64 inside
        for axis in range(dim):
            spans = None if self.basis == "bernstein" else starts[:, axis] + self.degree[axis]
            _, deriv = self.axis_basis(axis, clamped[:, axis], 1, spans)
            values = [np.ascontiguousarray(deriv.T) if a == axis else stored[a] for a in range(dim)]
            column = np.zeros((index.size, dim))
            self._add_displacement(binding, displacement, column, values, local_rows, fade=False)
            derivative[:, :, axis] = column * free[:, axis, None]
        jac = derivative @ self._inverse             # d param_a / d x_j = inverse[a, j]
        if "fade" in binding.arrays:
            fade = binding.fade
            jac *= fade[:, None, None]
            corner = self.origin + clamped @ self.axes
            offset = points - corner
            distance = np.linalg.norm(offset, axis=1)
            _, slope = _smoothstep(1.0 - distance / self.fade_distance)
            # d corner / d x = axes^T diag(free) inverse; d distance / d x = (I - that)^T offset / distance
            dcorner = np.einsum("ai,pa,aj->pij", self.axes, free.astype(float), self._inverse)
            with np.errstate(invalid="ignore", divide="ignore"):
                unit = np.where(distance[:, None] > 0, offset / distance[:, None], 0.0)
            grad_distance = np.einsum("pi,pij->pj", unit, np.eye(dim) - dcorner)
            grad_fade = -slope[:, None] / self.fade_distance * grad_distance
            moved = np.zeros((index.size, dim))
            self._add_displacement(binding, displacement, moved, stored, local_rows, fade=False)
            jac += moved[:, :, None] * grad_fade[:, None, :]
        out = np.broadcast_to(np.eye(dim), (binding.n_points, dim, dim)).copy()
        out[index] += jac
        return out
