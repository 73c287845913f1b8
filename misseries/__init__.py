"""misseries: multiple importance sampling for series of nested integrals.

A *series* (:mod:`misseries.series`) has terms over per-level domains; *techniques*
(:mod:`misseries.technique`, :mod:`misseries.techniques`) are modified densities with Dirac
termination; *weightings* (:mod:`misseries.heuristics`, :mod:`misseries.optimal`) combine
them; estimators (:mod:`misseries.estimator`) and the exact engine (:mod:`misseries.exact`)
evaluate the combination. docs/concepts.md tells the story, docs/theory.md numbers the
equations that the code cites.

Names are loaded on first use, so ``import misseries`` imports numpy only (numba is
imported, and kernels compiled or loaded from the cache, when a kernel first runs).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "Box": "domains", "Interval": "domains", "FiniteSet": "domains", "Sphere": "domains",
    "PathBatch": "paths",
    "Series": "series", "TabulatedSeries": "series", "FredholmSeries": "series", "LinearSystemSeries": "series",
    "Technique": "technique", "Mixture": "technique", "prefix_pdfs": "technique",
    "path_probabilities": "technique", "check_compatible": "technique",
    "RandomWalk": "techniques", "TabulatedTechnique": "techniques",
    "Histogram": "densities", "HistogramTransition": "densities", "HistogramSurvival": "densities",
    "Independent": "densities", "Uniform": "densities",
    "Balance": "heuristics", "Power": "heuristics", "Maximum": "heuristics", "Cutoff": "heuristics",
    "PerTerm": "heuristics", "SeedPathLevel": "heuristics", "Prefix": "heuristics",
    "OptimalPerTerm": "heuristics",
    "alphas_exact": "optimal", "alphas_from_pilot": "optimal",
    "ExactProblem": "exact", "ExactResult": "exact",
    "Estimate": "estimate", "Accumulator": "stats",
    "MultiSampleEstimator": "estimator", "OneSampleEstimator": "estimator",
    "as_generator": "rng", "spawn": "rng",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'misseries' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"misseries.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
