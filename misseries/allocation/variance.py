"""The variance functional V(N) of a multi-sample combination and its gradient in N.

With ``N_i`` independent paths from technique ``i`` and per-path contribution
``Y_i(z) = sum_j w_ij(z) L_j(z) / P_ij(z)``, the combination's variance is
(docs/allocation.md, eq. (A.1))

    V(N) = sum_i (1 / N_i) Var_i[Y_i],

where ``Var_i`` is the variance under technique ``i``. For one integral and the balance
heuristic this is THEORY.md's corrected formula (eq. (A.2)); the seed's printed eq. (3)
carries a spurious factor ``n``. The expectations come from a :class:`PathTable`:
exactly, when the table enumerates a discrete problem, or empirically, when it holds a
pilot reweighted to each technique (eq. (A.4), self-normalised per technique). A table
with ``groups`` sums the variances of independent estimates that share the counts (one
per pixel, say).

For scaled-factor weightings (eq. (A.5)) write ``Y_i = N_i^beta Z_i``; then
``V = sum_i N_i^(2 beta - 1) Var_i[Z_i]`` is defined at ``N_i = 0`` and the gradient is
closed (eq. (A.6)). Other weightings get a central finite-difference gradient; a
weighting may give the per-path contributions itself (``path_contributions``), as the
core's optimal weights must, whose contributions do not vanish where ``L_j = 0``.
"""

from __future__ import annotations

import numpy as np

from misseries.allocation.table import PathTable
from misseries.allocation.weightings import CountWeighting, PerTermBalance, ScaledFactorWeighting


class UncoveredError(ValueError):
    """Raised where the counts leave a path with a non-zero contribution that no technique can draw."""


