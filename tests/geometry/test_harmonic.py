"""The finite-element pieces of harmonic coordinates."""

import numpy as np

from lattices.geometry.harmonic import stiffness_matrix
from lattices.geometry.tetmesh import boundary_faces


def _grid_tets(n=4):
    """A regular grid of the unit cube, each cell split into six tets (Kuhn), all positive."""
    axis = np.linspace(0, 1, n + 1)
    nodes = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    index = np.arange(len(nodes)).reshape(n + 1, n + 1, n + 1)
    kuhn = [[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]]
    tets = []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                corner = [index[i + a, j + b, k + c] for a in (0, 1) for b in (0, 1) for c in (0, 1)]
                tets += [[corner[v] for v in tet] for tet in kuhn]
    tets = np.array(tets)
    corners = nodes[tets]
    volume = np.einsum("ij,ij->i", np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                       corners[:, 3] - corners[:, 0])
    tets[volume < 0] = tets[volume < 0][:, [0, 2, 1, 3]]
    return nodes, tets


def test_stiffness_matrix_is_symmetric_and_annihilates_linear_functions_inside():
    nodes, tets = _grid_tets()
    stiffness = stiffness_matrix(nodes, tets)
    np.testing.assert_allclose((stiffness - stiffness.T).toarray(), 0, atol=1e-14)
    np.testing.assert_allclose(stiffness @ np.ones(len(nodes)), 0, atol=1e-13)
    interior = np.setdiff1d(np.arange(len(nodes)), np.unique(boundary_faces(tets)))
    linear = nodes @ [0.3, -1.2, 2.0] + 0.5
    np.testing.assert_allclose((stiffness @ linear)[interior], 0, atol=1e-12)
    # The energy of a linear function is |grad|^2 times the volume.
    np.testing.assert_allclose(linear @ (stiffness @ linear), 0.3 ** 2 + 1.2 ** 2 + 2.0 ** 2, rtol=1e-12)
    assert np.linalg.eigvalsh(stiffness.toarray()).min() > -1e-12
