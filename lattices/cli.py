"""The ``lattices`` command line.

``lattices --version``  the installed version.
``lattices demo``       deform a model (a bundled name, ``--model cow``, or a mesh
                        file path) with a bent Bernstein lattice and a locally
                        edited B-spline lattice, write before/after PNGs to
                        ``./lattices-demo/`` (or ``--out DIR``) and print
                        bind/deform times.
``lattices research``   regenerate every report and picture in ``research/``
                        (runs ``experiments/run_all.py`` of the source checkout);
                        ``--quick`` writes to ``./lattices-research-quick/``
                        instead, never over the checked-in reports.
``lattices backends``   list the registered lattice back-ends.

Each command is a function ``_command_<name>(args)`` registered in
`COMMANDS` with its argument parser; errors in the user's input print one
line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["main", "demo", "bend_controls", "load_model", "research_path", "DEMO_OUT", "QUICK_RESEARCH_OUT"]

#: Where `lattices demo` writes unless given ``--out`` (relative to the current directory).
DEMO_OUT = Path("lattices-demo")
#: Where `lattices research --quick` writes unless given ``--out``.
QUICK_RESEARCH_OUT = Path("lattices-research-quick")


def research_path(relative: str | Path = "", quick: bool = False) -> Path:
    """Default output of the research scripts: ``research/<relative>`` of the checkout,
    or ``./lattices-research-quick/<relative>`` for quick runs (never the checked-in reports)."""
    root = QUICK_RESEARCH_OUT if quick else Path(__file__).resolve().parent.parent / "research"
    return root / relative


def bend_controls(points: np.ndarray, along: int, toward: int, angle: float) -> np.ndarray:
    """Bend a control net: the coordinate ``along`` becomes an arc of total ``angle``.

    Points at the low end of ``along`` stay put; the net curls towards
    ``toward`` about the remaining axis, each layer keeping its distance from the
    centre line (a circular bend of the whole net).
    """
    low, high = points[:, along].min(), points[:, along].max()
    length = high - low
    radius = length / angle
    center = 0.5 * (points[:, toward].min() + points[:, toward].max())
    theta = (points[:, along] - low) / length * angle
    offset = points[:, toward] - center
    bent = np.array(points, dtype=np.float64)
    bent[:, along] = low + (radius - offset) * np.sin(theta)
    bent[:, toward] = center + radius - (radius - offset) * np.cos(theta)
    return bent


def load_model(model: str):
    """A bundled model by name (`lattices.data.names`) or a mesh file by path; returns (Mesh, label)."""
    from lattices import data
    from lattices.errors import InputError, UnknownNameError
    from lattices.geometry.mesh import MESH_FORMATS, load_mesh

    if model in data.names():
        return data.load(model), model
    path = Path(model)
    if path.suffix.lower() in MESH_FORMATS:
        if not path.is_file():
            raise InputError(f"`--model` names a mesh file that does not exist: {model!r}")
        return load_mesh(path), path.stem
    raise UnknownNameError(f"`--model` must be a bundled model ({', '.join(data.names())}) or a mesh file "
                           f"({', '.join(MESH_FORMATS)}); got {model!r}")


def demo(out: Path, model: str = "bunny", runs: int = 5) -> list[Path]:
    """Run the demo on ``model`` (a bundled name or a mesh file), writing PNGs into ``out``; returns them."""
    import lattices as lt
    from lattices import viz
    from lattices.timing import median_time

    mesh, label = load_model(model)
    out = Path(out)
    vertices = mesh.vertices
    print(f"model {label!r}: {mesh.n_vertices} vertices, {mesh.n_faces} faces; pictures go to {out.resolve()}")
    written = []

    bernstein = lt.Parallelepiped.around(vertices, shape=(5, 4, 4))
    bent = bend_controls(bernstein.rest, along=0, toward=1, angle=1.4)
    bernstein.deform(bernstein.bind(vertices[:8]), bent)      # load the compiled kernels before timing
    bind_ms, binding = median_time(lambda: bernstein.bind(vertices), runs)
    deform_ms, moved = median_time(lambda: bernstein.deform(binding, bent), runs)
    print(f"bernstein 5x4x4 bend      bind {bind_ms:8.2f} ms   deform {deform_ms:8.2f} ms")
    written.append(viz.before_after(out / f"{label}_bernstein_bend.png", mesh, moved, bernstein, bent,
                                    title="Bernstein 5x4x4, bent net"))

    bspline = lt.Parallelepiped.around(vertices, shape=(7, 7, 6), basis="bspline", degree=3)
    pose = bspline.rest.copy()
    grid = bspline.grid(pose)
    size = vertices.max(axis=0) - vertices.min(axis=0)
    # Pull up and stretch the layers around the head: a local edit.
    grid[1:3, 4:6, 1:5, 1] += 0.2 * size[1]
    grid[0:2, 4:6, 1:5, 0] -= 0.12 * size[0]
    bspline.deform(bspline.bind(vertices[:8]), pose)
    bind_ms, binding = median_time(lambda: bspline.bind(vertices), runs)
    deform_ms, moved = median_time(lambda: bspline.deform(binding, pose), runs)
    changed = np.linalg.norm(moved - vertices, axis=1) > 1e-9 * size.max()
    edited = np.flatnonzero(np.any(pose != bspline.rest, axis=1))
    print(f"cubic B-spline 7x7x6 edit bind {bind_ms:8.2f} ms   deform {deform_ms:8.2f} ms")
    print(f"  {edited.size} of {bspline.n_controls} controls edited: {changed.mean():.0%} of the vertices moved, "
          f"the other {1 - changed.mean():.0%} lie outside their support and stay exactly put")
    written.append(viz.before_after(out / f"{label}_bspline_local.png", mesh, moved, bspline, pose,
                                    title="cubic B-spline 7x7x6, local edit"))
    for path in written:
        print(f"wrote {path}")
    return written


def _command_demo(args) -> int:
    demo(args.out if args.out is not None else DEMO_OUT, args.model, max(1, args.runs))
    return 0


def _command_research(args) -> int:
    import importlib.util

    script = Path(__file__).resolve().parent.parent / "experiments" / "run_all.py"
    if not script.is_file():
        raise SystemExit(f"lattices research needs the source checkout: {script} is missing")
    spec = importlib.util.spec_from_file_location("run_all", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    options = ["--quick"] if args.quick else []
    out = args.out if args.out is not None else (QUICK_RESEARCH_OUT if args.quick else None)
    if out is not None:
        options += ["--research", str(out)]
    return module.main(options)


def _command_backends(args) -> int:
    import lattices as lt

    for name, cls in lt.backends().items():
        print(f"{name:16s} lattices.{cls.__name__}")
    return 0


def _demo_arguments(parser):
    parser.add_argument("--out", type=Path, default=None,
                        help=f"folder for the PNGs (default: ./{DEMO_OUT}/)")
    parser.add_argument("--model", default="bunny",
                        help="a bundled model name (see lattices.data.names()) or a mesh file path")
    parser.add_argument("--runs", type=int, default=5, help="timing runs (medians are printed)")


def _research_arguments(parser):
    parser.add_argument("--quick", action="store_true",
                        help=f"small sizes and quick pictures, written to ./{QUICK_RESEARCH_OUT}/ unless --out")
    parser.add_argument("--out", type=Path, default=None, help="the reports folder (default: research/)")


#: name -> (help, function adding the arguments, function running the command)
COMMANDS = {
    "demo": ("deform a model and write before/after pictures", _demo_arguments, _command_demo),
    "research": ("regenerate the reports and pictures in research/", _research_arguments, _command_research),
    "backends": ("list the registered lattice back-ends", lambda parser: None, _command_backends),
}


def parser() -> argparse.ArgumentParser:
    """The argument parser of every command."""
    from lattices import __version__

    top = argparse.ArgumentParser(prog="lattices", description="Spatial deformations: FFD lattices and friends.")
    top.add_argument("--version", action="version", version=f"lattices {__version__}")
    commands = top.add_subparsers(dest="command", required=True)
    for name, (help_text, add_arguments, _) in COMMANDS.items():
        add_arguments(commands.add_parser(name, help=help_text))
    return top


def main(argv=None) -> int:
    from lattices.errors import LatticesError

    args = parser().parse_args(argv)
    try:
        return COMMANDS[args.command][2](args)
    except LatticesError as exc:
        print(f"lattices {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
