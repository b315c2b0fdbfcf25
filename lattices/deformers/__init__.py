"""Deformers that are not lattices: analytic (Barr) maps and curve-driven deformers."""

from .nonlinear import Affine, AnalyticDeformer, Bend, Compose, Taper, Twist

__all__ = ["Affine", "AnalyticDeformer", "Bend", "Compose", "Taper", "Twist"]
