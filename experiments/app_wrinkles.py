"""Wrinkles: short wires of small radius whose displacement grows with the surface's compression.

The wrinkle application of Singh and Fiume's *Wires* (SIGGRAPH 1998): a
patch of skin (a grid) is compressed along x, most in the middle, as over
a bending joint.  Short
wires lie across the compression direction with a small radius of
influence; each wire is raised out of the surface by ``h = gain *
compression``, where the compression ``1 - |dx'/dx|`` is measured on the
compressed surface itself (from its vertices beside the wire), and tapers to
zero at the wire's ends.  The wires act at rest and the compression is
applied after them, ``P' = B(P + d(P))``; the wrinkles therefore appear and
deepen as the skin is squeezed and vanish when it is released.

Writes ``research/applications/app_wrinkles.md`` and ``wrinkles.png``.

Usage::

    python experiments/app_wrinkles.py [--out research/applications] [--quick]
"""

from __future__ import annotations

import sys

import numpy as np

from application_report import arguments, table, write_report

import lattices as lt
from lattices import viz

#: Wires across the patch (x positions), their half-length in y and radius of influence.
WIRES_X = (-0.36, -0.18, 0.0, 0.18, 0.36)
HALF_LENGTH, RADIUS = 0.3, 0.07
#: Wrinkle height per unit compression.
GAIN = 0.3
COMPRESSIONS = (0.0, 0.1, 0.2, 0.3, 0.4)
#: Half-width in x of the vertex band the compression is measured on.
PROBE = 0.04


def skin(nx: int, ny: int) -> lt.Mesh:
    """A flat grid on ``[-1, 1] x [-0.5, 0.5]`` at z = 0."""
    X, Y = np.meshgrid(np.linspace(-1.0, 1.0, nx), np.linspace(-0.5, 0.5, ny), indexing="ij")
    vertices = np.stack([X, Y, np.zeros_like(X)], axis=-1).reshape(-1, 3)
    index = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    return lt.Mesh(vertices, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))


def squeeze(points: np.ndarray, c: float) -> np.ndarray:
    """The compression ``B_c``: ``x' = x - c/2 (x + sin(pi x)/pi)``, so ``dx'/dx = 1 - c (1 + cos pi x)/2``."""
    out = points.copy()
    x = points[:, 0]
    out[:, 0] = x - c / 2 * (x + np.sin(np.pi * x) / np.pi)
    return out


def measured_compression(rest: np.ndarray, squeezed: np.ndarray, x: float) -> float:
    """``1 - dx'/dx`` across the wire at ``x``, from the vertices of the squeezed surface on either side."""
    left = np.abs(rest[:, 0] - (x - PROBE)) < 1e-9
    right = np.abs(rest[:, 0] - (x + PROBE)) < 1e-9
    if not left.any() or not right.any():
        raise ValueError(f"no grid column at x = {x} +- {PROBE}; choose a grid that has them")
    stretch = (squeezed[right, 0].mean() - squeezed[left, 0].mean()) / (2 * PROBE)
    return float(1.0 - stretch)


def wires() -> lt.WireDeformer:
    y = np.linspace(-HALF_LENGTH, HALF_LENGTH, 5)
    return lt.WireDeformer([lt.Wire(lt.BSplineCurve(np.stack([np.full_like(y, x), y, np.zeros_like(y)], axis=1)),
                                    radius=RADIUS) for x in WIRES_X])


def wrinkle_pose(deformer: lt.WireDeformer, heights) -> list:
    """Each wire raised by its height in the middle, tapering to 0 at its ends."""
    out = []
    for wire, h in zip(deformer.wires, heights):
        controls = np.asarray(wire.curve.control_points)
        taper = np.sin(np.pi * np.linspace(0.0, 1.0, len(controls)))[:, None]
        out.append(controls + h * taper * [0.0, 0.0, 1.0])
    return out


def main(argv=None) -> int:
    args = arguments(__doc__, argv)
    nx, ny = (101, 26) if args.quick else (401, 101)      # x spacing 0.02 / 0.005: columns at every probe
    mesh = skin(nx, ny)
    rest = np.asarray(mesh.vertices)
    deformer = wires()
    binding = deformer.bind(rest)
    print(f"skin: {mesh.n_vertices} vertices, {int(binding.inside.sum())} near a wire", flush=True)
    rows, shown = [], []
    for c in COMPRESSIONS:
        squeezed = squeeze(rest, c)
        compression = [measured_compression(rest, squeezed, x) for x in WIRES_X]
        heights = [GAIN * max(k, 0.0) for k in compression]
        wrinkled = squeeze(deformer.deform(binding, wrinkle_pose(deformer, heights)), c)
        middle = WIRES_X.index(0.0)
        rows.append([c, compression[middle], heights[middle], float(wrinkled[:, 2].max()),
                     compression[0], float(wrinkled[np.abs(rest[:, 0] - WIRES_X[0]) < 1e-9, 2].max())])
        print(f"  squeeze {c}: middle compression {compression[middle]:.3f}, wrinkle {rows[-1][3]:.4f}", flush=True)
        if c in (0.0, 0.2, 0.4):
            shown.append((mesh.with_vertices(wrinkled), deformer, wrinkle_pose(deformer, heights),
                          f"squeeze {c}", wrinkled[:, 2]))
    size = (320 * len(shown), 300) if args.quick else (600 * len(shown), 520)
    picture = viz.panels(args.out / "wrinkles.png", shown, window_size=size, direction=(0.0, -1.2, 1.0),
                         view_up=(0.0, 0.0, 1.0), net=False, label="height")
    print(f"wrote {picture}", flush=True)
    body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
            f"{len(WIRES_X)} wires at x = {WIRES_X}, each {2 * HALF_LENGTH} long (cubic B-spline, 5 controls), "
            f"radius {RADIUS}; gain {GAIN}. Compression is measured over +-{PROBE} in x.", "",
            "## Wrinkle height against compression", ""]
    body += table(["squeeze c", "compression at the middle wire", "height set", "largest height of the skin",
                   "compression at the outer wire", "height at the outer wire"], rows)
    body += ["The measured compression follows the squeeze (the middle of the patch is compressed most, the "
             "outer wires less) and the wrinkle height grows with it, from none on the released skin.", "",
             "![wrinkles](wrinkles.png)", "",
             "Panels: the skin squeezed by 0, 0.2 and 0.4 (coloured by height): wrinkles appear across the "
             "compression and are deepest where it is largest.", ""]
    write_report(args.out, "app_wrinkles", "Wrinkles from wires driven by compression", body, args,
                 {"skin": f"{nx} x {ny} grid", "wires": f"x = {WIRES_X}, radius {RADIUS}", "gain": GAIN,
                  "squeezes": COMPRESSIONS})
    return 0


if __name__ == "__main__":
    sys.exit(main())
