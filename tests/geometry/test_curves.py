"""Curves: evaluation, tangents, arc length, closest points and rotation-minimising frames."""

import numpy as np
import pytest
from scipy.interpolate import BSpline
from scipy.spatial import cKDTree

import lattices
from lattices.geometry.bases import clamped_knots

EXACT = 1e-12
FD_STEP = 1e-6


def rng(seed=0):
    return np.random.default_rng(seed)


def helix(n=12, turns=1.0):
    s = np.linspace(0, 1, n)
    return np.c_[np.cos(2 * np.pi * turns * s), np.sin(2 * np.pi * turns * s), 1.5 * s]


def ring(n=9):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[np.cos(a), np.sin(a), 0.3 * np.sin(2 * a)]


def curves():
    return [
        lattices.Polyline(helix()),
        lattices.Polyline(ring(), closed=True),
        lattices.CatmullRom(helix()),
        lattices.CatmullRom(ring(), closed=True),
        lattices.BSplineCurve(helix(), degree=3),
        lattices.BSplineCurve(helix(), degree=2),
        lattices.BSplineCurve(ring(), degree=3, closed=True),
    ]


IDS = ["polyline", "polyline-closed", "catmull-rom", "catmull-rom-closed", "bspline3", "bspline2",
       "bspline-closed"]
SMOOTH = [c for c in curves() if not isinstance(c, lattices.Polyline)]
SMOOTH_IDS = [i for i in IDS if not i.startswith("polyline")]


def test_bspline_matches_scipy():
    points = rng(1).normal(size=(8, 3))
    t = np.linspace(0, 1, 301)
    for degree in (1, 2, 3, 4):
        curve = lattices.BSplineCurve(points, degree)
        reference = BSpline(clamped_knots(8, degree), points, degree)
        np.testing.assert_allclose(curve.evaluate(t), reference(t), atol=1e-12)
        np.testing.assert_allclose(curve.tangent(t), reference.derivative()(t), atol=1e-10)
    closed = lattices.BSplineCurve(points, 3, closed=True)
    periodic = BSpline(np.arange(8 + 7, dtype=float), np.vstack([points, points[:3]]), 3)
    np.testing.assert_allclose(closed.evaluate(t), periodic(3 + 8 * t), atol=1e-12)


def test_polyline_and_catmull_rom_interpolate_their_points():
    points = helix(7)
    params = np.arange(7) / 6
    np.testing.assert_allclose(lattices.Polyline(points).evaluate(params), points, atol=EXACT)
    np.testing.assert_allclose(lattices.CatmullRom(points).evaluate(params), points, atol=1e-12)
    loop = ring(6)
    np.testing.assert_allclose(lattices.CatmullRom(loop, closed=True).evaluate(np.arange(6) / 6), loop, atol=1e-12)


def test_catmull_rom_is_centripetal():
    """Against the Barry-Goldman pyramid with alpha = 1/2, written out here."""
    p = rng(2).normal(size=(4, 3))
    knots = np.r_[0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1) ** 0.5)]
    curve = lattices.CatmullRom(p)
    u = np.linspace(0, 1, 11)
    tau = knots[1] + u * (knots[2] - knots[1])

    def lerp(a, b, ta, tb):
        return ((tb - tau)[:, None] * a + (tau - ta)[:, None] * b) / (tb - ta)

    a1, a2, a3 = (lerp(p[i], p[i + 1], knots[i], knots[i + 1]) for i in range(3))
    b1, b2 = lerp(a1, a2, knots[0], knots[2]), lerp(a2, a3, knots[1], knots[3])
    expected = lerp(b1, b2, knots[1], knots[2])
    np.testing.assert_allclose(curve.evaluate((1 + u) / 3), expected, atol=1e-12)


@pytest.mark.parametrize("curve", SMOOTH, ids=SMOOTH_IDS)
def test_tangent_matches_finite_differences(curve):
    t = np.linspace(0.01, 0.99, 57)
    fd = (curve.evaluate(t + FD_STEP) - curve.evaluate(t - FD_STEP)) / (2 * FD_STEP)
    np.testing.assert_allclose(curve.tangent(t), fd, atol=1e-6 * np.abs(fd).max())
    unit = curve.unit_tangent(t)
    np.testing.assert_allclose(np.linalg.norm(unit, axis=1), 1, atol=EXACT)


