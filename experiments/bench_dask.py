"""Large inputs: bounded-memory streaming and the Dask path against the in-memory call.

One deformer, a Bernstein 5x5x5 `Parallelepiped` around the unit cube with
every control moved, deforms ``n`` uniform points three ways:

* ``in-memory``: ``lattice(points, pose)`` (one binding of all the points);
* ``chunked``: `lattices.core.deform_chunked`, which binds and deforms 65,536
  points at a time, so only one chunk's binding is alive;
* ``dask``: `lattices.dask.deform` on a `dask.array` of 10^6-point blocks,
  computed on a `dask.distributed.LocalCluster` of 2 single-thread worker
  processes (the points travel to the workers and back, the deformer once).

Each row gives the wall time (one run: these are large), the throughput in
points per second and, for the first two, the peak memory allocated during
the call per point (``tracemalloc``, which sees numpy's buffers; the 24 B of
the input and the 24 B of the output per point are part of it).  The Dask
result is checked bit for bit against the in-memory one.  ``quick`` runs
10^5 points (and 2x10^5 with Dask); the full run 10^7 points.
Run alone: ``python experiments/bench_dask.py [--quick]``.
"""

from __future__ import annotations

import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices  # noqa: E402
from lattices.core import deform_chunked  # noqa: E402

SECTION = "Large inputs: streaming in bounded memory and Dask (Bernstein 5x5x5, every control moved)"


def _peak(call):
    """(result, seconds, peak bytes allocated during ``call``)."""
    tracemalloc.start()
    start = time.perf_counter()
    result = call()
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return result, seconds, peak


def _row(case, n, seconds, peak=None, same=None):
    return {"section": SECTION, "case": case, "points": n, "seconds": seconds, "points_per_s": n / seconds,
            "peak_bytes_per_point": None if peak is None else peak / n, "bit_identical": same}


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows (see the module docstring); ``smoke``: the test suite's size, 10^4 points and the threaded
    scheduler instead of a local cluster."""
    n = 10**4 if smoke else 10**5 if quick else 10**7
    rng = np.random.default_rng(0)
    lattice = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=5)
    pose = lattice.rest + rng.normal(0, 0.02, lattice.rest.shape)
    lattice(rng.random((100, 3)), pose)                       # compile the kernels
    rows = []
    points = rng.random((n, 3))
    expected, seconds, peak = _peak(lambda: lattice(points, pose))
    rows.append(_row("in-memory call", n, seconds, peak))
    print(f"in-memory n={n}: {seconds:.2f} s, {peak / n:.0f} B/point", flush=True)
    streamed, seconds, peak = _peak(lambda: deform_chunked(lattice, points, pose, label="deform_chunked"))
    rows.append(_row("deform_chunked", n, seconds, peak, bool(np.array_equal(streamed, expected))))
    print(f"chunked   n={n}: {seconds:.2f} s, {peak / n:.0f} B/point", flush=True)
    del streamed
    try:
        import dask.array as da
        from dask.distributed import Client, LocalCluster

        import lattices.dask as ldask
    except ImportError:                                        # the dask extra is missing
        return rows
    m = 2 * n if quick else n
    if smoke:
        # The test suite's size: dask's threaded scheduler in this process (no worker processes to start; the
        # cluster is the quick and full runs' measurement).
        start = time.perf_counter()
        moved = ldask.deform(lattice, da.from_array(points, chunks=(n // 4, 3)), pose).compute(scheduler="threads")
        rows.append(_row("dask, threaded scheduler", n, time.perf_counter() - start, None,
                         bool(np.array_equal(moved, expected))))
        return rows
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        chunk = 10**4 if smoke else 10**5 if quick else 10**6
        array = da.from_array(points[:m], chunks=(chunk, 3))
        client.compute(ldask.deform(lattice, array[:chunk], pose)).result()    # warm the workers
        start = time.perf_counter()
        moved = client.compute(ldask.deform(lattice, array, pose)).result()
        seconds = time.perf_counter() - start
        rows.append(_row("dask, LocalCluster 2 workers", m, seconds, None,
                         bool(np.array_equal(moved, expected[:m]))))
        print(f"dask      n={m}: {seconds:.2f} s", flush=True)
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^5 points instead of 10^7); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^5 points instead of 10^7", argv)


if __name__ == "__main__":
    raise SystemExit(main())
