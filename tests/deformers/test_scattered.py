"""RBF and IDW morphing: interpolation, affine precision, independent solves, locality, conditioning."""

import warnings

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

import lattices as lt
from lattices.deformers.scattered import KERNELS, PYGEM_KERNELS, kernel
from thread_checks import assert_thread_independent as _assert_thread_independent

TOL = 1e-9


def _controls(n=40, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3))


def _points(n=300, seed=1):
    return np.random.default_rng(seed).uniform(-1.3, 1.3, (n, 3))


AFFINE = np.array([[1.1, 0.2, -0.1], [0.05, 0.9, 0.1], [0.0, -0.2, 1.2]]), np.array([0.3, -0.1, 0.2])
#: (kernel, length_scale, order) cases: every built-in kernel, polyharmonic with odd and even order.
KERNEL_CASES = [("gaussian", 0.6, None), ("multiquadric", 0.6, None), ("inverse_multiquadric", 0.6, None),
                ("thin_plate_spline", 1.0, None), ("wendland_c2", 1.5, None), ("polyharmonic", 1.0, 3),
                ("polyharmonic", 1.0, 2)]


@pytest.mark.parametrize("name, length_scale, order", KERNEL_CASES)
def test_rbf_identity_affine_poses_and_interpolation(name, length_scale, order):
    controls, points = _controls(), _points()
    rbf = lt.RBF(controls, kernel=name, length_scale=length_scale, order=order)
    binding = rbf.bind(points)
    np.testing.assert_allclose(rbf.deform(binding, rbf.rest), points, atol=1e-12)
    matrix, shift = AFFINE
    np.testing.assert_allclose(rbf.deform(binding, controls @ matrix.T + shift), points @ matrix.T + shift, atol=TOL)
    pose = controls + np.random.default_rng(2).normal(0, 0.1, controls.shape)
    np.testing.assert_allclose(rbf(controls, pose), pose, atol=TOL)


def _independent_kernel(name, d, r, k=2):
    """The kernels written out again, from PyGeM's definitions."""
    s = d / r
    if name == "gaussian":
        return np.exp(-(d ** 2) / r ** 2)
    if name == "multiquadric":
        return np.sqrt(d ** 2 + r ** 2)
    if name == "inverse_multiquadric":
        return (d ** 2 + r ** 2) ** -0.5
    if name == "wendland_c2":
        return np.where(s < 1, (1 - s) ** 4 * (4 * s + 1), 0.0)
    safe = np.where(s > 0, s, 1.0)
    if name == "polyharmonic" and k % 2:
        return s ** k
    return np.where(s > 0, s ** k * np.log(safe), 0.0)


@pytest.mark.parametrize("name, length_scale, order", KERNEL_CASES)
def test_rbf_matches_a_dense_solve_of_pygems_saddle_point_system(name, length_scale, order):
    """PyGeM's system: positions on the right, raw coordinates in the polynomial block."""
    controls, points = _controls(25), _points(200)
    pose = controls + np.random.default_rng(3).normal(0, 0.1, controls.shape)
    m = len(controls)
    k = 2 if order is None else order
    system = np.zeros((m + 4, m + 4))
    system[:m, :m] = _independent_kernel(name, np.linalg.norm(controls[:, None] - controls[None], axis=2), length_scale, k)
    system[:m, m] = system[m, :m] = 1.0
    system[:m, m + 1:] = controls
    system[m + 1:, :m] = controls.T
    rhs = np.zeros((m + 4, 3))
    rhs[:m] = pose
    solution = np.linalg.solve(system, rhs)
    basis = np.hstack([_independent_kernel(name, np.linalg.norm(points[:, None] - controls[None], axis=2), length_scale, k),
                       np.ones((len(points), 1)), points])
    expected = basis @ solution
    rbf = lt.RBF(controls, kernel=name, length_scale=length_scale, order=order)
    np.testing.assert_allclose(rbf(points, pose), expected, atol=1e-8)


