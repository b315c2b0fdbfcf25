"""How many threads the compiled kernels use.

The kernels run on numba's thread pool.  Its size is fixed when numba starts,
by the environment variable ``NUMBA_NUM_THREADS`` (default: the number of
cores); `set_threads` lowers (or restores) the number a process uses from then
on, without restarting.  On a machine where other processes keep cores busy,
fewer threads are often faster: a parallel kernel waits for its slowest
thread.  Small inputs run on one thread whatever the setting (below a size
measured by ``experiments/benchmark.py``), and large ones hand out their
blocks dynamically, so that a thread on a busy core takes fewer of them.

Results never depend on the thread count: every kernel splits its work into
blocks that do not depend on it and each block writes only its own rows.
"""

from __future__ import annotations

from contextlib import contextmanager

import numba as nb

from .errors import InputError

__all__ = ["dynamic_blocks", "get_threads", "max_threads", "set_threads"]

#: Blocks handed to a thread at a time by `dynamic_blocks`.
DYNAMIC_CHUNK = 4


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
