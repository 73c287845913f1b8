"""Estimates that carry their own diagnostics: value, standard error, counts, time, efficiency."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def format_value(value: float, error: float) -> str:
    """``1.0057(64)``: the value with the standard error in its last two digits."""
    if not (math.isfinite(error) and error > 0):
        return f"{value:.6g}(0)"
    digits = 1 - int(math.floor(math.log10(error)))
    if round(error * 10.0**digits) >= 100:  # 9.99e-4 rounds to 10e-4: one digit fewer
        digits -= 1
    if digits < 0:
        return f"{value:.0f}({error:.2g})"
    return f"{value:.{digits}f}({round(error * 10.0**digits)})"


@dataclass(frozen=True)
class Estimate:
    """The result of an estimator run (docs/theory.md eq. 5.1-5.2).

    ``technique_values[i]`` is technique i's contribution to ``value`` (for a multi-sample
    estimator its sample mean, eq. 3.1), ``technique_variances[i]`` the sample variance of its
    per-sample estimates, ``counts[i]`` its number of samples. ``variance`` is the variance of
    ``value``; ``efficiency = 1 / (variance * seconds)``.
    """

    value: float
    variance: float
    technique_values: np.ndarray
    technique_variances: np.ndarray
    counts: np.ndarray
    seconds: float
    weighting: str = ""
    technique_names: tuple = field(default=())

    @property
    def standard_error(self) -> float:
        return math.sqrt(self.variance)

    @property
    def efficiency(self) -> float:
        """``1 / (variance * seconds)``; ``inf`` for a zero-variance estimate."""
        denominator = self.variance * self.seconds
        return 1.0 / denominator if denominator > 0 else math.inf

    @property
    def samples(self) -> int:
        return int(np.sum(self.counts))

    def __str__(self) -> str:
        return format_value(self.value, self.standard_error)

    def table(self) -> str:
        """A few lines: the value, then one line per technique."""
        head = (f"{self.weighting or 'estimate'}: {self}  (stderr {self.standard_error:.3g}, "
                f"{self.samples} samples, {self.seconds:.3g} s, efficiency {self.efficiency:.4g})")
        names = self.technique_names or tuple(f"technique {i}" for i in range(len(self.counts)))
        lines = [head] + [
            f"  {name}: N = {int(n)}, contribution {v:.6g}, per-sample variance {s:.4g}"
            for name, n, v, s in zip(names, self.counts, self.technique_values, self.technique_variances)
        ]
        return "\n".join(lines)
