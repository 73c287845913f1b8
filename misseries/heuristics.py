"""Every MIS weighting of the library, in one place (docs/theory.md section 3).

Two layers:

* **Heuristics** map prefix densities to per-term weights: a heuristic is called as
  ``heuristic(pdfs, counts) -> w`` with ``pdfs[k, n, J]`` (technique, path, term) and
  ``counts[k]`` (samples per technique, >= 0, not all zero) and returns ``w[k, n, J]``,
  the weight of term ``j`` of path ``a`` had technique ``k`` drawn it. Where some
  ``pdfs[:, a, j] > 0`` the weights sum to one over ``k`` (eq. 3.2), elsewhere they are 0.
  :class:`Balance`, :class:`Power`, :class:`Maximum`, :class:`Cutoff`. Their scalar forms
  for numba kernels are in :mod:`misseries.kernels.weights` (same code, tagged by
  ``heuristic.tag`` and ``heuristic.param``).
* **Weightings** are what estimators and the exact engine use. Calling protocol:

  1. ``weighting.weights(pdfs, terms, counts, length)`` -> ``w[k, n, J]``;
  2. estimators then form the per-term contributions with :func:`contributions`, which
     calls ``weighting.contributions(...)`` instead when a weighting defines it
     (:class:`OptimalPerTerm` does: its weights divide by the integrand).

  :class:`PerTerm` (a heuristic per term), :class:`SeedPathLevel` (the seed's path-level
  balance heuristic, eq. 3.7-3.8, biased in general), :class:`Prefix` (weights of the first
  ``m`` levels, eq. 3.9) and :class:`OptimalPerTerm` (eq. 3.10).

Non-finite guards live here and in the kernels module only: :func:`check_pdfs` rejects
negative or non-finite densities and bad counts with a ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_BALANCE, _POWER, _MAXIMUM, _CUTOFF = 0, 1, 2, 3


def check_pdfs(pdfs, counts) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``pdfs[k, n, J]`` and ``counts[k]`` (finite, non-negative, counts not all 0)."""
    pdfs = np.asarray(pdfs, dtype=float)
    counts = np.asarray(counts, dtype=float)
    if pdfs.ndim != 3:
        raise ValueError(f"pdfs must have shape [k, n, J], got {pdfs.shape}")
    if counts.shape != (pdfs.shape[0],):
        raise ValueError(f"counts must have shape [{pdfs.shape[0]}] (one per technique), got {counts.shape}")
    if not np.all(np.isfinite(pdfs)) or np.any(pdfs < 0.0):
        raise ValueError("pdfs must be finite and non-negative")
    if not np.all(np.isfinite(counts)) or np.any(counts < 0.0) or not counts.sum() > 0.0:
        raise ValueError(f"counts must be finite, non-negative and not all zero, got {counts}")
    return np.ascontiguousarray(pdfs), counts


def _check_terms(terms, length, shape) -> tuple[np.ndarray, np.ndarray]:
    from misseries.kernels.checks import NON_FINITE, check_levels

    terms = np.ascontiguousarray(terms, dtype=float)
    length = np.ascontiguousarray(length, dtype=np.int64)
    if terms.shape != shape[1:]:
        raise ValueError(f"terms must have shape {shape[1:]}, got {terms.shape}")
    if length.shape != shape[1:2] or (length.size and (length.min() < 0 or length.max() > shape[2])):
        raise ValueError(f"length must have shape {shape[1:2]} with values in [0, {shape[2]}]")
    if check_levels(terms, length, False) == NON_FINITE:
        raise ValueError("terms must be finite")
    return terms, length


class PerTermHeuristic:
    """Base of the per-term heuristics: ``tag`` and ``param`` select the kernel."""

    tag: int = _BALANCE
    param: float = 0.0

    def __call__(self, pdfs, counts) -> np.ndarray:
        from misseries.kernels.weights import per_term_weights

        pdfs, counts = check_pdfs(pdfs, counts)
        out = np.empty_like(pdfs)
        per_term_weights(self.tag, float(self.param), pdfs, counts, out)
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class Balance(PerTermHeuristic):
    """``w_i = N_i p_i / sum_k N_k p_k`` (eq. 3.3)."""

    tag = _BALANCE


class Power(PerTermHeuristic):
    """``w_i = (N_i p_i)^beta / sum_k (N_k p_k)^beta`` (eq. 3.4); ``beta = 1`` is balance."""

    tag = _POWER

    def __init__(self, beta: float = 2.0):
        if not (np.isfinite(beta) and beta > 0):
            raise ValueError(f"Power: beta must be a positive number, got {beta}")
        self.param = float(beta)

    def __repr__(self) -> str:
        return f"Power(beta={self.param:g})"


class Maximum(PerTermHeuristic):
    """All weight to the technique with the largest ``N_i p_i``, split among ties (eq. 3.5)."""

    tag = _MAXIMUM


