"""Array passes: the validated copy of input points and a counting sort of small integer keys."""

from __future__ import annotations

import numpy as np

from . import FLOATS, kernel

__all__ = ["counting_order", "finite_copy"]


@kernel()
def counting_order(keys, n_keys):  # pragma: no cover - compiled
    """Stable order of small non-negative integer ``keys`` and the offsets of each key."""
    counts = np.zeros(n_keys + 1, dtype=np.int64)
    for key in keys:
        counts[key + 1] += 1
    for k in range(n_keys):
        counts[k + 1] += counts[k]
    offsets = counts.copy()
    order = np.empty(keys.size, dtype=np.int64)
    for i in range(keys.size):
        order[counts[keys[i]]] = i
        counts[keys[i]] += 1
    return order, offsets


@kernel(floats=FLOATS, outputs=("out",), boundscheck=False)
def finite_copy(source, out, limit):  # pragma: no cover - compiled
    """Copy ``source`` into ``out`` (both ``(n, d)``); the first row holding NaN, inf or a value above ``limit``, or -1.

    One pass over the points on one thread, so that the copy and the check of
    point validation share their memory traffic (a pass this light is bound
    by memory: threads did not pay); it stops after the first bad row, which
    the caller reports.  One comparison per value, ``abs(value) <= limit``, is
    false for NaN, inf and far values alike (no ``fastmath`` here: it would
    assume NaN away).
    """
    n, d = source.shape
    for p in range(n):
        finite = True
        for j in range(d):
            value = source[p, j]
            out[p, j] = value
            finite = finite and abs(value) <= limit
        if not finite:
            return p
    return -1
