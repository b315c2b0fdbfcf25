"""Wires (Singh & Fiume 1998): one wire, several wires, locators, domain curves."""

import warnings

import numpy as np
import pytest

import lattices as lt
from lattices.deformers.wires import CurvatureWarning
from thread_checks import on_threads as _on_threads, same_bits as _same_bits

#: Several tests bind with radii above the curvature radius on purpose (the warning has its own test).
pytestmark = pytest.mark.filterwarnings("ignore::lattices.deformers.wires.CurvatureWarning")

EXACT = 1e-12
ROUND_OFF = 1e-9


def smooth(x):
    """The default falloff, written out here as the oracle."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x < 1, (1 - x * x) ** 2, 0.0)


def plateau(x):
    """1 up to x = 1/2, then a smooth drop to 0 at 1."""
    y = np.clip(2 * x - 1, 0, 1)
    return 1 - y * y * (3 - 2 * y)


def straight(n=5, length=4.0, kind=lt.Polyline):
    return kind(np.linspace([0.0, 0.0, 0.0], [length, 0.0, 0.0], n))


def rotate_z(points, angle, center=(0.0, 0.0, 0.0)):
    c, s = np.cos(angle), np.sin(angle)
    m = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return (np.asarray(points) - center) @ m.T + center


def cloud(seed=0, n=800, low=(-0.5, -1.0, -1.0), high=(4.5, 1.0, 1.0)):
    return np.random.default_rng(seed).uniform(low, high, (n, 3))


def bent():
    return lt.BSplineCurve([[0, 0, 0], [1, 0.3, 0], [2, -0.2, 0.15], [3, 0.1, 0], [4, 0, 0]])


# -- identity at rest -------------------------------------------------------------------------


CONFIGS = {
    "plain": dict(),
    "scaled": dict(scale=2.5, rotation=0.3),
    "collapse": dict(scale=0.0, falloff="cubic"),
    "locators": dict(locators=(lt.Locator(0.3, radius=1.2, scale=0.4, twist=1.0),
                               lt.Locator(0.8, envelope=0.5, twist=-2.0))),
    "domain": dict(domain=lt.Polyline([[0, 0.7, 0], [4, 0.9, 0]])),
    "domain-none": dict(domain=lt.Polyline([[0, 0.7, 0], [4, 0.9, 0]]), other_side="none", scale=1.5),
    "domain-smooth": dict(domain=lt.Polyline([[0, 0.7, 0], [4, 0.9, 0]]), domain_edge="smooth", scale=0.5),
}


@pytest.mark.parametrize("config", list(CONFIGS))
@pytest.mark.parametrize("kind", [lt.Polyline, lt.CatmullRom, lt.BSplineCurve])
def test_identity_at_rest_for_any_parameters(config, kind):
    wire = lt.Wire(kind(bent().control_points), radius=0.6, **CONFIGS[config])
    points = cloud()
    binding = wire.bind(points)
    assert binding.inside.any()
    np.testing.assert_array_equal(wire.deform(binding, wire.rest), points)


@pytest.mark.parametrize("blend", ["magnitude", "local", "additive"])
@pytest.mark.parametrize("exponent", [0.0, 1.0, 8.0])
def test_identity_at_rest_for_every_blend(blend, exponent):
    wires = [lt.Wire(bent(), 0.6, scale=2.0), lt.Wire(straight(kind=lt.CatmullRom), 0.8, **CONFIGS["locators"])]
    deformer = lt.WireDeformer(wires, mode=blend, exponent=exponent)
    points = cloud(1)
    np.testing.assert_array_equal(deformer.deform(deformer.bind(points), deformer.rest), points)


# -- one wire ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", [lt.Polyline, lt.CatmullRom, lt.BSplineCurve])
def test_a_point_on_the_reference_maps_exactly_onto_the_wire(kind):
    reference = kind(bent().control_points)
    wire = lt.Wire(reference, radius=0.5, scale=3.0, rotation=1.0)
    t = np.linspace(0.0, 1.0, 41)
    moved = reference.control_points + np.random.default_rng(2).normal(0, 0.2, reference.control_points.shape)
    binding = wire.bind(reference.evaluate(t))
    np.testing.assert_allclose(binding.t, t, atol=1e-9)
    expected = reference.with_control_points(moved).evaluate(binding.t)
    np.testing.assert_allclose(wire.deform(binding, moved), expected, atol=EXACT)


def test_a_translated_wire_translates_what_it_holds_and_nothing_beyond_the_radius():
    radius = 0.8
    wire = lt.Wire(bent(), radius=radius, falloff=plateau, rotation=1.0)
    points = cloud(3, n=3000)
    shift = np.array([0.3, -0.2, 0.5])
    moved = wire.deform(wire.bind(points), wire.curve.control_points + shift)
    _, _, distance = wire.curve.closest(points)
    held = distance < 0.5 * radius - 1e-6
    far = distance >= radius
    assert held.sum() > 100 and far.sum() > 100
    np.testing.assert_allclose(moved[held], points[held] + shift, atol=EXACT)
    np.testing.assert_array_equal(moved[far], points[far])


def test_scale_acts_radially_about_the_closest_point():
    radius, s = 1.0, 2.0
    wire = lt.Wire(straight(), radius=radius, scale=s)
    rng = np.random.default_rng(4)
    points = np.c_[rng.uniform(0.5, 3.5, 200), rng.uniform(-0.7, 0.7, (200, 2))]
    moved = wire(points)                                   # default pose: R with the scale in full
    foot = np.c_[points[:, 0], np.zeros((200, 2))]
    rho = np.linalg.norm(points[:, 1:], axis=1)
    expected = foot + (1 + (s - 1) * smooth(rho / radius))[:, None] * (points - foot)
    np.testing.assert_allclose(moved, expected, atol=EXACT)
    half = wire.deform(wire.bind(points), {"curve": wire.curve, "strength": 0.5})
    expected = foot + (1 + 0.5 * (s - 1) * smooth(rho / radius))[:, None] * (points - foot)
    np.testing.assert_allclose(half, expected, atol=EXACT)


def test_twist_turns_points_about_the_wire_by_f_times_the_angle():
    angle, radius = 0.9, 1.0
    wire = lt.Wire(straight(), radius=radius, locators=(lt.Locator(0.0, twist=angle), lt.Locator(1.0, twist=angle)))
    rng = np.random.default_rng(5)
    x, rho, phi = rng.uniform(0.5, 3.5, 300), rng.uniform(0.0, 1.2, 300), rng.uniform(-np.pi, np.pi, 300)
    points = np.c_[x, rho * np.cos(phi), rho * np.sin(phi)]
    moved = wire(points)
    turned = phi + angle * smooth(rho / radius)
    np.testing.assert_allclose(moved, np.c_[x, rho * np.cos(turned), rho * np.sin(turned)], atol=EXACT)


@pytest.mark.parametrize("rotation", [0.0, 0.4, 1.0])
def test_a_rotated_wire_rotates_points_about_their_closest_point(rotation):
    radius, beta = 1.0, 0.7
    reference = straight(n=3)
    wire = lt.Wire(reference, radius=radius, rotation=rotation)
    center = np.array([2.0, 0.0, 0.0])
    moved_controls = rotate_z(reference.control_points, beta, center)
    rng = np.random.default_rng(6)
    points = np.c_[rng.uniform(0.2, 3.8, 300), rng.uniform(-0.8, 0.8, (300, 2))]
    out = wire.deform(wire.bind(points), moved_controls)
    foot = np.c_[points[:, 0], np.zeros((300, 2))]
    f = smooth(np.linalg.norm(points - foot, axis=1) / radius)
    expected = np.empty_like(points)
    for i in range(len(points)):
        turned = rotate_z(points[i] - foot[i], rotation * beta * f[i])
        expected[i] = foot[i] + turned + f[i] * (rotate_z(foot[i], beta, center) - foot[i])
    np.testing.assert_allclose(out, expected, atol=EXACT)


def test_antiparallel_tangents_turn_half_way_and_stay_finite():
    reference = straight(n=5)
    wire = lt.Wire(reference, radius=1.0)
    reversed_controls = reference.control_points[::-1] + [0.0, 0.0, 1.0]   # the tangent flips
    points = np.r_[reference.evaluate(np.linspace(0, 1, 9)), cloud(7, n=200, low=(0, -0.9, -0.9), high=(4, 0.9, 0.9))]
    out = wire.deform(wire.bind(points), reversed_controls)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out[:9], wire.curve.with_control_points(reversed_controls)
                               .evaluate(np.linspace(0, 1, 9)), atol=EXACT)
    # A point with F in (0, 1) turns by F pi about an axis perpendicular to the tangent: its
    # distance to the reference point is kept.
    binding = wire.bind(points[9:])
    moved = out[9:][binding.inside] - (binding.points[binding.inside] - binding.offset) \
        - binding.weight[:, None] * (wire.curve.with_control_points(reversed_controls).evaluate(binding.t)
                                     - (binding.points[binding.inside] - binding.offset))
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), np.linalg.norm(binding.offset, axis=1), atol=1e-12)


def test_ties_go_to_the_least_parameter_and_open_ends_have_caps():
    u = lt.Polyline([[0, 2, 0], [0, 0, 0], [2, 0, 0], [2, 2, 0]])
    wire = lt.Wire(u, radius=3.0)
    binding = wire.bind([[1.0, 1.0, 0.0], [1.0, 1.5, 0.0]])
    assert binding.t[0] < 0.5 and binding.t[1] < 0.5        # equidistant from both arms: the first
    line = lt.Wire(straight(), radius=1.0)
    beyond = np.array([[-0.5, 0.0, 0.0], [-0.5, 0.6, 0.0], [-1.2, 0.0, 0.0], [4.3, 0.0, 0.3]])
    binding = line.bind(beyond)
    np.testing.assert_array_equal(binding.inside, [True, True, False, True])
    np.testing.assert_array_equal(binding.t, [0.0, 0.0, 1.0])
    shift = np.array([0.0, 0.0, 1.0])
    out = line.deform(binding, line.curve.control_points + shift)
    distance = np.linalg.norm(beyond - [[0, 0, 0], [0, 0, 0], [0, 0, 0], [4, 0, 0]], axis=1)
    np.testing.assert_allclose(out, beyond + smooth(distance)[:, None] * shift, atol=EXACT)


def test_closed_wires_translate_and_rest():
    circle = lt.CatmullRom(np.c_[np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
                                 np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False)), np.zeros(12)], closed=True)
    wire = lt.Wire(circle, radius=0.3, falloff=plateau, locators=(lt.Locator(0.0, twist=0.5),))
    points = cloud(8, n=1500, low=(-1.4, -1.4, -0.4), high=(1.4, 1.4, 0.4))
    binding = wire.bind(points)
    np.testing.assert_array_equal(wire.deform(binding, wire.rest), points)
    shift = np.array([0.1, 0.2, 0.3])
    out = wire.deform(binding, {"curve": circle.control_points + shift, "strength": 0.0})
    _, _, distance = circle.closest(points)
    held = distance < 0.15 - 1e-6
    np.testing.assert_allclose(out[held], points[held] + shift, atol=EXACT)


# -- locators ------------------------------------------------------------------------------------


def test_locators_vary_the_radius_and_envelope_along_the_wire():
    wire = lt.Wire(straight(), radius=0.5, locators=(lt.Locator(0.5, radius=1.5),))
    points = np.array([[2.0, 1.0, 0.0], [0.2, 1.0, 0.0], [3.8, 1.0, 0.0]])
    np.testing.assert_array_equal(wire.bind(points).inside, [True, False, False])
    off = lt.Wire(straight(), radius=0.5, locators=(lt.Locator(0.5, envelope=0.0),))
    near = np.array([[2.0, 0.1, 0.0], [0.5, 0.1, 0.0]])
    out = off.deform(off.bind(near), off.curve.control_points + [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(out[0], near[0])            # switched off at the locator
    assert out[1, 2] > 0.5                                     # still on near the end


def test_locator_values_are_c1_along_the_wire():
    wire = lt.Wire(straight(), radius=1.0, locators=(lt.Locator(0.3, scale=2.0, twist=1.0),
                                                     lt.Locator(0.7, radius=0.8, scale=0.5)))
    h = 1e-3
    x = np.arange(0.2, 3.8, h)
    points = np.c_[x, np.full_like(x, 0.3), np.full_like(x, 0.2)]
    out = wire(points)
    second = out[2:] - 2 * out[1:-1] + out[:-2]
    assert np.abs(second).max() < 50 * h * h                  # a kink would leave O(h)
    first = np.diff(out, axis=0) / h
    assert np.abs(first[:, 1:]).max() > 0.1                    # the values do vary


# -- continuity ---------------------------------------------------------------------------------


@pytest.mark.parametrize("falloff, smooth_edge", [("smooth", True), ("cubic", True), ("linear", False)])
def test_positions_are_c1_across_the_radius_with_a_c1_falloff(falloff, smooth_edge):
    radius, h = 1.0, 1e-4
    wire = lt.Wire(straight(), radius=radius, scale=1.5, falloff=falloff,
                   locators=(lt.Locator(0.0, twist=0.4), lt.Locator(1.0, twist=0.4)))
    y = np.arange(radius - 200 * h, radius + 200 * h, h)
    points = np.c_[np.full_like(y, 2.0), 0.96 * y, 0.28 * y]    # distance y from the wire
    moved_controls = rotate_z(wire.curve.control_points, 0.3, (2.0, 0.0, 0.0)) + [0.0, 0.1, 0.4]
    binding = wire.bind(points)
    assert 0 < binding.inside.sum() < len(points)
    out = wire.deform(binding, moved_controls)
    second = np.abs(out[2:] - 2 * out[1:-1] + out[:-2]).max()
    if smooth_edge:
        assert second < 100 * h * h
    else:
        assert second > 1e-2 * h                               # the crease of a C0 falloff shows


# -- domain curves -------------------------------------------------------------------------------


def test_a_domain_curve_bounds_the_region_and_holds_what_is_beyond():
    reference = straight()
    domain = lt.CatmullRom([[0.0, 1.0, 0.0], [2.0, 1.4, 0.0], [4.0, 1.0, 0.0]])
    wire = lt.Wire(reference, radius=0.3, domain=domain)
    t = np.linspace(0.05, 0.95, 30)
    on = domain.evaluate(t)
    beyond = on + [0.0, 0.5, 0.0]
    band = on * [1.0, 0.5, 1.0]                                # halfway between R and D
    other = on * [1.0, -0.2, 1.0]                              # the other side, within the radius
    points = np.r_[on, beyond, band, other]
    out = wire.deform(wire.bind(points), reference.control_points + [0.0, 0.0, 1.0])
    np.testing.assert_allclose(out[:60], points[:60], atol=EXACT)       # on or beyond D: still
    assert (out[60:90, 2] > 0.3).all()                                   # the band follows (F = f(1/2))
    np.testing.assert_allclose(out[60:90, 2], smooth(0.5), atol=0.02)
    assert (out[90:, 2] > 0.0).all()                                     # other side: the radius
    held = lt.Wire(reference, radius=0.3, domain=domain, other_side="none")
    out = held.deform(held.bind(points), reference.control_points + [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(out[90:], points[90:])
    np.testing.assert_allclose(out[60:90, 2], smooth(0.5), atol=0.02)


def test_the_smooth_domain_edge_is_continuous_across_the_side_plane_and_still_holds_d():
    reference = straight()
    domain = lt.Polyline([[0.0, 0.6, 0.0], [4.0, 0.6, 0.0]])
    lift = reference.control_points + [0.0, 0.0, 1.0]
    # Around the wire's end, the side plane (y = 0) crossed at distance 0.2 from R(0).
    angle = np.linspace(-0.3, 0.3, 601)
    around = np.c_[-0.2 * np.cos(angle), 0.2 * np.sin(angle), np.zeros_like(angle)]
    on = domain.evaluate(np.linspace(0.05, 0.95, 20))
    sharp = lt.Wire(reference, radius=0.3, domain=domain)
    smooth_edge = lt.Wire(reference, radius=0.3, domain=domain, domain_edge="smooth")
    jumps = {}
    for name, wire in (("sharp", sharp), ("smooth", smooth_edge)):
        out = wire.deform(wire.bind(np.r_[around, on]), lift)
        np.testing.assert_allclose(out[len(around):], on, atol=EXACT)
        jumps[name] = np.abs(np.diff(out[:len(around), 2])).max()
    assert jumps["sharp"] > 0.1                 # f(0.2 / 0.6) against f(0.2 / 0.3): a tear
    assert jumps["smooth"] < 0.01


# -- several wires ---------------------------------------------------------------------------------


def crossing():
    a = lt.Wire(lt.CatmullRom([[-2, 0, 0], [0, 0, 0], [2, 0, 0]]), radius=1.5)
    b = lt.Wire(lt.CatmullRom([[0, -2, 0], [0, 0, 0], [0, 2, 0]]), radius=1.5)
    return a, b


def test_magnitude_blend_averages_at_zero_and_takes_the_largest_for_large_exponents():
    a, b = crossing()
    points = np.array([[0.3, 0.2, 0.1], [0.0, 0.0, 0.0], [-0.4, 0.5, 0.2]])
    pose = [a.curve.control_points + [0.0, 0.0, 0.6], b.curve.control_points + [0.2, 0.0, -0.1]]
    alone = [w.deform(w.bind(points), p) - points for w, p in zip((a, b), pose)]
    average = lt.WireDeformer([a, b], exponent=0.0)
    np.testing.assert_allclose(average(points, pose), points + (alone[0] + alone[1]) / 2, atol=EXACT)
    size = [np.linalg.norm(d, axis=1) for d in alone]
    for m in (1.0, 3.0):
        w = [s ** m for s in size]
        expected = points + (w[0][:, None] * alone[0] + w[1][:, None] * alone[1]) / (w[0] + w[1])[:, None]
        np.testing.assert_allclose(lt.WireDeformer([a, b], exponent=m)(points, pose), expected, atol=EXACT)
    largest = np.where((size[0] > size[1])[:, None], alone[0], alone[1])
    np.testing.assert_allclose(lt.WireDeformer([a, b], exponent=2000.0)(points, pose), points + largest, atol=1e-9)
    np.testing.assert_allclose(lt.WireDeformer([a, b], mode="additive")(points, pose),
                               points + alone[0] + alone[1], atol=EXACT)


@pytest.mark.parametrize("blend, exponent", [("magnitude", 0.0), ("magnitude", 1.0), ("magnitude", 7.0),
                                             ("local", 1.0), ("local", 4.0)])
def test_crossing_wires_moved_by_the_same_vector_move_their_crossing_once(blend, exponent):
    a, b = crossing()
    d = np.array([0.2, -0.1, 0.5])
    deformer = lt.WireDeformer([a, b], mode=blend, exponent=exponent)
    out = deformer([[0.0, 0.0, 0.0]], [a.curve.control_points + d, b.curve.control_points + d])
    np.testing.assert_allclose(out, [d], atol=EXACT)
    additive = lt.WireDeformer([a, b], mode="additive")
    np.testing.assert_allclose(additive([[0.0, 0.0, 0.0]], [a.curve.control_points + d,
                                                            b.curve.control_points + d]), [2 * d], atol=EXACT)


def test_large_local_exponent_makes_each_point_follow_its_nearest_wire():
    near_a = lt.Wire(lt.Polyline([[-2, 0, 0], [2, 0, 0]]), radius=2.0)
    near_b = lt.Wire(lt.Polyline([[-2, 1, 0], [2, 1, 0]]), radius=2.0)
    points = np.array([[0.0, 0.2, 0.0], [0.5, 0.8, 0.0]])
    pose = [near_a.curve.control_points + [0, 0, 1.0], near_b.curve.control_points]   # b holds
    alone = near_a.deform(near_a.bind(points), pose[0]) - points
    out = lt.WireDeformer([near_a, near_b], mode="local", exponent=200.0)(points, pose)
    np.testing.assert_allclose(out[0], points[0] + alone[0], atol=1e-9)     # follows a
    np.testing.assert_allclose(out[1], points[1], atol=1e-9)                # held by the unmoved b
    weights = smooth(np.array([0.2, 0.8]) / 2.0), smooth(np.array([0.8, 0.2]) / 2.0)
    out = lt.WireDeformer([near_a, near_b], mode="local", exponent=1.0)(points, pose)
    np.testing.assert_allclose(out, points + (weights[0] / (weights[0] + weights[1]))[:, None] * alone, atol=EXACT)



def test_wires_and_blends_share_one_compiled_blend_kernel():
    from lattices._kernels.curves import wire_blend

    wire = lt.Wire(bent(), radius=0.6)
    points = cloud(3)
    binding = wire.bind(points)
    reference = wire.curve
    # Posed coefficients computed here (writable), the reference's own (read-only) and a curve's (read-only).
    for pose in (reference.control_points + 0.1, reference.control_points, lt.BSplineCurve(reference.control_points)):
        wire.deform(binding, pose)
    pair = lt.WireDeformer([wire, lt.Wire(straight(), 0.5)], mode="local")
    pair(points, [reference.control_points + 0.1, straight().control_points])
    assert len(wire_blend.signatures) == 1, wire_blend.signatures


# -- Jacobian and normals -----------------------------------------------------------------------


def test_jacobian_of_a_translation_matches_the_gradient_of_the_falloff():
    radius = 1.0
    wire = lt.Wire(straight(), radius=radius)
    rng = np.random.default_rng(9)
    points = np.c_[rng.uniform(0.5, 3.5, 50), rng.uniform(-0.7, 0.7, (50, 2))]
    d = np.array([0.1, 0.3, -0.2])
    binding = wire.bind(points)
    pose = wire.curve.control_points + d
    jac = wire.jacobian(binding, pose)
    radial = points * [0.0, 1.0, 1.0]
    rho = np.linalg.norm(radial, axis=1)
    x = rho / radius
    slope = -4 * x * (1 - x * x) / radius                     # f'(x) / r
    expected = np.eye(3)[None] + d[None, :, None] * (slope / rho)[:, None, None] * radial[:, None, :]
    np.testing.assert_allclose(jac, expected, atol=1e-6)
    normals = rng.normal(size=(50, 3))
    rest = wire.transform_normals(binding, normals, wire.rest)
    np.testing.assert_allclose(rest, normals / np.linalg.norm(normals, axis=1)[:, None], atol=1e-6)
    moved = wire.transform_normals(binding, normals, pose)
    inverse_transpose = np.linalg.inv(expected).transpose(0, 2, 1) @ normals[:, :, None]
    inverse_transpose = inverse_transpose[:, :, 0] / np.linalg.norm(inverse_transpose[:, :, 0], axis=1)[:, None]
    np.testing.assert_allclose(moved, inverse_transpose, atol=1e-6)
    deformer = lt.WireDeformer([wire])
    np.testing.assert_allclose(deformer.jacobian(deformer.bind(points), [pose]), jac, atol=1e-9)


# -- construction from meshes --------------------------------------------------------------------


def test_along_path_follows_the_shortest_edge_path():
    bunny = lt.data.load("bunny_coarse")
    v = bunny.vertices
    start, stop = int(np.argmax(v[:, 0])), int(np.argmin(v[:, 0]))
    wire = lt.Wire.along_path(bunny, [start, stop], radius=0.02, controls=None, kind="polyline")
    points = wire.curve.control_points
    np.testing.assert_array_equal(points[0], v[start])
    np.testing.assert_array_equal(points[-1], v[stop])
    # Every control point is a mesh vertex and consecutive ones share an edge.
    index = [int(np.flatnonzero((v == p).all(axis=1))[0]) for p in points]
    edges = {tuple(sorted(e)) for f in bunny.faces.tolist() for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert all(tuple(sorted(pair)) in edges for pair in zip(index[:-1], index[1:]))
    smooth_wire = lt.Wire.along_path(bunny, [start, stop], controls=6)
    assert smooth_wire.radius == pytest.approx(0.1 * smooth_wire.curve.length)
    assert isinstance(smooth_wire.curve, lt.CatmullRom) and smooth_wire.curve.control_points.shape == (6, 3)
    np.testing.assert_allclose(smooth_wire.curve.evaluate([0.0, 1.0]), v[[start, stop]], atol=EXACT)


def test_from_boundary_makes_a_closed_wire_on_the_boundary_loop():
    import pyvista as pv

    plane = lt.Mesh.from_pyvista(pv.Plane(i_size=2.0, j_size=2.0, i_resolution=6, j_resolution=6))
    wire = lt.Wire.from_boundary(plane, radius=0.2, controls=None, kind="polyline")
    assert wire.curve.closed and wire.curve.control_points.shape == (24, 3)
    assert np.allclose(np.abs(wire.curve.control_points[:, :2]).max(axis=1), 1.0)
    assert wire.curve.length == pytest.approx(8.0)
    with pytest.raises(lt.InputError, match="boundary"):
        lt.Wire.from_boundary(lt.data.load("bunny_coarse"), radius=0.1)
    with pytest.raises(lt.InputError, match="vertex_ids"):
        lt.Wire.along_path(plane, [0], radius=0.1)
    with pytest.warns(CurvatureWarning) as record:                  # reported at the caller
        lt.Wire.from_boundary(plane, radius=2.0, controls=4, kind="bspline")
    assert record[0].filename == __file__


# -- warnings and bad input ------------------------------------------------------------------------


def test_a_radius_above_the_radius_of_curvature_warns():
    arc = lt.BSplineCurve([[0, 0, 0], [1, 1, 0], [2, 0, 0]], degree=2)
    with pytest.warns(CurvatureWarning, match="radius of curvature"):
        lt.Wire(arc, radius=2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lt.Wire(arc, radius=0.1)


def test_bad_input_is_refused_with_clear_errors():
    reference = bent()
    with pytest.raises(lt.DegenerateError):
        lt.Wire(lt.Polyline([[1, 1, 1], [1, 1, 1]]), radius=1.0)
    with pytest.raises(lt.InputError, match="`curve`"):
        lt.Wire(reference.control_points, radius=1.0)
    for radius in (-1.0, 0.0, np.nan):
        with pytest.raises(lt.InputError, match="radius"):
            lt.Wire(reference, radius=radius)
    with pytest.raises(lt.InputError, match="1 at 0"):
        lt.Wire(reference, radius=1.0, falloff=lambda x: 0.5 * (1 - x))
    with pytest.raises(lt.InputError, match="1 at 0"):
        lt.Wire(reference, radius=1.0, falloff=lambda x: 1 - x * x / 2)
    with pytest.raises(lt.UnknownNameError, match="smooth"):
        lt.Wire(reference, radius=1.0, falloff="gaussian")
    with pytest.raises(lt.InputError, match="rotation"):
        lt.Wire(reference, radius=1.0, rotation=1.5)
    with pytest.raises(lt.InputError, match="distinct"):
        lt.Wire(reference, radius=1.0, locators=(lt.Locator(0.5, scale=2), lt.Locator(0.5, twist=1)))
    with pytest.raises(lt.InputError, match="radius"):
        lt.Locator(0.5, radius=-1.0)
    with pytest.raises(lt.InputError, match="t"):
        lt.Locator(1.5)
    wire = lt.Wire(reference, radius=0.5)
    binding = wire.bind(cloud())
    mismatched = [lt.CatmullRom(reference.control_points), lt.BSplineCurve(reference.control_points, degree=2),
                  lt.BSplineCurve(np.r_[reference.control_points, [[5, 0, 0]]]), reference.control_points[:-1],
                  {"curve": reference, "speed": 1.0}]
    for pose in mismatched:
        with pytest.raises(lt.InputError, match="pose"):
            wire.deform(binding, pose)
    with pytest.raises(lt.DegenerateError, match="pose"):
        wire.deform(binding, np.zeros_like(reference.control_points))
    with pytest.raises(lt.InputError, match="pose"):
        wire.deform(binding, np.full_like(reference.control_points, np.inf))
    with pytest.raises(lt.InputError, match="wires"):
        lt.WireDeformer([])
    with pytest.raises(lt.InputError, match="exponent"):
        lt.WireDeformer([wire], exponent=-1.0)
    with pytest.raises(lt.UnknownNameError, match="magnitude"):
        lt.WireDeformer([wire], mode="max")
    deformer = lt.WireDeformer([wire, lt.Wire(straight(), 0.5)])
    with pytest.raises(lt.InputError, match="2 wire poses"):
        deformer.deform(deformer.bind(cloud()), [reference])


def test_bindings_store_only_influenced_points_and_round_trip(tmp_path):
    wire = lt.Wire(bent(), radius=0.4, locators=(lt.Locator(0.5, scale=2.0),))
    points = cloud(10)
    binding = wire.bind(points)
    _, _, distance = wire.curve.closest(points)
    np.testing.assert_array_equal(binding.inside, distance < 0.4)
    binding.save(tmp_path / "wire.npz")
    pose = wire.curve.control_points + 0.1
    np.testing.assert_array_equal(wire.deform(lt.Binding.load(tmp_path / "wire.npz"), pose),
                                  wire.deform(binding, pose))


# -- the declared model: one curve name, idempotent poses, rebuilt bit for bit, built around points ----------


def _mesh(seed=3):
    """A small triangle mesh elongated along a tilted axis (its vertices are a point cloud around it)."""
    rng = np.random.default_rng(seed)
    vertices = rng.normal(size=(60, 3)) * [2.0, 0.4, 0.3] @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
    faces = np.array([[i, i + 1, i + 2] for i in range(0, 57, 3)])
    return lt.Mesh(vertices, faces)


@pytest.mark.parametrize("pose", ["array", "curve", "dict", "rest"])
def test_wire_check_pose_is_idempotent_and_returns_a_pose_it_accepts(pose):
    wire = lt.Wire(bent(), radius=0.6, scale=1.4)
    moved = wire.curve.control_points + np.random.default_rng(4).normal(0, 0.1, wire.curve.control_points.shape)
    given = {"array": moved, "curve": wire.curve.with_control_points(moved),
             "dict": {"curve": moved, "strength": 0.5}, "rest": wire.rest}[pose]
    once = wire.check_pose(given)
    twice = wire.check_pose(once)
    assert once.keys() == twice.keys() == {"curve", "strength"}
    np.testing.assert_array_equal(twice["curve"], once["curve"])
    assert twice["strength"] == once["strength"]
    points = cloud(5, n=300)
    binding = wire.bind(points)
    np.testing.assert_array_equal(wire.deform(binding, once), wire.deform(binding, given))


def test_wire_deformer_check_pose_is_idempotent():
    a, b = lt.Wire(bent(), radius=0.6), lt.Wire(straight(kind=lt.CatmullRom), radius=0.5)
    deformer = lt.WireDeformer([a, b], mode="local", exponent=2.0)
    pose = [a.curve, {"curve": b.curve.control_points + 0.1, "strength": 0.3}]
    once = deformer.check_pose(pose)
    twice = deformer.check_pose(once)
    for x, y in zip(once, twice):
        np.testing.assert_array_equal(x["curve"], y["curve"])
        assert x["strength"] == y["strength"]


def test_wires_are_immutable_and_rebuild_from_their_params_bit_for_bit():
    wire = lt.Wire(bent(), radius=0.7, scale=1.3, rotation=0.5, falloff="cubic",
                   locators=(lt.Locator(0.4, radius=0.9, twist=0.2),), domain=straight(n=3))
    deformer = lt.WireDeformer([wire, lt.Wire(straight(), radius=0.5)], mode="additive")
    for obj, name in ((wire, "curve"), (wire, "radius"), (wire.locators[0], "t"), (deformer, "mode"),
                      (wire.curve, "control_points")):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(obj, name, None)
    points = cloud(6, n=400)
    for d, pose in ((wire, wire.curve.control_points + 0.2),
                    (deformer, [w.curve.control_points + 0.1 for w in deformer.wires])):
        again = type(d).from_params(d.to_params())
        assert again == d and again.fingerprint == d.fingerprint
        np.testing.assert_array_equal(again.deform(again.bind(points), pose), d.deform(d.bind(points), pose))
    assert repr(wire.locators[0]) == "Locator(t=0.4, radius=0.9, twist=0.2)"


def test_renamed_parameters_are_refused_under_their_old_names():
    with pytest.raises(TypeError, match="reference"):
        lt.Wire(bent(), 1.0, reference=bent())
    with pytest.raises(TypeError, match="blend"):
        lt.WireDeformer([lt.Wire(bent(), 1.0)], blend="local")
    with pytest.raises(TypeError, match="'points'"):
        lt.CatmullRom([[0, 0, 0], [1, 0, 0]], points=[[0, 0, 0], [1, 0, 0]])
    with pytest.raises(lt.UnknownNameError, match="catmull_rom"):
        lt.Wire.along_path(lt.data.load("bunny_coarse"), [852, 384], radius=0.02, kind="catmull-rom")


def test_around_fits_a_straight_wire_along_the_principal_axis_that_reaches_every_point():
    mesh = _mesh()
    wire = lt.Wire.around(mesh)
    again = lt.Wire.around(mesh.vertices)
    assert wire == again and wire.fingerprint == again.fingerprint
    pyvista = pytest.importorskip("pyvista")
    assert lt.Wire.around(pyvista.PolyData(mesh.vertices)) == wire
    trimesh = pytest.importorskip("trimesh")
    assert lt.Wire.around(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)) == wire
    controls = wire.curve.control_points
    assert isinstance(wire.curve, lt.CatmullRom) and controls.shape == (8, 3)     # DEFAULT_CURVE_CONTROLS
    # Straight, along the direction of greatest spread.
    direction = (controls[-1] - controls[0]) / np.linalg.norm(controls[-1] - controls[0])
    centred = mesh.vertices - mesh.vertices.mean(axis=0)
    spread = np.linalg.svd(centred, full_matrices=False)[2][0]
    assert abs(abs(direction @ spread) - 1) < 1e-12
    np.testing.assert_allclose(np.cross(controls - controls[0], direction), 0.0, atol=1e-12)
    binding = wire.bind(mesh.vertices)
    assert binding.inside.all()
    lifted = lt.Wire.around(mesh, controls=3, radius=10.0, kind="polyline", falloff="none")
    assert isinstance(lifted.curve, lt.Polyline) and lifted.radius == 10.0
    np.testing.assert_allclose(lifted(mesh.vertices, lifted.curve.control_points + [0, 0, 1]),
                               mesh.vertices + [0, 0, 1], atol=EXACT)


# -- threads -----------------------------------------------------------------------------------


@pytest.mark.skipif(lt.threads.max_threads() < 2, reason="a pool of one thread")
def test_wires_and_blends_give_the_same_bits_on_one_and_two_threads_in_any_chunks(monkeypatch):
    # Chunks of 64 rows make many chunks of these few points; the default makes one, run in the caller.
    import lattices._kernels.curves as family

    points = cloud(seed=7, n=3000)
    wire = lt.Wire(bent(), radius=1.2, scale=1.3, locators=(lt.Locator(0.4, twist=0.5),))
    other = lt.Wire(straight(kind=lt.CatmullRom), radius=0.9)
    poses = (wire.curve.control_points + 0.1, other.curve.control_points - 0.05)

    def run():
        results = []
        binding = wire.bind(points)
        results += [binding, wire.deform(binding, poses[0])]
        for mode in ("magnitude", "local", "additive"):
            blend = lt.WireDeformer([wire, other], mode=mode, exponent=2.0)
            binding = blend.bind(points)
            results += [binding, blend.deform(binding, list(poses))]
        results.append(wire.curve.closest(points))
        return results

    whole = _on_threads(run, 1)
    monkeypatch.setattr(family, "ROWS", 64)
    for threads in (1, 2):
        chunked = _on_threads(run, threads)
        assert all(_same_bits(a, b) for a, b in zip(whole, chunked)), threads
