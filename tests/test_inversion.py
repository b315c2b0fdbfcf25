"""Tests of the coordinate-inversion layer (`lattices.inversion`)."""

import numpy as np
import pytest

import lattices
from lattices.errors import DegenerateError
from lattices.inversion import (FOLD_TOLERANCE, BezierVolume, Inversion, ParametricVolume,
                                certify_jacobian_sign, evaluate_bernstein, invert,
                                jacobian_determinant_bernstein)

#: Named tolerances.
ROUND_TRIP = 1e-9
EXACT = 1e-12
DETERMINANT = 1e-10

METHODS = ("newton", "subdivision")


def unit_grid(shape=(4, 4, 4)):
    axes = [np.linspace(0.0, 1.0, n) for n in shape]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def bent_net(span=2.5, seed=0, noise=0.03):
    """A tricubic net bent into an arc of ``span`` radians, thickening outwards, with noise."""
    g = unit_grid()
    theta = (g[..., 0] - 0.5) * span
    radius = 1.0 + 0.6 * g[..., 2]
    net = np.stack([radius * np.sin(theta), g[..., 1] + 0.2 * g[..., 0] ** 2, radius * np.cos(theta)], axis=-1)
    return net + noise * np.random.default_rng(seed).normal(size=net.shape)


@pytest.fixture(scope="module")
def curved():
    volume = BezierVolume(bent_net())
    assert volume.orientation() == 1          # injective on the sample grid: no fold
    return volume


@pytest.fixture(scope="module")
def round_trip(curved):
    rng = np.random.default_rng(1)
    params = rng.uniform(0.0, 1.0, (4000, 3))
    return params, curved.evaluate(params)


# -- the volume -----------------------------------------------------------------

def test_bezier_volume_reproduces_trilinear_box_and_is_a_parametric_volume():
    box = unit_grid() * [2.0, 3.0, 0.5] + [1.0, -1.0, 0.0]
    volume = BezierVolume(box)
    params = np.random.default_rng(2).uniform(-0.2, 1.2, (50, 3))
    np.testing.assert_allclose(volume.evaluate(params), params * [2.0, 3.0, 0.5] + [1.0, -1.0, 0.0], atol=EXACT)
    assert isinstance(volume, ParametricVolume)
    assert volume.degree == (3, 3, 3)
    assert not volume.control_points.flags.writeable


def test_jacobian_matches_central_differences(curved):
    params = np.random.default_rng(3).uniform(0, 1, (30, 3))
    h = 1e-6
    numeric = np.stack([(curved.evaluate(params + h * e) - curved.evaluate(params - h * e)) / (2 * h)
                        for e in np.eye(3)], axis=2)
    np.testing.assert_allclose(curved.jacobian(params), numeric, atol=1e-7)


def test_split_halves_reproduce_the_volume(curved):
    params = np.random.default_rng(4).uniform(0, 1, (40, 3))
    for axis in range(3):
        first, second = curved.split(axis, 0.3)
        scaled = params.copy()
        scaled[:, axis] *= 0.3
        np.testing.assert_allclose(first.evaluate(params), curved.evaluate(scaled), atol=1e-12)
        scaled = params.copy()
        scaled[:, axis] = 0.3 + 0.7 * params[:, axis]
        np.testing.assert_allclose(second.evaluate(params), curved.evaluate(scaled), atol=1e-12)
    low, high = curved.bounding_box
    inside = curved.evaluate(params)
    assert np.all(inside >= low) and np.all(inside <= high)


# -- round trips ------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_round_trip_in_curved_lattice(curved, round_trip, method):
    params, points = round_trip
    result = invert(curved, points, method=method)
    assert result.converged.all() and result.inside.all()
    np.testing.assert_allclose(result.params, params, atol=ROUND_TRIP)
    assert result.residual.max() <= 1e-10 * curved.size
    assert result.iterations.min() >= 1


def test_methods_agree(curved, round_trip):
    _, points = round_trip
    newton = invert(curved, points, method="newton")
    subdivision = invert(curved, points, method="subdivision")
    np.testing.assert_allclose(newton.params, subdivision.params, atol=ROUND_TRIP)
    np.testing.assert_array_equal(newton.inside, subdivision.inside)


