"""Wires: curve-driven deformation (Singh & Fiume 1998).

A wire is the tuple ``<W, R, r, s, f>``: the wire curve ``W`` that the user
moves, its reference copy ``R`` (the curve at bind time, same type and
parameterisation), a radius of influence ``r`` (animation packages call it
the *dropoff distance*), a radial scale ``s`` and a falloff ``f: R+ -> [0, 1]``
with ``f(0) = 1`` and ``f(x) = 0`` for ``x >= 1``.

Binding, once per point ``P``::

    p_R = argmin_u |P - R(u)|               (ties: the least parameter)
    F   = f(|P - R(p_R)| / r(p_R))

Deformation, in the paper's order (``F`` as bound, ``t_R``, ``t_W`` the unit
tangents of ``R`` and ``W`` at ``p_R``)::

    scale:      P1 = R + (1 + (s - 1) F) (P - R)
    twist:      P2 = R + Rot(t_R, tau F) (P1 - R)
    rotation:   P3 = R + Rot(t_R x t_W, rotation * angle(t_R, t_W) F) (P2 - R)
    translate:  P' = P3 + F (W(p_R) - R(p_R))

Several wires are blended by `WireDeformer` from their displacements
``dP_i = P'_i - P``: by magnitude (``sum |dP_i|^m dP_i / sum |dP_i|^m``), by
proximity (weights ``F_i^k``, the *local influence*) or additively (Maya's
*crossing effect* 1).  `Locator` values vary ``r``, ``s``, the twist ``tau``
and an envelope along a wire; a *domain curve* (Maya's *holder*) bounds the
region of influence by a second curve.

References
----------
.. [1] K. Singh, E. Fiume, "Wires: a geometric deformation technique",
   SIGGRAPH '98, 405-414, 1998, doi:10.1145/280814.280946.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from .._kernels import curves as kernels
from .._kernels.curves import add_blend, wire_blend
from ..core import Binding, Deformer, as_point_source, chunks
from ..declared import Declared, Param
from ..errors import DegenerateError, InputError, as_array, as_count, as_positive, check_choice
from ..geometry.curves import CURVE_KINDS, Curve, curve_of_kind, principal_axis_curve
from ..geometry.falloff import FALLOFFS, check_falloff, falloff_values
from ..glossary import DEFAULT_CURVE_CONTROLS
from ..geometry.normals import cofactor_normals
from ..threads import thread_map

__all__ = ["Wire", "WireDeformer", "Locator", "CurvatureWarning", "FALLOFFS", "MODES"]

#: How `WireDeformer` combines the displacements of several wires (its ``mode``).
MODES = ("magnitude", "local", "additive")
#: `wire_blend`'s number of each mode.
_MODE_NUMBERS = {"additive": 0, "magnitude": 1, "local": 2}
#: Start of the running log-weight of `wire_blend`: below any real one (``exp(_NO_WEIGHT - w)`` is 0).
_NO_WEIGHT = -1e300
#: What a domain curve does on the other side of the wire from it.
OTHER_SIDES = ("radius", "none")
#: How the reach changes between the two sides of a wire with a domain curve.
DOMAIN_EDGES = ("sharp", "smooth")
#: Central-difference step of `jacobian`, relative to the references' extent.
JACOBIAN_STEP = 1e-6
#: Radius-of-curvature samples per curve piece for the curvature warning.
CURVATURE_SAMPLES = 16
#: Points a thinned mesh path keeps by default (`Wire.along_path`, `Wire.from_boundary`).
PATH_CONTROLS = DEFAULT_CURVE_CONTROLS
#: Default radius of a wire built from mesh geometry, as a fraction of its curve's length.
PATH_RADIUS = 0.1
#: Samples per curve in `Wire.picture_net`.
PICTURE_SAMPLES = 96


class CurvatureWarning(UserWarning):
    """The radius of influence exceeds the reference curve's radius of curvature."""


# -- falloffs and locators ---------------------------------------------------------------


def _finite(value, name):
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be a finite number, got {value!r}") from None
    if not np.isfinite(number):
        raise InputError(f"`{name}` must be a finite number, got {value!r}")
    return number


def _curve_parameter(value, name):
    t = _finite(value, name)
    if not 0.0 <= t <= 1.0:
        raise InputError(f"`{name}` must lie in [0, 1], got {value!r}")
    return t


class Locator(Declared):
    """Wire parameters set at one parameter ``t`` of the wire and interpolated between.

    Each value left ``None`` is not set here; between the locators that set
    it (and the wire's own value at the ends of the wire, as Maya's two
    implicit end locators do, unless a locator sits there), a value is
    interpolated C1 by smoothstep weights, ``v = v_j + (v_{j+1} - v_j)
    (3 a^2 - 2 a^3)`` with ``a`` the fraction of the way from ``t_j`` to
    ``t_{j+1}``: it never leaves the range of its two neighbours, so a
    positive radius stays positive (the paper only says "interpolated";
    smoothstep is our choice).  On closed wires the end value sits at
    ``t = 0 = 1``.

    Parameters
    ----------
    t : float
        Wire parameter in [0, 1].
    radius : float, optional
        Radius of influence ``r`` here (> 0; Maya's locator *percentage*
        times the dropoff distance).
    scale : float, optional
        Radial scale ``s`` here.
    twist : float, optional
        Twist ``tau`` here, in radians about the reference tangent (default 0).
    envelope : float, optional
        Multiplier of ``F`` here (default 1): 0 switches the wire off locally.

    Examples
    --------
    >>> Locator(0.5, radius=2.5, twist=0.3)
    Locator(t=0.5, radius=2.5, twist=0.3)
    """

    parameters = (
        Param("t", "scalar", check=_curve_parameter, doc="where on the wire, in [0, 1]"),
        Param("radius", "distance", None, check=as_positive, doc="the wire's radius of influence here"),
        Param("scale", "scalar", None, check=_finite, doc="the wire's radial scale here"),
        Param("twist", "scalar", None, check=_finite, doc="the twist here, radians about the wire's tangent"),
        Param("envelope", "scalar", None, check=_finite, doc="the share of the wire's influence kept here"),
    )

    def __init__(self, t, radius=None, scale=None, twist=None, envelope=None):
        self.t, self.radius, self.scale, self.twist, self.envelope = t, radius, scale, twist, envelope


