"""Smoke test of the wrap gallery: its picture (in the shared research run, `research_run`) shows a posed bunny."""

import numpy as np
import pytest
import pyvista as pv

import lattices

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research("wrap_gallery")

MIN_VARIANCE = 10.0
MIN_MODEL_SHARE = 0.01
MODEL_RGB = (0xD9, 0xC7, 0xA3)


def test_wrap_gallery_writes_a_rest_and_a_posed_panel(research_run):
    written = research_run.returned["wrap_gallery"]
    assert written == [research_run.out / "gallery" / "bunny_wrap.png"] and written[0].is_file()
    image = pv.read(str(written[0]))
    pixels = np.asarray(image.point_data.active_scalars, dtype=np.float64)
    assert pixels.var() > MIN_VARIANCE
    rgb = pixels[:, :3].reshape(-1, image.dimensions[0], 3)
    left, right = np.array_split(rgb, 2, axis=1)
    for panel in (left, right):
        assert (np.abs(panel - MODEL_RGB).sum(axis=2) < 200).mean() > MIN_MODEL_SHARE
    assert np.abs(left - right).mean() > 1.0


def test_the_head_turns_and_the_rest_of_the_bunny_stays(experiment):
    gallery = experiment("wrap_gallery")
    mesh, wrap, pose, deformed = gallery.posed_bunny("bunny_coarse", 200)
    shift = np.linalg.norm(deformed - mesh.vertices, axis=1)
    untouched = np.linalg.norm(pose - wrap.rest, axis=1) == 0
    assert untouched.sum() > wrap.rest.shape[0] / 3                 # the pose leaves the lower back alone
    height = mesh.vertices[:, 1]
    assert np.median(shift[height > np.quantile(height, 0.95)]) > 0.02   # the ears move
    assert np.median(shift[height < np.quantile(height, 0.2)]) < 1e-4  # the feet (almost) stay
    assert isinstance(wrap, lattices.Wrap)
    np.testing.assert_allclose(wrap.deform(wrap.bind(mesh.vertices), wrap.rest), mesh.vertices, atol=1e-12)
