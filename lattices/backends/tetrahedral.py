"""The ``tetrahedral`` back-end: a lattice whose cells are tetrahedra.

The control points are the vertices of a tet mesh around the model, so the
lattice follows the model's shape instead of a box ("arbitrary lattices:
prismatic, tetrahedral").  A point ``x`` in tet ``(v0, v1, v2, v3)`` has
barycentric coordinates ::

    [l1 l2 l3]^T = M^{-1} (x - v0),  M = [v1 - v0, v2 - v0, v3 - v0],  l0 = 1 - l1 - l2 - l3

and, at degree 1, deforms in displacement form as ::

    F(x) = x + sum_a l_a (P_a - P°_a)

which is C0 across faces, piecewise affine and exact for affine poses.  At
degree ``d = 2, 3`` each tet is a Bernstein-Bezier tet (Farin) ::

    F(x) = x + sum_{|alpha| = d} B_alpha^d(l) (P_alpha - P°_alpha),
    P°_alpha = sum_a (alpha_a / d) v_a

with control points on the edges (and, at degree 3, at the centre of each
face), created from the linear lattice and shared between neighbouring tets,
so the deformation stays C0 across faces; the rest net gives the identity and
binding stays the linear barycentric solve.  A cubic tet has no interior
control point (the first one, ``alpha = (1, 1, 1, 1)``, comes at degree 4).

Points in no tet are left unchanged (``inside`` False).  Cages come from
pytetwild (fTetWild) [2]_: `Tetrahedral.around` tetrahedralises a coarse
offset of the points' convex hull, or of the model's surface when a mesh is
given, coarsened with pymeshlab; `Tetrahedral.from_surface` a user's closed
cage; `Tetrahedral.from_pyvista` reads any mesher's tets (``.vtu``, ``.msh``).

`Tetrahedral.folds` lists the tets that turn inside out under a pose: exactly
by signed volume at degree 1, and at degrees 2 and 3 by the Bernstein
coefficients of ``det J`` (Gain & Dodgson [3]_), computed with the machinery
of `lattices.inversion` for Bezier volumes on the tet written as a collapsed
tensor Bezier volume (`lattices.geometry.tetmesh.simplex_to_tensor`).

Binding locates points with a spatial index (`lattices.geometry.tetmesh.
locate_points`): a uniform grid of per-cell tet lists with compiled
barycentric tests (the default, ``locate="grid"``, the fastest of the three in
``experiments/bench_tetrahedral.py``, figures in ``research/performance.md``),
libigl's AABB tree over the tets, or a k-d tree over the tet centroids plus
barycentric tests.  A binding holds, per point, the point, ``inside``, the tet
index and four coordinates.

References
----------
.. [1] G. Farin, *Curves and Surfaces for CAGD*, 5th ed., Morgan Kaufmann, 2002,
   ch. 18 (Bezier tetrahedra).
.. [2] Y. Hu, T. Schneider, B. Wang, D. Zorin, D. Panozzo, "Fast tetrahedral
   meshing in the wild", ACM Transactions on Graphics 39(4), 2020.
.. [3] J. Gain, N. Dodgson, "Preventing self-intersection under free-form
   deformation", IEEE Transactions on Visualization and Computer Graphics
   7(4):289-298, 2001.
.. [4] J. R. Shewchuk, "What is a good linear finite element?", 2002 (quality measures).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from collections.abc import Mapping

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull, QhullError

from .._kernels import tetmesh as kernels
from ..core import LinearBinding, LinearDeformer
from ..declared import Param
from ..errors import DegenerateError, InputError, as_array, as_count, as_points, as_positive
from ..geometry.mesh import Mesh
from ..geometry.tetmesh import (LOCATE_METHODS, check_tets, dihedral_angles, locate_points, radius_ratios,
                                signed_volumes, simplex_bernstein, simplex_indices, simplex_to_tensor, tet_edges)
from ..geometry.points import as_point_source, padded_box
from ..glossary import DEFAULT_CONTROLS
from ..inversion import FOLD_TOLERANCE, certify_jacobian_sign, jacobian_determinant_bernstein
from . import register

__all__ = ["Tetrahedral", "TetBinding", "DEGREES"]

#: Polynomial degrees over each tet.
DEGREES = (1, 2, 3)
#: Mesher settings (the ``mesher=`` of `Tetrahedral.around` and
#: `Tetrahedral.from_surface`) used unless given: a coarse envelope (``epsilon``
#: relative to the bounding-box diagonal) and a short optimisation, enough for a
#: cage of a few hundred vertices; pytetwild's own defaults (``epsilon=1e-3``, 80
#: iterations) fit the surface far more closely than a cage needs, at a much
#: higher cost.
#: ``edge_length`` (the target tet edge length, a fraction of the diagonal) is
#: set by each builder.
TETWILD = {"epsilon": 1e-2, "optimize": True, "coarsen": False, "iterations": 20, "stop_energy": 20.0}
#: Smallest dihedral angle (degrees) below which `Tetrahedral.quality` advises
#: rebuilding the cage: a sliver this thin makes barycentric coordinates, and so
#: the deformation inside it, change fast across a short distance.
SLIVER_DEGREES = 10.0
#: Retries of `around` with a doubled clearance when a point ended up outside.
RETRIES = 2
#: Tets certified per call of the batched ``det J`` coefficients (bounds memory).
FOLD_BATCH = 64


class TetBinding(LinearBinding):
    """Binding of a tetrahedral lattice: the tet of each point and its coordinates.

    Arrays
    ------
    cell : (n,) int32
        Containing tet, -1 for points in no tet.
    bary : (n, 4) float
        Barycentric coordinates in that tet (zeros outside).
    cell_controls : (m, k) int32
        Control point of each of the ``k`` Bezier indices of every tet.

    ``weights`` is assembled on request: ``l`` at degree 1, the Bernstein
    values ``B_alpha^d(l)`` at degree ``d``.
    """

    def _assemble_weights(self):
        degree = int(self.meta["degree"])
        rows = np.flatnonzero(self.cell >= 0)
        bary = self.bary[rows]
        values = bary if degree == 1 else simplex_bernstein(degree, bary)
        columns = self.cell_controls[self.cell[rows]]
        return sp.csr_matrix((values.ravel(), (np.repeat(rows, values.shape[1]), columns.ravel())),
                             shape=(self.n_points, self.n_controls))


def _bezier_controls(vertices, tets, degree):
    """Rest control points and the control index of every (tet, alpha).

    A control point is named by the multiset of mesh vertices its multi-index
    repeats (``alpha = (2, 1, 0, 0)`` on tet ``(a, b, c, d)`` is ``{a, a, b}``),
    so neighbouring tets share it.  The mesh vertices come first, in order.
    """
    alpha = simplex_indices(degree)
    n, m = len(vertices), len(tets)
    if degree == 1:
        return vertices.copy(), tets.astype(np.int32)
    multisets = np.empty((m, len(alpha), degree), dtype=np.int64)
    for j, a in enumerate(alpha):
        columns = np.repeat(np.arange(4), a)
        multisets[:, j] = np.sort(tets[:, columns], axis=1)
    flat = multisets.reshape(-1, degree)
    corner = (flat == flat[:, :1]).all(axis=1)
    ids = np.empty(len(flat), dtype=np.int64)
    ids[corner] = flat[corner, 0]
    unique, inverse = np.unique(flat[~corner], axis=0, return_inverse=True)
    ids[~corner] = n + inverse.reshape(-1)
    rest = np.vstack([vertices, vertices[unique].mean(axis=1)])
    return rest, ids.reshape(m, len(alpha)).astype(np.int32)


def _jacobians_stay_positive(nets, degree, alpha):
    """Tets whose ``det J`` is proved positive without Bernstein coefficients (a quick sufficient test).

    The Jacobian of a Bezier tet (with respect to ``l1, l2, l3``) is a convex
    combination of the difference matrices ``M_beta = d [P_{beta+e_a} -
    P_{beta+e_0}]_{a=1..3}``, ``|beta| = d - 1``.  If every ``M_beta`` lies within
    ``sigma_min(Mbar)`` of their mean ``Mbar`` (Frobenius norm, which bounds the
    spectral norm) and ``det Mbar > 0``, every convex combination lies in that
    ball of nonsingular matrices around ``Mbar`` and keeps the sign of
    ``det Mbar``.  At rest all ``M_beta`` are equal.
    """
    lower = simplex_indices(degree - 1)
    where = {tuple(a): j for j, a in enumerate(alpha)}
    columns = np.array([[where[tuple(b + np.eye(4, dtype=np.int64)[a])] for a in range(4)] for b in lower])
    corners = nets[:, columns]                                  # (m, k', 4, 3)
    matrices = degree * (corners[:, :, 1:] - corners[:, :, :1])  # rows are the three differences
    mean = matrices.mean(axis=1)
    spread = np.linalg.norm(matrices - mean[:, None], axis=(2, 3)).max(axis=1)
    smallest = np.linalg.svd(mean, compute_uv=False)[:, -1]
    return (np.linalg.det(mean) > 0) & (spread < smallest)


def _net_pairs(degree):
    """Index pairs ``(j, j')`` of neighbouring Bezier control points of one tet."""
    alpha = simplex_indices(degree)
    where = {tuple(a): j for j, a in enumerate(alpha)}
    pairs = []
    for j, a in enumerate(alpha):
        for i in range(4):
            for k in range(4):
                if i != k and a[i] > 0:
                    b = a.copy()
                    b[i] -= 1
                    b[k] += 1
                    if where[tuple(b)] > j:
                        pairs.append((j, where[tuple(b)]))
    return np.array(pairs, dtype=np.int64)


# -- cages --------------------------------------------------------------------
def check_cage(vertices, faces, *, vertices_name: str = "vertices", faces_name: str = "faces"):
    """Validate a closed triangle cage before tetrahedralising it.

    The cage must be finite, index its vertices, be closed (every edge in two
    faces), manifold (no edge in more), consistently oriented, and enclose a
    volume.

    Returns
    -------
    vertices : (n, 3) float
    faces : (f, 3) int64
        Oriented outward (flipped if the cage was oriented inward).

    Raises
    ------
    InputError, DegenerateError
    """
    vertices = as_points(vertices, vertices_name, dim=3)
    raw = np.asarray(faces)
    if raw.size and raw.dtype.kind not in "iub" and not (np.all(np.isfinite(raw)) and np.all(raw == np.round(raw))):
        raise InputError(f"`{faces_name}` must hold integer vertex indices, got {raw.dtype} values")
    faces = as_array(raw, faces_name, shape=(None, 3), dtype=np.int64)
    bad = np.flatnonzero((faces < 0).any(axis=1) | (faces >= len(vertices)).any(axis=1))
    if bad.size:
        raise InputError(f"`{faces_name}` must index the {len(vertices)} `{vertices_name}` (0..{len(vertices) - 1}); "
                         f"row {int(bad[0])} is {faces[bad[0]].tolist()}")
    repeats = np.flatnonzero((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2]))
    if repeats.size:
        raise InputError(f"`{faces_name}` row {int(repeats[0])} repeats a vertex: {faces[repeats[0]].tolist()}")
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edges, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if (counts == 1).any():
        example = edges[counts == 1][0].tolist()
        raise DegenerateError(f"`{faces_name}` is an open cage: {int((counts == 1).sum())} edge(s) belong to one face "
                              f"only, e.g. vertices {example}; a cage must be closed")
    if (counts > 2).any():
        k = int(np.argmax(counts))
        raise InputError(f"`{faces_name}` is non-manifold: the edge between vertices {edges[k].tolist()} is shared by "
                         f"{int(counts[k])} faces")
    _, directed_counts = np.unique(directed, axis=0, return_counts=True)
    if (directed_counts > 1).any():
        raise InputError(f"`{faces_name}` is not consistently oriented: neighbouring faces run a shared edge the same "
                         "way; orient every face the same way round")
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
    diagonal = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    if abs(volume) <= 1e-9 * diagonal ** 3:
        raise DegenerateError(f"`{vertices_name}` make a flat cage: it encloses volume {volume:.3g} (bounding-box "
                              f"diagonal {diagonal:.3g})")
    if volume < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def _check_degree(value, name):
    """A degree of `DEGREES` as an int (a bool is refused, not read as 0 or 1)."""
    if isinstance(value, (bool, np.bool_)) or value not in DEGREES:
        raise InputError(f"`{name}` must be one of {DEGREES}, got {value!r}")
    return int(value)


