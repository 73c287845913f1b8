"""Pilot reuse: the pilot's own estimate joins the main run's without bias (eqs. (A.11)-(A.13))."""

import itertools
import math

import numpy as np
import pytest

from misseries.allocation import (
    Budget,
    Costs,
    MainRun,
    PathTable,
    PerTermBalance,
    VarianceFunctional,
    pilot_estimate,
    pilot_weight,
    two_phase,
)
from tests.core.allocation_cases import DiscreteSeries, PeakSource


class EnumeratedPilotSource:
    """A two-phase source on a :class:`DiscreteSeries` whose pilot draw is set from outside.

    Its main run reports the exact mean and variance of the main estimator at the counts
    it is given (from the definitions, in ``allocation_cases``): the exact expectation
    over the main run's samples, so enumerating the pilot's draws alone gives the exact
    expectation of the whole two-phase estimate.
    """

    technique_names = ("covering", "partial")

    def __init__(self, series: DiscreteSeries) -> None:
        self.series = series
        self.weighting = PerTermBalance()
        self.drawn = None

    def pilot(self, pilot_counts, seed):
        return self.series.pilot_table(self.drawn, pilot_counts)

    def run_samples(self, technique, count):
        raise AssertionError("a budget in samples measures no costs")

    def main_run(self, counts, seed):
        mean, variance = self.series.per_term_balance_moments(counts)
        return MainRun(mean, variance, 0.0)


def enumerate_two_phase(series: DiscreteSeries, per_technique: int, budget: int):
    """Every pilot draw with its probability, the drawn paths and the two-phase result."""
    source = EnumeratedPilotSource(series)
    paths = series.paths()
    owners = [k for k in range(series.technique_count) for _ in range(per_technique)]
    for draw in itertools.product(range(len(paths)), repeat=len(owners)):
        probability = math.prod(series.path_probability(k, paths[d]) for k, d in zip(owners, draw))
        if probability == 0:
            continue
        source.drawn = [paths[d] for d in draw]
        # The defensive share keeps both techniques in the main run, so it is unbiased for every draw.
        result = two_phase(source, Budget.samples(budget), pilot_size=len(owners), minimum_share=0.1, seed=0)
        yield probability, source.drawn, result


CASES = [(11, 1, 3), (5, 2, 2)]  # (seed, depth, size) of the discrete series


@pytest.mark.parametrize("seed, depth, size", CASES)
def test_two_phase_with_the_pilot_is_exactly_unbiased(seed, depth, size):
    """Exact enumeration of every pilot draw: E[value] = I and E[reported variance] = Var[value] to rounding."""
    series = DiscreteSeries(np.random.default_rng(seed), 2, depth, size)
    exact = series.expected_value()
    total_probability = mean = second = reported = 0.0
    for probability, _, result in enumerate_two_phase(series, per_technique=2, budget=40):
        assert result.pilot_estimate.weight == pytest.approx(4 / 40, rel=1e-15)  # eq. (A.13): fixed in advance
        total_probability += probability
        mean += probability * result.value
        # E[(value - I)^2 | pilot] = (alpha (P - I))^2 + (1 - alpha)^2 Var[main | pilot]
        alpha = result.pilot_estimate.weight
        pilot_error = alpha * (result.pilot_estimate.value - exact)
        second += probability * (pilot_error**2 + (1 - alpha) ** 2 * result.main.variance)
        reported += probability * result.variance
    assert total_probability == pytest.approx(1.0, abs=1e-12)
    assert mean == pytest.approx(exact, rel=1e-12)
    assert reported == pytest.approx(second, rel=1e-10)


def test_pooling_the_pilot_or_weighting_by_estimated_variances_is_biased():
    """The enumeration above can fail: two tempting combinations are biased on the same problem.

    Pooling pilot and main samples into one balance estimator with counts ``M + N`` lets
    the pilot's values choose the weights of its own samples (``N`` depends on them);
    weighting the two parts by their estimated variances lets the pilot's values choose
    ``alpha``. Both expectations are exact sums, so the bias is a property of the
    estimators, not noise: 0.39 % and -12.9 % of the value here, against 3e-16 for
    eq. (A.11).
    """
    series = DiscreteSeries(np.random.default_rng(11), 2, 1, 3)
    exact = series.expected_value()
    pooled_mean = inverse_variance_mean = 0.0
    for probability, drawn, result in enumerate_two_phase(series, per_technique=2, budget=40):
        pilot_counts = np.array([2, 2])
        total = pilot_counts + result.counts
        owners = np.repeat(np.arange(2), pilot_counts)
        pooled = 0.0
        for i in range(2):
            own = sum(series.per_term_balance_contribution(i, path, total) for path, k in zip(drawn, owners) if k == i)
            rest = result.counts[i] * sum(
                series.path_probability(i, path) * series.per_term_balance_contribution(i, path, total)
                for path in series.paths()
            )
            pooled += (own + rest) / total[i]
        pooled_mean += probability * pooled
        pilot = result.pilot_estimate
        alpha = result.main.variance / (pilot.variance + result.main.variance)
        inverse_variance_mean += probability * (alpha * pilot.value + (1 - alpha) * result.main.value)
    assert abs(pooled_mean - exact) > 1e-3 * exact
    assert abs(inverse_variance_mean - exact) > 1e-2 * exact


