"""The exact engine: expectation and variance of an estimator by enumeration, no sampling.

For a series whose levels are finite sets and whose depth is bounded, every complete path
``z`` (length ``K = 0..J``) is enumerated once. With the probability ``q_i(z)`` of each path
under each technique (eq. 2.3) and the per-path estimate ``F_i(z) = sum_j c_ij(z)`` of a
weighting (eq. 3.1), the combined estimator with counts ``N_i`` has (eq. 4.1-4.2)

    E = sum_i sum_z q_i(z) F_i(z),    Var = sum_i (1/N_i) Var_{q_i}[F_i].

The per-path arrays (:attr:`ExactProblem.pdfs`, :attr:`~ExactProblem.terms`,
:attr:`~ExactProblem.path_probs`) are public, so that the variance can be re-evaluated for
many count vectors and weightings (allocation does that). A configuration cannot be unbiased
where a term is non-zero and every sampled technique's density is zero (eq. 4.3):
:meth:`ExactProblem.uncovered` finds those prefixes.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from misseries.heuristics import estimates as weighted_estimates
from misseries.paths import PathBatch
from misseries.series import check_terms
from misseries.technique import check_compatible, path_probabilities, prefix_pdfs


@dataclass(frozen=True)
class ExactResult:
    """Exact moments of one estimator configuration."""

    expectation: float
    variance: float
    value: float
    technique_means: np.ndarray
    technique_variances: np.ndarray
    counts: np.ndarray
    covered: bool

    @property
    def bias(self) -> float:
        """``expectation - value``."""
        return self.expectation - self.value

    def __str__(self) -> str:
        note = "" if self.covered else " (not covered: cannot be unbiased)"
        return f"E = {self.expectation:.6g} for I = {self.value:.6g}, bias {self.bias:.3g}, Var = {self.variance:.6g}{note}"


def enumerate_paths(sizes: list[int]) -> PathBatch:
    """Every path of length ``0..len(sizes)`` over finite sets of the given sizes, padded."""
    depth = len(sizes)
    rows, lengths = [], []
    for k in range(depth + 1):
        for prefix in itertools.product(*[range(s) for s in sizes[:k]]):
            rows.append(list(prefix) + [0] * (depth - k))
            lengths.append(k)
    points = np.array(rows, dtype=np.int64).reshape(len(rows), depth, 1)
    return PathBatch(points, np.array(lengths, dtype=np.int64))


class ExactProblem:
    """All complete paths of a discrete, bounded series with every technique evaluated on them.

    Attributes
    ----------
    batch : PathBatch
        Every complete path, once.
    terms : ndarray [n, J]
        ``L_j`` along each path.
    pdfs : ndarray [k, n, J]
        Prefix densities ``P_kj`` of each technique (eq. 2.2).
    path_probs : ndarray [k, n]
        Probability ``q_k`` of each complete path (eq. 2.3); each row sums to one.
    value : float
        The exact value ``I`` of the series.
    """

    def __init__(self, series, techniques, max_paths: int = 1_000_000):
        check_compatible(series, techniques)
        if series.depth is None:
            raise ValueError("ExactProblem: the series must have a bounded depth")
        domains = [series.domain(j) for j in range(1, series.depth + 1)]
        if not all(d.discrete for d in domains):
            raise ValueError("ExactProblem: every level of the series must be a finite set")
        sizes = [d.size for d in domains]
        count = sum(math.prod(sizes[:k]) for k in range(len(sizes) + 1))
        if count > max_paths:
            raise ValueError(f"ExactProblem: {count} paths exceed max_paths = {max_paths}")
        self.series = series
        self.techniques = list(techniques)
        self.batch = enumerate_paths(sizes)
        alive = self.batch.mask
        self.terms = np.where(alive, check_terms(series.terms(self.batch), self.batch, type(series).__name__), 0.0)
        self.pdfs = np.where(alive, prefix_pdfs(self.techniques, self.batch), 0.0)
        self.path_probs = path_probabilities(self.techniques, self.batch, self.pdfs)
        totals = self.path_probs.sum(axis=1)
        for i, total in enumerate(totals):
            if abs(total - 1.0) > 1e-9:
                raise ValueError(f"ExactProblem: the path probabilities of techniques[{i}] sum to {total}, not 1")
        ends = self.batch.length > 0
        last = np.maximum(self.batch.length - 1, 0)
        self._last_terms = np.where(ends, self.terms[np.arange(self.batch.n), last], 0.0)
        self._last_pdfs = np.where(ends, self.pdfs[:, np.arange(self.batch.n), last], 0.0)
        self.value = float(math.fsum(self._last_terms))

    def _counts(self, counts) -> np.ndarray:
        counts = np.asarray(counts, dtype=float)
        if counts.shape != (len(self.techniques),):
            raise ValueError(f"counts must have one entry per technique ({len(self.techniques)}), got {counts.shape}")
        if not np.all(np.isfinite(counts)) or np.any(counts < 0) or not counts.sum() > 0:
            raise ValueError(f"counts must be finite, non-negative and not all zero, got {counts}")
        return counts

    def uncovered(self, counts=None) -> np.ndarray:
        """Rows of :attr:`batch` whose last term is non-zero where every sampled technique's density is zero.

        Each such path's length ``K`` and points name one prefix ``(x_1..x_K)`` whose term
        ``L_K`` no technique (with a positive count) can reach: no weighting is unbiased then.
        """
        used = np.ones(len(self.techniques), bool) if counts is None else self._counts(counts) > 0
        return np.flatnonzero((self._last_terms != 0.0) & np.all(self._last_pdfs[used] == 0.0, axis=0))

    def estimates(self, weighting, counts) -> np.ndarray:
        """``F[k, n]``: the estimate ``sum_j c_kj`` of each path had technique ``k`` drawn it (0 where ``q_k = 0``)."""
        counts = self._counts(counts)
        out = np.zeros((len(self.techniques), self.batch.n))
        for i in range(len(self.techniques)):
            rows = np.flatnonzero(self.path_probs[i] > 0)
            out[i, rows] = weighted_estimates(weighting, self.pdfs[:, rows], self.terms[rows], counts,
                                              self.batch.length[rows], i)
        return out

    def moments(self, weighting, counts) -> ExactResult:
        """Exact expectation and variance of the estimator with ``weighting`` and ``counts`` (eq. 4.1-4.2)."""
        counts = self._counts(counts)
        estimates = self.estimates(weighting, counts)
        used = counts > 0
        means = np.einsum("kn,kn->k", self.path_probs, estimates)
        second = np.einsum("kn,kn->k", self.path_probs, estimates**2)
        variances = np.maximum(second - means**2, 0.0)
        expectation = float(math.fsum(means[used]))
        variance = float(math.fsum(variances[used] / counts[used]))
        return ExactResult(
            expectation=expectation,
            variance=variance,
            value=self.value,
            technique_means=np.where(used, means, 0.0),
            technique_variances=np.where(used, variances, 0.0),
            counts=counts,
            covered=self.uncovered(counts).size == 0,
        )

    def one_sample_moments(self, weighting, probabilities) -> ExactResult:
        """Exact moments of one sample of one-sample MIS with selection ``probabilities`` (eq. 3.12).

        The weighting is evaluated with the probabilities in place of counts; the result's
        ``variance`` is that of a single sample (divide by the number of samples).
        """
        c = self._counts(probabilities)
        if abs(c.sum() - 1.0) > 1e-12:
            raise ValueError(f"probabilities must sum to 1, got {c.sum()}")
        estimates = self.estimates(weighting, c)
        used = c > 0
        scaled = np.divide(estimates, c[:, None], out=np.zeros_like(estimates), where=used[:, None])
        means = np.einsum("kn,kn->k", self.path_probs, estimates)
        second = c @ np.einsum("kn,kn->k", self.path_probs, scaled**2)
        expectation = float(math.fsum(means[used]))
        return ExactResult(
            expectation=expectation,
            variance=max(second - expectation**2, 0.0),
            value=self.value,
            technique_means=np.where(used, means, 0.0),
            technique_variances=np.zeros_like(means),
            counts=c,
            covered=self.uncovered(c).size == 0,
        )

    def variance(self, weighting, counts) -> float:
        """Exact variance only; cheap enough to call for many count vectors."""
        return self.moments(weighting, counts).variance