class VarianceFunctional:
    """``V(N)`` and ``dV/dN`` of a combination, from a :class:`PathTable` and a weighting.

    Counts that leave part of the integrand uncovered (the combination would be biased)
    have ``V = inf``: :meth:`value` returns ``inf`` there.

    Parameters
    ----------
    table : PathTable
        Exact enumeration or pilot.
    weighting : CountWeighting, optional
        The combination's weights as a function of the counts; per-term balance by default.
    groups : array of int (M,), optional
        Group of each path; the functional is the sum of the groups' variances.
    """

    def __init__(self, table: PathTable, weighting: CountWeighting | None = None, groups=None) -> None:
        if not isinstance(table, PathTable):
            raise ValueError(f"table: expected a PathTable, got {type(table).__name__}")
        self.table = table
        self.weighting = PerTermBalance() if weighting is None else weighting
        if not isinstance(self.weighting, CountWeighting):
            raise ValueError(f"weighting: expected a CountWeighting, got {type(self.weighting).__name__}")
        if groups is None:
            self._groups = np.zeros(table.path_count, dtype=np.int64)
        else:
            groups = np.asarray(groups)
            if groups.shape != (table.path_count,) or not np.issubdtype(groups.dtype, np.integer) or np.any(groups < 0):
                raise ValueError(f"groups: expected {table.path_count} non-negative integers, got shape {groups.shape}")
            self._groups = groups.astype(np.int64)
        self._group_count = int(self._groups.max()) + 1
        self._normalised_weight = self._normalise(table.path_weight)
        self._nonzero = table.contributions != 0
        if isinstance(self.weighting, ScaledFactorWeighting):
            # Only the (path, level) entries with L_j != 0 matter: keep them as flat arrays.
            self._rows, columns = np.nonzero(self._nonzero)
            factor = np.asarray(self.weighting.factor(table), dtype=np.float64)[:, self._rows, columns]
            pdf = table.prefix_pdf[:, self._rows, columns]
            with np.errstate(divide="ignore", invalid="ignore"):
                self._factor_over_pdf = np.where(pdf > 0, factor / np.where(pdf > 0, pdf, 1.0), 0.0)
            self._factor = factor
            self._entry_terms = table.contributions[self._rows, columns]

    @property
    def technique_count(self) -> int:
        """Number of techniques ``n``."""
        return self.table.technique_count

    def value(self, counts) -> float:
        """``V(N)`` (eq. (A.1)); ``inf`` where the counts leave the integrand uncovered."""
        counts = self._check_counts(counts)
        try:
            if isinstance(self.weighting, ScaledFactorWeighting):
                return self._scaled_factor(counts, with_gradient=False)[0]
            return self._general_value(counts)
        except UncoveredError:
            return float("inf")

    def gradient(self, counts) -> np.ndarray:
        """``dV/dN`` (eq. (A.6) for scaled-factor weightings, central differences otherwise)."""
        return self.value_and_gradient(counts)[1]

    def value_and_gradient(self, counts) -> tuple[float, np.ndarray]:
        """Both at once; the gradient is NaN where the value is ``inf``."""
        counts = self._check_counts(counts)
        try:
            if isinstance(self.weighting, ScaledFactorWeighting):
                return self._scaled_factor(counts, with_gradient=True)
            return self._general_value(counts), self._finite_difference_gradient(counts)
        except UncoveredError:
            return float("inf"), np.full(counts.shape, np.nan)

    def technique_variances(self, counts) -> np.ndarray:
        """``Var_i[Y_i]`` per technique (the variance of one path's contribution), ``0`` at ``N_i = 0``."""
        counts = self._check_counts(counts)
        variances = self._variance_per_technique(self._contributions_at(counts))
        return np.where(counts > 0, variances, 0.0)

    def path_contributions(self, counts) -> np.ndarray:
        """``Y[i, m]``: what path ``m`` contributes had technique ``i`` drawn it, at ``counts``.

        The per-sample estimate of eq. (3.1) of docs/theory.md, zero where technique
        ``i`` cannot draw the path or has count zero. Raises :class:`UncoveredError` where
        the counts leave a non-zero contribution uncovered.
        """
        return self._contributions_at(self._check_counts(counts))

    def _check_counts(self, counts) -> np.ndarray:
        counts = np.asarray(counts, dtype=np.float64)
        if counts.shape != (self.technique_count,):
            raise ValueError(f"counts: expected {self.technique_count} values, got shape {counts.shape}")
        if not np.all(np.isfinite(counts)) or np.any(counts < 0) or not np.any(counts > 0):
            raise ValueError(f"counts: expected finite non-negative values with at least one positive, got {counts}")
        return counts

    # -- scaled-factor weightings: closed form, eq. (A.6) ------------------------------

    def _scaled_factor(self, counts: np.ndarray, with_gradient: bool):
        beta = self.weighting.exponent
        scale = counts**beta
        denominator = scale @ self._factor  # sum_k N_k^beta g_kj, per entry with L_j != 0
        if np.any(denominator <= 0):
            raise UncoveredError("counts leave a non-zero contribution uncovered")
        inverse = 1.0 / denominator
        level_terms = self._factor_over_pdf * (self._entry_terms * inverse)  # (n, entries)
        reduced = self._per_path(level_terms)  # Z_im
        power = 2.0 * beta - 1.0
        with np.errstate(divide="ignore"):
            multiplier = np.where(counts > 0, counts**power, 0.0)
        variances = self._covariance(reduced, reduced)
        value = float(np.dot(multiplier, variances))
        if not with_gradient:
            return value, None
        explicit = np.where(counts > 0, power * counts ** (power - 1.0), 1.0 if power == 1.0 else 0.0)
        gradient = explicit * variances
        scale_derivative = beta * counts ** (beta - 1.0)
        for k in range(self.technique_count):
            share = self._factor[k] * inverse  # g_kj / D_j
            derivative = -scale_derivative[k] * self._per_path(level_terms * share)  # dZ_i/dN_k
            gradient[k] += 2.0 * np.dot(multiplier, self._covariance(reduced, derivative))
        return value, gradient

    def _per_path(self, entries: np.ndarray) -> np.ndarray:
        """Sum flat (path, level) entries over the levels of each path: ``(n, M)``."""
        paths = self.table.path_count
        return np.stack([np.bincount(self._rows, row, paths) for row in entries])

    # -- any other weighting: weights from the callable, numeric gradient ---------------

    def _general_value(self, counts: np.ndarray) -> float:
        variances = self._variance_per_technique(self._contributions_at(counts))
        positive = counts > 0
        return float(np.sum(variances[positive] / counts[positive]))

    def _contributions_at(self, counts: np.ndarray) -> np.ndarray:
        """``Y[i, m]``: path ``m``'s contribution had technique ``i`` drawn it (eq. (A.1))."""
        drawable = (counts[:, None, None] > 0) & (self.table.prefix_pdf > 0)
        if np.any(self._nonzero & ~drawable.any(axis=0)):
            raise UncoveredError("counts leave a non-zero contribution uncovered")
        n, m, j = self.technique_count, self.table.path_count, self.table.level_count
        if hasattr(self.weighting, "path_contributions"):
            contributions = np.asarray(self.weighting.path_contributions(counts, self.table), dtype=np.float64)
            if contributions.shape != (n, m) or not np.all(np.isfinite(contributions)):
                raise ValueError(f"weighting: expected finite path contributions of shape {(n, m)}")
            return contributions
        weights = np.asarray(self.weighting.weights(counts, self.table), dtype=np.float64)
        if weights.shape != (n, m, j) or not np.all(np.isfinite(weights)):
            raise ValueError(f"weighting: expected finite weights of shape {(n, m, j)}, got {weights.shape}")
        coverage = np.where(drawable, weights, 0.0).sum(axis=0)
        if np.any(self._nonzero & (np.abs(coverage - 1.0) > 1e-9)):
            raise ValueError(f"weighting: {self.weighting.name} weights do not sum to one where the integrand is non-zero")
        return self._path_contributions(weights)

    def _path_contributions(self, weights: np.ndarray) -> np.ndarray:
        pdf = self.table.prefix_pdf
        live = self._nonzero[None] & (pdf > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(live, weights * self.table.contributions[None] / np.where(live, pdf, 1.0), 0.0)
        return terms.sum(axis=2)  # Y_im

    def _variance_per_technique(self, contributions: np.ndarray) -> np.ndarray:
        return self._covariance(contributions, contributions)

    def _finite_difference_gradient(self, counts: np.ndarray) -> np.ndarray:
        gradient = np.empty_like(counts)
        base_step = 1e-5 * counts.max()
        for k in range(counts.shape[0]):
            step = max(1e-5 * counts[k], base_step)
            up = counts.copy()
            up[k] += step
            down = counts.copy()
            down[k] = max(counts[k] - step, 0.0)
            value_down = self._general_value(down) if down.any() else np.inf
            gradient[k] = (self._general_value(up) - value_down) / (up[k] - down[k])
        return gradient

    def _normalise(self, weight: np.ndarray) -> np.ndarray:
        """The table's weights divided by their sum per technique and group (eq. (A.4)).

        Exact tables already sum to one; for a pilot this is the self-normalised
        estimate, whose variances are never negative, unlike ``E[X^2] - E[X]^2`` from two
        independent estimates. The weights do not depend on the counts, so this is done once.
        """
        groups = self._groups
        normalised = np.empty_like(weight)
        for i in range(weight.shape[0]):
            mass = np.bincount(groups, weight[i], self._group_count)
            seen = mass > 0
            normalised[i] = weight[i] * np.where(seen, 1.0 / np.where(seen, mass, 1.0), 0.0)[groups]
        return normalised

    def _covariance(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Per technique, the sum over groups of the covariance of ``left`` and ``right``.

        Expectations use the table's weights normalised once (:meth:`_normalise`); the
        centred sum keeps the exact case free of cancellation.
        """
        normalised = self._normalised_weight
        if self._group_count == 1:
            centred_left = left - np.einsum("im,im->i", normalised, left)[:, None]
            centred_right = right - np.einsum("im,im->i", normalised, right)[:, None]
            return np.einsum("im,im,im->i", normalised, centred_left, centred_right)
        groups = self._groups
        total = np.zeros(left.shape[0])
        for i in range(left.shape[0]):
            mean_left = np.bincount(groups, normalised[i] * left[i], self._group_count)
            mean_right = np.bincount(groups, normalised[i] * right[i], self._group_count)
            total[i] = np.sum(normalised[i] * (left[i] - mean_left[groups]) * (right[i] - mean_right[groups]))
        return total


class SummedVariance:
    """The variance of several independent estimates whose counts are drawn from one vector.

    ``models[g]`` is a :class:`VarianceFunctional` (or any ``VarianceModel``) whose
    techniques are the global variables ``variables[g]``: its counts are
    ``counts[variables[g]]``, and the sum of the estimates' variances is minimised. This
    is the shape of a renderer's problem: per-pixel sample counts of one technique
    (one variable per pixel) next to a count shared by every pixel (ray-bundle
    iterations). Gradients add up per variable.
    """

    def __init__(self, models, variables, technique_count: int | None = None) -> None:
        self.models = list(models)
        self.variables = [np.asarray(v, dtype=np.int64) for v in variables]
        if not self.models or len(self.models) != len(self.variables):
            raise ValueError(f"variables: expected one index array per model ({len(self.models)}), got {len(self.variables)}")
        top = max(int(v.max(initial=-1)) for v in self.variables) + 1
        self.technique_count = top if technique_count is None else int(technique_count)
        for g, (model, index) in enumerate(zip(self.models, self.variables)):
            if index.shape != (model.technique_count,) or np.any(index < 0) or np.any(index >= self.technique_count):
                raise ValueError(
                    f"variables[{g}]: expected {model.technique_count} indices in [0, {self.technique_count}), got {index}"
                )

    def value(self, counts) -> float:
        """Sum of the models' variances; ``inf`` where one of them is uncovered or gets no samples."""
        return self.value_and_gradient(counts)[0]

    def value_and_gradient(self, counts) -> tuple[float, np.ndarray]:
        """The summed variance and its gradient, NaN where the value is ``inf``."""
        counts = np.asarray(counts, dtype=np.float64)
        if counts.shape != (self.technique_count,):
            raise ValueError(f"counts: expected {self.technique_count} values, got shape {counts.shape}")
        total = 0.0
        gradient = np.zeros(self.technique_count)
        for model, index in zip(self.models, self.variables):
            if not np.any(counts[index] > 0):
                return float("inf"), np.full(self.technique_count, np.nan)
            value, part = model.value_and_gradient(counts[index])
            total += value
            np.add.at(gradient, index, part)
        if not np.isfinite(total):
            return float("inf"), np.full(self.technique_count, np.nan)
        return float(total), gradient
