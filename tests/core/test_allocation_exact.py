"""The variance functional on the core's generated problems equals the exact engine's variance."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from misseries.allocation import AllocationProblem, VarianceFunctional, solve
from misseries.allocation.core import CoreWeighting, allocation_weighting, exact_table
from misseries.exact import ExactProblem
from misseries.heuristics import Balance, Cutoff, Maximum, PerTerm, Power, Prefix, SeedPathLevel
from misseries.testing.strategies import discrete_problems

CLOSED_FORM = [
    PerTerm(Balance()),
    PerTerm(Power(2.0)),
    SeedPathLevel(),
    Prefix(1, Balance()),
    Prefix(2, Power(2.0)),
]
NUMERIC = [PerTerm(Maximum()), PerTerm(Cutoff(0.3)), PerTerm(Power(0.5))]
real_counts = st.lists(st.floats(0.1, 20.0), min_size=4, max_size=4)


@pytest.mark.parametrize("weighting", CLOSED_FORM + NUMERIC, ids=lambda w: w.name)
@given(problem=discrete_problems(), counts=real_counts)
def test_functional_equals_the_exact_engine_for_any_counts(weighting, problem, counts):
    exact = ExactProblem(problem.series, problem.techniques)
    counts = np.array(counts[: len(problem.techniques)])
    expected = exact.variance(weighting, counts)
    functional = VarianceFunctional(exact_table(exact), allocation_weighting(weighting))
    assert functional.value(counts) == pytest.approx(expected, rel=1e-10, abs=1e-12 * max(1.0, exact.value**2))


@pytest.mark.parametrize("weighting", CLOSED_FORM, ids=lambda w: w.name)
@given(problem=discrete_problems(min_techniques=2), counts=real_counts)
def test_closed_form_weights_equal_the_core_weights(weighting, problem, counts):
    """One home for each heuristic: the closed forms reproduce the core's own weights."""
    exact = ExactProblem(problem.series, problem.techniques)
    table = exact_table(exact)
    counts = np.array(counts[: len(problem.techniques)])
    closed = allocation_weighting(weighting)
    core = CoreWeighting(weighting)
    assert not isinstance(closed, CoreWeighting)
    relevant = (table.contributions != 0)[None] & (table.prefix_pdf > 0)
    np.testing.assert_allclose(
        np.where(relevant, closed.weights(counts, table), 0.0),
        np.where(relevant, core.weights(counts, table), 0.0),
        rtol=1e-12,
        atol=1e-14,
    )


@pytest.mark.parametrize("weighting", CLOSED_FORM, ids=lambda w: w.name)
@given(problem=discrete_problems(min_techniques=2), counts=real_counts)
def test_gradient_matches_finite_differences_on_generated_problems(weighting, problem, counts):
    exact = ExactProblem(problem.series, problem.techniques)
    counts = np.array(counts[: len(problem.techniques)])
    functional = VarianceFunctional(exact_table(exact), allocation_weighting(weighting))
    gradient = functional.gradient(counts)
    scale = max(np.abs(gradient).max(), 1e-12 * max(1.0, exact.value**2))
    for k in range(len(counts)):
        step = 1e-5 * counts[k]
        up, down = counts.copy(), counts.copy()
        up[k] += step
        down[k] -= step
        central = (functional.value(up) - functional.value(down)) / (2 * step)
        assert gradient[k] == pytest.approx(central, rel=1e-5, abs=1e-6 * scale)


@settings(max_examples=30)
@given(problem=discrete_problems(min_techniques=2, max_techniques=3), costs=st.lists(st.floats(0.2, 5.0), min_size=3, max_size=3))
def test_allocation_on_generated_problems_beats_the_grid(problem, costs):
    exact = ExactProblem(problem.series, problem.techniques)
    n = len(problem.techniques)
    functional = VarianceFunctional(exact_table(exact), allocation_weighting(PerTerm(Balance())))
    budget_problem = AllocationProblem(functional, costs[:n], 100.0, minimum_share=0.01)
    grid = solve(budget_problem, "grid", grid_resolution=200 if n == 2 else 60)
    for method in ("projected-gradient", "slsqp", "mma", "ccsa"):
        found = solve(budget_problem, method)
        assert found.variance <= grid.variance * (1 + 1e-9) + 1e-15, method
        assert found.kkt_residual < 1e-5, method
        assert exact.variance(PerTerm(Balance()), found.counts) == pytest.approx(found.variance, rel=1e-10, abs=1e-15)
