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


def _item_ptr(context: Any, builder: Any, ary: Any, aty: Any, inds: list[Any]) -> Any:
    """The address of ``ary[inds]`` (an array built by ``context.make_array``), without
    wraparound or bounds check: what every intrinsic here indexes with."""
    return cgutils.get_item_pointer2(
        context, builder, data=ary.data, shape=cgutils.unpack_tuple(builder, ary.shape),
        strides=cgutils.unpack_tuple(builder, ary.strides), layout=aty.layout, inds=inds,
        wraparound=False, boundscheck=False,
    )  # fmt: skip


def _splat(builder: Any, v: Any, vty: Any, lanes: int) -> Any:
    """The vector ``vty`` of ``lanes`` lanes, each ``v``."""
    i32 = ir.IntType(32)
    t = builder.insert_element(ir.Constant(vty, ir.Undefined), v, ir.Constant(i32, 0))
    return builder.shuffle_vector(t, t, ir.Constant(ir.VectorType(i32, lanes), [0] * lanes))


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
        ptr = _item_ptr(context, builder, ary, aryty, inds)
        vty = ir.VectorType(ir.DoubleType(), 4)
        vptr = builder.bitcast(ptr, vty.as_pointer())
        vec = ir.Constant(vty, ir.Undefined)
        for k, (v, t) in enumerate(zip(args[4:], signature.args[4:], strict=True)):
            vec = builder.insert_element(vec, context.cast(builder, v, t, types.float64),
                                         ir.Constant(ir.IntType(32), k))  # fmt: skip
        builder.store(builder.fadd(builder.load(vptr, align=8), vec), vptr, align=8)
        return context.get_dummy_value()

    return types.void(arr, c, j, m0, v0, v1, v2, v3), codegen


