"""Reusing the pilot: its paths estimate the series too, and join the main run without bias.

A pilot draws ``M_k`` paths from technique ``k``, with counts fixed in advance. Its
multi-sample combination at those counts (eq. (3.1) of docs/theory.md, the main run's
weighting evaluated at ``M``) is an unbiased estimate ``P`` of the series. The main run's
counts ``N`` depend on the pilot, but given the pilot the main estimate ``R`` is unbiased
for every ``N``, since its weights are evaluated at ``N``. So for a weight ``alpha``
fixed before the pilot's values are seen (docs/allocation.md, eq. (A.11))

    E[alpha P + (1 - alpha) R] = alpha E[P] + (1 - alpha) E[E[R | pilot]] = I,

and because ``Cov(P, R) = E[P E[R | pilot]] - I^2 = 0`` the variance is
``alpha^2 Var P + (1 - alpha)^2 Var R``, estimated from both parts' own variance
estimates (eq. (A.12)). ``alpha`` is the pilot's share of the planned work, its paths at
the main run's costs over the budget, ``sum_k M_k c_k / C`` (eq. (A.13)): the best fixed
weight when a pilot path is worth as much per unit of cost as a main-run path. It
depends on the budget, the pilot counts and the costs (timed on random streams of their
own), never on the pilot's values.

Pooling the pilot into the main run's combination (one balance estimator over ``M + N``
samples) is biased, because its weights depend on ``N`` and so on the pilot's values;
so is weighting the two parts by their estimated variances. The exact enumeration in
``tests/core/test_allocation_pilot_reuse.py`` shows both biased and (A.11) exact.

The pilot estimate needs every technique in the pilot, at least two paths each: a pilot
from one technique sees only what that technique can reach, so it would be biased where
the others are needed, and a single path has no variance estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from misseries.allocation.variance import VarianceFunctional


@dataclass(frozen=True)
class PilotEstimate:
    """The pilot as an estimate of the series and its weight in the combination.

    ``weight`` is ``alpha`` of eq. (A.11); it is zero when the pilot is not combined, and
    ``note`` then says why (``value`` and ``variance`` are then NaN).
    """

    value: float
    variance: float
    weight: float
    note: str = ""

    @classmethod
    def unused(cls, note: str) -> PilotEstimate:
        """A pilot that stays out of the estimate, with the reason."""
        return cls(float("nan"), float("nan"), 0.0, note)

    def combine(self, value: float, variance: float) -> tuple[float, float]:
        """The combined value and variance with a main run's ``value`` and ``variance`` (eqs. (A.11)-(A.12))."""
        if self.weight == 0.0:
            return value, variance
        rest = 1.0 - self.weight
        return self.weight * self.value + rest * value, self.weight**2 * self.variance + rest**2 * variance


def pilot_estimate(functional: VarianceFunctional) -> tuple[float, float]:
    """Value and variance estimate of a pilot's multi-sample combination at its own counts.

    ``functional`` holds the pilot table (built with its ``pilot_counts``, as
    :meth:`~misseries.allocation.table.PathTable.from_pilot` does) and the main run's
    weighting. Each technique's paths give a sample mean and its variance, as in the
    main run's estimator.
    """
    table = functional.table
    counts = table.pilot_counts
    if counts is None:
        raise ValueError("table: an exact enumeration is not a pilot; it has no pilot_counts")
    if np.any(counts < 2):
        raise ValueError(
            f"table: the pilot estimate needs two paths or more from every technique, got {counts.tolist()}"
        )
    contributions = functional.path_contributions(counts.astype(np.float64))
    owners = table.owners
    value, variance = 0.0, 0.0
    for technique in range(table.technique_count):
        own = contributions[technique, owners == technique]
        value += float(own.mean())
        variance += float(own.var(ddof=1)) / own.size
    if not (np.isfinite(value) and np.isfinite(variance)):
        raise ValueError(f"table: the pilot estimate is not finite ({value}, variance {variance})")
    return value, variance


def pilot_weight(pilot_counts, costs_per_sample, budget: float) -> float:
    """``alpha = sum_k M_k c_k / C``, the pilot's share of the planned work (eq. (A.13))."""
    work = float(np.dot(np.asarray(pilot_counts, dtype=np.float64), np.asarray(costs_per_sample, dtype=np.float64)))
    if not np.isfinite(work) or work < 0 or not budget > 0:
        raise ValueError(
            f"pilot_counts, costs, budget: expected a finite non-negative work and a positive budget, got {work}, {budget}"
        )
    return min(work / budget, 1.0)


def reuse_pilot(functional: VarianceFunctional, costs_per_sample, budget: float) -> PilotEstimate:
    """The pilot estimate with its weight, or an unused one saying why it cannot join."""
    counts = functional.table.pilot_counts
    if counts is None:
        return PilotEstimate.unused("the table is an exact enumeration, not a pilot")
    if np.any(counts < 2):
        return PilotEstimate.unused(
            f"not combined: the pilot has fewer than two paths from a technique ({counts.tolist()}); "
            "a pilot from one technique sees only what that technique reaches"
        )
    value, variance = pilot_estimate(functional)
    return PilotEstimate(value, variance, pilot_weight(counts, costs_per_sample, budget))
