"""Speed and memory of binding and deforming, written to ``research/performance.md``.

Times ``bind`` and ``deform`` (re-pose with an existing binding) for 10^4,
10^5 and 10^6 points on 3^3, 5^3 and 8^3 Bernstein and cubic B-spline
lattices, with the median of several runs and the peak memory traced during
the bind, and in the same run a naive reference FFD (every Bernstein term of
every point evaluated on each call, all in numpy, looping over control points
the way the best-known open-source Python FFD does).  The full run also binds
and deforms 10^7 points in chunks.  Other sections (analytic and curve
deformers, inversion) come from ``experiments/bench_*.py`` modules with a
``run(quick)`` function.

Usage::

    python experiments/benchmark.py            # full run
    python experiments/benchmark.py --quick    # small sizes, few runs
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import resource
import sys
import time
import tracemalloc
from math import comb
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402
from lattices._kernels import BLOCK  # noqa: E402
from lattices.backends.parallelepiped import BIND_CHUNK  # noqa: E402
from lattices.cli import research_path  # noqa: E402
from lattices.timing import median_time as _median  # noqa: E402

SECTIONS = ("bench_deformers", "bench_inversion", "bench_tetrahedral", "bench_catmull_clark", "bench_wires",
            "bench_wraps", "bench_dirichlet", "bench_scattered", "bench_dask")


def median_time(call, runs: int) -> float:
    """Median wall time of ``call()`` over ``runs`` runs, in milliseconds."""
    return _median(call, runs)[0]
TARGETS_MS = {  # (basis, controls per axis, points) -> re-pose target
    ("bernstein", 5, 10**6): 50, ("bernstein", 8, 10**6): 250, ("bspline", 8, 10**6): 150,
    ("bernstein", 5, 10**5): 16,
}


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


def lattice_rows(quick: bool, sizes=None, runs=None) -> list[dict]:
    rng = np.random.default_rng(0)
    sizes = sizes or ((10**4, 10**5) if quick else (10**4, 10**5, 10**6))
    fixed_runs = runs
    rows = []
    for basis in ("bernstein", "bspline"):
        for controls in (3, 5, 8):
            lattice = _lattice(basis, controls)
            pose = lattice.rest + rng.normal(0, 0.03, lattice.rest.shape)
            lattice.deform(lattice.bind(rng.random((10, 3))), pose)      # compile the kernel once
            for n in sizes:
                points = rng.random((n, 3))
                runs = fixed_runs or (3 if quick else (5 if n >= 10**6 else 9))
                tracemalloc.start()
                binding = lattice.bind(points)
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
                bind_ms = median_time(lambda: lattice.bind(points), max(3, runs // 2))
                deform_ms = median_time(lambda: lattice.deform(binding, pose), runs)
                one = lattice.rest.copy()
                one[lattice.n_controls // 2] += 0.05
                single_ms = median_time(lambda: lattice.deform(binding, one), runs)
                row = dict(basis=basis, shape="x".join(map(str, lattice.shape)), controls=controls, points=n,
                           bind_ms=bind_ms, deform_ms=deform_ms, single_ms=single_ms,
                           binding_bytes_per_point=binding.nbytes / n, peak_bind_bytes_per_point=peak / n,
                           target_ms=TARGETS_MS.get((basis, controls, n)))
                if basis == "bernstein" and n <= (10**5 if quick else 10**6):
                    naive_runs = min(runs, 3) if n >= 10**6 else runs
                    row["naive_ms"] = median_time(
                        lambda: naive_ffd(points, lattice.origin, lattice.axes, lattice.shape, pose), naive_runs)
                    reference = naive_ffd(points[:1000], lattice.origin, lattice.axes, lattice.shape, pose)
                    row["naive_agrees"] = bool(np.allclose(reference, lattice.deform(lattice.bind(points[:1000]), pose),
                                                           atol=1e-10))
                rows.append(row)
                print(f"{basis:9s} {row['shape']:6s} n={n:>8d}  bind {bind_ms:9.1f} ms  deform {deform_ms:8.1f} ms"
                      f"  one-point edit {single_ms:8.1f} ms" + (f"  naive {row['naive_ms']:9.1f} ms"
                                                               f" (x{row['naive_ms'] / deform_ms:.0f} slower than re-pose,"
                                                               f" x{row['naive_ms'] / (bind_ms + deform_ms):.1f} than bind+deform)"
                                                               if "naive_ms" in row else ""), flush=True)
    return rows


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


def write_report(path: Path, rows, huge, sections, quick: bool) -> None:
    lines = ["# Performance", "",
             f"Generated by `python experiments/benchmark.py{' --quick' if quick else ''}`. Machine: {machine()}.",
             "Times are medians of several runs (wall clock).", "",
             "## Tensor lattices (`parallelepiped`)", "",
             "Re-pose = `deform` with an existing binding, every control point moved. One-point edit = only the "
             "middle control point of the list moved from rest (the kernel skips untouched cells and taps). Naive = every Bernstein term of every "
             "point evaluated on each call, in numpy (looping over control points), timed in the same run. "
             "The cubic B-spline needs 4 control points per axis, so its 3^3 row runs at 4^3.", "",
             "| basis | lattice | points | bind ms | re-pose ms | target ms | one-point edit ms | naive ms | naive / re-pose | naive / (bind + re-pose) | binding B/pt | peak bind B/pt |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        naive = r.get("naive_ms")
        lines.append(f"| {r['basis']} | {r['shape']} | {r['points']:,} | {r['bind_ms']:.1f} | {r['deform_ms']:.1f} | "
                     f"{_fmt(r['target_ms'])} | {r['single_ms']:.1f} | {_fmt(naive)} | "
                     f"{_fmt(naive / r['deform_ms'] if naive else None)} | "
                     f"{_fmt(naive / (r['bind_ms'] + r['deform_ms']) if naive else None, 2)} | "
                     f"{r['binding_bytes_per_point']:.0f} | {r['peak_bind_bytes_per_point']:.0f} |")
    agree = [r["naive_agrees"] for r in rows if "naive_agrees" in r]
    lines += ["", f"The naive reference and the fast path agree to 1e-10 on every case checked: {all(agree)}.", ""]
    if huge:
        lines += ["## Ten million points", "",
                  f"5x5x5 Bernstein, {huge['points']:,} points (bind classifies in chunks of {BIND_CHUNK:,} points, deform runs in "
                  f"blocks of {BLOCK} points): bind {huge['bind_s']:.1f} s, "
                  f"deform {huge['deform_s']:.2f} s, binding {huge['binding_bytes_per_point']:.0f} B/point, "
                  f"peak resident memory of the whole run {huge['peak_rss'] / 2**30:.2f} GiB.", ""]
    lines += section_lines(sections)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and few runs")
    parser.add_argument("--out", type=Path, default=None,
                        help="report (default research/performance.md; --quick: ./lattices-research-quick/performance.md)")
    parser.add_argument("--skip-sections", action="store_true", help="only the lattice tables")
    parser.add_argument("--sizes", type=int, nargs="+", help="point counts (default 10^4..10^6; --quick: 10^4, 10^5)")
    parser.add_argument("--runs", type=int, help="timing runs per case (default: 9, 5 at 10^6; --quick: 3)")
    args = parser.parse_args(argv)
    args.out = args.out or research_path("performance.md", args.quick)
    rows = lattice_rows(args.quick, args.sizes, args.runs)
    huge = None if args.quick or args.sizes else huge_row()
    sections = {}
    if not args.skip_sections:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        for name in SECTIONS:
            try:
                module = importlib.import_module(name)
            except ImportError:
                continue
            sections[name] = module.run(args.quick)
    write_report(args.out, rows, huge, sections, args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
