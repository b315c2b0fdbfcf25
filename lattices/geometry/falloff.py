"""Falloff profiles: how an influence fades from full at a control to none at its radius.

One registry for every deformer whose influence ends at a distance (axial
deformations, wires, wraps).  A profile is a function ``f`` of the
normalised distance ``x = d / r`` on [0, 1], with ``f(0) = 1``; every
deformer takes it as zero for ``x >= 1``, so nothing at or beyond the radius
``r`` moves.  A ``falloff`` argument is the name of one of `PROFILES`, or a
callable mapping an array of ``x`` in [0, 1] to values in [0, 1] with
``f(0) = 1`` and ``f(1) = 0`` (checked on samples by `check_falloff`):

=========== ======================= ==================================================
name        ``f(x)``                smoothness at the control and at the radius
=========== ======================= ==================================================
``smooth``  ``(1 - x^2)^2``         C1 at both ends (zero slope at ``x = 1``)
``cubic``   ``1 - 3 x^2 + 2 x^3``   C1 at both ends (the complement of smoothstep)
``linear``  ``1 - x``               C0: creases at the control and at the radius
``none``    ``1``                   no falloff: full influence up to the radius, a cut there
=========== ======================= ==================================================

``"smooth"`` is the default everywhere: its slope is zero at the radius, so
a deformed space is C1 across the edge of the region (where the closest
point is smooth), and its derivative ``-4 x (1 - x^2)`` is cheap.

References
----------
.. [1] K. Singh, E. Fiume, "Wires: a geometric deformation technique",
   SIGGRAPH '98, 405-414, 1998 (the falloff ``f: R+ -> [0, 1]``).
.. [2] F. Lazarus, S. Coquillart, P. Jancene, "Axial deformations: an
   intuitive deformation technique", Computer-Aided Design 26(8), 1994.
"""

from __future__ import annotations

from collections.abc import Callable
from types import MappingProxyType

import numpy as np

from ..errors import InputError, check_choice

__all__ = ["PROFILES", "FALLOFFS", "FALLOFF_TOLERANCE", "check_falloff", "falloff_values", "falloff_weights"]


def _smooth(x):
    return (1.0 - x * x) ** 2


def _cubic(x):
    return 1.0 - x * x * (3.0 - 2.0 * x)


def _linear(x):
    return 1.0 - x


def _none(x):
    return np.ones_like(x)


#: The named profiles ``f(x)`` on ``x in [0, 1]`` (see the module's table), by name.
PROFILES: "MappingProxyType[str, Callable]" = MappingProxyType(
    {"smooth": _smooth, "cubic": _cubic, "linear": _linear, "none": _none})
#: The profile names, in order (the choices of every ``falloff`` argument).
FALLOFFS = tuple(PROFILES)
#: A callable profile must be within this of 1 at 0, of 0 at 1, and of [0, 1] between.
FALLOFF_TOLERANCE = 1e-9
#: Samples of [0, 1] on which a callable profile is checked.
_PROBES = 33


def check_falloff(falloff, name: str = "falloff"):
    """A checked ``falloff`` argument: a name of `PROFILES`, or a callable profile.

    Parameters
    ----------
    falloff : str or callable
        A profile name, or ``f(x)`` on an array of ``x`` in [0, 1].
    name : str
        The argument's name in error messages.

    Returns
    -------
    str or callable
        The name or the callable, unchanged (so it can be passed again).

    Raises
    ------
    InputError
        An unknown name, or a callable that fails on ``x = linspace(0, 1, 33)``,
        returns other than one finite value per ``x``, is not 1 at 0 and 0 at
        1, or leaves [0, 1] (all within `FALLOFF_TOLERANCE`).

    Examples
    --------
    >>> check_falloff("linear")
    'linear'
    >>> check_falloff(lambda x: 1.0 - x ** 3).__name__
    '<lambda>'
    """
    if isinstance(falloff, str):
        return check_choice(falloff, name, FALLOFFS)
    if not callable(falloff):
        raise InputError(f"`{name}` must be one of {', '.join(map(repr, FALLOFFS))} or a callable, "
                         f"got {type(falloff).__name__}")
    probe = np.linspace(0.0, 1.0, _PROBES)
    try:
        values = np.asarray(falloff(probe.copy()), dtype=np.float64)
    except Exception as exc:  # noqa: BLE001 - a user function failing is an input problem
        raise InputError(f"`{name}` failed on an array of x in [0, 1]: {exc}") from None
    if values.shape != probe.shape or not np.isfinite(values).all():
        raise InputError(f"`{name}` must return one finite value per x, got {values.shape}")
    if abs(values[0] - 1.0) > FALLOFF_TOLERANCE or abs(values[-1]) > FALLOFF_TOLERANCE:
        raise InputError(f"`{name}` must be 1 at 0 and 0 at 1, got f(0) = {values[0]:.6g}, f(1) = {values[-1]:.6g}")
    if values.min() < -FALLOFF_TOLERANCE or values.max() > 1 + FALLOFF_TOLERANCE:
        raise InputError(f"`{name}` must stay in [0, 1] on [0, 1], got values in "
                         f"[{values.min():.6g}, {values.max():.6g}]")
    return falloff


def _masked(falloff, x, inside):
    """``f(x)`` where ``inside``, clipped to [0, 1]; 0 elsewhere (``f`` is evaluated on ``x[inside]`` only)."""
    profile = PROFILES[falloff] if isinstance(falloff, str) else falloff
    out = np.zeros(x.shape)
    out[inside] = np.clip(np.asarray(profile(x[inside]), dtype=np.float64), 0.0, 1.0)
    return out


def falloff_values(falloff, x) -> np.ndarray:
    """The profile at normalised distances: ``f(x)`` for ``x < 1``, 0 for ``x >= 1``.

    Parameters
    ----------
    falloff : str or callable
        As `check_falloff` accepts (not checked again here).
    x : (n,) float
        Normalised distances ``d / r``, >= 0 (``inf`` allowed: no reach).

    Returns
    -------
    (n,) float
        Values in [0, 1].

    Examples
    --------
    >>> falloff_values("smooth", np.array([0.0, 0.5, 1.0, 2.0])).tolist()
    [1.0, 0.5625, 0.0, 0.0]
    """
    x = np.asarray(x, dtype=np.float64)
    return _masked(falloff, x, x < 1.0)


def falloff_weights(falloff, distance, radius, inner_radius=None) -> np.ndarray:
    """Influence weights by distance: ``f(x)`` where ``distance < radius``, 0 at and beyond it.

    ``x = d / r``, or with an inner radius ``r_0`` (full influence up to it)
    ``x = max(d - r_0, 0) / (r - r_0)``.

    Parameters
    ----------
    falloff : str or callable
        As `check_falloff` accepts (not checked again here).
    distance : (n,) float
        Distances ``d`` >= 0.
    radius : float or (n,) float
        The radius of influence ``r`` (> 0), one for all or one per distance.
    inner_radius : float, optional
        ``r_0`` in ``[0, r)``.

    Returns
    -------
    (n,) float
        Weights in [0, 1].

    Examples
    --------
    >>> falloff_weights("linear", np.array([0.0, 1.0, 2.0, 3.0]), 2.0, inner_radius=1.0).tolist()
    [1.0, 1.0, 0.0, 0.0]
    """
    distance = np.asarray(distance, dtype=np.float64)
    if inner_radius is None:
        x = distance / radius
    else:
        x = np.clip((distance - inner_radius) / (radius - inner_radius), 0.0, None)
    return _masked(falloff, np.broadcast_to(x, distance.shape), distance < radius)
