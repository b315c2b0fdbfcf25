"""PyGeM .prm files: read against PyGeM's documented FFD formula, written independently here."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.special import comb

import lattices as lt
from lattices.errors import InputError

PRM = """
[Box info]
n control points x: 3
n control points y: 2
n control points z: 4
box length x: 2.0
box length y: 1.5
box length z: 0.8
box origin x: -0.5
box origin y: 0.25
box origin z: 0.1
rotation angle x: 20.0
rotation angle y: -35.0
rotation angle z: 50.0

[Parameters weights]
parameter x: 0 0 0 0.2
             1 1 2 -0.15
             2 0 3 0.3
parameter y: 1 0 1 0.25
             2 1 0 -0.1
parameter z: 0 1 3 0.4
             1 0 2 -0.2
"""


def _pygem_formula(points, origin, length, angles, mu):
    """PyGeM's FFD: map to the unit cube of the rotated box, add the Bernstein sum of mu, map back.

    The box rotation is Rx(a_x) Ry(a_y) Rz(a_z) (intrinsic x-y-z Euler angles, degrees);
    mu[c, i, j, k] are displacements along the box's axes normalised by its lengths;
    points outside the closed unit cube stay put.
    """
    rotation = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()
    local = (points - origin) @ rotation / length
    inside = np.all((local >= 0) & (local <= 1), axis=1)
    _, nx, ny, nz = mu.shape
    shift = np.zeros_like(local)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                b = (comb(nx - 1, i) * local[:, 0] ** i * (1 - local[:, 0]) ** (nx - 1 - i)
                     * comb(ny - 1, j) * local[:, 1] ** j * (1 - local[:, 1]) ** (ny - 1 - j)
                     * comb(nz - 1, k) * local[:, 2] ** k * (1 - local[:, 2]) ** (nz - 1 - k))
                shift += b[:, None] * mu[:, i, j, k]
    moved = origin + ((local + shift) * length) @ rotation.T
    return np.where(inside[:, None], moved, points), inside


def _mu():
    mu = np.zeros((3, 3, 2, 4))
    mu[0, 0, 0, 0], mu[0, 1, 1, 2], mu[0, 2, 0, 3] = 0.2, -0.15, 0.3
    mu[1, 1, 0, 1], mu[1, 2, 1, 0] = 0.25, -0.1
    mu[2, 0, 1, 3], mu[2, 1, 0, 2] = 0.4, -0.2
    return mu


def test_a_rotated_displaced_prm_matches_pygems_formula(tmp_path):
    (tmp_path / "p.prm").write_text(PRM)
    lattice, pose = lt.rig.read_pygem_prm(tmp_path / "p.prm")
    assert isinstance(lattice, lt.Parallelepiped) and lattice.shape == (3, 2, 4) and lattice.basis == "bernstein"
    origin, length, angles = np.array([-0.5, 0.25, 0.1]), np.array([2.0, 1.5, 0.8]), [20.0, -35.0, 50.0]
    rotation = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()
    rng = np.random.default_rng(0)
    local = rng.uniform(-0.2, 1.2, (400, 3))
    points = origin + (local * length) @ rotation.T
    expected, inside = _pygem_formula(points, origin, length, angles, _mu())
    assert 50 < inside.sum() < 400
    np.testing.assert_allclose(lattice(points, pose), expected, atol=1e-12, rtol=0)
    # the rest box is PyGeM's box: its corner control points are the box corners
    grid = lattice.grid()
    np.testing.assert_allclose(grid[-1, 0, 0], origin + rotation[:, 0] * length[0], atol=1e-14)
    np.testing.assert_allclose(grid[0, 0, -1], origin + rotation[:, 2] * length[2], atol=1e-14)


def test_write_then_read_round_trips(tmp_path):
    (tmp_path / "p.prm").write_text(PRM)
    lattice, pose = lt.rig.read_pygem_prm(tmp_path / "p.prm")
    lt.rig.write_pygem_prm(tmp_path / "q.prm", lattice, pose)
    again, pose_again = lt.rig.read_pygem_prm(tmp_path / "q.prm")
    assert again.shape == lattice.shape
    np.testing.assert_allclose(again.origin, lattice.origin, atol=1e-14)
    np.testing.assert_allclose(again.axes, lattice.axes, atol=1e-13)
    np.testing.assert_allclose(pose_again, pose, atol=1e-13)


def test_an_axis_aligned_lattice_is_written_as_an_unrotated_box(tmp_path):
    lattice = lt.Parallelepiped([1.0, 2.0, 3.0], np.diag([2.0, 3.0, 4.0]), shape=(2, 3, 2))
    pose = lattice.rest.copy()
    pose[lattice.index(1, 2, 0)] += [0.2, 0.3, -0.4]
    lt.rig.write_pygem_prm(tmp_path / "a.prm", lattice, pose)
    text = (tmp_path / "a.prm").read_text()
    assert all(f"rotation angle {a}: 0.0" in text for a in "xyz")
    weight = next(line for line in text.splitlines() if line.startswith("parameter x")).split()
    assert weight[2:5] == ["0", "0", "0"]
    x_weights = text.split("parameter x:")[1].split("parameter y:")[0]
    assert float(x_weights.split("1 2 0")[1].split()[0]) == pytest.approx(0.1, abs=1e-15)   # 0.2 / 2.0
    again, pose_again = lt.rig.read_pygem_prm(tmp_path / "a.prm")
    assert np.array_equal(again.rest, lattice.rest) and np.allclose(pose_again, pose, atol=1e-15)


@pytest.mark.parametrize("lattice", [
    lt.Parallelepiped([0, 0, 0], [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], shape=2),          # sheared
    lt.Parallelepiped([0, 0, 0], np.diag([1.0, 1.0, -1.0]), shape=2),                     # mirrored
    lt.Parallelepiped([0, 0, 0], np.eye(3), shape=4, basis="bspline"),
    lt.Parallelepiped([0, 0], np.eye(2), shape=2),
])
def test_lattices_pygem_cannot_express_are_refused(tmp_path, lattice):
    with pytest.raises(InputError):
        lt.rig.write_pygem_prm(tmp_path / "x.prm", lattice)
    assert not (tmp_path / "x.prm").exists()


@pytest.mark.parametrize("edit, field", [
    (lambda t: t.replace("n control points y: 2", "n control points y: two"), "n control points y"),
    (lambda t: t.replace("box length z: 0.8\n", ""), "box length z"),
    (lambda t: t.replace("box length z: 0.8", "box length z: -0.8"), "box length"),
    (lambda t: t.replace("box origin x: -0.5", "box origin x: nan"), "box origin x"),
    (lambda t: t.replace("2 0 3 0.3", "2 0 4 0.3"), "outside"),
    (lambda t: t.replace("2 0 3 0.3", "2 0 3"), "i j k weight"),
    (lambda t: t.replace("[Parameters weights]", "[Weights]"), "Parameters weights"),
    (lambda t: "not an ini file", "PyGeM"),
])
def test_malformed_prm_files_are_refused_naming_the_field(tmp_path, edit, field):
    (tmp_path / "bad.prm").write_text(edit(PRM))
    with pytest.raises(InputError, match=field.replace("[", r"\[")):
        lt.rig.read_pygem_prm(tmp_path / "bad.prm")


RBF_PRM = """
[Radial Basis Functions]
basis function: gaussian_spline
radius: 0.6

