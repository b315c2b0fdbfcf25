"""The parallelepiped back-end: identity, precision, bases, locality, Jacobians, errors."""

import itertools
from math import comb

import numpy as np
import pytest

import lattices as lt
from lattices.backends.parallelepiped import TensorBinding

ROUND_OFF = 1e-12
FD_TOLERANCE = 1e-6

ROTATED_SHEARED = np.array([[1.2, 0.3, -0.1], [-0.2, 0.9, 0.25], [0.15, -0.3, 1.1]])
BASES = [
    dict(basis="bernstein"),
    *[dict(basis="bspline", degree=p, knots=k) for p in range(1, 6) for k in ("clamped", "uniform")],
]


def _lattice(dim=3, shape=None, **kw):
    if dim == 3:
        origin, axes = np.array([0.2, -0.4, 0.1]), ROTATED_SHEARED
    else:
        origin, axes = np.array([0.2, -0.4]), np.array([[1.1, 0.4], [-0.3, 0.9]])
    degree = kw.get("degree", 1)
    if shape is None:
        shape = [max(degree + 2, 4), max(degree + 1, 3), degree + 3][:dim]
    return lt.Parallelepiped(origin, axes, shape, **kw)


def _points(lattice, n=400, margin=0.3, seed=0):
    """Random points in the deformed region grown by ``margin`` (parameter units)."""
    rng = np.random.default_rng(seed)
    low, high = lattice.region[:, 0], lattice.region[:, 1]
    params = rng.uniform(low - margin, high + margin, (n, lattice.dim))
    return lattice.origin + params @ lattice.axes


def _random_pose(lattice, scale=0.05, seed=1):
    return lattice.rest + np.random.default_rng(seed).normal(0, scale, lattice.rest.shape)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("options", BASES, ids=lambda o: "-".join(str(v) for v in o.values()))
@pytest.mark.parametrize("outside", ["identity", "clamp", "fade"])
def test_identity_at_rest(dim, options, outside):
    lattice = _lattice(dim, outside=outside, **options)
    points = _points(lattice)
    binding = lattice.bind(points)
    assert binding.inside.any() and (outside != "identity" or not binding.inside.all())
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest), points, atol=ROUND_OFF, rtol=0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("options", BASES, ids=lambda o: "-".join(str(v) for v in o.values()))
def test_affine_pose_reproduces_the_affine_map(dim, options):
    lattice = _lattice(dim, **options)
    rng = np.random.default_rng(3)
    matrix = np.eye(dim) + rng.normal(0, 0.3, (dim, dim))
    offset = rng.normal(0, 0.5, dim)
    points = _points(lattice, margin=0.0)
    binding = lattice.bind(points)
    assert binding.inside.all()
    moved = lattice.deform(binding, lattice.rest @ matrix.T + offset)
    np.testing.assert_allclose(moved, points @ matrix.T + offset, atol=1e-11, rtol=0)


def test_clamped_rest_points_sit_at_greville_abscissae_not_evenly():
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (6, 6, 6), basis="bspline", degree=3)
    xs = np.unique(lattice.rest[:, 0])
    np.testing.assert_allclose(xs, [0, 1 / 9, 1 / 3, 2 / 3, 8 / 9, 1], atol=ROUND_OFF)
    # The classic bug: with evenly spaced rest points the lattice shrinks at rest.
    even = lattice.rest.copy()
    even[:, 0] = np.linspace(0, 1, 6)[np.arange(216) // 36]
    point = np.array([[0.1, 0.5, 0.5]])
    assert abs(lattice(point, even)[0, 0] - 0.1) > 1e-3
    assert abs(lattice(point)[0, 0] - 0.1) < ROUND_OFF


def test_degree_one_bernstein_is_trilinear_interpolation_of_the_corners():
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (2, 2, 2))
    rng = np.random.default_rng(4)
    corners = lattice.rest + rng.normal(0, 0.2, (8, 3))
    points = rng.uniform(0, 1, (300, 3))
    s, t, u = points.T
    c = corners.reshape(2, 2, 2, 3)
    trilinear = sum(
        ((1 - s) if i == 0 else s)[:, None] * ((1 - t) if j == 0 else t)[:, None]
        * ((1 - u) if k == 0 else u)[:, None] * c[i, j, k]
        for i, j, k in itertools.product(range(2), repeat=3)
    )
    np.testing.assert_allclose(lattice(points, corners), trilinear, atol=ROUND_OFF)


