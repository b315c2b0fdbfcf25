"""JAX layer: deformations as differentiable JAX functions of the pose.

``lattices.jax.deform(deformer, binding, pose)`` returns the deformed bound
points as a JAX array, differentiable with respect to the pose's arrays.

* **Poses.**  An array for array poses; for dict and tuple poses the
  structure ``deformer.check_pose`` returns, with arrays (or floats) at the
  float places.  Entries that are not floats (a callable profile, ``None``)
  are held constant, outside the traced function.  Arrays must have the
  shape of the checked pose's entry; ``jax.vmap`` maps over a batch.
* **Linear deformers** (`LinearDeformer`, linear `lattices.Blend`) are plain
  JAX: ``P + W (pose - rest)`` with ``W`` a `jax.experimental.sparse.BCOO`
  matrix (kept in the binding's cache per dtype), so ``jit``, ``grad``,
  ``jvp`` and ``vmap`` work on any JAX device.
* **Non-linear deformers** are a `jax.custom_vjp` function whose forward
  and backward passes are host callbacks (`jax.pure_callback`) running the
  deformer's numpy ``deform`` and ``vjp`` (float64 inside); they work under
  ``jit``, ``grad`` and ``vmap`` (sequentially, pose by pose), and, as every
  custom-vjp function, not under forward-mode ``jvp``.

The result has the pose's dtype (float32 unless ``jax_enable_x64`` is on).
JAX is an optional dependency (``pip install 'lattices-deform[jax]'``); this
module imports without it and raises an `ImportError` naming the extra on
first use.
"""

from __future__ import annotations

import numpy as np

from .core import Binding, Deformer, LinearBinding
from .errors import InputError
from .sensitivities import _differentiable, _label, tree_at, tree_leaves, tree_replace

try:
    import jax
    import jax.numpy as jnp
    from jax.experimental import sparse as jsparse
except ImportError:  # pragma: no cover - the extra is missing
    jax = None

__all__ = ["deform"]


def _need_jax():
    if jax is None:  # pragma: no cover - the extra is missing
        raise ImportError("lattices.jax needs JAX: pip install 'lattices-deform[jax]'")


def _array_like(node) -> bool:
    return _differentiable(node) or isinstance(node, jax.Array) or \
        (hasattr(node, "shape") and hasattr(node, "dtype") and not isinstance(node, np.ndarray))


def _host_pose(pose, paths, leaves):
    values = {}
    for path, leaf in zip(paths, leaves):
        array = np.array(leaf, dtype=np.float64)
        values[path] = float(array) if array.ndim == 0 else array
    return tree_replace(pose, values)


def _bcoo(binding, dtype):
    """``W`` of a linear binding as a BCOO matrix and its points, cached in the binding per dtype."""
    cache = binding.cache.setdefault("jax", {})
    key = np.dtype(dtype).name
    if key not in cache:
        weights = binding.weights.tocoo()
        matrix = jsparse.BCOO((jnp.asarray(weights.data, dtype=dtype),
                               jnp.asarray(np.stack([weights.row, weights.col], axis=1).astype(np.int32))),
                              shape=weights.shape)
        cache[key] = (matrix, jnp.asarray(np.array(binding.points, dtype=np.float64), dtype=dtype))
    return cache[key]


def _check(deformer, binding, pose, paths, leaves):
    """Every traced entry sits at a float place of the checked pose with its shape."""
    shapes = [tuple(np.shape(leaf)) for leaf in leaves]
    probe = _host_pose(pose, paths, [np.zeros(s) for s in shapes])
    try:
        canonical = deformer.check_pose(probe)
    except InputError:
        # Zeros may be refused by a pose's own checks (a taper's start == end): use the rest values instead.
        rest = deformer.check_pose(deformer.rest)
        canonical = rest
    for path, shape in zip(paths, shapes):
        try:
            node = tree_at(canonical, path)
        except (KeyError, IndexError, TypeError):
            node = None
        if node is None or not _differentiable(node) or np.shape(node) != shape:
            raise InputError(f"`{_label('pose', path)}` must be at a float place of the pose as "
                             f"{type(deformer).__name__}.check_pose returns it, with its shape; got shape {shape}")


def deform(deformer, binding: Binding, pose):
    """The bound points deformed by ``pose``: a JAX array, differentiable in the pose's arrays.

    Parameters
    ----------
    deformer : Deformer
    binding : Binding
        From ``deformer.bind``.
    pose : array, or a dict/tuple holding arrays
        See the module notes.

    Returns
    -------
    jax.Array
        ``(n, d)`` in the pose's dtype.
    """
    _need_jax()
    if not isinstance(deformer, Deformer):
        raise InputError(f"`deformer` must be a lattices Deformer, got {type(deformer).__name__}")
    deformer._check_binding(binding)
    found = list(tree_leaves(pose, _array_like))
    if not found:
        raise InputError("`pose` holds no array: pass the pose (or its float entries) as arrays")
    paths = [path for path, _ in found]
    leaves = [jnp.asarray(leaf) for _, leaf in found]
    for path, leaf in zip(paths, leaves):
        if not jnp.issubdtype(leaf.dtype, jnp.floating):
            raise InputError(f"`{_label('pose', path)}` must be a floating-point array, got {leaf.dtype}")
    dtype = jnp.result_type(*leaves)
    linear = isinstance(binding, LinearBinding) and isinstance(deformer.rest, np.ndarray) and paths == [()] \
        and getattr(deformer, "linear", None) is not False
    if linear:
        rest = np.asarray(deformer.rest)
        if tuple(leaves[0].shape) != rest.shape:
            raise InputError(f"`pose` must have shape {rest.shape}, got shape {tuple(leaves[0].shape)}")
        matrix, points = _bcoo(binding, dtype)
        return points + matrix @ (leaves[0].astype(dtype) - jnp.asarray(rest, dtype=dtype))
    _check(deformer, binding, pose, paths, leaves)
    return _host_function(deformer, binding, pose, paths, dtype)(*[leaf.astype(dtype) for leaf in leaves])


def _host_function(deformer, binding, pose, paths, dtype):
    """The custom-vjp function of the traced entries for a non-linear deformer (host callbacks)."""
    out_shape = jax.ShapeDtypeStruct(tuple(binding.points.shape), dtype)

    def forward_host(*leaves):
        checked = deformer.check_pose(_host_pose(pose, paths, leaves))
        return np.asarray(deformer._deform(binding, checked), dtype=dtype)

    def backward_host(*arguments):
        *leaves, cotangent = arguments
        checked = deformer.check_pose(_host_pose(pose, paths, leaves))
        gradient = deformer._vjp(binding, checked, np.ascontiguousarray(cotangent, dtype=np.float64))
        return tuple(np.asarray(tree_at(gradient, path), dtype=dtype).reshape(np.shape(leaf))
                     for path, leaf in zip(paths, leaves))

    @jax.custom_vjp
    def function(*leaves):
        return jax.pure_callback(forward_host, out_shape, *leaves, vmap_method="sequential")

    def fwd(*leaves):
        return function(*leaves), leaves

    def bwd(leaves, cotangent):
        shapes = tuple(jax.ShapeDtypeStruct(leaf.shape, leaf.dtype) for leaf in leaves)
        return jax.pure_callback(backward_host, shapes, *leaves, cotangent, vmap_method="sequential")

    function.defvjp(fwd, bwd)
    return function
