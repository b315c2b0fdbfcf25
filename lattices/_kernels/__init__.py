"""The compiled kernels: numba inner loops, one module per algorithm family, each behind typed entry points.

The scheme
----------
Every compiled loop of the library lives in this package, one module per
algorithm family: ``arrays`` (the validated copy of points, a counting
sort), ``affine`` (the analytic deformers' rows), ``curves`` (closest points,
frames, and the deformers curves drive: axial deformations and wires),
``wraps``, ``cages``, ``scattered`` (RBF and IDW), the tensor lattices'
``tensor_bind``, ``tensor_basis`` and ``tensor_repose``, ``newton`` (the one
point inversion of polynomial cells), ``extended``, ``hexmesh``
(Catmull-Clark volumes), ``tetmesh`` and ``sibson`` (natural neighbours);
``intrinsics`` holds the LLVM intrinsics they share.  A family module holds

- its **entry points**, declared with `kernel`: the functions the rest of the
  library calls.  The declaration names the float dtypes the kernel serves,
  the arguments it writes and the arguments of a fixed dtype; the call
  normalises everything else (see `Kernel`), so one process compiles exactly
  one specialisation per declared dtype, and a call with an undeclared dtype
  raises `KernelTypeError` instead of compiling another variant;
- its private compiled helpers (plain ``numba.njit`` functions), which only
  compiled code of the same module calls.

The package is on the ground floor: it imports numpy, numba and llvmlite and
nothing else of the library, and every floor above may use it.

Numba keys its on-disk cache on the source file of a kernel: editing a family
module recompiles that family only.  A kernel that calls a compiled function
of another module carries a private copy of it, which numba does not
invalidate when that other module changes; the only shared callees are the
intrinsics of `lattices._kernels.intrinsics`, whose code is generated in
Python and does not change with the kernels.  Delete the cache (the
``__pycache__`` folders, or ``NUMBA_CACHE_DIR``) after editing them.

No kernel uses fast-math flags.  Numba caches a kernel together with private
copies of the compiled functions it calls, while a process that compiles the
kernel itself, or has already loaded a callee, runs the callee's own machine
code instead.  The two copies are optimised in different modules, and flags
that let LLVM change values (reassociation, contraction into fused
multiply-adds, reciprocals, approximate functions, ignoring the sign of zero)
let them round differently: a wire's closest-point distances, and with them
its weights, differed in the last bits between a process with a cold cache
and one with a warm cache.  Under strict IEEE semantics every compiled variant
gives the same bits; where a fused multiply-add pays, `intrinsics.fma` asks
for one explicitly.

Kernels that run in parallel (numba's threads for the tensor lattices, fixed
chunks of rows on `lattices.threads.thread_map` for the ``nogil`` families)
split their rows into pieces that do not depend on the thread count, and
each piece writes only its own rows, so results never depend on thread
scheduling.
"""

from __future__ import annotations

import inspect
import sys
import threading
from collections.abc import Callable, Iterable, Mapping

import numba as nb
import numpy as np
from numba.core import event

__all__ = ["FLOAT64", "FLOATS", "Kernel", "KernelTypeError", "entry_points", "kernel"]


#: The float dtypes of a kernel that serves double precision only, and of one with a single-precision path too.
FLOAT64 = ("float64",)
FLOATS = ("float32", "float64")

#: Said once per process on stderr when a kernel of the library starts compiling (`_Notice`).
NOTICE = ("lattices: compiling kernels for first use, cached afterwards "
          "(a first run takes up to a minute; later runs load them in milliseconds)")

_ENTRY_POINTS: list[Kernel] = []


class KernelTypeError(TypeError):
    """A kernel was called with an argument outside its declaration (a dtype it does not serve, an output it cannot write)."""


