"""Continuity of a deformation across its region boundary: position and derivative jumps.

A deformer that leaves space unchanged outside its region (lattice faces, the
radius of an axial, wire or wrap deformer, the hull of a tetrahedral lattice)
is continuous there only if its displacement ``D = F - id`` vanishes on the
boundary, and ``C^k`` only if its first ``k`` derivatives do too.  For a
Bernstein lattice with identity outside, across the face ``s = 0`` (the
derivatives of the Bernstein basis at the ends of its interval, Sederberg &
Parry 1986)::

    jump_0(t, u) = sum_jk (P_0jk - P°_0jk) B_j(t) B_k(u)
    jump_1(t, u) = l sum_jk [(P_1jk - P_0jk) - (P°_1jk - P°_0jk)] B_j(t) B_k(u)

so ``C^k`` holds iff layers ``0..k`` are unmoved (`freeze_boundary`).

`boundary_samples` samples the boundary with outward unit normals (from the
deformer's own ``boundary_samples(count, seed)`` where it has one: exactly on
the faces of a `Parallelepiped`, the seams of a blend; by bisection on
``binding.inside`` along rays for every other deformer).  `jumps` measures, at such samples, from
one-sided quadratic extrapolation of ``D`` at ``y +- j h nu`` (``j = 1, 2, 3``)::

    e0 = |D(y+) - D(y-)| / L          (position jump)
    e1 = |dD/dnu(y+) - dD/dnu(y-)|    (derivative jump; for a C0 map the whole
                                       Jacobian jump is rank one, a nu^T)
    e2 = |d2D/dnu2(y+) - d2D/dnu2(y-)| L

with ``L`` the lattice size; smooth across the boundary means ``e0 = O(h^3)``,
``e1 = O(h^2)``, ``e2 = O(h)``, a jump means O(1).

References
----------
.. [1] T. W. Sederberg, S. R. Parry, "Free-form deformation of solid geometric
   models", SIGGRAPH '86, 1986 (continuity across lattice boundaries).
.. [2] J. Gain, D. Bechmann, "A survey of spatial deformation from a
   user-centered perspective", ACM TOG 27(4), 2008.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..core import LinearDeformer
from ..errors import InputError, as_array, as_count, as_positive
from ._common import check_deformer, size

__all__ = ["boundary_samples", "jumps", "Jumps", "boundary_continuity", "freeze_boundary", "NoBoundary"]

#: One-sided step of `jumps`, relative to the lattice size.
STEP = 1e-4
#: Bisection steps of the ray search for a boundary (the bracket starts 4 diameters long).
BISECTIONS = 36
#: Boundary samples kept per deformer fingerprint (the ray search binds many points).
_CACHE: dict = {}
CACHE_SIZE = 16
#: Basis derivative values below this fraction of the largest count as zero in `freeze_boundary`.
ZERO_BASIS = 1e-7


class NoBoundary(InputError):
    """The deformer has no region boundary to measure (it influences all of space, or nothing was found)."""


@dataclass(frozen=True)
class Jumps:
    """Jumps of the displacement across boundary samples (see `jumps`).

    Attributes
    ----------
    points, normals : (m, d) float
        The samples and their outward unit normals.
    e0, e1, e2 : (m,) float
        Position jump over the lattice size, normal-derivative jump, and
        second-derivative jump times the lattice size.
    """

    points: np.ndarray
    normals: np.ndarray
    e0: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    def summary(self) -> dict:
        """``{"e0_max", "e0_rms", "e1_max", ...}`` over the samples, and ``"samples"``."""
        out = {"samples": int(self.e0.size)}
        for name in ("e0", "e1", "e2"):
            values = getattr(self, name)
            out[f"{name}_max"] = float(values.max())
            out[f"{name}_rms"] = float(np.sqrt(np.mean(values ** 2)))
        return out


def boundary_samples(deformer, count: int = 256, seed: int = 0, extent=None) -> tuple[np.ndarray, np.ndarray]:
    """Points on the boundary of the region a deformer influences, with outward unit normals.

    Parameters
    ----------
    deformer : Deformer
        A deformer with a ``boundary_samples(count, seed)`` method supplies
        its own (`Parallelepiped.boundary_samples`: the faces of its region;
        a blend: the seams of its parts); any other is probed along random
        rays from inside points to far points, bisecting on
        ``binding.inside``, with the normal from two neighbouring parallel
        rays.
    count : int
        About how many samples.
    seed : int
        Seed of the random sample positions.
    extent : (k, d) float, optional
        Points whose bounding box (padded by half its diameter) the ray search
        explores; default the rest controls.

    Returns
    -------
    points : (m, d) float
    normals : (m, d) float

    Raises
    ------
    NoBoundary
        If no boundary is found (the deformer influences all of space).
    """
    check_deformer(deformer)
    count = as_count(count, "count", 1)
    rng = np.random.default_rng(seed)
    own = getattr(deformer, "boundary_samples", None)
    if callable(own):
        return own(count, seed)
    key = (deformer.fingerprint, count, seed, None if extent is None else np.asarray(extent, float).tobytes())
    if key not in _CACHE:
        if len(_CACHE) >= CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = _rays(deformer, count, rng, extent)
    points, normals = _CACHE[key]
    return points.copy(), normals.copy()


def _inside(deformer, points):
    return np.asarray(deformer.bind(points).inside, dtype=bool)


def _bisect(deformer, starts, ends, low=None, high=None, steps=BISECTIONS):
    low = np.zeros(len(starts)) if low is None else low
    high = np.ones(len(starts)) if high is None else high
    for _ in range(steps):
        mid = 0.5 * (low + high)
        inside = _inside(deformer, starts + mid[:, None] * (ends - starts))
        low = np.where(inside, mid, low)
        high = np.where(inside, high, mid)
    return starts + high[:, None] * (ends - starts)


def _rays(deformer, count, rng, extent):
    rest = deformer.rest if extent is None else as_array(extent, "extent")
    if not (isinstance(rest, np.ndarray) and rest.ndim == 2):
        raise NoBoundary(f"{type(deformer).__name__}: give `extent` (points to search around); its rest is not points")
    dim = rest.shape[1]
    low, high = rest.min(axis=0), rest.max(axis=0)
    diameter = max(float(np.linalg.norm(high - low)), 1e-12)
    low, high = low - 0.5 * diameter, high + 0.5 * diameter
    # Starts: inside points near the controls (thin regions: tubes round a curve) and in the box.
    near = rest[rng.integers(0, rest.shape[0], 4 * count)] + rng.normal(0.0, 0.02 * diameter, (4 * count, dim))
    candidates = np.concatenate([near, low + rng.random((32 * count, dim)) * (high - low)])
    inside = candidates[_inside(deformer, candidates)]
    starts = inside[rng.permutation(inside.shape[0])[:count]]
    if starts.shape[0] == 0:
        raise NoBoundary(f"{type(deformer).__name__} influences no point near its controls")
    directions = rng.normal(size=starts.shape)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    ends = starts + 4.0 * diameter * directions
    keep = ~_inside(deformer, ends)
    starts, directions, ends = starts[keep], directions[keep], ends[keep]
    if starts.shape[0] == 0:
        raise NoBoundary(f"{type(deformer).__name__} influences all of space: no ray leaves its region")
    found = _bisect(deformer, starts, ends)
    # Two (in 2-D one) neighbouring parallel rays give the tangent plane.
    spacing = 1e-3 * diameter
    helper = np.where(np.abs(directions[:, :1]) < 0.9, np.eye(dim)[0], np.eye(dim)[1])
    first = helper - np.sum(helper * directions, axis=1, keepdims=True) * directions
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    tangents = [first]
    if dim == 3:
        tangents.append(np.cross(directions, first))
    # The neighbours cross near the same ray parameter: bisect in a short bracket around it.
    t_found = np.linalg.norm(found - starts, axis=1) / np.linalg.norm(ends - starts, axis=1)
    width = 20 * spacing / (4.0 * diameter)
    low, high = np.clip(t_found - width, 0.0, 1.0), np.clip(t_found + width, 0.0, 1.0)
    near = []
    for t in tangents:
        a, b = starts + spacing * t, ends + spacing * t
        bracketed = (_inside(deformer, a + low[:, None] * (b - a))
                     & ~_inside(deformer, a + high[:, None] * (b - a)))
        lo, hi = np.where(bracketed, low, 0.0), np.where(bracketed, high, 1.0)
        steps = BISECTIONS - int(np.log2(1.0 / max(2 * width, 1e-12)))
        near.append(_bisect(deformer, a, b, lo, hi, max(steps, 8)) - found)
    if dim == 3:
        normals = np.cross(near[0], near[1])
    else:
        normals = np.stack([near[0][:, 1], -near[0][:, 0]], axis=1)
    length = np.linalg.norm(normals, axis=1)
    local = np.all([np.linalg.norm(v, axis=1) < 10 * spacing for v in near], axis=0) & (length > 0)
    normals = normals[local] / length[local, None]
    normals *= np.sign(np.sum(normals * directions[local], axis=1))[:, None]
    if not local.any():
        raise NoBoundary(f"{type(deformer).__name__}: the boundary found is too irregular to take normals")
    return found[local], normals


def jumps(deformer, pose, points, normals, step: float | None = None) -> Jumps:
    """Jumps of the displacement and its first two normal derivatives across a surface.

    Parameters
    ----------
    deformer : Deformer
    pose : optional
        Default: ``deformer.pose``.
    points : (m, d) float
        Points on the surface (a region boundary, a cell face, a seam).
    normals : (m, d) float
        Unit normals there (``+`` side is "outside").
    step : float, optional
        One-sided step ``h`` (default ``1e-4`` times the lattice size ``L``).

    Returns
    -------
    Jumps
        ``e0 = |D+ - D-| / L``, ``e1 = |D'+ - D'-|``, ``e2 = |D''+ - D''-| L``,
        each side from the quadratic through ``D(y +- j h nu)``, ``j = 1, 2, 3``.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    >>> pose = lat.rest.copy()
    >>> pose[:9, 0] -= 0.1                         # move the whole face layer s = 0
    >>> face = jumps(lat, pose, [[0.0, 0.5, 0.5]], [[-1.0, 0.0, 0.0]])
    >>> round(float(face.e0[0] * np.sqrt(3)), 6)   # the jump is 0.1; L is the diagonal
    0.1
    """
    check_deformer(deformer)
    pose = deformer.pose if pose is None else pose
    points = as_array(points, "points")
    if points.ndim != 2:
        raise InputError(f"`points` must have shape (m, d), got shape {points.shape}")
    normals = as_array(normals, "normals", shape=points.shape)
    length = np.linalg.norm(normals, axis=1)
    if np.any(length == 0):
        raise InputError("`normals` must be non-zero")
    normals = normals / length[:, None]
    scale = size(deformer, points)
    h = STEP * scale if step is None else as_positive(step, "step")
    offsets = np.array([1.0, 2.0, 3.0, -1.0, -2.0, -3.0]) * h
    probes = (points[None] + offsets[:, None, None] * normals[None]).reshape(-1, points.shape[1])
    moved = deformer.deform(deformer.bind(probes), pose)
    disp = (moved - probes).reshape(6, *points.shape)
    out, inn = disp[:3], disp[3:]
    value = [3, -3, 1]
    slope = np.array([-2.5, 4.0, -1.5]) / h
    curvature = np.array([1.0, -2.0, 1.0]) / (h * h)

    def side(values, sign):
        def combine(c):
            return np.einsum("j,jmd->md", c, values)
        return combine(np.array(value, float)), sign * combine(slope), combine(curvature)

    v_out, d_out, c_out = side(out, 1.0)
    v_in, d_in, c_in = side(inn, -1.0)
    e0 = np.linalg.norm(v_out - v_in, axis=1) / scale
    e1 = np.linalg.norm(d_out - d_in, axis=1)
    e2 = np.linalg.norm(c_out - c_in, axis=1) * scale
    return Jumps(points, normals, e0, e1, e2)


def boundary_continuity(deformer, pose=None, count: int = 256, step: float | None = None, seed: int = 0,
                        extent=None) -> Jumps:
    """`jumps` at `boundary_samples` of the deformer's region: the seam of its boundary.

    Raises
    ------
    NoBoundary
        If the deformer has no region boundary.
    """
    points, normals = boundary_samples(deformer, count, seed, extent)
    return jumps(deformer, pose, points, normals, step)


def freeze_boundary(lattice, k: int = 0) -> np.ndarray:
    """Which control points must stay at rest for a ``C^k`` join at the region boundary.

    For a tensor lattice with identity outside (one with an
    ``axis_basis(axis, x, derivative)`` method, a `region` and a control
    grid, as `Parallelepiped`): the control layers whose basis function (or
    one of its first ``k`` derivatives) is non-zero on a face of the region,
    on every axis -- layers ``0..k`` and ``l-k..l`` for Bernstein and
    clamped B-splines (Sederberg & Parry 1986), and the ``p`` layers overlapping
    each face for uniform B-splines of degree ``p`` (which then join
    ``C^{p-1}``; ``k >= p`` freezes one more).  Derived from the basis
    values on the faces, so it holds for any basis and degree.

    For any other linear deformer only ``k = 0`` is available: the controls
    with non-zero weight at boundary samples (`boundary_samples`).

    Parameters
    ----------
    lattice : LinearDeformer
    k : int
        Continuity order wanted, ``>= 0``.

    Returns
    -------
    (K,) bool
        True for controls to keep at rest (in the order of ``lattice.rest``).

    Examples
    --------
    >>> import numpy as np, lattices
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=(5, 5, 5))
    >>> int(freeze_boundary(lat, 0).sum()), int((~freeze_boundary(lat, 1)).sum())
    (98, 1)
    """
    k = as_count(k, "k")
    if not isinstance(lattice, LinearDeformer):
        raise InputError(f"`lattice` must be a linear deformer, got {type(lattice).__name__}")
    axis_basis = getattr(lattice, "axis_basis", None)
    if callable(axis_basis) and lattice.grid_shape is not None:
        shape = lattice.grid_shape
        mask = np.zeros(shape, dtype=bool)
        for axis in range(len(shape)):
            low, high = lattice.region[axis]
            delta = 1e-9 * (high - low)
            layers = np.zeros(shape[axis], dtype=bool)
            for x in (low + delta, high - delta):
                for r in range(k + 1):
                    start, values = axis_basis(axis, np.array([x]), r)
                    values = np.abs(values[0])
                    big = values > ZERO_BASIS * max(values.max(), 1e-300)
                    layers[int(start[0]) + np.flatnonzero(big)] = True
            index = [slice(None)] * len(shape)
            index[axis] = layers
            mask[tuple(index)] = True
        return mask.ravel()
    if k != 0:
        raise InputError(f"`k` > 0 needs a tensor lattice (one with `axis_basis`, as Parallelepiped); "
                         f"{type(lattice).__name__} supports k = 0 only")
    points, normals = boundary_samples(lattice)
    inner = points - 1e-9 * size(lattice) * normals
    weights = abs(sp.csr_matrix(lattice.bind(inner).weights, copy=True))    # a copy scipy may tidy in place
    weights.sum_duplicates()
    largest = np.asarray(weights.max(axis=1).todense()).ravel()
    rows = np.repeat(np.arange(weights.shape[0]), np.diff(weights.indptr))
    keep = weights.data > ZERO_BASIS * largest[rows]
    mask = np.zeros(weights.shape[1], dtype=bool)
    mask[weights.indices[keep]] = True
    return mask
