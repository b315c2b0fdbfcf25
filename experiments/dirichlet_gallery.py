"""Picture of Dirichlet free-form deformation (Moccozet & Magnenat-Thalmann 1997).

Writes ``dirichlet_bunny.png`` into ``--out`` (default ``research/gallery``):
the bunny inside a Dirichlet lattice of scattered control points
(`lattices.Dirichlet.around`, Farin's cubic smoothing) with two control points
moved -- the highest one on the model (an ear tip) pulled up and back, and
the rearmost one (the tail) pulled out.  The vertices each moved control point
influences, its natural-neighbour region (where its Sibson coordinate is
positive; the cubic's frames carry a faint influence one Delaunay ring
further), are coloured yellow on both panels; the dots are the control
points, at rest on the left and posed on the right.

Usage::

    python experiments/dirichlet_gallery.py [--out research/gallery] [--model bunny] [--quick]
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

#: Control points placed in and around the model, and the smoothing degree.
CONTROLS = 120
DEGREE = 3
#: Moves of the two chosen control points, as fractions of the model's size.
PULL = np.array([0.12, 0.2, 0.0])
PUSH = np.array([0.22, 0.06, 0.0])


def posed_bunny(mesh: lt.Mesh, controls: int = CONTROLS):
    """The lattice, the pose, the moved control indices, their Sibson coordinates and the deformed vertices.

    Returns
    -------
    lattice : Dirichlet
    pose : (K, 3) float
    moved : (2,) int
    influence : (n,) float
        Sum of the moved control points' Sibson coordinates at each vertex;
        their natural-neighbour region is where it is positive (the cubic's
        weights reach one Delaunay ring further, through the frames).
    deformed : (n, 3) float
    """
    lattice = lt.Dirichlet.around(mesh.vertices, controls=controls, degree=DEGREE)
    binding = lattice.bind(mesh.vertices)
    rest = lattice.rest
    size = float(np.ptp(mesh.vertices, axis=0).max())
    on_model = np.arange(2 ** 3, lattice.n_controls)   # after the corners of the padded box
    top = int(on_model[np.argmax(rest[on_model, 1])])
    tail = int(on_model[np.argmax(rest[on_model, 0])])
    moved = np.array([top, tail])
    pose = rest.copy()
    pose[top] += PULL * size
    pose[tail] += PUSH * size
    influence = np.asarray(lattice.natural_coordinates(mesh.vertices)[:, moved].sum(axis=1)).ravel()
    return lattice, pose, moved, influence, lattice.deform(binding, pose)


def main(argv=None) -> list[Path]:
    """Write the picture; returns its path in a list."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "research" / "gallery"), help="folder for the PNG")
    parser.add_argument("--model", default="bunny", choices=lt.data.names(), help="model to deform")
    parser.add_argument("--quick", action="store_true", help="the coarse bunny")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    mesh = lt.data.load("bunny_coarse" if args.quick else args.model)
    lattice, pose, moved, influence, deformed = posed_bunny(mesh)
    region = (influence > 0).astype(np.float64)
    path = viz.panels(Path(args.out) / "dirichlet_bunny.png", [
        (mesh, lattice, None, f"rest: {lattice.n_controls} control points; natural-neighbour region of 2", region),
        (mesh.with_vertices(deformed), lattice, pose, "those 2 moved (Farin cubic)", region),
    ], window_size=viz.WINDOW, direction=(0.3, 0.25, 1.0), label="in region")
    print(path)
    return [path]


if __name__ == "__main__":
    main()
