"""Surface resolution under a deformation: adaptive refinement against uniform subdivision.

Writes ``research/resolution.md`` and ``research/resolution_bar.png``.  A
coarse closed bar (1 x 1 x 4) is twisted by half a turn through every
registered back-end (built by ``around``, its control points rotated about
the bar's axis in proportion to their height).  For each refinement criterion
and tolerance, `lattices.analysis.refine` (adaptive, crack-free) and
`lattices.analysis.uniform` (every edge split per level) refine until every
edge meets the tolerance; the table compares their vertex counts and the
chordal error of the result measured independently (every edge midpoint
bound afresh).

Usage::

    python experiments/resolution.py [--quick | --smoke] [--out research]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import lattices as lt  # noqa: E402
from lattices import viz  # noqa: E402
from lattices.analysis import chordal_error, closed_edges, refine, signed_volume, uniform  # noqa: E402
from reports import arguments, header, skipped, table, write  # noqa: E402

HEIGHT = 4.0
#: The deformations: name -> (turns, height where the twist starts).
DEFORMATIONS = {"half twist": (0.5, 0.0), "top quarter twisted": (0.25, 0.75 * HEIGHT)}
#: Criteria and tolerances: chordal and stretch as fractions of the bar's height, normal in radians.
TOLERANCES = {"chordal": (1e-2, 3e-3, 1e-3), "normal": (0.2, 0.1), "stretch": (0.1, 0.05)}


def bar(level: int = 1) -> lt.Mesh:
    """A closed 1 x 1 x 4 bar along z, base at z = 0, with ``level`` subdivisions per unit."""
    import pyvista as pv

    box = pv.Box(bounds=(-0.5, 0.5, -0.5, 0.5, 0.0, HEIGHT), level=(level, level, 4 * level), quads=False)
    return lt.Mesh.from_pyvista(box.clean())


def twisted(rest: np.ndarray, turns: float = 0.5, start: float = 0.0) -> np.ndarray:
    """Control points rotated about the z axis by ``turns`` of a full turn from height ``start`` to the top."""
    fraction = np.clip((rest[:, 2] - start) / (HEIGHT - start), 0.0, 1.0)
    angle = 2 * np.pi * turns * fraction
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack([c * rest[:, 0] - s * rest[:, 1], s * rest[:, 0] + c * rest[:, 1], rest[:, 2]])


def _closed(mesh) -> str:
    try:
        closed_edges(mesh.faces)
        return "yes"
    except ValueError:
        return "no"


def measure(mesh, quick, smoke=False):
    rows, histories, notes = [], [], []
    depth = 2 if smoke else 3 if quick else 5
    for name, cls in lt.available_backends().items():
        try:
            lattice = cls.around(mesh.vertices, controls=64)
        except (TypeError, ValueError) as exc:
            notes.append(f"`{name}`: skipped, `around` refused the bar ({exc}).")
            continue
        for deformation, (turns, begin) in DEFORMATIONS.items():
            if quick and deformation != "half twist":
                continue
            pose = twisted(np.asarray(lattice.rest), turns, begin)
            _criteria(mesh, name, lattice, pose, deformation, quick, depth, rows, histories)
    return rows, histories, notes


def _criteria(mesh, name, lattice, pose, deformation, quick, depth, rows, histories):
    """Adaptive and uniform refinement for every criterion and tolerance: rows of the table."""
    for criterion, tolerances in TOLERANCES.items():
        for fraction in (tolerances[:2] if quick else tolerances):
            tolerance = fraction * (HEIGHT if criterion != "normal" else 1.0)
            start = time.perf_counter()
            adaptive = refine(mesh, lattice, pose, tolerance, criterion, max_depth=depth)
            seconds = time.perf_counter() - start
            even = uniform(mesh, lattice, pose, tolerance, criterion, max_depth=depth - 1)
            error_a = chordal_error(adaptive.mesh, lattice, pose, adaptive.deformed).max()
            error_u = chordal_error(even.mesh, lattice, pose, even.deformed).max()
            rows.append([name, deformation, criterion, tolerance, adaptive.mesh.n_vertices, adaptive.levels,
                         "yes" if adaptive.converged else "no", error_a, _closed(adaptive.mesh),
                         even.mesh.n_vertices, even.levels, "yes" if even.converged else "no", error_u,
                         even.mesh.n_vertices / adaptive.mesh.n_vertices, seconds])
            if criterion == "chordal" and fraction == tolerances[-1 if not quick else 1]:
                histories.append((f"{name}, {deformation}", adaptive.history, even.history))


def picture(path: Path, mesh, quick: bool, smoke: bool = False) -> Path:
    lattice = lt.Parallelepiped.around(mesh.vertices, controls=64)
    pose = twisted(lattice.rest)
    tolerance = 3e-3 * HEIGHT
    adaptive = refine(mesh, lattice, pose, tolerance)
    even = uniform(mesh, lattice, pose, tolerance)
    coarse = mesh.with_vertices(lattice(mesh.vertices, pose))
    items = [(mesh, None, None, f"rest: {mesh.n_vertices} vertices"),
             (coarse, None, None, f"twisted, unrefined: {mesh.n_vertices} vertices"),
             (adaptive.deformed_mesh, None, None, f"adaptive (chordal {tolerance:.3g}): {adaptive.mesh.n_vertices}"),
             (even.deformed_mesh, None, None, f"uniform (same tolerance): {even.mesh.n_vertices}")]
    size = (200 * len(items), 260) if smoke else (330 * len(items), 420) if quick else (560 * len(items), 720)
    return viz.panels(path, items, window_size=size, direction=(1.0, -0.8, 0.35), view_up=(0.0, 0.0, 1.0),
                      show_edges=True)


def main(argv=None) -> int:
    args = arguments(__doc__.splitlines()[0], "fewer tolerances, shallower refinement, small pictures", argv)
    mesh = bar(1)
    rows, histories, notes = measure(mesh, args.quick, args.smoke)
    png = picture(args.out / "resolution_bar.png", mesh, args.quick, args.smoke)
    volume = signed_volume(mesh.vertices, mesh.faces)
    lines = header("Surface resolution", "resolution", args.mode,
                   f"Model: a closed 1 x 1 x {HEIGHT:g} bar of {mesh.n_vertices} vertices and {mesh.n_faces} "
                   f"triangles (volume {volume:g}). Each back-end is built by `around(vertices, controls=64)` "
                   "and its control points are rotated about the bar's axis by an angle growing linearly with "
                   "their height: half a turn over the whole bar, or a quarter turn over its top quarter (a "
                   "local deformation). Adaptive refinement stops at 2 (smoke), 3 (quick) or 5 levels, uniform "
                   "subdivision one level earlier (its next level would hold 4 times the vertices). Criteria (after Gain and Dodgson 1999): `chordal` = "
                   "|F(m) - (F(a) + F(b))/2| at edge midpoints (length), `normal` = angle between the face "
                   "normal carried by cof(J) at the two ends of an edge (radians), `stretch` = rest edge length "
                   "times the largest singular value of J at its ends (length). `refine` splits failing edges "
                   "(with red-green closure: no T-junctions, the mesh stays closed); `uniform` splits every "
                   "edge each level. Chordal error = largest chordal deviation of the result over all its "
                   "edges, with every midpoint bound afresh.")
    lines += table(["back-end", "deformation", "criterion", "tolerance", "adaptive vertices", "levels", "met", "chordal error",
                    "closed", "uniform vertices", "levels", "met", "chordal error", "uniform / adaptive",
                    "adaptive s"], rows)
    lines += ["Reading: uniform subdivision overshoots, as every level quadruples the faces, and refines where "
              "nothing bends; the adaptive mesh refines only failing edges, so at the same tolerance it needs "
              "fewer vertices -- a few times fewer for the local twist, where most of the bar stays rigid, "
              "and about half for the whole-bar twist, which bends every long face. The stretch criterion "
              "asks for short deformed edges everywhere and so refines nearly uniformly. The normal "
              "criterion ignores how far a bent edge strays and the stretch criterion ignores bending, so "
              "their chordal errors differ from the chordal criterion's; each meets its own tolerance "
              "(`met`) unless the level limit stopped it. The extended lattice around the bar is a column of "
              "three tricubic cells joined C0: its Jacobian jumps across their shared faces, so the normal criterion fails "
              "there at every level (refinement cannot remove a crease of the map) and stops at the level "
              "limit. The tetrahedral lattice is piecewise linear: the deformed surface creases on every tet face, "
              "the chordal deviation of an edge across a crease falls only in proportion to its length, and "
              "the green (one-edge) splits keep long edges from their corner, so adaptive refinement can stop "
              "at the level limit where uniform subdivision, which halves every edge, converges. Every refined "
              "mesh is closed.", ""]
    lines += ["## Error against vertex count", "",
              "Largest chordal deviation before each level (chordal criterion, finest tolerance of the run).", ""]
    for name, adaptive, even in histories:
        rows = [[name, "adaptive", v, e] for v, e in adaptive] + [[name, "uniform", v, e] for v, e in even]
        lines += table(["back-end", "refinement", "vertices", "largest chordal deviation"], rows)
    lines += skipped(notes)
    lines += ["## Pictures", "",
              "The bar, the twisted coarse bar (its long faces stay flat: the twist is lost between vertices), "
              "adaptive refinement and uniform subdivision at the same chordal tolerance (parallelepiped "
              "back-end).", "", f"![bar]({png.name})", ""]
    return write(args.out / "resolution.md", lines)


if __name__ == "__main__":
    sys.exit(main())
