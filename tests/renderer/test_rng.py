"""Counter-based random numbers: pure functions of their counters, uniform, independent.

Statistical checks use fixed counters; a correct generator fails one with probability
below 1e-7 (chi-square / normal-tail levels given in each test).
"""

import math

import numpy as np
from scipy import stats

from misseries.testing.chi2 import PlanarDomain, chi2_test
from renderer.kernels import rng
from renderer.kernels.jit import jit


@jit
def _grid(seed, n_pixels, n_samples, n_dims):
    out = np.empty((n_pixels, n_samples, n_dims))
    for p in range(n_pixels):
        for s in range(n_samples):
            key = rng.sample_key(seed, p, s)
            for d in range(n_dims):
                out[p, s, d] = rng.uniform(key, d)
    return out


def test_numbers_are_pure_functions_of_their_counters():
    a = _grid(7, 50, 20, 5)
    b = _grid(7, 50, 20, 5)
    assert np.array_equal(a, b)
    np.testing.assert_array_equal(rng.uniform_array(7, 3, 4, 5), a[3, 4])
    assert (a >= 0).all() and (a < 1).all()
    # every counter matters
    assert not np.array_equal(_grid(8, 50, 20, 5), a)
    assert len(np.unique(a)) == a.size


def test_numbers_are_uniform():
    values = _grid(1, 1000, 100, 10).ravel()
    counts = np.histogram(values, bins=1000, range=(0, 1))[0]
    assert stats.chisquare(counts).pvalue > 1e-7


def test_pairs_of_dimensions_pixels_and_samples_are_jointly_uniform():
    grid = _grid(2, 400, 500, 4)
    pairs = {
        "dims": np.stack([grid[..., 0].ravel(), grid[..., 1].ravel()], axis=1),
        "pixels": np.stack([grid[:-1, :, 0].ravel(), grid[1:, :, 0].ravel()], axis=1),
        "samples": np.stack([grid[:, :-1, 0].ravel(), grid[:, 1:, 0].ravel()], axis=1),
    }
    for name, points in pairs.items():
        n = len(points)
        result = chi2_test(lambda _: points, lambda p: np.ones(len(p)), PlanarDomain(), n, resolution=(40, 40),
                           alpha=1e-7, n_tests=len(pairs))
        assert result.passed, f"{name}: {result.message}"
        r = np.corrcoef(points.T)[0, 1]
        assert abs(r) < 6 / math.sqrt(n), name  # normal tail of 6 sigma: 2e-9


def test_seeds_give_unrelated_streams():
    a = _grid(0, 200, 200, 1).ravel()
    b = _grid(1, 200, 200, 1).ravel()
    assert abs(np.corrcoef(a, b)[0, 1]) < 6 / math.sqrt(len(a))
