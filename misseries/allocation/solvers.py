"""Minimise V(N) under the cost budget sum_i c_i N_i = C: projected gradient, NLopt, grid.

All solvers work in budget *shares* ``x_i = c_i N_i / C`` on the simplex
``sum_i x_i = 1``, ``x_i >= delta`` (``delta`` the optional defensive minimum share), and
minimise ``F(x) = C V(C x / c)`` (docs/allocation.md, eq. (A.7)). For the usual
weightings ``V`` is homogeneous of degree -1 in ``N``, so ``F`` is the variance times
cost (the inverse efficiency) and does not depend on ``C``.

* ``"projected-gradient"``: the seed's method, a gradient step followed by projection
  onto the constraint set, with a backtracking line search.
* ``"slsqp"``, ``"mma"``, ``"ccsa"``: NLopt's LD_SLSQP, LD_MMA and LD_CCSAQ on the same
  problem (MMA and CCSA in a bound-constrained form, since they take no equalities).
* ``"grid"``: brute force over a lattice of the simplex; the reference for 2-3 techniques.

A technique may get a zero share unless ``minimum_share`` forbids it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Protocol

import nlopt
import numpy as np

METHODS = ("projected-gradient", "slsqp", "mma", "ccsa", "grid")
_NLOPT_ALGORITHMS = {"slsqp": nlopt.LD_SLSQP, "mma": nlopt.LD_MMA, "ccsa": nlopt.LD_CCSAQ}


class VarianceModel(Protocol):
    """What a solver needs: ``technique_count`` and ``value_and_gradient(counts)``.

    :class:`~misseries.allocation.variance.VarianceFunctional` is one; a renderer may
    pass its own model built from per-pixel estimates. ``value`` must be ``inf`` (and the
    gradient NaN) where the counts make the combination biased. A model may also have
    ``value(counts)`` alone, which the grid uses when present.
    """

    technique_count: int

    def value_and_gradient(self, counts: np.ndarray) -> tuple[float, np.ndarray]: ...


@dataclass(frozen=True)
class AllocationProblem:
    """A variance model, the cost of one sample of each technique and the budget.

    ``costs`` and ``budget`` share one unit (seconds, or samples with all costs 1).
    ``minimum_share`` is the defensive share of the budget every technique keeps.
    """

    model: VarianceModel
    costs: np.ndarray
    budget: float
    minimum_share: float = 0.0

    def __post_init__(self) -> None:
        n = int(self.model.technique_count)
        costs = np.asarray(self.costs, dtype=np.float64)
        if costs.shape != (n,) or not np.all(np.isfinite(costs)) or np.any(costs <= 0):
            raise ValueError(f"costs: expected {n} finite positive costs per sample, got {self.costs}")
        budget = float(self.budget)
        if not np.isfinite(budget) or budget <= 0:
            raise ValueError(f"budget: expected a finite positive number, got {self.budget}")
        share = float(self.minimum_share)
        if not 0.0 <= share <= 1.0 / n:
            raise ValueError(f"minimum_share: expected a share in [0, 1/{n}], got {self.minimum_share}")
        object.__setattr__(self, "costs", costs)
        object.__setattr__(self, "budget", budget)
        object.__setattr__(self, "minimum_share", share)

    @property
    def technique_count(self) -> int:
        """Number of techniques ``n``."""
        return self.costs.shape[0]

    def counts(self, shares) -> np.ndarray:
        """Real sample counts ``N = C x / c`` of budget shares ``x``."""
        return self.budget * np.asarray(shares, dtype=np.float64) / self.costs

    def objective(self, shares) -> tuple[float, np.ndarray]:
        """``F(x) = C V(C x / c)`` and ``dF/dx = C^2 / c * dV/dN`` (eq. (A.7))."""
        value, gradient = self.model.value_and_gradient(self.counts(shares))
        return self.budget * value, self.budget**2 / self.costs * np.asarray(gradient)


@dataclass(frozen=True)
class Allocation:
    """A solver's answer: budget shares, real counts, predicted variance and diagnostics."""

    shares: np.ndarray
    counts: np.ndarray
    variance: float
    method: str
    evaluations: int
    kkt_residual: float
    notes: tuple[str, ...] = field(default_factory=tuple)


