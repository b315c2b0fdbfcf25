"""Picture of a Catmull-Clark subdivision lattice of non-grid topology (MacCracken & Joy 1996).

Writes ``catmull_clark_cow.png`` into ``--out`` (default ``research/gallery``):
the cow inside a *branching* hexahedral lattice fitted to it -- the voxels
the model occupies, grown by one voxel, so the legs and the head are
branches of the body, with extraordinary edges and vertices where they meet
-- bound with the ``catmull_clark`` back-end, then posed by raising the head
and swinging a hind leg back.  No box lattice has this topology: moving the
head's cells does not drag the legs, because they are not neighbours.

Usage::

    python experiments/catmull_clark_gallery.py [--out research/gallery] [--quick]

References
----------
.. [1] R. MacCracken, K. I. Joy, "Free-form deformations with lattices of
   arbitrary topology", SIGGRAPH '96, 181-188, 1996.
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

#: Voxel edge as a fraction of the model's height.
VOXEL = 0.16
#: Head raise (radians) about the neck, and hind-leg swing (fraction of the model's length).
HEAD_RAISE = np.radians(35.0)
LEG_SWING = 0.2


def _close(occupied):
    """Fill voxels until no two occupied voxels touch along an edge or a corner only (a manifold boundary)."""
    occupied = occupied.copy()
    changed = True
    while changed:
        changed = False
        for offsets in (np.array([[0, 0, 0], [1, 1, 0], [1, 0, 0], [0, 1, 0]]),
                        np.array([[0, 0, 0], [1, 0, 1], [1, 0, 0], [0, 0, 1]]),
                        np.array([[0, 0, 0], [0, 1, 1], [0, 1, 0], [0, 0, 1]]),
                        np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0], [1, 1, 0]]),
                        np.array([[1, 0, 0], [0, 0, 1], [0, 0, 0], [1, 0, 1]]),
                        np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0], [0, 1, 1]])):
            shape = np.array(occupied.shape) - 1
            a, b, c, d = (occupied[o[0]:o[0] + shape[0], o[1]:o[1] + shape[1], o[2]:o[2] + shape[2]] for o in offsets)
            bad = a & b & ~c & ~d
            if bad.any():
                view = occupied[offsets[2][0]:offsets[2][0] + shape[0], offsets[2][1]:offsets[2][1] + shape[1],
                                offsets[2][2]:offsets[2][2] + shape[2]]
                view |= bad
                changed = True
        # Corner-only contacts in a 2x2x2 block: fill the whole block.
        shape = np.array(occupied.shape) - 1
        blocks = [occupied[i:i + shape[0], j:j + shape[1], k:k + shape[2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
        count = sum(b.astype(int) for b in blocks)
        diagonal = ((blocks[0] & blocks[7]) | (blocks[1] & blocks[6]) | (blocks[2] & blocks[5])
                    | (blocks[3] & blocks[4])) & (count == 2)
        if diagonal.any():
            for i in (0, 1):
                for j in (0, 1):
                    for k in (0, 1):
                        occupied[i:i + shape[0], j:j + shape[1], k:k + shape[2]] |= diagonal
            changed = True
    return occupied


def voxel_lattice(points, voxel: float) -> lt.HexMesh:
    """The voxels holding ``points``, grown by one voxel and closed to a manifold, as a hex mesh."""
    low = points.min(axis=0) - 1.5 * voxel
    index = np.floor((points - low) / voxel).astype(int)
    occupied = np.zeros(index.max(axis=0) + 3, dtype=bool)
    occupied[tuple(index.T)] = True
    grown = occupied.copy()
    for axis in range(3):
        for shift in (-1, 1):
            grown |= np.roll(occupied, shift, axis=axis)
    grown = _close(grown)
    return lt.HexMesh.from_cells(np.argwhere(grown), spacing=voxel, origin=low)


def posed_cow(mesh: lt.Mesh, levels: int = 2):
    """The branching lattice around the cow, its pose and the deformed vertices."""
    vertices = mesh.vertices
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    height, length = high[1] - low[1], high[2] - low[2]
    net = voxel_lattice(vertices, VOXEL * height)
    lattice = lt.CatmullClark(net.vertices, net.hexes, levels=levels)
    pose = lattice.rest.copy()
    # Raise the head (the front, +z, above the legs) about a pivot at the neck.
    pivot = np.array([0.0, high[1] - 0.35 * height, high[2] - 0.22 * length])
    head = (lattice.rest[:, 2] > pivot[2]) & (lattice.rest[:, 1] > low[1] + 0.5 * height)
    c, s = np.cos(HEAD_RAISE), np.sin(HEAD_RAISE)
    rel = lattice.rest[head] - pivot
    pose[head, 1] = pivot[1] + c * rel[:, 1] + s * rel[:, 2]
    pose[head, 2] = pivot[2] - s * rel[:, 1] + c * rel[:, 2]
    # Swing the hind legs (low, at the back) backwards, more at the hoof.
    leg = (lattice.rest[:, 1] < low[1] + 0.45 * height) & (lattice.rest[:, 2] < low[2] + 0.35 * length)
    depth = (low[1] + 0.45 * height - lattice.rest[leg, 1]) / (0.45 * height)
    pose[leg, 2] -= LEG_SWING * length * np.clip(depth, 0, 1)
    return lattice, pose, lattice(vertices, pose)


def main(argv=None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "gallery")
    parser.add_argument("--quick", action="store_true", help="one subdivision level and a small picture")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    cow = lt.data.load("cow")
    lattice, pose, deformed = posed_cow(cow, levels=1 if args.quick else 2)
    size = (1000, 450) if args.quick else (2000, 900)
    path = viz.before_after(args.out / "catmull_clark_cow.png", cow, deformed, lattice, pose,
                            title=f"catmull_clark, {lattice.mesh.n_cells} cells, levels={lattice.levels}",
                            window_size=size, direction=(1.0, 0.35, 0.25))
    print(f"wrote {path}")
    return [path]


if __name__ == "__main__":
    main()
