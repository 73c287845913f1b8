"""Discrete techniques whose every conditional is a table over the whole prefix.

Level ``k`` of a :class:`TabulatedTechnique` is given by ``continue_prob[k-1]`` with shape
``(n_1, ..., n_{k-1})`` (a scalar for level 1), the probability ``s_k(x_<k)`` of reaching the
level, and ``conditional[k-1]`` with shape ``(n_1, ..., n_k)``, the distribution
``p_k(x_k | x_<k)`` over the last axis (docs/theory.md eq. 2.1). This is the most general
technique on finite sets of bounded depth: the exact engine and the hypothesis strategies
of :mod:`misseries.testing` are built on it.
"""

from __future__ import annotations

import numpy as np

from misseries.domains import FiniteSet
from misseries.paths import PathBatch
from misseries.rng import as_generator


class TabulatedTechnique:
    """A technique on finite sets given by tables; see the module docstring."""

    def __init__(self, continue_prob, conditional, delta_levels=()):
        if len(continue_prob) != len(conditional) or not conditional:
            raise ValueError("TabulatedTechnique: need one continue_prob and one conditional per level")
        self.continue_prob, self.conditional = [], []
        shape: tuple[int, ...] = ()
        for k, (s, p) in enumerate(zip(continue_prob, conditional), start=1):
            s, p = np.asarray(s, dtype=float), np.asarray(p, dtype=float)
            if s.shape != shape:
                raise ValueError(f"TabulatedTechnique: continue_prob[{k - 1}] must have shape {shape}, got {s.shape}")
            if not np.all((s >= 0.0) & (s <= 1.0)):
                raise ValueError(f"TabulatedTechnique: continue_prob[{k - 1}] must lie in [0, 1]")
            if p.ndim != k or p.shape[:-1] != shape or p.shape[-1] < 1:
                raise ValueError(f"TabulatedTechnique: conditional[{k - 1}] must have shape {shape} + (n_{k},), got {p.shape}")
            if not np.all(np.isfinite(p)) or np.any(p < 0.0):
                raise ValueError(f"TabulatedTechnique: conditional[{k - 1}] must be finite and non-negative")
            sums = p.sum(axis=-1)
            if np.any((s > 0) & (np.abs(sums - 1.0) > 1e-9)):
                raise ValueError(
                    f"TabulatedTechnique: conditional[{k - 1}] must sum to 1 over its last axis wherever the level is reached"
                )
            self.continue_prob.append(s)
            self.conditional.append(p)
            shape = p.shape
        self.sizes = shape
        self.depth = len(self.conditional)
        self.delta_levels = frozenset(int(level) for level in delta_levels)
        self._cdf = [np.cumsum(p, axis=-1) for p in self.conditional]

    def domain(self, level: int) -> FiniteSet:
        if int(level) != level or not 1 <= level <= self.depth:
            raise ValueError(f"TabulatedTechnique.domain: level must lie in [1, {self.depth}], got {level}")
        return FiniteSet(self.sizes[level - 1])

    def sample(self, n: int, rng) -> PathBatch:
        if int(n) != n or n < 0:
            raise ValueError(f"TabulatedTechnique.sample: n must be a non-negative integer, got {n}")
        rng = as_generator(rng)
        points = np.zeros((int(n), self.depth, 1), dtype=np.int64)
        length = np.zeros(int(n), dtype=np.int64)
        rows = np.arange(int(n))
        for k in range(self.depth):
            prefix = tuple(points[rows, :k, 0].T)
            rows = rows[rng.random(rows.size) < self.continue_prob[k][prefix]]
            if rows.size == 0:
                break
            cdf = np.broadcast_to(self._cdf[k][tuple(points[rows, :k, 0].T)], (rows.size, self.sizes[k]))
            u = rng.random(rows.size) * cdf[:, -1]
            points[rows, k, 0] = np.minimum((cdf <= u[:, None]).sum(axis=1), self.sizes[k] - 1)
            length[rows] = k + 1
        return PathBatch(points[:, : max(int(length.max(initial=0)), 0)], length)

    def _inside(self, batch: PathBatch, rows: np.ndarray, k: int) -> np.ndarray:
        x = batch.points[rows, k, 0]
        return (x >= 0) & (x < self.sizes[k])

    def prefix_pdf(self, batch: PathBatch) -> np.ndarray:
        depth = min(batch.depth, self.depth)
        out = np.zeros((batch.n, batch.depth))
        density = np.ones(batch.n)
        index = batch.points[:, :, 0].astype(np.int64)
        for k in range(depth):
            rows = np.flatnonzero((batch.length > k) & (density > 0))
            inside = np.all((index[rows, : k + 1] >= 0) & (index[rows, : k + 1] < np.array(self.sizes[: k + 1])), axis=1)
            rows = rows[inside]
            factor = np.zeros(batch.n)
            prefix = tuple(index[rows, :k].T)
            factor[rows] = self.continue_prob[k][prefix] * self.conditional[k][tuple(index[rows, : k + 1].T)]
            density = density * factor
            out[:, k] = np.where(batch.length > k, density, 0.0)
        return out

    def stop_prob(self, batch: PathBatch) -> np.ndarray:
        stop = np.ones(batch.n)
        index = batch.points[:, :, 0].astype(np.int64)
        for k in range(self.depth):
            rows = np.flatnonzero(batch.length == k)
            if rows.size == 0:
                continue
            inside = np.all((index[rows, :k] >= 0) & (index[rows, :k] < np.array(self.sizes[:k], dtype=np.int64)), axis=1)
            rows = rows[inside]
            stop[rows] = 1.0 - self.continue_prob[k][tuple(index[rows, :k].T)]
        return stop
