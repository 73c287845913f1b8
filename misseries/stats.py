"""Mergeable accumulators: exact sums, so batches combine to the same bits in any order.

An :class:`Accumulator` keeps, per technique, the number of samples and the *exact* sums of
the per-sample estimates ``F`` and of their rounded squares ``fl(F^2)``, in a fixed-point
superaccumulator (:mod:`misseries.kernels.sums`). Two accumulators merge by integer
addition, so results computed in other processes, or in another batch order, give
bit-identical means and variances: every reported number is a correctly rounded function of
exact sums.
"""

from __future__ import annotations

import math

import numpy as np


class ExactSum:
    """The exact sum of every value added, correctly rounded on request (superaccumulator)."""

    def __init__(self):
        from misseries.kernels.sums import CHUNKS

        self._chunks = np.zeros(CHUNKS, dtype=np.int64)
        self._pending = 0

    def add(self, values, squares: bool = False) -> None:
        """Add ``values`` (or their rounded squares); non-finite values are refused."""
        from misseries.kernels.sums import add_values

        values = np.ascontiguousarray(values, dtype=float).reshape(-1)
        if not np.all(np.isfinite(values)):
            raise ValueError("ExactSum: refusing non-finite values")
        self._pending = add_values(self._chunks, self._pending, values, squares)

    def add_with_squares(self, squares: ExactSum, values) -> None:
        """Add finite ``values`` here and their rounded squares to ``squares``, in one pass."""
        from misseries.kernels.sums import add_values_and_squares

        values = np.ascontiguousarray(values, dtype=float).reshape(-1)
        self._pending, squares._pending = add_values_and_squares(
            self._chunks, self._pending, squares._chunks, squares._pending, values)

    def _normalized(self) -> np.ndarray:
        from misseries.kernels.sums import normalize

        normalize(self._chunks)
        self._pending = 0
        return self._chunks

    def merge(self, other: ExactSum) -> None:
        """Add the exact sum of ``other`` (integer addition: exact and order-free)."""
        self._chunks += other._normalized()
        self._normalized()

    @property
    def chunks(self) -> np.ndarray:
        """The normalized fixed-point representation (equal for equal exact sums)."""
        return self._normalized().copy()

    @property
    def value(self) -> float:
        """The exact sum, correctly rounded."""
        from misseries.kernels.sums import normalize

        chunks = self._normalized().copy()
        sign = 1.0
        if chunks[-1] < 0:  # two's-complement form of a negative sum: read its magnitude
            sign, chunks = -1.0, -chunks
            normalize(chunks)
        try:
            total = math.fsum(math.ldexp(float(c), 32 * i - 1074) for i, c in enumerate(chunks) if c)
        except OverflowError:
            total = math.inf
        if not math.isfinite(total):
            raise OverflowError("ExactSum: the sum overflows")
        return sign * total


class Accumulator:
    """Per-technique sample counts, exact sums of ``F`` and ``F^2``, and seconds spent."""

    def __init__(self, techniques: int):
        if int(techniques) != techniques or techniques < 1:
            raise ValueError(f"Accumulator: techniques must be a positive integer, got {techniques}")
        self.samples = np.zeros(int(techniques), dtype=np.int64)
        self._sums = [ExactSum() for _ in range(int(techniques))]
        self._squares = [ExactSum() for _ in range(int(techniques))]
        self._seconds = ExactSum()

    @property
    def techniques(self) -> int:
        return self.samples.size

    def add(self, technique: int, estimates, seconds: float = 0.0) -> None:
        """Add the per-sample estimates ``F`` of samples that ``technique`` drew."""
        estimates = np.asarray(estimates, dtype=float).reshape(-1)
        if not np.all(np.isfinite(estimates)):
            bad = int(np.count_nonzero(~np.isfinite(estimates)))
            raise ValueError(f"Accumulator.add: {bad} non-finite estimates from technique {technique}")
        self._sums[technique].add_with_squares(self._squares[technique], estimates)
        self.samples[technique] += estimates.size
        self._seconds.add(np.array([float(seconds)]))

    def merge(self, other: Accumulator) -> Accumulator:
        """Fold ``other`` into this accumulator (exact; returns self)."""
        if other.techniques != self.techniques:
            raise ValueError(f"Accumulator.merge: {other.techniques} techniques, expected {self.techniques}")
        for mine, theirs in zip(self._sums + self._squares + [self._seconds],
                                other._sums + other._squares + [other._seconds]):
            mine.merge(theirs)
        self.samples += other.samples
        return self

    @property
    def seconds(self) -> float:
        return self._seconds.value

    def sum(self, technique: int) -> float:
        return self._sums[technique].value

    def sum_of_squares(self, technique: int) -> float:
        return self._squares[technique].value

    def pooled(self) -> tuple[float, float]:
        """Exact sums of ``F`` and ``F^2`` over all techniques' samples (one-sample MIS)."""
        total, squares = ExactSum(), ExactSum()
        for mine, theirs in zip(self._sums, self._squares):
            total.merge(mine)
            squares.merge(theirs)
        return total.value, squares.value

    def mean(self, technique: int) -> float:
        """Sample mean of ``F`` of one technique (NaN-free: 0 without samples)."""
        n = self.samples[technique]
        return self.sum(technique) / n if n else 0.0

    def sample_variance(self, technique: int) -> float:
        """Unbiased sample variance of ``F`` of one technique (0 with fewer than 2 samples)."""
        n = int(self.samples[technique])
        if n < 2:
            return 0.0
        s, q = self.sum(technique), self.sum_of_squares(technique)
        return max(math.fsum([q, -s * (s / n)]), 0.0) / (n - 1)
