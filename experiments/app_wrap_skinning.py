"""The automated character-skinning workflow with wraps, against skinning the dense skin directly.

Singh & Kokkevis's workflow: coarse control meshes are made from the skin
geometry, one per part of an arm (upper arm, elbow, forearm), stitched into
one control mesh along their shared boundaries (`lattices.stitch`); the
control mesh is bound to the skeleton with linear blend skinning and the
dense skin is bound to the control mesh (a `Wrap`).  The report measures
the signed volume of the skin with the elbow bent 90 degrees, through the
wrap and by skinning the dense skin directly with the same weights, for
two ways of making the control meshes, several wrap parameters and several
skinning weights.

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
ELBOW_X, ELBOW = LENGTH / 2, 90.0
#: Control meshes made by quadric decimation (`Wrap.from_mesh`): faces per part.
DECIMATED, QUICK_DECIMATED = (100, 200, 400), (100,)
#: Control meshes made as coarse hulls (the skin at a lower resolution): sides around the arm.
HULLS, QUICK_HULLS = (8, 12, 16), (8,)
#: The hull whose wrap parameters and skinning weights are varied (the first of the hulls in quick mode).
STUDIED = 12
#: Default wrap radius, in mean control-edge lengths (the default of `Wrap.from_mesh`).
EDGES_PER_RADIUS = 2.0
#: Wrap variations on the studied hull: (radius in mean edges, or an absolute radius as a string; frame; exponent).
VARIATIONS = [(k, frame, local) for k in (1.0, 2.0) for frame in ("affine", "rigid") for local in (1.0, 4.0)] \
    + [(f"{2 * RADIUS:g}", frame, 1.0) for frame in ("affine", "rigid")]
#: Inverse-distance exponents of the skinning weights compared (the first is the default of the report).
EXPONENTS = (4.0, 8.0, 16.0)


# -- the model, the skeleton and the control meshes -------------------------------------------------------------------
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


def skeleton(exponent: float = EXPONENTS[0]) -> tuple:
    """Two bones meeting at the elbow (inverse-distance weights of exponent ``exponent``) and the bent pose."""
    joints = np.array([[0.0, 0.0, 0.0], [ELBOW_X, 0.0, 0.0], [LENGTH, 0.0, 0.0]])
    skin = lt.LinearBlendSkinning(np.stack([joints[:-1], joints[1:]], axis=1), exponent=exponent, bones_per_point=2)
    return skin, lt.chain_transforms(joints, [np.eye(3), turn_z(np.radians(ELBOW))])


def decimated(parts, faces: int) -> tuple:
    """Control meshes of the parts by quadric edge collapse (`Wrap.from_mesh`), stitched along their cuts."""
    return lt.stitch([lt.Wrap.from_mesh(p, faces) for p in parts], tolerance=1e-6)


def hull(sides: int) -> tuple:
    """The arm as a coarse tube of ``sides`` sides and near-square faces, cut into the parts and stitched.

    The polygonal counterpart of a NURBS patch's control hull (or a lower
    subdivision level of the skin): rings every ``1/n`` along the arm, ``n``
    the whole number nearest to one over the side length, so the cuts fall
    on rings.
    """
    side = 2 * RADIUS * np.sin(np.pi / sides)
    per_unit = max(1, round(1.0 / side))
    coarse = tube(LENGTH, RADIUS, int(LENGTH * per_unit) + 1, sides)
    return lt.stitch(arm_parts(coarse), tolerance=1e-6)


def mean_edge(vertices, faces) -> float:
    return lt.Wrap(vertices, faces, radius=1.0).mean_edge_length


def wrap_of(vertices, faces, radius=None, frame: str = "affine", exponent: float = 1.0) -> lt.Wrap:
    """The wrap of a control mesh; ``radius`` default: `EDGES_PER_RADIUS` mean edge lengths."""
    radius = EDGES_PER_RADIUS * mean_edge(vertices, faces) if radius is None else radius
    return lt.Wrap(vertices, faces, radius=radius, frame=frame, exponent=exponent, outside="nearest")


# -- measurements -----------------------------------------------------------------------------------------------------
def volume_change(vertices, faces, rest_volume) -> float:
    return signed_volume(vertices, faces) / rest_volume - 1.0


def self_intersecting_faces(vertices, faces) -> int:
    """Faces of the mesh that cross another face (pymeshlab): where a bent elbow folds into itself."""
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=np.array(vertices), face_matrix=np.array(faces, dtype=np.int32)))
    meshes.compute_selection_by_self_intersections_per_face()
    return int(meshes.current_mesh().selected_face_number())


def span_along_arm(vertices, faces) -> float:
    """The longest extent along the arm (x) of a control face."""
    return float(np.ptp(np.asarray(vertices)[np.asarray(faces)][..., 0], axis=1).max())


def through_wrap(arm, wrap, bones, pose):
    """The skin carried by ``wrap`` whose control mesh is skinned to ``bones`` at ``pose``; and the skinned cage."""
    cage = bones(np.asarray(wrap.rest), pose)
    return wrap.deform(wrap.bind(arm), cage), cage


def percent(value: float) -> str:
    return f"{100 * value:+.2f} %"


def main(argv=None) -> int:
    args = arguments(__doc__, argv)
    rings, sides = (41, 16) if args.quick else (161, 48)
    arm = tube(LENGTH, RADIUS, rings, sides)
    faces = np.asarray(arm.faces)
    rest_volume = signed_volume(arm.vertices, faces)
    bones, pose = skeleton()
    direct = bones(arm.vertices, pose)
    direct_change = volume_change(direct, faces, rest_volume)
    print(f"arm: {arm.n_vertices} vertices; direct skinning at {ELBOW:g} deg: {percent(direct_change)}", flush=True)
    parts = arm_parts(arm)
    hulls = QUICK_HULLS if args.quick else HULLS
    studied = STUDIED if STUDIED in hulls else hulls[0]

    # 1. How the control mesh is made, at the default wrap parameters.
    meshes = [("quadric decimation", f"{n} faces/part", decimated(parts, n))
              for n in (QUICK_DECIMATED if args.quick else DECIMATED)]
    meshes += [("coarse hull", f"{n} sides", hull(n)) for n in hulls]
    rows, results, shown = [], [], {}
    for kind, size, (vertices, polygons) in meshes:
        wrap = wrap_of(vertices, polygons)
        carried, cage = through_wrap(arm, wrap, bones, pose)
        cage_change = volume_change(cage, polygons, signed_volume(vertices, polygons))
        change = volume_change(carried, faces, rest_volume)
        round_trip = np.abs(wrap.deform(wrap.bind(arm), wrap.rest) - arm.vertices).max()
        results.append((kind, change, cage_change, span_along_arm(vertices, polygons)))
        rows.append([kind, size, len(vertices), wrap.n_faces, f"{span_along_arm(vertices, polygons):.2f}",
                     f"{wrap.radius:.3f}", percent(cage_change), percent(direct_change), percent(change),
                     f"{round_trip:.1e}"])
        print(f"  {rows[-1]}", flush=True)
        if kind not in shown or size in ("200 faces/part", f"{studied} sides"):
            shown[kind] = (wrap, cage, carried, size)

    # 2. Wrap parameters on the studied hull (same weights).
    vertices, polygons = hull(studied)
    edge = mean_edge(vertices, polygons)
    variation_rows = []
    for radius, frame, local in VARIATIONS:
        r = float(radius) if isinstance(radius, str) else radius * edge
        wrap = wrap_of(vertices, polygons, r, frame, local)
        binding = wrap.bind(arm)
        carried = wrap.deform(binding, bones(np.asarray(wrap.rest), pose))
        variation_rows.append([f"{r:.3f}", f"{r / edge:.2f}", f"{r / (2 * RADIUS):.2f}", frame, f"{local:g}",
                               f"{binding.meta['faces_per_point']:.1f}",
                               percent(volume_change(carried, faces, rest_volume))])
        print(f"  {variation_rows[-1]}", flush=True)

    # 3. Skinning weights: the same exponent for the control mesh and for the dense skin.
    weight_rows, weight_results = [], []
    wrap = wrap_of(vertices, polygons)
    for exponent in EXPONENTS:
        skin, bent = skeleton(exponent)
        dense = skin(arm.vertices, bent)
        carried, _ = through_wrap(arm, wrap, skin, bent)
        pair = [volume_change(p, faces, rest_volume) for p in (dense, carried)]
        folds = [self_intersecting_faces(p, faces) for p in (dense, carried)]
        weight_results.append((exponent, *pair, *folds))
        weight_rows.append([f"{exponent:g}", percent(pair[0]), folds[0], percent(pair[1]), folds[1]])
        print(f"  {weight_rows[-1]}", flush=True)

    # The picture: direct skinning, then the skin through each kind of control mesh (posed nets drawn).
    items = [(arm.with_vertices(direct), bones, pose, f"{ELBOW:g} deg: skinning the dense skin")]
    for kind, (wrap, cage, carried, size) in shown.items():
        items.append((arm.with_vertices(carried), wrap, cage, f"wrap: {kind}, {size}"))
    window = (300 * len(items), 320) if args.quick else (620 * len(items), 640)
    picture = viz.panels(args.out / "wrap_skinning.png", items, window_size=window, direction=(0.0, 0.0, 1.0))
    print(f"wrote {picture}", flush=True)

    body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
            f"The arm is a closed tube (length {LENGTH}, radius {RADIUS}, {arm.n_vertices} vertices); two bones "
            f"meet at the elbow (x = {ELBOW_X:g}); skinning weights are inverse distance to the bones (exponent "
            f"{EXPONENTS[0]:g}, two bones per point) for both the control mesh and the dense skin unless a table "
            f"says otherwise. The parts are cut at x = {CUTS}. Unless varied, the wrap's radius is "
            f"{EDGES_PER_RADIUS:g} mean edge lengths of its control mesh (the default of `Wrap.from_mesh`), "
            "with affine face frames, exponent 1 and unreached points bound to their nearest face.", ""]
    body += findings(results, direct_change, variation_rows, weight_results, studied)
    body += ["## Control meshes (volume change at a 90-degree elbow, relative to rest)", ""]
    body += table(["made by", "size", "control vertices", "control faces", "longest face along the arm",
                   "wrap radius", "control mesh itself", "direct skinning", "skin through the wrap",
                   "rest round trip"], rows)
    body += [f"## Wrap parameters on the {studied}-sided hull (mean edge {edge:.3f})", ""]
    body += table(["radius", "in mean edges", "in tube diameters", "frame", "exponent", "faces per point",
                   "skin through the wrap"], variation_rows)
    body += [f"## Skinning weights (the {studied}-sided hull, default wrap)", "",
             "The same inverse-distance exponent for the dense skin and for the control mesh; self-intersecting "
             "faces (pymeshlab) count where the inner side of the elbow folds into itself.", ""]
    body += table(["weight exponent", "direct: volume", "direct: self-intersecting faces",
                   "through the wrap: volume", "through the wrap: self-intersecting faces"], weight_rows)
    body += ["![wrap skinning](wrap_skinning.png)", "",
             "Panels: the dense skin skinned directly; the dense skin carried by the wrap of a "
             "decimated control mesh and of a coarse hull (each posed control mesh drawn).", ""]
    write_report(args.out, "app_wrap_skinning", "Character skinning through a stitched wrap", body, args,
                 {"arm": f"tube, {rings} rings x {sides} sides ({arm.n_vertices} vertices)",
                  "skinning": f"LinearBlendSkinning(exponent={EXPONENTS[0]:g}, bones_per_point=2); exponents {EXPONENTS}",
                  "cuts": CUTS, "decimated": QUICK_DECIMATED if args.quick else DECIMATED, "hulls (sides)": hulls,
                  "wrap": f"radius {EDGES_PER_RADIUS:g} mean edges, frame affine, exponent 1, outside nearest",
                  "variations": VARIATIONS})
    return 0


def findings(results, direct_change, variation_rows, weight_results, sides: int) -> list[str]:
    """The report's conclusions, from the measured values."""
    def span(values):
        return f"{percent(min(values))} to {percent(max(values))}" if len(values) > 1 else percent(values[0])

    lines = ["## Findings", ""]
    decimated_rows = [r for r in results if r[0] == "quadric decimation"]
    hull_rows = [r for r in results if r[0] == "coarse hull"]
    if decimated_rows:
        losses = [abs(r[1]) for r in decimated_rows]
        lines.append(
            f"* **Decimated control meshes collapse at the elbow themselves.** Quadric edge collapse has no "
            "preferred place along a tube's axis (a cylinder is ruled: every face's plane contains the axis "
            "direction, so the error quadric is flat along it), so the decimated parts keep few vertices near "
            f"the elbow and their control faces run up to {max(r[3] for r in decimated_rows):.2f} along the arm "
            f"across it (the elbow part itself is {CUTS[1] - CUTS[0]:g} long). Skinned at their vertices they "
            f"become chords across the bend: the control mesh changes volume by {span([r[2] for r in decimated_rows])}, "
            f"the skin through it by {span([r[1] for r in decimated_rows])}, against {percent(direct_change)} "
            "for direct skinning."
            + (" The loss is not monotone in the control mesh's size: it follows where the decimation happened "
               "to leave vertices." if len(losses) > 2 and not (np.all(np.diff(losses) > 0)
                                                                 or np.all(np.diff(losses) < 0)) else "")
            + " This is a set-up error, not the method's: the workflow asks for control meshes that resemble "
            "the skin.")
    if hull_rows:
        changes = [r[1] for r in hull_rows]
        less = all(abs(c) < abs(direct_change) for c in changes)
        more = all(abs(c) > abs(direct_change) for c in changes)
        verdict = ("less volume than" if less else "more volume than" if more else "about as much volume as")
        gaps = [100 * abs(abs(c) - abs(direct_change)) for c in changes]
        size = (f"{min(gaps):.2f} to {max(gaps):.2f}" if len(gaps) > 1 else f"{gaps[0]:.2f}") + " percentage points"
        finer = [abs(r[1] - direct_change) for r in hull_rows]
        lines.append(
            f"* **With control meshes that resemble the skin** (coarse hulls with rings across the elbow), the "
            f"skin through the wrap changes volume by {span(changes)}, against {percent(direct_change)} for "
            f"direct skinning with the same weights: it loses {verdict} direct skinning"
            + (f", {size} {'less' if less else 'more'}" if less or more else "") + ". "
            + ("The finer the hull, the closer it comes to direct skinning (its vertices approach the skin's). "
               if len(finer) > 1 and np.all(np.diff(finer) < 0) else "")
            + f"The control meshes themselves change by {span([r[2] for r in hull_rows])}: the wrap follows its "
            "control mesh, whose vertices get the same blended bone transforms as the skin's, so it inherits the "
            "collapse of linear blend skinning; what it keeps beyond that depends on the radius (next point).")
    def volume(row):
        return float(row[-1].split()[0])

    by_radius, by_local, frames = {}, {}, {}
    for row in variation_rows:
        by_radius.setdefault(float(row[1]), []).append(volume(row))
        frames.setdefault((row[1], row[4]), {})[row[3]] = volume(row)
    varied = {row[1] for row in variation_rows if row[4] != "1"}
    for row in variation_rows:
        if row[1] in varied:
            by_local.setdefault(row[4], []).append(volume(row))
    frame_gap = max(abs(v["affine"] - v["rigid"]) for v in frames.values() if len(v) == 2)
    diameter = [volume(row) for row in variation_rows if row[2] == "1.00"]
    default = [volume(row) for row in variation_rows
               if float(row[1]) == EDGES_PER_RADIUS and row[3] == "affine" and row[4] == "1"]
    volumes = [volume(row) for row in variation_rows]
    lines.append(
        f"* **Wrap parameters** move it by up to {max(volumes) - min(volumes):.2f} points. Larger radii average "
        "the frames of more faces per point and "
        + ("keep more volume" if np.all(np.diff([np.mean(by_radius[k]) for k in sorted(by_radius)]) > 0)
           else "change the volume") + " (on average "
        + ", ".join(f"{np.mean(by_radius[k]):+.2f} % at {k:g} times the mean edge" for k in sorted(by_radius))
        + "). "
        + (f"A radius of a whole tube diameter ({2 * RADIUS:g}), which reaches faces on the far side of the arm, "
           f"gives {min(diameter):+.2f} % to {max(diameter):+.2f} %, "
           + ("no worse than the default radius: reaching across the tube is not what makes the decimated "
              "control meshes lose so much, their own collapse is (first point). "
              if default and max(abs(d) for d in diameter) <= abs(default[0]) else
              "worse than the default radius. ")
           if diameter else "")
        + "A larger exponent favours the nearest faces"
        + (" and brings the skin back toward its control mesh's loss (" if np.mean(by_local[max(by_local, key=float)])
           < np.mean(by_local[min(by_local, key=float)]) else " (") + ", ".join(f"exponent {k}: {np.mean(v):+.2f} %" for k, v in by_local.items())
        + f" on average). Rigid and affine frames differ by at most {frame_gap:.2f} points: both keep the "
        "length of a point's offset along the face normal and differ only in the face plane (the affine frame "
        "carries the faces' stretch and shear, the rigid one only their rotation), and the skin lies close to "
        f"the control faces (a hull inscribed in the tube, at most about {RADIUS * (1 - np.cos(np.pi / sides)):.3f} "
        f"off them for {sides} sides).")
    first, last = weight_results[0], weight_results[-1]
    folded = last[3] > first[3] and last[4] > first[4]
    lines.append(
        f"* **Weights decide the volume.** Sharper weights (exponent {last[0]:g} instead of {first[0]:g}) change "
        f"it by {percent(last[1])} directly and {percent(last[2])} through the wrap, against {percent(first[1])} "
        f"and {percent(first[2])}"
        + (f", but fold the inner side of the elbow into itself ({last[3]} and {last[4]} self-intersecting "
           f"faces, against {first[3]} and {first[4]})" if folded else "")
        + ". The advantage Singh and Kokkevis claim for the workflow -- weights authored on a few "
        "hundred control vertices instead of thousands, and fixes sculpted on the control mesh -- is one of "
        "effort, which these numbers do not measure.")
    return lines + [""]


if __name__ == "__main__":
    sys.exit(main())
