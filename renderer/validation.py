"""Does a rendered image agree with a reference? Per-pixel z-test and block-mean test.

A render ``x`` with the variance ``v`` of each pixel's mean is compared with a reference
``r`` (Mitsuba's, itself a Monte Carlo estimate):

1. **Variance used.** A pixel's own sample variance, from a few hundred samples, misses the
   rare bright paths of a heavy-tailed estimator (light found through a mirror), which
   makes its z-score far too large in exactly those pixels. Since the true variance varies
   smoothly over the image, each pixel uses ``max(own, mean over a window)`` of the
   variance (``variance_window`` pixels wide). The reference's own noise is added: its
   relMSE estimate ``e`` from the two-half test gives ``e * (r^2 + 0.01)`` per pixel
   (divided by the number of reference pixels binned into one), and the float32 rounding
   of the reference file.
2. **Per-pixel test.** ``z = (x - r) / sqrt(v + v_ref)`` per pixel and channel; a pixel
   passes when all its channels have ``|z|`` below the Sidak-corrected two-sided normal
   threshold at family level ``alpha`` over all pixel-channels. The image passes when at
   least ``pass_fraction`` of the pixels do.
3. **Block test.** The mean over every ``block x block`` tile (edge tiles may be smaller)
   must lie within ``block_sigmas`` standard errors of the reference's, with the tile's
   variance the sum of its pixels' variances over the squared pixel count. By default
   ``block_sigmas`` is the Sidak-corrected two-sided threshold at family level
   ``block_alpha`` = 1e-6 over all block-channels (about 6.1 standard errors for the 768
   block-channels of a 256 x 256 film), so that a correct render fails with probability
   below 1e-6; a plain 5-sigma rule would fail a correct 256 x 256 render with probability
   4e-4.

A render at a film ``binning`` times smaller than the reference's is compared with the
reference averaged over ``binning x binning`` pixels: with a box filter this is exactly
the expectation of the smaller film's pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, stats


@dataclass
class ReferenceComparison:
    """The outcome of :func:`compare_to_reference` (``z`` [H, W, 3], ``block_z`` [h, w, 3])."""

    pixel_pass_fraction: float
    z_threshold: float
    block_z: np.ndarray
    block_threshold: float
    blocks_failed: int
    z: np.ndarray
    pixels_passed: bool
    blocks_passed: bool

    @property
    def passed(self) -> bool:
        """Both the per-pixel and the block criterion hold."""
        return self.pixels_passed and self.blocks_passed

    @property
    def message(self) -> str:
        """One line for assertion messages and logs."""
        return (f"pixels passing {self.pixel_pass_fraction:.4%} (|z| < {self.z_threshold:.2f}), "
                f"max |block z| {np.abs(self.block_z).max():.2f} (< {self.block_threshold:.2f}), "
                f"{self.blocks_failed} blocks failed")


def bin_image(image: np.ndarray, factor: int) -> np.ndarray:
    """Mean over ``factor x factor`` pixel tiles (the box filter of a smaller film)."""
    if factor == 1:
        return np.asarray(image, dtype=np.float64)
    h, w = image.shape[:2]
    if h % factor or w % factor:
        raise ValueError(f"bin_image: {w} x {h} is not divisible by the binning factor {factor}")
    return np.asarray(image, dtype=np.float64).reshape(h // factor, factor, w // factor, factor, -1).mean(axis=(1, 3))


def sidak_threshold(alpha: float, n_tests: int) -> float:
    """Two-sided normal threshold whose family false-failure probability over ``n_tests`` is ``alpha``."""
    return float(stats.norm.isf(0.5 * -math.expm1(math.log1p(-alpha) / n_tests)))


def _tile_sums(a: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    h, w = a.shape[:2]
    rows, cols = np.arange(0, h, block), np.arange(0, w, block)
    sums = np.add.reduceat(np.add.reduceat(a, rows, axis=0), cols, axis=1)
    counts = np.outer(np.diff(np.append(rows, h)), np.diff(np.append(cols, w)))[..., None]
    return sums, counts


def compare_to_reference(image: np.ndarray, variance: np.ndarray, reference: np.ndarray,
                         reference_relmse: float = 0.0, binning: int = 1, alpha: float = 0.01,
                         pass_fraction: float = 0.99, block: int = 16, block_sigmas: float | None = None,
                         block_alpha: float = 1e-6, variance_window: int = 9) -> ReferenceComparison:
    """Compare a render (mean ``image``, ``variance`` of the mean) with ``reference``.

    ``reference_relmse`` is the reference's estimated relMSE at its own resolution
    (``estimated_reference_relmse`` in a scene's ``meta.json``); ``binning`` the factor by
    which the render's film is smaller than the reference's.
    """
    ref = bin_image(reference, binning)
    image = np.asarray(image, dtype=np.float64)
    variance = np.asarray(variance, dtype=np.float64)
    if image.shape != ref.shape or variance.shape != ref.shape:
        raise ValueError(f"compare_to_reference: image {image.shape}, variance {variance.shape} and binned "
                         f"reference {ref.shape} must have the same shape")
    if not (np.isfinite(image).all() and np.isfinite(variance).all()):
        raise ValueError("compare_to_reference: the image or its variance holds NaN or Inf")
    pooled = ndimage.uniform_filter(variance, size=(variance_window, variance_window, 1), mode="nearest")
    var = np.maximum(variance, pooled)
    var_ref = reference_relmse * (ref * ref + 0.01) / binning**2 + (np.abs(ref) * 2.0**-23) ** 2
    total_var = var + var_ref
    n_tests = image.size
    z_threshold = sidak_threshold(alpha, n_tests)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(total_var > 0, (image - ref) / np.sqrt(total_var), np.where(image == ref, 0.0, np.inf))
    pixel_ok = (np.abs(z) < z_threshold).all(axis=2)
    fraction = float(pixel_ok.mean())
    sum_x, counts = _tile_sums(image, block)
    sum_r, _ = _tile_sums(ref, block)
    sum_v, _ = _tile_sums(total_var, block)
    with np.errstate(divide="ignore", invalid="ignore"):
        diff = (sum_x - sum_r) / counts
        block_se = np.sqrt(sum_v) / counts
        block_z = np.where(block_se > 0, diff / block_se, np.where(diff == 0, 0.0, np.inf))
    if block_sigmas is None:
        block_sigmas = sidak_threshold(block_alpha, block_z.size)
    failed = int((np.abs(block_z) > block_sigmas).any(axis=2).sum())
    return ReferenceComparison(fraction, z_threshold, block_z, block_sigmas, failed, z,
                               fraction >= pass_fraction, failed == 0)
