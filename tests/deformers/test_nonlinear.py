"""Barr's taper, twist and bend, affine maps and composition, against closed forms."""

import numpy as np
import pytest

import lattices
from lattices.deformers.nonlinear import AnalyticDeformer

#: Tolerances, in one place.
EXACT = 1e-12
FD_STEP = 1e-6
FD_TOL = 1e-6


def rng(seed=0):
    return np.random.default_rng(seed)


def cloud(n=400, seed=0, scale=2.0):
    return rng(seed).uniform(-scale, scale, (n, 3))


def rotation(axis, angle):
    """Rotation matrices about coordinate axis ``axis`` (Rodrigues), one per angle."""
    e = np.eye(3)[axis]
    k = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    angle = np.asarray(angle)[:, None, None]
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def jac(d, points, pose=None):
    """The deformer's analytic Jacobian at ``points`` (bound for it)."""
    return d.jacobian(d.bind(points), pose)


def finite_difference(func, points, step=FD_STEP):
    jac = np.empty((points.shape[0], 3, 3))
    for j in range(3):
        delta = np.zeros(3)
        delta[j] = step
        jac[:, :, j] = (func(points + delta) - func(points - delta)) / (2 * step)
    return jac


def all_deformers():
    """One configured instance of each analytic deformer (with and without bounds)."""
    return [
        lattices.Affine(np.array([[1.2, 0.3, 0.0], [-0.1, 0.9, 0.4], [0.2, 0.0, 1.1]]), [0.5, -1.0, 2.0]),
        lattices.Taper("z", (-1.0, 2.0, 1.5, 0.5)),
        lattices.Taper("x", lambda a: 1.0 + 0.2 * np.sin(a), derivative=lambda a: 0.2 * np.cos(a), bounds=(-1.0, 1.5)),
        lattices.Taper("y", lambda a: 1.0 + 0.1 * a * a),
        lattices.Twist("z", 0.7, center=0.3),
        lattices.Twist("x", -1.1, center=0.0, bounds=(-0.5, 1.0)),
        lattices.Bend("y", "z", 0.4, center=0.2, bounds=(-0.8, 1.2)),
        lattices.Bend("x", "y", -0.6),
        lattices.Compose([lattices.Twist("y", 0.5), lattices.Bend("z", "x", 0.3, bounds=(-1, 1)),
                          lattices.Taper("z", (0.0, 1.0, 1.0, 0.8))]),
    ]


IDS = ["affine", "taper-linear", "taper-callable-bounded", "taper-fd", "twist", "twist-bounded",
       "bend-bounded", "bend-unbounded", "compose"]


# -- closed forms, written out independently ------------------------------------------

def test_affine_matches_formula():
    points = cloud()
    matrix = rng(1).normal(size=(3, 3))
    offset = rng(2).normal(size=3)
    out = lattices.Affine(matrix, offset)(points)
    expected = np.einsum("ij,nj->ni", matrix, points) + offset
    np.testing.assert_allclose(out, expected, atol=EXACT)


@pytest.mark.parametrize("dim", [2, 3])
def test_affine_kernel_matches_a_loop(dim):
    """The compiled affine rows against the sum written out per point."""
    from lattices._kernels.affine import affine_rows

    points = rng(26).normal(size=(257, dim))
    matrix, offset = rng(27).normal(size=(dim, dim)), rng(28).normal(size=dim)
    out = np.empty_like(points)
    affine_rows(points, matrix, offset, out)
    expected = np.array([[offset[i] + sum(matrix[i, j] * p[j] for j in range(dim)) for i in range(dim)]
                         for p in points])
    np.testing.assert_allclose(out, expected, atol=EXACT)
    d = lattices.Affine(matrix, offset)
    big = rng(29).normal(size=(200_000, dim))
    rows = rng(30).choice(len(big), 100, replace=False)
    np.testing.assert_array_equal(d(big)[rows], d(big[rows]))


