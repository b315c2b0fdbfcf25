"""Cage deformers: a closed triangle cage moves what it encloses by generalised barycentric coordinates.

A point ``x`` gets coordinates ``lambda_i(x)`` with respect to the cage
vertices ``v_i``, partition of unity and linear precision (``sum lambda_i v_i
= x``); a posed cage moves it to ``sum lambda_i v'_i``, which in displacement
form is ``x + W @ (pose - rest)`` with ``W_xi = lambda_i(x)``.

**Mean value coordinates** (Ju, Schaefer & Warren 2005).  The closed form per
triangle: with ``d_i = |v_i - x|``, ``u_i = (v_i - x) / d_i`` and ``theta_i``
the angle between ``u_{i+1}`` and ``u_{i-1}`` (the spherical triangle's edge
opposite ``i``), ``h = (theta_1 + theta_2 + theta_3) / 2``::

    c_i = 2 sin(h) sin(h - theta_i) / (sin theta_{i+1} sin theta_{i-1}) - 1
    s_i = sign(det[u_1, u_2, u_3]) sqrt(1 - c_i^2)
    w_i += (theta_i - c_{i+1} theta_{i-1} - c_{i-1} theta_{i+1}) / (d_i sin theta_{i+1} s_{i-1})

and ``lambda = w / sum w``.  A point on a cage triangle (``pi - h`` below
`ON_FACE`) takes its barycentric coordinates on that triangle, a point on a
vertex that vertex; a triangle coplanar with ``x`` but not containing it
contributes nothing.  The angles are computed as ``2 atan2(|a - b|, |a +
b|)``, accurate for every angle, and ``sin theta = |a - b| |a + b| / 2``.
Mean value coordinates are smooth (C-infinity away from the cage, C0 across
it), defined everywhere including outside the cage, but not positive: they
go negative in concave cages and outside.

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
"""

from __future__ import annotations

import hashlib

import numba as nb
import numpy as np
from numba import prange

from ..backends import padded_box
from ..core import CHUNK, DenseLinearBinding, LinearDeformer, chunks, read_only
from ..errors import DegenerateError, InputError, as_array, as_points, as_positive, check_choice
from ..geometry.mesh import Mesh

__all__ = ["Cage", "mean_value_coordinates", "check_cage", "COORDINATES"]

COORDINATES = ("mean-value", "harmonic")
#: ``pi - h`` below this: the point lies on the triangle (relative, radians).
ON_FACE = 1e-10
#: A point closer than this (times the cage's extent) to a vertex takes that vertex.
ON_VERTEX = 1e-12
#: ``|det[u1, u2, u3]|`` or ``|s_i|`` below this: the triangle is coplanar with the point.
COPLANAR = 1e-14
#: Points per block of the mean-value kernel.
MVC_BLOCK = 64


@nb.njit(cache=True, boundscheck=False)
def _half_angle(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """Sine and cosine of half the angle between unit vectors ``a`` and ``b``: ``|a - b| / 2``, ``|a + b| / 2``."""
    m0, m1, m2 = a0 - b0, a1 - b1, a2 - b2
    p0, p1, p2 = a0 + b0, a1 + b1, a2 + b2
    return 0.5 * np.sqrt(m0 * m0 + m1 * m1 + m2 * m2), 0.5 * np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)


