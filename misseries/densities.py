"""Building blocks of random-walk techniques: start densities, transitions, survival.

Every block is numpy-vectorized: points are arrays ``[m]`` on one-dimensional and discrete
domains, ``[m, d]`` otherwise. A *density* has ``sample(m, rng)`` and ``pdf(x)``; a
*transition* has ``sample(x_prev, rng)`` and ``pdf(x_prev, x)``; a *survival* has
``prob(x_prev)``. Write your own with these methods (e.g. a cosine lobe on the
:class:`~misseries.domains.Sphere`).

The piecewise-constant blocks (:class:`Histogram`, :class:`HistogramTransition`,
:class:`HistogramSurvival`, and :func:`Uniform` on an interval or a finite set) share one
grid description, so :class:`~misseries.techniques.RandomWalk` runs walks built only of
them in a numba kernel. On a finite set a histogram is a categorical distribution and a
histogram transition a Markov matrix.
"""

from __future__ import annotations

import math

import numpy as np

from misseries.domains import Box, Domain, FiniteSet, Sphere


def _grid(domain) -> tuple[float, float, bool]:
    """``(low, high, discrete)`` of a domain that supports piecewise-constant blocks."""
    if isinstance(domain, FiniteSet):
        return 0.0, float(domain.size), True
    if isinstance(domain, Box) and domain.dim == 1:
        return domain.low[0], domain.high[0], False
    raise ValueError(f"histogram blocks need an Interval or a FiniteSet, got {domain}")


def _probabilities(weights, name: str, axis: int = -1) -> np.ndarray:
    weights = np.asarray(weights, dtype=float)
    if weights.size == 0 or not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError(f"{name}: weights must be finite and non-negative")
    total = weights.sum(axis=axis, keepdims=True)
    if np.any(total <= 0):
        raise ValueError(f"{name}: every distribution needs a positive weight somewhere")
    return weights / total


def _cdf(probs: np.ndarray) -> np.ndarray:
    cdf = np.cumsum(probs, axis=-1)
    cdf[..., -1] = 1.0
    return cdf


