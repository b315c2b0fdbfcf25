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

ENTRY_POINTS = {"orientations", "hyperplanes", "locate", "natural_neighbour_rows", "smoothed_rows", "add_weighted"}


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
    # and empty cache.  Each compiles once, but _lifted, which reads the writable planes hyperplanes fills
    # and the read-only planes of the queries.
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONWARNINGS": "ignore"}
    result = subprocess.run([sys.executable, "-c", COLD, str(Path(__file__).resolve().parent)], env=env,
                            capture_output=True, text=True, timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    helpers = json.loads(result.stdout.strip().splitlines()[-1])
    assert {"_lifted", "_outward", "_outward_raw", "_determinant", "_adopt", "_best_fit", "_scratch",
            "_query_row", "_orthogonalise", "_triangle_area"} <= {name for name, s in helpers.items() if s}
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