def _naive_bernstein(lattice, points, pose):
    """Position form, every term, one point at a time: the textbook formula."""
    l, m, n = (s - 1 for s in lattice.shape)
    grid = pose.reshape(l + 1, m + 1, n + 1, 3)
    out = []
    for x in points:
        s, t, u = np.linalg.solve(lattice.axes.T, x - lattice.origin)
        total = np.zeros(3)
        for i, j, k in itertools.product(range(l + 1), range(m + 1), range(n + 1)):
            weight = (comb(l, i) * s**i * (1 - s) ** (l - i) * comb(m, j) * t**j * (1 - t) ** (m - j)
                      * comb(n, k) * u**k * (1 - u) ** (n - k))
            total += weight * grid[i, j, k]
        out.append(total)
    return np.array(out)


def test_bernstein_agrees_with_the_textbook_sum_on_a_sheared_lattice():
    lattice = lt.Parallelepiped([0.2, -0.4, 0.1], ROTATED_SHEARED, (4, 3, 5))
    points = _points(lattice, n=60, margin=0.0)
    pose = _random_pose(lattice, 0.1)
    np.testing.assert_allclose(lattice(points, pose), _naive_bernstein(lattice, points, pose), atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_single_span_clamped_bspline_is_the_bernstein_lattice(dim):
    """Clamped knots with no interior knot give the Bernstein basis of that degree."""
    shape = (4, 3, 5)[:dim]
    bspline = _lattice(dim, shape=shape, basis="bspline", degree=tuple(s - 1 for s in shape))
    bernstein = _lattice(dim, shape=shape)
    points = _points(bernstein, margin=0.1)
    pose = _random_pose(bernstein)
    np.testing.assert_allclose(bspline(points, pose), bernstein(points, pose), atol=ROUND_OFF)


@pytest.mark.parametrize("knots", ["clamped", "uniform"])
@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_bspline_weights_agree_with_scipy(knots, degree):
    """scipy's BSpline design matrix evaluates the same Cox-de Boor basis."""
    from scipy.interpolate import BSpline

    from lattices.geometry.bases import cardinal_knots, clamped_knots

    n = degree + 3
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (n, n, n), basis="bspline", degree=degree, knots=knots)
    low, high = lattice.region[0]
    rng = np.random.default_rng(5)
    points = rng.uniform(low, high, (200, 3))
    weights = lattice.bind(points).weights.toarray().reshape(200, n, n, n)
    if knots == "clamped":
        vector, scale = clamped_knots(n, degree), 1.0
    else:
        vector, scale = cardinal_knots(n, degree), n - 1.0
    per_axis = [BSpline.design_matrix(points[:, a] * scale, vector, degree).toarray() for a in range(3)]
    expected = np.einsum("pi,pj,pk->pijk", *per_axis)
    np.testing.assert_allclose(weights, expected, atol=1e-12)


@pytest.mark.parametrize("options", BASES, ids=lambda o: "-".join(str(v) for v in o.values()))
def test_weights_are_a_partition_of_unity_and_match_the_fast_path(options):
    lattice = _lattice(3, **options)
    points = _points(lattice)
    binding = lattice.bind(points)
    weights = binding.weights
    assert weights.shape == (len(points), lattice.n_controls)
    sums = np.asarray(weights.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums[binding.inside], 1.0, atol=ROUND_OFF)
    np.testing.assert_array_equal(sums[~binding.inside], 0.0)
    pose = _random_pose(lattice)
    np.testing.assert_allclose(lattice.deform(binding, pose), points + weights @ (pose - lattice.rest), atol=ROUND_OFF)


