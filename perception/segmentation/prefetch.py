"""A cache prefetch hint for numba kernels (LLVM's ``llvm.prefetch``), for gathers whose addresses are known
well before the data are needed."""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["prefetch"]


@intrinsic
def prefetch(typingctx, arr, index):
    """Hint the cache to fetch ``arr[index]`` (the row's first element for a 2-D array); no bounds check
    and no effect on the result, so an index past the end is harmless."""
    if not isinstance(arr, types.Array) or not isinstance(index, types.Integer):
        return None
    sig = types.void(arr, index)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        zero = ir.Constant(ir.IntType(64), 0)
        inds = [context.cast(builder, args[1], signature.args[1], types.intp)] + [zero] * (aryty.ndim - 1)
        ptr = builder.bitcast(cgutils.get_item_pointer(context, builder, aryty, ary, inds, wraparound=False),
                              ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        name = "llvm.prefetch." + ("p0" if ptr.type.is_opaque else "p0i8")
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]),
                                            name)
        # read, high temporal locality (keep in all levels), data cache
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen
