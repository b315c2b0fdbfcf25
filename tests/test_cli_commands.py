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
    (deformer,), _ = lt.rig.load(out)
    assert deformer.fingerprint == rig_file[2].fingerprint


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
