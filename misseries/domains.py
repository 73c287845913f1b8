"""Per-level domains of an integral series: intervals, boxes, finite sets, the sphere.

A domain says how its points are stored in a :class:`~misseries.paths.PathBatch` (``dim``
coordinates, integer indices when ``discrete``) and what its measure is (``volume``: the
Lebesgue measure of a box, the number of points of a finite set, the solid angle of the
sphere). Write your own by giving these attributes and ``contains``; a technique and a
series agree on a level when their domains compare equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Domain(Protocol):
    """What a level's domain provides."""

    dim: int
    discrete: bool

    @property
    def volume(self) -> float:
        """The measure of the whole domain."""

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask of the points ``[m, dim]`` that lie in the domain."""


@dataclass(frozen=True)
class Box:
    """The axis-aligned box ``[low, high]`` in ``dim`` dimensions, Lebesgue measure."""

    low: tuple[float, ...]
    high: tuple[float, ...]
    discrete = False

    def __post_init__(self):
        low = tuple(float(v) for v in np.atleast_1d(self.low))
        high = tuple(float(v) for v in np.atleast_1d(self.high))
        if len(low) != len(high) or not low:
            raise ValueError(f"Box: low and high need the same positive length, got {low} and {high}")
        if not all(math.isfinite(a) and math.isfinite(b) and a < b for a, b in zip(low, high)):
            raise ValueError(f"Box: need finite low < high in every coordinate, got {low} and {high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    @property
    def dim(self) -> int:
        return len(self.low)

    @property
    def volume(self) -> float:
        return math.prod(b - a for a, b in zip(self.low, self.high))

    def contains(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float).reshape(-1, self.dim)
        return np.all((points >= self.low) & (points <= self.high), axis=1)


def Interval(low: float, high: float) -> Box:
    """The interval ``[low, high]``: a one-dimensional :class:`Box`."""
    return Box((low,), (high,))


@dataclass(frozen=True)
class FiniteSet:
    """The points ``0, 1, ..., size - 1`` with counting measure."""

    size: int
    dim = 1
    discrete = True

    def __post_init__(self):
        if int(self.size) != self.size or self.size < 1:
            raise ValueError(f"FiniteSet: size must be a positive integer, got {self.size}")
        object.__setattr__(self, "size", int(self.size))

    @property
    def volume(self) -> float:
        return float(self.size)

    def contains(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points).reshape(-1)
        return (points >= 0) & (points < self.size) & (points == np.round(points))


@dataclass(frozen=True)
class Sphere:
    """Unit directions in 3-D with solid-angle measure (``4 pi`` in all)."""

    dim = 3
    discrete = False

    @property
    def volume(self) -> float:
        return 4.0 * math.pi

    def contains(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.abs(np.einsum("ij,ij->i", points, points) - 1.0) < 1e-9
