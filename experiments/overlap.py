"""Overlapping lattices: the three blend modes, their seams and pictures.

Writes ``research/overlap.md`` and ``research/overlap_sheet.png``.  For every
registered back-end, two lattices built by ``around`` overlap over 40 % of
their length; each gets a seeded random pose, and the blend
(`lattices.blend`, modes ``"compose"``, ``"additive"``, ``"normalized"``) is
measured at the seams -- the boundary samples of each lattice that lie inside
the other -- and on a common translation of both (which a partition of unity
reproduces exactly in the overlap).

Usage::

    python experiments/overlap.py [--quick | --smoke] [--out research]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import lattices as lt  # noqa: E402
from lattices import viz  # noqa: E402
from lattices.analysis import NoBoundary, boundary_samples, box_influence, jumps  # noqa: E402
from lattices.analysis.blend import MODES  # noqa: E402
from reports import arguments, header, sheet, skipped, table, write  # noqa: E402

LEFT = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
RIGHT = LEFT + [0.6, 0.1, 0.1]
NOISE = 0.03
SHIFT = np.array([0.0, 0.0, 0.1])


def pair(cls, controls=64):
    """Two lattices of one back-end around the overlapping boxes."""
    try:
        return cls.around(LEFT, controls=controls, padding=0.0), cls.around(RIGHT, controls=controls, padding=0.0)
    except ValueError as exc:           # a back-end that needs a margin around the points (duplicate sites)
        if "duplicate" not in str(exc):
            raise
        return cls.around(LEFT, controls=controls), cls.around(RIGHT, controls=controls)


def seams(deformers, count):
    """Boundary samples of each deformer that lie inside another: where the blend is stitched."""
    points, normals = [], []
    for k, d in enumerate(deformers):
        try:
            p, n = boundary_samples(d, count, seed=k)
        except NoBoundary:
            continue
        others = [o for j, o in enumerate(deformers) if j != k]
        inside = np.any([o.bind(p).inside for o in others], axis=0)
        points.append(p[inside])
        normals.append(n[inside])
    return np.concatenate(points), np.concatenate(normals)


def measure(count, quick, smoke=False):
    rows, notes = [], []
    rng = np.random.default_rng(0)
    for name, cls in lt.available_backends().items():
        try:
            left, right = pair(cls)
        except (TypeError, ValueError) as exc:
            notes.append(f"`{name}`: skipped, `around` refused the boxes ({exc}).")
            continue
        points, normals = seams([left, right], count)
        probe = rng.uniform(0.0, 1.0, (100 if smoke else 400 if quick else 4000, 3)) * [1.6, 1.1, 1.1]
        blends = [(mode, lt.blend([left, right], mode=mode)) for mode in MODES]
        if not all(isinstance(d, lt.Parallelepiped) for d in (left, right)):
            boxes = [box_influence(left), box_influence(right)]
            blends.append(("normalized, box_influence", lt.blend([left, right], influence=boxes)))
        pose = np.asarray(blends[0][1].rest) + rng.normal(0.0, NOISE, np.shape(blends[0][1].rest))
        # The overlap: where the normalised influences sum to at least one.
        overlap = blends[2][1].influence(probe).sum(axis=1) >= 1.0
        for mode, both in blends:
            s = jumps(both, pose, points, normals).summary()
            region, unity = overlap, ""
            if mode != "compose":
                mine = both.influence(probe).sum(axis=1) >= 1.0
                unity = float(np.abs(both.coefficients(probe)[mine].sum(axis=1) - 1.0).max()) if mine.any() else ""
                region = mine if mode.startswith("normalized") else overlap
            moved = both(probe, np.asarray(both.rest) + SHIFT)
            translation = np.abs(moved[region] - probe[region] - SHIFT).max() if region.any() else ""
            rows.append([name, mode, s["e0_max"], s["e0_rms"], s["e1_max"], s["e1_rms"], s["samples"],
                         translation / np.linalg.norm(SHIFT), unity])
    return rows, notes


def picture(path: Path, quick: bool, smoke: bool = False) -> Path:
    """A sheet through two overlapping Bernstein lattices, each lifting all its controls."""
    mesh = sheet(x=(-0.5, 2.1), resolution=(30, 6) if smoke else (60, 12) if quick else (200, 40))
    left = lt.Parallelepiped(LEFT[0], np.eye(3), shape=4)
    right = lt.Parallelepiped(RIGHT[0], np.eye(3), shape=4)
    items = [(mesh, lt.blend([left, right]), None, "rest: two overlapping lattices")]
    for mode in MODES:
        both = lt.blend([left, right], mode=mode)
        pose = np.asarray(both.rest) + [0.0, 0.0, 0.3]
        items.append((mesh.with_vertices(both(mesh.vertices, pose)), None, None, f"mode={mode!r}"))
    size = (200 * len(items), 200) if smoke else (360 * len(items), 360) if quick else (640 * len(items), 600)
    return viz.panels(path, items, window_size=size, direction=(0.1, -1.0, 0.3), view_up=(0.0, 0.0, 1.0))


def main(argv=None) -> int:
    args = arguments(__doc__.splitlines()[0], "fewer samples, small pictures", argv)
    rows, notes = measure(12 if args.smoke else 48 if args.quick else 256, args.quick, args.smoke)
    png = picture(args.out / "overlap_sheet.png", args.quick, args.smoke)
    lines = header("Overlapping lattices", "overlap", args.mode,
                   "Two lattices of each back-end enclose the boxes [0, 1]^3 and [0.6, 1.6] x [0.1, 1.1]^2 (about 64 "
                   f"controls each); every control point moves by Gaussian noise of {NOISE} (seed 0). "
                   "`lattices.blend` combines them: `compose` applies the right lattice to the output of the "
                   "left one, `additive` sums their displacements, `normalized` weights each displacement by a "
                   "C2 influence bump (1 inside, fading to 0 over the outer quarter of each axis) and divides by "
                   "max(1, sum of weights). Seam = the boundary samples of each lattice that lie inside the "
                   "other; e0, e1 as in the continuity report (position jump over the lattice size, "
                   "normal-derivative jump). Translation error = largest error, in the overlap, of a common "
                   "translation of both lattices, over the translation, where the influences (of the normalised blend itself, or the `inside` indicators) sum to at least 1; unity defect = largest "
                   "|sum of normalised weights - 1| where the influences overlap.")
    lines += table(["back-end", "mode", "seam e0 max", "seam e0 RMS", "seam e1 max", "seam e1 RMS", "samples",
                    "translation error", "unity defect"], rows)
    lines += ["Reading: `compose` and `additive` inherit the jump of each lattice's identity-outside boundary "
              "where it cuts through the other lattice, and both count a common motion twice in the overlap "
              "(translation error 1); `compose`'s e1 max is large where the first lattice's jump carries points "
              "across a face of the second within the measuring stencil (composition moves the second seam); "
              "`normalized` is continuous across the seams (its influences vanish "
              "with two derivatives at the faces) and reproduces the common translation exactly, being a "
              "partition of unity where the lattices overlap. Its default influence is a smooth bump only for "
              "`Parallelepiped` lattices; other back-ends fall back to their `inside` indicator, a hard switch "
              "that leaves the seams discontinuous, so they also get a row with `box_influence` (the bump over "
              "the box of the rest controls), which is smooth again where the lattice's region is that box (a "
              "tetrahedral lattice's hull is not exactly its box, so a small jump remains there).", ""]
    lines += skipped(notes)
    lines += ["## Pictures", "",
              "A sheet through two overlapping 4x4x4 Bernstein lattices, each with all control points lifted "
              "by 0.3: the rest state with both nets, then the three modes. `compose` and `additive` lift the "
              "overlap twice and tear at every face; `normalized` lifts everything once and fades out "
              "smoothly at the outer faces.", "", f"![overlap]({png.name})", ""]
    return write(args.out / "overlap.md", lines)


if __name__ == "__main__":
    sys.exit(main())
