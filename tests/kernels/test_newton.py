"""The one compiled Newton inversion (`lattices._kernels.newton`) against the vectorised numpy reference.

`lattices.inversion._newton` is the reference: the damped Newton /
Levenberg-Marquardt iteration over any parametric volume, vectorised over
points.  The compiled iteration runs the same rules one point at a time on
tensor-product polynomial cells, so from the same starts it must reach the
same parameters (to round-off), converge on the same points and count the
same iterations, on curved tricubic cells, on the cells of an edited
lattice and on the trilinear finest cells of a Catmull-Clark lattice.  The
plain rules of the hexahedral cells must find the same roots.

The entry points of the three families involved (newton, extended, hexmesh)
compile one specialisation each, whatever the layout and writeability of
the arrays handed to the library.
"""

from __future__ import annotations

import numpy as np
import pytest

import lattices as lt
from lattices import inversion
from lattices._kernels import KernelTypeError, entry_points
from lattices._kernels import extended as extended_kernels
from lattices._kernels import hexmesh as hexmesh_kernels
from lattices._kernels import newton
from lattices.geometry import hexmesh
from lattices.inversion import BezierVolume

#: The tolerance of `lattices.invert` relative to the volume size.
TOL = 1e-10


def curved_volume(seed=0):
    """A tricubic Bezier volume bent along an arc of 2.5 rad, thickening outwards, slightly perturbed."""
    g = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3, indexing="ij"), axis=-1)
    theta = (g[..., 0] - 0.5) * 2.5
    radius = 1.0 + 0.6 * g[..., 2]
    net = np.stack([radius * np.sin(theta), g[..., 1] + 0.2 * g[..., 0] ** 2, radius * np.cos(theta)], axis=-1)
    return BezierVolume(net + 0.03 * np.random.default_rng(seed).normal(size=net.shape))


def edited_volumes():
    """The Bezier cells of an extended lattice edited from a B-spline box (mixed degrees)."""
    box = lt.Parallelepiped(np.zeros(3), np.eye(3), shape=(6, 5, 4), basis="bspline", degree=(3, 2, 2))
    moved = box.rest.copy()
    moved[:, 2] += 0.15 * np.sin(np.pi * moved[:, 0])
    moved[:, 0] += 0.1 * moved[:, 1] ** 2
    return list(lt.Extended.from_edited(box, moved).volumes)


def finest_volumes(count=6):
    """Degree-1 Bezier volumes of some finest cells of a curved Catmull-Clark lattice."""
    mesh = hexmesh.HexMesh.grid((4, 4, 4), size=1.0)
    vertices = mesh.vertices + 0.05 * np.sin(4.0 * mesh.vertices[:, [1, 2, 0]])
    fine = hexmesh.HexMesh(vertices, mesh.hexes).subdivide(2)
    picks = np.random.default_rng(3).choice(fine.n_cells, count, replace=False)
    volumes = []
    for c in picks:
        net = np.empty((2, 2, 2, 3))
        corners = hexmesh.CORNER_PARAMS
        net[corners[:, 0], corners[:, 1], corners[:, 2]] = fine.vertices[fine.hexes[c]]
        volumes.append((fine, int(c), BezierVolume(net)))
    return volumes


def starts_and_points(volume, n, seed):
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-0.05, 1.05, (n, 3))
    points = volume.evaluate(truth)
    grid = inversion._grid_start(volume, 2 * max(volume.degree) + 1)
    return truth, points, inversion._starts(volume, volume._frame, points, "auto", grid)


def assert_agrees_with_the_reference(volume, points, start, max_iter=50):
    tol_abs = TOL * volume.size
    ref_params, ref_converged, ref_iterations = inversion._newton(volume, points, start, tol_abs, max_iter)
    params, converged, iterations = inversion._compiled_newton(volume, points, start, tol_abs, max_iter)
    assert (converged == ref_converged).mean() >= 0.995
    both = converged & ref_converged
    assert both.mean() >= 0.8                   # the rest need subdivision
    assert np.abs(params[both] - ref_params[both]).max() <= 1e-9
    assert (iterations == ref_iterations).mean() >= 0.98
    residual = np.linalg.norm(volume.evaluate(params[converged]) - points[converged], axis=1)
    assert residual.max() <= tol_abs * (1 + 1e-6)


def test_the_compiled_newton_agrees_with_the_reference_on_curved_tricubic_cells():
    for seed in range(3):
        volume = curved_volume(seed)
        _, points, start = starts_and_points(volume, 3000, seed)
        assert_agrees_with_the_reference(volume, points, start)


