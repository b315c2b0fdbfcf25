"""Tests of hexahedral meshes and Catmull-Clark volume subdivision."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import lattices
from lattices.errors import DegenerateError, InputError
from lattices.geometry.hexmesh import (CORNER_PARAMS, HexMesh, catmull_clark_subdivide, finest_cells,
                                       invert_blended, invert_trilinear, subdivision_counts,
                                       regular_blocks, subdivision_step, trilinear_weights)

#: Named tolerances.
EXACT = 1e-12


def perturbed(mesh, amount=0.08, seed=0):
    rng = np.random.default_rng(seed)
    return HexMesh(mesh.vertices + amount * rng.uniform(-1, 1, mesh.vertices.shape), mesh.hexes)


def shapes():
    return {"grid": perturbed(HexMesh.grid((4, 3, 3))), "l_shape": perturbed(HexMesh.l_shape(3, 1)),
            "ring": HexMesh.ring(sectors=6, layers=2), "branch": perturbed(HexMesh.branch(2), 0.05)}


# -- a textbook Catmull-Clark surface step, written without the volume code -------

def catmull_clark_surface(vertices, quads):
    """One Catmull-Clark (1978) step on a closed quad mesh: face, edge and vertex points."""
    face_point = {f: vertices[list(q)].mean(axis=0) for f, q in enumerate(quads)}
    edge_faces = {}
    for f, q in enumerate(quads):
        for i in range(4):
            edge_faces.setdefault(frozenset((q[i], q[(i + 1) % 4])), []).append(f)
    edge_point = {}
    for edge, faces in edge_faces.items():
        a, b = tuple(edge)
        assert len(faces) == 2
        edge_point[edge] = (vertices[a] + vertices[b] + face_point[faces[0]] + face_point[faces[1]]) / 4
    vertex_point = {}
    for v in {int(x) for q in quads for x in q}:
        faces = [f for f, q in enumerate(quads) if v in q]
        edges = [e for e in edge_faces if v in e]
        n = len(edges)
        Q = np.mean([face_point[f] for f in faces], axis=0)
        R = np.mean([vertices[list(e)].mean(axis=0) for e in edges], axis=0)
        vertex_point[v] = (Q + 2 * R + (n - 3) * vertices[v]) / n
    return np.array(list(vertex_point.values()) + list(edge_point.values()) + list(face_point.values()))


@pytest.mark.parametrize("name", ["grid", "l_shape", "ring", "branch"])
def test_boundary_is_one_catmull_clark_surface_step(name):
    mesh = shapes()[name]
    expected = catmull_clark_surface(mesh.vertices, mesh.boundary_quads.tolist())
    fine = mesh.subdivide(1)
    got = fine.vertices[fine.boundary_vertex]
    assert len(got) == len(expected)
    distance, index = cKDTree(got).query(expected)
    assert distance.max() < EXACT
    assert len(np.unique(index)) == len(expected)  # vertex for vertex


# -- regular masks ----------------------------------------------------------------

VERTEX_1D = np.array([1, 6, 1]) / 8
EDGE_1D = np.array([1, 1]) / 2


def _mask(row, shape, start, masks):
    """Row of S as a grid, and the tensor product of ``masks`` placed at ``start``."""
    got = row.toarray().reshape(shape)
    want = np.zeros(shape)
    product = np.einsum("i,j,k->ijk", *masks)
    slices = tuple(slice(s, s + len(m)) for s, m in zip(start, masks))
    want[slices] = product
    return got, want


def test_one_step_on_a_regular_grid_reproduces_the_tricubic_masks():
    shape = (7, 7, 7)
    mesh = HexMesh.grid(shape)
    matrix, _, _ = subdivision_step(mesh)
    index = np.arange(343).reshape(shape)
    n, e, f = mesh.n_vertices, len(mesh.edges), len(mesh.faces)
    centre = (3, 3, 3)
    # Vertex point.
    got, want = _mask(matrix[index[centre]], shape, (2, 2, 2), [VERTEX_1D] * 3)
    np.testing.assert_allclose(got, want, atol=EXACT)
    # Edge points along each axis.
    for axis in range(3):
        other = list(centre)
        other[axis] += 1
        pair = sorted((index[centre], index[tuple(other)]))
        edge = int(np.flatnonzero(np.all(mesh.edges == pair, axis=1))[0])
        masks = [EDGE_1D if a == axis else VERTEX_1D for a in range(3)]
        start = [3 if a == axis else 2 for a in range(3)]
        got, want = _mask(matrix[n + edge], shape, start, masks)
        np.testing.assert_allclose(got, want, atol=EXACT)
    # Face points normal to each axis.
    for axis in range(3):
        lo = [3 if a == axis else 3 for a in range(3)]
        corners = []
        for d in np.ndindex(2, 2, 2):
            if d[axis] == 0:
                corners.append(index[tuple(np.add(lo, d))])
        face = int(np.flatnonzero(np.all(np.sort(mesh.faces, axis=1) == sorted(corners), axis=1))[0])
        masks = [VERTEX_1D if a == axis else EDGE_1D for a in range(3)]
        start = [2 if a == axis else 3 for a in range(3)]
        got, want = _mask(matrix[n + e + face], shape, start, masks)
        np.testing.assert_allclose(got, want, atol=EXACT)
    # Cell point.
    cell = int(np.flatnonzero(np.all(np.sort(mesh.hexes, axis=1) == np.sort(
        [index[tuple(np.add(centre, d))] for d in np.ndindex(2, 2, 2)]), axis=1))[0])
    got, want = _mask(matrix[n + e + f + cell], shape, (3, 3, 3), [EDGE_1D] * 3)
    np.testing.assert_allclose(got, want, atol=EXACT)


@pytest.mark.parametrize("name", ["grid", "l_shape", "ring", "branch"])
def test_every_row_of_every_subdivision_matrix_sums_to_one(name):
    mesh = shapes()[name]
    for _ in range(2):
        matrix, hexes, parent = subdivision_step(mesh)
        np.testing.assert_allclose(np.asarray(matrix.sum(axis=1)).ravel(), 1.0, atol=EXACT)
        assert hexes.shape == (8 * mesh.n_cells, 8)
        np.testing.assert_array_equal(parent, np.repeat(np.arange(mesh.n_cells), 8))
        mesh = HexMesh(matrix @ mesh.vertices, hexes)  # children are valid, positively oriented hexes


def test_subdivision_commutes_with_affine_maps():
    mesh = shapes()["branch"]
    matrix = np.array([[1.0, 0.3, 0.0], [0.1, 0.9, 0.2], [0.0, -0.2, 1.1]])
    v, h = catmull_clark_subdivide(mesh.vertices, mesh.hexes, levels=2)
    w, h2 = catmull_clark_subdivide(mesh.vertices @ matrix.T + [1, 2, 3], mesh.hexes, levels=2)
    np.testing.assert_array_equal(h, h2)
    np.testing.assert_allclose(w, v @ matrix.T + [1, 2, 3], atol=1e-12)


def test_children_hold_the_parent_corners_and_meet_at_the_cell_point():
    mesh = HexMesh.grid((2, 2, 2), size=[2.0, 1.0, 3.0])
    matrix, hexes, _ = subdivision_step(mesh)
    cell_point = matrix.shape[0] - 1
    opposite = {tuple(q): j for j, q in enumerate(CORNER_PARAMS.tolist())}
    for j, q in enumerate(CORNER_PARAMS.tolist()):
        assert hexes[j, j] == mesh.hexes[0, j]  # vertex points keep their vertex's index
        assert hexes[j, opposite[tuple(1 - np.array(q))]] == cell_point
    np.testing.assert_allclose((matrix @ mesh.vertices)[cell_point], [1.0, 0.5, 1.5])


# -- the mesh type ---------------------------------------------------------------

def test_adjacency_of_a_grid():
    mesh = HexMesh.grid((3, 4, 5))
    cells = 2 * 3 * 4
    assert mesh.n_cells == cells
    assert len(mesh.faces) == 3 * 3 * 4 + 2 * 4 * 4 + 2 * 3 * 5
    assert len(mesh.edges) == 2 * 4 * 5 + 3 * 3 * 5 + 3 * 4 * 4
    assert int(mesh.boundary_face.sum()) == 2 * (2 * 3 + 3 * 4 + 2 * 4)
    assert int(mesh.boundary_vertex.sum()) == 60 - 1 * 2 * 3
    assert mesh.edge_valence.max() == 4 and mesh.vertex_valence.max() == 8
    for face, (a, b) in zip(mesh.faces, mesh.face_cells):
        assert set(face) <= set(mesh.hexes[a]) and (b < 0 or set(face) <= set(mesh.hexes[b]))
    cells_r, blocks = regular_blocks(HexMesh.grid((5, 4, 4)))
    assert len(cells_r) == 2 and blocks.shape == (2, 4, 4, 4)


def test_builders_have_the_topology_they_promise():
    ring = HexMesh.ring(sectors=8, layers=1)
    assert ring.n_cells == 8 and ring.boundary_vertex.all()
    # Every vertex of a one-cell ring touches 2 cells: no grid box has this topology.
    assert set(ring.vertex_valence.tolist()) == {2}
    branch = HexMesh.branch(2)
    assert branch.n_cells == 11
    # The junction has boundary vertices whose boundary valence is not 4.
    n = branch.n_vertices
    edges_at = np.bincount(branch.edges[branch.boundary_edge].ravel(), minlength=n)
    assert set(edges_at[branch.boundary_vertex].tolist()) - {3, 4}
    l_shape = HexMesh.l_shape(3, 1)
    assert l_shape.n_cells == 5
    assert (l_shape.edge_valence == 3).any()  # the concave corner edge


@pytest.mark.parametrize("suffix", [".vtu", ".vtk"])
def test_files_round_trip(tmp_path, suffix):
    mesh = shapes()["branch"]
    path = mesh.save(tmp_path / f"lattice{suffix}")
    back = HexMesh.load(path)
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.hexes, mesh.hexes)


def test_non_hexahedral_input_is_refused_naming_the_cell():
    with pytest.raises(InputError, match=r"\(m, 8\)"):
        HexMesh(np.zeros((4, 3)), [[0, 1, 2, 3]])
    import pyvista as pv

    grid = HexMesh.grid((2, 2, 3)).to_pyvista()
    tets = pv.UnstructuredGrid(np.array([4, 0, 1, 2, 4]), np.array([10], dtype=np.uint8), np.array(grid.points))
    mixed = grid.merge(tets)
    with pytest.raises(InputError, match=r"cell \d+ has VTK type 10"):
        HexMesh.from_pyvista(mixed)
    collapsed = HexMesh.grid((2, 2, 2)).hexes.copy()
    collapsed[0, 7] = collapsed[0, 4]
    with pytest.raises(InputError, match="cell 0 repeats a vertex"):
        HexMesh(HexMesh.grid((2, 2, 2)).vertices, collapsed)
    with pytest.raises(InputError, match="cell 0 indexes a vertex"):
        HexMesh(np.zeros((8, 3)), [[0, 1, 2, 3, 4, 5, 6, 8]])


def test_inverted_cells_are_refused_naming_the_cell():
    mesh = HexMesh.grid((3, 2, 2))
    hexes = mesh.hexes.copy()
    hexes[1] = hexes[1][[4, 5, 6, 7, 0, 1, 2, 3]]  # top and bottom swapped: mirrored
    with pytest.raises(DegenerateError, match="cell 1 is inverted"):
        HexMesh(mesh.vertices, hexes)
    flat = mesh.vertices.copy()
    flat[:, 2] = 0.0
    with pytest.raises(DegenerateError, match="cell 0"):
        HexMesh(flat, mesh.hexes)


def test_inconsistent_orientation_is_refused_naming_the_cells():
    cube = HexMesh.grid((2, 2, 2))
    # A second cell on the same side of the first one's top face (overlapping it).
    bottom = cube.vertices[cube.hexes[0, :4]] * [1, 1, 0] + [0, 0, 0.5]
    vertices = np.vstack([cube.vertices, bottom])
    hexes = np.array([cube.hexes[0], np.r_[8 + np.arange(4), cube.hexes[0, 4:]]])
    with pytest.raises(InputError, match="cells 0 and 1 are inconsistently oriented"):
        HexMesh(vertices, hexes)


def test_trilinear_inversion_round_trips_on_curved_cells():
    mesh = shapes()["ring"]
    rng = np.random.default_rng(3)
    cells = rng.integers(0, mesh.n_cells, 200)
    params = rng.uniform(0, 1, (200, 3))
    points = np.einsum("nj,njk->nk", trilinear_weights(params), mesh.vertices[mesh.hexes[cells]])
    found, residual = invert_trilinear(mesh.vertices, mesh.hexes, cells, points)
    np.testing.assert_allclose(found, params, atol=1e-10)
    assert residual.max() < 1e-12


def test_public_names():
    assert lattices.HexMesh is HexMesh
    assert lattices.catmull_clark_subdivide is catmull_clark_subdivide


@pytest.mark.parametrize("name", ["grid", "ring", "branch"])
def test_subdivision_counts_match_the_subdivided_mesh(name):
    meshes = {"grid": HexMesh.grid((3, 4, 5)), "ring": HexMesh.ring(sectors=6, layers=2), "branch": HexMesh.branch(2)}
    mesh = meshes[name]
    counts = subdivision_counts(mesh, 2)
    assert counts[0] == (mesh.n_vertices, mesh.n_cells)
    for level in (1, 2):
        fine = mesh.subdivide(level)
        assert counts[level] == (fine.n_vertices, fine.n_cells)
    assert subdivision_counts(mesh, 30)[-1][1] == mesh.n_cells * 8 ** 30   # Python integers: no overflow


def test_finest_cells_follow_the_children_down():
    mesh = HexMesh.ring(sectors=5, layers=1)
    rng = np.random.default_rng(3)
    cells = rng.integers(0, mesh.n_cells, 200)
    params = rng.uniform(0, 1, (200, 3))
    params[:10] = np.round(params[:10])
    levels = 2
    fine_mesh = mesh.subdivide(levels)
    fine, q = finest_cells(cells, params, levels)
    assert np.all((q >= 0) & (q <= 1))
    assert np.all(fine >> (3 * levels) == cells)   # descendants of their own cell
    # The child path from the halved parameters, level by level (as the descent predicts it).
    expected = cells.copy()
    p = params.copy()
    for _ in range(levels):
        bits = np.minimum((p >= 0.5).astype(int), 1)
        corner = [int(np.flatnonzero(np.all(CORNER_PARAMS == b, axis=1))[0]) for b in bits]
        expected = 8 * expected + np.array(corner)
        p = 2 * p - bits
    np.testing.assert_array_equal(fine, expected)
    np.testing.assert_allclose(q, p, atol=1e-15)
    # Blend weights all 0: the blended inversion is the inversion of the finest trilinear cells.
    x = np.einsum("nj,njk->nk", trilinear_weights(q), fine_mesh.vertices[fine_mesh.hexes[fine]])
    fake_blocks = np.zeros((mesh.n_cells, 64), dtype=np.int64)   # unused where the weights are 0
    # Started near the answer: from the centre, a corner point of a wedge-shaped cell can also be reached
    # by the extrapolated map outside the unit box (the caller tells inside from outside).
    start = params + rng.uniform(-0.1, 0.1, params.shape)
    found, residual = invert_blended(mesh.vertices, fake_blocks, cells, np.arange(mesh.n_cells),
                                     np.zeros((mesh.n_cells, 8)), fine_mesh.vertices, fine_mesh.hexes, levels, x,
                                     start)
    assert np.all(residual < 1e-12)
    np.testing.assert_allclose(found, params, atol=1e-9)


def test_subdivision_refuses_a_level_too_large_before_subdividing(monkeypatch):
    from lattices.geometry import hexmesh

    def refuse(*args, **kwargs):
        raise AssertionError("subdivided before the size check")

    mesh = HexMesh.grid((5, 5, 5))
    monkeypatch.setattr(hexmesh, "subdivision_step", refuse)
    for levels in (6, hexmesh.MAX_LEVELS + 1, 10 ** 30, -1, 1.0, True):
        with pytest.raises(InputError, match="`levels`"):
            mesh.subdivide(levels)
        with pytest.raises(InputError, match="`levels`"):
            hexmesh.catmull_clark_subdivide(mesh.vertices, mesh.hexes, levels)
    monkeypatch.undo()
    assert mesh.subdivide(1).n_cells == 8 * mesh.n_cells


def test_invert_blocks_recovers_the_parameters_of_tricubic_points():
    from lattices.geometry.hexmesh import invert_blocks, regular_blocks

    def cubic(s):   # uniform cubic B-spline weights on the middle span, written out
        return np.stack([(1 - s) ** 3, 3 * s ** 3 - 6 * s ** 2 + 4, -3 * s ** 3 + 3 * s ** 2 + 3 * s + 1,
                         s ** 3], axis=-1) / 6.0

    rng = np.random.default_rng(11)
    mesh = HexMesh.grid((6, 6, 6), size=5.0)
    vertices = mesh.vertices + 0.1 * rng.uniform(-1, 1, mesh.vertices.shape)
    cells, blocks = regular_blocks(HexMesh(vertices, mesh.hexes))
    assert len(cells) == 27
    rows = rng.integers(0, len(cells), 500)
    want = rng.uniform(0.02, 0.98, (500, 3))
    weights = np.einsum("pi,pj,pk->pijk", cubic(want[:, 0]), cubic(want[:, 1]), cubic(want[:, 2]))
    points = np.einsum("pijk,pijkc->pc", weights, vertices[blocks[rows]])
    params, residual = invert_blocks(vertices, blocks.reshape(len(cells), 64), rows, points)
    assert residual.max() < 1e-11
    np.testing.assert_allclose(params, want, rtol=0, atol=1e-10)