def test_rbf_agrees_with_scipy_global_and_local():
    controls, points = _controls(60), _points(200)
    pose = controls + np.random.default_rng(4).normal(0, 0.1, controls.shape)
    delta = pose - controls
    # scipy's thin-plate spline is d^2 log d (epsilon = 1) and its gaussian exp(-(epsilon d)^2).
    for ours, theirs in [(dict(kernel="thin_plate_spline", length_scale=1.0), dict(kernel="thin_plate_spline")),
                         (dict(kernel="gaussian", length_scale=0.5), dict(kernel="gaussian", epsilon=2.0))]:
        expected = points + RBFInterpolator(controls, delta, degree=1, **theirs)(points)
        np.testing.assert_allclose(lt.RBF(controls, **ours)(points, pose), expected, atol=1e-8)
        local = points + RBFInterpolator(controls, delta, degree=1, neighbors=12, **theirs)(points)
        np.testing.assert_allclose(lt.RBF(controls, neighbors=12, **ours)(points, pose), local, atol=1e-8)


@pytest.mark.parametrize("stencil", ["point", "control"])
def test_local_rbf_with_every_control_is_the_global_rbf(stencil):
    controls, points = _controls(30), _points(200)
    pose = controls + np.random.default_rng(5).normal(0, 0.1, controls.shape)
    local = lt.RBF(controls, length_scale=0.7, neighbors=30, stencil=stencil)
    np.testing.assert_allclose(local(points, pose), lt.RBF(controls, length_scale=0.7)(points, pose), atol=1e-10)


@pytest.mark.parametrize("stencil", ["point", "control"])
def test_local_rbf_interpolates_and_reproduces_affine_poses(stencil):
    controls, points = _controls(80), _points(300)
    rbf = lt.RBF(controls, kernel="thin_plate_spline", length_scale=1.0, neighbors=10, stencil=stencil)
    pose = controls + np.random.default_rng(6).normal(0, 0.1, controls.shape)
    np.testing.assert_allclose(rbf(controls, pose), pose, atol=TOL)
    matrix, shift = AFFINE
    np.testing.assert_allclose(rbf(points, controls @ matrix.T + shift), points @ matrix.T + shift, atol=TOL)
    assert rbf.bind(points).weights.getnnz(axis=1).max() <= 10


def test_control_stencil_uses_the_neighbourhood_of_the_nearest_control():
    controls = _controls(50)
    rbf = lt.RBF(controls, kernel="thin_plate_spline", length_scale=1.0, neighbors=8, stencil="control")
    x = controls[7] + 1e-3
    pose = controls + np.random.default_rng(7).normal(0, 0.1, controls.shape)
    stencil = np.argsort(np.linalg.norm(controls - controls[7], axis=1))[:8]
    expected = x + RBFInterpolator(controls[stencil], (pose - controls)[stencil], kernel="thin_plate_spline",
                                   degree=1)(x[None])[0]
    np.testing.assert_allclose(rbf([x], pose)[0], expected, atol=1e-9)


def test_local_stencils_in_a_plane_solve_with_the_polynomials_they_determine():
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    rbf = lt.RBF(grid, kernel="thin_plate_spline", length_scale=1.0, neighbors=16)
    far = np.array([[5.0, 0.4, 0.6], [9.0, 0.2, 0.7]])            # nearest 16 controls: the x = 1 face
    in_plane = np.array([[1.1, 0.3], [-0.2, 0.9]])                 # an affine map of (y, z), the same for every x
    pose = grid.copy()
    pose[:, 1:] = grid[:, 1:] @ in_plane.T + [0.1, -0.2]
    expected = far.copy()
    expected[:, 1:] = far[:, 1:] @ in_plane.T + [0.1, -0.2]
    np.testing.assert_allclose(rbf(far, pose), expected, atol=1e-9)
    moved = rbf(far, grid + np.random.default_rng(8).normal(0, 0.05, grid.shape))
    assert np.isfinite(moved).all()


