"""The ``lattices`` command line.

``lattices --version``  the installed version.
``lattices demo``       deform a model (a bundled name, ``--model cow``, or a mesh
                        file path) with a bent Bernstein lattice and a locally
                        edited B-spline lattice, write before/after PNGs to
                        ``./lattices-demo/`` (or ``--out DIR``) and print
                        bind/deform times.
``lattices research``   regenerate every report and picture in ``research/``
                        (runs ``experiments/run_all.py`` of the source checkout;
                        an installed copy says in one line that it needs one);
                        ``--quick`` writes to ``./lattices-research-quick/``
                        instead, never over the checked-in reports;
                        ``--smoke`` is smaller still (the test suite's size).
``lattices backends``   list the registered lattice back-ends.
``lattices apply RIG MESH -o OUT``
                        deform a mesh file (or bundled model) by a rig file
                        (`lattices.rig`), writing a mesh with the same faces,
                        cells and data; a progress bar on long binds unless
                        ``--quiet``.  MESH and OUT may be any format
                        `lattices.load_mesh` reads (surface formats, every
                        meshio format such as ``.vtu`` and ``.msh``, OpenFOAM
                        ``points``).
``lattices render MESH [RIG] -o PNG``
                        a picture of a mesh, or of it before and after a rig
                        (with the net of every lattice of the stack).
``lattices info FILE``  what a mesh, rig (``.json``), binding (``.npz``) or
                        PyGeM (``.prm``) file holds.
``lattices convert IN.prm OUT.json``
                        a PyGeM FFD parameter file as a rig.
``lattices edit MESH [RIG]``
                        drag the control points in a window (`lattices.viz.edit`);
                        the rig is saved on exit.  In a stack, the lattices
                        (and other deformers with control points) are
                        dragged and the analytic deformers kept.  Without a
                        display (`display_problem`) it says so and writes
                        nothing.

Each command is a function ``_command_<name>(args)`` registered in
`COMMANDS` with its argument parser; errors in the user's input (missing or
malformed files, unsupported formats) print one line on stderr and exit with
status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

# numpy and the library are imported inside the commands: `lattices --help` and `--version` load neither.
if TYPE_CHECKING:
    import numpy as np

__all__ = ["main", "demo", "bend_controls", "load_model", "research_path", "display_problem", "pose_summary",
           "DEMO_OUT", "QUICK_RESEARCH_OUT"]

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
    import numpy as np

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


def load_model(model: str, name: str = "--model"):
    """A bundled model by name (`lattices.data.names`) or a mesh file by path; returns (Mesh, label).

    A file may be in any format `lattices.load_mesh` reads (`lattices.geometry.mesh.mesh_format`).
    """
    from lattices import data
    from lattices.errors import UnknownNameError
    from lattices.geometry.mesh import check_mesh_path, load_mesh, mesh_format

    if model in data.names():
        return data.load(model), model
    if mesh_format(model) is None:
        raise UnknownNameError(f"`{name}` must be a bundled model ({', '.join(data.names())}) or a mesh file "
                               f"(a surface, meshio or OpenFOAM points file); got {model!r}")
    check_mesh_path(model, name)
    return load_mesh(model), Path(model).stem


def demo(out: Path, model: str = "bunny", runs: int = 5) -> list[Path]:
    """Run the demo on ``model`` (a bundled name or a mesh file), writing PNGs into ``out``; returns them."""
    import numpy as np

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

    from lattices.errors import LatticesError

    root = Path(__file__).resolve().parent.parent
    script = root / "experiments" / "run_all.py"
    # An installed wheel carries the library and its models, not the experiment scripts.
    if not (script.is_file() and (root / "pyproject.toml").is_file()):
        raise LatticesError(f"needs a source checkout (experiments/run_all.py beside the package); this copy is "
                            f"installed in {root}: clone the repository and `pip install -e .` there")
    spec = importlib.util.spec_from_file_location("run_all", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    options = (["--smoke"] if args.smoke else ["--quick"] if args.quick else []) + list(args.names)
    out = args.out if args.out is not None else (QUICK_RESEARCH_OUT if args.quick or args.smoke else None)
    if out is not None:
        options += ["--research", str(out)]
    return module.main(options)


def _command_backends(args) -> int:
    import lattices as lt

    for name, cls in lt.available_backends().items():
        print(f"{name:16s} lattices.{cls.__name__}")
    return 0


def _load_rig(path):
    from lattices import rig
    from lattices.errors import InputError

    path = Path(path)
    if path.suffix.lower() == ".prm":
        lattice, pose = rig.read_pygem_prm(path)
        return [lattice], [pose]
    if path.suffix.lower() != ".json":
        raise InputError(f"`RIG` must be a rig file (.json) or a PyGeM parameter file (.prm), got {str(path)!r}")
    return rig.load(path)


def _command_apply(args) -> int:
    from lattices.core import deform_chunked
    from lattices.errors import InputError
    from lattices.geometry.mesh import check_mesh_path, save_mesh

    out = Path(args.out)
    check_mesh_path(out, "-o", write=True)          # before the work: a folder or a bad suffix is refused at once
    deformers, poses = _load_rig(args.rig)
    mesh, label = load_model(args.mesh, "MESH")
    points = mesh.vertices
    for i, (deformer, pose) in enumerate(zip(deformers, poses)):
        points = deform_chunked(deformer, points, pose, label=None if args.quiet else
                                f"{type(deformer).__name__} ({i + 1}/{len(deformers)})")
    try:
        save_mesh(out, mesh.with_vertices(points))
    except InputError as exc:
        raise InputError(f"the deformed mesh was not written to {str(out)!r}: {exc}") from None
    if not args.quiet:
        print(f"wrote {out} ({mesh.n_vertices} vertices, {mesh.n_faces} faces, {len(deformers)} deformer(s))")
    return 0


def _command_render(args) -> int:
    from lattices import rig, viz
    from lattices.errors import InputError

    out = Path(args.out)
    if out.suffix.lower() != ".png" or out.is_dir() or not out.resolve().parent.is_dir():
        raise InputError(f"`-o` must be a .png file in an existing folder, got {str(out)!r}")
    mesh, label = load_model(args.mesh, "MESH")
    if args.rig is None:
        viz.render(out, mesh, title=label)
    else:
        deformers, poses = _load_rig(args.rig)
        moved = rig.apply(deformers, poses, mesh)
        viz.before_after(out, mesh, moved, deformers, poses, title=f"{label}: {Path(args.rig).name}")
    print(f"wrote {out}")
    return 0


def _format_value(value) -> str:
    """A pose value in one short line: numbers to 6 digits, big arrays by their shape."""
    import numpy as np

    if isinstance(value, dict):
        return ", ".join(f"{key}={_format_value(item)}" for key, item in value.items())
    if isinstance(value, (list, tuple)):
        return "[" + "; ".join(_format_value(item) for item in value) + "]"
    if hasattr(value, "control_points"):                       # a curve
        return f"{type(value).__name__} of {len(value.control_points)} points"
    array = np.asarray(value) if isinstance(value, (np.ndarray, float, int, np.number)) else None
    if array is None or array.dtype.kind not in "biuf":
        return repr(value)
    if array.size > 12:
        return f"array of shape {array.shape}"
    if array.ndim == 0:
        return f"{float(array):.6g}" if array.dtype.kind == "f" else str(array.item())
    return np.array2string(array, precision=6, separator=", ", max_line_width=10_000).replace("\n", "")


def pose_summary(deformer, pose) -> str:
    """What a rig's pose does, in one line: ``"3 of 27 controls moved"`` or its parameters (``"pose rate=2.5"``).

    Controls are compared with the rest pose whatever form the pose was
    written in (an ``$array``, a plain nested list, curves); a pose of
    parameters (analytic deformers) is shown as ``name=value`` pairs, and
    the other parameters of a pose with points (a wire's ``strength``) after
    the count.
    """
    import numpy as np

    from lattices import viz
    from lattices.errors import InputError

    try:
        points, _ = viz.handles_of(deformer, pose)
        rest, _ = viz.handles_of(deformer, deformer.rest)
    except InputError:
        return f"pose {_format_value(deformer.check_pose(pose))}"
    if points.shape != rest.shape:
        return f"{len(points)} controls (the rest pose has {len(rest)})"
    text = f"{int(np.any(points != rest, axis=-1).sum())} of {len(rest)} controls moved"
    if isinstance(pose, dict):
        others = {key: value for key, value in pose.items() if key != "curve"}
        if others:
            text += f", {_format_value(others)}"
    return text


def _command_info(args) -> int:
    import numpy as np

    import lattices as lt
    from lattices.errors import InputError
    from lattices.geometry.mesh import mesh_format

    path = Path(args.file)
    suffix = path.suffix.lower()
    if suffix in (".json", ".prm"):
        deformers, poses = _load_rig(path)
        print(f"rig {path}: {len(deformers)} deformer(s), applied in order")
        for i, (deformer, pose) in enumerate(zip(deformers, poses)):
            print(f"  [{i}] {deformer!r}: {pose_summary(deformer, pose)}")
    elif suffix == ".npz":
        binding = lt.Binding.load(path)
        print(f"binding {path}: {binding!r}, {binding.nbytes} bytes")
    elif mesh_format(path) is not None or str(args.file) in lt.data.names():
        mesh, label = load_model(str(args.file), "FILE")
        low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        print(f"mesh {label}: {mesh.n_vertices} vertices, {mesh.n_faces} faces, box "
              f"{np.round(low, 6).tolist()} to {np.round(high, 6).tolist()}")
        if mesh.cells:
            print("  cells: " + ", ".join(f"{len(data)} {kind}" for kind, data in mesh.cells))
        if mesh.point_data:
            print("  point data: " + ", ".join(f"{name} {data.shape}" for name, data in mesh.point_data.items()))
        if mesh.cell_data:
            print("  cell data: " + ", ".join(mesh.cell_data))
    else:
        raise InputError(f"`FILE` must be a mesh (a surface, meshio or OpenFOAM points file), rig (.json), binding "
                         f"(.npz) or PyGeM (.prm) file, got {str(path)!r}")
    return 0


def _command_convert(args) -> int:
    from lattices import rig
    from lattices.errors import InputError

    source, target = Path(args.source), Path(args.target)
    if source.suffix.lower() != ".prm" or target.suffix.lower() != ".json":
        raise InputError(f"convert reads a PyGeM .prm file and writes a rig .json, got {str(source)!r} -> "
                         f"{str(target)!r}")
    lattice, pose = rig.read_pygem_prm(source)
    rig.save(target, lattice, pose)
    print(f"wrote {target} ({lattice!r})")
    return 0


def display_problem(environ=None, platform: str | None = None) -> str | None:
    """Why no window can open here, or None when one can.

    A Linux session needs ``DISPLAY`` (X11) or ``WAYLAND_DISPLAY``; pyvista's
    off-screen mode (``PYVISTA_OFF_SCREEN=true``) opens no window anywhere.
    Other platforms are assumed to have a desktop.  Both inputs default to
    this process's (`os.environ`, `sys.platform`); tests pass their own.
    """
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if environ.get("PYVISTA_OFF_SCREEN", "false").lower() == "true":
        return "pyvista is in off-screen mode (PYVISTA_OFF_SCREEN=true): no window can open"
    if platform.startswith("linux") and not (environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")):
        return ("no display to open the editor's window on (neither DISPLAY nor WAYLAND_DISPLAY is set); "
                "run it in a desktop session or over ssh -X")
    return None


def _command_edit(args) -> int:
    import lattices as lt
    from lattices import viz
    from lattices.errors import LatticesError

    if not args.off_screen:
        # Before anything is loaded or built: without a window the editor would save the unedited rig.
        problem = display_problem()
        if problem is not None:
            raise LatticesError(problem)
    mesh, label = load_model(args.mesh, "MESH")
    if args.rig is not None:
        deformers, poses = _load_rig(args.rig)
    else:
        deformer = lt.Parallelepiped.around(mesh.vertices, shape=(4, 4, 4))
        deformers, poses = [deformer], [deformer.rest.copy()]
    out = Path(args.out) if args.out is not None else (
        Path(args.rig).with_suffix(".json") if args.rig is not None else Path(f"{label}_rig.json"))
    editor = viz.edit(deformers, mesh, poses, rig_path=out, off_screen=args.off_screen)
    if not args.off_screen:
        editor.show()
    editor.close()
    kept = len(deformers) - len(editor.editable)
    print(f"wrote {out} ({len(deformers)} deformer(s), edited {', '.join(f'[{i}]' for i in editor.editable)}"
          f"{f'; {kept} driven by parameters kept as they were' if kept else ''})")
    return 0


def _demo_arguments(parser):
    parser.add_argument("--out", type=Path, default=None,
                        help=f"folder for the PNGs (default: ./{DEMO_OUT}/)")
    parser.add_argument("--model", default="bunny",
                        help="a bundled model name (see lattices.data.names()) or a mesh file path")
    parser.add_argument("--runs", type=int, default=5, help="timing runs (medians are printed)")


def _research_arguments(parser):
    parser.add_argument("names", nargs="*", metavar="NAMES",
                        help="experiment scripts to run (default: all of experiments/run_all.py SCRIPTS)")
    parser.add_argument("--quick", action="store_true",
                        help=f"small sizes and quick pictures, written to ./{QUICK_RESEARCH_OUT}/ unless --out")
    parser.add_argument("--smoke", action="store_true",
                        help="smaller than --quick: the least that runs every step (the test suite's size); "
                             "written where --quick writes")
    parser.add_argument("--out", type=Path, default=None, help="the reports folder (default: research/)")


def _apply_arguments(parser):
    parser.add_argument("rig", metavar="RIG", help="a rig file (.json) or a PyGeM parameter file (.prm)")
    parser.add_argument("mesh", metavar="MESH", help="a mesh file or a bundled model name")
    parser.add_argument("-o", "--out", required=True, metavar="OUT", help="the deformed mesh file to write")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")


def _render_arguments(parser):
    parser.add_argument("mesh", metavar="MESH", help="a mesh file or a bundled model name")
    parser.add_argument("rig", metavar="RIG", nargs="?", default=None, help="a rig: draw before and after")
    parser.add_argument("-o", "--out", required=True, metavar="PNG", help="the picture to write")


def _info_arguments(parser):
    parser.add_argument("file", metavar="MESH|RIG|BINDING", help="a mesh, rig (.json), binding (.npz) or .prm file")


def _convert_arguments(parser):
    parser.add_argument("source", metavar="IN.prm", help="a PyGeM FFD parameter file")
    parser.add_argument("target", metavar="OUT.json", help="the rig file to write")


def _edit_arguments(parser):
    parser.add_argument("mesh", metavar="MESH", help="a mesh file or a bundled model name")
    parser.add_argument("rig", metavar="RIG", nargs="?", default=None,
                        help="the rig to edit (default: a 4x4x4 Bernstein lattice around the mesh)")
    parser.add_argument("-o", "--out", default=None, help="where the rig is saved on exit (default: RIG, or "
                                                          "./<mesh>_rig.json)")
    parser.add_argument("--off-screen", action="store_true", help=argparse.SUPPRESS)


#: name -> (help, function adding the arguments, function running the command)
COMMANDS = {
    "demo": ("deform a model and write before/after pictures", _demo_arguments, _command_demo),
    "research": ("regenerate the reports and pictures in research/", _research_arguments, _command_research),
    "backends": ("list the registered lattice back-ends", lambda parser: None, _command_backends),
    "apply": ("deform a mesh file by a rig", _apply_arguments, _command_apply),
    "render": ("a picture of a mesh, before and after a rig", _render_arguments, _command_render),
    "info": ("what a mesh, rig, binding or .prm file holds", _info_arguments, _command_info),
    "convert": ("a PyGeM .prm file as a rig", _convert_arguments, _command_convert),
    "edit": ("drag control points in a window; the rig is saved on exit", _edit_arguments, _command_edit),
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
    args = parser().parse_args(argv)         # --help and --version exit here, having imported nothing of the library
    from lattices.errors import LatticesError

    try:
        return COMMANDS[args.command][2](args)
    except LatticesError as exc:
        print(f"lattices {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:                 # unreadable or unwritable files
        print(f"lattices {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())
