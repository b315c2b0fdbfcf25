"""Linear blend skinning: points follow a skeleton of bones by blended rigid transforms.

Each bone ``i`` is a segment ``[a_i, b_i]`` of the rest skeleton.  Binding
gives every point weights ``w_i`` (a partition of unity) from its distances
``d_i`` to the bone segments; deformation blends the bones' transforms::

    P' = sum_i w_i (A_i P + t_i)

with ``[A_i | t_i]`` the ``(3, 4)`` transform of bone ``i`` (the pose).  The
blend of rotations is not a rotation: near a bent joint the skin shrinks
(the *collapsing elbow*), which the applications compare against wires and
wraps.

References
----------
.. [1] N. Magnenat-Thalmann, R. Laperriere, D. Thalmann, "Joint-dependent
   local deformations for hand animation and object grasping", Graphics
   Interface '88, 26-33, 1988.
.. [2] J. P. Lewis, M. Cordner, N. Fong, "Pose space deformation",
   SIGGRAPH 2000, 165-172 (the collapsing-elbow and candy-wrapper defects).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..core import Deformer
from ..declared import Param
from ..errors import DegenerateError, InputError, as_array, as_count, as_points, as_positive

__all__ = ["LinearBlendSkinning", "chain_transforms"]

#: Distances below this fraction of the skeleton's size count as on the bone.
ON_BONE = 1e-9


def _bones(value, name: str) -> np.ndarray:
    """``(b, 2, 3)`` bone segments, at least one, each of positive length."""
    bones = as_array(value, name, shape=(None, 2, 3))
    if bones.shape[0] == 0:
        raise InputError(f"`{name}` must hold at least one bone, got none")
    lengths = np.linalg.norm(bones[:, 1] - bones[:, 0], axis=1)
    if (lengths <= 0.0).any():
        raise DegenerateError(f"`{name}[{int(np.argmin(lengths))}]` has zero length")
    return bones


def _positive_count(value, name: str) -> int:
    return as_count(value, name, 1)


def _segment_distances(points, starts, ends):
    """``(n, b)`` distances of every point to every segment ``[starts_i, ends_i]``."""
    axis = ends - starts
    length2 = np.einsum("ij,ij->i", axis, axis)
    offset = points[:, None, :] - starts[None, :, :]
    t = np.clip(np.einsum("nij,ij->ni", offset, axis) / length2, 0.0, 1.0)
    return np.linalg.norm(offset - t[:, :, None] * axis[None, :, :], axis=2)


class LinearBlendSkinning(Deformer):
    """Linear blend skinning of points to a skeleton of bone segments.

    Weights are inverse-distance weights to the bone segments,
    ``w_i = d_i^-p / sum_j d_j^-p`` over the ``bones_per_point`` nearest
    bones (``p = exponent``; a point on a bone gets that bone alone), so every
    point is bound and the weights sum to 1.  A larger ``exponent`` gives a
    sharper joint (``inf`` would be rigid skinning); the heuristic weighting
    is our choice, since skinning weights are painted by hand in practice.

    Parameters
    ----------
    bones : (b, 2, 3) float
        Rest bone segments ``[a_i, b_i]`` (each of positive length).
    exponent : float
        The inverse-distance exponent ``p > 0``.
    bones_per_point : int
        How many of the nearest bones move each point, at least 1 (1 is
        rigid skinning).  A skeleton of fewer bones uses them all: the count
        is clamped to ``b``, so the default works with one bone.

    Notes
    -----
    The pose is ``(b, 3, 4)``: bone ``i``'s transform ``[A_i | t_i]`` acting
    on rest positions (``rest`` is ``b`` identities).  `chain_transforms`
    makes the pose of a joint chain from joint rotations.  The deformation
    is linear in the pose, ``P' = P + sum_i w_i ((A_i - I) P + t_i)``; a
    binding stores the sparse weights ``(n, b)``.  It is not a
    `lattices.LinearDeformer`: its pose is one ``(3, 4)`` transform per bone,
    not an ``(n_controls, dim)`` array of control points, so
    ``P + W @ (pose - rest)`` has no matrix form in that layout.

    References
    ----------
    .. [1] N. Magnenat-Thalmann, R. Laperriere, D. Thalmann, Graphics
       Interface '88, 26-33, 1988.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> skin = lattices.LinearBlendSkinning([[[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [2, 0, 0]]])
    >>> pose = skin.rest.copy()
    >>> pose[1, :, 3] = [0.0, 1.0, 0.0]                  # lift the second bone
    >>> skin([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0], [2.0, 0.0, 0.0]], pose).round(3).tolist()
    [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 1.0, 0.0]]
    """

    parameters = (
        Param("bones", "points", check=_bones, doc="the rest bone segments, (b, 2, 3)"),
        Param("exponent", "scalar", 4.0, check=as_positive, formerly=("power",),
              doc="the inverse-distance exponent p of the skinning weights"),
        Param("bones_per_point", "count", 2, check=_positive_count,
              formerly=("influences",), doc="how many of the nearest bones move each point (clamped to b)"),
    )

    def __init__(self, bones, exponent: float = 4.0, bones_per_point: int = 2):
        bones = np.array(bones)
        bones.flags.writeable = False
        self.bones = bones
        self.exponent = exponent
        self.bones_per_point = bones_per_point
        # The bones that move each point: `bones_per_point`, or every bone of a smaller skeleton.
        self._nearest = min(bones_per_point, bones.shape[0])
        lengths = np.linalg.norm(bones[:, 1] - bones[:, 0], axis=1)
        self._size = float(np.linalg.norm(np.ptp(bones.reshape(-1, 3), axis=0))) or float(lengths.max())
        rest = np.tile(np.eye(3, 4), (bones.shape[0], 1, 1))
        rest.flags.writeable = False
        self._rest = rest

    @property
    def rest(self) -> np.ndarray:
        """``(b, 3, 4)`` identity transforms."""
        return self._rest

    @property
    def n_bones(self) -> int:
        """Number of bones ``b``."""
        return self.bones.shape[0]

    def picture_net(self, pose=None) -> dict:
        """The bones at ``pose`` as line segments (for `lattices.viz`)."""
        pose = self.rest if pose is None else self.check_pose(pose)
        ends = np.einsum("bij,bkj->bki", pose[:, :, :3], self.bones) + pose[:, None, :, 3]
        return {"points": ends.reshape(-1, 3), "edges": np.arange(2 * self.n_bones).reshape(-1, 2), "curves": []}

    def weights(self, points) -> sp.csr_matrix:
        """``(n, b)`` sparse skinning weights of ``points`` (rows sum to 1)."""
        points = as_points(points, "points", dim=3)
        distance = _segment_distances(points, self.bones[:, 0], self.bones[:, 1])
        nearest = np.argsort(distance, axis=1, kind="stable")[:, :self._nearest]
        near = np.take_along_axis(distance, nearest, axis=1)
        on = near[:, 0] <= ON_BONE * self._size
        # d^-p relative to the nearest distance: no overflow, nearest weight 1 before normalising.
        ratio = near[:, :1] / np.maximum(near, ON_BONE * self._size)
        values = np.where(on[:, None], 0.0, ratio ** self.exponent)
        values[on, 0] = 1.0
        values /= values.sum(axis=1, keepdims=True)
        rows = np.repeat(np.arange(points.shape[0]), self._nearest)
        return sp.csr_matrix((values.ravel(), (rows, nearest.ravel())), shape=(points.shape[0], self.n_bones))

    def _bind(self, points):
        weights = self.weights(points).tocoo()
        return self._binding(points, np.ones(points.shape[0], dtype=bool),
                             arrays={"row": weights.row.astype(np.int64), "bone": weights.col.astype(np.int64),
                                     "weight": weights.data})

    def _deform(self, binding, pose):
        points = binding.points
        row, bone, weight = binding.arrays["row"], binding.arrays["bone"], binding.arrays["weight"]
        moved = np.einsum("kij,kj->ki", pose[bone, :, :3], points[row]) + pose[bone, :, 3]
        out = np.zeros_like(points)
        np.add.at(out, row, weight[:, None] * moved)
        return out


def chain_transforms(joints, rotations) -> np.ndarray:
    """The bone transforms of a joint chain turned at its joints (forward kinematics).

    Bone ``i`` runs from ``joints[i]`` to ``joints[i + 1]`` and turns by
    ``rotations[i]`` about ``joints[i]``, after its parent's turn:
    ``T_i = T_{i-1} o Rot(joints[i], rotations[i])``.

    Parameters
    ----------
    joints : (b + 1, 3) float
        The rest chain.
    rotations : (b, 3, 3) float
        Local rotation matrices, one per bone (about its first joint).

    Returns
    -------
    (b, 3, 4) float
        A `LinearBlendSkinning` pose for the bones ``[joints[i], joints[i + 1]]``.

    Examples
    --------
    >>> import numpy as np
    >>> quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    >>> T = chain_transforms([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [np.eye(3), quarter])
    >>> (T[1, :, :3] @ [2.0, 0.0, 0.0] + T[1, :, 3]).round(12).tolist()   # the tip turns about joint 1
    [1.0, 1.0, 0.0]
    """
    joints = as_array(joints, "joints", shape=(None, 3))
    rotations = as_array(rotations, "rotations", shape=(joints.shape[0] - 1, 3, 3))
    if rotations.shape[0] == 0:
        raise InputError("`joints` must hold at least two joints (one bone)")
    out = np.empty((rotations.shape[0], 3, 4))
    linear, offset = np.eye(3), np.zeros(3)
    for i, turn in enumerate(rotations):
        # Rot about joint i: x -> R (x - j) + j; composed after the parent's transform.
        local_offset = joints[i] - turn @ joints[i]
        linear, offset = linear @ turn, linear @ local_offset + offset
        out[i, :, :3], out[i, :, 3] = linear, offset
    return out
