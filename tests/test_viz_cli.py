"""Pictures render off-screen, and the demo writes them."""

import numpy as np
import pytest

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


# -- pictures of every deformer ---------------------------------------------------------

def _rgb(path):
    import pyvista as pv

    image = pv.read(str(path))
    return np.asarray(image.point_data.active_scalars, dtype=np.int64)[:, :3].reshape(image.dimensions[1],
                                                                                       image.dimensions[0], 3)


def _share(pixels, colour, within=60):
    return float((np.abs(pixels - np.array(colour)).sum(axis=-1) < within).mean())


def _hex(colour):
    return [int(colour[i:i + 2], 16) for i in (1, 3, 5)]


def test_analytic_deformer_picture_shows_the_model_coloured_by_displacement(tmp_path):
    mesh = data.load("bunny_coarse")
    twist = lt.Twist("y", rate=5.0, origin=mesh.vertices.mean(axis=0))
    path = viz.before_after(tmp_path / "twist.png", mesh, twist(mesh), twist, window_size=(400, 200),
                            color_by="displacement")
    left, right = np.array_split(_rgb(path), 2, axis=1)
    assert _share(left, _hex(viz.MODEL_COLOR), 150) > 0.02                 # the rest model, plain
    not_white = (np.abs(right - 255).sum(axis=-1) > 60).mean()
    assert not_white > 0.05 and _share(right, _hex(viz.MODEL_COLOR), 40) < 0.005   # coloured, with a bar
    assert viz.net_of(twist)["points"].shape == (0, 3)                     # nothing but the model to draw


def test_axial_deformer_picture_draws_its_curve(tmp_path):
    mesh = data.load("bunny_coarse")
    low, high = mesh.bounds
    middle = (low + high) / 2
    axis = lt.CatmullRom(np.linspace([low[0] - 0.05, middle[1], high[2] + 0.05],
                                     [high[0] + 0.05, middle[1], high[2] + 0.05], 5))
    axial = lt.AxialDeformer(axis, radius=0.3)
    pose = axis.control_points + [0.0, 0.1, 0.0] * np.linspace(0, 1, 5)[:, None]
    net = viz.net_of(axial, pose)
    assert net["points"].shape == (5, 3) and len(net["edges"]) == 4 and net["curves"][0].shape[1] == 3
    np.testing.assert_allclose(net["curves"][0][[0, -1]], pose[[0, -1]], atol=1e-12)    # through its ends
    path = viz.before_after(tmp_path / "axial.png", mesh, axial(mesh, pose), axial, pose, window_size=(400, 200))
    for panel in np.array_split(_rgb(path), 2, axis=1):
        assert _share(panel, _hex(viz.CURVE_COLOR)) > 0.001 and _share(panel, _hex(viz.MODEL_COLOR), 150) > 0.02


def test_net_options_hide_the_net_or_keep_only_moved_controls(tmp_path):
    mesh = data.load("bunny_coarse")
    lattice = lt.Parallelepiped.around(mesh.vertices, shape=(4, 4, 4))
    pose = lattice.rest.copy()
    lattice.grid(pose)[1, 3, 2] += [0.0, 0.05, 0.0]
    moved = viz.net_of(lattice, pose, moved_only=True)
    assert moved["moved"].sum() == 1
    np.testing.assert_array_equal(moved["points"][moved["moved"]][0], pose[lattice.index(1, 3, 2)])
    assert len(moved["edges"]) == 5 and len(moved["points"]) == 6           # the moved control and its neighbours
    hidden = viz.before_after(tmp_path / "hidden.png", mesh, lattice(mesh, pose), lattice, pose, net=False,
                              window_size=(300, 150))
    shown = viz.before_after(tmp_path / "shown.png", mesh, lattice(mesh, pose), lattice, pose, moved_only=True,
                             window_size=(300, 150))
    net_colour = _hex(viz.NET_COLOR)
    assert _share(_rgb(hidden), net_colour) == 0 and _share(_rgb(shown), net_colour) > 0


def test_de_casteljau_picture_draws_spine_and_handles():
    ffd = lt.DeCasteljauFFD([0, 0, 0], [0, 0, 2], degree=2)
    net = viz.net_of(ffd)
    assert net["points"].shape == (9, 3) and len(net["edges"]) == 2 + 3 + 3
    np.testing.assert_allclose(net["curves"][0][[0, -1]], [[0, 0, 0], [0, 0, 2]], atol=1e-12)