def test_wendland_is_compactly_supported_and_its_weights_vanish_beyond_its_length_scale():
    d = np.linspace(0, 3, 301)
    values = kernel("wendland_c2", d, length_scale=1.2)
    assert np.all(values[d >= 1.2] == 0) and np.all(values[d < 1.2] > 0)
    controls = _controls(30) * 0.5
    points = _points(400, seed=9) * 2
    rbf = lt.RBF(controls, kernel="wendland_c2", length_scale=0.4, degree=-1)
    binding = rbf.bind(points)
    nearest = np.linalg.norm(points[:, None] - controls[None], axis=2)
    far = nearest.min(axis=1) >= 0.4
    assert far.any() and (~far).any()
    weights = binding.weights.toarray()
    assert np.all(weights[far] == 0)
    np.testing.assert_array_equal(binding.inside, ~far)
    assert binding.meta["layout"] == "sparse"
    assert len(binding.kernel_data) == np.count_nonzero(nearest < 0.4)
    pose = controls + 0.1
    np.testing.assert_array_equal(rbf.deform(binding, pose)[far], points[far])


def test_pygem_kernel_names_and_callables():
    controls, points = _controls(20), _points(50)
    pose = controls + 0.05 * np.random.default_rng(10).normal(size=controls.shape)
    for pygem, ours in PYGEM_KERNELS.items():
        np.testing.assert_array_equal(lt.RBF(controls, kernel=pygem, length_scale=1.0)(points, pose),
                                      lt.RBF(controls, kernel=ours, length_scale=1.0)(points, pose))
    custom = lt.RBF(controls, kernel=lambda d, r: np.exp(-(d / r) ** 2), length_scale=0.6)
    np.testing.assert_allclose(custom(points, pose), lt.RBF(controls, length_scale=0.6)(points, pose), atol=1e-12)
    assert set(PYGEM_KERNELS.values()) == set(KERNELS)


