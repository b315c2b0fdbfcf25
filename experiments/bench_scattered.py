"""Speed of RBF, IDW and cage deformers: bind and re-pose.

``run(quick)`` returns one row per case, ``{"section", "case", "points",
"bind_ms", "re-pose_ms", "target_bind_ms", "target_re-pose_ms",
"bind_cpu_ms", "re-pose_cpu_ms", "binding_MB"}``: wall times are medians of
several runs (``time.perf_counter``), CPU times (``time.process_time``, all
threads) of one run.  The
targets are for 2 cores: RBF with 100 controls on 10^6 points (bind <= 1 s,
re-pose <= 60 ms), local RBF with 2,000 controls and 32 neighbours on 10^6
points (bind <= 5 s, re-pose <= 80 ms), mean value coordinates of a
1,000-triangle cage on 10^5 points (bind <= 3 s, re-pose <= 15 ms).
``quick`` divides the point counts by 100 (no targets then).

Run alone: ``python experiments/bench_scattered.py [--quick]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import lattices as lt  # noqa: E402
from lattices.timing import median_time  # noqa: E402

SECTION = "Scattered data and cages (RBF, IDW, cage coordinates)"


def _sphere_cage(triangles: int = 1000) -> lt.Mesh:
    """A UV sphere of radius 1 with about ``triangles`` triangles, faces outward."""
    import pyvista as pv

    resolution = int(round(np.sqrt(triangles / 2.0))) + 1
    mesh = lt.Mesh.from_pyvista(pv.Sphere(radius=1.0, theta_resolution=resolution, phi_resolution=resolution).clean())
    corners = mesh.vertices[mesh.faces]
    faces = mesh.faces
    if np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum() < 0:
        faces = faces[:, ::-1]
    return lt.Mesh(mesh.vertices, faces)


def _row(name, deformer, points, pose, runs, target_bind=None, target_pose=None):
    box = {}

    def bind():
        box["binding"] = deformer.bind(points)

    bind_ms = median_time(bind, max(1, runs // 2))[0]
    binding = box["binding"]
    deform_ms = median_time(lambda: deformer.deform(binding, pose), runs)[0]
    # CPU time of one call (all threads): the work done, whatever else the machine runs.
    start = time.process_time()
    deformer.deform(binding, pose)
    deform_cpu = 1e3 * (time.process_time() - start)
    start = time.process_time()
    deformer.bind(points)
    bind_cpu = 1e3 * (time.process_time() - start)
    row = {"section": SECTION, "case": name, "points": len(points), "bind_ms": bind_ms, "re-pose_ms": deform_ms,
           "target_bind_ms": target_bind, "target_re-pose_ms": target_pose, "bind_cpu_ms": bind_cpu,
           "re-pose_cpu_ms": deform_cpu, "binding_MB": binding.nbytes / 2 ** 20}
    print(f"{name:58s} n={len(points):>8d}  bind {bind_ms:9.1f} ms  re-pose {deform_ms:8.1f} ms"
          f"  (cpu {bind_cpu:9.1f} / {deform_cpu:8.1f} ms)", flush=True)
    return row


def run(quick: bool = False, smoke: bool = False) -> list[dict]:
    """Benchmark rows (see the module docstring).

    ``smoke`` (the test suite's size): fewer points than ``quick`` and one run.
    """
    rng = np.random.default_rng(0)
    scale = 1000 if smoke else 100 if quick else 1
    runs = 1 if smoke else 3 if quick else 5
    targets = (lambda value: None) if quick else (lambda value: value)
    rows = []

    million = rng.uniform(-1, 1, (10 ** 6 // scale, 3))
    controls = rng.uniform(-1, 1, (100, 3))
    pose = controls + rng.normal(0, 0.05, controls.shape)
    rbf = lt.RBF(controls, kernel="gaussian", length_scale=0.5)
    rows.append(_row("RBF gaussian, 100 controls", rbf, million, pose, runs, targets(1000), targets(60)))
    rbf = lt.RBF(controls, kernel="wendland_c2", length_scale=0.5, degree=-1)
    rows.append(_row("RBF wendland_c2 r=0.5 (sparse kernel), 100 controls", rbf, million, pose, runs))
    idw = lt.IDW(controls)
    rows.append(_row("IDW power 2, 100 controls", idw, million, pose, runs))

    many = rng.uniform(-1, 1, (2000, 3))
    pose = many + rng.normal(0, 0.02, many.shape)
    local = lt.RBF(many, kernel="thin_plate_spline", length_scale=1.0, neighbors=32, stencil="control")
    rows.append(_row("local RBF tps, 2,000 controls, 32 neighbours, control stencils", local, million, pose, runs,
                     targets(5000), targets(80)))
    local = lt.RBF(many, kernel="thin_plate_spline", length_scale=1.0, neighbors=32, stencil="point")
    rows.append(_row("local RBF tps, 2,000 controls, 32 neighbours, point stencils", local,
                     million[:10 ** 5 // scale], pose, max(1, runs // 2)))

    cage = _sphere_cage(1000)
    inside = rng.uniform(-0.55, 0.55, (10 ** 5 // scale, 3))
    pose = cage.vertices * [1.2, 1.0, 0.9] + rng.normal(0, 0.01, cage.vertices.shape)
    rows.append(_row(f"Cage mean value, {cage.n_faces} triangles", lt.Cage(cage.vertices, cage.faces), inside, pose,
                     runs, targets(3000), targets(15)))
    box = {}
    build_ms = median_time(lambda: box.setdefault("cage", lt.Cage(cage.vertices, cage.faces, coordinates="harmonic",
                                                                   resolution=0.08)), 1)[0]
    harmonic = box["cage"]
    row = _row(f"Cage harmonic, {cage.n_faces} triangles, {len(harmonic.tet_mesh.cells)} tets", harmonic, inside,
               pose, runs)
    row["case"] += f" (tetrahedralise + solve {build_ms / 1000:.1f} s)"
    rows.append(row)
    return rows


def main(argv=None) -> int:
    """Command line: ``--quick`` (point counts divided by 100); prints the rows as the report's table."""
    from benchmark import section_main

    return section_main(run, __doc__, "point counts divided by 100", argv)


if __name__ == "__main__":
    raise SystemExit(main())
