"""Picture of linear blend skinning: the bunny's head turned by a two-bone skeleton.

Writes ``research/gallery/bunny_skinning.png``: a spine bone from the tail to
the neck and a head bone from the neck to the top of the head
(`LinearBlendSkinning`, inverse-distance weights); the head bone turns about
the vertical through the neck and leans forward (`chain_transforms`), and
the skin blends the two bones' motions over the neck.  The bones lie inside
the bunny, so the first two panels show it cut open at the bones' plane
(the faces behind it, chosen at rest) with the skeleton drawn over the cut;
the last two show the whole bunny at rest and posed.

Usage::

    python experiments/skinning_gallery.py [--out research/gallery] [--quick]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402
from lattices import viz  # noqa: E402

TURN, LEAN = np.radians(40.0), np.radians(15.0)
#: Inverse-distance exponent of the weights: high, so the body far from the head bone stays put.
EXPONENT = 10.0


def skeleton(mesh: lt.Mesh) -> np.ndarray:
    """Tail, neck and head-top joints of the bunny (its head is at low x, high y), mid-depth."""
    v = np.asarray(mesh.vertices)
    z = float(np.median(v[:, 2]))
    (x0, y0), (x1, y1) = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    return np.array([[x0 + 0.85 * (x1 - x0), y0 + 0.35 * (y1 - y0), z],
                     [x0 + 0.35 * (x1 - x0), y0 + 0.5 * (y1 - y0), z],
                     [x0 + 0.2 * (x1 - x0), y0 + 0.85 * (y1 - y0), z]])


def posed_bunny(model: str):
    mesh = lt.data.load(model)
    joints = skeleton(mesh)
    skin = lt.LinearBlendSkinning(np.stack([joints[:-1], joints[1:]], axis=1), exponent=EXPONENT)
    turn = (Rotation.from_rotvec([0.0, 0.0, LEAN]) * Rotation.from_rotvec([0.0, TURN, 0.0])).as_matrix()
    pose = lt.chain_transforms(joints, [np.eye(3), turn])
    return mesh, skin, pose, skin(mesh.vertices, pose)


def skeleton_net(skin: lt.LinearBlendSkinning, pose=None) -> dict:
    """The bones at ``pose`` as one polyline through the joints (drawn thick, over the model's cut)."""
    ends = skin.picture_net(pose)["points"]
    chain = np.vstack([ends[0::2], ends[-1:]])
    return {"points": chain, "edges": np.zeros((0, 2), dtype=np.int64), "curves": [chain]}


def cut_open(mesh: lt.Mesh, vertices, depth: float) -> lt.Mesh:
    """``vertices`` on the faces of ``mesh`` whose rest vertices all lie at ``z <= depth`` (the back half)."""
    back = (np.asarray(mesh.vertices)[mesh.faces][..., 2] <= depth).all(axis=1)
    return lt.Mesh(vertices, mesh.faces[back])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "gallery")
    parser.add_argument("--quick", action="store_true", help="the coarse bunny and small pictures")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    mesh, skin, pose, deformed = posed_bunny("bunny_coarse" if args.quick else "bunny")
    depth = float(skeleton(mesh)[0, 2])
    items = [(cut_open(mesh, mesh.vertices, depth), skeleton_net(skin), None, "rest, cut open at the bones"),
             (cut_open(mesh, deformed, depth), skeleton_net(skin, pose), None, "posed, cut open"),
             (mesh, None, None, "rest"),
             (mesh.with_vertices(deformed), None, None, "posed: the head bone turned and leaning")]
    size = (1200, 320) if args.quick else (2200, 600)
    path = viz.panels(args.out / "bunny_skinning.png", items, window_size=size, direction=(-0.35, 0.35, 1.0))
    print(f"wrote {path}")
    return [path]


if __name__ == "__main__":
    main()
