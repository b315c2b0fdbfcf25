"""Continuity at the lattice boundary: position and derivative jumps for every back-end and policy.

Writes ``research/continuity.md`` and ``research/continuity_sheet.png``.  For
every registered back-end, built by ``around`` the unit box with every basis
and ``outside`` policy it accepts, the control points get a seeded random
displacement (boundary layers included), and the jumps e0 (position, over the
lattice size) and e1 (normal derivative) of the displacement are measured at
samples of the region boundary (`lattices.analysis.boundary_continuity`),
with nothing frozen, with the outer layer frozen (``freeze_boundary(lat, 0)``)
and with two layers frozen (``k = 1``).  The picture is a flat sheet crossing
the faces of a Bernstein lattice whose control points are all lifted.

Usage::

    python experiments/continuity.py [--quick | --smoke] [--out research]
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
from lattices.analysis import NoBoundary, boundary_continuity, freeze_boundary  # noqa: E402
from reports import arguments, header, sheet, skipped, table, write  # noqa: E402

#: Construction options tried on every back-end (those it refuses are listed as skipped).
VARIANTS = ({}, {"basis": "bspline"}, {"basis": "bspline", "knots": "uniform"})
POLICIES = ("identity", "clamp", "fade")
BOX = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
NOISE = 0.03
#: About how many control points each lattice has (8 per axis for the tensor lattices; --smoke: 4 per axis).
CONTROLS, SMOKE_CONTROLS = 512, 64
#: Lift of the control points in the picture.
LIFT = 0.4


def _describe(options):
    return ", ".join(f"{k}={v}" for k, v in options.items()) or "default"


def _around(cls, controls, **options):
    """``around`` the unit box without padding, or with the default padding where a back-end needs a margin."""
    try:
        return cls.around(BOX, controls=controls, padding=0.0, **options)
    except ValueError as exc:
        if "duplicate" not in str(exc):
            raise
        return cls.around(BOX, controls=controls, **options)


def _build(cls, options, policy, controls=CONTROLS):
    """The back-end around the unit box, or the reason it refuses the options.

    Returns ``(lattice, policy used, reason)``: a back-end without an
    ``outside`` option is built once with its own policy.
    """
    try:
        return _around(cls, controls, **options, outside=policy), policy, None
    except (TypeError, ValueError) as exc:
        if "outside" not in str(exc):       # refused something else: say what
            return None, policy, (f"does not take {_describe(options)}" if isinstance(exc, TypeError)
                                  else str(exc).split(";")[0])
    try:
        return _around(cls, controls, **options), "its own", None
    except TypeError:
        return None, policy, f"does not take {_describe(options)}"
    except ValueError as exc:
        return None, policy, str(exc).split(";")[0]


def _frozen(lattice, pose, k):
    if k is None:
        return pose
    mask = freeze_boundary(lattice, k)
    pose = pose.copy()
    pose[mask] = np.asarray(lattice.rest)[mask]
    return pose


def measure(count: int, controls: int = CONTROLS, variants=VARIANTS):
    """Rows of the table and the notes on what was skipped (``count`` boundary samples, about ``controls``
    control points per lattice, the construction options ``variants``)."""
    rows, notes = [], []
    rng = np.random.default_rng(0)
    for name, cls in lt.available_backends().items():
        for options in variants:
            done = set()
            for policy in POLICIES:
                lattice, used, why = _build(cls, options, policy, controls)
                if lattice is None:
                    if why not in done:
                        notes.append(f"`{name}` ({_describe(options)}): skipped, {why}.")
                    done.add(why)
                    continue
                if used in done:
                    continue
                done.add(used)
                pose = np.asarray(lattice.rest) + rng.normal(0.0, NOISE, np.shape(lattice.rest))
                for k in (None, 0, 1):
                    try:
                        posed = _frozen(lattice, pose, k)
                    except ValueError as exc:
                        notes.append(f"`{name}` ({_describe(options)}): freezing for C^{k} not available: {exc}")
                        continue
                    frozen = 0 if k is None else int(freeze_boundary(lattice, k).sum())
                    try:
                        s = boundary_continuity(lattice, posed, count=count).summary()
                    except NoBoundary as exc:
                        notes.append(f"`{name}`: no region boundary ({exc}).")
                        break
                    rows.append([name, _describe(options), used, "none" if k is None else f"for C^{k}",
                                 f"{frozen} / {len(pose)}", s["e0_max"], s["e0_rms"], s["e1_max"], s["e1_rms"],
                                 s["samples"]])
    return rows, notes


def measure_others(count: int):
    """Non-lattice deformers with a region boundary: the radius of an axial deformer (per falloff) and of a wire."""
    rows = []
    axis = lt.CatmullRom(np.linspace([0.0, 0.5, 0.5], [1.0, 0.5, 0.5], 5))
    for falloff in ("none", "linear", "smooth"):
        axial = lt.AxialDeformer(axis, radius=0.3, falloff=falloff)
        moved = axial.rest + np.outer(np.sin(np.linspace(0, np.pi, 5)), [0.0, 0.0, 0.1])
        s = boundary_continuity(axial, moved, count=count, extent=BOX).summary()
        rows.append(["AxialDeformer", f"radius 0.3, falloff={falloff}", s["e0_max"], s["e0_rms"], s["e1_max"],
                     s["e1_rms"], s["e2_max"], s["samples"]])
    wire = lt.Wire(axis, radius=0.3)
    moved = {"curve": axis.control_points + np.outer(np.sin(np.linspace(0, np.pi, 5)), [0.0, 0.0, 0.1]),
             "strength": 1.0}
    s = boundary_continuity(wire, moved, count=count, extent=BOX).summary()
    rows.append(["Wire", "radius 0.3, default falloff", s["e0_max"], s["e0_rms"], s["e1_max"], s["e1_rms"],
                 s["e2_max"], s["samples"]])
    return rows


def picture(path: Path, quick: bool, smoke: bool = False) -> Path:
    """A sheet crossing the faces x = 0 and x = 1 of a 6x6x6 Bernstein lattice, all controls lifted."""
    mesh = sheet(resolution=(20, 6) if smoke else (40, 12) if quick else (120, 36))
    items = []
    cases = [("identity outside: moved boundary layer jumps", {}, None, 1.0),
             ("outer layer frozen: C0 (kink)", {}, 0, 1.0),
             ("two layers frozen: C1 (lift x4)", {}, 1, 4.0),
             ("outside='fade': C0, fades out", {"outside": "fade", "fade_distance": 0.3}, None, 1.0)]
    for title, options, k, factor in cases:
        lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=6, **options)
        pose = _frozen(lattice, lattice.rest + [0.0, 0.0, factor * LIFT], k)
        items.append((mesh.with_vertices(lattice(mesh.vertices, pose)), None, None, title))
    size = (240 * len(items), 220) if smoke else (400 * len(items), 360) if quick else (700 * len(items), 600)
    return viz.panels(path, items, window_size=size, direction=(0.12, -1.0, 0.25), view_up=(0.0, 0.0, 1.0))


def main(argv=None) -> int:
    args = arguments(__doc__.splitlines()[0], "fewer boundary samples, small pictures", argv)
    count = 12 if args.smoke else 48 if args.quick else 256
    controls = SMOKE_CONTROLS if args.smoke else CONTROLS
    # --smoke: the default construction of every back-end only (every policy, every frozen depth).
    rows, notes = measure(count, controls, VARIANTS[:1] if args.smoke else VARIANTS)
    others = measure_others(8 if args.smoke else 24 if args.quick else 128)
    png = picture(args.out / "continuity_sheet.png", args.quick, args.smoke)
    lines = header("Continuity at the lattice boundary", "continuity", args.mode,
                   "A deformer that leaves space unchanged outside its region joins the identity continuously "
                   "only where its displacement vanishes on the boundary, and C^k only where its first k "
                   "derivatives do (Sederberg and Parry 1986). Each lattice encloses the unit box (about "
                   f"{controls} controls); "
                   f"every control point moves by Gaussian noise of {NOISE} (seed 0), then the frozen layers "
                   "(`freeze_boundary(lattice, k)`) go back to rest. e0 = position jump over the lattice size, "
                   "e1 = jump of the normal derivative, measured by one-sided quadratic extrapolation at "
                   "h = 1e-4 L on both sides of boundary samples (`lattices.analysis.boundary_continuity`): "
                   "a continuous join reads ~1e-12 (e0) or ~1e-7 (e1), a jump reads O(noise).")
    lines += ["## Lattice back-ends", ""]
    lines += table(["back-end", "options", "outside", "frozen", "controls frozen", "e0 max", "e0 RMS",
                    "e1 max", "e1 RMS", "samples"], rows)
    lines += ["Reading: with `identity` outside, e0 is O(noise) until the outer layer is frozen, and e1 until two "
              "layers are; `clamp` is C0 by construction (the boundary value continues outward) but its "
              "normal derivative jumps; `fade` is C0 at the faces and fades the boundary displacement to "
              "zero over `fade_distance` with a C1 smoothstep. A uniform B-spline overlaps each face with "
              "`degree` layers, so freezing for C0 already freezes those and gives C^(degree-1). Back-ends other "
              "than the tensor lattice freeze, for C0, the controls with weight on the boundary samples; a "
              "tetrahedral lattice is piecewise linear, so where the 3h-deep one-sided stencil crosses an inner "
              "tet face its C0 rows read O(h) (~1e-6) instead of rounding.", ""]
    lines += ["## Other deformers", ""]
    lines += table(["deformer", "options", "e0 max", "e0 RMS", "e1 max", "e1 RMS", "e2 max", "samples"], others)
    lines += ["The region of the axial deformer and of the wire is the tube of points within `radius` of the "
              "curve; its boundary is found by bisection on `binding.inside` along rays (the same search serves "
              "every deformer without lattice faces). The falloff `none` cuts hard (C-1), `linear` is C0, "
              "`smooth` C1; the wire's default falloff is C1 at its radius as well.", ""]
    lines += skipped(notes)
    lines += ["## A sheet crossing the boundary", "",
              f"A flat sheet at z = 0.5 crosses the faces x = 0 and x = 1 of a 6x6x6 Bernstein lattice whose "
              f"control points are all lifted by {LIFT} (left to right: nothing frozen, one layer frozen, two "
              "layers frozen -- lifted four times as much, as only its two middle layers move -- and the "
              "fade policy).", "", f"![sheet]({png.name})", ""]
    return write(args.out / "continuity.md", lines)


if __name__ == "__main__":
    sys.exit(main())