def test_projection_is_exact_for_a_sheared_parallelepiped():
    axes = np.array([[2.0, 0.3, 0.0], [0.4, 1.0, 0.2], [0.0, -0.5, 1.5]])
    net = np.array([1.0, 2.0, -1.0]) + unit_grid((3, 4, 5)) @ axes
    volume = BezierVolume(net)
    params = np.random.default_rng(5).uniform(0, 1, (500, 3))
    points = volume.evaluate(params)
    for method in ("projection", "newton", "subdivision"):
        result = invert(volume, points, method=method)
        np.testing.assert_allclose(result.params, params, atol=EXACT)
        assert result.inside.all() and result.converged.all()
    assert invert(volume, points, method="projection").iterations.max() == 0


def test_projection_reports_its_error_in_a_curved_lattice(curved, round_trip):
    params, points = round_trip
    result = invert(curved, points, method="projection")
    tol = 1e-10 * curved.size
    assert not result.converged.all()                       # an estimate, not an inversion
    assert np.all(result.residual[result.converged] <= tol)
    assert not np.any(result.inside & ~result.converged)
    true = np.linalg.norm(curved.evaluate(result.params) - points, axis=1)
    np.testing.assert_allclose(result.residual, true, atol=1e-12)


def test_generic_parametric_volume_by_newton():
    class Twisted:
        """An analytic map: a box twisted about z (not a Bezier volume)."""

        bounds = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 2.0]])
        size = 3.0

        def evaluate(self, params):
            s, t, u = np.asarray(params, dtype=float).T
            angle = 0.4 * u
            x, y = s - 0.5, t - 0.5
            return np.stack([x * np.cos(angle) - y * np.sin(angle), x * np.sin(angle) + y * np.cos(angle), u], 1)

        def jacobian(self, params):
            h = 1e-7
            params = np.asarray(params, dtype=float)
            return np.stack([(self.evaluate(params + h * e) - self.evaluate(params - h * e)) / (2 * h)
                             for e in np.eye(3)], axis=2)

    volume = Twisted()
    params = np.random.default_rng(6).uniform([0, 0, 0], [1, 1, 2], (300, 3))
    result = invert(volume, volume.evaluate(params))
    np.testing.assert_allclose(result.params, params, atol=1e-8)
    assert result.inside.all()
    with pytest.raises(ValueError, match="`volume`"):
        invert(volume, volume.evaluate(params), method="subdivision")


# -- inside, outside, boundary ---------------------------------------------------------

def test_points_outside_are_outside_for_every_method(curved):
    rng = np.random.default_rng(7)
    params = rng.uniform(0.0, 1.0, (600, 3))
    axis = rng.integers(0, 3, 600)
    beyond = np.where(rng.random(600) < 0.5, rng.uniform(-0.25, -0.03, 600), rng.uniform(1.03, 1.25, 600))
    params[np.arange(600), axis] = beyond
    points = np.vstack([curved.evaluate(params), [[50.0, 0.0, 0.0], [0.0, -30.0, 4.0]]])
    for method in ("projection", "newton", "subdivision"):
        result = invert(curved, points, method=method)
        assert not result.inside.any(), method
        assert np.isfinite(result.params).all() and np.isfinite(result.residual).all()


@pytest.mark.parametrize("method", METHODS)
def test_boundary_points_are_inside(curved, method):
    rng = np.random.default_rng(8)
    params = rng.uniform(0.0, 1.0, (900, 3))
    axis = rng.integers(0, 3, 900)
    params[np.arange(900), axis] = rng.integers(0, 2, 900)    # a face
    corners = unit_grid((2, 2, 2)).reshape(-1, 3)             # and every corner
    params = np.vstack([params, corners])
    result = invert(curved, curved.evaluate(params), method=method)
    assert result.inside.all()
    np.testing.assert_allclose(result.params, params, atol=ROUND_TRIP)
    assert np.all((result.params >= 0) & (result.params <= 1))


def test_collapsed_face_binds_without_nan():
    # A wedge whose face s = 0 is collapsed onto the z axis: det J = 0 there.
    g = unit_grid()
    angle = g[..., 1] * np.pi / 2
    net = np.stack([g[..., 0] * np.cos(angle), g[..., 0] * np.sin(angle), g[..., 2]], axis=-1)
    volume = BezierVolume(net)
    assert volume.orientation() == 1
    z = np.linspace(0.0, 1.0, 21)
    axis_points = np.stack([0 * z, 0 * z, z], axis=1)
    near = axis_points + [1e-7, 1e-7, 0.0]
    for method in METHODS:
        result = invert(volume, np.vstack([axis_points, near]), method=method)
        assert result.inside.all(), method
        assert np.isfinite(result.params).all()
        np.testing.assert_allclose(volume.evaluate(result.params), np.vstack([axis_points, near]), atol=1e-9)