def test_the_compiled_newton_agrees_with_the_reference_on_the_cells_of_an_edited_lattice():
    for c, volume in enumerate(edited_volumes()):
        _, points, start = starts_and_points(volume, 400, c)
        assert_agrees_with_the_reference(volume, points, start)


def test_the_compiled_newton_agrees_with_the_reference_on_catmull_clark_finest_cells():
    for c, (_, _, volume) in enumerate(finest_volumes()):
        _, points, start = starts_and_points(volume, 400, c)
        assert_agrees_with_the_reference(volume, points, start)


def test_the_plain_rules_find_the_roots_of_the_reference():
    """`invert_trilinear` (plain rules, corner-by-corner evaluation) on finest cells: the reference's roots."""
    for c, (fine, cell, volume) in enumerate(finest_volumes()):
        truth, points, _ = starts_and_points(volume, 400, 10 + c)
        params, residual = hexmesh.invert_trilinear(fine.vertices, fine.hexes, np.full(len(points), cell), points)
        assert np.all(residual <= 1e-12)
        reference = lt.invert(volume, points, tol=1e-12)
        np.testing.assert_allclose(params, reference.params, atol=1e-9)
        np.testing.assert_allclose(params, truth, atol=1e-9)


def test_the_power_form_is_the_cubic_bspline():
    """Tricubic blocks in power form evaluate as their Bezier form (`BSPLINE_TO_BEZIER`)."""
    rng = np.random.default_rng(4)
    block = rng.normal(size=(4, 4, 4, 3))
    convert = hexmesh.BSPLINE_TO_BEZIER
    bezier = BezierVolume(np.einsum("ai,bj,ck,ijkd->abcd", convert, convert, convert, block))
    cells = hexmesh._TRICUBIC
    work = np.empty((8, 5))
    jac = np.empty((3, 3))
    for x in rng.uniform(-0.2, 1.2, (20, 3)):
        norm = newton.value_jacobian(block.reshape(64, 3), np.arange(64), cells.taps, cells.shape, cells.forms,
                                     cells.basis, x, np.zeros(3), work, jac)
        point, jacobian = bezier.evaluate_with_jacobian(x[None])
        np.testing.assert_allclose(work[6, :3], point[0], atol=1e-12)
        np.testing.assert_allclose(jac, jacobian[0], atol=1e-12)
        assert norm == pytest.approx(np.linalg.norm(point[0]), rel=1e-14)


def test_invert_blocks_uses_the_one_newton_on_tricubic_blocks():
    mesh = hexmesh.HexMesh.grid((6, 6, 6), size=1.0)
    cells, blocks = hexmesh.regular_blocks(mesh)
    vertices = mesh.vertices + 0.03 * np.sin(5.0 * mesh.vertices)
    rng = np.random.default_rng(5)
    rows = rng.integers(0, len(cells), 500)
    truth = rng.uniform(0.0, 1.0, (500, 3))
    convert = hexmesh.BSPLINE_TO_BEZIER
    points = np.empty((500, 3))
    for r in np.unique(rows):
        block = vertices[blocks[r]]
        volume = BezierVolume(np.einsum("ai,bj,ck,ijkd->abcd", convert, convert, convert, block))
        points[rows == r] = volume.evaluate(truth[rows == r])
    params, residual = hexmesh.invert_blocks(vertices, blocks.reshape(-1, 64), rows, points)
    assert np.all(residual <= 1e-12)
    np.testing.assert_allclose(params, truth, atol=1e-9)


def forms_of(array):
    """The array in the forms a caller may hand over: C, read-only, a strided view, Fortran order."""
    array = np.asarray(array)
    frozen = array.copy()
    frozen.flags.writeable = False
    strided = np.stack([array, array], axis=-1)[..., 0]
    return [array.copy(), frozen, strided, np.asfortranarray(array)]


FAMILIES = (newton, extended_kernels, hexmesh_kernels)


