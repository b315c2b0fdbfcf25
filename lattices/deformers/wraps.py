"""Wraps: surface-oriented free-form deformation by a control mesh (Singh & Kokkevis 2000).

A wrap is ``<D, R, r, local, f>``: a control mesh ``D`` whose manipulation
deforms whatever is bound to it, its reference copy ``R`` (the rest vertices),
a radius of influence ``r``, a locality exponent ``local`` (``exponent``) and
a falloff ``f``.
Every face ``k`` of ``R`` is a control element with a frame ``(o_k, M_k)``::

    bind:    L_k(P) = M_k^-1 (P - o_k)
             w_k(P) = f(dist(P, k) / r)^local,    W_k = w_k / sum_j w_j
    deform:  P' = sum_k W_k (o'_k + M'_k L_k(P))

where the primed frame is built the same way from the moved face of ``D``.
``dist`` is the exact point-to-face distance; only the faces within ``r`` of
a point are stored for it.

References
----------
.. [1] K. Singh, E. Kokkevis, "Skinning characters using surface-oriented
   free-form deformations", Graphics Interface 2000, 35-42.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .._kernels import wraps as kernels
from .._kernels.wraps import face_frames, grid_candidates, grid_fill, pair_coefficients, pair_distances, wrap_deform
from ..core import Deformer, chunks
from ..declared import Param
from ..errors import DegenerateError, InputError, NonManifoldWarning, as_array, as_positive
from ..geometry.falloff import check_falloff, falloff_weights
from ..geometry.mesh import Mesh
from ..geometry.points import as_point_source, padded_box
from ..glossary import DEFAULT_CONTROLS
from ..threads import thread_map

__all__ = ["Wrap", "stitch", "NonManifoldWarning"]

FRAMES = ("affine", "rigid")
#: The policies of `lattices.glossary.OUTSIDE` a wrap offers for points no face reaches.
OUTSIDE = ("identity", "nearest")
#: Points per bind chunk: bounds the candidate (point, face) pairs a thread holds at once, and
#: gives the threads of a bind (`lattices.threads.thread_map`) enough chunks to share evenly.
BIND_CHUNK = 1 << 13
#: ``radius="auto"`` is this much (relative) above the largest nearest-face distance.
AUTO_MARGIN = 1e-6
#: Largest number of cells of the bind grid, and of face entries per face.
GRID_CELLS = 1 << 22
GRID_ENTRIES = 64
#: Growth of the bind grid's cell per sizing step.
GRID_GROWTH = 1.5
#: The largest radius: its square (and a squared distance within it) must stay finite.
MAX_RADIUS = float(np.sqrt(np.finfo(np.float64).max))
#: A face whose area is below this fraction of the squared size of the mesh is degenerate.
DEGENERATE_AREA = 1e-12
#: A frame whose |det| is below this fraction of the product of its axis lengths is degenerate.
DEGENERATE_FRAME = 1e-9


# -- arguments --------------------------------------------------------------
def _as_vertices(value, name):
    return as_array(value, name, shape=(None, 3))


def _as_radius(value, name):
    """``"auto"``, or a distance in (0, `MAX_RADIUS`]."""
    if isinstance(value, str) and value == "auto":
        return value
    radius = as_positive(value, name)
    if radius > MAX_RADIUS:
        raise InputError(f"`{name}` must be at most {MAX_RADIUS:.4g} (its square must be finite), got {value!r}")
    return radius


def _as_exponent(value, name):
    return as_positive(value, name, allow_zero=True)


def _as_flag(value, name):
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"`{name}` must be True or False, got {value!r}")
    return bool(value)


# -- polygons ---------------------------------------------------------------
def _as_faces(faces, name: str = "faces"):
    """Checked polygons: an ``(m, k)`` int64 array, or a tuple of int64 index arrays (mixed sizes).

    Checks what a face list is on its own (integers, at least three per
    face, none repeated in a face); `_polygons` checks them against the
    vertices.  Checked faces pass again unchanged.
    """
    try:
        array = np.asarray(faces)
    except ValueError:  # ragged: polygons of mixed sizes
        array = None
    if array is not None and array.ndim == 2 and np.issubdtype(array.dtype, np.number):
        if array.size and not np.all(array == np.round(array)):
            raise InputError(f"`{name}` must hold integer vertex indices, got {array.dtype} values")
        if array.shape[0] == 0:
            raise InputError(f"`{name}` must hold at least one face, got shape {array.shape}")
        if array.shape[1] < 3:
            raise InputError(f"`{name}` must have at least 3 vertices per face, got shape {array.shape}")
        array = array.astype(np.int64)
        array.flags.writeable = False
        offsets = np.arange(array.shape[0] + 1, dtype=np.int64) * array.shape[1]
        corners, given = array.ravel(), array
    else:
        if isinstance(faces, (np.ndarray, str)) or not isinstance(faces, Sequence) or len(faces) == 0:
            raise InputError(f"`{name}` must be an (m, k) integer array or a non-empty sequence of index "
                             f"sequences, got {type(faces).__name__}")
        polygons = []
        for index, face in enumerate(faces):
            face = np.asarray(face)
            if face.ndim != 1 or face.size < 3 or not np.issubdtype(face.dtype, np.number) \
                    or not np.all(face == np.round(face)):
                raise InputError(f"`{name}[{index}]` must be 3 or more integer vertex indices, got {face.tolist()}")
            face = face.astype(np.int64)
            face.flags.writeable = False
            polygons.append(face)
        offsets = np.concatenate([[0], np.cumsum([p.size for p in polygons])]).astype(np.int64)
        corners, given = np.concatenate(polygons), tuple(polygons)
    for face in range(offsets.size - 1):
        ring = corners[offsets[face]:offsets[face + 1]]
        if np.unique(ring).size != ring.size:
            raise DegenerateError(f"`{name}[{face}]` repeats a vertex: {ring.tolist()}")
    return given


def _flat(given):
    """Checked faces as flat ``(offsets (m+1,), corners (c,))``."""
    if isinstance(given, np.ndarray):
        return np.arange(given.shape[0] + 1, dtype=np.int64) * given.shape[1], given.ravel()
    offsets = np.concatenate([[0], np.cumsum([p.size for p in given])]).astype(np.int64)
    return offsets, np.concatenate(given)


def _check_range(corners, n_vertices: int, name: str = "faces") -> None:
    if corners.min() < 0 or corners.max() >= n_vertices:
        raise InputError(f"`{name}` must index the {n_vertices} vertices, found indices "
                         f"{int(corners.min())}..{int(corners.max())}")


def _polygons(faces, n_vertices: int, name: str = "faces"):
    """``faces`` as flat ``(offsets (m+1,), corners (c,))``; the checked faces (array or tuple, `_as_faces`)."""
    given = _as_faces(faces, name)
    offsets, corners = _flat(given)
    _check_range(corners, n_vertices, name)
    return offsets, corners, given


class _Rings:
    """Per-corner data of the faces: the next corner's vertex and the Fourier weights of the frame."""

    def __init__(self, offsets, corners):
        sizes = np.diff(offsets)
        self.offsets, self.corners, self.sizes = offsets, corners, sizes
        self.starts = offsets[:-1]
        owner = np.repeat(np.arange(sizes.size), sizes)
        rank = np.arange(corners.size) - offsets[owner]
        self.owner = owner
        self.following = corners[offsets[owner] + (rank + 1) % sizes[owner]]
        angle = 2.0 * np.pi * rank / sizes[owner]
        self.cos = 2.0 / sizes[owner] * np.cos(angle)
        self.sin = 2.0 / sizes[owner] * np.sin(angle)


