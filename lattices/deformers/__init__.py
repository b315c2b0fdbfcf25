"""Deformers that are not lattices: analytic (Barr) maps and curve-driven deformers."""

from .axial import AxialDeformer, DeCasteljauFFD
from .nonlinear import Affine, AnalyticDeformer, Bend, Compose, Taper, Twist
from .wires import Locator, Wire, WireDeformer

__all__ = ["Affine", "AnalyticDeformer", "AxialDeformer", "DeCasteljauFFD", "Bend", "Compose", "Locator", "Taper", "Twist",
           "Wire", "WireDeformer"]
