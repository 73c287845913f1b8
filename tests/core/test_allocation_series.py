"""Two-phase estimation of core series with the core's estimator; the pilot's prediction."""

import time

import numpy as np
import pytest

from misseries import FiniteSet, TabulatedSeries, TabulatedTechnique
from misseries.allocation import Budget, VarianceFunctional, pilot_counts, two_phase
from misseries.allocation.core import SeriesSource, exact_table, pilot_table
from misseries.exact import ExactProblem
from misseries.heuristics import Balance, Cutoff, PerTerm, Prefix
from tests.core.problems import fredholm


def test_fredholm_two_phase_is_unbiased_and_spends_the_budget():
    series, techniques = fredholm()
    source = SeriesSource(series, techniques, PerTerm(Balance()), names=("uniform walk", "shaped walk"))
    result = two_phase(source, Budget.samples(60_000), pilot_size=4000, seed=2)
    assert result.counts.sum() == 56_000
    # 6 standard errors: a false failure below 2e-9 (the estimate is a mean of 56 000 paths).
    assert abs(result.value - series.exact_value) < 6 * result.standard_error
    assert "uniform walk" in result.table() and "shaped walk" in result.table()


def test_fredholm_prediction_is_within_15_percent_of_repeated_main_runs():
    """Prediction of a 32 000-path mixture pilot against 400 main runs of the core estimator.

    The measured variance is the mean of the 400 runs' own variance estimates (each is
    unbiased for the variance of a run with these counts); its relative standard error,
    checked below, is about 0.8 %. Pilot size needed: over 200 pilots (other seeds) the
    prediction divided by the measured variance had standard deviation 0.085 with 2000
    paths (99 % within 24 %) and 0.044 with 8000 paths (99 % within 10 %): 8000 paths are
    enough for 15 %. With 32 000 paths (0.019) 15 % is 7 combined standard deviations,
    a false failure below 1e-11.
    """
    series, techniques = fredholm()
    source = SeriesSource(series, techniques, PerTerm(Balance()))
    table = pilot_table(series, techniques, pilot_counts(2, 32_000), seed=21)
    counts = np.array([109, 391])
    predicted = VarianceFunctional(table, source.weighting).value(counts.astype(float))
    runs = [source.main_run(counts, seed) for seed in range(400)]
    variances = np.array([run.variance for run in runs])
    measured = variances.mean()
    assert variances.std(ddof=1) / np.sqrt(len(runs)) / measured < 0.012
    assert predicted == pytest.approx(measured, rel=0.15)


def test_a_pilot_from_one_technique_misses_what_it_cannot_reach():
    """The seed's single-technique pilot sees only its own support; the mixture pilot does not."""
    series = TabulatedSeries([np.array([1.0, 3.0, 1.0, 1.0])])
    everywhere = TabulatedTechnique([1.0], [np.full(4, 0.25)])
    half = TabulatedTechnique([1.0], [np.array([0.25, 0.75, 0.0, 0.0])])  # zero variance where it reaches
    source = SeriesSource(series, [everywhere, half], PerTerm(Balance()))
    exact = ExactProblem(series, [everywhere, half])
    from_half = two_phase(source, Budget.samples(2000), pilot_size=400, pilot=1, seed=1)
    assert from_half.pilot_source == "pilot from technique 1"
    assert from_half.counts[0] == 0
    assert not exact.moments(PerTerm(Balance()), from_half.counts).covered
    mixture = two_phase(source, Budget.samples(2000), pilot_size=400, seed=1)
    assert mixture.counts[0] > 0 and exact.moments(PerTerm(Balance()), mixture.counts).covered


def test_seconds_budget_measures_costs_during_the_pilot():
    """CPU seconds, so that a busy machine does not eat the budget; compiled beforehand."""
    series, techniques = fredholm()
    source = SeriesSource(series, techniques, Prefix(1, Balance()), clock=time.process_time)
    source.timed_pilot(pilot_counts(2, 200), seed=4)  # compiles the kernels the timing runs
    result = two_phase(source, Budget.seconds(1.0, clock=time.process_time), pilot_size=2000, seed=5)
    assert result.costs.source == "pilot" and result.costs.unit == "seconds"
    assert np.all(result.costs.per_sample > 0) and result.counts.sum() > 0
    assert "cost/sample (s)" in result.table()


def test_a_weighting_without_closed_form_goes_through_the_core():
    series = TabulatedSeries([np.array([1.0, 0.5, 2.0]), np.array([[0.3, 0.0, 1.0], [0.2, 0.2, 0.2], [1.0, 0.5, 0.0]])])
    first = TabulatedTechnique([1.0, np.full(3, 0.6)], [np.full(3, 1 / 3), np.full((3, 3), 1 / 3)])
    second = TabulatedTechnique([1.0, np.full(3, 0.9)], [np.array([0.2, 0.3, 0.5]), np.tile([0.5, 0.25, 0.25], (3, 1))])
    exact = ExactProblem(series, [first, second])
    source = SeriesSource(series, [first, second], PerTerm(Cutoff(0.2)))
    table = exact_table(exact)
    functional = VarianceFunctional(table, source.weighting)
    assert type(source.weighting).__name__ == "CoreWeighting"
    for counts in ([1.0, 1.0], [3.0, 0.5], [0.2, 7.0]):
        assert functional.value(counts) == pytest.approx(exact.variance(PerTerm(Cutoff(0.2)), counts), rel=1e-10)
    result = two_phase(source, Budget.samples(3000), pilot_size=1000, method="grid", seed=3)
    assert result.allocation.method == "grid" and result.counts.sum() == 2000


def test_bad_series_source_input_is_rejected():
    series, techniques = fredholm()
    with pytest.raises(ValueError, match="names"):
        SeriesSource(series, techniques, PerTerm(Balance()), names=("one",))
    discrete = TabulatedTechnique([1.0], [np.full(2, 0.5)])
    with pytest.raises(ValueError):
        SeriesSource(TabulatedSeries([np.ones(3)]), [discrete], PerTerm(Balance()))
    assert FiniteSet(2) == discrete.domain(1)
