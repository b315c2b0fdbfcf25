"""Speed and memory of wraps: binding points to a 5,000-face control mesh and re-posing them.

The control mesh is the Stanford bunny decimated to 5,000 faces
(`Wrap.from_mesh`); the points are spread over the full-resolution bunny's
surface (area-weighted) and pushed off it along the normal by up to half the
radius, as a skin and its layers would be.  ``run(quick)`` returns one row per
case with the median wall time of bind and of deform (every control vertex
moved), the mean number of faces each point is bound to and the binding's
memory per point, at three radii (the widest at 10^5 points only).  ``quick`` uses 10^4 points and skips 10^6.
Run alone: ``python experiments/bench_wraps.py [--quick]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices  # noqa: E402
from lattices.timing import median_time  # noqa: E402

CONTROL_FACES = 5000
#: Radius of influence in mean control-edge lengths, and the largest point count run at it.
RADII = ((0.5, 10**6), (1.0, 10**6), (2.0, 10**5))
TARGETS_MS = {("bind", 10**5): 2000, ("deform", 10**5): 15, ("deform", 10**6): 150}


def skin_points(mesh, n, offset, seed=0):
    """``n`` points on ``mesh`` (area-weighted), moved along the face normal by up to ``offset``."""
    rng = np.random.default_rng(seed)
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    face = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    normal = cross[face] / area[face, None]
    lift = rng.uniform(-offset, offset, (n, 1))
    return a[face] + u[:, None] * (b - a)[face] + v[:, None] * (c - a)[face] + lift * normal


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows (see the module docstring).

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.
    """
    bunny = lattices.data.load("bunny")
    control = lattices.Wrap.from_mesh(bunny, CONTROL_FACES)
    edge = control.mean_edge_length
    sizes = (10**3,) if smoke else (10**4,) if quick else (10**5, 10**6)
    runs = 1 if smoke else 3 if quick else 5
    rng = np.random.default_rng(1)
    rows = []
    for factor, largest in RADII:
        wrap = lattices.Wrap(control.rest, control.faces, radius=factor * edge, exponent=2.0)
        pose = wrap.rest + rng.normal(0, 0.2 * edge, wrap.rest.shape)
        wrap.deform(wrap.bind(wrap.rest[:50]), pose)                  # compile the kernels once
        for n in (size for size in sizes if size <= largest):
            points = skin_points(bunny, n, 0.5 * wrap.radius)
            bind_runs = 1 if n >= 10**6 else runs
            bind_ms, binding = median_time(lambda: wrap.bind(points), bind_runs)
            deform_ms, _ = median_time(lambda: wrap.deform(binding, pose), runs)
            rows.append({"section": "Wraps (Singh & Kokkevis), bunny decimated to a 5,000-face control mesh",
                         "case": f"radius {factor:g} mean edge", "points": n, "faces": wrap.n_faces,
                         "faces_per_point": binding.meta["faces_per_point"],
                         "unreached_share": binding.meta["unreached"] / n,
                         "bind_ms": bind_ms, "target_bind_ms": TARGETS_MS.get(("bind", n)),
                         "deform_ms": deform_ms, "target_deform_ms": TARGETS_MS.get(("deform", n)),
                         "binding_bytes_per_point": binding.nbytes / n})
            print(f"wrap r={factor:g} edge n={n:>8d}: {binding.meta['faces_per_point']:.1f} faces/point, "
                  f"bind {bind_ms:8.1f} ms, deform {deform_ms:7.1f} ms, {binding.nbytes / n:.0f} B/point", flush=True)
            del binding
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (10^4 points, no 10^6); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "10^4 points, no 10^6", argv)


if __name__ == "__main__":
    raise SystemExit(main())