def test_affine_accepts_homogeneous_and_block_forms():
    points = cloud(20)
    matrix, offset = rng(3).normal(size=(3, 3)), rng(4).normal(size=3)
    d = lattices.Affine()
    b = d.bind(points)
    block = np.hstack([matrix, offset[:, None]])
    homogeneous = np.vstack([block, [0, 0, 0, 1]])
    expected = points @ matrix.T + offset
    np.testing.assert_allclose(d.deform(b, block), expected, atol=EXACT)
    np.testing.assert_allclose(d.deform(b, homogeneous), expected, atol=EXACT)


def test_affine_in_2d():
    points = rng(5).normal(size=(10, 2))
    d = lattices.Affine([[0.0, -1.0], [1.0, 0.0]], [1.0, 2.0])
    np.testing.assert_allclose(d(points), np.c_[-points[:, 1] + 1, points[:, 0] + 2], atol=EXACT)
    assert jac(d, points).shape == (10, 2, 2)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_twist_matches_rotation_about_axis(axis):
    points = cloud(seed=axis)
    rate, center = 0.9, -0.4
    out = lattices.Twist(axis, rate, center=center)(points)
    expected = np.einsum("nij,nj->ni", rotation(axis, rate * (points[:, axis] - center)), points)
    np.testing.assert_allclose(out, expected, atol=EXACT)


def test_twist_bounds_clamp_the_angle():
    points = cloud(seed=7)
    low, high = -0.5, 1.0
    out = lattices.Twist("z", 1.3, bounds=(low, high))(points)
    angle = 1.3 * np.clip(points[:, 2], low, high)
    expected = np.einsum("nij,nj->ni", rotation(2, angle), points)
    np.testing.assert_allclose(out, expected, atol=EXACT)


def test_taper_matches_formula():
    points = cloud(seed=8)
    out = lattices.Taper("z", (-1.0, 3.0, 2.0, 0.0))(points)
    r = 2.0 + (0.0 - 2.0) * (points[:, 2] + 1.0) / 4.0
    np.testing.assert_allclose(out, np.c_[r * points[:, 0], r * points[:, 1], points[:, 2]], atol=EXACT)


def test_taper_callable_with_bounds():
    points = cloud(seed=9)
    profile = lambda a: np.exp(0.3 * a)  # noqa: E731
    out = lattices.Taper("y", profile, bounds=(-1.0, 0.5))(points)
    r = np.exp(0.3 * np.clip(points[:, 1], -1.0, 0.5))
    np.testing.assert_allclose(out, np.c_[r * points[:, 0], points[:, 1], r * points[:, 2]], atol=EXACT)


def barr_bend(points, k, y0, ymin, ymax):
    """Barr's bend along y toward z, branch by branch as Barr (1984) prints it."""
    x, y, z = points.T
    yhat = np.clip(y, ymin, ymax)
    theta = k * (yhat - y0)
    c, s = np.cos(theta), np.sin(theta)
    Y = -s * (z - 1 / k) + y0
    Z = c * (z - 1 / k) + 1 / k
    below, above = y < ymin, y > ymax
    Y = np.where(below, Y + c * (y - ymin), np.where(above, Y + c * (y - ymax), Y))
    Z = np.where(below, Z + s * (y - ymin), np.where(above, Z + s * (y - ymax), Z))
    return np.c_[x, Y, Z]


@pytest.mark.parametrize("k", [0.8, -0.5, 1e-3])
def test_bend_matches_barr(k):
    points = cloud(seed=10)
    out = lattices.Bend("y", "z", k, center=0.3, bounds=(-1.0, 1.5))(points)
    np.testing.assert_allclose(out, barr_bend(points, k, 0.3, -1.0, 1.5), atol=1e-9)


