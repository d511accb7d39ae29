"""An explicitly vectorised gather-sum for numba kernels: numba leaves LLVM's SLP vectoriser off (it has
miscompiled), so loops that add up rows column by column get scalar loads and adds.

``row_sums10`` loads each row as 4 + 4 + 2 doubles and adds whole vectors. Each column is still summed
in list order without fused multiply-adds, so the sums are bit for bit those of the scalar loop."""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["row_sums10"]

_PARTS = ((0, 4), (4, 4), (8, 2))  # (first column, width) of the vectors a row of 10 is loaded as


def _row_sums10_codegen(context, builder, signature, args):
    rows_t, idx_t, k0_t, k1_t, _ = signature.args
    rows = context.make_array(rows_t)(context, builder, args[0])
    idx = context.make_array(idx_t)(context, builder, args[1])
    intp = context.get_value_type(types.intp)
    k0 = context.cast(builder, args[2], k0_t, types.intp)
    k1 = context.cast(builder, args[3], k1_t, types.intp)
    f64, i32 = ir.DoubleType(), ir.IntType(32)
    accs = []
    for c0, width in _PARTS:
        vec = ir.Constant(ir.VectorType(f64, width), None)
        for lane in range(width):
            vec = builder.insert_element(vec, builder.extract_value(args[4], c0 + lane), i32(lane))
        accs.append(cgutils.alloca_once_value(builder, vec))
    with cgutils.for_range(builder, k1, start=k0) as loop:
        n = builder.zext(builder.load(cgutils.get_item_pointer(context, builder, idx_t, idx, [loop.index])), intp)
        row = cgutils.get_item_pointer(context, builder, rows_t, rows, [n, intp(0)])
        for acc, (c0, width) in zip(accs, _PARTS, strict=True):
            part = builder.load(builder.gep(row, [intp(c0)], inbounds=True, source_etype=f64),
                                typ=ir.VectorType(f64, width), align=8)
            builder.store(builder.fadd(builder.load(acc), part), acc)
    out = []
    for acc, (_, width) in zip(accs, _PARTS, strict=True):
        vec = builder.load(acc)
        out += [builder.extract_element(vec, i32(lane)) for lane in range(width)]
    return context.make_tuple(builder, signature.return_type, out)


@intrinsic
def row_sums10(typingctx, rows, idx, k0, k1, init):
    """``init[c] + rows[idx[k0], c] + ... + rows[idx[k1 - 1], c]`` for the 10 columns c, added left to right;
    ``rows``: C-contiguous float64 (R, 10); ``idx``: unsigned integers < R (not bounds-checked)."""
    ok = (isinstance(rows, types.Array) and rows.ndim == 2 and rows.layout == "C" and rows.dtype == types.float64
          and isinstance(idx, types.Array) and idx.ndim == 1 and isinstance(idx.dtype, types.Integer)
          and not idx.dtype.signed and isinstance(k0, types.Integer) and isinstance(k1, types.Integer)
          and isinstance(init, types.UniTuple) and init.count == 10 and init.dtype == types.float64)
    if not ok:
        return None
    return types.UniTuple(types.float64, 10)(rows, idx, k0, k1, init), _row_sums10_codegen
