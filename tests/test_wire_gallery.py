"""Smoke tests of the wire picture (in the shared research run, `research_run`) and the wire benchmark section."""

import numpy as np
import pytest
import pyvista as pv

import lattices

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research("wire_gallery")

#: Least pixel variance of a picture that shows something (a blank one has 0).
MIN_VARIANCE = 10.0
MODEL_RGB = (0xD9, 0xC7, 0xA3)


def test_wire_gallery_writes_seven_panels_that_differ(research_run):
    assert research_run.returned["wire_gallery"] == 0
    image = pv.read(str(research_run.out / "gallery" / "wires_bunny.png"))
    pixels = np.asarray(image.point_data.active_scalars, dtype=np.float64)
    assert pixels.var() > MIN_VARIANCE
    rgb = pixels[:, :3].reshape(-1, image.dimensions[0], 3)
    panels = np.array_split(rgb, 7, axis=1)
    for panel in panels:
        assert (np.abs(panel - MODEL_RGB).sum(axis=2) < 200).mean() > 0.05
    for panel in panels[1:]:
        assert np.abs(panel - panels[0]).mean() > 0.5          # every control changed the picture


def test_gallery_wires_hold_their_ends_and_pull_the_middle(experiment):
    gallery = experiment("wire_gallery")
    bunny = lattices.data.load("bunny_coarse")
    wire = gallery.flank_wire(bunny, gallery.WIRE_HEIGHT, radius=0.03)
    moved = gallery.pulled(wire)
    np.testing.assert_allclose(moved.evaluate([0.0, 1.0]), wire.curve.evaluate([0.0, 1.0]), atol=1e-12)
    assert (moved.evaluate([0.5]) - wire.curve.evaluate([0.5]))[0, 2] > 0.5 * gallery.PULL
    out = wire.deform(wire.bind(bunny.vertices), moved)
    assert np.abs(out - bunny.vertices).max() > 0.5 * gallery.PULL


def test_wire_benchmark_rows(experiment, monkeypatch):
    bench = experiment("bench_wires")
    rows = bench.run(quick=True, smoke=True)
    assert [row["section"] for row in rows] == ["Wires"] * 3
    assert all(row["median_ms"] > 0 and row["target_ms"] > 0 for row in rows)
    assert all(wire.curve.n_pieces == 200 for wire in bench.wires())
