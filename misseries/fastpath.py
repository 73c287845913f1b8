"""The fused fast path of the estimators (see :mod:`misseries.kernels.fused`).

:func:`fused_plan` returns a callable that estimates one batch in a single numba pass, or
``None`` when the configuration is not covered: every technique a grid
:class:`~misseries.techniques.RandomWalk` on one domain without delta levels, a
:class:`~misseries.series.FredholmSeries` whose ``source``, ``kernel`` and ``response`` are
numba ``njit`` functions, and a :class:`~misseries.heuristics.PerTerm`,
:class:`~misseries.heuristics.Prefix` or :class:`~misseries.heuristics.SeedPathLevel`
weighting. The result is bit-identical to the general path (a test checks it).
"""

from __future__ import annotations

import numpy as np

from misseries.heuristics import PerTerm, Prefix, SeedPathLevel
from misseries.series import FredholmSeries
from misseries.techniques import RandomWalk


def _is_jitted(function) -> bool:
    return hasattr(function, "py_func") and hasattr(function, "signatures")


def _pack(tables):
    k = len(tables)
    start_bins = np.array([t["start_cdf"].size for t in tables], dtype=np.int64)
    rows = np.array([t["transition_cdf"].shape[0] for t in tables], dtype=np.int64)
    bins = np.array([t["transition_cdf"].shape[1] for t in tables], dtype=np.int64)
    survival_rows = np.array([t["survival"].size for t in tables], dtype=np.int64)
    start_cdf = np.ones((k, start_bins.max()))
    start_density = np.zeros((k, start_bins.max()))
    transition_cdf = np.ones((k, rows.max(), bins.max()))
    transition_density = np.zeros((k, rows.max(), bins.max()))
    survival = np.zeros((k, survival_rows.max()))
    step_rows = np.array([np.lcm(r, s) for r, s in zip(rows, survival_rows)], dtype=np.int64)
    step_density = np.zeros((k, step_rows.max(), bins.max()))
    for i, t in enumerate(tables):
        fine = np.arange(step_rows[i])
        # the same double products as survival * transition density in the kernels
        step_density[i, : step_rows[i], : bins[i]] = (
            t["survival"][fine * survival_rows[i] // step_rows[i], None]
            * t["transition_density"][fine * rows[i] // step_rows[i]]
        )
    for i, t in enumerate(tables):
        start_cdf[i, : start_bins[i]] = t["start_cdf"]
        start_density[i, : start_bins[i]] = t["start_density"]
        transition_cdf[i, : rows[i], : bins[i]] = t["transition_cdf"]
        transition_density[i, : rows[i], : bins[i]] = t["transition_density"]
        survival[i, : survival_rows[i]] = t["survival"]
    return dict(
        start_survival=np.array([t["start_survival"] for t in tables]), start_cdf=start_cdf, start_bins=start_bins,
        start_density=start_density, transition_cdf=transition_cdf.reshape(k * rows.max(), bins.max()), transition_density=transition_density,
        rows=rows, bins=bins, survival=survival, survival_rows=survival_rows,
        depth=np.array([t["depth"] for t in tables], dtype=np.int64),
        step_density=step_density, step_rows=step_rows,
        start_width=np.array([(t["high"] - t["low"]) / n for t, n in zip(tables, start_bins)]),
        bin_width=np.array([(t["high"] - t["low"]) / n for t, n in zip(tables, bins)]),
    )


def fused_plan(series, techniques, weighting):
    """``estimate(n, rng, own, counts) -> F[n]`` for a covered configuration, else ``None``."""
    from misseries.kernels.fused import PER_TERM, SEED_PATH

    if not isinstance(series, FredholmSeries) or series.depth is not None:
        return None
    if not all(_is_jitted(f) for f in (series.source, series.kernel, series.response)):
        return None
    if not all(isinstance(t, RandomWalk) and t.grid_tables is not None and not t.delta_levels for t in techniques):
        return None
    tables = [t.grid_tables for t in techniques]
    if len({(t["low"], t["high"], t["discrete"]) for t in tables}) != 1 or tables[0]["discrete"]:
        return None
    if isinstance(weighting, PerTerm):
        mode, tag, param, order = PER_TERM, weighting.heuristic.tag, weighting.heuristic.param, 0
    elif isinstance(weighting, Prefix):
        mode, tag, param, order = PER_TERM, weighting.heuristic.tag, weighting.heuristic.param, int(weighting.order)
    elif isinstance(weighting, SeedPathLevel):
        mode, tag, param, order = SEED_PATH, 0, 0.0, 0
    else:
        return None
    packed = _pack(tables)
    low, high = float(tables[0]["low"]), float(tables[0]["high"])

    def estimate(n: int, rng, own: int, counts) -> np.ndarray:
        from misseries.kernels.fused import build
        from misseries.kernels.weights import OWN_DENSITY_ZERO

        kernel = build(series.source, series.kernel, series.response, tag, low, high, mode, order, len(techniques))
        out = np.empty(int(n))
        p = packed
        code = kernel(int(n), rng, int(own), p["start_survival"], p["start_cdf"], p["start_bins"],
                      p["start_density"], p["transition_cdf"], p["transition_density"], p["rows"], p["bins"],
                      p["survival"], p["survival_rows"], p["depth"], p["step_density"], p["step_rows"],
                      p["start_width"], p["bin_width"], np.asarray(counts, dtype=float), float(param), out)
        if code == OWN_DENSITY_ZERO:
            raise ValueError(f"techniques[{own}] drew a path whose own prefix density is zero")
        return out

    return estimate
