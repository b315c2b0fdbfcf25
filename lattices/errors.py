"""Error types and the argument validators that raise them.

Every public function validates its arguments once, at the boundary, with the
helpers below.  Each helper takes the argument's ``name`` and puts it in the
message, so that a user sees which argument was wrong and what it held.

The validators are NumPy only: this module is the ground floor, and checking an
argument starts no compiled kernel.  Large point sets entering a deformer are
copied and checked in one compiled pass by
`lattices.geometry.points.checked_points`, with the same answers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

__all__ = [
    "LatticesError",
    "InputError",
    "DegenerateError",
    "UnknownNameError",
    "ConditioningWarning",
    "NonManifoldWarning",
    "as_points",
    "as_array",
    "as_shape",
    "as_positive",
    "as_count",
    "check_choice",
    "point_row_error",
    "MAX_COORDINATE",
    "MAX_COUNT",
    "MAX_ELEMENTS",
]


#: Largest magnitude of a coordinate (and of any entry of a checked float array).
#: Geometry squares, multiplies and cubes coordinate differences (squared
#: distances, cross products, the determinants of tetrahedra and mean-value
#: triangles, ``r^3`` kernels); with every entry at most ``1e100`` a difference
#: is at most ``2e100`` and a sum of six such cubes at most ``4.8e301``, below
#: the float64 maximum (``1.8e308``), so no intermediate of the library's
#: formulas overflows to inf and turns into NaN.  Larger values are refused by
#: `as_points` and `as_array` with an `InputError` naming the argument and the
#: row, rather than failing far inside a deformer.  (Float32 inputs are never
#: refused by this bound: their largest value, ``3.4e38``, is below it, and the
#: deformers that keep float32 compute safely over its whole range.)
MAX_COORDINATE = 1e100
#: Largest integer parameter (counts, iterations, levels, shape entries and the
#: product of a shape): ``2**31 - 1``, so that every count fits the 32- and
#: 64-bit integers compiled kernels and external libraries are typed with, and
#: index arithmetic on it cannot overflow.
MAX_COUNT = 2**31 - 1
#: Largest array built from parameters (elements: a lattice's coordinates or a
#: cell table, an array declared in a rig file): sizes are checked against it
#: from the parameters, before anything is allocated.
MAX_ELEMENTS = 50_000_000


class LatticesError(Exception):
    """Base class of every error raised by ``lattices``."""


class InputError(LatticesError, ValueError):
    """An argument has the wrong shape, type or value (NaN, inf, empty ...)."""


class DegenerateError(InputError):
    """A lattice, curve or mesh is degenerate: zero volume, zero length, folded."""


class UnknownNameError(InputError, KeyError):
    """A name (back-end, basis, policy, method ...) is not one of the valid ones."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ConditioningWarning(RuntimeWarning):
    """A linear system is solvable but ill-conditioned; the message gives its condition number."""


class NonManifoldWarning(UserWarning):
    """A control mesh has an edge shared by more than two faces: accepted, but usually a mistake."""


def _describe(array: np.ndarray) -> str:
    return f"shape {array.shape}"


def _not_numeric(value, name: str, exc: Exception) -> InputError:
    """The error for a value that is no numeric array; a mesh is told which of its arrays to pass."""
    if not isinstance(value, np.ndarray) and (hasattr(value, "vertices") or hasattr(value, "n_cells")):
        held = "vertices" if hasattr(value, "vertices") else "points"
        return InputError(f"`{name}` must be an array, got a {type(value).__name__}: pass mesh.{held}")
    return InputError(f"`{name}` must be numeric array-like, got {type(value).__name__}: {exc}")


def as_array(value, name: str, *, shape: tuple | None = None, dtype=np.float64,
             finite: bool = True, allow_empty: bool = False, limit: float | None = MAX_COORDINATE) -> np.ndarray:
    """Convert ``value`` to a fresh C-ordered array and check it.

    Parameters
    ----------
    value : array_like
        What the user passed.
    name : str
        The argument's name, used in error messages.
    shape : tuple of (int or None), optional
        Expected shape; ``None`` entries match any length.
    dtype : numpy dtype
        Target dtype (float64 by default).
    finite : bool
        Refuse NaN and inf, and (for floating dtypes) entries of magnitude
        above ``limit``.
    allow_empty : bool
        Accept arrays with zero elements.
    limit : float or None
        Largest magnitude accepted when ``finite`` (default `MAX_COORDINATE`,
        which keeps products and cubes of the entries finite); ``None``
        checks finiteness only.

    Returns
    -------
    numpy.ndarray
        A new array (never a view of ``value``).
    """
    try:
        source = np.asarray(value)    # once: ragged nesting and the like fail here
    except (TypeError, ValueError) as exc:
        raise _not_numeric(value, name, exc) from None
    if np.dtype(dtype).kind in "fiu" and np.iscomplexobj(source):
        raise InputError(f"`{name}` must be real, got complex values")
    if np.dtype(dtype).kind in "iu":  # indices: refuse what a cast would truncate or garble
        if source.dtype.kind == "f" and source.size and not (np.isfinite(source).all()
                                                            and (source == np.round(source)).all()):
            bad = np.argwhere(~np.isfinite(source) | (source != np.round(source)))[0]
            raise InputError(f"`{name}` must hold integers, found {source[tuple(bad)]} at index "
                             f"{tuple(int(i) for i in bad)}")
    try:
        array = np.array(source, dtype=dtype, copy=True, order="C")
    except (TypeError, ValueError) as exc:
        raise _not_numeric(value, name, exc) from None
    if shape is not None:
        if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
            raise InputError(f"`{name}` must have shape {want}, got {_describe(array)}")
    if not allow_empty and array.size == 0:
        raise InputError(f"`{name}` must not be empty, got {_describe(array)}")
    if finite and np.issubdtype(array.dtype, np.floating):
        # The bound in the array's precision: a float32 cast of 1e100 would be inf and let inf through.
        top = float(np.finfo(array.dtype).max)                              # a Python float: no cast warning
        bound = top if limit is None else min(limit, top)
        within = np.abs(array) <= bound                                      # False for NaN and inf
        if not within.all():
            bad = tuple(int(i) for i in np.argwhere(~within)[0])
            if not np.isfinite(array[bad]):
                raise InputError(f"`{name}` must be finite, found {array[bad]} at index {bad}")
            raise InputError(f"`{name}` entries must be at most {limit:g} in magnitude "
                             f"(lattices.errors.MAX_COORDINATE), found {array[bad]} at index {bad}")
    return array


