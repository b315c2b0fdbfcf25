"""Benchmark of the ``catmull_clark`` back-end: speed, memory and accuracy per level.

* bind 10^5 points at the default level (target 5 s) and re-pose 10^5 and
  10^6 points (targets 5 ms and 50 ms) on a 5 x 5 x 5 lattice around them;
  binding memory per point (the per-point arrays; the lattice-wide
  subdivision matrices the binding carries are reported apart);
* error per level: the deviation from the limit (the uniform tricubic
  B-spline of the ``parallelepiped`` back-end, ``knots="uniform"``) of a
  regular 7 x 7 x 7 lattice under a random pose, in its interior, with the
  bind time of each level -- the trade-off behind the default ``levels``;
* the adaptive gain: bind time and error of ``adaptive=True`` against
  uniform subdivision on an 8 x 8 x 8 lattice (the limit share counts the
  points evaluated exactly as the limit, outside the blended transition
  ring).

Run: ``python experiments/bench_catmull_clark.py [--quick]``.
"""

from __future__ import annotations


import numpy as np

import lattices as lt
from lattices.backends.catmull_clark import LEVELS
from lattices.timing import median_time

SECTION = "Catmull-Clark"
#: Wall-time targets in milliseconds.
BIND_TARGET_MS = 5000.0
DEFORM_TARGET_MS = {10**5: 5.0, 10**6: 50.0}


def _per_point_bytes(binding) -> float:
    per_point = binding.points.nbytes + binding.inside.nbytes + sum(
        binding.arrays[k].nbytes for k in ("mode", "cell", "params"))
    return per_point / binding.n_points


def _lattice_bytes(binding) -> int:
    return binding.nbytes - int(_per_point_bytes(binding) * binding.n_points)


def _reference_error(levels, points, displacement, adaptive=False, runs=1):
    """Max deviation from the uniform cubic B-spline lattice, and the bind time."""
    shape, size = (7, 7, 7), 6.0
    reference = lt.Parallelepiped([0, 0, 0], np.diag([size] * 3), shape=shape, basis="bspline", knots="uniform")
    want = reference.deform(reference.bind(points), reference.rest + displacement)
    lattice = lt.CatmullClark.box(shape, size=size, levels=levels, adaptive=adaptive)
    ms, binding = median_time(lambda: lattice.bind(points), runs)
    deform_ms, moved = median_time(lambda: lattice.deform(binding, lattice.rest + displacement), 5)
    error = float(np.abs(moved - want).max())
    return error, ms, deform_ms


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows (``section``, ``case``, ``median_ms``, ``runs``, ``target_ms`` and measures).

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.

    Parameters
    ----------
    quick : bool
        10^4 points, levels up to 3 and fewer runs (a smoke test); otherwise
        10^5 points (10^6 for re-pose) and levels up to 4.
    """
    rng = np.random.default_rng(0)
    runs = 1 if smoke else 2 if quick else 5
    n = 1_000 if smoke else 10_000 if quick else 100_000
    rows = []
    points = rng.uniform(-1, 1, (n, 3)) * [1.0, 0.8, 0.6]
    lattice = lt.CatmullClark.around(points)
    lattice.bind(points[:100])  # compile the kernels
    bind_ms, binding = median_time(lambda: lattice.bind(points), max(1, runs - 2))
    rows.append({"section": SECTION, "case": f"bind, {n:,} points, {lattice.n_controls} controls, levels={LEVELS}",
                 "median_ms": round(bind_ms, 1), "runs": max(1, runs - 2), "target_ms": BIND_TARGET_MS,
                 "inside_share": float(binding.inside.mean()),
                 "binding_bytes_per_point": round(_per_point_bytes(binding), 1),
                 "lattice_bytes": _lattice_bytes(binding)})
    pose = lattice.rest + rng.normal(0, 0.05, lattice.rest.shape)
    sizes = [n] if quick else [10**5, 10**6]
    for count in sizes:
        if count != n:
            many = rng.uniform(-1, 1, (count, 3)) * [1.0, 0.8, 0.6]
            bound = lattice.bind(many)
        else:
            bound = binding
        ms, _ = median_time(lambda: lattice.deform(bound, pose), runs * 2)
        rows.append({"section": SECTION, "case": f"re-pose, {count:,} points", "median_ms": round(ms, 2),
                     "runs": runs * 2, "target_ms": DEFORM_TARGET_MS.get(count)})

    # Error per level against the limit (the tricubic B-spline), in the interior.
    sample = rng.uniform(2.0, 4.0, (2_000 if quick else 20_000, 3))
    displacement = rng.normal(0, 0.15, (343, 3))
    scale = float(np.abs(displacement).max())
    for levels in range(0, 4 if quick else 5):
        error, ms, deform_ms = _reference_error(levels, sample, displacement, runs=1)
        rows.append({"section": SECTION, "case": f"levels={levels}, 7x7x7 regular, {len(sample):,} points (bind)",
                     "median_ms": round(ms, 1), "runs": 1, "target_ms": None, "deform_ms": round(deform_ms, 2),
                     "max_error": error, "relative_error": error / scale})

    # Adaptive against uniform subdivision on a lattice with regular inner cells.
    shape, size = (8, 8, 8), 7.0
    cloud = rng.uniform(0.4, 6.6, (n, 3))
    for adaptive in (False, True):
        lat = lt.CatmullClark.box(shape, size=size, levels=LEVELS, adaptive=adaptive)
        lat.bind(cloud[:100])
        ms, bound = median_time(lambda lat=lat: lat.bind(cloud), max(1, runs - 3))
        # Points evaluated exactly as the limit: in regular cells all of whose corners are regular (the
        # regular cells next to subdivided ones blend the limit with their finest cells).
        regular = np.zeros(len(cloud), dtype=bool)
        in_regular = np.flatnonzero(bound.mode == 2)
        regular[in_regular] = np.isin(lat.regular_cells[bound.cell[in_regular]], lat.limit_cells)
        rows.append({"section": SECTION, "case": f"{'adaptive' if adaptive else 'uniform'} bind, 8x8x8, "
                     f"levels={LEVELS}, {n:,} points", "median_ms": round(ms, 1), "runs": max(1, runs - 3),
                     "target_ms": None, "inside_share": float(bound.inside.mean()),
                     "limit_share": float(regular.mean())})
    error_uniform, _, _ = _reference_error(LEVELS, sample, displacement)
    error_adaptive, _, _ = _reference_error(LEVELS, sample, displacement, adaptive=True)
    rows.append({"section": SECTION, "case": f"error in regular cells, levels={LEVELS}: uniform vs adaptive",
                 "median_ms": None, "runs": None, "target_ms": None,
                 "max_error": error_uniform, "adaptive_error": error_adaptive})
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^4 points, fewer runs); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^4 points, fewer runs", argv)


if __name__ == "__main__":
    raise SystemExit(main())
