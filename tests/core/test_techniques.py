import math

import numpy as np
import pytest

from misseries import (
    FiniteSet, Histogram, HistogramSurvival, HistogramTransition, Interval, Mixture, PathBatch, RandomWalk,
    Sphere, TabulatedTechnique, Uniform, check_compatible, path_probabilities, prefix_pdfs,
)
from misseries.densities import Independent
from misseries.testing import TechniqueContract
from tests.core.problems import counterexample, fredholm

UNIT = Interval(0.0, 1.0)


class _Wrapped:
    """A density the fast kernels do not know, to force the vectorized-numpy path."""

    def __init__(self, inner):
        self.inner = inner

    def sample(self, *args):
        return self.inner.sample(*args)

    def pdf(self, *args):
        return self.inner.pdf(*args)


def shaped_walk(depth=None, wrap=False):
    start = Histogram(UNIT, [1.0, 3.0, 0.0, 2.0])
    transition = HistogramTransition(UNIT, [[1.0, 0.0, 2.0, 1.0, 0.5, 1.0, 1.0, 3.0], [2.0, 1.0, 1.0, 0.0, 0.0, 1.0, 3.0, 1.0]])
    survival = HistogramSurvival(UNIT, [0.8, 0.3, 0.6])
    if wrap:
        start, transition, survival = _Wrapped(start), _Wrapped(transition), _Wrapped(survival)
        survival.prob = survival.inner.prob
    return RandomWalk(UNIT, start, transition, survival, start_survival=0.9, depth=depth)


class TestShapedWalk(TechniqueContract):
    def make_technique(self):
        return shaped_walk()

    def make_other(self):
        return fredholm()[1][0]


class TestShapedWalkNumpyPath(TechniqueContract):
    def make_technique(self):
        return shaped_walk(depth=3, wrap=True)


class TestMarkovWalk(TechniqueContract):
    def make_technique(self):
        domain = FiniteSet(3)
        matrix = [[0.2, 0.8, 0.0], [0.5, 0.0, 0.5], [0.0, 0.0, 1.0]]
        return RandomWalk(domain, Histogram(domain, [0.5, 0.0, 0.5]), HistogramTransition(domain, matrix),
                          HistogramSurvival(domain, [0.5, 1.0, 0.25]), depth=4)


class TestSphereWalk(TechniqueContract):
    def make_technique(self):
        return RandomWalk(Sphere(), Uniform(Sphere()), Independent(Uniform(Sphere())), 0.6)


class TestTabulated(TechniqueContract):
    def make_technique(self):
        return counterexample()[1][1]

    def make_other(self):
        return counterexample()[1][0]


class TestMixture(TechniqueContract):
    def make_technique(self):
        return Mixture(fredholm()[1], [0.3, 0.7])


def test_fast_and_numpy_paths_agree_on_densities():
    batch = shaped_walk(depth=3).sample(3000, np.random.default_rng(5))
    fast, slow = shaped_walk(depth=3), shaped_walk(depth=3, wrap=True)
    assert fast._tables is not None and slow._tables is None
    np.testing.assert_allclose(fast.prefix_pdf(batch), slow.prefix_pdf(batch), rtol=1e-14)
    np.testing.assert_allclose(fast.stop_prob(batch), slow.stop_prob(batch), rtol=1e-14)


def test_counterexample_path_probabilities_sum_to_one():
    series, techniques, _ = counterexample()
    batch = PathBatch(np.array([[[0], [0]], [[0], [1]], [[1], [0]], [[1], [1]], [[0], [0]], [[1], [0]]]),
                      np.array([2, 2, 2, 2, 1, 1]))
    q = path_probabilities(techniques, batch)
    np.testing.assert_allclose(q.sum(axis=1), [1.0, 1.0], rtol=1e-14)
    np.testing.assert_allclose(q[1], [0.135, 0.015, 0.056, 0.084, 0.15, 0.56], rtol=1e-14)


def test_delta_levels_zero_the_densities_of_other_measures():
    walk = shaped_walk()
    delta = RandomWalk(UNIT, walk.start, walk.transition, walk.survival, start_survival=0.9, delta_levels=[2])
    batch = walk.sample(100, np.random.default_rng(2))
    pdfs = prefix_pdfs([walk, delta], batch, drawn_by=0)
    assert np.all(pdfs[1][:, 1:] == 0) and np.all(pdfs[1][:, 0] == pdfs[0][:, 0])


def test_mixture_labels_follow_shares():
    mixture = Mixture(fredholm()[1], [0.25, 0.75])
    _, labels = mixture.sample_labeled(40000, np.random.default_rng(9))
    share = labels.mean()
    sigma = math.sqrt(0.25 * 0.75 / 40000)
    assert abs(share - 0.75) < 6 * sigma  # false failure about 2e-9


def test_check_compatible_rejects_mismatched_levels():
    series, techniques, _ = counterexample()
    check_compatible(series, techniques)
    with pytest.raises(ValueError, match="level 1"):
        check_compatible(series, [TabulatedTechnique([1.0, np.ones(3)], [np.full(3, 1 / 3), np.full((3, 2), 0.5)])])
    with pytest.raises(ValueError, match="unbounded"):
        check_compatible(series, [shaped_walk()])
    with pytest.raises(ValueError, match="Technique protocol"):
        check_compatible(series, [object()])


def test_bad_technique_input():
    with pytest.raises(ValueError, match="survival"):
        RandomWalk(UNIT, Uniform(UNIT), Uniform(UNIT), survival=1.5)
    with pytest.raises(ValueError, match="unbounded"):
        RandomWalk(UNIT, Uniform(UNIT), Uniform(UNIT), survival=1.0)
    with pytest.raises(ValueError, match="weights"):
        Histogram(UNIT, [1.0, -1.0])
    with pytest.raises(ValueError, match="continue_prob\\[0\\]"):
        TabulatedTechnique([1.2], [[0.5, 0.5]])
    with pytest.raises(ValueError, match="sum to 1"):
        TabulatedTechnique([1.0], [[0.5, 0.4]])
    with pytest.raises(ValueError, match="n must be"):
        shaped_walk().sample(-1, 0)


class _Skewed:
    """Wraps a technique and misreports its prefix densities by a factor at level 2."""

    def __init__(self, inner, factor):
        self.inner, self.factor = inner, factor
        self.depth, self.delta_levels = inner.depth, inner.delta_levels

    def domain(self, level):
        return self.inner.domain(level)

    def sample(self, n, rng):
        return self.inner.sample(n, rng)

    def stop_prob(self, batch):
        return self.inner.stop_prob(batch)

    def prefix_pdf(self, batch):
        pdf = self.inner.prefix_pdf(batch).copy()
        pdf[:, 1:] *= self.factor
        return pdf


@pytest.mark.parametrize("make", [lambda: counterexample()[1][1], shaped_walk])
def test_contract_catches_densities_that_disagree_with_sampling(make):
    contract = TestShapedWalk()
    contract.make_technique = lambda: _Skewed(make(), 1.1)
    with pytest.raises(AssertionError):
        contract.test_densities_match_sampling()
    contract.make_technique = lambda: _Skewed(make(), 1.0)
    contract.test_densities_match_sampling()
