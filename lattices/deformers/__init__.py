"""Deformers that are not lattices: analytic (Barr) maps, curve-driven deformers and wraps."""

from .axial import AxialDeformer, DeCasteljauFFD
from .nonlinear import Affine, AnalyticDeformer, Bend, Compose, Taper, Twist
from .wires import Locator, Wire, WireDeformer
from .wraps import Wrap, stitch

__all__ = ["Affine", "AnalyticDeformer", "AxialDeformer", "DeCasteljauFFD", "Bend", "Compose", "Locator", "Taper", "Twist",
           "Wire", "WireDeformer", "Wrap", "stitch"]
