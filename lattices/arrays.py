"""Small array helpers of the ground floor, usable by every layer of the package.

`read_only` freezes the arrays that bindings, curves and inversion results
hand out.  It sits beside `lattices.errors`, below `lattices.geometry` and
`lattices.core`, so that the pure kernels can freeze their results without
importing the deformer contract.
"""

from __future__ import annotations

import numpy as np

__all__ = ["read_only"]


def read_only(array, copy: bool = True, dtype=None) -> np.ndarray:
    """A read-only C-ordered array of ``array``.

    With ``copy=False`` an array that owns its data is frozen in place (no
    copy; for the large arrays a binding builds itself); anything else is
    copied first, so that the caller's array is never frozen or shared.

    Examples
    --------
    >>> import numpy as np
    >>> source = np.arange(3.0)
    >>> frozen = read_only(source)
    >>> frozen.flags.writeable, source.flags.writeable
    (False, True)
    """
    array = np.asarray(array, dtype=dtype)
    if not copy and array.flags.c_contiguous and array.flags.writeable and array.base is None:
        array.flags.writeable = False
        return array
    array = np.array(array, dtype=dtype, order="C", copy=True)
    array.flags.writeable = False
    return array
