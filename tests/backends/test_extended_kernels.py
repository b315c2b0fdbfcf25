"""The compiled Newton bind of extended lattices against a per-cell loop over `lattices.invert`."""

from math import comb

import numpy as np
import pytest

import lattices as lt
import lattices.threads  # noqa: F401  (lt.threads below)

#: Parameters and weights of the compiled pass and of the per-cell loop agree to this.
ROUND_OFF = 1e-12


def edited(cells_per_axis=2):
    box = lt.Parallelepiped(np.zeros(3), np.eye(3), shape=cells_per_axis + 3, basis="bspline", degree=3)
    moved = box.rest.copy()
    moved[:, 2] += 0.15 * np.sin(np.pi * moved[:, 0])
    moved[:, 1] += 0.1 * moved[:, 0] * moved[:, 2]
    return lt.Extended.from_edited(box, moved)


def cylinder():
    return lt.Extended.cylinder([0, 0, 0], [0, 0, 1], 1.0, 2.0, sectors=4, layers=2)


def sample(lattice, n, seed):
    rng = np.random.default_rng(seed)
    low, high = lattice.rest.min(axis=0), lattice.rest.max(axis=0)
    return low - 0.05 + rng.random((n, 3)) * (high - low + 0.1)


def reference(lattice, points):
    """Cell by cell, each point's first cell whose inversion (Newton, then subdivision) holds it."""
    n = len(points)
    cell = np.full(n, -1)
    params = np.zeros((n, 3))
    margin = 1e-9 * lattice.size
    for c, volume in enumerate(lattice.volumes):
        low, high = volume.bounding_box
        rows = np.flatnonzero(np.all((points >= low - margin) & (points <= high + margin), axis=1) & (cell < 0))
        if rows.size:
            result = lt.invert(volume, points[rows], "newton", lattice.tol, lattice.max_iter)
            take = rows[result.inside]
            cell[take] = c
            params[take] = result.params[result.inside]
    return cell, params


def reference_weights(lattice, cell, params):
    """Bernstein products of each point's cell, mapped through the extraction (if any)."""
    degree = lattice.degree
    n_columns = lattice.n_controls if lattice.extraction is None else lattice.extraction.shape[0]
    weights = np.zeros((len(cell), n_columns))
    for p in np.flatnonzero(cell >= 0):
        per_axis = [np.array([comb(d, i) * x ** i * (1 - x) ** (d - i) for i in range(d + 1)])
                    for d, x in zip(degree, params[p])]
        product = np.multiply.outer(np.multiply.outer(per_axis[0], per_axis[1]), per_axis[2])
        np.add.at(weights[p], lattice.cells[cell[p]].ravel(), product.ravel())
    if lattice.extraction is not None:
        weights = weights @ lattice.extraction.toarray()
    return weights


@pytest.mark.parametrize("build", [edited, cylinder], ids=["edited", "cylinder"])
def test_compiled_newton_bind_agrees_with_the_per_cell_inversion(build):
    lattice = build()
    points = sample(lattice, 1500, seed=1)
    binding = lattice.bind(points)
    cell, params = reference(lattice, points)
    assert np.array_equal(binding.inside, cell >= 0)
    # A point on a shared face may be taken by either neighbour: same place, other parameters.
    same = binding.cell == cell
    assert same.mean() > 0.99
    inside = binding.inside & same
    # The same iteration from another start: the same root, to round-off.
    assert np.abs(binding.params[inside] - params[inside]).max() <= ROUND_OFF
    expected = reference_weights(lattice, cell, params)
    assert np.abs(binding.weights.toarray()[same] - expected[same]).max() <= ROUND_OFF
    # Every inside point's parameters map back onto it.
    for c in np.unique(binding.cell[binding.inside]):
        rows = np.flatnonzero(binding.cell == c)
        residual = np.linalg.norm(lattice.volumes[c].evaluate(binding.params[rows]) - points[rows], axis=1)
        assert residual.max() <= 1e-9 * lattice.size
    assert np.all(binding.converged[binding.inside])


