"""Benchmark of the ``tetrahedral`` back-end: build, bind and re-pose.

Builds the tet cage around the bunny (`Tetrahedral.around` on its surface),
binds 10^6 points drawn uniformly inside the cage's tets with each spatial
index (libigl's AABB tree, a k-d tree over the tet centroids), and re-poses
them at degrees 1, 2 and 3 under a random pose of the control points.
Reports median wall times against the targets, the binding's memory per point
(its arrays) and the peak of the temporaries traced during the bind.

Run: ``python experiments/bench_tetrahedral.py [--quick]``.
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

import lattices as lt
from lattices.geometry.tetmesh import signed_volumes
from lattices.timing import median_time

#: Targets: build (ms, tets), bind 10^6 points (ms), re-pose 10^6 points by degree (ms).
BUILD_TARGET_MS, BUILD_MAX_TETS = 20_000.0, 2000
BIND_TARGET_MS = 2000.0
DEFORM_TARGET_MS = {1: 25.0, 2: None, 3: 100.0}
#: About how many cage vertices to build around the bunny.
CONTROLS = 600


def points_in_tets(lattice, n, seed=0):
    """``n`` points uniform in the cage: a tet drawn by volume, barycentric coordinates by Dirichlet(1)."""
    rng = np.random.default_rng(seed)
    volumes = signed_volumes(lattice.vertices, lattice.cells)
    tets = rng.choice(lattice.n_tets, n, p=volumes / volumes.sum())
    lam = rng.dirichlet(np.ones(4), n)
    return np.einsum("ni,nij->nj", lam, lattice.vertices[lattice.cells[tets]])


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows: ``section``, ``case``, ``median_ms``, ``runs``, ``target_ms`` and extras.

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.

    Parameters
    ----------
    quick : bool
        The coarse bunny, 10^5 points and fewer runs (a smoke test).
    """
    n = 10_000 if smoke else 100_000 if quick else 1_000_000
    runs = 1 if smoke else 2 if quick else 5
    label = f"1e{int(round(np.log10(n)))} points"
    model = lt.data.load("bunny_coarse" if quick else "bunny")
    start = time.perf_counter()
    lattice = lt.Tetrahedral.around(model, controls=CONTROLS)
    build_ms = 1e3 * (time.perf_counter() - start)
    quality = lattice.quality()
    rows = [{"section": "Tetrahedral lattice", "case": f"build around the {model.n_vertices}-vertex bunny",
             "median_ms": round(build_ms, 0), "runs": 1, "target_ms": BUILD_TARGET_MS,
             "tets": lattice.n_tets, "max_tets": BUILD_MAX_TETS, "vertices": len(lattice.vertices),
             "min_dihedral_deg": round(quality["min_dihedral"], 1),
             "min_radius_ratio": round(quality["min_radius_ratio"], 3)}]
    points = points_in_tets(lattice, n)
    rng = np.random.default_rng(1)
    for locate in ("grid", "aabb", "kdtree"):
        located = lt.Tetrahedral(lattice.vertices, lattice.cells, locate=locate)
        located.bind(points[:1000])                                   # warm up
        count = max(1, runs - 2) if locate == "grid" else 1
        median, binding = median_time(lambda: located.bind(points), count)
        row = {"section": "Tetrahedral lattice", "case": f"bind {label} ({locate})", "median_ms": round(median, 1),
               "runs": count, "target_ms": BIND_TARGET_MS * n / 1e6, "inside_share": float(binding.inside.mean()),
               "binding_bytes_per_point": round(binding.nbytes / n, 1)}
        if locate == "grid":
            tracemalloc.start()
            located.bind(points)
            row["bind_peak_bytes_per_point"] = round(tracemalloc.get_traced_memory()[1] / n, 1)
            tracemalloc.stop()
        rows.append(row)
    for degree in (1, 2, 3):
        curved = lt.Tetrahedral(lattice.vertices, lattice.cells, degree=degree)
        binding = curved.bind(points)
        pose = curved.rest + rng.normal(0.0, 0.002, curved.rest.shape)
        curved.deform(binding, pose)                                  # compile and warm up
        median, _ = median_time(lambda: curved.deform(binding, pose), runs)
        target = DEFORM_TARGET_MS[degree]
        rows.append({"section": "Tetrahedral lattice", "case": f"re-pose {label}, degree {degree}",
                     "median_ms": round(median, 2), "runs": runs,
                     "target_ms": None if target is None else target * n / 1e6, "controls": curved.n_controls})
        if degree > 1:
            median, folded = median_time(lambda: curved.folds(pose), 1)
            rows.append({"section": "Tetrahedral lattice", "case": f"fold certificate, degree {degree}, "
                         f"{curved.n_tets} tets", "median_ms": round(median, 1), "runs": 1, "target_ms": None,
                         "folded_tets": int(folded.size)})
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (coarse bunny, 10^5 points, fewer runs); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "coarse bunny, 10^5 points, fewer runs", argv)


if __name__ == "__main__":
    raise SystemExit(main())
