"""One command regenerates research/: pictures, the benchmark report, the analyses, the applications and the index."""

import re
import shutil

import pytest

from lattices.errors import UnknownNameError


def test_research_into_a_folder_writes_every_index_entry_and_leaves_research_untouched(
        research_run, experiment, tmp_path):
    """``lattices research --smoke --out DIR`` (every script; ``--quick`` under ``-m slow``): all reports and
    pictures land in DIR."""
    out, before, after, mode = research_run.out, research_run.before, research_run.after, research_run.mode
    run_all = experiment("run_all")
    assert after == before                                 # the tracked research/ is untouched
    index = (out / "README.md").read_text()
    links = re.findall(r"\]\(([^)\s]+)\)", index)
    assert links and all((out / link).is_file() for link in links)  # every index entry was written
    for name, _, _ in run_all.REPORTS:
        assert (out / name).is_file() and f"]({name})" in index
    for name in run_all.CAPTIONS:                          # one picture per caption, under its full-run name
        assert f"](gallery/{name})" in index
    assert sorted(p.name for p in (out / "gallery").glob("*.png")) == sorted(run_all.CAPTIONS)
    for name in run_all.GROUPS["applications"]:
        assert f"](applications/{name}.md)" in index
    for picture in ("continuity_sheet.png", "overlap_sheet.png", "resolution_bar.png"):
        assert f"]({picture})" in index
    for report in [out / name for name, _, _ in run_all.REPORTS] + sorted((out / "applications").glob("*.md")):
        text = report.read_text()
        assert mode in text and "numpy" in text, report.name           # each records what it ran on
    report = (out / "performance.md").read_text()
    assert "## Tensor lattices" in report and "| bernstein | 5x5x5 |" in report
    assert "## Wires" in report
    # A later partial run adds its report; the index keeps linking the earlier ones.
    partial = tmp_path / "research"
    shutil.copytree(out, partial)
    (partial / "applications" / "app_stitching.md").unlink()
    assert run_all.main([f"--{mode}", "--research", str(partial), "app_stitching"]) == 0
    index = (partial / "README.md").read_text()
    assert "(applications/app_stitching.md)" in index and "(performance.md)" in index
    assert all(f"](gallery/{name})" in index for name in run_all.CAPTIONS)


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
