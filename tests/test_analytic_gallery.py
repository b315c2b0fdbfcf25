"""The analytic-deformer gallery script draws its panels (in the shared research run, `research_run`)."""

import numpy as np
import pytest

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research("analytic_gallery")



def test_gallery_writes_five_non_blank_panels(research_run):
    import pyvista as pv

    assert research_run.returned["analytic_gallery"] == 0
    image = pv.read(str(research_run.out / "gallery" / "barr_deformations.png"))
    width = image.dimensions[0]
    pixels = np.asarray(image.point_data.active_scalars)[:, :3].reshape(-1, width, 3).astype(int)
    model = np.abs(pixels - [0xD9, 0xC7, 0xA3]).sum(axis=2) < 200
    columns = np.array_split(model, 5, axis=1)
    assert all(column.mean() > 0.005 for column in columns)


def test_the_bar_is_closed_and_the_twist_keeps_its_height(experiment):
    gallery = experiment("analytic_gallery")
    bar = gallery.bar(1)
    edges = np.sort(bar.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)
    twisted = dict(gallery.deformers(4.0))["twist 180 deg"](bar.vertices)
    np.testing.assert_allclose(twisted[:, 2], bar.vertices[:, 2], atol=1e-12)
