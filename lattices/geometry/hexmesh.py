"""Hexahedral control meshes and Catmull-Clark volume subdivision.

A `HexMesh` is a set of vertices and hexahedra ``(m, 8)`` in VTK's hexahedron
order (corners 0-3 the bottom quad counter-clockwise seen from above, 4-7 the
top quad above them), so pyvista reads and writes it unchanged.  Corner ``j``
sits at the local parameters ``CORNER_PARAMS[j]`` of the cell's trilinear map

    X(s, t, u) = sum_j w_j(s, t, u) x_j,   w_j = prod_a (q_ja p_a + (1 - q_ja)(1 - p_a))

with ``q_j = CORNER_PARAMS[j]`` and ``p = (s, t, u)``.  The mesh carries the
adjacency subdivision needs: unique faces with the cells on either side,
unique edges with their valences (cells around them), the boundary quad mesh
and the cells around each vertex.

`subdivision_step` builds one step of Catmull-Clark volume subdivision as a
sparse matrix ``S`` (``V_next = S @ V``) and the child hexahedra;
`catmull_clark_subdivide` applies several.  The rules are those of MacCracken
and Joy (1996) in the interior and Catmull and Clark's surface rules on the
boundary quad mesh (Bajaj, Schaefer, Warren and Xu 2002 use the same boundary
treatment), so the boundary of a subdivided lattice is the Catmull-Clark
subdivision surface of its boundary.

Only numpy, scipy and compiled (numba) kernels are used here: no deformer state.

References
----------
.. [1] R. MacCracken, K. I. Joy, "Free-form deformations with lattices of
   arbitrary topology", SIGGRAPH '96, 181-188, 1996.
.. [2] C. Bajaj, S. Schaefer, J. Warren, G. Xu, "A subdivision scheme for
   hexahedral meshes", The Visual Computer 18(5-6):343-356, 2002.
.. [3] E. Catmull, J. Clark, "Recursively generated B-spline surfaces on
   arbitrary topological meshes", Computer-Aided Design 10(6):350-355, 1978.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .._kernels import hexmesh as _hex_kernels
from .._kernels import newton as _newton
from ..errors import MAX_ELEMENTS, DegenerateError, InputError, as_array, as_count, as_positive, as_shape

__all__ = ["HexMesh", "subdivision_step", "catmull_clark_subdivide", "subdivision_counts", "trilinear_weights",
           "invert_trilinear", "regular_blocks", "invert_blocks", "finest_cells", "invert_blended", "BSPLINE_TO_BEZIER",
           "CORNER_PARAMS", "HEX_FACES", "HEX_EDGES", "VTK_HEXAHEDRON", "MAX_LEVELS", "check_levels"]

#: Largest subdivision ``levels``: one cell subdivided 8 times is 8^8 cells, whose
#: corner table alone exceeds `lattices.errors.MAX_ELEMENTS`.
MAX_LEVELS = 7
#: VTK's cell type id of a hexahedron.
VTK_HEXAHEDRON = 12
#: Local parameters (s, t, u) of the eight corners, in VTK order.
CORNER_PARAMS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                          [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int64)
#: The six faces as corner indices, ordered counter-clockwise seen from outside.
HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4],
                      [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]], dtype=np.int64)
#: The twelve edges as corner pairs.
HEX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                      [0, 4], [1, 5], [2, 6], [3, 7]], dtype=np.int64)

#: A cell is inverted or degenerate when det J at a corner is at most this
#: fraction of the cube of the cell's longest edge.
INVERSION = 1e-12

# Corner index from local parameters (s, t, u) in {0, 1}^3.
_CORNER_OF = {tuple(q): j for j, q in enumerate(CORNER_PARAMS.tolist())}
# Local edge index from an unordered corner pair.
_EDGE_OF = {frozenset(e): i for i, e in enumerate(HEX_EDGES.tolist())}
# Local face index from the set of its corners.
_FACE_OF = {frozenset(f): i for i, f in enumerate(HEX_FACES.tolist())}


def _half_grid_table():
    """For each point of {0, 1/2, 1}^3 of a cell: which element's new point it is.

    Returns (kind, local) arrays of shape (3, 3, 3): kind 0 vertex, 1 edge,
    2 face, 3 cell; local is the corner, edge or face index in the cell.
    """
    kind = np.zeros((3, 3, 3), dtype=np.int64)
    local = np.zeros((3, 3, 3), dtype=np.int64)
    for a in range(3):
        for b in range(3):
            for c in range(3):
                half = [x == 1 for x in (a, b, c)]
                # The corners of the cell element that holds this point.
                options = [[0, 1] if h else [x // 2] for h, x in zip(half, (a, b, c))]
                corners = frozenset(_CORNER_OF[(i, j, k)] for i in options[0] for j in options[1] for k in options[2])
                kind[a, b, c] = sum(half)
                local[a, b, c] = {0: lambda: next(iter(corners)), 1: lambda: _EDGE_OF[corners],
                                  2: lambda: _FACE_OF[corners], 3: lambda: 0}[sum(half)]()
    return kind, local


_HALF_KIND, _HALF_LOCAL = _half_grid_table()


def trilinear_weights(params) -> np.ndarray:
    """Trilinear weights of the eight corners (VTK order) at ``params``.

    Parameters
    ----------
    params : (n, 3) float

    Returns
    -------
    (n, 8) float
        ``w[p, j] = prod_a (q_ja s_a + (1 - q_ja)(1 - s_a))``; rows sum to 1.
    """
    params = np.asarray(params, dtype=np.float64)
    factors = np.stack([1.0 - params, params], axis=-1)  # (n, 3, 2)
    return (factors[:, 0, CORNER_PARAMS[:, 0]] * factors[:, 1, CORNER_PARAMS[:, 1]]
            * factors[:, 2, CORNER_PARAMS[:, 2]])


def _trilinear_jacobian(corners, params):
    """Points X and Jacobians dX/d(s,t,u) ``(n, 3, 3)`` of trilinear cells ``(n, 8, 3)``."""
    factors = np.stack([1.0 - params, params], axis=-1)
    sign = np.where(CORNER_PARAMS == 1, 1.0, -1.0)  # d factor / d param
    f = [factors[:, a, CORNER_PARAMS[:, a]] for a in range(3)]  # each (n, 8)
    weights = f[0] * f[1] * f[2]
    derivative = np.stack([sign[:, 0] * f[1] * f[2], f[0] * sign[:, 1] * f[2], f[0] * f[1] * sign[:, 2]], axis=2)
    return np.einsum("nj,njk->nk", weights, corners), np.einsum("nja,njk->nka", derivative, corners)


def invert_trilinear(vertices, hexes, cells, points, start=None, iterations: int = 12, tol: float = 1e-12):
    """Local parameters of ``points`` in trilinear cells, one cell per point (Newton, compiled).

    Newton on ``X(s) - x = 0`` from ``start`` (default the cell centre) with
    the step length limited to one cell and the parameters clamped to
    [-2, 3], stopping at the tolerance, after ``iterations`` steps or at a
    singular Jacobian; the parameters may leave the unit box (the map
    extrapolates), so the caller decides inside or outside.  The cell is a
    degree-1 Bernstein net of the shared Newton iteration
    (`lattices._kernels.newton.invert_plain`, its plain rules), evaluated
    corner by corner in VTK order.

    Parameters
    ----------
    vertices : (n_v, 3) float
    hexes : (m, 8) int
        Cells, VTK order.
    cells : (n,) int
        Each point's cell.
    points : (n, 3) float
    start : (n, 3) float, optional
        Starting parameters.
    iterations : int
        Newton steps at most.
    tol : float
        Convergence tolerance on ``|X(s) - x|`` relative to the cell's size
        (its longer main diagonal).

    Returns
    -------
    params : (n, 3) float
    residual : (n,) float
        ``|X(params) - x|`` relative to the cell's size.

    Examples
    --------
    >>> mesh = HexMesh.grid((2, 2, 2), size=2.0)
    >>> params, residual = invert_trilinear(mesh.vertices, mesh.hexes, [0], [[0.5, 1.0, 1.5]])
    >>> params.round(12).tolist(), bool(residual[0] < 1e-12)
    ([[0.25, 0.5, 0.75]], True)
    """
    return _plain_newton(vertices, hexes, _TRILINEAR, cells, points, start, iterations, tol)


class _Cells:
    """How `lattices._kernels.newton.invert_plain` reads one kind of cell: taps, shape, bases, length."""

    def __init__(self, taps, shape, forms, basis, diagonals, direct):
        self.direct = direct
        self.taps = np.asarray(taps, dtype=np.int64)
        self.shape = np.asarray(shape, dtype=np.int64)
        self.forms = np.array([_newton.FORMS.index(f) for f in forms], dtype=np.int64)
        self.basis = np.asarray(basis, dtype=np.float64)
        self.diagonals = np.asarray(diagonals, dtype=np.int64).reshape(-1, 2)
        for array in (self.taps, self.shape, self.forms, self.basis, self.diagonals):
            array.flags.writeable = False


#: Trilinear cells: degree-1 Bernstein nets whose tap (s, t, u) (C order) is the VTK corner there;
#: the length is the longer of the main diagonals 0-6 and 1-7 (taps 0-7 and 4-3).
_TRILINEAR = _Cells([int(np.flatnonzero(np.all(CORNER_PARAMS == ((t >> 2) & 1, (t >> 1) & 1, t & 1), axis=1))[0])
                     for t in range(8)], (2, 2, 2), ("bernstein",) * 3, np.zeros((3, 2, 2)), [[0, 7], [4, 3]],
                    direct=True)
#: The uniform cubic B-spline on its middle span in power form: ``b_i(x) = sum_k M[i, k] x^k``.
CUBIC_BSPLINE_POWER = np.array([[1, -3, 3, -1], [4, 0, -6, 3], [1, 3, 3, -3], [0, 0, 0, 1]], dtype=np.float64) / 6.0
#: Tricubic B-spline blocks: 64 taps in C order, the length that of the middle cell (taps 21 and 42).
_TRICUBIC = _Cells(np.arange(64), (4, 4, 4), ("power",) * 3, np.stack([CUBIC_BSPLINE_POWER] * 3), [[21, 42]],
                   direct=False)


def _plain_newton(vertices, table, cells, rows, points, start, iterations, tol):
    """`lattices._kernels.newton.invert_plain` with the plain rules on cells ``table[rows]`` of kind ``cells``."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    n = points.shape[0]
    params = np.full((n, 3), 0.5) if start is None else np.array(start, dtype=np.float64, order="C", copy=True)
    residual = np.empty(n)
    if n:
        _newton.run_chunks(_newton.invert_plain, n, np.ascontiguousarray(vertices, dtype=np.float64),
                           np.ascontiguousarray(table, dtype=np.int64), cells.taps, cells.shape, cells.forms,
                           cells.basis, cells.diagonals, np.ascontiguousarray(rows, dtype=np.int64).reshape(-1),
                           points, float(tol), int(iterations), cells.direct, -2.0, 3.0, 1.0, params, residual,
                           np.empty(n, dtype=bool), np.empty(n, dtype=np.int64))
    return params, residual


