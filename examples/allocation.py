"""Cost-driven allocation on the Fredholm problem: the allocation table, exact and pilot-based.

The problem is the core's 1-D Fredholm equation (``u = 1``, ``<1, u> = 1``) with a
uniform random walk (survival 0.5) and a shaped one (survival 0.7). The script runs
two-phase estimation twice, once with a budget in samples and once in seconds (costs
measured during the pilot), and prints both allocation tables. Then it prints the pilot's
predicted variance against the one measured over repeated main runs, for the chosen
counts and for equal counts.

    python examples/allocation.py [--seconds 2.0] [--samples 400000] [--pilot-size 4000]
"""

from __future__ import annotations

import argparse

import numpy as np

from misseries.allocation import Budget, VarianceFunctional, pilot_counts, two_phase
from misseries.allocation.core import SeriesSource, pilot_table
from misseries.heuristics import Balance, PerTerm
from misseries.problems import fredholm_problem


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="budget of the timed run")
    parser.add_argument("--samples", type=int, default=400_000, help="budget of the run counted in samples")
    parser.add_argument("--pilot-size", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=200, help="main runs for the measured variance")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)

    series, techniques = fredholm_problem()
    source = SeriesSource(series, techniques, PerTerm(Balance()), names=("uniform walk", "shaped walk"))
    two_phase(source, Budget.samples(2 * args.pilot_size), pilot_size=args.pilot_size, seed=0)  # compile once

    by_samples = two_phase(source, Budget.samples(args.samples), pilot_size=args.pilot_size, seed=args.seed)
    print(by_samples.table())
    print()
    by_time = two_phase(source, Budget.seconds(args.seconds), pilot_size=args.pilot_size, seed=args.seed + 1)
    print(by_time.table())
    print()

    table = pilot_table(series, techniques, pilot_counts(2, args.pilot_size), seed=args.seed + 2)
    functional = VarianceFunctional(table, source.weighting)
    small = max(args.samples // 100, 200)
    allocated = np.maximum(np.round(by_samples.allocation.shares * small).astype(np.int64), 1)
    equal = np.full(2, small // 2, dtype=np.int64)
    print(f"prediction of a {args.pilot_size}-path pilot against {args.repeats} main runs of {small} samples")
    print(f"{'counts':>16} {'predicted':>11} {'measured':>11} {'ratio':>7}")
    for counts in (allocated, equal):
        runs = [source.main_run(counts, seed) for seed in range(args.repeats)]
        measured = float(np.mean([run.variance for run in runs]))
        predicted = functional.value(counts.astype(float))
        print(f"{str(counts.tolist()):>16} {predicted:>11.4g} {measured:>11.4g} {predicted / measured:>7.3f}")
    error = abs(by_samples.value - series.exact_value) / by_samples.standard_error
    print(f"estimate {by_samples.value:.6f} for the exact 1: {error:.2f} standard errors off")


if __name__ == "__main__":
    main()
