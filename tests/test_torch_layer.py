"""The PyTorch layer: gradcheck in float64 for every contract case, batches, the module form, devices."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the PyTorch layer needs the `torch` extra (pip install torch)")

import lattices as lt  # noqa: E402
import lattices.torch as ltorch  # noqa: E402
from lattices.sensitivities import _rebuild  # noqa: E402

from contract_cases import cases  # noqa: E402

CASES = cases()


def _points(n=12, seed=0):
    return np.random.default_rng(seed).uniform(-0.45, 0.45, (n, 3)) * [1.0, 0.8, 0.6]


def _tensor_pose(pose):
    """The checked pose with float64 tensors (requiring grad) at its float places, and the tensors."""
    tensors = []

    def leaf(path, node):
        tensors.append(torch.tensor(np.array(node, dtype=np.float64), requires_grad=True))
        return tensors[-1]
    return _rebuild(pose, leaf, lambda node: node), tensors


@pytest.fixture(scope="module")
def built():
    points, out = _points(), {}
    for name, case in CASES.items():
        deformer = case.build(points)
        pose = deformer.check_pose(case.random_pose(deformer, np.random.default_rng(1)))
        out[name] = deformer, deformer.bind(points), pose
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_gradcheck(name, built):
    deformer, binding, pose = built[name]
    tree, tensors = _tensor_pose(pose)

    def function(*values):
        lookup = iter(values)
        return ltorch.deform(deformer, binding, _rebuild(pose, lambda path, node: next(lookup), lambda node: node))

    out = function(*tensors)
    assert out.dtype == torch.float64 and tuple(out.shape) == binding.points.shape
    assert np.allclose(out.detach().numpy(), deformer.deform(binding, pose), rtol=0, atol=1e-12)
    assert torch.autograd.gradcheck(function, tuple(tensors), eps=1e-6, atol=1e-5, rtol=1e-4, fast_mode=True)


def test_linear_weights_are_cached_per_device_and_dtype(built):
    deformer, binding, pose = built["RBF"]
    tensor = torch.tensor(pose, requires_grad=True)
    ltorch.deform(deformer, binding, tensor).sum().backward()
    assert np.allclose(tensor.grad.numpy(), deformer.vjp(binding, pose, np.ones(binding.points.shape)), atol=1e-13)
    cached = binding.cache["torch"][("cpu", torch.float64)][1]
    ltorch.deform(deformer, binding, tensor)
    assert binding.cache["torch"][("cpu", torch.float64)][1] is cached
    out32 = ltorch.deform(deformer, binding, tensor.detach().float())
    assert out32.dtype == torch.float32 and ("cpu", torch.float32) in binding.cache["torch"]


@pytest.mark.parametrize("name", ["Parallelepiped", "Twist", "Wire"])
def test_batches(name, built):
    key = name if name in built else next(n for n in built if n.lower() == name.lower())
    deformer, binding, pose = built[key]
    rng = np.random.default_rng(5)
    poses = [deformer.check_pose(CASES[key].random_pose(deformer, rng)) for _ in range(3)]
    paths = []
    _rebuild(poses[0], lambda path, node: paths.append(path), lambda node: None)

    def stacked(path):
        values = [p for p in poses]
        for part in path:
            values = [v[part] for v in values]
        return torch.tensor(np.stack([np.asarray(v, dtype=np.float64) for v in values]), requires_grad=True)
    tensors = {path: stacked(path) for path in paths}
    tree = _rebuild(poses[0], lambda path, node: tensors[path], lambda node: node)
    out = ltorch.deform(deformer, binding, tree)
    assert tuple(out.shape) == (3, *binding.points.shape)
    for item, p in enumerate(poses):
        assert np.allclose(out[item].detach().numpy(), deformer.deform(binding, p), atol=1e-12)
    weights = torch.tensor(rng.normal(size=out.shape))
    (out * weights).sum().backward()
    gradient = deformer.vjp(binding, poses[1], weights[1].numpy())
    first = paths[0]
    expected = gradient
    for part in first:
        expected = expected[part]
    assert np.allclose(tensors[first].grad[1].numpy(), expected, atol=1e-10)


def test_module_fits_a_pose():
    points = _points(30)
    lattice = lt.Parallelepiped.around(points, controls=27)
    target_pose = lattice.rest + np.random.default_rng(3).normal(0, 0.05, lattice.rest.shape)
    target = torch.tensor(lattice(points, target_pose))
    module = ltorch.Deform(lattice, points, learnable=True)
    optimiser = torch.optim.LBFGS(module.parameters(), max_iter=200, line_search_fn="strong_wolfe")

    def closure():
        optimiser.zero_grad()
        loss = ((module() - target) ** 2).sum()
        loss.backward()
        return loss
    first = float(closure().detach())
    optimiser.step(closure)
    assert float(closure().detach()) < 1e-4 * first
    twist = ltorch.Deform(lt.Twist(axis="x", rate=0.3), points, learnable=True)
    assert len(list(twist.parameters())) == 1 and twist().shape == (30, 3)


def test_bad_input():
    points = _points()
    twist = lt.Twist(axis="x")
    binding = twist.bind(points)
    with pytest.raises(lt.InputError, match="no tensor"):
        ltorch.deform(twist, binding, {"rate": 0.5})
    with pytest.raises(lt.InputError, match="floating-point"):
        ltorch.deform(twist, binding, {"rate": torch.tensor(1)})
    with pytest.raises(lt.InputError, match="`binding`"):
        ltorch.deform(lt.Twist(axis="y"), binding, {"rate": torch.tensor(0.5)})


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_agrees_with_cpu(built):  # pragma: no cover - no CUDA here
    deformer, binding, pose = built["RBF"]
    cpu = ltorch.deform(deformer, binding, torch.tensor(pose))
    gpu = ltorch.deform(deformer, binding, torch.tensor(pose, device="cuda"))
    assert torch.allclose(gpu.cpu(), cpu, rtol=0, atol=1e-12)
