"""Cage deformers: a closed triangle cage moves what it encloses by generalised barycentric coordinates.

A point ``x`` gets coordinates ``lambda_i(x)`` with respect to the cage
vertices ``v_i``, partition of unity and linear precision (``sum lambda_i v_i
= x``); a posed cage moves it to ``sum lambda_i v'_i``, which in displacement
form is ``x + W @ (pose - rest)`` with ``W_xi = lambda_i(x)``.

**Mean value coordinates** (Ju, Schaefer & Warren 2005).  The weight of
vertex ``i`` is the integral over the cage of its hat function ``phi_i``
against the signed solid angle seen from ``x``, divided by the distance:
``w_i = int_S phi_i(y) / |y - x| dsigma_x(y)`` and ``lambda = w / sum w``.
On a triangle ``T`` with outward unit normal ``n`` and ``x`` at height ``t =
(v_0 - x) . n`` below its plane, ``dsigma = t / |y - x|^3 dA``, so::

    w_i^T = t int_T b_i(y) / (|y - p|^2 + t^2)^2 dA

with ``p`` the foot of ``x`` on the plane and ``b_i`` the barycentric
coordinates on ``T``.  Writing ``b_i(y) = b_i(p) + grad b_i . (y - p)``
leaves two integrals, ``J0 = int_T dA / (r^2 + t^2)^2`` and ``J1 = int_T (y -
p) / (r^2 + t^2)^2 dA`` (``r = |y - p|``), which the divergence theorem in the
plane turns into sums over the edges ``e`` (inward distance ``rho_e`` of ``p``
to the edge's line, arc length ``s`` from the foot of ``p`` on it, outward
normal ``nu_e``, ``c_e^2 = rho_e^2 + t^2``)::

    J1 = -1/2 sum_e nu_e A_e,          A_e = int_e ds / (c_e^2 + s^2)
    J0 = 1 / (2 t^2) sum_e rho_e A_e                 (p in T, or within |t| of it)
    J0 = -1/2 sum_e rho_e int_e ds / ((rho_e^2 + s^2)(c_e^2 + s^2))   (otherwise)

The second form of ``J0`` (from the potential ``-1 / (2 r^2 (r^2 + t^2))``,
singular at ``p``) is used where the first would cancel: for ``p`` outside
``T``, the first form's edge terms sum to zero as ``t -> 0``.  Every integral
is an arctangent difference taken in closed form (`_rho_e`), so each
triangle's ``w^T`` is accurate to round-off relative to the largest weight
whatever the point's height over its plane.  The paper's spherical-triangle
form (angles ``theta_i``, cosines ``c_i`` of the dihedral angles, ``s_i =
sqrt(1 - c_i^2)``) cancels in ``1 - c_i^2`` and ``theta_i - c theta - c
theta`` as ``x`` approaches a triangle's plane, and needs thresholds that
snap nearby points onto faces and drop nearly coplanar triangles; this form
needs neither (Floater, Kos & Reimers 2005 give the weights as the same
surface integral).

A point within `ON_CAGE` times the cage's extent of a cage triangle takes
its barycentric coordinates on that triangle (an edge or vertex the same from
every triangle it lies on); no other threshold enters the formulas.  Linear
precision and partition of unity then hold to round-off (a few ``1e-14`` of
the extent measured) everywhere near the cage: inside, on and near faces,
edges and vertices, and outside along the faces' extended planes.  Far
outside, the weights grow like the distance ``d`` and cancel: the error of
``lambda . V`` grows like ``(d / L)^3`` at distance ``d`` from a cage of
extent ``L``: about ``1e-15 (d / L)^3 L`` measured (``1e-10 L`` at ``d = 50
L``).  A point whose coordinates miss linear precision or partition of unity
by more than `FAR_RESIDUAL` (``1e-6`` of ``L``, about ``1e3 L`` away) is
refused with an `InputError` rather than given noise.  Mean value coordinates are smooth
(C-infinity away from the cage, C0 across it), defined everywhere including
outside the cage, but not positive: they go negative in concave cages and
outside.

**Harmonic coordinates** (Joshi, Meyer, DeRose, Green & Sanocki 2007):
``lambda_i`` solves Laplace's equation inside the cage with the piecewise
linear hat function of ``v_i`` on the cage.  The interior is
tetrahedralised (pytetwild), the tet mesh's boundary nodes snapped onto the
cage, one sparse Laplace (cotangent, i.e. linear finite element) solve per
cage vertex gives ``lambda_i`` at the nodes, and points interpolate them
barycentrically in their tetrahedron.  They are non-negative (to the
discretisation error: see `lattices.geometry.harmonic`) and local (interior
distance: a concavity shields the far side), but only defined inside the
cage: points outside stay where they are (``inside`` False).

References
----------
.. [1] T. Ju, S. Schaefer and J. Warren, "Mean value coordinates for closed
   triangular meshes", ACM Trans. Graph. 24(3) (SIGGRAPH 2005), 561-566.
.. [2] P. Joshi, M. Meyer, T. DeRose, B. Green and T. Sanocki, "Harmonic
   coordinates for character articulation", ACM Trans. Graph. 26(3)
   (SIGGRAPH 2007).
.. [3] M. S. Floater, G. Kos and M. Reimers, "Mean value coordinates in 3D",
   Computer Aided Geometric Design 22(7) (2005), 623-631.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from .._kernels import cages as kernels
from .._kernels.cages import ON_CAGE, UNDERFLOW, mean_value_rows
from ..core import CHUNK, DenseLinearBinding, LinearDeformer, chunks
from ..declared import Declared, Param
from ..errors import MAX_ELEMENTS, DegenerateError, InputError, as_array, as_points, as_positive
from ..geometry.mesh import Mesh
from ..geometry.harmonic import HarmonicCoordinates  # (imported here so rig files can name it)
from ..geometry.points import as_point_source, padded_box
from ..glossary import DEFAULT_CONTROLS
from ..threads import thread_map

__all__ = ["Cage", "mean_value_coordinates", "check_cage", "COORDINATES"]

COORDINATES = ("mean_value", "harmonic")
#: Linear precision or partition of unity missed by more than this (relative to the extent): the point is
#: too far from the cage for mean value coordinates in double precision (about 1e3 extents), refused.
FAR_RESIDUAL = 1e-6
#: Smallest harmonic ``resolution``: its ``resolution^-3`` tets times 4 corners stay within `MAX_ELEMENTS`.
MIN_RESOLUTION = float(np.cbrt(4.0 / MAX_ELEMENTS))


def check_cage(vertices, faces, name: str = "cage") -> Mesh:
    """Validate a cage: a closed, consistently oriented triangle mesh without degenerate faces.

    Every directed edge ``(a, b)`` must occur once, and its reverse ``(b, a)``
    once (a closed, oriented 2-manifold); every triangle must have non-zero
    area; every vertex must be used.

    Returns
    -------
    Mesh
    """
    mesh = Mesh(vertices, faces) if faces is not None else Mesh.coerce(vertices, name)
    if mesh.n_faces < 4:
        raise DegenerateError(f"`{name}` must be a closed triangle mesh; it has {mesh.n_faces} faces")
    faces = mesh.faces
    corners = mesh.vertices[faces]
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    scale = float(np.ptp(mesh.vertices, axis=0).max())
    if np.any(area <= 1e-14 * scale * scale):
        bad = int(np.flatnonzero(area <= 1e-14 * scale * scale)[0])
        raise DegenerateError(f"`{name}` face {bad} {faces[bad].tolist()} has zero area")
    unused = np.setdiff1d(np.arange(mesh.n_vertices), faces.ravel())
    if unused.size:
        raise DegenerateError(f"`{name}` vertex {int(unused[0])} is not used by any face ({unused.size} unused)")
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = directed[:, 0] * mesh.n_vertices + directed[:, 1]
    unique, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        a, b = divmod(int(unique[counts > 1][0]), mesh.n_vertices)
        raise DegenerateError(f"`{name}` edge ({a}, {b}) is used twice in the same direction: "
                              f"the faces are not consistently oriented (or not manifold)")
    reverse = directed[:, 1] * mesh.n_vertices + directed[:, 0]
    missing = ~np.isin(reverse, unique)
    if missing.any():
        a, b = directed[np.flatnonzero(missing)[0]]
        raise DegenerateError(f"`{name}` is not closed: edge ({int(a)}, {int(b)}) has only one face")
    return mesh


def mean_value_coordinates(points, vertices, faces) -> np.ndarray:
    """Mean value coordinates of points with respect to a closed triangle cage.

    Parameters
    ----------
    points : (n, 3) float
    vertices : (nv, 3) float
        Cage vertices.
    faces : (m, 3) int
        Cage triangles, closed and consistently oriented (either way round).

    Returns
    -------
    (n, nv) float
        Rows sum to 1 and reproduce the points (``lambda @ vertices = points``) to round-off near
        the cage, on and near its faces and their planes included; far outside the error grows like
        ``(d / L)^3``, about ``1e-15 (d / L)^3 L`` at distance ``d`` from a cage of extent ``L``
        (module notes).  A point
        within `ON_CAGE` times ``L`` of a triangle takes its barycentric coordinates there.

    Raises
    ------
    InputError
        A point so far from the cage (beyond about 1e3 extents) that its coordinates would miss linear
        precision or partition of unity by more than `FAR_RESIDUAL` of the extent.

    References
    ----------
    Ju, Schaefer & Warren 2005; Floater, Kos & Reimers 2005 (module notes).

    Examples
    --------
    >>> import numpy as np
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> lam = mean_value_coordinates([[0.1, 0.2, 0.3]], v, f)
    >>> lam.round(12).tolist()                      # in a tetrahedron: barycentric
    [[0.4, 0.1, 0.2, 0.3]]
    """
    cage = check_cage(vertices, faces)
    points = as_points(points, "points", dim=3)
    return _mvc(points, cage)


def _triangle_frames(cage: Mesh) -> tuple[np.ndarray, np.ndarray, float]:
    """Each triangle's frame and its edges in its plane, lengths in units of the cage's extent.

    Returns ``frames (F, 12)``: the triangle's first corner, in-plane unit axes ``e1`` (along its first
    edge) and ``e2``, and unit normal ``n = e1 x e2`` (the face's orientation); ``geometry (F, 3, 6)``:
    per edge ``k`` (from corner ``k + 1`` to ``k + 2``, opposite corner ``k``) its start in ``(e1, e2)``
    coordinates (2), unit direction (2), length, and ``length / (2 area)`` (``b_k = rho_k`` times that);
    and the extent.
    """
    scale = float(np.ptp(cage.vertices, axis=0).max())
    corners = cage.vertices[cage.faces] / scale                                    # (F, 3, 3)
    first = corners[:, 1] - corners[:, 0]
    e1 = first / np.linalg.norm(first, axis=1, keepdims=True)
    normal = np.cross(first, corners[:, 2] - corners[:, 0])
    area = 0.5 * np.linalg.norm(normal, axis=1)
    normal /= 2.0 * area[:, None]
    e2 = np.cross(normal, e1)
    relative = corners - corners[:, :1]
    plane = np.stack([np.einsum("fij,fj->fi", relative, e1), np.einsum("fij,fj->fi", relative, e2)], axis=-1)
    start = plane[:, [1, 2, 0]]                                                    # edge k runs k+1 -> k+2
    along = plane[:, [2, 0, 1]] - start
    length = np.linalg.norm(along, axis=-1)
    geometry = np.concatenate([start, along / length[..., None], length[..., None],
                               (length / (2.0 * area[:, None]))[..., None]], axis=-1)
    frames = np.concatenate([cage.vertices[cage.faces[:, 0]], e1, e2, normal], axis=1)
    return np.ascontiguousarray(frames), np.ascontiguousarray(geometry), scale


def _mvc(points: np.ndarray, cage: Mesh, first_row: int = 0) -> np.ndarray:
    """`mean_value_coordinates` of checked points (``first_row``: the index of ``points[0]``, for messages)."""
    frames, geometry, scale = _triangle_frames(cage)
    faces = np.ascontiguousarray(cage.faces, dtype=np.int64)
    points = np.ascontiguousarray(points)
    out = np.empty((points.shape[0], cage.n_vertices))

    def run(rows):
        mean_value_rows(points[rows], frames, geometry, faces, 1.0 / scale, out[rows])

    # Rows in chunks of a fixed size on threads (the kernel releases the GIL), each writing its own rows.
    thread_map(run, chunks(points.shape[0], kernels.ROWS))
    # Far outside, the weights cancel (module notes): past about 1e3 extents the coordinates would miss
    # linear precision by more than FAR_RESIDUAL, and past that they are noise (or overflow); refuse them.
    with np.errstate(invalid="ignore", over="ignore"):
        residual = np.maximum(np.abs(out @ cage.vertices - points).max(axis=1) / scale, np.abs(out.sum(axis=1) - 1))
    bad = ~(residual <= FAR_RESIDUAL)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        distance = float(np.linalg.norm(points[row] - cage.vertices.mean(axis=0))) / scale
        raise InputError(f"`points` row {first_row + row} {points[row].tolist()} is too far from the cage "
                         f"({distance:.3g} extents) for mean value coordinates in double precision: they would "
                         f"miss linear precision by {residual[row]:.3g} of the extent (more than {FAR_RESIDUAL:g})")
    return out


def _as_vertices(value, name):
    return as_array(value, name, shape=(None, 3))


def _as_triangles(value, name):
    return as_array(value, name, shape=(None, 3), dtype=np.int64)


def _as_resolution(value, name):
    """A fraction in (0, 1)."""
    resolution = as_positive(value, name)
    if not resolution < 1:
        raise InputError(f"`{name}` must be in (0, 1), got {value!r}")
    return resolution


def _as_tet_mesh(value, name):
    """An earlier solution (`HarmonicCoordinates`, kept as it is) or a ``(vertices (N, 3), cells (T, 4))`` pair."""
    if isinstance(value, HarmonicCoordinates):
        return value
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise InputError(f"`{name}` must be a HarmonicCoordinates or a (vertices, cells) pair, "
                         f"got {type(value).__name__}")
    return (as_array(value[0], f"{name} vertices", shape=(None, 3)),
            as_array(value[1], f"{name} cells", shape=(None, 4), dtype=np.int64))


class Cage(LinearDeformer):
    """A closed triangle cage that deforms space by mean value or harmonic coordinates.

    ``F(x) = x + sum_i lambda_i(x) (v'_i - v_i)``: the pose is the moved cage
    vertices.  Both coordinates have partition of unity and linear precision,
    so the rest pose is the identity and affine poses are exact.

    Parameters
    ----------
    vertices : (nv, 3) float
        Cage vertices at rest.
    faces : (m, 3) int
        Cage triangles: closed, consistently oriented, non-degenerate.
    coordinates : {"mean_value", "harmonic"}
        ``"mean_value"``: closed form, defined everywhere, smooth, can be
        negative (concave cages, outside).  ``"harmonic"``: numerical,
        non-negative and local, defined inside the cage only; points outside
        are left unchanged.
    resolution : float
        Harmonic only: tet edge length as a fraction of the cage's bounding-box
        diagonal (pytetwild's ``edge_length_fac``), at least `MIN_RESOLUTION`.
    tet_mesh : ((N, 3) float, (T, 4) int) or HarmonicCoordinates, optional
        Harmonic only: the interior's tet mesh to use (for example
        ``cage.tet_mesh.vertices, cage.tet_mesh.cells`` of an earlier cage).
        pytetwild is not deterministic, so two harmonic cages built from the
        same cage differ slightly unless they share a tet mesh.  A
        `HarmonicCoordinates` (``cage.tet_mesh`` of an earlier cage with the
        same vertices and faces) is used as it is, without a solve: the cage
        is then bit-identical to that one (how `to_params` and rig files
        rebuild it).

    Notes
    -----
    Harmonic coordinates exist inside the tet mesh only: a point outside it
    (outside the cage, or in the thin gaps the tet mesh leaves along convex
    cage edges) has ``inside`` False and stays where it is, so the map is
    discontinuous across the cage.  Mean value coordinates extend smoothly
    outside the cage.

    References
    ----------
    Ju, Schaefer & Warren 2005; Joshi et al. 2007 (module notes).

    Examples
    --------
    >>> import numpy as np
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> cage = Cage(v, f)
    >>> cage([[0.1, 0.2, 0.3]], v * 2).round(12).tolist()      # a scaled cage scales its interior
    [[0.2, 0.4, 0.6]]
    """

    parameters = (
        Param("vertices", "points", check=_as_vertices, doc="the cage vertices at rest"),
        Param("faces", "indices", check=_as_triangles, doc="the cage triangles"),
        Param("coordinates", "choice", "mean_value", choices=COORDINATES,
              formerly_choices={"mean-value": "mean_value"}, doc="mean value or harmonic coordinates"),
        Param("resolution", "fraction", 0.05, check=_as_resolution,
              doc="harmonic: the tet edge length, a fraction of the bounding-box diagonal"),
        Param("tet_mesh", "object", None, check=_as_tet_mesh,
              doc="harmonic: a tet mesh of the interior or an earlier solution"),
    )

    def __init__(self, vertices, faces, coordinates: str = "mean_value", resolution: float = 0.05, tet_mesh=None):
        self.coordinates = coordinates
        self._cage = check_cage(vertices, faces)
        self.resolution = resolution
        if self.coordinates == "harmonic" and tet_mesh is None and self.resolution < MIN_RESOLUTION:
            # The mesher's tets number about resolution^-3 (edge length over the box's diagonal):
            # checked from the parameter, before a mesh of that size is started.
            raise InputError(f"`resolution` must be at least {MIN_RESOLUTION:.3g} (about "
                             f"{MIN_RESOLUTION ** -3:.2g} tets; the library builds at most MAX_ELEMENTS = "
                             f"{MAX_ELEMENTS:,} elements), got {resolution!r}")
        if tet_mesh is not None and self.coordinates != "harmonic":
            raise InputError("`tet_mesh` is for coordinates='harmonic' only")
        self._harmonic = self._solve_harmonic(tet_mesh) if self.coordinates == "harmonic" else None

    @property
    def rest(self) -> np.ndarray:
        """The cage vertices at rest, ``(nv, 3)`` (read-only)."""
        return self._cage.vertices

    @property
    def faces(self) -> np.ndarray:
        """The cage triangles, ``(m, 3)``."""
        return self._cage.faces

    @property
    def cage(self) -> Mesh:
        """The rest cage as a `Mesh`."""
        return self._cage

    @property
    def control_edges(self) -> np.ndarray:
        """The cage's edges ``(E, 2)``, for drawing."""
        edges = np.sort(np.concatenate([self.faces[:, [0, 1]], self.faces[:, [1, 2]], self.faces[:, [2, 0]]]), axis=1)
        return np.unique(edges, axis=0)

    # -- the declared model, with the harmonic solution as an argument ----------
    def to_params(self) -> dict:
        """The arguments that rebuild this cage; a harmonic cage's ``tet_mesh`` is its solution.

        fTetWild's meshes differ between runs, so a harmonic cage built
        without a `HarmonicCoordinates` is rebuilt from the one it solved
        (``cage.tet_mesh``): ``Cage.from_params(cage.to_params())`` binds
        and deforms bit for bit as ``cage`` does, without meshing again.
        """
        params = super().to_params()
        if self._harmonic is not None:
            params["tet_mesh"] = self._harmonic
        return params

    def identity_digest(self, pose: bool = False) -> str:
        """The digest of `to_params`: a harmonic cage's fingerprint and equality cover its solution.

        The tet mesh solved is part of what a binding means, and fTetWild's
        meshes differ between runs: two cages built from the same arguments
        are equal only when they solved the same coordinates, and a cage
        rebuilt from `to_params` is equal to the one it came from.
        """
        if self._harmonic is None or self.__dict__["_arguments"]["tet_mesh"] is self._harmonic:
            return super().identity_digest(pose)
        key = ("solution_digest", pose)
        if key not in self._cache:
            rebuilt = object.__new__(type(self))         # the arguments `to_params` gives, digested as declared
            rebuilt.__dict__["_arguments"] = MappingProxyType(self.to_params())
            self._cache[key] = Declared.identity_digest(rebuilt, pose)
        return self._cache[key]

    def _bind(self, points):
        n = points.shape[0]
        if self.coordinates == "harmonic":
            weights, inside = self._harmonic_weights(points)
        else:
            weights, inside = np.empty((self.n_controls, n)), np.ones(n, dtype=bool)
            for rows in chunks(n, CHUNK // 4, label="Cage bind"):
                weights[:, rows] = _mvc(points[rows], self._cage, rows.start).T
        return self._linear_binding(points, inside, arrays={"dense_weights": weights}, cls=DenseLinearBinding)

    def _deform(self, binding, pose):
        return binding.points + binding.displacement(pose - self.rest)

    # -- harmonic coordinates ------------------------------------------------
    def _solve_harmonic(self, tet_mesh):
        from ..geometry.harmonic import harmonic_coordinates
        from ..geometry.tetmesh import check_tets

        if isinstance(tet_mesh, HarmonicCoordinates):       # an earlier solution, checked and used as it is
            if tet_mesh.values.shape[1] != self.n_controls:
                raise InputError(f"`tet_mesh.values` must have one column per cage vertex ({self.n_controls}), "
                                 f"got shape {tet_mesh.values.shape}")
            check_tets(tet_mesh.vertices, tet_mesh.cells, vertices_name="tet_mesh vertices",
                       tets_name="tet_mesh cells")
            return tet_mesh
        return harmonic_coordinates(self._cage.vertices, self._cage.faces, self.resolution, tet_mesh)

    @property
    def tet_mesh(self):
        """Harmonic only: the solution, `HarmonicCoordinates` (tet mesh ``vertices``, ``cells`` and ``values``)."""
        if self._harmonic is None:
            raise InputError("`tet_mesh` exists for coordinates='harmonic' only")
        return self._harmonic

    def _harmonic_weights(self, points):
        from ..geometry.harmonic import interpolate

        return interpolate(self._harmonic, points)

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, **options) -> "Cage":
        """A box cage around the padded box of ``points``.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            The points to enclose (a mesh's vertices).
        controls : int, optional
            About how many cage vertices: a box split ``l`` times a side has
            ``6 l^2 + 2``, and the nearest is built; default
            `lattices.glossary.DEFAULT_CONTROLS` (64: 56 vertices), at least 8.
        padding : float
            The margin on each side, a fraction of the largest extent.
        **options
            The other `Cage` parameters (``coordinates``, ``resolution``).
        """
        import pyvista as pv

        points = as_point_source(points, "points", dim=3).points
        points, low, extent = padded_box(points, padding)
        count = DEFAULT_CONTROLS if controls is None else int(round(as_positive(controls, "controls")))
        if count < 8:
            raise InputError(f"`controls` must be at least 8 (the corners of the box), got {controls!r}")
        # A box split ``level`` times per side has 6 level^2 + 2 vertices.
        level = max(1, int(round(np.sqrt(max(count - 2, 6) / 6.0))))
        high = low + extent
        box = pv.Box(bounds=(low[0], high[0], low[1], high[1], low[2], high[2]), level=level - 1, quads=False).clean()
        cage = Mesh.from_pyvista(box)
        return cls(cage.vertices, _outward(cage.vertices, cage.faces), **options)


def _outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces oriented so that the enclosed volume is positive."""
    corners = vertices[faces]
    volume = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum()
    return faces if volume > 0 else faces[:, ::-1]
