import numpy as np
import pytest

from misseries import FiniteSet, FredholmSeries, Interval, LinearSystemSeries, PathBatch, TabulatedSeries


def _batch(rows, lengths, dtype=np.int64):
    return PathBatch(np.array(rows, dtype=dtype)[:, :, None], np.array(lengths))


def test_tabulated_terms_and_value():
    series = TabulatedSeries([[1.0, 2.0], [[1.0, 0.5], [0.2, 3.0]]])
    assert series.exact_value == pytest.approx(7.7)
    assert series.domain(2) == FiniteSet(2)
    terms = series.terms(_batch([[1, 1], [0, 0], [0, 1]], [2, 0, 1]))
    np.testing.assert_array_equal(terms, [[2.0, 3.0], [0.0, 0.0], [1.0, 0.0]])


def test_fredholm_terms_follow_the_neumann_product():
    series = FredholmSeries(lambda x: x + 1, lambda x, y: x * y, lambda x: 2 * np.ones_like(x), Interval(0, 1))
    terms = series.terms(_batch([[0.5, 0.25, 1.0], [0.1, 0, 0]], [3, 1], dtype=float))
    expected0 = [2 * 1.5, 2 * 0.5 * 0.25 * 1.25, 2 * 0.5 * 0.25 * 0.25 * 1.0 * 2.0]
    np.testing.assert_allclose(terms, [expected0, [2 * 1.1, 0, 0]])


def test_linear_system_value_solves_the_system():
    rng = np.random.default_rng(3)
    A = rng.random((4, 4)) * 0.2
    b, h = rng.random(4), rng.random(4)
    series = LinearSystemSeries(A, b, h)
    assert series.exact_value == pytest.approx(h @ np.linalg.solve(np.eye(4) - A, b), rel=1e-14)
    truncated = LinearSystemSeries(A, b, h, depth=2)
    assert truncated.exact_value == pytest.approx(h @ b + h @ A @ b, rel=1e-14)
    terms = truncated.terms(_batch([[2, 3]], [2]))
    np.testing.assert_allclose(terms, [[h[2] * b[2], h[2] * A[2, 3] * b[3]]])


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="tables\\[1\\]"):
        TabulatedSeries([[1.0, 2.0], [[1.0, 0.5], [0.2, 3.0], [1.0, 1.0]]])
    with pytest.raises(ValueError, match="non-finite"):
        TabulatedSeries([[np.nan]])
    with pytest.raises(ValueError, match="spectral radius"):
        LinearSystemSeries(np.eye(2), np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="depth"):
        FredholmSeries(np.exp, np.multiply, np.exp, Interval(0, 1), depth=0)
    series = FredholmSeries(lambda x: np.where(x == 0.25, np.inf, x), np.multiply, np.exp, Interval(0, 1))
    with pytest.raises(ValueError, match="source returned non-finite"):
        series.terms(_batch([[0.25]], [1], dtype=float))
    with pytest.raises(ValueError, match="level"):
        TabulatedSeries([[1.0]]).domain(2)


def test_linear_system_with_markov_walks():
    """Exact on a truncated system; z-test (false failure 1e-6) on the unbounded one."""
    from misseries import (
        Balance, ExactProblem, Histogram, HistogramSurvival, HistogramTransition, MultiSampleEstimator, PerTerm,
        RandomWalk,
    )
    from misseries.testing import assert_z_test

    rng = np.random.default_rng(12)
    A = rng.random((3, 3)) * 0.3
    b, h = rng.random(3) + 0.1, rng.random(3) + 0.1
    domain = FiniteSet(3)

    def walk(depth, survival):
        return RandomWalk(domain, Histogram(domain, [1.0, 2.0, 1.0]), HistogramTransition(domain, A + 0.05),
                          HistogramSurvival(domain, survival), depth=depth)

    truncated = LinearSystemSeries(A, b, h, depth=3)
    exact = ExactProblem(truncated, [walk(3, [0.6, 0.5, 0.7]), walk(3, [0.9, 0.2, 0.4])])
    result = exact.moments(PerTerm(Balance()), [2, 3])
    assert result.expectation == pytest.approx(truncated.exact_value, rel=1e-12)
    unbounded = LinearSystemSeries(A, b, h)
    estimate = MultiSampleEstimator(unbounded, [walk(None, [0.6, 0.5, 0.7]), walk(None, [0.9, 0.2, 0.4])],
                                    PerTerm(Balance()), [20_000, 20_000]).run(4)
    assert_z_test(estimate.value, estimate.standard_error, unbounded.exact_value)
