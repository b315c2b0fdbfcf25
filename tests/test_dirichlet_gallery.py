"""Smoke test of the Dirichlet gallery script, and what its pose does."""

from pathlib import Path

import numpy as np
import pyvista as pv

import lattices


def test_dirichlet_gallery_writes_its_picture(tmp_path, experiment):
    written = experiment("dirichlet_gallery").main(["--quick", "--out", str(tmp_path)])
    assert [Path(p) for p in written] == [tmp_path / "dirichlet_bunny.png"]
    image = pv.read(str(written[0]))
    pixels = np.asarray(image.point_data.active_scalars, dtype=np.float64)[:, :3]
    red = np.abs(pixels - (0xC8, 0x55, 0x3D)).sum(axis=1) < 120
    assert red.mean() > 0.002                      # the natural-neighbour regions are painted


def test_dirichlet_gallery_moves_only_the_regions_it_paints(experiment):
    gallery = experiment("dirichlet_gallery")
    bunny = lattices.data.load("bunny_coarse")
    lattice, pose, moved, region, deformed = gallery.posed_bunny(bunny, controls=60)
    shift = np.linalg.norm(deformed - bunny.vertices, axis=1)
    assert shift.max() > 0.05 and 0.01 < region.mean() < 0.9
    support = np.asarray(abs(lattice.bind(bunny.vertices).weights[:, moved]).sum(axis=1)).ravel() > 0
    assert np.all(support[region]) and np.all(shift[~support] == 0.0)
    assert shift[region].mean() > 10 * shift[support & ~region].mean()
    still = np.setdiff1d(np.arange(lattice.n_controls), moved)
    np.testing.assert_array_equal(pose[still], lattice.rest[still])
