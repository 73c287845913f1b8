"""Two-phase estimation: pilot, allocate, main run, under a budget in samples or seconds.

Calling protocol (docs/allocation.md):

1. Costs: given, one per sample (budget in samples), or measured on the main run's own
   code path: during the pilot when the source offers ``timed_pilot``, else by
   :func:`~misseries.allocation.costs.measure_costs`.
2. Pilot: ``pilot_size`` paths, split evenly between all techniques (the default, a
   mixture pilot) or all from one technique as in the seed; they become a
   :class:`~misseries.allocation.table.PathTable` reweighted to every technique.
3. Allocation: the variance functional of the table minimised under the budget that is
   left after steps 1-2 (a budget always includes them), rounded to integers.
4. Main run with those counts, on fresh random numbers.
5. Pilot reuse (unless ``combine_pilot=False``): the pilot's own estimate joins the main
   run's with a weight fixed before the pilot's values are seen, its share of the
   planned work, which keeps the combination unbiased
   (:mod:`~misseries.allocation.pilot_reuse`, eqs. (A.11)-(A.13)). The pilot table's
   terms and densities must then be the main run's; a pilot from one technique is not
   combined.

Anything that implements :class:`TwoPhaseSource` can be estimated this way: the core's
series estimator (:mod:`misseries.allocation.series`) and a renderer alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from misseries.allocation.costs import Costs, measure_costs
from misseries.allocation.pilot_reuse import PilotEstimate, reuse_pilot
from misseries.allocation.result import AllocationResult, MainRun
from misseries.allocation.solvers import AllocationProblem, round_counts, solve
from misseries.allocation.table import PathTable
from misseries.allocation.variance import VarianceFunctional
from misseries.allocation.weightings import CountWeighting
from misseries.rng import as_seed_sequence

BUDGET_UNITS = ("samples", "seconds", "cost units")


class TwoPhaseSource(Protocol):
    """An estimator that two-phase estimation can drive.

    * ``technique_names``: one name per technique.
    * ``weighting``: the combination's weights as a
      :class:`~misseries.allocation.weightings.CountWeighting`.
    * ``pilot(pilot_counts, seed)``: draw ``pilot_counts[k]`` paths from technique ``k``
      and return them as a :class:`PathTable` (e.g. with :meth:`PathTable.from_pilot`).
    * ``run_samples(technique, count)``: run ``count`` samples of one technique on the
      main run's code path (only timed, for measured costs).
    * optionally ``timed_pilot(pilot_counts, seed)`` -> ``(PathTable, Costs)``: the pilot
      with the costs timed on it; used for a budget in seconds when no costs are given.
    * ``main_run(counts, seed)``: the combination with integer ``counts`` (zeros mean the
      technique is left out) as a :class:`MainRun`.
    """

    technique_names: Sequence[str]
    weighting: CountWeighting

    def pilot(self, pilot_counts: np.ndarray, seed: np.random.SeedSequence) -> PathTable: ...

    def run_samples(self, technique: int, count: int) -> None: ...

    def main_run(self, counts: np.ndarray, seed: np.random.SeedSequence) -> MainRun: ...


@dataclass(frozen=True)
class Budget:
    """How much the whole two-phase run may spend: ``amount`` in ``unit``.

    ``"samples"``: every sample costs one; ``"seconds"``: time with costs in seconds per
    sample (measured unless given); ``"cost units"``: the unit of given costs. ``clock``
    is what "seconds" means: wall-clock (``time.perf_counter``) by default, or e.g.
    ``time.process_time`` for the CPU time of this process on a shared machine; a
    source that measures costs should use the same clock.
    """

    amount: float
    unit: str = "samples"
    clock: Callable[[], float] = time.perf_counter

    def __post_init__(self) -> None:
        if self.unit not in BUDGET_UNITS:
            raise ValueError(f"unit: expected one of {BUDGET_UNITS}, got {self.unit!r}")
        if not np.isfinite(self.amount) or self.amount <= 0:
            raise ValueError(f"amount: expected a finite positive budget, got {self.amount}")

    @classmethod
    def samples(cls, count: int) -> Budget:
        """A budget of ``count`` samples in all, pilot included."""
        return cls(float(count), "samples")

    @classmethod
    def seconds(cls, seconds: float, clock: Callable[[], float] = time.perf_counter) -> Budget:
        """A budget of ``seconds`` on ``clock`` (wall-clock by default), costs and pilot included."""
        return cls(float(seconds), "seconds", clock)


def pilot_counts(technique_count: int, pilot_size: int, pilot="mixture") -> np.ndarray:
    """Pilot paths per technique: an even split (``"mixture"``) or all from technique ``pilot``."""
    if int(pilot_size) != pilot_size or pilot_size < technique_count:
        raise ValueError(f"pilot_size: expected an integer >= {technique_count} (one per technique), got {pilot_size}")
    if pilot == "mixture":
        counts = np.full(technique_count, pilot_size // technique_count, dtype=np.int64)
        counts[: pilot_size % technique_count] += 1
        return counts
    if isinstance(pilot, (int, np.integer)) and 0 <= pilot < technique_count:
        counts = np.zeros(technique_count, dtype=np.int64)
        counts[pilot] = pilot_size
        return counts
    raise ValueError(f"pilot: expected 'mixture' or a technique index in [0, {technique_count}), got {pilot!r}")


def two_phase(
    source: TwoPhaseSource,
    budget: Budget,
    pilot_size: int = 2000,
    pilot="mixture",
    costs: Costs | None = None,
    method: str = "slsqp",
    minimum_share: float = 0.0,
    seed=None,
    combine_pilot: bool = True,
) -> AllocationResult:
    """Pilot, allocate, main run, combine (see the module's protocol); returns an :class:`AllocationResult`.

    ``combine_pilot=False`` leaves the pilot out of the estimate (step 5), e.g. for a
    source whose pilot table only approximates its main run.
    """
    clock = budget.clock
    started = clock()
    names = tuple(source.technique_names)
    n = len(names)
    pilot_seed, main_seed = as_seed_sequence(seed).spawn(2)
    per_technique = pilot_counts(n, pilot_size, pilot)
    if costs is None and budget.unit == "seconds" and hasattr(source, "timed_pilot"):
        pilot_started = clock()
        table, costs = source.timed_pilot(per_technique, pilot_seed)
    else:
        costs = _costs_for(source, budget, costs, n)
        pilot_started = clock()
        table = source.pilot(per_technique, pilot_seed)
    pilot_seconds = clock() - pilot_started
    functional = VarianceFunctional(table, source.weighting)
    if combine_pilot:
        pilot_part = reuse_pilot(functional, costs.per_sample, budget.amount)
    else:
        pilot_part = PilotEstimate.unused("not combined (combine_pilot=False)")
    remaining = _remaining_budget(budget, costs, per_technique, clock() - started)
    allocation = solve(AllocationProblem(functional, costs.per_sample, remaining, minimum_share), method)
    remaining = _remaining_budget(budget, costs, per_technique, clock() - started)
    counts = round_counts(allocation.shares * remaining / costs.per_sample, costs.per_sample, remaining)
    if not counts.any():
        raise ValueError(f"budget: {budget.amount} {budget.unit} leaves nothing for the main run after the pilot")
    predicted = functional.value(counts.astype(np.float64))
    main = source.main_run(counts, main_seed)
    return AllocationResult(
        technique_names=names,
        costs=costs,
        allocation=allocation,
        counts=counts,
        predicted_variance=float(predicted),
        main=main,
        pilot_estimate=pilot_part,
        weighting=source.weighting.name,
        pilot_size=int(pilot_size),
        pilot_source=table.describe_source(),
        pilot_seconds=pilot_seconds,
        budget=budget.amount,
        budget_unit=budget.unit,
        total_seconds=clock() - started,
    )


def _costs_for(source, budget: Budget, costs: Costs | None, n: int) -> Costs:
    if budget.unit == "samples":
        if costs is not None and costs.source != "unit":
            raise ValueError("costs: a budget in samples counts every sample as one; give the budget in cost units")
        return Costs.per_sample_unit(n)
    if costs is None:
        if budget.unit != "seconds":
            raise ValueError("costs: a budget in cost units needs the costs in those units")
        costs = measure_costs(source.run_samples, n, clock=budget.clock)
    if costs.technique_count != n:
        raise ValueError(f"costs: expected {n} costs, one per technique, got {costs.technique_count}")
    if budget.unit == "seconds" and costs.unit != "seconds":
        raise ValueError(f"costs: a budget in seconds needs costs in seconds, got {costs.unit!r}")
    return costs


def _remaining_budget(budget: Budget, costs: Costs, per_technique: np.ndarray, elapsed: float) -> float:
    if budget.unit == "seconds":
        remaining = budget.amount - elapsed
    else:
        remaining = budget.amount - float(np.dot(per_technique, costs.per_sample))
    if remaining < costs.per_sample.min():
        raise ValueError(
            f"budget: {budget.amount} {budget.unit} is spent by the pilot and cost measurement; "
            f"give a larger budget or a smaller pilot_size ({int(per_technique.sum())})"
        )
    return remaining
