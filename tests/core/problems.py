"""Problems shared by the core tests: the seed-bias counterexample and a 1-D Fredholm equation."""

import numpy as np

from misseries import FredholmSeries, Histogram, HistogramTransition, Interval, RandomWalk, TabulatedSeries, TabulatedTechnique, Uniform


def counterexample():
    """docs/bias.md: two levels of two points, two techniques, N = (1, 1); I = 7.7."""
    series = TabulatedSeries([[1.0, 2.0], [[1.0, 0.5], [0.2, 3.0]]])
    uniform = TabulatedTechnique([1.0, np.ones(2)], [np.full(2, 0.5), np.full((2, 2), 0.5)])
    other = TabulatedTechnique([1.0, np.array([0.5, 0.2])], [np.array([0.3, 0.7]), np.array([[0.9, 0.1], [0.4, 0.6]])])
    return series, [uniform, other], np.array([1.0, 1.0])


def fredholm():
    """u(x) = f(x) + int_0^1 1.5 x y u(y) dy with u = 1, so f(x) = 1 - 0.75 x; <1, u> = 1."""
    domain = Interval(0.0, 1.0)
    series = FredholmSeries(
        source=lambda x: 1.0 - 0.75 * x,
        kernel=lambda x, y: 1.5 * x * y,
        response=lambda x: np.ones_like(x),
        domain=domain,
        exact_value=1.0,
    )
    uniform = RandomWalk(domain, Uniform(domain), Uniform(domain), survival=0.5)
    bins = np.arange(8) + 0.5
    shaped = RandomWalk(domain, Histogram(domain, 1.0 - 0.75 * bins / 8), HistogramTransition(domain, np.outer(np.ones(4), bins)), survival=0.7)
    return series, [uniform, shaped]
