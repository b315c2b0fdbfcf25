"""Sensitivities of deformed points: products with the Jacobians of ``deform``.

For a binding of points ``P`` and a pose ``x``, ``q = deform(binding, x)`` is
an ``(n, d)`` array.  Every deformer offers four products (the contract
methods of `lattices.core.Deformer`), none of which forms a Jacobian:

* ``vjp(binding, pose, cotangent)``: ``(dq/dx)^T c`` for an ``(n, d)``
  cotangent ``c``, in the structure of the pose (the gradient of
  ``<c, q>``; pyGeo's ``totalSensitivity``);
* ``jvp(binding, pose, tangent)``: ``(dq/dx) t``, the ``(n, d)`` change of
  the points for a pose-shaped tangent ``t`` (``totalSensitivityProd``);
* ``point_vjp(binding, pose, cotangent)`` and ``point_jvp(binding, pose,
  tangent)``: the same with the spatial Jacobian ``dq/dp`` (per point, ``d x
  d``), so that losses on deformed surfaces chain back to the points.

This module holds what they share: `PoseLayout` (the differentiable entries
of a pose as one vector, and pose-shaped tangents and gradients), the exact
products of linear bindings (`weights_product`, `weights_transpose`), the
central-difference fallback of the non-linear deformers
(`difference_vjp`, `difference_jvp`) and the chain rule of sequential
composition (`chain_vjp`, `chain_jvp`).

Pose-shaped values
------------------
A tangent or gradient has the structure of the *checked* pose (what
``deformer.check_pose(pose)`` returns): an array for an array pose, a dict
with the same keys for a dict pose, a tuple or list with one item per item.
Float arrays and float scalars are differentiable; everything else (a
callable profile, ``None``, integers, booleans, strings) is not: a gradient
holds ``None`` there, and a tangent must hold ``None`` there (or the pose's
own object, or, in a dict, leave the key out).  A dict tangent may leave out
differentiable keys too: they count as zero.

The finite-difference fallback
------------------------------
A deformer without analytic pose derivatives gets them by central
differences of ``deform`` on its fixed binding, one differentiable pose
entry at a time::

    column_k = (q(x + h_k e_k) - q(x - h_k e_k)) / (2 h_k)
    vjp_k = <c, column_k>,        jvp = sum_k t_k column_k

with ``h_k = FD_STEP * s``, ``FD_STEP = eps^(1/3)`` (about ``6e-6``, the step
that balances the ``O(h^2)`` truncation of central differences against the
``eps / h`` round-off) and ``s`` the scale of the entry's leaf: the diameter of
its rows for a 2-D array of two or more rows (control points; 1 if they
coincide), else the largest magnitude of the leaf's entries or 1, whichever
is larger (matrices, vectors, rates).  Both products use the same columns, so the adjoint
identity ``<vjp(c), t> = <c, jvp(t)>`` holds to round-off; the derivatives
themselves are accurate to about ``1e-9`` relative where the map is smooth,
and a one-sided mix within ``h`` of a kink (a clamped bound, a falloff
radius).  The cost is two re-poses per differentiable pose entry (a jvp
skips the entries its tangent leaves at zero).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .errors import InputError, as_array

__all__ = ["FD_STEP", "PoseLayout", "weights_product", "weights_transpose", "difference_vjp", "difference_jvp",
           "chain_vjp", "chain_jvp", "chain_point_vjp", "chain_point_jvp"]

#: Relative step of the central differences: ``eps^(1/3)``.
FD_STEP = float(np.finfo(np.float64).eps ** (1.0 / 3.0))
#: Columns (points) per block of the tensor-lattice transpose product: bounds its temporaries.
_BLOCK = 1 << 19


def _differentiable(node) -> bool:
    if isinstance(node, np.ndarray):
        return node.dtype.kind == "f"
    return isinstance(node, (float, np.floating)) and not isinstance(node, bool)


def _label(name: str, path: tuple) -> str:
    return name + "".join(f"[{key!r}]" for key in path)


def _rebuild(node, leaf, other, path=()):
    """``node`` with every differentiable leaf replaced by ``leaf(path, node)`` and the others by ``other(node)``."""
    if _differentiable(node):
        return leaf(path, node)
    if isinstance(node, Mapping):
        return {key: _rebuild(value, leaf, other, path + (key,)) for key, value in node.items()}
    if isinstance(node, (tuple, list)):
        return type(node)(_rebuild(value, leaf, other, path + (i,)) for i, value in enumerate(node))
    return other(node)


class PoseLayout:
    """The differentiable entries of a checked pose, as one float vector.

    Parameters
    ----------
    pose
        A pose as ``deformer.check_pose`` returns it (see the module notes
        for which entries are differentiable).

    Attributes
    ----------
    size : int
        Number of differentiable entries.
    """

    def __init__(self, pose):
        self.template = pose
        leaves = []
        _rebuild(pose, lambda path, node: leaves.append((path, np.shape(node), isinstance(node, np.ndarray))),
                 lambda node: None)
        self._leaves = leaves
        self._sizes = [int(np.prod(shape, dtype=np.int64)) for _, shape, _ in leaves]
        self.size = int(sum(self._sizes))

    def vector(self, pose=None) -> np.ndarray:
        """The differentiable entries of ``pose`` (default: the template), flattened in order."""
        values = []
        _rebuild(self.template if pose is None else pose,
                 lambda path, node: values.append(np.asarray(node, dtype=np.float64).ravel()), lambda node: None)
        return np.concatenate(values) if values else np.zeros(0)

    def unflatten(self, vector, keep: bool = True):
        """A pose-shaped value from ``vector``: arrays and floats at the differentiable places.

        The other places hold the template's objects (``keep``, to rebuild
        a pose) or ``None`` (a gradient).
        """
        vector = np.asarray(vector, dtype=np.float64)
        parts = iter(np.split(vector, np.cumsum(self._sizes)[:-1]) if self._leaves else ())

        def leaf(path, node):
            part = next(parts)
            return part.reshape(np.shape(node)).copy() if isinstance(node, np.ndarray) else float(part[0])
        return _rebuild(self.template, leaf, (lambda node: node) if keep else (lambda node: None))

    def steps(self) -> np.ndarray:
        """The central-difference step of every entry (see the module notes)."""
        steps, at = np.empty(self.size), 0
        flat = self.vector()
        for (path, shape, is_array), count in zip(self._leaves, self._sizes):
            values = flat[at:at + count]
            if is_array and len(shape) == 2 and shape[0] >= 2:
                scale = float(np.linalg.norm(np.ptp(values.reshape(shape), axis=0))) or 1.0
            else:
                scale = max(1.0, float(np.abs(values).max()) if count else 0.0)
            steps[at:at + count] = FD_STEP * scale
            at += count
        return steps

    def check_tangent(self, tangent, name: str = "tangent") -> np.ndarray:
        """A pose-shaped ``tangent`` checked against the template, as a vector of its differentiable entries."""
        out = []

        def walk(node, value, path):
            label = _label(name, path)
            if _differentiable(node):
                if value is None:
                    out.append(np.zeros(int(np.prod(np.shape(node), dtype=np.int64))))
                else:
                    out.append(as_array(value, label, shape=np.shape(node), allow_empty=True).ravel())
                return
            if isinstance(node, Mapping):
                if value is None:
                    value = {}
                if not isinstance(value, Mapping):
                    raise InputError(f"`{label}` must be a dict with keys {list(node)} like the pose, "
                                     f"got {type(value).__name__}")
                unknown = [key for key in value if key not in node]
                if unknown:
                    raise InputError(f"`{label}` has keys {unknown} the pose does not have (it has {list(node)})")
                for key, item in node.items():
                    walk(item, value.get(key), path + (key,))
                return
            if isinstance(node, (tuple, list)):
                if value is None:
                    value = [None] * len(node)
                if isinstance(value, (str, Mapping)) or not hasattr(value, "__len__") or len(value) != len(node):
                    raise InputError(f"`{label}` must be a sequence of {len(node)} items like the pose, "
                                     f"got {type(value).__name__}")
                for i, item in enumerate(node):
                    walk(item, value[i], path + (i,))
                return
            if value is not None and value is not node:
                raise InputError(f"`{label}` is not differentiable (the pose holds {type(node).__name__} there): "
                                 "pass None")

        walk(self.template, tangent, ())
        return np.concatenate(out) if out else np.zeros(0)


# -- linear bindings -------------------------------------------------------------------------------
def _tensor_binding(binding) -> bool:
    """Whether ``binding`` is a tensor lattice's (basis values by cell segment, `TensorBinding`)."""
    return callable(getattr(binding, "basis_values", None)) and "cell_offset" in binding.arrays \
        and "cell_start" in binding.arrays and "shape" in binding.meta