class _Grid:
    """Shared bin arithmetic of the histogram blocks."""

    def __init__(self, domain, bins: int, name: str):
        self.domain = domain
        self.low, self.high, self.discrete = _grid(domain)
        if self.discrete and bins not in (1, domain.size):
            raise ValueError(f"{name}: on {domain} the table needs 1 or {domain.size} bins, got {bins}")
        self.bins = bins

    def bin_of(self, x: np.ndarray) -> np.ndarray:
        if self.bins == 1:
            return np.zeros(np.shape(x), dtype=np.int64)
        if self.discrete:
            return np.asarray(x, dtype=np.int64)
        scaled = (np.asarray(x, float) - self.low) * (1.0 / (self.high - self.low)) * self.bins
        return np.clip(scaled.astype(np.int64), 0, self.bins - 1)

    def inside(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return (x >= self.low) & ((x < self.high) if self.discrete else (x <= self.high))

    def cell_measure(self, bins: int) -> float:
        """Measure of one cell of a ``bins``-cell partition of the domain."""
        return 1.0 if self.discrete and bins > 1 else (self.high - self.low) / bins


class Histogram(_Grid):
    """Piecewise-constant density on an interval (equal bins), categorical on a finite set."""

    def __init__(self, domain: Domain, weights):
        probs = _probabilities(np.atleast_1d(weights), "Histogram")
        if probs.ndim != 1:
            raise ValueError(f"Histogram: weights must be one-dimensional, got shape {probs.shape}")
        super().__init__(domain, probs.size, "Histogram")
        if self.discrete and self.bins == 1 and domain.size > 1:
            probs = np.full(domain.size, 1.0 / domain.size)
            self.bins = domain.size
        self.probs = probs
        self.cdf = _cdf(probs)
        self.density = probs / self.cell_measure(self.bins)

    def sample(self, m: int, rng) -> np.ndarray:
        if self.bins == 1:
            cells = np.zeros(m, dtype=np.int64)
        else:
            cells = np.minimum(np.searchsorted(self.cdf, rng.random(m), side="right"), self.bins - 1)
        if self.discrete:
            return cells.astype(np.int64)
        return self.low + (cells + rng.random(m)) * ((self.high - self.low) / self.bins)

    def pdf(self, x: np.ndarray) -> np.ndarray:
        inside = self.inside(x)
        return np.where(inside, self.density[np.where(inside, self.bin_of(x), 0)], 0.0)


class HistogramTransition(_Grid):
    """``p(y | x)``: row ``bin(x)`` of ``table[rows, bins]``, a histogram in ``y``.

    On a finite set with ``rows = bins = size`` this is a Markov transition matrix.
    """

    def __init__(self, domain: Domain, table):
        table = np.asarray(table, dtype=float)
        if table.ndim != 2:
            raise ValueError(f"HistogramTransition: table must be [rows, bins], got shape {table.shape}")
        probs = _probabilities(table, "HistogramTransition")
        super().__init__(domain, probs.shape[1], "HistogramTransition")
        if self.discrete and self.bins != domain.size:
            raise ValueError(f"HistogramTransition: on {domain} the table needs {domain.size} columns, got {self.bins}")
        self.rows = _Grid(domain, probs.shape[0], "HistogramTransition rows")
        self.probs = probs
        self.cdf = _cdf(probs)
        self.density = probs / self.cell_measure(self.bins)

    def sample(self, x_prev: np.ndarray, rng) -> np.ndarray:
        cdf = self.cdf[self.rows.bin_of(x_prev)]
        u = rng.random(len(cdf))
        cells = np.minimum((cdf <= u[:, None]).sum(axis=1), self.bins - 1)
        if self.discrete:
            return cells.astype(np.int64)
        return self.low + (cells + rng.random(len(cdf))) * ((self.high - self.low) / self.bins)

    def pdf(self, x_prev: np.ndarray, x: np.ndarray) -> np.ndarray:
        inside = self.inside(x)
        cells = np.where(inside, self.bin_of(x), 0)
        return np.where(inside, self.density[self.rows.bin_of(x_prev), cells], 0.0)


class HistogramSurvival(_Grid):
    """Continuation probability ``probs[bin(x_prev)]``; one bin is a constant."""

    def __init__(self, domain: Domain, probs):
        probs = np.atleast_1d(np.asarray(probs, dtype=float))
        if probs.ndim != 1 or not np.all((probs >= 0) & (probs <= 1)):
            raise ValueError(f"HistogramSurvival: probs must be probabilities in [0, 1], got {probs}")
        super().__init__(domain, probs.size, "HistogramSurvival")
        self.probs = probs

    def prob(self, x_prev: np.ndarray) -> np.ndarray:
        return self.probs[self.bin_of(x_prev)]


class ConstantSurvival:
    """The same continuation probability everywhere, on any domain."""

    def __init__(self, probability: float):
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"survival must lie in [0, 1], got {probability}")
        self.probability = float(probability)
        self.probs = np.array([self.probability])

    def prob(self, x_prev: np.ndarray) -> np.ndarray:
        return np.full(len(x_prev), self.probability)


class Independent:
    """A transition that ignores the previous point: ``p(y | x) = density(y)``."""

    def __init__(self, density):
        self.density = density

    def sample(self, x_prev: np.ndarray, rng) -> np.ndarray:
        return self.density.sample(len(x_prev), rng)

    def pdf(self, x_prev: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self.density.pdf(x)


class _UniformBox:
    def __init__(self, domain: Box):
        self.domain = domain
        self.low, self.high = np.array(domain.low), np.array(domain.high)

    def sample(self, m: int, rng) -> np.ndarray:
        return self.low + rng.random((m, self.domain.dim)) * (self.high - self.low)

    def pdf(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float).reshape(-1, self.domain.dim)
        return np.where(self.domain.contains(x), 1.0 / self.domain.volume, 0.0)


class _UniformSphere:
    def __init__(self, domain: Sphere):
        self.domain = domain

    def sample(self, m: int, rng) -> np.ndarray:
        z = 1.0 - 2.0 * rng.random(m)
        phi = 2.0 * math.pi * rng.random(m)
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)

    def pdf(self, x: np.ndarray) -> np.ndarray:
        return np.where(self.domain.contains(x), 1.0 / (4.0 * math.pi), 0.0)


def Uniform(domain: Domain):
    """The uniform density on ``domain`` (interval, box, finite set or sphere)."""
    if isinstance(domain, FiniteSet) or (isinstance(domain, Box) and domain.dim == 1):
        return Histogram(domain, [1.0])
    if isinstance(domain, Box):
        return _UniformBox(domain)
    if isinstance(domain, Sphere):
        return _UniformSphere(domain)
    raise ValueError(f"Uniform: no uniform density for {domain}; write your own density")
