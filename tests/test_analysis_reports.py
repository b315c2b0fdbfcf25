"""Smoke tests of the analysis reports: each script runs in quick mode and writes its report and picture."""

import numpy as np
import pytest
import pyvista as pv

import lattices as lt

#: Least pixel variance of a picture that shows something (a blank one has 0).
MIN_VARIANCE = 10.0

REPORTS = {
    "continuity": ("continuity.md", "continuity_sheet.png", ["| parallelepiped | default | identity | none |",
                                                            "## Other deformers"]),
    "overlap": ("overlap.md", "overlap_sheet.png", ["| parallelepiped | normalized |"]),
    "resolution": ("resolution.md", "resolution_bar.png", ["| parallelepiped | half twist | chordal |"]),
}


@pytest.mark.parametrize("script", sorted(REPORTS))
def test_report_script_writes_markdown_and_a_picture(tmp_path, experiment, script):
    report, picture, expected = REPORTS[script]
    assert experiment(script).main(["--quick", "--out", str(tmp_path)]) == 0
    text = (tmp_path / report).read_text()
    assert f"python experiments/{script}.py --quick" in text and "Machine:" in text
    assert f"]({picture})" in text
    for line in expected:
        assert line in text, line
    for name in lt.available_backends():
        assert f"| {name} |" in text or f"`{name}`" in text, name     # every back-end measured or skipped
    image = pv.read(str(tmp_path / picture))
    assert np.asarray(image.point_data.active_scalars, dtype=np.float64).var() > MIN_VARIANCE


def test_overlap_report_finds_the_normalized_blend_smooth(tmp_path, experiment):
    rows, _ = experiment("overlap").measure(24, quick=True)
    by_mode = {row[1]: row for row in rows if row[0] == "parallelepiped"}
    assert by_mode["normalized"][2] < 1e-8 < by_mode["additive"][2]
    assert by_mode["normalized"][7] < 1e-9 and by_mode["additive"][7] > 0.5
