"""Speed and memory of binding and deforming, written to ``research/performance.md``.

Times ``bind`` and ``deform`` (re-pose with an existing binding) for 10^4,
10^5 and 10^6 points on 3^3, 5^3 and 8^3 Bernstein and cubic B-spline
lattices, with the median of several runs and the peak memory traced during
the bind, and in the same run a naive reference FFD (every Bernstein term of
every point evaluated on each call, all in numpy, looping over control points
the way the best-known open-source Python FFD does).  The full run also binds
and deforms 10^7 points in chunks.

The same run measures the machine: dense-matmul throughput (float64 and
float32) and memory bandwidth.  Each re-pose gets its lower bound, the larger
of the contraction's flops over the throughput and the bytes it must touch
(the binding read, the points read, the result written) over the bandwidth,
and the report gives re-pose time as a multiple of it.  It also times
float32 points, serial against parallel kernels over a range of sizes (the
size where the kernels go parallel), bind and re-pose with a competing busy
process on one core, and the bind of an edited 64-cell extended lattice;
the targets of the speed work stand in one table beside the figures, and a
log-log plot of bind and re-pose time against points goes next to the report
(``performance_timing.png``).  Other sections (analytic and curve deformers,
inversion) come from ``experiments/bench_*.py`` modules with a ``run(quick,
smoke)`` function.  The full run ends with what a first run costs
(``experiments/bench_cold_start.py``): each deformer family's first bind and
deform of the bunny in a fresh process with an empty numba cache, and warm;
``--cold-start`` runs only that section and replaces it in the report.

Usage::

    python experiments/benchmark.py                # full run
    python experiments/benchmark.py --quick        # small sizes, few runs (no cold-start section)
    python experiments/benchmark.py --smoke        # the least that fills every table (the test suite's size)
    python experiments/benchmark.py --cold-start   # only the cold-start section, updated in place
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from math import comb
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402
from lattices._kernels.tensor_repose import REPOSE_BLOCK as BLOCK  # noqa: E402
from lattices.backends.parallelepiped import BIND_CHUNK, BIND_WINDOW, SERIAL_BLOCKS, SERIAL_CHUNKS  # noqa: E402
from lattices.cli import research_path  # noqa: E402
from lattices.timing import median_time as _median  # noqa: E402

SECTIONS = ("bench_deformers", "bench_inversion", "bench_tetrahedral", "bench_catmull_clark", "bench_wires",
            "bench_wraps", "bench_dirichlet", "bench_scattered", "bench_dask")


def median_time(call, runs: int) -> float:
    """Median wall time of ``call()`` over ``runs`` runs, in milliseconds."""
    return _median(call, runs)[0]


def best_and_median(call, runs: int) -> tuple[float, float]:
    """Best and median wall time of ``call()`` over ``runs`` runs, in milliseconds."""
    times = []
    for _ in range(max(1, runs)):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1e3 * min(times), 1e3 * float(np.median(times))


TARGETS_MS = {  # (basis, controls per axis, points) -> re-pose target
    ("bernstein", 5, 10**6): 50, ("bernstein", 8, 10**6): 250, ("bspline", 8, 10**6): 150,
    ("bernstein", 5, 10**5): 16,
}
#: Speed targets at 10^6 points: bind, first deformation (bind + re-pose), re-pose / lower bound.
SPEED_TARGETS = {("bernstein", 5): (40, 65, 2.0), ("bernstein", 8): (50, 110, 2.0), ("bspline", 8): (60, 80, 2.0)}
#: float32 re-pose at least this much faster than float64 (10^6 points, 5^3 and 8^3).
FLOAT32_GAIN = 1.5
#: Bind of 10^5 points in a 64-cell edited extended lattice, ms.
EXTENDED_TARGET_MS = 400


def settle_allocator() -> None:
    """Allocate and free one 31 MiB array, so that glibc serves the cases' arrays from its heap.

    glibc maps every allocation above its mmap threshold afresh (page faults
    and zeroed pages on first touch) and raises the threshold only when it
    frees a mapped block of at most 32 MiB.  Without this, whichever case of
    10^6 points runs first pays those page faults on every run (measured:
    bind on 5^3, 25 ms as the first case against 14 ms later in the same
    process).  A long-running process (an optimisation loop) is in the
    settled state; a one-shot script's first call is not.
    """
    block = np.ones(31 * 2**20 // 8)
    del block


def cpu_ticks() -> tuple[int, int] | None:
    """The machine's (stolen, total) CPU ticks since boot, from ``/proc/stat``; None where it is not there.

    Steal is the time a virtual machine's CPUs were ready but the host ran
    something else: wall-clock timings taken meanwhile are that much slower.
    """
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    ticks = [int(f) for f in fields[:8]]
    return (ticks[7], sum(ticks)) if len(ticks) == 8 else None


def steal_between(start, end) -> float | None:
    """The fraction of CPU time stolen between two `cpu_ticks` readings (None without them)."""
    if start is None or end is None or end[1] <= start[1]:
        return None
    return (end[0] - start[0]) / (end[1] - start[1])


def roofline(quick: bool, smoke: bool = False) -> dict:
    """This machine's dense-matmul throughput (flop/s, float64 and float32) and memory bandwidth (B/s).

    Throughput: the best of several square matrix products (``2 n^3`` flops).
    Bandwidth: the best of several ``c = a + b`` over arrays far larger than
    the caches (three arrays' bytes per pass: two read, one written).
    """
    size = 200 if smoke else 600 if quick else 1500
    rng = np.random.default_rng(0)
    out = {}
    for dtype in (np.float64, np.float32):
        a = rng.random((size, size)).astype(dtype)
        b = rng.random((size, size)).astype(dtype)
        a @ b
        best = best_and_median(lambda: a @ b, 3 if quick else 5)[0] / 1e3
        out[f"flops_{np.dtype(dtype).name}"] = 2.0 * size**3 / best
    n = (1 if smoke else 4 if quick else 16) * 2**20
    a, b, c = rng.random(n), rng.random(n), np.empty(n)
    np.add(a, b, out=c)
    best = best_and_median(lambda: np.add(a, b, out=c), 5 if quick else 9)[0] / 1e3
    out["bandwidth"] = 3 * 8 * n / best
    print(f"machine: matmul {out['flops_float64'] / 1e9:.1f} GFLOP/s (float64), {out['flops_float32'] / 1e9:.1f} "
          f"GFLOP/s (float32), memory {out['bandwidth'] / 1e9:.1f} GB/s", flush=True)
    return out


def repose_bound(lattice, binding, machine_figures) -> dict:
    """Lower bound of a re-pose of ``binding``: flops over throughput or bytes over bandwidth, the larger.

    Flops: a multiply and an add per tap of the tensor product per coordinate
    (``2 d prod(degree + 1)`` per influenced point; the dense contraction
    ``W @ D``).  Bytes: the binding's arrays except ``points`` and ``inside``
    (read once), the points (read) and the result (written).
    """
    dtype = binding.points.dtype
    taps = int(np.prod([d + 1 for d in lattice.degree]))
    flops = 2.0 * lattice.dim * taps * binding.index.size
    touched = sum(a.nbytes for a in binding.arrays.values()) + 2 * binding.points.nbytes
    return bound_of((flops, touched, dtype.name), machine_figures)


def bound_of(work, machine_figures) -> dict:
    """`repose_bound` from its ``work`` (flops, bytes, dtype name) and the machine's figures."""
    flops, touched, dtype = work
    compute = flops / machine_figures[f"flops_{dtype}"]
    memory = touched / machine_figures["bandwidth"]
    return {"bound_ms": 1e3 * max(compute, memory), "bound_by": "flops" if compute > memory else "memory",
            "work": work}


def best_figures(runs: list[dict]) -> dict:
    """The machine's figures from several `roofline` runs: the best of each (the strictest bounds).

    A run that coincides with work of the host's other tenants measures less;
    taking the best of the measurements before and after the lattice tables
    keeps a depressed one from making the bounds lenient.
    """
    keys = ("flops_float64", "flops_float32", "bandwidth")
    return {**{key: max(run[key] for run in runs) for key in keys}, "runs": runs}


def rebound(rows, machine_figures):
    """Recompute each row's bounds (`bound_of`) from ``machine_figures``."""
    for row in rows:
        if "work" in row:
            row.update(bound_of(row["work"], machine_figures))
            row["bound32_ms"] = bound_of(row["work32"], machine_figures)["bound_ms"]


def naive_ffd(points, origin, axes, shape, pose):
    """Sederberg-Parry FFD evaluated from scratch: all Bernstein terms, every call.

    Position form over the whole box, one numpy pass per control point, as
    the reference Python implementations do; points outside the box stay put.
    """
    params = np.linalg.solve(np.asarray(axes).T, (points - origin).T).T
    inside = np.all((params >= 0) & (params <= 1), axis=1)
    s, t, u = params[inside].T
    l, m, n = (k - 1 for k in shape)
    bs = [comb(l, i) * s**i * (1 - s) ** (l - i) for i in range(l + 1)]
    bt = [comb(m, j) * t**j * (1 - t) ** (m - j) for j in range(m + 1)]
    bu = [comb(n, k) * u**k * (1 - u) ** (n - k) for k in range(n + 1)]
    grid = pose.reshape(l + 1, m + 1, n + 1, 3)
    moved = np.zeros((inside.sum(), 3))
    for i in range(l + 1):
        for j in range(m + 1):
            bij = bs[i] * bt[j]
            for k in range(n + 1):
                moved += (bij * bu[k])[:, None] * grid[i, j, k]
    out = points.copy()
    out[inside] = moved
    return out


def _lattice(basis: str, controls: int) -> lt.Parallelepiped:
    if basis == "bernstein":
        return lt.Parallelepiped(np.zeros(3), np.eye(3), (controls,) * 3)
    return lt.Parallelepiped(np.zeros(3), np.eye(3), (max(controls, 4),) * 3, basis="bspline", degree=3)


def lattice_rows(quick: bool, sizes=None, runs=None, machine_figures=None, smoke: bool = False) -> list[dict]:
    rng = np.random.default_rng(0)
    sizes = sizes or ((10**3,) if smoke else (10**4, 10**5) if quick else (10**4, 10**5, 10**6))
    runs = runs or (1 if smoke else None)
    fixed_runs = runs
    rows = []
    for basis in ("bernstein", "bspline"):
        for controls in (3, 5, 8):
            lattice = _lattice(basis, controls)
            pose = lattice.rest + rng.normal(0, 0.03, lattice.rest.shape)
            for dtype in (np.float64, np.float32):
                lattice.deform(lattice.bind(rng.random((10, 3)).astype(dtype)), pose)      # compile the kernels once
            for n in sizes:
                points = rng.random((n, 3))
                runs = fixed_runs or (3 if quick else (5 if n >= 10**6 else 9))
                tracemalloc.start()
                binding = lattice.bind(points)
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
                bind_best, bind_ms = best_and_median(lambda: lattice.bind(points), max(3, runs))
                deform_best, deform_ms = best_and_median(lambda: lattice.deform(binding, pose), runs)
                first_best, first_ms = best_and_median(lambda: lattice.deform(lattice.bind(points), pose), max(3, runs // 2))
                one = lattice.rest.copy()
                one[lattice.n_controls // 2] += 0.05
                single_ms = median_time(lambda: lattice.deform(binding, one), runs)
                points32 = points.astype(np.float32)
                binding32 = lattice.bind(points32)
                bind32_best, bind32_ms = best_and_median(lambda: lattice.bind(points32), max(3, runs))
                deform32_best, deform32_ms = best_and_median(lambda: lattice.deform(binding32, pose), runs)
                row = dict(basis=basis, shape="x".join(map(str, lattice.shape)), controls=controls, points=n,
                           bind_ms=bind_ms, bind_best_ms=bind_best, deform_ms=deform_ms, deform_best_ms=deform_best,
                           first_ms=first_ms, first_best_ms=first_best, single_ms=single_ms,
                           bind32_ms=bind32_ms, bind32_best_ms=bind32_best, deform32_ms=deform32_ms,
                           deform32_best_ms=deform32_best,
                           binding_bytes_per_point=binding.nbytes / n, binding32_bytes_per_point=binding32.nbytes / n,
                           peak_bind_bytes_per_point=peak / n, target_ms=TARGETS_MS.get((basis, controls, n)))
                if machine_figures:
                    row.update(repose_bound(lattice, binding, machine_figures))
                    bound32 = repose_bound(lattice, binding32, machine_figures)
                    row["bound32_ms"], row["work32"] = bound32["bound_ms"], bound32["work"]
                if basis == "bernstein" and n <= (10**5 if quick else 10**6):
                    naive_runs = min(runs, 3) if n >= 10**6 else runs
                    row["naive_ms"] = median_time(
                        lambda: naive_ffd(points, lattice.origin, lattice.axes, lattice.shape, pose), naive_runs)
                    reference = naive_ffd(points[:1000], lattice.origin, lattice.axes, lattice.shape, pose)
                    row["naive_agrees"] = bool(np.allclose(reference, lattice.deform(lattice.bind(points[:1000]), pose),
                                                           atol=1e-10))
                rows.append(row)
                bound = f"  bound {row['bound_ms']:6.1f} ms (x{deform_best / row['bound_ms']:.1f})" if "bound_ms" in row else ""
                print(f"{basis:9s} {row['shape']:6s} n={n:>8d}  bind {bind_best:8.1f}/{bind_ms:8.1f} ms  deform "
                      f"{deform_best:7.1f}/{deform_ms:7.1f} ms{bound}  float32 deform {deform32_best:7.1f} ms"
                      f"  one-point edit {single_ms:6.1f} ms" + (f"  naive {row['naive_ms']:9.1f} ms"
                                                               if "naive_ms" in row else ""), flush=True)
    return rows


def thread_rows(quick: bool, smoke: bool = False) -> list[dict]:
    """Serial against parallel bind and re-pose over a range of sizes (5^3 Bernstein): where threads start to pay."""
    rng = np.random.default_rng(2)
    lattice = _lattice("bernstein", 5)
    pose = lattice.rest + rng.normal(0, 0.03, lattice.rest.shape)
    sizes = (2**10,) if smoke else (2**10, 2**14) if quick else (2**10, 2**12, 2**13, 2**14, 2**15, 2**16, 2**18)
    most = lt.threads.max_threads()
    rows = []
    previous = lt.get_threads()
    try:
        for n in sizes:
            points = rng.random((n, 3))
            row = {"points": n}
            for threads in sorted({1, most}):
                lt.set_threads(threads)
                # Force the threaded kernels: every block runs on the pool.
                with _forced_parallel():
                    binding = lattice.bind(points)
                    runs = 1 if smoke else 5 if quick else 15
                    row[f"bind_{threads}t_ms"] = best_and_median(lambda: lattice.bind(points), runs)[1]
                    row[f"deform_{threads}t_ms"] = best_and_median(lambda: lattice.deform(binding, pose), runs)[1]
            rows.append(row)
    finally:
        lt.set_threads(previous)
    return rows


class _forced_parallel:
    """Context: the tensor kernels never fall back to one thread (to measure the crossover)."""

    def __enter__(self):
        module = importlib.import_module("lattices.backends.parallelepiped")
        self.module, self.saved = module, (module.SERIAL_CHUNKS, module.SERIAL_BLOCKS)
        module.SERIAL_CHUNKS = module.SERIAL_BLOCKS = 0

    def __exit__(self, *exc):
        self.module.SERIAL_CHUNKS, self.module.SERIAL_BLOCKS = self.saved


def busy_rows(quick: bool, smoke: bool = False) -> list[dict]:
    """Bind and re-pose (5^3 Bernstein) with a competing busy process on one core, at each thread count."""
    rng = np.random.default_rng(3)
    lattice = _lattice("bernstein", 5)
    pose = lattice.rest + rng.normal(0, 0.03, lattice.rest.shape)
    sizes = (10**4,) if smoke else (3 * 10**4,) if quick else (3 * 10**4, 10**6)
    most = lt.threads.max_threads()
    rows = []
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    previous = lt.get_threads()
    try:
        time.sleep(0.2)
        for n in sizes:
            points = rng.random((n, 3))
            for threads in sorted({1, most}):
                lt.set_threads(threads)
                binding = lattice.bind(points)
                runs = 1 if smoke else 3 if quick else 7
                bind_best, bind_ms = best_and_median(lambda: lattice.bind(points), runs)
                deform_best, deform_ms = best_and_median(lambda: lattice.deform(binding, pose), runs)
                rows.append(dict(points=n, threads=threads, bind_best_ms=bind_best, bind_ms=bind_ms,
                                 deform_best_ms=deform_best, deform_ms=deform_ms))
                print(f"busy core: n={n:>8d} threads={threads}  bind {bind_best:.1f}/{bind_ms:.1f} ms  deform "
                      f"{deform_best:.1f}/{deform_ms:.1f} ms", flush=True)
    finally:
        lt.set_threads(previous)
        busy.kill()
        busy.wait()
    return rows


def edited_lattice(cells_per_axis: int = 4) -> lt.Extended:
    """A cubic B-spline lattice with ``cells_per_axis^3`` knot cells, edited (bent and twisted) before binding."""
    box = lt.Parallelepiped(np.zeros(3), np.eye(3), shape=cells_per_axis + 3, basis="bspline", degree=3)
    edited = box.rest.copy()
    x, y, z = edited.T
    edited[:, 2] += 0.15 * np.sin(np.pi * x)
    angle = 0.3 * (y - 0.5)
    edited[:, 0] = 0.5 + np.cos(angle) * (x - 0.5) - np.sin(angle) * (z - 0.5)
    return lt.Extended.from_edited(box, edited)


def extended_row(quick: bool, smoke: bool = False) -> dict:
    """Bind of 10^5 points (10^4 quick, 10^3 smoke) inside the 64-cell edited lattice (random parameters of random
    cells)."""
    lattice = edited_lattice()
    rng = np.random.default_rng(4)
    n = 10**3 if smoke else 10**4 if quick else 10**5
    which = rng.integers(0, len(lattice.cells), n)
    params = rng.random((n, 3))
    points = np.empty((n, 3))
    for c, volume in enumerate(lattice.volumes):
        points[which == c] = volume.evaluate(params[which == c])
    lattice.bind(points[:100])
    best, median = best_and_median(lambda: lattice.bind(points), 1 if smoke else 2 if quick else 5)
    inside = float(lattice.bind(points[:2000]).inside.mean())
    print(f"extended: {len(lattice.cells)} cells, n={n}: bind {best:.0f}/{median:.0f} ms", flush=True)
    return dict(cells=len(lattice.cells), points=n, bind_best_ms=best, bind_ms=median, inside_share=inside)


def huge_row(n: int = 10**7) -> dict:
    """Bind and deform ``n`` points on a 5^3 Bernstein lattice."""
    rng = np.random.default_rng(1)
    lattice = _lattice("bernstein", 5)
    points = rng.random((n, 3))
    pose = lattice.rest + rng.normal(0, 0.03, lattice.rest.shape)
    start = time.perf_counter()
    binding = lattice.bind(points)
    bind_s = time.perf_counter() - start
    start = time.perf_counter()
    lattice.deform(binding, pose)
    deform_s = time.perf_counter() - start
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(f"10^7 points 5x5x5: bind {bind_s:.1f} s, deform {deform_s:.2f} s, peak RSS {peak_rss / 2**30:.2f} GiB")
    return dict(points=n, bind_s=bind_s, deform_s=deform_s, peak_rss=peak_rss,
                binding_bytes_per_point=binding.nbytes / n)


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    import numba

    return (f"{os.cpu_count()} cores ({cpu}), {memory:.0f} GiB memory; Python {platform.python_version()}, "
            f"numpy {np.__version__}, numba {numba.__version__} ({numba.config.NUMBA_NUM_THREADS} threads)")


def _cell(value) -> str:
    """A table cell: small floats in scientific notation, others with two decimals."""
    if isinstance(value, float):
        return f"{value:.1e}" if value != 0 and abs(value) < 0.01 else f"{value:.2f}"
    return _fmt(value)


def _fmt(value, digits=1):
    return "" if value is None else (f"{value:.{digits}f}" if isinstance(value, float) else str(value))


def section_lines(sections: dict[str, list[dict]]) -> list[str]:
    """Markdown tables of the ``bench_*`` sections: one per ``"section"`` title (default: the module name)."""
    grouped: dict[str, list[dict]] = {}
    for name, section_rows in sections.items():
        for row in section_rows:
            grouped.setdefault(row.get("section", name), []).append(row)
    lines = []
    for title, section_rows in grouped.items():
        keys = []
        for row in section_rows:
            keys += [k for k in row if k not in keys and k != "section"]
        lines += [f"## {title}", "", "| " + " | ".join(k.replace("_", " ") for k in keys) + " |",
                  "|" + "---|" * len(keys)]
        for row in section_rows:
            lines.append("| " + " | ".join(_cell(row.get(k)) for k in keys) + " |")
        lines.append("")
    return lines


def section_main(run, doc: str, quick_help: str, argv=None) -> int:
    """Command line of a ``bench_*`` section: ``--quick``, then its rows printed as the report's Markdown table."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    args = parser.parse_args(argv)
    print("\n".join(section_lines({"rows": run(args.quick)})))
    return 0


def _ratio(value, bound):
    return None if value is None or not bound else value / bound


def targets_table(rows, extended) -> list[str]:
    """Each speed target beside the figure measured (best of the runs) and, for re-pose, the roofline ratio."""
    lines = ["| target | goal | measured (best / median) | ratio to roofline | met |", "|---|---:|---:|---:|---|"]

    def add(name, goal, best, median, ratio=None, met=None):
        met = (best <= goal) if met is None else met
        lines.append(f"| {name} | {goal:g} | {best:.1f} / {median:.1f} | {_fmt(ratio, 2)} | {'yes' if met else 'no'} |")

    for (basis, controls), (bind_goal, first_goal, ratio_goal) in SPEED_TARGETS.items():
        row = next((r for r in rows if r["basis"] == basis and r["controls"] == controls and r["points"] == 10**6), None)
        if row is None:
            continue
        label = f"{basis} {row['shape']}, 10^6 points"
        add(f"bind ms, {label}", bind_goal, row["bind_best_ms"], row["bind_ms"])
        add(f"first deformation (bind + re-pose) ms, {label}", first_goal, row["first_best_ms"], row["first_ms"])
        ratio = _ratio(row["deform_best_ms"], row.get("bound_ms"))
        lines.append(f"| re-pose / roofline, {label} | {ratio_goal:g} | {row['deform_best_ms']:.1f} / "
                     f"{row['deform_ms']:.1f} ms (bound {_fmt(row.get('bound_ms'))} ms, {row.get('bound_by', '')}) | "
                     f"{_fmt(ratio, 2)} | {'yes' if ratio is not None and ratio <= ratio_goal else 'no'} |")
        if controls in (5, 8) and basis == "bernstein":
            gain = row["deform_best_ms"] / row["deform32_best_ms"]
            lines.append(f"| float32 re-pose speed-up, {label} | {FLOAT32_GAIN:g} | x{gain:.2f} "
                         f"({row['deform32_best_ms']:.1f} / {row['deform32_ms']:.1f} ms) | "
                         f"{_fmt(_ratio(row['deform32_best_ms'], row.get('bound32_ms')), 2)} | "
                         f"{'yes' if gain >= FLOAT32_GAIN else 'no'} |")
    if extended:
        add(f"extended bind ms (Newton), {extended['points']:,} points inside a {extended['cells']}-cell edited lattice",
            EXTENDED_TARGET_MS, extended["bind_best_ms"], extended["bind_ms"],
            met=extended["points"] >= 10**5 and extended["bind_best_ms"] <= EXTENDED_TARGET_MS)
    return lines


def plot(path: Path, rows) -> None:
    """Log-log bind and re-pose time against points, one line per lattice."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    lattices_seen = []
    for r in rows:
        key = (r["basis"], r["shape"])
        if key not in lattices_seen:
            lattices_seen.append(key)
    for index, (basis, shape) in enumerate(lattices_seen):
        case = [r for r in rows if (r["basis"], r["shape"]) == (basis, shape)]
        n = [r["points"] for r in case]
        style = dict(marker="o", color=f"C{index}", label=f"{basis} {shape}")
        axes[0].plot(n, [r["bind_best_ms"] for r in case], **style)
        axes[1].plot(n, [r["deform_best_ms"] for r in case], **style)
        if "bound_ms" in case[0]:
            axes[1].plot(n, [r["bound_ms"] for r in case], ls=":", color=f"C{index}")
    for ax, title in zip(axes, ("bind", "re-pose (dotted: roofline lower bound)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("points")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("time, ms (best of the runs)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def write_report(path: Path, rows, huge, sections, quick: bool, machine_figures=None, threads=None, busy=None,
                 extended=None, cold=None, smoke: bool = False) -> None:
    option = " --smoke" if smoke else " --quick" if quick else ""
    lines = ["# Performance", "",
             f"Generated by `python experiments/benchmark.py{option}`. Machine: {machine()}.",
             "Times are wall clock, best / median of several runs (other tables: medians); a machine shared with "
             "other work inflates them. The run starts by allocating and freeing 31 MiB, so that the allocator "
             "serves every case's arrays from its heap, as in a long-running process (see `settle_allocator`).", ""]
    if machine_figures:
        runs = machine_figures.get("runs", [])
        each = "; ".join(f"{run['flops_float64'] / 1e9:.1f} / {run['flops_float32'] / 1e9:.1f} GFLOP/s and "
                         f"{run['bandwidth'] / 1e9:.1f} GB/s" for run in runs)
        lines += [f"Measured in this run: dense matmul {machine_figures['flops_float64'] / 1e9:.1f} GFLOP/s (float64), "
                  f"{machine_figures['flops_float32'] / 1e9:.1f} GFLOP/s (float32); memory bandwidth "
                  f"{machine_figures['bandwidth'] / 1e9:.1f} GB/s (`c = a + b`, three arrays' bytes)"
                  + (f": the best of the measurements before and after the lattice tables ({each})" if runs else "")
                  + ". The lower bound "
                  "of a re-pose is the larger of its flops (a multiply-add per tensor-product tap and coordinate) "
                  "over the throughput and its bytes (the binding's arrays, the points read, the result written) "
                  "over the bandwidth.", ""]
        if machine_figures.get("steal") is not None:
            lines += [f"CPU time stolen by the host during the lattice tables (`/proc/stat`): "
                      f"{100 * machine_figures['steal']:.0f}% of this virtual machine's CPU time; the timings "
                      "are that much above an unshared machine's.", ""]
    target_lines = targets_table(rows, extended)
    if len(target_lines) > 2:
        lines += ["## Targets", ""] + target_lines + [""]
    lines += [f"![bind and re-pose time against points]({path.stem}_timing.png)", "",
              "## Tensor lattices (`parallelepiped`)", "",
             "Bind = `bind` of fresh points (one fused compiled pass: window by window of "
             f"{BIND_WINDOW:,} points, each point located once, counted per cell and written in cell order; "
             "one-cell lattices, the Bernstein ones, write straight away; "
             "a re-pose turns each cell's block of displacements into one polynomial in the cell's centred local "
             "coordinates and evaluates it at the parameters by nested Horner's rule, 512-bit vectors on AVX-512, "
             "with the cell's rest position added, so that the points are not read; "
             "sparse edits recompute the basis values instead and skip the unmoved rows). Re-pose = `deform` with an "
             f"existing binding, in blocks of {BLOCK} points, every control point moved. First = bind + re-pose. "
             "One-point edit = only the middle control point of the list moved from rest (the basis path: untouched "
             "cells and rows skipped). Naive = every Bernstein term of every "
             "point evaluated on each call, in numpy (looping over control points), timed in the same run. "
             "The cubic B-spline needs 4 control points per axis, so its 3^3 row runs at 4^3.", "",
             "| basis | lattice | points | bind ms | re-pose ms | bound ms | re-pose / bound | first ms | float32 bind ms "
             "| float32 re-pose ms | float32 / bound | target ms | one-point edit ms | naive ms | naive / re-pose | "
             "naive / first | binding B/pt | float32 binding B/pt | peak bind B/pt |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        naive = r.get("naive_ms")
        lines.append(f"| {r['basis']} | {r['shape']} | {r['points']:,} | {r['bind_best_ms']:.1f} / {r['bind_ms']:.1f} | "
                     f"{r['deform_best_ms']:.1f} / {r['deform_ms']:.1f} | {_fmt(r.get('bound_ms'))} | "
                     f"{_fmt(_ratio(r['deform_best_ms'], r.get('bound_ms')), 2)} | "
                     f"{r['first_best_ms']:.1f} / {r['first_ms']:.1f} | "
                     f"{r['bind32_best_ms']:.1f} / {r['bind32_ms']:.1f} | {r['deform32_best_ms']:.1f} / {r['deform32_ms']:.1f} | "
                     f"{_fmt(_ratio(r['deform32_best_ms'], r.get('bound32_ms')), 2)} | "
                     f"{_fmt(r['target_ms'])} | {r['single_ms']:.1f} | {_fmt(naive)} | "
                     f"{_fmt(naive / r['deform_ms'] if naive else None)} | "
                     f"{_fmt(naive / r['first_ms'] if naive else None, 2)} | "
                     f"{r['binding_bytes_per_point']:.0f} | {r['binding32_bytes_per_point']:.0f} | "
                     f"{r['peak_bind_bytes_per_point']:.0f} |")
    agree = [r["naive_agrees"] for r in rows if "naive_agrees" in r]
    lines += ["", f"The naive reference and the fast path agree to 1e-10 on every case checked: {all(agree)}.", ""]
    if threads:
        keys = [k for k in threads[0] if k != "points"]
        lines += ["## Serial and parallel kernels", "",
                  f"5x5x5 Bernstein, medians, with every kernel forced onto the thread pool (`tN` = N threads). The "
                  f"library runs bind on one thread below {SERIAL_CHUNKS} chunks of {BIND_CHUNK:,} points and "
                  f"re-pose below {SERIAL_BLOCKS} blocks of {BLOCK} points ({SERIAL_CHUNKS * BIND_CHUNK:,} and "
                  f"{SERIAL_BLOCKS * BLOCK:,} points); above, blocks are handed out dynamically. Thread count: "
                  "`lattices.set_threads(n)`, or `NUMBA_NUM_THREADS` in the environment before import.", "",
                  "| points | " + " | ".join(k.replace("_", " ") for k in keys) + " |", "|---:|" + "---:|" * len(keys)]
        for row in threads:
            lines.append(f"| {row['points']:,} | " + " | ".join(f"{row[k]:.2f}" for k in keys) + " |")
        lines.append("")
    if busy:
        lines += ["## With a busy core", "",
                  "5x5x5 Bernstein while another process spins on one core (started and stopped by the benchmark).", "",
                  "| points | threads | bind ms | re-pose ms |", "|---:|---:|---:|---:|"]
        for row in busy:
            lines.append(f"| {row['points']:,} | {row['threads']} | {row['bind_best_ms']:.1f} / {row['bind_ms']:.1f} | "
                         f"{row['deform_best_ms']:.1f} / {row['deform_ms']:.1f} |")
        lines.append("")
    if huge:
        lines += ["## Ten million points", "",
                  f"5x5x5 Bernstein, {huge['points']:,} points (bind runs in chunks of at least {BIND_CHUNK:,} points, deform in "
                  f"blocks of {BLOCK} points): bind {huge['bind_s']:.1f} s, "
                  f"deform {huge['deform_s']:.2f} s, binding {huge['binding_bytes_per_point']:.0f} B/point, "
                  f"peak resident memory of the whole run {huge['peak_rss'] / 2**30:.2f} GiB.", ""]
    lines += section_lines(sections)
    if cold is not None:
        lines += cold
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    plot(path.with_name(f"{path.stem}_timing.png"), rows)
    print(f"wrote {path}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and few runs")
    parser.add_argument("--smoke", action="store_true",
                        help="the least that runs every table once (the test suite's size; implies --quick)")
    parser.add_argument("--out", type=Path, default=None,
                        help="report (default research/performance.md; --quick: ./lattices-research-quick/performance.md)")
    parser.add_argument("--skip-sections", action="store_true",
                        help="only the lattice tables (no thread, busy-core, extended or other sections)")
    parser.add_argument("--sizes", type=int, nargs="+", help="point counts (default 10^4..10^6; --quick: 10^4, 10^5)")
    parser.add_argument("--runs", type=int, help="timing runs per case (default: 9, 5 at 10^6; --quick: 3)")
    parser.add_argument("--cold-start", action="store_true",
                        help="only the cold-start section (first runs in fresh processes, empty numba caches), "
                             "replaced in place in the report")
    parser.add_argument("--cold-runs", type=int, default=1,
                        help="cold processes per cold-start case (each compiles everything; default 1)")
    parser.add_argument("--warm-runs", type=int, default=3, help="warm processes per cold-start case (default 3)")
    parser.add_argument("--cold-cases", nargs="+", default=None, metavar="CASE",
                        help="only these cold-start cases (names of bench_cold_start.CASES; default all)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    args.out = args.out or research_path("performance.md", args.quick)
    if args.cold_start:
        return update_cold_start(args.out, args.cold_runs, args.warm_runs, args.cold_cases)
    settle_allocator()
    before = roofline(args.quick, args.smoke)
    ticks = cpu_ticks()
    rows = lattice_rows(args.quick, args.sizes, args.runs, before, args.smoke)
    steal = steal_between(ticks, cpu_ticks())
    machine_figures = best_figures([before, roofline(args.quick, args.smoke)])
    machine_figures["steal"] = steal
    rebound(rows, machine_figures)
    huge = None if args.quick or args.sizes else huge_row()
    threads = busy = extended = None
    sections = {}
    if not args.skip_sections:
        threads = thread_rows(args.quick, args.smoke)
        busy = busy_rows(args.quick, args.smoke)
        extended = extended_row(args.quick, args.smoke)
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        for name in SECTIONS:
            try:
                module = importlib.import_module(name)
            except ImportError:
                continue
            sections[name] = module.run(args.quick, smoke=args.smoke)
    cold = None if args.quick or args.skip_sections else cold_start_lines(args.cold_runs, args.warm_runs)
    write_report(args.out, rows, huge, sections, args.quick, machine_figures, threads, busy, extended, cold,
                 args.smoke)
    return 0


def _cold_start():
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    return importlib.import_module("bench_cold_start")


def cold_start_lines(cold_runs: int = 1, warm_runs: int = 3) -> list[str]:
    """The report's cold-start section, measured now (`bench_cold_start`)."""
    cold_start = _cold_start()
    rows = cold_start.run(cold_runs, warm_runs)
    return cold_start.section_lines(rows, cold_runs, warm_runs, machine())


def update_cold_start(path: Path, cold_runs: int = 1, warm_runs: int = 3, cases=None) -> int:
    """Measure the cold-start section (``cases``: names of `bench_cold_start.CASES`, default all) and replace it
    in the report at ``path`` (appended when it has none; the report is created holding only this section when
    it does not exist).  The section is rewritten after every case, so a run cut short keeps what it measured
    and names the cases still missing."""
    cold_start = _cold_start()
    chosen = {name: cold_start.CASES[name] for name in (cases or cold_start.CASES)}
    described = machine()

    def write(rows):
        done = {row["case"] for row in rows}
        missing = [name for name in cold_start.CASES if name not in done]
        lines = cold_start.section_lines(rows, cold_runs, warm_runs, described, missing)
        text = path.read_text() if path.is_file() else "# Performance\n"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(cold_start.replace_section(text, lines))
        print(f"wrote {path} (section {cold_start.SECTION!r}, {len(rows)} rows)", flush=True)

    write(cold_start.run(cold_runs, warm_runs, cases=chosen, on_row=write))
    return 0


if __name__ == "__main__":
    sys.exit(main())
