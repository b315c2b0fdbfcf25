"""Pictures of the tetrahedral lattice: the bunny in a tet cage that follows its shape.

Writes into ``--out`` (default ``research/gallery``):

* ``tetrahedral_bunny.png`` -- the bunny inside a tet cage built around it by
  `lattices.Tetrahedral.around` (an offset of its surface, coarsened with
  pymeshlab and filled by pytetwild), at rest and under a pose that twists the
  cage about the vertical axis and leans its top forward (degree 1:
  piecewise-affine, creased across tet faces);
* ``tetrahedral_bunny_quadratic.png`` -- the same cage at degree 2 (Bernstein-
  Bezier tets, control points at the edge midpoints shared between tets), the
  same twist applied to every control point (corners and edge midpoints), so
  each tet follows the smooth twist to second order instead of linearly (the
  cage drawn is the tet edges, not the denser quadratic net).

Usage::

    python experiments/tetrahedral_gallery.py [--out research/gallery] [--quick]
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

#: Twist from the bottom to the top of the cage (radians) and the lean of its top (fraction of height).
TWIST = 0.9
LEAN = 0.35
#: About how many cage vertices.
CONTROLS = 150


def twist_pose(lattice: lt.Tetrahedral) -> np.ndarray:
    """Every control point turned about the vertical (y) axis by ``TWIST`` times its height fraction,
    then moved along x by ``LEAN`` times the height times the fraction squared."""
    rest = lattice.rest
    low, high = lattice.vertices.min(axis=0), lattice.vertices.max(axis=0)
    centre = 0.5 * (low + high)
    fraction = (rest[:, 1] - low[1]) / (high[1] - low[1])
    angle = TWIST * fraction
    x, z = rest[:, 0] - centre[0], rest[:, 2] - centre[2]
    pose = rest.copy()
    pose[:, 0] = centre[0] + np.cos(angle) * x + np.sin(angle) * z + LEAN * (high[1] - low[1]) * fraction ** 2
    pose[:, 2] = centre[2] - np.sin(angle) * x + np.cos(angle) * z
    return pose


def caged_bunny(mesh: lt.Mesh, degree: int = 1, controls: int = CONTROLS, cage=None):
    """The cage around ``mesh`` (or ``cage`` = (vertices, tets) reused), the twist pose and the deformed vertices."""
    if cage is None:
        lattice = lt.Tetrahedral.around(mesh, controls=controls, degree=degree)
    else:
        lattice = lt.Tetrahedral(*cage, degree=degree)
    binding = lattice.bind(mesh.vertices)
    if not binding.inside.all():
        raise RuntimeError(f"{int((~binding.inside).sum())} vertices fell outside the tet cage")
    pose = twist_pose(lattice)
    return lattice, pose, lattice.deform(binding, pose)


def main(argv=None) -> list[Path]:
    """Write the pictures; returns their paths."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "research" / "gallery"), help="folder for the PNGs")
    parser.add_argument("--quick", action="store_true", help="the coarse bunny and a coarser cage")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    out = Path(args.out)
    mesh = lt.data.load("bunny_coarse" if args.quick else "bunny")
    controls = 60 if args.quick else CONTROLS
    lattice, pose, deformed = caged_bunny(mesh, controls=controls)
    quality = lattice.quality()
    written = [viz.before_after(out / "tetrahedral_bunny.png", mesh, deformed, lattice, pose,
                                title=f"{lattice.n_tets} tets, twisted and leaning (degree 1)",
                                direction=(0.25, 0.2, 1.0))]
    quadratic, pose2, deformed2 = caged_bunny(mesh, degree=2, cage=(lattice.vertices, lattice.cells))
    # The net drawn is the cage (the corner control points): the full quadratic net hides the model.
    written.append(viz.before_after(out / "tetrahedral_bunny_quadratic.png", mesh, deformed2, lattice,
                                    pose2[:len(lattice.vertices)],
                                    title="the same twist on Bernstein-Bezier tets of degree 2",
                                    direction=(0.25, 0.2, 1.0)))
    print(f"cage: {len(lattice.vertices)} vertices, {lattice.n_tets} tets, min dihedral "
          f"{quality['min_dihedral']:.1f} deg, min radius ratio {quality['min_radius_ratio']:.3f}; "
          f"folds under the pose: {lattice.folds(pose).size} (degree 1), {quadratic.folds(pose2).size} (degree 2)")
    for path in written:
        print(path)
    return written


if __name__ == "__main__":
    main()
