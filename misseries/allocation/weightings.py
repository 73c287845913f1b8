"""Weightings as functions of the sample counts, the form the allocation differentiates.

The variance of a combination depends on the counts ``N`` twice: through the ``1/N_i``
of each technique's sample mean and through the weights, which change with ``N``. Every
heuristic of the core that is used with allocation in practice has the *scaled-factor*
form (docs/allocation.md, eq. (A.5))

    w_ij(z) = N_i^beta g_ij(z) / sum_k N_k^beta g_kj(z),

with a factor ``g`` that does not depend on ``N``:

* per-term balance (``beta = 1``) and power heuristics: ``g_ij = P_ij^beta`` with the
  power folded into the exponent, i.e. ``g_ij = P_ij^beta``;
* the seed's path-level balance heuristic (its eqs. (5)-(6)): ``g_i = 1 / sum_j L_j^2 / P_ij``
  for every term of the path;
* prefix weights: ``g_ij = P_im^beta`` for ``j >= m`` (terms below ``m`` per term).

For that form the derivative of the weights in ``N`` is closed, so the variance
functional has an exact gradient. Any other weighting is a :class:`CountWeighting`
that only returns weights; the functional then differentiates numerically.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from misseries.allocation.table import PathTable


@runtime_checkable
class CountWeighting(Protocol):
    """Weights of a combination as a function of the counts.

    ``weights(counts, table)`` returns an array ``(n, M, J)`` with ``w_ij(z_m)`` for the
    counts ``counts`` (length ``n``, non-negative reals). Weights of a technique with
    zero count must be zero, and at every level with a non-zero contribution the
    weights of the techniques that can produce it must sum to one (otherwise the
    combination is biased and the variance functional refuses it).

    A weighting may also define ``path_contributions(counts, table)`` -> ``(n, M)``, the
    whole per-path contribution ``Y_i(z_m)``; the functional then uses it instead of
    ``weights`` (needed where contributions do not vanish with ``L_j``, as for optimal
    weights).
    """

    name: str

    def weights(self, counts: np.ndarray, table: PathTable) -> np.ndarray: ...


class ScaledFactorWeighting:
    """``w_ij = N_i^beta g_ij / sum_k N_k^beta g_kj`` with a count-free factor ``g`` (eq. (A.5)).

    Subclasses only say how the factor is built from a table; the variance functional
    uses :meth:`factor` and :attr:`exponent` for its closed-form gradient.
    """

    name = "scaled factor"

    def __init__(self, exponent: float = 1.0) -> None:
        exponent = float(exponent)
        if not np.isfinite(exponent) or exponent < 1.0:
            raise ValueError(
                f"exponent: expected a finite number >= 1 (the gradient at zero counts needs it), got {exponent}"
            )
        self.exponent = exponent

    def factor(self, table: PathTable) -> np.ndarray:
        """The factor ``g[i, m, j] >= 0``; it must be positive where ``P_ij > 0``."""
        raise NotImplementedError

    def weights(self, counts: np.ndarray, table: PathTable) -> np.ndarray:
        scale = np.asarray(counts, dtype=np.float64) ** self.exponent
        scaled = scale[:, None, None] * self.factor(table)
        total = scaled.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, scaled / np.where(total > 0, total, 1.0), 0.0)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(exponent={self.exponent:g})"


class PerTermBalance(ScaledFactorWeighting):
    """Veach's balance heuristic applied to each term: ``w_ij = N_i P_ij / sum_k N_k P_kj``."""

    name = "per-term balance"

    def __init__(self) -> None:
        super().__init__(1.0)

    def factor(self, table: PathTable) -> np.ndarray:
        return table.prefix_pdf

    def __repr__(self) -> str:
        return "PerTermBalance()"


class PerTermPower(ScaledFactorWeighting):
    """Veach's power heuristic per term: ``w_ij = (N_i P_ij)^beta / sum_k (N_k P_kj)^beta``."""

    name = "per-term power"

    def __init__(self, beta: float = 2.0) -> None:
        super().__init__(beta)

    def factor(self, table: PathTable) -> np.ndarray:
        return table.prefix_pdf**self.exponent


class PathLevelBalance(ScaledFactorWeighting):
    """The seed's generalized balance heuristic: one weight per path, ``v_i = N_i / sum_j L_j^2 / P_ij``.

    It is biased in general (docs/theory.md); the allocation can still predict its
    variance, which is what the combined renderer's seed weighting needs.
    """

    name = "path-level balance (seed)"

    def __init__(self) -> None:
        super().__init__(1.0)

    def factor(self, table: PathTable) -> np.ndarray:
        squared = table.contributions[None] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(squared > 0, squared / table.prefix_pdf, 0.0)
        second_moment = terms.sum(axis=2)
        any_contribution = (squared > 0).any(axis=2)
        with np.errstate(divide="ignore"):
            path_factor = np.where(any_contribution, 1.0 / second_moment, 1.0)
        return np.broadcast_to(path_factor[:, :, None], table.prefix_pdf.shape)


class PrefixBalance(ScaledFactorWeighting):
    """Prefix weights: power ``beta`` of the level-``level`` prefix densities for every term ``j >= level``.

    Terms below ``level`` keep per-term weights of the same power; the combination is
    unbiased at path level because the weight depends only on the first ``level`` levels.
    As in the core's :class:`misseries.heuristics.Prefix`, only the techniques that can
    reach term ``j`` (``P_kj > 0``) share its weight. ``level = 1`` is a weight per first
    hit (per pixel sample) in rendering.
    """

    name = "prefix balance"

    def __init__(self, level: int = 1, beta: float = 1.0) -> None:
        super().__init__(beta)
        if int(level) != level or level < 1:
            raise ValueError(f"level: expected a positive integer (1 = the first level), got {level}")
        self.level = int(level)

    def factor(self, table: PathTable) -> np.ndarray:
        pdf = table.prefix_pdf
        columns = np.minimum(np.arange(pdf.shape[2]), self.level - 1)
        return np.where(pdf > 0, pdf[:, :, columns], 0.0) ** self.exponent

    def __repr__(self) -> str:
        return f"PrefixBalance(level={self.level}, beta={self.exponent:g})"