def test_subdivision_and_fallback_rescue_newton_in_a_strongly_bent_cell():
    volume = BezierVolume(bent_net(span=3.5, noise=0.0))
    params = np.random.default_rng(9).uniform(0.0, 1.0, (6000, 3))
    points = volume.evaluate(params)
    plain = invert(volume, points, method="newton", start="projection", fallback=False)
    assert not plain.inside.all()                   # Newton alone lands on outside roots here
    wrong = ~plain.inside
    assert np.all(plain.residual[wrong & plain.converged] <= 1e-10 * volume.size)   # reported, not garbage
    for result in (invert(volume, points, method="subdivision"), invert(volume, points, method="newton")):
        assert result.inside.all()
        np.testing.assert_allclose(result.params, params, atol=ROUND_TRIP)


# -- folded and degenerate lattices -------------------------------------------------------

def test_folded_volume_is_refused_by_orientation_and_reported_by_invert():
    net = unit_grid().copy()
    net[1, ..., 0], net[2, ..., 0] = 1.5, -0.5     # drag the inner layers past each other: x(s) folds
    volume = BezierVolume(net)
    with pytest.raises(DegenerateError, match="fold"):
        volume.orientation()
    points = np.random.default_rng(10).uniform(0.0, 1.0, (500, 3))
    result = invert(volume, points)
    assert np.isfinite(result.params).all()
    true = np.linalg.norm(volume.evaluate(result.params) - points, axis=1)
    np.testing.assert_allclose(result.residual, true, atol=1e-12)
    assert np.all(true[result.converged] <= 1e-10 * volume.size)   # every claim checks out


def test_degenerate_volume_raises_at_construction():
    flat = unit_grid().copy()
    flat[..., 2] = 0.0
    with pytest.raises(DegenerateError, match="degenerate"):
        BezierVolume(flat)
    with pytest.raises(DegenerateError):
        BezierVolume(np.ones((4, 4, 4, 3)))


# -- det J in Bernstein form and the fold certificate ------------------------------------------

def small_fold_net(push=5.5):
    """A tricubic unit cube with one interior control point pushed off-axis.

    Moving one control point is a rank-one change, ``det J = 1 + push v.grad(B_1 B_2 B_2)``;
    with ``push = 5.5`` it dips to about -0.035 in a small region around
    (0.437, 0.387, 0.588), between the points of a 7 x 7 x 7 grid.
    """
    net = unit_grid().copy()
    net[1, 2, 2] += push * np.array([0.42, -0.85, -0.32])
    return net


def sample_grid(n):
    return unit_grid((n, n, n)).reshape(-1, 3)


@pytest.mark.parametrize("net", [
    bent_net(),
    bent_net(span=3.5, noise=0.0),
    small_fold_net(),
    unit_grid((2, 3, 4)) + 0.1 * np.random.default_rng(20).normal(size=(2, 3, 4, 3)),
    unit_grid((3, 2, 2)) ** 2 + 0.05 * np.random.default_rng(21).normal(size=(3, 2, 2, 3)),
], ids=["bent", "strongly-bent", "small-fold", "degree-123", "degree-211"])
def test_determinant_coefficients_match_the_jacobian(net):
    volume = BezierVolume(net)
    coefficients = jacobian_determinant_bernstein(net)
    assert coefficients.shape == tuple(3 * d for d in volume.degree)
    params = np.random.default_rng(22).uniform(0.0, 1.0, (400, 3))
    params = np.vstack([params, unit_grid((2, 2, 2)).reshape(-1, 3)])
    expected = np.linalg.det(volume.jacobian(params))
    scale = np.abs(expected).max()
    np.testing.assert_allclose(evaluate_bernstein(coefficients, params), expected, rtol=0, atol=DETERMINANT * scale)
    np.testing.assert_array_equal(volume.jacobian_determinant(), coefficients)


def test_determinant_coefficients_match_central_differences():
    volume = BezierVolume(bent_net())
    params = np.random.default_rng(23).uniform(0.1, 0.9, (50, 3))
    h = 1e-5
    numeric = np.stack([(volume.evaluate(params + h * e) - volume.evaluate(params - h * e)) / (2 * h)
                        for e in np.eye(3)], axis=2)
    np.testing.assert_allclose(evaluate_bernstein(volume.jacobian_determinant(), params),
                               np.linalg.det(numeric), rtol=1e-8)