def test_bernstein_support_is_global_and_bspline_support_is_local():
    rng = np.random.default_rng(6)
    points = rng.uniform(0, 1, (2000, 3))
    bernstein = lt.Parallelepiped([0, 0, 0], np.eye(3), (6, 6, 6))
    bspline = lt.Parallelepiped([0, 0, 0], np.eye(3), (6, 6, 6), basis="bspline", degree=2)
    target = np.ravel_multi_index((2, 3, 2), (6, 6, 6))
    for lattice in (bernstein, bspline):
        pose = lattice.rest.copy()
        pose[target] += [0.1, -0.05, 0.07]
        moved = np.linalg.norm(lattice(points, pose) - points, axis=1) > 0
        if lattice is bernstein:
            assert moved.all()
        else:
            # Clamped quadratic, 6 controls: knots 0,0,0,1/4,1/2,3/4,1,1,1; basis i lives on [t_i, t_{i+3}].
            knots = np.array([0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1])
            support = np.ones(len(points), dtype=bool)
            for axis, i in enumerate((2, 3, 2)):
                support &= (points[:, axis] > knots[i]) & (points[:, axis] < knots[i + 3])
            np.testing.assert_array_equal(moved, support)


def test_moving_a_few_control_points_matches_the_full_contraction():
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (8, 8, 8), basis="bspline", degree=3)
    points = _points(lattice, n=3000, margin=0.0)
    binding = lattice.bind(points)
    pose = lattice.rest.copy()
    pose[[5, 100, 300]] += [[0.1, 0, 0], [0, 0.2, 0], [0, 0, -0.1]]
    expected = points + binding.weights @ (pose - lattice.rest)
    np.testing.assert_allclose(lattice.deform(binding, pose), expected, atol=ROUND_OFF)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("options", [dict(basis="bernstein"), dict(basis="bspline", degree=3),
                                     dict(basis="bspline", degree=2, knots="uniform")])
@pytest.mark.parametrize("outside", ["identity", "clamp", "fade"])
def test_jacobian_matches_central_differences(dim, options, outside):
    lattice = _lattice(dim, outside=outside, fade_distance=0.4, **options)
    points = _points(lattice, n=120, margin=0.25, seed=7)
    pose = _random_pose(lattice, 0.08)
    jacobian = lattice.jacobian(lattice.bind(points), pose)
    h = 1e-6
    numeric = np.stack([(lattice(points + h * e, pose) - lattice(points - h * e, pose)) / (2 * h)
                        for e in np.eye(dim)], axis=2)
    # Away from the faces, where one-sided kinks make central differences meaningless.
    params = lattice.local_coordinates(points)
    low, high = lattice.region[:, 0], lattice.region[:, 1]
    clear = np.all(np.minimum(np.abs(params - low), np.abs(params - high)) > 1e-4, axis=1)
    assert clear.sum() > 100
    np.testing.assert_allclose(jacobian[clear], numeric[clear], atol=FD_TOLERANCE)


def test_points_on_and_near_the_boundary_faces_are_inside_and_move():
    lattice = lt.Parallelepiped([0.2, -0.4, 0.1], ROTATED_SHEARED, (4, 4, 4))
    rng = np.random.default_rng(8)
    params = rng.uniform(0, 1, (600, 3))
    params[np.arange(600), rng.integers(0, 3, 600)] = rng.choice([0.0, 1.0], 600)
    params += rng.uniform(-1e-13, 1e-13, params.shape)
    points = lattice.origin + params @ lattice.axes
    binding = lattice.bind(points)
    assert binding.inside.all()
    moved = lattice.deform(binding, lattice.rest + [0.01, 0.02, 0.03])
    np.testing.assert_allclose(moved - points, np.broadcast_to([0.01, 0.02, 0.03], points.shape), atol=1e-12)


def test_outside_policies():
    rng = np.random.default_rng(9)
    pose = None
    far = np.array([[1.5, 0.5, 0.5], [0.5, -0.25, 0.5], [3.0, 0.5, 0.5]])
    boundary = np.array([[1.0, 0.5, 0.5], [0.5, 0.0, 0.5], [1.0, 0.5, 0.5]])
    for outside in ("identity", "clamp", "fade"):
        lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (4, 4, 4), outside=outside, fade_distance=1.0)
        pose = lattice.rest + rng.normal(0, 0.05, lattice.rest.shape) if pose is None else pose
        binding = lattice.bind(far)
        moved = lattice.deform(binding, pose) - far
        at_face = lattice(boundary, pose) - boundary
        if outside == "identity":
            assert not binding.inside.any()
            np.testing.assert_array_equal(moved, 0.0)
        elif outside == "clamp":
            assert binding.inside.all()
            np.testing.assert_allclose(moved, at_face, atol=ROUND_OFF)
        else:
            # Fade 3t^2 - 2t^3 with t = 1 - distance / fade_distance; distances 0.5, 0.25, 2.0.
            fade = np.array([0.5, 1 - (3 * 0.25**2 - 2 * 0.25**3), 0.0])
            np.testing.assert_allclose(moved, fade[:, None] * at_face, atol=ROUND_OFF)
            np.testing.assert_array_equal(binding.inside, [True, True, False])


