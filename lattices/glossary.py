"""The glossary: every public parameter name, its one role and its one meaning.

`TERMS` maps a parameter name to a `Term`: the role its value has (a key of
`lattices.declared.ROLES`) and what it means wherever it appears.  The test
suite reads the declared parameters of every class (`lattices.declared`)
against it: a name missing here, or declared with another role, fails.
`OUTSIDE` is the one set of policies for points a deformer does not reach;
each class accepts the subset its method defines.  Choice strings are
lower-case words joined by underscores (``"mean_value"``, ``"thin_plate_spline"``),
except established symbols (``"C0"``).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Term", "TERMS", "OUTSIDE", "DEFAULT_CONTROLS", "DEFAULT_CURVE_CONTROLS"]

#: The number of control points ``around`` aims at when ``controls`` is not given,
#: for the deformers that fill a volume (4 per axis for a 3-D box).  Each class
#: rounds it to the nearest structure it can build.
DEFAULT_CONTROLS = 64
#: The same for the deformers driven by a curve fitted along a path.
DEFAULT_CURVE_CONTROLS = 8


@dataclass(frozen=True)
class Term:
    """One glossary entry: the roles a parameter's value may take and what it means."""

    roles: tuple
    meaning: str


def _term(roles, meaning):
    return Term((roles,) if isinstance(roles, str) else tuple(roles), meaning)


#: The policies for points outside a deformer's region; each class takes a subset.
OUTSIDE = {
    "identity": "points the deformer does not reach stay where they are",
    "clamp": "they move with the displacement of the nearest point of the region (constant extrapolation)",
    "fade": "that displacement fades to zero over `fade_distance` (a C1 smoothstep)",
    "extrapolate": "the deformer's formula continues beyond its region",
    "tangent": "the map continues linearly along the region's end tangent",
    "nearest": "they follow the nearest control element (a wrap's nearest face)",
}

