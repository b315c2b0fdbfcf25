"""The JAX layer: check_grads in float64 for every contract case, jit, vmap, BCOO for linear deformers."""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax", reason="the JAX layer needs the `jax` extra (pip install jax jaxlib)")

import jax.numpy as jnp  # noqa: E402
from jax.test_util import check_grads  # noqa: E402

import lattices as lt  # noqa: E402
import lattices.jax as ljax  # noqa: E402
from lattices.sensitivities import _rebuild  # noqa: E402

from contract_cases import cases  # noqa: E402

CASES = cases()


@pytest.fixture(scope="module", autouse=True)
def x64():
    """check_grads in float64: JAX computes in float32 unless x64 is on."""
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", previous)


def _points(n=10, seed=0):
    return np.random.default_rng(seed).uniform(-0.45, 0.45, (n, 3)) * [1.0, 0.8, 0.6]


@pytest.fixture(scope="module")
def built(x64):
    points, out = _points(), {}
    for name, case in CASES.items():
        deformer = case.build(points)
        pose = deformer.check_pose(case.random_pose(deformer, np.random.default_rng(1)))
        out[name] = deformer, deformer.bind(points), pose
    return out


def _leaves(pose):
    leaves = []
    _rebuild(pose, lambda path, node: leaves.append(jnp.asarray(node, dtype=jnp.float64)), lambda node: None)
    return leaves


def _function(deformer, binding, pose):
    def function(*values):
        lookup = iter(values)
        tree = _rebuild(pose, lambda path, node: next(lookup), lambda node: node)
        # A scalar loss keeps check_grads to one reverse product per direction.
        return jnp.sum(jnp.sin(ljax.deform(deformer, binding, tree)))
    return function


@pytest.mark.parametrize("name", list(CASES))
def test_check_grads(name, built):
    deformer, binding, pose = built[name]
    leaves = _leaves(pose)
    lookup = iter(leaves)
    out = ljax.deform(deformer, binding, _rebuild(pose, lambda path, node: next(lookup), lambda node: node))
    assert out.dtype == jnp.float64 and out.shape == binding.points.shape
    assert np.allclose(np.asarray(out), deformer.deform(binding, pose), rtol=0, atol=1e-12)
    check_grads(_function(deformer, binding, pose), leaves, order=1, modes=["rev"], atol=1e-5, rtol=1e-5, eps=1e-6)


def test_linear_is_plain_jax(built):
    deformer, binding, pose = built["RBF"]
    function = jax.jit(lambda p: ljax.deform(deformer, binding, p))
    pose = jnp.asarray(pose)
    assert np.allclose(np.asarray(function(pose)), deformer.deform(binding, np.asarray(pose)), atol=1e-12)
    check_grads(lambda p: jnp.sum(ljax.deform(deformer, binding, p) ** 2), [pose], order=2, modes=["fwd", "rev"])
    batch = jnp.stack([pose, pose + 0.01, pose - 0.02])
    mapped = jax.vmap(function)(batch)
    assert mapped.shape == (3, *binding.points.shape)
    assert np.allclose(np.asarray(mapped[1]), deformer.deform(binding, np.asarray(batch[1])), atol=1e-12)
    assert "float64" in binding.cache["jax"]


def test_non_linear_under_jit_and_vmap(built):
    deformer, binding, pose = built["Twist"]
    function = jax.jit(lambda rate: ljax.deform(deformer, binding, {"rate": rate}))
    rates = jnp.asarray([0.2, 0.7, 1.1])
    mapped = jax.vmap(function)(rates)
    for k, rate in enumerate([0.2, 0.7, 1.1]):
        assert np.allclose(np.asarray(mapped[k]), deformer.deform(binding, {"rate": rate}), atol=1e-12)
    grad = jax.grad(lambda rate: jnp.sum(function(rate)))(0.7)
    expected = deformer.vjp(binding, {"rate": 0.7}, np.ones(binding.points.shape))["rate"]
    assert float(grad) == pytest.approx(expected, rel=1e-10)


def test_constant_entries_stay_outside(built):
    deformer, binding, pose = built["Taper"]
    curved = {"profile": lambda z: 1.0 + 0.1 * z, "derivative": None}
    with pytest.raises(lt.InputError, match="no array"):
        ljax.deform(deformer, binding, curved)
    with pytest.raises(lt.InputError, match=r"`pose\[0\]`"):
        ljax.deform(lt.Twist(axis="x"), lt.Twist(axis="x").bind(_points()), (jnp.ones(3),))