def _check_cells(value, name):
    """Cells as an ``(m, 4)`` int64 array (`check_tets` then checks them against the vertices)."""
    return as_array(value, name, shape=(None, 4), dtype=np.int64)


def _mesher_settings(mesher, defaults=None):
    """The ``mesher=`` settings (over `TETWILD` and the builder's ``defaults``) as pytetwild keyword arguments."""
    if mesher is None:
        mesher = {}
    if not isinstance(mesher, Mapping):
        raise InputError(f"`mesher` must be a dict of mesher settings, got {type(mesher).__name__}")
    unknown = set(mesher) - set(TETWILD) - {"edge_length"}
    if unknown:
        raise InputError(f"unknown `mesher` setting(s) {sorted(unknown)}; valid: "
                         f"{sorted(set(TETWILD) | {'edge_length'})}")
    merged = {**TETWILD, **(defaults or {}), **mesher}
    result = {"epsilon": as_positive(merged["epsilon"], "mesher['epsilon']"),
              "optimize": bool(merged["optimize"]), "coarsen": bool(merged["coarsen"]),
              "stop_energy": as_positive(merged["stop_energy"], "mesher['stop_energy']")}
    result["num_opt_iter"] = as_count(merged["iterations"], "mesher['iterations']", 0)   # a C int in pytetwild
    if merged.get("edge_length") is not None:
        result["edge_length_fac"] = as_positive(merged["edge_length"], "mesher['edge_length']")
    return result


