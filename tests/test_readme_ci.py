"""The README's quick start is exactly what CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _quick_start_lines():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```[a-z]*\n(.*?)```", section, re.S).group(1)
    return [line.strip() for line in block.strip().splitlines()]


def test_quick_start_is_two_commands_install_plus_demo_and_tests():
    lines = _quick_start_lines()
    assert len(lines) == 2
    assert "pip install" in lines[0] and "lattices demo" in lines[0]
    assert lines[1] == "python -m pytest"


def test_ci_runs_the_quick_start_verbatim_and_stops_on_failure():
    script = (ROOT / ".ci" / "run").read_text()
    commands = [line.strip() for line in script.splitlines() if line.strip() and not line.startswith("#")]
    assert "set -euo pipefail" in commands
    lines = _quick_start_lines()
    positions = [commands.index(line) for line in lines]
    assert positions == sorted(positions)


def test_the_readme_example_runs_and_keeps_its_promises():
    text = (ROOT / "README.md").read_text()
    example = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    namespace = {}
    exec(compile(example, "README.md", "exec"), namespace)
    moved, points = namespace["moved"], namespace["points"]
    assert 0 < abs(moved - points).max() < 0.05
    assert namespace["weights"].shape == (len(points), 125)


def test_every_readme_python_example_runs():
    """Each ```python block of the README runs as written (the adding-a-deformer example asserts its result)."""
    text = (ROOT / "README.md").read_text()
    examples = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(examples) >= 2
    for example in examples:
        exec(compile(example, "README.md", "exec"), {})
