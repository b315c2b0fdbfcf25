"""How many threads the compiled kernels use.

The kernels run on numba's thread pool.  Its size is fixed when numba starts,
by the environment variable ``NUMBA_NUM_THREADS`` (default: the number of
cores); `set_threads` lowers (or restores) the number a process uses from then
on, without restarting.  On a machine where other processes keep cores busy,
fewer threads are often faster: a parallel kernel waits for its slowest
thread.  Small inputs run on one thread whatever the setting (below a size
measured by ``experiments/benchmark.py``), and large ones hand out their
blocks dynamically, so that a thread on a busy core takes fewer of them.

Work that runs in Python threads instead goes through `thread_map`, which
the same setting bounds: one thread policy for the whole library.  The
analytic deformers map chunks of points this way (numpy releases the GIL),
and so do the compiled kernels declared ``nogil`` (curves, wires, axial
deformations, wraps, cages, scattered data, the Newton inversion and the
Catmull-Clark volumes), in chunks of a fixed number of rows.

Results never depend on the thread count: every kernel splits its work into
blocks that do not depend on it and each block writes only its own rows.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import numba as nb

from .errors import InputError

__all__ = ["dynamic_blocks", "get_threads", "max_threads", "set_threads", "thread_map"]

#: Blocks handed to a thread at a time by `dynamic_blocks`.
DYNAMIC_CHUNK = 4

#: The Python worker pools of `thread_map`, one per thread count, made on first use.
#: A pool is never shut down when the count changes: a call still running on it
#: must be able to finish.
_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def max_threads() -> int:
    """Size of the thread pool: ``NUMBA_NUM_THREADS`` (set before import), default the core count."""
    return int(nb.config.NUMBA_NUM_THREADS)


def get_threads() -> int:
    """Threads the compiled kernels use now (at most `max_threads`)."""
    return int(nb.get_num_threads())


def set_threads(n: int) -> int:
    """Use ``n`` threads in the compiled kernels from now on; returns the previous count.

    Parameters
    ----------
    n : int
        1 to `max_threads` (``NUMBA_NUM_THREADS``, set in the environment
        before ``lattices`` is imported, sets the pool's size).

    Returns
    -------
    int
        The previous thread count, to restore it later.

    Raises
    ------
    InputError
        For a count that is not a positive integer or exceeds the pool.

    Examples
    --------
    >>> import lattices
    >>> previous = lattices.set_threads(1)
    >>> lattices.get_threads()
    1
    >>> _ = lattices.set_threads(previous)
    """
    if isinstance(n, bool) or not isinstance(n, int) and not (hasattr(n, "__index__") and not isinstance(n, float)):
        raise InputError(f"`n` must be a positive integer number of threads, got {n!r}")
    n = int(n)
    if n <= 0:
        raise InputError(f"`n` must be a positive number of threads, got {n}")
    if n > max_threads():
        raise InputError(f"`n` must be at most {max_threads()} (the thread pool's size, NUMBA_NUM_THREADS), got {n}")
    previous = get_threads()
    nb.set_num_threads(n)
    return previous


@contextmanager
def dynamic_blocks(blocks: int, serial_below: int, chunk: int = DYNAMIC_CHUNK):
    """Run the enclosed kernel call on one thread below ``serial_below`` blocks, else with dynamic scheduling.

    Dynamic scheduling hands each thread ``chunk`` iterations of the
    kernel's parallel loop at a time (default `DYNAMIC_CHUNK`), so a thread
    slowed by a busy core takes fewer; results do not change.
    """
    threads = get_threads()
    if blocks < serial_below and threads > 1:
        nb.set_num_threads(1)
        try:
            yield
        finally:
            nb.set_num_threads(threads)
        return
    previous = nb.get_parallel_chunksize()
    nb.set_parallel_chunksize(chunk)
    try:
        yield
    finally:
        nb.set_parallel_chunksize(previous)


def _pool(threads: int) -> ThreadPoolExecutor:
    with _POOLS_LOCK:
        pool = _POOLS.get(threads)
        if pool is None:
            pool = _POOLS[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lattices")
        return pool


def thread_map(function: Callable, items: Iterable) -> list:
    """``[function(item) for item in items]`` on at most `get_threads` Python threads.

    With one thread (or one item) everything runs in the calling thread.
    Otherwise the items go to a shared pool of `get_threads` workers, each of
    which runs compiled kernels on one thread (numba's count is per thread,
    and the workers already use the cores the setting allows).  The results
    come back in the order of ``items``; they do not depend on the thread
    count when each call writes only its own rows.

    Examples
    --------
    >>> thread_map(lambda x: x * x, range(4))
    [0, 1, 4, 9]
    """
    items = list(items)
    threads = get_threads()
    if threads == 1 or len(items) <= 1:
        return [function(item) for item in items]

    def run(item):
        if nb.get_num_threads() != 1:
            nb.set_num_threads(1)
        return function(item)

    return list(_pool(threads).map(run, items))
