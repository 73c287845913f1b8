"""Per-pixel allocation of a sampler against a global iteration (docs/combined.md, eq. (C.2)-(C.4)).

A renderer that combines a per-pixel sampler (BDPT: ``n_p`` samples at pixel ``p``, each
with variance ``var_b(p)``) and a global iteration that improves every pixel at once (ray
bundles: ``M`` iterations, per-iteration variance ``var_r(p)``) by inverse-variance
weights has the pixel variance ``1 / (n_p a_p + M b_p)`` with the precisions
``a_p = 1 / var_b(p)`` and ``b_p = 1 / var_r(p)``. The budget problem is

    minimise  V(n, M) = sum_p q_p / (n_p a_p + M b_p)                         (C.2)
    subject to  c_b sum_p n_p + c_r M = C,   n_p >= 0,  M >= 0,

with ``q_p >= 0`` an importance per pixel (1 for the plain variance sum; ``1 / (ref^2 + eps)``
aims at the relative MSE). :class:`PixelVarianceModel` is the model in the form the generic
solvers of :mod:`misseries.allocation.solvers` take (one "technique" per pixel plus the
iteration); :func:`solve_pixels` solves it exactly for any number of pixels: for a fixed
``M`` the optimum is water-filling (eq. (C.3))

    n_p = max(0, mu sqrt(q_p / a_p) - M b_p / a_p),   mu chosen to spend the budget,

and ``min_n V`` is convex in ``M``, which a bounded scalar search finds (eq. (C.4)).
:func:`round_pixel_counts` makes integer counts that stay within the budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar


def _per_pixel(name: str, values, shape=None) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).ravel()
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name}: expected {shape[0]} values (one per pixel), got {array.shape[0]}")
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"{name}: expected finite non-negative values per pixel")
    return array


class PixelVarianceModel:
    """``V(n, M) = sum_p q_p / (n_p a_p + M b_p)`` over the pixels that have a precision (eq. (C.2)).

    ``precision_sampler`` is ``a_p`` (samples' inverse variance), ``precision_iteration``
    ``b_p``; ``importance`` is ``q_p`` (default 1). A pixel with ``a_p = b_p = 0`` has no
    variance estimate from either technique and leaves the objective (it is constant).
    Counts are ordered ``(n_1, ..., n_P, M)``: ``technique_count = P + 1``, as the generic
    solvers expect. ``value`` is ``inf`` where a pixel with precision gets no sample at all.
    """

    def __init__(self, precision_sampler, precision_iteration, importance=None):
        a = _per_pixel("precision_sampler", precision_sampler)
        b = _per_pixel("precision_iteration", precision_iteration, a.shape)
        q = np.ones_like(a) if importance is None else _per_pixel("importance", importance, a.shape)
        self.covered = (a > 0) | (b > 0)
        self.a, self.b, self.q = a, b, np.where(self.covered, q, 0.0)
        self.pixel_count = a.shape[0]
        self.technique_count = self.pixel_count + 1

    def _split(self, counts) -> tuple[np.ndarray, float]:
        counts = np.asarray(counts, dtype=np.float64)
        if counts.shape != (self.technique_count,) or not np.all(np.isfinite(counts)) or np.any(counts < 0):
            raise ValueError(f"counts: expected {self.technique_count} finite non-negative counts (n_p..., M)")
        return counts[:-1], float(counts[-1])

    def pixel_variances(self, counts) -> np.ndarray:
        """``1 / (n_p a_p + M b_p)`` per pixel (0 for uncovered pixels, inf where no sample reaches)."""
        n, m = self._split(counts)
        precision = n * self.a + m * self.b
        with np.errstate(divide="ignore"):
            inverse = np.where(precision > 0, 1.0 / np.where(precision > 0, precision, 1.0), np.inf)
        return np.where(self.covered, inverse, 0.0)

    def value(self, counts) -> float:
        """``V(n, M)`` (eq. (C.2))."""
        terms = self.q * self.pixel_variances(counts)
        return float(np.sum(terms[self.q > 0]))

    def value_and_gradient(self, counts) -> tuple[float, np.ndarray]:
        """``V`` and ``dV/dn_p = -q_p a_p / D_p^2``, ``dV/dM = -sum_p q_p b_p / D_p^2``."""
        variance = self.pixel_variances(counts)
        value = float(np.sum((self.q * variance)[self.q > 0]))
        if not np.isfinite(value):
            return float("inf"), np.full(self.technique_count, np.nan)
        squared = self.q * variance * variance
        return value, np.append(-squared * self.a, -float(np.sum(squared * self.b)))


@dataclass(frozen=True)
class PixelAllocation:
    """Real sample counts per pixel ``n`` and iterations ``M`` with their predicted ``variance``."""

    sampler_counts: np.ndarray
    iterations: float
    variance: float

    @property
    def counts(self) -> np.ndarray:
        """``(n_1, ..., n_P, M)`` in the generic solvers' order."""
        return np.append(self.sampler_counts, self.iterations)


def water_fill(model: PixelVarianceModel, iterations: float, sampler_budget: float, cost_sampler: float) -> np.ndarray:
    """The optimal ``n_p`` for a fixed ``M`` and ``c_b sum n_p = sampler_budget`` (eq. (C.3)).

    Exact: the breakpoints ``mu_p = M b_p / sqrt(q_p a_p)`` where pixel ``p`` starts to get
    samples are sorted, and ``mu`` is solved on the linear piece that spends the budget.
    """
    total = sampler_budget / cost_sampler
    n = np.zeros(model.pixel_count)
    useful = (model.a > 0) & (model.q > 0)
    if total <= 0 or not useful.any():
        return n
    a, b, q = model.a[useful], model.b[useful], model.q[useful]
    slope = np.sqrt(q / a)
    offset = iterations * b / a
    breakpoints = offset / slope
    order = np.argsort(breakpoints)
    slope_sum = np.cumsum(slope[order])
    offset_sum = np.cumsum(offset[order])
    # with the first k pixels active, sum n = mu * slope_sum[k-1] - offset_sum[k-1]
    mu = (total + offset_sum) / slope_sum
    upper = np.append(breakpoints[order][1:], np.inf)
    k = int(np.argmax(mu <= upper))
    chosen = mu[k]
    n[useful] = np.maximum(0.0, chosen * slope - offset)
    n[useful] *= total / max(n[useful].sum(), np.finfo(float).tiny)  # remove rounding drift
    return n


def solve_pixels(model: PixelVarianceModel, cost_sampler: float, cost_iteration: float, budget: float,
                 tolerance: float = 1e-9) -> PixelAllocation:
    """Exact minimiser of :class:`PixelVarianceModel` under ``c_b sum n + c_r M = C`` (eq. (C.3)-(C.4))."""
    for name, value in (("cost_sampler", cost_sampler), ("cost_iteration", cost_iteration), ("budget", budget)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a finite positive number, got {value!r}")
    if not model.covered.any():
        raise ValueError("solve_pixels: no pixel has a variance estimate from either technique")
    most = budget / cost_iteration

    def objective(iterations: float) -> float:
        n = water_fill(model, iterations, budget - cost_iteration * iterations, cost_sampler)
        value = model.value(np.append(n, iterations))
        return value if np.isfinite(value) else np.finfo(float).max

    candidates = [0.0, most]
    result = minimize_scalar(objective, bounds=(0.0, most), method="bounded",
                             options={"xatol": tolerance * most, "maxiter": 500})
    candidates.append(float(result.x))
    best = min(candidates, key=objective)
    n = water_fill(model, best, budget - cost_iteration * best, cost_sampler)
    counts = np.append(n, best)
    return PixelAllocation(n, best, model.value(counts))


def round_pixel_counts(allocation: PixelAllocation, cost_sampler: float, cost_iteration: float,
                       budget: float) -> tuple[np.ndarray, int]:
    """Integer ``(n_p, M)`` near ``allocation`` with ``c_b sum n_p + c_r M <= budget``.

    ``M`` is rounded to nearest when that fits, then every ``n_p`` is floored and the budget
    left buys one more sample for the pixels with the largest remainders (those with a
    positive real count), as many as fit.
    """
    real = np.asarray(allocation.sampler_counts, dtype=np.float64)
    iterations = int(np.floor(allocation.iterations + 0.5))
    floors = np.floor(real + 1e-9).astype(np.int64)
    if cost_iteration * iterations + cost_sampler * floors.sum() > budget * (1 + 1e-12):
        iterations = int(np.floor(allocation.iterations))
    left = budget - cost_iteration * iterations - cost_sampler * floors.sum()
    extra = int(np.floor(left / cost_sampler * (1 + 1e-12))) if left > 0 else 0
    remainder = np.where(real > 0, real - floors, -1.0)
    eligible = int(np.sum(remainder > 1e-12))
    extra = min(extra, eligible)
    if extra > 0:
        chosen = np.argsort(-remainder, kind="stable")[:extra]
        floors[chosen] += 1
    return floors, iterations
