"""The variance functional against independent exact variances, and its gradient."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from misseries.allocation import (
    PathLevelBalance,
    PathTable,
    PerTermBalance,
    PerTermPower,
    PrefixBalance,
    VarianceFunctional,
)
from tests.core.allocation_cases import (
    DiscreteSeries,
    balance_variance_formula,
    brute_force_variance,
    random_single_integral,
    single_integral_table,
)

seeds = st.integers(0, 2**32 - 1)
counts_strategy = st.lists(st.floats(0.05, 50.0), min_size=4, max_size=4)


@given(seeds, st.integers(1, 4), counts_strategy)
def test_single_integral_matches_corrected_formula(seed, technique_count, counts):
    integrand, pdf = random_single_integral(np.random.default_rng(seed), technique_count, 7)
    counts = np.array(counts[:technique_count])
    functional = VarianceFunctional(single_integral_table(integrand, pdf))
    expected = balance_variance_formula(integrand, pdf, counts)
    assert functional.value(counts) == pytest.approx(expected, rel=1e-10, abs=1e-14)


def test_seed_printed_formula_is_not_the_variance():
    """The seed's eq. (3) multiplies the first integral by n; the exact variance does not."""
    integrand, pdf = random_single_integral(np.random.default_rng(7), 3, 6)
    counts = np.array([1, 2, 1])
    weights = counts[:, None] * pdf / (counts[:, None] * pdf).sum(axis=0)
    exact = brute_force_variance(integrand, pdf, weights, counts)
    functional = VarianceFunctional(single_integral_table(integrand, pdf))
    assert functional.value(counts.astype(float)) == pytest.approx(exact, rel=1e-12)
    mixture = (counts[:, None] * pdf).sum(axis=0)
    printed = 3 * np.sum(integrand**2 / mixture) - sum(
        counts[i] * np.sum(pdf[i] * integrand / mixture) ** 2 for i in range(3)
    )
    assert abs(printed / exact - 1) > 0.5


@pytest.mark.parametrize("weighting", [PerTermPower(2.0), PerTermPower(3.0)])
def test_power_heuristic_matches_brute_force_enumeration(weighting):
    integrand, pdf = random_single_integral(np.random.default_rng(11), 2, 5)
    counts = np.array([2, 1])
    scaled = (counts[:, None] * pdf) ** weighting.exponent
    weights = scaled / scaled.sum(axis=0)
    exact = brute_force_variance(integrand, pdf, weights, counts)
    functional = VarianceFunctional(single_integral_table(integrand, pdf), weighting)
    assert functional.value(counts.astype(float)) == pytest.approx(exact, rel=1e-12)


@given(seeds, st.integers(1, 3), st.integers(1, 3), counts_strategy)
def test_series_per_term_balance_matches_enumeration(seed, technique_count, depth, counts):
    series = DiscreteSeries(np.random.default_rng(seed), technique_count, depth, 2)
    counts = np.array(counts[:technique_count])
    functional = VarianceFunctional(series.table(), PerTermBalance())
    expected = series.per_term_balance_variance(counts)
    assert functional.value(counts) == pytest.approx(expected, rel=1e-10, abs=1e-14)


def test_general_weighting_path_agrees_with_closed_form():
    """A weighting without the scaled-factor form takes the generic path; same numbers."""

    class Opaque:
        name = "opaque balance"

        def weights(self, counts, table):
            return PerTermBalance().weights(counts, table)

    series = DiscreteSeries(np.random.default_rng(5), 3, 3, 2)
    table = series.table()
    counts = np.array([3.0, 0.7, 2.0])
    closed = VarianceFunctional(table, PerTermBalance())
    opaque = VarianceFunctional(table, Opaque())
    assert opaque.value(counts) == pytest.approx(closed.value(counts), rel=1e-12)
    assert opaque.gradient(counts) == pytest.approx(closed.gradient(counts), rel=1e-6, abs=1e-9)


WEIGHTINGS = [PerTermBalance(), PerTermPower(2.0), PathLevelBalance(), PrefixBalance(1), PrefixBalance(2, 2.0)]


@pytest.mark.parametrize("weighting", WEIGHTINGS, ids=repr)
@given(seed=seeds, counts=counts_strategy)
def test_gradient_matches_finite_differences(weighting, seed, counts):
    rng = np.random.default_rng(seed)
    series = DiscreteSeries(rng, 3, 3, 2)
    functional = VarianceFunctional(series.table(), weighting)
    counts = np.array(counts[:3])
    gradient = functional.gradient(counts)
    for k in range(3):
        step = 1e-5 * counts[k]
        up, down = counts.copy(), counts.copy()
        up[k] += step
        down[k] -= step
        central = (functional.value(up) - functional.value(down)) / (2 * step)
        assert gradient[k] == pytest.approx(central, rel=1e-5, abs=1e-7 * np.abs(gradient).max())


