"""Random-walk techniques: a start density, a transition density and a survival probability.

Level 1 is reached with probability ``start_survival`` and drawn from ``start``; level
``k >= 2`` is reached with probability ``survival(x_{k-1})`` and drawn from
``transition(. | x_{k-1})`` (docs/theory.md eq. 2.1). Built only of the piecewise-constant
blocks of :mod:`misseries.densities` (and constant survival), sampling and density
evaluation run in numba; any other blocks run level by level in vectorized numpy.
"""

from __future__ import annotations

import numpy as np

from misseries.densities import ConstantSurvival, Histogram, HistogramSurvival, HistogramTransition, Independent
from misseries.paths import PathBatch
from misseries.rng import as_generator


class RandomWalk:
    """A random walk on one domain; see the module docstring.

    Parameters
    ----------
    domain : Domain
        The domain of every level.
    start, transition
        A density (``sample(m, rng)``, ``pdf(x)``) and a transition (``sample(x_prev, rng)``,
        ``pdf(x_prev, x)``); a density given as ``transition`` is used independently of the
        previous point.
    survival : float or object with ``prob(x_prev)``
        Continuation probability into level ``k >= 2``.
    start_survival : float
        Probability of drawing level 1 at all (default 1).
    depth : int or None
        Stop after this many levels; ``None`` is unbounded and needs ``survival < 1``.
    delta_levels : iterable of int
        Levels whose conditional is a Dirac delta (see :mod:`misseries.technique`).
    """

    def __init__(self, domain, start, transition, survival, start_survival: float = 1.0, depth=None,
                 delta_levels=()):
        if not 0.0 <= start_survival <= 1.0:
            raise ValueError(f"RandomWalk: start_survival must lie in [0, 1], got {start_survival}")
        if depth is not None and (int(depth) != depth or depth < 1):
            raise ValueError(f"RandomWalk: depth must be a positive integer or None, got {depth}")
        if not hasattr(transition, "pdf") or not hasattr(transition, "sample"):
            raise ValueError("RandomWalk: transition needs sample(x_prev, rng) and pdf(x_prev, x)")
        if not hasattr(start, "pdf") or not hasattr(start, "sample"):
            raise ValueError("RandomWalk: start needs sample(m, rng) and pdf(x)")
        if isinstance(transition, Histogram):
            transition = Independent(transition)
        if isinstance(survival, (int, float, np.floating)):
            if not 0.0 <= survival <= 1.0:
                raise ValueError(f"RandomWalk: survival must lie in [0, 1], got {survival}")
            survival = ConstantSurvival(float(survival))
        if not hasattr(survival, "prob"):
            raise ValueError("RandomWalk: survival must be a probability or have prob(x_prev)")
        if depth is None and isinstance(survival, (HistogramSurvival, ConstantSurvival)) and survival.probs.max() >= 1.0:
            raise ValueError("RandomWalk: an unbounded walk needs survival < 1 everywhere (give a depth)")
        self._domain = domain
        self.start, self.transition, self.survival = start, transition, survival
        self.start_survival = float(start_survival)
        self.depth = None if depth is None else int(depth)
        self.delta_levels = frozenset(int(level) for level in delta_levels)
        self._tables = self._grid_tables()

    @property
    def grid_tables(self) -> dict | None:
        """The arrays of the numba kernels, or ``None`` when a block is not piecewise constant."""
        return self._tables

    def domain(self, level: int):
        if level < 1 or (self.depth is not None and level > self.depth):
            raise ValueError(f"RandomWalk.domain: level must lie in [1, {self.depth}], got {level}")
        return self._domain

    def _grid_tables(self):
        """The arrays of the numba kernels, or ``None`` when a block is not piecewise constant."""
        transition = self.transition
        if isinstance(transition, Independent) and isinstance(transition.density, Histogram):
            d = transition.density
            cdf, density = d.cdf[None, :], d.density[None, :]
        elif isinstance(transition, HistogramTransition):
            cdf, density = transition.cdf, transition.density
        else:
            return None
        if not isinstance(self.start, Histogram) or not isinstance(self.survival, (HistogramSurvival, ConstantSurvival)):
            return None
        s = self.start
        return dict(low=s.low, high=s.high, discrete=s.discrete, start_survival=self.start_survival,
                    start_cdf=s.cdf, start_density=s.density, transition_cdf=np.ascontiguousarray(cdf),
                    transition_density=np.ascontiguousarray(density), survival=self.survival.probs,
                    depth=self.depth or 0)

    def _as_batch(self, points: np.ndarray, length: np.ndarray) -> PathBatch:
        if self._domain.discrete:
            points = points.astype(np.int64)
        return PathBatch(points, length)

    def sample(self, n: int, rng) -> PathBatch:
        if int(n) != n or n < 0:
            raise ValueError(f"RandomWalk.sample: n must be a non-negative integer, got {n}")
        rng = as_generator(rng)
        t = self._tables
        if t is not None:
            from misseries.kernels.walk import sample_walks

            points, length = sample_walks(int(n), rng, t["low"], t["high"], t["discrete"], t["start_survival"],
                                          t["start_cdf"], t["transition_cdf"], t["survival"], t["depth"])
            return self._as_batch(points, length)
        return self._sample_numpy(int(n), rng)

    def _sample_numpy(self, n: int, rng) -> PathBatch:
        dim = self._domain.dim
        rows = np.flatnonzero(rng.random(n) < self.start_survival)
        x = self.start.sample(rows.size, rng)
        levels = []
        while rows.size:
            levels.append((rows, x))
            if self.depth is not None and len(levels) >= self.depth:
                break
            keep = rng.random(rows.size) < self.survival.prob(x)
            rows, x = rows[keep], x[keep]
            x = self.transition.sample(x, rng)
        dtype = np.int64 if self._domain.discrete else float
        points = np.zeros((n, len(levels), dim), dtype=dtype)
        length = np.zeros(n, dtype=np.int64)
        for j, (rows, x) in enumerate(levels):
            points[rows, j] = np.reshape(x, (rows.size, dim))
            length[rows] = j + 1
        return PathBatch(points, length)

    def _point(self, batch: PathBatch, rows: np.ndarray, j: int) -> np.ndarray:
        x = batch.points[rows, j]
        return x[:, 0] if self._domain.dim == 1 else x

    def _densities(self, batch: PathBatch) -> tuple[np.ndarray, np.ndarray]:
        prefix = np.zeros((batch.n, batch.depth))
        stop = np.ones(batch.n)
        t = self._tables
        if t is not None and batch.dim == 1:
            from misseries.kernels.walk import walk_densities

            walk_densities(batch.points.astype(float, copy=False), batch.length, t["low"], t["high"], t["discrete"],
                           t["start_survival"], t["start_density"], t["transition_density"], t["survival"],
                           t["depth"], prefix, stop)
            return prefix, stop
        stop[batch.length == 0] = 1.0 - self.start_survival
        rows = np.flatnonzero(batch.length > 0)
        if rows.size == 0:
            return prefix, stop
        x = self._point(batch, rows, 0)
        density = self.start_survival * self.start.pdf(x)
        prefix[rows, 0] = density
        ends = batch.length[rows] == 1
        for j in range(1, batch.depth + 1):
            if self.depth is None or j < self.depth:
                stop[rows[ends]] = 1.0 - self.survival.prob(x[ends])
            keep = batch.length[rows] > j
            rows, density, previous = rows[keep], density[keep], x[keep]
            if rows.size == 0:
                break
            x = self._point(batch, rows, j)
            if self.depth is not None and j >= self.depth:
                density = np.zeros(rows.size)
            else:
                density = density * self.survival.prob(previous) * self.transition.pdf(previous, x)
            prefix[rows, j] = density
            ends = batch.length[rows] == j + 1
        return prefix, stop

    def prefix_pdf(self, batch: PathBatch) -> np.ndarray:
        return self._densities(batch)[0]

    def stop_prob(self, batch: PathBatch) -> np.ndarray:
        return self._densities(batch)[1]
