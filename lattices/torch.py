"""PyTorch layer: deformations as differentiable functions of ``torch.Tensor`` poses.

``lattices.torch.deform(deformer, binding, pose)`` returns the deformed bound
points as a tensor that autograd differentiates with respect to the pose;
`Deform` is the same as a ``torch.nn.Module`` holding the deformer and its
binding, the pose given to ``forward`` or held as parameters.

* **Poses.**  A tensor for array poses (``(n_controls, d)`` control points);
  for dict and tuple poses the structure ``deformer.check_pose`` returns,
  with tensors at the float places that should be differentiated and plain
  values elsewhere (a callable profile; floats and arrays there are held
  constant).  Tensors must have the shape of the checked pose's entry.
* **Batches.**  A leading dimension ``B`` on every tensor (``(B, K, d)``
  control points, ``{"rate": (B,)}``) deforms ``B`` poses at once and returns
  ``(B, n, d)``; it is recognised when the pose without it is refused and
  its first item is accepted.
* **Linear deformers** (`LinearDeformer`, linear `lattices.Blend`) run as a
  sparse matrix product on the pose's own device: the binding's ``W`` (and
  ``W^T``, for the backward product) move to a device once and stay in the
  binding's cache for that device and dtype.  ``q = P + W (pose - rest)``
  in the pose's dtype.
* **Non-linear deformers** run on the CPU through their numpy products
  (``deform`` forward, ``vjp`` backward; float64 inside), and the result is
  moved to the pose's device in its dtype.

Gradients flow to the pose, not to the bound points (``point_vjp`` of the
contract is the numpy product for that).  PyTorch is an optional dependency
(``pip install 'lattices-deform[torch]'``); this module imports without it
and raises an `ImportError` naming the extra on first use.
"""

from __future__ import annotations

import warnings

import numpy as np

from .core import Binding, Deformer, LinearBinding
from .errors import InputError
from .sensitivities import _label, _rebuild, tree_at, tree_leaves, tree_replace

try:
    import torch
except ImportError:  # pragma: no cover - the extra is missing
    torch = None

__all__ = ["deform", "Deform"]


def _need_torch():
    if torch is None:  # pragma: no cover - the extra is missing
        raise ImportError("lattices.torch needs PyTorch: pip install 'lattices-deform[torch]'")


def _is_tensor(node) -> bool:
    return isinstance(node, torch.Tensor)


def _host(tensor):
    array = tensor.detach().to("cpu", torch.float64).numpy()
    return float(array) if array.ndim == 0 else array.copy()


class _Spec:
    """What one call needs besides the tensors: the deformer, binding, pose tree and batch size."""

    def __init__(self, deformer, binding, pose):
        if not isinstance(deformer, Deformer):
            raise InputError(f"`deformer` must be a lattices Deformer, got {type(deformer).__name__}")
        deformer._check_binding(binding)
        self.deformer, self.binding, self.pose = deformer, binding, pose
        found = list(tree_leaves(pose, _is_tensor))
        if not found:
            raise InputError("`pose` holds no tensor: pass the pose (or its float entries) as torch tensors")
        self.paths = [path for path, _ in found]
        tensors = [t for _, t in found]
        for path, t in found:
            if not t.is_floating_point():
                raise InputError(f"`{_label('pose', path)}` must be a floating-point tensor, got {t.dtype}")
        self.dtype, self.device = tensors[0].dtype, tensors[0].device
        self.batch = self._batch(tensors)
        first = self.host(tensors, 0 if self.batch else None)
        canonical = deformer.check_pose(first)
        for path, t in found:
            try:
                node = tree_at(canonical, path)
            except (KeyError, IndexError, TypeError):
                node = None
            shape = tuple(t.shape[1:] if self.batch else t.shape)
            if node is None or np.shape(node) != shape or not (isinstance(node, (np.ndarray, float))):
                raise InputError(f"`{_label('pose', path)}` must be at a float place of the pose as "
                                 f"{type(deformer).__name__}.check_pose returns it, with its shape "
                                 f"{np.shape(node) if node is not None else '(no such place)'}; got shape {shape}")

    def _batch(self, tensors):
        """The leading batch size, or 0 when the pose is one pose (see the module notes)."""
        try:
            self.deformer.check_pose(self.host(tensors, None))
            return 0
        except InputError:
            sizes = {t.shape[0] if t.ndim else None for t in tensors}
            if len(sizes) != 1 or None in sizes:
                raise
            self.deformer.check_pose(self.host(tensors, 0))     # the first item must be a pose
            return int(sizes.pop())

    def host(self, tensors, item):
        """The numpy pose of batch ``item`` (None: unbatched) from the tensors."""
        values = {path: _host(t if item is None else t[item]) for path, t in zip(self.paths, tensors)}
        return tree_replace(self.pose, values)

    @property
    def linear(self) -> bool:
        return isinstance(self.binding, LinearBinding) and isinstance(self.deformer.rest, np.ndarray) \
            and self.paths == [()] and (getattr(self.deformer, "linear", None) is not False)


def _weights(binding, device, dtype):
    """``(points, W, W^T)`` of a linear binding as tensors on ``device``: moved once, cached per device and dtype."""
    cache = binding.cache.setdefault("torch", {})
    key = (str(device), dtype)
    if key not in cache:
        weights = binding.weights.tocsr()
        transpose = weights.T.tocsr()

        def csr(matrix):
            with warnings.catch_warnings():          # "CSR support is in beta": the product used here is not
                warnings.simplefilter("ignore", UserWarning)
                return torch.sparse_csr_tensor(torch.from_numpy(matrix.indptr.astype(np.int64)),
                                               torch.from_numpy(matrix.indices.astype(np.int64)),
                                               torch.from_numpy(matrix.data.astype(np.float64)), size=matrix.shape,
                                               dtype=dtype, device=device, check_invariants=False)
        points = torch.from_numpy(np.array(binding.points, dtype=np.float64)).to(device=device, dtype=dtype)
        cache[key] = (points, csr(weights), csr(transpose))
    return cache[key]


