"""A wire's bits do not depend on whether its kernels were compiled in the process or loaded from numba's cache.

Numba caches a kernel together with private copies of the compiled functions
it calls, and a process that compiles a kernel runs the callees' own
machine code instead.  The two copies are optimised in different modules;
under value-changing fast-math flags they round differently, so a wire bound
in a process with a cold cache differed in its last bits from the same call
in a process that loads the cache (issue 26, item 5).  The test runs the
same wire twice in fresh interpreters sharing one ``NUMBA_CACHE_DIR``: the
first compiles every kernel into the empty folder, the second loads them.
"""

import os
import subprocess
import sys
import textwrap

import numpy as np

#: Bind and deform a wire, a curve's closest points and a magnitude blend of two wires; save every array.
SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    import lattices as lt

    rng = np.random.default_rng(1)
    points = rng.uniform(-1.0, 1.0, (400, 3)) * [1.0, 0.6, 0.8]
    x = np.linspace(-1.0, 1.0, 6)
    curve = lt.CatmullRom(np.c_[x, 0.1 * np.sin(3 * x), np.zeros_like(x)])
    wire = lt.Wire(curve, radius=0.5, scale=1.3, rotation=0.8, locators=(lt.Locator(0.5, radius=0.6, twist=0.4),))
    pose = {"curve": curve.control_points + rng.normal(0.0, 0.05, (6, 3)), "strength": 0.8}
    other = lt.Wire(lt.BSplineCurve(np.c_[x, 0.3 + 0.1 * np.sin(3 * x), np.full_like(x, 0.2)]), radius=0.4)
    blend = lt.WireDeformer([wire, other], mode="magnitude", exponent=2.0)
    other_pose = {"curve": other.curve.control_points + 0.05, "strength": 1.0}
    binding = wire.bind(points)
    out = {"deformed": wire.deform(binding, pose), "blended": blend(points, (pose, other_pose))}
    out.update({"binding." + key: value for key, value in binding.arrays.items()})
    out.update(zip(("closest.t", "closest.points", "closest.distances"), curve.closest(points)))
    np.savez(sys.argv[1], **out)
""")


def _run(folder, name):
    path = folder / f"{name}.npz"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(folder / "numba-cache"))
    subprocess.run([sys.executable, "-c", SCRIPT, str(path)], cwd=folder, env=env, check=True, timeout=600)
    with np.load(path) as arrays:
        return {key: arrays[key] for key in arrays.files}


def test_a_cold_cache_and_a_warm_cache_give_the_same_bits(tmp_path):
    cold = _run(tmp_path, "cold")                        # compiles every kernel into the empty cache
    assert any((tmp_path / "numba-cache").rglob("*.nbi")), "the first run wrote no numba cache"
    warm = _run(tmp_path, "warm")                        # loads them
    assert cold.keys() == warm.keys()
    differ = {key: int(np.count_nonzero(cold[key].view(np.uint8) != warm[key].view(np.uint8)))
              for key in cold}
    assert not any(differ.values()), f"bytes that differ between a cold and a warm cache: {differ}"