def test_polyline_tangent_is_the_segment():
    points = helix(5)
    line = lattices.Polyline(points)
    t = (np.arange(4) + 0.5) / 4
    np.testing.assert_allclose(line.tangent(t), 4 * np.diff(points, axis=0), atol=EXACT)


@pytest.mark.parametrize("curve", curves(), ids=IDS)
def test_length_and_arclength_inverse(curve):
    dense = curve.evaluate(np.linspace(0, 1, curve.n_pieces * 20000 + 1))   # hits every vertex
    chord_length = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
    assert abs(curve.length - chord_length) < 1e-6 * curve.length
    s = np.linspace(0, curve.length, 37)
    if curve.closed:                       # arclength wraps: C(1) is C(0)
        s = s[:-1]
    t = curve.t_from_arclength(s)
    np.testing.assert_allclose(curve.arclength(t), s, atol=1e-10 * curve.length)
    assert np.all(np.diff(t) > 0)


def near(curve, n, spread, seed):
    """Points within ``spread`` of the curve (below its radius of curvature, so the closest point is unique)."""
    base = curve.evaluate(rng(seed).uniform(0, 1, n))
    offset = rng(seed + 1).normal(size=(n, 3))
    offset *= (spread * rng(seed + 2).uniform(0, 1, n) / np.linalg.norm(offset, axis=1))[:, None]
    return base + offset


@pytest.mark.parametrize("curve", curves(), ids=IDS)
def test_closest_never_worse_than_dense_sampling(curve):
    points = near(curve, 2000, 0.4, 3)
    t, foot, distance = curve.closest(points)
    brute, _ = cKDTree(curve.evaluate(np.linspace(0, 1, 100001))).query(points)
    assert np.all(distance <= brute + 1e-12)
    np.testing.assert_allclose(foot, curve.evaluate(t), atol=1e-12)
    np.testing.assert_allclose(distance, np.linalg.norm(points - foot, axis=1), atol=1e-12)
    assert t.min() >= 0 and t.max() <= 1


@pytest.mark.parametrize("curve", SMOOTH, ids=SMOOTH_IDS)
def test_closest_is_stationary(curve):
    points = near(curve, 500, 0.4, 4)
    t, foot, _ = curve.closest(points)
    interior = (t > 1e-9) & (t < 1 - 1e-9) if not curve.closed else np.ones(t.size, bool)
    unit = curve.unit_tangent(t)
    residual = np.einsum("ij,ij->i", points - foot, unit)
    assert np.abs(residual[interior]).max() < 1e-8


def test_closest_on_points_of_the_curve_returns_them():
    curve = lattices.BSplineCurve(helix())
    t = rng(5).uniform(0, 1, 100)
    on = curve.evaluate(t)
    t2, foot, distance = curve.closest(on)
    assert distance.max() < 1e-9
    np.testing.assert_allclose(t2, t, atol=1e-8)


