"""Surface resolution under a space deformation: adaptive, crack-free refinement.

A deformer maps a mesh's vertices exactly but its flat triangles only
approximately: the deformed surface ``F(triangle)`` is curved, and a coarse
mesh loses the deformation (Gain and Dodgson [1]_).  `refine` splits, in rest
space, the edges where the deformation bends the mesh, by one of three
criteria for an edge ``(a, b)`` with midpoint ``m``:

* ``"chordal"`` -- ``|F(m) - (F(a) + F(b)) / 2| > tolerance`` (length units);
* ``"normal"`` -- the angle between ``cof(J(a)) n`` and ``cof(J(b)) n`` for
  the rest normal ``n`` of each face at the edge exceeds ``tolerance``
  (radians): the deformation bends the flat face along the edge;
* ``"stretch"`` -- ``|b - a| max(sigma_max(J(a)), sigma_max(J(b))) > tolerance``
  (length units): the deformed edge would be longer than wanted.

Marked edges are split at their rest midpoint.  A triangle with two marked
edges gets its third marked too (repeated until stable), then triangles with
three marked edges split in four and those with one in two, so neighbours
always share the new vertex: no T-junctions, no cracks, and a closed mesh
stays closed and consistently oriented.  Only the new vertices are bound; the
old ones keep their deformed positions (and Jacobians).

`uniform` splits every edge at every level, for comparison at the same error
(`chordal_error`).

References
----------
.. [1] J. Gain, N. Dodgson, "Adaptive refinement and decimation under
   free-form deformation", Eurographics UK, 1999.
.. [2] J. Griessmair, W. Purgathofer, "Deformation of solids with trivariate
   B-splines", Eurographics '89, 1989.
.. [3] R. E. Bank, A. H. Sherman, A. Weiser, "Refinement algorithms and data
   structures for regular local mesh refinement", Scientific Computing,
   1983 (red-green refinement).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, as_count, as_positive, check_choice
from ..geometry.mesh import Mesh
from ._common import check_deformer
from .jacobians import jacobian, singular_values

__all__ = ["refine", "uniform", "Refinement", "chordal_error", "mesh_edges", "CRITERIA"]

CRITERIA = ("chordal", "normal", "stretch")
#: Refinement levels at most by default.
MAX_DEPTH = 8


@dataclass(frozen=True)
class Refinement:
    """A refined mesh and its deformation.

    Attributes
    ----------
    mesh : Mesh
        The refined mesh in rest space (the input's vertices first, in order).
    deformed : (n, 3) float
        Its deformed vertices.
    levels : int
        Refinement levels done.
    converged : bool
        No edge fails the criterion (False when ``max_depth`` stopped it).
    error : float
        Largest criterion value over the final edges.
    bound : int
        Points bound (new vertices, plus candidate midpoints for "chordal").
    history : tuple of (int, float)
        ``(vertices, largest criterion value)`` before each level and at the end.
    """

    mesh: Mesh
    deformed: np.ndarray
    levels: int
    converged: bool
    error: float
    bound: int
    history: tuple

    @property
    def deformed_mesh(self) -> Mesh:
        return self.mesh.with_vertices(self.deformed)


def mesh_edges(faces) -> np.ndarray:
    """The undirected edges of triangles, sorted pairs, each once, ``(E, 2)``."""
    faces = np.asarray(faces)
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(pairs, axis=1), axis=0)


def _keys(edges):
    return edges[:, 0].astype(np.int64) << 32 | edges[:, 1].astype(np.int64)


def chordal_error(mesh, deformer, pose=None, deformed=None) -> np.ndarray:
    """Chordal deviation ``|F(m) - (F(a) + F(b)) / 2|`` of every edge of ``mesh``, in edge order of `mesh_edges`.

    ``deformed`` (the vertices' images) is computed when not given.
    """
    mesh = Mesh.coerce(mesh)
    check_deformer(deformer)
    pose = deformer.pose if pose is None else pose
    if deformed is None:
        deformed = deformer(mesh.vertices, pose)
    edges = mesh_edges(mesh.faces)
    middle = deformer(0.5 * (mesh.vertices[edges[:, 0]] + mesh.vertices[edges[:, 1]]), pose)
    return np.linalg.norm(middle - 0.5 * (deformed[edges[:, 0]] + deformed[edges[:, 1]]), axis=1)


def _cofactor(jac, normals):
    c0, c1, c2 = jac[:, :, 0], jac[:, :, 1], jac[:, :, 2]
    return (normals[:, 0:1] * np.cross(c1, c2) + normals[:, 1:2] * np.cross(c2, c0)
            + normals[:, 2:3] * np.cross(c0, c1))


def _angle(u, v):
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.sum(u * v, axis=1))


class _State:
    """Vertices with their images (and Jacobians), and per-edge criterion values cached by edge."""

    def __init__(self, deformer, pose, criterion, mesh):
        self.deformer, self.pose, self.criterion = deformer, pose, criterion
        self.vertices = np.array(mesh.vertices)
        binding = deformer.bind(self.vertices)
        self.deformed = deformer.deform(binding, pose)
        self.jac = jacobian(deformer, binding, pose) if criterion != "chordal" else None
        self.bound = 0
        self.known_keys = np.zeros(0, dtype=np.int64)
        self.known_values = np.zeros(0)
        self.known_middle = np.zeros((0, 3))

    def add(self, points, images=None):
        """Append new vertices, binding only them."""
        if images is None or self.criterion != "chordal":
            binding = self.deformer.bind(points)
            self.bound += len(points)
            images = self.deformer.deform(binding, self.pose)
            if self.jac is not None:
                self.jac = np.concatenate([self.jac, jacobian(self.deformer, binding, self.pose)])
        self.vertices = np.concatenate([self.vertices, points])
        self.deformed = np.concatenate([self.deformed, images])

    def values(self, faces, edges):
        """Criterion value of each edge (computed for new edges only) and the midpoint images of chordal."""
        keys = _keys(edges)
        order = np.argsort(self.known_keys)
        where = np.searchsorted(self.known_keys[order], keys)
        where = np.minimum(where, max(len(order) - 1, 0))
        hit = (len(order) > 0) & (self.known_keys[order][where] == keys) if len(order) else np.zeros(len(keys), bool)
        values = np.empty(len(edges))
        middle = np.zeros((len(edges), 3))
        if hit.any():
            values[hit] = self.known_values[order][where[hit]]
            middle[hit] = self.known_middle[order][where[hit]]
        new = ~hit
        if new.any():
            values[new], middle[new] = self._compute(faces, edges[new])
            self.known_keys = np.concatenate([self.known_keys, keys[new]])
            self.known_values = np.concatenate([self.known_values, values[new]])
            self.known_middle = np.concatenate([self.known_middle, middle[new]])
        return values, middle

    def _compute(self, faces, edges):
        a, b = edges[:, 0], edges[:, 1]
        x, y = self.vertices, self.deformed
        if self.criterion == "chordal":
            mid = 0.5 * (x[a] + x[b])
            image = self.deformer(mid, self.pose)
            self.bound += len(mid)
            return np.linalg.norm(image - 0.5 * (y[a] + y[b]), axis=1), image
        if self.criterion == "stretch":
            stretch = singular_values(self.jac)[:, 0]
            return np.linalg.norm(x[b] - x[a], axis=1) * np.maximum(stretch[a], stretch[b]), np.zeros((len(a), 3))
        # normal: for each face at the edge, the angle between its normal carried by J at either end.
        normals = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
        pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        face_of = np.tile(np.arange(len(faces)), 3)
        pairs = np.sort(pairs, axis=1)
        keys, wanted = _keys(pairs), _keys(edges)
        order = np.argsort(wanted)
        pos = np.searchsorted(wanted[order], keys)
        pos = np.minimum(pos, len(order) - 1)
        match = wanted[order][pos] == keys
        angle = _angle(_cofactor(self.jac[pairs[match, 0]], normals[face_of[match]]),
                       _cofactor(self.jac[pairs[match, 1]], normals[face_of[match]]))
        values = np.zeros(len(edges))
        np.maximum.at(values, order[pos[match]], angle)
        return values, np.zeros((len(edges), 3))


def _split(faces, edges, marked, midpoint_of):
    """Conforming split: ``marked`` edges (closed so that no face has exactly two) get ``midpoint_of`` vertices."""
    keys = _keys(edges)
    order = np.argsort(keys)
    sorted_keys = keys[order]

    def lookup(u, v):
        k = _keys(np.sort(np.stack([u, v], axis=1), axis=1))
        return order[np.searchsorted(sorted_keys, k)]

    e01, e12, e20 = lookup(faces[:, 0], faces[:, 1]), lookup(faces[:, 1], faces[:, 2]), lookup(faces[:, 2], faces[:, 0])
    while True:
        count = marked[e01].astype(int) + marked[e12] + marked[e20]
        two = count == 2
        if not two.any():
            break
        marked[np.concatenate([e01[two], e12[two], e20[two]])] = True
    count = marked[e01].astype(int) + marked[e12] + marked[e20]
    out = [faces[count == 0]]
    red = count == 3
    if red.any():
        a, b, c = faces[red].T
        ab, bc, ca = midpoint_of[e01[red]], midpoint_of[e12[red]], midpoint_of[e20[red]]
        out += [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
    for edge, (i, j, k) in ((e01, (0, 1, 2)), (e12, (1, 2, 0)), (e20, (2, 0, 1))):
        green = (count == 1) & marked[edge]
        if green.any():
            a, b, c = faces[green][:, i], faces[green][:, j], faces[green][:, k]
            m = midpoint_of[edge[green]]
            out += [np.stack((a, m, c), axis=1), np.stack((m, b, c), axis=1)]
    return np.concatenate(out).astype(np.int64)


def _run(mesh, deformer, pose, tolerance, criterion, max_depth, everything):
    mesh = Mesh.coerce(mesh)
    check_deformer(deformer)
    criterion = check_choice(criterion, "criterion", CRITERIA)
    tolerance = as_positive(tolerance, "tolerance")
    max_depth = as_count(max_depth, "max_depth")
    if mesh.n_faces == 0:
        raise InputError("`mesh` must have at least one face")
    pose = deformer.pose if pose is None else pose
    state = _State(deformer, pose, criterion, mesh)
    faces = np.array(mesh.faces)
    history, levels = [], 0
    while True:
        edges = mesh_edges(faces)
        values, middle = state.values(faces, edges)
        worst = float(values.max())
        history.append((len(state.vertices), worst))
        failing = values > tolerance
        if not failing.any() or levels == max_depth:
            break
        marked = np.ones(len(edges), dtype=bool) if everything else failing.copy()
        # Closing the marks may add edges; their midpoints are computed after.
        probe = marked.copy()
        _split(faces, edges, probe, np.zeros(len(edges), dtype=np.int64))
        marked = probe
        chosen = np.flatnonzero(marked)
        midpoint_of = np.full(len(edges), -1, dtype=np.int64)
        midpoint_of[chosen] = len(state.vertices) + np.arange(chosen.size)
        points = 0.5 * (state.vertices[edges[chosen, 0]] + state.vertices[edges[chosen, 1]])
        images = middle[chosen] if criterion == "chordal" else None
        state.add(points, images)
        faces = _split(faces, edges, marked, midpoint_of)
        levels += 1
    refined = Mesh(state.vertices, faces)
    return Refinement(refined, state.deformed, levels, not failing.any(), worst, state.bound, tuple(history))


def refine(mesh, deformer, pose=None, tolerance: float = 1e-3, criterion: str = "chordal",
           max_depth: int = MAX_DEPTH) -> Refinement:
    """Refine ``mesh`` where ``deformer`` at ``pose`` bends it, until every edge meets ``tolerance``.

    Parameters
    ----------
    mesh : Mesh, (vertices, faces) or pyvista mesh
        Triangles in rest space.
    deformer : Deformer
    pose : optional
        Default: ``deformer.pose``.
    tolerance : float
        Largest criterion value allowed per edge (length units for
        ``"chordal"`` and ``"stretch"``, radians for ``"normal"``).
    criterion : {"chordal", "normal", "stretch"}
        See the module notes.
    max_depth : int
        Refinement levels at most.

    Returns
    -------
    Refinement

    Examples
    --------
    >>> import numpy as np, lattices
    >>> from lattices.analysis import refine
    >>> square = lattices.Mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> lift = lattices.Parallelepiped([0, 0, -0.5], np.eye(3), shape=(3, 2, 2))
    >>> pose = lift.rest.copy()
    >>> pose[4:8, 2] += 0.5                    # raise the middle layer: a parabolic sheet
    >>> result = refine(square, lift, pose, tolerance=0.01)
    >>> result.converged, result.mesh.n_vertices > 4, bool(result.error <= 0.01)
    (True, True, True)
    """
    return _run(mesh, deformer, pose, tolerance, criterion, max_depth, everything=False)


def uniform(mesh, deformer, pose=None, tolerance: float = 1e-3, criterion: str = "chordal",
            max_depth: int = MAX_DEPTH) -> Refinement:
    """Uniform subdivision (every edge split at every level) until every edge meets ``tolerance``; see `refine`."""
    return _run(mesh, deformer, pose, tolerance, criterion, max_depth, everything=True)
