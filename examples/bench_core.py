"""Benchmark: the library against a hand-written numba loop on the Fredholm problem.

Both estimate ``<1, u>`` for ``u = f + K u`` (misseries.problems.fredholm_problem) with the
same two random-walk techniques and per-term balance weights, ``N = (n/2, n/2)`` paths. The
hand-written loop samples, evaluates both techniques' prefix densities, the terms and the
weights in one fused numba function written for exactly this problem. Both results must
agree within their standard errors (|difference| < 5 combined sigma). The first call of each
side (numba compilation, or loading the on-disk cache) is timed apart. Then both sides run
``--repeats`` times, interleaved, and the best of each is kept; the times are the process's
CPU seconds (both sides are single-threaded; CPU time is robust against other load on the
machine), wall seconds are printed beside them. Last line:
``overhead_ratio=<library CPU s / hand-written CPU s>``.

    python examples/bench_core.py [--paths 1000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from numba import njit

from misseries import Balance, MultiSampleEstimator, PerTerm
from misseries.problems import (
    FREDHOLM_KERNEL_SCALE, START_BINS, TRANSITION_ROWS, fredholm_problem, fredholm_shaped_tables,
)


@njit(cache=True)
def _cell(cdf, u):
    cell = 0
    while cell < cdf.size - 1 and cdf[cell] <= u:
        cell += 1
    return cell


@njit(cache=True)
def hand_written(n_per_technique, rng, start_probs, transition_probs):
    """Per-term balance estimate of <1, u> with both techniques, returns (value, variance)."""
    start_cdf = np.cumsum(start_probs)
    transition_cdf = np.empty_like(transition_probs)
    for r in range(transition_probs.shape[0]):
        transition_cdf[r] = np.cumsum(transition_probs[r])
    bins = start_probs.size
    rows = transition_probs.shape[0]
    survival = (0.5, 0.7)
    value, variance = 0.0, 0.0
    for own in range(2):
        total, squares = 0.0, 0.0
        for _ in range(n_per_technique):
            if own == 0:
                x = rng.random()
            else:
                x = (_cell(start_cdf, rng.random()) + rng.random()) / bins
            p0 = 1.0
            p1 = start_probs[min(int(x * bins), bins - 1)] * bins
            throughput = 1.0
            estimate = 0.0
            while True:
                term = throughput * (1.0 - 0.75 * x)
                own_pdf = p0 if own == 0 else p1
                estimate += (own_pdf / (p0 + p1)) * term / own_pdf
                if rng.random() >= survival[own]:
                    break
                row = min(int(x * rows), rows - 1)
                if own == 0:
                    y = rng.random()
                else:
                    y = (_cell(transition_cdf[row], rng.random()) + rng.random()) / bins
                p0 *= 0.5
                p1 *= 0.7 * transition_probs[row, min(int(y * bins), bins - 1)] * bins
                throughput *= FREDHOLM_KERNEL_SCALE * x * y
                x = y
            total += estimate
            squares += estimate * estimate
        mean = total / n_per_technique
        value += mean
        variance += (squares / n_per_technique - mean * mean) * n_per_technique / (n_per_technique - 1) / n_per_technique
    return value, variance


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=1_000_000, help="paths in all (half per technique)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    half = args.paths // 2

    series, techniques = fredholm_problem()
    start, transition = fredholm_shaped_tables()
    start_probs = start / start.sum()
    transition_probs = transition / transition.sum(axis=1, keepdims=True)
    assert start_probs.size == START_BINS and transition_probs.shape[0] == TRANSITION_ROWS
    estimator = MultiSampleEstimator(series, techniques, PerTerm(Balance()), [half, half])

    t = time.perf_counter()
    MultiSampleEstimator(series, techniques, PerTerm(Balance()), [64, 64]).run(0)
    library_first = time.perf_counter() - t
    t = time.perf_counter()
    hand_written(64, np.random.default_rng(0), start_probs, transition_probs)
    hand_first = time.perf_counter() - t

    library_seconds, hand_seconds = math.inf, math.inf
    library_wall, hand_wall = math.inf, math.inf
    for repeat in range(args.repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        library = estimator.run(args.seed + repeat)
        library_seconds = min(library_seconds, time.process_time() - cpu)
        library_wall = min(library_wall, time.perf_counter() - wall)
        wall, cpu = time.perf_counter(), time.process_time()
        hand_value, hand_variance = hand_written(half, np.random.default_rng(args.seed + repeat), start_probs, transition_probs)
        hand_seconds = min(hand_seconds, time.process_time() - cpu)
        hand_wall = min(hand_wall, time.perf_counter() - wall)

    sigma = math.sqrt(library.variance + hand_variance)
    z = (library.value - hand_value) / sigma
    print(f"{'':14s} {'value':>12s} {'stderr':>10s} {'CPU s':>8s} {'wall s':>8s} {'paths/s':>12s} {'first call s':>13s}")
    print(f"{'library':14s} {library.value:12.6f} {library.standard_error:10.2e} {library_seconds:8.3f} "
          f"{library_wall:8.3f} {2 * half / library_seconds:12.4g} {library_first:13.3f}")
    print(f"{'hand-written':14s} {hand_value:12.6f} {math.sqrt(hand_variance):10.2e} {hand_seconds:8.3f} "
          f"{hand_wall:8.3f} {2 * half / hand_seconds:12.4g} {hand_first:13.3f}")
    print(f"exact value 1; library - hand-written = {library.value - hand_value:.3g} ({z:.2f} sigma)")
    if abs(z) >= 5.0:
        raise SystemExit(f"the two estimates disagree by {z:.2f} standard errors")
    print(f"library_first_call_s={library_first:.3f} hand_first_call_s={hand_first:.3f} "
          f"library_paths_per_s={2 * half / library_seconds:.4g} hand_paths_per_s={2 * half / hand_seconds:.4g}")
    print(f"overhead_ratio={library_seconds / hand_seconds:.3f}")


if __name__ == "__main__":
    main()
