"""The bridge from the core's series, techniques, weightings and exact engine to path tables.

* :func:`exact_table`: the exact engine's enumeration (:class:`misseries.exact.ExactProblem`)
  as a :class:`PathTable`; its variance functional equals the engine's variance for any ``N``.
* :func:`pilot_table`: a pilot drawn from the core's techniques, reweighted to each of them.
* :class:`SeriesSource`: two-phase estimation of a core series with the core's estimator.
* :func:`allocation_weighting`: the counterpart of a core weighting for the variance
  functional: the closed-form scaled-factor weighting where one exists (balance, power
  with ``beta >= 1``, the seed's path-level heuristic, prefix weights), else
  :class:`CoreWeighting`, which calls the core itself.
"""

from __future__ import annotations

import time

import numpy as np

from misseries.allocation.costs import Costs, batch_cost
from misseries.allocation.result import MainRun
from misseries.allocation.table import PathTable
from misseries.allocation.weightings import (
    PathLevelBalance,
    PerTermBalance,
    PerTermPower,
    PrefixBalance,
    ScaledFactorWeighting,
)
from misseries.heuristics import Balance, PerTerm, Power, Prefix, SeedPathLevel, contributions
from misseries.paths import concatenate
from misseries.rng import as_generator
from misseries.technique import check_compatible, path_probabilities, prefix_pdfs


def exact_table(problem) -> PathTable:
    """The paths of an :class:`~misseries.exact.ExactProblem` with their exact probabilities."""
    return PathTable(
        problem.terms,
        problem.pdfs,
        problem.path_probs,
        source="exact",
        lengths=problem.batch.length,
    )


def pilot_table(series, techniques, pilot_counts, seed=None) -> PathTable:
    """Draw ``pilot_counts[k]`` paths from ``techniques[k]`` and tabulate them for allocation.

    Each path carries every technique's prefix densities and complete-path probability
    (eq. (2.3) of docs/theory.md), so the table reweights the pilot to any technique
    (docs/allocation.md, eq. (A.4)). Techniques with different delta levels cannot share
    one table (their densities are with respect to different measures).
    """
    counts = _pilot_counts(techniques, pilot_counts)
    rng = as_generator(seed)
    batches = [t.sample(int(c), rng) for t, c in zip(techniques, counts) if c > 0]
    return tabulate(series, techniques, batches, counts)


def tabulate(series, techniques, batches, pilot_counts) -> PathTable:
    """The table of pilot ``batches`` (one per technique with a positive pilot count, in order)."""
    counts = _pilot_counts(techniques, pilot_counts)
    batch = concatenate(batches)
    terms = series.terms(batch)
    pdfs = prefix_pdfs(techniques, batch)
    path_pdf = path_probabilities(techniques, batch, pdfs)
    return PathTable.from_pilot(terms, pdfs, path_pdf, counts, lengths=batch.length)


def _pilot_counts(techniques, pilot_counts) -> np.ndarray:
    techniques = list(techniques)
    counts = np.asarray(pilot_counts, dtype=np.int64)
    if counts.shape != (len(techniques),):
        raise ValueError(f"pilot_counts: expected {len(techniques)} counts, one per technique, got {pilot_counts}")
    if len({frozenset(t.delta_levels) for t in techniques}) != 1:
        raise ValueError("techniques: a pilot table needs techniques that declare the same delta levels")
    return counts


class CoreWeighting:
    """Any core weighting, evaluated by the core itself (:func:`misseries.heuristics.contributions`).

    The variance functional differentiates it numerically; the maximum and cutoff
    heuristics are piecewise constant in ``N``, so their gradient is zero almost everywhere
    and only the grid finds their best allocation.
    """

    def __init__(self, weighting) -> None:
        if not hasattr(weighting, "weights"):
            raise ValueError(f"weighting: expected a core weighting with a weights method, got {type(weighting).__name__}")
        self.weighting = weighting
        self.name = weighting.name

    def weights(self, counts, table: PathTable) -> np.ndarray:
        return self.weighting.weights(table.prefix_pdf, table.contributions, counts, table.lengths)

    def path_contributions(self, counts, table: PathTable) -> np.ndarray:
        """``Y[i, m]`` for the paths technique ``i`` can draw (zero elsewhere)."""
        out = np.zeros((table.technique_count, table.path_count))
        for i in range(table.technique_count):
            if counts[i] == 0:
                continue
            rows = np.flatnonzero(table.path_weight[i] > 0)
            per_term = contributions(
                self.weighting, table.prefix_pdf[:, rows], table.contributions[rows], counts, table.lengths[rows], i
            )
            out[i, rows] = per_term.sum(axis=1)
        return out

    def __repr__(self) -> str:
        return f"CoreWeighting({self.weighting!r})"


def allocation_weighting(weighting) -> ScaledFactorWeighting | CoreWeighting:
    """The variance functional's form of a core weighting (closed-form gradient where possible)."""
    if isinstance(weighting, (ScaledFactorWeighting, CoreWeighting)):
        return weighting
    if isinstance(weighting, SeedPathLevel):
        return PathLevelBalance()
    if isinstance(weighting, PerTerm):
        beta = _scaled_exponent(weighting.heuristic)
        if beta == 1.0:
            return PerTermBalance()
        if beta is not None:
            return PerTermPower(beta)
    if isinstance(weighting, Prefix):
        beta = _scaled_exponent(weighting.heuristic)
        if beta is not None:
            return PrefixBalance(weighting.order, beta)
    return CoreWeighting(weighting)


