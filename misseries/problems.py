"""Two reference problems with known answers, used by the demo, the examples and the tests.

* :func:`seed_counterexample` -- docs/bias.md: two levels of two points where the seed's
  path-level heuristic is biased (E = 8.0612 for I = 7.7).
* :func:`fredholm_problem` -- a 1-D Fredholm equation of the second kind with solution
  ``u = 1`` and two random-walk techniques that differ in survival and transition density.
"""

from __future__ import annotations

import numpy as np

from misseries.densities import Histogram, HistogramTransition, Uniform
from misseries.domains import Interval
from misseries.series import FredholmSeries, TabulatedSeries
from misseries.techniques import RandomWalk, TabulatedTechnique


def seed_counterexample():
    """``(series, techniques, counts)`` of THEORY.md's two-level problem (I = 7.7, N = (1, 1))."""
    series = TabulatedSeries([[1.0, 2.0], [[1.0, 0.5], [0.2, 3.0]]])
    uniform = TabulatedTechnique([1.0, np.ones(2)], [np.full(2, 0.5), np.full((2, 2), 0.5)])
    other = TabulatedTechnique([1.0, np.array([0.5, 0.2])], [np.array([0.3, 0.7]), np.array([[0.9, 0.1], [0.4, 0.6]])])
    return series, [uniform, other], np.array([1.0, 1.0])


FREDHOLM_KERNEL_SCALE = 1.5
START_BINS = 8
TRANSITION_ROWS = 4


def _jit(function):
    """numba-compile lazily: the functions work on scalars and arrays alike."""
    from numba import njit

    return njit(cache=True)(function)


def _source(x):
    return 1.0 - 0.75 * x


def _kernel(x, y):
    return FREDHOLM_KERNEL_SCALE * x * y


def _response(x):
    return x * 0.0 + 1.0


def fredholm_functions():
    """``(f, K, h)`` as numba functions: ``f(x) = 1 - 0.75 x``, ``K(x, y) = 1.5 x y``, ``h = 1``.

    ``u = 1`` solves ``u = f + K u`` (the spectral radius of K is 0.5), so ``<h, u> = 1``.
    """
    return _jit(_source), _jit(_kernel), _jit(_response)


def fredholm_shaped_tables():
    """The histogram weights of the shaped technique: start ~ f, transition rows ~ y^(1/2 + r/3)."""
    centers = (np.arange(START_BINS) + 0.5) / START_BINS
    start = _source(centers)
    transition = np.array([centers ** (0.5 + r / 3.0) for r in range(TRANSITION_ROWS)])
    return start, transition


_FUNCTIONS: list = []


def _functions():
    _FUNCTIONS.extend(fredholm_functions())
    return _FUNCTIONS


def fredholm_problem():
    """``(series, techniques)``: ``u(x) = 1 - 0.75 x + int_0^1 1.5 x y u(y) dy`` read through ``<1, u> = 1``.

    Technique 0: uniform start and transitions, survival 0.5. Technique 1: start histogram
    ~ f, transition histogram rising in y with a slope that depends on x, survival 0.7.
    """
    domain = Interval(0.0, 1.0)
    source, kernel, response = _FUNCTIONS or _functions()
    series = FredholmSeries(source, kernel, response, domain, exact_value=1.0)
    uniform = RandomWalk(domain, Uniform(domain), Uniform(domain), survival=0.5)
    start, transition = fredholm_shaped_tables()
    shaped = RandomWalk(domain, Histogram(domain, start), HistogramTransition(domain, transition), survival=0.7)
    return series, [uniform, shaped]
