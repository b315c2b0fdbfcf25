"""The kernel layer's declaration holds: every entry point compiles one specialisation per float dtype it serves.

A fresh process runs every contract case on points in every form a user may
hand over (C and Fortran order, a strided view, a read-only array, float32),
then reads each entry point's compiled signatures.  Kernels normalise their
arguments, so the forms must not show: one signature per dtype, every array
C-contiguous, inputs read-only and outputs writeable.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lattices._kernels import FLOATS, Kernel, KernelTypeError, kernel

TESTS = Path(__file__).resolve().parent.parent

SWEEP = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import lattices as lt
from lattices import _kernels
from contract_cases import cases

rng = np.random.default_rng(0)
base = rng.uniform(-0.5, 0.5, (900, 3))
wide = np.ascontiguousarray(np.repeat(base, 2, axis=1))
frozen = base.copy()
frozen.flags.writeable = False
forms = [base, np.asfortranarray(base), wide[:, ::2], frozen, base.astype(np.float32)]
for name, case in cases().items():
    deformer = case.build(base)
    pose = case.random_pose(deformer, np.random.default_rng(1))
    for points in forms:
        binding = deformer.bind(points)
        deformer.deform(binding, pose)
        deformer.deform(binding, deformer.rest)
report = []
for k in _kernels.entry_points():
    signatures = []
    for signature in k.signatures:
        arrays = []
        for name, t in zip(k.names, signature):
            if hasattr(t, "layout"):
                arrays.append([name, str(t.dtype), t.layout, bool(t.mutable)])
        signatures.append(arrays)
    report.append({"kernel": f"{k.__module__}.{k.__name__}", "floats": [f.name for f in k.floats],
                   "outputs": sorted(k.outputs), "signatures": signatures})
print(json.dumps(report))
"""


@pytest.fixture(scope="module")
def sweep():
    result = subprocess.run([sys.executable, "-c", SWEEP, str(TESTS)], capture_output=True, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"}, timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_the_contract_cases_reach_many_kernel_families(sweep):
    used = {entry["kernel"].rsplit(".", 1)[0] for entry in sweep if entry["signatures"]}
    assert len(used) >= 3, used


def test_every_entry_point_compiles_one_specialisation_per_dtype(sweep):
    extra = [f"{e['kernel']}: {len(e['signatures'])} signatures for floats {e['floats']}: {e['signatures']}"
             for e in sweep if len(e["signatures"]) > len(e["floats"])]
    assert not extra, "\n".join(extra)


def test_every_compiled_array_is_c_contiguous_read_only_unless_written(sweep):
    wrong = []
    for entry in sweep:
        for signature in entry["signatures"]:
            for name, dtype, layout, mutable in signature:
                if layout != "C" or mutable != (name in entry["outputs"]):
                    wrong.append(f"{entry['kernel']}({name}): {dtype} layout {layout}, writeable {mutable}")
    assert not wrong, "\n".join(wrong)


# -- the declaration itself, on a kernel of this file -------------------------------------------


def _scaled(points, factor, out):  # pragma: no cover - compiled
    for i in range(points.shape[0]):
        for j in range(points.shape[1]):
            out[i, j] = points[i, j] * factor


SCALED = Kernel(_scaled, floats=FLOATS, outputs=("out",), cache=False)


def test_a_kernel_normalises_its_inputs_to_one_specialisation_per_dtype():
    points = np.arange(12.0).reshape(4, 3)
    frozen = points.copy()
    frozen.flags.writeable = False
    for form in (points, np.asfortranarray(points), np.repeat(points, 2, axis=1)[:, ::2], frozen):
        out = np.empty((4, 3))
        SCALED(form, 2, out)
        np.testing.assert_array_equal(out, 2 * points)
    out32 = np.empty((4, 3), dtype=np.float32)
    SCALED(points.astype(np.float32), np.float32(2.0), out32)
    np.testing.assert_array_equal(out32, 2 * points)
    assert len(SCALED.signatures) == 2
    assert points.flags.writeable and points.flags.c_contiguous  # the caller's array is left as it was


def test_a_kernel_refuses_what_it_does_not_declare():
    points = np.ones((4, 3))
    with pytest.raises(KernelTypeError, match="points has dtype float16"):
        SCALED(points.astype(np.float16), 2.0, np.empty((4, 3)))
    with pytest.raises(KernelTypeError, match="out has dtype float32, the call's floats are float64"):
        SCALED(points, 2.0, np.empty((4, 3), dtype=np.float32))
    with pytest.raises(KernelTypeError, match="output out must be a C-contiguous writeable array"):
        SCALED(points, 2.0, np.empty((3, 4)).T)
    with pytest.raises(TypeError, match="takes 3 arguments"):
        SCALED(points, 2.0)
    with pytest.raises(TypeError, match="no arguments named"):
        kernel(outputs=("result",))(_scaled)
    assert len(SCALED.signatures) <= 2


FRESH = r"""
import numpy as np
from lattices._kernels.affine import affine_rows
from lattices._kernels.arrays import finite_copy
points = np.ones((10, 3))
affine_rows(points, np.eye(3), np.zeros(3), np.empty((10, 3)))
finite_copy(points, np.empty((10, 3)), 1e300)
"""


def test_a_first_compile_says_so_once_and_a_cached_load_says_nothing(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    cold = subprocess.run([sys.executable, "-c", FRESH], capture_output=True, text=True, env=env, check=True)
    assert cold.stderr.count("compiling kernels for first use") == 1, cold.stderr
    warm = subprocess.run([sys.executable, "-c", FRESH], capture_output=True, text=True, env=env, check=True)
    assert "compiling" not in warm.stderr, warm.stderr