def test_ill_conditioned_systems_are_refused_or_warned_with_the_condition_number():
    controls = _controls(20)
    with pytest.raises(lt.DegenerateError, match="rows 3 and 20 coincide"):
        lt.RBF(np.vstack([controls, controls[3]]))
    with pytest.raises(lt.DegenerateError, match="condition number"):
        lt.RBF(controls, kernel="gaussian", length_scale=1e3)
    with pytest.warns(lt.ConditioningWarning, match=r"condition number \d"):
        lt.RBF(controls, kernel="gaussian", length_scale=20.0)
    with pytest.raises(lt.DegenerateError, match="plane"):
        lt.RBF(controls * [1, 1, 0])
    with pytest.warns(lt.ConditioningWarning, match="degree >= 1"):
        lt.RBF(controls, kernel="thin_plate_spline", degree=-1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lt.RBF(controls, kernel="gaussian", length_scale=0.5)


def test_bad_rbf_and_idw_arguments_name_themselves():
    controls = _controls(10)
    with pytest.raises(lt.UnknownNameError, match="gaussian"):
        lt.RBF(controls, kernel="cubic-ish")
    for bad, name in [(dict(length_scale=-1), "length_scale"), (dict(degree=2), "degree"), (dict(neighbors=0), "neighbors"),
                      (dict(smoothing=np.nan), "smoothing"), (dict(stencil="cell"), "stencil")]:
        with pytest.raises(ValueError, match=name):
            lt.RBF(controls, **bad)
    with pytest.raises(ValueError, match="control_points"):
        lt.RBF(controls[:, :1])
    for bad, name in [(dict(kernel="polyharmonic", order=np.nan), "order"), (dict(neighbors=np.inf), "neighbors"),
                      (dict(neighbors="many"), "neighbors"), (dict(neighbors=4.5), "neighbors")]:
        with pytest.raises(lt.InputError, match=name):
            lt.RBF(controls, **bad)
    for bad, name in [(dict(exponent=0), "exponent"), (dict(radius=0), "radius"), (dict(norm=0.5), "norm"),
                      (dict(norm=None), "norm"), (dict(norm=[1, 2]), "norm")]:
        with pytest.raises(ValueError, match=name):
            lt.IDW(controls, **bad)


def test_smoothing_trades_interpolation_for_a_smoother_fit():
    controls = _controls(30)
    pose = controls + np.random.default_rng(11).normal(0, 0.1, controls.shape)
    smooth = lt.RBF(controls, kernel="thin_plate_spline", length_scale=1.0, smoothing=1.0)
    residual = np.abs(smooth(controls, pose) - pose).max()
    assert residual > 1e-3
    matrix, shift = AFFINE
    np.testing.assert_allclose(smooth(controls, controls @ matrix.T + shift), controls @ matrix.T + shift, atol=TOL)


def _shepard(points, controls, delta, power, norm=2.0, radius=None):
    """Shepard's formula written out, point by point."""
    out = []
    for x in points:
        d = np.linalg.norm(x - controls, ord=norm, axis=1)
        if np.any(d == 0):
            out.append(x + delta[np.argmin(d)])
            continue
        w = d ** -power if radius is None else (np.maximum(radius - d, 0) / (radius * d)) ** power
        out.append(x + (w @ delta) / w.sum() if w.sum() > 0 else x)
    return np.array(out)


@pytest.mark.parametrize("power, radius", [(2.0, None), (3.5, None), (2.0, 0.8)])
def test_idw_is_shepards_formula(power, radius):
    controls, points = _controls(30), _points(200)
    pose = controls + np.random.default_rng(12).normal(0, 0.1, controls.shape)
    idw = lt.IDW(controls, exponent=power, radius=radius)
    np.testing.assert_allclose(idw(points, pose), _shepard(points, controls, pose - controls, power, radius=radius),
                               atol=1e-12)
    np.testing.assert_array_equal(idw(controls, pose), pose)
    binding = idw.bind(points)
    moved = idw.deform(binding, controls + [0.2, -0.1, 0.3])
    np.testing.assert_allclose(moved[binding.inside], points[binding.inside] + [0.2, -0.1, 0.3], atol=1e-12)


def _shepard_in_logs(points, controls, delta, power, radius=None):
    """Shepard's weights from their logarithms (``-power log d_k``, shifted by the largest), point by point:
    no power of a distance is ever formed, so nothing under- or overflows."""
    out = []
    for x in points:
        d = np.linalg.norm(x - controls, axis=1)
        if np.any(d == 0):
            out.append(x + delta[np.argmin(d)])
            continue
        if radius is None:
            log_w = -power * np.log(d)
        else:
            with np.errstate(divide="ignore"):
                log_w = power * (np.log(np.maximum(radius - d, 0)) - np.log(radius * d))
        if not np.isfinite(log_w).any():
            out.append(x)
            continue
        w = np.exp(log_w - log_w.max())
        out.append(x + (w @ delta) / w.sum())
    return np.array(out)


@pytest.mark.parametrize("radius", [None, 200.0])
@pytest.mark.parametrize("power", [1.0, 2.0, 50.0, 200.0, 700.0])
def test_idw_weights_neither_underflow_nor_overflow(power, radius):
    """Issue 26 item 4: ``d^-power`` underflowed far away (power=200 at [100, 0, 0]) and overflowed next to a
    control (power=2 at [1e-160, 0, 0]); both gave 0 / 0, NaN even at rest."""
    controls = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    rng = np.random.default_rng(int(power))
    directions = rng.normal(size=(60, 3))
    points = directions * 10.0 ** rng.uniform(-160, 2, (60, 1))
    points = np.vstack([points, [[100.0, 0, 0], [1e-160, 0, 0], [1 + 1e-200, 0, 0]]])
    pose = controls + rng.normal(0, 0.3, controls.shape)
    idw = lt.IDW(controls, exponent=power, radius=radius)
    binding = idw.bind(points)
    at_rest = idw.deform(binding, idw.rest)
    assert np.isfinite(at_rest).all()
    np.testing.assert_array_equal(at_rest, points)
    moved = idw.deform(binding, pose)
    expected = _shepard_in_logs(points, controls, pose - controls, power, radius)
    np.testing.assert_allclose(moved, expected, rtol=1e-12, atol=1e-12)


def test_modified_shepard_is_local():
    controls, points = _controls(30) * 0.5, _points(300) * 2
    idw = lt.IDW(controls, radius=0.3)
    binding = idw.bind(points)
    far = np.linalg.norm(points[:, None] - controls[None], axis=2).min(axis=1) >= 0.3
    np.testing.assert_array_equal(binding.inside, ~far)
    np.testing.assert_array_equal(idw.deform(binding, controls + 1.0)[far], points[far])
    assert binding.weights.nnz < 0.2 * binding.weights.shape[0] * binding.weights.shape[1]


def test_pygems_idw_is_reproduced_by_exponent_one_and_its_norm():
    """PyGeM weights by 1 / |x - x_k|_p with p its `power` (written out here as PyGeM does it)."""
    controls, points = _controls(20), _points(100)
    pose = controls + np.random.default_rng(13).normal(0, 0.1, controls.shape)
    for p in (2, 3):
        distance = np.array([[np.linalg.norm(x - c, ord=p) for c in controls] for x in points])
        weights = 1.0 / distance
        expected = points + (weights / weights.sum(axis=1, keepdims=True)) @ (pose - controls)
        np.testing.assert_allclose(lt.IDW(controls, exponent=1, norm=p)(points, pose), expected, atol=1e-12)


def test_two_dimensional_controls():
    controls = np.random.default_rng(14).uniform(-1, 1, (15, 2))
    points = np.random.default_rng(15).uniform(-1, 1, (40, 2))
    matrix = np.array([[1.2, 0.1], [-0.2, 0.9]])
    rbf = lt.RBF(controls, kernel="thin_plate_spline", length_scale=1.0)
    np.testing.assert_allclose(rbf(points, controls @ matrix.T), points @ matrix.T, atol=TOL)
    assert lt.IDW(controls)(points, controls + 1.0).shape == (40, 2)
    with pytest.raises(ValueError, match="points"):
        rbf.bind(np.zeros((3, 3)))


def test_coefficients_are_the_kernel_and_polynomial_parts():
    controls = _controls(20)
    rbf = lt.RBF(controls, kernel="thin_plate_spline", length_scale=1.0)
    gamma, beta = rbf.coefficients(controls + [1.0, 2.0, 3.0])
    np.testing.assert_allclose(gamma, 0, atol=1e-10)                 # a translation is all polynomial
    np.testing.assert_allclose(beta[0], [1.0, 2.0, 3.0], atol=1e-10)


def test_dense_weights_displace_only_by_the_controls_that_moved():
    controls, points = _controls(20), _points(100)
    binding = lt.IDW(controls).bind(points)
    delta = np.zeros_like(controls)
    delta[4] = [0.1, -0.2, 0.3]
    np.testing.assert_allclose(binding.displacement(delta), binding.weights @ delta, atol=1e-15)
    np.testing.assert_array_equal(binding.displacement(np.zeros_like(controls)), 0)


@pytest.mark.parametrize("cls", [lt.RBF, lt.IDW])
@pytest.mark.parametrize("controls", [np.inf, np.nan, "many", 3])
def test_around_refuses_bad_control_counts_by_name(cls, controls):
    with pytest.raises(lt.InputError, match="controls"):
        cls.around(_points(20), controls=controls)


@pytest.mark.parametrize("rows, columns", [(4 * 9 + 3, 3), (2, 3), (13, 2)])
def test_dense_rows_sums_each_output_in_order_from_the_first_column(rows, columns):
    # Oracle: every output summed over the matrix's columns one at a time, from zero.
    from lattices._kernels.scattered import dense_rows

    rng = np.random.default_rng(9)
    matrix, coefficients = rng.normal(size=(rows, 57)), rng.normal(size=(57, columns))
    expected = np.zeros((rows, columns))
    for j in range(57):
        expected += matrix[:, j:j + 1] * coefficients[j]
    out = np.empty((rows, columns))
    dense_rows(matrix, coefficients, out)
    assert np.array_equal(out, expected)


# -- the declared model -----------------------------------------------------------
def _mesh_forms(mesh):
    import pyvista as pv

    forms = [mesh, pv.PolyData(np.array(mesh.vertices), np.hstack([np.full((mesh.n_faces, 1), 3), mesh.faces]).ravel())]
    try:
        import trimesh
        forms.append(trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False))
    except ImportError:
        pass
    return forms


