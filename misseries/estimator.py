"""Estimators: the multi-sample combination with counts N_i and one-sample MIS.

Both work in batches: batch ``b`` of technique ``i`` draws from its own stream
(``SeedSequence`` children keyed by ``(i, b)``), so any subset of batches can run in another
process and the accumulators merge exactly into the result of a single run
(:class:`~misseries.stats.Accumulator`). The calling protocol:

1. build ``MultiSampleEstimator(series, techniques, weighting, counts)``;
2. ``run(seed)`` -> :class:`~misseries.estimate.Estimate`; or, to split the work,
   ``accumulate(seed, batches)`` on each worker with disjoint subsets of ``batches()``,
   ``Accumulator.merge`` the results and call ``estimate(accumulator)``.

NaN or Inf never reaches an estimate: non-finite terms, densities or contributions raise
``ValueError`` naming their source.
"""

from __future__ import annotations

import math
import time

import numpy as np

from misseries.estimate import Estimate
from misseries.fastpath import fused_plan
from misseries.heuristics import estimates as weighted_estimates
from misseries.rng import as_seed_sequence
from misseries.series import check_terms
from misseries.stats import Accumulator
from misseries.technique import check_compatible, prefix_pdfs


def batch_generator(seed, technique: int, batch: int) -> np.random.Generator:
    """The stream of batch ``batch`` of technique ``technique``: independent of every other."""
    root = as_seed_sequence(seed)
    child = np.random.SeedSequence(root.entropy, spawn_key=tuple(root.spawn_key) + (int(technique), int(batch)))
    return np.random.Generator(np.random.PCG64(child))


def per_sample_estimates(series, techniques, weighting, counts, batch, own: int) -> np.ndarray:
    """``F[n] = sum_j c_own,j`` of paths that technique ``own`` drew (eq. 3.1).

    Raises ``ValueError`` for a path whose own prefix density is zero: the technique claims it
    could not have drawn it.
    """
    terms = check_terms(series.terms(batch), batch, type(series).__name__)
    pdfs = prefix_pdfs(techniques, batch, drawn_by=own)
    if not hasattr(weighting, "estimates") and np.any(pdfs[own][batch.mask] <= 0.0):
        raise ValueError(f"techniques[{own}] drew a path whose own prefix density is zero")
    estimates = weighted_estimates(weighting, pdfs, terms, counts, batch.length, own)
    if not np.all(np.isfinite(estimates)):
        raise ValueError(f"non-finite per-sample estimates from techniques[{own}] with {getattr(weighting, 'name', weighting)}")
    return estimates


def _positive_counts(counts, k: int, name: str) -> np.ndarray:
    counts = np.asarray(counts)
    if counts.shape != (k,):
        raise ValueError(f"{name}: counts must have one entry per technique ({k}), got shape {counts.shape}")
    if not np.all(np.isfinite(counts.astype(float))) or np.any(counts <= 0) or np.any(counts != np.round(counts)):
        raise ValueError(f"{name}: counts must be positive integers, got {counts}")
    return counts.astype(np.int64)


def _names(techniques) -> tuple:
    return tuple(f"{i}: {type(t).__name__}" for i, t in enumerate(techniques))


