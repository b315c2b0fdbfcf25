"""Several deformers over one space: composition, added or normalised displacements.

Three ways to combine deformers ``F_k = id + D_k`` whose regions overlap:

* ``"compose"`` -- ``F = F_K o ... o F_1``, each deformer acting on the
  previous one's output (bound to it; bindings are redone when an earlier
  deformer has moved).  Order-dependent.
* ``"additive"`` -- ``F(x) = x + sum_k D_k(x)``.  Commutative; overlaps add up.
* ``"normalized"`` -- ``F(x) = x + sum_k w_k(x) D_k(x) / max(1, sum_k w_k(x))``
  with a smooth influence ``w_k`` per deformer: a partition of unity where
  the influences overlap (where ``sum w >= 1``) and the plain weighted sum
  elsewhere.  The influence of a lattice with a parameter box (the
  ``local_coordinates(points)`` and ``region`` a `Parallelepiped` offers) is
  a C2 bump in its lattice parameters, ``w = prod_a S(min(s_a - lo_a, hi_a -
  s_a) / (width (hi_a - lo_a)))`` with ``S(t) = 6t^5 - 15t^4 + 10t^3``
  clamped to [0, 1]; other deformers use ``binding.inside`` (a hard switch)
  unless an ``influence`` function is given (`box_influence` is a C2 bump
  over the box of a deformer's rest controls).

A blend of linear deformers in the additive or normalised mode is itself
linear: its pose is the stacked control points of all deformers and
``binding.weights`` is ``[c_1 W_1, ..., c_K W_K]`` with the per-point
coefficients ``c_k`` (1, or the normalised influences), so direct
manipulation and the other sparse tools apply to it unchanged.

Sensitivities chain the members' products: a linear blend's ``vjp`` and
``jvp`` are ``W^T c`` and ``W t``; otherwise the added modes weight each
member's product by its coefficients (which do not depend on the pose), and
``"compose"`` runs the chain rule through the members (each later member's
``point_vjp`` carries the cotangent back to the previous one,
`lattices.sensitivities.chain_vjp`), its point products too.  The point
products of the added modes, where the coefficients vary in space, are
central differences (`lattices.analysis.jacobian`).

References
----------
.. [1] T. W. Sederberg, S. R. Parry, "Free-form deformation of solid geometric
   models", SIGGRAPH '86, 1986 (several lattices).
.. [2] S. Coquillart, "Extended free-form deformation", SIGGRAPH '90, 1990
   (lattices sharing faces).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from ..core import Binding, Deformer, LinearBinding, LinearDeformer
from ..declared import Param
from ..errors import InputError, as_array, as_positive
from ..sensitivities import (chain_jvp, chain_point_jvp, chain_point_vjp, chain_vjp, weights_product,
                             weights_transpose)

__all__ = ["Blend", "BlendBinding", "blend", "box_influence", "has_parameter_box", "lattice_influence", "MODES"]

MODES = ("compose", "additive", "normalized")


def _quintic(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def has_parameter_box(deformer) -> bool:
    """Whether ``deformer`` offers a parameter box: ``local_coordinates(points)`` and a ``(dim, 2)`` ``region``."""
    region = getattr(deformer, "region", None)
    return (callable(getattr(deformer, "local_coordinates", None)) and isinstance(region, np.ndarray)
            and region.shape == (deformer.dim, 2))


def lattice_influence(lattice, points, width: float = 0.25) -> np.ndarray:
    """The C2 bump of a lattice's parameter box: 1 inside, fading to 0 over ``width`` of each axis at its faces.

    ``lattice`` offers ``local_coordinates(points)`` and the parameter box
    ``region`` it deforms (`has_parameter_box`), as a `Parallelepiped` does.
    """
    params = lattice.local_coordinates(points)
    low, high = lattice.region[:, 0], lattice.region[:, 1]
    margin = np.minimum(params - low, high - params) / (width * (high - low))
    return np.prod(_quintic(margin), axis=1)


def box_influence(deformer, width: float = 0.25):
    """An influence function: the C2 bump of the bounding box of ``deformer``'s rest controls.

    For lattices whose region is (close to) that box -- an `Extended` box, a
    tetrahedral or Dirichlet lattice around a box -- it makes the
    ``"normalized"`` blend smooth across the seams, where the default
    ``binding.inside`` indicator switches hard.  Points the deformer does not
    influence get 0.

    Returns
    -------
    callable
        ``points (n, d) -> (n,)`` weights in [0, 1].
    """
    rest = np.asarray(deformer.rest, dtype=np.float64)
    low, high = rest.min(axis=0), rest.max(axis=0)
    span = np.maximum(high - low, 1e-300)

    def influence(points):
        points = np.asarray(points, dtype=np.float64)
        margin = np.minimum(points - low, high - points) / (width * span)
        return np.prod(_quintic(margin), axis=1) * deformer.bind(points).inside

    influence.__qualname__ = f"box_influence({type(deformer).__name__} {deformer.fingerprint}, {width})"
    return influence


class BlendBinding(Binding):
    """Binding of a non-linear `Blend`: the bindings of its deformers, kept as plain arrays.

    Arrays ``part{k}__*`` hold deformer ``k``'s binding state (its class and
    header are in ``meta["parts"]``); ``coefficient`` ``(n, K)`` holds the
    per-point factors of the displacements (additive: 1; normalised: the
    normalised influences).
    """

    def parts(self) -> list[Binding]:
        """The deformers' bindings, rebuilt from the stored arrays."""
        out = []
        for k, header in enumerate(self.meta["parts"]):
            prefix = f"part{k}__"
            state = {name[len(prefix):]: value for name, value in self.arrays.items() if name.startswith(prefix)}
            arrays = {name[6:]: v for name, v in state.items() if name.startswith("array:")}
            extra = {name: v for name, v in state.items() if name.startswith("extra:")}
            target = Binding._classes.get(header["class"], Binding)
            out.append(target._from_state(header, state["points"], state["inside"], arrays, extra))
        return out


