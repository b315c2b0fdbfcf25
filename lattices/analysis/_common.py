"""Small helpers the analysis modules share: sizes, poses as vectors, bind-and-deform."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..core import Binding, Deformer
from ..errors import InputError
from ..sensitivities import deformer_size as size  # noqa: F401  (the analysis modules' size)


def check_deformer(deformer, name: str = "deformer") -> Deformer:
    if not isinstance(deformer, Deformer):
        raise InputError(f"`{name}` must be a lattices Deformer, got {type(deformer).__name__}")
    return deformer


def check_binding(deformer, binding, name: str = "binding") -> Binding:
    if not isinstance(binding, Binding) or binding.fingerprint != deformer.fingerprint:
        raise InputError(f"`{name}` must be a Binding from {type(deformer).__name__}.bind, "
                         f"got {type(binding).__name__}")
    return binding


def moved(deformer, points, pose) -> np.ndarray:
    """``deform(bind(points), pose)``: the deformed positions of points bound afresh."""
    return deformer.deform(deformer.bind(points), pose)


def flatten_pose(pose) -> tuple[np.ndarray, callable]:
    """A pose as a float vector and the function that rebuilds a pose from such a vector.

    Arrays flatten in C order; mappings by sorted key (numeric values only,
    callables are kept as they are); sequences item by item.
    """
    if isinstance(pose, np.ndarray) or np.isscalar(pose):
        array = np.asarray(pose, dtype=np.float64)
        shape, scalar = array.shape, np.isscalar(pose)
        return array.ravel().copy(), (lambda v: float(v[0]) if scalar else np.asarray(v, dtype=np.float64).reshape(shape))
    if isinstance(pose, Mapping):
        keys = sorted(pose)
        parts = {k: flatten_pose(pose[k]) for k in keys if not callable(pose[k]) and pose[k] is not None}
        return _join(pose, keys, parts, mapping=True)
    if isinstance(pose, Sequence) and not isinstance(pose, str):
        items = list(pose)
        if items and all(np.isscalar(item) and not isinstance(item, str) for item in items):
            kind = type(pose)
            return (np.asarray(items, dtype=np.float64),
                    lambda v: kind(float(x) for x in v) if kind in (list, tuple) else list(map(float, v)))
        parts = {i: flatten_pose(p) for i, p in enumerate(items) if not callable(p) and p is not None}
        return _join(items, range(len(items)), parts, mapping=False)
    raise InputError(f"`pose` of type {type(pose).__name__} cannot be solved for numerically")


def _join(original, keys, parts, mapping):
    sizes = {k: parts[k][0].size for k in parts}
    vector = np.concatenate([parts[k][0] for k in keys if k in parts]) if parts else np.zeros(0)

    def rebuild(v):
        out, at = {}, 0
        for k in keys:
            if k in parts:
                out[k] = parts[k][1](v[at:at + sizes[k]])
                at += sizes[k]
            else:
                out[k] = original[k]
        return out if mapping else tuple(out[k] for k in keys)

    return vector, rebuild
