"""Smoke tests of the application scripts (their output from the shared research run, `research_run`: smoke
size, and quick size under ``-m slow``) and checks of what they measure."""

import re

import numpy as np
import pytest
import pyvista as pv

import lattices as lt

#: The experiment scripts whose output (in the shared `research_run`) these tests read.
pytestmark = pytest.mark.research(
    "app_face", "app_wrinkles", "app_flexible_skeleton", "app_wrap_skinning", "app_stitching", "compare_backends", "skinning_gallery")

#: Least pixel variance of a picture that shows something (a blank one has 0).
MIN_VARIANCE = 10.0


def run(research_run, name):
    """The report of application ``name`` from the shared research run (`research_run`), its pictures checked."""
    folder = research_run.out / "applications"
    report = (folder / f"{name}.md").read_text()
    assert "## What this run ran on" in report and "seed 0" in report and "numpy" in report
    for picture in re.findall(r"\]\(([\w.]+\.png)\)", report):
        image = pv.read(str(folder / picture))
        assert np.asarray(image.point_data.active_scalars, dtype=np.float64).var() > MIN_VARIANCE, picture
    return report


def test_signed_volume_and_tube_match_the_polygonal_prism(experiment):
    kit = experiment("application_report")
    mesh = kit.tube(2.0, 0.5, rings=5, sides=12)
    prism = 2.0 * 12 / 2 * 0.5 ** 2 * np.sin(2 * np.pi / 12)       # closed form: a regular 12-gon prism
    assert abs(kit.signed_volume(mesh.vertices, mesh.faces) - prism) < 1e-12
    assert abs(kit.signed_volume(mesh.vertices, mesh.faces[:, ::-1]) + prism) < 1e-12
    shifted = mesh.vertices + [3.0, -2.0, 1.0]                     # independent of the origin
    assert abs(kit.signed_volume(shifted, mesh.faces) - prism) < 1e-12


def test_face_domain_curves_keep_the_lips_apart(research_run, experiment):
    face = experiment("app_face")
    report = run(research_run, "app_face")
    mesh, lips, rows = face.face(25, 31)
    rest = np.asarray(mesh.vertices)
    gaps = {}
    for domains in (False, True):
        rig = face.build(rows, domains)
        gaps[domains] = face.separation(rig(rest, face.expression(rig, mouth=1.0)), lips)[0]
    rest_gap = face.separation(rest, lips)[0]
    assert gaps[True] > rest_gap + 1.5 * face.OPEN          # both lips follow their own wire
    assert gaps[False] < rest_gap + 0.5 * face.OPEN         # without domain curves they hold each other back
    assert "Lip separation" in report


def test_wrinkles_grow_with_compression(research_run, experiment):
    report = run(research_run, "app_wrinkles")
    wrinkles = experiment("app_wrinkles")
    mesh = wrinkles.skin(51, 11)
    rest = np.asarray(mesh.vertices)
    np.testing.assert_allclose(wrinkles.measured_compression(rest, wrinkles.squeeze(rest, 0.3), 0.0), 0.3, atol=0.01)
    rows = [line.split("|") for line in report.splitlines() if re.match(r"\| 0(\.\d+)? \|", line)]
    heights = [float(row[4]) for row in rows]
    assert len(heights) == len(wrinkles.COMPRESSIONS) and abs(heights[0]) < 1e-12 and np.all(np.diff(heights) > 0)


def test_flexible_skeleton_wire_keeps_more_volume(research_run, experiment):
    report = run(research_run, "app_flexible_skeleton")
    line = next(line for line in report.splitlines() if line.startswith("| elbow (one joint) | 90 |"))
    lbs, wire = (float(cell.strip(" %")) for cell in line.split("|")[3:5])
    assert lbs < 0 and abs(wire) < abs(lbs)


def test_wrap_skinning_report_and_stitched_control_meshes(research_run, experiment):
    report = run(research_run, "app_wrap_skinning")
    assert "## Findings" in report and "| made by |" in report and "| weight exponent |" in report
    rows = {line.split("|")[1].strip(): line.split("|") for line in report.splitlines()
            if line.startswith(("| quadric decimation", "| coarse hull"))}
    direct, hull = (float(rows["coarse hull"][k].strip(" %")) for k in (8, 9))
    assert direct < 0 and abs(hull) < abs(direct)          # Singh and Kokkevis's claim, with a control mesh like the skin
    app = experiment("app_wrap_skinning")
    arm = experiment("application_report").tube(app.LENGTH, app.RADIUS, 21, 8)
    parts = app.arm_parts(arm)
    assert sum(p.n_faces for p in parts) == arm.n_faces            # the cuts split the skin exactly
    for vertices, faces in (app.decimated(parts, 40), app.hull(8)):
        edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        _, uses = np.unique(edges, axis=0, return_counts=True)
        assert (uses == 2).all()                                    # stitched into one closed control mesh
    vertices, faces = app.hull(8)
    assert set(app.CUTS) <= set(np.round(vertices[:, 0], 12))       # the hull has rings at the cuts
    assert app.span_along_arm(vertices, faces) < app.CUTS[0]       # and no face across a part