def test_determinant_coefficients_invariants():
    grid = unit_grid()
    matrix = np.array([[2.0, 0.3, 0.0], [0.1, 1.0, -0.2], [0.0, 0.4, 0.5]])
    affine = grid @ matrix.T + [1.0, -2.0, 3.0]
    np.testing.assert_allclose(jacobian_determinant_bernstein(affine), np.linalg.det(matrix), rtol=1e-13)
    net = bent_net()
    before = net.copy()
    coefficients = jacobian_determinant_bernstein(net)
    np.testing.assert_array_equal(net, before)                       # input not modified
    rotation = np.linalg.qr(np.random.default_rng(24).normal(size=(3, 3)))[0]
    rotation *= np.sign(np.linalg.det(rotation))
    np.testing.assert_allclose(jacobian_determinant_bernstein(2.0 * net @ rotation.T + 5.0), 8.0 * coefficients,
                               atol=1e-12 * np.abs(coefficients).max())
    np.testing.assert_allclose(jacobian_determinant_bernstein(net * [-1.0, 1.0, 1.0]), -coefficients, atol=EXACT)
    with pytest.raises(ValueError, match="`control_points`"):
        jacobian_determinant_bernstein(np.zeros((1, 4, 4, 3)))


def test_small_fold_missed_by_the_sample_grid_is_caught():
    net = small_fold_net()
    volume = BezierVolume(net)
    coarse = np.linalg.det(volume.jacobian(sample_grid(7)))         # the old (2 * degree + 1)^3 grid
    assert coarse.min() > 0.04
    dense = np.linalg.det(volume.jacobian(sample_grid(49)))
    assert dense.min() < -0.03 and np.mean(dense < 0) < 0.01       # it folds, in a small region
    outcome = certify_jacobian_sign(volume.jacobian_determinant(), FOLD_TOLERANCE * volume.size ** 3)
    assert outcome.status == "fold" and outcome.sign == 0
    assert np.linalg.det(volume.jacobian(outcome.negative_at[None]))[0] < 0
    assert np.linalg.det(volume.jacobian(outcome.positive_at[None]))[0] > 0
    with pytest.raises(DegenerateError, match="`control_points` fold"):
        volume.orientation()
    assert net[1, 2, 2].tolist() == small_fold_net()[1, 2, 2].tolist()


def test_near_fold_is_certified_by_subdivision():
    # The same push, a little smaller: det J stays >= 0.02 but has negative coefficients.
    volume = BezierVolume(small_fold_net(push=5.2))
    assert np.linalg.det(volume.jacobian(sample_grid(49))).min() > 0.02
    coefficients = volume.jacobian_determinant()
    assert coefficients.min() < -0.5
    outcome = certify_jacobian_sign(coefficients, FOLD_TOLERANCE * volume.size ** 3)
    assert (outcome.sign, outcome.status) == (1, "certified") and outcome.depth >= 1
    assert volume.orientation() == 1
    undecided = certify_jacobian_sign(coefficients, FOLD_TOLERANCE * volume.size ** 3, depth=0)
    assert (undecided.sign, undecided.status) == (1, "sampled")


@pytest.mark.parametrize("span", [3.5, 6.0])
def test_strongly_curved_injective_cell_is_certified(span):
    volume = BezierVolume(bent_net(span=span, noise=0.0))
    outcome = certify_jacobian_sign(volume.jacobian_determinant(), FOLD_TOLERANCE * volume.size ** 3)
    assert (outcome.sign, outcome.status, outcome.depth) == (1, "certified", 0)
    assert volume.orientation() == 1
    mirrored = BezierVolume(bent_net(span=span, noise=0.0) * [-1.0, 1.0, 1.0])
    assert mirrored.orientation() == -1


def test_collapsed_face_is_certified():
    g = unit_grid()
    angle = g[..., 1] * np.pi / 2
    volume = BezierVolume(np.stack([g[..., 0] * np.cos(angle), g[..., 0] * np.sin(angle), g[..., 2]], axis=-1))
    coefficients = volume.jacobian_determinant()
    np.testing.assert_array_equal(coefficients[0], 0.0)             # det J = 0 on the axis s = 0
    assert coefficients[1:].min() > 0                               # and > 0 inside
    outcome = certify_jacobian_sign(coefficients, FOLD_TOLERANCE * volume.size ** 3)
    assert (outcome.sign, outcome.status, outcome.depth) == (1, "certified", 0)