def weights_product(deformer, binding, tangent: np.ndarray) -> np.ndarray:
    """``W @ tangent`` for a linear binding, ``(n, d)`` float64, never forming more than ``W``.

    Dense bindings (`DenseLinearBinding`) use their own ``displacement``
    (rows of the moved controls only); a lattice with a fused re-pose (``_add_displacement``:
    `Parallelepiped`) adds the displacement onto zeros with it; any other
    binding multiplies its sparse ``weights``.
    """
    tangent = np.ascontiguousarray(tangent, dtype=np.float64)
    shape = (binding.n_points, tangent.shape[1])
    if "dense_weights" in binding.arrays:
        return np.array(binding.displacement(tangent), dtype=np.float64).reshape(shape)
    adder = getattr(deformer, "_add_displacement", None)
    if callable(adder) and _tensor_binding(binding) and binding.params.dtype == np.float64:
        out = np.zeros(shape)
        adder(binding, tangent, out)
        return out
    return np.asarray(binding.weights @ tangent, dtype=np.float64).reshape(shape)


def weights_transpose(deformer, binding, cotangent: np.ndarray) -> np.ndarray:
    """``W^T @ cotangent`` for a linear binding, ``(n_controls, d)`` float64.

    Dense bindings multiply their dense rows; tensor-lattice bindings
    contract their per-axis basis values cell by cell (`_tensor_transpose`,
    without assembling ``W``); any other binding multiplies its sparse
    ``weights`` transposed.
    """
    cotangent = np.ascontiguousarray(cotangent, dtype=np.float64)
    dense = binding.arrays.get("dense_weights")
    if dense is not None:
        return np.asarray(dense @ cotangent, dtype=np.float64)
    if _tensor_binding(binding):
        return _tensor_transpose(binding, cotangent)
    return np.asarray(binding.weights.T @ cotangent, dtype=np.float64)


