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
