"""Pictures of extended free-form deformation (Coquillart 1990).

Writes two PNGs into ``--out`` (default ``research/gallery``):

* ``extended_edited_bunny.png`` -- the bunny bound inside a cubic B-spline
  lattice (linear through the depth) that was bent into an arch *before*
  binding (`lattices.Extended.from_edited`, by Bezier extraction), then posed
  by bending the arch the other way: the bunny, undeformed inside the bent
  lattice, bends by twice the arch, ``x' = F(F°^{-1}(x))``.
* ``extended_cylinder_twist.png`` -- a finely triangulated hexagonal
  cylinder (whose edges make the twist visible) bound inside a cylindrical
  lattice of tricubic Bezier wedges (`lattices.Extended.cylinder`), posed with
  a twist about the axis and a bulge in the middle.

Usage::

    python experiments/extended_gallery.py [--out research/gallery] [--model bunny] [--quick]

References
----------
.. [1] S. Coquillart, "Extended free-form deformation: a sculpturing tool for
   3D geometric modeling", SIGGRAPH '90, Computer Graphics 24(4):187-196, 1990.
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

#: Bow of the edited lattice, as a fraction of the box's width.
ARCH = 0.28
#: Twist from the bottom to the top of the cylinder (radians) and the bulge of its middle.
TWIST = 0.75 * np.pi
BULGE = 0.35
#: Height of the cylindrical lattice (radius 1).
HEIGHT = 3.0


def edited_bunny(mesh: lt.Mesh):
    """The lattice bent before binding, and the pose bent the other way.

    A B-spline box with room around the model (cubic across and up, linear
    through the depth) is bowed along ``x`` as a function of height (the
    middle layers pushed out by ``ARCH`` of the width), so the model still lies
    inside; the pose bows it by as much the other way.

    Returns
    -------
    lattice : Extended
    pose : (K, 3) float
    deformed : (n, 3) float
    """
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    extent = high - low
    width = extent[0]
    margin = 0.08 * extent.max()
    origin = low - margin
    size = extent + 2 * margin + [ARCH * width, 0.0, 0.0]
    box = lt.Parallelepiped(origin - [ARCH * width, 0.0, 0.0], np.diag(size), shape=(4, 6, 2),
                            basis="bspline", degree=(3, 3, 1))
    height = (box.rest[:, 1] - box.origin[1]) / size[1]
    bow = ARCH * width * np.sin(np.pi * height)
    edited = box.rest.copy()
    edited[:, 0] += bow
    lattice = lt.Extended.from_edited(box, edited)
    binding = lattice.bind(mesh.vertices)
    if not binding.inside.all():
        raise RuntimeError(f"{int((~binding.inside).sum())} vertices fell outside the edited lattice")
    pose = box.rest.copy()
    pose[:, 0] -= bow
    return lattice, pose, lattice.deform(binding, pose)


def cylinder_mesh(subdivisions: int) -> lt.Mesh:
    """A closed hexagonal cylinder of radius 0.85 and height 2.8 about the z axis, from z = 0.1."""
    import pyvista as pv

    cylinder = pv.Cylinder(center=(0.0, 0.0, 1.5), direction=(0.0, 0.0, 1.0), radius=0.85, height=2.8,
                           resolution=6, capping=True)
    surface = cylinder.triangulate().subdivide(subdivisions, "linear").clean()
    return lt.Mesh.from_pyvista(surface)


def twisted_cylinder(mesh: lt.Mesh):
    """A cylindrical lattice around ``mesh`` and a twist-and-bulge pose.

    Every control point turns about the axis by ``TWIST`` times its height
    fraction and moves away from the axis by ``1 + BULGE sin(pi h)``.

    Returns
    -------
    lattice : Extended
    pose : (K, 3) float
    deformed : (n, 3) float
    """
    lattice = lt.Extended.cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], radius=1.0, height=HEIGHT, sectors=6,
                                   layers=4)
    binding = lattice.bind(mesh.vertices)
    if not binding.inside.all():
        raise RuntimeError(f"{int((~binding.inside).sum())} vertices fell outside the cylindrical lattice")
    rest = lattice.rest
    fraction = rest[:, 2] / HEIGHT
    angle = TWIST * fraction
    scale = 1.0 + BULGE * np.sin(np.pi * fraction)
    cos, sin = np.cos(angle), np.sin(angle)
    pose = np.column_stack([scale * (cos * rest[:, 0] - sin * rest[:, 1]),
                            scale * (sin * rest[:, 0] + cos * rest[:, 1]), rest[:, 2]])
    return lattice, pose, lattice.deform(binding, pose)


def main(argv=None) -> list[Path]:
    """Write the two pictures; returns their paths."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None,
                        help="folder for the PNGs (default research/gallery; --quick: ./lattices-research-quick/gallery)")
    parser.add_argument("--model", default="bunny", choices=lt.data.names(), help="model for the edited lattice")
    parser.add_argument("--quick", action="store_true", help="coarse models (bunny_coarse, a coarser cylinder)")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    out = Path(args.out) if args.out else research_path("gallery", args.quick)
    model = "bunny_coarse" if args.quick else args.model
    mesh = lt.data.load(model)
    lattice, pose, deformed = edited_bunny(mesh)
    written = [viz.before_after(out / "extended_edited_bunny.png", mesh, deformed, lattice, pose,
                                title="bound inside a bent lattice, posed bent the other way",
                                direction=(0.0, 0.15, 1.0))]
    tube = cylinder_mesh(3 if args.quick else 5)
    lattice, pose, deformed = twisted_cylinder(tube)
    written.append(viz.before_after(out / "extended_cylinder_twist.png", tube, deformed, lattice, pose,
                                    title="cylindrical lattice: twist and bulge",
                                    direction=(1.0, 0.35, 0.45), view_up=(0.0, 0.0, 1.0)))
    for path in written:
        print(path)
    return written


if __name__ == "__main__":
    main()