@pytest.mark.skipif(lt.threads.max_threads() < 2, reason="needs two threads")
def test_compiled_newton_bind_is_the_same_on_one_thread_and_many():
    lattice = edited()
    points = sample(lattice, 40000, seed=2)
    previous = lt.set_threads(1)
    try:
        serial = lattice.bind(points)
        lt.set_threads(lt.threads.max_threads())
        parallel = lattice.bind(points)
    finally:
        lt.set_threads(previous)
    for key in serial.arrays:
        assert np.array_equal(serial.arrays[key], parallel.arrays[key]), key
    assert (serial.weights != parallel.weights).nnz == 0


def bernstein_and_derivative(degree, x):
    """``C(n, i) x^i (1 - x)^(n - i)`` and its derivative, term by term."""
    values = np.array([comb(degree, i) * x ** i * (1 - x) ** (degree - i) for i in range(degree + 1)])
    slopes = np.array([comb(degree, i) * ((i * x ** (i - 1) if i else 0.0) * (1 - x) ** (degree - i)
                                          - (x ** i * (degree - i) * (1 - x) ** (degree - i - 1) if degree - i else 0.0))
                       for i in range(degree + 1)])
    return values, slopes


@pytest.mark.parametrize("degree", [(3, 3, 3), (2, 3, 1), (4, 2, 3)])
def test_cell_evaluation_against_the_bernstein_sum(degree):
    from lattices._kernels.newton import value, value_jacobian
    rng = np.random.default_rng(sum(degree))
    net = rng.normal(size=tuple(d + 1 for d in degree) + (3,))
    taps = np.arange(net.size // 3)
    cell = (net.reshape(-1, 3), taps, taps, np.array(net.shape[:3]), np.zeros(3, dtype=np.int64), np.zeros((3, 1, 1)))
    target = rng.normal(size=3)
    work = np.empty((8, max(degree) + 2))
    for x in np.vstack([rng.uniform(-0.2, 1.2, (20, 3)), [[0, 0, 0], [1, 1, 1], [0, 1, 0.5]]]):
        per_axis = [bernstein_and_derivative(d, v) for d, v in zip(degree, x)]
        (b0, d0), (b1, d1), (b2, d2) = per_axis
        point = np.einsum("i,j,k,ijkd->d", b0, b1, b2, net)
        jacobian = np.stack([np.einsum("i,j,k,ijkd->d", d0, b1, b2, net), np.einsum("i,j,k,ijkd->d", b0, d1, b2, net),
                             np.einsum("i,j,k,ijkd->d", b0, b1, d2, net)], axis=1)
        jac = np.empty((3, 3))
        norm = value_jacobian(*cell, x, target, work, jac)
        residual = work[6, :3].copy()
        np.testing.assert_allclose(residual, point - target, atol=1e-12)
        np.testing.assert_allclose(jac, jacobian, atol=1e-12)
        assert norm == np.sqrt(np.sum(residual ** 2))
        # The value alone is the same arithmetic, bit for bit.
        assert value(*cell, x, target, work) == norm
        assert np.array_equal(work[6, :3], residual)


def box_of_cells():
    return lt.Extended.box(np.zeros(3), np.diag([1.0, 2.0, 1.5]), cells=(2, 3, 2))


def mixed_bspline():
    box = lt.Parallelepiped(np.zeros(3), np.eye(3), shape=(6, 5, 4), basis="bspline", degree=(3, 2, 2))
    moved = box.rest.copy()
    moved[:, 2] += 0.15 * np.sin(np.pi * moved[:, 0])
    return lt.Extended.from_edited(box, moved)


def unfactored_extraction():
    """One tricubic cell whose Bezier points mix in extra controls at random: no per-axis factors."""
    rng = np.random.default_rng(5)
    rest = lt.Extended.box(np.zeros(3), np.eye(3)).rest
    controls = np.vstack([rest, rng.uniform(0, 1, (10, 3))])
    mix = np.zeros((64, controls.shape[0]))
    mix[np.arange(64), np.arange(64)] = 0.9
    mix[np.arange(64), 64 + rng.integers(0, 10, 64)] += 0.1
    return lt.Extended(controls, np.arange(64).reshape(1, 4, 4, 4), extraction=mix)


@pytest.mark.parametrize("build, kind", [(edited, "tensor"), (mixed_bspline, "tensor"), (cylinder, "slots"),
                                         (box_of_cells, "slots"), (unfactored_extraction, "dense")],
                         ids=["edited", "mixed-bspline", "cylinder", "box", "unfactored"])
def test_weight_rows_agree_with_the_bernstein_products(build, kind):
    lattice = build()
    binding = lattice.bind(sample(lattice, 600, seed=3))
    assert lattice._cell_maps()["kind"] == kind          # each assembly path is exercised
    weights = binding.weights
    assert weights.has_sorted_indices
    expected = reference_weights(lattice, binding.cell, binding.params)
    np.testing.assert_allclose(weights.toarray(), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(weights.sum(axis=1)).ravel(), binding.inside.astype(float), atol=1e-13)


@pytest.mark.parametrize("build", [edited, box_of_cells, cylinder], ids=["edited", "box", "cylinder"])
def test_points_on_cell_faces_edges_and_corners(build):
    """Points at parameters 0, 1 and a hair inside or outside them: the compiled pass against the per-cell loop.

    A point on a shared face may be taken by either neighbour; the deformed
    point is the same (C0 across the face), and its parameters map back onto it.
    """
    lattice = build()
    levels = np.array([-1e-11, 0.0, 1e-12, 0.5, 1 - 1e-12, 1.0, 1 + 1e-11])
    grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1).reshape(-1, 3)
    points = np.vstack([volume.evaluate(grid) for volume in lattice.volumes])
    binding = lattice.bind(points)
    cell, params = reference(lattice, points)
    assert np.array_equal(binding.inside, cell >= 0)
    assert binding.inside.all()
    pose = lattice.rest + np.random.default_rng(6).normal(0, 0.05, lattice.rest.shape)
    expected = points + reference_weights(lattice, cell, params) @ (pose - lattice.rest)
    np.testing.assert_allclose(lattice.deform(binding, pose), expected, atol=1e-9)
    for c in np.unique(binding.cell):
        rows = np.flatnonzero(binding.cell == c)
        assert np.all((binding.params[rows] >= 0) & (binding.params[rows] <= 1))
        residual = np.linalg.norm(lattice.volumes[c].evaluate(binding.params[rows]) - points[rows], axis=1)
        assert residual.max() <= 1e-9 * lattice.size


