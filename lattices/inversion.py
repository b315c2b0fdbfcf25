"""The coordinate-inversion layer: solve ``x = X(s, t, u)`` for ``(s, t, u)``.

Curved lattices (edited before binding, composite Bezier volumes, subdivision
cells) bind a point ``x`` by inverting their rest map ``X``.  Every back-end
that inverts goes through `invert`, which offers three strategies:

``"projection"``
    The affine estimate through the corner frame ``X0 = X(0,0,0)``,
    ``S = X(1,0,0) - X0``, ``T = X(0,1,0) - X0``, ``U = X(0,0,1) - X0``, by the
    cross-product formula::

        s = (T x U).(x - X0) / ((T x U).S)    (and cyclically for t, u)

    Exact for parallelepipeds (and affine cells such as tetrahedra mapped to
    a box); a starting guess for everything else.  When the corner frame is
    degenerate (a collapsed face), the least-squares affine fit to a sample
    grid of ``X`` is used instead.
``"newton"``
    Damped Newton on ``G(sigma) = X(sigma) - x``::

        sigma_{k+1} = sigma_k - alpha_k J(sigma_k)^{-1} G(sigma_k)

    started from the better of the projection and the nearest sample of a
    coarse grid of ``X`` (a k-d tree lookup), with backtracking on ``|G|``
    and a Levenberg-Marquardt step ``(J^T J + lambda I) delta = -J^T G``
    where ``J`` is singular (collapsed faces, the axis of a cylindrical
    lattice) or where backtracking fails.  The parameters may leave the box
    during the iterations; inside or outside is decided at the end.  On a
    Bezier volume, points that Newton leaves outside the box although they lie
    in the control net's bounding box (Newton can converge to a root of the
    extrapolated polynomial outside the box) are retried by subdivision.
``"subdivision"``
    Recursive de Casteljau splitting of a Bezier volume into ``8^depth``
    sub-volumes, discarding those whose control-net bounding box does not
    contain the point (the convex-hull property), then a Newton polish from
    the centres of the surviving boxes.  Needs no good starting guess, so it
    is robust where Newton from the projection fails (strongly curved or
    folded-looking cells).

Every strategy is vectorised over points and reports failure per point
(`Inversion`): parameters, converged, residual, iterations and inside.  A
point is *inside* when it converged and its parameters lie in the box up to
``boundary`` (relative to the box size), or when clamping its parameters onto
the box keeps the residual within the tolerance (points on the boundary and
on collapsed faces); the parameters of inside points are then clamped onto
the box wherever that keeps the residual within the tolerance (a point a hair
outside a face keeps parameters at most ``boundary`` outside the box), so a
converged point's ``residual`` never exceeds ``tol * size``.  Nothing is
clamped silently: a point that did not converge keeps its last iterate and is
reported as not converged and not inside.  Subdivision calls a point outside
only when no sub-volume holding it was dropped by the ``candidates`` limit; if
one was, it searches again with a wider limit.

A Bezier volume is refused when it folds over itself (`BezierVolume.orientation`).
``det J`` of a volume of degree ``(l, m, n)`` is a polynomial of degree
``(3l - 1, 3m - 1, 3n - 1)``; its Bernstein coefficients
(`jacobian_determinant_bernstein`) bound it, so coefficients of one sign
certify that the volume does not fold, and subdividing them locates a fold
(`certify_jacobian_sign`) [4]_.

References
----------
.. [1] S. Coquillart, "Extended free-form deformation: a sculpturing tool for
   3D geometric modeling", SIGGRAPH '90, Computer Graphics 24(4):187-196, 1990.
.. [2] L. Piegl, W. Tiller, *The NURBS Book*, 2nd ed., Springer, 1997, §6.1
   (point inversion by Newton iteration).
.. [3] Y. L. Ma, W. T. Hewitt, "Point inversion and projection for NURBS curve
   and surface: control polygon approach", Computer Aided Geometric Design
   20(2):79-99, 2003.
.. [4] J. Gain, N. Dodgson, "Preventing self-intersection under free-form
   deformation", IEEE Transactions on Visualization and Computer Graphics
   7(4):289-298, 2001.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import comb

from ._kernels import newton as _kernel
from .arrays import read_only
from .errors import DegenerateError, InputError, as_array, as_count, as_points, as_positive, check_choice
from .geometry.bases import bernstein

__all__ = ["ParametricVolume", "BezierVolume", "Inversion", "invert", "jacobian_determinant_bernstein",
           "evaluate_bernstein", "certify_jacobian_sign", "JacobianSign", "METHODS", "STARTS"]

#: The inversion strategies of `invert`.
METHODS = ("newton", "projection", "subdivision")
#: Starting guesses of Newton.
STARTS = ("auto", "projection", "grid")

#: Default tolerance on parameters outside the box (fraction of the box size):
#: a point this close to a face is inside.
BOUNDARY = 1e-9
#: A corner frame whose |det| is below this fraction of the product of its edge
#: lengths is treated as degenerate (the least-squares affine fit is used).
FRAME_DEGENERACY = 1e-6
#: An affine fit this degenerate means the volume itself has no volume.
VOLUME_DEGENERACY = 1e-10
#: Newton steps use the plain inverse only when |det J| exceeds this fraction of
#: the product of the column norms (Hadamard ratio); otherwise Levenberg-Marquardt.
SINGULAR = 1e-8
#: Longest Newton step, in parameter units (keeps far-away iterates finite).
MAX_STEP = 1.0
#: Backtracking halvings before the damping is increased.
HALVINGS = 8
#: Points per Newton block and per subdivision block.
NEWTON_CHUNK = 1 << 16
SUBDIVISION_CHUNK = 1 << 13
#: Deepest subdivision: a parameter box halved 64 times is below float64
#: resolution of [0, 1], so deeper levels cannot separate anything.
MAX_DEPTH = 64


# -- volumes -------------------------------------------------------------------

@runtime_checkable
class ParametricVolume(Protocol):
    """What `invert` needs from a parametric volume ``x = X(s, t, u)``.

    Attributes
    ----------
    bounds : (3, 2) float
        The parameter box ``[[s0, s1], [t0, t1], [u0, u1]]``.
    size : float
        A length scale of the volume (its diameter); tolerances are relative to it.

    Methods
    -------
    evaluate(params) -> (n, 3) float
        Points at ``params`` (n, 3); must extrapolate outside the box.
    jacobian(params) -> (n, 3, 3) float
        ``J[p, i, a] = d X_i / d param_a``.

    Bezier volumes also provide ``control_points`` ``(l+1, m+1, n+1, 3)``,
    ``split`` and ``bounding_box`` for subdivision.
    """

    bounds: np.ndarray
    size: float

    def evaluate(self, params) -> np.ndarray: ...

    def jacobian(self, params) -> np.ndarray: ...


def _tensor(values0, values1, values2, net):
    """``sum_ijk v0[:, i] v1[:, j] v2[:, k] net[i, j, k, :]`` for every row."""
    n = values0.shape[0]
    w0, w1, w2, dim = net.shape
    inner = (values1[:, :, None] * values2[:, None, :]).reshape(n, w1 * w2)
    matrix = net.transpose(1, 2, 0, 3).reshape(w1 * w2, w0 * dim)
    partial = (inner @ matrix).reshape(n, w0, dim)
    out = partial[:, 0, :] * values0[:, 0:1]
    for a in range(1, w0):
        out += partial[:, a, :] * values0[:, a:a + 1]
    return out


def _split_half(nets, axis):
    """De Casteljau split at 1/2 along ``axis`` (1, 2 or 3) of a batch of nets.

    ``nets`` is ``(b, l+1, m+1, n+1, 3)``; returns the (left, right) batches.
    """
    degree = nets.shape[axis] - 1
    take = [slice(None)] * nets.ndim
    current = nets
    left, right = [], []
    for r in range(degree + 1):
        if r:
            lo, hi = list(take), list(take)
            lo[axis], hi[axis] = slice(None, -1), slice(1, None)
            current = 0.5 * (current[tuple(lo)] + current[tuple(hi)])
        first, last = list(take), list(take)
        first[axis], last[axis] = 0, -1
        left.append(current[tuple(first)])
        right.append(current[tuple(last)])
    return np.stack(left, axis=axis), np.stack(right[::-1], axis=axis)


#: Child codes of a split along all three axes, in C order over (s, t, u).
_OCTANTS = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=np.int64)


def _split_octants(nets):
    """Split every net of a batch at 1/2 along all three axes: ``(b, 8, ...)``."""
    parts = [nets]
    for axis in (1, 2, 3):
        parts = [half for net in parts for half in _split_half(net, axis)]
    return np.stack(parts, axis=1)


# -- the Jacobian determinant in Bernstein form -------------------------------------

#: Values of ``det J`` within this fraction of ``size ** 3`` of zero count as
#: zero (collapsed faces; rounding).
FOLD_TOLERANCE = 1e-9
#: Subdivision levels of the fold certificate.
FOLD_DEPTH = 5
#: Undecided sub-boxes refined per level at most; beyond, the certificate samples.
FOLD_BOXES = 512

_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def _product_matrix(a: int, b: int) -> np.ndarray:
    """``M[i, j, k] = C(a, i) C(b, j) / C(a + b, k)`` if ``i + j = k``, else 0.

    ``B_i^a B_j^b = sum_k M[i, j, k] B_k^{a+b}``.
    """
    i, j = np.arange(a + 1)[:, None], np.arange(b + 1)[None, :]
    weight = comb(a, i) * comb(b, j) / comb(a + b, i + j)
    matrix = np.zeros((a + 1, b + 1, a + b + 1))
    matrix[i, j, i + j] = weight
    return matrix


def _bernstein_product(first, second):
    """Bernstein coefficients of the product of two tensor Bernstein polynomials.

    ``first`` is ``(a0+1, a1+1, a2+1, *batch)``, ``second`` is
    ``(b0+1, b1+1, b2+1, *batch)`` (batches broadcast); returns
    ``(a0+b0+1, a1+b1+1, a2+b2+1, *batch)``, one per-axis product matrix
    contracted at a time.
    """
    a = [s - 1 for s in first.shape[:3]]
    b = [s - 1 for s in second.shape[:3]]
    outer = first[:, None, :, None, :, None] * second[None, :, None, :, None, :]
    for axis in range(3):
        # The pair (i, j) of this axis is always in front; its sum k goes last.
        outer = np.tensordot(outer, _product_matrix(a[axis], b[axis]), axes=([0, 1], [0, 1]))
    batch = outer.ndim - 3
    return np.moveaxis(outer, [batch, batch + 1, batch + 2], [0, 1, 2])


def jacobian_determinant_bernstein(control_points) -> np.ndarray:
    """Bernstein coefficients of ``det J_p(s, t, u)`` of a Bezier volume.

    For a Bezier volume of degree ``(l, m, n)`` the partial derivatives are
    Bezier volumes of degrees ``(l-1, m, n)``, ``(l, m-1, n)`` and
    ``(l, m, n-1)`` whose nets are the scaled differences of the control
    net, ``D^s_ijk = l (P_{i+1,j,k} - P_ijk)`` and so on.  The determinant is
    the triple product ``X_s . (X_t x X_u)``, a sum of products of one
    component of each, so it is a polynomial of degree
    ``(3l - 1, 3m - 1, 3n - 1)``::

        det J_p(s, t, u) = sum_ijk c_ijk B_i^{3l-1}(s) B_j^{3m-1}(t) B_k^{3n-1}(u)

    The coefficients come from Bernstein products, per axis and tensor-wise::

        B_i^a B_j^b = C(a, i) C(b, j) / C(a + b, i + j) B_{i+j}^{a+b}

    They are exact up to rounding (no sampling, no fitting).  Their signs bound
    the determinant: ``min c <= det J_p <= max c`` on the parameter cube, the
    corner coefficients are the values at the corners, and coefficients that
    are all nonnegative, not all zero, imply ``det J_p > 0`` inside the cube.

    Parameters
    ----------
    control_points : (..., l+1, m+1, n+1, 3) float
        The control net, degree at least 1 along each axis, or a batch of nets
        of one degree (leading axes); not modified.

    Returns
    -------
    (..., 3l, 3m, 3n) float
        ``c[..., i, j, k]``, the coefficients of ``det J_p`` in the Bernstein
        basis of degree ``(3l - 1, 3m - 1, 3n - 1)`` on the unit cube.

    References
    ----------
    .. [1] J. Gain, N. Dodgson, "Preventing self-intersection under free-form
       deformation", IEEE Transactions on Visualization and Computer Graphics
       7(4):289-298, 2001.
    .. [2] G. Farin, *Curves and Surfaces for CAGD*, 5th ed., Morgan Kaufmann,
       2002 (products of Bernstein polynomials).

    Examples
    --------
    >>> import numpy as np
    >>> grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 4)] * 3, indexing="ij"), axis=-1)
    >>> c = jacobian_determinant_bernstein(grid * [2.0, 1.0, 0.5])
    >>> c.shape, bool(np.allclose(c, 1.0))
    ((9, 9, 9), True)
    """
    net = as_array(control_points, "control_points")
    if net.ndim < 4 or net.shape[-1] != 3 or min(net.shape[-4:-1]) < 2:
        raise InputError("`control_points` must have shape (..., l+1, m+1, n+1, 3) with l, m, n >= 1, "
                         f"got shape {net.shape}")
    batch = net.shape[:-4]
    # The products keep batch axes last: (l+1, m+1, n+1, batch, 3).
    net = np.moveaxis(net.reshape(-1, *net.shape[-4:]), 0, 3)
    ds, dt, du = ((s - 1) * np.diff(net, axis=a) for a, s in enumerate(net.shape[:3]))
    pairs = _bernstein_product(dt[..., :, None], du[..., None, :])
    cross = np.einsum("...bc,abc->...a", pairs, _LEVI_CIVITA)
    coefficients = _bernstein_product(ds, cross).sum(axis=-1)
    return np.moveaxis(coefficients, 3, 0).reshape(*batch, *coefficients.shape[:3])


def evaluate_bernstein(coefficients, params) -> np.ndarray:
    """Values of the tensor Bernstein polynomial with ``coefficients`` at ``params``.

    ``f(s, t, u) = sum_ijk c_ijk B_i^a(s) B_j^b(t) B_k^c(u)`` with ``(a, b, c)``
    one less than the shape of ``coefficients``.

    Parameters
    ----------
    coefficients : (a+1, b+1, c+1) float
    params : (n, 3) float

    Returns
    -------
    (n,) float
    """
    coefficients = np.asarray(coefficients, dtype=np.float64)
    params = np.asarray(params, dtype=np.float64).reshape(-1, 3)
    values = [bernstein(s - 1, params[:, a]) for a, s in enumerate(coefficients.shape)]
    return _tensor(*values, coefficients[..., None])[:, 0]


@dataclass(frozen=True)
class JacobianSign:
    """Outcome of `certify_jacobian_sign`.

    Attributes
    ----------
    sign : int
        +1 or -1: ``det J`` has this sign (or is zero, up to the tolerance) on
        the whole cube; 0 if it changes sign or vanishes everywhere.
    status : str
        ``"certified"`` (proved by the signs of Bernstein coefficients),
        ``"sampled"`` (undecided at the last level, decided by values at the
        sub-box corners and centres), ``"fold"`` (values of both signs were
        found: a proof) or ``"vanishes"``.
    positive_at, negative_at : (3,) float or None
        Parameters of the largest and smallest value of ``det J`` evaluated,
        where beyond the tolerance (the witnesses of a fold).
    depth : int
        Subdivision levels used.
    """

    sign: int
    status: str
    positive_at: np.ndarray | None
    negative_at: np.ndarray | None
    depth: int


def _corner_values(nets, codes, level):
    """Corner values of a batch of Bernstein nets and their parameters on the unit cube."""
    ends = [0, -1]
    corners = nets[:, ends][:, :, ends][:, :, :, ends].reshape(-1, 8)
    where = (codes[:, None, :] + _OCTANTS[None]) / float(2 ** level)
    return corners.reshape(-1), where.reshape(-1, 3)


def _centre_values(nets, codes, level):
    """Values at the centres of a batch of Bernstein nets and their parameters."""
    halves = [bernstein(s - 1, np.array([0.5]))[0] for s in nets.shape[1:]]
    values = np.einsum("bijk,i,j,k->b", nets, *halves)
    return values, (codes + 0.5) / float(2 ** level)


def certify_jacobian_sign(coefficients, tolerance: float = 0.0, depth: int = FOLD_DEPTH,
                          max_boxes: int = FOLD_BOXES) -> JacobianSign:
    """Sign of a tensor Bernstein polynomial ``det J`` on the unit cube, certified.

    A polynomial whose Bernstein coefficients are all ``>= -tolerance`` is
    ``>= -tolerance`` on the cube (the basis is a nonnegative partition of
    unity), and, if they are all ``>= 0`` and not all zero, ``> 0`` inside the
    cube: zeros can then only lie on its boundary, such as the collapsed face
    of a cylindrical lattice (Gain & Dodgson 2001).  When the coefficients
    have both signs, the net is split at 1/2 along every axis (de Casteljau)
    and the undecided sub-boxes are tested again, up to ``depth`` levels; the
    corner coefficients of every sub-box are values of the polynomial, so
    values ``> tolerance`` and ``< -tolerance`` found there prove a sign
    change.  A sub-box only needs refining while its coefficients do not
    already have the sign of the values found.

    Still undecided at ``depth`` (or with more than ``max_boxes`` undecided
    sub-boxes), the answer is *sampled*: the values at the corners and centres
    of the remaining sub-boxes decide, as a grid would.

    Parameters
    ----------
    coefficients : (a+1, b+1, c+1) float
        Bernstein coefficients, for example from `jacobian_determinant_bernstein`.
    tolerance : float
        Values and coefficients within this of zero count as zero.
    depth : int
        Subdivision levels at most.
    max_boxes : int
        Undecided sub-boxes refined per level at most.

    Returns
    -------
    JacobianSign

    References
    ----------
    .. [1] J. Gain, N. Dodgson, "Preventing self-intersection under free-form
       deformation", IEEE Transactions on Visualization and Computer Graphics
       7(4):289-298, 2001.

    Examples
    --------
    >>> import numpy as np
    >>> certify_jacobian_sign(np.ones((2, 2, 2))).status
    'certified'
    >>> folded = np.ones((3, 2, 2))
    >>> folded[2] = -1.0                          # positive at s = 0, negative at s = 1
    >>> result = certify_jacobian_sign(folded)
    >>> result.status, result.negative_at.tolist()
    ('fold', [1.0, 0.0, 0.0])
    """
    coefficients = as_array(coefficients, "coefficients")
    if coefficients.ndim != 3:
        raise InputError(f"`coefficients` must have shape (a+1, b+1, c+1), got shape {coefficients.shape}")
    tol = as_positive(tolerance, "tolerance", allow_zero=True)
    depth = as_count(depth, "depth", 0, MAX_DEPTH)
    max_boxes = as_count(max_boxes, "max_boxes", 1)
    nets = coefficients[None]
    codes = np.zeros((1, 3), dtype=np.int64)
    best = {1: (-np.inf, None), -1: (-np.inf, None)}

    def witness(values, where):
        for sign in (1, -1):
            k = int(np.argmax(sign * values))
            if sign * values[k] > best[sign][0]:
                best[sign] = (float(sign * values[k]), where[k].copy())

    def found(sign):
        return best[sign][0] > tol

    def result(sign, status, level):
        return JacobianSign(sign, status, best[1][1] if found(1) else None,
                            best[-1][1] if found(-1) else None, level)

    witness(*_corner_values(nets, codes, 0))
    witness(*_centre_values(nets, codes, 0))
    if np.all(np.abs(nets) <= tol):
        return result(0, "vanishes", 0)
    for level in range(depth + 1):
        if found(1) and found(-1):
            return result(0, "fold", level)
        low = nets.reshape(nets.shape[0], -1).min(axis=1)
        high = nets.reshape(nets.shape[0], -1).max(axis=1)
        bad = {1: low < -tol, -1: high > tol}
        for sign in (1, -1):
            if not bad[sign].any() and not found(-sign):
                return result(sign, "certified", level)
        if found(1) or found(-1):
            undecided = bad[1] if found(1) else bad[-1]
        else:
            undecided = bad[1] | bad[-1]
        if level == depth or np.count_nonzero(undecided) > max_boxes:
            break
        children = _split_octants(nets[undecided][..., None])[..., 0]
        nets = children.reshape(-1, *nets.shape[1:])
        codes = (codes[undecided][:, None, :] * 2 + _OCTANTS[None]).reshape(-1, 3)
        witness(*_corner_values(nets, codes, level + 1))
    witness(*_centre_values(nets[undecided], codes[undecided], level))
    if found(1) and found(-1):
        return result(0, "fold", level)
    if not (found(1) or found(-1)):
        return result(0, "vanishes", level)
    return result(1 if found(1) else -1, "sampled", level)


class BezierVolume:
    """A trivariate Bezier volume ``X(s, t, u)`` on the unit parameter cube.

    ``X(s, t, u) = sum_ijk B_i^l(s) B_j^m(t) B_k^n(u) P_ijk``, evaluated by
    Bernstein values per axis and one tensor contraction.  Its derivatives are
    the Bezier volumes of the forward differences (the difference formula)::

        dX/ds = l sum_ijk B_i^{l-1}(s) B_j^m(t) B_k^n(u) (P_{i+1,j,k} - P_ijk)

    Parameters
    ----------
    control_points : (l+1, m+1, n+1, 3) float
        The control net, degree at least 1 along each axis; copied.

    Raises
    ------
    DegenerateError
        If the volume has no volume (all control points coplanar, collinear or
        equal).

    References
    ----------
    .. [1] T. W. Sederberg, S. R. Parry, "Free-form deformation of solid
       geometric models", SIGGRAPH '86, Computer Graphics 20(4):151-160, 1986.
    .. [2] S. Coquillart, "Extended free-form deformation", SIGGRAPH '90, 1990.

    Examples
    --------
    >>> import numpy as np
    >>> grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 4)] * 3, indexing="ij"), axis=-1)
    >>> volume = BezierVolume(grid * [2.0, 1.0, 1.0])
    >>> volume.evaluate([[0.5, 0.5, 0.5]]).tolist()
    [[1.0, 0.5, 0.5]]
    >>> volume.jacobian([[0.5, 0.5, 0.5]])[0].round(12).tolist()
    [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """

    def __init__(self, control_points):
        net = as_array(control_points, "control_points")
        if net.ndim != 4 or net.shape[3] != 3 or min(net.shape[:3]) < 2:
            raise InputError("`control_points` must have shape (l+1, m+1, n+1, 3) with l, m, n >= 1, "
                             f"got shape {net.shape}")
        net.flags.writeable = False
        self._net = net
        self.degree = tuple(int(s) - 1 for s in net.shape[:3])
        self._differences = tuple(read_only(d * np.diff(net, axis=a)) for a, d in enumerate(self.degree))
        flat = net.reshape(-1, 3)
        self._box = read_only(np.stack([flat.min(axis=0), flat.max(axis=0)]))
        self.size = float(np.linalg.norm(self._box[1] - self._box[0]))
        self.bounds = read_only(np.array([[0.0, 1.0]] * 3))
        if self.size == 0:
            raise DegenerateError("`control_points` are all equal; the volume is degenerate")
        self._frame = _affine_frame(self)
        # The net as one cell of the compiled Newton: taps in C order, Bernstein bases per axis.
        taps = int(np.prod(net.shape[:3]))
        self._kernel_cell = tuple(read_only(a) for a in (
            np.ascontiguousarray(net.reshape(taps, 3)), np.arange(taps, dtype=np.int64)[None, :],
            np.arange(taps, dtype=np.int64), np.array(net.shape[:3], dtype=np.int64),
            np.full(3, _kernel.FORMS.index("bernstein"), dtype=np.int64), np.zeros((3, 1, 1)),
            np.zeros((0, 2), dtype=np.int64)))

    @property
    def control_points(self) -> np.ndarray:
        """The control net ``(l+1, m+1, n+1, 3)`` (read-only)."""
        return self._net

    @property
    def bounding_box(self) -> np.ndarray:
        """``(2, 3)`` lower and upper corner of the control net's bounding box.

        The volume lies inside it (convex-hull property).
        """
        return self._box

    def __repr__(self) -> str:
        return f"BezierVolume(degree={self.degree})"

    def _bases(self, params, derivatives: bool):
        params = np.asarray(params, dtype=np.float64).reshape(-1, 3)
        values = [bernstein(d, params[:, a]) for a, d in enumerate(self.degree)]
        lower = [bernstein(d - 1, params[:, a]) for a, d in enumerate(self.degree)] if derivatives else None
        return values, lower

    def evaluate(self, params) -> np.ndarray:
        """Points ``X(s, t, u)``.

        Parameters
        ----------
        params : (n, 3) float
            Parameters (any real values; the polynomial extrapolates).

        Returns
        -------
        (n, 3) float
        """
        (b0, b1, b2), _ = self._bases(params, False)
        return _tensor(b0, b1, b2, self._net)

    def jacobian(self, params) -> np.ndarray:
        """Derivatives ``J[p, i, a] = d X_i / d param_a`` by the difference formula.

        Parameters
        ----------
        params : (n, 3) float

        Returns
        -------
        (n, 3, 3) float
        """
        return self.evaluate_with_jacobian(params)[1]

    def evaluate_with_jacobian(self, params):
        """``(evaluate(params), jacobian(params))`` sharing the basis values."""
        (b0, b1, b2), (d0, d1, d2) = self._bases(params, True)
        ds, dt, du = self._differences
        points = _tensor(b0, b1, b2, self._net)
        jac = np.stack([_tensor(d0, b1, b2, ds), _tensor(b0, d1, b2, dt), _tensor(b0, b1, d2, du)], axis=2)
        return points, jac

    def split(self, axis: int, at: float = 0.5) -> tuple["BezierVolume", "BezierVolume"]:
        """De Casteljau split along ``axis`` at parameter ``at``.

        ``P^(0)_i = P_i``, ``P^(r)_i = (1 - at) P^(r-1)_i + at P^(r-1)_{i+1}``; the
        first part has net ``{P^(r)_0}``, the second ``{P^(l-r)_r}``.

        Parameters
        ----------
        axis : {0, 1, 2}
        at : float
            Split parameter in (0, 1).

        Returns
        -------
        (BezierVolume, BezierVolume)
            The parts over ``[0, at]`` and ``[at, 1]``, each re-parametrised to [0, 1].
        """
        if axis not in (0, 1, 2):
            raise InputError(f"`axis` must be 0, 1 or 2, got {axis!r}")
        at = float(at)
        if not 0.0 < at < 1.0:
            raise InputError(f"`at` must lie in (0, 1), got {at!r}")
        net = np.moveaxis(self._net, axis, 0)
        current = net
        first, second = [current[0]], [current[-1]]
        for _ in range(self.degree[axis]):
            current = (1.0 - at) * current[:-1] + at * current[1:]
            first.append(current[0])
            second.append(current[-1])
        parts = (np.moveaxis(np.stack(first), 0, axis), np.moveaxis(np.stack(second[::-1]), 0, axis))
        return BezierVolume(parts[0]), BezierVolume(parts[1])

    def jacobian_determinant(self) -> np.ndarray:
        """Bernstein coefficients of ``det J`` (see `jacobian_determinant_bernstein`).

        Returns
        -------
        (3l, 3m, 3n) float
        """
        return jacobian_determinant_bernstein(self._net)

    def orientation(self, *, depth: int = FOLD_DEPTH, name: str = "control_points") -> int:
        """Sign of ``det J`` over the parameter cube: +1 or -1; raises if folded.

        The sign is certified by the Bernstein coefficients of ``det J``
        (`jacobian_determinant_bernstein`, `certify_jacobian_sign`): all of one
        sign prove that ``det J`` keeps it on the whole cube; otherwise the net
        is subdivided up to ``depth`` levels, and values of both signs at
        sub-box corners prove a fold.  Values within ``FOLD_TOLERANCE *
        size ** 3`` of zero count as zero, so collapsed faces (the axis of a
        cylindrical lattice, where ``det J = 0``) are allowed.  Only a cell
        still undecided after ``depth`` levels is decided by sampling (the
        corners and centres of its remaining sub-boxes).

        Parameters
        ----------
        depth : int
            Subdivision levels at most.
        name : str
            The argument named in error messages.

        Returns
        -------
        int

        Raises
        ------
        DegenerateError
            If ``det J`` changes sign (a fold) or vanishes everywhere.

        References
        ----------
        .. [1] J. Gain, N. Dodgson, "Preventing self-intersection under free-form
           deformation", IEEE Transactions on Visualization and Computer
           Graphics 7(4):289-298, 2001.
        """
        tolerance = FOLD_TOLERANCE * self.size ** 3
        outcome = certify_jacobian_sign(self.jacobian_determinant(), tolerance, depth)
        if outcome.status == "fold":
            raise DegenerateError(f"`{name}` fold the volume over itself: det J changes sign "
                                  f"(> 0 at (s, t, u) = {np.round(outcome.positive_at, 4).tolist()}, "
                                  f"< 0 at {np.round(outcome.negative_at, 4).tolist()})")
        if outcome.status == "vanishes":
            raise DegenerateError(f"`{name}` span no volume: det J vanishes everywhere")
        return outcome.sign


def _affine_frame(volume):
    """``(origin, inverse)`` of the projection: ``params ~ lo + (x - origin) @ inverse.T``.

    The corner frame by the cross-product formula, or the least-squares affine
    fit to a 3^3 sample grid when the corner frame is degenerate.
    """
    bounds = np.asarray(volume.bounds, dtype=np.float64)
    lo, width = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    corners = lo + np.vstack([np.zeros(3), np.eye(3)]) * width
    X = np.asarray(volume.evaluate(corners), dtype=np.float64)
    origin = X[0]
    S, T, U = X[1:] - origin
    lengths = np.linalg.norm([S, T, U], axis=1)
    triple = float(np.dot(np.cross(T, U), S))
    if np.all(lengths > 0) and abs(triple) > FRAME_DEGENERACY * np.prod(lengths):
        inverse = np.stack([np.cross(T, U) / np.dot(np.cross(T, U), S),
                            np.cross(S, U) / np.dot(np.cross(S, U), T),
                            np.cross(S, T) / np.dot(np.cross(S, T), U)])
        return origin, inverse * (width[:, None])
    unit = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 3)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    samples = np.asarray(volume.evaluate(lo + unit * width), dtype=np.float64)
    design = np.hstack([np.ones((unit.shape[0], 1)), unit])
    coeffs, *_ = np.linalg.lstsq(design, samples, rcond=None)
    origin, axes = coeffs[0], coeffs[1:]
    lengths = np.linalg.norm(axes, axis=1)
    det = float(np.linalg.det(axes))
    if np.any(lengths == 0) or abs(det) <= VOLUME_DEGENERACY * np.prod(lengths):
        raise DegenerateError(f"`volume` is degenerate: its best affine fit has det {det:.3g} "
                              f"(edge lengths {np.round(lengths, 6).tolist()})")
    return origin, np.linalg.inv(axes).T * (width[:, None])


def _projection(volume, frame, points):
    origin, inverse = frame
    lo = np.asarray(volume.bounds, dtype=np.float64)[:, 0]
    return lo + (points - origin) @ inverse.T


# -- the record ------------------------------------------------------------------

@dataclass(frozen=True)
class Inversion:
    """Result of `invert`, one entry per point (frozen; arrays read-only).

    Attributes
    ----------
    params : (n, 3) float
        Parameters ``(s, t, u)``; for inside points clamped onto the box where
        that keeps the tolerance (else at most ``boundary`` outside it), the
        last iterate otherwise (may lie outside the box).
    converged : (n,) bool
        ``|X(params) - x| <= tol * size`` at the returned ``params``.
    residual : (n,) float
        ``|X(params) - x|`` at the returned parameters.
    iterations : (n,) int
        Newton iterations (Jacobian evaluations) spent on the point.
    inside : (n,) bool
        Converged with parameters in the box (see the module notes).
    method : str
        The strategy used.
    """

    params: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    inside: np.ndarray
    method: str

    def __post_init__(self):
        for name, dtype in (("params", np.float64), ("converged", bool), ("residual", np.float64),
                            ("iterations", np.int64), ("inside", bool)):
            object.__setattr__(self, name, read_only(np.asarray(getattr(self, name), dtype=dtype)))

    @property
    def n_points(self) -> int:
        """Number of inverted points."""
        return int(self.params.shape[0])

    def __repr__(self) -> str:
        return (f"Inversion(method={self.method!r}, n_points={self.n_points}, "
                f"converged={int(self.converged.sum())}, inside={int(self.inside.sum())})")


# -- kernels ---------------------------------------------------------------------

def _evaluate_with_jacobian(volume, params):
    combined = getattr(volume, "evaluate_with_jacobian", None)
    if combined is not None:
        return combined(params)
    return volume.evaluate(params), volume.jacobian(params)


def _solve3(matrix, rhs):
    """Solve 3x3 systems by the adjugate; rows with a zero determinant give 0."""
    r0, r1, r2 = matrix[:, 0], matrix[:, 1], matrix[:, 2]
    c0, c1, c2 = np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)
    det = np.einsum("pi,pi->p", r0, c0)
    ok = np.isfinite(det) & (det != 0)
    safe = np.where(ok, det, 1.0)
    out = (c0 * rhs[:, 0:1] + c1 * rhs[:, 1:2] + c2 * rhs[:, 2:3]) / safe[:, None]
    out[~ok] = 0.0
    return out, det


def _step(jac, residual, damping):
    """Newton step where ``J`` is well conditioned and undamped, else Levenberg-Marquardt."""
    det = np.linalg.det(jac) if jac.shape[0] else np.zeros(0)
    hadamard = np.prod(np.linalg.norm(jac, axis=1), axis=1)
    well = (damping == 0) & (np.abs(det) > SINGULAR * hadamard) & (hadamard > 0)
    step = np.zeros_like(residual)
    if well.any():
        step[well] = _solve3(jac[well], -residual[well])[0]
    ill = ~well
    if ill.any():
        jt = jac[ill].transpose(0, 2, 1)
        normal = jt @ jac[ill]
        trace = np.trace(normal, axis1=1, axis2=2)
        lam = np.maximum(damping[ill], 1e-10) * trace / 3.0 + 1e-300
        normal = normal + lam[:, None, None] * np.eye(3)
        step[ill] = _solve3(normal, -np.einsum("pai,pi->pa", jt, residual[ill]))[0]
    longest = np.abs(step).max(axis=1)
    too_long = longest > MAX_STEP
    step[too_long] *= (MAX_STEP / longest[too_long])[:, None]
    return step


def _newton_for(volume):
    """The Newton iteration for ``volume``: compiled for a `BezierVolume`, the vectorised reference otherwise."""
    return _compiled_newton if type(volume) is BezierVolume else _newton


def _compiled_newton(volume, points, params, tol_abs, max_iter):
    """`_newton` on a `BezierVolume` by the compiled iteration (`lattices._kernels.newton.invert_damped`).

    The same steps, safeguards and counts, one point at a time; the cell is
    evaluated by sum factorisation, so values agree with `_newton`'s to
    round-off.  Returns (params, converged, iterations).
    """
    n = points.shape[0]
    params = np.array(params, dtype=np.float64, order="C", copy=True)
    converged = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=np.int64)
    if n:
        _kernel.run_chunks(_kernel.invert_damped, n, *volume._kernel_cell, np.zeros(n, dtype=np.int64),
                           np.ascontiguousarray(points, dtype=np.float64), float(tol_abs), int(max_iter), -4.0, 5.0,
                           SINGULAR, MAX_STEP, HALVINGS, params, np.empty(n), converged, iterations)
    return params, converged, iterations


def _newton(volume, points, params, tol_abs, max_iter):
    """Damped Newton / Levenberg-Marquardt from ``params``; returns (params, converged, iterations).

    Vectorised over points, for any `ParametricVolume`; the reference the
    compiled iteration (`_compiled_newton`, used for Bezier volumes on the
    unit cube, where iterates stay in [-4, 5]) is tested against.
    """
    n = points.shape[0]
    bounds = np.asarray(volume.bounds, dtype=np.float64)
    width = bounds[:, 1] - bounds[:, 0]
    # Far iterates are outside anyway; this keeps the polynomial finite.
    safety_lo, safety_hi = bounds[:, 0] - 4 * width, bounds[:, 1] + 4 * width
    params = np.array(params, dtype=np.float64, copy=True)
    iterations = np.zeros(n, dtype=np.int64)
    converged = np.zeros(n, dtype=bool)
    damping = np.zeros(n)
    active = np.arange(n)
    for _ in range(max_iter):
        if active.size == 0:
            break
        target = points[active]
        current = params[active]
        X, jac = _evaluate_with_jacobian(volume, current)
        residual_vec = X - target
        residual = np.linalg.norm(residual_vec, axis=1)
        iterations[active] += 1
        step = _step(jac, residual_vec, damping[active])
        small = residual <= tol_abs
        alpha = np.ones(active.size)
        trial = np.clip(current + step, safety_lo, safety_hi)
        trial_res = np.linalg.norm(volume.evaluate(trial) - target, axis=1)
        accepted = trial_res < residual
        pending = np.flatnonzero(~accepted & ~small)
        for _ in range(HALVINGS):
            if pending.size == 0:
                break
            alpha[pending] *= 0.5
            candidate = np.clip(current[pending] + alpha[pending, None] * step[pending], safety_lo, safety_hi)
            cand_res = np.linalg.norm(volume.evaluate(candidate) - target[pending], axis=1)
            better = cand_res < residual[pending]
            took = pending[better]
            trial[took] = candidate[better]
            trial_res[took] = cand_res[better]
            accepted[took] = True
            pending = pending[~better]
        new = np.where(accepted[:, None], trial, current)
        params[active] = new
        # A point below the tolerance took its polishing step: it is done.
        done = small.copy()
        rows = active
        stuck = ~accepted & ~small
        damping_rows = damping[rows]
        damping_rows[accepted] *= 0.1
        damping_rows[damping_rows < 1e-9] = 0.0
        damping_rows[stuck] = np.maximum(damping_rows[stuck] * 10.0, 1e-3)
        damping[rows] = damping_rows
        give_up = stuck & (damping_rows > 1e8)
        converged[rows[small]] = True
        done |= give_up
        active = rows[~done]
    if active.size:
        # Out of iterations: a point that reached the tolerance on its last step converged.
        final = np.linalg.norm(volume.evaluate(params[active]) - points[active], axis=1)
        converged[active[final <= tol_abs]] = True
    return params, converged, iterations


def _classify(volume, points, params, converged, tol_abs, boundary, residual=None):
    """Inside/outside, clamping onto the box where that keeps the residual small."""
    bounds = np.asarray(volume.bounds, dtype=np.float64)
    lo, hi = bounds[:, 0], bounds[:, 1]
    slack = boundary * (hi - lo)
    within = np.all((params >= lo - slack) & (params <= hi + slack), axis=1)
    clamped = np.clip(params, lo, hi)
    if residual is None:
        residual = np.linalg.norm(volume.evaluate(params) - points, axis=1)
    clamped_res = residual.copy()
    moved = np.flatnonzero(converged & np.any(clamped != params, axis=1))
    if moved.size:
        clamped_res[moved] = np.linalg.norm(volume.evaluate(clamped[moved]) - points[moved], axis=1)
    inside = converged & (within | (clamped_res <= tol_abs))
    # Clamp only where that keeps the tolerance: a point a hair outside a face
    # (within `boundary`) keeps its converged parameters, so `converged` and
    # `residual` always agree.
    snap = inside & (clamped_res <= tol_abs)
    out_params = np.where(snap[:, None], clamped, params)
    out_res = np.where(snap, clamped_res, residual)
    return out_params, out_res, inside


def _grid_start(volume, per_axis):
    bounds = np.asarray(volume.bounds, dtype=np.float64)
    axes = [np.linspace(lo, hi, per_axis) for lo, hi in bounds]
    params = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return params, cKDTree(np.asarray(volume.evaluate(params), dtype=np.float64))


def _starts(volume, frame, points, start, grid):
    guess = _projection(volume, frame, points)
    if start == "projection":
        return guess
    params, tree = grid
    distance, nearest = tree.query(points)
    if start == "grid":
        return params[nearest]
    projected = np.linalg.norm(volume.evaluate(guess) - points, axis=1)
    use_grid = distance < projected
    guess[use_grid] = params[nearest[use_grid]]
    return guess


def _net_box(net):
    flat = np.asarray(net, dtype=np.float64).reshape(-1, 3)
    return np.stack([flat.min(axis=0), flat.max(axis=0)])


def _better(inside_a, res_a, inside_b, res_b):
    """Where result b beats result a: inside first, then the smaller residual."""
    return (inside_b & ~inside_a) | ((inside_b == inside_a) & (res_b < res_a))


def _subdivision_candidates(net, points, depth, candidates, margin):
    """(point, start params) pairs from recursive octant splitting with AABB rejection.

    Pairs are sorted by point, then by distance from the point to the centre of
    the box's control-net bounding box; at most ``candidates`` pairs per point
    survive each level (the nearest), which bounds memory.  ``cut`` (n,) bool
    marks the points that lost a box holding them to that limit: for them an
    empty candidate list proves nothing.
    """
    nets = net[None]
    codes = np.zeros((1, 3), dtype=np.int64)
    pair_point = np.arange(points.shape[0])
    pair_box = np.zeros(points.shape[0], dtype=np.int64)
    cut = np.zeros(points.shape[0], dtype=bool)
    for level in range(depth + 1):
        if pair_point.size == 0:
            break
        if level:
            used, inverse = np.unique(pair_box, return_inverse=True)
            children = _split_octants(nets[used])
            nets = children.reshape(-1, *net.shape)
            codes = (codes[used][:, None, :] * 2 + _OCTANTS[None]).reshape(-1, 3)
            pair_point = np.repeat(pair_point, 8)
            pair_box = (inverse[:, None] * 8 + np.arange(8)).reshape(-1)
        flat = nets.reshape(nets.shape[0], -1, 3)
        low, high = flat.min(axis=1), flat.max(axis=1)
        where = points[pair_point]
        keep = np.all((where >= low[pair_box] - margin) & (where <= high[pair_box] + margin), axis=1)
        pair_point, pair_box = pair_point[keep], pair_box[keep]
        distance = np.linalg.norm(points[pair_point] - 0.5 * (low[pair_box] + high[pair_box]), axis=1)
        order = np.lexsort((pair_box, distance, pair_point))
        pair_point, pair_box = pair_point[order], pair_box[order]
        first = np.searchsorted(pair_point, pair_point, side="left")
        rank = np.arange(pair_point.size) - first
        keep = rank < candidates
        cut[pair_point[~keep]] = True
        pair_point, pair_box, rank = pair_point[keep], pair_box[keep], rank[keep]
    starts = (codes[pair_box] + 0.5) / float(2 ** depth)
    return pair_point, starts, rank, cut


def _subdivision(volume, frame, points, tol_abs, max_iter, boundary, depth, candidates):
    net = np.asarray(volume.control_points, dtype=np.float64)
    n = points.shape[0]
    margin = 10.0 * tol_abs
    pair_point, starts, rank, cut = _subdivision_candidates(net, points, depth, candidates, margin)
    params = _projection(volume, frame, points)
    residual = np.full(n, np.inf)
    inside = np.zeros(n, dtype=bool)
    converged = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=np.int64)
    tried = np.zeros(n, dtype=bool)
    for r in range(int(rank.max()) + 1 if rank.size else 0):
        pick = rank == r
        rows = pair_point[pick]
        fresh = ~inside[rows]
        rows, begin = rows[fresh], starts[pick][fresh]
        if rows.size == 0:
            break
        p, conv, its = _newton_for(volume)(volume, points[rows], begin, tol_abs, max_iter)
        p, res, ins = _classify(volume, points[rows], p, conv, tol_abs, boundary)
        iterations[rows] += its
        take = _better(inside[rows], residual[rows], ins, res) | ~tried[rows]
        sel = rows[take]
        params[sel], residual[sel], inside[sel], converged[sel] = p[take], res[take], ins[take], conv[take]
        tried[rows] = True
    retry = np.flatnonzero(cut & ~inside)
    if retry.size and candidates < 8 ** depth:
        # A box holding the point was dropped by the candidate limit: search
        # again with a wider limit before calling the point outside.
        out = _subdivision(volume, frame, points[retry], tol_abs, max_iter, boundary, depth,
                           min(4 * candidates, 8 ** depth))
        iterations[retry] += out[3]
        take = _better(inside[retry], residual[retry], out[4], out[2]) | ~tried[retry]
        sel = retry[take]
        params[sel], converged[sel], residual[sel], inside[sel] = (out[0][take], out[1][take],
                                                                   out[2][take], out[4][take])
        tried[retry] = True
    rejected = np.flatnonzero(~tried)
    if rejected.size:
        # Outside every control-net box: certainly outside; still report where Newton lands.
        guess = params[rejected]
        p, conv, its = _newton_for(volume)(volume, points[rejected], guess, tol_abs, max_iter)
        res = np.linalg.norm(volume.evaluate(p) - points[rejected], axis=1)
        params[rejected], residual[rejected], converged[rejected] = p, res, conv
        iterations[rejected] = its
        inside[rejected] = False
    return params, converged, residual, iterations, inside


def invert(volume, points, method: str = "newton", tol: float = 1e-10, max_iter: int = 50, *,
           start: str = "auto", boundary: float = BOUNDARY, depth: int = 4, candidates: int = 8,
           fallback: bool = True) -> Inversion:
    """Parameters ``(s, t, u)`` with ``X(s, t, u) = x`` for each point.

    Parameters
    ----------
    volume : ParametricVolume
        The map to invert (for example a `BezierVolume`); ``method="subdivision"``
        needs a Bezier volume (``control_points``).
    points : (n, 3) float
        Points ``x`` to invert; never modified.
    method : {"newton", "projection", "subdivision"}
        Strategy (see the module notes): Newton from the best start, the
        affine estimate alone, or subdivision with bounding-box rejection and a
        Newton polish.
    tol : float
        Convergence tolerance on ``|X(params) - x|``, relative to ``volume.size``.
    max_iter : int
        Newton iterations at most (per start).
    start : {"auto", "projection", "grid"}
        Newton's starting guess: the affine projection, the nearest sample of
        a ``(2 * degree + 1)^3`` grid (k-d tree), or whichever of the two lies
        nearer the point (``"auto"``).
    boundary : float
        Parameters this far outside the box (fraction of its size) count as inside.
    depth : int
        Subdivision levels (``8^depth`` sub-volumes at most).
    candidates : int
        Sub-volumes kept per point and level (the nearest), and Newton starts
        tried per point; points that lost a sub-volume holding them to this
        limit and were not found inside are searched again with four times
        the limit, so the limit bounds memory without ever producing a false
        "outside".
    fallback : bool
        For ``method="newton"`` on a Bezier volume: points that Newton did not
        place inside the box but that lie in the control net's bounding box are
        inverted again by subdivision (Newton can converge to a root of the
        extrapolated polynomial outside the box, or stall, in strongly curved
        cells).

    Returns
    -------
    Inversion
        Per point: ``params``, ``converged``, ``residual``, ``iterations``,
        ``inside``.  Failure is reported per point, not raised.

    Raises
    ------
    InputError
        For whole-call problems only: bad shapes, NaN points, unknown method,
        a volume without the needed methods.

    References
    ----------
    .. [1] S. Coquillart, "Extended free-form deformation", SIGGRAPH '90, 1990.
    .. [2] L. Piegl, W. Tiller, *The NURBS Book*, §6.1, 1997.
    .. [3] Y. L. Ma, W. T. Hewitt, CAGD 20(2):79-99, 2003.

    Examples
    --------
    >>> import numpy as np
    >>> grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 4)] * 3, indexing="ij"), axis=-1)
    >>> net = grid.copy()
    >>> net[..., 2] += 0.3 * np.sin(np.pi * grid[..., 0])      # bend the rest lattice
    >>> volume = BezierVolume(net)
    >>> x = volume.evaluate([[0.2, 0.7, 0.4], [0.0, 0.5, 1.0]])
    >>> result = invert(volume, x)
    >>> result.params.round(9).tolist(), result.inside.tolist()
    ([[0.2, 0.7, 0.4], [0.0, 0.5, 1.0]], [True, True])
    >>> bool(invert(volume, [[3.0, 0.5, 0.5]]).inside[0])
    False
    """
    method = check_choice(method, "method", METHODS)
    start = check_choice(start, "start", STARTS)
    for attribute in ("evaluate", "jacobian", "bounds"):
        if not hasattr(volume, attribute):
            raise InputError(f"`volume` must provide evaluate, jacobian and bounds; "
                             f"{type(volume).__name__} has no `{attribute}`")
    bounds = as_array(volume.bounds, "volume.bounds", shape=(3, 2))
    if np.any(bounds[:, 1] <= bounds[:, 0]):
        raise InputError(f"`volume.bounds` must have lower < upper per axis, got {bounds.tolist()}")
    if method == "subdivision" and np.ndim(getattr(volume, "control_points", None)) != 4:
        raise InputError(f"`volume` must be a Bezier volume (with control_points) for method='subdivision', "
                         f"got {type(volume).__name__}")
    points = as_points(points, "points", dim=3)
    tol = as_positive(tol, "tol")
    boundary = as_positive(boundary, "boundary", allow_zero=True)
    max_iter = as_count(max_iter, "max_iter", 1)
    depth = as_count(depth, "depth", 0, MAX_DEPTH)
    candidates = as_count(candidates, "candidates", 1)
    size = float(getattr(volume, "size", 0.0) or 0.0)
    frame = getattr(volume, "_frame", None) or _affine_frame(volume)
    if size <= 0:
        corners = volume.evaluate(np.stack(np.meshgrid(*bounds, indexing="ij"), axis=-1).reshape(-1, 3))
        size = float(np.linalg.norm(np.ptp(corners, axis=0))) or 1.0
    tol_abs = tol * size
    n = points.shape[0]
    params = np.empty((n, 3))
    converged = np.empty(n, dtype=bool)
    residual = np.empty(n)
    iterations = np.zeros(n, dtype=np.int64)
    inside = np.empty(n, dtype=bool)
    grid = None
    if method == "newton" and start != "projection":
        degree = getattr(volume, "degree", (2, 2, 2))
        grid = _grid_start(volume, max(5, 2 * max(degree) + 1))
    block = SUBDIVISION_CHUNK if method == "subdivision" else NEWTON_CHUNK
    for begin in range(0, n, block):
        sl = slice(begin, min(n, begin + block))
        chunk = points[sl]
        if method == "projection":
            p = _projection(volume, frame, chunk)
            res = np.linalg.norm(volume.evaluate(p) - chunk, axis=1)
            conv = res <= tol_abs
            p, res, ins = _classify(volume, chunk, p, conv, tol_abs, boundary, res)
            params[sl], converged[sl], residual[sl], inside[sl] = p, conv, res, ins
        elif method == "newton":
            begin_params = _starts(volume, frame, chunk, start, grid)
            p, conv, its = _newton_for(volume)(volume, chunk, begin_params, tol_abs, max_iter)
            p, res, ins = _classify(volume, chunk, p, conv, tol_abs, boundary)
            if fallback and np.ndim(getattr(volume, "control_points", None)) == 4:
                box = np.asarray(volume.bounding_box if hasattr(volume, "bounding_box") else
                                 _net_box(volume.control_points))
                retry = np.flatnonzero(~ins & np.all((chunk >= box[0] - 10 * tol_abs)
                                                     & (chunk <= box[1] + 10 * tol_abs), axis=1))
                if retry.size:
                    out = _subdivision(volume, frame, chunk[retry], tol_abs, max_iter, boundary, depth, candidates)
                    its[retry] += out[3]
                    won = retry[out[4]]
                    p[won], conv[won], res[won], ins[won] = (out[0][out[4]], out[1][out[4]],
                                                             out[2][out[4]], True)
            params[sl], converged[sl], residual[sl], iterations[sl], inside[sl] = p, conv, res, its, ins
        else:
            out = _subdivision(volume, frame, chunk, tol_abs, max_iter, boundary, depth, candidates)
            params[sl], converged[sl], residual[sl], iterations[sl], inside[sl] = out
    return Inversion(params, converged, residual, iterations, inside, method)
