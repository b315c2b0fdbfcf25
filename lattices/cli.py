"""The ``lattices`` command line.

``lattices demo``      deform the bundled bunny with a bent Bernstein lattice and a
                       locally edited B-spline lattice, write before/after PNGs
                       to ``research/gallery/`` and print bind/deform times.
``lattices research``  regenerate every report and picture in ``research/``
                       (runs ``experiments/run_all.py`` of the source checkout).
``lattices backends``  list the registered lattice back-ends.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["main", "bend_controls"]


def bend_controls(points: np.ndarray, along: int, toward: int, angle: float) -> np.ndarray:
    """Bend a control net: the coordinate ``along`` becomes an arc of total ``angle``.

    Points at the low end of ``along`` stay put; the net curls towards
    ``toward`` about the remaining axis, each layer keeping its distance from the
    centre line (a circular bend of the whole net).
    """
    low, high = points[:, along].min(), points[:, along].max()
    length = high - low
    radius = length / angle
    center = 0.5 * (points[:, toward].min() + points[:, toward].max())
    theta = (points[:, along] - low) / length * angle
    offset = points[:, toward] - center
    bent = points.copy()
    bent[:, along] = low + (radius - offset) * np.sin(theta)
    bent[:, toward] = center + radius - (radius - offset) * np.cos(theta)
    return bent


def demo(out: Path, model: str = "bunny", runs: int = 5) -> list[Path]:
    """Run the demo; returns the PNGs written."""
    import lattices as lt
    from lattices import data, viz
    from lattices.timing import median_time

    mesh = data.load(model)
    vertices = mesh.vertices
    print(f"model {model!r}: {mesh.n_vertices} vertices, {mesh.n_faces} faces")
    written = []

    bernstein = lt.Parallelepiped.around(vertices, shape=(5, 4, 4))
    bent = bend_controls(bernstein.rest, along=0, toward=1, angle=1.4)
    bernstein.deform(bernstein.bind(vertices[:8]), bent)      # load the compiled kernels before timing
    bind_ms, binding = median_time(lambda: bernstein.bind(vertices), runs)
    deform_ms, moved = median_time(lambda: bernstein.deform(binding, bent), runs)
    print(f"bernstein 5x4x4 bend     bind {bind_ms:8.2f} ms   deform {deform_ms:8.2f} ms")
    written.append(viz.before_after(out / f"{model}_bernstein_bend.png", mesh, moved, bernstein, bent,
                                    title="Bernstein 5x4x4, bent net"))

    bspline = lt.Parallelepiped.around(vertices, shape=(7, 7, 6), basis="bspline", degree=3)
    pose = bspline.rest.copy()
    grid = pose.reshape(*bspline.shape, 3)
    size = vertices.max(axis=0) - vertices.min(axis=0)
    # Pull up and stretch the layers around the head: a local edit.
    grid[1:3, 4:6, 1:5, 1] += 0.2 * size[1]
    grid[0:2, 4:6, 1:5, 0] -= 0.12 * size[0]
    bspline.deform(bspline.bind(vertices[:8]), pose)
    bind_ms, binding = median_time(lambda: bspline.bind(vertices), runs)
    deform_ms, moved = median_time(lambda: bspline.deform(binding, pose), runs)
    changed = np.linalg.norm(moved - vertices, axis=1) > 1e-9 * size.max()
    print(f"cubic B-spline 7x7x6 edit bind {bind_ms:8.2f} ms   deform {deform_ms:8.2f} ms"
          f"   ({changed.mean():.0%} of vertices moved: local support)")
    written.append(viz.before_after(out / f"{model}_bspline_local.png", mesh, moved, bspline, pose,
                                    title="cubic B-spline 7x7x6, local edit"))
    for path in written:
        print(f"wrote {path}")
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="lattices", description="Spatial deformations: FFD lattices and friends.")
    commands = parser.add_subparsers(dest="command", required=True)
    run_demo = commands.add_parser("demo", help="deform the bundled bunny and write pictures")
    run_demo.add_argument("--out", type=Path, default=Path("research") / "gallery", help="folder for the PNGs")
    run_demo.add_argument("--model", default="bunny", help="bundled model name (see lattices.data.names())")
    run_demo.add_argument("--runs", type=int, default=5, help="timing runs (medians are printed)")
    research = commands.add_parser("research", help="regenerate the reports and pictures in research/")
    research.add_argument("--quick", action="store_true", help="small sizes and quick pictures")
    commands.add_parser("backends", help="list the registered lattice back-ends")
    args = parser.parse_args(argv)
    if args.command == "demo":
        demo(args.out, args.model, max(1, args.runs))
    elif args.command == "research":
        import importlib.util

        script = Path(__file__).resolve().parent.parent / "experiments" / "run_all.py"
        if not script.is_file():
            raise SystemExit(f"lattices research needs the source checkout: {script} is missing")
        spec = importlib.util.spec_from_file_location("run_all", script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.main(["--quick"] if args.quick else [])
    else:
        import lattices as lt

        for name, cls in lt.backends().items():
            print(f"{name:16s} lattices.{cls.__name__}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