def test_fade_is_continuous_across_the_face_and_at_the_fade_distance():
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (4, 4, 4), outside="fade", fade_distance=0.5)
    pose = lattice.rest + np.random.default_rng(10).normal(0, 0.05, lattice.rest.shape)
    for x in (1.0, 1.5):
        h = 1e-7
        pair = np.array([[x - h, 0.4, 0.6], [x + h, 0.4, 0.6]])
        moved = lattice(pair, pose)
        assert np.abs(moved[1] - moved[0]).max() < 1e-5


def test_binding_is_frozen_and_round_trips_through_a_file(tmp_path):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (5, 4, 6), basis="bspline", degree=2, outside="fade")
    points = _points(lattice, n=500)
    binding = lattice.bind(points)
    with pytest.raises(AttributeError):
        binding.inside = None
    with pytest.raises(ValueError):
        binding.params[0, 0] = 1.0
    path = tmp_path / "binding.npz"
    binding.save(path)
    loaded = lt.Binding.load(path)
    assert isinstance(loaded, TensorBinding)
    pose = _random_pose(lattice)
    np.testing.assert_array_equal(lattice.deform(loaded, pose), lattice.deform(binding, pose))
    assert (loaded.weights != binding.weights).nnz == 0


def test_no_input_is_modified_and_results_are_deterministic():
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (5, 5, 5), basis="bspline", degree=3)
    points = _points(lattice, n=300_000, margin=0.1)
    pose = _random_pose(lattice)
    points_copy, pose_copy, rest_copy = points.copy(), pose.copy(), lattice.rest.copy()
    first = lattice(points, pose)
    second = lattice(points, pose)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(points, points_copy)
    np.testing.assert_array_equal(pose, pose_copy)
    np.testing.assert_array_equal(lattice.rest, rest_copy)
    assert not lattice.rest.flags.writeable
    with pytest.raises(AttributeError):
        lattice.shape = (3, 3, 3)
    with pytest.raises(ValueError):
        lattice.axes[0, 0] = 2.0


@pytest.mark.parametrize("options,shape", [(dict(basis="bernstein"), 8), (dict(basis="bspline", degree=3), 8)])
def test_binding_memory_stays_under_256_bytes_per_point(options, shape):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (shape,) * 3, outside="fade", **options)
    points = _points(lattice, n=20_000, margin=0.0)
    assert lattice.bind(points).nbytes / len(points) <= 256


def test_around_encloses_the_points_with_about_the_requested_controls():
    rng = np.random.default_rng(11)
    points = rng.uniform(-1, 1, (1000, 3)) * [1.0, 0.5, 0.25]
    for options in (dict(), dict(basis="bspline", degree=3), dict(basis="bspline", degree=3, knots="uniform")):
        lattice = lt.Parallelepiped.around(points, controls=200, **options)
        assert lattice.bind(points).inside.all()
        assert 100 <= lattice.n_controls <= 400
        assert lattice.shape[0] >= lattice.shape[1] >= lattice.shape[2]
    exact = lt.Parallelepiped.around(points, shape=(3, 4, 5))
    assert exact.shape == (3, 4, 5)
    flat = lt.Parallelepiped.around(points[:, :2])
    assert flat.dim == 2 and flat.bind(points[:, :2]).inside.all()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_points_are_refused(bad):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (3, 3, 3))
    points = np.zeros((4, 3))
    points[2, 1] = bad
    with pytest.raises(ValueError, match="points"):
        lattice.bind(points)


