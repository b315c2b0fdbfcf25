"""Checks that a computation gives the same bits whatever the thread count and chunk size (the deformer tests share them)."""

from __future__ import annotations

import lattices


def on_threads(run, threads):
    """``run()`` with ``lattices.set_threads(threads)``, the previous count restored afterwards."""
    previous = lattices.set_threads(threads)
    try:
        return run()
    finally:
        lattices.set_threads(previous)


def same_bits(a, b) -> bool:
    """Arrays, tuples of them and bindings (points and arrays) equal bit for bit, dtypes and shapes included."""
    if isinstance(a, lattices.Binding):
        return same_bits(a.points, b.points) and sorted(a.arrays) == sorted(b.arrays) and all(
            same_bits(a.arrays[k], b.arrays[k]) for k in a.arrays)
    if isinstance(a, tuple):
        return all(same_bits(x, y) for x, y in zip(a, b))
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def assert_thread_independent(run, monkeypatch, chunks):
    """``run()`` gives the same bits in one call per pass and in the small ``chunks`` on one and two threads.

    ``chunks`` maps (module, name) to a chunk size small enough to make many
    chunks of the test's points; the defaults make one, run in the caller.
    """
    whole = on_threads(run, 1)
    for (module, name), size in chunks.items():
        monkeypatch.setattr(module, name, size)
    for threads in (1, 2):
        chunked = on_threads(run, threads)
        assert len(chunked) == len(whole)
        assert all(same_bits(a, b) for a, b in zip(whole, chunked)), threads
