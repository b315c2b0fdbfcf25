"""Harmonic coordinates of a closed triangle cage (Joshi et al. 2007), by linear finite elements.

``h_i`` solves ``Laplace(h_i) = 0`` inside the cage with ``h_i`` equal, on
the cage, to the piecewise linear hat function of cage vertex ``i``.  The
interior is tetrahedralised with pytetwild (fTetWild); the tet mesh's boundary
nodes are snapped onto their closest cage points, whose barycentric
coordinates on the closest cage triangle give the boundary values; the linear
finite-element stiffness matrix (the cotangent Laplacian of the tets) is
factorised once on the interior nodes, and one solve per cage vertex gives
``h_i`` at every node.  Points interpolate the node values barycentrically in
the tet that contains them (`lattices.geometry.tetmesh.locate_points`).

The discrete coordinates sum to one and reproduce linear functions exactly
at the nodes (linear functions are finite-element harmonic); inside the tets
they are piecewise linear.  The discrete maximum principle, hence
non-negativity, holds when the tets have no obtuse dihedral angles; fTetWild's
meshes have a few, and the coordinates then dip below zero by the
discretisation error (a few 1e-3 on a 5,000-tet mesh of a dented box; most
meshes show none).

References
----------
.. [1] P. Joshi, M. Meyer, T. DeRose, B. Green and T. Sanocki, "Harmonic
   coordinates for character articulation", ACM Trans. Graph. 26(3), 2007.
.. [2] Y. Hu, T. Schneider, B. Wang, D. Zorin and D. Panozzo, "Fast
   tetrahedral meshing in the wild", ACM Trans. Graph. 39(4), 2020.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..declared import Declared, Param
from ..errors import DegenerateError, InputError, as_array
from .tetmesh import boundary_faces, check_tets, locate_points, signed_volumes

__all__ = ["HarmonicCoordinates", "harmonic_coordinates", "stiffness_matrix", "interpolate"]

#: fTetWild writes its tracked surface to this file in the working directory; it is removed again.
FTETWILD_DEBRIS = "__tracked_surface.stl"


def _as_vertices(value, name):
    return as_array(value, name, shape=(None, 3))


def _as_cells(value, name):
    return as_array(value, name, shape=(None, 4), dtype=np.int64)


def _as_values(value, name):
    return as_array(value, name, shape=(None, None))


class HarmonicCoordinates(Declared):
    """Harmonic coordinates on a tet mesh of a cage's interior: a solution `harmonic_coordinates` returns.

    Parameters
    ----------
    vertices : (N, 3) float
        Tet mesh vertices (boundary vertices on the cage).
    cells : (T, 4) int
        Positively oriented tets.
    values : (N, nv) float
        ``h_i`` at every vertex, one column per cage vertex.

    Like every declared object it is immutable and compares by its
    arguments; a rig stores it with a harmonic `lattices.Cage`, which then
    rebuilds bit for bit without meshing again.
    """

    parameters = (
        Param("vertices", "points", check=_as_vertices, formerly=("nodes",),
              doc="the tet mesh's vertices (boundary vertices on the cage)"),
        Param("cells", "indices", check=_as_cells, formerly=("tets",), doc="the positively oriented tets"),
        Param("values", "matrix", check=_as_values, doc="h_i at every vertex, one column per cage vertex"),
    )

    def __init__(self, vertices, cells, values):
        if values.shape[0] != vertices.shape[0]:
            raise InputError(f"`values` must have one row per vertex ({vertices.shape[0]}), got shape "
                             f"{values.shape}")
        for array in (vertices, cells, values):        # fresh arrays from the checks: frozen in place
            array.flags.writeable = False
        self.vertices, self.cells, self.values = vertices, cells, values


def stiffness_matrix(nodes: np.ndarray, tets: np.ndarray) -> sp.csr_matrix:
    """Linear finite-element stiffness matrix ``K_ij = int grad(phi_i) . grad(phi_j)`` of a tet mesh.

    Equal to the (negated) cotangent Laplacian of the tets.

    Parameters
    ----------
    nodes : (N, 3) float
    tets : (T, 4) int

    Returns
    -------
    (N, N) scipy CSR, symmetric positive semi-definite, rows summing to 0.
    """
    corners = nodes[tets]
    frames = np.transpose(corners[:, 1:] - corners[:, :1], (0, 2, 1))       # columns v_k - v_0
    inverse = np.linalg.inv(frames)                                         # rows: gradients of l_1..l_3
    gradients = np.concatenate([-inverse.sum(axis=1, keepdims=True), inverse], axis=1)   # (T, 4, 3)
    volume = np.abs(signed_volumes(nodes, tets))
    local = volume[:, None, None] * np.einsum("tik,tjk->tij", gradients, gradients)
    rows = np.repeat(tets, 4, axis=1).ravel()
    cols = np.tile(tets, (1, 4)).ravel()
    return sp.csr_matrix((local.ravel(), (rows, cols)), shape=(len(nodes), len(nodes)))


def harmonic_coordinates(vertices: np.ndarray, faces: np.ndarray, resolution: float = 0.05,
                         tet_mesh=None) -> HarmonicCoordinates:
    """Tetrahedralise a cage's interior and solve for its harmonic coordinates.

    Parameters
    ----------
    vertices : (nv, 3) float
        Cage vertices.
    faces : (m, 3) int
        Cage triangles (closed).
    resolution : float
        Tet edge length as a fraction of the bounding-box diagonal.
    tet_mesh : ((N, 3) float, (T, 4) int), optional
        A tet mesh of the interior to use instead of pytetwild's; fTetWild
        is not deterministic (two runs give different meshes), so pass the
        ``vertices, cells`` of an earlier result to reproduce it exactly.

    Returns
    -------
    HarmonicCoordinates
    """
    import igl

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if tet_mesh is None:
        import pytetwild

        debris = Path(FTETWILD_DEBRIS)
        existed = debris.exists()
        try:
            nodes, tets = pytetwild.tetrahedralize(np.array(vertices), np.array(faces, dtype=np.int32),
                                                   edge_length_fac=resolution, quiet=True)
        finally:
            if not existed:
                debris.unlink(missing_ok=True)
    else:
        nodes, tets = tet_mesh
    nodes, tets = np.array(nodes, dtype=np.float64), np.array(tets, dtype=np.int64)
    if len(tets) == 0:
        raise DegenerateError("`cage` could not be tetrahedralised: it encloses no volume")
    tets = np.where((signed_volumes(nodes, tets) < 0)[:, None], tets[:, [0, 2, 1, 3]], tets)
    nodes, tets = check_tets(nodes, tets, vertices_name="tet_mesh nodes", tets_name="tet_mesh tets")
    boundary = np.unique(boundary_faces(tets))
    _, closest_face, closest = igl.point_mesh_squared_distance(nodes[boundary], vertices, faces)
    closest_face = np.asarray(closest_face, dtype=np.int64).ravel()
    snapped = nodes.copy()
    snapped[boundary] = closest
    if np.all(signed_volumes(snapped, tets) > 0):
        nodes = snapped
    corners = vertices[faces[closest_face]]
    lam = _triangle_barycentric(corners, np.asarray(closest))
    hats = sp.csr_matrix((lam.ravel(), (np.repeat(np.arange(len(boundary)), 3), faces[closest_face].ravel())),
                         shape=(len(boundary), len(vertices)))
    interior = np.setdiff1d(np.arange(len(nodes)), boundary)
    stiffness = stiffness_matrix(nodes, tets)
    values = np.zeros((len(nodes), len(vertices)))
    values[boundary] = hats.toarray()
    if interior.size:
        solve = spla.splu(stiffness[interior][:, interior].tocsc())
        values[interior] = solve.solve(-(stiffness[interior][:, boundary] @ hats).toarray())
    return HarmonicCoordinates(nodes, tets, values)


def _triangle_barycentric(corners: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points in (their) triangles, clipped to the triangle."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    e1, e2, r = b - a, c - a, points - a
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    r1, r2 = (r * e1).sum(1), (r * e2).sum(1)
    det = d11 * d22 - d12 * d12
    s = (d22 * r1 - d12 * r2) / det
    t = (d11 * r2 - d12 * r1) / det
    lam = np.clip(np.column_stack([1 - s - t, s, t]), 0.0, None)
    return lam / lam.sum(axis=1, keepdims=True)


def interpolate(coordinates: HarmonicCoordinates, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates at points by barycentric interpolation in their tets.

    Returns
    -------
    weights : (nv, n) float
        One row per cage vertex (the layout of `lattices.core.DenseLinearBinding`);
        zero columns for points in no tet.
    inside : (n,) bool
        Which points lie in the tet mesh.
    """
    index, lam = locate_points(coordinates.vertices, coordinates.cells, points)
    inside = index >= 0
    weights = np.zeros((coordinates.values.shape[1], len(points)))
    if inside.any():
        nodes = coordinates.cells[index[inside]]                            # (k, 4)
        weights[:, inside] = np.einsum("kj,kjv->vk", lam[inside], coordinates.values[nodes])
    return weights, inside