def test_each_entry_point_compiles_one_specialisation_whatever_the_layout():
    rng = np.random.default_rng(6)
    mesh = hexmesh.HexMesh.grid((5, 5, 5), size=1.0)
    vertices = mesh.vertices + 0.02 * np.sin(3.0 * mesh.vertices)
    cells = rng.integers(0, mesh.n_cells, 200)
    q = rng.uniform(0.0, 1.0, (200, 3))
    points = np.einsum("nj,njk->nk", hexmesh.trilinear_weights(q), vertices[mesh.hexes[cells]])
    regular, blocks = hexmesh.regular_blocks(mesh)
    rows = rng.integers(0, len(regular), 200)
    fine = mesh.subdivide(1)
    volume = curved_volume()
    for v, h, c, p in zip(forms_of(vertices), forms_of(mesh.hexes), forms_of(cells), forms_of(points)):
        hexmesh.invert_trilinear(v, h, c, p)
        hexmesh.invert_blocks(v, forms_of(blocks.reshape(-1, 64))[1], rows, p)
        hexmesh.invert_blended(v, blocks.reshape(-1, 64), rows, regular, np.ones((len(regular), 8)), fine.vertices,
                               fine.hexes, 1, p)
        lt.invert(volume, p)
    box = lt.Parallelepiped(np.zeros(3), np.eye(3), shape=(5, 4, 4), basis="bspline", degree=(3, 2, 2))
    moved = box.rest.copy()
    moved[:, 2] += 0.1 * np.sin(np.pi * moved[:, 0])
    edited = lt.Extended.from_edited(box, moved)
    lattices_cc = [lt.CatmullClark.box((4, 4, 4), levels=1), lt.CatmullClark.box((5, 5, 5), levels=1, adaptive=True)]
    for p in forms_of(rng.uniform(0.05, 0.95, (300, 3))):
        binding = edited.bind(p)
        edited.deform(binding, edited.rest + 0.01)
        for lattice in lattices_cc:
            binding = lattice.bind(p)
            lattice.deform(binding, lattice.rest * 1.01)
    work, jac = np.empty((8, 5)), np.empty((3, 3))
    cell = hexmesh._TRICUBIC
    for x in forms_of(np.full(3, 0.5)):
        newton.value(vertices, forms_of(np.arange(64))[2], cell.taps, cell.shape, cell.forms, cell.basis, x,
                     np.zeros(3), work)
        newton.value_jacobian(vertices, np.arange(64), cell.taps, cell.shape, cell.forms, cell.basis, x, np.zeros(3),
                              work, jac)
    declared = [k for k in entry_points() if any(k.__module__ == f.__name__ for f in FAMILIES)]
    names = {k.__name__ for k in declared}
    assert {"invert_damped", "invert_plain", "invert_candidates", "value", "value_jacobian", "candidate_cells", "weight_rows",
            "invert_blended", "add_displacements"} <= names
    for k in declared:
        assert k.floats == (np.dtype(np.float64),), k
        assert len(k.signatures) == 1, (k, k.signatures)
        for signature in k.signatures:
            for name, t in zip(k.names, signature):
                if hasattr(t, "layout"):
                    assert t.layout == "C", (k, name, t)
                    assert t.mutable == (name in k.outputs), (k, name, t)


def test_undeclared_dtypes_are_refused():
    cell = hexmesh._TRICUBIC
    with pytest.raises(KernelTypeError):
        newton.value(np.zeros((64, 3), dtype=np.float32), np.arange(64), cell.taps, cell.shape, cell.forms,
                     cell.basis.astype(np.float32), np.full(3, 0.5, dtype=np.float32), np.zeros(3, dtype=np.float32),
                     np.empty((8, 5), dtype=np.float32))


@pytest.mark.parametrize("threads", [1, 2])
def test_chunks_give_the_same_bits_whatever_their_size_and_the_thread_count(monkeypatch, threads):
    # Binds and deforms run their kernels over chunks of newton.ROWS points on Python threads; each point
    # writes only its own rows, so neither the chunk size nor the thread count changes a bit.
    rng = np.random.default_rng(7)
    points = rng.uniform(0.05, 0.95, (3000, 3))
    volume = curved_volume()
    targets = volume.evaluate(rng.uniform(0.0, 1.0, (3000, 3)))
    box = lt.Parallelepiped(np.zeros(3), np.eye(3), shape=(5, 5, 5), basis="bspline", degree=3)
    moved = box.rest.copy()
    moved[:, 2] += 0.1 * np.sin(np.pi * moved[:, 0])
    edited = lt.Extended.from_edited(box, moved)
    lattice = lt.CatmullClark.box((4, 4, 4), levels=1, adaptive=True)

    def run():
        cc = lattice.bind(points)
        ext = edited.bind(points)
        return (cc.params, cc.weights.toarray(), lattice.deform(cc, lattice.rest * 1.01), ext.params,
                ext.weights.toarray(), lt.invert(volume, targets).params)

    previous = lt.set_threads(1)
    try:
        whole = run()
        lt.set_threads(min(threads, lt.threads.max_threads()))
        monkeypatch.setattr(newton, "ROWS", 97)
        chunked = run()
    finally:
        lt.set_threads(previous)
    for a, b in zip(whole, chunked):
        assert np.array_equal(a, b)
