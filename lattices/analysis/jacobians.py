"""Jacobians, their determinant and singular values, folds, and the volume of closed meshes.

For a deformation ``F`` the Jacobian ``J = dF/dx`` says how it acts on small
neighbourhoods: ``det J`` is the local volume ratio (``det J <= 0`` is a fold,
the map turns space inside out there), and the singular values of ``J`` are
the principal stretches (their ratio is the anisotropy).  `jacobian` uses the
deformer's own ``jacobian(binding, pose)`` where it offers one (the subclass
protocol of `lattices.core.Deformer`: `Parallelepiped.jacobian` from the basis
derivatives, the Barr deformers' closed forms, ...) and central differences of
``deform`` otherwise, so it works for every deformer.

`folds` evaluates ``det J`` at the bound points and, where the deformer offers
its cells as Bezier volumes (a ``bezier_cells(pose)`` method: Bernstein and
B-spline parallelepipeds after Bezier extraction, extended lattices), also
certifies its sign over every cell with the Bernstein coefficients of ``det J``
(`lattices.inversion.certify_jacobian_sign`), which finds folds between the
sample points.  Both hooks are found by name; no back-end is special-cased.

References
----------
.. [1] T. W. Sederberg, S. R. Parry, "Free-form deformation of solid geometric
   models", SIGGRAPH '86, 1986 (volume change from the Jacobian).
.. [2] J. Gain, N. Dodgson, "Preventing self-intersection under free-form
   deformation", IEEE TVCG 7(4):289-298, 2001.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import inversion
from ..errors import InputError, as_array, as_positive
from ..sensitivities import deformer_size as size
from ..sensitivities import point_differences
from ._common import check_binding, check_deformer

__all__ = ["jacobian", "determinant", "singular_values", "Folds", "folds", "bezier_cells", "signed_volume",
           "closed_edges"]

#: ``det J`` at or below this counts as a fold at a point.
FOLD_DETERMINANT = 1e-12


def jacobian(deformer, binding, pose=None, step: float | None = None, method: str = "auto") -> np.ndarray:
    """Jacobian ``J = dF/dx`` of any deformer at its bound points.

    Parameters
    ----------
    deformer : Deformer
    binding : Binding
        From ``deformer.bind``; ``J`` is evaluated at ``binding.points``.
    pose : optional
        Default: ``deformer.pose``.
    step : float, optional
        Central-difference step (default ``1e-6`` times the deformer's size).
    method : {"auto", "analytic", "differences"}
        ``"auto"`` uses the deformer's ``jacobian(binding, pose)`` where it has
        one (`Parallelepiped.jacobian`; the Barr deformers' closed forms),
        central differences otherwise; ``"analytic"`` insists on the
        deformer's own.

    Returns
    -------
    (n, d, d) float
        ``J[p, i, j] = dF_i / dx_j``.

    Notes
    -----
    Central differences bind the points ``x +- h e_j`` afresh and take
    ``(F(x + h e_j) - F(x - h e_j)) / 2h``: accurate to ``O(h^2)`` where ``F``
    is smooth, and a one-sided mix where ``x`` lies within ``h`` of a region
    boundary across which ``F`` is not differentiable.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    >>> b = lat.bind([[0.3, 0.4, 0.5]])
    >>> J = jacobian(lat, b, lat.rest * [2.0, 1.0, 1.0])
    >>> (np.round(J[0], 6) + 0.0).tolist()
    [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    check_deformer(deformer)
    check_binding(deformer, binding)
    if method not in ("auto", "analytic", "differences"):
        raise InputError(f"`method` must be one of 'auto', 'analytic', 'differences'; got {method!r}")
    pose = deformer.pose if pose is None else pose
    analytic = _analytic(deformer)
    if method == "analytic" and analytic is None:
        raise InputError(f"`method`: {type(deformer).__name__} has no analytic Jacobian; use 'differences'")
    if analytic is not None and method != "differences":
        return analytic(binding, pose)
    return differences(deformer, binding.points, pose, step)


def _analytic(deformer):
    """The deformer's ``jacobian(binding, pose)`` hook, or None."""
    hook = getattr(deformer, "jacobian", None)
    return hook if callable(hook) else None


def differences(deformer, points, pose, step: float | None = None) -> np.ndarray:
    """Central-difference Jacobian of ``deformer`` at ``points`` (bound afresh); see `jacobian`."""
    return point_differences(deformer, points, pose, None if step is None else as_positive(step, "step"))


def determinant(jac) -> np.ndarray:
    """``det J`` per point: the local volume ratio (``<= 0`` is a fold).

    Parameters
    ----------
    jac : (n, d, d) float

    Returns
    -------
    (n,) float
    """
    jac = _check_jacobian(jac)
    return np.linalg.det(jac)


def singular_values(jac) -> np.ndarray:
    """Principal stretches: the singular values of ``J`` per point, largest first.

    ``s[:, 0]`` is the largest stretch, ``s[:, -1]`` the smallest and
    ``s[:, 0] / s[:, -1]`` the anisotropy (condition number).

    Parameters
    ----------
    jac : (n, d, d) float

    Returns
    -------
    (n, d) float
    """
    jac = _check_jacobian(jac)
    return np.linalg.svd(jac, compute_uv=False)


def _check_jacobian(jac):
    jac = as_array(jac, "jac")
    if jac.ndim != 3 or jac.shape[1] != jac.shape[2]:
        raise InputError(f"`jac` must have shape (n, d, d), got shape {jac.shape}")
    return jac


@dataclass(frozen=True)
class Folds:
    """Outcome of `folds`.

    Attributes
    ----------
    determinant : (n,) float
        ``det J`` at the bound points.
    at_points : (n,) bool
        ``det J <= FOLD_DETERMINANT`` there (only influenced points can fold).
    cells : tuple of JacobianSign, or None
        The certified sign of ``det J`` over each Bezier cell of the lattice
        (`bezier_cells`), or None where the deformer has no Bezier cells.
    folded_cells : (c,) bool or None
        Cells whose ``det J`` changes sign or has the sign opposite to the rest
        lattice's.
    """

    determinant: np.ndarray
    at_points: np.ndarray
    cells: tuple | None
    folded_cells: np.ndarray | None

    @property
    def folded(self) -> bool:
        """Any fold, at a point or certified in a cell."""
        return bool(self.at_points.any() or (self.folded_cells is not None and self.folded_cells.any()))

    def __repr__(self) -> str:
        # Counts, not arrays: a report over a model's vertices holds tens of thousands of entries.
        n = int(self.determinant.shape[0])
        parts = [f"n_points={n}", f"folded_points={int(np.count_nonzero(self.at_points))}"]
        if n:
            parts.append(f"min_determinant={float(np.min(self.determinant)):.3g}")
        if self.folded_cells is None:
            parts.append("cells=None")
        else:
            parts += [f"n_cells={int(self.folded_cells.shape[0])}",
                      f"folded_cells={int(np.count_nonzero(self.folded_cells))}"]
        return f"Folds({', '.join(parts)})"


def folds(deformer, binding, pose=None, certify: bool = True) -> Folds:
    """Where the deformation folds: ``det J <= 0`` at the points, certified per cell where possible.

    Parameters
    ----------
    deformer : Deformer
    binding : Binding
    pose : optional
        Default: ``deformer.pose``.
    certify : bool
        Also certify the sign of ``det J`` over every Bezier cell (see
        `bezier_cells`) with `lattices.inversion.certify_jacobian_sign`; this
        catches folds between the bound points.

    Returns
    -------
    Folds

    Examples
    --------
    >>> import numpy as np, lattices
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    >>> pose = lat.rest.copy()
    >>> pose[13, 0] = 3.5                  # drag the centre control point far past the far face
    >>> report = folds(lat, lat.bind([[0.1, 0.5, 0.5]]), pose)
    >>> bool(report.at_points[0]), report.folded
    (False, True)
    """
    pose = deformer.pose if pose is None else pose
    jac = jacobian(deformer, binding, pose)
    det = determinant(jac)
    at_points = (det <= FOLD_DETERMINANT) & binding.inside
    cells = folded = None
    if certify:
        nets, rest_nets = bezier_cells(deformer, pose), bezier_cells(deformer, deformer.rest)
        if nets is not None:
            tolerance = inversion.FOLD_TOLERANCE * size(deformer) ** 3
            cells = tuple(inversion.certify_jacobian_sign(inversion.jacobian_determinant_bernstein(net), tolerance)
                          for net in nets)
            rest_signs = [inversion.certify_jacobian_sign(inversion.jacobian_determinant_bernstein(net),
                                                          tolerance).sign for net in rest_nets]
            folded = np.array([c.status == "fold" or c.sign != s for c, s in zip(cells, rest_signs)])
    return Folds(det, at_points, cells, folded)


def bezier_cells(deformer, pose=None) -> np.ndarray | None:
    """The Bezier nets of a 3-D lattice's cells at ``pose``, or None for other deformers.

    What the deformer's ``bezier_cells(pose)`` method returns, where it has
    one and its cells are volumes: a Bernstein `Parallelepiped` is one Bezier
    volume, a B-spline one splits into one per knot cell by Bezier extraction
    along each axis (`Parallelepiped.bezier_cells`), and an `Extended`
    lattice's cells index its Bezier points (`Extended.bezier_cells`).

    Returns
    -------
    (c, l+1, m+1, n+1, 3) float or None
        Nets in lattice parameters (``det J`` of the map from the parameter
        cube; its sign is that of ``det dF/dx`` times the rest orientation).
    """
    hook = getattr(deformer, "bezier_cells", None)
    if not callable(hook):
        return None
    nets = hook(deformer.rest if pose is None else pose)
    if nets is None or nets.ndim != 5 or nets.shape[-1] != 3:       # 2-D patches have no volume to certify
        return None
    return nets


def closed_edges(faces) -> np.ndarray:
    """Check that triangles ``faces`` form a closed, consistently oriented surface.

    Every directed edge must appear once and its reverse once.

    Returns
    -------
    (E, 2) int
        The undirected edges (sorted pairs), each once.

    Raises
    ------
    InputError
        Naming how many edges are open or used in the same direction twice.
    """
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0:
        raise InputError(f"`faces` must have shape (f, 3), got shape {faces.shape}")
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys, counts = np.unique(directed, axis=0, return_counts=True)
    reverse = np.unique(directed[:, ::-1], axis=0)
    doubled = int(np.count_nonzero(counts > 1))
    rows = keys.view([("a", keys.dtype), ("b", keys.dtype)]).ravel()
    open_ = int(np.count_nonzero(~np.isin(rows, reverse.view(rows.dtype).ravel())))
    if doubled or open_:
        raise InputError(f"`faces` must form a closed, consistently oriented surface: {open_} edge(s) have no "
                         f"opposite half-edge and {doubled} are used twice in the same direction")
    return np.unique(np.sort(directed, axis=1), axis=0)


def signed_volume(vertices, faces) -> float:
    """Signed volume enclosed by a closed triangle mesh: ``sum (v0 . (v1 x v2)) / 6``.

    Positive for outward-facing (counter-clockwise seen from outside)
    triangles.  Compare it before and after a deformation to measure volume
    change (Sederberg & Parry: ``det J`` integrated over the solid).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (f, 3) int
        Must form a closed, consistently oriented surface (`closed_edges`).

    Returns
    -------
    float

    Examples
    --------
    >>> import numpy as np
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(signed_volume(v, f), 12)
    0.166666666667
    """
    vertices = as_array(vertices, "vertices", shape=(None, 3))
    faces = np.asarray(faces)
    closed_edges(faces)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"`faces` index vertices 0..{len(vertices) - 1}, got {faces.min()}..{faces.max()}")
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)
