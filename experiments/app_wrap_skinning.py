"""The automated character-skinning workflow with wraps, against skinning the dense skin directly.

Singh & Kokkevis's workflow: coarse control meshes are made from the skin
geometry (here each part of an arm -- upper arm, elbow, forearm -- decimated
by `Wrap.from_mesh`), stitched into one control mesh along their shared
boundaries (`lattices.stitch`), the control mesh is bound to the skeleton
with linear blend skinning and the dense skin is bound to the control mesh
(a `Wrap`).  The report measures the signed volume of the skin with the
elbow bent 90 degrees, through the wrap and by skinning the dense skin
directly with the same weights, for several control-mesh sizes.

Writes ``research/applications/app_wrap_skinning.md`` and ``wrap_skinning.png``.

Usage::

    python experiments/app_wrap_skinning.py [--out research/applications] [--quick]
"""

from __future__ import annotations

import sys

import numpy as np

from application_report import arguments, signed_volume, table, tube, turn_z, write_report

import lattices as lt
from lattices import viz

LENGTH, RADIUS = 4.0, 0.3
#: The arm is cut into parts at these x (away from the elbow at x = 2).
CUTS = (1.0, 3.0)
#: Faces of each part's control mesh.
SIZES, QUICK_SIZES = (100, 200, 400), (100,)
WRAP_RADIUS = 0.6
ELBOW = 90.0


def part(mesh: lt.Mesh, low: float, high: float) -> lt.Mesh:
    """The faces of ``mesh`` with every vertex in ``low <= x <= high``, re-indexed."""
    x = mesh.vertices[mesh.faces][..., 0]
    faces = mesh.faces[((x >= low - 1e-9) & (x <= high + 1e-9)).all(axis=1)]
    used = np.unique(faces)
    renumber = np.full(mesh.n_vertices, -1)
    renumber[used] = np.arange(used.size)
    return lt.Mesh(mesh.vertices[used], renumber[faces])


def arm_parts(skin: lt.Mesh) -> list:
    bounds = (-np.inf, *CUTS, np.inf)
    return [part(skin, low, high) for low, high in zip(bounds[:-1], bounds[1:])]


def skeleton() -> tuple:
    joints = np.array([[0.0, 0.0, 0.0], [LENGTH / 2, 0.0, 0.0], [LENGTH, 0.0, 0.0]])
    skin = lt.LinearBlendSkinning(np.stack([joints[:-1], joints[1:]], axis=1), power=4.0, influences=2)
    return skin, lt.chain_transforms(joints, [np.eye(3), turn_z(np.radians(ELBOW))])


def stitched_wrap(parts, faces: int) -> lt.Wrap:
    """Control meshes of the parts (quadric decimation), stitched along their cuts, as one wrap."""
    vertices, polygons = lt.stitch([lt.Wrap.from_mesh(p, faces) for p in parts], tolerance=1e-6)
    return lt.Wrap(vertices, polygons, radius=WRAP_RADIUS, no_influence="nearest")


def main(argv=None) -> int:
    args = arguments(__doc__, argv)
    rings, sides = (41, 16) if args.quick else (161, 48)
    arm = tube(LENGTH, RADIUS, rings, sides)
    rest_volume = signed_volume(arm.vertices, arm.faces)
    bones, pose = skeleton()
    direct = bones(arm.vertices, pose)
    direct_change = signed_volume(direct, arm.faces) / rest_volume - 1.0
    print(f"arm: {arm.n_vertices} vertices; direct skinning at {ELBOW:g} deg: {100 * direct_change:+.2f} %", flush=True)
    parts = arm_parts(arm)
    rows, shown = [], None
    for faces in QUICK_SIZES if args.quick else SIZES:
        wrap = stitched_wrap(parts, faces)
        binding = wrap.bind(arm)
        cage = bones(np.asarray(wrap.rest), pose)
        through = wrap.deform(binding, cage)
        change = signed_volume(through, arm.faces) / rest_volume - 1.0
        round_trip = np.abs(wrap.deform(binding, wrap.rest) - arm.vertices).max()
        rows.append([faces, wrap.rest.shape[0], wrap.n_faces, f"{100 * direct_change:+.2f} %", f"{100 * change:+.2f} %",
                     f"{round_trip:.1e}"])
        print(f"  {rows[-1]}", flush=True)
        if shown is None or faces == 200:
            shown = (wrap, cage, through)
    wrap, cage, through = shown
    items = [(arm, None, None, "rest arm"),
             (arm.with_vertices(direct), bones, pose, f"{ELBOW:g} deg: skinning the dense skin"),
             (lt.Mesh(cage, np.asarray(wrap.faces)), None, None, f"{ELBOW:g} deg: skinned control mesh"),
             (arm.with_vertices(through), None, None, f"{ELBOW:g} deg: skin through the wrap")]
    size = (300 * len(items), 320) if args.quick else (560 * len(items), 600)
    picture = viz.panels(args.out / "wrap_skinning.png", items, window_size=size, direction=(0.0, 0.0, 1.0))
    print(f"wrote {picture}", flush=True)
    body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
            f"The arm is a closed tube (length {LENGTH}, radius {RADIUS}); two bones meet at the elbow (x = 2); "
            "skinning weights are inverse distance to the bones (power 4, two bones per point) for both the "
            f"control mesh and the dense skin. The parts are cut at x = {CUTS}; the wrap's radius is {WRAP_RADIUS} "
            "(affine face frames, unreached points bound to their nearest face).", "",
            f"## Volume change at a {ELBOW:g}-degree elbow (signed mesh volume, relative to rest)", ""]
    body += table(["faces per part", "control vertices", "control faces", "direct skinning", "through the wrap",
                   "rest round trip"], rows)
    better = [row for row in rows if abs(float(row[4].split()[0])) < abs(direct_change * 100)]
    body += [("The wrap loses less volume than direct skinning for "
              + ", ".join(f"{row[0]} faces per part" for row in better) + ".") if better else
             "In this set-up the wrap loses *more* volume than direct skinning at every control-mesh size: the "
             "skinned control mesh itself collapses at the elbow (its vertices get the same blended transforms "
             "as the skin's), and its long decimated faces spread the collapse over a wider band of the skin. "
             "The lecture's advantage of the workflow -- few control vertices whose weights are easy to fix by "
             "hand -- is not measured here: the control mesh is weighted automatically like the skin.", "",
             "![wrap skinning](wrap_skinning.png)", "",
             "Panels: the rest arm; the dense skin skinned directly (bones drawn); the skinned control mesh; "
             "the dense skin carried by the wrap.", ""]
    write_report(args.out, "app_wrap_skinning", "Character skinning through a stitched wrap", body, args,
                 {"arm": f"tube, {rings} rings x {sides} sides ({arm.n_vertices} vertices)",
                  "skinning": "LinearBlendSkinning(power=4, influences=2)", "cuts": CUTS,
                  "faces per part": QUICK_SIZES if args.quick else SIZES,
                  "wrap": f"radius {WRAP_RADIUS}, frame affine, no_influence nearest"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