@pytest.mark.parametrize("curve", curves(), ids=IDS)
def test_frames_are_orthonormal_and_right_handed(curve):
    t = rng(6).uniform(0, 1, 300)
    frames = curve.frames(t)
    np.testing.assert_allclose(frames @ frames.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (300, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
    np.testing.assert_allclose(frames[:, 0], curve.unit_tangent(t), atol=1e-12)


@pytest.mark.parametrize("curve", SMOOTH, ids=SMOOTH_IDS)
def test_frames_are_rotation_minimising(curve):
    t = np.linspace(0.05, 0.95, 61)
    h = 1e-5
    frames = curve.frames(t)
    dn = (curve.frames(t + h)[:, 1] - curve.frames(t - h)[:, 1]) / (2 * h)
    speed = np.linalg.norm(curve.tangent(t), axis=1)
    # Twist rate about the tangent, per unit arc length: dN/ds . B.
    twist = np.einsum("ij,ij->i", dn, frames[:, 2]) / speed
    curvature = np.linalg.norm(np.cross(curve.tangent(t), curve.evaluate(t, 2)), axis=1) / speed ** 3
    assert np.abs(twist).max() < 2e-3 * max(1.0, curvature.max())
    # Frenet-style normals on a helix spin: the RMF must not be the Frenet frame.
    assert np.abs(np.einsum("ij,ij->i", dn, frames[:, 0]) / speed).max() > 0.1


def test_rmf_on_a_helix_matches_the_analytic_transport():
    """For a helix the RMF normal rotates against the Frenet normal at rate -torsion."""
    a, c = 1.0, 0.3
    s = np.linspace(0, 1, 400)
    points = np.c_[a * np.cos(4 * np.pi * s), a * np.sin(4 * np.pi * s), c * 4 * np.pi * s]
    curve = lattices.BSplineCurve(points)
    t = np.linspace(0.1, 0.9, 9)
    frames = curve.frames(t)
    d1, d2 = curve.evaluate(t, 1), curve.evaluate(t, 2)
    binormal = np.cross(d1, d2)
    binormal /= np.linalg.norm(binormal, axis=1)[:, None]
    frenet_n = np.cross(binormal, frames[:, 0])
    angle = np.unwrap(np.arctan2(np.einsum("ij,ij->i", frames[:, 1], binormal),
                                 np.einsum("ij,ij->i", frames[:, 1], frenet_n)))
    torsion = c / (a * a + c * c)
    arc = curve.arclength(t)
    rate = np.diff(angle) / np.diff(arc)
    np.testing.assert_allclose(rate, -torsion, rtol=2e-3)


def test_closed_frames_close_up_and_twist_profile():
    curve = lattices.CatmullRom(ring(), closed=True)
    f0, f1 = curve.frames([0.0])[0], curve.frames([1.0 - 1e-12])[0]
    np.testing.assert_allclose(f0, f1, atol=1e-6)
    field = lattices.RotationMinimisingFrames(curve, twist=[0.0, np.pi / 2])
    plain = lattices.RotationMinimisingFrames(curve)
    t = np.array([0.5])
    twisted, base = field(t)[0], plain(t)[0]
    np.testing.assert_allclose(twisted[1], np.cos(np.pi / 4) * base[1] + np.sin(np.pi / 4) * base[2], atol=1e-12)


def test_initial_normal_is_respected():
    curve = lattices.Polyline([[0, 0, 0], [0, 0, 1], [0, 1, 2]])
    field = lattices.RotationMinimisingFrames(curve, normal=[0, 1, 0.5])
    np.testing.assert_allclose(field([0.0])[0, 1], [0, 1, 0], atol=1e-12)


def test_with_control_points_keeps_type_and_options():
    curve = lattices.BSplineCurve(ring(), degree=2, closed=True)
    other = curve.with_control_points(ring() * 2)
    assert type(other) is lattices.BSplineCurve and other.degree == 2 and other.closed
    np.testing.assert_allclose(other.evaluate([0.3]), 2 * curve.evaluate([0.3]), atol=1e-12)


def test_inputs_not_modified():
    points = helix()
    keep = points.copy()
    curve = lattices.CatmullRom(points)
    query = rng(7).normal(size=(50, 3))
    q0 = query.copy()
    curve.closest(query)
    t = np.linspace(0, 1, 5)
    t0 = t.copy()
    curve.frames(t)
    assert np.array_equal(points, keep) and np.array_equal(query, q0) and np.array_equal(t, t0)
    with pytest.raises(ValueError):
        curve.control_points[0, 0] = 5.0


@pytest.mark.parametrize("make, name", [
    (lambda: lattices.Polyline([[0, 0, 0]]), "control_points"),
    (lambda: lattices.Polyline(np.zeros((0, 3))), "control_points"),
    (lambda: lattices.Polyline([[0, 0, 0], [1, 0, 0]], closed=True), "control_points"),
    (lambda: lattices.Polyline([[0, 0], [1, 0]]), "control_points"),
    (lambda: lattices.Polyline([[0, 0, 0], [np.nan, 0, 0]]), "control_points"),
    (lambda: lattices.Polyline([[0, 0, 0], [1, 0, 0], [1, 0, 0]]), "control_points"),
    (lambda: lattices.Polyline([[1, 1, 1], [1, 1, 1]]), "control_points"),
    (lambda: lattices.CatmullRom([[0, 0, 0], [0, 0, 0], [1, 0, 0]]), "control_points"),
    (lambda: lattices.CatmullRom([[0, 0, 0], [1, 0, 0], [0, 0, 0]], closed="yes"), "closed"),
    (lambda: lattices.BSplineCurve([[0, 0, 0], [1, 0, 0], [2, 0, 0]], degree=3), "control_points"),
    (lambda: lattices.BSplineCurve(helix(), degree=0), "degree"),
    (lambda: lattices.BSplineCurve(helix(), degree=2.5), "degree"),
    (lambda: lattices.BSplineCurve([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]]), "control_points"),
    (lambda: lattices.Polyline(helix()).evaluate([1.5]), "t"),
    (lambda: lattices.Polyline(helix()).evaluate([np.nan]), "t"),
    (lambda: lattices.Polyline(helix()).closest([[0, 0]]), "points"),
    (lambda: lattices.Polyline(helix()).closest(np.zeros((0, 3))), "points"),
    (lambda: lattices.Polyline(helix()).t_from_arclength([-1.0]), "s"),
    (lambda: lattices.RotationMinimisingFrames(lattices.Polyline([[0, 0, 0], [0, 0, 1]]), normal=[0, 0, 2]), "normal"),
    (lambda: lattices.RotationMinimisingFrames("curve"), "curve"),
])
def test_bad_input_names_the_argument(make, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        make()


def test_closed_parameters_wrap():
    curve = lattices.BSplineCurve(ring(), closed=True)
    np.testing.assert_allclose(curve.evaluate([0.25]), curve.evaluate([1.25]), atol=1e-12)
    np.testing.assert_allclose(curve.evaluate([0.0]), curve.evaluate([1.0]), atol=1e-12)


def slow_closest(curve, points, start, step):
    """Safeguarded Newton on |C(t) - p|^2 / 2, one point at a time, with the public evaluators."""
    window = max(2 * step, 1.0 / curve.n_pieces)
    out_t, out_c = np.empty(len(points)), np.empty((len(points), 3))
    for i, (p, t0) in enumerate(zip(points, start)):
        best, best_c = t0, curve.evaluate([t0])[0]
        best_d = (best_c - p) @ (best_c - p)
        now = t0
        for _ in range(lattices.geometry.curves.NEWTON_STEPS):
            c, d1, d2 = (curve.evaluate([now], k)[0] for k in range(3))
            speed = d1 @ d1
            hess = speed + (c - p) @ d2
            new = np.clip(now - (c - p) @ d1 / (hess if hess > 0 else speed), t0 - window, t0 + window)
            if not curve.closed:
                new = min(max(new, 0.0), 1.0)
            value = curve.evaluate([new])[0]
            if (value - p) @ (value - p) < best_d:
                best, best_c, best_d = new, value, (value - p) @ (value - p)
            moved, now = abs(new - now), new
            if not moved > lattices.geometry.curves.CONVERGED * step:
                break
        out_t[i], out_c[i] = best % 1.0 if curve.closed else best, best_c
    return out_t, out_c


@pytest.mark.parametrize("curve", SMOOTH, ids=SMOOTH_IDS)
def test_compiled_closest_matches_a_slow_newton(curve):
    """The compiled edge parameters and Newton refinement against a loop written here."""
    from lattices._kernels.curves import edge_parameters, refine_closest

    points = np.vstack([near(curve, 150, 0.4, 8), rng(9).uniform(-2, 2, (50, 3))])
    vertices, grid = curve._search, curve._search_t
    edge = rng(10).integers(0, len(curve._edges), len(points))
    # Feet anywhere on (and slightly beyond) each edge, to exercise the clipping.
    b = vertices[(edge + 1) % len(vertices)]
    lam = rng(11).uniform(-0.1, 1.1, len(points))
    foot = vertices[edge] + lam[:, None] * (b - vertices[edge])
    step = 1.0 / (len(grid) - (0 if curve.closed else 1))
    start = np.empty(len(points))
    edge_parameters(vertices, grid, edge, foot, curve.closed, start)
    expected = grid[edge] + np.clip(lam, 0, 1) * step
    expected = expected % 1.0 if curve.closed else np.clip(expected, 0, 1)
    np.testing.assert_allclose(start, expected, atol=1e-12)

    t, c, d = np.empty(len(points)), np.empty((len(points), 3)), np.empty(len(points))
    refine_closest(points, start, curve._coef, curve.closed, max(2 * step, 1.0 / curve.n_pieces),
                   lattices.geometry.curves.NEWTON_STEPS, lattices.geometry.curves.CONVERGED * step, t, c, d)
    slow_t, slow_c = slow_closest(curve, points, start, step)
    gap = np.abs(t - slow_t)
    if curve.closed:
        gap = np.minimum(gap, 1 - gap)
    # Rounding differs (fused multiply-adds), so far points, whose distance is flat
    # in t, may stop a little apart; the distances agree to rounding.
    assert gap.max() < 1e-7
    np.testing.assert_allclose(c, slow_c, atol=1e-6)
    np.testing.assert_allclose(d, np.linalg.norm(points - slow_c, axis=1), atol=1e-12)
    np.testing.assert_allclose(d, np.linalg.norm(points - c, axis=1), atol=1e-12)


def test_closest_is_deterministic():
    curve = lattices.CatmullRom(helix(40))
    points = rng(12).uniform(-1.5, 1.5, (20000, 3))
    first = curve.closest(points)
    for again in (curve.closest(points), curve.closest(points.copy())):
        for a, b in zip(first, again):
            assert np.array_equal(a, b)


# -- global closest points: far points, curves with nearby branches ---------------------------

BRUTE_SAMPLES = 400001


def hard_curves():
    return [
        lattices.BSplineCurve([[0, 0, 0], [1, 2, 0], [2, -2, 0], [3, 0, 0]]),           # S-curve, one piece
        lattices.BSplineCurve(rng(1).uniform(-1, 1, (7, 3)), degree=5),               # random quintic
        lattices.BSplineCurve(rng(2).uniform(-1, 1, (6, 3)), degree=4, closed=True),  # random closed quartic
        lattices.CatmullRom(rng(3).uniform(-1, 1, (6, 3)), closed=True),
        lattices.CatmullRom(helix(40, turns=3)),
    ]


HARD_IDS = ["s-curve", "quintic", "closed-quartic", "closed-catmull-rom", "helix"]


def in_box(curve, n, seed, grow=1.0, planar=False):
    """Points anywhere in the curve's bounding box grown by ``grow`` (not only near the curve)."""
    x = curve.evaluate(np.linspace(0, 1, 2001))
    points = rng(seed).uniform(x.min(axis=0) - grow, x.max(axis=0) + grow, (n, 3))
    if planar:
        points[:, 2] = 0.0
    return points


def brute_force_distance(curve, points):
    """Distance to ``BRUTE_SAMPLES`` curve samples and the sampling's own error bound.

    Any curve point is within half a sample gap (arc length) of a sample, so
    the sampled distance exceeds the true one by at most that.
    """
    t = np.linspace(0, 1, BRUTE_SAMPLES)
    samples = curve.evaluate(t)
    # The sliding-midpoint tree answers far queries (many near ties) much faster.
    distance, _ = cKDTree(samples, balanced_tree=False, compact_nodes=False).query(points, workers=-1)
    gap = np.linalg.norm(np.diff(samples, axis=0), axis=1).max()
    return distance, 0.5 * gap * (1 + 1e-6)


@pytest.mark.parametrize("curve", hard_curves(), ids=HARD_IDS)
def test_closest_is_global_for_far_points(curve):
    points = in_box(curve, 3000, 20, planar=np.ptp(curve.control_points[:, 2]) == 0)
    t, foot, distance = curve.closest(points)
    brute, error = brute_force_distance(curve, points)
    assert np.all(distance <= brute + 1e-12)
    assert np.all(distance >= brute - error)
    np.testing.assert_allclose(curve.evaluate(t), foot, atol=1e-12)
    np.testing.assert_allclose(distance, np.linalg.norm(points - foot, axis=1), atol=1e-12)
    assert np.isfinite(t).all() and t.min() >= 0 and t.max() <= 1


def test_closest_finds_the_far_branch_of_an_s_curve():
    """A point whose nearest search chord lies on the wrong branch."""
    curve = hard_curves()[0]
    point = np.array([[0.6343486, -0.68870165, 0.0]])
    t, _, distance = curve.closest(point)
    assert t[0] == 0.0
    np.testing.assert_allclose(distance, np.linalg.norm(point[0]), rtol=1e-12)


@pytest.mark.parametrize("curve", SMOOTH + hard_curves(), ids=SMOOTH_IDS + HARD_IDS)
def test_chord_deviation_bounds_the_curve(curve):
    """Against 2,000 samples per chord of ``|C(t) - L_j(t)|`` (the chord point at the same fraction)."""
    chords, start = curve._candidate_search()[:2]
    step = 1.0 / chords.shape[0]
    fraction = np.linspace(0, 1, 2001)
    t = (start[:, None] + step * fraction[None, :]).reshape(-1)
    values = curve.evaluate(np.minimum(t, 1.0)).reshape(chords.shape[0], fraction.size, 3)
    line = chords[:, :1] + fraction[None, :, None] * (chords[:, 1:] - chords[:, :1])
    measured = np.linalg.norm(values - line, axis=2).max(axis=1)
    deviation = curve.chord_deviation
    assert np.all(measured <= deviation)
    assert np.all(deviation <= 2 * measured + 1e-9 * curve.length)   # and not uselessly loose


def slow_global_closest(curve, points):
    """Newton (the slow loop above) from the foot on every chord and from both its ends, best kept."""
    chords, start = curve._candidate_search()[:2]
    step = 1.0 / chords.shape[0]
    best_d = np.full(len(points), np.inf)
    for j, (a, b) in enumerate(chords):
        lam = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        for t0 in (start[j] + lam * step, np.full(len(points), start[j]), np.full(len(points), start[j] + step)):
            t0 = t0 % 1.0 if curve.closed else np.clip(t0, 0, 1)
            _, c = slow_closest(curve, points, t0, step)
            best_d = np.minimum(best_d, np.linalg.norm(points - c, axis=1))
    return best_d


@pytest.mark.parametrize("curve", hard_curves()[:2], ids=HARD_IDS[:2])
def test_candidate_search_matches_newton_from_every_chord(curve):
    """The compiled pruned search against Newton from every chord of the search polyline."""
    points = in_box(curve, 16, 21, planar=np.ptp(curve.control_points[:, 2]) == 0)
    _, _, distance = curve.closest(points)
    expected = slow_global_closest(curve, points)
    np.testing.assert_allclose(distance, expected, atol=1e-12)


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("kind", ["clamped", "cardinal"])
def test_span_polynomials_equal_scipys_bsplines_in_every_span(kind, degree):
    from lattices.geometry.bases import cardinal_knots, span_polynomials
    n = degree + 4
    knots = clamped_knots(n, degree) if kind == "clamped" else cardinal_knots(n, degree)
    scale = 1.0 if kind == "clamped" else n - 1.0
    coefficients, lead, shift = span_polynomials(knots, degree, scale)
    assert coefficients.shape == (n - degree, degree + 1, degree + 1)
    rng = np.random.default_rng(degree)
    for s in range(n - degree):
        t = np.r_[0.0, 1.0, rng.random(20)]                 # local coordinates, ends included
        u = knots[s + degree] + t * (knots[s + degree + 1] - knots[s + degree])
        x = u / scale
        assert np.allclose(x * lead - shift[s], t, atol=1e-12)
        values = np.polynomial.polynomial.polyval(t, coefficients[s].T).T     # (points, functions)
        inside = np.minimum(u, knots[n] - 1e-15 * max(1.0, abs(knots[n])))   # scipy: last span half-open
        expected = BSpline.design_matrix(inside, knots, degree).toarray()[:, s:s + degree + 1]
        assert np.abs(values - expected).max() <= 1e-11


@pytest.mark.parametrize("degree", [1, 2, 4, 7, 10])
def test_bernstein_polynomials_are_the_bernstein_basis_in_monomials(degree):
    from math import comb as exact_comb
    from lattices.geometry.bases import bernstein_polynomials
    s = np.r_[0.0, 1.0, np.random.default_rng(degree).random(30)]
    values = np.polynomial.polynomial.polyval(s, bernstein_polynomials(degree).T).T
    expected = np.array([[exact_comb(degree, i) * x ** i * (1 - x) ** (degree - i) for i in range(degree + 1)] for x in s])
    assert np.abs(values - expected).max() <= 1e-12 * 2 ** degree


@pytest.mark.parametrize("offset", [0.5, -0.25, 2.0])
def test_shifted_polynomials_are_the_same_functions_of_the_shifted_variable(offset):
    from lattices.geometry.bases import shifted_polynomials
    rng = np.random.default_rng(7)
    coefficients = rng.normal(size=(3, 4, 6))               # any leading axes
    shifted = shifted_polynomials(coefficients, offset)
    assert shifted.shape == coefficients.shape
    t = rng.uniform(-1, 2, 25)
    before = np.polynomial.polynomial.polyval(t, np.moveaxis(coefficients, -1, 0))
    after = np.polynomial.polynomial.polyval(t - offset, np.moveaxis(shifted, -1, 0))
    assert np.allclose(after, before, rtol=1e-12, atol=1e-11)
    assert np.array_equal(shifted_polynomials(coefficients, 0.0), coefficients)


def test_span_polynomials_refuse_unevenly_spaced_knots():
    from lattices.geometry.bases import span_polynomials
    with pytest.raises(ValueError, match="evenly spaced"):
        span_polynomials(np.array([0, 0, 0, 0.3, 1, 1, 1.0]), 2, 1.0)


# -- curves are declared: immutable, rebuilt from their parameters, caches outside their state ---------------


@pytest.mark.parametrize("curve", curves(), ids=IDS)
def test_curves_are_immutable_and_rebuild_from_their_params_bit_for_bit(curve):
    for name in ("control_points", "closed", "degree", "_coef", "length"):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(curve, name, None)
    t = np.linspace(0, 1, 57)
    frames = curve.frames(t)                                   # built once, in the cache
    assert curve.frames(t) is not frames and np.array_equal(curve.frames(t), frames)
    again = type(curve).from_params(curve.to_params())
    assert again == curve and hash(again) == hash(curve)
    assert np.array_equal(again._coef, curve._coef) and np.array_equal(again.frames(t), frames)
    query = rng(4).normal(size=(50, 3))
    assert all(np.array_equal(a, b) for a, b in zip(again.closest(query), curve.closest(query)))
    moved = curve.with_control_points(curve.control_points + 0.1)
    assert type(moved) is type(curve) and moved.to_params().keys() == curve.to_params().keys()
    assert moved != curve and moved.closed == curve.closed and moved.degree == curve.degree
    assert repr(curve).startswith(f"{type(curve).__name__}(control_points=")


def test_control_points_are_copied_and_the_old_keyword_is_gone():
    points = helix()
    curve = lattices.CatmullRom(control_points=points)
    points[0] = 9.0
    assert curve.control_points[0, 0] == 1.0 and curve.to_params()["control_points"][0, 0] == 1.0
    for kind in (lattices.Polyline, lattices.CatmullRom):
        with pytest.raises(TypeError):
            kind(points=helix())


def test_principal_axis_follows_the_greatest_spread_whatever_the_rotation():
    from lattices.geometry.curves import principal_axis, principal_axis_curve

    base = rng(5).normal(size=(400, 3)) * [3.0, 0.4, 0.2]
    start, end, reach = principal_axis(base, padding=0.1)
    centre = base.mean(axis=0)
    direction = (end - start) / np.linalg.norm(end - start)
    assert abs(abs(direction[0]) - 1) < 1e-3
    np.testing.assert_allclose(np.linalg.norm(end - start), 1.2 * np.ptp(base @ direction), rtol=1e-12)
    assert reach == pytest.approx(np.linalg.norm(np.cross(base - centre, direction), axis=1).max(), rel=1e-12)
    turn, _ = np.linalg.qr(rng(6).normal(size=(3, 3)))
    s2, e2, r2 = principal_axis(base @ turn.T + [1.0, 2.0, 3.0], padding=0.1)
    assert r2 == pytest.approx(reach, rel=1e-9)
    assert np.linalg.norm(e2 - s2) == pytest.approx(np.linalg.norm(end - start), rel=1e-9)
    curve, _ = principal_axis_curve(base, 5, kind="bspline")
    assert isinstance(curve, lattices.BSplineCurve) and curve.control_points.shape == (5, 3)
    with pytest.raises(lattices.DegenerateError, match="points"):
        principal_axis(np.ones((4, 3)))