def invert_blocks(vertices, blocks, rows, points, start=None, iterations: int = 20, tol: float = 1e-12):
    """Parameters of ``points`` in uniform tricubic B-spline blocks, one block per point (Newton, compiled).

    The block's map is ``X(s) = sum_ijk b_i(s) b_j(t) b_k(u) P_ijk`` over its
    4 x 4 x 4 control points (the limit of Catmull-Clark subdivision on a
    regular cell, `regular_blocks`), with the uniform cubic B-spline weights
    ``b`` on the middle span, a cubic polynomial per axis: the block is
    inverted by the shared Newton iteration (`lattices._kernels.newton`)
    with the basis in power form, under the rules of `invert_trilinear`.

    Parameters
    ----------
    vertices : (n_v, 3) float
    blocks : (r, 64) int
        Control points of each block, C order over ``(i, j, k)``.
    rows : (n,) int
        Each point's block.
    points : (n, 3) float
    start : (n, 3) float, optional
        Starting parameters (default the centre).

    Returns
    -------
    params : (n, 3) float
    residual : (n,) float
        ``|X(params) - x|`` relative to the size of the block's middle cell.
    """
    return _plain_newton(vertices, blocks, _TRICUBIC, rows, points, start, iterations, tol)


#: Child (VTK corner) of a cell that holds parameters whose halves are the bits
#: ``(s, t, u)`` (index ``s + 2 t + 4 u``): child ``8 c + j`` holds corner ``j``.
CHILD_OF_BITS = np.array([_CORNER_OF[(code & 1, (code >> 1) & 1, (code >> 2) & 1)] for code in range(8)],
                         dtype=np.int64)


