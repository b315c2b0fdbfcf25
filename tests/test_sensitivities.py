"""Sensitivities on the contract: vjp, jvp and the point products of every contract case.

Every case (tests/contract_cases.py) is checked for the adjoint identity
``<vjp(c), t> = <c, jvp(t)>`` to round-off and against central differences of
``deform`` along the tangent.  Linear deformers (exact ``W^T c`` and ``W t``)
agree with the differences to 1e-6 relative; the deformers whose products
are themselves central differences (`FALLBACK`) to 1e-4 (two difference
schemes with different steps, and kinks of clamped bounds and falloffs
within a step of some points).
"""

from __future__ import annotations

import numpy as np
import pytest

import lattices as lt
from lattices.sensitivities import FD_STEP, PoseLayout

from contract_cases import cases

CASES = cases()
#: Cases whose pose products are (or chain) the central-difference fallback of `lattices.Deformer`.
FALLBACK = {"Twist", "Taper", "Bend", "Compose", "AxialDeformer", "AxialDeformer-around", "Wrap", "Wire",
            "Wire-around", "WireDeformer", "LinearBlendSkinning", "LinearBlendSkinning-one-bone"}


def _points(seed=0, n=40):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.45, 0.45, (n, 3)) * [1.0, 0.8, 0.6]


@pytest.fixture(scope="module")
def built():
    """Deformer, binding, pose and a random pose direction per case (built once)."""
    out = {}
    points = _points()
    for name, case in CASES.items():
        deformer = case.build(points)
        rng = np.random.default_rng(1)
        pose = deformer.check_pose(case.random_pose(deformer, rng))
        out[name] = deformer, deformer.bind(points), pose
    return out


def _random_like(layout, rng):
    return layout.unflatten(rng.normal(size=layout.size), keep=False)


def _inner(a, b):
    return float(np.dot(PoseLayout(a).vector(), PoseLayout(b).vector()))


def _direction(deformer, pose, layout, rng):
    """A pose tangent: noise on every differentiable entry (scaled to the step that keeps the pose valid)."""
    return _random_like(layout, rng)


def _moved(deformer, binding, pose, layout, tangent, h):
    theta, step = layout.vector(pose), PoseLayout(tangent).vector()
    return deformer.deform(binding, layout.unflatten(theta + h * step))


@pytest.mark.parametrize("name", list(CASES))
def test_adjoint_identity_and_differences(name, built):
    deformer, binding, pose = built[name]
    layout = PoseLayout(pose)
    rng = np.random.default_rng(2)
    cotangent = rng.normal(size=binding.points.shape)
    tangent = _direction(deformer, pose, layout, rng)
    gradient = deformer.vjp(binding, pose, cotangent)
    change = deformer.jvp(binding, pose, tangent)
    assert change.shape == binding.points.shape and change.dtype == np.float64
    left, right = _inner(gradient, tangent), float(np.vdot(cotangent, change))
    assert abs(left - right) <= 1e-12 * max(1.0, abs(left), np.abs(change).sum())
    # Central differences of deform along the tangent, with a step unlike the fallback's.
    h = 1e-4 * (layout.steps().max() / FD_STEP) / max(1.0, np.abs(PoseLayout(tangent).vector()).max())
    difference = (_moved(deformer, binding, pose, layout, tangent, h)
                  - _moved(deformer, binding, pose, layout, tangent, -h)) / (2 * h)
    tolerance = 1e-4 if name in FALLBACK else 1e-6
    scale = max(np.abs(difference).max(), 1e-12)
    assert np.abs(change - difference).max() <= tolerance * scale, name


@pytest.mark.parametrize("name", list(CASES))
def test_gradient_structure_is_the_pose(name, built):
    deformer, binding, pose = built[name]
    gradient = deformer.vjp(binding, pose, np.ones(binding.points.shape))
    layout, other = PoseLayout(pose), PoseLayout(gradient)
    assert other.size == layout.size
    # The gradient is an accepted tangent: None where the pose is not differentiable.
    assert layout.check_tangent(gradient).shape == (layout.size,)


#: Non-linear deformers with exact products of their own.
EXACT = {"Affine"}


