"""LLVM vector building blocks for the traversal kernels' numba intrinsics.

numba compiles with LLVM's SLP vectoriser off and unrolls short fixed loops before the loop
vectoriser runs, so four or eight lanes of ordinary scalar code stay scalar. The traversal
kernels therefore write their lanes as explicit LLVM vectors (``<4 x double>``,
``<8 x double>``) inside ``numba.extending.intrinsic`` code generators, built from these
helpers. Every helper is the lane-by-lane image of a scalar operation of numba, in the same
order and without fused multiply-adds, so a vector lane computes the bits its scalar
counterpart computes.
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils

F64 = ir.DoubleType()
F32 = ir.FloatType()
I64 = ir.IntType(64)
I32 = ir.IntType(32)


def vector_type(lanes: int, element=F64) -> ir.VectorType:
    """The LLVM vector of ``lanes`` elements."""
    return ir.VectorType(element, lanes)


def array_data(context, builder, array_type, array):
    """Pointer to the first element of a numba array value."""
    return context.make_array(array_type)(context, builder, array).data


def load(builder, data, offset, vtype):
    """``vtype.count`` consecutive elements from ``data + offset`` (any alignment of a double)."""
    pointer = builder.bitcast(cgutils.gep(builder, data, offset), vtype.as_pointer())
    return builder.load(pointer, align=8)


def load_widened(builder, data, offset, lanes):
    """``lanes`` consecutive float32 elements from ``data + offset``, converted to ``<lanes x double>`` (exactly)."""
    pointer = builder.bitcast(cgutils.gep(builder, data, offset), vector_type(lanes, F32).as_pointer())
    return builder.fpext(builder.load(pointer, align=4), vector_type(lanes))


def store(builder, value, data, offset, vtype):
    """Write the vector ``value`` to ``data + offset``."""
    pointer = builder.bitcast(cgutils.gep(builder, data, offset), vtype.as_pointer())
    builder.store(value, pointer, align=8)


def splat(builder, scalar, vtype):
    """The vector with ``scalar`` in every lane."""
    vector = ir.Constant(vtype, ir.Undefined)
    for lane in range(vtype.count):
        vector = builder.insert_element(vector, scalar, ir.Constant(I32, lane))
    return vector


def constant(vtype, value):
    """The vector with the constant ``value`` in every lane."""
    return ir.Constant(vtype, [value] * vtype.count)


def vmin(builder, x, y):
    """numba's ``min(x, y)`` lane by lane: y where y < x, else x."""
    return builder.select(builder.fcmp_ordered("<", y, x), y, x)


def vmax(builder, x, y):
    """numba's ``max(x, y)`` lane by lane: y where y > x, else x."""
    return builder.select(builder.fcmp_ordered(">", y, x), y, x)


def lanes_of(builder, vector):
    """The lanes of ``vector`` as a list of scalars."""
    return [builder.extract_element(vector, ir.Constant(I32, k)) for k in range(vector.type.count)]


def first_set_lane(builder, mask):
    """Index (i64) of the lowest true lane of an ``<N x i1>`` mask; N when none is set."""
    count = mask.type.count
    bits = builder.bitcast(mask, ir.IntType(count))
    wide = builder.zext(bits, I64)
    guarded = builder.or_(wide, ir.Constant(I64, 1 << count))  # cttz of 0 would be undefined
    cttz = builder.module.declare_intrinsic("llvm.cttz", [I64], ir.FunctionType(I64, [I64, ir.IntType(1)]))
    return builder.call(cttz, [guarded, ir.Constant(ir.IntType(1), 1)])


def horizontal_min(builder, vector):
    """The least lane of ``vector`` (numba's ``min`` folded lane by lane; no NaN expected)."""
    count = vector.type.count
    while count > 1:
        half = count // 2
        low = builder.shuffle_vector(vector, vector, ir.Constant(ir.VectorType(I32, half), list(range(half))))
        high = builder.shuffle_vector(vector, vector, ir.Constant(ir.VectorType(I32, half), list(range(half, count))))
        vector = vmin(builder, low, high)
        count = half
    return builder.extract_element(vector, ir.Constant(I32, 0))


def byte_pointer(builder, data, offset):
    """``data + offset`` (in elements of ``data``) as an ``i8*``."""
    return builder.bitcast(cgutils.gep(builder, data, offset), ir.IntType(8).as_pointer())


def prefetch(builder, pointer, byte_offset):
    """Ask the cache for the line at ``pointer + byte_offset`` (an ``i8*``): a hint that never faults."""
    address = builder.gep(pointer, [I64(byte_offset)])
    fn = builder.module.declare_intrinsic("llvm.prefetch", [address.type],
                                          ir.FunctionType(ir.VoidType(), [address.type, I32, I32, I32]))
    builder.call(fn, [address, I32(0), I32(3), I32(1)])  # read, keep in every level, data cache