@pytest.mark.parametrize("call,name", [
    (lambda lat, b: lat.bind(np.zeros((4, 2))), "points"),
    (lambda lat, b: lat.bind(np.zeros(3)), "points"),
    (lambda lat, b: lat.bind(np.zeros((0, 3))), "points"),
    (lambda lat, b: lat.bind("abc"), "points"),
    (lambda lat, b: lat.deform(b, lat.rest[:-1]), "pose"),
    (lambda lat, b: lat.deform(b, lat.rest[:, :2]), "pose"),
    (lambda lat, b: lat.deform(b, np.full(lat.rest.shape, np.nan)), "pose"),
    (lambda lat, b: lat.deform("not a binding", lat.rest), "binding"),
    (lambda lat, b: lt.Parallelepiped([0, 0, 0], np.eye(3), (4, 4, 4)).deform(b, lat.rest), "binding"),
])
def test_bad_arguments_name_themselves(call, name):
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), (3, 3, 3))
    binding = lattice.bind(np.full((5, 3), 0.5))
    with pytest.raises(ValueError, match=name):
        call(lattice, binding)


@pytest.mark.parametrize("kwargs,name", [
    (dict(axes=[[1, 0, 0], [0, 1, 0], [1, 1, 0]]), "axes"),
    (dict(axes=[[1, 0, 0], [0, 1, 0], [0, 0, 0]]), "axes"),
    (dict(axes=np.eye(3)[:2]), "axes"),
    (dict(axes=[[1, 0, 0], [0, np.nan, 0], [0, 0, 1]]), "axes"),
    (dict(origin=[0, 0]), "origin"),
    (dict(shape=(1, 3, 3)), "shape"),
    (dict(shape=(3, 3)), "shape"),
    (dict(basis="nurbs"), "basis"),
    (dict(basis="bspline", knots="periodic"), "knots"),
    (dict(basis="bspline", degree=6, shape=(8, 8, 8)), "degree"),
    (dict(basis="bspline", degree=0), "degree"),
    (dict(basis="bspline", degree=3, shape=(3, 4, 4)), "shape"),
    (dict(basis="bernstein", degree=2, shape=(4, 4, 4)), "degree"),
    (dict(outside="wrap"), "outside"),
    (dict(outside="fade", fade_distance=-1.0), "fade_distance"),
])
def test_bad_construction_names_the_argument(kwargs, name):
    arguments = dict(origin=[0, 0, 0], axes=np.eye(3), shape=(4, 4, 4))
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=name):
        lt.Parallelepiped(**arguments)


def test_degenerate_axes_raise_degenerate_error():
    with pytest.raises(lt.DegenerateError, match="degenerate"):
        lt.Parallelepiped([0, 0, 0], [[1, 0, 0], [0, 1, 0], [1e-14, 1e-14, 1e-14]], (3, 3, 3))


@pytest.mark.parametrize("knots", ["clamped", "uniform"])
def test_mixed_degrees_per_axis_keep_identity_and_affine_precision(knots):
    lattice = lt.Parallelepiped([0.2, -0.4, 0.1], ROTATED_SHEARED, (4, 6, 5), basis="bspline",
                                degree=(1, 3, 2), knots=knots)
    assert lattice.degree == (1, 3, 2)
    points = _points(lattice, n=500, margin=0.0)
    binding = lattice.bind(points)
    assert binding.inside.all()
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest), points, atol=ROUND_OFF)
    matrix = np.array([[1.1, 0.2, 0.0], [0.0, 0.8, 0.3], [0.1, 0.0, 1.2]])
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest @ matrix.T), points @ matrix.T, atol=1e-11)
    rows = np.asarray(binding.weights.getnnz(axis=1))
    assert rows.max() == 2 * 4 * 3


@pytest.mark.parametrize("options", [dict(), dict(basis="bspline", degree=3, outside="fade")])
def test_binding_in_chunks_matches_binding_in_pieces(options):
    """Bind classifies in chunks: a large set deforms exactly as its parts bound one by one."""
    lattice = lt.Parallelepiped([0.2, -0.4, 0.1], ROTATED_SHEARED, (6, 5, 7), **options)
    points = _points(lattice, n=600_000, margin=0.2, seed=12)
    pose = _random_pose(lattice)
    whole = lattice(points, pose)
    parts = np.vstack([lattice(part, pose) for part in np.array_split(points, 7)])
    np.testing.assert_array_equal(whole, parts)