def _tensor_transpose(binding, cotangent):
    """``W^T c`` of a tensor binding: per cell, the basis values' outer products times ``c`` (one GEMM).

    Segment ``s`` holds points of one cell whose control block starts at
    ``cell_start[s]``; the cell's contribution to its block is
    ``sum_p B_i(s_p) B_j(t_p) B_k(u_p) c_p`` (times the point's fade), computed
    as ``(B_0 (x) B_1) @ (B_2 (x) c)^T``.  The segments of one cell (one per
    window of the binding) are gathered into blocks of up to `_BLOCK` points,
    so that each product is one large GEMM.
    """
    shape = tuple(int(n) for n in binding.meta["shape"])
    dim, width = len(shape), cotangent.shape[1]
    grid = np.zeros((*shape, width))
    index = binding.index
    if index.size == 0:
        return grid.reshape(-1, width)
    values = binding.basis_values(np.float64)
    widths = [v.shape[0] for v in values]
    rows = np.ascontiguousarray(cotangent.T[:, index])           # (d, m): the products read it row by row
    if "fade" in binding.arrays:
        rows *= binding.fade[None, :]
    offsets, starts = np.asarray(binding.cell_offset), np.asarray(binding.cell_start)
    keys = np.ravel_multi_index(tuple(starts.T), shape)
    order = np.argsort(keys, kind="stable")

    def flush(key, slices):
        if not slices:
            return
        take = np.r_[tuple(slices)] if len(slices) > 1 else slices[0]
        basis = [v[:, take] for v in values]
        outer = basis[0]
        for axis in range(1, dim - 1):
            outer = (outer[:, None, :] * basis[axis][None, :, :]).reshape(-1, outer.shape[1])
        last = (basis[-1][:, None, :] * rows[:, take][None, :, :]).reshape(widths[-1] * width, -1)
        block = (outer @ last.T).reshape(*widths, width)
        start = np.unravel_index(key, shape)
        grid[tuple(slice(int(start[a]), int(start[a]) + widths[a]) for a in range(dim))] += block

    current, slices, count = None, [], 0
    for segment in order:
        key, low, high = int(keys[segment]), int(offsets[segment]), int(offsets[segment + 1])
        if key != current or count >= _BLOCK:
            flush(current, slices)
            current, slices, count = key, [], 0
        if high > low:
            if slices and slices[-1].stop == low:             # contiguous with the last one: one view, no copy
                slices[-1] = slice(slices[-1].start, high)
            else:
                slices.append(slice(low, high))
            count += high - low
    flush(current, slices)
    return grid.reshape(-1, width)