def _profile(locators, name, default, closed):
    """``(knots, values)`` of one locator quantity, or None when no locator sets it."""
    pairs = sorted((loc.t, getattr(loc, name)) for loc in locators if getattr(loc, name) is not None)
    if not pairs:
        return None
    knots = [t for t, _ in pairs]
    values = [v for _, v in pairs]
    if closed and knots[-1] == 1.0:
        knots, values = [0.0] + knots[:-1], [values[-1]] + values[:-1]
    if knots[0] > 0.0:
        knots, values = [0.0] + knots, [default] + values
    if knots[-1] < 1.0:
        knots, values = knots + [1.0], values + [values[0] if closed else default]
    return np.array(knots), np.array(values)


def _interpolate(profile, t):
    """Smoothstep (C1) interpolation of ``(knots, values)`` at ``t`` in [0, 1]."""
    knots, values = profile
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    a = (t - knots[j]) / (knots[j + 1] - knots[j])
    return values[j] + (values[j + 1] - values[j]) * (a * a * (3.0 - 2.0 * a))


# -- curve helpers -------------------------------------------------------------------------


def _check_curve(curve, name):
    if not isinstance(curve, Curve):
        raise InputError(f"`{name}` must be a Curve (Polyline, CatmullRom, BSplineCurve), got {type(curve).__name__}")
    return curve


def _rotation_share(value, name):
    share = _finite(value, name)
    if not 0.0 <= share <= 1.0:
        raise InputError(f"`{name}` must lie in [0, 1], got {value!r}")
    return share


def _as_locators(locators, name):
    if isinstance(locators, Locator) or not isinstance(locators, Sequence) or isinstance(locators, str):
        raise InputError(f"`{name}` must be a sequence of Locator, got {type(locators).__name__}")
    for i, loc in enumerate(locators):
        if not isinstance(loc, Locator):
            raise InputError(f"`{name}[{i}]` must be a Locator, got {type(loc).__name__}")
    return tuple(locators)


def _curvature_radius(curve, t):
    """Radius of curvature ``|C'|^3 / |C' x C''|`` at ``t`` (inf where straight)."""
    first, second = curve.evaluate(t, 1), curve.evaluate(t, 2)
    cross = np.linalg.norm(np.cross(first, second), axis=1)
    speed = np.linalg.norm(first, axis=1)
    with np.errstate(divide="ignore"):
        return np.where(cross > 0, speed ** 3 / np.where(cross > 0, cross, 1.0), np.inf)


def _fit_curve(points, closed, kind, controls, name):
    """A curve of ``kind`` through a vertex chain thinned to ``controls`` points by arc length."""
    check_choice(kind, "kind", CURVE_KINDS)
    ends = np.vstack([points, points[:1]]) if closed else points
    steps = np.linalg.norm(np.diff(ends, axis=0), axis=1)
    keep = np.r_[True, steps > 0] if not closed else np.r_[steps[-1:] > 0, steps[:-1] > 0]
    points = points[keep]
    ends = np.vstack([points, points[:1]]) if closed else points
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(ends, axis=0), axis=1))]
    if s[-1] <= 0:
        raise DegenerateError(f"`{name}`: the vertex path has zero length")
    if controls is not None:
        if isinstance(controls, bool) or not isinstance(controls, (int, np.integer)) or controls < 2:
            raise InputError(f"`controls` must be an integer >= 2, got {controls!r}")
        count = int(controls)
        if count < points.shape[0]:
            at = np.linspace(0.0, s[-1], count + (1 if closed else 0))[: count]
            points = np.stack([np.interp(at, s, ends[:, k]) for k in range(3)], axis=1)
    return curve_of_kind(points, kind, closed=closed)


def _mesh_edges(mesh):
    faces = mesh.faces
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(edges, axis=0, return_counts=True)


# -- the deformers ---------------------------------------------------------------------------


def _add_rows(points, rows, num, den, normalise):
    """A copy of ``points`` with the blended displacements added to ``rows`` (see `add_blend`)."""
    out = points.copy()
    add_blend(rows, num, den, normalise, out)
    return out


