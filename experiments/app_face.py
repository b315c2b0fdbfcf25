"""Facial animation with wires: lips, brows and eyelids, with domain curves so the lips do not pull each other.

The facial-animation application of Singh and Fiume's *Wires* (SIGGRAPH
1998).  The face is modelled: a height field over an ellipse (a
half-ellipsoid with a nose and eye
sockets) with a mouth slit, so the two lips are separate rows of vertices a
grid step apart.  One wire runs along each lip, each brow and each upper
eyelid.  A lip wire close enough to reach the other lip pulls it along: when
the mouth opens (upper wire up, lower wire down) the magnitude blend of the
two wires leaves both lips almost still.  With each lip wire's *domain
curve* set to the other lip (so nothing on or beyond the other lip is
influenced) each lip follows its own wire only and the mouth opens by the
full amount.  Eyelid wires have the lower lid as domain curve (the blink
leaves the cheek alone), brow wires the upper lid.

Writes ``research/applications/app_face.md`` and ``face.png``.

Usage::

    python experiments/app_face.py [--out research/applications] [--quick]
"""

from __future__ import annotations

import sys

import numpy as np

from application_report import arguments, table, write_report

import lattices as lt
from lattices import viz

#: Face half-width (x) and half-height (y) of the ellipse, and the depth of the half-ellipsoid.
HALF_WIDTH, HALF_HEIGHT, DEPTH = 1.0, 1.3, 0.9
MOUTH_Y, MOUTH_HALF_WIDTH = -0.6, 0.32
EYES_X, EYES_Y, LID_HALF_WIDTH, LID_HEIGHT = 0.38, 0.3, 0.13, 0.06
BROW_Y = 0.62
#: How far each lip opens (y) at the middle, and how far the brows rise.
OPEN, RAISE = 0.12, 0.08
LIP_RADIUS, BROW_RADIUS, LID_RADIUS = 0.3, 0.25, 0.08


def height(x, y):
    """Depth of the face at ``(x, y)``: a half-ellipsoid with a nose and two eye sockets."""
    inside = np.clip(1.0 - (x / HALF_WIDTH) ** 2 - (y / HALF_HEIGHT) ** 2, 0.0, None)
    nose = 0.25 * np.exp(-(x ** 2 + (y + 0.1) ** 2 / 2.0) / 0.015)
    sockets = sum(0.08 * np.exp(-((x - sx) ** 2 + (y - EYES_Y) ** 2) / 0.015) for sx in (-EYES_X, EYES_X))
    return DEPTH * np.sqrt(inside) + nose - sockets


def on_face(points_xy) -> np.ndarray:
    xy = np.asarray(points_xy, dtype=np.float64)
    return np.column_stack([xy, height(xy[:, 0], xy[:, 1])])