class MultiSampleEstimator:
    """``<I> = sum_i 1/N_i sum_m F_i(z_im)`` with ``N_i = counts[i]`` paths of technique ``i`` (eq. 3.1).

    Configurations that :func:`misseries.fastpath.fused_plan` covers run in one fused numba
    kernel per batch (``fast=False`` forces the general path; both give the same bits).
    """

    def __init__(self, series, techniques, weighting, counts, batch_size: int = 1 << 15, fast: bool = True):
        check_compatible(series, techniques)
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"MultiSampleEstimator: batch_size must be a positive integer, got {batch_size}")
        self.series, self.techniques, self.weighting = series, list(techniques), weighting
        self.counts = _positive_counts(counts, len(self.techniques), "MultiSampleEstimator")
        self.batch_size = int(batch_size)
        self.fused = fused_plan(series, self.techniques, weighting) if fast else None

    def batches(self) -> list[tuple[int, int, int]]:
        """Every ``(technique, batch index, paths)`` of a full run."""
        out = []
        for i, n in enumerate(self.counts):
            for b in range(math.ceil(n / self.batch_size)):
                out.append((i, b, int(min(self.batch_size, n - b * self.batch_size))))
        return out

    def accumulate(self, seed, batches=None) -> Accumulator:
        """Run ``batches`` (default: all) and return their accumulator."""
        accumulator = Accumulator(len(self.techniques))
        weights_counts = self.counts.astype(float)
        for i, b, size in self.batches() if batches is None else batches:
            start = time.perf_counter()
            rng = batch_generator(seed, i, b)
            if self.fused is not None:
                estimates = self.fused(size, rng, i, weights_counts)
            else:
                paths = self.techniques[i].sample(size, rng)
                estimates = per_sample_estimates(self.series, self.techniques, self.weighting, weights_counts, paths, i)
            accumulator.add(i, estimates, time.perf_counter() - start)
        return accumulator

    def estimate(self, accumulator: Accumulator) -> Estimate:
        """The estimate of the samples in ``accumulator`` (each technique needs at least one)."""
        if np.any(accumulator.samples == 0):
            raise ValueError("MultiSampleEstimator.estimate: a technique has no samples in the accumulator")
        k = len(self.techniques)
        means = np.array([accumulator.mean(i) for i in range(k)])
        variances = np.array([accumulator.sample_variance(i) for i in range(k)])
        return Estimate(
            value=math.fsum(means),
            variance=math.fsum(variances / accumulator.samples),
            technique_values=means,
            technique_variances=variances,
            counts=accumulator.samples.copy(),
            seconds=accumulator.seconds,
            weighting=getattr(self.weighting, "name", str(self.weighting)),
            technique_names=_names(self.techniques),
        )

    def run(self, seed=None) -> Estimate:
        """All batches in this process."""
        return self.estimate(self.accumulate(seed))


class OneSampleEstimator:
    """One-sample MIS: each path picks technique ``i`` with probability ``c_i`` (eq. 3.12).

    The weighting is evaluated with the probabilities ``c`` in place of the counts, and each
    path's estimate is ``F_i(z) / c_i``; ``samples`` paths are drawn in all.
    """

    def __init__(self, series, techniques, weighting, probabilities, samples: int, batch_size: int = 1 << 15):
        check_compatible(series, techniques)
        c = np.asarray(probabilities, dtype=float)
        if c.shape != (len(techniques),) or not np.all(np.isfinite(c)) or np.any(c <= 0) or abs(c.sum() - 1) > 1e-12:
            raise ValueError(f"OneSampleEstimator: probabilities must be {len(techniques)} positive numbers summing to 1, got {c}")
        if int(samples) != samples or samples < 2:
            raise ValueError(f"OneSampleEstimator: samples must be an integer >= 2, got {samples}")
        self.series, self.techniques, self.weighting = series, list(techniques), weighting
        self.probabilities, self.samples, self.batch_size = c, int(samples), int(batch_size)

    def batches(self) -> list[tuple[int, int]]:
        """Every ``(batch index, paths)`` of a full run."""
        return [(b, min(self.batch_size, self.samples - b * self.batch_size))
                for b in range(math.ceil(self.samples / self.batch_size))]

    def accumulate(self, seed, batches=None) -> Accumulator:
        accumulator = Accumulator(len(self.techniques))
        for b, size in self.batches() if batches is None else batches:
            rng = batch_generator(seed, len(self.techniques), b)
            picked = rng.multinomial(size, self.probabilities)
            for i, n in enumerate(picked):
                if n == 0:
                    continue
                start = time.perf_counter()
                paths = self.techniques[i].sample(int(n), rng)
                estimates = per_sample_estimates(self.series, self.techniques, self.weighting, self.probabilities, paths, i)
                accumulator.add(i, estimates / self.probabilities[i], time.perf_counter() - start)
        return accumulator

    def estimate(self, accumulator: Accumulator) -> Estimate:
        n = int(accumulator.samples.sum())
        if n < 2:
            raise ValueError("OneSampleEstimator.estimate: need at least 2 samples")
        total, squares = accumulator.pooled()
        variance = max(math.fsum([squares, -total * (total / n)]), 0.0) / (n - 1)
        k = len(self.techniques)
        return Estimate(
            value=total / n,
            variance=variance / n,
            technique_values=np.array([accumulator.sum(i) / n for i in range(k)]),
            technique_variances=np.array([accumulator.sample_variance(i) for i in range(k)]),
            counts=accumulator.samples.copy(),
            seconds=accumulator.seconds,
            weighting=f"one-sample {getattr(self.weighting, 'name', self.weighting)}",
            technique_names=_names(self.techniques),
        )

    def run(self, seed=None) -> Estimate:
        return self.estimate(self.accumulate(seed))
