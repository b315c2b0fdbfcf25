"""Bundled sample models.

``lattices.data.load("bunny")`` returns a `Mesh`.  The files live inside the
package, in ``lattices/models/``, so that an installed wheel carries them as
package data (``pyproject.toml`` lists them) and an editable install reads the
same files:

* ``bunny`` -- the Stanford bunny (28k vertices), from pymeshlab's sample meshes;
* ``bunny_coarse`` -- the same decimated to 4000 faces by quadric edge collapse;
* ``cow`` -- a cow model (2.9k vertices), from pymeshlab's sample meshes.
"""

from __future__ import annotations

from pathlib import Path

from .errors import UnknownNameError
from .geometry.mesh import Mesh, load_mesh

__all__ = ["load", "names", "DATA_DIR"]

#: Where the bundled models are: package data, in a source checkout and in an installed wheel alike.
DATA_DIR = Path(__file__).resolve().parent / "models"
_FILES = {"bunny": "bunny.ply", "bunny_coarse": "bunny_coarse.ply", "cow": "cow.ply"}


def names() -> tuple[str, ...]:
    """Names of the bundled models."""
    return tuple(_FILES)


def load(name: str) -> Mesh:
    """Load a bundled model by name.

    Examples
    --------
    >>> mesh = load("bunny_coarse")
    >>> mesh.n_faces
    4000
    """
    if name not in _FILES:
        raise UnknownNameError(f"`name` must be one of {', '.join(repr(n) for n in _FILES)}; got {name!r}")
    path = DATA_DIR / _FILES[name]
    if not path.is_file():
        raise FileNotFoundError(f"bundled model {name!r} is missing: expected {path} (reinstall lattices-deform)")
    return load_mesh(path)
