"""The package's floors, read from its own imports: dependencies run one way, downward.

Floors, lowest first (DESIGN.md, "Dependencies run one way, downward"):

0. the ground: ``errors``, ``arrays``, ``declared``, ``glossary``,
   ``sensitivities`` (the products' arithmetic over any deformer it is
   given), ``threads``, ``timing``, ``_kernels``;
1. ``geometry`` (pure kernels over arrays);
2. ``core`` (the contract) and ``inversion``;
3. ``backends`` and ``deformers``;
4. ``analysis``;
5. the rest: ``rig``, ``viz``, ``cli``, ``dask``, ``data``, the package itself.

Every ``import`` statement counts, at module level or inside a function: a
lazy import upward is still a dependency upward.  Back-ends never import each
other, except ``extended``, which converts a ``Parallelepiped``; back-ends and
deformers never import each other.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import lattices

PACKAGE = Path(lattices.__file__).parent
GROUND = {"errors", "arrays", "declared", "glossary", "sensitivities", "threads", "timing", "_kernels"}
FLOORS = {"geometry": 1, "core": 2, "inversion": 2, "backends": 3, "deformers": 3, "analysis": 4}
#: (importer, imported) pairs of back-ends allowed to meet: conversion between them.
BACKEND_CONVERSIONS = {("extended", "parallelepiped")}


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


MODULES = _modules()


def floor(module: str) -> int:
    """The floor of a module of the package (see the module docstring)."""
    parts = module.split(".")
    if len(parts) == 1:
        return 5
    if parts[1] in GROUND:
        return 0
    return FLOORS.get(parts[1], 5)


def imports(module: str) -> list[tuple[str, int]]:
    """The package modules ``module`` imports, with the line of each import statement."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:               # `from . import x` imports the module x when there is one
                submodule = f"{source}.{alias.name}"
                found.append((submodule if submodule in MODULES else source, node.lineno))
    return [(name, line) for name, line in found if name.split(".")[0] == "lattices" and name != module]


EDGES = [(module, target, line) for module in MODULES for target, line in imports(module)]


def _backend(module: str) -> str | None:
    """The back-end a module is (``parallelepiped`` for ``lattices.backends.parallelepiped``), or None."""
    parts = module.split(".")
    if len(parts) == 3 and parts[1] == "backends" and not parts[2].startswith("_"):
        return parts[2]
    return None


def test_the_floors_are_read_from_every_module():
    assert {"lattices.errors", "lattices.geometry.points", "lattices.core", "lattices.backends.parallelepiped",
            "lattices.deformers.cages", "lattices.analysis.blend", "lattices.viz"} <= set(MODULES)
    assert floor("lattices.arrays") == 0 and floor("lattices.geometry.curves") == 1
    assert floor("lattices.inversion") == 2 and floor("lattices.deformers.wires") == 3
    assert floor("lattices.analysis.jacobians") == 4 and floor("lattices.rig") == floor("lattices") == 5
    # The reader sees lazy imports inside functions and resolves `from . import x` to the module x.
    assert ("lattices.geometry.points", "lattices._kernels.arrays") in {(m, t) for m, t, _ in EDGES}
    assert ("lattices.backends", "lattices.backends.parallelepiped") in {(m, t) for m, t, _ in EDGES}


def test_no_module_imports_a_higher_floor():
    upward = [f"{module} (floor {floor(module)}) imports {target} (floor {floor(target)}), line {line}"
              for module, target, line in EDGES if floor(target) > floor(module)]
    assert not upward, "\n".join(upward)


def test_back_ends_never_import_each_other_except_to_convert():
    crossings = [f"{module} imports {target}, line {line}" for module, target, line in EDGES
                 if _backend(module) and _backend(target) and _backend(module) != _backend(target)
                 and (_backend(module), _backend(target)) not in BACKEND_CONVERSIONS]
    assert not crossings, "\n".join(crossings)


@pytest.mark.parametrize("importer,imported", [("deformers", "backends"), ("backends", "deformers")])
def test_back_ends_and_deformers_do_not_import_each_other(importer, imported):
    # Loading one deformer must not load the five back-ends (and their compiled kernels) with the registry.
    crossings = [f"{module} imports {target}, line {line}" for module, target, line in EDGES
                 if module.split(".")[1:2] == [importer] and target.split(".")[1:2] == [imported]]
    assert not crossings, "\n".join(crossings)


def test_the_ground_floor_imports_no_compiled_kernel_but_its_own():
    # errors, arrays, declared and glossary validate and describe: checking an argument compiles nothing.
    found = [f"{module} imports {target}, line {line}" for module, target, line in EDGES
             if module in {"lattices.errors", "lattices.arrays", "lattices.declared", "lattices.glossary"}
             and target.split(".")[:2] == ["lattices", "_kernels"]]
    assert not found, "\n".join(found)


def _fresh(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def test_import_lattices_leaves_the_heavy_submodules_for_first_access():
    loaded = _fresh("import sys, lattices\n"
                    "print(sorted(m for m in ('pyvista', 'dask', 'lattices.viz', 'lattices.dask', 'lattices.rig',"
                    " 'lattices.cli') if m in sys.modules))")
    assert loaded == "[]"
    reached = _fresh("import sys, lattices\n"
                     "print(lattices.viz.__name__, lattices.rig.__name__, lattices.dask.deform.__module__,"
                     " 'lattices.viz' in sys.modules)")
    assert reached == "lattices.viz lattices.rig lattices.dask True"


def test_the_lazy_submodules_are_listed_and_unknown_names_are_attribute_errors():
    assert {"viz", "rig", "dask", "cli", "glossary"} <= set(dir(lattices))
    assert {"viz", "rig", "cli", "glossary"} <= set(lattices.__all__) and "dask" not in lattices.__all__
    with pytest.raises(AttributeError, match="no attribute 'vizz'"):
        lattices.vizz                                                   # noqa: B018
    assert not hasattr(lattices, "vizz")