def test_bend_other_axes_is_a_relabelling():
    points = cloud(seed=11)
    # axis x, toward y, about z: the Barr frame (x, y, z) is (z, x, y) here.
    out = lattices.Bend("x", "y", 0.7, center=0.1, bounds=(-0.5, 1.0))(points)
    barr = barr_bend(points[:, [2, 0, 1]], 0.7, 0.1, -0.5, 1.0)
    np.testing.assert_allclose(out, barr[:, [1, 2, 0]], atol=EXACT)


def test_bend_quarter_circle_geometry():
    k = 2.0
    y = np.linspace(0, np.pi / 2 / k, 50)
    centre_line = np.c_[np.zeros_like(y), y, np.zeros_like(y)]
    out = lattices.Bend("y", "z", k, bounds=(0, np.pi / 2 / k))(centre_line)
    # The centre line lies on the circle of radius 1/k centred at (y0, 1/k).
    np.testing.assert_allclose(np.hypot(out[:, 1], out[:, 2] - 1 / k), 1 / k, atol=EXACT)
    np.testing.assert_allclose(out[-1], [0, 1 / k, 1 / k], atol=EXACT)


def test_bend_small_rate_tends_to_identity_without_nan():
    points = cloud(seed=12)
    for k in (0.0, 1e-300, 1e-12, 1e-7):
        out = lattices.Bend("y", "z", k, bounds=(-1, 1))(points)
        assert np.isfinite(out).all()
        np.testing.assert_allclose(out, points, atol=10 * abs(k) * 4 + EXACT)
        assert np.isfinite(jac(lattices.Bend("y", "z", k), points)).all()


def test_bend_is_continuous_and_g1_across_the_region_ends():
    k, low, high = 0.9, -0.7, 1.1
    d = lattices.Bend("y", "z", k, center=0.2, bounds=(low, high))
    base = rng(13).uniform(-0.5, 0.5, (50, 3))
    for end in (low, high):
        on = base.copy()
        on[:, 1] = end
        eps = 1e-9
        inner, outer = on.copy(), on.copy()
        inner[:, 1] -= np.sign(end - 0.2) * eps
        outer[:, 1] += np.sign(end - 0.2) * eps
        np.testing.assert_allclose(d(inner), d(outer), atol=10 * eps)
        j_in, j_out = jac(d, inner), jac(d, outer)
        # Columns d/dx and d/dz agree; d/dy agrees in direction, and exactly on z = 0.
        np.testing.assert_allclose(j_in[:, :, [0, 2]], j_out[:, :, [0, 2]], atol=1e-8)
        u_in = j_in[:, :, 1] / np.linalg.norm(j_in[:, :, 1], axis=1)[:, None]
        u_out = j_out[:, :, 1] / np.linalg.norm(j_out[:, :, 1], axis=1)[:, None]
        np.testing.assert_allclose(u_in, u_out, atol=1e-8)
        centre = on.copy()
        centre[:, 2] = 0.0
        c_in, c_out = centre.copy(), centre.copy()
        c_in[:, 1] -= np.sign(end - 0.2) * eps
        c_out[:, 1] += np.sign(end - 0.2) * eps
        np.testing.assert_allclose(jac(d, c_in), jac(d, c_out), atol=1e-8)


def test_taper_to_point_maps_top_to_point_and_keeps_bottom():
    g = np.linspace(-1, 1, 5)
    box = np.array(np.meshgrid(g, g, np.linspace(0.5, 2.5, 5), indexing="ij")).reshape(3, -1).T
    d = lattices.Taper.to_point(box, axis="z")
    out = d(box)
    top, bottom = box[:, 2] == 2.5, box[:, 2] == 0.5
    np.testing.assert_allclose(out[top], np.c_[np.zeros((top.sum(), 2)), np.full(top.sum(), 2.5)], atol=EXACT)
    np.testing.assert_array_equal(out[bottom], box[bottom])
    # s(z) = (max z - z) / (max z - min z) in between
    s = (2.5 - box[:, 2]) / 2.0
    np.testing.assert_allclose(out[:, :2], box[:, :2] * s[:, None], atol=EXACT)


