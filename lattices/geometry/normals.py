"""Surface normals carried through a map by its Jacobian: the cofactor rule.

A tangent ``t`` of a surface maps to ``J t``; the normal that stays
perpendicular to every mapped tangent is ``J^-T n``.  Its direction is
``sign(det J) cof(J) n`` with ``cof(J) = det(J) J^-T`` the cofactor matrix,
whose columns are cross products of the columns of ``J``, so no inverse is
formed and a singular ``J`` of rank 2 still gives the right direction
(Barr 1984, who derives the normal transformation of his deformations this
way; every deformer with a Jacobian uses it).

References
----------
.. [1] A. H. Barr, "Global and local deformations of solid primitives",
   SIGGRAPH '84, Computer Graphics 18(3):21-30, 1984.
"""

from __future__ import annotations

import numpy as np

from ..errors import DegenerateError

__all__ = ["cofactor_normals", "NORMAL_TOLERANCE"]

#: A transformed normal shorter than this (before renormalising) is degenerate.
NORMAL_TOLERANCE = 1e-300


def cofactor_normals(jac: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Unit normals after a map with Jacobians ``jac``: ``sign(det J) cof(J) n``, renormalised.

    Parameters
    ----------
    jac : (n, 3, 3) float
        ``J[p, i, j] = dF_i / dx_j`` at each point.
    normals : (n, 3) float
        Normals of the undeformed surface (any non-zero length; never modified).

    Returns
    -------
    (n, 3) float
        Unit normals of the deformed surface, the direction of ``J^-T n``, on
        the same side as ``n``.

    Raises
    ------
    DegenerateError
        Where ``J`` collapses the tangent plane (rank below 2), so that the
        normal is undefined.

    Examples
    --------
    >>> import numpy as np
    >>> cofactor_normals(np.diag([2.0, 1.0, 1.0])[None], np.array([[1.0, 1.0, 0.0]])).round(6).tolist()
    [[0.447214, 0.894427, 0.0]]
    """
    c0, c1, c2 = jac[:, :, 0], jac[:, :, 1], jac[:, :, 2]
    x12, x20, x01 = np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)
    out = normals[:, 0:1] * x12 + normals[:, 1:2] * x20 + normals[:, 2:3] * x01
    det = np.einsum("ij,ij->i", c0, x12)
    out *= np.where(det < 0, -1.0, 1.0)[:, None]
    length = np.linalg.norm(out, axis=1)
    bad = ~(length > NORMAL_TOLERANCE)
    if bad.any():
        raise DegenerateError(f"`normals`: the deformation collapses the tangent plane at {int(bad.sum())} "
                              f"point(s) (first: row {int(np.flatnonzero(bad)[0])}), so their normals are undefined")
    return out / length[:, None]