[Control points]
original control points: 0.0 0.0 0.0
                         1.0 0.0 0.0
                         0.0 1.0 0.0
                         0.0 0.0 1.0
                         1.0 1.0 1.0
                         0.5 0.2 0.7
deformed control points: 0.0 0.0 0.1
                         1.1 0.0 0.0
                         0.0 1.0 0.0
                         0.0 -0.1 1.0
                         1.0 1.2 1.0
                         0.6 0.2 0.7
"""


def _pygem_rbf(points, original, deformed, radius):
    """PyGeM's RBF: gaussian kernel exp(-(d/r)^2) plus an affine term, weights from the saddle system."""
    m = len(original)
    h = np.zeros((m + 4, m + 4))
    h[:m, :m] = np.exp(-(np.linalg.norm(original[:, None] - original[None], axis=2) / radius) ** 2)
    h[m, :m] = h[:m, m] = 1.0
    h[:m, -3:] = original
    h[-3:, :m] = original.T
    rhs = np.zeros((m + 4, 3))
    rhs[:m] = deformed
    weights = np.linalg.solve(h, rhs)
    rows = np.zeros((len(points), m + 4))
    rows[:, :m] = np.exp(-(np.linalg.norm(points[:, None] - original[None], axis=2) / radius) ** 2)
    rows[:, m] = 1.0
    rows[:, -3:] = points
    return rows @ weights