# -- properties shared by every analytic deformer ------------------------------------

@pytest.mark.parametrize("d", all_deformers(), ids=IDS)
def test_identity_at_rest(d):
    points = cloud(seed=14)
    np.testing.assert_array_equal(d.deform(d.bind(points), d.rest), points)
    np.testing.assert_allclose(jac(d, points, d.rest), np.broadcast_to(np.eye(3), (len(points), 3, 3)), atol=1e-9)


@pytest.mark.parametrize("d", all_deformers(), ids=IDS)
def test_jacobian_matches_central_differences(d):
    points = cloud(300, seed=15)
    expected = finite_difference(lambda p: d(p), points)
    np.testing.assert_allclose(jac(d, points), expected, atol=FD_TOL, rtol=FD_TOL)


@pytest.mark.parametrize("d", all_deformers(), ids=IDS)
def test_normals_are_perpendicular_to_mapped_tangents(d):
    points = cloud(200, seed=16)
    normals = rng(17).normal(size=(200, 3))
    # Two tangents perpendicular to each normal.
    t1 = np.cross(normals, rng(18).normal(size=(200, 3)))
    t2 = np.cross(normals, t1)
    jacobian = jac(d, points)
    mapped = d.transform_normals(points, normals)
    np.testing.assert_allclose(np.linalg.norm(mapped, axis=1), 1.0, atol=EXACT)
    for t in (t1, t2):
        np.testing.assert_allclose(np.einsum("ni,nij,nj->n", mapped, jacobian, t), 0.0, atol=1e-9)
    expected = np.einsum("nji,nj->ni", np.linalg.inv(jacobian), normals)
    expected /= np.linalg.norm(expected, axis=1)[:, None]
    np.testing.assert_allclose(mapped, expected, atol=1e-9)


@pytest.mark.parametrize("d", all_deformers(), ids=IDS)
def test_inputs_not_modified_and_deterministic(d):
    points = cloud(100, seed=19)
    normals = rng(20).normal(size=(100, 3))
    p0, n0 = points.copy(), normals.copy()
    first = d(points)
    jac(d, points)
    d.transform_normals(points, normals)
    assert np.array_equal(points, p0) and np.array_equal(normals, n0)
    assert np.array_equal(first, d(points))


def test_stored_pose_versus_re_pose():
    points = cloud(50, seed=21)
    d = lattices.Twist("z", 0.5)
    b = d.bind(points)
    assert d.pose == {"rate": 0.5} and d.rest == {"rate": 0.0}
    np.testing.assert_array_equal(d.deform(b), d(points))
    np.testing.assert_allclose(d.deform(b, {"rate": 1.0}), lattices.Twist("z", 1.0)(points), atol=EXACT)
    np.testing.assert_allclose(d.deform(b, 1.0), lattices.Twist("z", 1.0)(points), atol=EXACT)
    assert not np.allclose(d.deform(b), points)


def test_compose_is_sequential_application():
    points = cloud(seed=22)
    parts = [lattices.Twist("z", 0.4), lattices.Bend("y", "z", 0.3), lattices.Affine(np.diag([1, 2, 3.0]))]
    out = lattices.Compose(parts)(points)
    expected = points
    for part in parts:
        expected = part(expected)
    np.testing.assert_allclose(out, expected, atol=EXACT)
    d = lattices.Compose(parts)
    poses = (0.0, {"rate": 0.0}, d.rest[2])
    np.testing.assert_array_equal(d.deform(d.bind(points), poses), points)


def test_taper_without_derivative_uses_profile_differences():
    points = cloud(100, seed=23)
    exact = lattices.Taper("z", np.sin, derivative=np.cos)
    approx = lattices.Taper("z", np.sin)
    np.testing.assert_allclose(jac(approx, points), jac(exact, points), atol=1e-8)


