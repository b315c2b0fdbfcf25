"""lattices: a research framework for spatial deformations.

Free-form deformation lattices behind one pluggable interface, a shared
coordinate-inversion layer, analytic and curve-driven deformers, and the
analysis tooling to compare them.  Every deformer keeps one contract::

    b = d.bind(points)      # once: local coordinates
    q = d.deform(b, pose)   # many times: cheap
    q = d(points, pose)     # both

Public names are flat: ``lattices.Parallelepiped``, ``lattices.create``.

``import lattices`` itself loads nothing but this file, so that the command
line answers ``--help`` at once and a program pays for the numerics (numpy,
scipy, numba and the compiled kernels) only when it uses them.  The first
access to a public name (``lattices.Parallelepiped``, ``from lattices import
Wire``) loads the whole library in one step, every deformer class included, so
that the registries (`available_backends`, the rig kinds of
`lattices.declared`) are complete from then on.  ``lattices.viz`` (pyvista),
``lattices.dask``, ``lattices.rig`` and ``lattices.cli`` are imported on first
access too; ``import lattices.rig`` and the like work as usual.
"""

import threading

#: Public name -> the module that defines it (relative to the package).  The first access to any of them
#: (or to a module of `_LIBRARY_MODULES`) imports every module listed here, in this order.
_PUBLIC = {
    **dict.fromkeys(["Blend", "blend"], ".analysis"),
    **dict.fromkeys(["available_backends", "create"], ".backends"),
    "CatmullClark": ".backends.catmull_clark",
    "Dirichlet": ".backends.dirichlet",
    "Extended": ".backends.extended",
    "Parallelepiped": ".backends.parallelepiped",
    "Tetrahedral": ".backends.tetrahedral",
    **dict.fromkeys(["Binding", "Deformer", "LinearBinding", "LinearDeformer", "as_point_source"], ".core"),
    **dict.fromkeys(["AxialDeformer", "DeCasteljauFFD"], ".deformers.axial"),
    "Cage": ".deformers.cages",
    **dict.fromkeys(["Affine", "Bend", "Compose", "Taper", "Twist"], ".deformers.nonlinear"),
    **dict.fromkeys(["IDW", "RBF"], ".deformers.scattered"),
    **dict.fromkeys(["LinearBlendSkinning", "chain_transforms"], ".deformers.skinning"),
    **dict.fromkeys(["Locator", "Wire", "WireDeformer"], ".deformers.wires"),
    **dict.fromkeys(["Wrap", "stitch"], ".deformers.wraps"),
    **dict.fromkeys(["ConditioningWarning", "DegenerateError", "InputError", "LatticesError", "NonManifoldWarning",
                     "UnknownNameError"], ".errors"),
    **dict.fromkeys(["HexMesh", "catmull_clark_subdivide"], ".geometry.hexmesh"),
    **dict.fromkeys(["Mesh", "load_mesh", "save_mesh"], ".geometry.mesh"),
    **dict.fromkeys(["BSplineCurve", "CatmullRom", "Curve", "Polyline", "RotationMinimisingFrames"],
                    ".geometry.curves"),
    "sibson_coordinates": ".geometry.sibson",
    **dict.fromkeys(["BezierVolume", "Inversion", "invert"], ".inversion"),
    **dict.fromkeys(["get_threads", "set_threads"], ".threads"),
}

#: Submodules that are attributes of the package: these load the library first (``viz`` loads pyvista,
#: ``dask``, ``torch`` and ``jax`` need their extras, ``rig`` reads the rig kinds of every class) ...
_LIBRARY_MODULES = ("analysis", "backends", "data", "dask", "inversion", "jax", "rig", "sensitivities", "torch", "viz")
#: ... and these are imported on their own: none of them needs the numerics' compiled kernels.
_OWN_MODULES = ("cli", "errors", "glossary", "timing")
_LAZY_MODULES = _LIBRARY_MODULES + _OWN_MODULES
_LOCK = threading.RLock()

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


_loaded = False
_loading = False                    # True while the thread holding `_LOCK` loads the library


def _load_library() -> None:
    """Import every module of `_PUBLIC` and bind its public names here: once, on first use.

    Loading is one step so that every class is defined (and so declared and
    registered) whichever name is reached first.  A module that reads a name of
    the package while the library loads gets it from its own module (`__getattr__`);
    another thread waits until the library is loaded.
    """
    global _loaded, _loading
    if _loaded:
        return
    import importlib

    with _LOCK:
        if _loaded or _loading:                      # _loading: re-entered by this thread, from a module it imports
            return
        _loading = True
        try:
            for name, module in _PUBLIC.items():
                globals()[name] = getattr(importlib.import_module(module, __name__), name)
            importlib.import_module(".data", __name__)
            _loaded = True
        finally:
            _loading = False


def __getattr__(name: str):
    """The public names and submodules, imported on first access (see the module docstring); importing
    binds the attribute, so this runs once per name."""
    import importlib

    if name in _OWN_MODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _PUBLIC or name in _LIBRARY_MODULES:
        _load_library()
        if name in globals():
            return globals()[name]
        if name in _PUBLIC:                          # reached while the library loads
            return getattr(importlib.import_module(_PUBLIC[name], __name__), name)
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    # ``dask`` is listed here but not in ``__all__``: it is an optional extra, and
    # ``from lattices import *`` must work without it.
    return sorted(set(globals()) | set(_PUBLIC) | set(_LAZY_MODULES))
