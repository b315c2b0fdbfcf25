"""Shared test helpers: the experiment scripts are importable by name."""

import importlib
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
if str(EXPERIMENTS) not in sys.path:
    sys.path.insert(0, str(EXPERIMENTS))


@pytest.fixture
def experiment():
    """``experiment("benchmark")`` imports ``experiments/benchmark.py``."""
    return importlib.import_module


def tree_digest(folder: Path) -> dict:
    """``{relative path: sha1 of the content}`` of every file under ``folder``."""
    import hashlib

    return {str(path.relative_to(folder)): hashlib.sha1(path.read_bytes()).hexdigest()
            for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.fixture(scope="session")
def quick_research(tmp_path_factory):
    """One ``lattices research --quick --out DIR`` of every experiment, shared by the tests that read its output.

    Returns ``(DIR, digest of research/ before the run, digest after)``.
    """
    from lattices import cli

    research = Path(__file__).resolve().parent.parent / "research"
    out = tmp_path_factory.mktemp("research-quick")
    before = tree_digest(research)
    assert cli.main(["research", "--quick", "--out", str(out)]) == 0
    return out, before, tree_digest(research)
