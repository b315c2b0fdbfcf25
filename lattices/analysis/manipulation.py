"""Direct manipulation: the pose that moves chosen points of the model to targets.

For a linear deformer ``x = P + W (pose - rest)``, moving the points ``S`` to
targets ``T`` from a pose ``p0`` (positions ``x0``) is the sparse linear
problem ``W_S dP = T - x0_S`` in the change ``dP`` of the free control
points (Hsu, Hughes & Kaufman 1992).  `solve_pose` solves it on
``binding.weights`` with LSQR started from zero, which converges to the
minimum-norm solution when the targets are reachable and to the
minimum-norm least-squares solution when they are not -- exactly what the
pseudo-inverse gives, without forming it.  The ``d`` coordinates share the
matrix; coupled constraints (volume) are solved on ``kron(W, I_d)``.

Constraints on the result, each a linear row (or block) weighted by
``constraint_weight`` on top of the targets:

* ``fixed`` -- control points that may not move (their columns are dropped:
  exact);
* ``keep`` -- points of the model that stay where they are;
* ``barycentre`` -- the mean of all bound points stays (``True``) or goes to a
  given point;
* ``volume`` -- the faces of a closed mesh over the bound points: its volume
  ``V`` is kept to first order, ``grad V . (W dP) = V0 - V``, with
  ``grad_v V = sum_faces (v1 x v2) / 6`` over the faces at ``v``, and the
  linearisation is repeated from the new positions until the volume error
  stops shrinking (Hu, Zhang, Tai & Sun 2001 solve the volume constraint
  with the lattice's own determinant; this first-order iteration is the
  design choice here).

For deformers whose binding has no weight matrix (wires, wraps, axial and
Barr deformers, compositions), the same problem is solved by Gauss-Newton on
the Jacobian of the bound points with respect to the pose parameters
(central differences), each step a minimum-norm least-squares solve,
damped (Levenberg-Marquardt) until it descends.

References
----------
.. [1] W. M. Hsu, J. F. Hughes, H. Kaufman, "Direct manipulation of free-form
   deformations", SIGGRAPH '92, Computer Graphics 26(2):177-184, 1992.
.. [2] S.-M. Hu, H. Zhang, C.-L. Tai, J.-G. Sun, "Direct manipulation of FFD:
   efficient explicit solutions and decomposible multiple point
   constraints", The Visual Computer 17(6):370-379, 2001.
.. [3] C. C. Paige, M. A. Saunders, "LSQR: an algorithm for sparse linear
   equations and sparse least squares", ACM TOMS 8(1):43-71, 1982.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import lsqr

from ..core import LinearBinding
from ..errors import InputError, as_array, as_positive
from ._common import check_binding, check_deformer, flatten_pose, size
from .jacobians import closed_edges

__all__ = ["solve_pose", "SolveInfo", "volume_gradient"]

#: LSQR tolerances (relative residual and relative solution change).
LSQR_TOLERANCE = 1e-14
#: Gauss-Newton: iterations at most and the relative step below which it stops.
MAX_ITERATIONS = 50
STEP_TOLERANCE = 1e-12
#: Relative step of the central differences in pose parameters.
PARAMETER_STEP = 1e-6


@dataclass(frozen=True)
class SolveInfo:
    """What `solve_pose` achieved.

    Attributes
    ----------
    residual : (m,) float
        Distance of each chosen point from its target.
    iterations : int
        Solves done (1 for a linear deformer without a volume constraint).
    lsqr_iterations : int
        LSQR iterations over all solves.
    converged : bool
        The final solve met its tolerance (or Gauss-Newton stopped on a
        small step, not on the iteration limit).
    constraint_residual : float
        Largest violation of a hard constraint (fixed points, barycentre,
        volume), in length units (volume: relative change); 0 without any.
    volume_change : float or None
        ``(V - V0) / |V0|`` of the mesh given as ``volume``.
    """

    residual: np.ndarray
    iterations: int
    lsqr_iterations: int
    converged: bool
    constraint_residual: float
    volume_change: float | None

    @property
    def max_residual(self) -> float:
        return float(self.residual.max()) if self.residual.size else 0.0


def volume_gradient(vertices, faces) -> np.ndarray:
    """``dV/dx`` of the signed volume of a closed triangle mesh, ``(n, 3)``.

    ``V = sum_f v0 . (v1 x v2) / 6``, so the gradient at a vertex is the sum
    of ``(v1 x v2) / 6`` over its faces (with ``v1, v2`` the other two
    vertices in order).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    grad = np.zeros_like(vertices)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    for index, value in ((faces[:, 0], np.cross(b, c)), (faces[:, 1], np.cross(c, a)), (faces[:, 2], np.cross(a, b))):
        np.add.at(grad, index, value / 6.0)
    return grad


