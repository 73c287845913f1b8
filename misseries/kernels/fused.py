"""One fused numba kernel for the common case: random walks on a grid, a Neumann series, a tagged weighting.

When every technique is a :class:`~misseries.techniques.RandomWalk` of piecewise-constant
blocks on the same domain and the series is a :class:`~misseries.series.FredholmSeries` whose
three functions are numba-compiled, a batch is estimated in a single pass per path: sample the
walk, update every technique's prefix density (eq. 2.2), the term (eq. 1.2) and the weight
(eq. 3.3-3.9), accumulate ``F``. Random numbers are drawn in exactly the order of
:func:`misseries.kernels.walk.sample_walks` and every quantity is computed with the same
operations as the unfused path, so both give the same bits.

The kernel closes over the series' functions and the heuristic's scalar weight function, so
it is built (and compiled, not cached on disk) once per configuration and process:
:func:`build` memoizes it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from misseries.kernels.walk import _bin_of, _draw_row
from misseries.kernels.weights import ESTIMATE_OK, OWN_DENSITY_ZERO, balance_weight, weight_function

PER_TERM = 0
SEED_PATH = 1

_BUILT: dict = {}


def build(source, kernel, response, tag: int, low: float, high: float, mode: int, order: int, techniques: int):
    """The fused kernel for these numba functions, heuristic ``tag``, interval ``[low, high]``,
    weighting ``mode``, prefix ``order`` and number of techniques (memoized; all of them are
    compile-time constants of the kernel)."""
    key = (source, kernel, response, tag, float(low), float(high), int(mode), int(order), int(techniques))
    if key not in _BUILT:
        _BUILT[key] = _make(source, kernel, response, weight_function(tag), float(low), float(high), int(mode),
                            int(order), int(techniques))
    return _BUILT[key]


def _make(source, kernel, response, weight, low, high, mode, order, techniques):
    discrete = False

    @njit(nogil=True, cache=False, error_model="numpy")
    def fused(n, rng, own, start_survival, start_cdf, start_bins, start_density,
              transition_cdf, transition_density, rows, bins, survival, survival_rows, depth,
              step_density, step_rows, start_width, bin_width, counts, param, out):
        k = techniques
        max_rows = transition_density.shape[1]
        pdf = np.empty(k)
        at_order = np.empty(k)
        column = np.empty(k)
        squares = np.empty(k)
        for a in range(n):
            out[a] = 0.0
            if not rng.random() < start_survival[own]:
                continue
            # the walk's own points lie in [low, high]: no inside checks, unlike for foreign paths
            x = _draw_row(start_cdf, own, start_bins[own], start_width[own], low, rng)
            for m in range(k):
                pdf[m] = start_survival[m] * start_density[m, _bin_of(x, low, high, discrete, start_bins[m])]
                squares[m] = 0.0
            throughput = response(x)
            count = 1
            total = 0.0
            while True:
                value = throughput * source(x)
                own_pdf = pdf[own]
                if not own_pdf > 0.0:
                    return OWN_DENSITY_ZERO
                if count == order:
                    for m in range(k):
                        at_order[m] = pdf[m]
                if value != 0.0:
                    if mode == PER_TERM:
                        if order == 0 or count <= order:
                            total += weight(pdf, counts, own, param) * value / own_pdf
                        else:
                            for m in range(k):
                                column[m] = at_order[m] if pdf[m] > 0.0 else 0.0
                            total += weight(column, counts, own, param) * value / own_pdf
                    else:
                        for m in range(k):
                            if pdf[m] > 0.0:
                                squares[m] += value * value / pdf[m]
                            else:
                                squares[m] = math.inf
                        total += value / own_pdf
                if depth[own] > 0 and count >= depth[own]:
                    break
                if not rng.random() < survival[own, _bin_of(x, low, high, discrete, survival_rows[own])]:
                    break
                row = _bin_of(x, low, high, discrete, rows[own])
                y = _draw_row(transition_cdf, own * max_rows + row, bins[own], bin_width[own], low, rng)
                for m in range(k):
                    factor = 0.0
                    if pdf[m] > 0.0 and (depth[m] == 0 or count < depth[m]):
                        # survival times transition density, tabulated on a common row partition
                        factor = step_density[m, _bin_of(x, low, high, discrete, step_rows[m]),
                                              _bin_of(y, low, high, discrete, bins[m])]
                    pdf[m] *= factor
                throughput *= kernel(x, y)
                x = y
                count += 1
            if mode == SEED_PATH and total != 0.0:
                weight_sum = 0.0
                infinite = False
                for m in range(k):
                    if squares[m] == math.inf:
                        column[m] = 0.0
                    elif squares[m] == 0.0:
                        infinite = True
                        column[m] = 0.0
                    else:
                        column[m] = counts[m] / squares[m]
                    weight_sum += column[m]
                if infinite or not weight_sum > 0.0:
                    total *= balance_weight(pdf, counts, own, 0.0)
                else:
                    total *= column[own] / weight_sum
            out[a] = total
        return ESTIMATE_OK

    return fused
