"""The contract tests that every technique must pass, as a reusable pytest mixin.

Subclass :class:`TechniqueContract` in a test module (the subclass's name must start with
``Test``) and give it ``make_technique()``; optionally ``make_other()``, a second technique
on the same levels whose paths the first must evaluate::

    class TestMyWalk(TechniqueContract):
        def make_technique(self):
            return RandomWalk(Interval(0, 1), Uniform(Interval(0, 1)), Uniform(Interval(0, 1)), 0.5)

The checks: the protocol's attributes; shapes, padding and domains of sampled paths;
determinism under a seed; prefix densities and stopping probabilities well formed, positive
on the technique's own paths and zero beyond its depth; empty paths; and *consistency of
the densities with the sampler*: an exact chi-square test of complete paths on finite sets,
a chi-square test of ``(x_1, x_2)`` against ``P_2`` (or of ``x_1`` against ``P_1``) on
intervals, squares and the sphere (:mod:`misseries.testing.chi2`). Each statistical check
fails with probability below ``false_failure`` (1e-7) when the technique is right.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import stats

from misseries.domains import Box, FiniteSet, Sphere
from misseries.paths import PathBatch
from misseries.technique import Technique, checked_prefix_pdf, checked_stop_prob
from misseries.testing.chi2 import PlanarDomain, SphericalDomain, chi2_test


class TechniqueContract:
    """Mixin of contract tests; see the module docstring."""

    n_paths = 20_000
    seed = 20261213
    false_failure = 1e-7
    chi2_resolution = (16, 16)

    def make_technique(self):
        raise NotImplementedError("a TechniqueContract subclass must define make_technique()")

    def make_other(self):
        """Another technique on the same levels (``None``: skip the cross-evaluation check)."""
        return None

    # -- helpers ---------------------------------------------------------------------------
    def _sample(self, n=None, seed=None):
        technique = self.make_technique()
        n = self.n_paths if n is None else n
        return technique, technique.sample(n, np.random.default_rng(self.seed if seed is None else seed))

    def _levels(self, technique, batch):
        return technique.depth if technique.depth is not None else max(batch.depth, 1)

    # -- the contract ----------------------------------------------------------------------
    def test_protocol(self):
        technique = self.make_technique()
        assert isinstance(technique, Technique), "missing depth, delta_levels, domain, sample, prefix_pdf or stop_prob"
        assert technique.depth is None or (int(technique.depth) == technique.depth and technique.depth >= 1)
        assert all(int(level) >= 1 for level in technique.delta_levels)

    def test_sample_shapes_and_padding(self):
        technique, batch = self._sample(500)
        assert isinstance(batch, PathBatch)
        assert batch.n == 500
        assert batch.length.min(initial=0) >= 0
        if technique.depth is not None:
            assert batch.depth <= technique.depth
            assert batch.length.max(initial=0) <= technique.depth
        assert np.all(batch.points[~batch.mask] == 0), "padding beyond a path's length must be zero"
        empty = technique.sample(0, np.random.default_rng(1))
        assert empty.n == 0

    def test_points_lie_in_their_domains(self):
        technique, batch = self._sample(2000)
        for j in range(batch.depth):
            rows = batch.length > j
            domain = technique.domain(j + 1)
            x = batch.points[rows, j, : domain.dim]
            assert np.all(domain.contains(x)), f"level {j + 1}: points outside {domain}"
            if domain.discrete:
                assert batch.points.dtype.kind in "iu", "discrete levels must hold integer indices"

    def test_deterministic_under_a_seed(self):
        _, first = self._sample(1000, seed=7)
        _, second = self._sample(1000, seed=7)
        np.testing.assert_array_equal(first.points, second.points)
        np.testing.assert_array_equal(first.length, second.length)

    def test_densities_are_well_formed(self):
        technique, batch = self._sample(2000)
        pdf = checked_prefix_pdf(technique, batch)
        stop = checked_stop_prob(technique, batch)
        raw = np.asarray(technique.prefix_pdf(batch))
        assert np.all(raw[~batch.mask] == 0), "prefix_pdf must be zero beyond each path's length"
        own = pdf[batch.mask]
        assert np.all(own > 0), "a technique's own paths must have positive prefix densities"
        if technique.depth is not None:
            assert np.all(stop[batch.length == technique.depth] == 1.0), "stop_prob must be 1 at the depth"
        assert np.all(stop * np.where(batch.length > 0, pdf[np.arange(batch.n), np.maximum(batch.length - 1, 0)], 1) > 0), \
            "a drawn path must have a positive probability (prefix density times stop probability)"

    def test_empty_paths(self):
        technique = self.make_technique()
        batch = PathBatch(np.zeros((3, 0, technique.domain(1).dim)), np.zeros(3, dtype=np.int64))
        assert checked_prefix_pdf(technique, batch).shape == (3, 0)
        stop = checked_stop_prob(technique, batch)
        assert np.all(stop == stop[0])

    def test_zero_density_beyond_depth(self):
        technique, batch = self._sample(200)
        if technique.depth is None:
            return
        longest = np.flatnonzero(batch.length == technique.depth)
        if longest.size == 0:
            return
        extended = batch.padded(technique.depth + 1)
        points = extended.points.copy()
        points[longest, technique.depth] = points[longest, technique.depth - 1]
        length = extended.length.copy()
        length[longest] += 1
        longer = PathBatch(points, length)
        pdf = checked_prefix_pdf(technique, longer)
        assert np.all(pdf[longest, technique.depth] == 0), "levels beyond the depth must have density 0"

    def test_cross_evaluation(self):
        other = self.make_other()
        if other is None:
            return
        technique = self.make_technique()
        batch = other.sample(2000, np.random.default_rng(self.seed + 1))
        pdf = checked_prefix_pdf(technique, batch)
        checked_stop_prob(technique, batch)
        assert pdf.shape == (batch.n, batch.depth)

    def test_densities_match_sampling(self):
        technique, batch = self._sample()
        domain = technique.domain(1)
        if isinstance(domain, FiniteSet):
            self._check_discrete(technique, batch)
        elif isinstance(domain, (Box, Sphere)) and domain.dim <= 3:
            self._check_continuous(technique, batch, domain)

    def _check_discrete(self, technique, batch):
        levels = self._levels(technique, batch) if technique.depth is not None else min(batch.depth, 3)
        sizes = [technique.domain(j).size for j in range(1, levels + 1)]
        if sum(math.prod(sizes[:k]) for k in range(levels + 1)) > 5000:
            return
        rows, lengths = [], []
        for k in range(levels + 1):
            for prefix in itertools.product(*[range(s) for s in sizes[:k]]):
                rows.append(list(prefix) + [0] * (levels - k))
                lengths.append(k)
        paths = PathBatch(np.array(rows, dtype=np.int64).reshape(len(rows), levels, 1), np.array(lengths))
        pdf = checked_prefix_pdf(technique, paths)
        stop = checked_stop_prob(technique, paths)
        last = np.maximum(paths.length - 1, 0)
        q = np.where(paths.length > 0, pdf[np.arange(paths.n), last], 1.0) * stop
        if technique.depth is None:
            q = np.append(q, max(0.0, 1.0 - q.sum()))
        key = {tuple(r[:k]): i for i, (r, k) in enumerate(zip(rows, lengths))}
        observed = np.zeros(q.size)
        for point, k in zip(batch.points[:, :, 0], batch.length):
            observed[key.get(tuple(point[:k]), q.size - 1) if k <= levels else q.size - 1] += 1
        expected = q * batch.n
        assert np.all(observed[expected == 0] == 0), "paths were drawn where the technique's probability is zero"
        keep = expected > 0
        observed, expected = observed[keep], expected[keep]
        small = expected < 5
        if small.any():
            observed = np.append(observed[~small], observed[small].sum())
            expected = np.append(expected[~small], expected[small].sum())
        if observed.size < 2:
            return
        p = stats.chisquare(observed, expected * observed.sum() / expected.sum()).pvalue
        assert p > self.false_failure, f"path frequencies disagree with prefix_pdf * stop_prob (p = {p:.3g})"

    def _check_continuous(self, technique, batch, domain):
        two_levels = domain.dim == 1 and (technique.depth is None or technique.depth >= 2)
        if isinstance(domain, Sphere):
            chart, levels = SphericalDomain(), 1
        elif domain.dim == 1 and two_levels:
            chart, levels = PlanarDomain(bounds=((domain.low[0], domain.high[0]),) * 2), 2
        elif domain.dim <= 2:
            bounds = ((domain.low[0], domain.high[0]), (domain.low[-1], domain.high[-1]))
            chart, levels = PlanarDomain(bounds=bounds), 1
        else:
            return
        rng = np.random.default_rng(self.seed + 2)

        def sample(n):
            paths = technique.sample(n, rng)
            out = np.full((n, 2 if not isinstance(domain, Sphere) else 3), np.nan)
            reached = paths.length >= levels
            if levels == 2:
                out[reached] = paths.points[reached, :2, 0]
            elif domain.dim == 1:
                out[reached, 0] = paths.points[reached, 0, 0]
                out[reached, 1] = domain.low[0] + rng.random(reached.sum()) * (domain.high[0] - domain.low[0])
            else:
                out[reached] = paths.points[reached, 0, : out.shape[1]]
            return out

        def pdf(points):
            m = len(points)
            if levels == 2:
                batch_points = points[:, :2, None]
            elif domain.dim == 1:
                batch_points = points[:, :1, None]
            else:
                batch_points = points[:, None, : domain.dim]
            values = checked_prefix_pdf(technique, PathBatch(batch_points, np.full(m, levels)))[:, levels - 1]
            if levels == 1 and domain.dim == 1:
                values = values / (domain.high[0] - domain.low[0])
            return values

        result = chi2_test(sample, pdf, chart, self.n_paths, resolution=self.chi2_resolution, alpha=self.false_failure)
        assert result.passed, result.message
