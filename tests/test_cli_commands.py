"""The command line: apply, render, info, convert, research NAMES, edit; one-line errors; --help everywhere."""

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import lattices as lt
from lattices import cli, data, viz


@pytest.fixture
def rig_file(tmp_path):
    mesh = data.load("bunny_coarse")
    lattice = lt.Parallelepiped.around(mesh.vertices, shape=(3, 3, 3))
    pose = lattice.rest.copy()
    pose[lattice.index(2, 2, 1)] += [0.1, 0.2, 0.0]
    path = tmp_path / "rig.json"
    lt.rig.save(path, [lattice, lt.Twist(axis="y", rate=0.8)], [pose, {"rate": 0.8}])
    return path, mesh, lattice, pose


def test_apply_writes_the_deformed_mesh_with_the_same_faces(tmp_path, rig_file, capsys):
    path, mesh, lattice, pose = rig_file
    out = tmp_path / "out.ply"
    assert cli.main(["apply", str(path), "bunny_coarse", "-o", str(out)]) == 0
    written = lt.load_mesh(out)
    assert np.array_equal(written.faces, mesh.faces)
    twist = lt.Twist(axis="y", rate=0.8)
    expected = twist(lattice(mesh.vertices, pose))
    np.testing.assert_allclose(written.vertices, expected, atol=1e-6)       # PLY stores float32
    assert "wrote" in capsys.readouterr().out
    assert cli.main(["apply", str(path), "bunny_coarse", "-o", str(tmp_path / "q.vtp"), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    assert np.array_equal(lt.load_mesh(tmp_path / "q.vtp").vertices, expected)


def test_convert_and_info(tmp_path, capsys):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=(2, 2, 3))
    pose = lattice.rest + [0.0, 0.0, 0.1]
    lt.rig.write_pygem_prm(tmp_path / "p.prm", lattice, pose)
    assert cli.main(["convert", str(tmp_path / "p.prm"), str(tmp_path / "p.json")]) == 0
    (again,), (pose_again,) = lt.rig.load(tmp_path / "p.json")
    np.testing.assert_allclose(pose_again, pose, atol=1e-15)
    lattice.bind(lattice.rest).save(tmp_path / "b.npz")
    capsys.readouterr()
    for target, word in (("p.json", "12 of 12 controls moved"), ("p.prm", "Parallelepiped"),
                         ("b.npz", "binding"), ("bunny_coarse", "vertices")):
        assert cli.main(["info", str(tmp_path / target) if "." in target else target]) == 0
        assert word in capsys.readouterr().out


def test_render_draws_before_and_after(tmp_path, rig_file):
    path, *_ = rig_file
    out = tmp_path / "r.png"
    assert cli.main(["render", "bunny_coarse", str(path), "-o", str(out)]) == 0
    assert out.stat().st_size > 1000


@pytest.mark.parametrize("argv", [
    ["apply", "missing.json", "bunny_coarse", "-o", "out.ply"],
    ["apply", "{rig}", "nosuchmodel", "-o", "out.ply"],
    ["apply", "{rig}", "bunny_coarse", "-o", "out.xyz"],
    ["apply", "{rig}", "bunny_coarse", "-o", "no/such/folder/out.ply"],
    ["apply", "{bad}", "bunny_coarse", "-o", "out.ply"],
    ["info", "thing.docx"],
    ["info", "{bad}"],
    ["convert", "{rig}", "out.json"],
    ["render", "bunny_coarse", "-o", "picture.jpg"],
])
def test_user_errors_print_one_line_and_exit_non_zero(tmp_path, rig_file, argv, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.json").write_text('{"format": "lattices-rig", "version": 99, "deformers": []}')
    argv = [a.format(rig=rig_file[0], bad=tmp_path / "bad.json") for a in argv]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"lattices {argv[0]}: error: ") and "Traceback" not in captured.err
    assert not (tmp_path / "out.ply").exists() and not (tmp_path / "out.json").exists()


def test_errors_from_a_real_process_have_no_traceback(tmp_path):
    result = subprocess.run([sys.executable, "-m", "lattices.cli", "apply", str(tmp_path / "none.json"),
                             "bunny_coarse", "-o", str(tmp_path / "o.ply")], capture_output=True, text=True)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_help_works_for_every_command(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([command, "--help"])
    assert exit_info.value.code == 0
    assert f"lattices {command}" in capsys.readouterr().out


def test_research_runs_only_the_named_scripts_into_out(tmp_path, monkeypatch):
    ran = []
    import importlib

    real = importlib.import_module

    class Fake:
        def __init__(self, name):
            self.name = name

        def main(self, options):
            ran.append((self.name, options))

    monkeypatch.setattr(importlib, "import_module", lambda name: Fake(name) if name == "wrap_gallery" else real(name))
    assert cli.main(["research", "wrap_gallery", "--quick", "--out", str(tmp_path)]) == 0
    assert ran == [("wrap_gallery", ["--quick", "--out", str(tmp_path / "gallery")])]
    assert (tmp_path / "index.md").exists() or any(tmp_path.iterdir())
    with pytest.raises(SystemExit):
        cli.main(["research", "nonesuch", "--quick", "--out", str(tmp_path)])


def test_edit_command_saves_the_rig_on_exit(tmp_path, rig_file):
    out = tmp_path / "edited.json"
    assert cli.main(["edit", "bunny_coarse", str(rig_file[0]), "-o", str(out), "--off-screen"]) == 0
    (deformer, twist), (pose, twist_pose) = lt.rig.load(out)           # the whole stack, the twist kept
    assert deformer.fingerprint == rig_file[2].fingerprint and isinstance(twist, lt.Twist)
    assert np.array_equal(pose, rig_file[3]) and twist_pose == {"rate": 0.8}


# -- the editor ------------------------------------------------------------------
@pytest.mark.parametrize("build", [
    lambda mesh: lt.Parallelepiped.around(mesh.vertices, shape=3),
    lambda mesh: lt.Wire(lt.CatmullRom(np.linspace(mesh.vertices.min(0), mesh.vertices.max(0), 5)), radius=0.2),
])
def test_dragging_a_control_through_the_widget_moves_the_model_as_deform_does(tmp_path, build):
    mesh = data.load("bunny_coarse")
    deformer = build(mesh)
    editor = viz.edit(deformer, mesh, off_screen=True, rig_path=tmp_path / "e.json")
    handles, put = viz.handles_of(deformer, deformer.pose)
    index = len(handles) - 2
    target = handles[index] + [0.05, -0.03, 0.02]
    widget = editor.widgets[index]
    widget.SetCenter(*target)
    widget.InvokeEvent("EndInteractionEvent")             # what releasing the sphere does
    handles[index] = target
    expected = deformer.deform(deformer.bind(mesh.vertices), put(handles))
    assert np.array_equal(editor.points, expected) and not np.array_equal(editor.points, mesh.vertices)
    np.testing.assert_array_equal(np.asarray(editor.surface.points), expected)
    assert editor.undo() and not editor.undo()
    rest = deformer.deform(deformer.bind(mesh.vertices), deformer.pose)
    assert np.array_equal(editor.points, rest)
    editor.drag(0, handles[0] + 0.01)
    editor.close()
    (saved,), (pose,) = lt.rig.load(tmp_path / "e.json")
    assert np.array_equal(saved.deform(saved.bind(mesh.vertices), pose), editor.points)


def test_the_editor_refuses_deformers_without_points():
    with pytest.raises(lt.InputError, match="no control points"):
        viz.edit(lt.Twist(rate=1.0), data.load("bunny_coarse"), off_screen=True)


# -- fuzzing the arguments ---------------------------------------------------------------
_words = st.sampled_from(["apply", "render", "info", "convert", "backends", "-o", "--quiet", "--quick", "x.json",
                          "x.prm", "x.ply", "bunny_coarse", "", "--out", "nope", "x.npz", "-"])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=st.lists(_words | st.text(max_size=6), max_size=5))
def test_fuzzed_arguments_are_refused_cleanly(tmp_path, argv, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.json").write_text("{}")
    (tmp_path / "x.prm").write_text("[Box info]\n")
    (tmp_path / "x.npz").write_bytes(b"PK\x03\x04broken")
    try:
        code = cli.main(argv)
    except SystemExit as exc:                          # argparse: usage errors exit 2
        code = exc.code
    assert code in (0, 2)
    if code == 2:
        assert "Traceback" not in capsys.readouterr().err


# -- issue 26: the command line and files ------------------------------------------------------
def _one_error_line(capsys, command):
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"lattices {command}: error: "), captured.err
    return lines[0]


@pytest.mark.parametrize("environ,platform,refused", [
    ({}, "linux", True),
    ({"DISPLAY": ""}, "linux", True),
    ({"DISPLAY": ":0"}, "linux", False),
    ({"WAYLAND_DISPLAY": "wayland-0"}, "linux", False),
    ({"DISPLAY": ":0", "PYVISTA_OFF_SCREEN": "true"}, "linux", True),
    ({}, "darwin", False),
    ({"PYVISTA_OFF_SCREEN": "True"}, "win32", True),
])
def test_display_problem_reads_the_environment(environ, platform, refused):
    problem = cli.display_problem(environ, platform)
    assert (problem is not None) == refused
    if refused:
        assert "\n" not in problem and ("DISPLAY" in problem or "off-screen" in problem)


@pytest.mark.parametrize("mesh", ["bunny_coarse", "missing.ply"])
def test_edit_without_a_display_says_so_before_loading_and_writes_nothing(tmp_path, monkeypatch, capsys, mesh):
    monkeypatch.chdir(tmp_path)
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "PYVISTA_OFF_SCREEN"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert cli.main(["edit", mesh]) == 2
    assert "display" in _one_error_line(capsys, "edit")       # not "does not exist": nothing was loaded
    assert list(tmp_path.iterdir()) == []


def test_edit_with_a_display_opens_the_window_and_saves(tmp_path, monkeypatch, rig_file, capsys):
    shown = []
    monkeypatch.setattr(cli, "display_problem", lambda: None)
    monkeypatch.setattr(viz.Editor, "show", lambda editor: shown.append(editor))
    out = tmp_path / "edited.json"
    assert cli.main(["edit", "bunny_coarse", str(rig_file[0]), "-o", str(out)]) == 0
    assert len(shown) == 1 and out.is_file() and "wrote" in capsys.readouterr().out


def _stack(mesh):
    """Twist, a lattice on the low half, Bend, a lattice on the high half: two editable, two analytic."""
    low, high = mesh.bounds
    middle = (low + high) / 2
    first = lt.Parallelepiped.around(np.vstack([low, [high[0], middle[1], high[2]]]), shape=3)
    second = lt.Parallelepiped.around(np.vstack([[low[0], middle[1], low[2]], high]), shape=(3, 2, 3))
    deformers = [lt.Twist(axis="y", rate=0.5, origin=middle), first, lt.Bend(rate=0.3), second]
    poses = [{"rate": 0.5}, first.rest.copy(), {"rate": 0.3}, second.rest.copy()]
    return deformers, poses


def test_a_stack_is_edited_through_its_lattices_and_keeps_the_rest(tmp_path):
    mesh = data.load("bunny_coarse")
    deformers, poses = _stack(mesh)
    assert viz.editable(deformers) == [1, 3]
    editor = viz.edit(deformers, mesh, poses, rig_path=tmp_path / "stack.json", off_screen=True)
    np.testing.assert_array_equal(editor.points, lt.rig.apply(deformers, poses, mesh.vertices))
    n_first = deformers[1].n_controls
    assert len(editor.handles) == n_first + deformers[3].n_controls
    # A control of the first lattice: every later stage binds what moved, as the rig's own apply does.
    editor.drag(n_first - 1, editor.handles[n_first - 1] + [0.02, 0.05, -0.01])
    editor.drag(n_first + 2, editor.handles[n_first + 2] + [0.0, -0.03, 0.02])
    expected = lt.rig.apply(deformers, editor.poses, mesh.vertices)
    assert np.array_equal(editor.points, expected) and not np.array_equal(editor.points, editor._inputs[1])
    assert editor.poses[0] is poses[0] and editor.poses[2] is poses[2]            # analytic poses untouched
    moved = [int(np.any(editor.poses[k] != deformers[k].rest, axis=1).sum()) for k in (1, 3)]
    assert moved == [1, 1]
    editor.save()
    saved, saved_poses = lt.rig.load(tmp_path / "stack.json")
    assert [type(d).__name__ for d in saved] == ["Twist", "Parallelepiped", "Bend", "Parallelepiped"]
    assert [d.fingerprint for d in saved] == [d.fingerprint for d in deformers]
    np.testing.assert_array_equal(lt.rig.apply(saved, saved_poses, mesh.vertices), expected)
    assert editor.undo() and editor.undo() and not editor.undo()
    np.testing.assert_array_equal(editor.points, lt.rig.apply(deformers, poses, mesh.vertices))
    editor.close()


def test_edit_command_on_a_stack_with_analytic_deformers(tmp_path, capsys):
    mesh = data.load("bunny_coarse")
    deformers, poses = _stack(mesh)
    lt.rig.save(tmp_path / "stack.json", deformers, poses)
    out = tmp_path / "edited.json"
    assert cli.main(["edit", "bunny_coarse", str(tmp_path / "stack.json"), "-o", str(out), "--off-screen"]) == 0
    assert "edited [1], [3]; 2 driven by parameters kept" in capsys.readouterr().out
    saved, _ = lt.rig.load(out)
    assert [d.fingerprint for d in saved] == [d.fingerprint for d in deformers]
    lt.rig.save(tmp_path / "analytic.json", [lt.Twist(rate=1.0), lt.Bend(rate=0.2)])
    assert cli.main(["edit", "bunny_coarse", str(tmp_path / "analytic.json"), "-o", str(tmp_path / "a.json"),
                     "--off-screen"]) == 2
    assert "no deformer of the stack has control points" in _one_error_line(capsys, "edit")
    assert not (tmp_path / "a.json").exists()


def test_apply_refuses_a_folder_as_output_before_the_work(tmp_path, rig_file, capsys):
    folder = tmp_path / "out.ply"
    folder.mkdir()
    assert cli.main(["apply", str(rig_file[0]), "bunny_coarse", "-o", str(folder)]) == 2
    assert "folder" in _one_error_line(capsys, "apply") and list(folder.iterdir()) == []
    # Before the work: with a mesh that does not exist, only the early check of -o can name the folder.
    assert cli.main(["apply", str(rig_file[0]), str(tmp_path / "missing.ply"), "-o", str(folder)]) == 2
    assert "folder" in _one_error_line(capsys, "apply")


def test_apply_refuses_a_result_a_float32_file_cannot_hold(tmp_path, capsys):
    huge = lt.Affine(matrix=np.eye(3) * 1e40)
    lt.rig.save(tmp_path / "huge.json", huge)
    assert cli.main(["apply", str(tmp_path / "huge.json"), "bunny_coarse", "-o", str(tmp_path / "out.ply")]) == 2
    assert "float32" in _one_error_line(capsys, "apply") and not (tmp_path / "out.ply").exists()
    assert cli.main(["apply", str(tmp_path / "huge.json"), "bunny_coarse", "-o", str(tmp_path / "out.vtp")]) == 0
    written = lt.load_mesh(tmp_path / "out.vtp").vertices
    np.testing.assert_array_equal(written, huge(data.load("bunny_coarse").vertices))


def test_garbage_mesh_files_are_one_line_from_a_real_process(tmp_path):
    (tmp_path / "garbage.ply").write_bytes(b"\x00garbage\xff" * 20)
    result = subprocess.run([sys.executable, "-m", "lattices", "info", str(tmp_path / "garbage.ply")],
                            capture_output=True, text=True)
    lines = [line for line in result.stderr.splitlines() if "TBB" not in line and "warnings.warn" not in line]
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert "could not be read" in lines[0] and "garbage.ply" in lines[0] and "at least one point" not in lines[0]


@pytest.fixture
def solver_file(tmp_path):
    """A tet mesh of the bunny's box as .vtu with a point field T and a cell field."""
    meshio = pytest.importorskip("meshio")
    low, high = data.load("bunny_coarse").bounds
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    points = low + (high - low) * (0.1 + 0.8 * corners)
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
    path = tmp_path / "box.vtu"
    meshio.write(path, meshio.Mesh(points, [("tetra", tets)], point_data={"T": np.arange(8.0) * 1.5},
                                   cell_data={"zone": [np.arange(6)]}))
    return path, points, tets


@pytest.mark.parametrize("suffix", [".vtu", ".msh"])
def test_apply_takes_and_writes_volume_formats_with_their_data(tmp_path, rig_file, solver_file, suffix, capsys):
    meshio = pytest.importorskip("meshio")
    path, points, tets = solver_file
    out = tmp_path / f"out{suffix}"
    assert cli.main(["apply", str(rig_file[0]), str(path), "-o", str(out)]) == 0
    written = meshio.read(out)
    deformers, poses = lt.rig.load(rig_file[0])
    np.testing.assert_array_equal(written.points, lt.rig.apply(deformers, poses, points))
    assert [b.type for b in written.cells] == ["tetra"] and np.array_equal(written.cells[0].data, tets)
    np.testing.assert_array_equal(written.point_data["T"], np.arange(8.0) * 1.5)
    np.testing.assert_array_equal(np.ravel(written.cell_data["zone"][0]), np.arange(6))


def test_info_and_render_take_volume_formats(tmp_path, rig_file, solver_file, capsys):
    path, _, _ = solver_file
    assert cli.main(["info", str(path)]) == 0
    output = capsys.readouterr().out
    assert "8 vertices" in output and "6 tetra" in output and "T (8,)" in output and "zone" in output
    assert cli.main(["render", str(path), str(rig_file[0]), "-o", str(tmp_path / "box.png")]) == 0
    assert (tmp_path / "box.png").stat().st_size > 1000


def test_info_shows_each_pose_whatever_form_it_was_written_in(tmp_path, capsys):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    pose = lattice.rest.copy()
    pose[lattice.index(1, 2, 0)] += [0.0, 0.1, 0.0]
    document = lt.rig.to_json([lattice, lt.Twist(axis="y", rate=0.0)], [pose, {"rate": 2.5}])
    document["deformers"][0]["pose"] = pose.tolist()                 # a hand-written plain nested list
    (tmp_path / "rig.json").write_text(json.dumps(document))
    assert cli.main(["info", str(tmp_path / "rig.json")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith("  [0] Parallelepiped(") and lines[1].endswith("1 of 27 controls moved")
    assert lines[2].startswith("  [1] Twist(axis='y')") and lines[2].endswith("pose rate=2.5")


def test_pose_summary_of_wires_counts_curve_points_and_shows_strength():
    wire = lt.Wire(lt.CatmullRom(np.linspace([0, 0, 0], [1, 1, 1], 4)), radius=0.2)
    curve = np.array(wire.rest["curve"])
    curve[2] += 0.1
    assert cli.pose_summary(wire, {"curve": curve, "strength": 1.0}) == "1 of 4 controls moved, strength=1"
