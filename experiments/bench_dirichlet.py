"""Benchmark of natural-neighbour coordinates and the ``dirichlet`` back-end.

Sibson and Laplace coordinates of 10^5 random queries among 1,000 random
sites in the unit cube (square), 3-D and 2-D, with the mean number of natural
neighbours per query and the processor time of one call (all threads); then
a Dirichlet lattice of 1,000 control points
(degree 1 and Farin's cubic) binding and re-posing 10^5 points, with the
binding's memory per point.

Run: ``python experiments/bench_dirichlet.py [--quick]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lattices import Dirichlet  # noqa: E402
from lattices.geometry.sibson import NaturalNeighbours  # noqa: E402
from lattices.timing import median_time  # noqa: E402


def cpu_ms(call) -> float:
    """Processor time of one ``call()`` over all threads, in ms (less sensitive to a busy machine)."""
    start = time.process_time()
    call()
    return 1e3 * (time.process_time() - start)

#: Wall-time targets in milliseconds for 10^5 queries / points.
TARGETS = {("coordinates", 3): 2000.0, ("coordinates", 2): 1000.0, "repose": 5.0}
SITES = 1000


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows: ``section``, ``case``, ``median_ms``, ``runs``, ``target_ms``, ...

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.

    Parameters
    ----------
    quick : bool
        10^4 queries and fewer runs (a smoke test); otherwise 10^5.

    Returns
    -------
    list of dict
        Coordinates rows carry ``mean_neighbours``; lattice rows carry
        ``binding_bytes_per_point``.
    """
    n = 1_000 if smoke else 10_000 if quick else 100_000
    runs = 1 if smoke else 2 if quick else 5
    label = f"1e{int(round(np.log10(n)))}"
    rng = np.random.default_rng(0)
    rows = []
    for dim in (3, 2):
        sites = rng.uniform(0.0, 1.0, (SITES, dim))
        queries = rng.uniform(0.05, 0.95, (n, dim))
        build_ms, neighbours = median_time(lambda s=sites: NaturalNeighbours(s), runs)
        neighbours.coordinates(queries[:100])                       # compile outside the timing
        for kind in ("sibson", "laplace"):
            median, weights = median_time(lambda k=kind: neighbours.coordinates(queries, coordinates=k), runs)
            rows.append({"section": "Natural-neighbour coordinates", "case": f"{kind}, {dim}-D, {label} queries, "
                         f"{SITES} sites", "median_ms": round(median, 1), "runs": runs,
                         "target_ms": TARGETS[("coordinates", dim)] * n / 100_000,
                         "cpu_ms": round(cpu_ms(lambda k=kind: neighbours.coordinates(queries, coordinates=k)), 1),
                         "triangulate_ms": round(build_ms, 1),
                         "mean_neighbours": float(weights.getnnz(axis=1).mean())})
    controls = rng.uniform(0.0, 1.0, (SITES, 3))
    points = rng.uniform(0.0, 1.0, (n, 3))
    for degree in (1, 3):
        lattice = Dirichlet(controls, degree=degree)
        lattice.bind(points[:100])
        bind_ms, binding = median_time(lambda lat=lattice: lat.bind(points), max(2, runs - 2))
        pose = lattice.rest + rng.normal(0.0, 0.01, lattice.rest.shape)
        lattice.deform(binding, pose)
        deform_ms, _ = median_time(lambda lat=lattice, b=binding: lat.deform(b, pose), runs * 2)
        weights = binding.weights
        memory = binding.nbytes + weights.data.nbytes + weights.indices.nbytes + weights.indptr.nbytes
        rows.append({"section": "Dirichlet lattice", "case": f"degree {degree}, {label} points, {SITES} controls",
                     "bind_ms": round(bind_ms, 1), "repose_ms": round(deform_ms, 2),
                     "repose_cpu_ms": round(cpu_ms(lambda lat=lattice, b=binding: lat.deform(b, pose)), 2),
                     "target_repose_ms": TARGETS["repose"] * n / 100_000,
                     "weights_per_point": float(weights.getnnz(axis=1).mean()),
                     "binding_bytes_per_point": round(memory / n, 1)})
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^4 queries, fewer runs); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^4 queries, fewer runs", argv)


if __name__ == "__main__":
    raise SystemExit(main())