def test_certificate_edge_cases_and_errors():
    assert certify_jacobian_sign(np.zeros((3, 3, 3)), 1e-12).status == "vanishes"
    assert certify_jacobian_sign(-np.ones((2, 2, 2))).sign == -1
    assert certify_jacobian_sign(np.full((3, 3, 3), 1e-13), 1e-12).status == "vanishes"
    with pytest.raises(ValueError, match="`coefficients`"):
        certify_jacobian_sign(np.ones((2, 2)))
    with pytest.raises(ValueError, match="`tolerance`"):
        certify_jacobian_sign(np.ones((2, 2, 2)), -1.0)
    with pytest.raises(ValueError, match="`depth`"):
        certify_jacobian_sign(np.ones((2, 2, 2)), depth=-1)


# -- the record and errors ---------------------------------------------------------------

def test_inversion_is_frozen(curved, round_trip):
    result = invert(curved, round_trip[1][:10])
    assert isinstance(result, Inversion) and result.method == "newton"
    for name in ("params", "converged", "residual", "iterations", "inside"):
        assert not getattr(result, name).flags.writeable
    with pytest.raises(AttributeError):
        result.method = "projection"
    with pytest.raises(ValueError):
        result.params[0, 0] = 1.0


def test_deterministic_and_inputs_unmodified(curved, round_trip):
    points = round_trip[1][:500].copy()
    before = points.copy()
    net = curved.control_points.copy()
    first = invert(curved, points, method="subdivision")
    second = invert(curved, points, method="subdivision")
    np.testing.assert_array_equal(points, before)
    np.testing.assert_array_equal(curved.control_points, net)
    np.testing.assert_array_equal(first.params, second.params)


