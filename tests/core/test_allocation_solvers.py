"""Solvers of the budget problem: KKT at the optimum, never worse than a grid, rounding."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from misseries.allocation import (
    METHODS,
    AllocationProblem,
    PerTermPower,
    PathTable,
    SummedVariance,
    VarianceFunctional,
    grid_shares,
    kkt_residual,
    project_to_simplex,
    round_counts,
    solve,
)
from tests.core.allocation_cases import DiscreteSeries, random_single_integral, single_integral_table

ITERATIVE = [method for method in METHODS if method != "grid"]
seeds = st.integers(0, 2**32 - 1)


def random_problem(seed, technique_count, series, minimum_share):
    rng = np.random.default_rng(seed)
    if series:
        table = DiscreteSeries(rng, technique_count, 2, 2).table()
    else:
        table = single_integral_table(*random_single_integral(rng, technique_count, 8))
    costs = rng.uniform(0.2, 5.0, technique_count)
    return AllocationProblem(VarianceFunctional(table), costs, 1000.0, minimum_share)


@pytest.mark.parametrize("method", ITERATIVE)
@settings(max_examples=40)
@given(seed=seeds, technique_count=st.integers(2, 3), series=st.booleans(), floor=st.sampled_from([0.0, 0.05]))
def test_optimum_satisfies_kkt_and_beats_the_grid(method, seed, technique_count, series, floor):
    problem = random_problem(seed, technique_count, series, floor)
    grid = solve(problem, "grid", grid_resolution=200 if technique_count == 2 else 60)
    found = solve(problem, method)
    assert found.kkt_residual < 1e-5
    assert found.variance <= grid.variance * (1 + 1e-9)
    assert found.shares.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(found.shares >= floor - 1e-15)
    spent = np.dot(found.counts, problem.costs)
    assert spent == pytest.approx(problem.budget, rel=1e-12)


def test_separable_problem_has_the_square_root_optimum():
    """Disjoint supports make V = a_1 / N_1 + a_2 / N_2, optimal shares proportional to sqrt(a_i c_i)."""
    integrand = np.array([1.0, 3.0, 2.0, 0.5])
    pdf = np.array([[0.3, 0.7, 0.0, 0.0], [0.0, 0.0, 0.6, 0.4]])
    costs = np.array([1.0, 7.0])
    parts = [np.sum(integrand[s] ** 2 / pdf[i, s]) - np.sum(integrand[s]) ** 2 for i, s in enumerate([slice(0, 2), slice(2, 4)])]
    expected = np.sqrt(np.array(parts) * costs)
    expected /= expected.sum()
    problem = AllocationProblem(VarianceFunctional(single_integral_table(integrand, pdf)), costs, 10.0)
    for method in ITERATIVE:
        assert solve(problem, method).shares == pytest.approx(expected, abs=1e-6), method


def test_a_useless_expensive_technique_gets_nothing():
    integrand, pdf = random_single_integral(np.random.default_rng(4), 1, 6)
    pdf = np.vstack([pdf, pdf])  # the same density, ten times the cost
    problem = AllocationProblem(VarianceFunctional(single_integral_table(integrand, pdf)), [1.0, 10.0], 5.0)
    for method in ITERATIVE:
        shares = solve(problem, method).shares
        assert shares[1] < 1e-9, method
    floored = AllocationProblem(problem.model, problem.costs, problem.budget, minimum_share=0.1)
    for method in ITERATIVE:
        assert solve(floored, method).shares == pytest.approx([0.9, 0.1], abs=1e-9), method


def test_power_heuristic_allocation_beats_the_grid():
    series = DiscreteSeries(np.random.default_rng(8), 3, 3, 2)
    problem = AllocationProblem(VarianceFunctional(series.table(), PerTermPower(2.0)), [1.0, 2.0, 0.5], 100.0)
    grid = solve(problem, "grid", grid_resolution=60)
    for method in ITERATIVE:
        found = solve(problem, method)
        assert found.kkt_residual < 1e-5 and found.variance <= grid.variance * (1 + 1e-9), method


class VanishingVariance:
    """``V = max(0, 0.5 - n_1)^2``: it reaches exactly 0, gradient and all, inside the simplex.

    A series that one technique samples with zero variance does this up to rounding: the
    generated problems of ``tests/core/test_allocation_exact.py`` met one whose variance was
    1e-33 at the start and exactly 0 after a step, in some runs of the suite and not others.
    """

    technique_count = 3

    def value_and_gradient(self, counts):
        gap = max(0.0, 0.5 - counts[0])
        return gap**2, np.array([-2.0 * gap, 0.0, 0.0])


@pytest.mark.parametrize("method", ITERATIVE)
def test_a_variance_that_vanishes_is_a_stationary_point(method):
    found = solve(AllocationProblem(VanishingVariance(), np.ones(3), 1.0, minimum_share=0.01), method)
    assert found.variance == 0.0
    assert found.counts[0] >= 0.5


def test_kkt_residual_detects_a_non_optimum():
    integrand = np.array([1.0, 3.0, 2.0, 0.5])
    pdf = np.array([[0.3, 0.6, 0.1, 0.0], [0.0, 0.1, 0.5, 0.4]])
    problem = AllocationProblem(VarianceFunctional(single_integral_table(integrand, pdf)), [1.0, 2.0], 10.0)
    optimum = solve(problem, "slsqp")
    assert np.all(optimum.shares > 0.05)
    assert kkt_residual(problem, optimum.shares) < 1e-6
    assert kkt_residual(problem, optimum.shares + [0.02, -0.02]) > 1e-3


@given(st.lists(st.floats(-3, 3), min_size=1, max_size=6), st.sampled_from([0.0, 0.1]))
def test_projection_is_the_nearest_feasible_point(point, floor):
    point = np.array(point)
    floor = min(floor, 1.0 / len(point))
    projected = project_to_simplex(point, floor)
    assert projected.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(projected >= floor - 1e-15)
    # No lattice point of the feasible set is closer than the projection.
    lattice = grid_shares(len(point), 12 if len(point) <= 4 else 5, floor)
    nearest = np.min(np.sum((lattice - point) ** 2, axis=1))
    assert np.sum((projected - point) ** 2) <= nearest + 1e-12
    assert project_to_simplex(projected, floor) == pytest.approx(projected, abs=1e-12)


@given(st.lists(st.floats(0, 1e4), min_size=1, max_size=5), st.integers(1, 10**5))
def test_rounding_with_unit_costs_spends_the_budget_exactly(counts, budget):
    counts = np.array(counts)
    if counts.sum() == 0:
        counts[0] = 1.0
    real = counts / counts.sum() * budget
    rounded = round_counts(real, np.ones(len(counts)), budget)
    assert rounded.sum() == budget
    assert np.all(np.abs(rounded - real) < 1.0 + 1e-9)
    assert np.all(rounded[real == 0] == 0)


@given(st.lists(st.tuples(st.floats(0.01, 1.0), st.floats(0.1, 10.0)), min_size=1, max_size=5), st.floats(10, 1e4))
def test_rounding_keeps_within_the_budget_and_wastes_less_than_one_sample(shares_costs, budget):
    shares = np.array([s for s, _ in shares_costs])
    costs = np.array([c for _, c in shares_costs])
    real = shares / shares.sum() * budget / costs
    rounded = round_counts(real, costs, budget)
    spent = float(np.dot(rounded, costs))
    assert spent <= budget * (1 + 1e-9)
    assert budget - spent < costs.min() + 1e-9 * budget
    assert np.all(rounded >= np.floor(real + 1e-9))


def test_bad_problems_are_rejected():
    model = VarianceFunctional(PathTable.single_integral([1.0, 2.0], [[0.5, 0.5], [0.1, 0.9]], [[0.5, 0.5], [0.1, 0.9]]))
    with pytest.raises(ValueError, match="costs"):
        AllocationProblem(model, [1.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="budget"):
        AllocationProblem(model, [1.0, 1.0], -1.0)
    with pytest.raises(ValueError, match="minimum_share"):
        AllocationProblem(model, [1.0, 1.0], 1.0, minimum_share=0.6)
    with pytest.raises(ValueError, match="method"):
        solve(AllocationProblem(model, [1.0, 1.0], 1.0), "newton")
    with pytest.raises(ValueError, match="budget"):
        round_counts([1.0, 1.0], [1.0, 1.0], 1.0, minimum=[1, 1])


def test_summed_variance_shares_a_count_between_independent_estimates():
    """Two 'pixels' with their own count of technique A and one shared count of technique B."""
    rng = np.random.default_rng(12)
    pixels = [single_integral_table(*random_single_integral(rng, 2, 6)) for _ in range(2)]
    models = [VarianceFunctional(table) for table in pixels]
    summed = SummedVariance(models, [[0, 2], [1, 2]])
    counts = np.array([3.0, 5.0, 2.0])
    value, gradient = summed.value_and_gradient(counts)
    assert value == pytest.approx(models[0].value([3.0, 2.0]) + models[1].value([5.0, 2.0]), rel=1e-12)
    for k in range(3):
        step = 1e-5 * counts[k]
        up, down = counts.copy(), counts.copy()
        up[k] += step
        down[k] -= step
        assert gradient[k] == pytest.approx((summed.value(up) - summed.value(down)) / (2 * step), rel=1e-5)
    problem = AllocationProblem(summed, [1.0, 1.0, 3.0], 50.0)
    grid = solve(problem, "grid", grid_resolution=60)
    for method in ITERATIVE:
        found = solve(problem, method)
        assert found.kkt_residual < 1e-5 and found.variance <= grid.variance * (1 + 1e-9), method
    with pytest.raises(ValueError, match="variables"):
        SummedVariance(models, [[0, 1]])
