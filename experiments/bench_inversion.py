"""Benchmark of the coordinate-inversion layer and the ``extended`` back-end.

Inverts 10^5 random points of a strongly curved tricubic Bezier volume (an
arc of 2.5 rad, thickening outwards, with a small random perturbation) by
Newton and by subdivision, and binds 10^5 points to a cylindrical extended
lattice.  Reports the median wall time of several runs, the median Newton
iterations per point and the share of points that converged.

Run: ``python experiments/bench_inversion.py [--quick]``.
"""

from __future__ import annotations


import numpy as np

from lattices import BezierVolume, Extended, invert
from lattices.timing import median_time

#: Wall-time targets in milliseconds (10^5 points).
TARGETS = {"newton": 2000.0, "subdivision": 10000.0, "projection": None}


def curved_volume(seed: int = 0) -> BezierVolume:
    """The curved tricubic test volume."""
    g = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3, indexing="ij"), axis=-1)
    theta = (g[..., 0] - 0.5) * 2.5
    radius = 1.0 + 0.6 * g[..., 2]
    net = np.stack([radius * np.sin(theta), g[..., 1] + 0.2 * g[..., 0] ** 2, radius * np.cos(theta)], axis=-1)
    return BezierVolume(net + 0.03 * np.random.default_rng(seed).normal(size=net.shape))


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows: ``section``, ``case``, ``median_ms``, ``runs``, ``target_ms``, ...

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.

    Parameters
    ----------
    quick : bool
        10^4 points and fewer runs (a smoke test); otherwise 10^5 points.

    Returns
    -------
    list of dict
        One row per case, with ``median_iterations``, ``converged_share`` and
        ``max_param_error`` (against the known parameters).
    """
    n = 1_000 if smoke else 10_000 if quick else 100_000
    runs = 1 if smoke else 2 if quick else 5
    label = f"1e{int(round(np.log10(n)))} points"
    rng = np.random.default_rng(1)
    volume = curved_volume()
    params = rng.uniform(0.0, 1.0, (n, 3))
    points = volume.evaluate(params)
    rows = []
    for method, case in (("newton", "Newton"), ("subdivision", "subdivision"), ("projection", "projection")):
        median, result = median_time(lambda m=method: invert(volume, points, method=m), runs if method != "subdivision"
                               else max(2, runs - 2))
        rows.append({"section": "Inversion", "case": f"{case}, {label}, curved tricubic",
                     "median_ms": round(median, 1), "runs": runs if method != "subdivision" else max(2, runs - 2),
                     "target_ms": None if TARGETS[method] is None else TARGETS[method] * n / 100_000,
                     "median_iterations": float(np.median(result.iterations)),
                     "converged_share": float(result.converged.mean()),
                     "max_param_error": float(np.abs(result.params - params).max())})
    cylinder = Extended.cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], radius=1.0, height=2.0, sectors=4, layers=2)
    radius = np.sqrt(rng.uniform(0.0, 0.95 ** 2, n))
    angle = rng.uniform(0.0, 2 * np.pi, n)
    inside = np.stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0.0, 2.0, n)], axis=1)
    for method in ("newton", "subdivision"):
        count = max(2, runs - 2)
        median, binding = median_time(lambda m=method: cylinder.bind(inside, method=m), count)
        rows.append({"section": "Inversion", "case": f"Extended cylinder bind ({method}), {label}, 8 cells",
                     "median_ms": round(median, 1), "runs": count, "target_ms": None,
                     "median_iterations": float(np.median(binding.iterations)),
                     "converged_share": float(binding.converged.mean()),
                     "inside_share": float(binding.inside.mean())})
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^4 points, fewer runs); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^4 points, fewer runs", argv)


if __name__ == "__main__":
    raise SystemExit(main())
