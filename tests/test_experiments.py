"""Smoke tests of the gallery scripts (their pictures and return values from the shared research run,
`research_run`: smoke size, quick under ``-m slow``) and checks of the poses they draw."""

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

import lattices

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research(
    "extended_gallery", "tetrahedral_gallery", "scattered_gallery", "catmull_clark_gallery")


#: Least pixel variance of a picture that shows something (a blank one has 0).
MIN_VARIANCE = 10.0
#: Share of a panel's pixels that must show the model.
MIN_MODEL_SHARE = 0.01
MODEL_RGB = (0xD9, 0xC7, 0xA3)


def _assert_before_after(pngs):
    """Each picture shows the model in both panels, and the posed panel differs from the rest one."""
    for png in pngs:
        image = pv.read(str(png))
        pixels = np.asarray(image.point_data.active_scalars, dtype=np.float64)
        assert pixels.var() > MIN_VARIANCE, png.name
        rgb = pixels[:, :3].reshape(-1, image.dimensions[0], 3)
        left, right = np.array_split(rgb, 2, axis=1)
        for panel in (left, right):
            model = np.abs(panel - MODEL_RGB).sum(axis=2) < 200
            assert model.mean() > MIN_MODEL_SHARE, png.name
        assert np.abs(left - right).mean() > 1.0, png.name       # the posed panel differs from the rest one


def _written(research_run, script, names):
    """The pictures ``script`` wrote into the run's gallery: its return value, checked against ``names``."""
    gallery = research_run.out / "gallery"
    written = [Path(p) for p in research_run.returned[script]]
    assert sorted(written) == sorted(gallery / name for name in names) and all(p.is_file() for p in written)
    return written


def test_extended_gallery_writes_two_pictures(research_run):
    _assert_before_after(_written(research_run, "extended_gallery",
                                  ["extended_edited_bunny.png", "extended_cylinder_twist.png"]))


def test_extended_gallery_poses(experiment):
    gallery = experiment("extended_gallery")
    bunny = lattices.data.load("bunny_coarse")
    lattice, pose, deformed = gallery.edited_bunny(bunny)
    assert lattice.extraction is not None and lattice.degree == (3, 3, 1)
    np.testing.assert_array_equal(lattice(bunny.vertices, lattice.rest), bunny.vertices)
    shift = deformed - bunny.vertices
    assert shift[:, 0].min() < -0.1 and np.abs(shift[:, 1:]).max() < 1e-12      # bent along x only
    tube = gallery.cylinder_mesh(1)
    lattice, pose, deformed = gallery.twisted_cylinder(tube)
    np.testing.assert_allclose(deformed[:, 2], tube.vertices[:, 2], atol=1e-12)  # heights kept
    radius = np.linalg.norm(deformed[:, :2], axis=1) / np.linalg.norm(tube.vertices[:, :2], axis=1).clip(1e-9)
    middle = np.abs(tube.vertices[:, 2] - gallery.HEIGHT / 2) < 0.2
    assert radius[middle & (np.linalg.norm(tube.vertices[:, :2], axis=1) > 0.5)].min() > 1.2  # the bulge


def test_tetrahedral_gallery_writes_two_pictures(research_run):
    _assert_before_after(_written(research_run, "tetrahedral_gallery",
                                  ["tetrahedral_bunny.png", "tetrahedral_bunny_quadratic.png"]))


def test_tetrahedral_gallery_pose_twists_about_the_vertical(experiment):
    gallery = experiment("tetrahedral_gallery")
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 1], [0, 1, 0]])
    lattice = lattices.Tetrahedral(vertices, [[0, 1, 3, 2]])
    pose = gallery.twist_pose(lattice)
    np.testing.assert_allclose(pose[:, 1], lattice.rest[:, 1])                 # heights kept
    np.testing.assert_allclose(pose[[0, 1, 2]], lattice.rest[[0, 1, 2]])       # the bottom stays


def test_scattered_gallery_writes_the_rbf_and_cage_pictures(research_run):
    written = _written(research_run, "scattered_gallery", ["bunny_cage_coordinates.png", "bunny_rbf_pose.png"])
    for png in written:
        image = pv.read(str(png))
        pixels = np.asarray(image.point_data.active_scalars, dtype=np.float64)
        assert pixels.var() > MIN_VARIANCE, png.name
        rgb = pixels[:, :3].reshape(-1, image.dimensions[0], 3)
        panels = np.array_split(rgb, 2 if "rbf" in png.name else 3, axis=1)
        for panel in panels:
            assert (np.abs(panel - MODEL_RGB).sum(axis=2) < 200).mean() > MIN_MODEL_SHARE, png.name
        assert np.abs(panels[0] - panels[1]).mean() > 1.0, png.name


def test_scattered_gallery_poses_interpolate_and_agree_at_rest(experiment):
    gallery = experiment("scattered_gallery")
    bunny = lattices.data.load("bunny_coarse")
    rbf, pose, moved = gallery.rbf_pose(bunny)
    np.testing.assert_allclose(rbf(rbf.rest, pose), pose, atol=1e-9)      # the controls are interpolated
    assert np.abs(moved - bunny.vertices).max() > 0.02


def test_catmull_clark_gallery_writes_its_picture(research_run):
    _assert_before_after(_written(research_run, "catmull_clark_gallery", ["catmull_clark_cow.png"]))


def test_catmull_clark_gallery_lattice_branches_and_holds_the_cow(experiment):
    gallery = experiment("catmull_clark_gallery")
    cow = lattices.data.load("cow")
    lattice, pose, deformed = gallery.posed_cow(cow, levels=1)
    assert lattice.bind(cow.vertices).inside.all()
    assert lattice.mesh.extraordinary_edge.any()          # not a box
    np.testing.assert_array_equal(lattice(cow.vertices, lattice.rest), cow.vertices)
    moved = np.linalg.norm(deformed - cow.vertices, axis=1)
    middle = np.abs(cow.vertices[:, 2]) < 0.1              # the middle of the body stays
    assert moved.max() > 0.1 and np.median(moved[middle]) < 0.02