def test_large_inputs_are_chunked_consistently():
    points = rng(24).normal(size=(300_000, 3))
    d = lattices.Bend("y", "z", 0.5, bounds=(-1, 1))
    out = d(points)
    rows = rng(25).choice(len(points), 100, replace=False)
    np.testing.assert_array_equal(out[rows], d(points[rows]))


# -- bad input ---------------------------------------------------------------------------

@pytest.mark.parametrize("make, name", [
    (lambda: lattices.Twist("w", 1.0), "axis"),
    (lambda: lattices.Twist(5, 1.0), "axis"),
    (lambda: lattices.Twist("z", np.nan), "rate"),
    (lambda: lattices.Twist("z", 1.0, center=np.inf), "center"),
    (lambda: lattices.Twist("z", 1.0, bounds=(1.0, 0.0)), "bounds"),
    (lambda: lattices.Twist("z", 1.0, bounds=(0.0, np.nan)), "bounds"),
    (lambda: lattices.Twist("z", 1.0, bounds=(0.0, 1.0, 2.0)), "bounds"),
    (lambda: lattices.Bend("y", "y", 1.0), "toward"),
    (lambda: lattices.Bend("y", "q", 1.0), "toward"),
    (lambda: lattices.Bend("y", "z", "fast"), "rate"),
    (lambda: lattices.Taper("z", (0.0, 0.0, 1.0, 2.0)), "profile"),
    (lambda: lattices.Taper("z", (0.0, 1.0, 1.0)), "profile"),
    (lambda: lattices.Taper("z", (0.0, 1.0, np.nan, 1.0)), "profile"),
    (lambda: lattices.Taper("z", np.sin, derivative=3.0), "derivative"),
    (lambda: lattices.Affine(np.ones((3, 2))), "matrix"),
    (lambda: lattices.Affine(np.eye(3), [0.0, np.nan, 0.0]), "offset"),
    (lambda: lattices.Compose([]), "deformers"),
    (lambda: lattices.Compose([lattices.Twist(), "bend"]), "deformers"),
    (lambda: lattices.Compose([lattices.Twist(), lattices.Affine(np.eye(2))]), "deformers"),
])
def test_bad_construction_names_the_argument(make, name):
    with pytest.raises(ValueError, match=f"`{name}"):
        make()


@pytest.mark.parametrize("points", [np.zeros((0, 3)), np.zeros((4, 2)), np.zeros(3), [[0.0, np.nan, 1.0]],
                                    [["a", "b", "c"]]])
def test_bad_points_name_the_argument(points):
    d = lattices.Twist("z", 1.0)
    with pytest.raises(ValueError, match="`points`"):
        d(points)
    with pytest.raises(ValueError, match="`points`"):
        d.bind(points)


def test_bad_poses_and_normals():
    points = cloud(5)
    twist, taper, affine = lattices.Twist(), lattices.Taper(), lattices.Affine()
    with pytest.raises(ValueError, match="`pose`"):
        twist.deform(twist.bind(points), {"speed": 1.0})
    with pytest.raises(ValueError, match="`rate`"):
        twist.deform(twist.bind(points), np.inf)
    with pytest.raises(ValueError, match="`profile`"):
        taper(points, lambda a: np.ones(3))
    with pytest.raises(ValueError, match="`profile`"):
        taper(points, lambda a: np.full_like(a, np.nan))
    with pytest.raises(ValueError, match="`pose`"):
        affine.deform(affine.bind(points), np.ones((3, 3)))
    with pytest.raises(ValueError, match="`pose`"):
        lattices.Compose([twist]).deform(lattices.Compose([twist]).bind(points), (0.0, 0.0))
    with pytest.raises(ValueError, match="`normals`"):
        twist.transform_normals(points, np.ones((4, 3)))
    with pytest.raises(ValueError, match="`binding`"):
        twist.deform(lattices.Bend().bind(points))


