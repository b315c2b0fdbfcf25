"""Deformers that are not lattices: analytic (Barr) maps, curve-driven, scattered-data and cage deformers."""

from .axial import AxialDeformer, DeCasteljauFFD
from .cages import Cage
from .nonlinear import Affine, AnalyticDeformer, Bend, Compose, Taper, Twist
from .scattered import IDW, RBF

__all__ = ["Affine", "AnalyticDeformer", "AxialDeformer", "DeCasteljauFFD", "Bend", "Cage", "Compose", "IDW", "RBF", "Taper", "Twist"]