@intrinsic
def row_sums(typingctx: Any, x: Any, g: Any, js: Any, acc: Any, c: Any, i: Any, k0: Any,
             k1: Any) -> Any:  # fmt: skip
    """The pair sums of one row of the half-list pass, in 4-lane vectors.

    For the candidates j = js[k], k0 <= k < k1, of agent i with g(r)/r = g[k], NaN for a
    candidate that is not a neighbour (:func:`g_over_lanes`), which is passed over: for each
    neighbour, with w = g[k] (R_i - R_j), F_i += w, S_i += T_j, sum u_i += u_j, each from 0
    over the row and then added to acc[c, i] (degree += the row's neighbours), and acc[c, j]
    += (-w, T_i, u_i, 1). x: (n, 8) C-contiguous packed state (R, T, u, 0 per row); g (m,)
    float64, js (m,) int64; acc (n_chunks, n, 8) C-contiguous. No bounds check: indices
    must be in range.

    The same IEEE operations, on the same operands and in the same order, as the scalar loop
    they replace (each lane of a vector add is the scalar add): the row's own sums are kept
    as two vectors (F, S_x) and (S_y, S_z, sum u, -), the neighbour's two scatter vectors are
    (-w, T_ix) (one blend) and (T_iy, T_iz, u_i, 1) (the same for the whole row), so that no
    vector is put together from scalars at each pair. No fused multiply-add (no fast-math
    flag): the products and sums round as the scalar code's. A candidate that is not a
    neighbour is a branch around the pair's work (the non-neighbours of a Verlet list are a
    tenth of it; the branch costs less than selects on every pair).
    """
    for a, nd in ((x, 2), (acc, 3)):
        if not (isinstance(a, types.Array) and a.ndim == nd and a.dtype == types.float64
                and a.layout == "C"):  # fmt: skip
            return None
    if not (isinstance(g, types.Array) and g.ndim == 1 and g.dtype == types.float64):
        return None
    if not (isinstance(js, types.Array) and js.ndim == 1 and isinstance(js.dtype, types.Integer)):
        return None
    if not all(isinstance(t, types.Integer) for t in (c, i, k0, k1)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        tx, tg, tjs, tacc = signature.args[0:4]
        x_a = context.make_array(tx)(context, builder, args[0])
        g_a = context.make_array(tg)(context, builder, args[1])
        js_a = context.make_array(tjs)(context, builder, args[2])
        acc_a = context.make_array(tacc)(context, builder, args[3])
        ints = zip(args[4:8], signature.args[4:8], strict=True)
        c_, i_, k0_, k1_ = (context.cast(builder, v, t, types.intp) for v, t in ints)
        dbl = ir.DoubleType()
        vty = ir.VectorType(dbl, 4)
        i32 = ir.IntType(32)

        def ptr(ary: Any, aty: Any, inds: list[Any]) -> Any:
            return _item_ptr(context, builder, ary, aty, inds)

        def vptr(p: Any, off: int) -> Any:
            if off:
                p = builder.gep(p, [ir.Constant(ir.IntType(64), off)])
            return builder.bitcast(p, vty.as_pointer())

        zero_i = ir.Constant(cgutils.intp_t, 0)
        pi = ptr(x_a, tx, [i_, zero_i])
        vi = builder.load(vptr(pi, 0), align=8)  # (x_i, y_i, z_i, T_ix)
        bi = builder.load(vptr(pi, 4), align=8)  # (T_iy, T_iz, u_i, 0)
        sc2 = builder.insert_element(bi, ir.Constant(dbl, 1.0), ir.Constant(i32, 3))
        txb = builder.shuffle_vector(vi, vi, ir.Constant(ir.VectorType(i32, 4), [3, 3, 3, 3]))
        own_mask = ir.Constant(ir.VectorType(i32, 4), [0, 1, 2, 7])
        vzero = ir.Constant(vty, [0.0, 0.0, 0.0, 0.0])

        entry = builder.block
        cond_bb = builder.append_basic_block("rowsums.cond")
        body_bb = builder.append_basic_block("rowsums.body")
        end_bb = builder.append_basic_block("rowsums.end")
        builder.branch(cond_bb)
        builder.position_at_end(cond_bb)
        k = builder.phi(cgutils.intp_t)
        F = builder.phi(vty)
        S = builder.phi(vty)
        cnt = builder.phi(cgutils.intp_t)
        k.add_incoming(k0_, entry)
        F.add_incoming(vzero, entry)
        S.add_incoming(vzero, entry)
        cnt.add_incoming(ir.Constant(cgutils.intp_t, 0), entry)
        builder.cbranch(builder.icmp_signed("<", k, k1_), body_bb, end_bb)
        builder.position_at_end(body_bb)
        go = builder.load(ptr(g_a, tg, [k]))
        pair_bb = builder.append_basic_block("rowsums.pair")
        next_bb = builder.append_basic_block("rowsums.next")
        builder.cbranch(builder.fcmp_ordered("ord", go, go), pair_bb, next_bb)  # a neighbour
        builder.position_at_end(pair_bb)
        j = context.cast(builder, builder.load(ptr(js_a, tjs, [k])), tjs.dtype, types.intp)
        pj = ptr(x_a, tx, [j, zero_i])
        aj = builder.load(vptr(pj, 0), align=8)  # (x_j, y_j, z_j, T_jx)
        bj = builder.load(vptr(pj, 4), align=8)  # (T_jy, T_jz, u_j, 0)
        gob = _splat(builder, go, vty, 4)
        w = builder.fmul(gob, builder.fsub(vi, aj))  # lanes 0-2: g (R_i - R_j)
        F2 = builder.fadd(F, builder.shuffle_vector(w, aj, own_mask))
        S2 = builder.fadd(S, bj)
        sc1 = builder.shuffle_vector(builder.fneg(w), txb, own_mask)  # (-w, T_ix)
        pa = ptr(acc_a, tacc, [c_, j, zero_i])
        p0, p1 = vptr(pa, 0), vptr(pa, 4)
        builder.store(builder.fadd(builder.load(p0, align=8), sc1), p0, align=8)
        builder.store(builder.fadd(builder.load(p1, align=8), sc2), p1, align=8)
        cnt2 = builder.add(cnt, ir.Constant(cgutils.intp_t, 1))
        builder.branch(next_bb)
        builder.position_at_end(next_bb)
        Fn, Sn = builder.phi(vty), builder.phi(vty)
        cn = builder.phi(cgutils.intp_t)
        for phi, passed, added in ((Fn, F, F2), (Sn, S, S2), (cn, cnt, cnt2)):
            phi.add_incoming(passed, body_bb)
            phi.add_incoming(added, pair_bb)
        k.add_incoming(builder.add(k, ir.Constant(cgutils.intp_t, 1)), next_bb)
        F.add_incoming(Fn, next_bb)
        S.add_incoming(Sn, next_bb)
        cnt.add_incoming(cn, next_bb)
        builder.branch(cond_bb)
        builder.position_at_end(end_bb)
        S3 = builder.insert_element(S, builder.sitofp(cnt, dbl), ir.Constant(i32, 3))
        pa = ptr(acc_a, tacc, [c_, i_, zero_i])
        p0, p1 = vptr(pa, 0), vptr(pa, 4)
        builder.store(builder.fadd(builder.load(p0, align=8), F), p0, align=8)
        builder.store(builder.fadd(builder.load(p1, align=8), S3), p1, align=8)
        return context.get_dummy_value()

    return types.void(x, g, js, acc, c, i, k0, k1), codegen


#: Lanes of :func:`g_over_lanes` (AVX-512's width for doubles; on narrower hardware LLVM
#: splits the vectors, with the same results).
_LANES = 8


@intrinsic
def g_over_lanes(typingctx: Any, g: Any, w: Any, a: Any, b: Any, r0: Any, inv_c: Any,
                 rs2: Any) -> Any:  # fmt: skip
    """g[k] = a - b exp_neg((sqrt(g[k]) - r0)^2 inv_c) if g[k] <= rs2, else NaN, in place
    over g[0:w], eight lanes at a time (the tail under a mask): the kernel's g(r)/r over the
    d2 of a run of candidate pairs, NaN marking those that are not neighbours (d2 > r_sen^2).

    The same operations as :func:`exp_neg` compiled with contraction (``fastmath=
    {"contract"}``), where LLVM fuses every product that feeds a sum: the reduction
    ``y LOG2E + ROUND``, the two steps ``y - k LN2_HI - k LN2_LO``, the thirteen Horner
    steps and ``a - b e`` as fused multiply-adds (seventeen per element, as counted in the
    compiled scalar loop), the other operations as written; so the values are those of that
    loop bit for bit (tested), in 8-lane vectors where LLVM chose four. g: contiguous 1-D
    float64; w <= g.shape[0]. On hardware without fused multiply-add the scalar loop would
    not be contracted; this one still is (in software).
    """
    if not (isinstance(g, types.Array) and g.ndim == 1 and g.dtype == types.float64):
        return None
    if not isinstance(w, types.Integer):
        return None
    if not all(isinstance(t, types.Float) for t in (a, b, r0, inv_c, rs2)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        tg = signature.args[0]
        g_a = context.make_array(tg)(context, builder, args[0])
        w_ = context.cast(builder, args[1], signature.args[1], types.intp)
        floats = zip(args[2:7], signature.args[2:7], strict=True)
        a_, b_, r0_, ic_, rs2_ = (context.cast(builder, v, t, types.float64) for v, t in floats)
        i64, i32, dbl = ir.IntType(64), ir.IntType(32), ir.DoubleType()
        vd, vi = ir.VectorType(dbl, _LANES), ir.VectorType(i64, _LANES)
        vm = ir.VectorType(ir.IntType(1), _LANES)
        mod = builder.module

        def fn(name: str, ret: Any, argtys: list[Any]) -> Any:
            return cgutils.get_or_insert_function(mod, ir.FunctionType(ret, argtys), name)

        n8 = f"v{_LANES}"
        sqrt = fn(f"llvm.sqrt.{n8}f64", vd, [vd])
        fma = fn(f"llvm.fma.{n8}f64", vd, [vd, vd, vd])
        mload = fn(f"llvm.masked.load.{n8}f64.p0", vd, [vd.as_pointer(), i32, vm, vd])
        mstore = fn(f"llvm.masked.store.{n8}f64.p0", ir.VoidType(),
                    [vd, vd.as_pointer(), i32, vm])  # fmt: skip
        def splat(v: Any, vty: Any) -> Any:
            return _splat(builder, v, vty, _LANES)

        def c(v: float) -> Any:
            return ir.Constant(vd, [float(v)] * _LANES)

        def fmadd(x: Any, y: Any, z: Any) -> Any:
            return builder.call(fma, [x, y, z])

        av, r0v, icv = splat(a_, vd), splat(r0_, vd), splat(ic_, vd)
        nbv = builder.fneg(splat(b_, vd))
        lanes = ir.Constant(vi, list(range(_LANES)))
        align = ir.Constant(i32, 8)
        entry = builder.block
        cond_bb = builder.append_basic_block("glanes.cond")
        body_bb = builder.append_basic_block("glanes.body")
        end_bb = builder.append_basic_block("glanes.end")
        builder.branch(cond_bb)
        builder.position_at_end(cond_bb)
        k = builder.phi(i64)
        k.add_incoming(ir.Constant(i64, 0), entry)
        builder.cbranch(builder.icmp_signed("<", k, w_), body_bb, end_bb)
        builder.position_at_end(body_bb)
        live = builder.icmp_signed("<", lanes, splat(builder.sub(w_, k), vi))
        pk = _item_ptr(context, builder, g_a, tg, [k])
        vp = builder.bitcast(pk, vd.as_pointer())
        d2 = builder.call(mload, [vp, align, live, c(1.0)])
        t = builder.fsub(builder.call(sqrt, [d2]), r0v)
        e = builder.fmul(builder.fmul(t, t), icv)
        # exp_neg(e), as compiled with contraction
        big = builder.fcmp_ordered(">", e, c(E_MAX))
        y = builder.select(big, c(-E_MAX), builder.fneg(e))
        kf = builder.fsub(fmadd(y, c(LOG2E), c(_ROUND)), c(_ROUND))
        nkf = builder.fneg(kf)
        s = fmadd(nkf, c(LN2_LO), fmadd(nkf, c(LN2_HI), y))
        poly = fmadd(s, c(C13), c(C12))
        for ck in (C11, C10, C9, C8, C7, C6, C5, C4, C3, C2, 1.0, 1.0):
            poly = fmadd(s, poly, c(ck))
        ki = builder.fptosi(kf, vi)
        bits = builder.shl(builder.add(ki, ir.Constant(vi, [1023] * _LANES)),
                           ir.Constant(vi, [52] * _LANES))  # fmt: skip
        ex = builder.select(big, c(0.0), builder.fmul(poly, builder.bitcast(bits, vd)))
        near = builder.fcmp_ordered("<=", d2, splat(rs2_, vd))  # a neighbour (NaN: not)
        gv = builder.select(near, fmadd(nbv, ex, av), c(math.nan))
        builder.call(mstore, [gv, vp, align, live])
        latch = builder.block
        k.add_incoming(builder.add(k, ir.Constant(i64, _LANES)), latch)
        builder.branch(cond_bb)
        builder.position_at_end(end_bb)
        return context.get_dummy_value()

    return types.void(g, w, a, b, r0, inv_c, rs2), codegen
