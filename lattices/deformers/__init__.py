"""Deformers that are not lattices: analytic (Barr) maps, curve-driven deformers, wraps, scattered-data and cage deformers."""

from .axial import AxialDeformer, DeCasteljauFFD
from .cages import Cage
from .nonlinear import Affine, AnalyticDeformer, Bend, Compose, Taper, Twist
from .scattered import IDW, RBF
from .wires import Locator, Wire, WireDeformer
from .wraps import Wrap, stitch

__all__ = ["Affine", "AnalyticDeformer", "AxialDeformer", "DeCasteljauFFD", "Bend", "Cage", "Compose", "IDW", "Locator",
           "RBF", "Taper", "Twist", "Wire", "WireDeformer", "Wrap", "stitch"]
