"""``python -m pytest`` deselects the slow tests, ``-m slow`` runs them, and no selection ends up empty."""

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import conftest

ROOT = Path(__file__).resolve().parent.parent


class _Item(SimpleNamespace):
    def get_closest_marker(self, name):
        return name if name in self.marks else None


def _select(items, markexpr=""):
    """The items `conftest.pytest_collection_modifyitems` keeps, and those it reports deselected."""
    deselected = []
    config = SimpleNamespace(option=SimpleNamespace(markexpr=markexpr),
                             hook=SimpleNamespace(pytest_deselected=lambda items: deselected.extend(items)))
    items = list(items)
    conftest.pytest_collection_modifyitems(config, items)
    return [item.name for item in items], [item.name for item in deselected]


def test_slow_tests_are_deselected_unless_asked_for_or_alone():
    fast, slow = _Item(name="fast", marks=()), _Item(name="slow", marks=("slow",))
    assert _select([fast, slow]) == (["fast"], ["slow"])
    assert _select([slow]) == (["slow"], [])                           # only slow ones named: they run
    assert _select([fast, slow], markexpr="slow") == (["fast", "slow"], [])   # -m decides (pytest filters)
    assert _select([fast, slow], markexpr="not slow") == (["fast", "slow"], [])
    assert _select([]) == ([], [])


def test_the_default_run_collects_the_fast_tests_of_a_file_and_no_slow_one():
    """A real collection: the benchmark tests' slow section tests are deselected, the others collected."""
    result = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                             "tests/test_benchmark_script.py"], cwd=ROOT, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    collected = {line.split("::")[-1] for line in result.stdout.splitlines() if "::" in line}
    assert "test_benchmark_writes_a_report" in collected                       # not marked
    assert "test_tetrahedral_section_has_rows_against_every_target" not in collected    # marked slow
    assert "deselected" in result.stdout
