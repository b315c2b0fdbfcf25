"""The natural-neighbour family: Sibson / Laplace coordinates and the Dirichlet deformer compile one
specialisation per entry point whatever form the arrays take, and none for a constant."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay_all
from lattices._kernels import sibson as family

ENTRY_POINTS = {"orientations", "merge_slivers", "locate", "natural_neighbour_rows", "smoothed_rows", "add_weighted"}


def _run_everything():
    """Every entry point, in 2-D and 3-D, Sibson and Laplace, every degree, on grids that need the merges."""
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.4, 0.4, (400, 3))
    for degree in (1, 2, 3):
        dffd = lt.Dirichlet.around(points, controls=24, degree=degree)
        dffd.deform(dffd.bind(points), dffd.rest + 0.01 * rng.standard_normal(dffd.rest.shape))
    flat = rng.uniform(0.0, 1.0, (200, 2))
    dffd = lt.Dirichlet(rng.uniform(0.0, 1.0, (20, 2)), degree=3, coordinates="laplace")
    dffd.deform(dffd.bind(flat), dffd.rest * 1.01)
    # a noisy grid: slivers merged with their neighbours and flat simplices on the hull
    grid = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid + 1e-9 * rng.standard_normal(grid.shape)
    frozen = rng.uniform(0.0, 1.0, (300, 3))
    frozen.flags.writeable = False
    lt.sibson_coordinates(grid, frozen[::2])
    lt.sibson_coordinates(grid[:, :2][::4] + [[0.0, 0.0]], np.asfortranarray(flat), coordinates="laplace")


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(monkeypatch):
    with record(monkeypatch) as calls:
        _run_everything()
    seen = replay_all(calls, "sibson")
    assert set(seen) == ENTRY_POINTS
    for name in sorted(ENTRY_POINTS):
        assert_one_specialisation_per_dtype(getattr(family, name))


COLD = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
from test_sibson_kernels import _run_everything
from lattices._kernels import Kernel, sibson as family
_run_everything()
print(json.dumps({name: [str(s) for s in f.signatures] for name, f in vars(family).items()
                  if hasattr(f, "signatures") and not isinstance(f, Kernel)}))
"""


@pytest.mark.slow
def test_the_compiled_helpers_compile_once(tmp_path):
    # A constant passed from compiled code would compile a Literal[int] variant of a helper.  Helpers
    # compile only along with an entry point (a cached entry point carries them), hence the fresh process
    # and empty cache.  Each compiles once, but _lifted, which reads the writable planes merge_slivers fills
    # and the read-only planes of the queries.
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONWARNINGS": "ignore"}
    result = subprocess.run([sys.executable, "-c", COLD, str(Path(__file__).resolve().parent)], env=env,
                            capture_output=True, text=True, timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    helpers = json.loads(result.stdout.strip().splitlines()[-1])
    assert {"_lifted", "_outward", "_adopt"} <= {name for name, s in helpers.items() if s}
    for name, signatures in helpers.items():
        assert len(signatures) <= (2 if name == "_lifted" else 1), (name, signatures)
        assert not any("Literal" in signature for signature in signatures), (name, signatures)


def test_huge_weight_matrices_fall_back_to_scipy_with_the_same_values():
    # scipy keeps int32 indices up to 2^31 entries; a matrix with int64 ones deforms through scipy.
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.4, 0.4, (200, 3))
    dffd = lt.Dirichlet.around(points, controls=20)
    binding = dffd.bind(points)
    pose = dffd.rest + 0.05 * rng.standard_normal(dffd.rest.shape)
    expected = dffd.deform(binding, pose)
    weights = binding.weights
    weights.indices = weights.indices.astype(np.int64)
    weights.indptr = weights.indptr.astype(np.int64)
    np.testing.assert_allclose(dffd.deform(binding, pose), expected, rtol=0, atol=1e-14)


def test_a_query_that_outgrows_the_work_arrays_is_computed_again_with_larger_ones():
    # Sites on a sphere: a query at the centre is in every circumsphere, its cavity is the whole
    # triangulation and its 300 natural neighbours overflow the first work arrays (64 neighbours).
    rng = np.random.default_rng(8)
    sites = rng.standard_normal((300, 3))
    sites /= np.linalg.norm(sites, axis=1)[:, None]
    queries = np.vstack([0.2 * rng.standard_normal((20, 3)), [[0.0, 0.0, 0.0]], 0.2 * rng.standard_normal((20, 3))])
    for coordinates in ("sibson", "laplace"):
        weights = lt.sibson_coordinates(sites, queries, coordinates=coordinates)
        assert weights.getnnz(axis=1)[20] == 300
        np.testing.assert_allclose(weights @ sites, queries, atol=1e-13, rtol=0)
        np.testing.assert_allclose(np.asarray(weights.sum(axis=1)).ravel(), 1.0, atol=1e-14, rtol=0)
        # the queries before and after the large one: the same bits as computed alone
        for rows in (slice(0, 20), slice(21, 41)):
            alone = lt.sibson_coordinates(sites, queries[rows], coordinates=coordinates)
            part = weights[rows]
            assert np.array_equal(part.indptr, alone.indptr) and np.array_equal(part.indices, alone.indices)
            assert part.data.tobytes() == alone.data.tobytes()


def test_the_per_simplex_passes_do_not_depend_on_how_many_simplices_they_see():
    # determinants and lifted_hyperplanes run elementwise in numpy: a simplex's values are the same
    # whether it is computed with all the others or alone.
    from lattices.geometry.sibson import (COSPHERICAL, FLAT, SLIVER, NaturalNeighbours, determinants,
                                          lifted_hyperplanes)

    rng = np.random.default_rng(9)
    grid = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    for sites in (grid + 1e-12 * rng.standard_normal(grid.shape), rng.uniform(0.0, 1.0, (60, 2))):
        nn = NaturalNeighbours(sites)
        scaled, simplices, orientation = nn._scaled, nn.simplices, nn.orientation
        everything = determinants(scaled, simplices) + lifted_hyperplanes(scaled, simplices, orientation,
                                                                          COSPHERICAL, SLIVER, FLAT)
        quality = everything[4]
        assert (quality < SLIVER).any() or sites.shape[1] == 2          # the grid has slivers to orthogonalise
        for t in rng.choice(len(simplices), 25, replace=False):
            alone = determinants(scaled, simplices[t:t + 1]) + lifted_hyperplanes(
                scaled, simplices[t:t + 1], orientation[t:t + 1], COSPHERICAL, SLIVER, FLAT)
            for whole, single in zip(everything, alone):
                assert whole[t:t + 1].tobytes() == single.tobytes()
