"""Scattered-data morphing: radial basis functions (RBF) and inverse distance weighting (IDW).

Both move space by interpolating the displacements ``delta_k = pose_k -
rest_k`` of scattered control points, with no lattice.  Both are linear in the
pose, so they keep the displacement form ``F(P) = P + W(P) @ (pose - rest)``.

**RBF** (Buhmann 2003; the saddle-point form of Forti & Rozza 2014, as PyGeM
solves it).  The displacement field is

    u(x) = sum_k gamma_k phi(|x - x_k|) + p(x),        p affine (``degree=1``),

with ``[[Phi + smoothing I, Q], [Q^T, 0]] [gamma; beta] = [delta; 0]``, where
``Phi_jk = phi(|x_j - x_k|)`` and ``Q`` holds the polynomial basis at the
controls.  The matrix is factorised once, when the deformer is built; the
operator ``A = H^-1[:, :m]`` maps any pose's displacements to the coefficients,
so a pose costs one small product and no solve.  The affine term makes affine
poses exact and the rest pose the identity.

**IDW** (Shepard 1968): ``u(x) = sum_k w_k(x) delta_k / sum_k w_k(x)`` with
``w_k = |x - x_k|^-p`` (``p`` is ``exponent``); ``radius=R`` gives the
modified (local) Shepard weights ``w_k = ((R - d_k)_+ / (R d_k))^p`` of
Franke & Nielson (1980).

PyGeM's parameter files map one to one onto these constructors (the pose
is the file's deformed control points):

=============================================  ==========================================
``parameters_rbf.prm``                         ``RBF``
=============================================  ==========================================
``[Radial Basis Functions] basis function``    ``kernel`` (PyGeM's names, `PYGEM_KERNELS`)
``[Radial Basis Functions] radius``            ``length_scale``
other keys of that section (``k``)             ``order``
``[Control points] original control points``   ``control_points``
``[Control points] deformed control points``   the pose
=============================================  ==========================================

and for an IDW file, ``[Inverse Distance Weighting] power = p`` is
``IDW(control_points, exponent=1, norm=p)`` (PyGeM's power is the order of
the distance's norm, see `IDW`).  PyGeM's names stay in its files and in
`lattices.rig`, which reads and writes them.

References
----------
.. [1] M. D. Buhmann, *Radial Basis Functions*, Cambridge University Press, 2003.
.. [2] D. Forti and G. Rozza, "Efficient geometrical parametrisation techniques
   of interfaces for reduced-order modelling: application to fluid-structure
   interaction coupling problems", Int. J. Comput. Fluid Dyn. 28(3-4), 2014.
.. [3] H. Wendland, "Piecewise polynomial, positive definite and compactly
   supported radial functions of minimal degree", Adv. Comput. Math. 4, 1995.
.. [4] D. Shepard, "A two-dimensional interpolation function for irregularly
   spaced data", Proc. 23rd ACM National Conference, 1968.
.. [5] R. Franke and G. Nielson, "Smooth interpolation of large sets of
   scattered data", Int. J. Numer. Methods Eng. 15, 1980.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .._kernels import scattered as kernels
from .._kernels.scattered import contract_rows, dense_rows, gather_sum
from ..arrays import read_only
from ..core import DenseLinearBinding, LinearBinding, LinearDeformer, chunks
from ..declared import Param
from ..errors import ConditioningWarning, DegenerateError, InputError, as_positive, as_points, check_choice
from ..geometry.points import as_point_source, padded_box
from ..glossary import DEFAULT_CONTROLS
from ..threads import thread_map

__all__ = ["RBF", "IDW", "RBFBinding", "KERNELS", "PYGEM_KERNELS", "kernel"]

#: The built-in radial kernels, in terms of ``d = |x - x_k|`` and the length scale ``r``.
KERNELS = ("gaussian", "multiquadric", "inverse_multiquadric", "thin_plate_spline", "wendland_c2", "polyharmonic")
#: PyGeM's kernel names (``RBFFactory``) and ours: the same functions of ``d`` and ``r``.
PYGEM_KERNELS = {"gaussian_spline": "gaussian", "multi_quadratic_biharmonic_spline": "multiquadric",
                 "inv_multi_quadratic_biharmonic_spline": "inverse_multiquadric",
                 "thin_plate_spline": "thin_plate_spline", "beckert_wendland_c2_basis": "wendland_c2",
                 "polyharmonic_spline": "polyharmonic"}
#: A saddle-point system whose 1-norm condition number exceeds this gets a `ConditioningWarning`.
WARN_CONDITION = 1e10
#: Beyond this the solve keeps fewer than two digits: `DegenerateError`.
MAX_CONDITION = 1e14
#: Controls closer than this times the controls' extent count as coincident.
COINCIDENT = 1e-12
#: What a local RBF system is centred on (`RBF`'s ``stencil``).
STENCILS = ("point", "control")
#: Points per chunk of the local RBF weight evaluation: bounds the ``(chunk, k, d)`` temporaries a
#: thread holds, and gives the threads of a bind (`lattices.threads.thread_map`) chunks to share evenly.
LOCAL_CHUNK = 1 << 14


def kernel(name: str, distance, length_scale: float = 0.5, order: int | None = None) -> np.ndarray:
    """Values of a built-in radial kernel, with PyGeM's definitions.

    With ``s = d / r``:

    ==========================  ====================================================
    ``gaussian``                ``exp(-s^2)``
    ``multiquadric``            ``sqrt(d^2 + r^2)``
    ``inverse_multiquadric``    ``1 / sqrt(d^2 + r^2)``
    ``thin_plate_spline``       ``s^k log s`` (``k = order``, default 2; 0 at ``d = 0``)
    ``wendland_c2``             ``(1 - s)_+^4 (4 s + 1)`` (zero for ``d >= r``)
    ``polyharmonic``            ``s^k`` for odd ``k``, ``s^k log s`` for even ``k`` (default 2)
    ==========================  ====================================================

    Parameters
    ----------
    name : str
        One of `KERNELS` or a PyGeM name (`PYGEM_KERNELS`).
    distance : (...) float
        Distances ``d >= 0``.
    length_scale : float
        ``r > 0`` (PyGeM's ``radius``); the support radius of ``wendland_c2``.
    order : int, optional
        ``k`` of ``thin_plate_spline`` and ``polyharmonic`` (PyGeM's extra parameter ``k``).

    Returns
    -------
    (...) float

    Examples
    --------
    >>> kernel("wendland_c2", [0.0, 0.5, 1.0, 2.0], length_scale=1.0).tolist()
    [1.0, 0.1875, 0.0, 0.0]
    """
    name = _kernel_name(name)
    d = np.asarray(distance, dtype=np.float64)
    r = float(length_scale)
    s = d / r
    if name == "gaussian":
        return np.exp(-s * s)
    if name == "multiquadric":
        return np.sqrt(d * d + r * r)
    if name == "inverse_multiquadric":
        return 1.0 / np.sqrt(d * d + r * r)
    if name == "wendland_c2":
        t = np.maximum(1.0 - s, 0.0)
        return t ** 4 * (4.0 * s + 1.0)
    k = 2 if order is None else int(order)
    if name == "polyharmonic" and k % 2 == 1:
        return s ** k
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 0, s ** k * np.log(np.where(s > 0, s, 1.0)), 0.0)


def _kernel_name(name) -> str:
    if isinstance(name, str) and name in PYGEM_KERNELS:
        return PYGEM_KERNELS[name]
    return check_choice(name, "kernel", KERNELS + tuple(PYGEM_KERNELS))


def _minimum_degree(name: str, order: int) -> int:
    """Lowest polynomial degree that makes the kernel's interpolation problem well posed."""
    if name == "multiquadric":
        return 0
    if name == "thin_plate_spline":
        return 1
    if name == "polyharmonic":
        return order // 2 if order % 2 == 0 else (order + 1) // 2 - 1
    return -1


def _polynomial(points: np.ndarray, origin: np.ndarray, scale: float, degree: int) -> np.ndarray:
    """The polynomial basis ``[1, (x - origin) / scale]`` (degree 1), ``[1]`` (0) or none (-1)."""
    n = points.shape[0]
    if degree < 0:
        return np.zeros((n, 0))
    if degree == 0:
        return np.ones((n, 1))
    return np.hstack([np.ones((n, 1)), (points - origin) / scale])


def _check_controls(controls: np.ndarray) -> float:
    """Refuse coincident controls; return the controls' extent (at least 1e-300)."""
    extent = float(np.ptp(controls, axis=0).max()) if len(controls) > 1 else 1.0
    extent = max(extent, 1e-300)
    pairs = cKDTree(controls).query_pairs(COINCIDENT * extent, output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(v) for v in pairs[0])
        raise DegenerateError(f"`control_points` rows {i} and {j} coincide ({controls[i].tolist()}); "
                              f"{len(pairs)} coincident pair(s) in all: remove the duplicates")
    return extent


def _condition_check(condition: float, what: str) -> None:
    if not np.isfinite(condition) or condition > MAX_CONDITION:
        raise DegenerateError(f"{what} is singular or too ill-conditioned to solve (1-norm condition number "
                              f"{condition:.3g} > {MAX_CONDITION:.0e}); change `length_scale`, the kernel, or add "
                              "`smoothing`")
    if condition > WARN_CONDITION:
        warnings.warn(f"{what} is ill-conditioned (1-norm condition number {condition:.3g}); "
                      f"results may carry errors around {condition * np.finfo(float).eps:.1g} relative",
                      ConditioningWarning, stacklevel=4)


class RBFBinding(LinearBinding):
    """Binding of an `RBF`: kernel values at the points and the solved coefficient operator.

    Layouts (``meta["layout"]``):

    * ``"dense"``: ``kernel`` ``(n, m)`` = ``phi(|p_i - x_k|)``;
    * ``"sparse"``: the same as CSR parts (``kernel_data``, ``kernel_indices``,
      ``kernel_indptr``), for the compactly supported Wendland kernel;
    * ``"local"``: ``stencils`` ``(G, k)`` (control indices of each local
      system), ``group`` ``(n,)`` (which system a point uses) and
      ``local_weights`` ``(n, k)``.

    Global layouts also hold ``coefficients`` ``A = H^-1[:, :m]`` ``(m + q, m)``
    and the polynomial basis' ``origin``, so that ``W = [Phi, Q(P)] @ A``.
    """

    def _kernel_matrix(self):
        if self.meta["layout"] == "dense":
            return self.arrays["kernel"]
        return sp.csr_matrix((self.arrays["kernel_data"], self.arrays["kernel_indices"], self.arrays["kernel_indptr"]),
                             shape=(self.n_points, self.n_controls))

    def _polynomial(self):
        return _polynomial(self.points, self.arrays["origin"], self.meta["scale"], self.meta["degree"])

    def _assemble_weights(self) -> sp.csr_matrix:
        if self.meta["layout"] == "local":
            stencils, group, weights = self.arrays["stencils"], self.arrays["group"], self.arrays["local_weights"]
            k = weights.shape[1]
            indptr = np.arange(0, self.n_points * k + 1, k, dtype=np.int64)
            return sp.csr_matrix((weights.ravel(), stencils[group].ravel(), indptr), shape=(self.n_points, self.n_controls))
        coefficients = self.arrays["coefficients"]
        m = self.n_controls
        weights = self._kernel_matrix() @ coefficients[:m] + self._polynomial() @ coefficients[m:]
        return sp.csr_matrix(weights)

    def displacement(self, delta: np.ndarray) -> np.ndarray:
        """``W @ delta`` without forming ``W``: ``Phi @ (A_phi delta) + Q(P) @ (A_q delta)``."""
        if self.meta["layout"] == "local":
            group, stencils, weights = self.arrays["group"], self.arrays["stencils"], self.arrays["local_weights"]
            delta = np.ascontiguousarray(delta)
            out = np.empty_like(self.points)
            _rows(lambda rows: gather_sum(group[rows], stencils, weights[rows], delta, out[rows]), out.shape[0])
            return out
        m = self.n_controls
        coefficients = self.arrays["coefficients"] @ delta
        if self.meta["layout"] == "dense":
            matrix, head = self.arrays["kernel"], np.ascontiguousarray(coefficients[:m])
            out = np.empty_like(self.points)
            _rows(lambda rows: dense_rows(matrix[rows], head, out[rows]), out.shape[0])
        else:
            out = self._kernel_matrix() @ coefficients[:m]
        return out + self._polynomial() @ coefficients[m:]


def _rows(function, n, size=None, threads=True):
    """``function(rows)`` over chunks of ``size`` rows (`lattices._kernels.scattered.ROWS`), on threads.

    The chunks do not depend on the thread count and each writes only its
    own rows, so neither do the bits.  ``threads=False`` runs them in the
    calling thread, in order (for work that calls a user's callable, which
    need not be thread-safe).
    """
    parts = chunks(n, kernels.ROWS if size is None else size)
    if threads:
        thread_map(function, parts)
    else:
        for rows in parts:
            function(rows)


def _positive_integer(value, name):
    """``value`` as an int >= 1 (integral floats too); anything else, NaN and inf included, is an `InputError`."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if isinstance(value, bool) or not np.isfinite(number) or number != round(number) or number < 1:
        raise InputError(f"`{name}` must be a positive integer, got {value!r}")
    return int(number)


def _as_controls(value, name):
    return as_points(value, name, dim=(2, 3))


def _as_kernel(value, name):
    """A built-in kernel's name (PyGeM's names read as ours), or a callable ``phi(distance, length_scale)``."""
    return value if callable(value) else _kernel_name(value)


def _as_degree(value, name):
    if value not in (-1, 0, 1) or isinstance(value, (bool, np.bool_)):
        raise InputError(f"`{name}` must be -1, 0 or 1, got {value!r}")
    return int(value)


def _as_smoothing(value, name):
    return as_positive(value, name, allow_zero=True)


def _as_norm(value, name):
    """The order ``p >= 1`` of a Minkowski norm (``inf`` allowed), as a float."""
    try:
        norm = float(value)
    except (TypeError, ValueError):
        norm = float("nan")
    if np.isnan(norm) or norm < 1:
        raise InputError(f"`{name}` must be a number >= 1 (or inf), got {value!r}")
    return norm


class _ScatteredControls(LinearDeformer):
    """Shared by `RBF` and `IDW`: distinct control points (2-D or 3-D) as the rest pose."""

    def _set_controls(self, controls) -> float:
        """Keep the checked controls (a fresh array, frozen in place); returns their extent."""
        self.dim = controls.shape[1]
        self._controls = read_only(controls, copy=False)
        return _check_controls(controls)

    @property
    def rest(self) -> np.ndarray:
        """The controls at rest, ``(m, d)`` (read-only)."""
        return self._controls

    @property
    def control_points(self) -> np.ndarray:
        """Same as ``rest``."""
        return self._controls

    def _deform(self, binding, pose):
        delta = pose - self._controls
        if hasattr(binding, "displacement"):
            return binding.points + binding.displacement(delta)
        return binding.points + binding.weights @ delta


class RBF(_ScatteredControls):
    """Radial basis function morphing with an affine term (PyGeM's ``RBF``).

    The displacement field interpolates the controls' displacements::

        F(x) = x + sum_k gamma_k phi(|x - x_k|) + p(x)

    with the coefficients from the saddle-point system of Forti & Rozza
    (see the module notes).  The system is LU-factorised once, here; a pose
    costs only a product with the solved operator.  With ``neighbors=k`` each
    point interpolates from a local system of ``k`` controls (the local RBF of
    scipy's ``RBFInterpolator``), for thousands of controls.

    Parameters
    ----------
    control_points : (m, d) float
        The controls at rest (``d`` = 2 or 3); PyGeM's ``original_control_points``.
    kernel : str or callable
        One of `KERNELS` (or PyGeM's names, `PYGEM_KERNELS`, read as ours),
        or a callable ``phi(distance, length_scale) -> array`` (PyGeM's
        ``func``; a rig cannot store it).
    length_scale : float
        The kernel's length scale ``r``: it sees distances as ``d / r``
        (PyGeM's ``radius``, default 0.5 as there).  For the compactly
        supported ``wendland_c2`` it is also the support radius.
    degree : {1, 0, -1}
        Polynomial term: affine (1, PyGeM's ``c + Q x``), constant (0) or none
        (-1).  Affine poses are exact only with ``degree=1``.  The basis is
        centred and scaled on the controls, which changes the conditioning but
        not the interpolant.
    smoothing : float
        Added to the diagonal of ``Phi``; 0 interpolates exactly (PyGeM has no
        smoothing).
    neighbors : int, optional
        Local RBF: the number ``k`` of controls each local system uses.
    order : int, optional
        ``k`` of ``thin_plate_spline`` and ``polyharmonic`` (PyGeM's
        ``extra_parameter={"k": ...}``; default 2).
    stencil : {"point", "control"}
        With ``neighbors``: ``"point"`` solves one system per distinct set of
        ``k`` nearest controls of the points (exactly scipy's local RBF; costly
        for many points, since most points have their own set), ``"control"``
        uses the ``k`` nearest controls of the point's nearest control (one
        system per control; fast).  Both equal the global RBF when ``k = m``,
        interpolate the controls and reproduce affine poses.

    Notes
    -----
    PyGeM's ``RBF(original_control_points, deformed_control_points, func,
    radius, extra_parameter)`` maps to ``RBF(original_control_points, kernel=
    PYGEM_KERNELS.get(func, func), length_scale=radius, order=extra_parameter.get("k"))``
    and its deformed control points are the pose.  PyGeM solves for
    positions, this for displacements; with the affine term the two
    interpolants are the same.  A local stencil whose controls lie in a
    plane (degree 1) cannot fix the affine part across that plane; it is
    solved with the polynomials it does determine: the polynomial part is
    constant across the plane (the kernel part still varies there).  The Wendland kernel is compactly supported:
    the binding's kernel matrix is sparse, and with ``degree=-1`` a point
    farther than ``length_scale`` from every control has a zero weight row and
    ``inside`` False (with a polynomial term it still follows the affine part
    of the fit).

    Raises
    ------
    DegenerateError
        Coincident controls, controls in a plane with ``degree=1``, or a system
        whose condition number exceeds `MAX_CONDITION`.  Above `WARN_CONDITION`
        a `ConditioningWarning` gives the condition number.

    References
    ----------
    Forti & Rozza 2014; Buhmann 2003; Wendland 1995 (module notes).

    Examples
    --------
    >>> import numpy as np
    >>> controls = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    >>> rbf = RBF(controls, kernel="thin_plate_spline", length_scale=1.0)
    >>> pose = controls @ np.diag([2.0, 1.0, 1.0])          # an affine pose
    >>> rbf([[0.5, 0.5, 0.5]], pose).round(12).tolist()
    [[1.0, 0.5, 0.5]]
    """

    parameters = (
        Param("control_points", "points", check=_as_controls, doc="the controls at rest"),
        Param("kernel", "function", "gaussian", check=_as_kernel, doc="the radial kernel phi: a name or a callable"),
        Param("length_scale", "distance", 0.5, check=as_positive, formerly=("radius",),
              doc="the kernel's length scale r"),
        Param("degree", "count", 1, check=_as_degree, doc="the polynomial term: 1 affine, 0 constant, -1 none"),
        Param("smoothing", "scalar", 0.0, check=_as_smoothing, doc="added to the kernel matrix's diagonal"),
        Param("neighbors", "count", None, check=_positive_integer, doc="local RBF: controls per local system"),
        Param("order", "count", None, check=_positive_integer, doc="the order of the polyharmonic kernels"),
        Param("stencil", "choice", "point", choices=STENCILS, doc="what a local system is centred on"),
    )

    def __init__(self, control_points, kernel="gaussian", length_scale: float = 0.5, degree: int = 1,
                 smoothing: float = 0.0, neighbors: int | None = None, order: int | None = None,
                 stencil: str = "point"):
        extent = self._set_controls(control_points)
        controls = self._controls
        self.length_scale, self.smoothing, self.degree = length_scale, smoothing, degree
        if callable(kernel):
            self.kernel_name, self._phi = getattr(kernel, "__name__", "callable"), kernel
        else:
            self.kernel_name, self._phi = kernel, None
        self.order, self.stencil = order, stencil
        m = controls.shape[0]
        q = 0 if self.degree < 0 else (1 if self.degree == 0 else self.dim + 1)
        if neighbors is not None:
            neighbors = min(neighbors, m)
            if neighbors < max(q, 1):
                raise InputError(f"`neighbors` must be at least {max(q, 1)} for degree={self.degree}, got {neighbors}")
        self.neighbors = neighbors
        if m < q:
            raise DegenerateError(f"`control_points`: degree={self.degree} needs at least {q} controls, got {m}")
        if self._phi is None:
            minimum = _minimum_degree(self.kernel_name, 2 if self.order is None else self.order)
            if self.degree < minimum:
                warnings.warn(f"kernel {self.kernel_name!r} needs a polynomial term of degree >= {minimum} for a "
                              f"well-posed system; `degree` is {self.degree}", ConditioningWarning, stacklevel=2)
        self._origin = read_only(controls.mean(axis=0))
        self._scale = extent
        polynomial = _polynomial(controls, self._origin, self._scale, self.degree)
        if q > 1 and np.linalg.matrix_rank(polynomial) < q:
            raise DegenerateError(f"`control_points` lie in a {'line' if self.dim == 2 else 'plane'} or on fewer "
                                  f"dimensions; degree=1 needs controls spanning {self.dim}-D space")
        if self.neighbors is None:
            self._coefficients = read_only(self._solve(controls, polynomial, "the RBF system"), copy=False)
        else:
            self._tree = cKDTree(controls)
            if self.stencil == "control":
                _, stencils = self._tree.query(controls, self.neighbors)
                stencils = np.sort(np.asarray(stencils, dtype=np.int64).reshape(m, -1), axis=1)
                self._control_stencils = read_only(stencils, copy=False, dtype=np.int32)
                operators, centroids = self._local_operators(self._control_stencils)
                self._control_operators = read_only(operators, copy=False)
                self._control_centroids = read_only(centroids, copy=False)

    # -- kernels and systems ----------------------------------------------
    def kernel(self, distance) -> np.ndarray:
        """The radial kernel ``phi(d)`` of this deformer at the given distances."""
        distance = np.asarray(distance, dtype=np.float64)
        if self._phi is not None:
            values = np.asarray(self._phi(distance, self.length_scale), dtype=np.float64)
            if values.shape != distance.shape:
                raise InputError(f"`kernel` callable must return an array shaped like its distances "
                                 f"{distance.shape}, got {values.shape}")
            if not np.isfinite(values).all():
                raise InputError("`kernel` callable returned NaN or inf")
            return values
        return kernel(self.kernel_name, distance, self.length_scale, self.order)

    def _saddle(self, controls, polynomial) -> np.ndarray:
        m, q = polynomial.shape
        system = np.zeros((m + q, m + q))
        system[:m, :m] = self.kernel(cdist(controls, controls))
        system[:m, :m] += self.smoothing * np.eye(m)
        system[:m, m:] = polynomial
        system[m:, :m] = polynomial.T
        return system

    def _solve(self, controls, polynomial, what) -> np.ndarray:
        """``H^-1[:, :m]`` of the global system, with its condition checked."""
        system = self._saddle(controls, polynomial)
        m = controls.shape[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", la.LinAlgWarning)
            lu, pivots = la.lu_factor(system, check_finite=False)
        rcond, info = la.lapack.dgecon(lu, np.abs(system).sum(axis=0).max(), norm="1")
        has_zero_pivot = not np.all(np.abs(np.diag(lu)) > 0)
        _condition_check(np.inf if has_zero_pivot or rcond <= 0 else 1.0 / rcond, what)
        unit = np.zeros((system.shape[0], m))
        unit[:m] = np.eye(m)
        return la.lu_solve((lu, pivots), unit, check_finite=False)

    def coefficients(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """Kernel weights ``gamma`` ``(m, d)`` and polynomial coefficients ``beta`` ``(q, d)`` of a pose.

        The polynomial basis is ``[1, (x - origin) / scale]`` with the controls'
        centroid and extent (global RBF only).
        """
        if self.neighbors is not None:
            raise InputError("`coefficients` exist for the global RBF only (this one has `neighbors`)")
        solved = self._coefficients @ (self.check_pose(pose) - self._controls)
        return solved[:self.n_controls], solved[self.n_controls:]

    def _local_operators(self, stencils: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H_g^-1[:, :k]`` of each local system ``(G, k + q, k)`` and its polynomial origin ``(G, d)``.

        Each local polynomial basis is centred on its stencil's centroid, so
        that a stencil in a plane leaves exactly the direction across the
        plane undetermined (see `_reduced_inverse`).
        """
        count, k = stencils.shape
        q = _polynomial(self._controls[:1], self._origin, self._scale, self.degree).shape[1]
        operators = np.empty((count, k + q, k))
        centroids = self._controls[stencils].mean(axis=1)
        worst, worst_group = 0.0, 0
        for groups in chunks(count, max(1, (1 << 22) // (k + q) ** 2)):
            local = self._controls[stencils[groups]]                    # (g, k, d)
            size = local.shape[0]
            polynomial = _polynomial((local - centroids[groups, None, :]).reshape(-1, self.dim), 0.0, self._scale,
                                     self.degree).reshape(size, k, q)
            systems = np.zeros((size, k + q, k + q))
            systems[:, :k, :k] = self.kernel(np.linalg.norm(local[:, :, None, :] - local[:, None, :, :], axis=3))
            systems[:, :k, :k] += self.smoothing * np.eye(k)
            systems[:, :k, k:] = polynomial
            systems[:, k:, :k] = polynomial.transpose(0, 2, 1)
            try:
                inverses = np.linalg.inv(systems)
            except np.linalg.LinAlgError:                             # some exactly singular: one by one
                inverses = np.full_like(systems, np.inf)
                for at, system in enumerate(systems):
                    try:
                        inverses[at] = np.linalg.inv(system)
                    except np.linalg.LinAlgError:
                        pass
            with np.errstate(invalid="ignore", over="ignore"):
                condition = np.abs(systems).sum(axis=1).max(axis=1) * np.abs(inverses).sum(axis=1).max(axis=1)
            condition = np.where(np.isfinite(condition), condition, np.inf)
            for bad in np.flatnonzero(~(condition <= MAX_CONDITION)):
                inverses[bad], condition[bad] = self._reduced_inverse(systems[bad], k)
            at = int(np.argmax(condition))
            if condition[at] > worst:
                worst, worst_group = float(condition[at]), groups.start + at
            operators[groups] = inverses[:, :, :k]
        controls = stencils[worst_group].tolist()
        _condition_check(worst, f"the local RBF system of controls {controls[:8]}" + ("..." if k > 8 else ""))
        return operators, centroids

    @staticmethod
    def _reduced_inverse(system: np.ndarray, k: int):
        """Inverse of a local system whose controls do not determine the whole polynomial.

        Coplanar (or collinear) stencil controls leave the affine part across
        their plane undetermined: the system is solved with the polynomials
        the stencil does determine (the row space of its ``Q``, centred on the
        stencil): the polynomial part is constant across that plane.  Returns the inverse in
        the full basis (zero rows for the dropped directions) and its
        condition number; a stencil whose ``Q`` has full rank is returned as
        it is (singular: the kernel is at fault).
        """
        polynomial = system[:k, k:]
        _, values, rows = np.linalg.svd(polynomial, full_matrices=False)
        rank = int(np.sum(values > values[0] * 1e-10)) if values.size and values[0] > 0 else 0
        if rank == polynomial.shape[1]:
            return np.full_like(system, np.inf), np.inf
        basis = rows[:rank].T                                            # (q, r) orthonormal
        reduced = np.zeros((k + rank, k + rank))
        reduced[:k, :k] = system[:k, :k]
        reduced[:k, k:] = polynomial @ basis
        reduced[k:, :k] = reduced[:k, k:].T
        try:
            inverse = np.linalg.inv(reduced)
        except np.linalg.LinAlgError:
            return np.full_like(system, np.inf), np.inf
        condition = np.abs(reduced).sum(axis=0).max() * np.abs(inverse).sum(axis=0).max()
        full = np.zeros_like(system)
        full[:k, :k] = inverse[:k, :k]
        full[k:, :k] = basis @ inverse[k:, :k]
        return full, condition

    # -- bind ----------------------------------------------------------------
    def _bind(self, points) -> RBFBinding:
        meta = {"scale": self._scale, "degree": self.degree}
        base = {"origin": self._origin}
        n = points.shape[0]
        if self.neighbors is not None:
            stencils, group, operators, centroids = self._local_groups(points)
            weights = self._local_weights(points, stencils, group, operators, centroids)
            arrays = {"stencils": stencils, "group": group, "local_weights": weights, **base}
            return self._linear_binding(points, np.ones(n, dtype=bool), arrays=arrays,
                                        meta={**meta, "layout": "local"}, cls=RBFBinding)
        arrays = {"coefficients": self._coefficients, **base}
        if self.kernel_name == "wendland_c2" and self._phi is None:
            kernel_matrix = self._sparse_kernel(points)
            arrays.update(kernel_data=kernel_matrix.data, kernel_indices=kernel_matrix.indices,
                          kernel_indptr=kernel_matrix.indptr)
            inside = np.ones(n, dtype=bool) if self.degree >= 0 else np.diff(kernel_matrix.indptr) > 0
            return self._linear_binding(points, inside, arrays=arrays, meta={**meta, "layout": "sparse"},
                                        cls=RBFBinding)
        kernel_matrix = np.empty((n, self.n_controls))
        for rows in chunks(n, label="RBF bind"):
            kernel_matrix[rows] = self.kernel(cdist(points[rows], self._controls))
        arrays["kernel"] = kernel_matrix
        return self._linear_binding(points, np.ones(n, dtype=bool), arrays=arrays, meta={**meta, "layout": "dense"},
                                    cls=RBFBinding)

    def _sparse_kernel(self, points) -> sp.csr_matrix:
        tree = cKDTree(self._controls)
        parts = []
        for rows in chunks(points.shape[0], label="RBF bind"):
            near = cKDTree(points[rows]).sparse_distance_matrix(tree, self.length_scale, output_type="coo_matrix")
            near.data = self.kernel(near.data)
            parts.append(near.tocsr())
        matrix = sp.vstack(parts, format="csr")
        matrix.eliminate_zeros()
        matrix.sort_indices()
        return matrix

    def _local_groups(self, points):
        """Per point, which local system it uses: ``(stencils (G, k), group (n,), operators)``."""
        if self.stencil == "control":
            _, nearest = self._tree.query(points, 1, workers=-1)
            return (self._control_stencils, np.asarray(nearest, dtype=np.int32), self._control_operators,
                    self._control_centroids)
        _, stencils = self._tree.query(points, self.neighbors, workers=-1)
        stencils = np.sort(np.asarray(stencils, dtype=np.int64).reshape(points.shape[0], -1), axis=1)
        # Group equal stencils by a random 64-bit hash of each row, then verify.
        salt = np.random.default_rng(0).integers(1, 2 ** 62, stencils.shape[1])
        _, first, group = np.unique((stencils * salt).sum(axis=1), return_index=True, return_inverse=True)
        if not np.array_equal(stencils[first][group.ravel()], stencils):
            _, first, group = np.unique(stencils, axis=0, return_index=True, return_inverse=True)
        unique = np.ascontiguousarray(stencils[first], dtype=np.int32)
        return (unique, group.ravel().astype(np.int32)) + self._local_operators(unique)

    def _local_weights(self, points, stencils, group, operators, centroids) -> np.ndarray:
        """``w(x) = [phi(|x - x_S|), Q(x - c_g)] @ H_g^-1[:, :k]`` per point."""
        n, k = points.shape[0], stencils.shape[1]
        weights = np.empty((n, k))
        operators = np.ascontiguousarray(operators)

        def run(rows):
            chunk_group = group[rows]
            local = self._controls[stencils[chunk_group]]              # (c, k, d)
            values = self.kernel(np.linalg.norm(points[rows, None, :] - local, axis=2))
            basis = np.hstack([values, _polynomial(points[rows] - centroids[chunk_group], 0.0, self._scale,
                                                   self.degree)])
            contract_rows(basis, chunk_group, operators, weights[rows])

        # Chunks of a fixed size on threads (numpy and the kernel release the GIL), each writing its own rows;
        # a kernel given as a callable runs in this thread.
        _rows(run, n, LOCAL_CHUNK, threads=self._phi is None)
        return weights

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, **options) -> "RBF":
        """An RBF whose controls lie on a regular grid over the padded box of ``points``.

        Parameters
        ----------
        points : (n, d) float, Mesh, pyvista dataset or trimesh
            The points to cover (``d`` = 2 or 3; a mesh's vertices).
        controls : int, optional
            About how many controls: ``k`` per axis, ``k^d`` nearest;
            default `lattices.glossary.DEFAULT_CONTROLS` (64: 4^3, or 8^2 in
            2-D), at least ``2^d``.
        padding : float
            The margin on each side, a fraction of the largest extent.
        **options
            The other `RBF` parameters.  ``length_scale`` defaults to the grid
            spacing ``h`` for the Gaussian and (inverse) multiquadric kernels
            (whose conditioning worsens fast as ``r / h`` grows), ``3 h`` for
            the Wendland kernel (so that supports overlap) and ``2 h``
            otherwise.
        """
        grid, spacing = _grid_controls(points, controls, padding)
        name = options.get("kernel", "gaussian")
        name = PYGEM_KERNELS.get(name, name) if isinstance(name, str) else None
        factor = {"gaussian": 1.0, "multiquadric": 1.0, "inverse_multiquadric": 1.0, "wendland_c2": 3.0}.get(name, 2.0)
        options.setdefault("length_scale", factor * spacing)
        return cls(grid, **options)


def _grid_controls(points, controls, padding):
    """About ``controls`` points on a regular grid filling the padded box; and the largest spacing."""
    points = as_point_source(points, "points", dim=(2, 3)).points
    _, low, extent = padded_box(points, padding, dim=points.shape[1])
    count = DEFAULT_CONTROLS if controls is None else int(round(as_positive(controls, "controls")))
    if count < 2 ** points.shape[1]:
        raise InputError(f"`controls` must be at least {2 ** points.shape[1]}, got {controls!r}")
    per_axis = max(2, int(round(count ** (1.0 / points.shape[1]))))
    axes = [np.linspace(low[a], low[a] + extent[a], per_axis) for a in range(points.shape[1])]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, points.shape[1])
    return grid, float(extent.max()) / (per_axis - 1)


class IDW(_ScatteredControls):
    """Inverse distance weighting: Shepard's method and its modified (local) form.

    ``F(x) = x + sum_k w_k(x) delta_k / sum_k w_k(x)`` with

    * ``radius=None``: ``w_k = d_k^-p`` (Shepard 1968; ``p`` is ``exponent``),
      every control moves every point;
    * ``radius=R``: ``w_k = ((R - d_k)_+ / (R d_k))^p`` (Franke & Nielson
      1980), so only controls closer than ``R`` count, the weights are sparse,
      and a point with no control within ``R`` stays put (``inside`` False).

    ``d_k = |x - x_k|_norm``; a point on a control takes that control's
    displacement exactly.  IDW interpolates the controls and reproduces
    translations but not other affine maps.  The weights are evaluated
    divided by the nearest control's, ``(d_min / d_k)^p`` (modified:
    ``((R - d_k)_+ d_min / ((R - d_min) d_k))^p``), which lie in ``[0,
    1]``: the same normalised weights, but no ``d^-p`` to overflow near a
    control or underflow far from all of them (``exponent=200`` at distance
    100).

    Parameters
    ----------
    control_points : (m, d) float
        The controls at rest (``d`` = 2 or 3).
    exponent : float
        The exponent ``p`` of the weights (> 0; 2 is Shepard's choice).
    radius : float, optional
        Support radius of the modified Shepard weights.
    norm : float
        Order of the Minkowski norm of the distance (2: Euclidean; ``inf`` allowed).

    Notes
    -----
    PyGeM's ``IDW(original_control_points, deformed_control_points, power=p)``
    weights by ``1 / |x - x_k|_p``: its ``power`` is the order of the norm and
    the exponent is 1.  Reproduce it with ``IDW(original_control_points,
    exponent=1, norm=p)`` and the deformed control points as the pose.

    References
    ----------
    Shepard 1968; Franke & Nielson 1980 (module notes).

    Examples
    --------
    >>> import numpy as np
    >>> idw = IDW([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    >>> pose = idw.rest + [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    >>> idw([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]], pose).tolist()
    [[0.5, 0.0, 0.5], [1.0, 0.0, 1.0]]
    """

    parameters = (
        Param("control_points", "points", check=_as_controls, doc="the controls at rest"),
        Param("exponent", "scalar", 2.0, check=as_positive, formerly=("power",), doc="the exponent p of the weights"),
        Param("radius", "distance", None, check=as_positive, doc="the support radius of modified Shepard weights"),
        Param("norm", "scalar", 2.0, check=_as_norm, doc="the order of the distance's Minkowski norm"),
    )

    def __init__(self, control_points, exponent: float = 2.0, radius: float | None = None, norm: float = 2.0):
        self._set_controls(control_points)
        self.exponent, self.radius, self.norm = exponent, radius, norm
        self._tree = cKDTree(self._controls)

    def _distances(self, points) -> np.ndarray:
        if self.norm == 2.0:
            return cdist(points, self._controls)
        if np.isinf(self.norm):
            return cdist(points, self._controls, "chebyshev")
        return cdist(points, self._controls, "minkowski", p=self.norm)

    def _nearest(self, distance: np.ndarray, rows: slice) -> np.ndarray:
        """The distance to the nearest control, checked finite (``|x - x_k|`` overflows past ~1e308)."""
        if not np.isfinite(distance).all():
            row = int(np.flatnonzero(~np.isfinite(distance))[0])
            raise InputError(f"`points` row {rows.start + row} is too far from the controls for its distance "
                             f"to them to be computed")
        return distance

    def _bind(self, points):
        n, m = points.shape[0], self.n_controls
        if self.radius is not None:
            return self._bind_local(points)
        dense = np.empty((m, n))
        for rows in chunks(n, label="IDW bind"):
            distance = self._distances(points[rows])
            nearest = self._nearest(distance.min(axis=1), rows)
            on = distance == 0
            hit = nearest == 0
            # (d_min / d_k)^p: in [0, 1], 1 for the nearest control, so neither d^-p's overflow
            # near a control nor its underflow far from all of them (both gave 0/0) can occur.
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = nearest[:, None] / distance
            weights = ratio * ratio if self.exponent == 2 else ratio ** self.exponent
            weights[hit] = on[hit]
            dense[:, rows] = (weights / weights.sum(axis=1, keepdims=True)).T
        return self._linear_binding(points, np.ones(n, dtype=bool), arrays={"dense_weights": dense},
                                    cls=DenseLinearBinding)

    def _bind_local(self, points):
        n, radius = points.shape[0], self.radius
        parts = []
        for rows in chunks(n, label="IDW bind"):
            near = cKDTree(points[rows]).sparse_distance_matrix(self._tree, radius, p=self.norm,
                                                                  output_type="coo_matrix").tocsr()
            near.sort_indices()
            distance = near.data
            gap, index = self._tree.query(points[rows], 1, p=self.norm)
            # Normalised by the nearest control's weight, ((R - d_k) d_min / ((R - d_min) d_k))^p is in
            # [0, 1] (both factors are), where the raw weight overflows near a control.
            # sparse_distance_matrix drops exact zeros: points on a control are found separately.
            nearest = np.repeat(self._nearest(gap, rows), np.diff(near.indptr))
            support = np.maximum(radius - distance, 0.0)
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(support > 0, support / (radius - nearest) * (nearest / distance), 0.0)
            # The tree's nearest distance and the matrix's may differ in the last bit: the nearest stays 1.
            near.data = np.minimum(ratio, 1.0) ** self.exponent
            near.data[distance == 0] = 0.0
            on = np.flatnonzero(gap == 0)
            if on.size:
                keep = np.ones(near.shape[0], dtype=bool)
                keep[on] = False
                near = sp.diags(keep.astype(float)) @ near
                near = near + sp.csr_matrix((np.ones(on.size), (on, index[on])), shape=near.shape)
            near.eliminate_zeros()
            parts.append(near.tocsr())
        weights = sp.vstack(parts, format="csr")
        totals = np.asarray(weights.sum(axis=1)).ravel()
        inside = totals > 0
        weights = sp.diags(np.where(inside, 1.0 / np.where(inside, totals, 1.0), 0.0)) @ weights
        return self._linear_binding(points, inside, weights=weights.tocsr())

    @classmethod
    def around(cls, points, controls: int | None = None, padding: float = 0.05, **options) -> "IDW":
        """An IDW whose controls lie on a regular grid over the padded box of ``points``.

        ``points`` may be an array, a `lattices.Mesh`, a pyvista dataset or
        a trimesh; ``controls`` (default
        `lattices.glossary.DEFAULT_CONTROLS`, 64) and ``padding`` are as in
        `RBF.around`, ``options`` the other `IDW` parameters.
        """
        grid, _ = _grid_controls(points, controls, padding)
        return cls(grid, **options)
