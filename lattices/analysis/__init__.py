"""Analysis tools that work on every deformer through the common contract.

* `jacobians` -- ``jacobian`` (analytic where the deformer has one, central
  differences otherwise), ``determinant``, ``singular_values``, ``folds``
  (with the Bernstein fold certificate of `lattices.inversion` per cell) and
  the ``signed_volume`` of a closed mesh;
* `continuity` -- ``boundary_samples``, ``jumps`` and ``boundary_continuity``
  (position and derivative jumps e0, e1, e2 across a region boundary) and
  ``freeze_boundary`` (the control layers to keep at rest for ``C^k``);
* `blend` -- ``Blend`` / ``blend``: several deformers composed, added or
  normalised where they overlap;
* `manipulation` -- ``solve_pose``: direct manipulation on the sparse
  weights (LSQR), with constraints, or by Gauss-Newton on the Jacobian;
* `resolution` -- ``refine`` (adaptive, crack-free) and ``uniform``
  subdivision of a mesh under a deformation.
"""

from .blend import Blend, BlendBinding, blend, box_influence
from .continuity import Jumps, NoBoundary, boundary_continuity, boundary_samples, freeze_boundary, jumps
from .jacobians import Folds, bezier_cells, closed_edges, determinant, folds, jacobian, signed_volume, singular_values
from .manipulation import SolveInfo, solve_pose, volume_gradient
from .resolution import Refinement, chordal_error, mesh_edges, refine, uniform

__all__ = [
    "Blend",
    "BlendBinding",
    "Folds",
    "Jumps",
    "NoBoundary",
    "Refinement",
    "SolveInfo",
    "bezier_cells",
    "blend",
    "box_influence",
    "boundary_continuity",
    "boundary_samples",
    "chordal_error",
    "closed_edges",
    "determinant",
    "folds",
    "freeze_boundary",
    "jacobian",
    "jumps",
    "mesh_edges",
    "refine",
    "signed_volume",
    "singular_values",
    "solve_pose",
    "uniform",
    "volume_gradient",
]
