"""The cost of one sample of each technique: given by the user or measured.

A measured cost is seconds per sample (wall-clock unless another clock is given) on the
code path the main run uses:
the caller passes a function that runs ``count`` samples of one technique exactly as
the main run would (sampling, the other techniques' densities, weights, accumulation),
and :func:`measure_costs` times it. Compile time is kept out by a warm-up call, the
batch grows until one call lasts long enough to time, and the techniques are timed in
turns so that a drift of the machine's speed affects all of them alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

COST_SOURCES = ("given", "measured", "pilot", "unit")


@dataclass(frozen=True)
class Costs:
    """Cost of one sample per technique, with its unit and where it came from.

    ``per_sample[i]`` is in ``unit`` (``"seconds"`` for measured costs). ``source`` is
    ``"given"``, ``"unit"`` (one per sample), ``"measured"`` (:func:`measure_costs`) or
    ``"pilot"`` (timed on the pilot's own paths). ``spread[i]`` is the relative spread
    (max - min) / median of the timed repeats, zero otherwise.
    """

    per_sample: np.ndarray
    unit: str = "cost units"
    source: str = "given"
    spread: np.ndarray | None = None
    warmup_seconds: float = 0.0
    timing_seconds: float = 0.0

    def __post_init__(self) -> None:
        values = np.asarray(self.per_sample, dtype=np.float64)
        if values.ndim != 1 or values.size < 1 or not np.all(np.isfinite(values)) or np.any(values <= 0):
            raise ValueError(f"per_sample: expected finite positive costs, one per technique, got {self.per_sample}")
        if self.source not in COST_SOURCES:
            raise ValueError(f"source: expected one of {COST_SOURCES}, got {self.source!r}")
        object.__setattr__(self, "per_sample", values)
        spread = np.zeros_like(values) if self.spread is None else np.asarray(self.spread, dtype=np.float64)
        object.__setattr__(self, "spread", spread)

    @classmethod
    def given(cls, per_sample, unit: str = "cost units") -> Costs:
        """Costs the user knows (seconds, or any unit shared with the budget)."""
        return cls(per_sample, unit=unit, source="given")

    @classmethod
    def per_sample_unit(cls, technique_count: int) -> Costs:
        """Every sample costs one: the budget is a number of samples."""
        return cls(np.ones(int(technique_count)), unit="samples", source="unit")

    @property
    def technique_count(self) -> int:
        """Number of techniques."""
        return self.per_sample.shape[0]


def measure_costs(
    run_samples: Callable[[int, int], object],
    technique_count: int,
    min_seconds: float = 0.05,
    repeats: int = 5,
    first_batch: int = 64,
    max_batch: int = 1 << 24,
    clock: Callable[[], float] = time.perf_counter,
) -> Costs:
    """Seconds per sample of each technique, timed on ``run_samples(technique, count)``.

    Each technique is first run once on ``first_batch`` samples (warm-up: compilation,
    caches), then its batch doubles until one call lasts ``min_seconds``; finally all
    techniques are timed ``repeats`` times in turns and the median per-sample time is
    kept. ``spread`` records how much the repeats disagreed. ``clock`` is the timer
    (wall-clock by default).
    """
    if int(technique_count) != technique_count or technique_count < 1:
        raise ValueError(f"technique_count: expected a positive integer, got {technique_count}")
    if not min_seconds > 0 or int(repeats) != repeats or repeats < 1:
        raise ValueError(f"min_seconds, repeats: expected a positive time and count, got {min_seconds}, {repeats}")
    started = clock()
    batches = []
    for technique in range(technique_count):
        run_samples(technique, first_batch)
        batch = first_batch
        while _timed(clock, run_samples, technique, batch) < min_seconds and batch < max_batch:
            batch *= 2
        batches.append(batch)
    warmup = clock() - started
    timings = np.empty((repeats, technique_count))
    for repeat in range(repeats):
        for technique in range(technique_count):
            timings[repeat, technique] = _timed(clock, run_samples, technique, batches[technique]) / batches[technique]
    median = np.median(timings, axis=0)
    spread = (timings.max(axis=0) - timings.min(axis=0)) / median
    return Costs(
        median,
        unit="seconds",
        source="measured",
        spread=spread,
        warmup_seconds=warmup,
        timing_seconds=clock() - started - warmup,
    )


def batch_cost(sizes, seconds, batch_size: int) -> float:
    """Seconds per sample in batches of ``batch_size``, from timed batches of other ``sizes``.

    A batch of ``m`` samples lasts ``t = a + c m``: a fixed cost ``a`` per call and ``c`` per
    sample. Both are fitted to every timed batch by least squares on relative errors
    (timing noise grows with the duration), and the cost is what a sample costs in a
    batch of ``batch_size``, ``c + a / batch_size`` (eq. (A.10)): the main run pays the
    fixed cost once per batch. Using every batch, not only the last two, keeps the
    estimate's scatter small. Falls back to the largest batches' ``sum t / sum m`` where
    the fit is not positive.
    """
    sizes = np.asarray(sizes, dtype=np.float64)
    seconds = np.asarray(seconds, dtype=np.float64)
    if sizes.shape != seconds.shape or sizes.ndim != 1 or sizes.size < 1 or np.any(sizes <= 0):
        raise ValueError(f"sizes, seconds: expected matching 1-d arrays of positive batch sizes, got {sizes}, {seconds}")
    if not np.all(np.isfinite(seconds)) or np.any(seconds < 0) or not batch_size >= 1:
        raise ValueError(
            f"seconds, batch_size: expected finite non-negative times and a positive batch size, got {seconds}, {batch_size}"
        )
    largest = sizes == sizes.max()
    fallback = seconds[largest].sum() / sizes[largest].sum()
    timed = seconds > 0
    if np.unique(sizes[timed]).size >= 2:
        design = np.stack([1.0 / seconds[timed], sizes[timed] / seconds[timed]], axis=1)
        (fixed, per_sample), *_ = np.linalg.lstsq(design, np.ones(int(timed.sum())), rcond=None)
        cost = per_sample + max(fixed, 0.0) / batch_size
        if per_sample > 0 and np.isfinite(cost):
            return float(cost)
    if fallback > 0:
        return float(fallback)
    raise ValueError(f"seconds: every timed batch took no time on this clock ({seconds}); time longer batches")


def _timed(clock, run_samples, technique: int, count: int) -> float:
    started = clock()
    run_samples(technique, count)
    return clock() - started
