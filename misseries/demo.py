"""The worked examples behind ``python -m misseries`` and ``examples/``: read them as tutorials.

:func:`seed_bias_table` puts the seed-bias counterexample (docs/bias.md) through the exact
engine with every weighting; :func:`fredholm_table` estimates a Fredholm equation with a known
solution with every weighting and with each technique alone.
"""

from __future__ import annotations

import math
import time

import numpy as np

from misseries.exact import ExactProblem
from misseries.estimator import MultiSampleEstimator
from misseries.heuristics import Balance, Cutoff, Maximum, OptimalPerTerm, PerTerm, Power, Prefix, SeedPathLevel
from misseries.optimal import alphas_exact, alphas_from_pilot
from misseries.problems import fredholm_problem, seed_counterexample


def weightings(optimal_alphas=None) -> list:
    """Every weighting of the library, the optimal one when its ``alphas`` are given."""
    out = [PerTerm(Balance()), PerTerm(Power(2.0)), PerTerm(Maximum()), PerTerm(Cutoff(0.1)),
           SeedPathLevel(), Prefix(1), Prefix(2)]
    if optimal_alphas is not None:
        out.append(OptimalPerTerm(optimal_alphas))
    return out


def seed_bias_table() -> tuple[str, float]:
    """The exact expectation, bias and variance of every weighting on the counterexample.

    Returns the printed table and the seed heuristic's exact expectation.
    """
    series, techniques, counts = seed_counterexample()
    problem = ExactProblem(series, techniques)
    lines = [f"seed-bias counterexample (exact enumeration, I = {problem.value:g}, N = {counts.astype(int).tolist()})",
             f"{'weighting':28s} {'E<I>':>12s} {'bias':>12s} {'Var<I>':>12s}"]
    seed_expectation = math.nan
    for weighting in weightings(alphas_exact(problem, counts)):
        result = problem.moments(weighting, counts)
        lines.append(f"{weighting.name:28s} {result.expectation:12.6f} {result.bias:12.2e} {result.variance:12.6f}")
        if isinstance(weighting, SeedPathLevel):
            seed_expectation = result.expectation
    return "\n".join(lines), seed_expectation


def fredholm_table(paths: int = 200_000, seed: int = 1, fast: bool = False) -> str:
    """Value, standard error, error, time and efficiency of every weighting on the Fredholm problem.

    ``paths`` per technique. ``fast=False`` runs every weighting on the general (cached) path,
    so that the times compare like with like and no kernel is compiled for the table.
    """
    series, techniques = fredholm_problem()
    counts = [paths, paths]
    alphas = alphas_from_pilot(series, techniques, counts, 20_000, np.random.default_rng(seed + 1000))
    rows = []
    for name, chosen, config in (
        [("technique 0 alone (uniform)", [techniques[0]], PerTerm(Balance())),
         ("technique 1 alone (shaped)", [techniques[1]], PerTerm(Balance()))]
        + [(w.name, techniques, w) for w in weightings(alphas)]
    ):
        n = [2 * paths] if len(chosen) == 1 else counts
        start = time.perf_counter()
        estimate = MultiSampleEstimator(series, chosen, config, n, fast=fast).run(seed)
        seconds = time.perf_counter() - start
        error = estimate.value - series.exact_value
        efficiency = 1.0 / (estimate.variance * seconds)
        rows.append(f"{name:28s} {str(estimate):>14s} {estimate.standard_error:10.2e} {error:+10.2e} "
                    f"{error / estimate.standard_error:+7.1f} {seconds:8.3f} {efficiency:11.4g}")
    head = [f"Fredholm equation u = f + K u on [0, 1], exact <1, u> = 1; {2 * paths} paths per row "
            "(optimal weights from a separate 20000-path pilot)",
            f"{'weighting':28s} {'value':>14s} {'stderr':>10s} {'error':>10s} {'z':>7s} {'seconds':>8s} {'efficiency':>11s}"]
    return "\n".join(head + rows)
