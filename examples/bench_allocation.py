"""Benchmark of cost-driven allocation: efficiency at equal time on three problems.

For each problem, four ways to spend the same wall-clock time on the per-term balance
combination of two techniques, each run ``--repeats`` times in turns:

* ``allocated``: two-phase estimation, pilot and costs included in the time;
* ``equal N``: the same number of samples per technique;
* ``best single``: each technique alone, the better one kept;
* ``grid best``: the best shares of a grid over the simplex, chosen on a large reference
  pilot with costs measured beforehand (an oracle: neither costs nor pilot are charged).

The allocated estimate is the library's default, the main run combined with the
pilot's own estimate (:mod:`misseries.allocation.pilot_reuse`). Efficiency is
``1 / (variance x seconds)``, with ``variance x seconds`` averaged over the runs (each
run's own variance estimate times its time: the product does not depend on how long a
run lasted, so runs of different lengths average fairly); ``+-`` is the relative
standard error of that mean. The gains (allocated / equal N, allocated / grid best) carry
their own ``+-``: the configurations run in turns, so the error of a ratio is taken over
the pairs of one turn (delta method, with the covariance of the pair), and it is the
resolution that decides the sign of a gain. The "model" line gives the gain of the grid
best over equal counts that the reference pilot and the oracle costs predict, free of
timing noise; the "pilot" lines say what share of the allocated runs' time went to
costs, pilot and solver, how much the shares scattered over the runs, and, on the
reference functional, what pilots of other sizes would lose by their scatter. Seconds are this process's CPU time
by default (``--clock wall`` for wall-clock): on a shared machine wall-clock time
depends on the other processes, CPU time much less; on an idle machine they agree (the
kernels are single-threaded). The problems: the Fredholm
equation of the core (:func:`misseries.problems.fredholm_problem`); a 2-D integrand with a
sharp peak on a broad part, where a uniform and a Gaussian technique each do well on one
part; and a series whose second technique samples by rejection and costs about 20 times
more per sample. Last line: ``min_gain_over_equal=... max_gain_over_equal=... grid_fraction=...``.

    python examples/bench_allocation.py [--seconds 2.0] [--repeats 6] [--pilot-size 1000] [--clock cpu|wall]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.special import ndtr, ndtri

from misseries import Box, FredholmSeries, Interval, RandomWalk, Uniform
from misseries.allocation import (
    AllocationProblem,
    Budget,
    VarianceFunctional,
    measure_costs,
    pilot_counts,
    round_counts,
    solve,
    two_phase,
)
from misseries.allocation.core import SeriesSource, pilot_table
from misseries.densities import Independent
from misseries.heuristics import Balance, PerTerm
from misseries.problems import fredholm_problem

PEAK_CENTER = np.array([0.3, 0.6])
PEAK_WIDTH = 0.01
PEAK_HEIGHT = 6000.0


class TruncatedGaussian:
    """A product of truncated normals on the unit box: ``sample(m, rng)`` and ``pdf(x)``."""

    def __init__(self, center, width):
        self.center = np.asarray(center, dtype=float)
        self.width = float(width)
        self.low_cdf = ndtr((0.0 - self.center) / self.width)
        self.high_cdf = ndtr((1.0 - self.center) / self.width)

    def sample(self, m, rng):
        u = self.low_cdf + rng.random((m, self.center.size)) * (self.high_cdf - self.low_cdf)
        return np.clip(self.center + self.width * ndtri(u), 0.0, 1.0)

    def pdf(self, x):
        x = np.asarray(x, dtype=float).reshape(-1, self.center.size)
        z = (x - self.center) / self.width
        density = np.exp(-0.5 * z**2) / (np.sqrt(2 * np.pi) * self.width) / (self.high_cdf - self.low_cdf)
        inside = np.all((x >= 0.0) & (x <= 1.0), axis=1)
        return np.where(inside, density.prod(axis=1), 0.0)


def peak_problem():
    """``1 + x_0 + H exp(-|x - c|^2 / 2 w^2)`` on the unit square: uniform vs a Gaussian at the peak."""
    domain = Box((0.0, 0.0), (1.0, 1.0))
    peak_mass = PEAK_HEIGHT * 2 * np.pi * PEAK_WIDTH**2 * np.prod(
        [ndtr((1 - c) / PEAK_WIDTH) - ndtr(-c / PEAK_WIDTH) for c in PEAK_CENTER]
    )

    def integrand(x):
        return 1.0 + x[:, 0] + PEAK_HEIGHT * np.exp(-0.5 * np.sum((x - PEAK_CENTER) ** 2, axis=1) / PEAK_WIDTH**2)

    series = FredholmSeries(
        integrand, lambda x, y: np.zeros(len(x)), lambda x: np.ones(len(x)), domain, depth=1, exact_value=1.5 + peak_mass
    )
    uniform = Uniform(domain)
    gaussian = TruncatedGaussian(PEAK_CENTER, 2 * PEAK_WIDTH)
    techniques = [
        RandomWalk(domain, uniform, Independent(uniform), survival=0.0, depth=1),
        RandomWalk(domain, gaussian, Independent(gaussian), survival=0.0, depth=1),
    ]
    return series, techniques


class RejectionPeak:
    """Transition density ``g(y) = 0.3 + 0.7 N(y; 0.7, 0.004)`` (truncated to [0, 1]), by rejection.

    Each point draws a block of uniform proposals and keeps the first one accepted under
    the envelope ``max g`` (about 70); the block is sized so that it fails with
    probability below 1 %, and a failed block falls back to an exact mixture draw, so the
    distribution is exactly ``g``. The few hundred proposals per point make this an
    expensive sampler, as rejection samplers of peaked densities are.
    """

    center, width, share = 0.7, 0.004, 0.7
    chunk = 2048

    def __init__(self):
        self.low_cdf = ndtr((0.0 - self.center) / self.width)
        self.high_cdf = ndtr((1.0 - self.center) / self.width)
        self.envelope = float(self.density(np.array([self.center]))[0])
        self.proposals = int(np.ceil(np.log(100.0) * self.envelope))

    def density(self, y):
        z = (y - self.center) / self.width
        peak = np.exp(-0.5 * z**2) / (np.sqrt(2 * np.pi) * self.width) / (self.high_cdf - self.low_cdf)
        return (1 - self.share) + self.share * peak

    def sample(self, x_prev, rng):
        chosen = np.empty(len(x_prev))
        for start in range(0, len(x_prev), self.chunk):
            m = min(self.chunk, len(x_prev) - start)
            proposals = rng.random((m, self.proposals))
            accept = rng.random((m, self.proposals)) * self.envelope < self.density(proposals)
            block = proposals[np.arange(m), np.argmax(accept, axis=1)]
            missing = ~accept.any(axis=1)
            if missing.any():
                u = self.low_cdf + rng.random(missing.sum()) * (self.high_cdf - self.low_cdf)
                peak = self.center + self.width * ndtri(u)
                block[missing] = np.where(rng.random(missing.sum()) < self.share, peak, rng.random(missing.sum()))
            chosen[start : start + m] = block
        return np.clip(chosen, 0.0, 1.0)

    def pdf(self, x_prev, y):
        return self.density(np.asarray(y, dtype=float))


def expensive_problem():
    """``u = f + int 0.6 g(y) u(y) dy``, ``f = 1 + 4 [x < 0.4]``: a uniform walk vs a walk sampling ``g`` by rejection.

    The uniform walk is cheap and good where ``f`` is large and ``g`` flat; the rejection
    walk is expensive and good at the peak of ``g``. Since ``u = f + 0.6 <g, u>``,
    integrating against ``g`` (``int g = 1``) gives ``<g, u> = <g, f> / 0.4`` and
    ``<1, u> = int f + 0.6 <g, f> / 0.4``.
    """
    domain = Interval(0.0, 1.0)
    peak = RejectionPeak()
    below = (ndtr((0.4 - peak.center) / peak.width) - peak.low_cdf) / (peak.high_cdf - peak.low_cdf)
    g_f = 1.0 + 4.0 * ((1 - peak.share) * 0.4 + peak.share * below)  # <g, f>
    series = FredholmSeries(
        lambda x: 1.0 + 4.0 * (x < 0.4),
        lambda x, y: 0.6 * peak.density(y),
        lambda x: np.ones(len(x)),
        domain,
        exact_value=1.0 + 0.4 * 4.0 + 0.6 * g_f / 0.4,
    )
    uniform = Uniform(domain)
    techniques = [
        RandomWalk(domain, uniform, uniform, survival=0.6),
        RandomWalk(domain, uniform, peak, survival=0.6),
    ]
    return series, techniques


PROBLEMS = {
    "fredholm": (fredholm_problem, ("uniform walk", "shaped walk")),
    "peak 2-D": (peak_problem, ("uniform", "gaussian")),
    "expensive": (expensive_problem, ("uniform walk", "rejection walk")),
}


CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}


def fixed_run(source, shares, costs, seconds, seed):
    """A main run whose counts spend ``seconds`` by the oracle costs: ``(variance, seconds)``."""
    counts = round_counts(np.asarray(shares) * seconds / costs, costs, seconds)
    run = source.main_run(counts, seed)
    return run.variance, run.seconds


def allocated_run(source, seconds, pilot_size, seed, diagnostics):
    """Two-phase estimation in ``seconds`` (pilot and costs included): ``(variance, seconds)``.

    The variance is that of the library's estimate, the main run combined with the pilot;
    ``diagnostics`` collects the shares, the seconds before the main run and the pilot's weight.
    """
    result = two_phase(source, Budget.seconds(seconds, clock=source.clock), pilot_size=pilot_size, seed=seed)
    diagnostics.append((result.allocation.shares, result.total_seconds - result.main.seconds, result.pilot_seconds,
                        result.total_seconds, result.pilot_estimate.weight))
    return result.variance, result.total_seconds


def ratio_with_error(work_numerator, work_denominator):
    """``mean(work_numerator) / mean(work_denominator)`` and its relative standard error over paired runs.

    The efficiency ratio of configurations B over A is ``mean(work_A) / mean(work_B)``
    (``work`` is variance x seconds per run). Runs of one turn are paired, so the delta
    method keeps their covariance: the load of the machine during a turn affects both.
    """
    a, b = np.asarray(work_numerator), np.asarray(work_denominator)
    ratio = a.mean() / b.mean()
    if a.size < 2:
        return ratio, float("nan")
    covariance = np.cov(a / a.mean(), b / b.mean(), ddof=1)
    relative_variance = (covariance[0, 0] + covariance[1, 1] - 2 * covariance[0, 1]) / a.size
    return ratio, float(np.sqrt(max(relative_variance, 0.0)))


PILOT_STUDY_SIZES = (500, 1000, 2000, 4000)
PILOT_STUDY_DRAWS = 12


def pilot_study(series, techniques, weighting, reference, costs, best_variance, rng):
    """Per pilot size: scatter of the first technique's share and the mean model loss ``F(x) / F(x*) - 1``.

    Each of ``PILOT_STUDY_DRAWS`` pilots is allocated with the oracle costs, and its shares
    are scored on the reference functional, so the loss is what the pilot's scatter
    alone costs; the CPU seconds of pilot and solver are what it adds to a run.
    """
    rows = []
    problem_at = lambda model: AllocationProblem(model, costs, 1.0)  # noqa: E731
    for size in PILOT_STUDY_SIZES:
        shares, losses, spent = [], [], []
        for _ in range(PILOT_STUDY_DRAWS):
            started = time.process_time()
            table = pilot_table(series, techniques, pilot_counts(len(techniques), size), rng)
            allocation = solve(problem_at(VarianceFunctional(table, weighting)), "slsqp")
            spent.append(time.process_time() - started)
            shares.append(allocation.shares[0])
            losses.append(problem_at(reference).objective(allocation.shares)[0] / best_variance - 1.0)
        rows.append((size, float(np.std(shares)), float(np.mean(losses)), float(np.mean(spent))))
    return rows


def bench_problem(name, make, names, seconds, repeats, pilot_size, reference_size, rng, clock):
    series, techniques = make()
    source = SeriesSource(series, techniques, PerTerm(Balance()), names=names, timing_seconds=0.002, clock=clock)
    warm = time.perf_counter()
    two_phase(source, Budget.samples(4 * pilot_size), pilot_size=pilot_size, seed=0)
    source.timed_pilot([pilot_size // 2] * 2, seed=0)
    warm = time.perf_counter() - warm
    costs = measure_costs(source.run_samples, 2, min_seconds=0.1, repeats=5, clock=clock).per_sample
    reference = VarianceFunctional(pilot_table(series, techniques, [reference_size // 2] * 2, rng), source.weighting)
    grid = solve(AllocationProblem(reference, costs, seconds), "grid", grid_resolution=40)
    diagnostics = []
    configs = {
        "allocated": lambda seed: allocated_run(source, seconds, pilot_size, seed, diagnostics),
        "equal N": lambda seed: fixed_run(source, costs / costs.sum(), costs, seconds, seed),
        names[0] + " alone": lambda seed: fixed_run(source, [1.0, 0.0], costs, seconds, seed),
        names[1] + " alone": lambda seed: fixed_run(source, [0.0, 1.0], costs, seconds, seed),
        "grid best": lambda seed: fixed_run(source, grid.shares, costs, seconds, seed),
    }
    measured = {config: [] for config in configs}
    for repeat in range(repeats):
        for config, run in configs.items():
            measured[config].append(run(int(rng.integers(2**31))))
    efficiency, error, work = {}, {}, {}
    for config, runs in measured.items():
        work[config] = np.array([v * s for v, s in runs])  # variance x seconds of each run, 1 / efficiency
        efficiency[config] = 1.0 / work[config].mean()
        spread = work[config].std(ddof=1) if len(runs) > 1 else float("nan")
        error[config] = spread / work[config].mean() / np.sqrt(len(runs))
    equal_counts = costs / costs.sum() * seconds / costs
    model_gain = reference.value(equal_counts) / grid.variance  # both spend `seconds` at the oracle costs
    gain, gain_error = ratio_with_error(work["equal N"], work["allocated"])
    fraction, fraction_error = ratio_with_error(work["grid best"], work["allocated"])
    best_model = solve(AllocationProblem(reference, costs, 1.0), "slsqp").variance
    study = pilot_study(series, techniques, source.weighting, reference, costs, best_model, rng)
    print(f"\n{name}: {seconds:g} s per run, {repeats} runs each; oracle costs {costs[0]:.3g} s, {costs[1]:.3g} s "
          f"(ratio {costs[1] / costs[0]:.1f}); warm-up {warm:.2f} s wall-clock; grid-best shares {np.round(grid.shares, 3).tolist()}")
    print(f"  {'configuration':<22} {'variance':>11} {'seconds':>8} {'efficiency':>11} {'+-':>6} {'/ equal N':>9}")
    for config, runs in measured.items():
        variance = float(np.mean([v for v, _ in runs]))
        spent = float(np.mean([s for _, s in runs]))
        print(f"  {config:<22} {variance:>11.4g} {spent:>8.3f} {efficiency[config]:>11.4g} {100 * error[config]:>5.1f}% "
              f"{efficiency[config] / efficiency['equal N']:>9.3f}")
    print(f"  model (reference pilot, oracle costs): grid best / equal N = {model_gain:.3f}")
    single = max(efficiency[names[0] + " alone"], efficiency[names[1] + " alone"])
    print(f"  allocated / equal N {gain:.3f} +- {100 * gain_error:.1f}%, allocated / grid best {fraction:.3f} "
          f"+- {100 * fraction_error:.1f}%, allocated / best single {efficiency['allocated'] / single:.3f}")
    shares = np.array([d[0][0] for d in diagnostics])
    before_main = np.mean([d[1] / d[3] for d in diagnostics])
    pilot_share = np.mean([d[2] / d[3] for d in diagnostics])
    print(f"  pilot {pilot_size} paths: costs + pilot + solver {100 * before_main:.2f}% of a run's time "
          f"(costs + pilot {100 * pilot_share:.2f}%), pilot weight {np.mean([d[4] for d in diagnostics]):.2g}; "
          f"share of {names[0]} {shares.mean():.3f} +- {shares.std(ddof=1):.3f} over the runs "
          f"(grid best {grid.shares[0]:.3f})")
    print("  pilot size study (oracle costs, reference functional): " + "; ".join(
        f"{size}: share +- {spread:.3f}, loss {100 * loss:.2f}%, {1e3 * spent:.0f} ms"
        for size, spread, loss, spent in study))
    return gain, gain_error, fraction, fraction_error


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time of every run")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                        help="cpu: this process's CPU seconds (robust on a shared machine); wall: wall-clock")
    parser.add_argument("--repeats", type=int, default=6, help="runs per configuration")
    parser.add_argument("--pilot-size", type=int, default=1000, help="pilot paths of the allocated runs")
    parser.add_argument("--reference-size", type=int, default=200_000, help="pilot paths of the grid oracle")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print(f"seconds are {'CPU seconds of this process' if args.clock == 'cpu' else 'wall-clock seconds'}, "
          f"for budgets, costs and efficiencies alike; load average {os.getloadavg()[0]:.2f} at the start")
    started = time.perf_counter()
    gains, fractions = [], []
    for name, (make, names) in PROBLEMS.items():
        gain, gain_error, fraction, fraction_error = bench_problem(
            name, make, names, args.seconds, args.repeats, args.pilot_size, args.reference_size, rng, CLOCKS[args.clock]
        )
        gains.append((gain, gain_error))
        fractions.append((fraction, fraction_error))
    low, high, grid = min(gains), max(gains), min(fractions)
    print(f"\nresolution: min gain {low[0]:.3f} +- {100 * low[1]:.1f}%, max gain {high[0]:.3f} +- {100 * high[1]:.1f}%, "
          f"grid fraction {grid[0]:.3f} +- {100 * grid[1]:.1f}%; {time.perf_counter() - started:.0f} s wall-clock, "
          f"load average {os.getloadavg()[0]:.2f} at the end")
    print(f"min_gain_over_equal={low[0]:.3f} max_gain_over_equal={high[0]:.3f} grid_fraction={grid[0]:.3f}")


if __name__ == "__main__":
    main()
