"""Speed of the wire deformer: binding and deforming many points with several wires.

``run(quick)`` returns one row per case, ``{"section", "case", "median_ms",
"runs", "target_ms"}``: the median wall time (``time.perf_counter``) of
several runs.  Five wires, each a centripetal Catmull-Rom reference of 200
segments (a helix turned by a fifth of a turn per wire, radius of influence
0.3), bind 10^6 points spread through a box around them (``quick``: 10^5,
targets scaled) and deform them after every wire's control points moved.
Run alone: ``python experiments/bench_wires.py [--quick]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices  # noqa: E402
from lattices.timing import median_time  # noqa: E402

#: Targets of the issue, in milliseconds, for 10^6 points (bind, deform) and 10^5 (deform).
BIND_MS, DEFORM_MS, INTERACTIVE_MS = 3000.0, 150.0, 15.0


def wires(count: int = 5, segments: int = 200, radius: float = 0.3) -> list:
    """``count`` helical wires of ``segments`` segments, each turned by ``1 / count`` of a turn."""
    s = np.linspace(0.0, 1.0, segments + 1)
    out = []
    for i in range(count):
        turn = 2 * np.pi * i / count
        spread = 0.6 + 0.5 * s
        out.append(lattices.Wire(lattices.CatmullRom(np.c_[spread * np.cos(6 * s + turn),
                                                           spread * np.sin(6 * s + turn), 2 * s]), radius=radius))
    return out


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows (see the module docstring).

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.
    """
    n = 10 ** 4 if smoke else 10 ** 5 if quick else 10 ** 6
    label = f"1e{int(round(np.log10(n)))}"
    factor = n / 10 ** 6
    rng = np.random.default_rng(0)
    points = rng.uniform([-1.5, -1.5, -0.5], [1.5, 1.5, 2.5], (n, 3))
    deformer = lattices.WireDeformer(wires(), mode="magnitude", exponent=1.0)
    pose = [wire.curve.control_points + rng.normal(0.0, 0.05, wire.curve.control_points.shape)
            for wire in deformer.wires]
    deformer.deform(deformer.bind(points[:1000]), pose)            # compile the kernels first
    bind_runs, runs = (1, 1) if smoke else (2, 5) if quick else (3, 7)
    bind_ms, binding = median_time(lambda: deformer.bind(points), bind_runs)
    share = f"{100 * binding.inside.mean():.0f}% influenced"
    rows = [{"section": "Wires", "case": f"bind {label} points to 5 wires of 200 segments ({share})",
             "median_ms": bind_ms, "runs": bind_runs, "target_ms": BIND_MS * factor},
            {"section": "Wires", "case": f"deform {label} points, 5 wires, magnitude blend ({share})",
             "median_ms": median_time(lambda: deformer.deform(binding, pose), runs)[0], "runs": runs,
             "target_ms": DEFORM_MS * factor}]
    small = points[: 10 ** 5] if not quick else points[: 10 ** 4]
    small_binding = deformer.bind(small)
    rows.append({"section": "Wires", "case": f"deform {'1e5' if not quick else '1e4'} points, 5 wires (interactive)",
                 "median_ms": median_time(lambda: deformer.deform(small_binding, pose), runs)[0], "runs": runs,
                 "target_ms": INTERACTIVE_MS * (1.0 if not quick else 0.1)})
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^5 points instead of 10^6); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^5 points instead of 10^6", argv)


if __name__ == "__main__":
    raise SystemExit(main())