class _DifferencedJacobian:
    """`jacobian` and `transform_normals` by central differences of bind + deform."""

    def _extent(self) -> float:
        raise NotImplementedError

    def jacobian(self, binding: Binding, pose=None) -> np.ndarray:
        """Jacobian of the deformation at the bound points, by central differences.

        ``J[:, :, j] = (D(P + h e_j) - D(P - h e_j)) / 2h`` with ``D`` the
        deformation (bind and deform) and ``h`` = `JACOBIAN_STEP` times the
        references' extent.  The closest parameter ``p_R`` has no closed-form
        derivative worth its cost, so differences are used; they are
        accurate to about ``1e-6`` relative where the map is smooth, and
        meaningless across a jump of ``p_R`` (the medial set of ``R``).

        Parameters
        ----------
        binding : Binding
            From ``self.bind``.
        pose : optional
            As for ``deform`` (default ``self.pose``).

        Returns
        -------
        (n, 3, 3) float
            ``J[p, i, j] = dP'_i / dP_j``.
        """
        self.deform(binding, pose)            # validates the binding and the pose
        pose = self.check_pose(self.pose if pose is None else pose)
        points = binding.points
        h = JACOBIAN_STEP * self._extent()
        steps = np.eye(3) * h
        probe = np.concatenate([points[:, None, :] + steps[None], points[:, None, :] - steps[None]], axis=1)
        moved = self._deform(self._bind(probe.reshape(-1, 3)), pose).reshape(-1, 6, 3)
        return np.transpose((moved[:, :3] - moved[:, 3:]) / (2.0 * h), (0, 2, 1))

    def transform_normals(self, binding: Binding, normals, pose=None) -> np.ndarray:
        """Unit normals of a surface through the bound points after the deformation.

        ``n' = J^-T n / |J^-T n|``, computed as ``sign(det J) cof(J) n`` from
        `jacobian`.

        Parameters
        ----------
        binding : Binding
            From ``self.bind`` of the surface's points.
        normals : (n, 3) float
            Their normals (any non-zero length).
        pose : optional
            As for ``deform``.

        Returns
        -------
        (n, 3) float
        """
        normals = as_array(normals, "normals", shape=(binding.n_points if isinstance(binding, Binding) else None, 3))
        return cofactor_normals(self.jacobian(binding, pose), normals)


