"""Speed of the analytic, curve and axial deformers on large point sets.

``run(quick)`` returns one row per case, ``{"section", "case", "median_ms",
"runs", "target_ms"}``: the median wall time (``time.perf_counter``) of
several runs.  ``quick`` uses 10^5 points instead of 10^6 (targets scaled).
Run alone: ``python experiments/bench_deformers.py [--quick]``.
"""

from __future__ import annotations


import numpy as np

import lattices
from lattices.timing import median_time


def _median_ms(func, runs):
    return median_time(func, runs)[0]


def _helix(n):
    s = np.linspace(0.0, 1.0, n)
    return np.c_[np.cos(6 * s), np.sin(6 * s), 2 * s]


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows (see the module docstring).

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.
    """
    n = 10 ** 4 if smoke else 10 ** 5 if quick else 10 ** 6
    label = f"1e{int(round(np.log10(n)))}"
    factor = n / 10 ** 6
    runs = 1 if smoke else 3 if quick else 5
    rng = np.random.default_rng(0)
    points = rng.uniform([-1.5, -1.5, -0.5], [1.5, 1.5, 2.5], (n, 3))
    rows = []

    barr = [("Affine", lattices.Affine(np.diag([1.1, 0.9, 1.0]), [0.1, 0.0, 0.0])),
            ("Taper", lattices.Taper("z", (0.0, 2.0, 1.0, 0.5), bounds=(0.0, 2.0))),
            ("Twist", lattices.Twist("z", 1.0, bounds=(0.0, 2.0))),
            ("Bend", lattices.Bend("z", "x", 0.5, center=1.0, bounds=(0.0, 2.0)))]
    for name, deformer in barr:
        binding = deformer.bind(points)
        rows.append({"section": "Barr", "case": f"{name} {label} points",
                     "median_ms": _median_ms(lambda: deformer.deform(binding), runs), "runs": runs,
                     "target_ms": 50 * factor})

    curve_runs = 3
    for name, curve in [("Polyline", lattices.Polyline(_helix(201))),
                        ("BSplineCurve", lattices.BSplineCurve(_helix(203))),
                        ("CatmullRom", lattices.CatmullRom(_helix(201)))]:
        rows.append({"section": "Curves", "case": f"{name} closest {label} points vs {curve.n_pieces} pieces",
                     "median_ms": _median_ms(lambda: curve.closest(points), curve_runs), "runs": curve_runs,
                     "target_ms": 1000 * factor})

    axis = lattices.BSplineCurve(_helix(41))
    for radius in (0.5, 5.0):
        deformer = lattices.AxialDeformer(axis, radius=radius)
        box = {}

        def bind():
            box["binding"] = deformer.bind(points)

        bind_ms = _median_ms(bind, curve_runs)
        binding = box["binding"]
        share = f"{100 * binding.inside.mean():.0f}% inside"
        rows.append({"section": "Axial", "case": f"bind {label} points, radius {radius} ({share})",
                     "median_ms": bind_ms, "runs": curve_runs, "target_ms": 2000 * factor})
        rotation = lattices.Twist("z", 0.3).deform(lattices.Twist("z", 0.3).bind(axis.control_points))
        pose = rotation + [0.2, 0.0, 0.1]
        rows.append({"section": "Axial", "case": f"re-pose {label} points, radius {radius} ({share})",
                     "median_ms": _median_ms(lambda: deformer.deform(binding, pose), runs), "runs": runs,
                     "target_ms": 100 * factor})
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^5 points instead of 10^6); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^5 points instead of 10^6", argv)


if __name__ == "__main__":
    raise SystemExit(main())