TERMS: dict[str, Term] = {
    # -- controls and their structure -------------------------------------------------
    "control_points": _term("points", "the rest positions of the control points (of a deformer or a curve)"),
    "vertices": _term("points", "the rest vertices of a control mesh (cage, wrap, tetrahedral or hexahedral lattice)"),
    "cells": _term("indices", "the volume cells of a control mesh: rows of vertex indices (tets, hexes, Bezier cells)"),
    "faces": _term("indices", "the polygons of a surface mesh: rows (or lists) of vertex indices"),
    "control_edges": _term("indices", "pairs of control indices drawn as the control net"),
    "grid_index": _term("indices", "the control row at each position of a control grid"),
    "bones": _term("points", "the rest bones of a skeleton: (n_bones, 2, 3) segments from joint to joint"),
    "curve": _term("curve", "the rest curve that drives a curve deformer (a wire's reference, an axial deformation's axis)"),
    "domain": _term("curve", "a wire's domain curve: the curve distances are measured from (default: the wire's curve)"),
    "locators": _term("sequence", "a wire's locators: local changes of radius, scale and twist along it"),
    "deformers": _term("deformers", "the deformers a composite applies, blends or fits"),
    "wires": _term("deformers", "the wires a wire deformer blends"),
    "tet_mesh": _term("object", "a tetrahedral mesh (or an earlier harmonic solution) to solve harmonic coordinates on"),
    "values": _term("matrix", "per-vertex coordinate values of a solution, one column per control"),
    "extraction": _term("object", "the Bezier extraction of a composite lattice: cell controls as combinations of controls"),
    # -- placement --------------------------------------------------------------------
    "origin": _term("vector", "the point a deformer is placed at (a lattice's corner, a point on an axis)"),
    "axes": _term("matrix", "the edge vectors of a parallelepiped lattice, one per row"),
    "axis": _term("choice", "a coordinate axis, 'x', 'y' or 'z' (or 0, 1, 2)"),
    "toward": _term("choice", "the coordinate axis a bend bends toward"),
    "direction": _term("vector", "a vector from `origin` spanning a deformer's extent (its length matters)"),
    "handles": _term("matrix", "the rest cross-section vectors of a de Casteljau FFD's spine frames, one per row"),
    "normal": _term("vector", "a direction fixing the first frame of a curve's frame field"),
    "matrix": _term("matrix", "the linear part of an affine map"),
    "offset": _term("vector", "the translation of an affine map"),
    "center": _term("distance", "the coordinate along `axis` where an analytic map is the identity"),
    "bounds": _term("vector", "(low, high) along `axis`: the region an analytic map acts on"),
    "shape": _term("shape", "the number of control points along each axis of a control grid"),
    "controls": _term("count", "about how many control points `around` builds (default `DEFAULT_CONTROLS`)"),
    "padding": _term("fraction", "the margin `around` adds on each side, a fraction of the largest extent"),
    "margin": _term("fraction", "the margin of a lattice's bounding hull around its controls, a fraction of its extent"),
    "t": _term("scalar", "a curve parameter"),
    # -- influence --------------------------------------------------------------------
    "radius": _term("distance", "a distance of influence: beyond it a control has no effect"),
    "inner_radius": _term("distance", "the distance within which an influence is full"),
    "fade_distance": _term("distance", "the distance over which outside displacements fade (outside='fade')"),
    "length_scale": _term("distance", "the length scale of a radial kernel, phi(r / length_scale)"),
    "falloff": _term("profile", "a falloff profile: the name of one in `lattices.geometry.falloff` or a callable on [0, 1]"),
    "exponent": _term("scalar", "the exponent of a distance weight, or of a blend of contributions"),
    "norm": _term("scalar", "the order p of the L^p norm distances are measured in"),
    "outside": _term("choice", "what happens to points outside the deformer's region: one of `OUTSIDE`"),
    "other_side": _term("choice", "how a wire treats points on the far side of its domain curve"),
    "domain_edge": _term("choice", "how a wire's influence ends at its domain curve's ends"),
    "influence": _term("sequence", "per-deformer influence functions of a blend (None for the default)"),
    "exclusive": _term("flag", "each point follows its single nearest control element only"),
    "width": _term("fraction", "the width of a blend's transition, a fraction of each region"),
    "bones_per_point": _term("count", "how many of the nearest bones move each point"),
    "envelope": _term("scalar", "a locator's envelope: how much of the wire's effect it keeps"),
    # -- the deformation --------------------------------------------------------------
    "scale": _term("scalar", "a scale factor (a wire's s; 1 keeps sizes)"),
    "rotation": _term("scalar", "the fraction of a wire's rotation applied (Singh and Fiume's rotation factor)"),
    "twist": _term(("scalar", "function"), "an angle of twist in radians (or, along a frame field, a function "
                                           "of the curve parameter)"),
    "rate": _term("scalar", "an analytic map's rate: radians per unit length (twist, bend)"),
    "profile": _term("function", "a taper's scale along its axis: polynomial coefficients or a callable"),
    "derivative": _term("function", "the derivative of a callable `profile` (for exact Jacobians)"),
    "mode": _term("choice", "how several deformers' contributions combine"),
    "coordinates": _term("choice", "which generalised coordinates weight the controls"),
    "kernel": _term("function", "a radial kernel: a name or a callable phi(r)"),
    "smoothing": _term("scalar", "a regularisation weight (0 interpolates)"),
    "neighbors": _term("count", "how many nearest controls each point uses (None: all)"),
    "stencil": _term("choice", "what a local radial fit is centred on"),
    "order": _term("count", "the order of a polyharmonic kernel (r^order)"),
    "frame": _term("choice", "how a control element's local frame follows its pose"),
    "initial_frame": _term("choice", "how the first frame of a curve's frame field is chosen"),
    "reading": _term("choice", "how a de Casteljau FFD reads its control polygon"),
    # -- bases and numerics -----------------------------------------------------------
    "degree": _term(("count", "shape"), "a polynomial degree: of a lattice's basis (per axis for tensor products), "
                                        "of a Bernstein smoothing, of a curve, or of an RBF's polynomial tail (-1: none)"),
    "basis": _term("choice", "the basis of a tensor lattice"),
    "knots": _term("choice", "the knot vector of a B-spline lattice"),
    "continuity": _term("choice", "the continuity kept across the cells of a composite lattice"),
    "hull": _term("choice", "the bounding hull added around scattered controls"),
    "locate": _term("choice", "the point-location structure of a tetrahedral lattice"),
    "levels": _term("count", "subdivision levels"),
    "adaptive": _term("flag", "subdivide only where points are bound"),
    "resolution": _term("fraction", "a solver grid's spacing, a fraction of the largest extent"),
    "tol": _term("scalar", "an inversion's convergence tolerance in parameter space"),
    "max_iter": _term("count", "the most iterations of an iterative solve"),
    "closed": _term("flag", "the curve closes on itself"),
    "mesher": _term("object", "settings for the tetrahedral mesher (a dict of pytetwild options)"),
}
