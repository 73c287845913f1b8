import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings

from misseries import (
    Balance, Cutoff, ExactProblem, Maximum, OptimalPerTerm, PerTerm, Power, Prefix, SeedPathLevel,
    TabulatedSeries, TabulatedTechnique, alphas_exact,
)
from misseries.testing import assert_unbiased
from misseries.testing.strategies import discrete_problems
from tests.core.problems import counterexample

PER_TERM = [PerTerm(h) for h in (Balance(), Power(2.0), Maximum(), Cutoff(0.25))]


def test_seed_counterexample_is_reproduced_exactly():
    series, techniques, counts = counterexample()
    problem = ExactProblem(series, techniques)
    assert problem.value == pytest.approx(7.7, abs=1e-14)
    seed = problem.moments(SeedPathLevel(), counts)
    assert seed.expectation == pytest.approx(8.061182474790877, abs=1e-12)
    for weighting in PER_TERM + [Prefix(1), Prefix(2), OptimalPerTerm(alphas_exact(problem, counts))]:
        assert problem.moments(weighting, counts).expectation == pytest.approx(7.7, abs=1e-12), weighting.name


@settings(max_examples=80)
@given(discrete_problems())
def test_unbiased_weightings_on_generated_problems(problem):
    exact = ExactProblem(problem.series, problem.techniques)
    weightings = PER_TERM + [Prefix(1), Prefix(2, Power(2.0)), OptimalPerTerm(alphas_exact(exact, problem.counts))]
    for weighting in weightings:
        assert_unbiased(problem.series, problem.techniques, weighting, problem.counts)


@settings(max_examples=40)
@given(discrete_problems(max_techniques=1))
def test_one_technique_is_plain_importance_sampling(problem):
    exact = ExactProblem(problem.series, problem.techniques)
    plain = np.divide(exact.terms, exact.pdfs[0], out=np.zeros_like(exact.terms), where=exact.pdfs[0] > 0).sum(axis=1)
    for weighting in PER_TERM + [SeedPathLevel(), Prefix(1)]:
        estimates = exact.estimates(weighting, problem.counts)[0]
        drawn = exact.path_probs[0] > 0
        np.testing.assert_allclose(estimates[drawn], plain[drawn], rtol=1e-13, atol=1e-300)


@settings(max_examples=60)
@given(discrete_problems(shared_tail=True))
def test_seed_heuristic_is_unbiased_when_the_tails_are_shared(problem):
    assert_unbiased(problem.series, problem.techniques, SeedPathLevel(), problem.counts)


def test_seed_heuristic_is_biased_on_generated_problems():
    def biased(problem):
        result = ExactProblem(problem.series, problem.techniques).moments(SeedPathLevel(), problem.counts)
        return abs(result.bias) > 1e-3 * (1 + abs(result.value))

    search = settings(max_examples=2000, database=None, phases=[Phase.generate],
                      suppress_health_check=list(HealthCheck))
    found = find(discrete_problems(min_techniques=2), biased, settings=search)
    result = ExactProblem(found.series, found.techniques).moments(SeedPathLevel(), found.counts)
    assert result.covered and abs(result.bias) > 1e-3
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(found.series, found.techniques, SeedPathLevel(), found.counts)


@settings(max_examples=40)
@given(discrete_problems())
def test_exact_variance_matches_the_second_moment(problem):
    exact = ExactProblem(problem.series, problem.techniques)
    np.testing.assert_allclose(exact.path_probs.sum(axis=1), 1.0, rtol=1e-12)
    result = exact.moments(PerTerm(Balance()), problem.counts)
    F = exact.estimates(PerTerm(Balance()), problem.counts)
    direct = sum((exact.path_probs[i] * (F[i] - result.technique_means[i]) ** 2).sum() / problem.counts[i]
                 for i in range(len(problem.counts)))
    assert result.variance == pytest.approx(direct, rel=1e-9, abs=1e-12)


@settings(max_examples=40)
@given(discrete_problems(max_depth=1))
def test_optimal_weights_have_the_least_variance_for_one_integral(problem):
    exact = ExactProblem(problem.series, problem.techniques)
    optimal = exact.variance(OptimalPerTerm(alphas_exact(exact, problem.counts)), problem.counts)
    for weighting in PER_TERM:
        assert optimal <= exact.variance(weighting, problem.counts) * (1 + 1e-9) + 1e-12


def test_uncovered_term_is_reported():
    series = TabulatedSeries([[1.0, 2.0]])
    technique = TabulatedTechnique([1.0], [[1.0, 0.0]])
    problem = ExactProblem(series, [technique])
    assert problem.uncovered().tolist() == [2]
    result = problem.moments(PerTerm(Balance()), [1])
    assert not result.covered and result.bias == pytest.approx(-2.0)
    with pytest.raises(AssertionError, match="no weighting is unbiased"):
        assert_unbiased(series, [technique], PerTerm(Balance()), [1])


def test_exact_engine_refuses_what_it_cannot_enumerate():
    from tests.core.problems import fredholm

    series, techniques = fredholm()
    with pytest.raises(ValueError, match="bounded depth"):
        ExactProblem(series, techniques)
    with pytest.raises(ValueError, match="counts"):
        ExactProblem(*counterexample()[:2]).moments(PerTerm(Balance()), [0, 0])
