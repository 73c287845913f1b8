"""numba kernels of random walks built of piecewise-constant blocks (docs/theory.md eq. 2.1-2.3).

A walk lives on ``[low, high]`` (or on the finite set ``0..high-1`` when ``discrete``); its
start histogram, transition table and survival table are given by their cumulative
distributions / probabilities per bin of the previous point. ``depth = 0`` is unbounded.
"""

from __future__ import annotations

import numpy as np

from misseries.kernels.jit import inline_jit, jit


@inline_jit
def _bin_of(x, low, high, discrete, bins):
    if bins == 1:
        return 0
    if discrete:
        return min(max(int(x), 0), bins - 1)
    cell = int((x - low) * (1.0 / (high - low)) * bins)  # loop-invariant reciprocal: no division per call
    return min(max(cell, 0), bins - 1)


@inline_jit
def _cell_of(cdf, u):
    """The first cell whose cumulative probability exceeds ``u`` (binary search)."""
    lo, hi = 0, cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if cdf[mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    return lo


@inline_jit
def _cell_in_row(cdf, row, bins, u):
    """:func:`_cell_of` on ``cdf[row, :bins]`` of a 2-D table, without making a view."""
    lo, hi = 0, bins - 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if cdf[row, mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    return lo


@inline_jit
def _position(cell, bins, low, high, discrete, rng):
    if discrete:
        return float(cell)
    return low + (cell + rng.random()) * ((high - low) / bins)


@inline_jit
def _draw(cdf, low, high, discrete, rng):
    """A point of the histogram with cumulative table ``cdf``; one bin costs one random number."""
    bins = cdf.shape[0]
    cell = 0 if bins == 1 else _cell_of(cdf, rng.random())
    return _position(cell, bins, low, high, discrete, rng)


@inline_jit
def _draw_row(cdf, row, bins, width, low, rng):
    """:func:`_draw` on an interval from row ``row`` (first ``bins`` cells) of a 2-D cumulative
    table; ``width = (high - low) / bins`` is passed in, the same double :func:`_draw` computes."""
    cell = 0 if bins == 1 else _cell_in_row(cdf, row, bins, rng.random())
    return low + (cell + rng.random()) * width


@inline_jit
def _inside(x, low, high, discrete):
    if discrete:
        return x >= low and x < high
    return x >= low and x <= high


@jit
def sample_walks(n, rng, low, high, discrete, start_survival, start_cdf, transition_cdf, survival, depth):
    """Draw ``n`` walks; returns ``points[n, J, 1]`` (float) and ``length[n]``."""
    capacity = max(16, 4 * n)
    flat = np.empty(capacity)
    length = np.zeros(n, dtype=np.int64)
    rows = transition_cdf.shape[0]
    survival_rows = survival.shape[0]
    used = 0
    for a in range(n):
        if not rng.random() < start_survival:
            continue
        x = _draw(start_cdf, low, high, discrete, rng)
        count = 0
        while True:
            if used == capacity:
                capacity *= 2
                grown = np.empty(capacity)
                grown[:used] = flat[:used]
                flat = grown
            flat[used] = x
            used += 1
            count += 1
            if depth > 0 and count >= depth:
                break
            if not rng.random() < survival[_bin_of(x, low, high, discrete, survival_rows)]:
                break
            x = _draw(transition_cdf[_bin_of(x, low, high, discrete, rows)], low, high, discrete, rng)
        length[a] = count
    longest = 0
    for a in range(n):
        longest = max(longest, length[a])
    points = np.zeros((n, longest, 1))
    used = 0
    for a in range(n):
        for j in range(length[a]):
            points[a, j, 0] = flat[used]
            used += 1
    return points, length


@jit
def walk_densities(points, length, low, high, discrete, start_survival, start_density, transition_density,
                   survival, depth, prefix, stop):
    """Fill ``prefix[n, J]`` (eq. 2.2) and ``stop[n]`` (eq. 2.3) for walks drawn by anyone."""
    n = points.shape[0]
    start_bins = start_density.shape[0]
    rows, bins = transition_density.shape
    survival_rows = survival.shape[0]
    for a in range(n):
        count = length[a]
        if count == 0:
            stop[a] = 1.0 - start_survival
            continue
        x = points[a, 0, 0]
        density = 0.0
        if _inside(x, low, high, discrete):
            density = start_survival * start_density[_bin_of(x, low, high, discrete, start_bins)]
        prefix[a, 0] = density
        for j in range(1, count):
            y = points[a, j, 0]
            factor = 0.0
            if density > 0.0 and _inside(y, low, high, discrete) and (depth == 0 or j < depth):
                factor = (survival[_bin_of(x, low, high, discrete, survival_rows)]
                          * transition_density[_bin_of(x, low, high, discrete, rows),
                                               _bin_of(y, low, high, discrete, bins)])
            density *= factor
            prefix[a, j] = density
            x = y
        if depth > 0 and count >= depth:
            stop[a] = 1.0
        else:
            stop[a] = 1.0 - survival[_bin_of(x, low, high, discrete, survival_rows)]