def face(nx: int, ny: int) -> tuple:
    """The face mesh and the vertex ids of the upper and lower lip (ordered by x)."""
    x, y = np.linspace(-HALF_WIDTH, HALF_WIDTH, nx), np.linspace(-HALF_HEIGHT, HALF_HEIGHT, ny)
    X, Y = np.meshgrid(x, y, indexing="ij")
    vertices = np.stack([X, Y, height(X, Y)], axis=-1).reshape(-1, 3)
    index = np.arange(nx * ny).reshape(nx, ny)
    lower_row = int(np.searchsorted(y, MOUTH_Y)) - 1              # the slit lies between rows j and j + 1
    inside = (X / HALF_WIDTH) ** 2 + (Y / HALF_HEIGHT) ** 2 < 0.92
    quads = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            if not inside[i:i + 2, j:j + 2].all():
                continue
            if j == lower_row and abs(x[i]) < MOUTH_HALF_WIDTH - 1e-9 and abs(x[i + 1]) < MOUTH_HALF_WIDTH - 1e-9:
                continue                                           # the mouth slit
            quads.append((index[i, j], index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    quads = np.array(quads)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    used = np.unique(faces)
    renumber = np.full(nx * ny, -1)
    renumber[used] = np.arange(used.size)
    lip_x = np.flatnonzero(np.abs(x) < MOUTH_HALF_WIDTH - 1e-9)[1:-1]   # strictly between the mouth corners
    lips = {"upper": renumber[index[lip_x, lower_row + 1]], "lower": renumber[index[lip_x, lower_row]]}
    return lt.Mesh(vertices[used], renumber[faces]), lips, (y[lower_row], y[lower_row + 1])


def curve_along(xs, ys) -> lt.BSplineCurve:
    return lt.BSplineCurve(on_face(np.column_stack([xs, ys])))


def lid(center: float, sign: float, controls: int = 7) -> lt.BSplineCurve:
    """An eyelid arc over (sign +1) or under (-1) the eye at ``x = center``."""
    u = np.linspace(-1.0, 1.0, controls)
    return curve_along(center + LID_HALF_WIDTH * u, EYES_Y + sign * LID_HEIGHT * np.sqrt(1.0 - u ** 2))


def build(lip_rows, domains: bool) -> tuple:
    """The face's `WireDeformer` and the curves of each wire (upper, lower lip, brows, eyelids)."""
    xs = np.linspace(-MOUTH_HALF_WIDTH, MOUTH_HALF_WIDTH, 7)
    lower, upper = (curve_along(xs, np.full_like(xs, row)) for row in lip_rows)
    edge = dict(domain_edge="smooth") if domains else {}      # no crease past the ends of the wires
    wires = [lt.Wire(upper, LIP_RADIUS, domain=lower if domains else None, **edge),
             lt.Wire(lower, LIP_RADIUS, domain=upper if domains else None, **edge)]
    for center in (-EYES_X, EYES_X):
        bx = center + np.linspace(-0.2, 0.2, 5)
        brow = curve_along(bx, BROW_Y + 0.03 * np.cos(np.pi * (bx - center) / 0.4))
        wires.append(lt.Wire(brow, BROW_RADIUS, domain=lid(center, +1) if domains else None, **edge))
    for center in (-EYES_X, EYES_X):
        wires.append(lt.Wire(lid(center, +1), LID_RADIUS, domain=lid(center, -1) if domains else None, **edge))
    return lt.WireDeformer(wires, mode="magnitude", exponent=1.0)


def expression(deformer: lt.WireDeformer, mouth: float = 0.0, brows: float = 0.0, blink: float = 0.0) -> list:
    """A pose: the lips opened by ``mouth * OPEN`` each, the brows raised by ``brows * RAISE``, lids closed by ``blink``."""
    poses = []
    for k, wire in enumerate(deformer.wires):
        controls = np.asarray(wire.curve.control_points)
        taper = np.sin(np.pi * np.linspace(0.0, 1.0, len(controls)))[:, None]
        if k < 2:
            moved = controls + (1 if k == 0 else -1) * mouth * OPEN * taper * [0.0, 1.0, 0.0]
        elif k < 4:
            moved = controls + brows * RAISE * np.sqrt(taper) * [0.0, 1.0, 0.3]
        else:
            closed = np.asarray(wire.domain.control_points) if wire.domain is not None else \
                np.asarray(lid(-EYES_X if k == 4 else EYES_X, -1).control_points)
            moved = controls + blink * (closed - controls)
        poses.append(moved)
    return poses


def separation(points, lips) -> tuple:
    """``(middle, mean)`` distance between the upper and lower lip vertices facing each other."""
    gap = np.linalg.norm(points[lips["upper"]] - points[lips["lower"]], axis=1)
    return float(gap[len(gap) // 2]), float(gap.mean())


def main(argv=None) -> int:
    args = arguments(__doc__, argv)
    nx, ny = (49, 61) if args.quick else (121, 157)
    mesh, lips, rows = face(nx, ny)
    rest = np.asarray(mesh.vertices)
    print(f"face: {mesh.n_vertices} vertices, {len(lips['upper'])} vertices per lip", flush=True)
    rigs = {domains: build(rows, domains) for domains in (False, True)}
    bindings = {domains: rig.bind(rest) for domains, rig in rigs.items()}
    rest_gap = separation(rest, lips)
    table_rows, posed = [["rest", "-", rest_gap[0], rest_gap[1], 0.0]], {}
    for domains, rig in rigs.items():
        for name, kwargs in (("mouth open", dict(mouth=1.0)), ("upper lip raised", None)):
            if kwargs is None:                                      # the upper lip alone: does the lower follow?
                pose = [p if k == 0 else wire.rest for k, (p, wire) in
                        enumerate(zip(expression(rig, mouth=1.0), rig.wires))]
            else:
                pose = expression(rig, **kwargs)
            moved = rig.deform(bindings[domains], pose)
            lower_moved = float(np.linalg.norm(moved[lips["lower"]] - rest[lips["lower"]], axis=1).max())
            table_rows.append([name, "yes" if domains else "no", *separation(moved, lips), lower_moved])
            posed[(domains, name)] = (moved, pose)
            print(f"  {table_rows[-1]}", flush=True)
    rig = rigs[True]
    surprise = expression(rig, mouth=0.8, brows=1.0)
    blink = expression(rig, blink=1.0)
    blinked = rig.deform(bindings[True], blink)
    below = rest[:, 1] < EYES_Y - LID_HEIGHT - 0.02
    cheek_moved = float(np.linalg.norm((blinked - rest)[below & (rest[:, 1] > 0.0)], axis=1).max())
    items = [(mesh, rig, None, "rest: lip, brow and eyelid wires"),
             (mesh.with_vertices(posed[(False, "mouth open")][0]), rigs[False], posed[(False, "mouth open")][1],
              "mouth open, no domain curves"),
             (mesh.with_vertices(posed[(True, "mouth open")][0]), rig, posed[(True, "mouth open")][1],
              "mouth open, with domain curves"),
             (mesh.with_vertices(rig.deform(bindings[True], surprise)), rig, surprise, "surprise: brows up"),
             (mesh.with_vertices(blinked), rig, blink, "blink")]
    size = (300 * len(items), 360) if args.quick else (520 * len(items), 620)
    picture = viz.panels(args.out / "face.png", items, window_size=size, direction=(0.0, 0.0, 1.0))
    print(f"wrote {picture}", flush=True)
    open_gap = {row[1]: row[2] for row in table_rows if row[0] == "mouth open"}
    body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
            f"Lip wires: cubic B-splines of 7 controls along each lip, radius {LIP_RADIUS}; opening moves each by "
            f"up to {OPEN} (sine taper, corners fixed). Brows: radius {BROW_RADIUS}, raised {RAISE}. Eyelids: "
            f"radius {LID_RADIUS}, closed onto the lower lid. Blend: magnitude, exponent 1. Domain curves use the "
            "smooth domain edge (the sharp one creases the skin beside the ends of each wire).", "",
            "## Lip separation (distance between facing lip vertices)", ""]
    body += table(["pose", "domain curves", "separation at the middle", "mean separation",
                   "largest move of the lower lip"], table_rows)
    body += [f"Opening the mouth by {OPEN} per lip should give a middle separation of about "
             f"{rest_gap[0] + 2 * OPEN:.3f}: without domain curves it is {open_gap['no']:.4f} (each wire pulls "
             f"the other lip back), with them {open_gap['yes']:.4f}. Raising the upper lip alone moves the lower "
             "lip only without domain curves.", "",
             f"Blink with the lower lid as domain curve: the largest move of the cheek below the eyes is "
             f"{cheek_moved:.2g}.", "",
             "![face](face.png)", ""]
    write_report(args.out, "app_face", "Facial animation with wires", body, args,
                 {"face": f"{nx} x {ny} height-field grid inside an ellipse, {mesh.n_vertices} vertices",
                  "wires": "2 lips, 2 brows, 2 upper eyelids", "open": OPEN, "raise": RAISE})
    return 0


if __name__ == "__main__":
    sys.exit(main())