def _points_and_surface(points, faces):
    """The points ``around`` encloses and the surface it offsets (None: the points' hull).

    A `Mesh`, a pyvista surface or volume, and a trimesh give their surface;
    arrays, point clouds and ``faces=None`` give none.
    """
    source = as_point_source(points, "points", dim=3).points
    if faces is not None:
        return source, Mesh(source, faces)
    if isinstance(points, (np.ndarray, list, tuple)):
        return source, None
    if isinstance(points, Mesh):
        surface = points
    elif hasattr(points, "n_cells") and hasattr(points, "points"):        # a pyvista dataset
        surface = Mesh.from_pyvista(points) if points.n_cells else None
    elif hasattr(points, "vertices") and hasattr(points, "faces"):        # a trimesh, or alike
        surface = Mesh(points.vertices, points.faces)
    else:
        surface = None
    return source, None if surface is None or surface.n_faces == 0 else surface


#: One pytetwild run at a time: each changes the process's working folder.
_MESHER_LOCK = threading.Lock()


@contextlib.contextmanager
def _scratch_folder():
    """Run the body in a fresh temporary working folder, restoring the caller's afterwards.

    fTetWild writes its tracked surface (``__tracked_surface.stl``) into the
    current working folder and offers no option to put it elsewhere, so
    meshing there would litter the caller's folder.  The working folder is
    process-wide: the lock keeps two meshers from changing it under each
    other, and other threads that open relative paths while a mesher runs
    would see the scratch folder (the library itself opens none then).
    """
    with _MESHER_LOCK, tempfile.TemporaryDirectory(prefix="lattices-tetwild-") as scratch:
        previous = os.getcwd()
        os.chdir(scratch)
        try:
            yield
        finally:
            os.chdir(previous)


