"""Kinematics for flexible skeletons: a tentacle carried by a wire that a joint chain drives.

The application of wires to skeletons in Singh and Fiume's *Wires*
(SIGGRAPH 1998): instead of skinning the skin to the bones directly
(linear blend skinning, which collapses at a bent joint), a smooth wire
along the limb is driven by the joint chain (its
control points skinned to the bones) and the wire carries the skin, each
cross-section turned with the wire's tangent.  A closed tube (the limb) is
bent at one joint and, as a tentacle, over all its joints; the report gives
the signed mesh volume of both methods against the bend angle.

Writes ``research/applications/app_flexible_skeleton.md`` and
``flexible_skeleton.png``.

Usage::

    python experiments/app_flexible_skeleton.py [--out research/applications] [--quick]
"""

from __future__ import annotations

import sys

import numpy as np

from application_report import arguments, signed_volume, table, tube, turn_z, write_report

import lattices as lt
from lattices import viz

LENGTH, RADIUS, BONES = 4.0, 0.3, 4
#: Wire radius of influence and the share of it over which the wire carries points fully.
WIRE_RADIUS, PLATEAU = 1.0, 0.6
#: Control points of the wire (a cubic B-spline along the limb, a little past both ends).
WIRE_CONTROLS = 13
ANGLES = (30, 60, 90, 120)
QUICK_ANGLES = (90,)


def plateau(x):
    """Falloff 1 up to ``PLATEAU``, then the smooth ``(1 - y^2)^2`` down to 0 at 1 (C1 throughout)."""
    y = np.clip((x - PLATEAU) / (1.0 - PLATEAU), 0.0, 1.0)
    return (1.0 - y * y) ** 2


def joints() -> np.ndarray:
    return np.stack([np.linspace(0.0, LENGTH, BONES + 1), np.zeros(BONES + 1), np.zeros(BONES + 1)], axis=1)


def skeleton() -> lt.LinearBlendSkinning:
    chain = joints()
    return lt.LinearBlendSkinning(np.stack([chain[:-1], chain[1:]], axis=1), exponent=4.0, bones_per_point=2)


def wire() -> lt.Wire:
    axis = np.stack([np.linspace(-0.3, LENGTH + 0.3, WIRE_CONTROLS), np.zeros(WIRE_CONTROLS),
                     np.zeros(WIRE_CONTROLS)], axis=1)
    return lt.Wire(lt.BSplineCurve(axis), radius=WIRE_RADIUS, falloff=plateau)


def bend(angle_degrees: float, spread: bool) -> np.ndarray:
    """Chain pose: the whole angle at the middle joint (an elbow), or spread over every joint (a tentacle)."""
    turns = np.tile(np.eye(3), (BONES, 1, 1))
    if spread:
        turns[1:] = turn_z(np.radians(angle_degrees) / (BONES - 1))
    else:
        turns[BONES // 2] = turn_z(np.radians(angle_degrees))
    return lt.chain_transforms(joints(), turns)


def driven_wire_pose(skin: lt.LinearBlendSkinning, w: lt.Wire, pose) -> np.ndarray:
    """The wire's control points skinned to the chain: the joint chain drives the wire."""
    return skin(np.asarray(w.curve.control_points), pose)


def main(argv=None) -> int:
    args = arguments(__doc__, argv)
    rings, sides = (41, 16) if args.quick else (161, 48)
    limb = tube(LENGTH, RADIUS, rings, sides)
    rest_volume = signed_volume(limb.vertices, limb.faces)
    skin, w = skeleton(), wire()
    skin_binding, wire_binding = skin.bind(limb), w.bind(limb)
    print(f"limb: {limb.n_vertices} vertices, rest volume {rest_volume:.4f}; "
          f"{int(wire_binding.inside.sum())} bound to the wire", flush=True)
    rows, shapes = [], {}
    for spread in (False, True):
        for angle in QUICK_ANGLES if args.quick else ANGLES:
            pose = bend(angle, spread)
            direct = skin.deform(skin_binding, pose)
            carried = w.deform(wire_binding, driven_wire_pose(skin, w, pose))
            lbs, wired = (signed_volume(p, limb.faces) / rest_volume - 1.0 for p in (direct, carried))
            rows.append(["tentacle (spread)" if spread else "elbow (one joint)", angle,
                         f"{100 * lbs:+.2f} %", f"{100 * wired:+.2f} %"])
            print(f"  {rows[-1]}", flush=True)
            if angle == 90:
                shapes[spread] = (direct, carried, pose)
    items = []
    for spread, (direct, carried, pose) in shapes.items():
        label = "tentacle" if spread else "elbow"
        items += [(limb.with_vertices(direct), skin, pose, f"{label} 90 deg: linear blend skinning"),
                  (limb.with_vertices(carried), w, driven_wire_pose(skin, w, pose), f"{label} 90 deg: wire")]
    size = (300 * len(items), 320) if args.quick else (560 * len(items), 600)
    picture = viz.panels(args.out / "flexible_skeleton.png", items, window_size=size, direction=(0.0, 0.0, 1.0))
    print(f"wrote {picture}", flush=True)
    at_90 = {row[0]: row for row in rows if row[1] == 90}
    body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
            "Both methods use the same chain (4 bones along the limb) and the same skinning weights "
            f"(inverse distance to the bones, exponent 4, two bones per point). The wire is a cubic B-spline of "
            f"{WIRE_CONTROLS} control points skinned to the chain; radius {WIRE_RADIUS} with a plateau falloff "
            f"(full influence up to {PLATEAU} of the radius), so the whole limb (radius {RADIUS}) follows it.", "",
            "## Volume change against bend angle (signed mesh volume, relative to rest)", ""]
    body += table(["bend", "angle (deg)", "linear blend skinning", "wire driven by the chain"], rows)
    body += [f"At a 90-degree elbow linear blend skinning changes the volume by {at_90['elbow (one joint)'][2]}, "
             f"the wire by {at_90['elbow (one joint)'][3]}.", "",
             "![flexible skeleton](flexible_skeleton.png)", "",
             "Panels: the limb bent 90 degrees at one joint and spread over three joints, skinned directly "
             "(bones drawn) and carried by the chain-driven wire (wire drawn).", ""]
    write_report(args.out, "app_flexible_skeleton", "Flexible skeleton: a wire driven by a joint chain", body, args,
                 {"limb": f"tube length {LENGTH}, radius {RADIUS}, {rings} rings x {sides} sides "
                          f"({limb.n_vertices} vertices)",
                  "skinning": "LinearBlendSkinning(exponent=4, bones_per_point=2)",
                  "wire": f"BSplineCurve({WIRE_CONTROLS} controls), radius {WIRE_RADIUS}, plateau {PLATEAU}",
                  "angles": QUICK_ANGLES if args.quick else ANGLES})
    return 0


if __name__ == "__main__":
    sys.exit(main())
