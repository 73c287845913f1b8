"""The outcome of two-phase estimation: allocation, predicted and measured variance, efficiency."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from misseries.allocation.costs import Costs
from misseries.allocation.pilot_reuse import PilotEstimate
from misseries.allocation.solvers import Allocation


@dataclass(frozen=True)
class MainRun:
    """What the main run reports: the estimate, its estimated variance and the seconds it took."""

    value: float
    variance: float
    seconds: float

    def __post_init__(self) -> None:
        for name in ("value", "variance", "seconds"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: the main run produced a non-finite {name} ({getattr(self, name)})")
        if self.variance < 0 or self.seconds < 0:
            raise ValueError(f"variance, seconds: expected non-negative values, got {self.variance}, {self.seconds}")


@dataclass(frozen=True)
class AllocationResult:
    """Allocation of a budget between techniques and the main run that used it.

    ``counts`` are the integer samples the main run drew per technique;
    ``predicted_variance`` is the variance functional at those counts (from the pilot),
    ``measured_variance`` the main run's own variance estimate. ``pilot_estimate`` is the
    pilot's own estimate and its weight in the result (eq. (A.11); weight zero when it is
    not combined). ``value`` and ``variance`` are the combined estimate, ``efficiency``
    its ``1 / (variance x seconds)`` with the seconds of the whole two-phase run (costs,
    pilot, solver and main run); ``main_efficiency`` is the main run's alone.
    """

    technique_names: tuple[str, ...]
    costs: Costs
    allocation: Allocation
    counts: np.ndarray
    predicted_variance: float
    main: MainRun
    pilot_estimate: PilotEstimate
    weighting: str
    pilot_size: int
    pilot_source: str
    pilot_seconds: float
    budget: float
    budget_unit: str
    total_seconds: float

    @property
    def value(self) -> float:
        """The estimate: the main run's, combined with the pilot's (eq. (A.11))."""
        return self.pilot_estimate.combine(self.main.value, self.main.variance)[0]

    @property
    def variance(self) -> float:
        """The estimated variance of :attr:`value` (eq. (A.12))."""
        return self.pilot_estimate.combine(self.main.value, self.main.variance)[1]

    @property
    def standard_error(self) -> float:
        """Square root of :attr:`variance`."""
        return float(np.sqrt(self.variance))

    @property
    def measured_variance(self) -> float:
        """The main run's estimate of its own variance."""
        return self.main.variance

    @property
    def efficiency(self) -> float:
        """``1 / (variance x seconds)`` of the estimate over the whole two-phase run."""
        return _efficiency(self.variance, self.total_seconds)

    @property
    def main_efficiency(self) -> float:
        """``1 / (variance x seconds)`` of the main run alone."""
        return _efficiency(self.main.variance, self.main.seconds)

    def table(self) -> str:
        """The allocation as a plain-text table, one row per technique, then the totals."""
        unit = {"seconds": "s", "samples": ""}.get(self.costs.unit, self.costs.unit)
        name_width = max(9, *(len(name) for name in self.technique_names))
        cost_title = f"cost/sample ({unit})" if unit else "cost/sample"
        header = f"{'technique':<{name_width}}  {cost_title:>16}  {'share':>7}  {'N (real)':>12}  {'N':>10}"
        lines = [
            f"allocation of {self.budget:g} {self.budget_unit}: {self.weighting}, solver {self.allocation.method}, "
            f"{self.pilot_source} ({self.pilot_size} paths, {self.pilot_seconds:.3g} s)",
            f"costs {self.costs.source} ({self.costs.unit})" + "".join(f"; {note}" for note in self.allocation.notes),
            header,
            "-" * len(header),
        ]
        for index, name in enumerate(self.technique_names):
            lines.append(
                f"{name:<{name_width}}  {self.costs.per_sample[index]:>16.4g}  "
                f"{self.allocation.shares[index]:>7.4f}  {self.allocation.counts[index]:>12.1f}  {self.counts[index]:>10d}"
            )
        ratio = self.measured_variance / self.predicted_variance if self.predicted_variance > 0 else float("nan")
        lines += [
            "-" * len(header),
            f"predicted variance {self.predicted_variance:.4g}  measured {self.measured_variance:.4g}  "
            f"(measured / predicted {ratio:.3f})  KKT residual {self.allocation.kkt_residual:.1e}",
            self._pilot_line(),
            f"estimate {self.value:.6g} +- {self.standard_error:.2g}  time {self.total_seconds:.3g} s "
            f"(main {self.main.seconds:.3g} s)  efficiency {self.efficiency:.4g} (main run {self.main_efficiency:.4g})",
        ]
        return "\n".join(lines)

    def _pilot_line(self) -> str:
        pilot = self.pilot_estimate
        if pilot.weight == 0.0:
            return f"pilot estimate {pilot.note}"
        return (
            f"pilot estimate {pilot.value:.6g} +- {np.sqrt(pilot.variance):.2g}, weight {pilot.weight:.3g}; "
            f"main run {self.main.value:.6g} +- {np.sqrt(self.main.variance):.2g}, weight {1 - pilot.weight:.3g}"
        )

    def __str__(self) -> str:
        return self.table()


def _efficiency(variance: float, seconds: float) -> float:
    product = variance * seconds
    return float("inf") if product == 0 else 1.0 / product
