"""The ``catmull_clark`` back-end: subdivision-volume lattices of any topology.

The lattice is a hexahedral control mesh (`lattices.geometry.hexmesh.HexMesh`)
of any topology -- holes, branches, extraordinary edges and vertices -- and
the space it deforms is defined by Catmull-Clark volume subdivision of that
mesh (MacCracken & Joy 1996; boundary by Catmull-Clark surface rules, as in
Bajaj, Schaefer, Warren & Xu 2002).  Following MacCracken & Joy, a point is
bound by its *path through the subdivision*:

1. locate it in a cell of the rest lattice (a k-d tree over cell centres,
   then trilinear inversion of the nearest cells);
2. follow it down ``levels`` subdivision steps, at each step to the child
   cell that holds it (all points of a level in one vectorised batch: the
   child predicted from the parent's parameters first, then the cells
   around it for points near a child's face);
3. invert the finest cell's trilinear map.

The inversions of steps 1-3 are many small problems, one cell per point, so
they run as one compiled, vectorised Newton over all the points of a level
(`lattices.geometry.hexmesh.invert_trilinear`) rather than through
`lattices.invert`, which inverts one volume per call; a point sitting on a
face or a vertex of the finest cells is held by the candidate with the
smallest distance outside its parameter box (zero up to round-off), so every
point inside the finest lattice is bound.

Its row of the weight matrix is the trilinear weights of the finest cell
pulled back through the subdivision matrices ``S_L ... S_1`` to the level-0
control points, and deforming is ``P + W (pose - rest)``; deform evaluates
this as ``D_L = S_L (... (S_1 D))`` and one gather of 8 fine displacements per
point (compiled), never forming ``W`` unless it is asked for.

With ``adaptive=True`` (after feature-adaptive subdivision [3]_, which
OpenSubdiv does for surfaces) cells whose neighbourhood is a regular
4 x 4 x 4 block of control points (*regular cells*) are evaluated as their
limit, the uniform tricubic B-spline ``L`` of the block, and only the other
cells are subdivided.  The two meet without a crack: a regular cell maps by
the blend ::

    X(p) = phi(p) L(p) + (1 - phi(p)) T(p)

of its limit and ``T``, the piecewise-trilinear map of its own finest cells
(what uniform subdivision evaluates there), with ``phi`` the trilinear
interpolation of corner weights that are 1 at a vertex all of whose cells are
regular and 0 at a vertex of a subdivided cell.  So every face, edge and
vertex a regular cell shares with a subdivided one has ``phi = 0`` and is
evaluated as the same finest cells from both sides; between two regular cells
both sides blend the same ``L`` (the B-spline is C2 across them), the same
``T`` (the finest mesh is conforming) with the same ``phi``; and cells whose
eight corners have weight 1 are exactly the limit.  The map is continuous
at rest and under every pose, and linear in the pose (a row of ``W`` is
``phi`` times the B-spline weights plus ``1 - phi`` times the pulled-back
trilinear ones).  The price is a transition ring one cell wide, where the
deformation is between the limit and the level-``levels`` approximation
rather than the limit itself.  Points in regular cells are bound by compiled
Newton on the blended rest map (`lattices.geometry.hexmesh.invert_blended`).

Points outside the finest lattice (the subdivided lattice shrinks inside its
control net near the boundary) are outside: unchanged, zero rows.

References
----------
.. [1] R. MacCracken, K. I. Joy, "Free-form deformations with lattices of
   arbitrary topology", SIGGRAPH '96, 181-188, 1996.
.. [2] C. Bajaj, S. Schaefer, J. Warren, G. Xu, "A subdivision scheme for
   hexahedral meshes", The Visual Computer 18(5-6):343-356, 2002.
.. [3] M. Niessner, C. Loop, M. Meyer, T. DeRose, "Feature-adaptive GPU
   rendering of Catmull-Clark subdivision surfaces", ACM TOG 31(1), 2012.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .._kernels.arrays import counting_order
from .._kernels.hexmesh import add_displacements
from .._kernels.newton import run_chunks
from ..core import LinearBinding, LinearDeformer, chunks
from ..declared import Param
from ..errors import InputError, as_array, as_count, as_points, as_positive, as_shape
from ..geometry.hexmesh import (BSPLINE_TO_BEZIER, CORNER_PARAMS, MAX_LEVELS, HexMesh, check_levels,
                                finest_cells, invert_blended, invert_trilinear, regular_blocks,
                                subdivision_step, trilinear_weights)
from ..geometry.points import padded_box
from ..glossary import DEFAULT_CONTROLS
from ..inversion import BezierVolume, invert
from . import register

__all__ = ["CatmullClark", "SubdivisionBinding", "LEVELS", "MAX_LEVELS", "box_grid_shape"]

#: Default subdivision levels.  The deviation from the limit (the tricubic
#: B-spline) falls about 4x per level while the finest mesh grows 8x per level;
#: level 3 is the first whose deviation on a regular lattice is under 0.5 % of
#: the largest control displacement, and the last before re-posing is ruled by
#: the chain of subdivision matrices rather than the per-point gather
#: (``experiments/bench_catmull_clark.py``, figures in ``research/performance.md``).
LEVELS = 3
#: Parameters this far outside a cell's unit box still count as inside it.
BOUNDARY = 1e-9
#: Newton tolerance of the trilinear inversion, relative to the cell size.
TOLERANCE = 1e-12
#: Points further than this (in level-0 cell parameters) outside every rest
#: cell are not followed down the levels.
REACH = 0.75
#: Points per bind step (bounds the corner arrays of the candidate cells).
BIND_CHUNK = 1 << 14
#: Neighbour rings tried for points that no predicted child holds.
RINGS = 2

_KIND_OUTSIDE, _KIND_FINE, _KIND_SPLINE = 0, 1, 2


def _check_cells(value, name):
    """Cells as an ``(m, 8)`` int64 array (`HexMesh` then checks them against the vertices)."""
    return as_array(value, name, shape=(None, 8), dtype=np.int64)


def _check_levels(value, name):
    return as_count(value, name, 0, MAX_LEVELS)


def _check_flag(value, name):
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"`{name}` must be True or False, got {value!r}")
    return bool(value)


def box_grid_shape(cells, n_vertices: int) -> tuple[int, int, int] | None:
    """The grid shape of hexahedra laid out as a box of vertices in C order over ``(i, j, k)``, or None.

    That is the layout of `lattices.HexMesh.grid` and `CatmullClark.box`:
    the vertex at grid position ``(i, j, k)`` is row ``(i * n_j + j) * n_k + k``
    and the cells run over the grid in the same order, corners in VTK order.
    The strides are read off the first cell and every cell is then compared.

    Parameters
    ----------
    cells : (m, 8) int
    n_vertices : int

    Returns
    -------
    (3,) int or None
        Vertices per axis.
    """
    corner = {tuple(int(b) for b in q): int(v) for q, v in zip(CORNER_PARAMS, cells[0])}
    n_k, stride_i = corner[(0, 1, 0)], corner[(1, 0, 0)]
    if corner[(0, 0, 0)] != 0 or corner[(0, 0, 1)] != 1 or n_k < 2 or stride_i % n_k or n_vertices % stride_i:
        return None
    shape = (n_vertices // stride_i, stride_i // n_k, n_k)
    if min(shape) < 2 or (shape[0] - 1) * (shape[1] - 1) * (shape[2] - 1) != len(cells):
        return None
    return shape if np.array_equal(cells, HexMesh.grid(shape).hexes) else None


def blend_weights(limit, params) -> np.ndarray:
    """The blend weight ``phi`` of `CatmullClark`'s regular cells at ``params``.

    Parameters
    ----------
    limit : (n, 8) float
        Corner weights (VTK order) of each point's cell.
    params : (n, 3) float

    Returns
    -------
    (n,) float
        The trilinear interpolation of the corner weights; exactly 1 (0) in
        cells whose corner weights are all 1 (0), as the compiled deform has it.
    """
    phi = np.einsum("nj,nj->n", trilinear_weights(params), limit)
    phi[np.all(limit == 1.0, axis=1)] = 1.0
    phi[np.all(limit == 0.0, axis=1)] = 0.0
    return phi


def _cubic_bspline(x):
    """Uniform cubic B-spline weights ``(n, 4)`` at ``x`` in [0, 1]."""
    y = 1.0 - x
    return np.stack([y ** 3, 3 * x ** 3 - 6 * x ** 2 + 4, -3 * x ** 3 + 3 * x ** 2 + 3 * x + 1, x ** 3], axis=1) / 6.0


def _matrix_arrays(prefix, matrix):
    return {f"{prefix}_data": matrix.data, f"{prefix}_indices": matrix.indices.astype(np.int32),
            f"{prefix}_indptr": matrix.indptr.astype(np.int64)}


def _matrix_from(arrays, prefix, shape):
    return sp.csr_matrix((arrays[f"{prefix}_data"], arrays[f"{prefix}_indices"], arrays[f"{prefix}_indptr"]),
                         shape=tuple(shape))


class SubdivisionBinding(LinearBinding):
    """Binding of a `CatmullClark` lattice: a subdivision path per point.

    Arrays
    ------
    mode : (n,) int8
        0 outside, 1 in a cell of the finest level, 2 in a regular cell
        evaluated as the blend of its limit B-spline and its finest cells
        (``adaptive=True``; see `CatmullClark`).
    cell : (n,) int32
        The finest-level cell (mode 1) or the regular cell's row of ``blocks``
        (mode 2).
    params : (n, 3) float
        Local coordinates in that cell (mode 2: in the level-0 cell).
    fine_hexes : (m_L, 8) int32
        Cells of the finest level (VTK order).
    blocks : (r, 64) int32
        Control points of each regular cell's 4 x 4 x 4 block.
    regular : (r,) int64
        The level-0 cell of each row of ``blocks``.
    limit : (r, 8) float
        Corner weights of the blend (1: limit, 0: finest cells), VTK order.
    level{k}_data, level{k}_indices, level{k}_indptr
        The subdivision matrix ``S_k`` from level ``k - 1`` to ``k`` (CSR).

    The lattice-wide arrays make the binding self-contained (``weights`` and
    ``deform`` after `Binding.load`); they do not grow with the points.
    """

    def _matrices(self):
        shapes = self.meta["level_shapes"]
        return [_matrix_from(self.arrays, f"level{k + 1}", shape) for k, shape in enumerate(shapes)]

    def _fine_displacement(self, displacement):
        fine = displacement
        for matrix in self._matrices():
            fine = matrix @ fine
        return fine

    def _assemble_weights(self):
        n, n0 = self.n_points, self.n_controls
        kind, cell, params = self.mode, self.cell, self.params
        parts = []
        fine = np.flatnonzero(kind == _KIND_FINE)
        spline = np.flatnonzero(kind == _KIND_SPLINE)
        fine_rows, fine_cells, fine_params = [fine], [cell[fine]], [params[fine]]
        fine_scale = [np.ones(fine.size)]
        if spline.size:
            rows = cell[spline]
            phi = blend_weights(self.limit[rows], params[spline])
            b = [_cubic_bspline(params[spline, a]) for a in range(3)]
            values = (b[0][:, :, None, None] * b[1][:, None, :, None] * b[2][:, None, None, :]).reshape(-1, 64)
            values *= phi[:, None]
            parts.append(sp.csr_matrix((values.ravel(), (np.repeat(spline, 64), self.blocks[rows].ravel())),
                                       shape=(n, n0)))
            blended = phi < 1.0
            descendant, descendant_params = finest_cells(self.regular[rows[blended]], params[spline[blended]],
                                                         self.meta["levels"])
            fine_rows.append(spline[blended])
            fine_cells.append(descendant)
            fine_params.append(descendant_params)
            fine_scale.append(1.0 - phi[blended])
        fine, cells_l, params_l, scale = (np.concatenate(a) for a in (fine_rows, fine_cells, fine_params, fine_scale))
        if fine.size:
            corners = self.fine_hexes[cells_l]
            matrices = self._matrices()
            n_fine = matrices[-1].shape[0] if matrices else n0
            values = trilinear_weights(params_l) * scale[:, None]
            trilinear = sp.csr_matrix((values.ravel(), (np.repeat(fine, 8), corners.ravel())), shape=(n, n_fine))
            for matrix in reversed(matrices):
                trilinear = trilinear @ matrix
            parts.append(trilinear)
        weights = sp.csr_matrix((n, n0))
        for part in parts:
            weights = weights + part
        weights.sum_duplicates()
        return weights


@register("catmull_clark")
class CatmullClark(LinearDeformer):
    """A lattice of any topology: Catmull-Clark volume subdivision of a hexahedral mesh.

    Parameters
    ----------
    vertices : (n, 3) float
        Rest control points (the pose has this shape).
    cells : (m, 8) int
        The hexahedra, vertex indices in VTK order (see
        `lattices.geometry.hexmesh.HexMesh`, which calls them ``hexes``).
    levels : int
        Subdivision levels a point follows before the trilinear inversion of
        its finest cell, 0 to `MAX_LEVELS`; lattices whose finest level would
        hold more than `lattices.errors.MAX_ELEMENTS` corner indices or
        coordinates are refused before anything is built.  Default `LEVELS`
        (3): the deviation from the limit (the tricubic B-spline) falls about
        4x per level while the finest mesh grows 8x per level.
    adaptive : bool
        Evaluate cells whose neighbourhood is a regular 4 x 4 x 4 block by
        their limit tricubic B-spline (exactly, away from subdivided cells),
        blended to their finest cells over a transition ring one cell wide
        so that the map stays continuous (see the module notes); subdivide
        only cells touching extraordinary elements or the boundary.  Points
        in subdivided cells deform exactly as with ``adaptive=False``.

    Notes
    -----
    A lattice whose cells lie on a box grid (`box`, `around`, or any cells
    laid out as `lattices.HexMesh.grid` lays them out; see `box_grid_shape`)
    has the grid methods of a tensor lattice: ``grid(pose)`` is the
    ``(n_i, n_j, n_k, 3)`` view of a pose, ``index(i, j, k)`` the row of a
    control and grid-shaped poses are accepted.  Other lattices refuse them
    ("controls are not on a grid").

    Raises
    ------
    InputError, DegenerateError
        For non-hexahedral, inverted or inconsistently oriented cells (the
        message names the cell), and for ``levels`` out of range or too
        large for the lattice.

    References
    ----------
    .. [1] R. MacCracken, K. I. Joy, "Free-form deformations with lattices of
       arbitrary topology", SIGGRAPH '96, 181-188, 1996.
    .. [2] C. Bajaj, S. Schaefer, J. Warren, G. Xu, "A subdivision scheme for
       hexahedral meshes", The Visual Computer 18(5-6):343-356, 2002.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> lat = lattices.CatmullClark.box((4, 4, 4), size=3.0, levels=2)
    >>> points = np.array([[1.5, 1.5, 1.5], [1.2, 1.7, 1.4], [9.0, 0.0, 0.0]])
    >>> b = lat.bind(points)
    >>> b.inside.tolist()
    [True, True, False]
    >>> pose = lat.rest + [0.5, 0.0, 0.0]            # translate the whole lattice
    >>> lat.deform(b, pose).round(6).tolist()
    [[2.0, 1.5, 1.5], [1.7, 1.7, 1.4], [9.0, 0.0, 0.0]]
    >>> lat.grid_shape, lat.grid(pose)[3, 3, 3].tolist()   # a box lattice has a grid
    ((4, 4, 4), [3.5, 3.0, 3.0])
    """

    parameters = (
        Param("vertices", "points", check=as_points),
        Param("cells", "indices", check=_check_cells, formerly=("hexes",)),
        Param("levels", "count", LEVELS, check=_check_levels),
        Param("adaptive", "flag", False, check=_check_flag),
    )

    def __init__(self, vertices, cells, levels: int = LEVELS, adaptive: bool = False):
        mesh = HexMesh(vertices, cells)
        self.mesh = mesh
        self.levels = check_levels(mesh, levels)
        self.adaptive = adaptive
        # Rest vertices and cells of every level; the adjacency (a HexMesh) only
        # where another step needs it.
        current, matrices, levels_vh = mesh, [], [(mesh.vertices, mesh.hexes)]
        for level in range(self.levels):
            matrix, child_hexes, _ = subdivision_step(current)
            matrices.append(matrix)
            levels_vh.append((matrix @ current.vertices, child_hexes))
            if level + 1 < self.levels:
                current = HexMesh(*levels_vh[-1], check=False)
        self._level_cells = levels_vh
        self._matrices = matrices
        if self.adaptive:
            cells, blocks = regular_blocks(mesh)
        else:
            cells, blocks = np.zeros(0, dtype=np.int64), np.zeros((0, 4, 4, 4), dtype=np.int64)
        # Blend weights: 1 at vertices all of whose cells are regular, 0 at vertices of subdivided cells.
        regular = np.zeros(mesh.n_cells, dtype=bool)
        regular[cells] = True
        limit_vertex = np.ones(mesh.n_vertices)
        limit_vertex[mesh.hexes[~regular].ravel()] = 0.0
        self._regular_cells = cells
        self._limit = np.ascontiguousarray(limit_vertex[mesh.hexes[cells]].reshape(-1, 8))
        self._blocks = np.ascontiguousarray(blocks.reshape(-1, 64), dtype=np.int32)
        self._fine_hexes = np.ascontiguousarray(levels_vh[-1][1], dtype=np.int32)
        self._centres = cKDTree(mesh.vertices[mesh.hexes].mean(axis=1))
        for array in (self._regular_cells, self._limit, self._blocks, self._fine_hexes):
            array.flags.writeable = False

    # -- construction helpers ---------------------------------------------------
    @classmethod
    def box(cls, shape, origin=(0.0, 0.0, 0.0), size=1.0, **constructor_options) -> "CatmullClark":
        """A box lattice of ``shape`` control points per axis (C order over ``(i, j, k)``); it has a grid.

        Parameters
        ----------
        shape : int or (3,) int
            Control points per axis, at least 2.
        origin : (3,) float
            Lowest corner of the control net.
        size : float or (3,) float
            Edge lengths of the control net.
        **constructor_options
            ``levels``, ``adaptive`` (as in `CatmullClark`).
        """
        mesh = HexMesh.grid(shape, origin, size)
        return cls(mesh.vertices, mesh.hexes, **constructor_options)

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, shape=None,
               **constructor_options) -> "CatmullClark":
        """A box lattice enclosing ``points`` with about ``controls`` control points.

        The subdivided lattice shrinks inside its control net near the
        boundary, so the net is grown by half a cell on each side: the padded
        box then lies inside the finest lattice and every point is bound.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            The points to enclose (a mesh's vertices).
        controls : int, optional
            About how many control points in all, shared among the axes in
            proportion to the box, at least 3 per axis (default
            `lattices.glossary.DEFAULT_CONTROLS`, 64: 4 per axis for a cube).
        padding : float
            Margin on each side, as a fraction of the box's largest extent.
        shape : (3,) int, optional
            Exact control points per axis (overrides ``controls``).
        **constructor_options
            ``levels``, ``adaptive`` (as in `CatmullClark`).
        """
        points, low, extent = padded_box(points, padding, dim=3)
        if shape is None:
            controls = DEFAULT_CONTROLS if controls is None else as_positive(controls, "controls")
            shape = np.round((controls / np.prod(extent)) ** (1.0 / 3.0) * extent).astype(int)
            shape = np.maximum(shape, 3)
        shape = np.asarray(as_shape(shape, "shape", 3, minimum=3))
        spacing = extent / (shape - 2.0)
        return cls.box(tuple(int(s) for s in shape), low - 0.5 * spacing, spacing * (shape - 1),
                       **constructor_options)

    # -- the contract -----------------------------------------------------------
    @property
    def rest(self) -> np.ndarray:
        """Rest control points ``(n, 3)``, the vertices of the hexahedral mesh."""
        return self.mesh.vertices

    @property
    def cells(self) -> np.ndarray:
        """``(m, 8)`` the control cells (VTK order)."""
        return self.mesh.hexes

    def _grid_index(self) -> np.ndarray | None:
        """The rows of ``rest`` on the box grid, for cells laid out as a box (`box_grid_shape`); else None."""
        if "grid_index" not in self._cache:
            shape = box_grid_shape(self.mesh.hexes, self.mesh.n_vertices)
            index = None if shape is None else np.arange(self.mesh.n_vertices).reshape(shape)
            if index is not None:
                index.flags.writeable = False
            self._cache["grid_index"] = index
        return self._cache["grid_index"]

    @property
    def control_edges(self) -> np.ndarray:
        """``(e, 2)`` the edges of the control net."""
        return self.mesh.edges

    @property
    def regular_cells(self) -> np.ndarray:
        """Cells evaluated by their limit B-spline, blended near subdivided cells (``adaptive=True``; else empty)."""
        return self._regular_cells

    @property
    def limit_cells(self) -> np.ndarray:
        """The regular cells evaluated exactly as their limit (all eight corner weights 1)."""
        return self._regular_cells[np.all(self._limit == 1.0, axis=1)]

    def subdivided(self, pose=None, levels: int | None = None) -> HexMesh:
        """The lattice at ``pose`` (default rest) after ``levels`` (default all) subdivision steps."""
        levels = self.levels if levels is None else check_levels(self.mesh, levels)
        vertices = self.check_pose(self.rest if pose is None else pose)
        for matrix in self._matrices[:levels]:
            vertices = matrix @ vertices
        if levels > self.levels:     # on from the lattice's finest level
            return HexMesh(vertices, self._level_cells[self.levels][1], check=False).subdivide(levels - self.levels)
        return HexMesh(vertices, self._level_cells[levels][1], check=False)

    # -- binding ------------------------------------------------------------------
    def _cells_at_vertices(self, level):
        """``(n_v, k)`` the cells around each vertex of ``level``, padded with -1 (cached)."""
        key = ("cells_at_vertices", level)
        if key not in self._cache:
            vertices, hexes = self._level_cells[level]
            flat = np.ascontiguousarray(hexes, dtype=np.int64).ravel()
            order, offsets = counting_order(flat, len(vertices))
            counts = np.diff(offsets)
            rank = np.arange(flat.size) - np.repeat(offsets[:-1], counts)
            table = np.full((len(vertices), max(int(counts.max()), 1)), -1, dtype=np.int64)
            table[flat[order], rank] = order // 8
            table.flags.writeable = False
            self._cache[key] = table
        return self._cache[key]

    def _try(self, level, points, candidates, valid, start=None):
        """Best candidate cell per point: (cell, params, out-of-box distance).

        ``candidates`` (k, c) cell ids at ``level``, ``valid`` (k, c) bool,
        ``start`` (k, 3) optional Newton start for a single candidate; the
        distance is infinite for invalid or unconverged candidates.
        """
        vertices, hexes = self._level_cells[level]
        k, c = candidates.shape
        rows, cols = np.nonzero(valid)
        params, residual = invert_trilinear(vertices, hexes, candidates[rows, cols], points[rows],
                                            None if start is None else start[rows], tol=TOLERANCE)
        distance = np.maximum(np.maximum(-params, params - 1.0), 0.0).max(axis=1)
        distance[~(residual <= 1e3 * TOLERANCE)] = np.inf
        table = np.full((k, c), np.inf)
        table[rows, cols] = distance
        best = np.argmin(table, axis=1)
        out_params = np.full((k, 3), 0.5)
        slot = np.full((k, c), -1, dtype=np.int64)
        slot[rows, cols] = np.arange(rows.size)
        chosen = slot[np.arange(k), best]
        ok = chosen >= 0
        out_params[ok] = params[chosen[ok]]
        return candidates[np.arange(k), best], out_params, table[np.arange(k), best]

    def _rings(self, level, points, cell, params, distance, allowed):
        """Retry points no cell holds yet in the cells around their best one."""
        for _ in range(RINGS):
            retry = np.flatnonzero(distance > BOUNDARY)
            if retry.size == 0:
                break
            around = self._cells_at_vertices(level)
            candidates = around[self._level_cells[level][1][cell[retry]]].reshape(retry.size, -1)
            valid = candidates >= 0
            candidates = np.where(valid, candidates, 0)
            if allowed is not None:
                valid &= allowed(level, candidates)
            c, p, d = self._try(level, points[retry], candidates, valid)
            better = d < distance[retry]
            take = retry[better]
            cell[take], params[take], distance[take] = c[better], p[better], d[better]
        return cell, params, distance

    def _descend(self, points, cell, params, distance, allowed=None):
        """Follow points from level-0 cells down to the finest level."""
        for level in range(1, self.levels + 1):
            # The child predicted by the parent's parameters first.
            bits = (params >= 0.5).astype(np.int64)
            child = 8 * cell + _CHILD_OF_BITS[bits[:, 0] + 2 * bits[:, 1] + 4 * bits[:, 2]]
            start = 2.0 * params - bits
            c, p, d = self._try(level, points, child[:, None], np.ones((len(child), 1), dtype=bool), start)
            cell, params, distance = c, p, d
            # Then all eight children of the parent, then the rings around the best.
            retry = np.flatnonzero(distance > BOUNDARY)
            if retry.size:
                parent = (cell[retry] // 8)[:, None]
                siblings = 8 * parent + np.arange(8)[None, :]
                valid = np.ones(siblings.shape, dtype=bool) if allowed is None else allowed(level, siblings)
                c, p, d = self._try(level, points[retry], siblings, valid)
                better = d < distance[retry]
                take = retry[better]
                cell[take], params[take], distance[take] = c[better], p[better], d[better]
            cell, params, distance = self._rings(level, points, cell, params, distance, allowed)
        return cell, params, distance

    def _locate(self, points, roots=None):
        """Level-0 cells of the points: the nearest cell centres, then trilinear inversion."""
        count = min(self.mesh.n_cells, 8)
        _, candidates = self._centres.query(points, k=count)
        candidates = np.asarray(candidates, dtype=np.int64).reshape(len(points), count)
        valid = np.ones(candidates.shape, dtype=bool) if roots is None else roots[candidates]
        # The nearest (valid) centre's cell holds most points; the others are tried for the rest.
        first = np.argmax(valid, axis=1)
        nearest = candidates[np.arange(len(points)), first][:, None]
        cell, params, distance = self._try(0, points, nearest, valid[np.arange(len(points)), first][:, None])
        retry = np.flatnonzero(distance > BOUNDARY)
        if retry.size:
            c, p, d = self._try(0, points[retry], candidates[retry], valid[retry])
            better = d < distance[retry]
            take = retry[better]
            cell[take], params[take], distance[take] = c[better], p[better], d[better]
        allowed = None if roots is None else (lambda level, cells: roots[cells])
        return self._rings(0, points, cell, params, distance, allowed)

    def _invert_finest(self, points, cells):
        """`lattices.invert` on finest cells (degree-1 Bezier volumes) for points the compiled Newton left.

        Returns (params, distance outside the unit box; infinite where it did not converge).
        """
        vertices, hexes = self._level_cells[self.levels]
        params = np.full((len(points), 3), 0.5)
        distance = np.full(len(points), np.inf)
        for c in np.unique(cells):
            members = np.flatnonzero(cells == c)
            net = np.empty((2, 2, 2, 3))
            net[CORNER_PARAMS[:, 0], CORNER_PARAMS[:, 1], CORNER_PARAMS[:, 2]] = vertices[hexes[c]]
            result = invert(BezierVolume(net), points[members], tol=TOLERANCE, method="subdivision")
            params[members] = result.params
            distance[members] = np.where(result.inside, 0.0, np.inf)
        return params, distance

    def _bind_regular(self, points, rows, start):
        """Adaptive mode: parameters of each point in its regular cell, whose rest map is the blend.

        ``rows`` (n,) row of ``blocks`` per point.  Compiled Newton on the
        blended rest map from ``start`` (the cell's trilinear parameters),
        then from the cell centre for the points it leaves unconverged or
        outside the cell; in cells that are exactly their limit,
        `lattices.invert` on the cubic Bezier form of the block for what
        remains unconverged.  Returns (params, distance outside the unit
        box), the distance infinite where no inversion converged.
        """
        fine_vertices, fine_hexes = self._level_cells[self.levels]

        def newton(members, begin):
            return invert_blended(self.rest, self._blocks, rows[members], self._regular_cells, self._limit,
                                  fine_vertices, fine_hexes, self.levels, points[members], begin, tol=TOLERANCE)

        def outside(params, residual):
            distance = np.maximum(np.maximum(-params, params - 1.0), 0.0).max(axis=1)
            return np.where(residual <= 1e3 * TOLERANCE, distance, np.inf)

        params, residual = newton(np.arange(len(points)), start)
        # Unconverged, or converged outside the cell (the extrapolated map can reach a point twice): once
        # more from the centre, keeping whichever lands nearer the cell.
        retry = np.flatnonzero(~(outside(params, residual) <= BOUNDARY))
        if retry.size:
            p, r = newton(retry, None)
            better = outside(p, r) < outside(params[retry], residual[retry])
            params[retry[better]], residual[retry[better]] = p[better], r[better]
            retry = retry[~(residual[retry] <= 1e3 * TOLERANCE)]
        pure = np.all(self._limit[rows[retry]] == 1.0, axis=1)
        for row in np.unique(rows[retry[pure]]):
            members = retry[pure][rows[retry[pure]] == row]
            block = self.rest[self._blocks[row]].reshape(4, 4, 4, 3)
            net = np.einsum("ai,bj,ck,ijkd->abcd", BSPLINE_TO_BEZIER, BSPLINE_TO_BEZIER, BSPLINE_TO_BEZIER, block)
            result = invert(BezierVolume(net), points[members], tol=TOLERANCE)
            params[members] = result.params
            residual[members] = np.where(result.converged, 0.0, np.inf)
        return params, outside(params, residual)

    def _regular_around(self, points, root, regular_row):
        """Adaptive mode: points no cell of their own holds, tried in the regular cells around their root.

        Where the rest lattice is curved, a point's nearest level-0 trilinear
        cell can be a subdivided cell's while the point lies in a regular
        neighbour's blended image.  Returns (row, params, distance) of the
        best regular cell among those sharing a vertex with ``root``.
        """
        around = self._cells_at_vertices(0)[self.mesh.hexes[root]].reshape(len(root), -1)
        rows = np.where(around >= 0, regular_row[np.maximum(around, 0)], -1)
        rows.sort(axis=1)
        rows[:, 1:][rows[:, 1:] == rows[:, :-1]] = -1  # each cell once
        point, slot = np.nonzero(rows >= 0)
        best_row = np.full(len(root), -1, dtype=np.int64)
        best_params = np.full((len(root), 3), 0.5)
        best = np.full(len(root), np.inf)
        if point.size:
            candidate = rows[point, slot]
            start, _ = invert_trilinear(self.mesh.vertices, self.mesh.hexes, self._regular_cells[candidate],
                                        points[point], tol=TOLERANCE)
            params, distance = self._bind_regular(points[point], candidate, np.clip(start, -1.0, 2.0))
            order = np.lexsort((distance, point))
            first = order[np.r_[True, point[order][1:] != point[order][:-1]]]
            best_row[point[first]] = candidate[first]
            best_params[point[first]] = params[first]
            best[point[first]] = distance[first]
        return best_row, best_params, best

    def _bind(self, points):
        n = points.shape[0]
        kind = np.zeros(n, dtype=np.int8)
        cell = np.zeros(n, dtype=np.int32)
        params = np.zeros((n, 3))
        regular_row = np.full(self.mesh.n_cells, -1, dtype=np.int64)
        regular_row[self._regular_cells] = np.arange(self._regular_cells.size)
        irregular_roots = regular_row < 0
        adaptive = self._regular_cells.size > 0
        for sl in chunks(n, BIND_CHUNK, label="bind"):
            chunk = points[sl]
            root, root_params, root_distance = self._locate(chunk)
            k = np.zeros(len(chunk), dtype=np.int8)
            c = np.zeros(len(chunk), dtype=np.int64)
            p = np.zeros((len(chunk), 3))
            pending = np.flatnonzero(root_distance <= REACH)
            if adaptive and pending.size:
                # Points whose root is regular: the blended map of that cell.
                mine = pending[regular_row[root[pending]] >= 0]
                rows = regular_row[root[mine]]
                found, distance = self._bind_regular(chunk[mine], rows, root_params[mine])
                hit = distance <= BOUNDARY
                k[mine[hit]], c[mine[hit]], p[mine[hit]] = _KIND_SPLINE, rows[hit], np.clip(found[hit], 0.0, 1.0)
                pending = np.setdiff1d(pending, mine[hit], assume_unique=True)
            if pending.size and irregular_roots.any():
                start, start_params, start_distance = root[pending], root_params[pending], root_distance[pending]
                allowed = None
                if adaptive:
                    # Descend from the nearest subdivided root, through subdivided cells only.
                    moved = np.flatnonzero(~irregular_roots[start])
                    if moved.size:
                        found = self._locate(chunk[pending[moved]], irregular_roots)
                        start[moved], start_params[moved], start_distance[moved] = found
                    allowed = lambda level, cells: irregular_roots[cells >> (3 * level)]  # noqa: E731
                fine, fine_params, fine_distance = self._descend(chunk[pending], start.copy(), start_params.copy(),
                                                                 start_distance.copy(), allowed)
                missed = ~(fine_distance <= BOUNDARY)
                if adaptive and missed.any():
                    # Before the slow inversion of stuck points: the regular cells around the root.
                    rest = np.flatnonzero(missed)
                    rows, found, distance = self._regular_around(chunk[pending[rest]], root[pending[rest]],
                                                                 regular_row)
                    held = distance <= BOUNDARY
                    take = pending[rest[held]]
                    k[take], c[take], p[take] = _KIND_SPLINE, rows[held], np.clip(found[held], 0.0, 1.0)
                    keep = np.ones(len(pending), dtype=bool)
                    keep[rest[held]] = False
                    pending, fine, fine_params, fine_distance = (pending[keep], fine[keep], fine_params[keep],
                                                                 fine_distance[keep])
                stuck = np.flatnonzero(~np.isfinite(fine_distance))
                if stuck.size:
                    fine_params[stuck], fine_distance[stuck] = self._invert_finest(chunk[pending[stuck]], fine[stuck])
                hit = fine_distance <= BOUNDARY
                k[pending[hit]], c[pending[hit]] = _KIND_FINE, fine[hit]
                p[pending[hit]] = np.clip(fine_params[hit], 0.0, 1.0)
            elif adaptive and pending.size:
                rows, found, distance = self._regular_around(chunk[pending], root[pending], regular_row)
                hit = distance <= BOUNDARY
                k[pending[hit]], c[pending[hit]] = _KIND_SPLINE, rows[hit]
                p[pending[hit]] = np.clip(found[hit], 0.0, 1.0)
            kind[sl], cell[sl], params[sl] = k, c, p
        arrays = {"mode": kind, "cell": cell, "params": params, "fine_hexes": self._fine_hexes,
                  "blocks": self._blocks, "regular": self._regular_cells, "limit": self._limit}
        for level, matrix in enumerate(self._matrices, start=1):
            arrays.update(_matrix_arrays(f"level{level}", matrix))
        meta = {"levels": self.levels, "adaptive": self.adaptive,
                "level_shapes": [list(matrix.shape) for matrix in self._matrices]}
        return self._linear_binding(points, kind > 0, arrays=arrays, meta=meta, cls=SubdivisionBinding)

    # -- deforming ----------------------------------------------------------------
    def _deform(self, binding, pose):
        displacement = np.ascontiguousarray(pose - self.rest)
        fine = displacement
        for matrix in self._matrices:
            fine = matrix @ fine
        out = binding.points.copy()
        run_chunks(add_displacements, out.shape[0], binding.mode, binding.cell, binding.params, self._fine_hexes,
                   np.ascontiguousarray(fine), self._blocks, displacement, self._regular_cells, self._limit, self.levels,
                   out)
        return out


def _corner_index(code):
    """VTK corner of the child picked by bits (s, t, u) = code's bits 0, 1, 2."""
    q = (code & 1, (code >> 1) & 1, (code >> 2) & 1)
    return int(np.flatnonzero(np.all(CORNER_PARAMS == q, axis=1))[0])


#: Child (VTK corner) of a cell holding parameters whose halves are the bits (s, t, u).
_CHILD_OF_BITS = np.array([_corner_index(code) for code in range(8)], dtype=np.int64)
