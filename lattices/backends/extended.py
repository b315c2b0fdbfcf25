"""The ``extended`` back-end: extended free-form deformation (Coquillart 1990).

The user first shapes the lattice itself (bent, cylindrical, prismatic ...),
binds the object to that curved rest lattice, and only then moves control
points: ``x' = F(F°^{-1}(x))``.  The lattice is made of one or more Bezier
volumes (tricubic by default) that share control points: a global array
``rest`` ``(K, 3)`` and, per cell, an index array ``cells[c]`` of shape
``(l+1, m+1, n+1)`` into it.  Cell ``c`` is the map ::

    X_c(s, t, u) = sum_ijk B_i^l(s) B_j^m(t) B_k^n(u) P[cells[c, i, j, k]]

Binding inverts the rest map of each candidate cell (the cells whose
control-net bounding box contains the point) through `lattices.inversion`, to
``(cell, s, t, u)``; deforming is in displacement form ::

    F(x) = x + sum_ijk B_i^l(s) B_j^m(t) B_k^n(u) (pose - rest)[cells[c, i, j, k]]

so ``binding.weights`` is the sparse ``(n_points, K)`` matrix of Bernstein
products, identity at rest is exact, and points outside every cell are left
unchanged (``inside`` False, zero rows).

Extraction.  The controls may instead be the control points of a spline whose
Bezier nets are linear in them: with a sparse ``extraction`` matrix ``E``
``(n_bezier, K)``, the cells index the Bezier points ``Q = E @ P`` and ::

    W = W_bezier @ E

(the Bernstein products of the cells, mapped back to the controls).  A
B-spline lattice edited before binding is one: `Extended.from_edited` splits it
into its knot spans by Bezier extraction (Boehm's knot insertion per axis,
``E = E_s (x) E_t (x) E_u``, Borden et al. 2011), and the pose stays the
B-spline net.

Continuity.  Cells that share a face of control points are C0 across it by
construction (the face is one set of global points; collapsed faces, such as
the axis of a cylindrical lattice, are single points shared by every cell
around them).  C1 across a shared face ``s = 1 | s' = 0`` additionally needs,
for every point of the face, ::

    l_A (P^A_{l,j,k} - P^A_{l-1,j,k}) = l_B (P^B_{1,j,k} - P^B_{0,j,k})

(for tricubic cells ``P^A_3 - P^A_2 = P^B_1 - P^B_0``: the three points are
collinear and equally spaced).  `Extended.continuity_defect` measures it,
`Extended.constrain` returns the nearest pose (least squares) that satisfies
it, and ``continuity="C1"`` checks it on the rest lattice and on every pose.

References
----------
.. [1] S. Coquillart, "Extended free-form deformation: a sculpturing tool for
   3D geometric modeling", SIGGRAPH '90, Computer Graphics 24(4):187-196, 1990.
.. [2] T. W. Sederberg, S. R. Parry, "Free-form deformation of solid geometric
   models", SIGGRAPH '86, Computer Graphics 20(4):151-160, 1986.
.. [3] M. J. Borden, M. A. Scott, J. A. Evans, T. J. R. Hughes, "Isogeometric
   finite element data structures based on Bezier extraction of NURBS",
   International Journal for Numerical Methods in Engineering 87:15-47, 2011.
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import lsqr
from scipy.spatial import cKDTree

from ..core import LinearBinding, LinearDeformer
from ..declared import Param
from ..errors import DegenerateError, InputError, as_array, as_count, as_positive, as_shape, check_choice
from ..glossary import DEFAULT_CONTROLS
from ..geometry.points import padded_box
from ..inversion import BOUNDARY, HALVINGS, MAX_STEP, METHODS, SINGULAR, BezierVolume, invert
from .._kernels.extended import WEIGHT_KINDS, candidate_cells, weight_rows
from .._kernels.newton import FORMS, invert_candidates, run_chunks
from . import register
from .parallelepiped import Parallelepiped

__all__ = ["Extended", "CONTINUITY"]

#: Continuity levels a lattice can promise across shared faces.
CONTINUITY = ("C0", "C1")
#: Points per compiled Newton pass (bounds the table of candidate cells).
BIND_CHUNK = 1 << 16
#: Relative tolerance (of the lattice size) for merging coincident control
#: points, for the bounding-box margin and for the C1 check.
MERGE = 1e-9
C1_TOLERANCE = 1e-9
#: Rows of an extraction matrix must sum to 1 within this (affine combinations).
EXTRACTION_TOLERANCE = 1e-9
#: A cell's extraction block is taken as a product of per-axis maps when it is one to this
#: (relative to its largest entry): the products of a Kronecker extraction are exact to round-off.
FACTOR_TOLERANCE = 1e-13
#: Control points per axis that `Extended.around` aims at without ``controls``: the cube root of
#: ``DEFAULT_CONTROLS`` (4: one tricubic cell).
DEFAULT_PER_AXIS = int(round(DEFAULT_CONTROLS ** (1.0 / 3.0)))


def _voxel_index(boxes: np.ndarray, margin: float, per_axis: int):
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


def _c1_constraints(cells: np.ndarray):
    """Triples ``(inner_A, shared, inner_B)`` and the degrees across each shared face.

    Two faces are shared when they hold the same multiset of global indices;
    face points that occur more than once in a face (collapsed faces) carry no
    C1 condition, nor do triples whose inner point is the shared point itself.
    """
    faces: dict[tuple, list] = {}
    for c, cell in enumerate(cells):
        for axis in range(3):
            degree = cell.shape[axis] - 1
            for side, inner in ((0, 1), (degree, degree - 1)):
                face = np.take(cell, side, axis=axis)
                faces.setdefault(tuple(np.sort(face.ravel()).tolist()), []).append(
                    (face, np.take(cell, inner, axis=axis), degree))
    rows = []
    for group in faces.values():
        for (face_a, inner_a, deg_a), (face_b, inner_b, deg_b) in zip(group[:-1], group[1:]):
            values, counts = np.unique(face_b, return_counts=True)
            unique_b = set(values[counts == 1].tolist())
            where_b = {int(g): pos for pos, g in zip(zip(*np.nonzero(np.ones_like(face_b, bool))), face_b.ravel())
                       if int(g) in unique_b}
            values_a, counts_a = np.unique(face_a, return_counts=True)
            unique_a = set(values_a[counts_a == 1].tolist())
            for pos in zip(*np.nonzero(np.ones_like(face_a, bool))):
                g = int(face_a[pos])
                if g not in unique_a or g not in where_b:
                    continue
                a, b = int(inner_a[pos]), int(inner_b[where_b[g]])
                if a == g or b == g:
                    continue
                if a > b:
                    a, b, da, db = b, a, deg_b, deg_a
                else:
                    da, db = deg_a, deg_b
                rows.append((a, g, b, da, db))
    if not rows:
        return np.zeros((0, 5), dtype=np.int64)
    return np.unique(np.array(rows, dtype=np.int64), axis=0)


def _merge(nets: np.ndarray, tolerance: float):
    """Global control points and per-cell indices from per-cell nets, merging coincident points."""
    flat = nets.reshape(-1, 3)
    pairs = cKDTree(flat).query_pairs(tolerance, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(flat), len(flat)))
    _, labels = connected_components(graph, directed=False)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    # Number the merged points in order of first appearance.
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return flat[first[order]], rank[inverse].reshape(nets.shape[:-1])


def _frame(axis):
    """Unit ``axis`` and two unit vectors completing a right-handed frame."""
    other = np.eye(3)[int(np.argmin(np.abs(axis)))]
    e1 = np.cross(axis, other)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _grid_cells(sizes, degrees):
    """Cells of a grid of ``sizes`` points cut into blocks of ``degrees + 1`` sharing faces, C order."""
    numbers = np.arange(int(np.prod(sizes))).reshape(sizes)
    counts = [(s - 1) // d for s, d in zip(sizes, degrees)]
    d0, d1, d2 = degrees
    return np.stack([numbers[a * d0:a * d0 + d0 + 1, b * d1:b * d1 + d1 + 1, c * d2:c * d2 + d2 + 1]
                     for a in range(counts[0]) for b in range(counts[1]) for c in range(counts[2])])


class ExtractionMatrix(sp.csr_matrix):
    """A checked extraction matrix: read-only CSR whose `identity_digest` is a digest of its entries.

    The fingerprint of a lattice covers its declared arguments by value; this
    gives the extraction (a sparse matrix, which has no array digest of its
    own) one, so that lattices built from equal extractions, in any process,
    have one fingerprint and accept each other's bindings.
    """

    def identity_digest(self, pose: bool = False) -> str:
        """A digest of the shape and the entries (``pose`` is accepted for the declared protocol)."""
        digest = hashlib.sha1(np.array(self.shape, dtype=np.int64).tobytes())
        for part in (self.data.astype(np.float64), self.indices.astype(np.int64), self.indptr.astype(np.int64)):
            digest.update(np.ascontiguousarray(part).tobytes())
        return digest.hexdigest()[:16]

    def __repr__(self) -> str:
        return f"<{self.shape} extraction, {self.nnz} entries>"


def _as_extraction_matrix(value, name):
    """An extraction matrix argument: finite, as a read-only `ExtractionMatrix` copy (sorted, no stored zeros)."""
    try:
        matrix = ExtractionMatrix(sp.csr_matrix(value, dtype=np.float64, copy=True))
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be a matrix (dense or scipy sparse), got "
                         f"{type(value).__name__}: {exc}") from None
    if not np.isfinite(matrix.data).all():
        raise InputError(f"`{name}` must be finite")
    matrix.eliminate_zeros()
    matrix.sort_indices()
    for part in (matrix.data, matrix.indices, matrix.indptr):
        part.flags.writeable = False
    return matrix


def _check_extraction(matrix, n_bezier: int, n_controls: int):
    """An extraction matrix fits the lattice: ``(n_bezier, n_controls)``, rows summing to 1."""
    if matrix.shape[1] != n_controls or matrix.shape[0] < n_bezier:
        raise InputError(f"`extraction` must have shape (n_bezier, {n_controls}) with n_bezier >= {n_bezier} "
                         f"(the largest index in `cells` plus 1), got shape {matrix.shape}")
    sums = np.asarray(matrix.sum(axis=1)).ravel()
    worst = int(np.argmax(np.abs(sums - 1.0)))
    if abs(sums[worst] - 1.0) > EXTRACTION_TOLERANCE:
        raise InputError(f"`extraction` rows must sum to 1 (each Bezier point an affine combination of the "
                         f"controls); row {worst} sums to {sums[worst]:.6g}")
    return matrix


def _as_control_points(value, name):
    return as_array(value, name, shape=(None, 3))


def _as_cells(value, name):
    """Cell index arrays ``(c, l+1, m+1, n+1)`` of integers, degree at least 1 per axis: int64."""
    try:
        index = np.array(value, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be an integer array, got {type(value).__name__}: {exc}") from None
    if index.ndim != 4 or index.shape[0] == 0 or min(index.shape[1:]) < 2:
        raise InputError(f"`{name}` must have shape (c, l+1, m+1, n+1) with c >= 1 and l, m, n >= 1, "
                         f"got shape {index.shape}")
    if not np.issubdtype(index.dtype, np.integer):
        if not np.issubdtype(index.dtype, np.number) or not np.all(index == np.round(index)):
            raise InputError(f"`{name}` must hold integer indices, got dtype {index.dtype}")
    return index.astype(np.int64)


def _as_index_array(value, name):
    return as_array(value, name, dtype=np.int64, allow_empty=True)


def _as_iterations(value, name):
    return as_count(value, name, 1)


def _padded(rows):
    """Integer rows of different lengths as one zero-padded ``(len(rows), longest)`` array."""
    out = np.zeros((len(rows), max(len(r) for r in rows)), dtype=np.int64)
    for c, r in enumerate(rows):
        out[c, :len(r)] = r
    return out


def _as_edges(edges, n_controls: int):
    edges = as_array(edges, "control_edges", dtype=np.int64, allow_empty=True)
    if edges.ndim != 2 or edges.shape[1] != 2:
        raise InputError(f"`control_edges` must have shape (E, 2), got shape {edges.shape}")
    if edges.size and (edges.min() < 0 or edges.max() >= n_controls):
        raise InputError(f"`control_edges` indices must lie in [0, {n_controls}), got range "
                         f"[{int(edges.min())}, {int(edges.max())}]")
    edges.flags.writeable = False
    return edges


@register("extended")
class Extended(LinearDeformer):
    """Extended FFD lattice: Bezier volumes sharing control points (Coquillart).

    Parameters
    ----------
    control_points : (K, 3) float
        Rest positions of the global control points (the edited lattice).
    cells : (c, l+1, m+1, n+1) int
        Per cell, the indices into ``control_points`` (or, with an
        ``extraction``, into the Bezier points ``extraction @ control_points``)
        of its Bezier net, in C order over ``(i, j, k)``; degree at least 1 per
        axis, the same for every cell.  A collapsed face repeats an index.
    continuity : {"C0", "C1"}
        ``"C1"`` checks the C1 conditions across shared faces (see the module
        notes) on the rest lattice and on every pose; use `constrain` to make
        a pose satisfy them.
    tol : float
        Inversion tolerance relative to the cell size (see `lattices.invert`).
    max_iter : int
        Newton iterations at most.
    extraction : (n_bezier, K) float matrix (dense or scipy sparse), optional
        The Bezier points as linear maps of the controls, ``Q = E @ P`` (rows
        summing to 1); default: the controls are the Bezier points.  The
        weights become ``W_bezier @ E``.
    control_edges : (E, 2) int, optional
        Lines of the control net (for pictures); default: the edges of the
        cells' nets, or none with an ``extraction``.
    grid_index : int array, optional
        The row of ``control_points`` at each position of a control grid
        (several positions may share a row), for `grid`, `index` and
        grid-shaped poses.  The constructors set it: ``shape`` for `box`,
        `around` and `from_edited`; ``(sector, ring, layer)`` for `cylinder`
        and `prism`.

    Raises
    ------
    DegenerateError
        If a cell folds over itself (``det J`` changes sign, decided from the
        Bernstein coefficients of ``det J``: see `BezierVolume.orientation`),
        has no volume, or is mirrored relative to the others.

    Notes
    -----
    The analysis tools (`lattices.analysis`) read `bezier_cells` for the fold
    certificate; the Jacobian is taken by central differences.

    Constructors: `Extended.from_edited` (a Bernstein or B-spline
    `Parallelepiped` whose control points were moved before binding),
    `Extended.cylinder`,
    `Extended.prism`, `Extended.box` (a block of tricubic cells),
    `Extended.from_cells` and `Extended.around`.

    References
    ----------
    .. [1] S. Coquillart, "Extended free-form deformation: a sculpturing tool
       for 3D geometric modeling", SIGGRAPH '90, 24(4):187-196, 1990.
    .. [2] M. J. Borden et al., "Isogeometric finite element data structures
       based on Bezier extraction of NURBS", Int. J. Numer. Meth. Engng
       87:15-47, 2011.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> box = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=4)
    >>> edited = box.rest.copy()
    >>> edited[:, 2] += 0.2 * np.sin(np.pi * edited[:, 0])      # bend the lattice, then bind
    >>> lat = lattices.Extended.from_edited(box, edited)
    >>> points = np.array([[0.5, 0.5, 0.6], [0.5, 0.5, 2.0]])
    >>> b = lat.bind(points)
    >>> b.inside.tolist(), bool(np.allclose(lat.deform(b, lat.rest), points))
    ([True, False], True)
    >>> lat.deform(b, lat.rest + [0.0, 0.0, 0.1]).round(6).tolist()
    [[0.5, 0.5, 0.7], [0.5, 0.5, 2.0]]
    """

    parameters = (
        Param("control_points", "points", check=_as_control_points),
        Param("cells", "indices", check=_as_cells),
        Param("continuity", "choice", "C0", choices=CONTINUITY),
        Param("tol", "scalar", 1e-10, check=as_positive),
        Param("max_iter", "count", 50, check=_as_iterations),
        Param("extraction", "object", None, check=_as_extraction_matrix),
        Param("control_edges", "indices", None, check=_as_index_array),
        Param("grid_index", "indices", None, check=_as_index_array),
    )

    def __init__(self, control_points, cells, continuity: str = "C0", tol: float = 1e-10, max_iter: int = 50,
                 extraction=None, control_edges=None, grid_index=None):
        rest = control_points
        index = cells
        if extraction is None:
            if index.min() < 0 or index.max() >= rest.shape[0]:
                raise InputError(f"`cells` indices must lie in [0, {rest.shape[0]}), got range "
                                 f"[{int(index.min())}, {int(index.max())}]")
            self._extraction = None
            bezier = rest
        else:
            if index.min() < 0:
                raise InputError(f"`cells` indices must be >= 0, got {int(index.min())}")
            self._extraction = _check_extraction(extraction, int(index.max()) + 1, rest.shape[0])
            bezier = self._extraction @ rest
            bezier.flags.writeable = False
        self._edges = None if control_edges is None else _as_edges(control_edges, rest.shape[0])
        self._grid = None
        if grid_index is not None:
            grid = grid_index
            if grid.ndim < 2 or grid.min() < 0 or grid.max() >= rest.shape[0] or \
                    np.unique(grid).size != rest.shape[0]:
                raise InputError(f"`grid_index` must be an integer grid covering every row of the "
                                 f"{rest.shape[0]} control points, got shape {grid.shape}")
            grid.flags.writeable = False
            self._grid = grid
        self.continuity = continuity
        self.tol = tol
        self.max_iter = max_iter
        rest.flags.writeable = False
        index.flags.writeable = False
        self._rest = rest
        self._cells = index
        self.degree = tuple(int(s) - 1 for s in index.shape[1:])
        volumes, signs = [], []
        for c, cell in enumerate(index):
            try:
                volume = BezierVolume(bezier[cell])
                signs.append(volume.orientation(name=f"control_points of cell {c}"))
            except DegenerateError as exc:
                raise DegenerateError(f"cell {c} is degenerate: {exc}") from None
            volumes.append(volume)
        mirrored = [c for c, s in enumerate(signs) if s != signs[0]]
        if mirrored:
            raise DegenerateError(f"cells {mirrored[:10]} are mirrored relative to cell 0 (det J of opposite "
                                  "sign); a lattice must keep one orientation")
        self._volumes = tuple(volumes)
        self._boxes = np.stack([v.bounding_box for v in volumes])
        low, high = rest.min(axis=0), rest.max(axis=0)
        self.size = float(np.linalg.norm(high - low))
        self._constraints = _c1_constraints(index)
        if self.continuity == "C1":
            defect = self.continuity_defect(rest)
            if defect > C1_TOLERANCE * self.size:
                raise InputError(f"`control_points` violate the C1 conditions across shared faces by {defect:.3g}; "
                                 "use continuity='C0' or fix the rest lattice (see Extended.constrain)")

    # -- constructors -------------------------------------------------------------
    @classmethod
    def from_cells(cls, control_points, cells, continuity: str = "C0", **options) -> "Extended":
        """A lattice from global control points and per-cell index arrays (see the class)."""
        return cls(control_points, cells, continuity, **options)

    @classmethod
    def from_edited(cls, lattice, moved_control_points, **options) -> "Extended":
        """An extended lattice from a `Parallelepiped` edited before binding.

        Parameters
        ----------
        lattice : Parallelepiped
            A 3-D lattice with ``outside="identity"``.  With
            ``basis="bernstein"`` it becomes one Bezier volume of degree
            ``shape - 1``.  With ``basis="bspline"`` (any degree per axis,
            clamped or uniform knots) it becomes one Bezier volume per knot
            cell, by Bezier extraction (`lattices.geometry.bases.bezier_extraction`);
            the controls stay the B-spline control points and the cells cover
            the lattice's region (for uniform knots, the inner part).
        moved_control_points : (K, 3) float
            The edited rest positions, in ``lattice.rest`` order; never modified.
        **options
            ``continuity``, ``tol``, ``max_iter``.

        Returns
        -------
        Extended
            With the unedited control points it deforms exactly as ``lattice``
            (to round-off).  For B-splines, cell ``c`` is the knot cell
            ``numpy.unravel_index(c, counts)`` in C order, with ``counts`` the
            knot spans per axis.

        References
        ----------
        .. [1] M. J. Borden et al., "Isogeometric finite element data
           structures based on Bezier extraction of NURBS", Int. J. Numer.
           Meth. Engng 87:15-47, 2011.

        Examples
        --------
        >>> import numpy as np, lattices
        >>> box = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=(5, 4, 4), basis="bspline", degree=2)
        >>> lat = lattices.Extended.from_edited(box, box.rest)
        >>> lat.n_controls, len(lat.volumes), lat.degree
        (80, 12, (2, 2, 2))
        """
        if not isinstance(lattice, Parallelepiped):
            raise InputError(f"`lattice` must be a Parallelepiped, got {type(lattice).__name__}")
        if lattice.dim != 3:
            raise InputError(f"`lattice` must be 3-D, got a {lattice.dim}-D lattice")
        if lattice.outside != "identity":
            raise InputError(f"`lattice` must have outside='identity' (points outside an extended lattice are "
                             f"unchanged); got outside={lattice.outside!r}")
        moved = as_array(moved_control_points, "moved_control_points", shape=lattice.rest.shape)
        if lattice.basis == "bernstein":
            cells = np.arange(moved.shape[0]).reshape(1, *lattice.shape)
            return cls(moved, cells, grid_index=cells[0], **options)
        matrices = lattice.extraction_matrices()
        extraction = sp.kron(matrices[0], sp.kron(matrices[1], matrices[2]), format="csr")
        cells = _grid_cells(tuple(m.shape[0] for m in matrices), lattice.degree)
        return cls(moved, cells, extraction=extraction, control_edges=lattice.control_edges,
                   grid_index=np.arange(moved.shape[0]).reshape(lattice.shape), **options)

    @classmethod
    def box(cls, origin, axes, cells=1, degree: int = 3, **options) -> "Extended":
        """A parallelepiped block of ``cells`` Bezier cells of ``degree`` sharing faces.

        Parameters
        ----------
        origin : (3,) float
            Corner of the block.
        axes : (3, 3) float
            Rows are the block's edge vectors.
        cells : int or (3,) int
            Cells per axis.
        degree : int
            Bezier degree of every cell along every axis (3: tricubic).
        **options
            ``continuity``, ``tol``, ``max_iter``.
        """
        origin = as_array(origin, "origin", shape=(3,))
        axes = as_array(axes, "axes", shape=(3, 3))
        counts = as_shape(cells, "cells", 3, minimum=1)
        degree = as_count(degree, "degree", 1)
        sizes = [degree * c + 1 for c in counts]
        grids = np.meshgrid(*[np.linspace(0.0, 1.0, s) for s in sizes], indexing="ij")
        rest = origin + np.stack([g.ravel() for g in grids], axis=1) @ axes
        return cls(rest, _grid_cells(sizes, (degree,) * 3), grid_index=np.arange(rest.shape[0]).reshape(sizes),
                   **options)

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, cells=None, degree: int = 3,
               **options):
        """An unedited block of Bezier cells (tricubic by default) enclosing ``points``.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh mesh
            Points to enclose (a mesh's vertices).
        controls : int, optional
            About how many control points; cells per axis follow the box's
            extents (``degree c + 1`` control points per axis).  Default:
            `DEFAULT_CONTROLS` (`lattices.glossary`) spread evenly,
            `DEFAULT_PER_AXIS` (4) control points per axis rounded to whole
            cells: one tricubic cell.
        padding : float
            Margin on each side, as a fraction of the largest extent.
        cells : (3,) int, optional
            Exact cells per axis (overrides ``controls``).
        degree : int
            Bezier degree of every cell along every axis, as in `box` (the
            block's construction; the lattice itself takes its cells).
        **options
            The other constructor arguments: ``continuity``, ``tol``, ``max_iter``.

        Examples
        --------
        >>> import lattices
        >>> tetrahedron = lattices.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        ...                             [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        >>> lat = lattices.Extended.around(tetrahedron)               # a mesh: its vertices
        >>> lat.n_controls, lat.degree
        (64, (3, 3, 3))
        """
        points, low, extent = padded_box(points, padding)
        degree = as_count(degree, "degree", 1)
        if cells is None:
            if controls is None:
                cells = (max(1, round((DEFAULT_PER_AXIS - 1) / degree)),) * 3
            else:
                controls = as_positive(controls, "controls")
                per_axis = (controls / np.prod(extent)) ** (1.0 / 3.0) * extent
                cells = np.maximum(1, np.round((per_axis - 1) / degree)).astype(int)
        return cls.box(low, np.diag(extent), cells, degree, **options)

    @classmethod
    def _fan(cls, center, rims, extrusion, layers, **options):
        """Wedges from the axis through ``center`` to the rim curves ``rims`` (q, 4, 3), extruded."""
        sectors = rims.shape[0]
        ramp = np.arange(4) / 3.0
        nets = np.empty((layers * sectors, 4, 4, 4, 3))
        for layer in range(layers):
            heights = (layer + ramp) / layers
            for q in range(sectors):
                nets[layer * sectors + q] = (center + ramp[:, None, None, None] * rims[q][None, :, None, :]
                                             + heights[None, None, :, None] * extrusion)
        scale = float(np.linalg.norm(np.ptp(nets.reshape(-1, 3), axis=0)))
        rest, cells = _merge(nets, MERGE * scale)
        # (sector, ring, layer): angular position 3 q + j (periodic), ring i
        # (0 on the axis), height 3 layer + k.
        grid = np.empty((3 * sectors, 4, 3 * layers + 1), dtype=np.int64)
        for layer in range(layers):
            for q in range(sectors):
                cell = cells[layer * sectors + q]
                for j in range(4):
                    grid[(3 * q + j) % (3 * sectors), :, 3 * layer:3 * layer + 4] = cell[:, j, :]
        return cls(rest, cells, grid_index=grid, **options)

    @classmethod
    def cylinder(cls, center, axis, radius: float, height: float, sectors: int = 4, layers: int = 1,
                 **options) -> "Extended":
        """A cylindrical lattice of tricubic Bezier wedges around an axis.

        Wedge ``q`` has parameters ``s`` (radial, 0 on the axis), ``t``
        (angular, the cubic Bezier arc of angle ``2 pi / sectors`` with handles
        ``4/3 tan(theta / 4) r``) and ``u`` (along the axis)::

            P_ijk = center + (i / 3) A_j + ((layer + k / 3) / layers) h axis

        The face ``s = 0`` is collapsed onto the axis (one global control point
        per height, shared by every wedge), so ``det J = 0`` there; inversion
        handles it with Levenberg-Marquardt steps and clamping onto the face.
        Neighbouring wedges and layers share faces; the rest lattice is C1
        across them (the arc handles are collinear and equally long).

        The controls are addressed as a ``(3 sectors, 4, 3 layers + 1)``
        grid of ``(sector, ring, layer)``: angular position ``3 q + j``
        around the axis, ring ``i`` (0 on the axis, 3 on the rim) and height
        ``3 layer + k``; ``lattice.index(sector, ring, layer)`` is the row of
        a pose, ``lattice.grid(pose)`` the pose on that grid (every sector's
        ring 0 is the one axis control at that height).

        Parameters
        ----------
        center : (3,) float
            Centre of the bottom disc.
        axis : (3,) float
            Direction of the axis (normalised).
        radius, height : float
            ``r`` and ``h``.
        sectors : int
            Wedges around the axis, at least 3.
        layers : int
            Wedges along the axis.
        **options
            ``continuity``, ``tol``, ``max_iter``.

        Examples
        --------
        >>> import numpy as np
        >>> lat = Extended.cylinder([0, 0, 0], [0, 0, 1], radius=1.0, height=2.0)
        >>> lat.n_controls, len(lat.volumes)
        (148, 4)
        >>> b = lat.bind([[0.0, 0.0, 1.0], [0.5, 0.3, 1.5], [2.0, 0.0, 0.0]])
        >>> b.inside.tolist()
        [True, True, False]
        >>> lat.grid_shape, float(np.linalg.norm(lat.rest[lat.index(3, 3, 0)]))   # ring 3: on the rim
        ((12, 4, 4), 1.0)
        >>> lat.index(0, 0, 2) == lat.index(7, 0, 2)                              # ring 0: the axis
        True
        """
        center = as_array(center, "center", shape=(3,))
        axis = as_array(axis, "axis", shape=(3,))
        length = float(np.linalg.norm(axis))
        if length == 0:
            raise InputError("`axis` must be a non-zero vector, got [0, 0, 0]")
        axis = axis / length
        radius = as_positive(radius, "radius")
        height = as_positive(height, "height")
        sectors = as_count(sectors, "sectors", 3)
        layers = as_count(layers, "layers", 1)
        e1, e2 = _frame(axis)
        theta = 2.0 * np.pi / sectors
        handle = 4.0 / 3.0 * np.tan(theta / 4.0) * radius
        rims = np.empty((sectors, 4, 3))
        for q in range(sectors):
            a0, a1 = q * theta, (q + 1) * theta
            start = radius * (np.cos(a0) * e1 + np.sin(a0) * e2)
            end = radius * (np.cos(a1) * e1 + np.sin(a1) * e2)
            rims[q] = [start, start + handle * (-np.sin(a0) * e1 + np.cos(a0) * e2),
                       end - handle * (-np.sin(a1) * e1 + np.cos(a1) * e2), end]
        return cls._fan(center, rims, height * axis, layers, **options)

    @classmethod
    def prism(cls, base, height, center=None, layers: int = 1, **options) -> "Extended":
        """A prismatic lattice: tricubic wedges from a centre to the edges of a polygon, extruded.

        Wedge ``q`` spans the centre and the base edge ``v_q -> v_{q+1}``
        (straight, so the rest lattice is C0 but not C1 across the wedges at
        the polygon's corners); its face on the axis through ``center`` is
        collapsed, as in `cylinder`, and the controls are addressed by
        ``(sector, ring, layer)`` the same way (sector ``3 q`` is base vertex
        ``q``).

        Parameters
        ----------
        base : (p, 3) float
            Vertices of a planar polygon, star-shaped about ``center``, in
            order; ``p >= 3``.
        height : (3,) float
            Extrusion vector.
        center : (3,) float, optional
            Apex of the wedges on the base (default: the vertex mean).
        layers : int
            Wedges along the extrusion.
        **options
            ``continuity``, ``tol``, ``max_iter``.
        """
        base = as_array(base, "base", shape=(None, 3))
        if base.shape[0] < 3:
            raise InputError(f"`base` must have at least 3 vertices, got shape {base.shape}")
        height = as_array(height, "height", shape=(3,))
        if not np.linalg.norm(height) > 0:
            raise InputError("`height` must be a non-zero vector")
        center = base.mean(axis=0) if center is None else as_array(center, "center", shape=(3,))
        layers = as_count(layers, "layers", 1)
        ends = np.roll(base, -1, axis=0)
        ramp = np.arange(4) / 3.0
        rims = base[:, None, :] + ramp[None, :, None] * (ends - base)[:, None, :] - center
        return cls._fan(center, rims, height, layers, **options)

    # -- the contract --------------------------------------------------------------
    @property
    def rest(self) -> np.ndarray:
        """Rest control points ``(K, 3)`` (the edited lattice)."""
        return self._rest

    @property
    def cells(self) -> np.ndarray:
        """Per-cell indices into ``rest`` (or into `bezier_points`), ``(c, l+1, m+1, n+1)`` (read-only)."""
        return self._cells

    @property
    def extraction(self):
        """``(n_bezier, K)`` scipy CSR matrix with ``bezier_points = extraction @ controls``, or None.

        None means the controls are the Bezier points themselves.
        """
        return self._extraction

    def bezier_points(self, pose=None) -> np.ndarray:
        """The Bezier points the cells index, at ``pose`` (default rest).

        Parameters
        ----------
        pose : (K, 3) float, optional
            Never modified.

        Returns
        -------
        (n_bezier, 3) float
            ``extraction @ pose``, or a copy of ``pose`` without an extraction.
        """
        pose = self._rest if pose is None else as_array(pose, "pose", shape=self._rest.shape)
        return self._to_bezier(pose).copy()

    def _to_bezier(self, pose):
        return pose if self._extraction is None else self._extraction @ pose

    @property
    def control_edges(self) -> np.ndarray:
        """``(E, 2)`` control indices joined by a line of the control net (sorted pairs, no repeats).

        By default the edges of every cell's net between neighbouring indices
        along each axis (collapsed edges dropped); with an ``extraction``, the
        ``control_edges`` given to the constructor (for B-spline lattices, the
        grid lines of the B-spline net), or none.
        """
        if self._edges is not None:
            return self._edges
        if "control_edges" in self._cache:
            return self._cache["control_edges"]
        if self._extraction is not None:
            return np.zeros((0, 2), dtype=np.int64)
        pairs = []
        for axis in range(1, 4):
            size = self._cells.shape[axis]
            head = np.take(self._cells, np.arange(size - 1), axis=axis).ravel()
            tail = np.take(self._cells, np.arange(1, size), axis=axis).ravel()
            pairs.append(np.stack([head, tail], axis=1))
        pairs = np.sort(np.concatenate(pairs), axis=1)
        pairs = np.unique(pairs[pairs[:, 0] != pairs[:, 1]], axis=0)
        pairs.flags.writeable = False
        self._cache["control_edges"] = pairs
        return pairs

    @property
    def volumes(self) -> tuple:
        """The rest cells as `lattices.BezierVolume` objects."""
        return self._volumes

    @property
    def constraints(self) -> np.ndarray:
        """C1 conditions ``(inner_A, shared, inner_B, degree_A, degree_B)``, one row each."""
        out = self._constraints.copy()
        out.flags.writeable = False
        return out

    def _grid_index(self):
        return self._grid

    def bezier_cells(self, pose=None) -> np.ndarray:
        """The Bezier nets of the cells at ``pose`` (default: rest): ``bezier_points(pose)[cells]``.

        Over their parameter cubes they are the lattice's map, so the sign of
        ``det J`` on each (`lattices.inversion.certify_jacobian_sign`)
        certifies folds (`lattices.analysis.folds`).

        Parameters
        ----------
        pose : (K, 3) float, optional
            Never modified.

        Returns
        -------
        (c, l+1, m+1, n+1, 3) float
        """
        return self.bezier_points(pose)[self._cells]

    def continuity_defect(self, pose) -> float:
        """Largest C1 mismatch ``|l_A (P_g - P_A) - l_B (P_B - P_g)|`` over the shared faces.

        Measured on the Bezier points (``extraction @ pose`` with an extraction;
        B-spline lattices of degree >= 2 are C1 by construction).

        Parameters
        ----------
        pose : (K, 3) float

        Returns
        -------
        float
            0 when there are no shared faces with C1 conditions.
        """
        pose = LinearDeformer.check_pose(self, pose)         # (K, 3) or grid-shaped, without the C1 check
        if not self._constraints.size:
            return 0.0
        pose = self._to_bezier(pose)
        a, g, b, da, db = self._constraints.T
        mismatch = da[:, None] * (pose[g] - pose[a]) - db[:, None] * (pose[b] - pose[g])
        return float(np.linalg.norm(mismatch, axis=1).max())

    def _constraint_matrix(self):
        a, g, b, da, db = self._constraints.T
        rows = np.repeat(np.arange(len(a)), 3)
        cols = np.stack([g, a, b], axis=1).ravel()
        vals = np.stack([da + db, -da, -db], axis=1).ravel().astype(np.float64)
        if self._extraction is None:
            return sp.csr_matrix((vals, (rows, cols)), shape=(len(a), self.n_controls))
        matrix = sp.csr_matrix((vals, (rows, cols)), shape=(len(a), self._extraction.shape[0])) @ self._extraction
        # Conditions the extraction already satisfies leave only round-off behind.
        matrix.data[np.abs(matrix.data) <= C1_TOLERANCE * (1.0 + np.abs(matrix.data).max(initial=0.0))] = 0.0
        matrix.eliminate_zeros()
        return matrix

    def constrain(self, pose) -> np.ndarray:
        """The pose nearest to ``pose`` (least squares) that satisfies the C1 conditions.

        Parameters
        ----------
        pose : (K, 3) float
            Never modified.

        Returns
        -------
        (K, 3) float
            A new array; equal to ``pose`` when there are no C1 conditions.
        """
        pose = LinearDeformer.check_pose(self, pose)         # (K, 3) or grid-shaped, without the C1 check
        if not self._constraints.size:
            return pose
        matrix = self._constraint_matrix()
        if matrix.nnz == 0:
            return pose
        out = pose.copy()
        for d in range(3):
            y = lsqr(matrix.T, pose[:, d], atol=1e-15, btol=1e-15, iter_lim=10 * self.n_controls)[0]
            out[:, d] -= matrix.T @ y
        return out

    def check_pose(self, pose):
        pose = super().check_pose(pose)
        if self.continuity == "C1":
            defect = self.continuity_defect(pose)
            if defect > C1_TOLERANCE * self.size:
                raise InputError(f"`pose` violates the C1 conditions across shared faces by {defect:.3g}; "
                                 "pass Extended.constrain(pose) or use continuity='C0'")
        return pose

    def bind(self, points, method: str = "newton") -> LinearBinding:
        """Bind points: invert each through the cells whose control-net box holds it.

        Parameters
        ----------
        points : (n, 3) float, Mesh or pyvista dataset
            Never modified.
        method : {"newton", "projection", "subdivision"}
            Inversion strategy (see `lattices.invert`).

        Returns
        -------
        LinearBinding
            With arrays ``cell`` (n,) int (-1 outside every cell), ``params``
            (n, 3), ``converged`` (n,), ``residual`` (n,) and ``iterations``
            (n,; Newton iterations spent over all candidate cells): the
            per-point inversion report.  With ``method="newton"``, points that
            no cell took are tried again by subdivision in their candidate cells.  For points outside, these
            describe the best attempt (smallest residual); a point no cell's box
            holds has ``converged`` False and ``residual`` its distance to the
            nearest box.
        """
        method = check_choice(method, "method", METHODS)
        return super().bind(points, method=method)

    def _bind(self, points, method: str = "newton"):
        n = points.shape[0]
        cell = np.full(n, -1, dtype=np.int64)
        params = np.zeros((n, 3))
        converged = np.zeros(n, dtype=bool)
        residual = np.full(n, np.inf)
        iterations = np.zeros(n, dtype=np.int64)
        inside = np.zeros(n, dtype=bool)
        attempted = np.zeros(n, dtype=bool)
        margin = MERGE * self.size
        passes = [(method, False)]
        if method == "newton":
            # Newton in every candidate cell, one compiled pass; only the points no
            # cell took get the subdivision fallback (a point outside a cell but
            # inside its box would otherwise be subdivided in every such cell).
            self._newton_pass(points, margin, cell, params, converged, residual, iterations, inside, attempted)
            passes = [("subdivision", True)]
        for pass_method, retry in passes:
            pending = np.flatnonzero(attempted & ~inside) if retry else np.arange(n)
            for c, volume in enumerate(self._volumes):
                if pending.size == 0:
                    break
                low, high = self._boxes[c]
                held = np.all((points[pending] >= low - margin) & (points[pending] <= high + margin), axis=1)
                rows = pending[held]
                rows = rows[~inside[rows]]
                if rows.size == 0:
                    continue
                result = invert(volume, points[rows], pass_method, self.tol, self.max_iter, fallback=False)
                better = result.inside | ((not retry) & (result.residual < residual[rows]))
                take = rows[better]
                cell[take] = np.where(result.inside[better], c, -1)
                params[take] = result.params[better]
                converged[take] = result.converged[better]
                residual[take] = result.residual[better]
                iterations[rows] += result.iterations
                inside[take] = result.inside[better]
                attempted[rows] = True
        lone = np.flatnonzero(~attempted)
        if lone.size:       # no cell's box holds these: the distance to the nearest box
            gap = np.full(lone.size, np.inf)
            for low, high in self._boxes:
                gap = np.minimum(gap, np.linalg.norm(np.maximum(np.maximum(low - points[lone], points[lone] - high), 0),
                                                     axis=1))
            residual[lone] = gap
        weights = self._weights(cell, params, inside)
        arrays = {"cell": cell, "params": params, "converged": converged, "residual": residual,
                  "iterations": iterations}
        return self._linear_binding(points, inside, weights=weights, arrays=arrays,
                                    meta={"method": method, "continuity": self.continuity})

    def _newton_pass(self, points, margin, cell, params, converged, residual, iterations, inside, attempted):
        """Newton in every candidate cell (from a voxel index of the cells' boxes), compiled; fills the outputs.

        `lattices._kernels.extended.candidate_cells` lists each point's cells,
        the likeliest first, and `lattices._kernels.newton.invert_candidates`
        inverts the point in them until one takes it (the damped rules of
        `lattices.invert`), in chunks of `BIND_CHUNK` points that bound the
        candidate table.
        """
        data = self._cache.get("newton_data")
        if data is None:
            frames = [v._frame for v in self._volumes]
            per_axis = max(5, 2 * max(self.degree) + 1)
            unit = np.linspace(0.0, 1.0, per_axis)
            sample_params = np.stack(np.meshgrid(unit, unit, unit, indexing="ij"), axis=-1).reshape(-1, 3)
            samples = np.stack([v.evaluate(sample_params) for v in self._volumes])
            voxels = max(1, min(64, int(round(2 * len(self._volumes) ** (1 / 3)))))
            index = _voxel_index(self._boxes, margin, voxels)
            table = self._cells.reshape(self._cells.shape[0], -1)
            data = dict(bezier=np.ascontiguousarray(self.bezier_points()), table=np.ascontiguousarray(table),
                        taps=np.arange(table.shape[1], dtype=np.int64),
                        shape=np.array(self._cells.shape[1:], dtype=np.int64),
                        forms=np.full(3, FORMS.index("bernstein"), dtype=np.int64), basis=np.zeros((3, 1, 1)),
                        boxes=np.ascontiguousarray(self._boxes, dtype=np.float64),
                        origins=np.stack([f[0] for f in frames]), inverses=np.stack([f[1] for f in frames]),
                        samples=samples, sample_params=sample_params,
                        tol=np.array([self.tol * v.size for v in self._volumes]),
                        index=index, voxels=voxels, longest=max(1, int(np.diff(index[2]).max(initial=0))))
            for value in data.values():
                if isinstance(value, np.ndarray):
                    value.flags.writeable = False
            self._cache["newton_data"] = data
        low, size, first, cells = data["index"]
        for begin in range(0, points.shape[0], BIND_CHUNK):
            sl = slice(begin, min(points.shape[0], begin + BIND_CHUNK))
            chunk = points[sl]
            count = np.empty(chunk.shape[0], dtype=np.int64)
            order = np.empty((chunk.shape[0], data["longest"]), dtype=np.int64)
            run_chunks(candidate_cells, chunk.shape[0], chunk, data["boxes"], margin, data["origins"],
                       data["inverses"], low, size, data["voxels"], first, cells, count, order)
            offsets = np.zeros(chunk.shape[0] + 1, dtype=np.int64)
            np.cumsum(count, out=offsets[1:])
            listed = order[np.arange(data["longest"])[None, :] < count[:, None]]
            attempted[sl] = count > 0
            run_chunks(invert_candidates, chunk.shape[0], data["bezier"], data["table"], data["taps"], data["shape"],
                       data["forms"], data["basis"], chunk, offsets, listed, data["origins"], data["inverses"],
                       data["samples"], data["sample_params"], data["tol"], BOUNDARY, self.max_iter, -4.0, 5.0,
                       SINGULAR, MAX_STEP, HALVINGS, cell[sl], params[sl], converged[sl], residual[sl],
                       iterations[sl], inside[sl])

    def _weights(self, cell, params, inside):
        """Sparse ``(n, K)`` Bernstein products at the bound coordinates (mapped through the extraction), compiled."""
        maps = self._cell_maps()
        columns, widths = maps["columns"], maps["widths"]
        cell = np.where(inside, cell, -1)
        counts = np.where(cell >= 0, widths[np.maximum(cell, 0)], 0)
        indptr = np.zeros(cell.size + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        # scipy keeps int32 indices while they fit (and would otherwise copy ours down to them).
        if max(indptr[-1], self.n_controls) >= 2**31:
            raise InputError(f"binding {cell.size:,} points gives {int(indptr[-1]):,} weights, more than a sparse "
                             "matrix with 32-bit indices holds; bind fewer points at a time")
        indptr = indptr.astype(np.int32)
        indices = np.empty(indptr[-1], dtype=np.int32)
        data = np.empty(indptr[-1])
        run_chunks(weight_rows, cell.size, np.ascontiguousarray(cell), np.ascontiguousarray(params),
                   np.array(self.degree, dtype=np.int64), WEIGHT_KINDS.index(maps["kind"]), maps["maps"],
                   maps["slots"], *maps["axes"], maps["sizes"], maps["position"], columns, widths, indptr, indices,
                   data)
        return sp.csr_matrix((data, indices, indptr), shape=(cell.size, self.n_controls))

    def _cell_maps(self):
        """Per cell, how its Bernstein products reach the controls it touches (sorted columns), cached.

        ``kind`` says how: ``"slots"`` without an extraction (tap ``t`` adds to
        column ``slots[c, t]``; collapsed faces send several taps to one
        column); ``"tensor"`` when every cell's block of the extraction is a
        Kronecker product of per-axis maps over the control grid (B-spline
        lattices: ``E_s (x) E_t (x) E_u``); ``"dense"`` otherwise (a dense
        ``(taps, k)`` map per cell).
        """
        cached = self._cache.get("cell_maps")
        if cached is not None:
            return cached
        width = int(np.prod(self._cells.shape[1:]))
        flat = self._cells.reshape(self._cells.shape[0], width)
        if self._extraction is None:
            blocks = [np.unique(taps, return_inverse=True) for taps in flat]
            cached = dict(kind="slots", slots=_padded([inverse.ravel() for _, inverse in blocks]))
        else:
            blocks = []
            for taps in flat:
                rows = sp.csr_matrix(self._extraction[taps])
                cols = np.unique(rows.indices)
                blocks.append((cols, rows[:, cols].toarray()))
            cached = self._tensor_maps(blocks)
            if cached is None:
                maps = np.zeros((len(blocks), width, max(cols.size for cols, _ in blocks)))
                for c, (cols, block) in enumerate(blocks):
                    maps[c, :, :cols.size] = block
                cached = dict(kind="dense", maps=maps)
        cached["columns"] = _padded([cols for cols, _ in blocks])
        cached["widths"] = np.array([cols.size for cols, _ in blocks], dtype=np.int64)
        # The arrays of the other kinds, empty (the kernel reads only its kind's).
        empty = dict(maps=np.zeros((0, 0, 0)), slots=np.zeros((0, 0), dtype=np.int64),
                     axes=(np.zeros((0, 0, 0)),) * 3, sizes=np.zeros((0, 3), dtype=np.int64),
                     position=np.zeros((0, 0), dtype=np.int64))
        cached = {**empty, **cached}
        self._cache["cell_maps"] = cached
        return cached

    def _tensor_maps(self, blocks):
        """Per-axis factors of every cell's extraction block ``(cols, block)``, or None if one does not factor.

        The columns must form a box ``A x B x C`` of the control grid
        (``grid_index``, one position per control) and the block, as a tensor
        ``(i, j, k, a, b, c)``, the product ``S[i, a] T[j, b] U[k, c]`` to
        round-off; the factors are read off the slices through its largest entry.
        """
        grid = self._grid
        if grid is None or grid.ndim != 3 or grid.size != self.n_controls:
            return None
        where = np.empty((self.n_controls, 3), dtype=np.int64)
        where[grid.ravel()] = np.indices(grid.shape).reshape(3, -1).T
        shape = tuple(d + 1 for d in self.degree)
        factors, positions, sizes = [], [], []
        for cols, block in blocks:
            axes = [np.unique(where[cols, a]) for a in range(3)]
            box = tuple(v.size for v in axes)
            if int(np.prod(box)) != cols.size:
                return None
            spots = tuple(np.searchsorted(axes[a], where[cols, a]) for a in range(3))
            full = np.zeros(shape + box)
            full[(slice(None),) * 3 + spots] = block.reshape(shape + (cols.size,))
            i, j, k, a, b, c = np.unravel_index(int(np.argmax(np.abs(full))), full.shape)
            pivot = full[i, j, k, a, b, c]
            s, t, u = full[:, j, k, :, b, c] / pivot, full[i, :, k, a, :, c] / pivot, full[i, j, :, a, b, :]
            if np.abs(np.einsum("ia,jb,kc->ijkabc", s, t, u) - full).max() > FACTOR_TOLERANCE * abs(pivot):
                return None
            # Entry (a, b, c) of the Kronecker product is control grid[A[a], B[b], C[c]].
            kron = grid[np.ix_(*axes)].ravel()
            positions.append(np.searchsorted(cols, kron))
            factors.append((s, t, u))
            sizes.append(box)
        axes = tuple(np.stack([np.pad(f[a], ((0, 0), (0, max(z[a] for z in sizes) - f[a].shape[1])))
                               for f in factors]) for a in range(3))
        return dict(kind="tensor", axes=axes, sizes=np.array(sizes, dtype=np.int64), position=_padded(positions))