def test_gradient_at_zero_count_is_the_one_sided_derivative():
    series = DiscreteSeries(np.random.default_rng(3), 2, 2, 2)
    functional = VarianceFunctional(series.table())
    counts = np.array([1.0, 0.0])
    step = 1e-7
    forward = (functional.value(counts + [0, step]) - functional.value(counts)) / step
    assert functional.gradient(counts)[1] == pytest.approx(forward, rel=1e-5)


def test_uncovered_counts_give_infinite_variance():
    integrand = np.array([1.0, 2.0, 0.0])
    pdf = np.array([[0.5, 0.0, 0.5], [0.2, 0.8, 0.0]])
    functional = VarianceFunctional(single_integral_table(integrand, pdf))
    assert functional.value([1.0, 0.0]) == np.inf
    value, gradient = functional.value_and_gradient([1.0, 0.0])
    assert value == np.inf and np.all(np.isnan(gradient))
    assert np.isfinite(functional.value([1.0, 1e-3]))


def test_groups_sum_independent_variances():
    rng = np.random.default_rng(9)
    first = random_single_integral(rng, 2, 5)
    second = random_single_integral(rng, 2, 4)
    counts = np.array([1.5, 4.0])
    table = PathTable.single_integral(
        np.concatenate([first[0], second[0]]),
        np.concatenate([first[1], second[1]], axis=1),
        np.concatenate([first[1], second[1]], axis=1),
    )
    grouped = VarianceFunctional(table, groups=np.repeat([0, 1], [5, 4]))
    separate = sum(VarianceFunctional(single_integral_table(*part)).value(counts) for part in (first, second))
    assert grouped.value(counts) == pytest.approx(separate, rel=1e-12)


def test_pilot_table_reweights_to_each_technique():
    """A mixture pilot estimates E_i[h] unbiasedly: check the mean of the weights' sums."""
    integrand, pdf = random_single_integral(np.random.default_rng(2), 3, 6)
    rng = np.random.default_rng(20)
    counts = np.array([400, 300, 300])
    draws = np.concatenate([rng.choice(6, size=c, p=pdf[k]) for k, c in enumerate(counts)])
    table = PathTable.from_pilot(integrand[draws, None], pdf[:, draws, None], pdf[:, draws], counts)
    assert table.source == "mixture"
    # E_i[1] = 1: the weights sum to one on average. The stratified sum's standard
    # deviation is sqrt(sum_k M_k Var_k[p_i / q]) / M; 6 sigma bounds a false failure by 2e-9.
    mixture = (counts[:, None] / counts.sum() * pdf).sum(axis=0)
    for i in range(3):
        ratio = pdf[i] / mixture
        spread = sum(c * (pdf[k] @ ratio**2 - (pdf[k] @ ratio) ** 2) for k, c in enumerate(counts))
        sigma = np.sqrt(spread) / counts.sum()
        assert abs(table.path_weight[i].sum() - 1) < 6 * sigma
    single = PathTable.from_pilot(integrand[draws[:400], None], pdf[:, draws[:400], None], pdf[:, draws[:400]], [400, 0, 0])
    assert single.source == "technique" and single.source_technique == 0


@pytest.mark.parametrize(
    "field, change",
    [
        ("contributions", lambda c, p, w: (c[:, :1], p, w)),
        ("path_weight", lambda c, p, w: (c, p, -w)),
        ("prefix_pdf", lambda c, p, w: (c, p * np.nan, w)),
    ],
)
def test_table_rejects_bad_arrays(field, change):
    integrand, pdf = random_single_integral(np.random.default_rng(1), 2, 4)
    contributions, prefix_pdf, weight = integrand[:, None].repeat(2, axis=1), pdf[:, :, None].repeat(2, axis=2), pdf
    with pytest.raises(ValueError, match=field):
        PathTable(*change(contributions, prefix_pdf, weight))


def test_counts_are_checked():
    integrand, pdf = random_single_integral(np.random.default_rng(1), 2, 4)
    functional = VarianceFunctional(single_integral_table(integrand, pdf))
    for bad in ([1.0], [-1.0, 2.0], [0.0, 0.0], [np.nan, 1.0]):
        with pytest.raises(ValueError, match="counts"):
            functional.value(bad)