def _as_deformers(value, name):
    """A non-empty sequence of deformers, as a tuple."""
    if isinstance(value, Deformer) or not isinstance(value, Sequence) or not value:
        raise InputError(f"`{name}` must be a non-empty sequence of deformers, got {type(value).__name__}")
    deformers = tuple(value)
    for i, d in enumerate(deformers):
        if not isinstance(d, Deformer):
            raise InputError(f"`{name}[{i}]` must be a Deformer, got {type(d).__name__}")
    return deformers


def _as_width(value, name):
    width = as_positive(value, name)
    if width > 0.5:
        raise InputError(f"`{name}` must be at most 0.5, got {value!r}")
    return width


def _as_influence(value, name):
    """Per-deformer influence callables (or None entries), as a tuple; the count is checked by `Blend`."""
    if isinstance(value, str) or not isinstance(value, Sequence) or \
            any(f is not None and not callable(f) for f in value):
        raise InputError(f"`{name}` must be a sequence of callables or None, got {value!r}")
    return tuple(value)


class Blend(Deformer):
    """Deformers combined over one space (see the module notes for the modes).

    Parameters
    ----------
    deformers : sequence of Deformer
        At least one, all of the same dimension.
    mode : {"compose", "additive", "normalized"}
        Sequential composition (first deformer first), sum of displacements,
        or displacements weighted by influence and normalised where the
        influences overlap.
    width : float
        Fade width of a lattice's influence, as a fraction of each axis
        (``"normalized"`` only); in (0, 0.5].
    influence : sequence of callables, optional
        Per deformer, ``points (n, d) -> (n,)`` weights in [0, 1] replacing
        the default influence (``None`` entries keep the default).  A rig
        file holds data only, so a blend with influence functions cannot be
        saved in one (`lattices.rig` refuses it, naming the function).

    Notes
    -----
    The pose is the stacked control points ``(K_1 + ... + K_m, d)`` when
    every deformer's rest is a control-point array, else the tuple of the
    deformers' poses.  `Blend.split` separates a stacked pose.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> left = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    >>> right = lattices.Parallelepiped([0.5, 0, 0], np.eye(3), shape=3)
    >>> both = lattices.blend([left, right], mode="normalized")
    >>> points = np.array([[0.75, 0.5, 0.5], [0.4, 0.5, 0.5]])
    >>> b = both.bind(points)
    >>> both.deform(b, both.rest + [0.0, 0.0, 0.1]).round(6).tolist()    # both lattices lifted
    [[0.75, 0.5, 0.6], [0.4, 0.5, 0.6]]
    """

    parameters = (
        Param("deformers", "deformers", check=_as_deformers),
        Param("mode", "choice", "normalized", choices=MODES),
        Param("width", "fraction", 0.25, check=_as_width),
        Param("influence", "sequence", None, check=_as_influence),
    )

    def __init__(self, deformers, mode: str = "normalized", width: float = 0.25, influence=None):
        dims = {d.dim for d in deformers}
        if len(dims) != 1:
            raise InputError(f"`deformers` must share one dimension, got {sorted(dims)}")
        self.dim = dims.pop()
        self.mode = mode
        self.width = width
        influence = (None,) * len(deformers) if influence is None else influence
        if len(influence) != len(deformers):
            raise InputError(f"`influence` must hold {len(deformers)} callables or None, got {len(influence)}")
        self.deformers = deformers
        self.influence_functions = tuple(influence)
        rests = [d.rest for d in deformers]
        self.stacked = all(isinstance(r, np.ndarray) and r.ndim == 2 and r.shape[1] == self.dim for r in rests)
        if self.stacked:
            self._sizes = np.cumsum([0] + [r.shape[0] for r in rests])
            rest = np.concatenate(rests)
            rest.flags.writeable = False
            self._rest = rest
        else:
            self._rest = tuple(rests)
        self.linear = self.mode != "compose" and all(isinstance(d, LinearDeformer) for d in deformers)

    @property
    def rest(self):
        """The deformers' rest poses: stacked control points, or a tuple."""
        return self._rest

    @property
    def n_controls(self) -> int:
        """Total number of control points (stacked poses only)."""
        if not self.stacked:
            raise InputError("this blend's pose is a tuple of poses; it has no control-point count")
        return int(self._sizes[-1])

    @property
    def control_edges(self) -> np.ndarray | None:
        """The control nets of all deformers, indices into the stacked pose."""
        if not self.stacked:
            return None
        edges = [np.asarray(d.control_edges) + self._sizes[k] for k, d in enumerate(self.deformers)
                 if getattr(d, "control_edges", None) is not None]
        return np.concatenate(edges) if edges else None

    def _identity(self):
        # A linear blend's binding merges its parts' weights, made under their fingerprints, which
        # can cover more than their arguments (a cage's tetrahedral solution): they enter the blend's.
        return {**super()._identity(), "parts": [d.fingerprint for d in self.deformers]}

    def split(self, pose) -> tuple:
        """One pose per deformer from a blend pose."""
        if self.stacked:
            return tuple(pose[self._sizes[k]:self._sizes[k + 1]] for k in range(len(self.deformers)))
        return tuple(pose)

    def check_pose(self, pose):
        if self.stacked:
            pose = as_array(pose, "pose", shape=self._rest.shape)
            for d, part in zip(self.deformers, self.split(pose)):
                d.check_pose(part)
            return pose
        if not isinstance(pose, Sequence) or isinstance(pose, str) or len(pose) != len(self.deformers):
            raise InputError(f"`pose` must be a sequence of {len(self.deformers)} poses, got {type(pose).__name__}")
        return tuple(d.check_pose(p) for d, p in zip(self.deformers, pose))

    def influence(self, points, bindings=None) -> np.ndarray:
        """Influence ``w_k`` of every deformer at ``points``, ``(n, K)`` in [0, 1]."""
        points = np.asarray(points, dtype=np.float64)
        columns = []
        for k, d in enumerate(self.deformers):
            own = self.influence_functions[k]
            if own is not None:
                w = as_array(own(points), f"influence[{k}](points)", shape=(points.shape[0],))
            elif has_parameter_box(d):
                w = lattice_influence(d, points, self.width)
            else:
                inside = (bindings[k] if bindings is not None else d.bind(points)).inside
                w = inside.astype(np.float64)
            columns.append(w)
        return np.stack(columns, axis=1)

    def coefficients(self, points, bindings=None) -> np.ndarray:
        """Per-point factors ``c_k`` of the displacements, ``(n, K)``: 1 (additive) or ``w_k / max(1, sum w)``."""
        if self.mode == "additive":
            return np.ones((len(points), len(self.deformers)))
        weights = self.influence(points, bindings)
        return weights / np.maximum(1.0, weights.sum(axis=1, keepdims=True))

    def boundary_samples(self, count: int = 256, seed: int = 0):
        """The seams: boundary samples of every deformer (see `lattices.analysis.boundary_samples`)."""
        from .continuity import NoBoundary, boundary_samples

        points, normals = [], []
        for k, d in enumerate(self.deformers):
            try:
                p, n = boundary_samples(d, max(1, count // len(self.deformers)), seed + k)
            except NoBoundary:
                continue
            points.append(p)
            normals.append(n)
        if not points:
            raise NoBoundary("no deformer of the blend has a region boundary")
        return np.concatenate(points), np.concatenate(normals)

    def _bind(self, points):
        bindings = [d.bind(points) for d in self.deformers]
        inside = np.any([b.inside for b in bindings], axis=0)
        if self.mode == "compose":
            coefficient = np.ones((len(points), len(bindings)))
        else:
            coefficient = self.coefficients(points, bindings)
        if self.linear:
            blocks = [sp.diags(coefficient[:, k]) @ b.weights for k, b in enumerate(bindings)]
            weights = sp.hstack(blocks, format="csr")
            weights.eliminate_zeros()
            inside = inside & (coefficient.max(axis=1) > 0) if self.mode == "normalized" else inside
            return LinearBinding(type(self).__name__, self.fingerprint, points, inside, self.n_controls, weights)
        arrays, headers = {"coefficient": coefficient}, []
        for k, b in enumerate(bindings):
            headers.append({"class": type(b).__name__, "kind": b.kind, "fingerprint": b.fingerprint,
                            "meta": dict(b.meta)})
            arrays.update({f"part{k}__{name}": value for name, value in b._state().items()})
        return BlendBinding(type(self).__name__, self.fingerprint, points, inside, arrays, {"parts": headers})

    def _deform(self, binding, pose):
        points = binding.points
        if self.linear:
            return points + binding.weights @ (pose - self._rest)
        poses, parts = self.split(pose), binding.parts()
        if self.mode == "compose":
            current = points
            for d, b, p in zip(self.deformers, parts, poses):
                if current is not points:
                    b = d.bind(current)           # bound to the previous deformer's output
                moved = d.deform(b, p)
                current = points if current is points and np.array_equal(moved, points) else moved
            return np.array(current, copy=True)
        out = points.copy()
        for k, (d, b, p) in enumerate(zip(self.deformers, parts, poses)):
            out += binding.coefficient[:, k:k + 1] * (d.deform(b, p) - points)
        return out


    # -- sensitivities (see the module notes) ----------------------------------------------
    def _part_poses(self, pose) -> list:
        return [d.check_pose(p) for d, p in zip(self.deformers, self.split(pose))]

    def _join(self, parts):
        """One blend-shaped value from one per deformer (stacked arrays, or a tuple)."""
        return np.concatenate(parts) if self.stacked else tuple(parts)

    def _vjp(self, binding, pose, cotangent):
        if self.linear:
            return weights_transpose(self, binding, cotangent)
        poses, parts = self._part_poses(pose), binding.parts()
        if self.mode == "compose":
            return self._join(chain_vjp(self.deformers, parts[0], poses, cotangent))
        coefficient = binding.coefficient
        return self._join([d._vjp(b, p, coefficient[:, k:k + 1] * cotangent)
                           for k, (d, b, p) in enumerate(zip(self.deformers, parts, poses))])

    def _jvp(self, binding, pose, tangent):
        if self.linear:
            return weights_product(self, binding, tangent)
        poses, parts, tangents = self._part_poses(pose), binding.parts(), self.split(tangent)
        if self.mode == "compose":
            return chain_jvp(self.deformers, parts[0], poses, tangents)
        out = np.zeros((binding.n_points, self.dim))
        for k, (d, b, p, t) in enumerate(zip(self.deformers, parts, poses, tangents)):
            out += binding.coefficient[:, k:k + 1] * d._jvp(b, p, t)
        return out

    def _point_vjp(self, binding, pose, cotangent):
        if self.mode != "compose":
            return super()._point_vjp(binding, pose, cotangent)
        return chain_point_vjp(self.deformers, binding.parts()[0], self._part_poses(pose), cotangent)

    def _point_jvp(self, binding, pose, tangent):
        if self.mode != "compose":
            return super()._point_jvp(binding, pose, tangent)
        return chain_point_jvp(self.deformers, binding.parts()[0], self._part_poses(pose), tangent)


def blend(deformers, mode: str = "normalized", width: float = 0.25, influence=None) -> Blend:
    """Combine overlapping deformers: ``"compose"``, ``"additive"`` or ``"normalized"`` (see `Blend`).

    Examples
    --------
    >>> import numpy as np, lattices
    >>> a = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=2)
    >>> b = lattices.Parallelepiped([0.5, 0, 0], np.eye(3), shape=2)
    >>> added = lattices.blend([a, b], mode="additive")
    >>> added([[0.75, 0.5, 0.5]], added.rest + [0.0, 0.0, 0.1]).round(6).tolist()   # counted twice
    [[0.75, 0.5, 0.7]]
    """
    return Blend(deformers, mode, width, influence)