def _volume(vertices, faces):
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def _ids(value, n, name):
    ids = np.asarray(value)
    if ids.dtype == bool:
        if ids.shape != (n,):
            raise InputError(f"`{name}` as a mask must have shape ({n},), got {ids.shape}")
        ids = np.flatnonzero(ids)
    ids = np.atleast_1d(ids)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise InputError(f"`{name}` must be integer indices or a boolean mask, got {value!r}")
    if ids.size and (ids.min() < -n or ids.max() >= n):
        raise InputError(f"`{name}` must index 0..{n - 1}, got {ids.min()}..{ids.max()}")
    ids = np.mod(ids, n)
    if np.unique(ids).size != ids.size:
        raise InputError(f"`{name}` must not repeat an index")
    return ids


def solve_pose(deformer, binding, point_ids, targets, pose=None, regularization: float = 0.0, fixed=None,
               return_info: bool = False, *, keep=None, barycentre=None, volume=None,
               constraint_weight: float = 1e3, max_iter: int = MAX_ITERATIONS):
    """The pose that moves the chosen bound points to their targets, changing the controls least.

    Parameters
    ----------
    deformer : Deformer
    binding : Binding
        From ``deformer.bind``.
    point_ids : (m,) int
        Rows of ``binding.points`` to move (distinct).
    targets : (m, d) float
        Where they should go.
    pose : optional
        The pose to start from and change (default ``deformer.rest``).
    regularization : float
        Tikhonov weight ``lambda``: minimise ``|W_S dP - r|^2 + lambda |dP|^2``
        (LSQR's damping ``sqrt(lambda)``); 0 gives the exact minimum-norm solution.
    fixed : (k,) int or (K,) bool, optional
        Controls that may not move: rows of the pose array, or, for a pose that
        is not a control array, entries of the flattened parameter vector.
    return_info : bool
        Also return a `SolveInfo`.
    keep : (k,) int, optional
        Bound points that must stay where ``pose`` puts them.
    barycentre : bool or (d,) float, optional
        Keep the mean of all bound points (``True``) or move it to this point.
    volume : (f, 3) int, optional
        Faces of a closed, consistently oriented mesh over the bound points;
        its volume is kept (to first order, iterated).
    constraint_weight : float
        Weight of the constraint rows relative to the targets.
    max_iter : int
        Linearisations at most (volume iteration, Gauss-Newton).

    Returns
    -------
    pose
        The full pose (same form as ``deformer.rest``); with ``return_info``,
        ``(pose, info)``.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> from lattices.analysis import solve_pose
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    >>> b = lat.bind([[0.5, 0.5, 0.5], [0.2, 0.3, 0.1]])
    >>> pose, info = solve_pose(lat, b, [0], [[0.5, 0.5, 0.8]], return_info=True)
    >>> lat.deform(b, pose)[0].round(9).tolist(), info.max_residual < 1e-12
    ([0.5, 0.5, 0.8], True)
    """
    check_deformer(deformer)
    check_binding(deformer, binding)
    n = binding.n_points
    ids = _ids(point_ids, n, "point_ids")
    dim = binding.points.shape[1]
    targets = as_array(targets, "targets", shape=(ids.size, dim))
    regularization = as_positive(regularization, "regularization", allow_zero=True)
    omega = as_positive(constraint_weight, "constraint_weight")
    given = deformer.rest if pose is None else pose
    pose = deformer.check_pose(given)
    if isinstance(given, (list, tuple, np.ndarray)) and isinstance(deformer.rest, np.ndarray):
        given = as_array(given, "pose", shape=deformer.rest.shape)     # solve in the form of `rest`
    elif not isinstance(given, np.ndarray):
        given = pose
    keep = np.zeros(0, dtype=np.int64) if keep is None else _ids(keep, n, "keep")
    if volume is not None:
        volume = np.asarray(volume)
        closed_edges(volume)
        if volume.min() < 0 or volume.max() >= n:
            raise InputError(f"`volume` faces must index the bound points 0..{n - 1}")
    if barycentre is not None and barycentre is not False:
        barycentre = None if barycentre is True else as_array(barycentre, "barycentre", shape=(dim,))
        want_barycentre = True
    else:
        want_barycentre = False
    problem = _Problem(deformer, binding, ids, targets, keep, want_barycentre, barycentre, volume, omega,
                       regularization, max_iter)
    if isinstance(binding, LinearBinding) and isinstance(pose, np.ndarray) and pose.ndim == 2:
        result, info = problem.linear(pose, fixed)
    else:
        result, info = problem.gauss_newton(given, fixed)
    return (result, info) if return_info else result


