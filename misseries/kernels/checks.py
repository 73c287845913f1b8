"""Validation of per-path arrays in one pass (the non-finite guards of the hot path)."""

from __future__ import annotations

import math

import numpy as np

from misseries.kernels.jit import jit

OK = 0
NON_FINITE = 1
NEGATIVE = 2


@jit
def check_levels(values, length, nonnegative):
    """Check ``values[n, J]`` where ``j < length[a]``: finite (and >= 0 if ``nonnegative``).

    Only existing levels are read (padding is zero by the protocols and never read by the
    kernels), so the cost follows the number of vertices, not ``n * J``. Returns a code of
    this module (``OK`` when all is well).
    """
    for a in range(values.shape[0]):
        for j in range(length[a]):
            v = values[a, j]
            if not math.isfinite(v):
                return NON_FINITE
            if nonnegative and v < 0.0:
                return NEGATIVE
    return OK


@jit
def check_points(points, length):
    """``OK`` when every existing point ``points[a, j < length[a]]`` is finite, else ``NON_FINITE``."""
    for a in range(points.shape[0]):
        for j in range(length[a]):
            for c in range(points.shape[2]):
                if not math.isfinite(points[a, j, c]):
                    return NON_FINITE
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
