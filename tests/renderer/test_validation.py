"""The reference comparison itself: it accepts noise-consistent images and rejects biased ones.

Synthetic images with Gaussian noise of known variance; fixed seeds. A right image fails
the block criterion with probability below 1e-6 (its threshold is Sidak-corrected at that
family level), the per-pixel criterion practically never.
"""

import numpy as np
import pytest

from renderer.validation import bin_image, compare_to_reference


def noisy(reference, sigma, seed):
    rng = np.random.default_rng(seed)
    return reference + rng.normal(0.0, 1.0, reference.shape) * sigma, np.broadcast_to(sigma**2, reference.shape)


def smooth_reference(h=128, w=96):
    y, x = np.mgrid[0:h, 0:w]
    base = 0.2 + 0.1 * np.sin(x / 9.0)[..., None] + 0.05 * (y / h)[..., None]
    return base * np.array([1.0, 0.7, 0.4])


def test_an_unbiased_image_passes():
    ref = smooth_reference()
    image, variance = noisy(ref, 0.02, 1)
    result = compare_to_reference(image, variance, ref)
    assert result.passed, result.message
    assert result.block_z.shape == (8, 6, 3)


def test_bias_mirroring_and_underestimated_noise_fail():
    ref = smooth_reference()
    image, variance = noisy(ref, 0.02, 2)
    assert not compare_to_reference(image * 1.05, variance, ref).blocks_passed
    assert not compare_to_reference(np.flip(image, 1), variance, ref).pixels_passed
    assert not compare_to_reference(image, variance / 100, ref).passed


def test_reference_noise_is_accounted_for():
    ref = smooth_reference()
    relmse = 1e-3
    noisy_ref = ref + np.random.default_rng(3).normal(size=ref.shape) * np.sqrt(relmse * (ref**2 + 0.01))
    image, variance = noisy(ref, 0.001, 4)
    assert not compare_to_reference(image, variance, noisy_ref).passed
    assert compare_to_reference(image, variance, noisy_ref, reference_relmse=relmse).passed


def test_binning_compares_with_the_box_filtered_reference():
    ref = smooth_reference()
    small = bin_image(ref, 4)
    assert small.shape == (32, 24, 3)
    np.testing.assert_allclose(small[0, 0], ref[:4, :4].mean(axis=(0, 1)))
    image, variance = noisy(small, 0.01, 5)
    assert compare_to_reference(image, variance, ref, binning=4).passed
    with pytest.raises(ValueError, match="divisible"):
        bin_image(ref[:127], 4)
    with pytest.raises(ValueError, match="same shape"):
        compare_to_reference(image, variance, ref)
    with pytest.raises(ValueError, match="NaN"):
        compare_to_reference(image * np.nan, variance, ref, binning=4)