def finest_cells(cells, params, levels: int):
    """The level-``levels`` descendant of each cell holding level-0 ``params``, and the parameters in it.

    Children keep their parent's orientation with the parameters halved
    (`subdivision_step`), so a cell's descendants at level ``L`` tile its
    parameter box as a ``2^L`` grid: the descendant of ``params`` is the grid
    box holding them (the last box for parameters equal to 1, the nearest
    box for parameters outside [0, 1]), and its parameters are
    ``2^L params - box``.

    Parameters
    ----------
    cells : (n,) int
        Level-0 cells.
    params : (n, 3) float
        Parameters in them.
    levels : int

    Returns
    -------
    fine : (n,) int64
        Cells of level ``levels`` (numbered as `subdivision_step` numbers children).
    fine_params : (n, 3) float
        Parameters in them (outside [0, 1] where ``params`` are).

    Examples
    --------
    >>> fine, q = finest_cells([0], [[0.3, 0.8, 1.0]], 1)
    >>> int(fine[0]), q.round(12).tolist()
    (7, [[0.6, 0.6, 1.0]])
    """
    cells = np.asarray(cells, dtype=np.int64).ravel()
    params = np.asarray(params, dtype=np.float64).reshape(-1, 3)
    side = 1 << int(levels)
    box = np.clip(np.floor(params * side), 0, side - 1).astype(np.int64)
    fine = cells.copy()
    for level in range(int(levels)):
        bits = (box >> (int(levels) - 1 - level)) & 1
        fine = 8 * fine + CHILD_OF_BITS[bits[:, 0] + 2 * bits[:, 1] + 4 * bits[:, 2]]
    return fine, params * side - box


