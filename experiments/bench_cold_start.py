"""What a first run costs: each deformer family's first bind and deform of the bunny in a fresh process.

A new user's first call compiles the library's kernels (numba), and the
compiled code is cached on disk for every later process.  This section runs
each case in a fresh Python process twice: cold, with an empty
``NUMBA_CACHE_DIR`` of its own (nothing compiled yet, as after an install),
then warm, a second fresh process with the same cache.  Each process loads
the bunny (`lattices.data.load`), builds the deformer around its vertices
(``around``), binds them and deforms them with every control moved; it
reports the seconds of each step, and the parent the process's wall time.

The command-line rows time ``lattices demo`` (cold and warm, the same way),
``import lattices`` and ``lattices --help`` (warm: medians of several fresh
processes) beside a bare ``python -c pass``.

``run(cold_runs, warm_runs)`` returns one row per case; `section_lines` turns
them into the report's "Cold start" section.  Run alone through
``python experiments/benchmark.py --cold-start``, which replaces that section
of the report in place.  Cold runs are expensive (every kernel compiles), so
they default to one per case; the report says how many ran.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: The report's section title (`replace_section` finds it by this heading).
SECTION = "Cold start"
#: Each case: the expression that builds the deformer from ``points`` (the bunny's vertices, float64), with
#: ``lt`` the library.
CASES = {
    "parallelepiped, Bernstein 5^3": "lt.Parallelepiped.around(points, shape=(5, 5, 5))",
    "parallelepiped, cubic B-spline 8^3": "lt.Parallelepiped.around(points, shape=(8, 8, 8), basis='bspline', "
                                          "degree=3)",
    "extended": "lt.Extended.around(points)",
    "tetrahedral": "lt.Tetrahedral.around(points)",
    "catmull_clark": "lt.CatmullClark.around(points)",
    "dirichlet": "lt.Dirichlet.around(points)",
    "wire": "lt.Wire.around(points)",
    "wrap": "lt.Wrap.around(points)",
    "rbf": "lt.RBF.around(points)",
    "cage": "lt.Cage.around(points)",
    "Barr twist": "lt.Twist('z')",
    "axial": "lt.AxialDeformer.around(points)",
}
#: Targets, seconds: a family's first build + bind + deform, cold; ``lattices demo`` cold; ``import lattices``
#: and ``lattices --help`` warm (whole processes).
FAMILY_TARGET_S, DEMO_TARGET_S, IMPORT_TARGET_S, HELP_TARGET_S = 10.0, 45.0, 0.5, 0.3

#: The program of one case's process: ``{build}`` is the case's expression.  It prints one JSON line of the
#: seconds of each step.  Nothing is imported before the clock starts.
CHILD = """\
import time
started = time.perf_counter()
import json
import sys
sys.path.insert(0, {root!r})
import numpy as np
import lattices as lt
imported = time.perf_counter()
points = np.asarray(lt.data.load("bunny").vertices, dtype=np.float64)
loaded = time.perf_counter()
deformer = {build}
built = time.perf_counter()
binding = deformer.bind(points)
bound = time.perf_counter()


def moved(rest):
    # Every control moved a little: arrays by a smooth offset, numbers by 0.1 (a twist rate, a wire's strength).
    if isinstance(rest, np.ndarray):
        return np.asarray(rest) + 0.01 * np.sin(np.arange(rest.size, dtype=np.float64)).reshape(rest.shape)
    if isinstance(rest, float):
        return rest + 0.1
    if isinstance(rest, dict):
        return {{key: moved(value) for key, value in rest.items()}}
    if isinstance(rest, (list, tuple)):
        return type(rest)(moved(value) for value in rest)
    return rest


pose = moved(deformer.rest)
out = deformer.deform(binding, pose)
deformed = time.perf_counter()
assert np.isfinite(out).all() and np.abs(out - points).max() > 0
print(json.dumps(dict(import_s=imported - started, load_s=loaded - imported, build_s=built - loaded,
                      bind_s=bound - built, deform_s=deformed - bound, points=len(points))))
"""


def _environment(cache: str) -> dict:
    """The parent's environment with ``NUMBA_CACHE_DIR`` = ``cache`` and the checkout first on the path."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _process(command, cache: str, cwd=None, timeout=1800) -> tuple[float, str]:
    """Run ``command`` with ``NUMBA_CACHE_DIR`` = ``cache``: (wall seconds, stdout); raises when it fails."""
    started = time.perf_counter()
    result = subprocess.run(command, env=_environment(cache), cwd=cwd, capture_output=True, text=True,
                            timeout=timeout)
    wall = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, command))} exited with {result.returncode}:\n{result.stderr[-2000:]}")
    return wall, result.stdout


