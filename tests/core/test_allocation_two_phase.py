"""Two-phase estimation: budget accounting, result table, and the pilot's prediction."""

import numpy as np
import pytest

from misseries.allocation import (
    Budget,
    Costs,
    PathTable,
    VarianceFunctional,
    batch_cost,
    measure_costs,
    pilot_counts,
    two_phase,
)
from tests.core.allocation_cases import PeakSource


class FakeClock:
    """A perf_counter stand-in: each call advances by ``tick``; work advances it by its cost."""

    def __init__(self, tick=0.0):
        self.now = 0.0
        self.tick = tick

    def __call__(self):
        self.now += self.tick
        return self.now


def test_budget_in_samples_is_spent_exactly_pilot_included():
    result = two_phase(PeakSource(), Budget.samples(5000), pilot_size=1000, seed=3)
    assert result.counts.sum() == 4000
    assert result.pilot_source == "pilot from the mixture of all techniques"
    assert result.allocation.kkt_residual < 1e-5
    assert result.measured_variance > 0 and np.isfinite(result.efficiency)
    table = result.table()
    for piece in ("uniform", "peak window", "predicted variance", "measured", "efficiency", "slsqp"):
        assert piece in table
    assert str(result) == table


def test_pilot_from_one_technique_is_said_in_the_result():
    result = two_phase(PeakSource(), Budget.samples(3000), pilot_size=500, pilot=1, seed=3)
    assert result.pilot_source == "pilot from technique 1"


def test_budget_in_seconds_leaves_out_what_the_pilot_spent():
    clock = FakeClock(tick=0.25)
    costs = Costs.given([1e-4, 3e-4], unit="seconds")
    result = two_phase(PeakSource(), Budget.seconds(2.0, clock=clock), pilot_size=400, costs=costs, seed=1)
    # Clock reads: start, pilot start and end, remaining budget before and after solving;
    # the counts are set at the fifth, four ticks after the start.
    spent = float(np.dot(result.counts, costs.per_sample))
    remaining = 2.0 - 4 * 0.25
    assert remaining - 3e-4 < spent <= remaining + 1e-12


def test_measured_costs_are_seconds_per_sample():
    clock = FakeClock()
    true_cost = [2e-6, 5e-5, 1e-3]

    def run_samples(technique, count):
        clock.now += count * true_cost[technique]

    costs = measure_costs(run_samples, 3, min_seconds=0.01, repeats=3, clock=clock)
    assert costs.source == "measured" and costs.unit == "seconds"
    assert costs.per_sample == pytest.approx(true_cost, rel=1e-9)
    assert np.all(costs.spread < 1e-6)


def test_budget_and_pilot_input_is_checked():
    source = PeakSource()
    with pytest.raises(ValueError, match="unit"):
        Budget(10.0, "hours")
    with pytest.raises(ValueError, match="amount"):
        Budget.samples(0)
    with pytest.raises(ValueError, match="pilot"):
        pilot_counts(2, 100, pilot=5)
    with pytest.raises(ValueError, match="pilot_size"):
        pilot_counts(3, 2)
    with pytest.raises(ValueError, match="budget"):
        two_phase(source, Budget.samples(900), pilot_size=1000)
    with pytest.raises(ValueError, match="costs"):
        two_phase(source, Budget(100.0, "cost units"), pilot_size=10)
    with pytest.raises(ValueError, match="per_sample"):
        Costs.given([1.0, -1.0])