class Cutoff(PerTermHeuristic):
    """Balance among the techniques with ``N_k p_k >= alpha max_m N_m p_m`` (eq. 3.6)."""

    tag = _CUTOFF

    def __init__(self, alpha: float = 0.1):
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"Cutoff: alpha must lie in [0, 1], got {alpha}")
        self.param = float(alpha)

    def __repr__(self) -> str:
        return f"Cutoff(alpha={self.param:g})"


def seed_path_weights(pdfs, terms, counts, length) -> np.ndarray:
    """The seed's path-level weights ``w[k, n] = v_k / sum_m v_m`` (eq. 3.7-3.8).

    ``v_k = N_k / sum_{j<=K} L_j^2 / P_kj`` with the prefix densities ``P_kj`` *without* the
    probability of stopping after the last level K: this convention reproduces
    docs/bias.md's E = 8.0612 (with the stopping probability it would be 9.0403).
    """
    from misseries.kernels.weights import seed_path_weights as kernel

    pdfs, counts = check_pdfs(pdfs, counts)
    terms, length = _check_terms(terms, length, pdfs.shape)
    out = np.empty(pdfs.shape[:2])
    kernel(pdfs, terms, counts, length, out)
    return out


def prefix_weights(pdfs, counts, order: int, heuristic: PerTermHeuristic | None = None) -> np.ndarray:
    """Weights of terms ``j >= order`` from the prefix densities of the first ``order`` levels (eq. 3.9).

    Terms ``j < order`` keep their per-term weights. For term ``j`` only the techniques that
    can reach it (``P_kj > 0``) share the weight: without that restriction a technique that
    reaches level ``order`` but cannot continue to ``j`` would take weight from term ``j``
    without ever sampling it, and the estimator would be biased (docs/bias.md). Where every
    technique's support continues, this is the plain prefix weight.
    """
    if int(order) != order or order < 1:
        raise ValueError(f"prefix_weights: order must be a positive integer, got {order}")
    pdfs, counts = check_pdfs(pdfs, counts)
    columns = np.minimum(np.arange(pdfs.shape[2]), int(order) - 1)
    restricted = np.where(pdfs > 0.0, pdfs[:, :, columns], 0.0)
    return (heuristic or Balance())(restricted, counts)


def _fused(kernel, arguments, pdfs, terms, counts, length, own: int) -> np.ndarray:
    """Run a fused estimate kernel of :mod:`misseries.kernels.weights` and turn its code into errors."""
    from misseries.kernels.weights import BAD_DENSITY, OWN_DENSITY_ZERO

    pdfs = np.ascontiguousarray(pdfs, dtype=float)
    counts = np.asarray(counts, dtype=float)
    if pdfs.ndim != 3 or counts.shape != (pdfs.shape[0],):
        raise ValueError(f"pdfs must be [k, n, J] with counts [k], got {pdfs.shape} and {counts.shape}")
    if not np.all(np.isfinite(counts)) or np.any(counts < 0.0) or not counts.sum() > 0.0:
        raise ValueError(f"counts must be finite, non-negative and not all zero, got {counts}")
    terms, length = _check_terms(terms, length, pdfs.shape)
    out = np.empty(pdfs.shape[1])
    code = kernel(*arguments, pdfs, terms, counts, length, int(own), out)
    if code == BAD_DENSITY:
        raise ValueError("pdfs must be finite and non-negative")
    if code == OWN_DENSITY_ZERO:
        raise ValueError(f"a path drawn by technique {own} has zero prefix density under it")
    return out


def _mask(weights: np.ndarray, length) -> np.ndarray:
    alive = np.arange(weights.shape[-1]) < np.asarray(length)[:, None]
    return np.where(alive, weights, 0.0)


@dataclass(frozen=True)
class PerTerm:
    """Each term weighted by ``heuristic`` of its own prefix densities (eq. 3.3-3.6)."""

    heuristic: PerTermHeuristic

    @property
    def name(self) -> str:
        return f"per-term {self.heuristic!r}"

    def weights(self, pdfs, terms, counts, length) -> np.ndarray:
        return _mask(self.heuristic(pdfs, counts), length)

    def estimates(self, pdfs, terms, counts, length, own: int) -> np.ndarray:
        """``F[n] = sum_j c_own,j`` in one fused kernel (what estimators call)."""
        from misseries.kernels.weights import per_term_estimates

        arguments = (self.heuristic.tag, float(self.heuristic.param), 0)
        return _fused(per_term_estimates, arguments, pdfs, terms, counts, length, own)


@dataclass(frozen=True)
class SeedPathLevel:
    """The seed's generalized balance heuristic: one weight per path (eq. 3.7-3.8). Biased in general."""

    @property
    def name(self) -> str:
        return "seed path-level"

    def weights(self, pdfs, terms, counts, length) -> np.ndarray:
        w = seed_path_weights(pdfs, terms, counts, length)
        return _mask(np.repeat(w[:, :, None], np.shape(pdfs)[2], axis=2), length)

    def estimates(self, pdfs, terms, counts, length, own: int) -> np.ndarray:
        """``F[n] = w_own(z) sum_j L_j / P_own,j`` in one fused kernel."""
        from misseries.kernels.weights import seed_path_estimates

        return _fused(seed_path_estimates, (), pdfs, terms, counts, length, own)