def solve(
    problem: AllocationProblem,
    method: str = "slsqp",
    tolerance: float = 1e-10,
    max_evaluations: int = 2000,
    start=None,
    grid_resolution: int = 60,
) -> Allocation:
    """Minimise the variance of ``problem`` with ``method`` (one of :data:`METHODS`).

    ``start`` are initial shares (equal shares by default, moved inside the defensive
    floor). ``tolerance`` is the relative change of the objective at which iterative
    methods stop; ``grid_resolution`` the lattice step ``1/resolution`` of ``"grid"``.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if method == "grid":
        shares, evaluations = _grid(problem, grid_resolution)
        return _finish(problem, shares, method, evaluations)
    starts = [_initial_shares(problem, start)] if start is not None else _default_starts(problem)
    best, best_value, evaluations = None, np.inf, 0
    for initial in starts:
        if method == "projected-gradient":
            shares, used = _projected_gradient(problem, initial, tolerance, max_evaluations)
        else:
            shares, used = _nlopt(problem, initial, method, tolerance, max_evaluations)
        evaluations += used
        value = problem.objective(shares)[0]
        if best is None or value < best_value:
            best, best_value = shares, value
    notes = ()
    if method != "projected-gradient" and kkt_residual(problem, best) > POLISH_KKT:
        # NLopt can stop early (round-off limits); projected gradient finishes from there.
        polished, used = _projected_gradient(problem, best, tolerance, max_evaluations)
        evaluations += used
        if problem.objective(polished)[0] <= best_value:
            best, notes = polished, ("polished by projected gradient",)
    return _finish(problem, best, method, evaluations, notes)


POLISH_KKT = 1e-7


COARSE_GRID_POINTS = 300
COARSE_GRID_RESOLUTION = 24


def _default_starts(problem: AllocationProblem) -> list[np.ndarray]:
    """Equal shares and the best point of a coarse simplex lattice.

    The variance is not convex in the shares in general (a generated three-technique
    problem had a local minimum at a vertex six times worse than the global one), so a
    local method started only from equal shares can stop far from the optimum. The coarse
    lattice puts a second start in the right basin; the better of the two local optima is
    returned. Its step is ``1 / COARSE_GRID_RESOLUTION``, coarser where that would take
    more than :data:`COARSE_GRID_POINTS` points: the lattice only picks the basin, and it
    is evaluated inside a timed budget (two-phase estimation), so it is kept small.
    """
    equal = _initial_shares(problem, None)
    n = problem.technique_count
    resolution = 1
    while resolution < COARSE_GRID_RESOLUTION and math.comb(resolution + 1 + n - 1, n - 1) <= COARSE_GRID_POINTS:
        resolution += 1
    try:
        coarse, _ = _grid(problem, resolution)
    except ValueError:
        return [equal]
    return [equal, coarse]


def grid_shares(technique_count: int, resolution: int, minimum_share: float = 0.0) -> np.ndarray:
    """Every point ``k / resolution`` of the simplex, mapped inside the defensive floor."""
    if int(resolution) != resolution or resolution < 1:
        raise ValueError(f"resolution: expected a positive integer, got {resolution}")
    points = [
        c
        for c in itertools.product(range(resolution + 1), repeat=technique_count - 1)
        if sum(c) <= resolution
    ]
    lattice = np.array([(*c, resolution - sum(c)) for c in points], dtype=np.float64) / resolution
    return minimum_share + (1.0 - technique_count * minimum_share) * lattice


def project_to_simplex(point, minimum_share: float = 0.0) -> np.ndarray:
    """Euclidean projection onto ``{x : sum x = 1, x >= minimum_share}`` (sort and threshold)."""
    point = np.asarray(point, dtype=np.float64)
    mass = 1.0 - point.shape[0] * minimum_share
    shifted = point - minimum_share
    ordered = np.sort(shifted)[::-1]
    running = np.cumsum(ordered) - mass
    index = np.arange(1, point.shape[0] + 1)
    last = np.nonzero(ordered - running / index > 0)[0][-1]
    threshold = running[last] / (last + 1)
    return minimum_share + np.maximum(shifted - threshold, 0.0)


def kkt_residual(problem: AllocationProblem, shares, active_tolerance: float = 1e-7) -> float:
    """How far ``shares`` are from the KKT condition of the budget problem, relative.

    At an optimum, every technique above the floor has the same marginal objective
    reduction per unit of budget ``dF/dx_i = lambda`` (equal ``dV/dN_i / c_i``), and a
    technique held at the floor has ``dF/dx_i >= lambda`` (eq. (A.9)). Returns the
    largest violation divided by ``|lambda|``; ``inf`` where the objective is not finite.
    """
    shares = np.asarray(shares, dtype=np.float64)
    value, gradient = problem.objective(shares)
    if not np.isfinite(value) or not np.all(np.isfinite(gradient)):
        return float("inf")
    active = shares > problem.minimum_share + active_tolerance
    multiplier = float(np.dot(shares[active], gradient[active]) / shares[active].sum())
    scale = max(abs(multiplier), np.abs(gradient).max() * 1e-12, np.finfo(float).tiny)
    spread = np.abs(gradient[active] - multiplier).max(initial=0.0)
    below = np.maximum(multiplier - gradient[~active], 0.0).max(initial=0.0)
    return float(max(spread, below) / scale)


def round_counts(counts, costs, budget: float, minimum=None) -> np.ndarray:
    """Integer counts near ``counts`` whose cost ``sum c_i n_i`` stays within ``budget``.

    Floors every count (keeping at least ``minimum[i]``), then spends what is left one
    sample at a time on the technique furthest below its real count among those that
    still fit, until no technique with a positive real count fits. With unit costs and
    an integer budget the total is the budget exactly (largest remainders).
    """
    counts = np.asarray(counts, dtype=np.float64)
    costs = np.asarray(costs, dtype=np.float64)
    if counts.shape != costs.shape or np.any(counts < 0) or not np.all(np.isfinite(counts)):
        raise ValueError(f"counts: expected finite non-negative counts of shape {costs.shape}, got {counts}")
    floor = np.zeros(counts.shape, dtype=np.int64) if minimum is None else np.asarray(minimum, dtype=np.int64)
    rounded = np.maximum(np.floor(counts + 1e-9).astype(np.int64), floor)
    left = budget - float(np.dot(rounded, costs))
    if left < -1e-9 * budget:
        raise ValueError(f"budget: {budget} cannot pay the minimum counts {floor.tolist()} at costs {costs.tolist()}")
    eligible = counts > 1e-9 * counts.max()  # a share a solver left at rounding noise stays zero
    while True:
        fits = eligible & (costs <= left + 1e-9 * budget)
        if not fits.any():
            return rounded
        deficit = np.where(fits, (counts - rounded) * costs, -np.inf)
        chosen = int(np.argmax(deficit))
        rounded[chosen] += 1
        left -= costs[chosen]


def _initial_shares(problem: AllocationProblem, start) -> np.ndarray:
    n = problem.technique_count
    if start is None:
        return np.full(n, 1.0 / n)
    start = np.asarray(start, dtype=np.float64)
    if start.shape != (n,) or not np.all(np.isfinite(start)) or np.any(start < 0):
        raise ValueError(f"start: expected {n} finite non-negative shares, got {start}")
    return project_to_simplex(start / start.sum(), problem.minimum_share)


def _projected_gradient(problem, shares, tolerance, max_evaluations):
    """Gradient steps, each projected onto the constraint set (the seed's method).

    The step length is the Barzilai-Borwein estimate of the inverse curvature, halved
    until the projected step decreases the objective enough (Armijo); iteration stops
    when the KKT residual or the relative change of the objective is below ``tolerance``.
    """
    value, gradient = problem.objective(shares)
    if not np.isfinite(value):
        raise ValueError("start: the variance is infinite at the initial shares (a region is uncovered)")
    evaluations = 1
    step = 1.0 / max(np.abs(gradient).max(), np.finfo(float).tiny)
    while evaluations < max_evaluations:
        while True:
            point = shares - step * gradient
            if not np.all(np.isfinite(point)):  # a huge Barzilai-Borwein step overflowed
                step = 1.0 / max(np.abs(gradient).max(), np.finfo(float).tiny)
                point = shares - step * gradient
            trial = project_to_simplex(point, problem.minimum_share)
            trial_value, trial_gradient = problem.objective(trial)
            evaluations += 1
            decrease = np.dot(gradient, shares - trial)
            if np.isfinite(trial_value) and trial_value <= value - 1e-4 * decrease:
                break
            step *= 0.5
            if step * np.abs(gradient).max() < 1e-15 or evaluations >= max_evaluations:
                return shares, evaluations
        moved, turned = trial - shares, trial_gradient - gradient
        stalled = abs(value - trial_value) <= 1e-15 * abs(value)
        shares, value, gradient = trial, trial_value, trial_gradient
        if stalled or _stationary(problem, shares, gradient, tolerance):
            return shares, evaluations
        curvature = np.dot(moved, turned)
        step = np.dot(moved, moved) / curvature if curvature > 0 else 2.0 * step
    return shares, evaluations


def _stationary(problem, shares, gradient, tolerance) -> bool:
    largest = np.abs(gradient).max()
    if largest == 0.0:  # no direction changes the variance (e.g. it is 0: a zero-variance technique)
        return True
    projected = project_to_simplex(shares - gradient / largest, problem.minimum_share)
    return float(np.abs(projected - shares).max()) <= tolerance


def _nlopt(problem, shares, method, tolerance, max_evaluations):
    """NLopt's gradient methods on the budget problem.

    SLSQP takes the shares with the equality ``sum x = 1``. MMA and CCSA take no
    equalities and converge slowly along an active inequality, so they get the
    bound-constrained form ``x = delta + (1 - n delta) y / sum(y)``, ``0 <= y <= 1``
    (eq. (A.8)): every ``y`` is feasible and the objective is invariant to scaling ``y``.
    """
    n = problem.technique_count
    floor = problem.minimum_share
    mass = 1.0 - n * floor
    state = {"evaluations": 0, "best": None, "best_value": np.inf}
    ratio_form = method != "slsqp"

    def to_shares(point):
        point = np.clip(point, 0.0, 1.0)
        if not ratio_form:
            return floor + point
        return floor + mass * point / max(point.sum(), np.finfo(float).tiny)

    def objective(point, gradient_out):
        shares_now = to_shares(point)
        value, gradient = problem.objective(shares_now)
        state["evaluations"] += 1
        if not np.isfinite(value):
            value, gradient = np.finfo(float).max, np.zeros(n)
        elif value < state["best_value"]:
            state["best"], state["best_value"] = shares_now, value
        if gradient_out.size:
            if ratio_form:
                total = max(np.clip(point, 0.0, 1.0).sum(), np.finfo(float).tiny)
                relative = (shares_now - floor) / mass
                gradient_out[:] = mass * (gradient - np.dot(gradient, relative)) / total
            else:
                gradient_out[:] = gradient
        return float(value)

    def budget_used(point, gradient_out):
        if gradient_out.size:
            gradient_out[:] = 1.0
        return float(point.sum() - mass)

    optimizer = nlopt.opt(_NLOPT_ALGORITHMS[method], n)
    optimizer.set_min_objective(objective)
    optimizer.set_lower_bounds(np.zeros(n))
    if ratio_form:
        optimizer.set_upper_bounds(np.ones(n))
        initial = (shares - floor) / mass
        initial = initial / initial.max()
    else:
        optimizer.add_equality_constraint(budget_used, 1e-14)
        optimizer.set_upper_bounds(np.full(n, mass))
        initial = shares - floor
    optimizer.set_xtol_rel(tolerance)
    optimizer.set_maxeval(max_evaluations)
    try:
        optimizer.optimize(initial)
    except nlopt.RoundoffLimited:
        pass  # the objective already recorded the best point seen in ``state``
    if state["best"] is None:
        raise ValueError("start: the variance is infinite at every point the solver tried (a region is uncovered)")
    return project_to_simplex(state["best"], floor), state["evaluations"]


def _grid(problem, resolution):
    best, best_value = None, np.inf
    candidates = grid_shares(problem.technique_count, resolution, problem.minimum_share)
    value_only = getattr(problem.model, "value", None)
    for shares in candidates:
        if value_only is None:
            value = problem.objective(shares)[0]
        else:
            value = problem.budget * value_only(problem.counts(shares))
        if value < best_value:
            best, best_value = shares, value
    if best is None:
        raise ValueError("grid: the variance is infinite at every grid point")
    return best, len(candidates)


def _finish(problem, shares, method, evaluations, notes=()) -> Allocation:
    counts = problem.counts(shares)
    variance, _ = problem.model.value_and_gradient(counts)
    if problem.minimum_share > 0:
        notes = (*notes, f"defensive minimum share {problem.minimum_share:g}")
    return Allocation(
        shares=shares,
        counts=counts,
        variance=float(variance),
        method=method,
        evaluations=evaluations,
        kkt_residual=kkt_residual(problem, shares) if method != "grid" else float("nan"),
        notes=notes,
    )