def test_points_newton_cannot_place_go_to_the_subdivision_fallback():
    """With too few Newton iterations for a strongly bent cell, the subdivision fallback takes the rest."""
    from lattices.backends.extended import MERGE
    g = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3, indexing="ij"), axis=-1)
    theta = (g[..., 0] - 0.5) * 3.5                      # a 200 degree arc
    radius = 1.0 + 0.6 * g[..., 2]
    net = np.stack([radius * np.sin(theta), g[..., 1], radius * np.cos(theta)], axis=-1)
    lattice = lt.Extended.from_cells(net.reshape(-1, 3), np.arange(64).reshape(1, 4, 4, 4), max_iter=3)
    params = np.random.default_rng(7).uniform(0, 1, (1000, 3))
    points = np.vstack([lattice.volumes[0].evaluate(params), [[0.0, 0.5, 3.0]]])     # the last: outside
    n = len(points)
    report = (np.full(n, -1), np.zeros((n, 3)), np.zeros(n, bool), np.full(n, np.inf), np.zeros(n, np.int64),
              np.zeros(n, bool), np.zeros(n, bool))
    lattice._newton_pass(points, MERGE * lattice.size, *report)
    inside, attempted = report[5], report[6]
    left = np.flatnonzero(attempted & ~inside)
    assert 0 < left.size < n                             # Newton alone does not place every point
    binding = lattice.bind(points)
    assert binding.inside[:-1].all() and not binding.inside[-1]
    assert np.all(binding.converged[:-1])
    np.testing.assert_allclose(binding.params[:-1], params, atol=1e-8)
    # The fallback's points: subdivision in the cell, as `lattices.invert` does it.
    direct = lt.invert(lattice.volumes[0], points[left], "subdivision", lattice.tol, lattice.max_iter, fallback=False)
    assert np.array_equal(binding.inside[left], direct.inside)
    np.testing.assert_allclose(binding.params[left], direct.params, atol=1e-12)
    assert np.array_equal(binding.iterations[left] > report[4][left], np.ones(left.size, bool))
    assert np.abs(binding.weights.sum(axis=1).A.ravel() - binding.inside).max() <= 1e-13