def invert_blended(vertices, blocks, rows, cells, weights, fine_vertices, fine_hexes, levels: int, points,
                   start=None, iterations: int = 30, tol: float = 1e-12):
    """Parameters of ``points`` in regular cells evaluated as a blend of their limit and their finest cells.

    A regular cell (`regular_blocks`) is mapped by ::

        X(p) = phi(p) L(p) + (1 - phi(p)) T(p)

    with ``L`` the uniform tricubic B-spline of its 4 x 4 x 4 block (the limit
    of subdivision there), ``T`` the trilinear maps of its level-``levels``
    descendants (`finest_cells`: the piecewise-trilinear map uniform
    subdivision evaluates) and ``phi`` the trilinear interpolation of the
    eight corner ``weights``.  Weights all 1 give the limit, all 0 the
    finest cells.  Newton as in `invert_blocks` on the blended map and its
    Jacobian ``phi J_L + (1 - phi) J_T + (L - T) grad(phi)^T``.

    Parameters
    ----------
    vertices : (n_v, 3) float
        Level-0 vertices.
    blocks : (r, 64) int
        Control points of each regular cell's block, C order over ``(i, j, k)``.
    rows : (n,) int
        Each point's row of ``blocks``.
    cells : (r,) int
        The level-0 cell of each row.
    weights : (r, 8) float
        Corner weights of ``phi`` (VTK corner order).
    fine_vertices : (n_L, 3) float
    fine_hexes : (m_L, 8) int
        The finest level's vertices and cells.
    levels : int
    points : (n, 3) float
    start : (n, 3) float, optional
        Starting parameters (default the centre).

    Returns
    -------
    params : (n, 3) float
    residual : (n,) float
        ``|X(params) - x|`` relative to the size of the block's middle cell.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    n = points.shape[0]
    params = np.full((n, 3), 0.5) if start is None else np.array(start, dtype=np.float64, order="C", copy=True)
    residual = np.empty(n)
    if n:
        _newton.run_chunks(_hex_kernels.invert_blended, n, np.ascontiguousarray(vertices, dtype=np.float64),
                           np.ascontiguousarray(blocks, dtype=np.int64), np.ascontiguousarray(rows, dtype=np.int64),
                           np.ascontiguousarray(cells, dtype=np.int64), np.ascontiguousarray(weights, dtype=np.float64),
                           np.ascontiguousarray(fine_vertices, dtype=np.float64),
                           np.ascontiguousarray(fine_hexes, dtype=np.int64), int(levels), points, params,
                           int(iterations), float(tol), residual)
    return params, residual


def subdivision_counts(mesh: "HexMesh", levels: int) -> list:
    """Vertices and cells of ``mesh`` after each of ``levels`` subdivision steps, counted without subdividing.

    Each step makes a new vertex of every vertex, edge, face and cell; an
    edge becomes two, a face four faces and the four edges inside it, a
    cell eight cells with the twelve faces and six edges inside it ::

        V' = V + E + F + C,  E' = 2 E + 4 F + 6 C,  F' = 4 F + 12 C,  C' = 8 C

    (exact for every hexahedral mesh; Python integers, so no overflow).

    Returns
    -------
    list of (int, int)
        ``(n_vertices, n_cells)`` at levels ``0 .. levels``.

    Examples
    --------
    >>> subdivision_counts(HexMesh.grid((2, 2, 2)), 2)
    [(8, 1), (27, 8), (125, 64)]
    """
    counts = [len(mesh.vertices), len(mesh.edges), len(mesh.faces), len(mesh.hexes)]
    out = [(counts[0], counts[3])]
    for _ in range(int(levels)):
        v, e, f, c = counts
        counts = [v + e + f + c, 2 * e + 4 * f + 6 * c, 4 * f + 12 * c, 8 * c]
        out.append((counts[0], counts[3]))
    return out


class HexMesh:
    """A hexahedral mesh of any topology, with the adjacency subdivision needs.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions; copied.
    hexes : (m, 8) int
        Cells in VTK hexahedron order; copied.
    check : bool
        Refuse inverted cells (``det J <= 0`` at a corner).  Subdivided meshes
        skip the geometric check: their cells are checked at level 0.

    Raises
    ------
    InputError
        If ``hexes`` is not ``(m, 8)`` integers indexing ``vertices``, a cell
        repeats a vertex, a face is shared by more than two cells, two cells
        are inconsistently oriented across their shared face, or the boundary
        is not a closed 2-manifold (an edge in other than two boundary faces).
        The message names the cell.
    DegenerateError
        If a cell is inverted or flat (named in the message).

    Attributes
    ----------
    faces : (f, 4) int
        Unique faces, oriented as seen from their first cell (outward).
    face_cells : (f, 2) int
        The cells on either side of each face; -1 on the boundary.
    cell_faces : (m, 6) int
        Face ids of each cell, in the order of `HEX_FACES`.
    edges : (e, 2) int
        Unique edges (lower vertex first).
    cell_edges : (m, 12) int
        Edge ids of each cell, in the order of `HEX_EDGES`.
    edge_valence : (e,) int
        Cells around each edge (4 for a regular interior edge).
    vertex_valence : (n,) int
        Cells around each vertex (8 for a regular interior vertex).
    boundary_face : (f,) bool
    boundary_edge : (e,) bool
        Edges of boundary faces.
    boundary_vertex : (n,) bool
        Vertices of boundary faces.

    Examples
    --------
    >>> mesh = HexMesh.grid((3, 3, 3))
    >>> mesh.n_vertices, mesh.n_cells, len(mesh.faces), len(mesh.edges)
    (27, 8, 36, 54)
    >>> int(mesh.boundary_face.sum()), int(mesh.regular_vertex.sum())
    (24, 1)
    """

    def __init__(self, vertices, hexes, check: bool = True):
        vertices = as_array(vertices, "vertices")
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise InputError(f"`vertices` must have shape (n, 3), got shape {vertices.shape}")
        raw = np.asarray(hexes)
        if raw.ndim != 2 or raw.shape[1] != 8:
            raise InputError(f"`hexes` must have shape (m, 8) (hexahedra in VTK order), got shape {raw.shape}; "
                             "only hexahedral cells are supported")
        if raw.shape[0] == 0:
            raise InputError("`hexes` must hold at least one cell, got shape (0, 8)")
        if not np.issubdtype(raw.dtype, np.integer):
            if not np.issubdtype(raw.dtype, np.floating) or not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)):
                raise InputError(f"`hexes` must hold integer vertex indices, got dtype {raw.dtype}")
        hexes = np.array(raw, dtype=np.int64, order="C", copy=True)
        bad = np.flatnonzero(np.any((hexes < 0) | (hexes >= len(vertices)), axis=1))
        if bad.size:
            raise InputError(f"`hexes` cell {bad[0]} indexes a vertex outside 0..{len(vertices) - 1}: "
                             f"{hexes[bad[0]].tolist()}")
        ordered = np.sort(hexes, axis=1)
        repeated = np.flatnonzero(np.any(ordered[:, 1:] == ordered[:, :-1], axis=1))
        if repeated.size:
            raise InputError(f"`hexes` cell {repeated[0]} repeats a vertex ({hexes[repeated[0]].tolist()}); "
                             "collapsed (non-hexahedral) cells are not supported")
        vertices.flags.writeable = False
        hexes.flags.writeable = False
        self.vertices = vertices
        self.hexes = hexes
        if check:
            self._check_orientation()
        self._build_faces()
        self._build_edges()
        self._seal()

    def _seal(self):
        for value in self.__dict__.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    # -- validation and adjacency ---------------------------------------------
    def _check_orientation(self):
        corners = self.vertices[self.hexes]  # (m, 8, 3)
        _, jac = _trilinear_jacobian(np.repeat(corners, 8, axis=0),
                                     np.tile(CORNER_PARAMS.astype(np.float64), (len(corners), 1)))
        det = np.linalg.det(jac).reshape(-1, 8)
        edges = corners[:, HEX_EDGES[:, 1]] - corners[:, HEX_EDGES[:, 0]]
        scale = np.linalg.norm(edges, axis=2).max(axis=1) ** 3
        bad = np.flatnonzero(np.any(det <= INVERSION * scale[:, None], axis=1))
        if bad.size:
            cell = int(bad[0])
            corner = int(np.argmin(det[cell]))
            kind = "inverted (mirrored vertex order)" if np.all(det[cell] < 0) else "inverted or degenerate"
            raise DegenerateError(f"`hexes` cell {cell} is {kind}: det J at corner {corner} is "
                                  f"{det[cell, corner]:.3g} (vertices {self.hexes[cell].tolist()}); "
                                  "cells must be in VTK hexahedron order with positive volume")

    def _build_faces(self):
        m = len(self.hexes)
        quads = self.hexes[:, HEX_FACES].reshape(-1, 4)  # (6m, 4), outward
        unique, first, inverse, counts = _unique_rows(np.sort(quads, axis=1))
        if np.any(counts > 2):
            face = int(np.flatnonzero(counts > 2)[0])
            cells = np.flatnonzero(inverse == face) // 6
            raise InputError(f"`hexes` face {unique[face].tolist()} is shared by cells {cells.tolist()}; "
                             "a face may bound at most two cells")
        order = np.argsort(inverse, kind="stable")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        face_cells = np.full((len(unique), 2), -1, dtype=np.int64)
        face_cells[:, 0] = order[starts] // 6
        inner = np.flatnonzero(counts == 2)
        second_row = order[starts[inner] + 1]
        face_cells[inner, 1] = second_row // 6
        # Opposite orientation across every interior face: the second cell sees
        # the face's cycle reversed.
        if inner.size:
            a = quads[first[inner]]
            b = quads[second_row]
            # b reversed must be a cyclic rotation of a.
            reversed_b = b[:, ::-1]
            same = np.zeros(len(inner), dtype=bool)
            for shift in range(4):
                same |= np.all(np.roll(reversed_b, shift, axis=1) == a, axis=1)
            if not same.all():
                f = int(inner[np.flatnonzero(~same)[0]])
                raise InputError(f"`hexes` cells {int(face_cells[f, 0])} and {int(face_cells[f, 1])} are "
                                 f"inconsistently oriented across their shared face {unique[f].tolist()}")
        self.faces = quads[first]
        self.face_cells = face_cells
        self.cell_faces = inverse.reshape(m, 6)
        self.boundary_face = face_cells[:, 1] < 0

    def _build_edges(self):
        m = len(self.hexes)
        pairs = np.sort(self.hexes[:, HEX_EDGES].reshape(-1, 2), axis=1)
        unique, _, inverse, _ = _unique_rows(pairs)
        self.edges = unique
        self.cell_edges = inverse.reshape(m, 12)
        self.edge_valence = np.bincount(inverse, minlength=len(unique))
        n = len(self.vertices)
        self.vertex_valence = np.bincount(self.hexes.ravel(), minlength=n)
        # Edges of each face, from the face's vertex cycle.
        face_pairs = np.sort(np.stack([self.faces, np.roll(self.faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
        code = unique[:, 0] * n + unique[:, 1]
        self.face_edges = np.searchsorted(code, face_pairs[:, 0] * n + face_pairs[:, 1]).reshape(-1, 4)
        boundary_faces = np.flatnonzero(self.boundary_face)
        per_edge = np.bincount(self.face_edges[boundary_faces].ravel(), minlength=len(unique))
        if np.any((per_edge != 0) & (per_edge != 2)):
            edge = int(np.flatnonzero((per_edge != 0) & (per_edge != 2))[0])
            cells = np.flatnonzero(np.any(self.cell_edges == edge, axis=1))
            raise InputError(f"`hexes` edge {unique[edge].tolist()} (cells {cells.tolist()}) lies in {per_edge[edge]} "
                             "boundary faces; the boundary must be a closed 2-manifold (two per edge)")
        self.boundary_edge = per_edge > 0
        self.boundary_vertex = np.zeros(n, dtype=bool)
        self.boundary_vertex[self.faces[boundary_faces].ravel()] = True
        used = np.zeros(n, dtype=bool)
        used[self.hexes.ravel()] = True
        self.used_vertex = used

    # -- derived --------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.vertices.shape[0])

    @property
    def n_cells(self) -> int:
        """Number of hexahedra."""
        return int(self.hexes.shape[0])

    @property
    def boundary_quads(self) -> np.ndarray:
        """``(k, 4)`` the boundary faces as quads, oriented outward."""
        return self.faces[self.boundary_face]

    @property
    def regular_vertex(self) -> np.ndarray:
        """``(n,)`` bool: interior vertices with 8 cells and 6 edges of valence 4 (the grid pattern)."""
        edge_ok = self.edge_valence == 4
        n = self.n_vertices
        edges_at = np.bincount(self.edges.ravel(), minlength=n)
        bad_edges = np.bincount(self.edges[~edge_ok].ravel(), minlength=n)
        return (~self.boundary_vertex) & (self.vertex_valence == 8) & (edges_at == 6) & (bad_edges == 0)

    @property
    def extraordinary_edge(self) -> np.ndarray:
        """``(e,)`` bool: interior edges with other than 4 cells, boundary edges with other than 2."""
        return np.where(self.boundary_edge, self.edge_valence != 2, self.edge_valence != 4)

    def __repr__(self) -> str:
        return (f"HexMesh(n_vertices={self.n_vertices}, n_cells={self.n_cells}, "
                f"boundary_faces={int(self.boundary_face.sum())})")

    # -- builders -------------------------------------------------------------
    @classmethod
    def grid(cls, shape, origin=(0.0, 0.0, 0.0), size=(1.0, 1.0, 1.0)) -> "HexMesh":
        """A box of ``shape`` vertices per axis, vertices in C order over ``(i, j, k)``.

        Parameters
        ----------
        shape : int or (3,) int
            Vertices per axis, at least 2.
        origin : (3,) float
            Lowest corner.
        size : float or (3,) float
            Edge lengths of the box.
        """
        shape = as_shape(shape, "shape", 3, minimum=2)
        origin = as_array(origin, "origin", shape=(3,))
        size = np.broadcast_to(as_array(size, "size"), (3,)).astype(np.float64)
        if np.any(size <= 0):
            raise InputError(f"`size` must be positive per axis, got {size.tolist()}")
        axes = [origin[a] + size[a] * np.linspace(0.0, 1.0, shape[a]) for a in range(3)]
        vertices = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return cls(vertices, _grid_hexes(shape))

    @classmethod
    def from_cells(cls, cells, spacing=1.0, origin=(0.0, 0.0, 0.0)) -> "HexMesh":
        """A mesh of unit cubes at integer positions ``cells`` ``(m, 3)`` (shared vertices merged).

        Builds any voxel shape: an L, a ring, a branching tree.
        """
        cells = np.asarray(cells, dtype=np.int64)
        if cells.ndim != 2 or cells.shape[1] != 3 or len(cells) == 0:
            raise InputError(f"`cells` must have shape (m, 3) integer positions, got shape {cells.shape}")
        spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
        corners = (cells[:, None, :] + CORNER_PARAMS[None]).reshape(-1, 3)
        unique, inverse = np.unique(corners, axis=0, return_inverse=True)
        vertices = np.asarray(origin, dtype=np.float64) + unique * spacing
        return cls(vertices, inverse.reshape(-1, 8))

    @classmethod
    def l_shape(cls, arm: int = 3, thickness: int = 1, spacing: float = 1.0) -> "HexMesh":
        """An L of cubes: two arms of ``arm`` cells, ``thickness`` cells thick in each cross direction."""
        cells = [(i, j, k) for i in range(arm) for j in range(arm) for k in range(thickness)
                 if i < thickness or j < thickness]
        return cls.from_cells(cells, spacing)

    @classmethod
    def ring(cls, sectors: int = 8, radius: float = 1.0, width: float = 0.5, height: float = 0.5,
             layers: int = 1) -> "HexMesh":
        """A ring of ``sectors`` cells around a hole (a torus of square cross-section), ``layers`` high.

        The ring is not a grid: its cells wrap around the hole, so no box
        lattice has its topology.
        """
        if isinstance(sectors, bool) or int(sectors) != sectors or sectors < 3:
            raise InputError(f"`sectors` must be an integer >= 3, got {sectors!r}")
        if isinstance(layers, bool) or int(layers) != layers or layers < 1:
            raise InputError(f"`layers` must be an integer >= 1, got {layers!r}")
        radius, width, height = (as_positive(v, n) for v, n in ((radius, "radius"), (width, "width"),
                                                                  (height, "height")))
        if width >= 2 * radius:
            raise InputError(f"`width` must be below 2 * radius = {2 * radius}, got {width}")
        sectors, layers = int(sectors), int(layers)
        angle = 2 * np.pi * np.arange(sectors) / sectors
        radii = np.array([radius - width / 2, radius + width / 2])
        z = np.linspace(-height / 2, height / 2, layers + 1)
        # Vertex (a, r, l): angle a, radius r (inner 0, outer 1), layer l.
        a, r, level = np.meshgrid(np.arange(sectors), np.arange(2), np.arange(layers + 1), indexing="ij")
        vertices = np.stack([radii[r] * np.cos(angle[a]), radii[r] * np.sin(angle[a]), z[level]], axis=-1).reshape(-1, 3)
        index = np.arange(vertices.shape[0]).reshape(sectors, 2, layers + 1)
        hexes = []
        for s in range(sectors):
            t = (s + 1) % sectors
            for l in range(layers):
                # Local s: radial (inner -> outer), t: around the ring, u: up.
                hexes.append([index[s, 0, l], index[s, 1, l], index[t, 1, l], index[t, 0, l],
                              index[s, 0, l + 1], index[s, 1, l + 1], index[t, 1, l + 1], index[t, 0, l + 1]])
        return cls(vertices, np.array(hexes))

    @classmethod
    def branch(cls, arm: int = 2, spacing: float = 1.0) -> "HexMesh":
        """A branching lattice: a trunk of cubes that splits into two arms and a stem (a T on a post).

        The junction cells carry extraordinary boundary vertices (where
        boundary valences differ from 4).
        """
        if isinstance(arm, bool) or int(arm) != arm or arm < 1:
            raise InputError(f"`arm` must be an integer >= 1, got {arm!r}")
        arm = int(arm)
        cells = [(0, 0, k) for k in range(arm + 1)]                 # trunk up to the junction
        cells += [(i, 0, arm) for i in range(-arm, 0)] + [(i, 0, arm) for i in range(1, arm + 1)]   # two arms
        cells += [(0, j, arm) for j in range(1, arm + 1)]            # a third branch
        cells += [(0, 0, arm + k) for k in range(1, arm + 1)]        # and the stem continues
        return cls.from_cells(cells, spacing)

    # -- I/O ------------------------------------------------------------------
    def to_pyvista(self):
        """The mesh as a ``pyvista.UnstructuredGrid`` of hexahedra."""
        import pyvista as pv

        cells = np.hstack([np.full((self.n_cells, 1), 8), self.hexes]).ravel()
        return pv.UnstructuredGrid(cells, np.full(self.n_cells, VTK_HEXAHEDRON, dtype=np.uint8),
                                   np.array(self.vertices))

    @classmethod
    def from_pyvista(cls, grid) -> "HexMesh":
        """A mesh from a pyvista grid whose cells are all hexahedra (VTK type 12)."""
        import pyvista as pv

        if not isinstance(grid, pv.UnstructuredGrid):
            grid = grid.cast_to_unstructured_grid()
        types = np.asarray(grid.celltypes)
        bad = np.flatnonzero(types != VTK_HEXAHEDRON)
        if bad.size:
            raise InputError(f"`grid` cell {bad[0]} has VTK type {int(types[bad[0]])}, not a hexahedron "
                             f"({VTK_HEXAHEDRON}); only hexahedral meshes are supported")
        if grid.n_cells == 0:
            raise InputError("`grid` has no cells")
        connectivity = np.asarray(grid.cell_connectivity).reshape(-1, 8)
        return cls(np.asarray(grid.points, dtype=np.float64), connectivity)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the mesh to a ``.vtu`` or ``.vtk`` file (pyvista)."""
        path = Path(path)
        if path.suffix.lower() not in (".vtu", ".vtk"):
            raise InputError(f"`path` must end in .vtu or .vtk, got {path.name!r}")
        self.to_pyvista().save(str(path))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "HexMesh":
        """Read a hexahedral mesh from a ``.vtu`` or ``.vtk`` file (pyvista)."""
        import pyvista as pv

        path = Path(path)
        if path.suffix.lower() not in (".vtu", ".vtk"):
            raise InputError(f"`path` must end in .vtu or .vtk, got {path.name!r}")
        return cls.from_pyvista(pv.read(str(path)))

    # -- subdivision ----------------------------------------------------------
    def subdivide(self, levels: int = 1) -> "HexMesh":
        """The mesh after ``levels`` Catmull-Clark volume subdivision steps (see `subdivision_step`)."""
        mesh = self
        for _ in range(check_levels(self, levels)):
            matrix, hexes, _ = subdivision_step(mesh)
            mesh = HexMesh(matrix @ mesh.vertices, hexes, check=False)
        return mesh