def _tetrahedralise(vertices, faces, options):
    """pytetwild on a checked cage (in a scratch folder); positively oriented tets over the used vertices only."""
    import pytetwild

    with _scratch_folder():
        nodes, tets = pytetwild.tetrahedralize(np.array(vertices, dtype=np.float64, order="C"),
                                               np.array(faces, dtype=np.uint32, order="C"), quiet=True, **options)
    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    if len(tets) == 0:
        raise DegenerateError("pytetwild returned no tets for the cage; check that it encloses a volume")
    used, tets = np.unique(tets, return_inverse=True)
    tets = tets.reshape(-1, 4)
    nodes = nodes[used]
    flip = signed_volumes(nodes, tets) < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return nodes, tets


def _decimate(vertices, faces, target):
    """Quadric edge collapse (pymeshlab) down to about ``target`` faces."""
    if len(faces) <= target:
        return vertices, faces
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32)))
    meshes.meshing_decimation_quadric_edge_collapse(targetfacenum=int(target), preservetopology=True,
                                                    planarquadric=True)
    mesh = meshes.current_mesh()
    return mesh.vertex_matrix(), mesh.face_matrix().astype(np.int64)


def _hull_surface(points):
    """The convex hull of ``points`` as a closed surface: its corners and outward triangles."""
    hull = ConvexHull(points)
    faces = hull.simplices.copy()
    a, b, c = (hull.points[faces[:, i]] for i in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    faces[inward] = faces[inward][:, ::-1]
    return hull.points[hull.vertices], np.searchsorted(hull.vertices, faces)


def _box_cage(low, extent):
    return _hull_surface(low + extent * np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float))


def _hull_cage(points, n_faces, clearance, low, extent):
    """A convex cage ``clearance`` away from every point: the coarsened hull, its corners pushed out.

    The hull is decimated to about ``n_faces`` faces; each corner of the convex
    hull of what is left moves along its normal far enough that every face
    plane it touches passes beyond the farthest point by ``clearance``.  The
    cage is the convex hull of the moved corners, checked against every point
    (and pushed twice as far until it holds them all).
    """
    try:
        corners, faces = _hull_surface(points)
        volume = ConvexHull(points).volume
    except QhullError:
        volume = 0.0
    if volume <= 1e-9 * np.prod(extent):
        return _box_cage(low - clearance, extent + 2 * clearance)
    corners, faces = _hull_surface(_decimate(corners, faces, n_faces)[0])
    a, b, c = (corners[faces[:, i]] for i in range(3))
    normals = np.cross(b - a, c - a)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    beyond = np.maximum((points @ normals.T - np.einsum("ij,ij->i", normals, a)).max(axis=0), 0.0)
    directions = _vertex_normals(corners, faces)
    push = np.zeros(len(corners))
    for i in range(3):
        # n_f . (push n_v) >= beyond_f + clearance for every face f at corner v.
        cosine = np.maximum(np.einsum("ij,ij->i", normals, directions[faces[:, i]]), 0.05)
        np.maximum.at(push, faces[:, i], (beyond + clearance) / cosine)
    for _ in range(8):
        cage = _hull_surface(corners + push[:, None] * directions)
        hull = ConvexHull(cage[0])
        if (points @ hull.equations[:, :3].T + hull.equations[:, 3]).max() <= -0.5 * clearance:
            return cage
        push *= 2.0
    return cage


