"""Smoke tests of the analysis reports: each script's report and picture from the shared research run
(`research_run`: smoke size, quick under ``-m slow``)."""

import numpy as np
import pytest
import pyvista as pv

import lattices as lt

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research("continuity", "overlap", "resolution")

#: Least pixel variance of a picture that shows something (a blank one has 0).
MIN_VARIANCE = 10.0

REPORTS = {
    "continuity": ("continuity.md", "continuity_sheet.png", ["| parallelepiped | default | identity | none |",
                                                            "## Other deformers"]),
    "overlap": ("overlap.md", "overlap_sheet.png", ["| parallelepiped | normalized |"]),
    "resolution": ("resolution.md", "resolution_bar.png", ["| parallelepiped | half twist | chordal |"]),
}


@pytest.mark.parametrize("script", sorted(REPORTS))
def test_report_script_writes_markdown_and_a_picture(research_run, script):
    report, picture, expected = REPORTS[script]
    assert research_run.returned[script] == 0
    folder = research_run.out
    text = (folder / report).read_text()
    assert f"python experiments/{script}.py --{research_run.mode}" in text and "Machine:" in text
    assert f"]({picture})" in text
    for line in expected:
        assert line in text, line
    for name in lt.available_backends():
        assert f"| {name} |" in text or f"`{name}`" in text, name     # every back-end measured or skipped
    image = pv.read(str(folder / picture))
    assert np.asarray(image.point_data.active_scalars, dtype=np.float64).var() > MIN_VARIANCE


def test_overlap_report_finds_the_normalized_blend_smooth(research_run):
    """The report's parallelepiped rows (read from its table): the normalised blend has no seam and moves a
    common translation exactly; the additive one has a seam and doubles the translation."""
    by_mode = {}
    for line in (research_run.out / "overlap.md").read_text().splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if cells[0] == "parallelepiped":
            by_mode[cells[1]] = cells
    assert float(by_mode["normalized"][2]) < 1e-8 < float(by_mode["additive"][2])        # seam e0 max
    assert float(by_mode["normalized"][7]) < 1e-9 and float(by_mode["additive"][7]) > 0.5  # translation error