def test_affine_products_are_its_closed_form():
    rng = np.random.default_rng(4)
    points = _points()
    affine = lt.Affine()
    binding = affine.bind(points)
    pose = {"matrix": np.eye(3) + rng.normal(0.0, 0.1, (3, 3)), "offset": rng.normal(size=3)}
    cotangent = rng.normal(size=points.shape)
    gradient = affine.vjp(binding, pose, cotangent)
    np.testing.assert_allclose(gradient["matrix"], cotangent.T @ points, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(gradient["offset"], cotangent.sum(axis=0), rtol=1e-14, atol=1e-14)
    tangent = {"matrix": rng.normal(size=(3, 3)), "offset": rng.normal(size=3)}
    np.testing.assert_allclose(affine.jvp(binding, pose, tangent), points @ tangent["matrix"].T + tangent["offset"],
                               rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("name", [n for n in CASES if n not in FALLBACK | EXACT and not n.startswith("Blend")])
def test_linear_products_are_the_weights(name, built):
    deformer, binding, pose = built[name]
    assert isinstance(deformer, lt.LinearDeformer)
    rng = np.random.default_rng(3)
    weights = binding.weights
    cotangent = rng.normal(size=binding.points.shape)
    tangent = rng.normal(size=np.shape(deformer.rest))
    exact_t, exact_c = weights @ tangent, weights.T @ cotangent
    assert np.abs(deformer.jvp(binding, pose, tangent) - exact_t).max() <= 1e-14 * max(1.0, np.abs(exact_t).max())
    assert np.abs(deformer.vjp(binding, pose, cotangent) - exact_c).max() <= 1e-14 * max(1.0, np.abs(exact_c).max())


@pytest.mark.parametrize("name", ["Blend-additive", "Blend-normalized"])
def test_linear_blends_are_their_weights(name, built):
    deformer, binding, pose = built[name]
    assert deformer.linear
    cotangent = np.random.default_rng(4).normal(size=binding.points.shape)
    assert np.array_equal(deformer.vjp(binding, pose, cotangent), binding.weights.T @ cotangent)


def test_compose_blend_chains_its_members():
    points = _points(5)
    left = lt.Parallelepiped.around(points, controls=27)
    twist = lt.Twist(axis="x")
    both = lt.blend([left, twist], mode="compose")
    binding = both.bind(points)
    rng = np.random.default_rng(6)
    pose = (left.rest + rng.normal(0, 0.05, left.rest.shape), {"rate": 0.7})
    cotangent = rng.normal(size=points.shape)
    lattice_part, twist_part = both.vjp(binding, pose, cotangent)
    # The lattice's gradient goes through the twist's spatial Jacobian: J_twist^T c, then W^T.
    moved = left.deform(left.bind(points), pose[0])
    back = twist.point_vjp(twist.bind(moved), pose[1], cotangent)
    assert np.allclose(lattice_part, left.vjp(left.bind(points), pose[0], back), rtol=0, atol=1e-13)
    assert twist_part["rate"] == pytest.approx(twist.vjp(twist.bind(moved), pose[1], cotangent)["rate"], rel=1e-12)


def _case(built, name):
    """A built case by name, whatever the case of the registered back-end names."""
    return built[name if name in built else next(n for n in built if n.lower() == name.lower())]


@pytest.mark.parametrize("name", ["Parallelepiped", "Twist", "Blend-compose", "RBF", "Cage"])
def test_point_products(name, built):
    deformer, binding, pose = _case(built, name)
    rng = np.random.default_rng(7)
    cotangent, tangent = rng.normal(size=binding.points.shape), rng.normal(size=binding.points.shape)
    back = deformer.point_vjp(binding, pose, cotangent)
    forward = deformer.point_jvp(binding, pose, tangent)
    assert abs(np.vdot(back, tangent) - np.vdot(cotangent, forward)) <= 1e-10 * np.abs(forward).sum()
    h = 1e-5
    points = binding.points.astype(np.float64)
    difference = (deformer.deform(deformer.bind(points + h * tangent), pose)
                  - deformer.deform(deformer.bind(points - h * tangent), pose)) / (2 * h)
    assert np.abs(forward - difference).max() <= 1e-5 * np.abs(difference).max()


def test_dict_poses_and_non_differentiable_entries():
    taper = lt.Taper(axis="z")
    points = _points(8)
    binding = taper.bind(points)
    pose = {"profile": (-1.0, 1.0, 1.0, 0.7), "derivative": None}
    gradient = taper.vjp(binding, pose, np.ones(points.shape))
    assert set(gradient) == {"profile", "derivative"} and gradient["derivative"] is None
    assert isinstance(gradient["profile"], tuple) and len(gradient["profile"]) == 4
    # A callable profile has no differentiable entry: zero change, None gradient.
    curved = {"profile": lambda z: 1.0 + 0.1 * z, "derivative": None}
    assert taper.vjp(binding, curved, np.ones(points.shape)) == {"profile": None, "derivative": None}
    assert not taper.jvp(binding, curved, {"profile": None}).any()
    # Dict tangents may leave keys out (zero).
    affine = lt.Affine()
    b = affine.bind(points)
    change = affine.jvp(b, affine.rest, {"offset": [0.0, 0.0, 1.0]})
    assert np.allclose(change, [0.0, 0.0, 1.0])


def test_bad_input_names_the_argument(built):
    deformer, binding, pose = _case(built, "Parallelepiped")
    n = binding.n_points
    with pytest.raises(lt.InputError, match="`cotangent`"):
        deformer.vjp(binding, pose, np.ones((n - 1, 3)))
    bad = np.ones((n, 3))
    bad[3, 1] = np.nan
    with pytest.raises(lt.InputError, match="`cotangent`"):
        deformer.vjp(binding, pose, bad)
    with pytest.raises(lt.InputError, match="`tangent`"):
        deformer.jvp(binding, pose, np.ones((2, 3)))
    with pytest.raises(lt.InputError, match="`pose`"):
        deformer.jvp(binding, pose[:-1], np.zeros_like(pose))
    with pytest.raises(lt.InputError, match="`tangent`"):
        deformer.point_jvp(binding, pose, np.full((n, 3), np.inf))
    with pytest.raises(lt.InputError, match="`binding`"):
        deformer.vjp(built["Twist"][1], pose, np.ones((n, 3)))
    twist, tb, tpose = built["Twist"]
    with pytest.raises(lt.InputError, match=r"`tangent\['rate'\]`"):
        twist.jvp(tb, tpose, {"rate": np.nan})
    with pytest.raises(lt.InputError, match="`tangent`"):
        twist.jvp(tb, tpose, {"speed": 1.0})
    taper = lt.Taper()
    with pytest.raises(lt.InputError, match=r"`tangent\['derivative'\]`"):
        taper.jvp(taper.bind(_points()), taper.rest, {"derivative": 1.0})


def test_inputs_are_not_modified(built):
    deformer, binding, pose = built["Wire"]
    cotangent = np.ones(binding.points.shape)
    before = {k: np.copy(v) for k, v in pose.items()}
    deformer.vjp(binding, pose, cotangent)
    deformer.jvp(binding, pose, {"curve": np.ones_like(pose["curve"]), "strength": 1.0})
    assert all(np.array_equal(before[k], pose[k]) for k in pose)
    assert np.array_equal(cotangent, np.ones(binding.points.shape))


def test_same_inputs_same_bits(built):
    deformer, binding, pose = built["Wrap"]
    cotangent = np.random.default_rng(9).normal(size=binding.points.shape)
    first, second = deformer.vjp(binding, pose, cotangent), deformer.vjp(binding, pose, cotangent)
    assert np.array_equal(first, second)


@pytest.mark.parametrize("options", [dict(basis="bspline", shape=(6, 5, 4), degree=2, outside="fade"),
                                     dict(basis="bernstein", shape=(3, 4, 2), outside="clamp")])
def test_tensor_lattice_products_are_the_weights(options):
    """The basis-value transpose and the fused re-pose of a tensor lattice: many cells, faded and clamped points."""
    points = np.random.default_rng(10).uniform(-0.7, 0.7, (3000, 3))
    lattice = lt.Parallelepiped([-0.5, -0.5, -0.5], np.eye(3), **options)
    binding = lattice.bind(points)
    rng = np.random.default_rng(11)
    cotangent, tangent = rng.normal(size=points.shape), rng.normal(size=lattice.rest.shape)
    weights = binding.weights
    exact_c, exact_t = weights.T @ cotangent, weights @ tangent
    assert np.abs(lattice.vjp(binding, None, cotangent) - exact_c).max() <= 1e-13 * np.abs(exact_c).max()
    assert np.abs(lattice.jvp(binding, None, tangent) - exact_t).max() <= 1e-14 * max(1.0, np.abs(exact_t).max())


def test_two_dimensional_lattice():
    points = np.random.default_rng(12).uniform(0.0, 1.0, (200, 2))
    lattice = lt.Parallelepiped([0, 0], np.eye(2), shape=(4, 3))
    binding = lattice.bind(points)
    cotangent = np.random.default_rng(13).normal(size=points.shape)
    assert np.allclose(lattice.vjp(binding, None, cotangent), binding.weights.T @ cotangent, rtol=0, atol=1e-13)
