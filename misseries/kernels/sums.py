"""Exact floating-point summation in a fixed-point superaccumulator, in numba.

Every finite double is an integer multiple of ``2^-1074``; the accumulator holds the exact
sum of everything added as 68 signed 64-bit *chunks* of 32 bits each (chunk ``c`` weighs
``2^(32 c - 1074)``). Values are summed per exponent in integers first and then split into
pieces below ``2^32``, so a chunk takes ``2^28`` pieces before :func:`normalize` must
propagate carries.
Integer addition is associative: the chunks after normalization, and the correctly rounded
value read from them, do not depend on the order in which values arrive or accumulators
merge. Squares are added as their rounded values ``fl(x * x)``: a deterministic function of
each value, so sums of squares too are independent of order and merge exactly.
"""

from __future__ import annotations

import numpy as np

from misseries.kernels.jit import jit

CHUNKS = 68
ADDS_BEFORE_NORMALIZE = 1 << 28
_MASK = (1 << 32) - 1


@jit
def normalize(chunks):
    """Propagate carries so that chunks ``0..CHUNKS-2`` lie in ``[0, 2^32)``; the last holds the sign."""
    for c in range(chunks.shape[0] - 1):
        carry = chunks[c] >> 32
        chunks[c] -= carry << 32
        chunks[c + 1] += carry


@jit
def _flush(chunks, bins):
    """Move the per-exponent mantissa sums of ``bins`` into ``chunks`` (exact) and clear them."""
    for e in range(bins.shape[0]):
        total = bins[e]
        if total == 0:
            continue
        bins[e] = 0
        position = e - 1 if e > 0 else 0
        sign = np.int64(1)
        if total < 0:
            sign = np.int64(-1)
            total = -total
        c = position >> 5
        shift = position & 31
        low = (total & _MASK) << shift
        middle = ((total >> 32) << shift) + (low >> 32)
        chunks[c] += sign * (low & _MASK)
        chunks[c + 1] += sign * (middle & _MASK)
        chunks[c + 2] += sign * (middle >> 32)


@jit
def add_values(chunks, pending, values, squares):
    """Add ``values`` (or their rounded squares ``fl(x * x)``) to ``chunks``; returns the adds since
    the last normalize.

    Values are first summed per binary exponent in 64-bit integers (``2^9`` mantissas of 53
    bits fit), then flushed into the chunks: about one integer addition per value.
    """
    scratch = np.empty(1)
    scratch_bits = scratch.view(np.int64)
    bits = values.view(np.int64)
    bins = np.zeros(2048, dtype=np.int64)
    in_bins = 0
    for i in range(values.shape[0]):
        if squares:
            scratch[0] = values[i] * values[i]
            word = scratch_bits[0]
        else:
            word = bits[i]
        exponent = (word >> 52) & 0x7FF
        mantissa = word & 0xFFFFFFFFFFFFF
        if exponent > 0:
            mantissa |= 0x10000000000000
        bins[exponent] += -mantissa if word < 0 else mantissa
        in_bins += 1
        if in_bins == 512:
            _flush(chunks, bins)
            in_bins = 0
            pending += 3 * 2048
            if pending >= ADDS_BEFORE_NORMALIZE:
                normalize(chunks)
                pending = 0
    _flush(chunks, bins)
    pending += 3 * 2048
    if pending >= ADDS_BEFORE_NORMALIZE:
        normalize(chunks)
        pending = 0
    return pending


@jit
def add_values_and_squares(chunks, pending, square_chunks, square_pending, values):
    """:func:`add_values` of ``values`` into ``chunks`` and of their squares into ``square_chunks``, one pass."""
    scratch = np.empty(1)
    scratch_bits = scratch.view(np.int64)
    bits = values.view(np.int64)
    bins = np.zeros(2048, dtype=np.int64)
    square_bins = np.zeros(2048, dtype=np.int64)
    in_bins = 0
    for i in range(values.shape[0]):
        for target in range(2):
            if target == 0:
                word = bits[i]
            else:
                scratch[0] = values[i] * values[i]
                word = scratch_bits[0]
            exponent = (word >> 52) & 0x7FF
            mantissa = word & 0xFFFFFFFFFFFFF
            if exponent > 0:
                mantissa |= 0x10000000000000
            if target == 0:
                bins[exponent] += -mantissa if word < 0 else mantissa
            else:
                square_bins[exponent] += mantissa
        in_bins += 1
        if in_bins == 512 or i == values.shape[0] - 1:
            _flush(chunks, bins)
            _flush(square_chunks, square_bins)
            in_bins = 0
            pending += 3 * 2048
            square_pending += 3 * 2048
            if pending >= ADDS_BEFORE_NORMALIZE:
                normalize(chunks)
                pending = 0
            if square_pending >= ADDS_BEFORE_NORMALIZE:
                normalize(square_chunks)
                square_pending = 0
    return pending, square_pending
