"""The tensor-lattice families (bind, basis values, re-pose): one specialisation per entry point and dtype.

Parallelepipeds of both bases, in 3-D and 2-D, bind and re-pose points in
float64 and float32, C-contiguous, read-only, Fortran-ordered and strided,
with dense edits (each cell's polynomial), single-control edits (the
contraction), Jacobians and assembled weights, their calls recorded; every
entry point of ``lattices._kernels.tensor_bind``, ``tensor_basis`` and
``tensor_repose`` is then called again with its inputs in every form
(`kernel_forms`), which must give the same bits and compile nothing new.
The re-pose variants per degree are separate entry points, each compiled
once per dtype, and a second process loads them from the cache.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay
from lattices._kernels import entry_points
from lattices._kernels import tensor_basis, tensor_bind, tensor_repose

FAMILIES = {module.__name__ for module in (tensor_bind, tensor_basis, tensor_repose)}

#: Lattices reaching every kind of variant: quartic fused pass (5^3 Bernstein), cubic fused pass
#: (cubic B-splines), row-by-row passes, written-out contraction rows and the general row, 2-D.
LATTICES = [
    dict(shape=(5, 5, 5)),
    dict(shape=(6, 6, 6), basis="bspline", degree=3, outside="fade"),
    dict(shape=(3, 4, 5), outside="clamp"),
    dict(shape=(5, 6, 8), basis="bspline", degree=(2, 3, 5), knots="uniform"),
    dict(shape=(3, 4), outside="fade"),
    dict(shape=(5, 6), basis="bspline", degree=(2, 3)),
]


def _forms(points):
    frozen = points.copy()
    frozen.flags.writeable = False
    return [points, frozen, np.asfortranarray(points), np.repeat(points, 2, axis=1)[:, ::2]]


@pytest.fixture(scope="module")
def calls():
    monkeypatch = pytest.MonkeyPatch()
    rng = np.random.default_rng(30)
    with record(monkeypatch) as recorded:
        for options in LATTICES:
            options = dict(options)
            dim = len(options["shape"])
            lat = lt.Parallelepiped(np.full(dim, -0.1), np.eye(dim) * 1.2, **options)
            points = rng.uniform(-0.2, 1.2, (700, dim))
            dense = lat.rest + rng.normal(0.0, 0.03, lat.rest.shape)
            single = lat.rest.copy()
            single[lat.n_controls // 2] += 0.05
            for dtype in (np.float64, np.float32):
                for form in _forms(points.astype(dtype)):
                    binding = lat.bind(form)
                    lat.deform(binding, dense)
                    lat.deform(binding, single)
                lat.jacobian(binding, dense)
                binding.weights
    return recorded


def _family_calls(calls):
    return [(k, args) for k, args in calls if k.__module__ in FAMILIES]


def test_every_tensor_entry_point_is_reached(calls):
    declared = {k.__name__ for k in entry_points() if k.__module__ in FAMILIES}
    reached = {k.__name__ for k, _ in _family_calls(calls)} | {"block_values"}    # called from compiled code
    assert declared <= reached, declared - reached
    variants = {(k.__name__, id(k)) for k, _ in _family_calls(calls)}
    # 5^3: quartic fused; cubic B-spline: cubic fused; (3, 4, 5): rows of 5 taps; (2, 3, 5): rows of 6 taps.
    assert sum(name == "add_polynomial_3d" for name, _ in variants) == 4
    # Contraction rows of 5 taps (the 5^3 lattice and (3, 4, 5)), of 4 (cubic) and the general row (6 taps).
    assert sum(name == "add_contraction_3d" for name, _ in variants) == 3


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(calls):
    seen = {}
    for kernel, args in _family_calls(calls):
        if id(kernel) not in seen:            # one replay per kernel and dtype is enough
            seen[id(kernel)] = (kernel, set())
        dtypes = seen[id(kernel)][1]
        dtype = next((a.dtype for a in args if isinstance(a, np.ndarray) and a.dtype.kind == "f"), None)
        if dtype not in dtypes:
            dtypes.add(dtype)
            replay(kernel, args)
    for kernel, _ in seen.values():
        assert_one_specialisation_per_dtype(kernel)
    # block_values runs inside the re-pose kernels only: its dispatcher compiles (and holds signatures)
    # only in a process that compiles those callers, not in one that loads them from the cache.
    assert len(tensor_basis.block_values.signatures) <= len(tensor_basis.block_values.floats)


def test_the_polynomial_variants_are_chosen_by_degree_and_made_once():
    assert tensor_repose.polynomial_kernel(4, 4) is tensor_repose.polynomial_kernel(4, 4)
    assert tensor_repose.polynomial_kernel(4, 4) is not tensor_repose.polynomial_kernel(3, 4)
    assert tensor_repose.contraction_kernel(7) is tensor_repose.contraction_kernel(9)       # the general row
    with pytest.raises(ValueError, match="2 to 8"):
        tensor_repose.polynomial_kernel(3, 9)


CACHED = r"""
import json
import numpy as np
import lattices as lt
from lattices._kernels import entry_points
for options in (dict(shape=(3, 3, 3)), dict(shape=(5, 5, 5), basis="bspline", degree=3)):
    lat = lt.Parallelepiped(np.zeros(3), np.eye(3), **options)
    binding = lat.bind(np.random.default_rng(0).random((300, 3)))
    lat.deform(binding, lat.rest + 0.01 * np.arange(lat.rest.size).reshape(lat.rest.shape))
    single = lat.rest.copy()
    single[4] += 0.1
    lat.deform(binding, single)
stats = {}
for k in entry_points():
    if k.__module__.startswith("lattices._kernels.tensor_") and k.signatures:
        stats[f"{k.__name__}-{id(k)}"] = [sum(k.compiled.stats.cache_hits.values()),
                                          sum(k.compiled.stats.cache_misses.values())]
print(json.dumps(stats))
"""


@pytest.mark.slow
def test_a_second_process_loads_every_variant_from_the_cache(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONWARNINGS": "ignore"}
    runs = [subprocess.run([sys.executable, "-c", CACHED], capture_output=True, text=True, env=env, timeout=1200)
            for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr[-3000:]
    cold, warm = (json.loads(run.stdout.strip().splitlines()[-1]) for run in runs)
    names = {key.split("-")[0] for key in warm}
    assert {"fill_windows", "add_polynomial_3d", "add_contraction_3d", "cell_polynomials", "on_edge"} <= names
    assert any(misses > 0 for _, misses in cold.values()), cold
    assert all(hits > 0 and misses == 0 for hits, misses in warm.values()), warm
    assert "compiling" not in runs[1].stderr, runs[1].stderr
