"""Replaying recorded kernel calls with their arrays in every form a caller may hand over.

`record` catches the calls a deformer makes to the entry points of the kernel
families (arguments copied before the call, so outputs keep their initial
contents); `replay` calls an entry point again with every input array
C-contiguous and writeable, read-only, Fortran-ordered and strided, and checks
that every form gives the same bits and leaves the inputs as they were.  An
entry point normalises its arguments, so the forms compile nothing new: the
tests then read `Kernel.signatures`, which must hold one specialisation per
float dtype used, whatever ran before in the process.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from lattices._kernels import Kernel


def _frozen(array):
    copy = array.copy()
    copy.flags.writeable = False
    return copy


def _strided(array):
    """The same values in a view whose last axis has stride two elements (not C-contiguous when it has two)."""
    return np.stack([array, array], axis=-1)[..., 0]


#: The forms of an input array: C and writeable, read-only, Fortran order, strided.
FORMS = {"C": np.array, "read-only": _frozen, "Fortran": np.asfortranarray, "strided": _strided}


@contextmanager
def record(monkeypatch):
    """Collect ``(kernel, arguments)`` of every entry-point call in the block, arrays copied before the call."""
    calls = []
    original = Kernel.__call__

    def recording(self, *args):
        calls.append((self, tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)))
        return original(self, *args)

    monkeypatch.setattr(Kernel, "__call__", recording)
    try:
        yield calls
    finally:
        monkeypatch.setattr(Kernel, "__call__", original)


def as_float32(args):
    """The arguments with every floating array in float32 (scalars and integer arrays as they are)."""
    return tuple(a.astype(np.float32) if isinstance(a, np.ndarray) and a.dtype.kind == "f" else a for a in args)


def _same(a, b):
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)


def replay(kernel: Kernel, args) -> None:
    """Call ``kernel`` with ``args`` in every form of `FORMS`: the same bits each time, inputs untouched."""
    outputs = {i for i, name in enumerate(kernel.names) if name in kernel.outputs}
    first = None
    for form, make in FORMS.items():
        call = [a.copy() if i in outputs else make(a) if isinstance(a, np.ndarray) else a
                for i, a in enumerate(args)]
        before = [np.array(a) if isinstance(a, np.ndarray) else None for a in call]
        value = kernel(*call)
        result = (value, tuple(call[i] for i in sorted(outputs)))
        for i, a in enumerate(call):
            if i not in outputs and isinstance(a, np.ndarray):
                assert _same(np.array(a), before[i]), f"{kernel.__name__}: {form} input {kernel.names[i]} changed"
        if first is None:
            first = result
        else:
            assert _same(result, first), f"{kernel.__name__}: the {form} form gives other bits"


def replay_all(calls, family: str) -> dict:
    """`replay` every recorded call of the entry points of ``lattices._kernels.<family>``; the kernels seen."""
    seen = {}
    for kernel, args in calls:
        if kernel.__module__ == f"lattices._kernels.{family}":
            replay(kernel, args)
            seen[kernel.__name__] = kernel
    return seen


def assert_one_specialisation_per_dtype(kernel: Kernel) -> None:
    """``kernel`` holds one specialisation per float dtype it declares, every array C-contiguous, inputs read-only.

    The caller has called it with every declared dtype (`as_float32` for the
    single-precision one), so the count is exact whatever ran before.
    """
    signatures = kernel.signatures
    assert len(signatures) == len(kernel.floats), (kernel, signatures)
    for signature in signatures:
        for name, t in zip(kernel.names, signature):
            if hasattr(t, "layout"):
                assert t.layout == "C", (kernel, name, t)
                assert t.mutable == (name in kernel.outputs), (kernel, name, t)