def _scaled_exponent(heuristic) -> float | None:
    if type(heuristic) is Balance:
        return 1.0
    if type(heuristic) is Power and heuristic.param >= 1.0:
        return float(heuristic.param)
    return None


class SeriesSource:
    """Two-phase estimation of a core series (:class:`~misseries.allocation.two_phase.TwoPhaseSource`).

    The main run is the core's :class:`~misseries.estimator.MultiSampleEstimator` over the
    techniques with a positive count (a technique with count zero has weight zero under
    every core heuristic, so leaving it out is the same estimator). Costs are measured
    during the pilot (:meth:`timed_pilot`) on the estimator's own batches, each lasting
    about ``timing_seconds`` on ``clock`` (wall-clock by default; use the budget's clock).
    """

    def __init__(
        self,
        series,
        techniques,
        weighting,
        names=None,
        batch_size: int = 1 << 15,
        timing_seconds: float = 0.005,
        clock=time.perf_counter,
    ) -> None:
        check_compatible(series, techniques)
        if not timing_seconds > 0:
            raise ValueError(f"timing_seconds: expected a positive duration, got {timing_seconds}")
        self.timing_seconds = float(timing_seconds)
        self.clock = clock
        self.series = series
        self.techniques = list(techniques)
        self.core_weighting = weighting
        self.weighting = allocation_weighting(weighting)
        if names is None:
            names = tuple(f"{i}: {type(t).__name__}" for i, t in enumerate(self.techniques))
        if len(names) != len(self.techniques):
            raise ValueError(f"names: expected {len(self.techniques)} names, one per technique, got {len(names)}")
        self.technique_names = tuple(names)
        self.batch_size = int(batch_size)
        self._timing_runs = 0
        self._timing = None
        self._warm = set()

    def pilot(self, pilot_counts, seed) -> PathTable:
        return pilot_table(self.series, self.techniques, pilot_counts, seed)

    def timed_pilot(self, pilot_counts, seed) -> tuple[PathTable, Costs]:
        """The pilot table and each technique's marginal seconds per sample, timed during the pilot.

        Costs are timed on the main run's own code path (the estimator's batches, its fused
        kernel included): per technique a warm-up, then a batch that starts at 64 paths
        and doubles until it lasts ``timing_seconds``, and one more of that size. A line
        ``t = a + c m`` fitted to all of them gives the cost of a path in the main run's
        batches of ``batch_size``, ``c + a / batch_size``
        (:func:`~misseries.allocation.costs.batch_cost`, eq. (A.10)).
        """
        counts = _pilot_counts(self.techniques, pilot_counts)
        table = pilot_table(self.series, self.techniques, counts, seed)
        return table, Costs(self._timed_costs(), unit="seconds", source="pilot")

    def _timed_costs(self) -> np.ndarray:
        estimator = self._timing_estimator()
        costs = np.empty(len(self.techniques))
        for k in range(len(self.techniques)):
            self._warm_up(k)
            sizes, seconds = [64], [_timed(self.clock, estimator, k, 64, 1)]
            while seconds[-1] < self.timing_seconds and sizes[-1] < self.batch_size:
                sizes.append(2 * sizes[-1])
                seconds.append(_timed(self.clock, estimator, k, sizes[-1], len(sizes)))
            sizes.append(sizes[-1])
            seconds.append(_timed(self.clock, estimator, k, sizes[-1], len(sizes)))
            costs[k] = batch_cost(sizes, seconds, self.batch_size)
        return costs

    def _timing_estimator(self):
        from misseries.estimator import MultiSampleEstimator

        if self._timing is None:
            ones = np.ones(len(self.techniques), dtype=np.int64)
            self._timing = MultiSampleEstimator(self.series, self.techniques, self.core_weighting, ones, self.batch_size)
        return self._timing

    def run_samples(self, technique: int, count: int) -> None:
        """``count`` samples of one technique through the estimator's batches."""
        estimator = self._timing_estimator()
        self._timing_runs += 1
        for start in range(0, count, self.batch_size):
            size = min(self.batch_size, count - start)
            estimator.accumulate(self._timing_runs, [(technique, start // self.batch_size, size)])

    def main_run(self, counts, seed) -> MainRun:
        from misseries.estimator import MultiSampleEstimator

        counts = np.asarray(counts, dtype=np.int64)
        used = np.flatnonzero(counts > 0)
        started = self.clock()
        estimator = MultiSampleEstimator(
            self.series, [self.techniques[i] for i in used], self.core_weighting, counts[used], self.batch_size
        )
        estimate = estimator.run(seed)
        return MainRun(estimate.value, estimate.variance, self.clock() - started)

    def _warm_up(self, technique: int) -> None:
        """One small run first, so that compilation and first-call costs stay out of the timing."""
        if technique not in self._warm:
            self.run_samples(technique, 256)
            self._warm.add(technique)


def _timed(clock, estimator, technique: int, size: int, batch: int) -> float:
    """Seconds on ``clock`` of one estimator batch of ``size`` paths of ``technique`` (stream ``batch``)."""
    started = clock()
    estimator.accumulate(0, [(technique, batch, size)])
    return clock() - started
