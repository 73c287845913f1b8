"""Validation of per-path arrays in one pass (the non-finite guards of the hot path)."""

from __future__ import annotations

import math

import numpy as np

from misseries.kernels.jit import jit

OK = 0
NON_FINITE = 1
NEGATIVE = 2
PADDING = 3


@jit
def check_levels(values, length, nonnegative, zero_padding):
    """Check ``values[n, J]`` where ``j < length[a]``: finite (and >= 0 if ``nonnegative``).

    Beyond each path's length the entries are set to zero when ``zero_padding``, else
    required to be zero. Returns a code of this module (``OK`` when all is well).
    """
    n, depth = values.shape
    for a in range(n):
        count = length[a]
        for j in range(count):
            v = values[a, j]
            if not math.isfinite(v):
                return NON_FINITE
            if nonnegative and v < 0.0:
                return NEGATIVE
        for j in range(count, depth):
            if zero_padding:
                values[a, j] = 0.0
            elif values[a, j] != 0.0:
                return PADDING
    return OK


@jit
def flatten_levels(points, length):
    """The points of every existing level, path after path: ``flat[V, d]``."""
    n, _, dim = points.shape
    total = 0
    for a in range(n):
        total += length[a]
    flat = np.empty((total, dim), dtype=points.dtype)
    v = 0
    for a in range(n):
        for j in range(length[a]):
            for c in range(dim):
                flat[v, c] = points[a, j, c]
            v += 1
    return flat


@jit
def neumann_products(length, response, kernel, source, out):
    """``out[a, j] = h(x_1) K(x_1, x_2) ... K(x_j-1, x_j) f(x_j)`` from flat factor arrays (eq. 1.2).

    ``response`` holds h of each path's first point, ``kernel`` K of each later step and
    ``source`` f of every point, all in path-after-path order.
    """
    first = 0
    step = 0
    vertex = 0
    for a in range(length.shape[0]):
        count = length[a]
        if count == 0:
            continue
        throughput = response[first]
        first += 1
        out[a, 0] = throughput * source[vertex]
        vertex += 1
        for j in range(1, count):
            throughput *= kernel[step]
            step += 1
            out[a, j] = throughput * source[vertex]
            vertex += 1
