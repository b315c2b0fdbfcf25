"""An installed copy works: ``python -m build`` gives a wheel and an sdist; the wheel, installed
into a fresh virtual environment, loads the bundled models and runs ``lattices demo`` from
another folder, with the checkout nowhere on its path.

The environment sees the system's site-packages (``--system-site-packages``) so that numpy,
numba and pyvista are not installed again; the package itself comes from the wheel (installed
with ``--no-deps --ignore-installed``), and every test checks that it is the wheel's copy that
answers, not the editable checkout.  The demo compiles every kernel it uses afresh (the new
copy has an empty numba cache), which takes minutes: the module is ``slow``.
"""

import hashlib
import os
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest

from lattices import data

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
MODELS = tuple(f"lattices/models/{name}.ply" for name in data.names())
#: Seconds the cold demo may take before the test gives up (it takes about 3 min on a shared 2-core machine).
DEMO_TIMEOUT = 1500


def _run(command, cwd, timeout=600, check=True):
    """Run ``command`` in ``cwd`` with the checkout off the path (no PYTHONPATH); returns the CompletedProcess."""
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "PYTHONHOME")}
    result = subprocess.run([str(part) for part in command], cwd=cwd, env=env, capture_output=True, text=True,
                            timeout=timeout)
    if check and result.returncode != 0:
        pytest.fail(f"{' '.join(map(str, command))} exited with {result.returncode}:\n{result.stdout}\n{result.stderr}")
    return result


def _digest(path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel and sdist built from the checkout, and a venv with the wheel installed."""
    pytest.importorskip("build", reason="the `build` package (in the test extra) builds the wheel and the sdist")
    pytest.importorskip("wheel", reason="setuptools needs the `wheel` package (in the test extra) to build a wheel")
    work = tmp_path_factory.mktemp("wheel")
    dist = work / "dist"
    # --no-isolation: the build needs setuptools and wheel from this environment, not from the network.
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", dist, ROOT], cwd=work)
    wheels, sdists = sorted(dist.glob("*.whl")), sorted(dist.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1, sorted(p.name for p in dist.iterdir())
    venv = work / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", venv], cwd=work)
    scripts = venv / ("Scripts" if os.name == "nt" else "bin")
    python = scripts / ("python.exe" if os.name == "nt" else "python")
    _run([python, "-m", "pip", "install", "--no-deps", "--ignore-installed", "--no-index", wheels[0]], cwd=work)
    elsewhere = work / "elsewhere"
    elsewhere.mkdir()
    return SimpleNamespace(wheel=wheels[0], sdist=sdists[0], venv=venv, python=python,
                           lattices=scripts / ("lattices.exe" if os.name == "nt" else "lattices"),
                           elsewhere=elsewhere, work=work)


def test_the_wheel_and_the_sdist_carry_the_models(installed):
    with zipfile.ZipFile(installed.wheel) as wheel:
        names = set(wheel.namelist())
        for model in MODELS:
            assert model in names
            assert hashlib.sha1(wheel.read(model)).hexdigest() == _digest(ROOT / model)
    assert not any(name.startswith(("experiments/", "tests/", "research/")) for name in names)
    with tarfile.open(installed.sdist) as sdist:
        members = {name.split("/", 1)[1] for name in sdist.getnames() if "/" in name}
    assert set(MODELS) <= members and "pyproject.toml" in members


def test_the_installed_copy_loads_the_models_and_is_not_the_checkout(installed):
    script = ("import hashlib, lattices\n"
              "from lattices import data\n"
              "print(lattices.__file__)\n"
              "for name in data.names():\n"
              "    mesh = data.load(name)\n"
              "    print(name, hashlib.sha1(mesh.vertices.tobytes() + mesh.faces.tobytes()).hexdigest())\n")
    lines = _run([installed.python, "-c", script], cwd=installed.elsewhere).stdout.splitlines()
    package = Path(lines[0]).resolve()
    assert package.is_relative_to(installed.venv.resolve()) and not package.is_relative_to(ROOT)
    meshes = {name: data.load(name) for name in data.names()}
    expected = {name: hashlib.sha1(mesh.vertices.tobytes() + mesh.faces.tobytes()).hexdigest()
                for name, mesh in meshes.items()}
    assert dict(line.split() for line in lines[1:]) == expected


def test_research_in_an_installed_copy_says_in_one_line_that_it_needs_a_checkout(installed):
    folder = installed.elsewhere / "research"
    folder.mkdir()
    result = _run([installed.lattices, "research", "--quick"], cwd=folder, check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "source checkout" in lines[0] and "Traceback" not in result.stderr
    assert list(folder.iterdir()) == []          # nothing written


def test_the_sdist_installs(installed):
    target = installed.work / "from-sdist"
    _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
          "--target", target, installed.sdist], cwd=installed.work)
    for model in MODELS:
        assert _digest(target / model) == _digest(ROOT / model)
    assert (target / "lattices" / "cli.py").is_file()


def test_the_demo_runs_from_another_folder(installed):
    out = installed.elsewhere / "pictures"
    result = _run([installed.lattices, "demo", "--out", out, "--runs", "1"], cwd=installed.elsewhere,
                  timeout=DEMO_TIMEOUT)
    pictures = sorted(out.glob("*.png"))
    assert [p.name for p in pictures] == ["bunny_bernstein_bend.png", "bunny_bspline_local.png"], result.stdout
    for picture in pictures:
        content = picture.read_bytes()
        assert content.startswith(b"\x89PNG\r\n\x1a\n") and len(content) > 10_000
