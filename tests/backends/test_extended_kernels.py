"""The compiled Newton bind of extended lattices against a per-cell loop over `lattices.invert`."""

from math import comb

import numpy as np
import pytest

import lattices as lt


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
    assert np.abs(binding.params[inside] - params[inside]).max() <= 1e-8
    expected = reference_weights(lattice, cell, params)
    assert np.abs(binding.weights.toarray()[same] - expected[same]).max() <= 1e-8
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
