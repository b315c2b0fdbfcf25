"""Pictures render off-screen, and the demo writes them."""

import numpy as np

import lattices as lt
from lattices import cli, data, viz


def _image(path):
    import pyvista as pv

    return np.asarray(pv.read(str(path)).point_data.active_scalars)


def test_before_after_draws_the_model_and_the_net(tmp_path):
    mesh = data.load("bunny_coarse")
    lattice = lt.Parallelepiped.around(mesh.vertices, shape=(3, 3, 3))
    pose = lattice.rest * [1.0, 1.3, 1.0]
    path = viz.before_after(tmp_path / "pair.png", mesh, lattice(mesh.vertices, pose), lattice, pose,
                            window_size=(400, 200))
    pixels = _image(path)[:, :3].astype(int)
    model = np.abs(pixels - [0xD9, 0xC7, 0xA3]).sum(axis=1) < 150
    net = np.abs(pixels - [0x2F, 0x5D, 0x8A]).sum(axis=1) < 60
    assert 0.02 < model.mean() < 0.8 and net.mean() > 0.001


def test_lattice_lines_follow_the_pose():
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (3, 2, 2))
    net = viz.lattice_lines(lattice, lattice.rest + 1.0)
    assert net.n_points == 12 and net.n_lines == len(lattice.control_edges) == 2 * 4 + 3 * 2 + 3 * 2
    np.testing.assert_allclose(net.points, lattice.rest + 1.0)


def test_bend_controls_keeps_the_low_end_and_bends_the_high_end():
    net = lt.Parallelepiped([0, 0, 0], np.eye(3), (5, 3, 3)).rest
    bent = cli.bend_controls(net, along=0, toward=1, angle=np.pi / 2)
    low = net[:, 0] == 0
    np.testing.assert_allclose(bent[low], net[low], atol=1e-12)
    high = net[:, 0] == 1
    assert np.all(bent[high, 1] > net[high, 1])
    # Each layer keeps its length along the arc, scaled by its distance from the bend centre.
    radius = 1 / (np.pi / 2)
    center = np.array([0.0, 0.5 + radius])
    distances = np.linalg.norm(bent[:, :2] - center, axis=1)
    np.testing.assert_allclose(distances, radius - (net[:, 1] - 0.5), atol=1e-12)


def test_demo_writes_two_pictures(tmp_path, capsys):
    assert cli.main(["demo", "--model", "bunny_coarse", "--out", str(tmp_path), "--runs", "1"]) == 0
    pngs = sorted(tmp_path.glob("*.png"))
    assert [p.name for p in pngs] == ["bunny_coarse_bernstein_bend.png", "bunny_coarse_bspline_local.png"]
    output = capsys.readouterr().out
    assert "bind" in output and "deform" in output


def test_backends_command_lists_the_registry(capsys):
    assert cli.main(["backends"]) == 0
    assert "parallelepiped" in capsys.readouterr().out
