"""Deformers that are not lattices: analytic (Barr) maps and curve-driven deformers."""

from .axial import AxialDeformer, DeCasteljauFFD
from .nonlinear import Affine, AnalyticDeformer, Bend, Compose, Taper, Twist

__all__ = ["Affine", "AnalyticDeformer", "AxialDeformer", "DeCasteljauFFD", "Bend", "Compose", "Taper", "Twist"]