def case_run(build: str, cache: str) -> dict:
    """One fresh process of the case ``build`` (see `CHILD`) with the cache folder ``cache``: its steps' seconds,
    ``first_s`` (build + bind + deform) and ``process_s`` (the whole process, interpreter start included)."""
    wall, out = _process([sys.executable, "-c", CHILD.format(root=str(ROOT), build=build)], cache)
    steps = json.loads(out.strip().splitlines()[-1])
    steps["first_s"] = steps["build_s"] + steps["bind_s"] + steps["deform_s"]
    steps["process_s"] = wall
    return steps


def _median_of(runs: list[dict]) -> dict:
    """Per key, the median over ``runs``."""
    return {key: statistics.median(run[key] for run in runs) for key in runs[0]}


def cold_and_warm(measure, cold_runs: int = 1, warm_runs: int = 3) -> tuple[dict, dict]:
    """``measure(cache)`` ``cold_runs`` times, each with a new empty cache (then kept for the warm runs of the
    last one), and ``warm_runs`` times on that cache: (median cold, median warm)."""
    cold, warm = [], []
    for _ in range(max(1, cold_runs)):
        cache = tempfile.mkdtemp(prefix="lattices-cold-")
        try:
            cold.append(measure(cache))
            if len(cold) == max(1, cold_runs):
                warm = [measure(cache) for _ in range(max(1, warm_runs))]
        finally:
            shutil.rmtree(cache, ignore_errors=True)
    return _median_of(cold), _median_of(warm)


def command_wall(command, cache: str, runs: int = 5) -> float:
    """Median wall seconds of ``runs`` fresh processes of ``command``."""
    return statistics.median(_process(command, cache)[0] for _ in range(max(1, runs)))


def run(cold_runs: int = 1, warm_runs: int = 3, cases=None, commands: bool = True, on_row=None) -> list[dict]:
    """The section's rows: (``commands``) the command-line rows, then every case of ``cases`` (default `CASES`)
    cold and warm.  A row: ``case``, ``cold_first_s``, ``warm_first_s``, ``cold_process_s``,
    ``warm_process_s``, ``target_s``, ``met`` and the cold steps.  ``on_row(rows so far)`` is called after each
    case (the report is written as the run goes, so that a run cut short keeps what it measured)."""
    rows = []
    if commands:                                  # first: the cheap rows and the demo, then the families
        rows += command_rows(cold_runs, warm_runs)
        if on_row is not None:
            on_row(rows)
    for name, build in (CASES if cases is None else cases).items():
        cold, warm = cold_and_warm(lambda cache: case_run(build, cache), cold_runs, warm_runs)
        rows.append(dict(case=name, cold_first_s=cold["first_s"], warm_first_s=warm["first_s"],
                         cold_process_s=cold["process_s"], warm_process_s=warm["process_s"],
                         cold_build_s=cold["build_s"], cold_bind_s=cold["bind_s"], cold_deform_s=cold["deform_s"],
                         cold_import_s=cold["import_s"], cold_load_s=cold["load_s"],
                         target_s=FAMILY_TARGET_S, met=cold["first_s"] <= FAMILY_TARGET_S))
        print(f"cold start: {name}: first build + bind + deform {cold['first_s']:.1f} s cold, "
              f"{warm['first_s']:.2f} s warm; process {cold['process_s']:.1f} / {warm['process_s']:.1f} s", flush=True)
        if on_row is not None:
            on_row(rows)
    return rows