@nb.njit(parallel=True, cache=True, boundscheck=False)
def _mvc_kernel(points, vertices, faces, edges, face_edges, on_vertex, out):  # pragma: no cover - compiled
    """Mean value coordinates of each point (rows of ``out``, ``(n, nv)``).

    ``edges (E, 2)`` are the cage's edges and ``face_edges[f, i]`` the edge of
    face ``f`` opposite its corner ``i``: each edge's angle is computed once per
    point and shared by its two faces.  The half angles' sines and cosines are
    algebraic (`_half_angle`), so ``sin h``, ``cos h`` and ``sin(h - theta_i)``
    follow by the addition formulas and only the angles need ``atan2``.
    """
    n = points.shape[0]
    nv = vertices.shape[0]
    ne = edges.shape[0]
    blocks = (n + MVC_BLOCK - 1) // MVC_BLOCK
    for block in prange(blocks):
        d = np.empty(nv)
        u = np.empty((nv, 3))
        half_sin = np.empty(ne)
        half_cos = np.empty(ne)
        angle = np.empty(ne)
        for p in range(block * MVC_BLOCK, min(n, (block + 1) * MVC_BLOCK)):
            x0, x1, x2 = points[p, 0], points[p, 1], points[p, 2]
            row = out[p]
            row[:] = 0.0
            snapped = -1
            for j in range(nv):
                e0, e1, e2 = vertices[j, 0] - x0, vertices[j, 1] - x1, vertices[j, 2] - x2
                dj = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                d[j] = dj
                if dj < on_vertex:
                    snapped = j
                    break
                u[j, 0], u[j, 1], u[j, 2] = e0 / dj, e1 / dj, e2 / dj
            if snapped >= 0:
                row[snapped] = 1.0
                continue
            for e in range(ne):
                a, b = edges[e, 0], edges[e, 1]
                sa, ca = _half_angle(u[a, 0], u[a, 1], u[a, 2], u[b, 0], u[b, 1], u[b, 2])
                half_sin[e], half_cos[e] = sa, ca
                angle[e] = 2.0 * np.arctan2(sa, ca)
            on_face = False
            for f in range(faces.shape[0]):
                i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
                g0, g1, g2 = face_edges[f, 0], face_edges[f, 1], face_edges[f, 2]
                sa0, ca0, t0 = half_sin[g0], half_cos[g0], angle[g0]
                sa1, ca1, t1 = half_sin[g1], half_cos[g1], angle[g1]
                sa2, ca2, t2 = half_sin[g2], half_cos[g2], angle[g2]
                s0, s1, s2 = 2.0 * sa0 * ca0, 2.0 * sa1 * ca1, 2.0 * sa2 * ca2          # sin theta_i
                sin01 = sa0 * ca1 + ca0 * sa1
                cos01 = ca0 * ca1 - sa0 * sa1
                sh = sin01 * ca2 + cos01 * sa2                                        # sin h
                ch = cos01 * ca2 - sin01 * sa2                                        # cos h
                if ch < 0.0 and sh < ON_FACE:                                         # h = pi: on the triangle
                    b0 = s0 * d[i1] * d[i2]
                    b1 = s1 * d[i2] * d[i0]
                    b2 = s2 * d[i0] * d[i1]
                    total = b0 + b1 + b2
                    row[:] = 0.0
                    row[i0], row[i1], row[i2] = b0 / total, b1 / total, b2 / total
                    on_face = True
                    break
                det = (u[i0, 0] * (u[i1, 1] * u[i2, 2] - u[i1, 2] * u[i2, 1])
                       - u[i0, 1] * (u[i1, 0] * u[i2, 2] - u[i1, 2] * u[i2, 0])
                       + u[i0, 2] * (u[i1, 0] * u[i2, 1] - u[i1, 1] * u[i2, 0]))
                if abs(det) < COPLANAR or s0 < COPLANAR or s1 < COPLANAR or s2 < COPLANAR:
                    continue
                sign = 1.0 if det > 0 else -1.0
                # sin(h - theta_i) = sin h cos theta_i - cos h sin theta_i
                c0 = 2.0 * sh * (sh * (ca0 * ca0 - sa0 * sa0) - ch * s0) / (s1 * s2) - 1.0
                c1 = 2.0 * sh * (sh * (ca1 * ca1 - sa1 * sa1) - ch * s1) / (s2 * s0) - 1.0
                c2 = 2.0 * sh * (sh * (ca2 * ca2 - sa2 * sa2) - ch * s2) / (s0 * s1) - 1.0
                q0 = sign * np.sqrt(max(0.0, 1.0 - c0 * c0))
                q1 = sign * np.sqrt(max(0.0, 1.0 - c1 * c1))
                q2 = sign * np.sqrt(max(0.0, 1.0 - c2 * c2))
                if abs(q0) < COPLANAR or abs(q1) < COPLANAR or abs(q2) < COPLANAR:
                    continue
                row[i0] += (t0 - c1 * t2 - c2 * t1) / (d[i0] * s1 * q2)
                row[i1] += (t1 - c2 * t0 - c0 * t2) / (d[i1] * s2 * q0)
                row[i2] += (t2 - c0 * t1 - c1 * t0) / (d[i2] * s0 * q1)
            if not on_face:
                total = 0.0
                for j in range(nv):
                    total += row[j]
                for j in range(nv):
                    row[j] /= total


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
        Rows sum to 1 and reproduce the points (``lambda @ vertices = points``).

    References
    ----------
    Ju, Schaefer & Warren 2005 (module notes).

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


