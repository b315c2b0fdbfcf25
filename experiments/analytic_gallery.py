"""Pictures of the analytic deformers: Barr's taper, twist, bend and a compound.

Writes ``research/gallery/barr_deformations.png``: a finely triangulated bar
(and the bundled bunny, with ``--model``) under a taper, a twist, a bend with
a bounded region (rigid continuation beyond it) and the compound of all three
(Barr's compound deformations, 1984), each panel under the same camera.

Usage::

    python experiments/analytic_gallery.py [--out research/gallery] [--quick]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402
from lattices import viz  # noqa: E402
from lattices.cli import research_path  # noqa: E402


def bar(subdivisions: int) -> lt.Mesh:
    """A 1 x 1 x 4 bar along z with its base at z = 0, finely triangulated."""
    import pyvista as pv

    box = pv.Box(bounds=(-0.5, 0.5, -0.5, 0.5, 0.0, 4.0), level=(4 * subdivisions, 4 * subdivisions, 16 * subdivisions),
                 quads=False)
    return lt.Mesh.from_pyvista(box.clean())


def deformers(height: float) -> list[tuple[str, lt.Deformer]]:
    taper = lt.Taper("z", (0.0, height, 1.0, 0.35))
    twist = lt.Twist("z", rate=np.pi / height)
    bend = lt.Bend(axis="z", toward="x", rate=1.2 / height, center=0.0, bounds=(0.25 * height, 0.9 * height))
    return [("taper 1 -> 0.35", taper), ("twist 180 deg", twist), ("bend, bounded region", bend),
            ("compound: taper, twist, bend", lt.Compose([taper, twist, bend]))]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the PNG (default research/gallery; --quick: ./lattices-research-quick/gallery)")
    parser.add_argument("--quick", action="store_true", help="a coarse bar and small pictures")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    args.out = args.out or research_path("gallery", args.quick)
    mesh = bar(1 if args.quick else 4)
    height = float(np.ptp(mesh.vertices[:, 2]))
    items = [(mesh, None, None, "rest")]
    for title, deformer in deformers(height):
        items.append((mesh.with_vertices(deformer(mesh.vertices)), None, None, title))
    size = (250 * len(items), 300) if args.quick else (520 * len(items), 700)
    path = viz.panels(args.out / "barr_deformations.png", items, window_size=size,
                      direction=(0.2, -1.0, 0.35), view_up=(0.0, 0.0, 1.0))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