def _frames(vertices, rings: _Rings, frame: str, min_area: float):
    """Every face's frame as a ``(m, 3, 4)`` array ``[o | a | b | n]`` and a flag per face.

    See `Wrap` for the definition.  Flags: 0 fine, 1 zero area (no normal),
    2 a degenerate frame (its axes do not span space).
    """
    transforms = np.empty((rings.sizes.size, 3, 4))
    flags = np.empty(rings.sizes.size, dtype=np.int8)
    face_frames(vertices, rings.offsets, rings.corners, rings.cos, rings.sin, frame == "rigid", min_area,
                 DEGENERATE_FRAME, transforms, flags)
    return transforms, flags


def _edges(offsets, corners):
    """Unique undirected edges ``(E, 2)`` of the polygons and how many faces use each."""
    rings = _Rings(offsets, corners)
    pairs = np.sort(np.stack([corners, rings.following], axis=1), axis=1)
    return np.unique(pairs, axis=0, return_counts=True)


def _check_topology(offsets, corners) -> None:
    """Refuse a face given twice; warn of edges shared by more than two faces.

    Two faces with the same vertices (in any order or orientation) are one
    control element counted twice: it would carry double weight in every
    point near it, so this is refused.  A non-manifold edge is allowed:
    every face is a control element on its own (its frame and its distance
    to a point use no neighbour), so the wrap is well defined on a fin or a
    T-junction; but such edges usually mean faces stitched or duplicated by
    mistake, hence the warning.
    """
    sizes = np.diff(offsets)
    original = np.arange(sizes.size)                  # per face: the first face with its vertices
    for size in np.unique(sizes):
        members = np.flatnonzero(sizes == size)
        rings = np.sort(corners[offsets[members][:, None] + np.arange(size)], axis=1)
        _, first, inverse = np.unique(rings, axis=0, return_index=True, return_inverse=True)
        original[members] = members[first[inverse.ravel()]]
    repeated = np.flatnonzero(original != np.arange(sizes.size))
    if repeated.size:
        later = int(repeated[0])
        earlier = int(original[later])
        raise InputError(f"`faces` {earlier} and {later} use the same vertices "
                         f"{corners[offsets[earlier]:offsets[earlier + 1]].tolist()}: a face given twice "
                         f"({repeated.size} such faces)")
    edges, uses = _edges(offsets, corners)
    crowded = np.flatnonzero(uses > 2)
    if crowded.size:
        a, b = edges[crowded[0]]
        warnings.warn(f"`faces`: edge ({int(a)}, {int(b)}) is shared by {int(uses[crowded[0]])} faces "
                      f"({crowded.size} edge(s) shared by more than two in all): the control mesh is not manifold "
                      f"(allowed, every face is its own control element; check for faces added by mistake)",
                      NonManifoldWarning, stacklevel=3)


