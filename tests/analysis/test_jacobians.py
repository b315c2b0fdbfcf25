"""Jacobians, determinants, stretches, folds and mesh volume."""

import numpy as np
import pytest
from scipy.special import comb

import lattices as lt
from lattices.analysis import (bezier_cells, closed_edges, determinant, folds, jacobian, signed_volume,
                               singular_values)
from lattices.errors import InputError


def _points(n=60, seed=0):
    return np.random.default_rng(seed).uniform(0.05, 0.95, (n, 3))


def _bernstein_jacobian(net, params):
    """Slow textbook derivative of a Bezier volume: d/ds sum B_i B_j B_k P_ijk, term by term."""
    l, m, n = (s - 1 for s in net.shape[:3])

    def b(deg, i, x, d=0):
        if d == 0:
            return comb(deg, i) * x ** i * (1 - x) ** (deg - i)
        return deg * ((b(deg - 1, i - 1, x) if i > 0 else 0.0) - (b(deg - 1, i, x) if i < deg else 0.0))

    out = np.zeros((len(params), 3, 3))
    for p, (s, t, u) in enumerate(params):
        for i in range(l + 1):
            for j in range(m + 1):
                for k in range(n + 1):
                    out[p, :, 0] += b(l, i, s, 1) * b(m, j, t) * b(n, k, u) * net[i, j, k]
                    out[p, :, 1] += b(l, i, s) * b(m, j, t, 1) * b(n, k, u) * net[i, j, k]
                    out[p, :, 2] += b(l, i, s) * b(m, j, t) * b(n, k, u, 1) * net[i, j, k]
    return out


def test_bernstein_jacobian_analytic_agrees_with_differences_and_a_slow_oracle():
    lat = lt.Parallelepiped([0, 0, 0], np.diag([2.0, 1.0, 1.5]), shape=(4, 3, 5))
    pose = lat.rest + np.random.default_rng(1).normal(0, 0.1, lat.rest.shape)
    points = _points() * [2.0, 1.0, 1.5]
    b = lat.bind(points)
    analytic = jacobian(lat, b, pose)
    np.testing.assert_allclose(jacobian(lat, b, pose, method="differences"), analytic, atol=1e-7)
    # Independent: the Bezier net in parameters, chain rule with d(param)/dx = diag(1/2, 1, 1/1.5).
    slow = _bernstein_jacobian(pose.reshape(4, 3, 5, 3), points / [2.0, 1.0, 1.5]) / [2.0, 1.0, 1.5]
    np.testing.assert_allclose(analytic, slow, atol=1e-12)


def test_determinant_is_one_at_rest_for_every_backend():
    points = _points(40)
    for name, cls in lt.available_backends().items():
        lat = cls.around(points, controls=64)
        b = lat.bind(points)
        jac = jacobian(lat, b, lat.rest)
        np.testing.assert_allclose(determinant(jac), 1.0, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(singular_values(jac), 1.0, atol=1e-6, err_msg=name)


def test_affine_pose_gives_its_matrix_through_differences():
    matrix = np.array([[1.2, 0.1, 0.0], [-0.2, 0.9, 0.3], [0.0, 0.05, 1.1]])
    points = _points(30)
    for lat in (lt.Extended.around(points), lt.Parallelepiped.around(points, basis="bspline")):
        pose = lat.rest @ matrix.T + [0.3, -0.1, 0.2]
        jac = jacobian(lat, lat.bind(points), pose, method="differences")
        np.testing.assert_allclose(jac, np.broadcast_to(matrix, jac.shape), atol=1e-6)
        np.testing.assert_allclose(determinant(jac), np.linalg.det(matrix), atol=1e-6)


def test_analytic_deformers_use_their_closed_form():
    twist = lt.Twist("z", rate=0.8)
    points = _points(20)
    b = twist.bind(points)
    np.testing.assert_allclose(jacobian(twist, b, {"rate": 0.8}), twist.jacobian(b, {"rate": 0.8}))
    np.testing.assert_allclose(jacobian(twist, b, {"rate": 0.8}, method="differences"),
                               twist.jacobian(b, {"rate": 0.8}), atol=1e-7)
    np.testing.assert_allclose(determinant(twist.jacobian(b, {"rate": 0.8})), 1.0, atol=1e-12)


def test_singular_values_are_the_stretches_of_a_scaling():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    jac = jacobian(lat, lat.bind(_points(5)), lat.rest * [3.0, 1.0, 0.5])
    np.testing.assert_allclose(singular_values(jac), np.broadcast_to([3.0, 1.0, 0.5], (5, 3)), atol=1e-12)


def test_fold_certificate_finds_a_fold_the_points_miss():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    pose = lat.rest.copy()
    pose[13, 0] = 3.5
    report = folds(lat, lat.bind([[0.1, 0.5, 0.5]]), pose)
    assert not report.at_points.any() and report.folded and report.cells[0].status == "fold"
    assert not folds(lat, lat.bind([[0.1, 0.5, 0.5]]), lat.rest).folded


def test_points_with_negative_determinant_are_folds():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=2)
    mirrored = lat.rest * [-1.0, 1.0, 1.0]
    report = folds(lat, lat.bind(_points(10)), mirrored)
    assert report.at_points.all() and report.folded_cells.all()


def test_bspline_bezier_cells_reproduce_the_lattice():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=(5, 4, 4), basis="bspline", degree=2)
    pose = lat.rest + np.random.default_rng(2).normal(0, 0.05, lat.rest.shape)
    nets = bezier_cells(lat, pose)
    spans = (3, 2, 2)
    assert nets.shape == (12, 3, 3, 3, 3)
    rng = np.random.default_rng(3)
    for cell, index in enumerate(np.ndindex(*spans)):
        local = rng.random((4, 3))
        x = (np.array(index) + local) / spans
        expected = lt.BezierVolume(nets[cell]).evaluate(local)
        np.testing.assert_allclose(lat(x, pose), expected, atol=1e-12)


def _cube():
    import pyvista as pv

    return lt.Mesh.from_pyvista(pv.Box(level=2, quads=False).clean())   # the cube [-1, 1]^3


def test_signed_volume_of_a_cube_and_its_affine_image():
    cube = _cube()
    assert signed_volume(cube.vertices, cube.faces) == pytest.approx(8.0)
    matrix = np.array([[1.5, 0.2, 0.0], [0.0, 0.7, 0.1], [0.3, 0.0, 1.2]])
    lat = lt.Parallelepiped.around(cube.vertices, shape=3)
    moved = lat(cube.vertices, lat.rest @ matrix.T)
    assert signed_volume(moved, cube.faces) == pytest.approx(8.0 * np.linalg.det(matrix))
    assert signed_volume(cube.vertices, cube.faces[:, ::-1]) == pytest.approx(-8.0)


def test_open_meshes_are_refused():
    cube = _cube()
    with pytest.raises(InputError, match="closed"):
        signed_volume(cube.vertices, cube.faces[1:])
    with pytest.raises(InputError, match="closed"):
        closed_edges(np.concatenate([cube.faces, cube.faces[:1]]))


def test_bad_arguments():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=2)
    b = lat.bind(_points(3))
    with pytest.raises(InputError, match="method"):
        jacobian(lat, b, method="exact")
    with pytest.raises(InputError, match="binding"):
        jacobian(lt.Parallelepiped([0, 0, 0], 2 * np.eye(3), shape=2), b)
    with pytest.raises(InputError, match="jac"):
        determinant(np.ones((3, 3)))


def test_folds_repr_summarises_instead_of_printing_arrays():
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    pose = lat.rest.copy()
    pose[13, 0] = 3.5  # drag the centre control point far past the far face: folds
    points = np.random.default_rng(0).uniform(0, 1, (5000, 3))
    report = folds(lat, lat.bind(points), pose)
    text = repr(report)
    assert len(text) < 200
    assert "n_points=5000" in text
    assert f"folded_points={int(report.at_points.sum())}" in text
    assert report.folded_cells is not None
    assert f"folded_cells={int(report.folded_cells.sum())}" in text and "n_cells=" in text
    assert 0 < report.at_points.sum() < 5000


# -- the analysis works through the protocol's hooks, found by name ---------------------------------

class _Translation(lt.Deformer):
    """Space translated by its one control's displacement, offering ``jacobian`` and ``bezier_cells``."""

    parameters = ()
    calls: list = []

    @property
    def rest(self):
        return np.zeros((1, 3))

    def _bind(self, points):
        return self._binding(points, np.ones(len(points), dtype=bool))

    def _deform(self, binding, pose):
        return binding.points + pose[0]

    def jacobian(self, binding, pose=None):
        _Translation.calls.append("jacobian")
        return np.broadcast_to(np.eye(3), (binding.n_points, 3, 3)).copy()

    def bezier_cells(self, pose=None):
        _Translation.calls.append("bezier_cells")
        pose = self.rest if pose is None else np.asarray(pose)
        unit = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 3)] * 3, indexing="ij"), axis=-1)
        return (unit + pose[0])[None]


def test_a_deformer_offering_the_hooks_is_analysed_through_them():
    deformer = _Translation()
    binding = deformer.bind(_points(10))
    pose = np.array([[0.2, -0.1, 0.3]])
    _Translation.calls.clear()
    assert np.array_equal(jacobian(deformer, binding, pose, method="analytic"), np.broadcast_to(np.eye(3), (10, 3, 3)))
    assert _Translation.calls == ["jacobian"]
    report = folds(deformer, binding, pose)
    assert not report.folded and report.folded_cells.tolist() == [False]
    assert np.array_equal(bezier_cells(deformer, pose)[0, 2, 2, 2], [1.2, 0.9, 1.3])
    assert "bezier_cells" in _Translation.calls


def test_the_analysis_imports_no_back_end_or_deformer():
    """`lattices.analysis` reads deformers through the contract only: no type switch on a concrete class."""
    import ast
    from pathlib import Path

    for path in Path(lt.analysis.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level and node.module:
                assert node.module.split(".")[0] not in ("backends", "deformers"), (path.name, node.module)