def test_a_shape_too_large_to_build_is_refused_from_the_parameters():
    from lattices.errors import MAX_ELEMENTS

    side = int(round((MAX_ELEMENTS // 3) ** (1 / 3))) + 2
    with pytest.raises(lt.InputError, match="`shape`"):
        lt.Parallelepiped([0, 0, 0], np.eye(3), shape=side)


# -- the declared model: names, immutability, the rig round trip --------------------------------

def test_renamed_fade_is_refused_under_its_old_names():
    with pytest.raises(lt.UnknownNameError, match="'fade'"):
        lt.Parallelepiped([0, 0, 0], np.eye(3), 3, outside="falloff")
    with pytest.raises(TypeError, match="falloff"):
        lt.Parallelepiped([0, 0, 0], np.eye(3), 3, outside="fade", falloff=0.3)
    declared = {p.name: p for p in lt.Parallelepiped.parameters}
    assert declared["fade_distance"].formerly == ("falloff",)
    assert declared["outside"].formerly_choices == {"falloff": "fade"}


def test_a_lattice_is_immutable_and_rebuilds_from_its_parameters_bit_for_bit():
    for options in (dict(), dict(basis="bspline", degree=(3, 2, 3), knots="uniform", outside="fade",
                                 fade_distance=0.4), dict(basis="bspline", outside="clamp")):
        lattice = _lattice(3, shape=(7, 6, 6), **options)
        with pytest.raises(AttributeError, match="immutable"):
            lattice.fade_distance = 1.0
        with pytest.raises(AttributeError, match="immutable"):
            lattice.shape = (2, 2, 2)
        again = type(lattice).from_params(lattice.to_params())
        assert again == lattice and again.fingerprint == lattice.fingerprint and repr(again) == repr(lattice)
        points, pose = _points(lattice, n=3000), _random_pose(lattice)
        binding = lattice.bind(points)
        assert np.array_equal(again.deform(binding, pose), lattice.deform(binding, pose))
        assert np.array_equal(again.jacobian(binding, pose), lattice.jacobian(binding, pose))


def test_a_binding_keeps_its_evaluation_plan_in_its_cache_and_stays_frozen():
    lattice = _lattice(3, shape=(6, 6, 6), basis="bspline", degree=3, outside="clamp")
    points = _points(lattice, n=2000)
    binding = lattice.bind(points)
    first = lattice.deform(binding, _random_pose(lattice))
    assert {"polynomial_plan", "clamped_places"} <= set(binding.cache)
    with pytest.raises(AttributeError, match="frozen"):
        binding.params = None
    assert np.array_equal(lattice.deform(binding, _random_pose(lattice)), first)
    assert np.array_equal(lattice.deform(lattice.bind(points), _random_pose(lattice)), first)


def _meshes(points):
    """The same point set as a `lattices.Mesh`, a pyvista dataset and a trimesh (where installed)."""
    faces = np.arange(3 * (len(points) // 3)).reshape(-1, 3)
    meshes = [lt.Mesh(points, faces)]
    pyvista = pytest.importorskip("pyvista")
    meshes.append(pyvista.PolyData(points, np.hstack([np.full((len(faces), 1), 3), faces]).ravel()))
    try:
        import trimesh
    except ImportError:
        return meshes
    meshes.append(trimesh.Trimesh(points, faces, process=False))
    return meshes


@pytest.mark.parametrize("options", [dict(), dict(controls=100, basis="bspline", degree=2),
                                     dict(shape=(3, 4, 5), knots="uniform", basis="bspline", degree=2)])
def test_around_a_mesh_is_around_its_vertices(options):
    points = np.random.default_rng(21).uniform(-1, 1, (300, 3)) * [1.0, 0.6, 0.3]
    expected = lt.Parallelepiped.around(points, **options)
    for mesh in _meshes(points):
        assert lt.Parallelepiped.around(mesh, **options) == expected, type(mesh).__name__


def test_around_defaults_to_the_glossary_count_for_every_basis():
    from lattices.glossary import DEFAULT_CONTROLS

    points = np.random.default_rng(22).uniform(-1, 1, (300, 3)) * [1.0, 0.5, 0.25]
    for options in (dict(), dict(basis="bspline"), dict(basis="bspline", knots="uniform")):
        assert lt.Parallelepiped.around(points, **options).n_controls == DEFAULT_CONTROLS
    assert lt.Parallelepiped.around(points, basis="bspline", degree=4).shape == (5, 5, 5)   # degree + 1 at least
    assert lt.Parallelepiped.around(points[:, :2]).n_controls == DEFAULT_CONTROLS           # 8 x 8 in 2-D


# -- the public hooks the analysis reads -------------------------------------------------------

@pytest.mark.parametrize("options", BASES[:1] + BASES[5:9], ids=lambda o: "-".join(str(v) for v in o.values()))
def test_bezier_cells_are_the_deformation_on_each_knot_cell(options):
    """Each net, evaluated by de Casteljau's Bernstein sums, is the deformed lattice on its knot cell."""
    lattice = _lattice(3, shape=(6, 5, 7), **options)
    pose = _random_pose(lattice, scale=0.1)
    nets = lattice.bezier_cells(pose)
    spans = [1 if lattice.basis == "bernstein" else n - p for n, p in zip(lattice.shape, lattice.degree)]
    assert nets.shape == (int(np.prod(spans)), *(p + 1 for p in lattice.degree), 3)
    rng = np.random.default_rng(23)
    low, high = lattice.region[:, 0], lattice.region[:, 1]
    for c in rng.choice(len(nets), min(4, len(nets)), replace=False):
        cell = np.unravel_index(c, spans)
        local = rng.uniform(0, 1, (50, 3))
        params = low + (np.array(cell) + local) / spans * (high - low)
        values = [np.stack([comb(p, i) * x ** i * (1 - x) ** (p - i) for i in range(p + 1)], axis=1)
                  for p, x in zip(lattice.degree, local.T)]
        mapped = np.einsum("pi,pj,pk,ijkd->pd", *values, nets[c])
        points = lattice.origin + params @ lattice.axes
        np.testing.assert_allclose(mapped, lattice(points, pose), atol=1e-11)
    rows = [m.sum(axis=1) for m in lattice.extraction_matrices()]
    assert all(np.allclose(r, 1.0, atol=ROUND_OFF) for r in rows)
    assert np.array_equal(lattice.bezier_cells(), lattice.bezier_cells(lattice.rest))


@pytest.mark.parametrize("dim", [2, 3])
def test_boundary_samples_lie_on_the_region_faces_with_outward_normals(dim):
    lattice = _lattice(dim, basis="bspline", degree=3, knots="uniform")
    points, normals = lattice.boundary_samples(50, seed=4)
    assert points.shape == normals.shape and len(points) >= 50
    params = lattice.local_coordinates(points)
    low, high = lattice.region[:, 0], lattice.region[:, 1]
    on_low, on_high = np.isclose(params, low, atol=1e-12), np.isclose(params, high, atol=1e-12)
    assert np.all(on_low.any(axis=1) | on_high.any(axis=1))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=ROUND_OFF)
    outward = lattice.local_coordinates(points + 1e-6 * normals)
    assert np.all(np.any((outward < low) | (outward > high), axis=1))
    again, _ = lattice.boundary_samples(50, seed=4)
    assert np.array_equal(points, again)


@pytest.mark.parametrize("options", BASES[:1] + BASES[3:7], ids=lambda o: "-".join(str(v) for v in o.values()))
def test_axis_basis_is_a_partition_of_unity_and_its_derivative_the_slope(options):
    lattice = _lattice(3, shape=(6, 5, 7), **options)
    low, high = lattice.region[1]
    x = np.linspace(low, high, 41)[1:-1]
    start, values = lattice.axis_basis(1, x)
    np.testing.assert_allclose(values.sum(axis=1), 1.0, atol=ROUND_OFF)
    assert values.shape == (x.size, lattice.degree[1] + 1) and start.min() >= 0
    h = 1e-6
    _, slope = lattice.axis_basis(1, x, 1, start + lattice.degree[1] if lattice.basis == "bspline" else None)
    (_, up), (_, down) = (lattice.axis_basis(1, x + s, 0, start + lattice.degree[1] if lattice.basis == "bspline"
                                             else None) for s in (h, -h))
    np.testing.assert_allclose(slope, (up - down) / (2 * h), atol=1e-6 * max(1.0, np.abs(slope).max()))
    with pytest.raises(lt.InputError, match="`axis`"):
        lattice.axis_basis(3, x)