def _unique_rows(keys):
    """``np.unique(keys, axis=0)`` with first indices, inverse and counts, by one lexicographic sort."""
    order = np.lexsort(keys.T[::-1])
    ordered = keys[order]
    new = np.ones(len(keys), dtype=bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.cumsum(new) - 1
    inverse = np.empty(len(keys), dtype=np.int64)
    inverse[order] = group
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, len(keys)))
    return ordered[starts], order[starts], inverse, counts


def _grid_hexes(shape):
    """Hexes of a grid of ``shape`` vertices (C order over i, j, k), VTK order."""
    index = np.arange(int(np.prod(shape))).reshape(shape)
    i, j, k = np.meshgrid(*[np.arange(s - 1) for s in shape], indexing="ij")
    corners = [index[i + q[0], j + q[1], k + q[2]].ravel() for q in CORNER_PARAMS]
    return np.stack(corners, axis=1)


def check_levels(mesh: "HexMesh", levels) -> int:
    """``levels`` as an int, 0 to `MAX_LEVELS`, whose finest level fits `lattices.errors.MAX_ELEMENTS`.

    The finest level's size is counted from the mesh (`subdivision_counts`),
    so a request too large is refused before anything is subdivided.
    """
    levels = as_count(levels, "levels", 0, MAX_LEVELS)
    n_vertices, n_cells = subdivision_counts(mesh, levels)[-1]
    if max(8 * n_cells, 3 * n_vertices) > MAX_ELEMENTS:
        raise InputError(f"`levels`={levels} would subdivide the {mesh.n_cells} cells into {n_cells:,} cells with "
                         f"{n_vertices:,} vertices, more than the {MAX_ELEMENTS:,} elements a lattice may hold; "
                         "use fewer levels (each multiplies the cells by 8)")
    return levels


