"""Axial deformations and the de Casteljau FFD."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import lattices
from thread_checks import assert_thread_independent as _assert_thread_independent

RIGID_TOL = 1e-10


def rng(seed=0):
    return np.random.default_rng(seed)


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def arc(n=9):
    s = np.linspace(0, 1, n)
    return np.c_[np.cos(1.5 * s), np.sin(1.5 * s), 0.8 * s]


def axes():
    return [lattices.Polyline(arc()), lattices.CatmullRom(arc()), lattices.BSplineCurve(arc()),
            lattices.BSplineCurve(np.c_[np.cos(np.linspace(0, 2 * np.pi, 8, endpoint=False)),
                                        np.sin(np.linspace(0, 2 * np.pi, 8, endpoint=False)), np.zeros(8)],
                                  closed=True)]


AXIS_IDS = ["polyline", "catmull-rom", "bspline", "bspline-closed"]


def around(curve, n=3000, spread=0.5, seed=1):
    base = curve.evaluate(rng(seed).uniform(0, 1, n))
    return base + rng(seed + 1).uniform(-spread, spread, (n, 3))


@pytest.mark.parametrize("curve", axes(), ids=AXIS_IDS)
@pytest.mark.parametrize("falloff", ["smooth", "linear", "none"])
def test_identity_at_rest(curve, falloff):
    points = around(curve)
    d = lattices.AxialDeformer(curve, radius=0.4, falloff=falloff)
    b = d.bind(points)
    assert b.inside.any() and not b.inside.all()
    np.testing.assert_array_equal(d.deform(b, d.rest), points)
    np.testing.assert_array_equal(d.deform(b, {"controls": d.rest, "twist": 0.0, "scale": [1.0, 1.0]}), points)


@pytest.mark.parametrize("curve", axes(), ids=AXIS_IDS)
def test_rigid_motion_of_the_axis_moves_held_points_rigidly(curve):
    points = around(curve)
    d = lattices.AxialDeformer(curve, radius=0.4, falloff="none")
    b = d.bind(points)
    r, c = rotation([1.0, -2.0, 0.5], 0.8), np.array([0.3, -1.0, 2.0])
    moved = d.deform(b, d.rest @ r.T + c)
    held = b.inside
    np.testing.assert_allclose(moved[held], points[held] @ r.T + c, atol=RIGID_TOL)
    np.testing.assert_array_equal(moved[~held], points[~held])
    translated = d.deform(b, d.rest + c)
    np.testing.assert_allclose(translated[held], points[held] + c, atol=RIGID_TOL)


def test_minimal_initial_frame_is_rigid_for_rotations_perpendicular_to_the_start_tangent():
    curve = lattices.BSplineCurve(arc())
    points = around(curve)
    d = lattices.AxialDeformer(curve, radius=0.4, falloff="none", initial_frame="minimal")
    b = d.bind(points)
    tangent = curve.unit_tangent([0.0])[0]
    axis = np.cross(tangent, [0.3, 0.1, 1.0])
    # Rotate about an axis through C(0) perpendicular to T(0).
    r = rotation(axis, 0.6)
    origin = curve.evaluate([0.0])[0]
    pose = (d.rest - origin) @ r.T + origin
    moved = d.deform(b, pose)
    np.testing.assert_allclose(moved[b.inside], (points[b.inside] - origin) @ r.T + origin, atol=RIGID_TOL)


def test_points_beyond_radius_are_unchanged_and_weights_fall_off():
    curve = lattices.CatmullRom(arc())
    points = around(curve, spread=1.0)
    d = lattices.AxialDeformer(curve, radius=0.3)
    b = d.bind(points)
    # Reference distance independent of `Curve.closest`: 400,001 curve samples, whose
    # own error is at most half a sample gap; points within that band of the radius
    # may fall either way.
    samples = curve.evaluate(np.linspace(0, 1, 400001))
    brute, _ = cKDTree(samples, balanced_tree=False, compact_nodes=False).query(points, workers=-1)
    band = 0.5 * np.linalg.norm(np.diff(samples, axis=0), axis=1).max() + 1e-12
    clear = np.abs(brute - 0.3) > band
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(b.inside[clear], brute[clear] < 0.3)
    _, _, distance = curve.closest(points)
    assert np.all(np.abs(distance - brute) <= band)
    moved = d.deform(b, d.rest + [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(moved[~b.inside], points[~b.inside])
    shift = moved[b.inside, 2] - points[b.inside, 2]
    x = distance[b.inside] / 0.3
    np.testing.assert_allclose(shift, (1 - x * x) ** 2, atol=1e-10)


def test_inner_radius_holds_points_rigidly():
    curve = lattices.Polyline(arc())
    points = around(curve)
    d = lattices.AxialDeformer(curve, radius=0.4, falloff="smooth", inner_radius=0.2)
    b = d.bind(points)
    _, _, distance = curve.closest(points)
    moved = d.deform(b, d.rest + [1.0, 0.0, 0.0])
    core = distance < 0.2
    np.testing.assert_allclose(moved[core], points[core] + [1.0, 0.0, 0.0], atol=1e-12)
    ring = b.inside & ~core
    assert np.all(moved[ring, 0] - points[ring, 0] < 1.0)


def test_twist_and_scale_profiles_about_a_straight_axis():
    line = lattices.Polyline([[0, 0, 0], [0, 0, 1], [0, 0, 2]])
    points = rng(3).uniform([-0.3, -0.3, 0.1], [0.3, 0.3, 1.9], (200, 3))
    d = lattices.AxialDeformer(line, radius=1.0, falloff="none", normal=[1, 0, 0])
    b = d.bind(points)
    rate = 0.7
    out = d.deform(b, {"controls": d.rest, "twist": lambda t: rate * 2 * t, "scale": 2.0})
    angle = rate * points[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    expected = np.c_[2 * (c * points[:, 0] - s * points[:, 1]), 2 * (s * points[:, 0] + c * points[:, 1]), points[:, 2]]
    np.testing.assert_allclose(out, expected, atol=1e-10)


def test_ends_extrapolate_rigidly():
    line = lattices.Polyline([[0, 0, 0], [0, 0, 1]])
    points = np.array([[0.1, 0.0, 1.2], [0.0, 0.1, -0.2]])
    d = lattices.AxialDeformer(line, radius=1.0, falloff="none")
    b = d.bind(points)
    r = rotation([1, 0, 0], 0.5)
    out = d.deform(b, d.rest @ r.T)
    np.testing.assert_allclose(out, points @ r.T, atol=1e-12)


def test_bending_the_axis_keeps_points_at_their_distance():
    line = lattices.BSplineCurve(np.c_[np.zeros(5), np.zeros(5), np.linspace(0, 2, 5)])
    points = rng(4).uniform([-0.2, -0.2, 0.2], [0.2, 0.2, 1.8], (500, 3))
    d = lattices.AxialDeformer(line, radius=0.5, falloff="none")
    b = d.bind(points)
    angle = np.linspace(0, np.pi / 2, 5)
    pose = np.c_[1.3 * (1 - np.cos(angle)), np.zeros(5), 1.3 * np.sin(angle)]
    out = d.deform(b, pose)
    bent = lattices.BSplineCurve(pose)
    _, _, before = line.closest(points)
    _, _, after = bent.closest(out)
    np.testing.assert_allclose(after, before, atol=1e-6)


def test_axial_inputs_not_modified_and_bad_input():
    curve = lattices.Polyline(arc())
    points = around(curve, 100)
    keep = points.copy()
    d = lattices.AxialDeformer(curve, radius=0.4)
    b = d.bind(points)
    pose = d.rest + 0.1
    pose_copy = pose.copy()
    d.deform(b, pose)
    assert np.array_equal(points, keep) and np.array_equal(pose, pose_copy)
    for make, name in [(lambda: lattices.AxialDeformer(arc(), 0.4), "curve"),
                       (lambda: lattices.AxialDeformer(curve, 0.0), "radius"),
                       (lambda: lattices.AxialDeformer(curve, np.nan), "radius"),
                       (lambda: lattices.AxialDeformer(curve, 0.4, falloff="gauss"), "falloff"),
                       (lambda: lattices.AxialDeformer(curve, 0.4, inner_radius=0.5), "inner_radius"),
                       (lambda: lattices.AxialDeformer(curve, 0.4, initial_frame="frenet"), "initial_frame"),
                       (lambda: d.deform(b, d.rest[:-1]), "pose"),
                       (lambda: d.deform(b, {"controls": d.rest, "spin": 1.0}), "pose"),
                       (lambda: d.deform(b, {"controls": d.rest, "twist": [0.0, np.nan]}), "twist"),
                       (lambda: d.deform(b, np.where(np.arange(9)[:, None] == 3, d.rest[2], d.rest)), "pose"),
                       (lambda: d.bind(np.zeros((0, 3))), "points")]:
        with pytest.raises(ValueError, match=f"`{name}`"):
            make()


# -- de Casteljau FFD --------------------------------------------------------------------

def ffd_points(n=400, seed=5):
    return rng(seed).uniform([-0.5, -0.5, -0.2], [0.5, 0.5, 1.2], (n, 3))


@pytest.mark.parametrize("reading", ["segments", "frames"])
@pytest.mark.parametrize("outside", ["extrapolate", "tangent"])
def test_de_casteljau_identity_and_affine_reproduction(reading, outside):
    d = lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], handles=[[0.5, 0, 0], [0.1, 0.4, 0]], degree=3,
                                reading=reading, outside=outside)
    points = ffd_points()
    b = d.bind(points)
    np.testing.assert_array_equal(d.deform(b, d.rest), points)
    m, c = rng(6).normal(size=(3, 3)) + 2 * np.eye(3), rng(7).normal(size=3)
    frames = d.frames_pose(d.rest)
    frames[:, 0] = frames[:, 0] @ m.T + c
    frames[:, 1:] = frames[:, 1:] @ m.T
    np.testing.assert_allclose(d.deform(b, frames), points @ m.T + c, atol=1e-10)


def test_de_casteljau_closed_form_and_cross_sections_map_affinely():
    d = lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], degree=3, reading="segments")
    frames = d.frames_pose(d.rest) + rng(8).normal(scale=0.2, size=(4, 3, 3))
    uvw = rng(9).uniform(0, 1, (300, 3))
    points = d.origin + uvw @ np.stack([d.direction, d.handles[0], d.handles[1]])
    out = d.deform(d.bind(points), frames)
    u, v, w = uvw.T
    from scipy.special import comb
    b3 = np.stack([comb(3, i) * u ** i * (1 - u) ** (3 - i) for i in range(4)], axis=1)
    b2 = np.stack([comb(2, i) * u ** i * (1 - u) ** (2 - i) for i in range(3)], axis=1)
    expected = b3 @ frames[:, 0] + v[:, None] * (b2 @ frames[:3, 1]) + w[:, None] * (b2 @ frames[:3, 2])
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_de_casteljau_tangent_outside_is_linear_in_u():
    d = lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], degree=2, outside="tangent")
    frames = d.frames_pose(d.rest)
    frames[:, 0, 0] += [0.0, 0.5, 0.0]
    line = np.c_[np.zeros(5), np.zeros(5), np.linspace(1.0, 3.0, 5)]
    out = d.deform(d.bind(line), frames)
    np.testing.assert_allclose(np.diff(out, 2, axis=0), 0.0, atol=1e-12)


def test_de_casteljau_bad_input():
    for make, name in [(lambda: lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 0]), "direction"),
                       (lambda: lattices.DeCasteljauFFD([0, 0], [0, 0, 1]), "origin"),
                       (lambda: lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], handles=[[0, 0, 1], [1, 0, 0]]), "handles"),
                       (lambda: lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], degree=0), "degree"),
                       (lambda: lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], reading="paper"), "reading"),
                       (lambda: lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], outside="clamp"), "outside")]:
        with pytest.raises(ValueError, match=f"`{name}`"):
            make()
    d = lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], degree=2)
    b = d.bind(ffd_points(10))
    with pytest.raises(ValueError, match="`pose`"):
        d.deform(b, np.zeros((4, 3)))
    bad = d.rest.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="`pose`"):
        d.deform(b, bad)


# -- compiled kernels against the formulas, evaluated with the public numpy frames -------------

@pytest.mark.parametrize("curve", axes(), ids=AXIS_IDS)
def test_bound_coordinates_match_the_frames(curve):
    """``coords = (T, N, B) (P - A(t))`` with the numpy frame field of the rest axis."""
    points = around(curve, 500)
    d = lattices.AxialDeformer(curve, radius=0.4, falloff="linear")
    b = d.bind(points)
    t, foot, distance = curve.closest(points[b.index])
    frames = lattices.RotationMinimisingFrames(curve)
    expected = np.einsum("nij,nj->ni", frames(t), points[b.index] - foot)
    np.testing.assert_array_equal(b.t, t)
    np.testing.assert_allclose(b.coords, expected, atol=1e-12)
    np.testing.assert_allclose(b.weight, 1 - distance / 0.4, atol=1e-12)


@pytest.mark.parametrize("curve", axes(), ids=AXIS_IDS)
def test_re_pose_matches_the_formula(curve):
    """``P + w (A'(t) + sc [(x c - y s) N' + (x s + y c) B'] + z T' - P)``, written out here."""
    points = around(curve, 500)
    d = lattices.AxialDeformer(curve, radius=0.4)
    b = d.bind(points)
    pose = d.rest @ rotation([0.2, 1.0, -0.4], 0.5).T + [0.1, 0.2, -0.3]
    pose[2] += [0.05, -0.1, 0.08]
    twist, scale = (lambda t: 0.9 * t - 0.2), [1.0, 1.4, 0.7]
    out = d.deform(b, {"controls": pose, "twist": twist, "scale": scale})
    moved = curve.with_control_points(pose)
    frames = d._moved_frames(moved)(b.t)
    phi = twist(b.t)
    sc = np.interp(b.t, np.linspace(0, 1, 3), scale)
    z, x, y = b.coords.T
    cos, sin = np.cos(phi), np.sin(phi)
    new = (moved.evaluate(b.t) + (sc * (x * cos - y * sin))[:, None] * frames[:, 1]
           + (sc * (x * sin + y * cos))[:, None] * frames[:, 2] + z[:, None] * frames[:, 0])
    rest = points[b.index]
    np.testing.assert_allclose(out[b.index], rest + b.weight[:, None] * (new - rest), atol=1e-12)
    np.testing.assert_array_equal(out[~b.inside], points[~b.inside])
    again = d.deform(b, {"controls": pose, "twist": twist, "scale": scale})
    assert np.array_equal(out, again)


# -- the declared model and the builders ----------------------------------------------------------------


def _elongated(seed=11, n=300):
    """Points spread most along a tilted direction, as a Mesh (faces are only carried along)."""
    r = np.random.default_rng(seed)
    vertices = r.normal(size=(n, 3)) * [2.5, 0.5, 0.3] @ rotation([1.0, 2.0, 0.5], 0.7).T + [1.0, -2.0, 0.5]
    return lattices.Mesh(vertices, np.arange(n - n % 3).reshape(-1, 3))


def test_axial_around_is_straight_along_the_principal_axis_and_reaches_every_point():
    mesh = _elongated()
    d = lattices.AxialDeformer.around(mesh)
    assert d == lattices.AxialDeformer.around(mesh.vertices)
    pyvista = pytest.importorskip("pyvista")
    assert lattices.AxialDeformer.around(pyvista.PolyData(mesh.vertices)) == d
    controls = d.curve.control_points
    assert controls.shape == (8, 3) and isinstance(d.curve, lattices.CatmullRom)
    direction = controls[-1] - controls[0]
    direction /= np.linalg.norm(direction)
    spread = np.linalg.svd(mesh.vertices - mesh.vertices.mean(axis=0), full_matrices=False)[2][0]
    assert abs(abs(direction @ spread) - 1) < 1e-12
    b = d.bind(mesh.vertices)
    assert b.inside.all()
    # A rigid translation of the whole axis moves every point by the weight of its distance.
    moved = d.deform(b, controls + [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved - mesh.vertices, b.weight[np.argsort(b.index)][:, None] * [0, 0, 1], atol=1e-12)
    narrow = lattices.AxialDeformer.around(mesh, controls=3, radius=0.2, kind="bspline", falloff="linear")
    assert narrow.radius == 0.2 and isinstance(narrow.curve, lattices.BSplineCurve)


def test_de_casteljau_around_runs_along_the_longest_box_side():
    mesh = _elongated(12)
    d = lattices.DeCasteljauFFD.around(mesh)
    assert d == lattices.DeCasteljauFFD.around(mesh.vertices)
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    k = int(np.argmax(high - low))
    pad = 0.05 * (high - low).max()
    assert d.degree == 7                                          # DEFAULT_CURVE_CONTROLS spine points
    np.testing.assert_allclose(d.direction, np.eye(3)[k] * ((high - low)[k] + 2 * pad), atol=1e-12)
    assert np.linalg.det(np.stack([d.direction, *d.handles])) > 0
    uvw = d.local_coordinates(mesh.vertices)
    assert uvw[:, 0].min() > 0 and uvw[:, 0].max() < 1 and np.abs(uvw[:, 1:]).max() < 1
    assert lattices.DeCasteljauFFD.around(mesh, controls=2).degree == 1
    with pytest.raises(lattices.InputError, match="controls"):
        lattices.DeCasteljauFFD.around(mesh, controls=1)
    assert lattices.DeCasteljauFFD.around(mesh, controls=40).degree == 10
    assert lattices.DeCasteljauFFD.around(mesh, degree=2).degree == 2
    with pytest.raises(lattices.InputError, match="not both"):
        lattices.DeCasteljauFFD.around(mesh, controls=4, degree=2)


@pytest.mark.parametrize("make", [
    lambda: lattices.AxialDeformer(lattices.CatmullRom(arc()), 0.4, falloff="cubic", inner_radius=0.1,
                                   normal=[0.0, 0.0, 1.0]),
    lambda: lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], handles=[[0.5, 0, 0], [0.1, 0.4, 0]], degree=4,
                                    reading="frames", outside="tangent"),
])
def test_axial_deformers_are_immutable_and_rebuild_from_their_params_bit_for_bit(make):
    d = make()
    for name in [p.name for p in type(d).parameters] + ["_rest"]:
        with pytest.raises(AttributeError, match="immutable"):
            setattr(d, name, None)
    again = type(d).from_params(d.to_params())
    assert again == d and again.fingerprint == d.fingerprint
    points = ffd_points(200)
    pose = np.asarray(d.rest) + rng(3).normal(scale=0.05, size=np.shape(d.rest))
    np.testing.assert_array_equal(again.deform(again.bind(points), pose), d.deform(d.bind(points), pose))
    assert d.check_pose(d.check_pose(pose)) is not None


def test_renamed_axial_parameters_are_refused_under_their_old_names():
    curve = lattices.Polyline(arc())
    with pytest.raises(TypeError, match="axis_curve"):
        lattices.AxialDeformer(curve, 0.4, axis_curve=curve)
    with pytest.raises(TypeError, match="axis"):
        lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], axis=[0, 0, 1])


def test_a_callable_falloff_is_the_same_profile_as_its_name():
    curve = lattices.CatmullRom(arc())
    points = around(curve, 500)
    named = lattices.AxialDeformer(curve, 0.45, falloff="linear")
    given = lattices.AxialDeformer(curve, 0.45, falloff=lambda x: 1.0 - x)
    pose = named.rest + [0.1, 0.0, 0.2]
    np.testing.assert_array_equal(given(points, pose), named(points, pose))
    with pytest.raises(lattices.InputError, match="1 at 0"):
        lattices.AxialDeformer(curve, 0.45, falloff=lambda x: 0.5 - x / 2)


# -- threads -----------------------------------------------------------------------------------


@pytest.mark.skipif(lattices.threads.max_threads() < 2, reason="a pool of one thread")
def test_axial_bind_and_deform_give_the_same_bits_on_one_and_two_threads_in_any_chunks(monkeypatch):
    import lattices._kernels.curves as family

    points = around(lattices.CatmullRom(arc()), n=4000)
    deformer = lattices.AxialDeformer(lattices.CatmullRom(arc()), radius=0.4)
    pose = {"controls": deformer.rest + 0.05, "twist": lambda t: 2.0 * t, "scale": lambda t: 1.0 + t}

    def run():
        binding = deformer.bind(points)
        return [binding, deformer.deform(binding, deformer.rest * 1.1), deformer.deform(binding, pose)]

    _assert_thread_independent(run, monkeypatch, {(family, "ROWS"): 64})