def _product(matrix, x):
    """``matrix @ x`` for a ``(K, d)`` or batched ``(B, K, d)`` dense ``x``."""
    if x.ndim == 2:
        return matrix @ x
    batch, rows, width = x.shape
    flat = (matrix @ x.permute(1, 0, 2).reshape(rows, batch * width))
    return flat.reshape(-1, batch, width).permute(1, 0, 2)


if torch is not None:
    class _Linear(torch.autograd.Function):
        """``q = P + W (pose - rest)``; backward ``W^T g``."""

        @staticmethod
        def forward(ctx, spec, pose):
            points, weights, transpose = _weights(spec.binding, pose.device, pose.dtype)
            rest = torch.as_tensor(np.array(spec.deformer.rest, dtype=np.float64), dtype=pose.dtype,
                                   device=pose.device)
            ctx.transpose = transpose
            return points + _product(weights, pose - rest)

        @staticmethod
        def backward(ctx, grad):
            return None, _product(ctx.transpose, grad.contiguous())

    class _Host(torch.autograd.Function):
        """A non-linear deformer through its numpy ``deform`` and ``vjp``, pose by pose."""

        @staticmethod
        def forward(ctx, spec, *tensors):
            deformer, binding = spec.deformer, spec.binding
            items = range(spec.batch) if spec.batch else [None]
            poses = [deformer.check_pose(spec.host(tensors, item)) for item in items]
            ctx.spec, ctx.poses = spec, poses
            out = np.stack([deformer._deform(binding, pose) for pose in poses]).astype(np.float64)
            result = torch.from_numpy(out if spec.batch else out[0])
            return result.to(device=spec.device, dtype=spec.dtype)

        @staticmethod
        def backward(ctx, grad):
            spec = ctx.spec
            grad = grad.detach().to("cpu", torch.float64).numpy()
            grads = [[] for _ in spec.paths]
            for item, pose in enumerate(ctx.poses):
                g = grad[item] if spec.batch else grad
                gradient = spec.deformer._vjp(spec.binding, pose, np.ascontiguousarray(g))
                for k, path in enumerate(spec.paths):
                    grads[k].append(np.asarray(tree_at(gradient, path), dtype=np.float64))
            out = [torch.from_numpy(np.stack(g) if spec.batch else g[0]).to(device=spec.device, dtype=spec.dtype)
                   for g in grads]
            return (None, *out)


def deform(deformer, binding: Binding, pose):
    """The bound points deformed by ``pose``, differentiable with respect to the pose's tensors.

    Parameters
    ----------
    deformer : Deformer
    binding : Binding
        From ``deformer.bind``.
    pose : torch.Tensor, or a dict/tuple holding tensors
        See the module notes (shapes, batches, constant entries).

    Returns
    -------
    torch.Tensor
        ``(n, d)``, or ``(B, n, d)`` for a batch of poses; on the pose's
        device, in its dtype.
    """
    _need_torch()
    spec = _Spec(deformer, binding, pose)
    tensors = [tree_at(pose, path) for path in spec.paths]
    if spec.linear:
        return _Linear.apply(spec, tensors[0])
    return _Host.apply(spec, *tensors)


def __getattr__(name):
    if name == "Deform":
        _need_torch()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if torch is not None:
    class Deform(torch.nn.Module):
        """A deformer and its binding as a module: ``module(pose)`` is `deform` of the bound points.

        Parameters
        ----------
        deformer : Deformer
        points : (n, d) array_like or Binding
            The points to bind (or a binding from ``deformer.bind``).
        pose : optional
            With ``learnable``, the starting pose (default ``deformer.pose``),
            whose float entries become parameters (``module.pose_entries``, in
            the order of the checked pose); ``forward()`` without an argument
            then deforms by them.
        learnable : bool
            Hold the pose as parameters (for fitting); otherwise ``forward``
            takes the pose.
        dtype : torch.dtype
            Of the parameters (default float64).
        """

        def __init__(self, deformer, points, pose=None, learnable: bool = False, dtype=None):
            super().__init__()
            if not isinstance(deformer, Deformer):
                raise InputError(f"`deformer` must be a lattices Deformer, got {type(deformer).__name__}")
            self.deformer = deformer
            self.binding = points if isinstance(points, Binding) else deformer.bind(points)
            self._template = None
            if learnable:
                template = deformer.check_pose(deformer.pose if pose is None else pose)
                dtype = torch.float64 if dtype is None else dtype
                entries = []

                def leaf(path, node):
                    entries.append(torch.nn.Parameter(torch.as_tensor(np.array(node, dtype=np.float64), dtype=dtype)))
                    return None
                _rebuild(template, leaf, lambda node: None)
                self.pose_entries = torch.nn.ParameterList(entries)
                self._template = template

        def current_pose(self):
            """The held pose, its float entries the parameters (``learnable`` modules only)."""
            if self._template is None:
                raise InputError("this module holds no pose (learnable=False): pass one to forward")
            entries = iter(self.pose_entries)
            return _rebuild(self._template, lambda path, node: next(entries), lambda node: node)

        def forward(self, pose=None):
            return deform(self.deformer, self.binding, self.current_pose() if pose is None else pose)