@pytest.mark.parametrize("cls", [lt.RBF, lt.IDW])
def test_around_takes_a_mesh_and_gives_the_deformer_of_its_vertices(cls):
    bunny = lt.data.load("bunny_coarse")
    expected = cls.around(bunny.vertices)
    assert expected.n_controls == 64                                # DEFAULT_CONTROLS: 4^3
    for mesh in _mesh_forms(bunny):
        built = cls.around(mesh)
        assert built == expected and built.fingerprint == expected.fingerprint, type(mesh).__name__


@pytest.mark.parametrize("build", [
    lambda c: lt.RBF(c, kernel="thin_plate_spline", length_scale=1.0),
    lambda c: lt.RBF(c, kernel="wendland_c2", length_scale=0.8, degree=-1),
    lambda c: lt.RBF(c, length_scale=0.7, neighbors=12, stencil="control", smoothing=1e-6),
    lambda c: lt.IDW(c, exponent=3.0, norm=np.inf),
    lambda c: lt.IDW(c, radius=0.9)], ids=["tps", "wendland", "local", "idw", "idw-radius"])
def test_scattered_deformers_are_immutable_and_rebuild_bit_for_bit(build):
    controls, points = _controls(30), _points(200)
    deformer = build(controls)
    with pytest.raises(AttributeError, match="immutable"):
        deformer.control_points = controls
    again = type(deformer).from_params(deformer.to_params())
    assert again == deformer and again.fingerprint == deformer.fingerprint
    pose = controls + np.random.default_rng(16).normal(0, 0.1, controls.shape)
    assert np.array_equal(again(points, pose), deformer(points, pose))
    loaded, poses = lt.rig.from_json(lt.rig.to_json(deformer, pose))
    assert np.array_equal(loaded[0](points, poses[0]), deformer(points, pose))


