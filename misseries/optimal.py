"""Optimal MIS weights per term (Kondapaneni et al. 2019), generalized to series.

For term ``j`` with prefix densities ``p_k = P_kj`` (sub-normalized: ``r_k = integral p_k``
is the probability that technique ``k`` reaches level ``j``), integrand ``f = L_j`` and
``S = sum_m N_m p_m``, the per-term variance is least for the weights of eq. (3.10) with
``alpha`` solving (eq. 3.11)

    sum_k ( N_i A_ik + delta_ik (1 - r_i) ) alpha_k = N_i b_i,
    A_ik = integral p_i p_k / S,   b_i = integral f p_i / S.

With ``r_i = 1`` this is the technique matrix system of Kondapaneni et al. The integrals are
computed exactly by the exact engine (:func:`alphas_exact`) or estimated from separate pilot
paths (:func:`alphas_from_pilot`). Any ``alpha`` gives an unbiased estimator; estimating
``alpha`` from the *same* samples that are then weighted is only consistent, not unbiased.
"""

from __future__ import annotations

import numpy as np

from misseries.technique import Mixture, check_compatible, prefix_pdfs
from misseries.rng import as_generator


def solve_alphas(A: np.ndarray, b: np.ndarray, reach: np.ndarray, counts) -> np.ndarray:
    """``alphas[k, J]`` from the integrals ``A[J, k, k]``, ``b[J, k]``, ``reach[J, k]`` (eq. 3.11).

    Techniques with zero count get ``alpha = 0``; a singular system is solved in the
    least-squares sense (any solution keeps the estimator unbiased).
    """
    counts = np.asarray(counts, dtype=float)
    depth, k = b.shape
    used = np.flatnonzero(counts > 0)
    alphas = np.zeros((k, depth))
    for j in range(depth):
        sub = np.ix_(used, used)
        system = counts[used, None] * A[j][sub] + np.diag(1.0 - reach[j, used])
        rhs = counts[used] * b[j, used]
        alphas[used, j] = np.linalg.lstsq(system, rhs, rcond=None)[0]
    return alphas


def _integrals(pdfs, terms, weights, counts):
    """``A, b, reach`` as weighted sums over rows: ``integral g ~ sum_rows weights * g``."""
    counts = np.asarray(counts, dtype=float)
    mixture = np.tensordot(counts, pdfs, axes=1)
    inverse = np.divide(weights, mixture, out=np.zeros_like(mixture), where=mixture > 0)
    A = np.einsum("inj,knj,nj->jik", pdfs, pdfs, inverse)
    b = np.einsum("inj,nj,nj->ji", pdfs, terms, inverse)
    reach = np.einsum("inj,nj->ji", pdfs, weights)
    return A, b, reach


def alphas_exact(problem, counts) -> np.ndarray:
    """The optimal ``alphas[k, J]`` of an :class:`~misseries.exact.ExactProblem`, exactly."""
    counts = problem._counts(counts)
    batch = problem.batch
    weights = (batch.length[:, None] == np.arange(1, batch.depth + 1)).astype(float)
    return solve_alphas(*_integrals(problem.pdfs, problem.terms, weights, counts), counts)


def alphas_from_samples(pdfs, terms, length, sample_pdf, counts) -> np.ndarray:
    """``alphas[k, J]`` estimated from paths drawn with prefix density ``sample_pdf[n, J]``.

    ``pdfs[k, n, J]`` and ``terms[n, J]`` are evaluated on those paths; each integral over
    the first ``j`` levels is estimated by ``(1/n) sum g / sample_pdf_j`` over the paths
    that reach level ``j``.
    """
    pdfs = np.asarray(pdfs, dtype=float)
    sample_pdf = np.asarray(sample_pdf, dtype=float)
    n, depth = sample_pdf.shape
    alive = np.arange(depth) < np.asarray(length)[:, None]
    weights = np.divide(1.0, n * sample_pdf, out=np.zeros_like(sample_pdf), where=alive & (sample_pdf > 0))
    return solve_alphas(*_integrals(pdfs, np.asarray(terms, float), weights, counts), counts)


def alphas_from_pilot(series, techniques, counts, pilot_paths: int, rng, shares=None) -> np.ndarray:
    """``alphas[k, J]`` from ``pilot_paths`` separate paths of the mixture of ``techniques``.

    Use the result on *other* samples to keep the estimator unbiased.
    """
    check_compatible(series, techniques)
    mixture = Mixture(techniques, shares)
    batch = mixture.sample(int(pilot_paths), as_generator(rng))
    pdfs = prefix_pdfs(techniques, batch)
    sample_pdf = np.tensordot(mixture.shares, pdfs, axes=1)
    return alphas_from_samples(pdfs, series.terms(batch), batch.length, sample_pdf, counts)
