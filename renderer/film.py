"""The film: per-pixel accumulators and the images derived from them.

A :class:`Film` owns the sum, the sum of squares and the count of the samples of every
pixel (box filter), plus a splat buffer for light-tracing contributions. From these it
gives the mean image, the per-sample variance and the variance (and standard error) of
the mean. Two films of the same scene merge exactly: sums add, so rendering in two runs
and merging equals one run with all the samples.
"""

from __future__ import annotations

import numpy as np


class Film:
    """Accumulators of an ``height x width`` RGB image.

    Attributes
    ----------
    total, total_sq : ndarray [H, W, 3] float64
        Sum and sum of squares of the pixel samples.
    count : ndarray [H, W] int64
        Number of samples per pixel.
    splat : ndarray [H, W, 3] float64
        Sum of light-tracing splats (film-normalised importance, see
        :mod:`renderer.kernels.camera`).
    light_paths : int
        Number of light paths whose splats are in ``splat``.
    bad_samples : int
        Samples that were NaN or infinite and were counted as 0 instead.
    """

    def __init__(self, width: int, height: int):
        if width <= 0 or height <= 0:
            raise ValueError(f"Film: width and height must be positive, got {width} x {height}")
        self.width, self.height = int(width), int(height)
        self.total = np.zeros((height, width, 3))
        self.total_sq = np.zeros((height, width, 3))
        self.count = np.zeros((height, width), dtype=np.int64)
        self.splat = np.zeros((height, width, 3))
        self.light_paths = 0
        self.bad_samples = 0

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width)."""
        return self.height, self.width

    def mean(self) -> np.ndarray:
        """The image: mean of the pixel samples plus the normalised splats, [H, W, 3]."""
        n = np.maximum(self.count, 1)[..., None]
        image = np.where(self.count[..., None] > 0, self.total / n, 0.0)
        if self.light_paths > 0:
            image = image + self.splat * (self.width * self.height / self.light_paths)
        return image

    def sample_variance(self) -> np.ndarray:
        """Unbiased per-sample variance of each pixel's samples (0 below two samples)."""
        n = self.count[..., None].astype(np.float64)
        mean = self.total / np.maximum(n, 1.0)
        centred = np.maximum(self.total_sq - n * mean * mean, 0.0)
        return np.where(n > 1, centred / np.maximum(n - 1.0, 1.0), 0.0)

    def variance(self) -> np.ndarray:
        """Variance of each pixel's mean: sample variance / count (splats not included)."""
        n = np.maximum(self.count[..., None], 1)
        return self.sample_variance() / n

    def stderr(self) -> np.ndarray:
        """Standard error of each pixel's mean."""
        return np.sqrt(self.variance())

    def merge(self, other: Film) -> Film:
        """A new film holding the samples of both (exact: the sums add).

        ``ValueError`` when a merged sum overflows to Inf (it would reach the image).
        """
        if other.shape != self.shape:
            raise ValueError(f"Film.merge: shapes differ, {self.shape} and {other.shape}")
        merged = Film(self.width, self.height)
        with np.errstate(over="ignore"):  # an overflow is reported below
            merged.total = self.total + other.total
            merged.total_sq = self.total_sq + other.total_sq
            merged.splat = self.splat + other.splat
        merged.count = self.count + other.count
        merged.light_paths = self.light_paths + other.light_paths
        merged.bad_samples = self.bad_samples + other.bad_samples
        for field in ("total", "total_sq", "splat"):
            if not np.isfinite(getattr(merged, field)).all():
                raise ValueError(f"Film.merge: the merged {field} overflows (samples of magnitude near 1e154 or more)")
        return merged

    def samples_per_pixel(self) -> int:
        """The smallest per-pixel sample count (all pixels get the same in a finished pass)."""
        return int(self.count.min())
