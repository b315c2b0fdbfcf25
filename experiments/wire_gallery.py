"""Pictures of wires (Singh & Fiume 1998) pulling the bundled bunny.

Writes ``research/gallery/wires_bunny.png``: a wire laid along the bunny's
flank (a shortest edge path between two vertices, `Wire.along_path`) is
pulled away from the body, and the panels vary one control each under the
same camera: the radius of influence ``r`` (dropoff distance), the radial
scale ``s``, the tangent rotation (0 and 1, with the wire also tilted) and a
domain curve (holder) below the wire that bounds the region on its side
(with the smooth edge between the two sides, ``domain_edge="smooth"``).
Each panel draws the posed wire (red) over its control polygon (blue), and
the domain curve where one is used, close up.

Usage::

    python experiments/wire_gallery.py [--out research/gallery] [--quick]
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

#: Height (y) of the wire and of the domain curve on the flank, and the x span of both.
WIRE_HEIGHT, DOMAIN_HEIGHT, SPAN = 0.17, 0.08, (0.25, 0.52)
#: How far the middle of the wire is pulled out of the flank (+z).
PULL = 0.08


def flank_vertex(mesh: lt.Mesh, x: float, y: float) -> int:
    """The vertex facing the camera (+z side) nearest to ``(x, y)`` in the side view."""
    v = mesh.vertices
    near = np.flatnonzero(np.hypot(v[:, 0] - x, v[:, 1] - y) < 0.015)
    return int(near[np.argmax(v[near, 2])])


def flank_wire(mesh: lt.Mesh, height: float, radius: float, **options) -> lt.Wire:
    ends = [flank_vertex(mesh, SPAN[0], height), flank_vertex(mesh, SPAN[1], height)]
    return lt.Wire.along_path(mesh, ends, radius=radius, kind="bspline", controls=8, **options)


def pulled(wire: lt.Wire, tilt: float = 0.0) -> lt.Curve:
    """The wire pulled out of the flank in the middle (ends fixed), optionally tilted about +z."""
    controls = wire.curve.control_points
    u = np.linspace(0.0, 1.0, len(controls))
    moved = controls + PULL * np.sin(np.pi * u)[:, None] * [0.0, 0.0, 1.0]
    if tilt:
        middle = moved.mean(axis=0)
        c, s = np.cos(tilt), np.sin(tilt)
        moved = (moved - middle) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T + middle
    return wire.curve.with_control_points(moved)


def panels(mesh: lt.Mesh) -> list:
    """``(mesh, wire, pose, title)`` panels: rest, then one control varied per panel."""
    domain = flank_wire(mesh, DOMAIN_HEIGHT, radius=0.05).curve
    cases = [("r = 0.03", dict(radius=0.03), 0.0), ("r = 0.08", dict(radius=0.08), 0.0),
             ("s = 2.5, r = 0.05", dict(radius=0.05, scale=2.5), 0.0),
             ("tilted, rotation 0", dict(radius=0.07, rotation=0.0), 0.5),
             ("tilted, rotation 1", dict(radius=0.07, rotation=1.0), 0.5),
             ("r = 0.03, domain curve", dict(radius=0.03, domain=domain, domain_edge="smooth"), 0.0)]
    rest_wire = flank_wire(mesh, WIRE_HEIGHT, radius=0.03, domain=domain)
    items = [(mesh, rest_wire, None, "rest: wire and domain curve")]
    for title, options, tilt in cases:
        wire = flank_wire(mesh, WIRE_HEIGHT, **options)
        moved = pulled(wire, tilt)
        items.append((wire(mesh, moved), wire, moved, title))
    return items


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "gallery")
    parser.add_argument("--quick", action="store_true", help="the coarse bunny and small pictures")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    mesh = lt.data.load("bunny_coarse" if args.quick else "bunny")
    items = panels(mesh)
    size = (220 * len(items), 240) if args.quick else (480 * len(items), 520)
    low, high = np.array([SPAN[0] - 0.1, DOMAIN_HEIGHT - 0.1, 0.3]), np.array([SPAN[1] + 0.1, WIRE_HEIGHT + 0.1, 0.6])
    path = viz.panels(args.out / "wires_bunny.png", items, window_size=size, direction=(0.35, 0.25, 1.0),
                      frame=np.stack([low, high]))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
