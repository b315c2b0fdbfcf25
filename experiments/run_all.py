"""Regenerate everything in ``research/``: pictures, benchmark report and the index.

Runs the demo pictures, every gallery script and the benchmark, then writes
``research/README.md``, an index of the reports with the pictures inline.

Usage::

    python experiments/run_all.py            # everything (the full benchmark takes several minutes)
    python experiments/run_all.py --quick    # small sizes, quick pictures, into ./lattices-research-quick/
    python experiments/run_all.py gallery applications   # named groups (see GROUPS) or scripts only

The index is rewritten after every run and lists every report found in the
research folder, so a partial run keeps the links to the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

#: The experiment scripts run, in order.
SCRIPTS = ("analytic_gallery", "extended_gallery", "tetrahedral_gallery", "wire_gallery", "wrap_gallery",
           "dirichlet_gallery", "skinning_gallery",
           "app_face", "app_wrinkles", "app_flexible_skeleton", "app_wrap_skinning", "app_stitching",
           "compare_backends", "benchmark")
#: Scripts that write one report file (relative to the research folder) instead of into a folder.
REPORTS = {"benchmark": "performance.md", "compare_backends": "comparison.md"}
#: The folder of each script's pictures and reports when it writes no single report: applications or gallery.
APPLICATION_PREFIX = "app_"
#: Named subsets of `SCRIPTS`; "gallery" also draws the demo pictures.
GROUPS = {
    "gallery": tuple(name for name in SCRIPTS if name.endswith("_gallery")),
    "applications": tuple(name for name in SCRIPTS if name.startswith(APPLICATION_PREFIX)),
    "comparison": ("compare_backends",),
    "benchmark": ("benchmark",),
}
CAPTIONS = {
    "bunny_skinning.png": ("Linear blend skinning: a spine and a head bone inside the bunny; the head bone turns "
                           "and leans, and the upper head and ears follow, blended over the bones' joint."),
    "bunny_bernstein_bend.png": "Sederberg-Parry Bernstein lattice (5x4x4) whose net is bent: the bunny bends with it.",
    "bunny_bspline_local.png": "Cubic B-spline lattice (7x7x6) with a local edit around the head: only nearby vertices move.",
    "barr_deformations.png": "Barr's taper, twist, bounded bend and their compound on a bar.",
    "extended_edited_bunny.png": "Extended FFD: a lattice bent before binding, then posed.",
    "extended_cylinder_twist.png": "Extended FFD: a cylindrical lattice of Bezier wedges, twisted and bulged.",
    "bunny_wrap.png": "Wrap: the bunny bound to its own 500-face control mesh (quadric edge collapse); turning the "
                      "head of the control mesh turns the dense skin with it.",
    "wires_bunny.png": ("Wires (Singh & Fiume 1998): a wire along the bunny's flank pulled out, varying the radius r, "
                        "the radial scale s, the tangent rotation (0 and 1, tilted wire) and a domain curve below it "
                        "that bounds the region on its side (smooth edge)."),
    "tetrahedral_bunny.png": "Tetrahedral lattice: a tet cage that follows the bunny (pytetwild), twisted and leaning.",
    "tetrahedral_bunny_quadratic.png": "The same cage and twist with Bernstein-Bezier tets of degree 2 (edge control points shared).",
    "dirichlet_bunny.png": "Dirichlet FFD (Farin cubic) over 120 scattered control points: an ear tip and the tail "
                           "moved; their natural-neighbour regions in yellow.",
}


def output_of(name: str, research: Path) -> Path:
    """Where script ``name`` writes: its report file, ``applications/`` or ``gallery/``."""
    if name in REPORTS:
        return research / REPORTS[name]
    return research / ("applications" if name.startswith(APPLICATION_PREFIX) else "gallery")


def selected(names) -> tuple[bool, list[str]]:
    """``(demo, scripts)`` for the group or script names given (none: everything), in `SCRIPTS` order."""
    if not names:
        return True, list(SCRIPTS)
    chosen = set()
    for name in names:
        if name in GROUPS:
            chosen.update(GROUPS[name])
        elif name in SCRIPTS:
            chosen.add(name)
        else:
            from lattices.errors import UnknownNameError

            raise UnknownNameError(f"`names` must be groups ({', '.join(GROUPS)}) or scripts "
                                   f"({', '.join(SCRIPTS)}); got {name!r}")
    return "gallery" in names, [name for name in SCRIPTS if name in chosen]


def _title(report: Path) -> str:
    """The first Markdown heading of ``report`` (its file name when it has none)."""
    for line in report.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return report.stem.replace("_", " ")


def write_index(research: Path) -> Path:
    """``research/README.md``: every report found in ``research`` and every picture in the gallery."""
    lines = ["# Research reports", "", "Regenerated by `python experiments/run_all.py` (or `lattices research`).", ""]
    reports = sorted(p for p in research.glob("*.md") if p.name != "README.md")
    for report in reports:
        lines.append(f"* [{_title(report)}]({report.name})")
    applications = sorted((research / "applications").glob("*.md"))
    if applications:
        lines += ["", "## Applications", ""]
        lines += [f"* [{_title(report)}](applications/{report.name})" for report in applications]
    lines += ["", "## Gallery", ""]
    for picture in sorted((research / "gallery").glob("*.png")):
        caption = CAPTIONS.get(picture.name, picture.stem.replace("_", " "))
        lines += [f"### {picture.stem}", "", caption, "", f"![{picture.stem}](gallery/{picture.name})", ""]
    path = research / "README.md"
    path.write_text("\n".join(lines))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"groups ({', '.join(GROUPS)}) or scripts to run (default: all)")
    parser.add_argument("--quick", action="store_true", help="small sizes and quick pictures")
    parser.add_argument("--research", type=Path, default=None,
                        help="the reports folder (default: research/; with --quick ./lattices-research-quick/, "
                             "so that quick runs never overwrite the checked-in reports)")
    args = parser.parse_args(argv)
    from lattices.cli import research_path

    demo, scripts = selected(args.names)
    if args.research is None:
        args.research = research_path("", args.quick)
    print(f"writing reports to {args.research.resolve()}")
    from lattices import cli

    if demo:
        cli.demo(args.research / "gallery", "bunny_coarse" if args.quick else "bunny", runs=1 if args.quick else 5)
    for name in scripts:
        options = (["--quick"] if args.quick else []) + ["--out", str(output_of(name, args.research))]
        print(f"-- {name} {' '.join(options)}", flush=True)
        importlib.import_module(name).main(options)
    print(f"wrote {write_index(args.research)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
