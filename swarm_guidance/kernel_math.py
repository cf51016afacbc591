"""Branch-free elementary functions and a vector add for the compiled kernel.

The pair loop of the kernel evaluates g(r) = a - b exp(-(r - r0)^2 / c) for every neighbour pair
(docs/design/law.md §4). A call to the C library's ``exp`` cannot be vectorised by LLVM (numba
ships no vector math library that works with the PyPI llvmlite), and branching around it
mispredicts about half the time. :func:`exp_neg` is written in plain arithmetic so that a loop
over a buffer of pairs compiles to SIMD code.

Method (Cody and Waite range reduction, Taylor polynomial):
exp(-e) = 2^k exp(s) with k = round(-e / ln 2) and s = -e - k ln 2, |s| <= ln 2 / 2; ln 2 is
split in a high part with trailing zero bits (so k * LN2_HI is exact for |k| < 2^11) and a low
part. exp(s) is the Taylor polynomial of degree 13, whose truncation error
(ln 2 / 2)^14 / 14! = 4e-18 is below half an ulp; it is evaluated by Horner's rule. 2^k is
built from its bits. Measured error: at most 1 ulp against a 40-digit reference and against
``numpy.exp``; tested in tests/unit/kernel/test_kernel_math.py.

:func:`add4` adds four numbers to four consecutive elements of a 3-D array as one 4-lane
load, add and store. The pair pass of the kernel scatters eight sums into a neighbour's
64-byte accumulator row; LLVM's SLP vectoriser does not combine those scalar updates by itself.
Each lane is the same IEEE addition as the scalar ``a[c, j, m] += v``.
"""

from __future__ import annotations

import math
from typing import Any

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

LOG2E = 1.4426950408889634
#: ln 2 = LN2_HI + LN2_LO; LN2_HI has 32 trailing zero bits.
LN2_HI = 6.93147180369123816490e-01
LN2_LO = 1.90821492927058770002e-10
#: 1.5 * 2^52: adding and subtracting it rounds a double of magnitude < 2^51 to an integer.
_ROUND = 6755399441055744.0
#: Largest e for which exp_neg builds a normal 2^k; above, exp_neg returns 0 (the true value
#: is below 2.3e-308).
E_MAX = 708.0

_C = [1.0 / math.factorial(k) for k in range(14)]
C2, C3, C4, C5, C6, C7, C8, C9, C10, C11, C12, C13 = _C[2:14]


@intrinsic
def _bits_to_float(typingctx: Any, v: Any) -> Any:
    """The float64 whose IEEE 754 bits are the int64 ``v`` (a bit cast, no conversion)."""
    if not isinstance(v, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@njit(inline="always", error_model="numpy")
def exp_neg(e: float) -> float:
    """exp(-e) for e >= 0, within 1 ulp; 0.0 for e > E_MAX; NaN for NaN. No branch, no call
    (the conditionals are selects)."""
    big = e > E_MAX
    y = -E_MAX if big else -e
    kf = (y * LOG2E + _ROUND) - _ROUND
    s = (y - kf * LN2_HI) - kf * LN2_LO
    poly = 1.0 + s * (1.0 + s * (C2 + s * (C3 + s * (C4 + s * (C5 + s * (C6 + s * (
        C7 + s * (C8 + s * (C9 + s * (C10 + s * (C11 + s * (C12 + s * C13))))))))))))  # fmt: skip
    scale: float = _bits_to_float((int(kf) + 1023) << 52)  # type: ignore[call-arg]
    return 0.0 if big else poly * scale


@intrinsic
def add4(typingctx: Any, arr: Any, c: Any, j: Any, m0: Any, v0: Any, v1: Any, v2: Any,
         v3: Any) -> Any:  # fmt: skip
    """arr[c, j, m0:m0 + 4] += (v0, v1, v2, v3) as one 4-lane load, add and store.

    arr: a C-contiguous float64 3-D array (the four elements must be adjacent in memory);
    c, j, m0 integers (not negative: no wraparound) with m0 + 4 <= arr.shape[2]; v0..v3
    floats. No bounds check: the caller's indices must be in range.
    """
    if not (isinstance(arr, types.Array) and arr.ndim == 3 and arr.dtype == types.float64
            and arr.layout == "C"):  # fmt: skip
        return None
    if not all(isinstance(t, types.Integer) for t in (c, j, m0)):
        return None
    if not all(isinstance(t, types.Float) for t in (v0, v1, v2, v3)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        inds = [context.cast(builder, v, t, types.intp)
                for v, t in zip(args[1:4], signature.args[1:4], strict=True)]  # fmt: skip
        ptr = cgutils.get_item_pointer2(
            context, builder, data=ary.data, shape=cgutils.unpack_tuple(builder, ary.shape),
            strides=cgutils.unpack_tuple(builder, ary.strides), layout=aryty.layout, inds=inds,
            wraparound=False, boundscheck=False,
        )  # fmt: skip
        vty = ir.VectorType(ir.DoubleType(), 4)
        vptr = builder.bitcast(ptr, vty.as_pointer())
        vec = ir.Constant(vty, ir.Undefined)
        for k, (v, t) in enumerate(zip(args[4:], signature.args[4:], strict=True)):
            vec = builder.insert_element(vec, context.cast(builder, v, t, types.float64),
                                         ir.Constant(ir.IntType(32), k))  # fmt: skip
        builder.store(builder.fadd(builder.load(vptr, align=8), vec), vptr, align=8)
        return context.get_dummy_value()

    return types.void(arr, c, j, m0, v0, v1, v2, v3), codegen
