"""One command regenerates research/: pictures, the benchmark report and the index."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_run_all_quick_writes_every_report(tmp_path):
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "experiments" / "run_all.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--quick", "--research", str(tmp_path)]) == 0
    pictures = sorted(p.name for p in (tmp_path / "gallery").glob("*.png"))
    assert len(pictures) == 5
    index = (tmp_path / "README.md").read_text()
    assert all(f"gallery/{name}" in index for name in pictures)
    report = (tmp_path / "performance.md").read_text()
    assert "## Tensor lattices" in report and "| bernstein | 5x5x5 |" in report
