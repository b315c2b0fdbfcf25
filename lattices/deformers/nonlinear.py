"""Analytic deformations: affine maps and Barr's taper, twist and bend.

Barr (1984) builds global deformations from an affine map whose parameters
vary along one coordinate axis.  With ``a`` the coordinate along the chosen
``axis`` and ``(u, v)`` the other two (in cyclic order)::

    taper:  (u, v, a) -> (r(a) u, r(a) v, a)                      r = profile
    twist:  (u, v, a) -> (u cos t - v sin t, u sin t + v cos t, a) t = rate (a - center)
    bend:   see `Bend` (a circular arc of radius 1 / rate)

Each deformer here keeps the ``Deformer`` contract with its *parameters* as
the pose: ``d(points)`` uses the parameters given at construction,
``d.deform(binding, pose)`` re-poses with other parameters, and ``d.rest`` is
the identity parameters.  Every one has an analytic ``jacobian(binding,
pose)`` (``J[n, i, j] = dF_i / dx_j``) and ``transform_normals`` (normals map
by the inverse transpose of ``J``, computed as the cofactor matrix,
`lattices.geometry.normals.cofactor_normals`, then renormalised).

``bounds=(low, high)`` limits the varying parameter to a slab along the axis:
the coordinate is clamped to the bounds before the parameters are evaluated,
and outside the slab the map is the rigid (twist, bend) or affine (taper)
continuation of the boundary slice, as Barr's bend does and as DCC tools
(Blender SimpleDeform limits, Maya nonlinear bounds) do for all of them.

References
----------
.. [1] A. H. Barr, "Global and local deformations of solid primitives",
   SIGGRAPH '84, Computer Graphics 18(3):21-30, 1984.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .._kernels.affine import affine_rows
from ..core import CHUNK, Binding, Deformer, chunks
from ..declared import Param
from ..errors import DegenerateError, InputError, as_array, as_points, check_choice
from ..geometry.normals import cofactor_normals
from ..sensitivities import chain_jvp, chain_vjp
from ..threads import thread_map

__all__ = ["AnalyticDeformer", "Affine", "Taper", "Twist", "Bend", "Compose"]

AXIS_NAMES = ("x", "y", "z")
#: Relative step of the central difference used for a taper profile given
#: without its derivative: ``h = PROFILE_STEP * max(1, |a|)``.
PROFILE_STEP = 1e-5
#: Below this largest bend angle (radians) `Bend` uses the series of
#: ``sin(t)/t`` and ``(1 - cos t)/t``, so that ``rate -> 0`` is exact and NaN-free.
SERIES_ANGLE = 1e-4


def _axis_name(value, name: str) -> str:
    """An axis given as 0, 1, 2 or ``"x"``, ``"y"``, ``"z"`` (any case), as its letter."""
    if isinstance(value, str):
        return check_choice(value.lower(), name, AXIS_NAMES)
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= int(value) <= 2:
        return AXIS_NAMES[int(value)]
    raise InputError(f"`{name}` must be 0, 1, 2 or one of 'x', 'y', 'z'; got {value!r}")


def _axis(value, name: str) -> int:
    """An axis given as 0, 1, 2 or ``"x"``, ``"y"``, ``"z"``, as its index."""
    return AXIS_NAMES.index(_axis_name(value, name))


def _scalar(value, name: str) -> float:
    try:
        number = float(np.asarray(value, dtype=np.float64).reshape(()))
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be a finite number, got {value!r}") from None
    if not np.isfinite(number):
        raise InputError(f"`{name}` must be a finite number, got {value!r}")
    return number


def _origin(value, name: str = "origin"):
    """``None`` (the world origin) or a ``(3,)`` point; the world origin itself is ``None``."""
    if value is None:
        return None
    array = as_array(value, name, shape=(3,))
    return None if not array.any() else array


def _bounds(value, name: str = "bounds"):
    """``None`` (unbounded) or a ``(low, high)`` pair with ``low < high`` (infinities allowed)."""
    if value is None:
        return None
    array = as_array(value, name, shape=(2,), finite=False)
    if np.isnan(array).any() or not array[0] < array[1]:
        raise InputError(f"`{name}` must be (low, high) with low < high, got {array.tolist()}")
    return float(array[0]), float(array[1])


def _clamp(coordinate, bounds):
    """Clamped coordinate and the mask of points inside the bounds."""
    if bounds is None:
        return coordinate, None
    clamped = np.clip(coordinate, bounds[0], bounds[1])
    return clamped, clamped == coordinate


def _check_keys(pose: Mapping, name: str, keys: Sequence[str], required: Sequence[str]):
    unknown = sorted(set(pose) - set(keys))
    if unknown:
        raise InputError(f"`{name}` has unknown keys {unknown}; valid keys are {list(keys)}")
    missing = [k for k in required if k not in pose]
    if missing:
        raise InputError(f"`{name}` is missing keys {missing}")


class AnalyticDeformer(Deformer):
    """Base of the analytic deformers: a closed-form map whose pose is its parameters.

    The binding holds only the points (every point is influenced); ``deform``
    evaluates the map with the given parameters.  Subclasses declare their
    parameters (the map's own ones with ``pose=True``), and implement
    ``rest``, ``check_pose``, ``_map(points, pose)`` and
    ``_jacobian(points, pose)`` on validated arguments.

    **The default pose.**  ``pose`` (what ``deform`` and ``d(points)`` use
    when no pose is given) is the parameters given at construction, so
    ``Twist("z", rate=0.5)(points)`` twists; ``rest`` is the identity
    parameters.  Every other deformer's default pose is its ``rest``: those
    move controls, whereas an analytic map has none and its constructor
    arguments are the map.  They are declared ``pose=True``, so they are
    left out of the fingerprint: a binding serves every value of them, and
    ``deform(binding, pose)`` re-poses with any.
    """

    def __init__(self, pose):
        self._pose = self.check_pose(pose)

    @property
    def pose(self):
        """The parameters given at construction (a new copy each time)."""
        return self.check_pose(self._pose)

    def _bind(self, points) -> Binding:
        return self._binding(points, np.ones(points.shape[0], dtype=bool))

    def _deform(self, binding, pose):
        points = binding.points
        if points.shape[0] <= 2 * CHUNK:
            return self._map(points, pose)
        out = np.empty_like(points)

        def run(rows):
            out[rows] = self._map(points[rows], pose)

        # numpy releases the GIL: chunks in threads (as many as `set_threads` allows) share the cores.
        thread_map(run, chunks(points.shape[0]))
        return out

    def _bound_points(self, binding) -> np.ndarray:
        """The points of a binding made by this deformer (the checks of ``deform``)."""
        name = type(self).__name__
        if not isinstance(binding, Binding):
            raise InputError(f"`binding` must be a Binding from {name}.bind, got {type(binding).__name__} "
                             f"(bind the points first: `d.jacobian(d.bind(points), pose)`)")
        if binding.kind != name or binding.fingerprint != self.fingerprint:
            raise InputError(f"`binding` was made by another deformer ({binding.kind}, fingerprint "
                             f"{binding.fingerprint}; this {name}: {self.fingerprint}); bind the points with this one")
        return binding.points

    def jacobian(self, binding, pose=None) -> np.ndarray:
        """Analytic Jacobian of the map at the bound points.

        Parameters
        ----------
        binding : Binding
            From ``self.bind``.
        pose : optional
            Parameters (default: ``self.pose``).

        Returns
        -------
        (n, d, d) float
            ``J[p, i, j] = dF_i / dx_j`` at ``binding.points[p]``.
        """
        points = self._bound_points(binding)
        return self._jacobian(points, self.check_pose(self._pose if pose is None else pose))

    def transform_normals(self, points, normals, pose=None) -> np.ndarray:
        """Normals of a surface through ``points`` after the deformation.

        ``n' = J^-T n / |J^-T n|``, computed as ``sign(det J) cof(J) n`` so that
        no inverse is needed (`lattices.geometry.normals.cofactor_normals`).

        Parameters
        ----------
        points : (n, 3) float
            Surface points (undeformed).
        normals : (n, 3) float
            Their normals (any non-zero length).
        pose : optional
            Parameters (default: ``self.pose``).

        Returns
        -------
        (n, 3) float
            Unit normals of the deformed surface, on the same side.

        Raises
        ------
        DegenerateError
            Where the map collapses the tangent plane (rank of ``J`` below 2).
        """
        points = as_points(points, "points", dim=3)
        normals = as_array(normals, "normals", shape=(points.shape[0], 3))
        if self.dim != 3:
            raise InputError(f"`transform_normals` needs a 3-D deformer, this one is {self.dim}-D")
        pose = self.check_pose(self._pose if pose is None else pose)
        return cofactor_normals(self._jacobian(points, pose), normals)

    def _map(self, points, pose):  # pragma: no cover - abstract
        raise NotImplementedError

    def _jacobian(self, points, pose):  # pragma: no cover - abstract
        raise NotImplementedError


def _square(value, name: str) -> np.ndarray:
    """A (2, 2) or (3, 3) float matrix."""
    array = as_array(value, name)
    if array.ndim != 2 or array.shape[0] != array.shape[1] or array.shape[0] not in (2, 3):
        raise InputError(f"`{name}` must have shape (2, 2) or (3, 3), got shape {array.shape}")
    return array


def _vector(value, name: str) -> np.ndarray:
    """A (2,) or (3,) float vector."""
    array = as_array(value, name)
    if array.shape not in ((2,), (3,)):
        raise InputError(f"`{name}` must have shape (2,) or (3,), got shape {array.shape}")
    return array


class Affine(AnalyticDeformer):
    """The affine map ``F(x) = A x + c``.

    Parameters
    ----------
    matrix : (d, d) float, optional
        Linear part ``A`` (default identity); ``d`` is 2 or 3.
    offset : (d,) float, optional
        Translation ``c`` (default zero).

    Notes
    -----
    The pose is a dict ``{"matrix": (d, d), "offset": (d,)}``; a ``(d, d + 1)``
    array ``[A | c]`` or a homogeneous ``(d + 1, d + 1)`` matrix is accepted
    too.  ``rest`` is the identity.  The Jacobian is ``A`` everywhere.  Both
    arguments are the default pose (``pose=True``): the fingerprint keeps
    only the dimension ``d``.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> d = lattices.Affine(np.diag([2.0, 1.0, 1.0]), [0.0, 0.0, 1.0])
    >>> d([[1.0, 2.0, 3.0]]).tolist()
    [[2.0, 2.0, 4.0]]
    >>> d.deform(d.bind([[1.0, 2.0, 3.0]]), d.rest).tolist()
    [[1.0, 2.0, 3.0]]
    """

    parameters = (
        Param("matrix", "matrix", None, check=_square, pose=True,
              doc="the linear part A, (d, d) with d 2 or 3 (default: the identity)"),
        Param("offset", "vector", None, check=_vector, pose=True,
              doc="the translation c, (d,) (default: zero)"),
    )

    def __init__(self, matrix=None, offset=None):
        dim = 3 if matrix is None and offset is None else (matrix if matrix is not None else offset).shape[0]
        if matrix is not None and offset is not None and offset.shape[0] != dim:
            raise InputError(f"`offset` must have shape ({dim},) like `matrix` ({dim}, {dim}), "
                             f"got shape {offset.shape}")
        self.dim = dim
        pose = {"matrix": np.eye(dim) if matrix is None else matrix,
                "offset": np.zeros(dim) if offset is None else offset}
        super().__init__(pose)

    @property
    def rest(self):
        """``{"matrix": identity, "offset": 0}``."""
        return {"matrix": np.eye(self.dim), "offset": np.zeros(self.dim)}

    def _identity(self):
        # The dimension a binding's points have comes from the pose arguments, which the
        # declared fingerprint leaves out.
        return {**super()._identity(), "dim": self.dim}

    def check_pose(self, pose):
        d = self.dim
        if isinstance(pose, Mapping):
            _check_keys(pose, "pose", ("matrix", "offset"), ("matrix",))
            matrix = as_array(pose["matrix"], "matrix", shape=(d, d))
            offset = as_array(pose.get("offset", np.zeros(d)), "offset", shape=(d,))
            return {"matrix": matrix, "offset": offset}
        array = as_array(pose, "pose")
        if array.shape == (d + 1, d + 1):
            if not np.array_equal(array[d], np.r_[np.zeros(d), 1.0]):
                raise InputError(f"`pose` as a homogeneous matrix must have last row {np.r_[np.zeros(d), 1.0].tolist()}, "
                                 f"got {array[d].tolist()}")
            array = array[:d]
        if array.shape != (d, d + 1):
            raise InputError(f"`pose` must be a dict with 'matrix' and 'offset', a ({d}, {d + 1}) array [A | c] or a "
                             f"({d + 1}, {d + 1}) homogeneous matrix; got shape {array.shape}")
        return {"matrix": array[:, :d].copy(), "offset": array[:, d].copy()}

    def _deform(self, binding, pose):
        # One compiled pass is bound by memory traffic: threads over chunks do not pay.
        return self._map(binding.points, pose)

    def _map(self, points, pose):
        out = np.empty_like(points)
        affine_rows(np.ascontiguousarray(points), pose["matrix"], pose["offset"], out)
        return out

    def _jacobian(self, points, pose):
        return np.broadcast_to(pose["matrix"], (points.shape[0], self.dim, self.dim)).copy()

    # The map is linear in its pose: q = A p + c, so the products are exact.
    def _vjp(self, binding, pose, cotangent):
        points = np.asarray(binding.points, dtype=np.float64)
        return {"matrix": cotangent.T @ points, "offset": cotangent.sum(axis=0)}

    def _jvp(self, binding, pose, tangent):
        points = np.asarray(binding.points, dtype=np.float64)
        return points @ tangent["matrix"].T + tangent["offset"]


class _AxisDeformer(AnalyticDeformer):
    """Shared parts of the one-axis Barr deformers (3-D)."""

    dim = 3

    def _split(self, points):
        a = self.axis
        return points[:, (a + 1) % 3], points[:, (a + 2) % 3], points[:, a]

    def _assemble(self, u, v, w):
        a = self.axis
        out = np.empty((u.shape[0], 3))
        out[:, (a + 1) % 3], out[:, (a + 2) % 3], out[:, a] = u, v, w
        return out


class _Origin(AnalyticDeformer):
    """``origin=``: the map acts in coordinates relative to a point its axis passes through.

    ``F(x) = origin + F_0(x - origin)`` with ``F_0`` the deformer about the
    world origin (``_local_map``); ``center``, ``bounds`` and a linear
    profile's ``start``/``end`` are measured from ``origin`` along the axis.
    This equals ``Compose([Affine(offset=-origin), F_0, Affine(offset=origin)])``.
    """

    def _set_origin(self, origin):
        """``self.origin``: the checked ``origin`` (see `_origin`) as a read-only (3,) array."""
        self.origin = np.zeros(3) if origin is None else np.array(origin, dtype=np.float64)
        self.origin.flags.writeable = False

    def _map(self, points, pose):
        if not self.origin.any():
            return self._local_map(points, pose)
        return self._local_map(points - self.origin, pose) + self.origin

    def _jacobian(self, points, pose):
        return self._local_jacobian(points - self.origin if self.origin.any() else points, pose)


class _RateDeformer(AnalyticDeformer):
    """Shared pose of the deformers driven by one ``rate`` (`Twist`, `Bend`)."""

    @property
    def rest(self):
        """``{"rate": 0.0}``."""
        return {"rate": 0.0}

    def check_pose(self, pose):
        if isinstance(pose, Mapping):
            _check_keys(pose, "pose", ("rate",), ("rate",))
            pose = pose["rate"]
        return {"rate": _scalar(pose, "rate")}


def _axis_param(name="axis", default="z", doc="the coordinate axis the map varies along"):
    return Param(name, "choice", default, check=_axis_name, doc=doc)


def _rate_param(doc):
    return Param("rate", "scalar", 0.0, check=_scalar, pose=True, doc=doc)


_CENTER = Param("center", "distance", 0.0, check=_scalar,
                doc="the axis coordinate (from `origin`) where the map is the identity")
_BOUNDS = Param("bounds", "vector", None, check=_bounds,
                doc="(low, high) along the axis (from `origin`); outside, the boundary slice's continuation")
_ORIGIN = Param("origin", "vector", None, check=_origin,
                doc="a point the axis passes through (default: the world origin)")


def _profile(value, name: str):
    """A taper profile: a callable, or a linear ``(start, end, scale_start, scale_end)`` with ``start != end``."""
    if callable(value):
        return value
    values = as_array(value, name, shape=(4,))
    if not values[1] != values[0]:
        raise InputError(f"`{name}` (start, end, scale_start, scale_end) needs start != end, got {values.tolist()}")
    return tuple(float(v) for v in values)


def _derivative(value, name: str):
    """The derivative of a callable taper profile."""
    if not callable(value):
        raise InputError(f"`{name}` must be callable or None, got {type(value).__name__}")
    return value


def _linear_profile(profile):
    start, end, scale_start, scale_end = profile
    slope = (scale_end - scale_start) / (end - start)
    return (lambda z: scale_start + slope * (z - start)), (lambda z: np.full_like(z, slope))


class Taper(_Origin, _AxisDeformer):
    """Barr's taper: scale the plane normal to ``axis`` by ``r(a)``.

    With ``a`` the coordinate along ``axis`` and ``(u, v)`` the other two::

        F(u, v, a) = (r(a^) u, r(a^) v, a),     a^ = clamp(a, low, high)

        J = [[r, 0, r' u], [0, r, r' v], [0, 0, 1]],   det J = r^2

    with ``r' = 0`` outside the bounds, where the map is the affine
    continuation of the boundary slice.

    Parameters
    ----------
    axis : {"x", "y", "z"} or int
        Axis along which the scale varies (Barr: z).
    profile : callable or (4,) float
        The scale ``r`` (Barr: ``f(z)``).  Either a callable mapping a 1-D
        array of axis coordinates to scales, or a linear profile
        ``(start, end, scale_start, scale_end)``: ``r`` goes linearly from
        ``scale_start`` at ``a = start`` to ``scale_end`` at ``a = end`` (and
        on linearly beyond, unless ``bounds`` stop it).  Default: constant 1.
    derivative : callable, optional
        ``r'(a)`` for a callable profile, used by the Jacobian.  Without it
        the Jacobian differentiates the 1-D profile by central differences
        with step ``h = 1e-5 max(1, |a|)``.
    bounds : (2,) float, optional
        ``(low, high)`` along ``axis``; see the module notes.
    origin : (3,) float, optional
        A point the axis passes through (default: the world origin); the map
        acts on ``x - origin`` and ``center``, ``bounds`` and the profile are
        measured from it, so a model away from the world origin needs no
        ``Compose([Affine, ..., Affine])`` sandwich.

    Notes
    -----
    The pose is a dict ``{"profile": callable or (start, end, scale_start,
    scale_end), "derivative": callable or None}``; a bare callable or
    4-sequence is accepted as the profile.  ``rest`` is the constant profile
    ``(0, 1, 1, 1)``.  ``profile`` and ``derivative`` are the default pose
    (``pose=True``), left out of the fingerprint.  `Taper.to_point` builds the
    taper that shrinks a model to a point on its axis.

    References
    ----------
    .. [1] A. H. Barr, "Global and local deformations of solid primitives",
       SIGGRAPH '84, 1984.

    Examples
    --------
    >>> import lattices
    >>> d = lattices.Taper("z", (0.0, 1.0, 1.0, 0.5))
    >>> d([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]]).tolist()
    [[1.0, 1.0, 0.0], [0.5, 0.5, 1.0]]
    """

    parameters = (
        _axis_param(doc="the axis along which the scale varies (Barr: z)"),
        Param("profile", "function", (0.0, 1.0, 1.0, 1.0), check=_profile, pose=True,
              doc="the scale r(a): a callable, or a linear (start, end, scale_start, scale_end)"),
        Param("derivative", "function", None, check=_derivative, pose=True,
              doc="r'(a) for a callable profile (default: central differences)"),
        _BOUNDS,
        _ORIGIN,
    )

    def __init__(self, axis="z", profile=(0.0, 1.0, 1.0, 1.0), derivative=None, bounds=None, origin=None):
        self.axis = _axis(axis, "axis")
        self.bounds = bounds
        self._set_origin(origin)
        super().__init__({"profile": profile, "derivative": derivative})

    @classmethod
    def to_point(cls, points, axis="z", origin=None):
        """The taper ``s(z) = (max z - z) / (max z - min z)`` that shrinks ``points`` to a point.

        Scale 1 at the lowest coordinate of ``points`` along ``axis`` and 0
        at the highest: the bottom stays, the top shrinks to a point on the
        axis (Barr's taper with a linear profile).

        Parameters
        ----------
        points : (n, 3) float
            The model (only its extent along ``axis`` is used).
        axis : {"x", "y", "z"} or int
        origin : (3,) float, optional
            A point on the taper's axis (default: the world origin); the top
            shrinks onto the axis through it.

        Returns
        -------
        Taper

        Examples
        --------
        >>> import numpy as np, lattices
        >>> box = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 2.0]])
        >>> lattices.Taper.to_point(box)(box).tolist()
        [[1.0, 1.0, 0.0], [0.0, 0.0, 2.0]]
        """
        index = _axis(axis, "axis")
        points = as_points(points, "points")
        origin = _origin(origin)
        shift = 0.0 if origin is None else float(origin[index])
        low, high = float(points[:, index].min()) - shift, float(points[:, index].max()) - shift
        if not high > low:
            raise DegenerateError(f"`points` have no extent along axis {AXIS_NAMES[index]!r} (all at {low})")
        return cls(index, (low, high, 1.0, 0.0), origin=origin)

    @property
    def rest(self):
        """The constant profile ``{"profile": (0, 1, 1, 1), "derivative": None}``."""
        return {"profile": (0.0, 1.0, 1.0, 1.0), "derivative": None}

    def check_pose(self, pose):
        if isinstance(pose, Mapping):
            _check_keys(pose, "pose", ("profile", "derivative"), ("profile",))
            profile, derivative = pose["profile"], pose.get("derivative")
        else:
            profile, derivative = pose, None
        profile = _profile(profile, "profile")
        derivative = None if derivative is None else _derivative(derivative, "derivative")
        if derivative is not None and not callable(profile):
            raise InputError("`derivative` applies to a callable profile only; a linear profile has its own")
        return {"profile": profile, "derivative": derivative}

    def _profile(self, pose, coordinate, name="profile"):
        """Values of ``r`` (or ``r'``) at ``coordinate``, checked."""
        func = pose[name]
        values = np.asarray(func(coordinate), dtype=np.float64)
        if values.shape != coordinate.shape:
            values = np.broadcast_to(values, coordinate.shape) if values.ndim == 0 else values
        if values.shape != coordinate.shape:
            raise InputError(f"`{name}` must return one value per coordinate, shape {coordinate.shape}, "
                             f"got {values.shape}")
        if not np.isfinite(values).all():
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise InputError(f"`{name}` returned {values[bad]} at axis coordinate {coordinate[bad]}")
        return values

    def _functions(self, pose):
        if callable(pose["profile"]):
            return pose
        scale, slope = _linear_profile(pose["profile"])
        return {"profile": scale, "derivative": slope}

    def _local_map(self, points, pose):
        u, v, a = self._split(points)
        clamped, _ = _clamp(a, self.bounds)
        scale = self._profile(self._functions(pose), clamped)
        return self._assemble(scale * u, scale * v, a)

    def _local_jacobian(self, points, pose):
        u, v, a = self._split(points)
        clamped, within = _clamp(a, self.bounds)
        funcs = self._functions(pose)
        scale = self._profile(funcs, clamped)
        if funcs["derivative"] is not None:
            slope = self._profile(funcs, clamped, "derivative")
        else:
            step = PROFILE_STEP * np.maximum(1.0, np.abs(clamped))
            slope = (self._profile(funcs, clamped + step) - self._profile(funcs, clamped - step)) / (2 * step)
        if within is not None:
            slope = np.where(within, slope, 0.0)
        iu, iv, ia = (self.axis + 1) % 3, (self.axis + 2) % 3, self.axis
        jac = np.zeros((points.shape[0], 3, 3))
        jac[:, iu, iu] = scale
        jac[:, iv, iv] = scale
        jac[:, iu, ia] = slope * u
        jac[:, iv, ia] = slope * v
        jac[:, ia, ia] = 1.0
        return jac


class Twist(_Origin, _AxisDeformer, _RateDeformer):
    """Barr's twist: rotate about ``axis`` by an angle growing along it.

    With ``a`` the coordinate along ``axis`` and ``(u, v)`` the other two in
    cyclic order (for ``axis="z"``: ``u = x, v = y``)::

        theta = rate (a^ - center),    a^ = clamp(a, low, high)
        F(u, v, a) = (u cos theta - v sin theta, u sin theta + v cos theta, a)

        J = [[C, -S, -theta' (u S + v C)], [S, C, theta' (u C - v S)], [0, 0, 1]]

    with ``theta' = rate`` inside the bounds and 0 outside (a rigid rotation
    of the boundary slice); ``det J = 1``.  The rotation axis passes through
    ``origin``.

    Parameters
    ----------
    axis : {"x", "y", "z"} or int
        Axis of rotation (Barr: z).
    rate : float
        Twist in radians per unit length along the axis (Barr: ``f'(z)``).
    center : float
        Axis coordinate where the angle is zero.
    bounds : (2,) float, optional
        ``(low, high)`` along ``axis``.
    origin : (3,) float, optional
        A point the axis passes through (default: the world origin); the map
        acts on ``x - origin`` and ``center``, ``bounds`` and the profile are
        measured from it, so a model away from the world origin needs no
        ``Compose([Affine, ..., Affine])`` sandwich.

    Notes
    -----
    The pose is ``{"rate": float}`` (a bare number is accepted); ``rest`` is
    ``{"rate": 0.0}``.  ``rate`` is the default pose (``pose=True``), left out
    of the fingerprint.

    References
    ----------
    .. [1] A. H. Barr, "Global and local deformations of solid primitives",
       SIGGRAPH '84, 1984.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> d = lattices.Twist("z", rate=np.pi / 2)
    >>> d([[1.0, 0.0, 1.0]]).round(12).tolist()
    [[0.0, 1.0, 1.0]]
    >>> lattices.Twist("z", rate=np.pi / 2, origin=[5, 0, 0])([[6.0, 0.0, 1.0]]).round(12).tolist()
    [[5.0, 1.0, 1.0]]
    """

    parameters = (
        _axis_param(doc="the axis of rotation (Barr: z)"),
        _rate_param("the twist in radians per unit length along the axis (Barr: f'(z))"),
        _CENTER,
        _BOUNDS,
        _ORIGIN,
    )

    def __init__(self, axis="z", rate=0.0, center=0.0, bounds=None, origin=None):
        self.axis = _axis(axis, "axis")
        self.center = center
        self.bounds = bounds
        self._set_origin(origin)
        super().__init__(rate)

    def _angle(self, a, pose):
        clamped, within = _clamp(a, self.bounds)
        theta = pose["rate"] * (clamped - self.center)
        return theta, within

    def _local_map(self, points, pose):
        u, v, a = self._split(points)
        theta, _ = self._angle(a, pose)
        c, s = np.cos(theta), np.sin(theta)
        return self._assemble(u * c - v * s, u * s + v * c, a)

    def _local_jacobian(self, points, pose):
        u, v, a = self._split(points)
        theta, within = self._angle(a, pose)
        c, s = np.cos(theta), np.sin(theta)
        slope = np.full_like(a, pose["rate"]) if within is None else np.where(within, pose["rate"], 0.0)
        iu, iv, ia = (self.axis + 1) % 3, (self.axis + 2) % 3, self.axis
        jac = np.zeros((points.shape[0], 3, 3))
        jac[:, iu, iu], jac[:, iu, iv], jac[:, iu, ia] = c, -s, -slope * (u * s + v * c)
        jac[:, iv, iu], jac[:, iv, iv], jac[:, iv, ia] = s, c, slope * (u * c - v * s)
        jac[:, ia, ia] = 1.0
        return jac


class Bend(_Origin, _RateDeformer):
    """Barr's global bend: the centre line along ``axis`` bends toward ``toward``.

    With ``y`` the coordinate along ``axis``, ``z`` the one along ``toward``
    (Barr's names), ``k`` the ``rate``, ``y0`` the ``center`` and
    ``[y_min, y_max]`` the ``bounds``::

        y^ = clamp(y, y_min, y_max),  theta = k (y^ - y0),  C = cos theta,  S = sin theta
        Y = -S (z - 1/k) + y0 + C (y - y^)
        Z =  C (z - 1/k) + 1/k + S (y - y^)

    and the third coordinate is unchanged.  Inside the region the plane
    ``z = 0`` wraps onto the circle of radius ``1/k`` centred at
    ``(y0, 1/k)``; outside it, material continues rigidly along the end
    tangent ``(C, S)``.  The Jacobian in ``(y, z)`` is
    ``[[C (1 - k^ z), -S], [S (1 - k^ z), C]]`` with ``k^ = k`` inside and 0
    outside; ``det J = 1 - k^ z``.  So across the region's ends the map is
    continuous and the direction of ``dF/dy`` is continuous (G1), but its
    length jumps by the factor ``1 - k z``: the map is C1 there only on the
    centre plane ``z = 0``.  The terms
    ``sin(theta)/k`` and ``(1 - cos theta)/k`` are evaluated as
    ``(y^ - y0) sinc`` forms, so ``k -> 0`` tends to the identity without
    division by zero; ``k < 0`` bends toward ``-toward``.

    Parameters
    ----------
    axis : {"x", "y", "z"} or int
        Direction of the centre line (Barr: y).
    toward : {"x", "y", "z"} or int
        Direction it bends toward (Barr: z); the bend is about the third axis.
    rate : float
        Curvature ``k`` of the bent centre line (1 / radius); the total bend
        angle is ``k (y_max - y_min)``.
    center : float
        ``y0``, the axis coordinate where the bend is centred (no motion there).
    bounds : (2,) float, optional
        ``(y_min, y_max)``; default unbounded (the whole axis bends).
    origin : (3,) float, optional
        A point the axis passes through (default: the world origin); the map
        acts on ``x - origin`` and ``center``, ``bounds`` and the profile are
        measured from it, so a model away from the world origin needs no
        ``Compose([Affine, ..., Affine])`` sandwich.

    Notes
    -----
    The pose is ``{"rate": float}`` (a bare number is accepted); ``rest`` is
    ``{"rate": 0.0}``; ``rate`` is the default pose (``pose=True``), left out
    of the fingerprint.  ``center`` may lie outside ``bounds``; Barr places it
    inside.

    References
    ----------
    .. [1] A. H. Barr, "Global and local deformations of solid primitives",
       SIGGRAPH '84, 1984.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> d = lattices.Bend("y", "z", rate=1.0, bounds=(0.0, np.pi / 2))
    >>> d([[0.0, np.pi / 2, 0.0]]).round(12).tolist()   # a quarter circle of radius 1
    [[0.0, 1.0, 1.0]]
    """

    dim = 3

    parameters = (
        _axis_param(default="y", doc="the direction of the centre line (Barr: y)"),
        _axis_param("toward", "z", doc="the direction the centre line bends toward (Barr: z)"),
        _rate_param("the curvature k of the bent centre line (1 / its radius)"),
        _CENTER,
        _BOUNDS,
        _ORIGIN,
    )

    def __init__(self, axis="y", toward="z", rate=0.0, center=0.0, bounds=None, origin=None):
        if toward == axis:
            raise InputError(f"`toward` must differ from `axis`, both are {axis!r}")
        self.axis = _axis(axis, "axis")
        self.toward = _axis(toward, "toward")
        self.about = 3 - self.axis - self.toward
        self.center = center
        self.bounds = bounds
        self._set_origin(origin)
        super().__init__(rate)

    def _terms(self, points, pose):
        y, z = points[:, self.axis], points[:, self.toward]
        clamped, within = _clamp(y, self.bounds)
        k = pose["rate"]
        arc = clamped - self.center
        theta = k * arc
        c, s = np.cos(theta), np.sin(theta)
        if theta.size == 0 or np.abs(theta).max() < SERIES_ANGLE:
            # k -> 0 (or k = 0): the series of sin(theta)/theta and (1 - cos theta)/theta.
            square = theta * theta
            sin_over_k = arc * (1.0 - square / 6.0 * (1.0 - square / 20.0))
            versine_over_k = arc * theta * (0.5 - square / 24.0 * (1.0 - square / 30.0))
        else:
            sin_over_k = s / k
            half = np.sin(0.5 * theta)
            versine_over_k = 2.0 * half * half / k
        return y, z, clamped, within, k, c, s, sin_over_k, versine_over_k

    def _local_map(self, points, pose):
        if pose["rate"] == 0.0:
            return points.copy()
        y, z, clamped, _, _, c, s, sin_over_k, versine_over_k = self._terms(points, pose)
        excess = y - clamped
        out = points.copy()
        out[:, self.axis] = self.center + sin_over_k - s * z + c * excess
        out[:, self.toward] = c * z + versine_over_k + s * excess
        return out

    def _local_jacobian(self, points, pose):
        _, z, _, within, k, c, s, _, _ = self._terms(points, pose)
        stretch = 1.0 - k * z if within is None else np.where(within, 1.0 - k * z, 1.0)
        ia, it, ib = self.axis, self.toward, self.about
        jac = np.zeros((points.shape[0], 3, 3))
        jac[:, ia, ia], jac[:, ia, it] = c * stretch, -s
        jac[:, it, ia], jac[:, it, it] = s * stretch, c
        jac[:, ib, ib] = 1.0
        return jac


def _parts(value, name: str) -> tuple:
    """A non-empty sequence of analytic deformers of one dimension, as a tuple."""
    if isinstance(value, AnalyticDeformer) or not isinstance(value, Sequence) or isinstance(value, str):
        raise InputError(f"`{name}` must be a sequence of analytic deformers, got {type(value).__name__}")
    parts = tuple(value)
    if not parts:
        raise InputError(f"`{name}` must not be empty")
    for i, d in enumerate(parts):
        if not isinstance(d, AnalyticDeformer):
            raise InputError(f"`{name}[{i}]` must be an analytic deformer (Affine, Taper, Twist, Bend, "
                             f"Compose), got {type(d).__name__}")
    dims = {d.dim for d in parts}
    if len(dims) != 1:
        raise InputError(f"`{name}` must share one dimension, got {sorted(dims)}")
    return parts


class Compose(AnalyticDeformer):
    """Compound deformation: apply ``deformers`` in order, ``F = F_m o ... o F_1``.

    The Jacobian follows the chain rule,
    ``J(x) = J_m(x_{m-1}) ... J_2(x_1) J_1(x)`` with ``x_i = F_i(x_{i-1})``.

    Parameters
    ----------
    deformers : sequence of AnalyticDeformer
        At least one; all of the same dimension.  The first is applied first.

    Notes
    -----
    The pose is a tuple with one pose per deformer (each in that deformer's
    own form); ``rest`` is the tuple of their rests, and the default pose is
    the tuple of their stored parameters.

    References
    ----------
    .. [1] A. H. Barr, "Global and local deformations of solid primitives",
       SIGGRAPH '84, 1984 (compound deformations by composition).

    Examples
    --------
    >>> import numpy as np, lattices
    >>> d = lattices.Compose([lattices.Twist("z", np.pi / 2), lattices.Affine(offset=[0.0, 0.0, 1.0])])
    >>> d([[1.0, 0.0, 1.0]]).round(12).tolist()
    [[0.0, 1.0, 2.0]]
    """

    parameters = (
        Param("deformers", "deformers", check=_parts,
              doc="the analytic deformers applied in order, the first first"),
    )

    def __init__(self, deformers):
        self.dim = deformers[0].dim
        self.deformers = deformers
        super().__init__(tuple(d.pose for d in deformers))

    @property
    def rest(self):
        """The tuple of the deformers' rest poses."""
        return tuple(d.rest for d in self.deformers)

    def _identity(self):
        # The parts' own parameters are this map's default pose, as they are theirs: the
        # fingerprint is made of the parts' fingerprints, which leave those out.
        return {"deformers": [d.fingerprint for d in self.deformers]}

    def check_pose(self, pose):
        if isinstance(pose, (Mapping, str)) or not isinstance(pose, Sequence) or len(pose) != len(self.deformers):
            raise InputError(f"`pose` must be a sequence of {len(self.deformers)} poses (one per deformer), "
                             f"got {type(pose).__name__}")
        return tuple(d.check_pose(p) for d, p in zip(self.deformers, pose))

    def _map(self, points, pose):
        for d, p in zip(self.deformers, pose):
            points = d._map(points, p)
        return points

    def _jacobian(self, points, pose):
        jac = None
        for d, p in zip(self.deformers, pose):
            step = d._jacobian(points, p)
            jac = step if jac is None else step @ jac
            points = d._map(points, p)
        return jac

    # The products follow the chain rule through the parts (lattices.sensitivities), so each part
    # brings its own derivative (exact for Affine, differences for the Barr maps).
    def _vjp(self, binding, pose, cotangent):
        return tuple(chain_vjp(self.deformers, binding, pose, cotangent))

    def _jvp(self, binding, pose, tangent):
        return chain_jvp(self.deformers, binding, pose, tangent)