def test_collapsed_normals_raise():
    d = lattices.Taper.to_point(np.array([[0, 0, 0.0], [0, 0, 1.0]]))
    with pytest.raises(ValueError, match="`normals`"):
        d.transform_normals([[0.5, 0.5, 1.0]], [[0.0, 0.0, 1.0]])


def test_every_analytic_deformer_is_exported():
    for name in ("Affine", "Taper", "Twist", "Bend", "Compose"):
        assert name in lattices.__all__
        assert issubclass(getattr(lattices, name), AnalyticDeformer)


# -- the declared parameters -------------------------------------------------------------

def test_axes_read_back_as_letters_and_rebuild_bit_for_bit():
    points = cloud(60, seed=31)
    for d in all_deformers() + [lattices.Twist(0, 0.4, origin=[1.0, 2.0, 3.0]), lattices.Bend(2, 0, 0.3)]:
        params = d.to_params()
        assert all(params[name] in ("x", "y", "z") for name in ("axis", "toward") if name in params)
        again = type(d).from_params(params)
        assert again == d and again.fingerprint == d.fingerprint
        assert np.array_equal(again(points), d(points))
        assert np.array_equal(jac(again, points), jac(d, points))
    assert lattices.Twist(2, 0.5) == lattices.Twist("Z", 0.5)
    assert repr(lattices.Bend(0, 1, 0.5)) == "Bend(axis='x', toward='y', rate=0.5)"


def test_the_map_parameters_are_the_pose_and_stay_out_of_the_fingerprint():
    points = cloud(40, seed=32)
    slow, fast = lattices.Twist("z", 0.5), lattices.Twist("z", 1.0)
    assert slow.fingerprint == fast.fingerprint and slow != fast
    np.testing.assert_array_equal(fast.deform(slow.bind(points)), fast(points))      # one binding, any rate
    assert lattices.Twist("z", 0.5, center=1.0).fingerprint != slow.fingerprint
    assert lattices.Affine(np.eye(3) * 2).fingerprint == lattices.Affine().fingerprint
    assert lattices.Affine(np.eye(2)).fingerprint != lattices.Affine().fingerprint      # the dimension counts
    parts = lambda rate: lattices.Compose([lattices.Twist("z", rate), lattices.Bend()])  # noqa: E731
    assert parts(0.5).fingerprint == parts(1.0).fingerprint and parts(0.5) != parts(1.0)


def test_analytic_deformers_are_immutable():
    for d in all_deformers():
        fingerprint = d.fingerprint
        for name in ("axis", "center", "bounds", "origin", "dim", "deformers", "_pose"):
            with pytest.raises(AttributeError, match="immutable"):
                setattr(d, name, 3.0)
        assert d.fingerprint == fingerprint


def test_jacobian_takes_a_binding_of_this_deformer():
    points = cloud(10, seed=33)
    twist = lattices.Twist("z", 1.0)
    with pytest.raises(ValueError, match="`binding`.*bind the points first"):
        twist.jacobian(points)
    with pytest.raises(ValueError, match="`binding`"):
        twist.jacobian(lattices.Bend().bind(points))
    with pytest.raises(ValueError, match="`binding`"):
        twist.jacobian(lattices.Twist("z", 1.0, center=0.5).bind(points))
    np.testing.assert_array_equal(twist.jacobian(twist.bind(points)), jac(twist, points, {"rate": 1.0}))


def test_set_threads_bounds_the_threads_that_map_large_inputs():
    import threading

    seen = set()

    def profile(a):
        seen.add(threading.get_ident())
        return 1.0 + 0.1 * a

    d = lattices.Taper("z", profile)
    points = rng(34).normal(size=(400_000, 3))
    previous = lattices.set_threads(1)
    try:
        one = d(points)
        assert seen == {threading.get_ident()}
        seen.clear()
        lattices.set_threads(lattices.threads.max_threads())
        many = d(points)
        assert len(seen) <= lattices.threads.max_threads()
    finally:
        lattices.set_threads(previous)
    np.testing.assert_array_equal(one, many)