# -- the central-difference fallback --------------------------------------------------------------
def _columns(deformer, binding, layout, entries):
    """``(k, dq/dx_k)`` by central differences for the pose entries ``entries`` (see the module notes)."""
    theta, steps = layout.vector(), layout.steps()
    for k in entries:
        plus, minus = theta.copy(), theta.copy()
        plus[k] += steps[k]
        minus[k] -= steps[k]
        high = deformer._deform(binding, deformer.check_pose(layout.unflatten(plus)))
        low = deformer._deform(binding, deformer.check_pose(layout.unflatten(minus)))
        yield k, (np.asarray(high, dtype=np.float64) - low) / (plus[k] - minus[k])


def difference_vjp(deformer, binding, pose, cotangent):
    """``(dq/dx)^T c`` by central differences (the module notes give the step).

    Pose-shaped, ``None`` where the pose is not differentiable.
    """
    layout = PoseLayout(pose)
    gradient = np.zeros(layout.size)
    for k, column in _columns(deformer, binding, layout, range(layout.size)):
        gradient[k] = np.vdot(cotangent, column)
    return layout.unflatten(gradient, keep=False)


def difference_jvp(deformer, binding, pose, tangent):
    """``(dq/dx) t`` by central differences, ``(n, d)``: the columns of the entries ``t`` moves, summed."""
    layout = PoseLayout(pose)
    vector = layout.check_tangent(tangent)
    out = np.zeros((binding.n_points, deformer.dim))
    for k, column in _columns(deformer, binding, layout, np.flatnonzero(vector)):
        out += vector[k] * column
    return out


# -- sequential composition ------------------------------------------------------------------------
def _forward(deformers, first, poses):
    """The bindings of a chain: ``first`` for the first deformer, each later one bound to the previous output."""
    bindings, current = [], None
    for k, (d, pose) in enumerate(zip(deformers, poses)):
        binding = first if k == 0 else d.bind(current)
        bindings.append(binding)
        current = d._deform(binding, pose)
    return bindings


def chain_vjp(deformers, first, poses, cotangent):
    """Pose gradients of ``F_K o ... o F_1`` (each pose checked), one per deformer, by the chain rule.

    ``first`` binds the points to the first deformer; later ones are bound
    to the previous output.  The cotangent goes back through each later
    deformer's ``point_vjp`` and meets each deformer's own ``vjp``.
    """
    bindings = _forward(deformers, first, poses)
    grads = [None] * len(deformers)
    for k in range(len(deformers) - 1, -1, -1):
        d, b = deformers[k], bindings[k]
        grads[k] = d._vjp(b, poses[k], cotangent)
        if k:
            cotangent = d._point_vjp(b, poses[k], cotangent)
    return grads


