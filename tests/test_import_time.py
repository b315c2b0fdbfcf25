"""What a fresh process loads: ``import lattices`` and the command line's ``--help`` stay light.

Speed is measured (the README and ``research/performance.md`` give the
figures), not asserted: these tests read ``sys.modules`` of a fresh
interpreter instead, which is what the time depends on.

- ``import lattices`` loads only the package's ``__init__``; the first public
  name loads the library, and even then none of the heavy optional libraries
  (pyvista/VTK, pymeshlab, pytetwild, libigl, meshio, matplotlib, dask), which
  are imported by the functions that use them.
- ``lattices --help`` and ``--version`` build the argument parser without
  importing numpy, numba or any module of the numerics.
"""

import json
import subprocess
import sys

import pytest

HEAVY = ("pyvista", "vtk", "vtkmodules", "pymeshlab", "pytetwild", "igl", "meshio", "matplotlib", "dask")
NUMERICS = ("numpy", "scipy", "numba", "llvmlite")


def _loaded(code: str) -> set[str]:
    """The top-level names of ``sys.modules`` (and every ``lattices.*`` module) after ``code`` runs in a fresh
    interpreter; ``SystemExit`` (argparse's ``--help``) is caught."""
    wrapper = ("import json, sys\n"
               "try:\n" + "".join(f"    {line}\n" for line in code.splitlines()) +
               "except SystemExit:\n    pass\n"
               "sys.stdout = sys.__stdout__\n"
               "print('\\n' + json.dumps(sorted({m if m.startswith('lattices') else m.split('.')[0]"
               " for m in sys.modules})))\n")
    done = subprocess.run([sys.executable, "-c", wrapper], capture_output=True, text=True, check=True)
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


def test_import_lattices_loads_the_package_file_only():
    loaded = _loaded("import lattices")
    assert {m for m in loaded if m.startswith("lattices")} == {"lattices"}
    assert not loaded & set(HEAVY + NUMERICS)


def test_the_whole_public_api_leaves_the_heavy_libraries_unloaded():
    # Every public name (the old eager `import lattices`) and the back-end registry: numba and scipy, not the rest.
    loaded = _loaded("import lattices\n"
                     "from lattices import *\n"
                     "lattices.available_backends()")
    assert {"lattices.backends.parallelepiped", "lattices.deformers.wraps", "numba"} <= loaded
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_the_first_public_name_loads_every_class():
    # Whichever name comes first, every declared class is defined, so rig files find every kind.
    loaded = _loaded("import lattices\n"
                     "lattices.Twist\n"
                     "from lattices.declared import declared_classes\n"
                     "assert {'Parallelepiped', 'Wire', 'Wrap', 'Cage', 'Dirichlet'} <= set(declared_classes())")
    assert "lattices.deformers.nonlinear" in loaded


@pytest.mark.parametrize("option", ["--help", "--version"])
@pytest.mark.parametrize("how", ["script", "module"])
def test_help_and_version_import_neither_numba_nor_the_numerics(option, how):
    run = ("from lattices.cli import main\nmain([" + repr(option) + "])" if how == "script" else
           "import runpy\nsys.argv = ['lattices', " + repr(option) + "]\n"
           "runpy.run_module('lattices', run_name='__main__')")
    loaded = _loaded(run)
    assert "lattices.cli" in loaded
    assert not loaded & set(NUMERICS + HEAVY), sorted(loaded & set(NUMERICS + HEAVY))
    assert {m for m in loaded if m.startswith("lattices")} <= {"lattices", "lattices.cli", "lattices.__main__"}


def test_help_lists_every_command():
    from lattices.cli import COMMANDS

    done = subprocess.run([sys.executable, "-m", "lattices", "--help"], capture_output=True, text=True, check=True)
    assert all(name in done.stdout for name in COMMANDS)
