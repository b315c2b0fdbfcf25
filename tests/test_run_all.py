"""One command regenerates research/: pictures, the benchmark report and the index."""


def test_run_all_quick_writes_every_report(tmp_path, experiment):
    run_all = experiment("run_all")
    assert run_all.main(["--quick", "--research", str(tmp_path)]) == 0
    pictures = sorted(p.name for p in (tmp_path / "gallery").glob("*.png"))
    assert len(pictures) == len(run_all.CAPTIONS)       # one picture per caption (quick demo names differ)
    assert "wires_bunny.png" in pictures
    index = (tmp_path / "README.md").read_text()
    assert all(f"gallery/{name}" in index for name in pictures)
    for name, _, _ in experiment("run_all").REPORTS:
        assert (tmp_path / name).is_file() and f"]({name})" in index
    for picture in ("continuity_sheet.png", "overlap_sheet.png", "resolution_bar.png"):
        assert (tmp_path / picture).is_file() and f"]({picture})" in index
    report = (tmp_path / "performance.md").read_text()
    assert "## Tensor lattices" in report and "| bernstein | 5x5x5 |" in report
    assert "## Wires" in report
