"""What the application scripts (``experiments/app_*.py``) share.

The command line (``--quick``, ``--out``, ``--seed``), the record of what a
run ran on (versions, parameters, seed), the Markdown report, the signed
volume of a closed mesh and a closed tube model along x.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402

#: Where the application reports and pictures go.
APPLICATIONS = ROOT / "research" / "applications"


def arguments(doc: str, argv=None) -> argparse.Namespace:
    """``--quick``, ``--smoke`` (implies ``--quick``), ``--out`` (default ``research/applications``) and
    ``--seed``."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--out", type=Path, default=APPLICATIONS, help="folder of the report and its pictures")
    parser.add_argument("--quick", action="store_true", help="small models and pictures (well under two minutes)")
    parser.add_argument("--smoke", action="store_true",
                        help="the test suite's size: the quick models (already small), recorded as a smoke run")
    parser.add_argument("--seed", type=int, default=0, help="seed of anything random")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    return args


def _mode(args) -> str:
    """How the report names the run's size."""
    if getattr(args, "smoke", False):
        return "smoke (the test suite's size: the quick models)"
    return "quick (small sizes)" if args.quick else "full"


def provenance(args, parameters: dict) -> list[str]:
    """Markdown lines recording what the run ran on: versions, parameters, seed, size."""
    import scipy

    lines = ["## What this run ran on", "",
             f"* lattices {lt.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
             f"Python {platform.python_version()} on {platform.system()} {platform.machine()}",
             f"* mode: {_mode(args)}; seed {args.seed}; "
             f"written {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"]
    lines += [f"* `{key}` = {value}" for key, value in parameters.items()]
    return lines + [""]


def table(header, rows) -> list[str]:
    """A Markdown table: ``header`` names, ``rows`` of values (floats to 4 significant digits)."""
    def cell(value):
        return f"{value:.4g}" if isinstance(value, (float, np.floating)) else str(value)

    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows] + [""])


def write_report(out: Path, name: str, title: str, body: list[str], args, parameters: dict) -> Path:
    """``out/name.md``: the title, the body lines and the provenance."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.md"
    path.write_text("\n".join([f"# {title}", ""] + body + provenance(args, parameters)))
    print(f"wrote {path}", flush=True)
    return path


def signed_volume(vertices, faces) -> float:
    """Signed volume of a closed triangle mesh (divergence theorem), positive for outward faces.

    ``V = 1/6 sum_f a . (b x c)`` over faces ``(a, b, c)``.
    """
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def tube(length: float, radius: float, rings: int, sides: int, start: float = 0.0) -> lt.Mesh:
    """A closed tube along x from ``start`` to ``start + length`` (flat caps), outward faces."""
    x = np.linspace(start, start + length, rings)
    angle = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([np.zeros(sides), radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    vertices = np.vstack([ring + [xi, 0.0, 0.0] for xi in x] + [[[start, 0, 0], [start + length, 0, 0]]])
    faces = []
    for i in range(rings - 1):
        for j in range(sides):
            a, b = i * sides + j, i * sides + (j + 1) % sides
            faces += [[a, b, b + sides], [a, b + sides, a + sides]]
    first, last = rings * sides, rings * sides + 1
    top = (rings - 1) * sides
    faces += [[first, (j + 1) % sides, j] for j in range(sides)]
    faces += [[last, top + j, top + (j + 1) % sides] for j in range(sides)]
    mesh = lt.Mesh(vertices, faces)
    if signed_volume(mesh.vertices, mesh.faces) < 0:                 # orientation check, flip if inward
        mesh = lt.Mesh(vertices, np.asarray(faces)[:, ::-1])
    return mesh


def turn_z(angle: float) -> np.ndarray:
    """The rotation by ``angle`` about +z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