class _Notice(event.Listener):
    """Tells the user once, as a kernel of the library starts compiling, that first use compiles and later runs load.

    Numba announces every compilation (not a load from its cache) with a
    ``numba:compile`` event, before it starts; kernels of other packages are
    not ours to announce.
    """

    def __init__(self):
        self.said = threading.Event()

    def on_start(self, ev):
        dispatcher = (ev.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if not self.said.is_set() and module.startswith("lattices."):
            self.said.set()
            print(NOTICE, file=sys.stderr, flush=True)

    def on_end(self, ev):
        pass


event.register("numba:compile", _Notice())


class Kernel:
    """A numba dispatcher behind one typed Python entry point.

    A call normalises its arguments before numba sees them, so that the
    dispatcher compiles one specialisation per float dtype in `floats`:

    - an input array (any array argument not in ``outputs``) becomes a
      C-contiguous, read-only view (copied only if it was not C-contiguous);
    - an output array must already be C-contiguous and writeable (the
      library allocates them; anything else is a bug, and raises);
    - floating arrays not in ``fixed`` share one dtype, the call's, which
      must be one of `floats`; integer arrays not in ``fixed`` must be int64;
      an argument in ``fixed`` must have its declared dtype;
    - Python and numpy scalars become ``bool``, ``int`` (int64) or ``float``
      (float64), never numpy scalars or literals.

    A call with another dtype raises `KernelTypeError` naming the argument.
    `compiled` is the dispatcher itself, for compiled callers and for tests
    that read its `signatures`.
    """

    def __init__(self, function: Callable, floats: Iterable[str] = FLOAT64, outputs: Iterable[str] = (),
                 fixed: Mapping[str, str] | None = None, **options):
        self.__name__ = function.__name__
        self.__qualname__ = function.__qualname__
        self.__module__ = function.__module__
        self.__doc__ = function.__doc__
        self.__wrapped__ = function
        self.names = tuple(inspect.signature(function).parameters)
        self.floats = tuple(np.dtype(f) for f in floats)
        self.outputs = frozenset(outputs)
        self.fixed = {name: np.dtype(dtype) for name, dtype in (fixed or {}).items()}
        unknown = (self.outputs | set(self.fixed)) - set(self.names)
        if unknown:
            raise TypeError(f"kernel {function.__name__}: no arguments named {sorted(unknown)}")
        options.setdefault("cache", True)
        self.compiled = nb.njit(**options)(function)
        _ENTRY_POINTS.append(self)

    @property
    def signatures(self) -> list:
        """The specialisations compiled (or loaded from the cache) in this process."""
        return self.compiled.signatures

    def __repr__(self) -> str:
        return f"<kernel {self.__module__}.{self.__qualname__} floats={[f.name for f in self.floats]}>"

    def _argument(self, name, value, call_float):
        if isinstance(value, np.ndarray):
            dtype = value.dtype
            wanted = self.fixed.get(name)
            if wanted is not None:
                if dtype != wanted:
                    raise KernelTypeError(f"{self.__name__}: {name} has dtype {dtype}, declared {wanted}")
            elif dtype.kind == "f":
                if call_float is None:
                    if dtype not in self.floats:
                        raise KernelTypeError(f"{self.__name__}: {name} has dtype {dtype}; the kernel serves "
                                              f"{', '.join(f.name for f in self.floats)}")
                    call_float = dtype
                elif dtype != call_float:
                    raise KernelTypeError(f"{self.__name__}: {name} has dtype {dtype}, the call's floats are "
                                          f"{call_float}")
            elif dtype.kind in "iu" and dtype != np.int64:
                raise KernelTypeError(f"{self.__name__}: {name} has dtype {dtype}, declared int64")
            if name in self.outputs:
                if not (value.flags.c_contiguous and value.flags.writeable):
                    raise KernelTypeError(f"{self.__name__}: output {name} must be a C-contiguous writeable array")
                return value, call_float
            if not value.flags.c_contiguous:
                value = np.ascontiguousarray(value)
            if value.flags.writeable:
                value = value.view()
                value.flags.writeable = False
            return value, call_float
        if isinstance(value, (bool, np.bool_)):
            return bool(value), call_float
        if isinstance(value, (int, np.integer)):
            return int(value), call_float
        if isinstance(value, (float, np.floating)):
            return float(value), call_float
        return value, call_float

    def __call__(self, *args):
        if len(args) != len(self.names):
            raise TypeError(f"{self.__name__} takes {len(self.names)} arguments ({', '.join(self.names)}), "
                            f"got {len(args)}")
        call_float = None
        normal = []
        for name, value in zip(self.names, args):
            value, call_float = self._argument(name, value, call_float)
            normal.append(value)
        return self.compiled(*normal)


def kernel(function: Callable | None = None, *, floats: Iterable[str] = FLOAT64, outputs: Iterable[str] = (),
           fixed: Mapping[str, str] | None = None, **options):
    """Declare ``function`` an entry point of its family (see `Kernel`); ``options`` go to ``numba.njit``.

    ``floats`` are the float dtypes it serves (`FLOAT64` or `FLOATS`),
    ``outputs`` the names of the arrays it writes, ``fixed`` a dtype per
    argument that has one whatever the call's floats (``{"order": "int32"}``).
    ``cache=True`` unless told otherwise.
    """
    def declare(f):
        return Kernel(f, floats=floats, outputs=outputs, fixed=fixed, **options)

    return declare if function is None else declare(function)


def entry_points() -> list[Kernel]:
    """Every entry point declared so far (the family modules imported in this process)."""
    return list(_ENTRY_POINTS)