# -- command line -------------------------------------------------------------------------

def test_version(capsys):
    import pytest

    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"lattices {lt.__version__}"


def test_unknown_model_is_one_line_on_stderr(capsys, tmp_path):
    for model in ("no_such_model", str(tmp_path / "missing.obj")):
        assert cli.main(["demo", "--model", model, "--out", str(tmp_path)]) == 2
        captured = capsys.readouterr()
        assert captured.err.count("\n") == 1 and "Traceback" not in captured.err and model in captured.err
    assert not list(tmp_path.iterdir())


def test_demo_writes_to_its_own_folder_takes_a_mesh_path_and_counts_moved_vertices(tmp_path, monkeypatch, capsys):
    lt.save_mesh(tmp_path / "model.ply", data.load("cow"))
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demo", "--model", "model.ply", "--runs", "1"]) == 0
    assert sorted(p.name for p in (tmp_path / cli.DEMO_OUT).glob("*.png")) == ["model_bernstein_bend.png",
                                                                               "model_bspline_local.png"]
    output = capsys.readouterr().out
    assert str((tmp_path / cli.DEMO_OUT).resolve()) in output
    import re

    moved, still = map(int, re.search(r"(\d+)% of the vertices moved, the other (\d+)%", output).groups())
    assert moved + still == 100 and 0 < moved < 100


def test_quick_research_runs_default_to_their_own_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.research_path("gallery", quick=True).resolve() == tmp_path / cli.QUICK_RESEARCH_OUT / "gallery"
    assert cli.research_path("gallery") == cli.research_path().resolve() / "gallery"
    assert cli.research_path().name == "research" and (cli.research_path().parent / "lattices").is_dir()


# -- the colour bar and stacks (issue 26) ----------------------------------------------------------

def _display_rect(renderer, corners):
    """The screen rectangle (x0, y0, x1, y1) in pixels that ``corners`` project to in ``renderer``."""
    projected = []
    for corner in corners:
        renderer.SetWorldPoint(*corner, 1.0)
        renderer.WorldToDisplay()
        projected.append(renderer.GetDisplayPoint()[:2])
    projected = np.array(projected)
    return (*projected.min(axis=0), *projected.max(axis=0))


def _overlap(a, b):
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _bar_and_models(plotter):
    """The colour bar's viewport and box, and the projected bounding box of each panel's 3-D props, in pixels."""
    from vtkmodules.vtkRenderingAnnotation import vtkScalarBarActor

    width, height = plotter.window_size
    bars, models = [], []
    for renderer in plotter.renderers:
        x0, y0, x1, y1 = renderer.GetViewport()
        overlays = renderer.GetActors2D()
        for actor in [overlays.GetItemAsObject(i) for i in range(overlays.GetNumberOfItems())]:
            if isinstance(actor, vtkScalarBarActor):
                low = actor.GetPositionCoordinate().GetComputedDisplayValue(renderer)
                high = actor.GetPosition2Coordinate().GetComputedDisplayValue(renderer)
                bars.append(((x0 * width, y0 * height, x1 * width, y1 * height), (*low, *high)))
        props = renderer.GetViewProps()
        bounds = [props.GetItemAsObject(i).GetBounds() for i in range(props.GetNumberOfItems())]
        bounds = [b for b in bounds if b is not None and b[0] <= b[1]]
        if bounds:
            b = np.array(bounds)
            low, high = b[:, 0::2].min(axis=0), b[:, 1::2].max(axis=0)
            corners = [[(low, high)[i][0], (low, high)[j][1], (low, high)[k][2]]
                       for i in (0, 1) for j in (0, 1) for k in (0, 1)]
            models.append(_display_rect(renderer, corners))
    return bars, models


def _box_mesh():
    import pyvista as pv

    return lt.Mesh.from_pyvista(pv.Box().triangulate().subdivide(2))


