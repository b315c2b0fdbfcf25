"""Shared test helpers: the experiment scripts are importable by name; slow tests run only when asked for.

``python -m pytest`` deselects the tests marked ``slow`` (the full quick run of every experiment script, the
installed wheel, the larger cases); ``python -m pytest -m slow`` runs only them, and any ``-m`` expression
decides for itself.  A selection that holds nothing but slow tests (``python -m pytest tests/test_wheel.py``)
runs them rather than nothing.
"""

import importlib
import sys
from pathlib import Path
from typing import NamedTuple

import pytest

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
if str(EXPERIMENTS) not in sys.path:
    sys.path.insert(0, str(EXPERIMENTS))


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """Deselect the ``slow`` tests unless ``-m`` was given or they are all that is left (after ``-k``)."""
    if config.option.markexpr:
        return
    slow = [item for item in items if item.get_closest_marker("slow") is not None]
    if not slow or len(slow) == len(items):
        return
    config.hook.pytest_deselected(items=slow)
    items[:] = [item for item in items if item.get_closest_marker("slow") is None]


@pytest.fixture
def experiment():
    """``experiment("benchmark")`` imports ``experiments/benchmark.py``."""
    return importlib.import_module


def tree_digest(folder: Path) -> dict:
    """``{relative path: sha1 of the content}`` of every file under ``folder``."""
    import hashlib

    return {str(path.relative_to(folder)): hashlib.sha1(path.read_bytes()).hexdigest()
            for path in sorted(folder.rglob("*")) if path.is_file()}


def _scripts_wanted(items) -> list[str]:
    """The experiment scripts the selected tests read: the names of their ``research`` marks; none (every script
    and the demo) when one of them reads the research run without naming scripts."""
    wanted = set()
    for item in items:
        if "research_run" not in getattr(item, "fixturenames", ()):
            continue
        mark = item.get_closest_marker("research")
        if mark is None or not mark.args:
            return []
        wanted.update(mark.args)
    return sorted(wanted)


class ResearchRun(NamedTuple):
    """One ``lattices research --MODE --out OUT`` of every experiment script."""

    out: Path          #: the reports folder written
    before: dict       #: `tree_digest` of the checked-in research/ before the run
    after: dict        #: and after it
    mode: str          #: "smoke" or "quick", the size the scripts ran at
    returned: dict     #: what each script's ``main`` returned (the paths a gallery wrote), by script name


@pytest.fixture(scope="session", params=["smoke", pytest.param("quick", marks=pytest.mark.slow)])
def research_run(request, tmp_path_factory) -> ResearchRun:
    """One ``lattices research --smoke --out DIR`` of every experiment, shared by the tests that read its output;
    under ``-m slow`` the same tests read a ``--quick`` run (the sizes ``lattices research --quick`` writes).

    The scripts' ``main`` functions are wrapped for the run to record what each returns: the scripts run once,
    here, and the tests of each script read its output and its return value.  Only the scripts the selected
    tests name (``@pytest.mark.research("wire_gallery")``) run, unless a selected test reads the research run
    without naming any (the whole run: ``tests/test_run_all.py``).
    """
    from lattices import cli

    run_all = importlib.import_module("run_all")
    names = _scripts_wanted(request.session.items)
    research = Path(__file__).resolve().parent.parent / "research"
    out = tmp_path_factory.mktemp(f"research-{request.param}")
    before = tree_digest(research)
    returned = {}
    with pytest.MonkeyPatch.context() as patch:
        for name in names or run_all.SCRIPTS:
            module = importlib.import_module(name)

            def recorded(argv=None, _main=module.main, _name=name):
                returned[_name] = _main(argv)
                return returned[_name]

            patch.setattr(module, "main", recorded)
        assert cli.main(["research", f"--{request.param}", "--out", str(out)] + names) == 0
    assert sorted(returned) == sorted(names or run_all.SCRIPTS)       # every script asked for ran, through its main
    return ResearchRun(out, before, tree_digest(research), request.param, returned)