def _vertex_normals(vertices, faces):
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    area_normals = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(normals, faces[:, i], area_normals)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), np.finfo(float).tiny)


def _offset_cage(points, surface, n_faces, offset, clearance, diagonal):
    """A cage that follows the model: pymeshlab's offset surface, decimated, inflated until clear of the points."""
    import igl
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(np.asarray(surface.vertices, dtype=np.float64),
                                   np.asarray(surface.faces, dtype=np.int32)))
    value = getattr(pymeshlab, "PureValue", None) or pymeshlab.AbsoluteValue
    meshes.generate_resampled_uniform_mesh(cellsize=value(diagonal / 50.0), offset=value(offset + clearance))
    meshes.meshing_remove_connected_component_by_diameter(mincomponentdiag=value(0.5 * diagonal))
    mesh = meshes.current_mesh()
    vertices, faces = _decimate(mesh.vertex_matrix(), mesh.face_matrix().astype(np.int64), n_faces)
    for _ in range(6):
        distance = igl.signed_distance(points, vertices, faces.astype(np.int64))[0]
        worst = float(distance.max())
        if worst <= -clearance:
            break
        vertices = vertices + (worst + 1.5 * clearance) * _vertex_normals(vertices, faces)
    return check_cage(vertices, faces, vertices_name="offset cage", faces_name="offset cage faces")


