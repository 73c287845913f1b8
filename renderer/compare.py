"""Comparing two images: relative MSE, per-channel means and the difference image.

The error metric is the one of the reference scenes (``shared/scenes/README.md``):

    relMSE = mean over pixels and channels of (x - ref)^2 / (ref^2 + 0.01)

The 0.01 keeps dark pixels from dominating. The metric is not symmetric: the second
image is the reference.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

RELMSE_EPSILON = 0.01


class Comparison(NamedTuple):
    """The figures of one comparison of ``image`` against ``reference``."""

    relmse: float
    mean_image: np.ndarray  # [3] per-channel mean of the image
    mean_reference: np.ndarray  # [3] per-channel mean of the reference
    max_abs_difference: float

    def summary(self) -> str:
        """The figures as one ``key=value`` line."""
        a, b = self.mean_image, self.mean_reference
        return (
            f"relmse={self.relmse:.6g} mean_a={a[0]:.6g},{a[1]:.6g},{a[2]:.6g} "
            f"mean_b={b[0]:.6g},{b[1]:.6g},{b[2]:.6g} max_abs_diff={self.max_abs_difference:.6g}"
        )


def _pair(image: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    image = np.asarray(image, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    if image.shape != reference.shape:
        raise ValueError(f"cannot compare images of shapes {image.shape} and {reference.shape}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected RGB images [H, W, 3], got shape {image.shape}")
    for name, array in (("image", image), ("reference", reference)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"the {name} has {int(np.sum(~np.isfinite(array)))} NaN or infinite values")
    return image, reference


def relmse(image: np.ndarray, reference: np.ndarray) -> float:
    """Mean of (image - reference)^2 / (reference^2 + 0.01) over pixels and channels."""
    image, reference = _pair(image, reference)
    return float(np.mean((image - reference) ** 2 / (reference**2 + RELMSE_EPSILON)))


def channel_means(image: np.ndarray) -> np.ndarray:
    """The mean of each colour channel, [3]."""
    return np.asarray(image, dtype=np.float64).reshape(-1, 3).mean(axis=0)


def difference(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The signed difference image ``image - reference``."""
    image, reference = _pair(image, reference)
    return image - reference


def compare(image: np.ndarray, reference: np.ndarray) -> Comparison:
    """relMSE, channel means and largest absolute difference of ``image`` against ``reference``."""
    diff = difference(image, reference)
    return Comparison(
        relmse=relmse(image, reference),
        mean_image=channel_means(image),
        mean_reference=channel_means(reference),
        max_abs_difference=float(np.max(np.abs(diff))),
    )