@pytest.mark.parametrize("kwargs, name", [
    ({"method": "bisection"}, "method"),
    ({"start": "random"}, "start"),
    ({"tol": -1.0}, "tol"),
    ({"max_iter": 0}, "max_iter"),
    ({"depth": -1}, "depth"),
    ({"candidates": 0}, "candidates"),
])
def test_bad_arguments_name_themselves(curved, kwargs, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        invert(curved, [[0.5, 0.5, 0.5]], **kwargs)


def test_bad_points_and_volumes(curved):
    with pytest.raises(ValueError, match="`points`"):
        invert(curved, [[0.5, np.nan, 0.5]])
    with pytest.raises(ValueError, match="`points`"):
        invert(curved, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="`volume`"):
        invert(object(), [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="`control_points`"):
        BezierVolume(np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="`control_points`"):
        BezierVolume(np.zeros((1, 4, 4, 3)))
    with pytest.raises(ValueError, match="`axis`"):
        curved.split(3)


def test_public_names():
    for name in ("invert", "Inversion", "BezierVolume", "inversion"):
        assert name in lattices.__all__
    assert lattices.invert is invert


# -- large batches ---------------------------------------------------------------------------

def _large(curved, n, method):
    params = np.random.default_rng(11).uniform(0.0, 1.0, (n, 3))
    result = invert(curved, curved.evaluate(params), method=method)
    assert result.inside.all() and result.converged.all()
    np.testing.assert_allclose(result.params, params, atol=ROUND_TRIP)


@pytest.mark.parametrize("method", METHODS)
def test_batch_of_twenty_thousand(curved, method):
    _large(curved, 20_000, method)


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_batch_of_a_hundred_thousand(curved, method):
    _large(curved, 100_000, method)


# -- regressions ------------------------------------------------------------------

def test_subdivision_does_not_call_a_point_outside_when_a_candidate_box_was_cut():
    # A certified, unfolded cell whose point lies in more than `candidates` boxes.
    net = np.array([[[[-0.700789, 0.276517, 0.653254], [-0.671447, 0.408499, 0.756116], [-0.704836, 0.535147, 0.837234]],
                     [[-0.710356, 0.371851, 0.345741], [-0.708971, 0.534401, 0.460136], [-0.726314, 0.640961, 0.528874]]],
                    [[[0.603445, 0.182074, 1.000808], [0.60027, 0.04946, 1.046991], [0.574371, -0.094978, 1.114893]],
                     [[0.600876, 0.373346, 1.193573], [0.566355, 0.265078, 1.28271], [0.605454, 0.113329, 1.358085]]]])
    volume = BezierVolume(net)
    assert volume.orientation() == 1
    params = np.array([[0.46104389, 0.88777464, 0.51958765]])
    result = invert(volume, volume.evaluate(params), "subdivision")
    assert result.inside.tolist() == [True]
    np.testing.assert_allclose(result.params, params, atol=ROUND_TRIP)


def random_curved_cell(rng, degree):
    """A random curved, twisted cell: a unit box bent, twisted and jittered, kept only if unfolded."""
    while True:
        g = unit_grid(tuple(d + 1 for d in degree))
        angle = rng.uniform(-1.2, 1.2) * g[..., 2]
        x, y = g[..., 0] - 0.5, g[..., 1] - 0.5
        net = np.stack([np.cos(angle) * x - np.sin(angle) * y, np.sin(angle) * x + np.cos(angle) * y,
                        g[..., 2] + rng.uniform(-0.6, 0.6) * x ** 2], axis=-1)
        net = net * rng.uniform(0.5, 2.0, 3) + rng.normal(scale=0.06, size=net.shape)
        try:
            volume = BezierVolume(net)
            if volume.orientation() == 1:
                return volume
        except DegenerateError:
            continue


@pytest.mark.parametrize("candidates", [1, 8])
def test_subdivision_never_calls_an_interior_point_outside(candidates):
    # Interior points of unfolded cells are inside by construction; count the
    # false "outside" answers of subdivision (must be none) beside Newton's.
    # candidates=1 cuts boxes holding the point at almost every level.
    rng = np.random.default_rng(11)
    false_subdivision = false_newton = 0
    for cell in range(30):
        volume = random_curved_cell(rng, degree=(int(rng.integers(1, 4)), 2, int(rng.integers(1, 3))))
        params = rng.uniform(0.0, 1.0, (300, 3))
        points = volume.evaluate(params)
        subdivision = invert(volume, points, "subdivision", candidates=candidates)
        newton = invert(volume, points, "newton")
        false_subdivision += int((~subdivision.inside).sum())
        false_newton += int((~newton.inside).sum())
        inside = subdivision.inside
        np.testing.assert_allclose(volume.evaluate(subdivision.params[inside]), points[inside],
                                   atol=1e-10 * volume.size)
    assert false_subdivision == 0, f"subdivision called {false_subdivision} interior points outside (newton: {false_newton})"


def test_converged_means_the_residual_is_within_tolerance():
    # A point 1e-9 outside a face: inside by the boundary slack, and its
    # reported residual must not exceed tol * size when it is flagged converged.
    volume = BezierVolume(unit_grid((2, 2, 2)))
    tol = 1e-10
    for method in ("newton", "projection", "subdivision"):
        result = invert(volume, [[1 + 1e-9, 0.5, 0.5], [0.3, -5e-10, 0.5], [0.5, 0.5, 0.5]], method, tol=tol)
        assert result.inside.all() and result.converged.all()
        assert np.all(result.residual <= tol * volume.size)
        np.testing.assert_allclose(volume.evaluate(result.params), [[1 + 1e-9, 0.5, 0.5], [0.3, -5e-10, 0.5],
                                                                    [0.5, 0.5, 0.5]], atol=tol * volume.size)
    curved = BezierVolume(bent_net())
    params = np.random.default_rng(12).uniform(0, 1, (500, 3))
    params[:, 0] = np.where(params[:, 0] > 0.5, 1.0, 0.0) + np.random.default_rng(13).normal(scale=1e-9, size=500)
    result = invert(curved, curved.evaluate(params))
    assert np.all(result.residual[result.converged] <= 1e-10 * curved.size)
    assert not np.any(result.inside & ~result.converged)


def test_det_j_coefficients_of_a_batch_are_those_of_each_net():
    rng = np.random.default_rng(11)
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 3)] * 3, indexing="ij"), axis=-1)
    nets = grid + rng.normal(0, 0.05, (2, 4) + grid.shape)
    batch = jacobian_determinant_bernstein(nets)
    assert batch.shape == (2, 4, 6, 6, 6)
    for i, j in np.ndindex(2, 4):
        np.testing.assert_allclose(batch[i, j], jacobian_determinant_bernstein(nets[i, j]), rtol=0, atol=1e-14)