def test_pygem_kernel_names_make_the_same_deformer_as_ours():
    controls = _controls(20)
    assert lt.RBF(controls, kernel="gaussian_spline") == lt.RBF(controls, kernel="gaussian")
    assert lt.RBF(controls, kernel="gaussian_spline").to_params()["kernel"] == "gaussian"


def test_the_former_names_are_refused_and_a_callable_kernel_stays_out_of_rigs():
    controls = _controls(20)
    with pytest.raises(TypeError, match="radius"):
        lt.RBF(controls, radius=0.5)
    with pytest.raises(TypeError, match="power"):
        lt.IDW(controls, power=2.0)
    custom = lt.RBF(controls, kernel=lambda d, r: np.exp(-(d / r) ** 2), length_scale=0.6)
    with pytest.raises(lt.InputError, match=r"kernel.*function.*rig"):
        lt.rig.to_json(custom)
    assert repr(custom).startswith("RBF(control_points=<(20, 3) float64 array>, kernel=")


# -- threads -----------------------------------------------------------------------------------


@pytest.mark.skipif(lt.threads.max_threads() < 2, reason="a pool of one thread")
@pytest.mark.parametrize("deformer", [lambda p: lt.RBF.around(p), lambda p: lt.RBF.around(p, neighbors=12),
                                      lambda p: lt.IDW.around(p), lambda p: lt.IDW.around(p, radius=0.8)],
                         ids=["rbf-dense", "rbf-local", "idw", "idw-local"])
def test_scattered_bind_and_deform_give_the_same_bits_on_one_and_two_threads_in_any_chunks(monkeypatch, deformer):
    import lattices._kernels.scattered as family
    import lattices.deformers.scattered as module

    points = _points(3000, seed=9)
    d = deformer(points)

    def run():
        binding = d.bind(points)
        return [binding, d.deform(binding, d.rest + 0.05 * np.sin(np.arange(d.rest.size)).reshape(d.rest.shape))]

    _assert_thread_independent(run, monkeypatch, {(family, "ROWS"): 64, (module, "LOCAL_CHUNK"): 200})