class _Problem:
    """The targets and constraints of one `solve_pose` call."""

    def __init__(self, deformer, binding, ids, targets, keep, want_barycentre, barycentre, faces, omega,
                 regularization, max_iter):
        self.deformer, self.binding = deformer, binding
        self.ids, self.targets, self.keep = ids, targets, keep
        self.want_barycentre, self.barycentre_target = want_barycentre, barycentre
        self.faces, self.omega, self.damp = faces, omega, np.sqrt(regularization)
        self.max_iter = max_iter
        self.dim = binding.points.shape[1]
        self.scale = size(deformer, binding.points)

    def _start(self, positions):
        self.keep_at = positions[self.keep].copy()
        self.centre = positions.mean(axis=0) if self.barycentre_target is None else self.barycentre_target
        self.volume0 = _volume(positions, self.faces) if self.faces is not None else None

    def _rows(self, positions, derivative):
        """Rows and right-hand sides of targets and constraints at ``positions``.

        ``derivative(rows)`` gives d(positions[rows]).ravel() / d(unknowns) as
        a sparse ``(len(rows) d, u)`` matrix; ``derivative(None)`` the mean row
        block ``(d, u)``; ``derivative("volume", g)`` the volume row.
        """
        blocks = [derivative(self.ids)]
        rhs = [(self.targets - positions[self.ids]).ravel()]
        if self.keep.size:
            blocks.append(self.omega * derivative(self.keep))
            rhs.append(self.omega * (self.keep_at - positions[self.keep]).ravel())
        if self.want_barycentre:
            blocks.append(self.omega * derivative(None))
            rhs.append(self.omega * (self.centre - positions.mean(axis=0)))
        if self.faces is not None:
            grad = volume_gradient(positions, self.faces)
            row = derivative("volume", grad)
            norm = max(float(np.sqrt(row.multiply(row).sum())), 1e-300)
            blocks.append(self.omega * self.scale * row / norm)
            rhs.append(np.array([self.omega * self.scale * (self.volume0 - _volume(positions, self.faces)) / norm]))
        return sp.vstack(blocks, format="csr"), np.concatenate(rhs)

    def _constraint_residual(self, positions):
        worst = 0.0
        if self.keep.size:
            worst = max(worst, float(np.linalg.norm(positions[self.keep] - self.keep_at, axis=1).max()))
        if self.want_barycentre:
            worst = max(worst, float(np.linalg.norm(positions.mean(axis=0) - self.centre)))
        if self.faces is not None:
            worst = max(worst, abs(self._volume_change(positions)))
        return worst

    def _volume_change(self, positions):
        if self.faces is None:
            return None
        return (_volume(positions, self.faces) - self.volume0) / max(abs(self.volume0), 1e-300)

    def _info(self, positions, iterations, lsqr_iterations, converged):
        residual = np.linalg.norm(positions[self.ids] - self.targets, axis=1)
        return SolveInfo(residual, iterations, lsqr_iterations, converged, self._constraint_residual(positions),
                         self._volume_change(positions))

    def _solve(self, matrix, rhs, extra=0.0):
        out = lsqr(matrix, rhs, damp=np.sqrt(self.damp ** 2 + extra), atol=LSQR_TOLERANCE, btol=LSQR_TOLERANCE,
                   iter_lim=max(100, 20 * matrix.shape[1]))
        return out[0], int(out[2]), out[1] in (0, 1, 2, 4, 5)

    # -- linear deformers: the sparse weights ---------------------------------------
    def linear(self, pose, fixed):
        deformer, binding, dim = self.deformer, self.binding, self.dim
        weights = binding.weights.tocsc()
        n_controls = weights.shape[1]
        free = np.ones(n_controls, dtype=bool)
        if fixed is not None:
            free[_ids(fixed, n_controls, "fixed")] = False
        weights = weights[:, free].tocsr()
        mean_row = sp.csr_matrix(np.asarray(weights.mean(axis=0)))
        identity = sp.identity(dim, format="csr")
        coupled = self.faces is not None

        def derivative(rows, grad=None):
            if isinstance(rows, str):
                return sp.csr_matrix((weights.T @ grad).reshape(1, -1))
            block = mean_row if rows is None else weights[rows]
            return sp.kron(block, identity, format="csr") if coupled else block

        positions = deformer.deform(binding, pose)
        self._start(positions)
        change = np.zeros((int(free.sum()), dim))
        total_lsqr, iterations, converged = 0, 0, True
        previous = np.inf
        for iterations in range(1, self.max_iter + 1):
            matrix, rhs = self._rows(positions, derivative)
            if coupled:
                step, count, ok = self._solve(matrix, rhs)
                step = step.reshape(-1, dim)
            else:
                # The coordinates share the matrix: one solve per coordinate column.
                rhs = rhs.reshape(-1, dim)
                results = [self._solve(matrix, rhs[:, j]) for j in range(dim)]
                step = np.stack([r[0] for r in results], axis=1)
                count, ok = sum(r[1] for r in results), all(r[2] for r in results)
            total_lsqr += count
            converged = ok
            change += step
            full = pose.copy()
            full[free] += change
            positions = deformer.deform(binding, full)
            if not coupled:
                break
            error = abs(self._volume_change(positions))
            if error <= 1e-12 or error >= previous * 0.5:
                break
            previous = error
        return full, self._info(positions, iterations, total_lsqr, converged)

    # -- everything else: Gauss-Newton on the pose Jacobian --------------------------
    def gauss_newton(self, pose, fixed):
        deformer, binding, dim = self.deformer, self.binding, self.dim
        vector, rebuild = flatten_pose(pose)
        if isinstance(pose, np.ndarray) and pose.ndim == 2 and fixed is not None:
            rows = _ids(fixed, pose.shape[0], "fixed")
            frozen = (rows[:, None] * pose.shape[1] + np.arange(pose.shape[1])).ravel()
        else:
            frozen = np.zeros(0, dtype=np.int64) if fixed is None else _ids(fixed, vector.size, "fixed")
        free = np.setdiff1d(np.arange(vector.size), frozen)
        if free.size == 0:
            raise InputError("`fixed` leaves no pose parameter free")

        def evaluate(v):
            return deformer.deform(binding, rebuild(v))

        positions = evaluate(vector)
        self._start(positions)

        def cost(p):
            matrix, rhs = self._rows(p, lambda rows, grad=None: _zero_rows(self, rows))
            return float(rhs @ rhs)

        total_lsqr, converged, iterations = 0, False, 0
        current = cost(positions)
        mu = None
        for iterations in range(1, self.max_iter + 1):
            jac = np.empty((positions.size, free.size))
            for column, index in enumerate(free):
                h = PARAMETER_STEP * max(1.0, abs(vector[index]))
                up, down = vector.copy(), vector.copy()
                up[index] += h
                down[index] -= h
                jac[:, column] = (evaluate(up) - evaluate(down)).ravel() / (2.0 * h)
            full_jac = jac.reshape(positions.shape[0], dim, free.size)

            def derivative(rows, grad=None):
                if isinstance(rows, str):
                    return sp.csr_matrix(np.einsum("nd,ndu->u", grad, full_jac)[None])
                block = full_jac.mean(axis=0) if rows is None else full_jac[rows].reshape(-1, free.size)
                return sp.csr_matrix(block)

            matrix, rhs = self._rows(positions, derivative)
            if mu is None:
                mu = 1e-6 * float(matrix.multiply(matrix).sum()) / max(matrix.shape[1], 1)
            accepted = False
            for _ in range(30):
                # Levenberg-Marquardt: the damping grows until the step descends.
                step, count, _ = self._solve(matrix, rhs, extra=mu)
                total_lsqr += count
                trial = vector.copy()
                trial[free] += step
                trial_positions = evaluate(trial)
                trial_cost = cost(trial_positions)
                if trial_cost < current or trial_cost <= 1e-30:
                    accepted = True
                    mu = mu / 3.0
                    break
                mu = max(mu * 4.0, 1e-12)
            if not accepted:
                converged = True                  # no descent left: a (local) least-squares minimum
                break
            small = np.linalg.norm(step) <= STEP_TOLERANCE * max(1.0, np.linalg.norm(vector))
            vector, positions, improvement = trial, trial_positions, current - trial_cost
            current = trial_cost
            if small or current <= (1e-12 * self.scale) ** 2 or improvement <= 1e-12 * max(current, 1e-300):
                converged = True
                break
        return rebuild(vector), self._info(positions, iterations, total_lsqr, converged)


def _zero_rows(problem, rows):
    """A derivative stub with the right row count (only the right-hand sides are used for the cost)."""
    dim = problem.dim
    if isinstance(rows, str):
        return sp.csr_matrix((1, 1))
    count = dim if rows is None else len(rows) * dim
    return sp.csr_matrix((count, 1))
