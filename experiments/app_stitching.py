"""Stitching two surfaces with a shared wire: the seam cannot open.

Two separate surface patches meet along a seam (coincident but distinct
vertices).  Each patch has its own wire deformer with its own radius and
radial scale, but both use the *same* wire curve, laid along the seam.  A
point on the wire has zero offset from it, so it goes exactly to the moved
wire ``W(p_R)`` whatever the radius and scale: both sides of the seam land
on the same points and the gap stays zero.  For contrast, the same poses
applied to two wires that each lie a little inside their own patch (not on
the seam) open a gap.

Writes ``research/applications/app_stitching.md`` and ``stitching.png``.

Usage::

    python experiments/app_stitching.py [--out research/applications] [--quick]
"""

from __future__ import annotations

import sys

import numpy as np

from application_report import arguments, table, write_report

import lattices as lt
from lattices import viz

#: Half-width of a patch in x and its extent in y.
WIDTH, HEIGHT = 1.0, 1.0
#: Each side's own wire parameters: the surfaces need not agree on them.
SIDES = {"left": dict(radius=0.35, scale=1.0), "right": dict(radius=0.7, scale=1.6)}
#: Offset into its own patch of each side's wire in the contrast (not shared).
OFFSET = 0.05
WIRE_CONTROLS = 9


def patch(side: str, n: int) -> lt.Mesh:
    """A gently curved grid patch on ``x in [-WIDTH, 0]`` (left) or ``[0, WIDTH]`` (right)."""
    x = np.linspace(-WIDTH, 0.0, n) if side == "left" else np.linspace(0.0, WIDTH, n)
    y = np.linspace(-HEIGHT / 2, HEIGHT / 2, n)
    X, Y = np.meshgrid(x, y, indexing="ij")
    Z = 0.15 * np.cos(np.pi * X / (2 * WIDTH))
    vertices = np.stack([X, Y, Z], axis=-1).reshape(-1, 3)
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return lt.Mesh(vertices, faces)


def seam_ids(mesh: lt.Mesh) -> np.ndarray:
    """Vertices on the seam ``x = 0``, ordered by y."""
    ids = np.flatnonzero(np.abs(mesh.vertices[:, 0]) < 1e-12)
    return ids[np.argsort(mesh.vertices[ids, 1])]


def seam_curve(x: float) -> lt.BSplineCurve:
    y = np.linspace(-HEIGHT / 2 - 0.1, HEIGHT / 2 + 0.1, WIRE_CONTROLS)
    return lt.BSplineCurve(np.stack([np.full_like(y, x), y, np.full_like(y, 0.15)], axis=1))


def poses(curve: lt.Curve) -> dict:
    """Named poses of a wire: its control points lifted, pushed sideways and twisted into an S."""
    controls = np.asarray(curve.control_points)
    u = np.linspace(0.0, 1.0, len(controls))
    bump = np.sin(np.pi * u)[:, None]
    return {"lift": controls + 0.4 * bump * [0.0, 0.0, 1.0],
            "sideways": controls + 0.3 * bump * [1.0, 0.0, 0.5],
            "S-curve": controls + 0.3 * np.sin(2 * np.pi * u)[:, None] * [1.0, 0.0, 0.0] + 0.2 * bump * [0, 0, 1]}


def gap(left, right, left_ids, right_ids) -> float:
    return float(np.linalg.norm(left[left_ids] - right[right_ids], axis=1).max())


def main(argv=None) -> int:
    args = arguments(__doc__, argv)
    n = 17 if args.quick else 61
    meshes = {side: patch(side, n) for side in SIDES}
    ids = {side: seam_ids(mesh) for side, mesh in meshes.items()}
    assert np.array_equal(meshes["left"].vertices[ids["left"]], meshes["right"].vertices[ids["right"]])
    shared = seam_curve(0.0)
    rows, shown = [], {}
    for name in poses(shared):
        moved = {}
        for label, curves in (("shared wire", {side: shared for side in SIDES}),
                              ("separate wires", {"left": seam_curve(-OFFSET), "right": seam_curve(OFFSET)})):
            out = {}
            for side, options in SIDES.items():
                wire = lt.Wire(curves[side], **options)
                out[side] = wire(meshes[side].vertices, poses(curves[side])[name])
            moved[label] = out
            if name == "S-curve":
                shown[label] = (out, curves)
        rows.append([name, gap(moved["shared wire"]["left"], moved["shared wire"]["right"], ids["left"], ids["right"]),
                     gap(moved["separate wires"]["left"], moved["separate wires"]["right"], ids["left"], ids["right"])])
        print(f"  {name}: gap {rows[-1][1]:.3g} (shared), {rows[-1][2]:.3g} (separate)", flush=True)
    items = []
    for label, (out, curves) in shown.items():
        both = lt.Mesh(np.vstack([out["left"], out["right"]]),
                       np.vstack([meshes["left"].faces, meshes["right"].faces + n * n]))
        seams = [out["left"][ids["left"]], out["right"][ids["right"]]]     # the two copies of the seam
        items.append((both, {"curves": seams}, None, f"{label}: the two seam copies"))
    rest = lt.Mesh(np.vstack([meshes["left"].vertices, meshes["right"].vertices]),
                   np.vstack([meshes["left"].faces, meshes["right"].faces + n * n]))
    items.insert(0, (rest, lt.Wire(shared, radius=0.35).picture_net(None), None, "rest: two patches, one wire"))
    size = (320 * len(items), 300) if args.quick else (600 * len(items), 560)
    picture = viz.panels(args.out / "stitching.png", items, window_size=size, direction=(0.0, -0.2, 1.0))
    print(f"wrote {picture}", flush=True)
    body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
            f"Left patch: radius {SIDES['left']['radius']}, scale {SIDES['left']['scale']}; right patch: radius "
            f"{SIDES['right']['radius']}, scale {SIDES['right']['scale']}. The separate wires lie {OFFSET} inside "
            "their own patch and are moved by the same offsets of their control points.", "",
            "## Largest distance between the two copies of a seam vertex after deformation", ""]
    body += table(["pose", "shared wire", "separate wires"], rows)
    worst = max(row[1] for row in rows)
    body += [f"With the shared wire the seam gap is at most {worst:.2g} (round-off) in every pose: the stitched "
             "surfaces stay closed.", "",
             "![stitching](stitching.png)", "",
             "Panels: the two patches and the wire at rest; both bent into an S by one shared wire; by two "
             "separate wires; the two copies of the seam are drawn in red (one line when they coincide).", ""]
    write_report(args.out, "app_stitching", "Stitching two surfaces with a shared wire", body, args,
                 {"patches": f"two {n} x {n} grids meeting at x = 0", "sides": SIDES, "wire": f"BSplineCurve, "
                  f"{WIRE_CONTROLS} controls along the seam", "contrast offset": OFFSET})
    return 0


if __name__ == "__main__":
    sys.exit(main())
