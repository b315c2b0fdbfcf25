"""Picture of a wrap: the bunny driven by its own decimated control mesh.

Writes ``research/gallery/bunny_wrap.png``: the Stanford bunny and a coarse
control mesh made from it by quadric edge collapse (`Wrap.from_mesh`), at
rest and posed.  The pose moves only the control mesh: the head and ears turn
about a vertical axis through the neck and lean forward, blended smoothly
over the neck, and the dense skin follows its faces.

Usage::

    python experiments/wrap_gallery.py [--out research/gallery] [--quick]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402
from lattices import viz  # noqa: E402

#: Control faces of the wrap mesh (full run, quick run).
CONTROL_FACES = (500, 200)
TURN, LEAN = np.radians(35.0), np.radians(12.0)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def head_turn(vertices):
    """Turn the head: vertices above the neck rotate about a vertical axis through it, blended over the neck.

    The bunny's head is at low x and high y: the blend rises from 0 to 1 up
    through the neck band (heights ``low`` to ``high``) and towards the front
    (``x`` from ``middle`` down to ``back``); the pivot sits on the neck.
    """
    low, high = np.quantile(vertices[:, 1], [0.55, 0.75])
    back, middle = np.quantile(vertices[:, 0], [0.4, 0.6])
    blend = _smoothstep((vertices[:, 1] - low) / (high - low)) * _smoothstep((middle - vertices[:, 0]) / (middle - back))
    pivot = np.array([np.quantile(vertices[:, 0], 0.3), low, np.median(vertices[:, 2])])
    full = (Rotation.from_rotvec([0.0, 0.0, LEAN]) * Rotation.from_rotvec([0.0, TURN, 0.0])).as_matrix()
    moved = (vertices - pivot) @ full.T + pivot
    return vertices + blend[:, None] * (moved - vertices)


def posed_bunny(model: str, control_faces: int):
    """The model, its wrap, the posed control mesh and the deformed model."""
    mesh = lt.data.load(model)
    wrap = lt.Wrap.from_mesh(mesh, control_faces, exponent=2.0)
    pose = head_turn(wrap.rest)
    binding = wrap.bind(mesh.vertices)
    return mesh, wrap, pose, wrap.deform(binding, pose)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "gallery")
    parser.add_argument("--quick", action="store_true", help="the coarse bunny and small pictures")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    mesh, wrap, pose, deformed = posed_bunny("bunny_coarse" if args.quick else "bunny",
                                             CONTROL_FACES[1] if args.quick else CONTROL_FACES[0])
    size = (900, 450) if args.quick else (1800, 900)
    title = f"posed: head turned through its {wrap.n_faces}-face wrap mesh"
    path = viz.before_after(args.out / "bunny_wrap.png", mesh, deformed, wrap, pose, title=title,
                            window_size=size, direction=(-0.35, 0.35, 1.0))
    print(f"wrote {path}")
    return [path]


if __name__ == "__main__":
    main()