def _mvc(points: np.ndarray, cage: Mesh) -> np.ndarray:
    scale = float(np.ptp(cage.vertices, axis=0).max())
    faces = np.ascontiguousarray(cage.faces, dtype=np.int64)
    opposite = np.stack([faces[:, [1, 2]], faces[:, [2, 0]], faces[:, [0, 1]]], axis=1)      # (F, 3, 2)
    edges, face_edges = np.unique(np.sort(opposite.reshape(-1, 2), axis=1), axis=0, return_inverse=True)
    out = np.empty((points.shape[0], cage.n_vertices))
    _mvc_kernel(points, np.ascontiguousarray(cage.vertices), faces, np.ascontiguousarray(edges, dtype=np.int64),
                np.ascontiguousarray(face_edges.reshape(-1, 3), dtype=np.int64), ON_VERTEX * scale, out)
    return out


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
    coordinates : {"mean-value", "harmonic"}
        ``"mean-value"``: closed form, defined everywhere, smooth, can be
        negative (concave cages, outside).  ``"harmonic"``: numerical,
        non-negative and local, defined inside the cage only; points outside
        are left unchanged.
    resolution : float
        Harmonic only: tet edge length as a fraction of the cage's bounding-box
        diagonal (pytetwild's ``edge_length_fac``).
    tet_mesh : ((N, 3) float, (T, 4) int), optional
        Harmonic only: the interior's tet mesh to use (for example
        ``cage.tet_mesh.nodes, cage.tet_mesh.tets`` of an earlier cage).
        pytetwild is not deterministic, so two harmonic cages built from the
        same cage differ slightly unless they share a tet mesh.  A
        `HarmonicCoordinates` (``cage.tet_mesh`` of an earlier cage with the
        same vertices and faces) is used as it is, without a solve: the cage
        is then bit-identical to that one (how rig files rebuild it).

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

    def __init__(self, vertices, faces, coordinates: str = "mean-value", resolution: float = 0.05, tet_mesh=None):
        self.coordinates = check_choice(coordinates, "coordinates", COORDINATES)
        self._cage = check_cage(vertices, faces)
        self.resolution = as_positive(resolution, "resolution")
        if not self.resolution < 1:
            raise InputError(f"`resolution` must be in (0, 1), got {resolution!r}")
        if tet_mesh is not None and self.coordinates != "harmonic":
            raise InputError("`tet_mesh` is for coordinates='harmonic' only")
        self._harmonic = self._solve_harmonic(tet_mesh) if self.coordinates == "harmonic" else None
        self._seal()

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

    def _identity(self) -> dict:
        identity = {"coordinates": self.coordinates, "faces": self.faces.tolist(), "resolution": self.resolution}
        if self._harmonic is not None:
            # The tet mesh is part of what a binding means (fTetWild differs between runs).
            identity["tet_mesh"] = hashlib.sha1(self._harmonic.values.tobytes()).hexdigest()
        return identity

    def __repr__(self) -> str:
        return f"Cage(nv={self.n_controls}, faces={len(self.faces)}, coordinates={self.coordinates!r})"

    def _bind(self, points):
        n = points.shape[0]
        if self.coordinates == "harmonic":
            weights, inside = self._harmonic_weights(points)
        else:
            weights, inside = np.empty((self.n_controls, n)), np.ones(n, dtype=bool)
            for rows in chunks(n, CHUNK // 4, label="Cage bind"):
                weights[:, rows] = _mvc(points[rows], self._cage).T
        return self._linear_binding(points, inside, arrays={"dense_weights": weights}, cls=DenseLinearBinding)

    def _deform(self, binding, pose):
        return binding.points + binding.displacement(pose - self.rest)

    # -- harmonic coordinates ------------------------------------------------
    def _solve_harmonic(self, tet_mesh):
        from ..geometry.harmonic import HarmonicCoordinates, harmonic_coordinates
        from ..geometry.tetmesh import check_tets

        if isinstance(tet_mesh, HarmonicCoordinates):       # an earlier solution, used as it is
            values = np.asarray(tet_mesh.values)
            if values.shape != (len(tet_mesh.nodes), self.n_controls) or not np.isfinite(values).all():
                raise InputError(f"`tet_mesh.values` must be finite of shape ({len(tet_mesh.nodes)}, "
                                 f"{self.n_controls}), got shape {values.shape}")
            nodes, tets = check_tets(tet_mesh.nodes, tet_mesh.tets, vertices_name="tet_mesh nodes",
                                     tets_name="tet_mesh tets")
            return HarmonicCoordinates(nodes, tets, values)
        return harmonic_coordinates(self._cage.vertices, self._cage.faces, self.resolution, tet_mesh)

    @property
    def tet_mesh(self):
        """Harmonic only: the interior's tet mesh ``(nodes (N, 3), tets (T, 4))`` and coordinates ``(N, nv)``."""
        if self._harmonic is None:
            raise InputError("`tet_mesh` exists for coordinates='harmonic' only")
        return self._harmonic

    def _harmonic_weights(self, points):
        from ..geometry.harmonic import interpolate

        return interpolate(self._harmonic, points)

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, **options) -> "Cage":
        """A box cage around the padded box of ``points``, with about ``controls`` vertices (default 26)."""
        import pyvista as pv

        points, low, extent = padded_box(points, padding)
        count = 26 if controls is None else int(round(as_positive(controls, "controls")))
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