def test_wrap_skinning_follows_a_rigid_motion_of_the_skeleton_exactly(experiment):
    """Every bone moved by the same rigid motion: the skin through the wrap moves rigidly with it."""
    app = experiment("app_wrap_skinning")
    arm = experiment("application_report").tube(app.LENGTH, app.RADIUS, 21, 8)
    bones, _ = app.skeleton()
    turn = experiment("application_report").turn_z(0.7) @ np.array([[1.0, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]])
    moved = np.tile(np.hstack([turn, [[0.5], [-1.0], [2.0]]]), (bones.n_bones, 1, 1))
    for frame in ("affine", "rigid"):
        wrap = app.wrap_of(*app.hull(8), frame=frame)
        carried, _ = app.through_wrap(arm, wrap, bones, moved)
        np.testing.assert_allclose(carried, arm.vertices @ turn.T + [0.5, -1.0, 2.0], atol=1e-12)


def test_self_intersecting_faces_counts_a_crossing(experiment):
    app = experiment("app_wrap_skinning")
    square = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    crossing = np.array([[0.2, 0.2, -1.0], [0.3, 0.2, 1.0], [0.2, 0.3, 1.0]])   # pierces the first triangle
    apart = crossing + [0.0, 0.0, 5.0]
    for other, expected in ((crossing, 2), (apart, 0)):
        assert app.self_intersecting_faces(np.vstack([square, other]), [[0, 1, 2], [3, 4, 5]]) == expected


def test_stitching_gap_stays_zero(research_run, experiment):
    report = run(research_run, "app_stitching")
    rows = [line.split("|") for line in report.splitlines() if line.startswith(("| lift", "| sideways", "| S-curve"))]
    assert len(rows) == 3
    for row in rows:
        assert float(row[2]) < 1e-12 and float(row[3]) > 1e-3


def test_compare_backends_covers_every_backend(research_run):
    out = research_run.out / "comparison.md"
    report = out.read_text()
    for name in lt.available_backends():
        assert f"| bunny_coarse | {name} |" in report
    for target in ("bend", "twist", "bump"):
        assert (out.parent / "comparison" / f"{target}.png").is_file() and f"comparison/{target}.png" in report


def test_compare_backends_fit_beats_controls_on_the_target(experiment):
    """The least-squares pose is no worse on its samples than the target at the controls, and reproduces an
    affine map wherever the weights are a partition of unity over the controls everywhere."""
    compare = experiment("compare_backends")
    points = np.asarray(lt.data.load("bunny_coarse").vertices)[::10]
    A = np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.05, 0.0, 1.0]])
    maps = dict(compare.targets(points), affine=lambda p: p @ A.T)
    for name, cls in lt.available_backends().items():
        if name == "tetrahedral":
            continue                                   # its cage build (pytetwild) is slow; the suite covers it
        deformer = cls.around(points, controls=27)
        binding = deformer.bind(points)
        for target, T in maps.items():
            fit = deformer.deform(binding, compare.fitted_pose(deformer, binding, T(points)))
            rest = np.asarray(deformer.rest)
            at_controls = deformer.deform(binding, T(rest))
            # The damped fit minimises |W d - g|^2 + damp^2 |d|^2: no worse than d = T(rest) - rest by more than
            # that pose's damping term.
            slack = compare.DAMP ** 2 * np.sum((T(rest) - rest) ** 2) + 1e-12
            assert np.sum((fit - T(points)) ** 2) <= np.sum((at_controls - T(points)) ** 2) + slack, (name, target)
        if np.allclose(np.asarray(binding.weights.sum(axis=1)).ravel(), 1.0, atol=1e-9):
            np.testing.assert_allclose(fit, T(points), atol=2e-3, err_msg=name)


def test_skinning_gallery_turns_the_head_only(research_run, experiment):
    gallery = experiment("skinning_gallery")
    path = research_run.out / "gallery" / "bunny_skinning.png"
    assert np.asarray(pv.read(str(path)).point_data.active_scalars, dtype=np.float64).var() > MIN_VARIANCE
    mesh, skin, pose, deformed = gallery.posed_bunny("bunny_coarse")
    moved = np.linalg.norm(deformed - mesh.vertices, axis=1)
    joints = gallery.skeleton(mesh)

    def distance(a, b):                                            # to the segment [a, b], sampled finely
        samples = a + np.linspace(0.0, 1.0, 2001)[:, None] * (b - a)
        return np.min(np.linalg.norm(mesh.vertices[:, None, :] - samples[None], axis=2), axis=1)

    # At half the distance to the head bone or less, the head's weight is at most 2^-EXPONENT (about 1e-3).
    near_spine = distance(joints[0], joints[1]) < 0.5 * distance(joints[1], joints[2])
    assert near_spine.mean() > 0.1
    assert moved[near_spine].max() < 2e-3 and moved.max() > 0.05
