"""One command regenerates research/: pictures, the benchmark report, the analyses, the applications and the index."""

import pytest

from lattices.errors import UnknownNameError


def test_run_all_quick_writes_every_report(tmp_path, experiment):
    run_all = experiment("run_all")
    assert run_all.main(["--quick", "--research", str(tmp_path), "gallery", "analysis", "benchmark"]) == 0
    pictures = sorted(p.name for p in (tmp_path / "gallery").glob("*.png"))
    assert len(pictures) == len(run_all.CAPTIONS)       # one picture per caption (quick demo names differ)
    assert "wires_bunny.png" in pictures
    index = (tmp_path / "README.md").read_text()
    assert all(f"gallery/{name}" in index for name in pictures)
    for name, _, _ in run_all.REPORTS:
        assert f"]({name})" in index
        assert (tmp_path / name).is_file() or name == "comparison.md"      # the comparison did not run here
    for picture in ("continuity_sheet.png", "overlap_sheet.png", "resolution_bar.png"):
        assert (tmp_path / picture).is_file() and f"]({picture})" in index
    report = (tmp_path / "performance.md").read_text()
    assert "## Tensor lattices" in report and "| bernstein | 5x5x5 |" in report
    assert "## Wires" in report
    # A later partial run adds its report; the index keeps linking the earlier ones.
    assert run_all.main(["--quick", "--research", str(tmp_path), "app_stitching"]) == 0
    index = (tmp_path / "README.md").read_text()
    assert "(applications/app_stitching.md)" in index and "(performance.md)" in index
    assert all(f"gallery/{name}" in index for name in pictures)


def test_run_all_groups_cover_every_script_once(experiment):
    run_all = experiment("run_all")
    grouped = [name for names in run_all.GROUPS.values() for name in names]
    assert sorted(grouped) == sorted(run_all.SCRIPTS)
    assert run_all.selected([]) == (True, list(run_all.SCRIPTS))
    assert run_all.selected(["applications"]) == (False, [n for n in run_all.SCRIPTS if n.startswith("app_")])
    demo, scripts = run_all.selected(["benchmark", "gallery"])
    assert demo and scripts[-1] == "benchmark" and "wire_gallery" in scripts
    with pytest.raises(UnknownNameError, match="names"):
        run_all.selected(["galery"])
