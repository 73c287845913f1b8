"""Unbiasedness checks: exact for discrete problems, a z-test for continuous ones.

:func:`assert_unbiased` enumerates every path with the exact engine and fails unless the
expectation equals the series' value to round-off. :func:`assert_z_test` compares Monte-Carlo
estimates with a known value: it fails with probability ``false_failure`` (default 1e-6)
when the estimator is unbiased and its standard errors are right (normal approximation,
Sidak correction over several estimates).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from misseries.exact import ExactProblem


def assert_unbiased(series, techniques, weighting, counts, rtol: float = 1e-9):
    """Fail unless ``weighting`` with ``counts`` is exactly unbiased on a discrete series.

    The tolerance is relative to ``sum |L_j|`` over all prefixes (round-off of the sums).
    Returns the :class:`~misseries.exact.ExactResult` for further checks.
    """
    problem = ExactProblem(series, techniques)
    result = problem.moments(weighting, counts)
    scale = float(np.abs(problem.terms).sum()) + 1e-300
    uncovered = problem.uncovered(counts)
    if uncovered.size:
        raise AssertionError(
            f"{getattr(weighting, 'name', weighting)}: {uncovered.size} prefixes with a non-zero term have zero "
            "density under every sampled technique, so no weighting is unbiased"
        )
    if not abs(result.bias) <= rtol * scale:
        raise AssertionError(f"{getattr(weighting, 'name', weighting)} is biased: {result}")
    return result


def z_threshold(false_failure: float, n_tests: int = 1) -> float:
    """``|z|`` beyond which a two-sided test of ``n_tests`` estimates fails with the given probability (Sidak)."""
    if not 0.0 < false_failure < 1.0 or n_tests < 1:
        raise ValueError("false_failure must lie in (0, 1) and n_tests must be >= 1")
    per_test = 1.0 - (1.0 - false_failure) ** (1.0 / n_tests)
    return float(stats.norm.isf(per_test / 2.0))


def assert_z_test(values, standard_errors, truth, false_failure: float = 1e-6):
    """Fail unless every ``|value - truth| / standard_error`` is below :func:`z_threshold`.

    ``values`` and ``standard_errors`` are one estimate or several independent ones (run
    with different seeds); the family fails with probability ``false_failure`` when all are
    unbiased with correct standard errors. Returns the z-scores.
    """
    values = np.atleast_1d(np.asarray(values, dtype=float))
    errors = np.atleast_1d(np.asarray(standard_errors, dtype=float))
    if values.shape != errors.shape or not np.all(np.isfinite(values)) or not np.all(errors > 0):
        raise ValueError("values and standard_errors must have one shape, be finite and have positive errors")
    z = (values - float(truth)) / errors
    limit = z_threshold(false_failure, values.size)
    worst = int(np.argmax(np.abs(z)))
    if not abs(z[worst]) < limit:
        raise AssertionError(
            f"estimate {values[worst]:.6g} +- {errors[worst]:.3g} is {z[worst]:.2f} standard errors from "
            f"{truth:.6g} (limit {limit:.2f} for false-failure probability {false_failure:g})"
        )
    return z