def test_prediction_is_within_15_percent_of_repeated_main_runs():
    """The mixture pilot's V(N) at the allocated N against the variance of 8000 main runs.

    Pilot size needed: over 300 pilots (other seeds) the prediction divided by the true
    variance had standard deviation 0.036 with 1000 paths (99.8 % within 10 %) and 0.024
    with 2000. This test uses 8000 paths (0.011) and 8000 main runs (relative standard
    deviation of their sample variance sqrt(2 / 7999) = 0.016): 15 % is 7.6 combined
    standard deviations, a false-failure probability below 1e-12.
    """
    source = PeakSource()
    result = two_phase(source, Budget.samples(9000), pilot_size=8000, seed=12)
    estimates, _ = source.estimates(result.counts, np.random.default_rng(99), 8000)
    measured = estimates.var(ddof=1)
    assert result.predicted_variance == pytest.approx(measured, rel=0.15)
    # Unbiased: the mean of the runs is within 6 standard errors of the exact value.
    assert abs(estimates.mean() - source.exact_value()) < 6 * np.sqrt(measured / 8000)


def test_prediction_test_can_fail_on_a_wrong_functional():
    """The same check rejects the seed's printed formula (the factor n on the first integral)."""
    source = PeakSource()
    table = source.pilot(pilot_counts(2, 8000), np.random.SeedSequence(12))
    counts = np.array([300, 700])
    right = VarianceFunctional(table).value(counts.astype(float))
    mixture = counts @ table.prefix_pdf[:, :, 0]
    first_integral = np.sum(table.contributions[:, 0] ** 2 / mixture * _mixture_weight(table))
    printed = right + (2 - 1) * first_integral
    estimates, _ = source.estimates(counts, np.random.default_rng(7), 8000)
    measured = estimates.var(ddof=1)
    assert right == pytest.approx(measured, rel=0.15)
    assert printed > 1.5 * measured


def _mixture_weight(table: PathTable) -> np.ndarray:
    """``1 / (M q(z_m))`` of a mixture pilot: the quadrature weight of a plain integral."""
    return table.path_weight[0] / table.prefix_pdf[0, :, 0]


def test_batch_cost_is_the_cost_in_the_main_runs_batches():
    """Times ``a + c m`` exactly: the fit gives ``c + a / batch_size`` (eq. (A.10))."""
    sizes = np.array([64, 128, 256, 512, 1024, 1024])
    fixed, per_sample = 2e-5, 3e-7
    assert batch_cost(sizes, fixed + per_sample * sizes, 4096) == pytest.approx(per_sample + fixed / 4096, rel=1e-9)
    assert batch_cost([512], [1e-3], 4096) == pytest.approx(1e-3 / 512)  # one size: the plain ratio
    with pytest.raises(ValueError, match="sizes"):
        batch_cost([64, 0], [1e-4, 1e-4], 1024)
    with pytest.raises(ValueError, match="seconds"):
        batch_cost([64, 128], [0.0, 0.0], 1024)


def test_batch_cost_scatters_less_than_the_slope_of_the_last_two_sizes():
    """With 5 % relative noise per batch, the fit over all batches against ``(t_m - t_(m/2)) / (m / 2)``.

    Over 4000 simulated timings the slope's relative standard deviation is 1.7 times the
    noise and the fit's 0.5 times, with a bias of -0.4 % (the fit divides by noisy times).
    The check asks for a factor 1.5 and a bias under 1 %. Sampling error is under 3 % on
    each standard deviation and 0.04 % on the mean, so both margins are more than 15
    standard errors wide: a false failure below 1e-12 (the seed is fixed as well).
    """
    rng = np.random.default_rng(8)
    sizes = np.array([64, 128, 256, 512, 1024, 2048, 2048])
    fixed, per_sample = 2e-5, 1e-6
    truth = per_sample + fixed / 2048
    fits, slopes = [], []
    for _ in range(4000):
        seconds = (fixed + per_sample * sizes) * (1 + 0.05 * rng.standard_normal(sizes.size))
        fits.append(batch_cost(sizes, seconds, 2048))
        slopes.append((0.5 * (seconds[-1] + seconds[-2]) - seconds[-3]) / 1024)
    assert abs(np.mean(fits) / truth - 1) < 0.01
    assert np.std(slopes) > 1.5 * np.std(fits)
