"""Smoke test of the Dirichlet gallery script (its picture in the shared research run, `research_run`), and what
its pose does."""

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

import lattices

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research("dirichlet_gallery")


def test_dirichlet_gallery_writes_its_picture(research_run):
    written = research_run.returned["dirichlet_gallery"]
    assert [Path(p) for p in written] == [research_run.out / "gallery" / "dirichlet_bunny.png"]
    image = pv.read(str(written[0]))
    pixels = np.asarray(image.point_data.active_scalars, dtype=np.float64)[:, :3]
    rgb = pixels.reshape(-1, image.dimensions[0], 3)
    left, right = np.array_split(rgb, 2, axis=1)
    for panel in (left, right):
        yellowish = (panel[..., 0] > 150) & (panel[..., 1] > 150) & (panel[..., 2] < 120)
        assert yellowish.mean() > 0.001            # the top of the scale: inside the regions
    assert np.abs(left - right).mean() > 1.0       # the posed panel differs from the rest one


def test_dirichlet_gallery_moves_only_the_regions_it_paints(experiment):
    gallery = experiment("dirichlet_gallery")
    bunny = lattices.data.load("bunny_coarse")
    lattice, pose, moved, influence, deformed = gallery.posed_bunny(bunny, controls=60)
    region = influence > 0
    shift = np.linalg.norm(deformed - bunny.vertices, axis=1)
    assert shift.max() > 0.05 and 0.01 < region.mean() < 0.9
    support = np.asarray(abs(lattice.bind(bunny.vertices).weights[:, moved]).sum(axis=1)).ravel() > 0
    assert np.all(support[region]) and np.all(shift[~support] == 0.0)
    assert shift[region].mean() > 10 * shift[support & ~region].mean()
    still = np.setdiff1d(np.arange(lattice.n_controls), moved)
    np.testing.assert_array_equal(pose[still], lattice.rest[still])
