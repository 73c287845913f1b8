"""Film accumulators: mean and variance as numpy computes them, exact merges, splats, guards."""

import numpy as np
import pytest

from renderer.film import Film
from renderer.kernels import film as F
from renderer.kernels.jit import jit


@jit
def _add_all(total, total_sq, count, rows, cols, values):
    rejected = 0
    for i in range(rows.shape[0]):
        if not F.add_sample(total, total_sq, count, rows[i], cols[i], (values[i, 0], values[i, 1], values[i, 2])):
            rejected += 1
    return rejected


def filled(samples):
    """A 2 x 3 film with ``samples`` [n, 2, 3, 3] added pixel by pixel."""
    film = Film(3, 2)
    n = samples.shape[0]
    rows, cols = np.meshgrid(np.arange(2), np.arange(3), indexing="ij")
    rows = np.tile(rows.ravel(), n)
    cols = np.tile(cols.ravel(), n)
    assert _add_all(film.total, film.total_sq, film.count, rows, cols, samples.reshape(-1, 3)) == 0
    return film


def test_mean_and_variance_are_numpys():
    rng = np.random.default_rng(1)
    samples = rng.gamma(0.5, 2.0, size=(40, 2, 3, 3))
    film = filled(samples)
    np.testing.assert_allclose(film.mean(), samples.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(film.sample_variance(), samples.var(axis=0, ddof=1), rtol=1e-9)
    np.testing.assert_allclose(film.variance(), samples.var(axis=0, ddof=1) / 40, rtol=1e-9)
    np.testing.assert_allclose(film.stderr(), np.sqrt(samples.var(axis=0, ddof=1) / 40), rtol=1e-9)
    assert film.samples_per_pixel() == 40


def test_merging_films_equals_one_film_with_all_samples():
    rng = np.random.default_rng(2)
    samples = np.round(rng.gamma(0.5, 2.0, size=(30, 2, 3, 3)) * 64) / 64  # dyadic: sums are exact
    a, b, whole = filled(samples[:11]), filled(samples[11:]), filled(samples)
    merged = a.merge(b)
    for field in ("total", "total_sq", "count"):
        assert np.array_equal(getattr(merged, field), getattr(whole, field))
    assert np.array_equal(merged.mean(), whole.mean())
    with pytest.raises(ValueError, match="shapes"):
        a.merge(Film(2, 3))


def test_non_finite_samples_never_reach_the_film():
    film = Film(3, 2)
    values = np.array([[1.0, 2.0, 3.0], [np.nan, 0.0, 0.0], [np.inf, 1.0, 1.0], [1.0, 1.0, 1.0]])
    rejected = _add_all(film.total, film.total_sq, film.count, np.zeros(4, dtype=np.int64),
                        np.zeros(4, dtype=np.int64), values)
    assert rejected == 2
    assert film.count[0, 0] == 2 and np.isfinite(film.total).all()
    np.testing.assert_allclose(film.mean()[0, 0], [1.0, 1.5, 2.0])


def test_huge_finite_samples_never_overflow_the_sums():
    film = Film(3, 2)
    values = np.array([[1e200, 0.0, 0.0],  # finite, but its square is inf: rejected
                       [1e154, 1.0, 1.0],  # square 1e308: kept
                       [1e154, 1.0, 1.0],  # the sum of squares would reach inf: rejected
                       [2.0, 2.0, 2.0]])
    rejected = _add_all(film.total, film.total_sq, film.count, np.zeros(4, dtype=np.int64),
                        np.zeros(4, dtype=np.int64), values)
    assert rejected == 2 and film.count[0, 0] == 2
    assert np.isfinite(film.total_sq).all() and np.isfinite(film.sample_variance()).all()
    assert np.isfinite(film.mean()).all() and np.isfinite(film.stderr()).all()
    splat = np.zeros((2, 3, 3))
    dropped = F.accumulate_splats(splat, np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64),
                                  np.array([[1e308, 0.0, 0.0], [1e308, 0.0, 0.0]]), 2)
    assert dropped == 1 and splat[0, 0, 0] == 1e308
    with pytest.raises(ValueError, match="overflows"):
        film.merge(film)


def test_splats_add_in_order_and_scale_by_light_paths():
    film = Film(3, 2)
    rows = np.array([0, 1, -1, 1, 0])
    cols = np.array([2, 0, 0, 0, 1])
    values = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [9.0, 9.0, 9.0], [1.0, 0.0, 0.0], [np.nan, 0, 0]])
    dropped = F.accumulate_splats(film.splat, rows, cols, values, 5)
    assert dropped == 1
    film.light_paths = 12  # 2 light paths per pixel: the splat sum is divided by 12 / 6
    image = film.mean()
    np.testing.assert_allclose(image[0, 2], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(image[1, 0], [1.5, 0.0, 0.0])
    assert image[0, 1].sum() == 0 and image[0, 0].sum() == 0


def test_bad_film_size_is_rejected():
    with pytest.raises(ValueError, match="width and height"):
        Film(0, 4)
