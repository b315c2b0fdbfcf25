"""Axial deformations (Lazarus, Coquillart & Jancene 1994) and the de Casteljau FFD.

`AxialDeformer` binds every point to its closest point on an axis curve and
to its coordinates in the rotation-minimising frame there, then rebuilds the
point from the same coordinates in the frame of the moved axis::

    bind:    t_P = argmin_t |P - A(t)|,   (x, y, z) = ((P - A).N, (P - A).B, (P - A).T)
    deform:  P' = A'(t_P) + sc(t_P) [(x cos phi - y sin phi) N' + (x sin phi + y cos phi) B'] + z T'
    output:  P + w(|P - A(t_P)|) (P' - P)

`DeCasteljauFFD` is the generalised de Casteljau FFD of Chang & Rockwood
(1994): the linear interpolations of de Casteljau's algorithm on a Bezier
spine become affine maps of the cross-section, so every cross-section of the
object is mapped affinely.

References
----------
.. [1] F. Lazarus, S. Coquillart, P. Jancene, "Axial deformations: an
   intuitive deformation technique", Computer-Aided Design 26(8):607-613, 1994.
.. [2] Y.-K. Chang, A. P. Rockwood, "A generalized de Casteljau approach to
   3D free-form deformation", SIGGRAPH '94, 257-260, 1994.
.. [3] W. Wang, B. Juttler, D. Zheng, Y. Liu, "Computation of rotation
   minimizing frames", ACM Transactions on Graphics 27(1), 2008.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.sparse as sp

from ..core import Deformer, LinearDeformer, as_point_source, chunks
from ..declared import Param
from ..errors import DegenerateError, InputError, as_array, as_count, as_points, as_positive
from ..geometry.bases import bernstein
from ..geometry.falloff import FALLOFFS, check_falloff, falloff_weights
from ..glossary import DEFAULT_CURVE_CONTROLS
from .._kernels import curves as kernels
from .._kernels.curves import axial_pose, frame_coordinates
from ..geometry.curves import Curve, RotationMinimisingFrames, _twist_function, principal_axis_curve
from ..threads import thread_map

__all__ = ["AxialDeformer", "DeCasteljauFFD"]

INITIAL_FRAMES = ("fit", "minimal")
READINGS = ("segments", "frames")
OUTSIDE = ("extrapolate", "tangent")
#: Centred control points whose second singular value is below this fraction of
#: the first are collinear: a rotation about their line cannot be fitted.
COLLINEAR = 1e-9
#: The highest spine degree of a de Casteljau FFD (its Bernstein weights grow like ``u^n`` outside).
MAX_SPINE_DEGREE = 10


def _as_curve(value, name):
    if not isinstance(value, Curve):
        raise InputError(f"`{name}` must be a Curve (Polyline, CatmullRom, BSplineCurve), got {type(value).__name__}")
    return value


def _as_vector(value, name):
    return as_array(value, name, shape=(3,))


def _as_distance(value, name):
    return as_positive(value, name, allow_zero=True)


def _spine_degree(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not 1 <= int(value) <= MAX_SPINE_DEGREE:
        raise InputError(f"`{name}` must be an integer from 1 to {MAX_SPINE_DEGREE}, got {value!r}")
    return int(value)


def _controls(controls):
    return DEFAULT_CURVE_CONTROLS if controls is None else as_count(controls, "controls", minimum=2)


def _minimal_rotation(vector, a, b):
    """Rotate ``vector`` by the smallest rotation taking unit ``a`` to unit ``b``."""
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis), float(np.dot(a, b))
    if sin < 1e-15:
        if cos > 0:
            return vector.copy()
        helper = np.eye(3)[int(np.argmin(np.abs(a)))]
        axis = np.cross(a, helper)
        axis /= np.linalg.norm(axis)
        return 2 * np.dot(axis, vector) * axis - vector      # rotation by pi about axis
    axis /= sin
    return vector * cos + np.cross(axis, vector) * sin + axis * np.dot(axis, vector) * (1 - cos)


def _fit_rotation(rest, moved):
    """Least-squares rotation (Kabsch) taking centred ``rest`` to centred ``moved``; None if collinear."""
    x = rest - rest.mean(axis=0)
    y = moved - moved.mean(axis=0)
    if np.linalg.svd(x, compute_uv=False)[1:2].sum() <= COLLINEAR * np.linalg.svd(x, compute_uv=False)[0]:
        return None
    u, _, vt = np.linalg.svd(x.T @ y)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


class AxialDeformer(Deformer):
    """Axial deformation along a curve (Lazarus, Coquillart & Jancene 1994).

    Binding finds, for each point ``P``, the closest axis parameter ``t_P``
    (`Curve.closest`) and the coordinates ``(x, y, z)`` of ``P - A(t_P)`` in
    the rotation-minimising frame ``(T, N, B)`` there.  ``z`` is zero at
    interior closest points and non-zero past the ends of an open axis,
    where ``t_P`` is clamped; keeping it makes the end regions extrapolate
    rigidly along the end tangents.  Deforming rebuilds the point in the
    frames of the moved axis ``A'`` (same curve type, same parameter)::

        P' = A'(t) + sc(t) [(x cos phi - y sin phi) N' + (x sin phi + y cos phi) B'] + z T'
        F(P) = P + w(d) (P' - P),   d = |P - A(t_P)|

    The moved frames are transported by the same double-reflection method
    from an initial normal carried consistently from the rest axis (see
    ``initial_frame``), so a rigid motion of the axis moves the points it
    holds with weight 1 rigidly.

    Parameters
    ----------
    curve : Curve
        The rest axis (`Polyline`, `CatmullRom`, `BSplineCurve`; open or closed).
    radius : float
        Zone of influence: points at distance ``>= radius`` from the axis are
        not influenced (``binding.inside`` False, unchanged).
    falloff : {"smooth", "cubic", "linear", "none"} or callable
        ``w`` as a function of ``x = d / radius``, a profile of
        `lattices.geometry.falloff`: ``(1 - x^2)^2`` (C1, zero slope at
        ``radius``), ``1 - 3x^2 + 2x^3`` (C1), ``1 - x``, 1 (a hard cut at
        ``radius``), or a callable on [0, 1] that is 1 at 0 and 0 at 1.
    inner_radius : float, optional
        Two-radius form: ``w = 1`` up to ``inner_radius`` (``rho_0``), then
        the falloff over ``[inner_radius, radius]`` with ``x = (d - rho_0) /
        (radius - rho_0)``, for a core that follows the axis rigidly.  The
        default is the single-radius form, where the falloff starts at the
        axis.
    initial_frame : {"fit", "minimal"}
        How the initial normal is carried to the moved axis.  ``"minimal"``:
        the smallest rotation taking ``T(0)`` to ``T'(0)``.  ``"fit"``: first
        the least-squares rotation of the rest control points onto the moved
        ones (Kabsch; skipped when the rest control points are collinear),
        then that smallest rotation; this reproduces rigid rotations exactly,
        which ``"minimal"`` does only for rotations about axes perpendicular
        to ``T(0)``.
    normal : (3,) float, optional
        Initial normal of the rest frames at ``t = 0`` (see
        `RotationMinimisingFrames`).

    Notes
    -----
    The pose is the moved axis: a ``(m, 3)`` array of control points of the
    same count as the rest axis (``rest`` is the rest control points), or a
    dict ``{"controls": (m, 3), "twist": phi, "scale": sc}``, where ``twist``
    (radians) and ``scale`` are each a callable of ``t``, a number, or ``k``
    values at evenly spaced ``t`` in [0, 1] interpolated linearly (defaults 0
    and 1).  A pose equal to ``rest`` returns the points exactly.  The
    parameter is kept fixed to the material (Lazarus et al.'s ``t* = t_P``).
    Beyond the ends the influence zone is still ``d < radius`` with ``d`` the
    distance to the end point.  Where the closest point jumps (points near the
    axis's medial set, ``radius`` above the radius of curvature) the
    deformation is discontinuous, as in the paper.

    A straight (collinear) axis cannot carry a spin about itself through
    moved control points: the control points of a rotation about the axis's
    own line are the rest ones, so the pose equals ``rest`` and nothing
    moves.  Use the ``twist`` profile for that.  With
    ``initial_frame="minimal"`` a rigid motion of the axis is reproduced
    rigidly only for rotations about axes perpendicular to ``T(0)``; a
    rotation with a component about ``T(0)`` loses that component.

    References
    ----------
    .. [1] F. Lazarus, S. Coquillart, P. Jancene, "Axial deformations: an
       intuitive deformation technique", Computer-Aided Design 26(8), 1994.
    .. [2] W. Wang, B. Juttler, D. Zheng, Y. Liu, "Computation of rotation
       minimizing frames", ACM TOG 27(1), 2008.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> axis = lattices.Polyline([[0, 0, 0], [0, 0, 1], [0, 0, 2]])
    >>> d = lattices.AxialDeformer(axis, radius=1.0, falloff="none")
    >>> points = np.array([[0.5, 0.0, 1.0], [3.0, 0.0, 1.0]])
    >>> b = d.bind(points)
    >>> moved = axis.control_points + [1.0, 0.0, 0.0]       # translate the axis
    >>> d.deform(b, moved).round(12).tolist()                # the far point stays
    [[1.5, 0.0, 1.0], [3.0, 0.0, 1.0]]
    """

    parameters = (
        Param("curve", "curve", check=_as_curve, formerly=("axis_curve",), doc="the rest axis"),
        Param("radius", "distance", check=as_positive, doc="the zone of influence around the axis"),
        Param("falloff", "profile", "smooth", choices=FALLOFFS, check=check_falloff),
        Param("inner_radius", "distance", None, check=_as_distance, doc="full influence up to this distance"),
        Param("initial_frame", "choice", "fit", choices=INITIAL_FRAMES),
        Param("normal", "vector", None, check=_as_vector, doc="the initial normal of the rest frames"),
    )

    def __init__(self, curve, radius, falloff: str = "smooth", inner_radius=None,
                 initial_frame: str = "fit", normal=None):
        if inner_radius is not None and not inner_radius < radius:
            raise InputError(f"`inner_radius` must be below `radius` = {radius}, got {inner_radius!r}")
        self.curve = curve
        self.radius = radius
        self.falloff = falloff
        self.inner_radius = inner_radius
        self.initial_frame = initial_frame
        self.normal = normal
        self._frames = RotationMinimisingFrames(curve, normal=normal)
        self._rest = curve.control_points

    @classmethod
    def around(cls, points, controls=None, padding=0.05, radius=None, kind: str = "catmull_rom",
               **options) -> "AxialDeformer":
        """An axial deformer along the principal axis of a point set, reaching every point.

        The axis is straight: ``controls`` evenly spaced control points on
        the segment of the points' principal axis (the direction of greatest
        spread, `lattices.geometry.curves.principal_axis_curve`) that spans their
        projections, extended by ``padding`` times that span at each end, so
        no point lies past an end.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            The points (a mesh's vertices) to fit.
        controls : int, optional
            Control points of the axis, >= 2; default
            `lattices.glossary.DEFAULT_CURVE_CONTROLS` (8).
        padding : float
            The margin beyond the points at both ends of the axis, and added
            to the default radius, a fraction of the axis's span.
        radius : float, optional
            Default: the largest distance of a point from the axis plus
            ``padding`` times the axis's length, so every point is influenced.
        kind : {"catmull_rom", "bspline", "polyline"}
            The axis curve's type (`lattices.geometry.curves.curve_of_kind`).
        **options
            Passed to `AxialDeformer` (``falloff``, ``inner_radius`` ...).

        Examples
        --------
        >>> import numpy as np, lattices
        >>> points = np.random.default_rng(0).normal(size=(200, 3)) * [3.0, 0.5, 0.5]
        >>> d = lattices.AxialDeformer.around(points, controls=5)
        >>> d.rest.shape, bool(d.bind(points).inside.all())
        ((5, 3), True)
        """
        points = as_point_source(points, "points", dim=3).points
        padding = as_positive(padding, "padding", allow_zero=True)
        curve, reach = principal_axis_curve(points, _controls(controls), padding, kind)
        return cls(curve, reach + padding * curve.length if radius is None else radius, **options)

    @property
    def rest(self) -> np.ndarray:
        """The rest axis's control points, ``(m, 3)``."""
        return self._rest

    def picture_net(self, pose=None) -> dict:
        """What pictures draw (see `lattices.viz.net_of`): the axis curve at ``pose`` and its control polygon."""
        controls = self.check_pose(self.rest if pose is None else pose)["controls"]
        curve = self.curve.with_control_points(controls)
        count = controls.shape[0]
        edges = np.stack([np.arange(count), np.arange(1, count + 1) % count], axis=1)
        return {"points": controls, "edges": edges if self.curve.closed else edges[:-1],
                "curves": [curve.evaluate(np.linspace(0.0, 1.0, 40 * count + 1))]}

    def check_pose(self, pose):
        if isinstance(pose, Mapping):
            unknown = sorted(set(pose) - {"controls", "twist", "scale"})
            if unknown or "controls" not in pose:
                raise InputError(f"`pose` must be a (m, 3) array or a dict with 'controls' and optional 'twist', "
                                 f"'scale'; got keys {sorted(pose)}")
            controls, twist, scale = pose["controls"], pose.get("twist"), pose.get("scale")
        else:
            controls, twist, scale = pose, None, None
        controls = as_array(controls, "controls" if isinstance(pose, Mapping) else "pose", shape=self._rest.shape)
        profiles = {}
        for name, value, neutral in (("twist", twist, 0.0), ("scale", scale, 1.0)):
            func = _twist_function(value, name)
            if func is not None:
                probe = np.asarray(func(np.linspace(0.0, 1.0, 7)), dtype=np.float64)
                if probe.shape != (7,) or not np.isfinite(probe).all():
                    raise InputError(f"`{name}` must give one finite value per parameter")
                if not callable(value) and np.all(np.asarray(value, dtype=np.float64) == neutral):
                    func = None
            profiles[name] = func
        return {"controls": controls, **profiles}

    def _bind(self, points):
        curve = self.curve
        candidates, t, foot, distance = curve._closest_within(points, self.radius)
        weight = falloff_weights(self.falloff, distance, self.radius, self.inner_radius)
        keep = weight > 0
        index, t, foot, weight = candidates[keep], t[keep], foot[keep], weight[keep]
        coords = np.empty((index.size, 3))        # (z, x, y) in the frame (T, N, B)
        field = self._frames
        vectors = points[index] - foot

        def run(rows):
            frame_coordinates(curve._coef, t[rows], vectors[rows], field._normals, field._tangents,
                              field._residual, curve.closed, coords[rows])

        thread_map(run, chunks(index.size, kernels.ROWS))
        inside = np.zeros(points.shape[0], dtype=bool)
        inside[index] = True
        return self._binding(points, inside, arrays={"index": index, "t": t, "coords": coords, "weight": weight})

    def _moved_frames(self, curve):
        rest_curve = self.curve
        t0 = np.zeros(1)
        tangent0, tangent1 = rest_curve.unit_tangent(t0)[0], curve.unit_tangent(t0)[0]
        normal0 = self._frames(t0)[0, 1]
        rotation = _fit_rotation(self._rest, curve.control_points) if self.initial_frame == "fit" else None
        if rotation is not None:
            normal0, tangent0 = rotation @ normal0, rotation @ tangent0
        normal1 = _minimal_rotation(normal0, tangent0, tangent1)
        return RotationMinimisingFrames(curve, normal=normal1)

    def _deform(self, binding, pose):
        out = binding.points.copy()
        if np.array_equal(pose["controls"], self._rest) and pose["twist"] is None and pose["scale"] is None:
            return out
        try:
            curve = self.curve.with_control_points(pose["controls"])
        except DegenerateError as exc:
            raise DegenerateError(f"`pose`: the moved axis is degenerate: {exc}") from None
        frames = self._moved_frames(curve)
        t = binding.t
        profiles = []
        for func in (pose["twist"], pose["scale"]):
            profiles.append(np.empty(0) if func is None else
                            np.ascontiguousarray(np.broadcast_to(np.asarray(func(t), dtype=np.float64), t.shape)))
        coords, weight, index = binding.coords, binding.weight, binding.index
        points = np.ascontiguousarray(binding.points)
        twist, scale = profiles

        def run(rows):
            axial_pose(curve._coef, t[rows], coords[rows], weight[rows], index[rows], points, frames._normals,
                       frames._tangents, frames._residual, curve.closed, twist[rows] if twist.size else twist,
                       scale[rows] if scale.size else scale, out)

        # A chunk writes the rows its indices name: a binding's are increasing, so the chunks' rows are
        # disjoint and the bits do not depend on the thread count (other indices run in one call).
        increasing = index.size < 2 or bool(np.all(index[1:] > index[:-1]))
        thread_map(run, chunks(t.size, kernels.ROWS) if increasing else [slice(0, t.size)])
        return out


class DeCasteljauFFD(LinearDeformer):
    """Generalised de Casteljau FFD along a Bezier spine (Chang & Rockwood 1994).

    A Bezier spine of ``degree`` ``n`` has control points ``P_0 .. P_n``;
    each control point carries two handles ``s_i, t_i`` that span the
    cross-section, i.e. an affine frame ``[P_i; s_i, t_i]``.  A point with
    local coordinates ``(u, v, w)`` is mapped by de Casteljau's algorithm in
    which each linear interpolation is replaced by an affine map of the
    cross-section, so every cross-section ``u = const`` is mapped affinely::

        F(u, v, w) = C(u) + v S(u) + w T(u),   C(u) = sum_i B_i^n(u) P_i

    Two readings of how the handles enter are offered (``reading``), both
    linear in the pose:

    * ``"segments"`` (default): level 1 maps the cross-section affinely onto
      each control-polygon segment, ``X_i^1 = P_i + u (P_{i+1} - P_i) + v s_i
      + w t_i`` (handles at the start of each segment), and levels ``2 .. n``
      are ordinary de Casteljau in ``u``; so ``S(u) = sum_{i<n} B_i^{n-1}(u)
      s_i`` and the handles of ``P_n`` are unused.
    * ``"frames"``: de Casteljau runs on the whole frames (positions and
      handles together), ``S(u) = sum_i B_i^n(u) s_i``.

    Both are linear in the pose, so the deformer works in displacement form
    with a sparse ``W``; both reproduce any affine change of all frames
    exactly.  A reading in which the handles are re-applied at every level
    is left out: it is not linear in ``v, w``, so it would lose the sparse
    ``W`` and everything solved on it.

    The rest spine is straight and evenly spaced, ``P°_i = origin + (i/n)
    direction``, with constant handles, so binding is the affine inverse
    ``(u, v, w) = [direction, s°, t°]^-1 (x - origin)``.

    Parameters
    ----------
    origin : (3,) float
        Start of the rest spine.
    direction : (3,) float
        Rest spine vector ``L`` (end minus start).
    handles : (2, 3) float, optional
        Rest handles ``s°, t°`` (rows); default: two unit vectors
        perpendicular to ``direction`` and to each other.
    degree : int
        Spine degree ``n``, 1 to `MAX_SPINE_DEGREE` (10).
    reading : {"segments", "frames"}
        See above.
    outside : {"extrapolate", "tangent"}
        Points with ``u`` outside [0, 1]: the polynomial map continued
        (C-infinity, but it can swing far), or continued linearly along the
        end tangent, ``F(u^, v, w) + (u - u^) dF/du(u^, v, w)`` (C1).

    Notes
    -----
    The pose is a ``(3 (n + 1), 3)`` array with rows ``P_0, s_0, t_0, P_1,
    s_1, t_1, ...``; a ``(n + 1, 3, 3)`` array of frames ``[P_i, s_i, t_i]``
    is accepted too (see `frames_pose`).  Every point is influenced.

    References
    ----------
    .. [1] Y.-K. Chang, A. P. Rockwood, "A generalized de Casteljau approach
       to 3D free-form deformation", SIGGRAPH '94, 257-260, 1994.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> d = lattices.DeCasteljauFFD([0, 0, 0], [0, 0, 1], degree=2)
    >>> points = np.array([[0.2, 0.1, 0.5]])
    >>> frames = d.frames_pose(d.rest)
    >>> frames[:, 0] += [1.0, 0.0, 0.0]          # move every spine point
    >>> d.deform(d.bind(points), frames).round(12).tolist()
    [[1.2, 0.1, 0.5]]
    """

    parameters = (
        Param("origin", "vector", check=_as_vector, doc="the start of the rest spine"),
        Param("direction", "vector", check=_as_vector, formerly=("axis",), doc="the rest spine, end minus start"),
        Param("handles", "matrix", None, check=lambda value, name: as_array(value, name, shape=(2, 3)),
              doc="the rest cross-section handles"),
        Param("degree", "count", 3, check=_spine_degree, doc="the spine degree"),
        Param("reading", "choice", "segments", choices=READINGS),
        Param("outside", "choice", "extrapolate", choices=OUTSIDE),
    )

    def __init__(self, origin, direction, handles=None, degree: int = 3, reading: str = "segments",
                 outside: str = "extrapolate"):
        length = float(np.linalg.norm(direction))
        if length == 0:
            raise DegenerateError("`direction` must be non-zero (the rest spine has zero length)")
        if handles is None:
            unit = direction / length
            helper = np.eye(3)[int(np.argmin(np.abs(unit)))]
            s = np.cross(unit, helper)
            s /= np.linalg.norm(s)
            handles = np.stack([s, np.cross(unit, s)])
        basis = np.stack([direction, handles[0], handles[1]], axis=1)
        scale = length * np.linalg.norm(handles, axis=1).prod()
        if abs(np.linalg.det(basis)) <= 1e-10 * scale:
            raise DegenerateError(f"`handles` must span the cross-section with `direction` "
                                  f"(det {np.linalg.det(basis):.3g})")
        self.reading = reading
        self.outside = outside
        self.degree = degree
        self.origin, self.direction, self.handles = origin, direction, handles
        for array in (origin, direction, handles):
            array.flags.writeable = False
        self._inverse = np.linalg.inv(basis)
        n = self.degree
        spine = origin + np.linspace(0.0, 1.0, n + 1)[:, None] * direction
        rest = np.empty((n + 1, 3, 3))
        rest[:, 0], rest[:, 1], rest[:, 2] = spine, handles[0], handles[1]
        rest = rest.reshape(-1, 3)
        rest.flags.writeable = False
        self._rest = rest

    @classmethod
    def around(cls, points, controls=None, padding=0.05, **options) -> "DeCasteljauFFD":
        """A de Casteljau FFD along the longest axis of a point set's bounding box.

        The box is grown by ``padding`` times its longest side on every
        side; the rest spine runs along its longest side through the centre
        of its cross-section, and the handles are half the box's other two
        sides (so ``v, w`` lie in [-1, 1] over the box and the frame
        ``(direction, s°, t°)`` is right-handed).

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            The points (a mesh's vertices) to enclose.
        controls : int, optional
            Control points of the spine (frames), ``degree + 1``: at least
            2, more than ``MAX_SPINE_DEGREE + 1`` rounded down to it; default
            `lattices.glossary.DEFAULT_CURVE_CONTROLS` (8, degree 7).  Give
            ``degree=`` instead when that is the number meant.
        padding : float
            The margin on each side, a fraction of the box's longest side.
        **options
            Passed to `DeCasteljauFFD` (``degree``, ``reading``, ``outside``).

        Examples
        --------
        >>> import numpy as np, lattices
        >>> points = np.random.default_rng(0).uniform(-1, 1, (100, 3)) * [0.5, 2.0, 1.0]
        >>> d = lattices.DeCasteljauFFD.around(points, controls=4)
        >>> d.degree, np.flatnonzero(d.direction).tolist()
        (3, [1])
        """
        points = as_point_source(points, "points", dim=3).points
        padding = as_positive(padding, "padding", allow_zero=True)
        if "degree" in options and controls is not None:
            raise InputError("give `controls` (the spine's control points) or `degree`, not both")
        if "degree" not in options:
            count = _controls(controls)
            options["degree"] = int(np.clip(count - 1, 1, MAX_SPINE_DEGREE))
        low, high = points.min(axis=0), points.max(axis=0)
        pad = padding * float(np.max(high - low))
        low, high = low - pad, high + pad
        size = high - low
        k = int(np.argmax(size))
        across = [(k + 1) % 3, (k + 2) % 3]
        origin = (low + high) / 2
        origin[k] = low[k]
        direction = np.zeros(3)
        direction[k] = size[k]
        handles = np.zeros((2, 3))
        handles[[0, 1], across] = size[across] / 2
        return cls(origin, direction, handles, **options)

    @property
    def rest(self) -> np.ndarray:
        """Rest frames, ``(3 (n + 1), 3)``: rows ``P°_0, s°, t°, P°_1, ...``."""
        return self._rest

    def picture_net(self, pose=None) -> dict:
        """What pictures draw (see `lattices.viz.net_of`): the Bezier spine, its polygon and the cross-section handles."""
        frames = self.frames_pose(self.rest if pose is None else pose)
        spine = frames[:, 0]
        points = np.concatenate([spine, spine + frames[:, 1], spine + frames[:, 2]])
        n = self.degree + 1
        rows = np.arange(n)
        edges = np.concatenate([np.stack([rows[:-1], rows[1:]], axis=1), np.stack([rows, rows + n], axis=1),
                                np.stack([rows, rows + 2 * n], axis=1)])
        t = np.linspace(0.0, 1.0, 200)
        return {"points": points, "edges": edges, "curves": [bernstein(self.degree, t) @ spine]}

    def frames_pose(self, pose) -> np.ndarray:
        """A pose as ``(n + 1, 3, 3)`` frames ``[P_i, s_i, t_i]`` (a new array)."""
        return self.check_pose(pose).reshape(self.degree + 1, 3, 3)

    def check_pose(self, pose):
        n = self.degree
        array = as_array(pose, "pose")
        if array.shape == (n + 1, 3, 3):
            array = array.reshape(-1, 3)
        if array.shape != self._rest.shape:
            raise InputError(f"`pose` must have shape ({3 * (n + 1)}, 3) or ({n + 1}, 3, 3), got shape {array.shape}")
        return array

    def local_coordinates(self, points) -> np.ndarray:
        """``(u, v, w)`` of points in the rest spine's frame, ``(n, 3)``."""
        points = as_points(points, "points")
        return (points - self.origin) @ self._inverse.T

    def _bind(self, points):
        n = self.degree
        uvw = (points - self.origin) @ self._inverse.T
        u, v, w = uvw.T
        clamped = np.clip(u, 0.0, 1.0) if self.outside == "tangent" else u
        excess = u - clamped

        def row_basis(degree):
            values = bernstein(degree, clamped)
            if self.outside == "tangent" and degree > 0:
                values = values + excess[:, None] * bernstein(degree, clamped, 1)
            return values

        spine = row_basis(n)
        section = spine if self.reading == "frames" else np.hstack([row_basis(n - 1), np.zeros((u.size, 1))])
        block = np.stack([spine, v[:, None] * section, w[:, None] * section], axis=2)   # (points, n+1, 3)
        finite = np.isfinite(block).all(axis=(1, 2))
        if not finite.all():
            # A degree-n extrapolation grows like |u|^n: far along the spine its weights
            # overflow, and inf * 0 would make even the rest pose NaN.
            row = int(np.argmin(finite))
            raise InputError(f"`points` row {row} ({points[row].tolist()}) is too far along the spine for a degree-{n} "
                             f"extrapolation (its weights overflow, u = {u[row]:.3g}): use outside='tangent'")
        count = points.shape[0]
        weights = sp.csr_matrix((block.reshape(-1), np.tile(np.arange(3 * (n + 1)), count),
                                 np.arange(0, count * 3 * (n + 1) + 1, 3 * (n + 1))),
                                shape=(count, 3 * (n + 1)))
        return self._linear_binding(points, np.ones(count, dtype=bool), weights=weights,
                                    arrays={"local": uvw})
