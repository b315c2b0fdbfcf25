"""lattices: a research framework for spatial deformations.

Free-form deformation lattices behind one pluggable interface, a shared
coordinate-inversion layer, analytic and curve-driven deformers, and the
analysis tooling to compare them.  Every deformer keeps one contract::

    b = d.bind(points)      # once: local coordinates
    q = d.deform(b, pose)   # many times: cheap
    q = d(points, pose)     # both

Public names are flat: ``lattices.Parallelepiped``, ``lattices.create``.
The submodules are attributes too: ``lattices.viz``, ``lattices.rig``,
``lattices.dask``, ``lattices.cli`` and ``lattices.glossary`` are imported on
first access, so that ``import lattices`` loads neither pyvista nor dask.
"""

from . import analysis, data, errors, inversion
from .analysis import Blend, blend
from .backends import available_backends, create
from .backends.catmull_clark import CatmullClark
from .backends.dirichlet import Dirichlet
from .backends.extended import Extended
from .backends.parallelepiped import Parallelepiped
from .backends.tetrahedral import Tetrahedral
from .core import Binding, Deformer, LinearBinding, LinearDeformer, as_point_source
from .deformers.axial import AxialDeformer, DeCasteljauFFD
from .deformers.cages import Cage
from .deformers.nonlinear import Affine, Bend, Compose, Taper, Twist
from .deformers.scattered import IDW, RBF
from .deformers.skinning import LinearBlendSkinning, chain_transforms
from .deformers.wires import Locator, Wire, WireDeformer
from .deformers.wraps import Wrap, stitch
from .errors import (ConditioningWarning, DegenerateError, InputError, LatticesError, NonManifoldWarning,
                     UnknownNameError)
from .geometry.hexmesh import HexMesh, catmull_clark_subdivide
from .geometry.mesh import Mesh, load_mesh, save_mesh
from .geometry.curves import BSplineCurve, CatmullRom, Curve, Polyline, RotationMinimisingFrames
from .geometry.sibson import sibson_coordinates
from .inversion import BezierVolume, Inversion, invert
from .threads import get_threads, set_threads

#: Submodules imported on first access (`__getattr__`): ``viz`` loads pyvista, ``dask`` needs the
#: ``dask`` extra, and ``rig``, ``cli``, ``glossary`` and ``timing`` are needed by few programs.
_LAZY_MODULES = ("cli", "dask", "glossary", "rig", "timing", "viz")

__version__ = "0.1.0"

__all__ = [
    "Affine",
    "AxialDeformer",
    "BSplineCurve",
    "Bend",
    "BezierVolume",
    "Binding",
    "Blend",
    "Cage",
    "CatmullClark",
    "CatmullRom",
    "Compose",
    "ConditioningWarning",
    "Curve",
    "DeCasteljauFFD",
    "Deformer",
    "DegenerateError",
    "Dirichlet",
    "Extended",
    "HexMesh",
    "IDW",
    "InputError",
    "Inversion",
    "LatticesError",
    "LinearBinding",
    "LinearBlendSkinning",
    "LinearDeformer",
    "Locator",
    "Mesh",
    "NonManifoldWarning",
    "Parallelepiped",
    "Polyline",
    "RBF",
    "RotationMinimisingFrames",
    "Taper",
    "Tetrahedral",
    "Twist",
    "UnknownNameError",
    "Wire",
    "WireDeformer",
    "Wrap",
    "analysis",
    "as_point_source",
    "available_backends",
    "backends",
    "blend",
    "catmull_clark_subdivide",
    "chain_transforms",
    "cli",
    "create",
    "data",
    "errors",
    "get_threads",
    "glossary",
    "inversion",
    "invert",
    "load_mesh",
    "rig",
    "save_mesh",
    "set_threads",
    "sibson_coordinates",
    "stitch",
    "viz",
]


def __getattr__(name: str):
    """Import the submodules of `_LAZY_MODULES` on first access (``lattices.viz.render(...)`` works after
    ``import lattices``); importing sets the attribute, so this runs once per module."""
    if name in _LAZY_MODULES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    # ``dask`` is listed here but not in ``__all__``: it is an optional extra, and
    # ``from lattices import *`` must work without it.
    return sorted(set(globals()) | set(_LAZY_MODULES))
