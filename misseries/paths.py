"""A batch of paths as arrays: the currency between series, techniques and weights.

Path ``a`` has ``length[a]`` non-terminated levels; its points are ``points[a, :length[a]]``
and everything beyond is padding (zeros; kernels never read it). Termination is the Dirac point of
docs/theory.md eq. (2.1), so a path that stopped at once has length 0. The depth ``J`` of a
batch is the length of its longest path (unbounded techniques pad to it). Points of
discrete levels are integer indices (``int64``), of continuous levels ``float64``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PathBatch:
    """``points[n, J, d]`` and ``length[n]``; see the module docstring."""

    points: np.ndarray
    length: np.ndarray

    def __post_init__(self):
        points = np.asarray(self.points)
        length = np.asarray(self.length)
        if points.ndim != 3:
            raise ValueError(f"PathBatch.points must have shape [n, J, d], got shape {points.shape}")
        if length.shape != points.shape[:1]:
            raise ValueError(f"PathBatch.length must have shape [n] = [{points.shape[0]}], got {length.shape}")
        if length.dtype.kind not in "iu":
            raise ValueError(f"PathBatch.length must be integers, got dtype {length.dtype}")
        if length.size and (length.min() < 0 or length.max() > points.shape[1]):
            raise ValueError(f"PathBatch.length must lie in [0, J = {points.shape[1]}]")
        length = np.ascontiguousarray(length, dtype=np.int64)
        if points.dtype.kind == "f" and points.size:
            from misseries.kernels.checks import NON_FINITE, check_points

            if check_points(points, length) == NON_FINITE:
                raise ValueError("PathBatch.points must be finite")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "length", length)

    @property
    def n(self) -> int:
        """Number of paths."""
        return self.points.shape[0]

    @property
    def depth(self) -> int:
        """Padded depth ``J`` (at least the longest path)."""
        return self.points.shape[1]

    @property
    def dim(self) -> int:
        """Coordinates per point."""
        return self.points.shape[2]

    @property
    def mask(self) -> np.ndarray:
        """``mask[a, j]``: level ``j + 1`` of path ``a`` exists (was not terminated)."""
        return np.arange(self.depth) < self.length[:, None]

    def __len__(self) -> int:
        return self.n

    def take(self, rows) -> PathBatch:
        """The sub-batch of the given rows (index array or boolean mask)."""
        return PathBatch(self.points[rows], self.length[rows])

    def padded(self, depth: int) -> PathBatch:
        """The same paths padded (with zeros) to ``depth >= self.depth`` levels."""
        if depth < self.depth:
            raise ValueError(f"padded: depth {depth} is below the batch depth {self.depth}")
        if depth == self.depth:
            return self
        points = np.zeros((self.n, depth, self.dim), dtype=self.points.dtype)
        points[:, : self.depth] = self.points
        return PathBatch(points, self.length)


def concatenate(batches: list[PathBatch]) -> PathBatch:
    """One batch of all paths of ``batches``, padded to the deepest."""
    if not batches:
        raise ValueError("concatenate: need at least one batch")
    depth = max(b.depth for b in batches)
    dims = {b.dim for b in batches}
    if len(dims) != 1:
        raise ValueError(f"concatenate: batches differ in point dimension {sorted(dims)}")
    return PathBatch(
        np.concatenate([b.padded(depth).points for b in batches]),
        np.concatenate([b.length for b in batches]),
    )