class Wire(_DifferencedJacobian, Deformer):
    """One wire ``<W, R, r, s, f>`` (Singh & Fiume 1998), usable as a deformer on its own.

    Binding stores, for each point within reach, the closest parameter
    ``p_R`` on the reference ``R`` (`Curve.closest_within`: the global
    closest point, ties to the least parameter; past the ends of an open
    curve ``p_R`` clamps to the end, so the region is capped by half-balls
    and the offset has a component along the end tangent), the offset ``P -
    R(p_R)``, the unit tangent of ``R`` and the influence ``F = e(p_R)
    f(|P - R(p_R)| / r(p_R))`` (``e`` the locators' envelope).  Deformation
    applies the four steps of the module notes with ``W`` and its tangent
    evaluated at the bound parameters only.

    Parameters
    ----------
    curve : Curve
        The reference curve ``R``: a `Polyline`, `CatmullRom` or
        `BSplineCurve`, open or closed (the wire's rest state).
    radius : float
        ``r`` (the dropoff distance), > 0: points at ``|P - R(p_R)| >= r``
        are not influenced.  Locators may vary it along the wire.
    scale : float
        ``s``, the radial scale about ``R(p_R)``: 1 none, 0 collapses the
        cross-section onto the wire where ``F = 1``, negative inverts it.
    rotation : float
        In [0, 1]: the share of the tangent-alignment angle applied (Maya's
        *rotation*): 0 translation and scale only, 1 full tangency.
    falloff : {"smooth", "cubic", "linear", "none"} or callable
        ``f`` on ``x in [0, 1]``, a profile of `lattices.geometry.falloff`:
        ``(1 - x^2)^2`` (default; C1, so the deformed space is C1 where
        ``p_R`` is smooth), ``1 - 3x^2 + 2x^3`` (C1), ``1 - x`` (creases at
        the wire and at the radius) or 1 (a cut at the radius).  A callable
        maps an array of ``x`` to values in [0, 1] and must be 1 at 0 and 0
        at 1; it is 0 beyond 1 whatever it returns there.
    locators : sequence of Locator
        Radius, scale, twist ``tau`` and envelope set at parameters along
        the wire and interpolated C1 between them.
    domain : Curve, optional
        A domain curve ``D`` (Maya's *holder*).  With ``p_D`` the closest
        parameter of ``P`` on ``D``, on ``D``'s side of the wire
        (``(P - R(p_R)) . (D(p_D) - R(p_R)) > 0``) the influence is
        ``f(|P - R(p_R)| / |R(p_R) - D(p_D)|)``: the region is the band
        between ``R`` and ``D``, and nothing on or beyond ``D`` moves.
    other_side : {"radius", "none"}
        With a domain curve, points on the other side of the wire use the
        radius (``"radius"``, default) or are not influenced (``"none"``).
        The default keeps the wire's own reach there, so a domain curve
        limits only the side it is on.
    domain_edge : {"sharp", "smooth"}
        ``"sharp"`` (default) is the formula above: the reach jumps from
        ``|R - D|`` to the other side's (``r`` or 0) across the plane through
        ``R(p_R)`` perpendicular to ``D(p_D) - R(p_R)``, so points offset along
        that plane (past the ends of an open wire, or off a surface through
        both curves) can tear.  ``"smooth"`` (our variant, not the paper's)
        blends the reach by the cosine ``c`` between ``P - R(p_R)`` and
        ``D(p_D) - R(p_R)``: ``other + (|R - D| - other) (3c^2 - 2c^3)`` for
        ``c > 0``, which is continuous and still exactly ``|R - D|`` for points
        on ``D`` (``c = 1``).

    Warns
    -----
    CurvatureWarning
        When ``r(t)`` exceeds ``R``'s radius of curvature somewhere (curves
        of degree >= 2): there the closest point jumps on the concave side and
        the deformed space can tear.  A `Polyline`'s curvature sits at its
        vertices, where ``p_R`` jumps on the inner side of every bend at any
        radius; no warning is given for it.

    Notes
    -----
    The pose is the deformed wire ``W``: a curve of the same type, options
    and number of control points as ``curve`` (so the same
    parameterisation; anything else is an `InputError`), or its ``(m, 3)``
    control points, or a dict ``{"curve": W, "strength": g}``.  ``g``
    (default 1) is the share of the wire's own radial scale and twist
    applied (``s - 1`` and ``tau`` are multiplied by ``g``): those act even
    when ``W = R`` (a wire with ``s != 1`` swells what it holds without
    moving), so ``rest`` is ``R`` with ``g = 0``, and ``deform(bind(P),
    rest)`` returns ``P`` for every ``r``, ``s``, locator and domain curve.
    ``self.pose`` (used when no pose is given) is ``R`` with ``g = 1``.

    The twist is measured about the *reference* tangent before the
    alignment rotation (the paper does not fix its place).  The alignment is
    the smallest rotation taking ``t_R`` to ``t_W`` (axis ``t_R x t_W``,
    positive angle); antiparallel tangents turn by ``pi`` about the axis
    perpendicular to ``t_R`` and to the coordinate axis least aligned with
    it.  A rigid motion of ``W`` is therefore reproduced at ``F = 1`` only up
    to a turn about the tangent, as in the paper; twist comes from locators.
    ``W`` stretching along itself reaches points only through the
    translation.  A deformed wire with coincident consecutive control
    points is refused (`DegenerateError`); at a cusp of ``W`` (``W' = 0``)
    the rotation step is skipped.

    References
    ----------
    .. [1] K. Singh, E. Fiume, "Wires: a geometric deformation technique",
       SIGGRAPH '98, 405-414, 1998.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> R = lattices.Polyline([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    >>> wire = lattices.Wire(R, radius=0.5)
    >>> points = np.array([[1.0, 0.0, 0.0], [1.0, 0.25, 0.0], [1.0, 2.0, 0.0]])
    >>> W = R.control_points + [0.0, 0.0, 1.0]               # lift the wire
    >>> wire.deform(wire.bind(points), W).round(4).tolist()
    [[1.0, 0.0, 1.0], [1.0, 0.25, 0.5625], [1.0, 2.0, 0.0]]
    """

    parameters = (
        Param("curve", "curve", check=_check_curve, formerly=("reference",), doc="the reference curve R"),
        Param("radius", "distance", check=as_positive, doc="the radius of influence r (the dropoff distance)"),
        Param("scale", "scalar", 1.0, check=_finite, doc="the radial scale s"),
        Param("rotation", "scalar", 1.0, check=_rotation_share, doc="the share of the tangent alignment applied"),
        Param("falloff", "profile", "smooth", choices=FALLOFFS, check=check_falloff),
        Param("locators", "sequence", (), check=_as_locators),
        Param("domain", "curve", None, check=_check_curve),
        Param("other_side", "choice", "radius", choices=OTHER_SIDES),
        Param("domain_edge", "choice", "sharp", choices=DOMAIN_EDGES),
    )

    def __init__(self, curve, radius, scale=1.0, rotation=1.0, falloff="smooth", locators=(),
                 domain=None, other_side: str = "radius", domain_edge: str = "sharp"):
        ts = sorted(loc.t for loc in locators)
        if len(set(ts)) < len(ts) or (curve.closed and 0.0 in ts and 1.0 in ts):
            raise InputError(f"`locators` must sit at distinct parameters, got t = {ts}")
        self.curve = curve
        self.radius = radius
        self.scale = scale
        self.rotation = rotation
        self.falloff = falloff
        self.locators = locators
        self.domain = domain
        self.other_side = other_side
        self.domain_edge = domain_edge
        self._profiles = {name: _profile(locators, name, default, curve.closed)
                          for name, default in (("radius", radius), ("scale", scale), ("twist", 0.0),
                                                ("envelope", 1.0))}
        radius_profile = self._profiles["radius"]
        self.max_radius = radius if radius_profile is None else float(radius_profile[1].max())
        self._rest = {"curve": curve.control_points, "strength": 0.0}
        self._warn_curvature()

    @classmethod
    def around(cls, points, controls=None, padding=0.05, radius=None, kind: str = "catmull_rom",
               **options) -> "Wire":
        """A straight wire along the principal axis of a point set, reaching every point.

        The wire has ``controls`` evenly spaced control points on the segment
        of the points' principal axis (the direction of greatest spread,
        `lattices.geometry.curves.principal_axis_curve`) that spans their projections,
        extended by ``padding`` times that span at each end.  For a wire
        along a path on a mesh, see `along_path` and `from_boundary`.

        Parameters
        ----------
        points : (n, 3) float, Mesh, pyvista dataset or trimesh
            The points (a mesh's vertices) to fit.
        controls : int, optional
            Control points of the wire, >= 2; default
            `lattices.glossary.DEFAULT_CURVE_CONTROLS` (8).
        padding : float
            The margin beyond the points at both ends, and added to the
            default radius, a fraction of the wire's span.
        radius : float, optional
            Default: the largest distance of a point from the wire plus
            ``padding`` times the wire's length, so every point is influenced.
        kind : {"catmull_rom", "bspline", "polyline"}
            The curve type (`lattices.geometry.curves.curve_of_kind`).
        **options
            Passed to `Wire` (``scale``, ``falloff``, ``locators`` ...).

        Examples
        --------
        >>> import numpy as np, lattices
        >>> points = np.random.default_rng(0).normal(size=(200, 3)) * [3.0, 0.5, 0.5]
        >>> wire = lattices.Wire.around(points, controls=6)
        >>> wire.curve.control_points.shape, bool(wire.bind(points).inside.all())
        ((6, 3), True)
        """
        points = as_point_source(points, "points", dim=3).points
        padding = as_positive(padding, "padding", allow_zero=True)
        count = DEFAULT_CURVE_CONTROLS if controls is None else as_count(controls, "controls", minimum=2)
        curve, reach = principal_axis_curve(points, count, padding, kind)
        return cls(curve, reach + padding * curve.length if radius is None else radius, **options)

    # -- pose and identity --------------------------------------------------------------
    @property
    def rest(self) -> dict:
        """``{"curve": R's control points (m, 3), "strength": 0.0}``: deforms nothing."""
        return {"curve": self._rest["curve"], "strength": 0.0}

    @property
    def pose(self) -> dict:
        """``R`` with the wire's scale and twist in full: ``{"curve": ..., "strength": 1.0}``."""
        return {"curve": self._rest["curve"], "strength": 1.0}

    @property
    def control_edges(self) -> np.ndarray:
        """``(E, 2)`` consecutive control points of ``R`` (for drawing its control polygon)."""
        m = self.curve.control_points.shape[0]
        first = np.arange(m if self.curve.closed else m - 1)
        return np.c_[first, (first + 1) % m]

    def picture_net(self, pose=None) -> dict:
        """What `lattices.viz` draws: the posed wire's control polygon, the wire and the domain curve.

        Returns the dict of `lattices.viz.net_of` (``"points"``, ``"edges"``,
        ``"curves"``) for ``pose`` (default: rest).
        """
        curve = self._posed_curve(pose)
        t = np.linspace(0.0, 1.0, PICTURE_SAMPLES)
        curves = [curve.evaluate(t)] + ([] if self.domain is None else [self.domain.evaluate(t)])
        return {"points": np.array(curve.control_points), "edges": self.control_edges, "curves": curves}

    def _posed_curve(self, pose) -> Curve:
        if pose is None:
            return self.curve
        controls = self.check_pose(pose)["curve"]
        return self.curve if np.array_equal(controls, self.curve.control_points) else \
            self.curve.with_control_points(controls)

    def _extent(self) -> float:
        return float(np.ptp(self.curve._dense, axis=0).max())

    def check_pose(self, pose, name: str = "pose"):
        """Validate a pose: ``{"curve": W's (m, 3) control points, "strength": float}``.

        What it returns is a pose it accepts again unchanged.
        """
        strength = 1.0
        if isinstance(pose, Mapping):
            unknown = sorted(set(pose) - {"curve", "strength"})
            if unknown or "curve" not in pose:
                raise InputError(f"`{name}` must be a curve, (m, 3) control points or a dict with 'curve' and "
                                 f"optional 'strength'; got keys {sorted(pose)}")
            strength = _finite(pose.get("strength", 1.0), f"{name}['strength']")
            pose = pose["curve"]
        reference = self.curve
        if isinstance(pose, Curve):
            same = (type(pose) is type(reference) and pose.closed == reference.closed
                    and pose.degree == reference.degree
                    and pose.control_points.shape == reference.control_points.shape)
            if not same:
                raise InputError(f"`{name}` must be a curve parameterised like the wire's curve, a "
                                 f"{type(reference).__name__} of {reference.control_points.shape[0]} points "
                                 f"(closed={reference.closed}, degree {reference.degree}); got {pose!r} "
                                 f"(degree {pose.degree})")
            return {"curve": pose.control_points, "strength": strength}
        controls = as_array(pose, name)
        if controls.shape != reference.control_points.shape:
            raise InputError(f"`{name}` must be {reference.control_points.shape[0]} control points of shape "
                             f"{reference.control_points.shape} (the wire curve's parameterisation), "
                             f"got shape {controls.shape}")
        if not np.array_equal(controls, reference.control_points):
            try:
                reference.check_control_points(controls, name)
            except DegenerateError as exc:
                raise DegenerateError(f"`{name}`: the deformed wire is degenerate: {exc}") from None
        return {"curve": controls, "strength": strength}

    def _pose_coefficients(self, controls) -> np.ndarray:
        """The piece coefficients of the deformed wire ``W`` through checked ``controls``."""
        curve = self.curve
        return curve._coef if np.array_equal(controls, curve.control_points) else curve._coefficients(controls)

    # -- binding ------------------------------------------------------------------------
    def _warn_curvature(self):
        reference = self.curve
        if reference.degree < 2:
            return
        count = reference.n_pieces * CURVATURE_SAMPLES
        t = np.arange(count + (0 if reference.closed else 1)) / count
        bending = _curvature_radius(reference, t)
        radius = self._values("radius", t)
        over = radius > bending
        if over.any():
            worst = int(np.argmin(bending))
            warnings.warn(f"`radius` (up to {radius.max():.4g}) exceeds the reference curve's radius of curvature "
                          f"(min {bending[worst]:.4g} at t = {t[worst]:.4g}): the closest point jumps there and the "
                          f"deformed space can tear", CurvatureWarning, stacklevel=4)

    def _values(self, name, t):
        profile = self._profiles[name]
        if profile is None:
            default = {"radius": self.radius, "scale": self.scale, "twist": 0.0, "envelope": 1.0}[name]
            return np.full(t.shape, default)
        return _interpolate(profile, t)

    def _domain_reach(self) -> float:
        """A bound on ``|R(p_R) - D(p_D)|``: the farthest pair of points of the two curves' boxes."""
        boxes = []
        for curve in (self.curve, self.domain):
            slack = float(curve.chord_deviation.max()) if curve.degree > 1 else 0.0
            dense = curve._dense
            boxes.append((dense.min(axis=0) - slack, dense.max(axis=0) + slack))
        (lo0, hi0), (lo1, hi1) = boxes
        return float(np.linalg.norm(np.maximum(np.abs(hi1 - lo0), np.abs(hi0 - lo1))))

    def _bind_arrays(self, points) -> dict:
        """Per-point arrays of the bound points (``index`` into ``points``)."""
        reference = self.curve
        reach = self.max_radius if self.domain is None else max(self.max_radius, self._domain_reach())
        index, t, foot, distance = reference._closest_within(np.ascontiguousarray(points, dtype=np.float64), reach)
        x = distance / self._values("radius", t)
        if self.domain is not None and index.size:
            _, held, _ = self.domain.closest(points[index])
            gap = held - foot
            width = np.linalg.norm(gap, axis=1)
            along = np.einsum("ij,ij->i", points[index] - foot, gap)
            side = (along > 0) & (width > 0)
            base = self._values("radius", t) if self.other_side == "radius" else np.zeros(t.size)
            reach = np.where(side, width, base)
            if self.domain_edge == "smooth":
                with np.errstate(divide="ignore", invalid="ignore"):
                    c = np.where(side, along / np.where(side, width * distance, 1.0), 0.0)
                c = np.clip(c, 0.0, 1.0)
                reach = base + (width - base) * (c * c * (3.0 - 2.0 * c))
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.where(reach > 0, distance / np.where(reach > 0, reach, 1.0), np.inf)
        weight = falloff_values(self.falloff, x)
        if self._profiles["envelope"] is not None:
            weight = weight * self._values("envelope", t)
        keep = weight != 0
        index, t, foot, weight = index[keep], t[keep], foot[keep], weight[keep]
        tangent = np.empty((t.size, 3))

        def tangents(rows):              # numpy releases the GIL: chunks on threads, row by row the same bits
            tangent[rows] = reference.unit_tangent(t[rows])

        thread_map(tangents, chunks(t.size, kernels.ROWS))
        arrays = {"index": index, "t": t, "offset": points[index] - foot, "tangent": tangent, "weight": weight}
        for name in ("scale", "twist"):
            arrays[name] = self._values(name, t) if self._profiles[name] is not None else \
                np.array([self.scale if name == "scale" else 0.0])
        return arrays

    def _bind(self, points):
        arrays = self._bind_arrays(points)
        inside = np.zeros(points.shape[0], dtype=bool)
        inside[arrays["index"]] = True
        return self._binding(points, inside, arrays=arrays)

    # -- deformation --------------------------------------------------------------------
    def _accumulate(self, arrays, slot, pose, mode, exponent, num, den, top):
        """Add this wire's displacements of the bound rows into the blend sums (see `wire_blend`).

        The rows run in chunks of `lattices._kernels.curves.ROWS` through
        `thread_map`.  A wire's slots are increasing (its bound rows are), so
        each chunk updates its own slots, and each slot gets one update from
        this wire whatever the thread count: the bits do not depend on it.
        Slots that are not increasing (not a binding of this library) run in
        one call.
        """
        t = arrays["t"]
        n = t.size
        strength, exponent = float(pose["strength"]), float(exponent)
        coef, reference = self._pose_coefficients(pose["curve"]), self.curve._coef
        offset, tangent, weight, scale, twist = (np.ascontiguousarray(arrays[name]) for name in
                                                 ("offset", "tangent", "weight", "scale", "twist"))
        slot = np.ascontiguousarray(slot)

        def run(rows):
            wire_blend(slot[rows], t[rows], offset[rows], tangent[rows], weight[rows],
                       scale[rows] if scale.size > 1 else scale, twist[rows] if twist.size > 1 else twist,
                       strength, self.rotation, coef, reference, mode, exponent, num, den, top)

        increasing = n < 2 or bool(np.all(slot[1:] > slot[:-1]))
        thread_map(run, chunks(n, kernels.ROWS) if increasing else [slice(0, n)])

    def _deform(self, binding, pose):
        arrays = dict(binding.arrays)
        index = arrays["index"]
        moved = np.zeros((index.size, 3))
        unused = np.empty(0)
        self._accumulate(arrays, np.arange(index.size), pose, 0, 0.0, moved, unused, unused)
        return _add_rows(binding.points, index, moved, unused, False)

    # -- construction from geometry -------------------------------------------------------------
    @classmethod
    def along_path(cls, mesh, vertex_ids, radius=None, kind: str = "catmull_rom",
                   controls: int | None = PATH_CONTROLS, **options) -> "Wire":
        """A wire through a path of mesh vertices.

        Consecutive ``vertex_ids`` are joined by the shortest path along the
        mesh's edges (Dijkstra over edge lengths), so two ids give the
        shortest edge path between them.  The chain is thinned to
        ``controls`` points evenly spaced by arc length (``None`` keeps every
        vertex) and a curve of ``kind`` is put through them (``"bspline"``
        uses them as control points).

        Parameters
        ----------
        mesh : Mesh, (vertices, faces) or pyvista mesh
        vertex_ids : sequence of int
            At least two vertex indices.
        radius : float, optional
            The wire's radius of influence; default `PATH_RADIUS` times the
            fitted curve's length.
        kind : {"catmull_rom", "bspline", "polyline"}
        controls : int or None
            Points of the fitted curve (default 8).
        **options
            Passed to `Wire` (``scale``, ``falloff`` ...).

        Examples
        --------
        >>> import lattices
        >>> mesh = lattices.data.load("bunny_coarse")
        >>> wire = lattices.Wire.along_path(mesh, [852, 384], radius=0.02)
        >>> wire.curve.control_points.shape
        (8, 3)
        """
        import scipy.sparse as sp
        from scipy.sparse.csgraph import dijkstra

        from ..geometry.mesh import Mesh

        mesh = Mesh.coerce(mesh)
        ids = as_array(vertex_ids, "vertex_ids", dtype=np.int64).reshape(-1)
        if ids.size < 2 or ids.min() < 0 or ids.max() >= mesh.n_vertices:
            raise InputError(f"`vertex_ids` must be at least two indices of the {mesh.n_vertices} vertices, "
                             f"got {ids.tolist()[:10]}")
        edges, _ = _mesh_edges(mesh)
        lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
        graph = sp.coo_matrix((lengths, (edges[:, 0], edges[:, 1])), shape=(mesh.n_vertices,) * 2).tocsr()
        chain = [int(ids[0])]
        for start, stop in zip(ids[:-1], ids[1:]):
            _, previous = dijkstra(graph, directed=False, indices=int(start), return_predecessors=True)
            if stop != start and previous[stop] < 0:
                raise InputError(f"`vertex_ids`: vertices {int(start)} and {int(stop)} are not connected by mesh edges")
            step, node = [], int(stop)
            while node != start:
                step.append(node)
                node = int(previous[node])
            chain += step[::-1]
        return cls._fitted(_fit_curve(mesh.vertices[chain], False, kind, controls, "vertex_ids"), radius, options)

    @classmethod
    def _fitted(cls, curve, radius, options):
        radius = PATH_RADIUS * curve.length if radius is None else radius
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CurvatureWarning)
            wire = cls(curve, radius, **options)
        for warning in caught:                    # re-issued at the caller of the constructor
            warnings.warn(warning.message, warning.category, stacklevel=3)
        return wire

    @classmethod
    def from_boundary(cls, mesh, radius=None, loop: int | None = None, kind: str = "catmull_rom",
                      controls: int | None = PATH_CONTROLS, **options) -> "Wire":
        """A closed wire along a boundary loop of a mesh.

        Boundary edges are those of one triangle only; they are chained into
        loops (each boundary vertex must have exactly two boundary edges).

        Parameters
        ----------
        mesh : Mesh, (vertices, faces) or pyvista mesh
        radius : float, optional
            As in `along_path`.
        loop : int, optional
            Which loop, ordered by decreasing length; default the longest.
        kind, controls, **options
            As in `along_path`.
        """
        from ..geometry.mesh import Mesh

        mesh = Mesh.coerce(mesh)
        edges, counts = _mesh_edges(mesh)
        border = edges[counts == 1]
        if border.size == 0:
            raise InputError("`mesh` has no boundary (every edge is shared by two triangles)")
        neighbours: dict[int, list[int]] = {}
        for a, b in border.tolist():
            neighbours.setdefault(a, []).append(b)
            neighbours.setdefault(b, []).append(a)
        bad = [v for v, near in neighbours.items() if len(near) != 2]
        if bad:
            raise InputError(f"`mesh`: boundary vertex {bad[0]} has {len(neighbours[bad[0]])} boundary edges "
                             f"(a non-manifold boundary); pass a mesh whose boundaries are simple loops")
        loops, seen = [], set()
        for start in sorted(neighbours):
            if start in seen:
                continue
            chain, previous, node = [start], -1, start
            seen.add(start)
            while True:
                a, b = neighbours[node]
                nxt = b if a == previous else a
                if nxt == start:
                    break
                chain.append(nxt)
                seen.add(nxt)
                previous, node = node, nxt
            loops.append(chain)
        size = [float(np.linalg.norm(np.diff(mesh.vertices[c + c[:1]], axis=0), axis=1).sum()) for c in loops]
        order = np.argsort(size, kind="stable")[::-1]
        which = 0 if loop is None else loop
        if isinstance(which, bool) or not isinstance(which, (int, np.integer)) or not 0 <= which < len(loops):
            raise InputError(f"`loop` must be an integer in [0, {len(loops)}), got {loop!r}")
        chain = loops[int(order[which])]
        if len(chain) < 3:
            raise DegenerateError(f"`mesh`: boundary loop {which} has only {len(chain)} vertices")
        return cls._fitted(_fit_curve(mesh.vertices[chain], True, kind, controls, "mesh"), radius, options)