def chain_jvp(deformers, first, poses, tangents):
    """``(dq/dx) t`` of ``F_K o ... o F_1`` for one checked tangent per deformer (None: zero), by the chain rule."""
    bindings = _forward(deformers, first, poses)
    out = None
    for d, b, pose, tangent in zip(deformers, bindings, poses, tangents):
        if out is not None:
            out = d._point_jvp(b, pose, out)
        if tangent is not None:
            step = d._jvp(b, pose, tangent)
            out = step if out is None else out + step
    return np.zeros((first.n_points, deformers[0].dim)) if out is None else out


def chain_point_vjp(deformers, first, poses, cotangent):
    """``(dq/dp)^T c`` of ``F_K o ... o F_1``: back through every deformer's ``point_vjp``."""
    bindings = _forward(deformers, first, poses)
    for d, b, pose in zip(deformers[::-1], bindings[::-1], poses[::-1]):
        cotangent = d._point_vjp(b, pose, cotangent)
    return cotangent


def chain_point_jvp(deformers, first, poses, tangent):
    """``(dq/dp) t`` of ``F_K o ... o F_1``: forward through every deformer's ``point_jvp``."""
    bindings = _forward(deformers, first, poses)
    for d, b, pose in zip(deformers, bindings, poses):
        tangent = d._point_jvp(b, pose, tangent)
    return tangent


# -- the spatial Jacobian ----------------------------------------------------------------------------
#: Central-difference step of `point_differences`, relative to the deformer's size.
POINT_STEP = 1e-6


def deformer_size(deformer, points=None) -> float:
    """Diameter of the deformer's rest controls (or of ``points`` when the rest is not an array)."""
    rest = deformer.rest
    candidates = []
    if isinstance(rest, np.ndarray) and rest.ndim == 2 and rest.shape[0] > 1:
        candidates.append(rest)
    elif points is not None:
        candidates.append(np.asarray(points, dtype=np.float64))
    for array in candidates:
        diameter = float(np.linalg.norm(np.ptp(array, axis=0)))
        if diameter > 0:
            return diameter
    return 1.0


def point_differences(deformer, points, pose, step: float | None = None) -> np.ndarray:
    """Central-difference Jacobian ``dq/dp`` of ``deformer`` at ``points`` (bound afresh), ``(n, d, d)``.

    The probes ``x +- h e_j`` are bound and deformed in one call, with ``h``
    `POINT_STEP` times the deformer's size (`deformer_size`) unless given:
    accurate to ``O(h^2)`` where the map is smooth.
    """
    points = np.asarray(points, dtype=np.float64)
    n, dim = points.shape
    h = POINT_STEP * deformer_size(deformer, points) if step is None else float(step)
    offsets = np.concatenate([np.eye(dim), -np.eye(dim)]) * h
    probes = (points[None, :, :] + offsets[:, None, :]).reshape(-1, dim)
    values = deformer.deform(deformer.bind(probes), pose).reshape(2 * dim, n, dim)
    return np.moveaxis((values[:dim] - values[dim:]) / (2.0 * h), 0, 2)


# -- pose trees ---------------------------------------------------------------------------------------
# A pose is an array, or dicts, tuples and lists of arrays and floats; the autodiff layers
# (lattices.torch, lattices.jax) walk them by path, a tuple of keys and indices.
def tree_leaves(node, is_leaf, path=()):
    """``(path, leaf)`` of every leaf of a pose tree, in order (``is_leaf(node)`` says what a leaf is)."""
    if is_leaf(node):
        yield path, node
    elif isinstance(node, dict):
        for key, value in node.items():
            yield from tree_leaves(value, is_leaf, path + (key,))
    elif isinstance(node, (tuple, list)):
        for i, value in enumerate(node):
            yield from tree_leaves(value, is_leaf, path + (i,))


def tree_replace(node, values, path=()):
    """``node`` with the entries at the paths of ``values`` replaced by ``values[path]``."""
    if path in values:
        return values[path]
    if isinstance(node, dict):
        return {key: tree_replace(value, values, path + (key,)) for key, value in node.items()}
    if isinstance(node, (tuple, list)):
        return type(node)(tree_replace(value, values, path + (i,)) for i, value in enumerate(node))
    return node


def tree_at(node, path):
    """The entry of a pose tree at ``path``."""
    for key in path:
        node = node[key]
    return node
