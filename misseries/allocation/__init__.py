"""Cost-driven allocation of samples between techniques (docs/allocation.md).

The variance functional ``V(N)`` of a combination (:mod:`~misseries.allocation.variance`,
from a :class:`PathTable` that is an exact enumeration or a reweighted pilot), the
measured cost of a sample (:mod:`~misseries.allocation.costs`), solvers for the budget
problem ``min V(N)`` subject to ``sum c_i N_i = C`` (:mod:`~misseries.allocation.solvers`),
two-phase estimation, pilot then main run (:mod:`~misseries.allocation.two_phase`), and
the pilot's own estimate joined to the main run's (:mod:`~misseries.allocation.pilot_reuse`).
"""

from misseries.allocation.costs import Costs, batch_cost, measure_costs
from misseries.allocation.pilot_reuse import PilotEstimate, pilot_estimate, pilot_weight, reuse_pilot
from misseries.allocation.result import AllocationResult, MainRun
from misseries.allocation.solvers import (
    METHODS,
    Allocation,
    AllocationProblem,
    VarianceModel,
    grid_shares,
    kkt_residual,
    project_to_simplex,
    round_counts,
    solve,
)
from misseries.allocation.table import PathTable
from misseries.allocation.two_phase import Budget, TwoPhaseSource, pilot_counts, two_phase
from misseries.allocation.variance import SummedVariance, VarianceFunctional
from misseries.allocation.weightings import (
    CountWeighting,
    PathLevelBalance,
    PerTermBalance,
    PerTermPower,
    PrefixBalance,
    ScaledFactorWeighting,
)

__all__ = [
    "METHODS",
    "Allocation",
    "AllocationProblem",
    "AllocationResult",
    "Budget",
    "Costs",
    "CountWeighting",
    "MainRun",
    "PathLevelBalance",
    "PathTable",
    "PilotEstimate",
    "PerTermBalance",
    "PerTermPower",
    "PrefixBalance",
    "ScaledFactorWeighting",
    "SummedVariance",
    "TwoPhaseSource",
    "VarianceFunctional",
    "VarianceModel",
    "batch_cost",
    "grid_shares",
    "kkt_residual",
    "measure_costs",
    "pilot_counts",
    "pilot_estimate",
    "pilot_weight",
    "project_to_simplex",
    "reuse_pilot",
    "round_counts",
    "solve",
    "two_phase",
]