def _averaging(rows, cols, n_rows, n_cols):
    """Sparse matrix averaging ``cols`` into each of ``rows`` (equal weights per row)."""
    rows = np.asarray(rows).ravel()
    cols = np.asarray(cols).ravel()
    counts = np.bincount(rows, minlength=n_rows).astype(np.float64)
    return sp.csr_matrix((1.0 / counts[rows], (rows, cols)), shape=(n_rows, n_cols))


def subdivision_step(mesh: HexMesh):
    """One step of Catmull-Clark volume subdivision as a sparse matrix.

    New points, numbered vertex points (``n``), then edge points (``e``),
    face points (``f``) and cell points (``m``):

    * cell point: ``C' = `` centroid of the cell's 8 vertices;
    * interior face: ``F' = (C'_0 + 2 A + C'_1) / 4``, ``A`` the face centroid
      and ``C'_0, C'_1`` the new points of the two cells;
    * interior edge of valence ``k`` (cells around it):
      ``E' = (C_avg + 2 A_avg + (k - 3) M) / k``, ``M`` the midpoint, ``A_avg``
      the mean centroid of the faces and ``C_avg`` the mean new point of the
      cells around the edge;
    * interior vertex: ``V' = (C_avg + 3 E_avg + 3 F_avg + V) / 8`` over the
      new cell points, edge midpoints and face centroids incident to ``V``
      (MacCracken & Joy's rules [1]_; valences enter through the averages);
    * boundary elements follow Catmull-Clark surface subdivision of the
      boundary quad mesh [3]_: face point the centroid, edge point
      ``(V_0 + V_1 + F'_0 + F'_1) / 4`` over its two boundary faces, vertex
      point ``((k - 3) V + 2 R + Q) / k`` with ``k`` boundary edges, ``R``
      their mean midpoint and ``Q`` the mean boundary face point.  This is
      also the boundary treatment of Bajaj, Schaefer, Warren & Xu [2]_ (their
      averaging with the weight ``4/k``), so boundary points depend on
      boundary points only and the lattice boundary is exactly the
      Catmull-Clark subdivision surface of its boundary quads.

    The interior vertex weights ``(1, 3, 3, 1)/8`` are MacCracken & Joy's
    regular weights; they reproduce the tricubic B-spline mask on regular
    grids (tested) and are applied unchanged at extraordinary vertices, as
    MacCracken & Joy apply them: the averages carry the valence, and the
    rule stays one linear map for every topology.

    On a regular grid the interior rules are the tensor products of the
    cubic B-spline masks ``(1, 6, 1)/8`` (vertex) and ``(1, 1)/2`` (edge), so
    regular regions converge to tricubic B-splines.  Every row of ``S`` sums
    to 1 (affine invariance).

    Parameters
    ----------
    mesh : HexMesh

    Returns
    -------
    matrix : (n + e + f + m, n) scipy.sparse.csr_matrix
        ``V_next = matrix @ V``.  Rows of vertices no cell uses are identity rows.
    hexes : (8 m, 8) int
        Child cells, VTK order; child ``8 c + j`` of cell ``c`` holds its corner ``j``
        and has the parent's orientation (local parameters halved).
    parent : (8 m,) int
        Parent cell of each child.

    References
    ----------
    .. [1] R. MacCracken, K. I. Joy, "Free-form deformations with lattices of
       arbitrary topology", SIGGRAPH '96, 181-188, 1996.
    .. [2] C. Bajaj, S. Schaefer, J. Warren, G. Xu, "A subdivision scheme for
       hexahedral meshes", The Visual Computer 18(5-6):343-356, 2002.
    .. [3] E. Catmull, J. Clark, "Recursively generated B-spline surfaces on
       arbitrary topological meshes", CAD 10(6):350-355, 1978.
    """
    n, m = mesh.n_vertices, mesh.n_cells
    edges, faces = mesh.edges, mesh.faces
    e, f = len(edges), len(faces)
    cells = np.arange(m)
    centroid_cell = _averaging(np.repeat(cells, 8), mesh.hexes, m, n)
    centroid_face = _averaging(np.repeat(np.arange(f), 4), faces, f, n)
    midpoint = _averaging(np.repeat(np.arange(e), 2), edges, e, n)

    # Face points.
    inner_face = ~mesh.boundary_face
    fc = mesh.face_cells
    two_cells = sp.csr_matrix((np.full(2 * int(inner_face.sum()), 0.25),
                               (np.repeat(np.flatnonzero(inner_face), 2), fc[inner_face].ravel())), shape=(f, m))
    face_weight = sp.diags(np.where(inner_face, 0.5, 1.0))
    face_points = face_weight @ centroid_face + two_cells @ centroid_cell

    # Edge points.  Cells and faces around each edge.
    edge_cells = _averaging(mesh.cell_edges.ravel(), np.repeat(cells, 12), e, m)
    edge_faces = _averaging(mesh.face_edges.ravel(), np.repeat(np.arange(f), 4), e, f)
    valence = mesh.edge_valence.astype(np.float64)
    inner_edge = ~mesh.boundary_edge
    k = np.where(inner_edge, valence, 1.0)
    interior_edges = (sp.diags(np.where(inner_edge, 1.0 / k, 0.0)) @ (edge_cells @ centroid_cell)
                      + sp.diags(np.where(inner_edge, 2.0 / k, 0.0)) @ (edge_faces @ centroid_face)
                      + sp.diags(np.where(inner_edge, (k - 3.0) / k, 0.0)) @ midpoint)
    bface = np.flatnonzero(mesh.boundary_face)
    bf_edges = mesh.face_edges[bface]  # (kb, 4)
    boundary_faces_of_edge = sp.csr_matrix((np.full(bf_edges.size, 0.25), (bf_edges.ravel(), np.repeat(bface, 4))),
                                           shape=(e, f))
    boundary_edges = (sp.diags(np.where(inner_edge, 0.0, 0.5)) @ midpoint
                      + boundary_faces_of_edge @ face_points)
    edge_points = interior_edges + boundary_edges

    # Vertex points.
    vert_cells = _averaging(mesh.hexes.ravel(), np.repeat(cells, 8), n, m)
    vert_edges = _averaging(edges.ravel(), np.repeat(np.arange(e), 2), n, e)
    vert_faces = _averaging(faces.ravel(), np.repeat(np.arange(f), 4), n, f)
    inner_vertex = mesh.used_vertex & ~mesh.boundary_vertex
    interior_vertices = sp.diags(inner_vertex / 8.0) @ (vert_cells @ centroid_cell + 3.0 * (vert_edges @ midpoint)
                                                       + 3.0 * (vert_faces @ centroid_face) + sp.eye(n))
    bedge = np.flatnonzero(mesh.boundary_edge)
    bv_edges = _averaging(edges[bedge].ravel(), np.repeat(bedge, 2), n, e) if bedge.size else sp.csr_matrix((n, e))
    bv_faces = _averaging(faces[bface].ravel(), np.repeat(bface, 4), n, f)
    kb = np.bincount(edges[bedge].ravel(), minlength=n).astype(np.float64)
    is_b = mesh.boundary_vertex
    kb_safe = np.where(is_b, kb, 1.0)
    boundary_vertices = (sp.diags(np.where(is_b, (kb_safe - 3.0) / kb_safe, 0.0))
                         + sp.diags(np.where(is_b, 2.0 / kb_safe, 0.0)) @ (bv_edges @ midpoint)
                         + sp.diags(np.where(is_b, 1.0 / kb_safe, 0.0)) @ (bv_faces @ centroid_face))
    unused = sp.diags((~mesh.used_vertex).astype(np.float64))
    vertex_points = interior_vertices + boundary_vertices + unused

    matrix = sp.vstack([vertex_points, edge_points, face_points, centroid_cell]).tocsr()
    matrix.eliminate_zeros()
    matrix.sort_indices()

    # Children: element ids of the 3x3x3 half grid of each cell.
    kind, local = _HALF_KIND.ravel(), _HALF_LOCAL.ravel()
    ids = np.empty((m, 27), dtype=np.int64)
    for slot in range(27):
        if kind[slot] == 0:
            ids[:, slot] = mesh.hexes[:, local[slot]]
        elif kind[slot] == 1:
            ids[:, slot] = n + mesh.cell_edges[:, local[slot]]
        elif kind[slot] == 2:
            ids[:, slot] = n + e + mesh.cell_faces[:, local[slot]]
        else:
            ids[:, slot] = n + e + f + cells
    half = ids.reshape(m, 3, 3, 3)
    children = np.empty((m, 8, 8), dtype=np.int64)
    for j, p in enumerate(CORNER_PARAMS):
        for i, q in enumerate(CORNER_PARAMS):
            a, b, c = p + q
            children[:, j, i] = half[:, a, b, c]
    return matrix, children.reshape(8 * m, 8), np.repeat(cells, 8)


