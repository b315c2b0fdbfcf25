"""Point sources and the padded box: every form a user holds points in gives the same points and the same box."""

import numpy as np
import pytest

import lattices as lt
from lattices import arrays, core, data
from lattices.geometry import points as gp


def _forms(mesh):
    forms = {"array": mesh.vertices, "list": mesh.vertices.tolist(), "Mesh": mesh, "pyvista": mesh.to_pyvista()}
    trimesh = pytest.importorskip("trimesh")
    forms["trimesh"] = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
    return forms


def test_the_padded_box_of_a_mesh_is_the_box_of_its_vertices():
    bunny = data.load("bunny_coarse")
    expected = gp.padded_box(bunny.vertices, 0.05)
    for name, form in _forms(bunny).items():
        got = gp.padded_box(form, 0.05)
        for a, b in zip(got, expected):
            assert a.tobytes() == b.tobytes(), name


def test_the_padded_box_pads_by_the_largest_extent_and_never_collapses():
    points, low, extent = gp.padded_box(np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0]]), 0.5)
    assert low.tolist() == [-1.0, -1.0, -1.0] and extent.tolist() == [3.0, 4.0, 2.002]
    _, low, extent = gp.padded_box(np.ones((4, 2)), 0.0, dim=2)         # one repeated point: a box of size 1e-3
    assert low.tolist() == [1.0, 1.0] and np.all(extent > 0)
    with pytest.raises(lt.InputError, match="padding"):
        gp.padded_box(points, -0.1)


def test_the_moved_helpers_are_the_ones_core_re_exports():
    assert core.read_only is arrays.read_only
    assert core.as_point_source is gp.as_point_source and core.PointSource is gp.PointSource
    assert lt.as_point_source is gp.as_point_source


def test_checked_points_is_as_points_on_both_sides_of_the_compiled_threshold():
    rng = np.random.default_rng(0)
    for n in (10, gp.FAST_COPY, gp.FAST_COPY + 3):
        source = rng.normal(size=(n, 3))
        checked = gp.checked_points(source)
        assert checked.tobytes() == lt.errors.as_points(source).tobytes()
        assert not np.shares_memory(checked, source) and checked.flags.writeable
