"""Error types and the argument validators that raise them.

Every public function validates its arguments once, at the boundary, with the
helpers below.  Each helper takes the argument's ``name`` and puts it in the
message, so that a user sees which argument was wrong and what it held.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = [
    "LatticesError",
    "InputError",
    "DegenerateError",
    "UnknownNameError",
    "ConditioningWarning",
    "as_points",
    "as_array",
    "as_shape",
    "as_positive",
    "as_count",
    "check_choice",
]


#: Point arrays of at least this many rows are copied and checked by a compiled pass.
FAST_COPY = 1 << 14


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


def _describe(array: np.ndarray) -> str:
    return f"shape {array.shape}"


def as_array(value, name: str, *, shape: tuple | None = None, dtype=np.float64,
             finite: bool = True, allow_empty: bool = False) -> np.ndarray:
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
        Refuse NaN and inf.
    allow_empty : bool
        Accept arrays with zero elements.

    Returns
    -------
    numpy.ndarray
        A new array (never a view of ``value``).
    """
    try:
        source = np.asarray(value)    # once: ragged nesting and the like fail here
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be numeric array-like, got {type(value).__name__}: {exc}") from None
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
        raise InputError(f"`{name}` must be numeric array-like, got {type(value).__name__}: {exc}") from None
    if shape is not None:
        if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
            raise InputError(f"`{name}` must have shape {want}, got {_describe(array)}")
    if not allow_empty and array.size == 0:
        raise InputError(f"`{name}` must not be empty, got {_describe(array)}")
    if finite and np.issubdtype(array.dtype, np.floating) and not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        raise InputError(f"`{name}` must be finite, found {array[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return array


def as_points(points, name: str = "points", dim: int | Iterable[int] | None = 3, float32: bool = False) -> np.ndarray:
    """Check a point array: ``(n, dim)`` finite float64, ``n >= 1``.

    ``dim`` may be an int, several allowed ints, or ``None`` for 2 or 3.
    Returns a new float64 array; with ``float32`` a float32 input stays
    float32 (for deformers that compute in the input's precision).
    """
    keep = float32 and getattr(points, "dtype", None) == np.float32
    dtype = np.float32 if keep else np.float64
    allowed = (2, 3) if dim is None else ((dim,) if isinstance(dim, int) else tuple(dim))
    if (isinstance(points, np.ndarray) and points.dtype == dtype and points.ndim == 2 and points.shape[0] >= FAST_COPY
            and points.shape[1] in allowed):
        # Large point arrays: copy and check finiteness in one compiled pass.
        from ._kernels import finite_copy

        array = np.empty(points.shape, dtype=dtype)
        row = int(finite_copy(points, array))
    else:
        array = as_array(points, name, finite=False, allow_empty=True, dtype=dtype)
        if array.ndim != 2 or array.shape[1] not in allowed:
            want = " or ".join(f"(n, {d})" for d in allowed)
            raise InputError(f"`{name}` must have shape {want}, got {_describe(array)}")
        if array.shape[0] == 0:
            raise InputError(f"`{name}` must hold at least one point, got {_describe(array)}")
        finite = np.isfinite(array).all(axis=1)
        row = -1 if finite.all() else int(np.argmin(finite))
    if row >= 0:
        raise InputError(f"`{name}` must be finite, row {row} is {array[row].tolist()}")
    return array


def as_shape(shape, name: str, dim: int, minimum: int | Iterable[int] = 2) -> tuple[int, ...]:
    """Check a per-axis count: ``dim`` ints each at least ``minimum``."""
    values = np.atleast_1d(np.asarray(shape))
    if values.shape == (1,):
        values = np.repeat(values, dim)
    if values.shape != (dim,) or not np.issubdtype(values.dtype, np.integer) and not np.all(values == np.round(values)):
        raise InputError(f"`{name}` must be {dim} integers, got {shape!r}")
    mins = np.broadcast_to(np.asarray(tuple(minimum) if not isinstance(minimum, int) else minimum), (dim,))
    if np.any(values < mins):
        raise InputError(f"`{name}` entries must be at least {tuple(int(m) for m in mins)}, got {tuple(int(v) for v in values)}")
    return tuple(int(v) for v in values)


def as_count(value, name: str, minimum: int = 0) -> int:
    """Check an integer (not a bool) ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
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