@dataclass(frozen=True)
class Prefix:
    """Weights that depend on the first ``order`` levels only (eq. 3.9); unbiased."""

    order: int = 1
    heuristic: PerTermHeuristic = Balance()

    @property
    def name(self) -> str:
        return f"prefix m={self.order} {self.heuristic!r}"

    def weights(self, pdfs, terms, counts, length) -> np.ndarray:
        return _mask(prefix_weights(pdfs, counts, self.order, self.heuristic), length)

    def estimates(self, pdfs, terms, counts, length, own: int) -> np.ndarray:
        """``F[n] = sum_j c_own,j`` in one fused kernel."""
        from misseries.kernels.weights import per_term_estimates

        if int(self.order) != self.order or self.order < 1:
            raise ValueError(f"Prefix: order must be a positive integer, got {self.order}")
        arguments = (self.heuristic.tag, float(self.heuristic.param), int(self.order))
        return _fused(per_term_estimates, arguments, pdfs, terms, counts, length, own)


class OptimalPerTerm:
    """The optimal per-term combination of Kondapaneni et al. (2019), eq. (3.10)-(3.11).

    ``alphas[k, J]`` are the solution of the linear system per term (see
    :mod:`misseries.optimal`); any ``alphas`` give an unbiased estimator, the optimal ones the
    least variance. Terms beyond ``J`` get ``alpha = 0`` (balance heuristic).
    """

    def __init__(self, alphas):
        alphas = np.asarray(alphas, dtype=float)
        if alphas.ndim != 2 or not np.all(np.isfinite(alphas)):
            raise ValueError(f"OptimalPerTerm: alphas must be a finite [k, J] array, got shape {alphas.shape}")
        self.alphas = alphas

    name = "optimal per-term"

    def _alphas(self, k: int, depth: int) -> np.ndarray:
        if self.alphas.shape[0] != k:
            raise ValueError(f"OptimalPerTerm: alphas are for {self.alphas.shape[0]} techniques, got {k}")
        out = np.zeros((k, depth))
        used = min(depth, self.alphas.shape[1])
        out[:, :used] = self.alphas[:, :used]
        return out

    def contributions(self, pdfs, terms, counts, length, own: int) -> np.ndarray:
        """``alpha_ij + N_i (L_j - sum_k alpha_kj P_kj) / sum_k N_k P_kj`` (eq. 3.10)."""
        pdfs, counts = check_pdfs(pdfs, counts)
        terms, length = _check_terms(terms, length, pdfs.shape)
        alphas = self._alphas(pdfs.shape[0], pdfs.shape[2])
        mixture = np.tensordot(counts, pdfs, axes=1)
        residual = terms - np.einsum("kj,knj->nj", alphas, pdfs)
        safe = np.where(mixture > 0, mixture, 1.0)
        value = alphas[own][None, :] + counts[own] * residual / safe
        return _mask(np.where(pdfs[own] > 0, value, 0.0), length)

    def weights(self, pdfs, terms, counts, length) -> np.ndarray:
        """The weights themselves, ``w_ij = c_ij P_ij / L_j`` (set to 0 where ``L_j = 0``)."""
        pdfs, counts = check_pdfs(pdfs, counts)
        terms_arr = np.asarray(terms, dtype=float)
        out = np.zeros_like(pdfs)
        for i in range(pdfs.shape[0]):
            c = self.contributions(pdfs, terms, counts, length, i)
            out[i] = np.divide(c * pdfs[i], terms_arr, out=np.zeros_like(c), where=terms_arr != 0)
        return out


def estimates(weighting, pdfs, terms, counts, length, own: int) -> np.ndarray:
    """``F[n] = sum_j c_own,j``: a weighting's fused ``estimates`` when it has one, else the row sums of :func:`contributions`."""
    if hasattr(weighting, "estimates"):
        return weighting.estimates(pdfs, terms, counts, length, own)
    return contributions(weighting, pdfs, terms, counts, length, own).sum(axis=1)


def contributions(weighting, pdfs, terms, counts, length, own: int) -> np.ndarray:
    """``c[n, J] = w_own,j L_j / P_own,j`` for paths that technique ``own`` drew (eq. 3.1).

    Raises ``ValueError`` when a path carries ``L_j != 0`` where its own density is zero
    (it could not have been drawn by ``own``).
    """
    if hasattr(weighting, "contributions"):
        return weighting.contributions(pdfs, terms, counts, length, own)
    pdfs = np.asarray(pdfs, dtype=float)
    terms = np.asarray(terms, dtype=float)
    w = weighting.weights(pdfs, terms, counts, length)
    density = pdfs[own]
    if np.any((density <= 0.0) & (terms != 0.0) & (w[own] != 0.0)):
        raise ValueError(f"a path drawn by technique {own} has zero density under it where its term is non-zero")
    return np.divide(w[own] * terms, density, out=np.zeros_like(terms), where=density > 0.0)
