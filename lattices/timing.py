"""Wall-clock timing for benchmarks and the demo: medians of several runs."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["median_time"]


def median_time(call, runs: int = 5):
    """Median wall time of ``call()`` over ``runs`` runs.

    Parameters
    ----------
    call : callable
        Called with no arguments, ``runs`` times.
    runs : int
        Number of runs (at least 1).

    Returns
    -------
    milliseconds : float
        The median of the runs' ``time.perf_counter`` differences, in ms.
    result
        What the last call returned.

    Examples
    --------
    >>> ms, value = median_time(lambda: sum(range(10)), runs=3)
    >>> value, ms >= 0
    (45, True)
    """
    times, result = [], None
    for _ in range(max(1, int(runs))):
        start = time.perf_counter()
        result = call()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times)), result