def _fan(offsets, corners):
    """Fan triangulation ``(t, 3)`` of the polygons and the face of each triangle."""
    sizes = np.diff(offsets)
    owner = np.repeat(np.arange(sizes.size), sizes - 2)
    rank = np.arange(owner.size) - np.repeat(np.cumsum(sizes - 2) - (sizes - 2), sizes - 2)
    first = offsets[owner]
    triangles = np.stack([corners[first], corners[first + rank + 1], corners[first + rank + 2]], axis=1)
    return np.ascontiguousarray(triangles, dtype=np.int64), owner


# -- the deformer -----------------------------------------------------------
class Wrap(Deformer):
    """Wrap deformer: points follow the faces of a control mesh (Singh & Kokkevis 2000).

    Every face ``k`` of the rest control mesh ``R`` is a control element with
    a frame: origin ``o_k`` and axes ``M_k = [a_k | b_k | n_k]`` (columns).
    Binding stores each point ``P`` in the frame of every face within
    ``radius`` (``L_k = M_k^-1 (P - o_k)``) with the normalised influence
    ``W_k = w_k / sum_j w_j``, ``w_k = f(dist(P, k) / r)^local`` (``local``
    is ``exponent``); deforming
    rebuilds ``P' = sum_k W_k (o'_k + M'_k L_k)`` from the same frames of the
    moved mesh ``D`` (the pose).

    The frame of a face with vertices ``v_0 .. v_{n-1}`` (one element per
    face, triangles, quads and larger polygons alike):

    * ``o`` = the centroid ``mean(v_i)``;
    * ``n`` = the unit Newell normal, ``N = 1/2 sum_i (v_i - o) x (v_{i+1} - o)``
      (``|N|`` is the face's area);
    * ``frame="affine"``: ``a = 2/n sum_i cos(2 pi i / n) (v_i - o)`` and
      ``b = 2/n sum_i sin(2 pi i / n) (v_i - o)``, the first Fourier mode of
      the polygon.  For a quad these are half its diagonals ``(v_0 - v_2)/2``
      and ``(v_1 - v_3)/2``; for a triangle they are a fixed linear
      combination of its edges, so the in-plane part is exactly the affine
      map of the triangle onto its moved copy.  In-plane stretch and shear
      are carried; the normal offset keeps its length (unit ``n``);
    * ``frame="rigid"``: ``a`` as above projected onto the face plane and
      normalised, ``b = n x a``: an orthonormal frame carrying only rotation
      and translation per face (stretch only through the moving origins).

    Both frames reproduce a rigid motion of the whole control mesh exactly.
    The default is ``"affine"``: Singh and Kokkevis let each element carry
    the local deformation of the surface, and the affine frame is the one
    that carries a triangle's in-plane stretch and shear exactly;
    ``"rigid"`` is offered for skins that should not stretch with their
    wrap.

    ``dist`` is the exact Euclidean distance to the face (for a polygon, the
    minimum over its fan triangulation from ``v_0``).  The candidate faces
    of a point are those whose bounding box grown by ``radius`` holds it
    (found through a uniform grid), and the distance to every candidate is
    then computed exactly; nearest-face queries (``"auto"``,
    ``"nearest"``, ``exclusive``) use libigl's AABB tree.

    Parameters
    ----------
    vertices : (n_vertices, 3) float
        The rest control mesh ``R`` (the rest pose).
    faces : (m, k) int or sequence of int sequences
        Faces of the control mesh (``k >= 3``), or polygons of mixed sizes.
        A face with the same vertices as another (in any order) is refused;
        an edge shared by more than two faces is allowed, with a
        `NonManifoldWarning` (each face is a control element on its own, so
        fins and T-junctions are well defined).
    radius : float or "auto"
        Radius of influence ``r``, at most `MAX_RADIUS` (its square must be
        finite).  ``"auto"``: at bind time, the smallest
        radius that reaches every bound point (the largest nearest-face
        distance, plus a relative margin of 1e-6), as animation packages
        offer; the radius used is ``binding.meta["radius"]``.
    exponent : float
        The locality exponent ``local >= 0`` of the weights: larger values
        favour the nearest faces, 0 weighs every face within ``r`` equally.
    falloff : str or callable
        ``f(x)`` for ``x = dist / r``: a profile of
        `lattices.geometry.falloff` (``"smooth"``, ``(1 - x^2)^2``;
        ``"cubic"``; ``"linear"``, ``1 - x``; ``"none"``, 1: every face
        within ``r`` equally) or a callable on [0, 1]; 0 at and beyond ``r``.
    frame : {"affine", "rigid"}
        The face frame (above).
    outside : {"identity", "nearest"}
        Points that no face reaches (of `lattices.glossary.OUTSIDE`): left
        unchanged (``binding.inside`` False, ``binding.meta["unreached"]``
        counts them), or bound to their nearest face alone (the radius grown
        for that point).  ``binding.reached`` says per point whether a face
        within ``radius`` reached it.
    exclusive : bool
        Bind every point within ``radius`` to its single nearest face (weight
        1), like a rigid bind skin: faceted, but cheap.  Points beyond
        ``radius`` follow ``outside``.

    Notes
    -----
    The pose is the moved control vertices ``D``, ``(n_vertices, 3)``, same
    topology.  A pose that collapses a face to zero area is refused (its
    normal is undefined).  The wrap is not linear in the pose: the normals
    (and for ``"rigid"`` the in-plane axes) are normalised.  A general affine
    motion of ``D`` is reproduced only in the face planes: normal offsets
    keep their length.

    A binding holds, per (point, face) pair, the face index and
    ``W_k (1, L_k)`` (36 bytes); deforming builds the moved frames once per
    face and sums ``[o' | M'] W_k (1, L_k)`` over each point's pairs.

    References
    ----------
    .. [1] K. Singh, E. Kokkevis, "Skinning characters using surface-oriented
       free-form deformations", Graphics Interface 2000, 35-42.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    >>> wrap = lattices.Wrap(quad, [[0, 1, 2, 3]], radius=1.0)
    >>> b = wrap.bind([[0.5, 0.5, 0.25], [3.0, 0.0, 0.0]])
    >>> b.inside.tolist()
    [True, False]
    >>> wrap.deform(b, quad + [0.0, 0.0, 2.0]).tolist()    # lift the quad
    [[0.5, 0.5, 2.25], [3.0, 0.0, 0.0]]
    """

    parameters = (
        Param("vertices", "points", check=_as_vertices, doc="the rest control mesh R"),
        Param("faces", "indices", check=_as_faces, doc="the control faces: triangles, quads or polygons"),
        Param("radius", "distance", check=_as_radius, doc='the radius of influence r, or "auto"'),
        Param("exponent", "scalar", 1.0, check=_as_exponent, formerly=("locality",),
              doc="the locality exponent of the weights"),
        Param("falloff", "profile", "smooth", check=check_falloff, doc="the falloff profile f"),
        Param("frame", "choice", "affine", choices=FRAMES, doc="the face frame"),
        Param("outside", "choice", "identity", choices=OUTSIDE, formerly=("no_influence",),
              doc="what points no face reaches do"),
        Param("exclusive", "flag", False, check=_as_flag, doc="bind each point to its nearest face only"),
    )

    def __init__(self, vertices, faces, radius, exponent: float = 1.0, falloff="smooth",
                 frame: str = "affine", outside: str = "identity", exclusive: bool = False):
        offsets, corners = _flat(faces)
        _check_range(corners, vertices.shape[0])
        _check_topology(offsets, corners)
        self.radius, self.exponent, self.falloff = radius, exponent, falloff
        self.frame, self.outside, self.exclusive = frame, outside, exclusive
        vertices.flags.writeable = False              # a fresh array from the check: frozen in place
        self._rest = vertices
        self._faces = faces
        self._offsets, self._corners = offsets, corners
        self._rings = _Rings(offsets, corners)
        self._scale = float(np.linalg.norm(np.ptp(vertices[corners], axis=0)))
        self._min_area = DEGENERATE_AREA * self._scale ** 2
        transforms, flags = _frames(vertices, self._rings, self.frame, self._min_area)
        self._check_faces(flags, "faces")
        self._origins = np.ascontiguousarray(transforms[:, :, 0])
        self._inverses = np.ascontiguousarray(np.linalg.inv(transforms[:, :, 1:]))
        self._triangles, self._triangle_face = _fan(offsets, corners)

    @staticmethod
    def _check_faces(flags, name):
        for flag, problem in ((1, "has zero area" if name == "faces" else "is collapsed to zero area by `pose`"),
                              (2, "has a degenerate frame (its first Fourier mode does not span the face plane)")):
            bad = np.flatnonzero(flags == flag)
            if bad.size:
                raise DegenerateError(f"`{name}`: face {int(bad[0])} {problem} ({bad.size} such faces)")

    # -- public properties ------------------------------------------------
    @property
    def rest(self) -> np.ndarray:
        """The rest control vertices ``R``, ``(n_vertices, 3)``."""
        return self._rest

    @property
    def faces(self):
        """The control faces as given: an ``(m, k)`` array, or a tuple of index arrays."""
        return self._faces

    @property
    def n_faces(self) -> int:
        """Number of control elements (faces)."""
        return int(self._offsets.size - 1)

    @property
    def control_edges(self) -> np.ndarray:
        """Unique edges of the control mesh, ``(E, 2)`` (drawn by `lattices.viz`)."""
        return _edges(self._offsets, self._corners)[0]

    @property
    def mean_edge_length(self) -> float:
        """Mean length of the control mesh's edges (a scale for ``radius``)."""
        edges = self.control_edges
        return float(np.linalg.norm(self._rest[edges[:, 0]] - self._rest[edges[:, 1]], axis=1).mean())

    # -- builders -----------------------------------------------------------
    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, **options) -> "Wrap":
        """A wrap whose control mesh is the surface of the padded box of ``points``, in quads.

        A box needs nothing but the points, so the same wrap comes from a
        point cloud, a mesh or its vertices; a control mesh that follows a
        skin is `from_mesh`'s (a decimated copy of the surface), which a
        bare point set cannot give.  Each axis of the box is split into
        cells in proportion to its length (at least one), as many as make
        the number of control vertices nearest ``controls``.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            The points to enclose (a mesh's vertices).
        controls : int, optional
            About how many control vertices; default
            `lattices.glossary.DEFAULT_CONTROLS` (64: 56 on a cube, 3 x 3
            quads a side); at least the box's 8 corners.
        padding : float
            The margin on each side, a fraction of the largest extent.
        **options
            The other `Wrap` parameters.  ``radius`` defaults to half the
            box's diagonal: every point of the box is then reached, by its
            nearest faces most.

        Examples
        --------
        >>> import numpy as np, lattices
        >>> points = np.random.default_rng(0).uniform(-1, 1, (100, 3))
        >>> wrap = lattices.Wrap.around(points)
        >>> len(wrap.rest), wrap.n_faces, bool(wrap.bind(points).inside.all())
        (56, 54, True)
        """
        points = as_point_source(points, "points", dim=3).points
        _, low, extent = padded_box(points, padding)
        target = DEFAULT_CONTROLS if controls is None else controls
        try:
            target = as_positive(target, "controls")
        except InputError:
            raise InputError(f"`controls` must be a number of control vertices >= 8, got {controls!r}") from None
        if target < 8:
            raise InputError(f"`controls` must be at least 8 (the corners of the box), got {controls!r}")
        vertices, faces = _box_surface(low, low + extent, _box_cells(extent, target))
        options.setdefault("radius", 0.5 * float(np.linalg.norm(extent)))
        return cls(vertices, faces, **options)

    @classmethod
    def from_mesh(cls, mesh, target_faces: int, radius=None, **options) -> "Wrap":
        """A wrap whose control mesh is ``mesh`` decimated to about ``target_faces`` triangles.

        Decimation is pymeshlab's quadric edge collapse (Garland & Heckbert
        1997) with topology, boundaries and normals preserved, followed by
        removal of null faces and unreferenced vertices.

        Parameters
        ----------
        mesh : Mesh, (vertices, faces) or pyvista mesh
            The skin geometry.
        target_faces : int
            Faces of the control mesh (at least 4, fewer than the mesh has).
        radius : float or "auto", optional
            Default: twice the mean edge length of the control mesh.
        **options
            The other `Wrap` parameters.

        Examples
        --------
        >>> import lattices
        >>> bunny = lattices.data.load("bunny_coarse")
        >>> wrap = lattices.Wrap.from_mesh(bunny, 200)
        >>> 150 <= wrap.n_faces <= 200
        True
        """
        import pymeshlab

        mesh = Mesh.coerce(mesh)
        if isinstance(target_faces, (bool, np.bool_)) or not isinstance(target_faces, (int, np.integer)) \
                or not 4 <= target_faces < mesh.n_faces:
            raise InputError(f"`target_faces` must be an integer from 4 to {mesh.n_faces - 1} (the mesh has "
                             f"{mesh.n_faces} faces), got {target_faces!r}")
        meshes = pymeshlab.MeshSet()
        meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=np.array(mesh.vertices),
                                       face_matrix=np.array(mesh.faces, dtype=np.int32)))
        meshes.meshing_decimation_quadric_edge_collapse(targetfacenum=int(target_faces), preservetopology=True,
                                                        preserveboundary=True, preservenormal=True,
                                                        qualitythr=0.3, optimalplacement=True)
        meshes.meshing_remove_null_faces()
        meshes.meshing_remove_unreferenced_vertices()
        coarse = meshes.current_mesh()
        vertices, faces = np.asarray(coarse.vertex_matrix(), np.float64), np.asarray(coarse.face_matrix(), np.int64)
        if radius is None:
            probe = cls(vertices, faces, radius=1.0)
            radius = 2.0 * probe.mean_edge_length
        return cls(vertices, faces, radius, **options)

    # -- bind -------------------------------------------------------------
    def _nearest(self, points):
        """Distance to and index of the nearest face of every point (libigl's AABB tree)."""
        import igl

        tree = igl.AABB()
        tree.init(self._rest, self._triangles)
        distance = np.empty(points.shape[0])
        face = np.empty(points.shape[0], dtype=np.int64)
        for part in chunks(points.shape[0], BIND_CHUNK):
            squared, triangle, _ = tree.squared_distance(self._rest, self._triangles, points[part])
            distance[part] = np.sqrt(squared)
            face[part] = self._triangle_face[triangle]
        return distance, face

    def _grid(self, radius):
        """A uniform grid of the faces' bounding boxes grown by ``radius``: (origin, cell, dims, starts, entries, boxes).

        The cell is sized in units of the grid's largest span ``size``, where
        every box lies in ``[0, 1]^3``: it starts at half the median box (at
        least ``1 / GRID_CELLS``, below which the cells cannot fit) and grows
        by `GRID_GROWTH` until the grid has at most `GRID_CELLS` cells and
        `GRID_ENTRIES` entries per face.  A cell of 1 (one cell, at most 8
        entries per face) meets both, so at most ``log(GRID_CELLS) /
        log(GRID_GROWTH)`` steps are taken: the loop is bounded by that count,
        not by a test on values that could overflow.
        """
        ring = self._rest[self._corners]
        low = np.minimum.reduceat(ring, self._rings.starts, axis=0) - radius
        high = np.maximum.reduceat(ring, self._rings.starts, axis=0) + radius
        origin = low.min(axis=0)
        size = float((high.max(axis=0) - origin).max())
        if not np.isfinite(size) or not size > 0:
            raise InputError(f"`radius` {radius!r} and the control mesh give a bind grid of span {size}: "
                             f"it must be finite and positive")
        unit_low, unit_high = (low - origin) / size, (high - origin) / size
        span = unit_high.max(axis=0)
        cell = max(float(np.median((unit_high - unit_low).max(axis=1))) / 2, 1.0 / GRID_CELLS)
        for _ in range(int(np.ceil(np.log(GRID_CELLS) / np.log(GRID_GROWTH))) + 1):
            dims = np.maximum(1, np.ceil(span / cell)).astype(np.int64)
            covered = np.prod(np.floor(unit_high / cell) - np.floor(unit_low / cell) + 1, axis=1)
            if np.prod(dims) <= GRID_CELLS and covered.sum() <= GRID_ENTRIES * self.n_faces:
                break
            cell = min(1.0, cell * GRID_GROWTH)
        else:
            cell, dims = 1.0, np.ones(3, dtype=np.int64)
        cell *= size
        starts = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
        grid_fill(low, high, origin, cell, dims, starts, np.zeros(0, dtype=np.int64))
        np.cumsum(starts, out=starts)
        entries = np.empty(int(starts[-1]), dtype=np.int64)
        grid_fill(low, high, origin, cell, dims, starts, entries)
        return origin, cell, dims, starts, entries, low, high

    def _candidates(self, points, grid):
        """Every (point, face) pair whose grown face box holds the point: sorted by point, then face."""
        offsets = np.zeros(points.shape[0] + 1, dtype=np.int64)
        empty = np.zeros(0, dtype=np.int64)
        grid_candidates(points, *grid, offsets, empty)
        np.cumsum(offsets, out=offsets)
        face = np.empty(int(offsets[-1]), dtype=np.int64)
        grid_candidates(points, *grid, offsets, face)
        point = np.repeat(np.arange(points.shape[0]), np.diff(offsets))
        return point, face

    def _weights(self, point, distance, radius):
        """Normalised weights of pairs sorted by point; pairs of zero influence dropped (and the kept mask)."""
        influence = falloff_weights(self.falloff, distance, radius)
        keep = influence > 0
        point, influence = point[keep], influence[keep]
        if point.size == 0:
            return keep, influence
        starts = np.flatnonzero(np.r_[True, point[1:] != point[:-1]])
        row = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, point.size]))
        # Dividing by the row's largest influence first keeps large exponents from underflowing.
        weight = (influence / np.maximum.reduceat(influence, starts)[row]) ** self.exponent
        return keep, weight / np.add.reduceat(weight, starts)[row]

    def _within(self, chunk, radius, grid):
        """Pairs (point, face, weight) of the faces within ``radius`` of the points of ``chunk``."""
        point, face = self._candidates(chunk, grid)
        distance = np.empty(point.size)
        pair_distances(chunk, point, face, self._rest, self._offsets, self._corners, distance)
        keep, weight = self._weights(point, distance, radius)
        return point[keep], face[keep], weight

    def _bind(self, points):
        n = points.shape[0]
        nearest = nearest_face = None
        if self.radius == "auto" or self.exclusive:
            nearest, nearest_face = self._nearest(points)
        if self.radius == "auto":
            radius = float(nearest.max()) * (1.0 + AUTO_MARGIN) + 1e-12 * self._scale
            if not radius <= MAX_RADIUS:
                row = int(np.argmax(nearest))
                raise InputError(f"`points` row {row} {points[row].tolist()} is too far from the control mesh for "
                                 f'radius="auto" (its distance must be at most {MAX_RADIUS:.4g})')
        else:
            radius = self.radius
        grid = None if self.exclusive else self._grid(radius)

        def bind_chunk(part):
            chunk = points[part]
            if self.exclusive:
                point = np.flatnonzero(nearest[part] < radius)
                face, weight = nearest_face[part][point], np.ones(point.size)
            else:
                point, face, weight = self._within(chunk, radius, grid)
            hit = np.zeros(chunk.shape[0], dtype=bool)
            hit[point] = True
            if self.outside == "nearest" and not hit.all():
                missing = np.flatnonzero(~hit)
                closest = (nearest_face[part][missing] if nearest_face is not None
                           else self._nearest(chunk[missing])[1])
                point = np.concatenate([point, missing])
                face = np.concatenate([face, closest])
                weight = np.concatenate([weight, np.ones(missing.size)])
                order = np.argsort(point, kind="stable")
                point, face, weight = point[order], face[order], weight[order]
            block = np.empty((point.size, 4))
            pair_coefficients(chunk, point, face, weight, self._origins, self._inverses, block)
            return np.bincount(point, minlength=chunk.shape[0]), face.astype(np.int32), block, hit

        # Chunks of a fixed size on threads (the kernels release the GIL), joined in order: a
        # point's pairs depend on that point alone, so the bits depend on neither.
        parts = thread_map(bind_chunk, chunks(n, BIND_CHUNK))
        counts = np.concatenate([part[0] for part in parts])
        reached = np.concatenate([part[3] for part in parts])
        faces, coefficients = [part[1] for part in parts], [part[2] for part in parts]
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        meta = {"radius": radius, "unreached": int(n - reached.sum()), "faces_per_point": float(offsets[-1] / n),
                "frame": self.frame}
        return self._binding(points, counts > 0, meta=meta, arrays={
            "offsets": offsets, "face": np.concatenate(faces), "coefficients": np.concatenate(coefficients),
            "reached": reached})

    # -- deform -----------------------------------------------------------
    def _deform(self, binding, pose):
        transforms, flags = _frames(pose, self._rings, self.frame, self._min_area)
        self._check_faces(flags, "pose")
        points, offsets = binding.points, binding.offsets
        face, coefficients = np.ascontiguousarray(binding.face), np.ascontiguousarray(binding.coefficients)
        out = np.empty_like(points)

        def run(rows):
            wrap_deform(points[rows], offsets[rows.start:rows.stop + 1], face, coefficients, transforms, out[rows])

        # Chunks of a fixed number of points on threads, each writing its own rows.
        thread_map(run, chunks(points.shape[0], kernels.ROWS))
        return out


