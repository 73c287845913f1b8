import math

import numpy as np
import pytest

from misseries import (
    Balance, ExactProblem, FredholmSeries, Interval, Maximum, MultiSampleEstimator, OneSampleEstimator,
    OptimalPerTerm, PerTerm, Power, Prefix, SeedPathLevel, alphas_from_pilot,
)
from misseries.testing import assert_z_test, z_threshold
from tests.core.problems import counterexample, fredholm


def test_fused_and_general_paths_give_the_same_bits():
    series, techniques = fredholm()
    for weighting in (PerTerm(Balance()), SeedPathLevel(), Prefix(2, Maximum())):
        fast = MultiSampleEstimator(series, techniques, weighting, [700, 500], batch_size=300)
        general = MultiSampleEstimator(series, techniques, weighting, [700, 500], batch_size=300, fast=False)
        assert fast.fused is not None and general.fused is None
        a, b = fast.run(11), general.run(11)
        assert a.value == b.value and a.variance == b.variance, weighting.name


@pytest.mark.long
def test_unbiased_weightings_on_the_fredholm_equation(scale):
    """z-test against the exact answer 1; false failure 1e-6 for the family (Sidak)."""
    series, techniques = fredholm()
    n = max(2000, int(40000 * scale))
    pilot = alphas_from_pilot(series, techniques, [n, n], 20000, np.random.default_rng(77))
    weightings = [PerTerm(Balance()), PerTerm(Power(2.0)), PerTerm(Maximum()), Prefix(1), OptimalPerTerm(pilot)]
    estimates = [MultiSampleEstimator(series, techniques, w, [n, n]).run(100 + i) for i, w in enumerate(weightings)]
    assert_z_test([e.value for e in estimates], [e.standard_error for e in estimates], 1.0)


def test_the_seed_heuristic_bias_is_visible_in_sampling():
    series, techniques = fredholm()
    estimate = MultiSampleEstimator(series, techniques, SeedPathLevel(), [100_000, 100_000]).run(5)
    assert (estimate.value - 1.0) / estimate.standard_error > z_threshold(1e-6)
    with pytest.raises(AssertionError, match="standard errors"):
        assert_z_test(estimate.value, estimate.standard_error, 1.0)


def test_sampled_estimates_match_the_exact_engine():
    """Mean and variance of the sampler against exact enumeration (z-test, false failure 1e-6)."""
    series, techniques, counts = counterexample()
    exact = ExactProblem(series, techniques)
    runs = 40
    for weighting in (SeedPathLevel(), PerTerm(Balance())):
        truth = exact.moments(weighting, [2000, 2000])
        estimator = MultiSampleEstimator(series, techniques, weighting, [2000, 2000])
        estimates = [estimator.run(seed) for seed in range(runs)]
        assert_z_test([e.value for e in estimates], [math.sqrt(truth.variance)] * runs, truth.expectation)
        mean_variance = np.mean([e.variance for e in estimates])
        assert abs(mean_variance / truth.variance - 1) < 0.1


def test_one_sample_mis_is_unbiased():
    series, techniques, _ = counterexample()
    exact = ExactProblem(series, techniques)
    c = np.array([0.3, 0.7])
    for weighting in (PerTerm(Balance()), Prefix(1)):
        truth = exact.one_sample_moments(weighting, c)
        assert truth.expectation == pytest.approx(7.7, abs=1e-12)
        estimate = OneSampleEstimator(series, techniques, weighting, c, 200_000).run(3)
        assert_z_test(estimate.value, math.sqrt(truth.variance / 200_000), truth.expectation)
        assert estimate.variance == pytest.approx(truth.variance / 200_000, rel=0.05)


def test_batches_run_apart_merge_into_the_same_result():
    series, techniques = fredholm()
    estimator = MultiSampleEstimator(series, techniques, PerTerm(Balance()), [2500, 1500], batch_size=400)
    whole = estimator.run(21)
    batches = estimator.batches()
    first = estimator.accumulate(21, batches[1::2])
    second = estimator.accumulate(21, batches[::2])
    merged = estimator.estimate(second.merge(first))
    assert merged.value == whole.value and merged.variance == whole.variance
    assert str(whole).startswith("1.0") or str(whole).startswith("0.9")
    assert whole.efficiency > 0 and whole.samples == 4000


def test_estimates_carry_their_diagnostics():
    series, techniques, _ = counterexample()
    estimate = MultiSampleEstimator(series, techniques, PerTerm(Balance()), [500, 300]).run(1)
    assert estimate.counts.tolist() == [500, 300]
    assert estimate.value == pytest.approx(estimate.technique_values.sum(), rel=1e-15)
    assert "per-term Balance()" in estimate.table()
    assert estimate.seconds > 0


def test_bad_input_is_refused():
    series, techniques, _ = counterexample()
    for counts in ([0, 5], [1.5, 2], [5]):
        with pytest.raises(ValueError, match="counts"):
            MultiSampleEstimator(series, techniques, PerTerm(Balance()), counts)
    with pytest.raises(ValueError, match="probabilities"):
        OneSampleEstimator(series, techniques, PerTerm(Balance()), [0.5, 0.6], 10)
    bad = FredholmSeries(lambda x: np.where(x > 0.5, np.nan, 1.0), lambda x, y: x * y, lambda x: x * 0 + 1, Interval(0, 1))
    with pytest.raises(ValueError, match="non-finite"):
        MultiSampleEstimator(bad, fredholm()[1], PerTerm(Balance()), [100, 100]).run(0)


class _Liar:
    """Draws like the inner technique but claims zero density for what it draws."""

    def __init__(self, inner):
        self.inner, self.depth, self.delta_levels = inner, inner.depth, inner.delta_levels

    def domain(self, level):
        return self.inner.domain(level)

    def sample(self, n, rng):
        return self.inner.sample(n, rng)

    def prefix_pdf(self, batch):
        return np.zeros((batch.n, batch.depth))

    def stop_prob(self, batch):
        return self.inner.stop_prob(batch)


def test_a_path_with_zero_own_density_is_refused():
    series, techniques, _ = counterexample()
    with pytest.raises(ValueError, match="zero prefix density"):
        MultiSampleEstimator(series, [techniques[0], _Liar(techniques[1])], PerTerm(Balance()), [10, 10]).run(0)


def test_values_print_with_their_error_digits():
    from misseries.estimate import format_value

    assert format_value(1.00571, 0.00064) == "1.00571(64)"
    assert format_value(0.99934, 9.99e-4) == "0.9993(10)"
    assert format_value(1234.5, 56.7) == "1234(57)"