#: Uniform cubic B-spline span to Bezier form: ``b = BSPLINE_TO_BEZIER @ p`` per axis.
BSPLINE_TO_BEZIER = np.array([[1, 4, 1, 0], [0, 4, 2, 0], [0, 2, 4, 0], [0, 1, 4, 1]], dtype=np.float64) / 6.0


def regular_blocks(mesh: HexMesh):
    """The cells whose neighbourhood is a regular 4 x 4 x 4 block of vertices, and those blocks.

    A cell qualifies when its eight corners are regular interior vertices
    (`HexMesh.regular_vertex`) and their 1-rings fit together as a grid.  On
    such a cell Catmull-Clark volume subdivision converges to the uniform
    tricubic B-spline of the block (every rule it meets is the regular one).

    Returns
    -------
    cells : (r,) int
        The regular cells.
    blocks : (r, 4, 4, 4) int
        Vertex indices, ``blocks[c, i, j, k]`` at local grid position
        ``(i - 1, j - 1, k - 1)`` in the cell's own ``(s, t, u)`` frame (the
        cell's corners are positions 1 and 2 along each axis).
    """
    regular = mesh.regular_vertex
    candidates = np.flatnonzero(np.all(regular[mesh.hexes], axis=1))
    if candidates.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 4, 4, 4), dtype=np.int64)
    fourth = {}  # (v, {a, b}) -> the face's fourth vertex, for faces at v with sides v-a, v-b
    for quad in mesh.faces.tolist():
        for i in range(4):
            fourth[(quad[i], frozenset((quad[i - 1], quad[(i + 1) % 4])))] = quad[(i + 2) % 4]
    opposite_corner = {}  # (v, {a, b, c}) -> the corner of that cell opposite v
    for cell in mesh.hexes.tolist():
        for j, q in enumerate(CORNER_PARAMS.tolist()):
            sides = frozenset(cell[_CORNER_OF[tuple(q[b] ^ (a == b) for b in range(3))]] for a in range(3))
            opposite_corner[(cell[j], sides)] = cell[_CORNER_OF[tuple(1 - x for x in q)]]
    neighbours = {}
    for a, b in mesh.edges.tolist():
        neighbours.setdefault(a, []).append(b)
        neighbours.setdefault(b, []).append(a)

    def across(v, w):
        """The neighbour of regular vertex v on the far side from w (no face holds both edges)."""
        return next(x for x in neighbours[v] if x != w and (v, frozenset((w, x))) not in fourth)

    cells, blocks = [], []
    for c in candidates.tolist():
        cell = mesh.hexes[c].tolist()
        block = -np.ones((4, 4, 4), dtype=np.int64)
        consistent = True
        for j, q in enumerate(CORNER_PARAMS.tolist()):
            v = cell[j]
            inward = [cell[_CORNER_OF[tuple(q[b] ^ (a == b) for b in range(3))]] for a in range(3)]
            outward = [across(v, w) for w in inward]
            for d in np.ndindex(3, 3, 3):
                offset = [x - 1 for x in d]
                step = [None if o == 0 else (inward[a] if (o > 0) == (q[a] == 0) else outward[a])
                        for a, o in enumerate(offset)]
                used = [x for x in step if x is not None]
                if not used:
                    vertex = v
                elif len(used) == 1:
                    vertex = used[0]
                elif len(used) == 2:
                    vertex = fourth.get((v, frozenset(used)))
                else:
                    vertex = opposite_corner.get((v, frozenset(used)))
                position = tuple(1 + q[a] + offset[a] for a in range(3))
                if vertex is None or block[position] not in (-1, vertex):
                    consistent = False
                    break
                block[position] = vertex
            if not consistent:
                break
        if consistent and np.all(block >= 0):
            cells.append(c)
            blocks.append(block)
    return np.array(cells, dtype=np.int64), np.array(blocks, dtype=np.int64).reshape(-1, 4, 4, 4)