def command_rows(cold_runs: int = 1, warm_runs: int = 3) -> list[dict]:
    """``lattices demo`` cold and warm (into a scratch folder), then ``import lattices``, ``lattices --help`` and
    ``python -c pass`` warm (medians of five processes)."""
    rows = []
    scratch = tempfile.mkdtemp(prefix="lattices-demo-")
    try:
        demo = [sys.executable, "-m", "lattices.cli", "demo", "--out", scratch]
        cold, warm = cold_and_warm(lambda cache: {"s": _process(demo, cache, cwd=scratch)[0]}, cold_runs, warm_runs)
        rows.append(dict(case="lattices demo", cold_process_s=cold["s"], warm_process_s=warm["s"],
                         target_s=DEMO_TARGET_S, met=cold["s"] <= DEMO_TARGET_S))
        print(f"cold start: lattices demo {cold['s']:.1f} s cold, {warm['s']:.1f} s warm", flush=True)
        for name, command, target in (
                ("import lattices", [sys.executable, "-c", "import lattices"], IMPORT_TARGET_S),
                ("lattices --help", [sys.executable, "-m", "lattices.cli", "--help"], HELP_TARGET_S),
                ("python -c pass (the interpreter alone)", [sys.executable, "-c", "pass"], None)):
            seconds = command_wall(command, scratch)
            rows.append(dict(case=name, warm_process_s=seconds, target_s=target,
                             met=None if target is None else seconds <= target))
            print(f"cold start: {name} {seconds:.2f} s", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return rows


def _seconds(value, digits: int = 1) -> str:
    return "" if value is None else f"{value:.{digits}f}"


def section_lines(rows: list[dict], cold_runs: int = 1, warm_runs: int = 3, machine: str = "",
                  missing=()) -> list[str]:
    """The report's section: how it was measured, then one table of the cases and one of the commands;
    ``missing`` names the cases not measured (yet)."""
    lines = [f"## {SECTION}", "",
             "What a first run costs. Each case runs in a fresh Python process with an empty `NUMBA_CACHE_DIR` of "
             "its own (cold: every kernel it calls compiles, as after an install), then in further fresh processes "
             "with the same cache (warm: the compiled kernels load from disk). A process loads the bunny "
             "(28,088 vertices), builds the deformer with `around` (defaults), binds the vertices and deforms "
             "them with every control moved. First = build + bind + deform inside the process; process = the "
             "whole process's wall time (interpreter start, `import lattices` and loading the model included). "
             f"Cold: {'the median of ' + str(cold_runs) + ' runs' if cold_runs > 1 else 'one run'} per case; warm: "
             f"the median of {warm_runs}. Regenerate this section alone with "
             "`python experiments/benchmark.py --cold-start` (it replaces this section of the report in place); "
             f"measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
             + (f" on {machine}" if machine else f" with Python {platform.python_version()}") + ". Other work on "
             "the machine while it ran makes these figures pessimistic."
             + (f" Not measured in this run: {', '.join(missing)}." if missing else ""), "",
             "| case | cold first s | warm first s | cold build / bind / deform s | cold import + load s | "
             "cold process s | warm process s | target (cold first) s | met |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for row in rows:
        if "cold_first_s" not in row:
            continue
        lines.append(f"| {row['case']} | {_seconds(row['cold_first_s'])} | {_seconds(row['warm_first_s'], 2)} | "
                     f"{row['cold_build_s']:.1f} / {row['cold_bind_s']:.1f} / {row['cold_deform_s']:.1f} | "
                     f"{row['cold_import_s'] + row['cold_load_s']:.1f} | "
                     f"{_seconds(row['cold_process_s'])} | {_seconds(row['warm_process_s'])} | "
                     f"{row['target_s']:g} | {'yes' if row['met'] else 'no'} |")
    commands = [row for row in rows if "cold_first_s" not in row]
    if commands:
        lines += ["", "| command | cold s | warm s | target s | met |", "|---|---:|---:|---:|---|"]
        for row in commands:
            target = "" if row["target_s"] is None else f"{row['target_s']:g}"
            met = "" if row["met"] is None else ("yes" if row["met"] else "no")
            warm_digits = 1 if "cold_process_s" in row else 2
            lines.append(f"| `{row['case']}` | {_seconds(row.get('cold_process_s'))} | "
                         f"{_seconds(row['warm_process_s'], warm_digits)} | {target} | {met} |")
        lines += ["", "`lattices demo` and `lattices --help` run as `python -m lattices.cli ...`; the demo's cold "
                  "target applies to its first run, the import and help targets to warm processes."]
    return lines + [""]


def replace_section(text: str, lines: list[str]) -> str:
    """``text`` (a Markdown report) with its `SECTION` section (from its ``## `` heading to the next ``## ``
    heading or the end) replaced by ``lines``; appended at the end when the report has none."""
    heading = f"## {SECTION}"
    kept = text.splitlines()
    start = next((i for i, line in enumerate(kept) if line.strip() == heading), None)
    if start is None:
        body = kept + ([""] if kept and kept[-1].strip() else [])
        return "\n".join(body + lines).rstrip("\n") + "\n"
    end = next((i for i in range(start + 1, len(kept)) if kept[i].startswith("## ")), len(kept))
    return "\n".join(kept[:start] + lines + kept[end:]).rstrip("\n") + "\n"