@pytest.mark.parametrize("model", ["cow", "box"])
@pytest.mark.parametrize("window_size", [viz.WINDOW, (400, 200)])
def test_the_colour_bar_stays_off_the_models(tmp_path, model, window_size):
    mesh = data.load("cow") if model == "cow" else _box_mesh()
    if model == "cow":        # a lattice pulling the tail end up, its net reaching the panel's right side
        deformer = lt.Parallelepiped.around(mesh.vertices, shape=(4, 4, 4))
        pose = deformer.rest.copy()
        deformer.grid(pose)[3, :, :, 1] += 0.15
    else:
        deformer, pose = lt.Twist("y", rate=1.0), None
    deformed = deformer(mesh, pose)
    scalars = np.linalg.norm(deformed.vertices - mesh.vertices, axis=1)
    plotter = viz._panels_plotter([(mesh, deformer, None, "rest"), (deformed, deformer, pose, "deformed", scalars)],
                                  window_size)
    try:
        plotter.ren_win.Render()
        bars, models = _bar_and_models(plotter)
        assert len(bars) == 1 and len(models) == 2
        (viewport, box), = bars
        assert viewport[0] <= box[0] and box[2] <= viewport[2] + 1      # the bar lies in its own column ...
        for rect in models:                                            # ... which no model reaches into
            assert not _overlap(rect, viewport) and not _overlap(rect, box)
    finally:
        plotter.close()
    path = viz.before_after(tmp_path / "coloured.png", mesh, deformed, deformer, pose, color_by="displacement",
                            window_size=window_size)
    pixels = _rgb(path)
    assert pixels.shape[:2] == (window_size[1], window_size[0])
    bar_column = pixels[:, -int(window_size[0] * viz.BAR_WEIGHT / (2 * viz.PANEL_WEIGHT + viz.BAR_WEIGHT)):]
    assert _share(bar_column, _hex(viz.MODEL_COLOR), 40) == 0 and (np.abs(bar_column - 255).sum(-1) > 60).any()


def _two_lattices(mesh):
    low, high = mesh.bounds
    middle = (low + high) / 2
    first = lt.Parallelepiped.around(np.vstack([low, [high[0], middle[1], high[2]]]), shape=3)
    second = lt.Parallelepiped.around(np.vstack([[low[0], middle[1], low[2]], high]), shape=(3, 2, 3))
    pose_first, pose_second = first.rest.copy(), second.rest.copy()
    pose_first[first.index(2, 2, 2)] += [0.0, 0.05, 0.0]
    pose_second[second.index(0, 1, 0)] += [0.05, 0.0, 0.0]
    return [lt.Twist(axis="y", rate=0.5, origin=middle), first, second], [{"rate": 0.5}, pose_first, pose_second]


def test_a_stack_draws_the_net_of_every_lattice(tmp_path):
    mesh = data.load("bunny_coarse")
    deformers, poses = _two_lattices(mesh)
    net = viz.net_of(deformers, poses)
    first, second = viz.net_of(deformers[1], poses[1]), viz.net_of(deformers[2], poses[2])
    np.testing.assert_array_equal(net["points"], np.vstack([first["points"], second["points"]]))
    np.testing.assert_array_equal(net["edges"], np.vstack([first["edges"], second["edges"] + len(first["points"])]))
    moved = viz.net_of(deformers, poses, moved_only=True)
    assert moved["moved"].sum() == 2
    moved_pictured = lt.rig.apply(deformers, poses, mesh)
    net_colour = _hex(viz.NET_COLOR)
    for options in ({}, {"moved_only": True}):
        path = viz.before_after(tmp_path / "stack.png", mesh, moved_pictured, deformers, poses,
                                window_size=(400, 200), **options)
        left, right = np.array_split(_rgb(path), 2, axis=1)
        assert _share(left, net_colour) > 0.001 and _share(right, net_colour) > 0.001
    # Each lattice alone draws less net than the stack does.
    alone = viz.before_after(tmp_path / "alone.png", mesh, moved_pictured, deformers[1], poses[1],
                             window_size=(400, 200))
    stacked = viz.before_after(tmp_path / "stacked.png", mesh, moved_pictured, deformers, poses,
                               window_size=(400, 200))
    assert _share(_rgb(stacked), net_colour) > 1.2 * _share(_rgb(alone), net_colour)
    with pytest.raises(lt.InputError, match="one pose per deformer"):
        viz.net_of(deformers, poses[:2])


def test_render_command_draws_every_net_of_a_stack(tmp_path):
    mesh = data.load("bunny_coarse")
    deformers, poses = _two_lattices(mesh)
    lt.rig.save(tmp_path / "stack.json", deformers, poses)
    assert cli.main(["render", "bunny_coarse", str(tmp_path / "stack.json"), "-o", str(tmp_path / "s.png")]) == 0
    left, right = np.array_split(_rgb(tmp_path / "s.png"), 2, axis=1)
    assert _share(left, _hex(viz.NET_COLOR)) > 0.001 and _share(right, _hex(viz.NET_COLOR)) > 0.001
