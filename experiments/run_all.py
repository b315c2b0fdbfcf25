"""Regenerate everything in ``research/``: pictures, benchmark report and the index.

Runs the demo pictures, every gallery script, the analysis reports and the
benchmark, then writes ``research/README.md``, an index of the reports (with
links to their pictures) and of the gallery pictures inline.

Usage::

    python experiments/run_all.py            # everything (the full benchmark takes several minutes)
    python experiments/run_all.py --quick    # small sizes, quick pictures, into ./lattices-research-quick/
    python experiments/run_all.py --smoke    # the smallest sizes that still run every step (the test suite's)
    python experiments/run_all.py gallery applications   # named groups (see GROUPS) or scripts only

The index is rewritten after every run and lists every report found in the
research folder, so a partial run keeps the links to the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

#: The experiment scripts run, in order.
SCRIPTS = ("analytic_gallery", "extended_gallery", "tetrahedral_gallery", "catmull_clark_gallery", "wire_gallery",
           "wrap_gallery", "dirichlet_gallery", "scattered_gallery", "skinning_gallery",
           "app_face", "app_wrinkles", "app_flexible_skeleton", "app_wrap_skinning", "app_stitching",
           "continuity", "overlap", "resolution", "compare_backends", "benchmark")
#: Where each script writes, relative to the research folder (default: the gallery folder; the
#: applications, ``app_*``, write into ``applications/``).
OUTPUTS = {"benchmark": "performance.md", "continuity": ".", "overlap": ".", "resolution": ".",
           "compare_backends": "comparison.md"}
APPLICATION_PREFIX = "app_"
#: The reports the index lists: file, title, one-line description.  A report's
#: pictures are the PNGs beside it whose names start with its stem.  The
#: applications' reports are listed from ``applications/`` as found.
REPORTS = (
    ("performance.md", "Performance", "bind and deform speed and memory of every deformer, the speed targets beside "
     "this machine's roofline, and a log-log plot of bind and re-pose time."),
    ("comparison.md", "Lattice back-ends compared",
     "every registered back-end fitted to the same bend, twist and bump: error against control count, locality, "
     "Jacobians and folds, boundary continuity, cost."),
    ("continuity.md", "Continuity at the lattice boundary",
     "position and derivative jumps at the region boundary for every back-end, outside policy and frozen layers."),
    ("overlap.md", "Overlapping lattices",
     "two overlapping lattices blended by composition, added or normalised displacements; seams."),
    ("resolution.md", "Surface resolution",
     "adaptive crack-free refinement against uniform subdivision: vertices needed for a chordal tolerance."),
)
#: Named subsets of `SCRIPTS` for `main` (``run_all.main(["gallery"])``); "gallery" also draws the demo pictures.
GROUPS = {
    "gallery": tuple(name for name in SCRIPTS if name.endswith("_gallery")),
    "applications": tuple(name for name in SCRIPTS if name.startswith(APPLICATION_PREFIX)),
    "analysis": ("continuity", "overlap", "resolution"),
    "comparison": ("compare_backends",),
    "benchmark": ("benchmark",),
}
CAPTIONS = {
    "bunny_skinning.png": ("Linear blend skinning: a spine and a head bone inside the bunny, drawn over the bunny "
                           "cut open at the bones' plane; the head bone turns and leans, and the upper head and "
                           "ears follow, blended over the bones' joint."),
    "bunny_bernstein_bend.png": "Sederberg-Parry Bernstein lattice (5x4x4) whose net is bent: the bunny bends with it.",
    "bunny_bspline_local.png": "Cubic B-spline lattice (7x7x6) with a local edit around the head: only nearby vertices move.",
    "barr_deformations.png": "Barr's taper, twist, bounded bend and their compound on a bar.",
    "extended_edited_bunny.png": "Extended FFD: a lattice bent before binding, then posed.",
    "extended_cylinder_twist.png": "Extended FFD: a cylindrical lattice of Bezier wedges, twisted and bulged.",
    "catmull_clark_cow.png": "Catmull-Clark subdivision lattice (MacCracken & Joy) of branching topology fitted to "
                             "the cow: the head's cells raised, the hind legs' swung back; the legs are separate branches.",
    "bunny_wrap.png": "Wrap: the bunny bound to its own 500-face control mesh (quadric edge collapse); turning the "
                      "head of the control mesh turns the dense skin with it.",
    "wires_bunny.png": ("Wires (Singh & Fiume 1998): a wire along the bunny's flank pulled out, varying the radius r, "
                        "the radial scale s, the tangent rotation (0 and 1, tilted wire) and a domain curve below it "
                        "that bounds the region on its side (smooth edge)."),
    "tetrahedral_bunny.png": "Tetrahedral lattice: a tet cage that follows the bunny (pytetwild), twisted and leaning.",
    "tetrahedral_bunny_quadratic.png": "The same cage and twist with Bernstein-Bezier tets of degree 2 (edge control points shared).",
    "dirichlet_bunny.png": "Dirichlet FFD (Farin cubic) over 120 scattered control points: an ear tip and the tail "
                           "moved; their natural-neighbour regions in yellow.",
    "bunny_rbf_pose.png": "RBF morphing (Gaussian kernel, affine term): 36 controls on the bunny and its box "
                          "corners; the head's controls are lifted and turned, the rest held, and the surface "
                          "interpolates them.",
    "bunny_cage_coordinates.png": "A box cage pulled up at the head end, the bunny following by mean value "
                                  "coordinates (closed form, smooth, defined everywhere, not always positive) and "
                                  "by harmonic coordinates (finite elements on a tet mesh: non-negative and local, "
                                  "inside the cage only). On a convex cage the two nearly agree.",
}


#: How the index names each run's mode.
MODES = {"full": "full", "quick": "quick (small sizes)", "smoke": "smoke (the smallest sizes, the test suite's)"}


def output_of(name: str, research: Path) -> Path:
    """Where script ``name`` writes (`OUTPUTS`, ``applications/`` or ``gallery/``)."""
    if name in OUTPUTS:
        return research / OUTPUTS[name]
    return research / ("applications" if name.startswith(APPLICATION_PREFIX) else "gallery")


def selected(names) -> tuple[bool, list[str]]:
    """``(demo, scripts)`` for the group, ``"demo"`` or script names given (none: everything), in `SCRIPTS` order."""
    if not names:
        return True, list(SCRIPTS)
    chosen = set()
    for name in names:
        if name in GROUPS:
            chosen.update(GROUPS[name])
        elif name in SCRIPTS or name == "demo":
            chosen.add(name)
        else:
            from lattices.errors import UnknownNameError

            raise UnknownNameError(f"`names` must be groups ({', '.join(GROUPS)}), 'demo' or scripts "
                                   f"({', '.join(SCRIPTS)}); got {name!r}")
    return "gallery" in names or "demo" in chosen, [name for name in SCRIPTS if name in chosen]


def _title(report: Path) -> str:
    """The first Markdown heading of ``report`` (its file name when it has none)."""
    for line in report.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return report.stem.replace("_", " ")


def write_index(research: Path, record=()) -> Path:
    """``research/README.md``: the reports, the applications found, every picture in the gallery and ``record``
    (Markdown lines on the run, see `run_record`)."""
    lines = ["# Research reports", "", "Regenerated by `python experiments/run_all.py` (or `lattices research`).", ""]
    for name, title, description in REPORTS:
        pictures = sorted(research.glob(f"{Path(name).stem}_*.png"))
        shown = "".join(f" [{p.stem}]({p.name})" for p in pictures)
        lines.append(f"* [{title}]({name}) -- {description}" + (f" Pictures:{shown}." if shown else ""))
    applications = sorted((research / "applications").glob("*.md"))
    if applications:
        lines += ["", "## Applications", ""]
        lines += [f"* [{_title(report)}](applications/{report.name})" for report in applications]
    lines += ["", "## Gallery", ""]
    for picture in sorted((research / "gallery").glob("*.png")):
        caption = CAPTIONS.get(picture.name, picture.stem.replace("_", " "))
        lines += [f"### {picture.stem}", "", caption, "", f"![{picture.stem}](gallery/{picture.name})", ""]
    lines += list(record)
    path = research / "README.md"
    path.write_text("\n".join(lines))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAMES",
                        help=f"run only these: groups ({', '.join(GROUPS)}), 'demo' or scripts "
                             f"({', '.join(SCRIPTS)}); default all")
    parser.add_argument("--quick", action="store_true", help="small sizes and quick pictures")
    parser.add_argument("--smoke", action="store_true",
                        help="smaller than --quick: the least that runs every step of every script (what the "
                             "test suite runs); written where --quick writes")
    parser.add_argument("--research", type=Path, default=None,
                        help="the reports folder (default: research/; with --quick ./lattices-research-quick/, "
                             "so that quick runs never overwrite the checked-in reports)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    from lattices.cli import research_path

    from lattices.errors import UnknownNameError

    try:
        demo, scripts = selected(args.names)
    except UnknownNameError as error:
        parser.error(str(error))
    if args.research is None:
        args.research = research_path("", args.quick)
    print(f"writing reports to {args.research.resolve()}")
    from lattices import cli

    seconds = {}
    if demo:
        # The full bunny in quick mode too (binding it takes milliseconds): the pictures keep their captioned names.
        started = time.perf_counter()
        cli.demo(args.research / "gallery", "bunny", runs=1 if args.quick else 5)
        seconds["demo"] = time.perf_counter() - started
    for name in scripts:
        options = (["--smoke"] if args.smoke else ["--quick"] if args.quick else []) + [
            "--out", str(output_of(name, args.research))]
        print(f"-- {name} {' '.join(options)}", flush=True)
        started = time.perf_counter()
        importlib.import_module(name).main(options)
        seconds[name] = time.perf_counter() - started
        print(f"-- {name} done in {seconds[name]:.1f} s", flush=True)
    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    print(f"wrote {write_index(args.research, run_record(mode, seconds))}")
    return 0


def run_record(mode: str, seconds: dict) -> list[str]:
    """Markdown lines on the run that wrote the index: mode, versions, when, and each script's wall time."""
    import platform

    import numpy as np

    import lattices as lt

    timings = ", ".join(f"{name} {value:.0f} s" for name, value in seconds.items()) or "none"
    return ["## What the last run ran on", "",
            f"* lattices {lt.__version__}, numpy {np.__version__}, Python {platform.python_version()} on "
            f"{platform.system()} {platform.machine()}",
            f"* mode: {MODES[mode]}; written "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
            f"* scripts and wall times: {timings}", ""]


if __name__ == "__main__":
    sys.exit(main())
