"""The bridge from the core's series, techniques, weightings and exact engine to path tables.

* :func:`exact_table`: the exact engine's enumeration (:class:`misseries.exact.ExactProblem`)
  as a :class:`PathTable`; its variance functional equals the engine's variance for any ``N``.
* :func:`pilot_table`: a pilot drawn from the core's techniques, reweighted to each of them.
* :func:`allocation_weighting`: the counterpart of a core weighting for the variance
  functional: the closed-form scaled-factor weighting where one exists (balance, power
  with ``beta >= 1``, the seed's path-level heuristic, prefix weights), else
  :class:`CoreWeighting`, which calls the core itself.
"""

from __future__ import annotations

import numpy as np

from misseries.allocation.table import PathTable
from misseries.allocation.weightings import (
    PathLevelBalance,
    PerTermBalance,
    PerTermPower,
    PrefixBalance,
    ScaledFactorWeighting,
)
from misseries.heuristics import Balance, PerTerm, Power, Prefix, SeedPathLevel, contributions
from misseries.paths import concatenate
from misseries.rng import as_generator
from misseries.technique import path_probabilities, prefix_pdfs


def exact_table(problem) -> PathTable:
    """The paths of an :class:`~misseries.exact.ExactProblem` with their exact probabilities."""
    return PathTable(
        problem.terms,
        problem.pdfs,
        problem.path_probs,
        source="exact",
        lengths=problem.batch.length,
    )


def pilot_table(series, techniques, pilot_counts, seed=None) -> PathTable:
    """Draw ``pilot_counts[k]`` paths from ``techniques[k]`` and tabulate them for allocation.

    Each path carries every technique's prefix densities and complete-path probability
    (eq. (2.3) of docs/theory.md), so the table reweights the pilot to any technique
    (docs/allocation.md, eq. (A.4)). Techniques with different delta levels cannot share
    one table (their densities are with respect to different measures).
    """
    techniques = list(techniques)
    counts = np.asarray(pilot_counts, dtype=np.int64)
    if counts.shape != (len(techniques),):
        raise ValueError(f"pilot_counts: expected {len(techniques)} counts, one per technique, got {pilot_counts}")
    if len({frozenset(t.delta_levels) for t in techniques}) != 1:
        raise ValueError("techniques: a pilot table needs techniques that declare the same delta levels")
    rng = as_generator(seed)
    batch = concatenate([t.sample(int(c), rng) for t, c in zip(techniques, counts) if c > 0])
    terms = series.terms(batch)
    pdfs = prefix_pdfs(techniques, batch)
    path_pdf = path_probabilities(techniques, batch, pdfs)
    return PathTable.from_pilot(terms, pdfs, path_pdf, counts, lengths=batch.length)


class CoreWeighting:
    """Any core weighting, evaluated by the core itself (:func:`misseries.heuristics.contributions`).

    The variance functional differentiates it numerically; the maximum and cutoff
    heuristics are piecewise constant in ``N``, so their gradient is zero almost everywhere
    and only the grid finds their best allocation.
    """

    def __init__(self, weighting) -> None:
        if not hasattr(weighting, "weights"):
            raise ValueError(f"weighting: expected a core weighting with a weights method, got {type(weighting).__name__}")
        self.weighting = weighting
        self.name = weighting.name

    def weights(self, counts, table: PathTable) -> np.ndarray:
        return self.weighting.weights(table.prefix_pdf, table.contributions, counts, table.lengths)

    def path_contributions(self, counts, table: PathTable) -> np.ndarray:
        """``Y[i, m]`` for the paths technique ``i`` can draw (zero elsewhere)."""
        out = np.zeros((table.technique_count, table.path_count))
        for i in range(table.technique_count):
            if counts[i] == 0:
                continue
            rows = np.flatnonzero(table.path_weight[i] > 0)
            per_term = contributions(
                self.weighting, table.prefix_pdf[:, rows], table.contributions[rows], counts, table.lengths[rows], i
            )
            out[i, rows] = per_term.sum(axis=1)
        return out

    def __repr__(self) -> str:
        return f"CoreWeighting({self.weighting!r})"


def allocation_weighting(weighting) -> ScaledFactorWeighting | CoreWeighting:
    """The variance functional's form of a core weighting (closed-form gradient where possible)."""
    if isinstance(weighting, (ScaledFactorWeighting, CoreWeighting)):
        return weighting
    if isinstance(weighting, SeedPathLevel):
        return PathLevelBalance()
    if isinstance(weighting, PerTerm):
        beta = _scaled_exponent(weighting.heuristic)
        if beta == 1.0:
            return PerTermBalance()
        if beta is not None:
            return PerTermPower(beta)
    if isinstance(weighting, Prefix):
        beta = _scaled_exponent(weighting.heuristic)
        if beta is not None:
            return PrefixBalance(weighting.order, beta)
    return CoreWeighting(weighting)


def _scaled_exponent(heuristic) -> float | None:
    if type(heuristic) is Balance:
        return 1.0
    if type(heuristic) is Power and heuristic.param >= 1.0:
        return float(heuristic.param)
    return None
