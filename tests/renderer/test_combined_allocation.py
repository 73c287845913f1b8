"""Per-pixel allocation (misseries.allocation.pixels): KKT, grid, generic solvers, rounding."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from misseries.allocation import AllocationProblem, kkt_residual, solve
from misseries.allocation.pixels import (
    PixelAllocation,
    PixelVarianceModel,
    round_pixel_counts,
    solve_pixels,
    _water_fill,
    water_fill,
)

seeds = st.integers(0, 2**32 - 1)


def random_model(seed, pixels, zeros=False, exclusive=False, floor=False, splats=False, setup=False):
    rng = np.random.default_rng(seed)
    a = rng.lognormal(0.0, 1.5, pixels)
    b = rng.lognormal(0.0, 1.5, pixels)
    if zeros:
        a[rng.random(pixels) < 0.3] = 0.0
        b[(rng.random(pixels) < 0.3) & (a > 0)] = 0.0
    q = rng.uniform(0.1, 2.0, pixels)
    costs = rng.uniform(0.1, 3.0, 2)
    d = None
    if exclusive:  # BDPT's specular class at about half the pixels, some of them without a shared part
        d = rng.lognormal(0.0, 1.5, pixels) * (rng.random(pixels) < 0.5)
    f = rng.lognormal(-2.0, 1.5, pixels) if floor else None  # the iteration's fixed part
    # BDPT's splats: up to all of a pixel's per-sample variance falls with the mean count
    g = rng.uniform(0.0, 1.0, pixels) / np.where(a > 0, a, 1.0) if splats else None
    a2 = e = g2 = None
    if setup:  # BDPT's direct class against the first shot: at most pixels, the first shot missing at some
        a2 = rng.lognormal(0.0, 1.5, pixels) * (rng.random(pixels) < 0.8)
        e = rng.lognormal(0.0, 1.5, pixels) * (rng.random(pixels) < 0.8)
        g2 = rng.uniform(0.0, 1.0, pixels) / np.where(a2 > 0, a2, 1.0) if splats else None
    return PixelVarianceModel(a, b, q, d, f, g, a2, e, g2), costs


def problem_of(model, costs, budget):
    return AllocationProblem(model, np.append(np.full(model.pixel_count, costs[0]), costs[1]), budget)


@settings(max_examples=40)
@given(seed=seeds, pixels=st.integers(1, 40), zeros=st.booleans(), exclusive=st.booleans(), floor=st.booleans(),
       splats=st.booleans(), setup=st.booleans())
def test_exact_solution_satisfies_kkt_and_spends_the_budget(seed, pixels, zeros, exclusive, floor, splats, setup):
    model, costs = random_model(seed, pixels, zeros, exclusive, floor, splats, setup)
    budget = 100.0
    found = solve_pixels(model, costs[0], costs[1], budget)
    spent = costs[0] * found.sampler_counts.sum() + costs[1] * found.iterations
    assert spent == pytest.approx(budget, rel=1e-9)
    assert np.all(found.sampler_counts >= 0) and found.iterations >= 0
    problem = problem_of(model, costs, budget)
    shares = problem.costs * found.counts / budget
    assert kkt_residual(problem, shares, active_tolerance=1e-6) < 1e-4


@settings(max_examples=30)
@given(seed=seeds, pixels=st.integers(1, 2), splats=st.booleans())
def test_no_worse_than_a_grid_over_the_simplex(seed, pixels, splats):
    model, costs = random_model(seed, pixels, splats=splats)
    budget = 10.0
    found = solve_pixels(model, costs[0], costs[1], budget)
    grid = solve(problem_of(model, costs, budget), "grid", grid_resolution=400 if pixels == 1 else 120)
    assert found.variance <= grid.variance * (1 + 1e-9)


VARIANTS = [(False, False, False, False), (True, False, False, False), (True, True, False, False),
            (True, True, True, False), (False, False, False, True), (True, True, True, True)]
VARIANT_IDS = ["shared", "with-exclusive", "with-floor", "with-splats", "with-setup", "with-all"]


@pytest.mark.parametrize("exclusive, floor, splats, setup", VARIANTS, ids=VARIANT_IDS)
@pytest.mark.parametrize("method", ["projected-gradient", "slsqp", "mma"])
def test_generic_solvers_agree_with_the_exact_one(method, exclusive, floor, splats, setup):
    model, costs = random_model(7, 12, exclusive=exclusive, floor=floor, splats=splats, setup=setup)
    budget = 50.0
    exact = solve_pixels(model, costs[0], costs[1], budget)
    generic = solve(problem_of(model, costs, budget), method, max_evaluations=20000)
    assert generic.variance >= exact.variance * (1 - 1e-9)
    assert generic.variance == pytest.approx(exact.variance, rel=1e-4)


@settings(max_examples=40)
@given(seed=seeds, pixels=st.integers(1, 40), floor=st.booleans(), splats=st.booleans(), setup=st.booleans(),
       start=st.floats(-6.0, 6.0))
def test_a_warm_start_finds_the_counts_a_cold_one_does(seed, pixels, floor, splats, setup, start):
    """The search over M starts each KKT solve from the last multiplier: any start gives the same counts.

    ``start`` puts the warm start up to six orders of magnitude off the multiplier, either side,
    so the bracket has to widen before the Newton steps begin.
    """
    model, costs = random_model(seed, pixels, exclusive=True, floor=floor, splats=splats, setup=setup)
    budget = 100.0
    cold, multiplier = _water_fill(model, 3.0, budget, costs[0], 0.0)
    warm, _ = _water_fill(model, 3.0, budget, costs[0], multiplier * 10.0**start)
    np.testing.assert_allclose(warm, cold, rtol=1e-9, atol=1e-12 * budget)


def test_water_filling_has_the_closed_form_without_an_iteration():
    """With M = 0 the optimum is n_p proportional to sqrt(q_p / a_p) (Lagrange)."""
    a = np.array([1.0, 4.0, 0.25])
    q = np.array([1.0, 1.0, 2.0])
    model = PixelVarianceModel(a, np.zeros(3), q)
    n = water_fill(model, 0.0, 30.0, 2.0)
    expected = np.sqrt(q / a) / np.sqrt(q / a).sum() * 15.0
    np.testing.assert_allclose(n, expected, rtol=1e-12)


def test_pixels_the_iteration_serves_well_get_no_samples():
    """A pixel where the iteration is far more precise gets n_p = 0 (below its breakpoint)."""
    model = PixelVarianceModel([1.0, 1.0], [1e-6, 1e3])
    found = solve_pixels(model, 1.0, 1.0, 100.0)
    assert found.sampler_counts[1] == 0.0
    assert found.sampler_counts[0] > 0 and found.iterations > 0


@pytest.mark.parametrize("exclusive, floor, splats, setup", VARIANTS, ids=VARIANT_IDS)
def test_gradient_matches_finite_differences(exclusive, floor, splats, setup):
    model, _ = random_model(3, 6, exclusive=exclusive, floor=floor, splats=splats, setup=setup)
    counts = np.random.default_rng(1).uniform(0.5, 3.0, 7)
    value, gradient = model.value_and_gradient(counts)
    step = 1e-6
    for i in range(7):
        e = np.zeros(7)
        e[i] = step
        numeric = (model.value(counts + e) - model.value(counts - e)) / (2 * step)
        # central differences lose about eps * V / step of absolute precision
        assert gradient[i] == pytest.approx(numeric, rel=1e-5, abs=1e-9 * value / step)


def test_a_setup_part_is_no_gain_of_the_iterations():
    """A part whose other estimate is fixed for the run lowers the pixel's variance at any ``M``, the same at each.

    Counted with the iterated part instead (as a floor of the iteration), its whole gain would
    appear only with iterations, and the search would buy iterations for it.
    """
    setup = PixelVarianceModel([1.0], [0.5], setup_precision_sampler=[1.0], setup_precision=[4.0])
    plain = PixelVarianceModel([1.0], [0.5])
    for iterations in (0.0, 1.0, 10.0):
        counts = np.array([3.0, iterations])
        assert setup.value(counts) - plain.value(counts) == pytest.approx(1.0 / (3.0 + 4.0), rel=1e-12)
    gradient = setup.value_and_gradient([3.0, 1.0])[1] - plain.value_and_gradient([3.0, 1.0])[1]
    assert gradient == pytest.approx([-1.0 / 49.0, 0.0], abs=1e-15)


def test_exclusive_variance_gets_a_pixel_samples_the_iteration_cannot_replace():
    """A pixel whose error is the sampler's own part (a caustic) gets samples however good the iteration is.

    Without the exclusive term the pixel gets none (the iteration is far more precise at its
    shared part); with it, its count is where its marginal gain matches the others'.
    """
    a, b, q = [1.0, 1.0], [1e-6, 1e3], [1.0, 1.0]
    blind = solve_pixels(PixelVarianceModel(a, b, q), 1.0, 1.0, 100.0)
    seeing = solve_pixels(PixelVarianceModel(a, b, q, [0.0, 4.0]), 1.0, 1.0, 100.0)
    assert blind.sampler_counts[1] == 0.0
    assert seeing.sampler_counts[1] > 1.0
    n, m = seeing.sampler_counts, seeing.iterations
    marginal = [1.0 / (n[0] + m * 1e-6) ** 2, 4.0 / n[1] ** 2 + 1.0 / (n[1] + m * 1e3) ** 2]
    assert marginal[0] == pytest.approx(marginal[1], rel=1e-6)


def test_an_iteration_floor_caps_what_iterations_can_do():
    """With a floor ``f`` the iteration alone never gets a pixel below ``f``: the sampler takes over."""
    model = PixelVarianceModel([1.0], [10.0], iteration_floor=[0.05])
    assert model.pixel_variances([0.0, 1e9])[0] == pytest.approx(0.05, rel=1e-6)
    free = solve_pixels(PixelVarianceModel([1.0], [10.0]), 1.0, 1.0, 100.0)
    floored = solve_pixels(model, 1.0, 1.0, 100.0)
    assert free.sampler_counts[0] == 0.0
    assert floored.sampler_counts[0] > 1.0 and floored.variance < 0.05


def test_global_variance_falls_with_the_mean_count():
    """(C.1a): a pixel's precision is ``1 / ((1 / a - g) / n_p + g / n_mean)``, and the plan sees it.

    Two pixels alike but for their share of global variance: the one whose variance is
    mostly splats gains less from its own samples, since the other pixel's samples serve it
    too, and gets fewer samples.
    """
    model = PixelVarianceModel([1.0, 1.0], [0.0, 0.0], sampler_global_variance=[0.0, 0.8])
    assert model.sampler_precision([2.0, 6.0]).tolist() == pytest.approx([2.0, 1.0 / (0.2 / 6.0 + 0.8 / 4.0)])
    assert model.value([2.0, 6.0, 0.0]) == pytest.approx(0.5 + 0.2 / 6.0 + 0.8 / 4.0)
    found = solve_pixels(model, 1.0, 1.0, 10.0)
    n = found.sampler_counts
    assert n[1] < n[0]
    # at a fixed total the splat pixel's part is 0.2 / n_1 + 0.8 / 5: its optimum is sqrt(0.2) : 1
    assert n[1] / n[0] == pytest.approx(np.sqrt(0.2), rel=1e-9)
    assert found.variance == pytest.approx(model.value(found.counts))


def test_gradient_without_any_sample_is_the_one_sided_derivative():
    """At ``n = 0`` a pixel's first sample is the mean count's only one: ``dA_p / dn_p = 1 / (1 / c_p + g_p P)``."""
    model, _ = random_model(5, 4, splats=True)
    counts = np.append(np.zeros(4), 2.0)
    value, gradient = model.value_and_gradient(counts)
    step = 1e-7
    for i in range(4):
        e = np.zeros(5)
        e[i] = step
        numeric = (model.value(counts + e) - value) / step
        assert gradient[i] == pytest.approx(numeric, rel=1e-4)


def test_global_variance_must_fit_in_the_whole():
    with pytest.raises(ValueError, match="sampler_global_variance"):
        PixelVarianceModel([2.0], [1.0], sampler_global_variance=[0.6])


def test_uncovered_pixels_leave_the_objective_and_unreached_ones_make_it_infinite():
    model = PixelVarianceModel([0.0, 1.0], [0.0, 0.0])
    assert model.value([0.0, 2.0, 0.0]) == pytest.approx(0.5)
    assert model.value([1.0, 0.0, 5.0]) == np.inf
    assert not np.all(np.isfinite(model.value_and_gradient([1.0, 0.0, 5.0])[1]))


@settings(max_examples=40)
@given(seed=seeds, pixels=st.integers(1, 50))
def test_rounding_keeps_the_budget(seed, pixels):
    model, costs = random_model(seed, pixels)
    budget = float(np.random.default_rng(seed).uniform(5.0, 200.0))
    found = solve_pixels(model, costs[0], costs[1], budget)
    n, m = round_pixel_counts(found, costs[0], costs[1], budget)
    assert n.dtype.kind == "i" and np.all(n >= 0) and m >= 0
    spent = costs[0] * n.sum() + costs[1] * m
    assert spent <= budget * (1 + 1e-12)
    assert spent > budget - costs[0] - costs[1]
    assert np.all(np.abs(n - found.sampler_counts) < 1.0 + 1e-9)


def test_rounding_of_an_exact_integer_allocation_is_the_identity():
    allocation = PixelAllocation(np.array([2.0, 0.0, 3.0]), 4.0, 1.0)
    n, m = round_pixel_counts(allocation, 1.0, 2.0, 13.0)
    assert n.tolist() == [2, 0, 3] and m == 4


@pytest.mark.parametrize("kwargs, field", [
    (dict(precision_sampler=[1.0, -1.0], precision_iteration=[1.0, 1.0]), "precision_sampler"),
    (dict(precision_sampler=[1.0, 1.0], precision_iteration=[1.0]), "precision_iteration"),
    (dict(precision_sampler=[1.0], precision_iteration=[1.0], importance=[np.nan]), "importance"),
])
def test_bad_input_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PixelVarianceModel(**kwargs)


def test_bad_costs_and_an_empty_model_are_refused():
    model = PixelVarianceModel([1.0], [1.0])
    with pytest.raises(ValueError, match="cost_iteration"):
        solve_pixels(model, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="no pixel"):
        solve_pixels(PixelVarianceModel([0.0], [0.0]), 1.0, 1.0, 1.0)
