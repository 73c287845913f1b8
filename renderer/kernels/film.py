"""Film accumulators: per-pixel sum, sum of squares and count, plus a splat buffer.

Pixel samples (box filter: a sample counts only in its own pixel) go to ``total``,
``total_sq`` ([H, W, 3] float64) and ``count`` ([H, W] int64); the mean is
``total / count`` and the variance of that mean ``(total_sq / count - mean^2) / (count - 1)``.
Each pixel is owned by the thread that renders it, so these need no atomics.

Light-tracing contributions land on pixels other than the one being rendered. They are
written as *records* ``(row, col, rgb)`` into slots owned by the producing sample, then
added by :func:`accumulate_splats` in a fixed order, so the image stays independent of
the thread count. A splat value is ``We``-weighted with the film-normalised importance of
:mod:`renderer.kernels.camera`; the film turns the splat sum into radiance by
``W * H / number_of_light_paths``.
"""

from __future__ import annotations

import math

from .jit import jit_noalloc
from .vec import is_finite


@jit_noalloc
def add_sample(total, total_sq, count, row, col, rgb):
    """Add one pixel sample; returns False (and adds nothing) unless every sum stays finite.

    A sample is rejected when it is NaN or infinite, and also when it is finite but its
    square or the new sums would overflow (|value| above about 1e154): the film then
    never holds an Inf, and its mean and variance stay finite.
    """
    if not is_finite(rgb):
        return False
    new_total = (total[row, col, 0] + rgb[0], total[row, col, 1] + rgb[1], total[row, col, 2] + rgb[2])
    new_sq = (total_sq[row, col, 0] + rgb[0] * rgb[0], total_sq[row, col, 1] + rgb[1] * rgb[1],
              total_sq[row, col, 2] + rgb[2] * rgb[2])
    if not (is_finite(new_total) and is_finite(new_sq)):
        return False
    for k in range(3):
        total[row, col, k] = new_total[k]
        total_sq[row, col, k] = new_sq[k]
    count[row, col] += 1
    return True


@jit_noalloc
def accumulate_splats(splat, rows, cols, values, n_records):
    """Add records ``0 .. n_records - 1`` to ``splat`` [H, W, 3] in order.

    ``rows`` / ``cols`` are int arrays, ``values`` [N, 3]; a record with row < 0 is an
    empty slot and is skipped, as are non-finite values and values that would make the
    pixel's sum overflow. Returns the number of records dropped.
    """
    dropped = 0
    for i in range(n_records):
        r = rows[i]
        if r < 0:
            continue
        v0, v1, v2 = values[i, 0], values[i, 1], values[i, 2]
        if not (math.isfinite(v0) and math.isfinite(v1) and math.isfinite(v2)):
            dropped += 1
            continue
        c = cols[i]
        s0, s1, s2 = splat[r, c, 0] + v0, splat[r, c, 1] + v1, splat[r, c, 2] + v2
        if not (math.isfinite(s0) and math.isfinite(s1) and math.isfinite(s2)):
            dropped += 1
            continue
        splat[r, c, 0], splat[r, c, 1], splat[r, c, 2] = s0, s1, s2
    return dropped