@register("tetrahedral")
class Tetrahedral(LinearDeformer):
    """A tetrahedral lattice: barycentric (degree 1) or Bernstein-Bezier tets (2, 3).

    Parameters
    ----------
    vertices : (n, 3) float
        Vertices of the tet mesh (the corner control points).
    cells : (m, 4) int
        The tets: vertex indices of each, positively oriented
        (``det[v1 - v0, v2 - v0, v3 - v0] > 0``).  An inverted or flat tet, an
        index out of range or a face shared by three tets is an error that
        names the row.
    degree : {1, 2, 3}
        Polynomial degree over each tet.  Degree ``d`` adds ``d - 1`` control
        points per edge and, at degree 3, one per face (at its centroid), all
        shared between neighbouring tets; ``rest`` lists the mesh vertices
        first, then these.
    locate : {"grid", "aabb", "kdtree"}
        Spatial index of `bind` (`lattices.geometry.tetmesh.locate_points`):
        a uniform grid of per-cell tet lists (the default, the fastest in
        ``research/performance.md``), libigl's AABB tree over the tets, or a k-d tree over the
        centroids with barycentric tests.  They differ only in which of two
        tets gets a point on their shared face, where the deformation agrees.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    >>> lat = lattices.Tetrahedral(vertices, [[0, 1, 2, 3]])
    >>> b = lat.bind([[0.25, 0.25, 0.25], [1.0, 1.0, 1.0]])
    >>> b.inside.tolist(), b.meta["outside"]
    ([True, False], 1)
    >>> pose = lat.rest.copy()
    >>> pose[1] += [0.4, 0.0, 0.0]                      # pull vertex 1 along x
    >>> lat.deform(b, pose).round(3).tolist()           # l1 = 0.25 of it; the outside point stays
    [[0.35, 0.25, 0.25], [1.0, 1.0, 1.0]]
    >>> lattices.Tetrahedral(vertices, [[0, 1, 2, 3]], degree=2).n_controls   # + 6 edge midpoints
    10
    """

    parameters = (
        Param("vertices", "points", check=as_points),
        Param("cells", "indices", check=_check_cells, formerly=("tets",)),
        Param("degree", "count", 1, check=_check_degree),
        Param("locate", "choice", "grid", choices=LOCATE_METHODS),
    )

    def __init__(self, vertices, cells, degree: int = 1, locate: str = "grid"):
        vertices, cells = check_tets(vertices, cells, tets_name="cells")
        self.locate = locate
        self.degree = degree
        rest, cell_controls = _bezier_controls(vertices, cells, self.degree)
        for array in (vertices, cells, rest, cell_controls):
            array.flags.writeable = False
        self.vertices = vertices
        self.cells = cells
        self._rest = rest
        self._cell_controls = cell_controls
        self._alpha = simplex_indices(self.degree)

    # -- builders ---------------------------------------------------------------
    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, *, faces=None, mesher=None,
               **constructor_options):
        """A tet cage around ``points`` with about ``controls`` vertices; every point is inside.

        The cage surface is an offset of the points' convex hull (no mesh
        given) or of the model's surface (``points`` a `Mesh`, a pyvista
        dataset or a trimesh, or ``faces`` given), coarsened with pymeshlab's quadric edge collapse, at a
        distance ``padding`` times the largest extent of the points (plus the
        tetrahedraliser's envelope ``epsilon`` times the diagonal, so its
        surface approximation cannot cut into the points); pytetwild then
        fills it with tets.  If a point still ends up outside (it should not),
        the cage is rebuilt with twice the clearance, up to `RETRIES` times.

        The number of vertices follows ``controls`` only roughly (within a
        factor of about 2: pytetwild coarsens the cage as it sees fit), and
        pytetwild is not bit-reproducible between runs (its mesh optimisation
        differs from run to run even on one thread): the lattice built is
        deterministic, the cage is not, so keep ``(vertices, cells)`` (for
        example ``to_pyvista().save("cage.vtu")``) to rebuild a rig exactly.
        For the same reason ``around(mesh)`` and ``around(mesh.vertices)``
        differ: the first offsets the surface, the second the hull.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            Points to enclose; a mesh also gives the surface to offset (a
            pyvista volume its boundary surface).
        controls : int, optional
            About how many tet vertices (default
            `lattices.glossary.DEFAULT_CONTROLS`, 64; at least 8); it sets
            the number of cage faces and, unless ``mesher["edge_length"]`` is
            given, the tet edge length.
        padding : float
            Distance of the cage from the points, as a fraction of their
            largest extent.
        faces : (f, 3) int, optional
            Triangles over ``points``: offset this surface instead of the hull.
        mesher : dict, optional
            Mesher settings: ``edge_length`` (target tet edge length as a
            fraction of the bounding-box diagonal, pytetwild's
            ``edge_length_fac``; default from ``controls``), ``epsilon``
            (envelope, fraction of the diagonal), ``optimize``, ``coarsen``
            (default True here), ``iterations`` (``num_opt_iter``),
            ``stop_energy``; other defaults in `TETWILD`.
        **constructor_options
            ``degree``, ``locate`` (as in `Tetrahedral`), checked before the
            mesher runs.

        Returns
        -------
        Tetrahedral
        """
        cls._check_options(constructor_options)
        points, surface = _points_and_surface(points, faces)
        points, low, extent = padded_box(points, padding)
        controls = DEFAULT_CONTROLS if controls is None else int(round(as_positive(controls, "controls")))
        if controls < 8:
            raise InputError(f"`controls` must be at least 8 (a cage needs some vertices), got {controls}")
        # A cage of F faces has about F / 2 vertices.  Coarsened, pytetwild keeps
        # about those and few inside; refined, it adds some 150 or more whatever
        # the edge length, to reach its quality target.
        n_faces = max(8, 2 * controls)
        tetwild = _mesher_settings(mesher, {"coarsen": True, "edge_length": float(np.clip(
            0.2 * (100.0 / controls) ** 0.5, 0.02, 0.6))})
        biggest = float(padded_box(points, 0.0)[2].max())
        diagonal = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or biggest
        offset = as_positive(padding, "padding", allow_zero=True) * biggest
        clearance = max(2.0 * tetwild["epsilon"] * diagonal, 1e-3 * biggest)
        for attempt in range(RETRIES + 1):
            if surface is None:
                cage = _hull_cage(points, n_faces, offset + clearance, low, extent)
                cage = check_cage(*cage, vertices_name="hull cage", faces_name="hull cage faces")
            else:
                cage = _offset_cage(points, surface, n_faces, offset, clearance, diagonal)
            lattice = cls(*_tetrahedralise(*cage, tetwild), **constructor_options)
            inside = lattice.bind(points).inside
            if inside.all():
                return lattice
            clearance *= 2.0
        raise DegenerateError(f"the cage around `points` leaves {int((~inside).sum())} point(s) outside after "
                              f"{RETRIES + 1} attempts; raise `padding` or lower mesher['epsilon']")

    @classmethod
    def _check_options(cls, options):
        """Check constructor options a builder passes on, before anything slow runs."""
        declared = {p.name: p for p in cls.parameters if p.name not in ("vertices", "cells")}
        unknown = sorted(set(options) - set(declared))
        if unknown:
            raise TypeError(f"{cls.__name__} builders take the constructor options {sorted(declared)}, not "
                            f"{unknown}; mesher settings go in `mesher=`")
        for name, value in options.items():
            declared[name].validate(value)

    @classmethod
    def from_surface(cls, vertices, faces, *, mesher=None, **constructor_options):
        """Tetrahedralise a user's own closed cage with pytetwild.

        Parameters
        ----------
        vertices : (n, 3) float
        faces : (f, 3) int
            A closed, manifold, consistently oriented triangle surface that
            encloses a volume; anything else is refused before meshing.
        mesher : dict, optional
            Mesher settings as in `around` (``edge_length`` default 0.1).
        **constructor_options
            ``degree``, ``locate`` (as in `Tetrahedral`).

        Returns
        -------
        Tetrahedral
        """
        cls._check_options(constructor_options)
        cage = check_cage(vertices, faces)
        return cls(*_tetrahedralise(*cage, _mesher_settings(mesher, {"edge_length": 0.1})), **constructor_options)

    @classmethod
    def from_pyvista(cls, grid, **constructor_options):
        """The tets of a pyvista mesh or of a mesh file (``.vtu``, ``.msh``, ... read by pyvista).

        Cells of lower dimension (boundary triangles, lines, points of a gmsh
        file) are ignored; other volume cells (hexahedra, wedges) are refused.
        Each tet is reordered to positive orientation, since meshers differ in
        their conventions; vertices in no tet are dropped.

        Parameters
        ----------
        grid : pyvista.DataSet or path
        **constructor_options
            ``degree``, ``locate`` (as in `Tetrahedral`).

        Returns
        -------
        Tetrahedral
        """
        import pyvista as pv

        if isinstance(grid, (str, os.PathLike)):
            grid = pv.read(os.fspath(grid))
        if not isinstance(grid, pv.DataSet):
            raise InputError(f"`grid` must be a pyvista mesh or a path to one, got {type(grid).__name__}")
        if not isinstance(grid, pv.UnstructuredGrid):
            grid = grid.cast_to_unstructured_grid()
        cells = grid.cells_dict
        volume_types = {int(t) for t in (pv.CellType.HEXAHEDRON, pv.CellType.WEDGE, pv.CellType.PYRAMID,
                                         pv.CellType.VOXEL, pv.CellType.QUADRATIC_TETRA)}
        others = sorted(pv.CellType(int(t)).name for t in cells if int(t) in volume_types)
        if others:
            raise InputError(f"`grid` must hold linear tetrahedra only, it also has {', '.join(others)} cells")
        if int(pv.CellType.TETRA) not in cells:
            raise InputError(f"`grid` has no tetrahedra (cell types: {sorted(pv.CellType(int(t)).name for t in cells)})")
        points = np.asarray(grid.points, dtype=np.float64)
        used, tets = np.unique(np.asarray(cells[int(pv.CellType.TETRA)], dtype=np.int64), return_inverse=True)
        tets = tets.reshape(-1, 4)
        points = points[used]
        flip = signed_volumes(points, tets) < 0
        tets[flip] = tets[flip][:, [0, 2, 1, 3]]
        return cls(points, tets, **constructor_options)

    def to_pyvista(self, pose=None):
        """The tet mesh as a ``pyvista.UnstructuredGrid`` (vertices moved by ``pose`` if given)."""
        import pyvista as pv

        vertices = self.vertices if pose is None else self.check_pose(pose)[:len(self.vertices)]
        connectivity = np.hstack([np.full((self.n_tets, 1), 4), self.cells]).ravel()
        return pv.UnstructuredGrid(connectivity, np.full(self.n_tets, pv.CellType.TETRA, dtype=np.uint8), vertices)

    # -- the contract -----------------------------------------------------------
    @property
    def rest(self) -> np.ndarray:
        """Rest control points, ``(K, 3)``: the mesh vertices, then edge and face points."""
        return self._rest

    @property
    def n_tets(self) -> int:
        """Number of tets (rows of ``cells``)."""
        return len(self.cells)

    @property
    def cell_controls(self) -> np.ndarray:
        """``(m, k)`` control index of each Bezier index (`simplex_indices` order) of each tet."""
        return self._cell_controls

    @property
    def control_edges(self) -> np.ndarray:
        """``(E, 2)`` neighbouring control points: the tet edges at degree 1, the Bezier net above."""
        if self.degree == 1:
            return tet_edges(self.cells)
        pairs = _net_pairs(self.degree)
        edges = self._cell_controls[:, pairs].reshape(-1, 2).astype(np.int64)
        return np.unique(np.sort(edges, axis=1), axis=0)

    def _bind(self, points):
        index, bary = locate_points(self.vertices, self.cells, points, method=self.locate)
        inside = index >= 0
        arrays = {"cell": index.astype(np.int32), "bary": bary, "cell_controls": self._cell_controls}
        meta = {"degree": self.degree, "outside": int((~inside).sum()), "locate": self.locate}
        return self._linear_binding(points, inside, arrays=arrays, meta=meta, cls=TetBinding)

    def _deform(self, binding, pose):
        nets = np.ascontiguousarray((pose - self._rest)[self._cell_controls])
        out = np.empty_like(binding.points)
        if self.degree == 1:
            kernels.add_linear(binding.points, binding.cell, binding.bary, nets, out)
        else:
            coefficient = simplex_bernstein(self.degree, np.full((1, 4), 1.0))[0]
            kernels.add_bezier(binding.points, binding.cell, binding.bary, nets, self._alpha, coefficient, out)
        return out

    # -- analysis ---------------------------------------------------------------
    def quality(self) -> dict:
        """Shape quality of the cage's tets (at rest).

        Returns
        -------
        dict
            ``min_dihedral``, ``max_dihedral`` (degrees; 70.5 for the regular
            tet, near 0 or 180 for slivers), ``min_radius_ratio``,
            ``mean_radius_ratio`` (``3 r / R``: 1 regular, 0 flat),
            ``worst_tet`` (index of the smallest radius ratio), ``n_tets``,
            ``slivers`` (tets with a dihedral angle below `SLIVER_DEGREES`)
            and ``advice``: empty when there are no slivers, otherwise a
            sentence naming the meshing options that improve the cage.

        Notes
        -----
        The advice names the ``mesher=`` settings of `around` and
        `from_surface` that act on slivers: a lower ``stop_energy`` (the
        AMIPS energy fTetWild optimises down to; `TETWILD` has 20,
        pytetwild's own default is 10), more optimisation ``iterations``
        (20 in `TETWILD`, pytetwild's default 80) and ``coarsen=False``
        with them (coarsening trades shape for fewer vertices).  fTetWild
        optimises towards its energy target and guarantees no angle, so the
        advice names directions, not results.
        """
        angles = np.degrees(dihedral_angles(self.vertices, self.cells))
        ratios = radius_ratios(self.vertices, self.cells)
        slivers = int(np.count_nonzero(angles.reshape(self.n_tets, -1).min(axis=1) < SLIVER_DEGREES))
        advice = ""
        if slivers:
            advice = (f"{slivers} of {self.n_tets} tets are slivers (smallest dihedral {angles.min():.1f} deg, "
                      f"below {SLIVER_DEGREES:g}); rebuild the cage with Tetrahedral.around(...) or "
                      "from_surface(...) passing mesher={...} with a lower 'stop_energy' (default "
                      f"{TETWILD['stop_energy']:g}; e.g. 10) and more 'iterations' (default "
                      f"{TETWILD['iterations']}; e.g. 80), with 'coarsen': False, or a smaller 'edge_length'")
        return {"min_dihedral": float(angles.min()), "max_dihedral": float(angles.max()),
                "min_radius_ratio": float(ratios.min()), "mean_radius_ratio": float(ratios.mean()),
                "worst_tet": int(np.argmin(ratios)), "n_tets": self.n_tets, "slivers": slivers, "advice": advice}

    def folds(self, pose) -> np.ndarray:
        """The tets that fold (turn inside out or flat) under ``pose``.

        Degree 1: exactly the tets whose signed volume under the pose is
        ``<= 0``.  Degrees 2 and 3: the tets where ``det J`` of the Bezier tet
        is not certified positive.  Each tet is written as a tensor Bezier
        volume on the collapsed cube (`simplex_to_tensor`; the collapse map's
        Jacobian is ``>= 0``, so the sign is that of the tet), the Bernstein
        coefficients of its ``det J`` are computed exactly
        (`lattices.inversion.jacobian_determinant_bernstein`) and coefficients
        all positive certify the tet; the others go through
        `lattices.inversion.certify_jacobian_sign` (subdivision), and a tet
        counts as folded unless that certifies it positive.  Values within
        ``FOLD_TOLERANCE`` times the tet's size cubed count as zero.  Before
        all that, tets whose Jacobian nets are close enough together to prove
        ``det J > 0`` outright (`_jacobians_stay_positive`; every tet at rest)
        are passed without coefficients.

        Parameters
        ----------
        pose : (K, 3) float

        Returns
        -------
        (f,) int64
            Indices of the folded tets, ascending.
        """
        pose = self.check_pose(pose)
        if self.degree == 1:
            return np.flatnonzero(signed_volumes(pose, self.cells) <= 0)
        d = self.degree
        nets = pose[self._cell_controls]
        undecided = np.flatnonzero(~_jacobians_stay_positive(nets, d, self._alpha))
        nets = nets[undecided]
        tensor = np.einsum("gk,mkc->mgc", simplex_to_tensor(d), nets).reshape(-1, d + 1, d + 1, d + 1, 3)
        size = np.linalg.norm(nets.max(axis=1) - nets.min(axis=1), axis=1)
        tolerance = FOLD_TOLERANCE * size ** 3
        folded = []
        for start in range(0, len(tensor), FOLD_BATCH):
            batch = slice(start, start + FOLD_BATCH)
            coefficients = jacobian_determinant_bernstein(tensor[batch])
            flat = coefficients.reshape(len(coefficients), -1)
            fine = (flat.min(axis=1) >= -tolerance[batch]) & (flat.max(axis=1) > tolerance[batch])
            for i in np.flatnonzero(~fine):
                outcome = certify_jacobian_sign(coefficients[i], float(tolerance[start + i]))
                if not (outcome.status == "certified" and outcome.sign == 1):
                    folded.append(undecided[start + i])
        return np.array(folded, dtype=np.int64)
