"""Pictures of scattered-data and cage morphing: RBF controls and cage coordinates.

Writes two PNGs into ``--out`` (default ``research/gallery``):

* ``bunny_rbf_pose.png`` -- the bunny with RBF controls (a few dozen vertices
  picked by farthest-point sampling, and the corners of its padded box held
  fixed) and the same bunny after the controls on the head are lifted and
  turned: Gaussian kernel, affine term, interpolating the controls.
* ``bunny_cage_coordinates.png`` -- a box cage around the bunny whose head-end
  top vertices are pulled up and out: the rest cage, then the bunny moved by
  mean value coordinates and by harmonic coordinates.  Mean value
  coordinates are smooth and defined everywhere but reach across the whole
  cage (and go negative for concave cages); harmonic coordinates are
  non-negative and more local, and exist only inside the cage.

Usage::

    python experiments/scattered_gallery.py [--out research/gallery] [--quick]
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

#: Camera: from the bunny's right front, y up.
DIRECTION = (0.35, 0.45, 1.0)


def farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` points spread out by farthest-point sampling (from the first point)."""
    chosen = [0]
    distance = np.linalg.norm(points - points[0], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(chosen)


def head(points: np.ndarray, low: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Which points are on the bunny's head (low x, high y)."""
    return (points[:, 0] < low[0] + 0.38 * size[0]) & (points[:, 1] > low[1] + 0.55 * size[1])


def rbf_pose(mesh: lt.Mesh, count: int = 36):
    """The RBF deformer, its pose and the moved vertices."""
    vertices = mesh.vertices
    low, size = vertices.min(axis=0), np.ptp(vertices, axis=0)
    surface = vertices[farthest_points(vertices, count)]
    corners = np.array(np.meshgrid(*[[lo - 0.1 * s, lo + 1.1 * s] for lo, s in zip(low, size)],
                                   indexing="ij")).reshape(3, -1).T
    controls = np.vstack([surface, corners])
    rbf = lt.RBF(controls, kernel="gaussian", length_scale=0.3 * size.max())
    pose = controls.copy()
    moving = head(controls, low, size)
    pivot = controls[moving].mean(axis=0)
    angle = 0.45
    turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    pose[moving] = (controls[moving] - pivot) @ turn.T + pivot + np.array([-0.04, 0.09, 0.0]) * size.max()
    return rbf, pose, rbf(vertices, pose)


def cage_poses(mesh: lt.Mesh, resolution: float):
    """A box cage, its pose, and the vertices moved by mean value and harmonic coordinates."""
    mean_value = lt.Cage.around(mesh.vertices, controls=56, padding=0.06)
    vertices = mean_value.rest
    low, size = vertices.min(axis=0), np.ptp(vertices, axis=0)
    pose = vertices.copy()
    top_front = (vertices[:, 0] < low[0] + 0.4 * size[0]) & (vertices[:, 1] > low[1] + 0.6 * size[1])
    pose[top_front] += [-0.15 * size[0], 0.35 * size[1], 0.0]
    harmonic = lt.Cage(vertices, mean_value.faces, coordinates="harmonic", resolution=resolution)
    return mean_value, harmonic, pose, mean_value(mesh.vertices, pose), harmonic(mesh.vertices, pose)


def main(argv=None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "gallery")
    parser.add_argument("--quick", action="store_true", help="the coarse bunny, small pictures")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    mesh = lt.data.load("bunny_coarse" if args.quick else "bunny")
    panel = (320, 320) if args.quick else (800, 800)
    written = []

    rbf, pose, moved = rbf_pose(mesh)
    written.append(viz.panels(args.out / "bunny_rbf_pose.png",
                              [(mesh, rbf, None, f"rest, {rbf.n_controls} RBF controls"),
                               (mesh.with_vertices(moved), rbf, pose, "head controls lifted and turned")],
                              window_size=(2 * panel[0], panel[1]), direction=DIRECTION))

    mean_value, harmonic, pose, by_mean_value, by_harmonic = cage_poses(mesh, 0.08 if args.quick else 0.04)
    unchanged = int((~harmonic.bind(mesh.vertices).inside).sum())
    written.append(viz.panels(args.out / "bunny_cage_coordinates.png",
                              [(mesh, mean_value, None, "rest cage"),
                               (mesh.with_vertices(by_mean_value), mean_value, pose, "mean value coordinates"),
                               (mesh.with_vertices(by_harmonic), harmonic, pose, "harmonic coordinates")],
                              window_size=(3 * panel[0], panel[1]), direction=DIRECTION))
    print(f"harmonic: {len(harmonic.tet_mesh.cells)} tets, {unchanged} vertices outside the tet mesh left in place")
    for path in written:
        print(f"wrote {path}")
    return written


if __name__ == "__main__":
    main()