def test_pilot_estimate_is_the_pilot_combination_at_its_own_counts():
    """The pilot estimate against a per-term balance loop over the pilot's paths, written here."""
    series = DiscreteSeries(np.random.default_rng(3), 2, 2, 3)
    rng = np.random.default_rng(4)
    paths = series.paths()
    counts = np.array([5, 3])
    drawn = []
    for k, count in enumerate(counts):
        probabilities = np.array([series.path_probability(k, path) for path in paths])
        drawn += [paths[d] for d in rng.choice(len(paths), size=count, p=probabilities / probabilities.sum())]
    table = series.pilot_table(drawn, counts)
    value, variance = pilot_estimate(VarianceFunctional(table, PerTermBalance()))
    owners = np.repeat(np.arange(2), counts)
    expected_value = expected_variance = 0.0
    for k in range(2):
        own = np.array([series.per_term_balance_contribution(k, p, counts) for p, o in zip(drawn, owners) if o == k])
        expected_value += own.mean()
        expected_variance += own.var(ddof=1) / own.size
    assert value == pytest.approx(expected_value, rel=1e-12)
    assert variance == pytest.approx(expected_variance, rel=1e-12)


def test_reusing_the_pilot_lowers_the_variance_and_stays_unbiased_on_a_continuous_problem():
    """300 two-phase runs on the 1-D peak with a large pilot share (1000 of 3000 samples).

    With the pilot a third of the budget, alpha = 1/3; the pilot's equal split has about
    1.7 times the per-sample variance of the allocated main run, so eq. (A.12) predicts a
    combined variance about 0.8 times the main run's alone (0.76 measured), which 300
    runs measure to about 1 %: the check that it is below 0.95 times is 20 standard
    deviations away. The mean is within 6 standard errors of the exact value (a false
    failure below 2e-9), and the runs' scatter agrees with the reported variance within
    45 % (the sample variance of 300 nearly normal estimates has a relative standard
    deviation near 0.082; 45 % is 5.5 of them, a false failure below 1e-7). The exact
    check of the reported variance is the enumeration above.
    """
    source = PeakSource()
    results = [two_phase(source, Budget.samples(3000), pilot_size=1000, seed=seed) for seed in range(300)]
    values = np.array([r.value for r in results])
    combined = np.array([r.variance for r in results])
    main_only = np.array([r.main.variance for r in results])
    assert all(r.pilot_estimate.weight == pytest.approx(1 / 3) for r in results)
    assert combined.mean() < 0.95 * main_only.mean()
    assert abs(values.mean() - source.exact_value()) < 6 * np.sqrt(combined.mean() / len(values))
    assert values.var(ddof=1) == pytest.approx(combined.mean(), rel=0.45)


def test_the_pilot_stays_out_when_asked_or_when_it_is_from_one_technique():
    source = PeakSource()
    kept_out = two_phase(source, Budget.samples(3000), pilot_size=1000, seed=2, combine_pilot=False)
    assert kept_out.pilot_estimate.weight == 0.0 and "combine_pilot=False" in kept_out.pilot_estimate.note
    assert kept_out.value == kept_out.main.value and kept_out.variance == kept_out.main.variance
    one = two_phase(source, Budget.samples(3000), pilot_size=1000, pilot=0, seed=2)
    assert one.pilot_estimate.weight == 0.0 and "one technique" in one.pilot_estimate.note
    assert "pilot estimate not combined" in one.table()
    combined = two_phase(source, Budget.samples(3000), pilot_size=1000, seed=2)
    assert "pilot estimate" in combined.table() and "weight 0.333" in combined.table()


def test_pilot_weight_is_the_planned_share_of_the_work_in_seconds():
    source = PeakSource()
    costs = Costs.given([1e-4, 3e-4], unit="seconds")
    result = two_phase(source, Budget.seconds(2.0), pilot_size=400, costs=costs, seed=1)
    assert result.pilot_estimate.weight == pytest.approx((200 * 1e-4 + 200 * 3e-4) / 2.0, rel=1e-12)
    assert pilot_weight([200, 200], [1.0, 1.0], 4000.0) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="budget"):
        pilot_weight([200, 200], [1.0, 1.0], 0.0)


def test_pilot_counts_of_a_table_are_checked():
    table = PeakSource().pilot(np.array([3, 2]), 1)
    assert table.pilot_counts.tolist() == [3, 2] and table.owners.tolist() == [0, 0, 0, 1, 1]
    with pytest.raises(ValueError, match="pilot_counts"):
        PathTable(table.contributions, table.prefix_pdf, table.path_weight, "mixture", pilot_counts=np.array([3, 3]))
    with pytest.raises(ValueError, match="exact enumeration"):
        pilot_estimate(VarianceFunctional(PathTable(table.contributions, table.prefix_pdf, table.path_weight)))
