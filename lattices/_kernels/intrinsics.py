"""LLVM intrinsics for the kernels: explicit fused multiply-adds and the widest vector registers.

Their code is generated in Python at compile time and does not change with the
kernels that call them (see the package docstring on the cache).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["fma", "widest_vectors"]


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's ``fma``), for float32 or float64 of one type.

    Explicit fused multiply-adds give the same bits in a loop's vector body
    and in its scalar remainder, which compiler-chosen contraction does not.
    """
    if not (a == b == c and isinstance(a, types.Float)):
        return None

    def codegen(context, builder, signature, args):  # pragma: no cover - compiled
        kind = context.get_value_type(signature.return_type)
        function = builder.module.declare_intrinsic("llvm.fma", [kind], ir.FunctionType(kind, [kind] * 3))
        return builder.call(function, args)

    return a(a, b, c), codegen


@intrinsic
def widest_vectors(typingctx):
    """Let the compiler vectorise the calling function with the machine's widest registers (512-bit on AVX-512).

    LLVM prefers 256-bit vectors on AVX-512 processors (wider ones can lower
    the clock); the contraction loops of the tensor re-pose are bound by
    fused multiply-adds, and 512-bit vectors do twice as many per
    instruction (timings in ``research/performance.md``).  Called in a
    kernel's body, this sets the LLVM function attributes
    ``prefer-vector-width`` and ``min-legal-vector-width`` to 512 on the
    function that holds it (a ``prange`` body is its own function, so call
    it there).  On processors
    without 512-bit vectors LLVM uses the widest they have; results do not
    change (explicit `fma` fixes the rounding).
    """

    def codegen(context, builder, signature, args):  # pragma: no cover - compiled
        attributes = builder.function.attributes
        # String attributes: llvmlite's attribute set knows only the keyword ones.
        set.add(attributes, '"prefer-vector-width"="512"')
        set.add(attributes, '"min-legal-vector-width"="512"')
        return context.get_dummy_value()

    return types.none(), codegen