# -- box control meshes -------------------------------------------------------
def _box_vertex_count(cells) -> int:
    """Vertices on the surface of a box of ``cells`` (each >= 1) cells per axis."""
    a, b, c = (int(n) for n in cells)
    return (a + 1) * (b + 1) * (c + 1) - (a - 1) * (b - 1) * (c - 1)


def _box_cells(extent, target: float) -> tuple[int, int, int]:
    """Cells per axis in proportion to ``extent`` whose surface vertices are nearest ``target``."""
    ratio = extent / extent.max()
    best, best_gap = (1, 1, 1), abs(8 - target)
    for scale in range(2, int(np.ceil(np.sqrt(target))) + 2):
        cells = tuple(max(1, int(round(scale * r))) for r in ratio)
        gap = abs(_box_vertex_count(cells) - target)
        if gap < best_gap:
            best, best_gap = cells, gap
    return best


def _box_surface(low, high, cells):
    """The surface of the box ``[low, high]`` with ``cells[k]`` cells along axis ``k``: vertices and outward quads."""
    axes = [np.linspace(low[k], high[k], cells[k] + 1) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    on_surface = np.zeros(grid.shape[:3], dtype=bool)
    for k in range(3):
        side = [slice(None)] * 3
        for end in (0, -1):
            side[k] = end
            on_surface[tuple(side)] = True
    number = np.full(grid.shape[:3], -1, dtype=np.int64)
    number[on_surface] = np.arange(int(on_surface.sum()))
    faces = []
    for k in range(3):
        u, v = (k + 1) % 3, (k + 2) % 3                  # e_u x e_v = e_k: counter-clockwise seen from +e_k
        for end, outward in ((0, False), (-1, True)):
            index = [slice(None)] * 3
            index[k] = end
            plane = number[tuple(index)]                 # axes (u, v) in increasing axis order
            if u > v:
                plane = plane.T
            quads = np.stack([plane[:-1, :-1], plane[1:, :-1], plane[1:, 1:], plane[:-1, 1:]], axis=-1).reshape(-1, 4)
            faces.append(quads if outward else quads[:, ::-1])
    return grid[on_surface], np.concatenate(faces)


# -- stitching --------------------------------------------------------------
def _as_control_mesh(mesh, index):
    if isinstance(mesh, Mesh):
        return np.array(mesh.vertices), mesh.faces
    if isinstance(mesh, Wrap):
        return np.array(mesh.rest), mesh.faces
    if isinstance(mesh, tuple) and len(mesh) == 2:
        vertices = as_array(mesh[0], f"meshes[{index}] vertices", shape=(None, 3))
        return vertices, mesh[1]
    raise InputError(f"`meshes[{index}]` must be a (vertices, faces) pair, a Mesh or a Wrap, got {type(mesh).__name__}")


def stitch(meshes, tolerance: float):
    """Weld control meshes along their coincident boundaries into one mesh.

    Boundary vertices (on an edge used by one face) of different meshes that
    lie within ``tolerance`` of each other become one vertex, at the mean of
    their positions, so that the stitched wrap drives both sides of a seam by
    the same vertices and the seam cannot crack.  Interior vertices are never
    welded.

    Parameters
    ----------
    meshes : sequence of (vertices, faces), Mesh or Wrap
        The control meshes; faces may be triangles, quads or polygons.
    tolerance : float
        Largest distance between vertices that are welded (``>= 0``).

    Returns
    -------
    vertices : (n, 3) float
        The welded vertices: those of the first mesh first, in order.
    faces : (m, k) int or tuple of int arrays
        All faces, re-indexed (an array when all have the same size).

    Raises
    ------
    DegenerateError
        If ``tolerance`` welds two vertices of one mesh (it is larger than a
        boundary edge).

    Examples
    --------
    >>> import numpy as np
    >>> left = (np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float), [[0, 1, 2, 3]])
    >>> right = (left[0] + [1, 0, 0], [[0, 1, 2, 3]])
    >>> vertices, faces = stitch([left, right], tolerance=1e-9)
    >>> len(vertices), faces.tolist()
    (6, [[0, 1, 2, 3], [1, 4, 5, 2]])
    """
    tolerance = as_positive(tolerance, "tolerance", allow_zero=True)
    if isinstance(meshes, (Mesh, Wrap)) or not isinstance(meshes, Sequence) or len(meshes) == 0:
        raise InputError(f"`meshes` must be a non-empty sequence of control meshes, got {type(meshes).__name__}")
    vertex_parts, polygons, owners, boundary = [], [], [], []
    base = 0
    for index, mesh in enumerate(meshes):
        vertices, faces = _as_control_mesh(mesh, index)
        offsets, corners, _ = _polygons(faces, vertices.shape[0])
        edges, uses = _edges(offsets, corners)
        on_boundary = np.zeros(vertices.shape[0], dtype=bool)
        on_boundary[edges[uses == 1].ravel()] = True
        vertex_parts.append(vertices)
        owners.append(np.full(vertices.shape[0], index))
        boundary.append(on_boundary)
        polygons += [corners[offsets[f]:offsets[f + 1]] + base for f in range(offsets.size - 1)]
        base += vertices.shape[0]
    vertices, owner, boundary = np.vstack(vertex_parts), np.concatenate(owners), np.concatenate(boundary)
    seam = np.flatnonzero(boundary)
    pairs = cKDTree(vertices[seam]).query_pairs(tolerance, output_type="ndarray")
    pairs = seam[pairs] if pairs.size else np.zeros((0, 2), dtype=np.int64)
    same = owner[pairs[:, 0]] == owner[pairs[:, 1]]
    if same.any():
        a, b = pairs[np.flatnonzero(same)[0]]
        start = np.flatnonzero(owner == owner[a])[0]
        raise DegenerateError(f"`tolerance` = {tolerance} welds vertices {a - start} and {b - start} of "
                              f"mesh {owner[a]}; use a smaller one")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(vertices),) * 2)
    _, label = connected_components(graph, directed=False)
    # Renumber clusters by their first vertex, so the first mesh keeps its numbering.
    first = np.full(label.max() + 1, len(vertices))
    np.minimum.at(first, label, np.arange(len(vertices)))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    new = rank[label]
    welded = np.zeros((order.size, 3))
    np.add.at(welded, new, vertices)
    welded /= np.bincount(new, minlength=order.size)[:, None]
    faces = [new[p] for p in polygons]
    for index, face in enumerate(faces):
        if np.unique(face).size != face.size:
            raise DegenerateError(f"`tolerance` = {tolerance} collapses stitched face {index}; use a smaller one")
    if len({f.size for f in faces}) == 1:
        return welded, np.stack(faces)
    return welded, tuple(faces)