def as_points(points, name: str = "points", dim: int | Iterable[int] | None = 3, float32: bool = False,
              limit: float = MAX_COORDINATE) -> np.ndarray:
    """Check a point array: ``(n, dim)`` finite float64, ``n >= 1``, coordinates at most ``limit`` in magnitude.

    ``dim`` may be an int, several allowed ints, or ``None`` for 2 or 3.
    Returns a new float64 array; with ``float32`` a float32 input stays
    float32 (for deformers that compute in the input's precision).  Far
    points (a coordinate above ``limit``, by default `MAX_COORDINATE`) are
    refused like NaN and inf, naming the first such row: every deformer
    squares and multiplies coordinate differences, which would overflow.
    """
    keep = float32 and getattr(points, "dtype", None) == np.float32
    dtype = np.float32 if keep else np.float64
    allowed = (2, 3) if dim is None else ((dim,) if isinstance(dim, int) else tuple(dim))
    array = as_array(points, name, finite=False, allow_empty=True, dtype=dtype)
    if array.ndim != 2 or array.shape[1] not in allowed:
        want = " or ".join(f"(n, {d})" for d in allowed)
        raise InputError(f"`{name}` must have shape {want}, got {_describe(array)}")
    if array.shape[0] == 0:
        raise InputError(f"`{name}` must hold at least one point, got {_describe(array)}")
    bound = min(limit, float(np.finfo(dtype).max))  # in float32, 1e100 would round to inf
    within = (np.abs(array) <= bound).all(axis=1)  # False for NaN and inf
    if not within.all():
        row = int(np.argmin(within))
        raise point_row_error(name, row, array[row], limit)
    return array


def point_row_error(name: str, row: int, values: np.ndarray, limit: float = MAX_COORDINATE) -> InputError:
    """The error `as_points` raises for the first refused row ``row`` holding ``values``: non-finite, or too far."""
    if not np.isfinite(values).all():
        return InputError(f"`{name}` must be finite, row {row} is {values.tolist()}")
    return InputError(f"`{name}` coordinates must be at most {limit:g} in magnitude "
                      f"(lattices.errors.MAX_COORDINATE: their squares and cubes must stay finite), "
                      f"row {row} is {values.tolist()}")


def _integer(value) -> int | None:
    """``value`` as a Python int if it is an integer (an integral float counts, a bool does not), else None."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        return int(value)
    return None


def as_shape(shape, name: str, dim: int, minimum: int | Iterable[int] = 2, maximum: int = MAX_COUNT,
             max_elements: int = MAX_COUNT) -> tuple[int, ...]:
    """Check a per-axis count: ``dim`` ints each from ``minimum`` to ``maximum``.

    A single integer (or a one-entry sequence) is the count of every axis.  The product of the counts
    (the number of grid points) must be at most ``max_elements``; both bounds
    default to `MAX_COUNT`, so that no size computed from a shape overflows
    an integer and oversized grids are refused before anything is allocated.
    """
    try:
        scalar = np.ndim(shape) == 0
        items = [shape] * dim if scalar else list(shape)
        if len(items) == 1:                     # (n,): n along every axis
            items = items * dim
    except (TypeError, ValueError):             # ragged nesting, objects numpy cannot size
        items = None
    values = None if items is None else [_integer(v) for v in items]
    if values is None or len(values) != dim or any(v is None for v in values):
        raise InputError(f"`{name}` must be {dim} integers, got {shape!r}")
    mins = [int(m) for m in np.broadcast_to(np.asarray(tuple(minimum) if not isinstance(minimum, int) else minimum),
                                            (dim,))]
    if any(v < m for v, m in zip(values, mins)):
        raise InputError(f"`{name}` entries must be at least {tuple(mins)}, got {tuple(values)}")
    if any(v > maximum for v in values):
        raise InputError(f"`{name}` entries must be at most {maximum}, got {tuple(values)}")
    if math.prod(values) > max_elements:
        raise InputError(f"`{name}` {tuple(values)} multiplies to {math.prod(values)} (grid points or cells), "
                         f"more than the {max_elements} allowed")
    return tuple(values)


def as_count(value, name: str, minimum: int = 0, maximum: int = MAX_COUNT) -> int:
    """Check an integer (not a bool) from ``minimum`` to ``maximum`` (default `MAX_COUNT`)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not minimum <= value <= maximum:
        raise InputError(f"`{name}` must be an integer >= {minimum} and <= {maximum}, got {value!r}")
    return int(value)


def as_positive(value, name: str, *, allow_zero: bool = False) -> float:
    """Check a finite scalar ``> 0`` (or ``>= 0`` with ``allow_zero``)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be a number, got {value!r}") from None
    if not np.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(f"`{name}` must be finite and {bound}, got {value!r}")
    return number


def check_choice(value, name: str, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices``; the error lists them."""
    choices = tuple(choices)
    if value not in choices:
        raise UnknownNameError(f"`{name}` must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")
    return value