def _as_wires(wires, name):
    if isinstance(wires, Wire) or not isinstance(wires, Sequence) or not len(wires):
        raise InputError(f"`{name}` must be a non-empty sequence of Wire, got {type(wires).__name__}")
    for i, wire in enumerate(wires):
        if not isinstance(wire, Wire):
            raise InputError(f"`{name}[{i}]` must be a Wire, got {type(wire).__name__}")
    return tuple(wires)


class WireDeformer(_DifferencedJacobian, Deformer):
    """Several wires bound once and blended (Singh & Fiume 1998, section on multiple wires).

    With ``dP_i`` the displacement of ``P`` by wire ``i`` alone (`Wire`),
    over the wires that influence ``P`` (``F_i != 0``)::

        "magnitude":  P' = P + sum |dP_i|^m dP_i / sum |dP_i|^m
        "local":      P' = P + sum F_i^k  dP_i / sum F_i^k
        "additive":   P' = P + sum dP_i

    ``m = exponent`` (Maya's *tension*): 0 averages the influencing wires'
    displacements (an unmoved wire near ``P`` counts, with ``dP = 0``),
    large ``m`` tends to the largest, and two crossing wires moved by the
    same ``d`` move their crossing by ``d``, not ``2d``.  ``k = exponent``
    for ``"local"`` (the *local influence*): large ``k`` makes each point
    follow its nearest wire, and an unmoved wire then holds what is near it.
    ``"additive"`` is Maya's *crossing effect* 1.  Where every weight is
    zero (every ``dP_i = 0`` with ``m > 0``) the point stays.

    Parameters
    ----------
    wires : sequence of Wire
    mode : {"magnitude", "local", "additive"}
        How the wires' displacements combine (above).
    exponent : float
        ``m`` or ``k``, >= 0 (weights are kept in log form, so large values
        neither overflow nor underflow).

    Notes
    -----
    The pose is one pose per wire, in order (each as `Wire` accepts: a
    curve parameterised like its own, its control points, or a dict
    with ``"curve"`` and ``"strength"``); ``rest`` is every wire's rest.

    References
    ----------
    .. [1] K. Singh, E. Fiume, "Wires: a geometric deformation technique",
       SIGGRAPH '98, 405-414, 1998: the blends of several wires and their
       local influence.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> a = lattices.Wire(lattices.Polyline([[-1, 0, 0], [1, 0, 0]]), radius=1.0)
    >>> b = lattices.Wire(lattices.Polyline([[0, -1, 0], [0, 1, 0]]), radius=1.0)
    >>> d = lattices.WireDeformer([a, b], mode="magnitude", exponent=1.0)
    >>> lift = [0.0, 0.0, 0.5]
    >>> pose = [a.curve.control_points + lift, b.curve.control_points + lift]
    >>> d.deform(d.bind([[0.0, 0.0, 0.0]]), pose).tolist()     # the crossing moves once
    [[0.0, 0.0, 0.5]]
    """

    parameters = (
        Param("wires", "deformers", check=_as_wires),
        Param("mode", "choice", "magnitude", choices=MODES, formerly=("blend",)),
        Param("exponent", "scalar", 1.0, check=lambda value, name: as_positive(value, name, allow_zero=True)),
    )

    def __init__(self, wires, mode: str = "magnitude", exponent=1.0):
        self.wires = wires
        self.mode = mode
        self.exponent = exponent

    @property
    def rest(self) -> tuple:
        """Every wire's rest pose, in order."""
        return tuple(wire.rest for wire in self.wires)

    @property
    def pose(self) -> tuple:
        """Every wire's default pose (its curve with its scale and twist), in order."""
        return tuple(wire.pose for wire in self.wires)

    def picture_net(self, pose=None) -> dict:
        """Every wire's `Wire.picture_net`, joined (for `lattices.viz`)."""
        if pose is not None:
            self.check_pose(pose)
        poses = [None] * len(self.wires) if pose is None else list(pose)
        nets = [wire.picture_net(p) for wire, p in zip(self.wires, poses)]
        offsets = np.cumsum([0] + [len(net["points"]) for net in nets[:-1]])
        return {"points": np.vstack([net["points"] for net in nets]),
                "edges": np.vstack([net["edges"] + k for net, k in zip(nets, offsets)]),
                "curves": [curve for net in nets for curve in net["curves"]]}

    def _extent(self) -> float:
        return max(wire._extent() for wire in self.wires)

    def check_pose(self, pose):
        """One validated pose per wire."""
        if isinstance(pose, (Mapping, Curve, np.ndarray)) or not isinstance(pose, Sequence) \
                or len(pose) != len(self.wires):
            raise InputError(f"`pose` must be a sequence of {len(self.wires)} wire poses (one per wire), "
                             f"got {type(pose).__name__}"
                             + (f" of length {len(pose)}" if isinstance(pose, Sequence) else ""))
        return tuple(wire.check_pose(p, f"pose[{i}]") for i, (wire, p) in enumerate(zip(self.wires, pose)))

    def _bind(self, points):
        parts = [wire._bind_arrays(points) for wire in self.wires]
        inside = np.zeros(points.shape[0], dtype=bool)
        for arrays in parts:
            inside[arrays["index"]] = True
        rows = np.flatnonzero(inside)
        arrays = {"rows": rows}
        for i, part in enumerate(parts):
            arrays.update({f"{i}.{key}": value for key, value in part.items()})
            arrays[f"{i}.slot"] = np.searchsorted(rows, part["index"])
        return self._binding(points, inside, arrays=arrays, meta={"wires": len(self.wires)})

    def _deform(self, binding, pose):
        rows = binding.rows
        num = np.zeros((rows.size, 3))
        den = np.zeros(rows.size)
        top = np.full(rows.size, _NO_WEIGHT)
        mode = _MODE_NUMBERS[self.mode]
        for i, (wire, wire_pose) in enumerate(zip(self.wires, pose)):
            arrays = {key.split(".", 1)[1]: value for key, value in binding.arrays.items() if key.startswith(f"{i}.")}
            wire._accumulate(arrays, arrays["slot"], wire_pose, mode, self.exponent, num, den, top)
        return _add_rows(binding.points, rows, num, den, mode != 0)
