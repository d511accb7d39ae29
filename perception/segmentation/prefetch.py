"""A cache prefetch hint for numba kernels (LLVM's ``llvm.prefetch``), for gathers whose addresses are known
well before the data are needed."""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["prefetch", "prefetch2"]


def _codegen(context, builder, signature, args):
    aryty = signature.args[0]
    ary = context.make_array(aryty)(context, builder, args[0])
    inds = [context.cast(builder, a, t, types.intp) for a, t in zip(args[1:], signature.args[1:], strict=True)]
    inds += [ir.Constant(ir.IntType(64), 0)] * (aryty.ndim - len(inds))
    ptr = builder.bitcast(cgutils.get_item_pointer(context, builder, aryty, ary, inds, wraparound=False),
                          ir.IntType(8).as_pointer())
    i32 = ir.IntType(32)
    name = "llvm.prefetch." + ("p0" if ptr.type.is_opaque else "p0i8")
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]),
                                        name)
    # read, high temporal locality (keep in all levels), data cache
    builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
    return context.get_dummy_value()


@intrinsic
def prefetch(typingctx, arr, index):
    """Hint the cache to fetch ``arr[index]`` (the row's first element for a 2-D array); no bounds check
    and no effect on the result, so an index past the end is harmless."""
    if not isinstance(arr, types.Array) or not isinstance(index, types.Integer):
        return None
    return types.void(arr, index), _codegen


@intrinsic
def prefetch2(typingctx, arr, index, column):
    """``prefetch`` of ``arr[index, column]`` in a 2-D array (a row's later cache line)."""
    if not (isinstance(arr, types.Array) and arr.ndim == 2 and isinstance(index, types.Integer)
            and isinstance(column, types.Integer)):
        return None
    return types.void(arr, index, column), _codegen