def _pygem_idw(points, original, deformed, p):
    """PyGeM's IDW: weights 1 / |x - x_k|_p (the file's power is the norm's order)."""
    distance = np.sum(np.abs(points[:, None] - original[None]) ** p, axis=2) ** (1 / p)
    weights = 1 / distance
    return points + (weights @ (deformed - original)) / weights.sum(axis=1, keepdims=True)


def _prm_points(text, key):
    block = text.split(key + ":")[1].split("\n")
    rows = []
    for line in block:
        if ":" in line or not line.strip():
            break
        rows.append([float(v) for v in line.split()])
    return np.array(rows)


IDW_PRM = RBF_PRM.replace("[Radial Basis Functions]\nbasis function: gaussian_spline\nradius: 0.6",
                          "[Inverse Distance Weighting]\npower = 3")


@pytest.mark.parametrize("text, cls, formula", [
    (RBF_PRM, lt.RBF, lambda points, original, deformed: _pygem_rbf(points, original, deformed, 0.6)),
    (IDW_PRM, lt.IDW, lambda points, original, deformed: _pygem_idw(points, original, deformed, 3)),
])
def test_rbf_and_idw_files_match_pygems_formula_and_round_trip(tmp_path, text, cls, formula):
    (tmp_path / "parameters.prm").write_text(text)
    deformer, pose = lt.rig.read_pygem_prm(tmp_path / "parameters.prm")
    assert isinstance(deformer, cls)
    original, deformed = _prm_points(text, "original control points"), _prm_points(text, "deformed control points")
    points = np.random.default_rng(0).uniform(-0.2, 1.2, (100, 3))
    np.testing.assert_allclose(deformer(points, pose), formula(points, original, deformed), atol=1e-9)
    lt.rig.write_pygem_prm(tmp_path / "again.prm", deformer, pose)
    again, pose_again = lt.rig.read_pygem_prm(tmp_path / "again.prm")
    assert again.fingerprint == deformer.fingerprint and np.array_equal(pose_again, pose)


def test_idw_pygem_cannot_express_is_refused(tmp_path):
    original = _prm_points(IDW_PRM, "original control points")
    with pytest.raises(InputError, match="exponent=1"):
        lt.rig.write_pygem_prm(tmp_path / "x.prm", lt.IDW(original), original)
    assert not (tmp_path / "x.prm").exists()


def test_pygem_names_map_to_the_length_scale_and_the_norm(tmp_path):
    """PyGeM's RBF radius is our kernel length scale; its IDW power is our norm's order (exponent 1)."""
    (tmp_path / "rbf.prm").write_text(RBF_PRM)
    rbf, _ = lt.rig.read_pygem_prm(tmp_path / "rbf.prm")
    assert rbf.length_scale == 0.6 and rbf.kernel_name == "gaussian"
    (tmp_path / "idw.prm").write_text(IDW_PRM)
    idw, _ = lt.rig.read_pygem_prm(tmp_path / "idw.prm")
    assert idw.exponent == 1.0 and idw.norm == 3.0
    custom = lt.RBF(rbf.rest, kernel=lambda d, r: np.exp(-(d / r) ** 2), length_scale=0.6)
    with pytest.raises(InputError, match="kernel.*function"):
        lt.rig.write_pygem_prm(tmp_path / "custom.prm", custom)


def test_scattered_files_with_unequal_point_counts_are_refused(tmp_path):
    (tmp_path / "bad.prm").write_text(RBF_PRM.replace("                         0.6 0.2 0.7\n", ""))
    with pytest.raises(InputError, match="deformed control points"):
        lt.rig.read_pygem_prm(tmp_path / "bad.prm")