def catmull_clark_subdivide(vertices, hexes, levels: int = 1):
    """Catmull-Clark volume subdivision of a hexahedral mesh, ``levels`` times.

    Each level is one sparse matrix, ``V_next = S @ V`` (`subdivision_step`):
    MacCracken & Joy's cell, face, edge and vertex rules in the interior
    (extraordinary edges and vertices through their valences), Catmull-Clark
    surface rules on the boundary quads, so the boundary of the result is the
    Catmull-Clark subdivision surface of the input's boundary.

    Parameters
    ----------
    vertices : (n, 3) float
    hexes : (m, 8) int
        VTK hexahedron order.
    levels : int
        Subdivision steps (0 returns copies of the inputs).

    Returns
    -------
    vertices : (n', 3) float
    hexes : (8^levels m, 8) int

    Raises
    ------
    InputError, DegenerateError
        For non-hexahedral, inverted or inconsistently oriented input; the
        message names the cell.

    References
    ----------
    .. [1] R. MacCracken, K. I. Joy, "Free-form deformations with lattices of
       arbitrary topology", SIGGRAPH '96, 181-188, 1996.
    .. [2] C. Bajaj, S. Schaefer, J. Warren, G. Xu, "A subdivision scheme for
       hexahedral meshes", The Visual Computer 18(5-6):343-356, 2002.

    Examples
    --------
    >>> import numpy as np
    >>> mesh = HexMesh.grid((2, 2, 2))
    >>> v, h = catmull_clark_subdivide(mesh.vertices, mesh.hexes, levels=1)
    >>> v.shape, h.shape
    ((27, 3), (8, 8))
    >>> bool(np.allclose(v[26], [0.5, 0.5, 0.5]))   # the cell point
    True
    """
    mesh = HexMesh(vertices, hexes)
    levels = check_levels(mesh, levels)
    current_vertices, current = np.array(mesh.vertices), mesh
    for level in range(levels):
        matrix, child_hexes, _ = subdivision_step(current)
        current_vertices = matrix @ current.vertices
        current = HexMesh(current_vertices, child_hexes, check=False)
    return np.array(current.vertices), np.array(current.hexes)
