"""Scalar and batch forms of every MIS weight, in numba (docs/theory.md section 3).

The scalar forms are what renderer kernels call inside their own ``njit`` code; the batch
forms loop over ``pdfs[k, n, J]`` and call the scalar forms, so both are one implementation.
The heuristic is chosen by an integer tag (a closed list, no first-class functions):

====== ========= ==================================================== ==========
tag    name      weight of technique i for one term (eq. number)       parameter
====== ========= ==================================================== ==========
0      balance   N_i p_i / sum_k N_k p_k                  (3.3)        unused
1      power     (N_i p_i)^beta / sum_k (N_k p_k)^beta    (3.4)        beta
2      maximum   1 / #ties if N_i p_i is largest, else 0  (3.5)        unused
3      cutoff    balance over the k with N_k p_k >= alpha max (3.6)    alpha
====== ========= ==================================================== ==========

Guards, in one place: a technique whose weighted density ``N_i p_i`` is zero gets weight 0;
when the weighted densities sum to zero or to a non-finite value the weight is 0 (the API
rejects negative and non-finite densities before they get here, see
:func:`misseries.heuristics.check_pdfs`).
"""

from __future__ import annotations

import math

import numpy as np

from misseries.kernels.jit import inline_jit, jit

BALANCE = 0
POWER = 1
MAXIMUM = 2
CUTOFF = 3


@inline_jit
def balance_weight(pdfs, counts, i, unused=0.0):
    """``N_i p_i / sum_k N_k p_k`` (eq. 3.3), guarded."""
    own = counts[i] * pdfs[i]
    if not own > 0.0:
        return 0.0
    total = 0.0
    for m in range(pdfs.shape[0]):
        total += counts[m] * pdfs[m]
    if not (total > 0.0 and total < math.inf):
        return 0.0
    return own / total


@inline_jit
def _largest(pdfs, counts):
    largest = 0.0
    for m in range(pdfs.shape[0]):
        largest = max(largest, counts[m] * pdfs[m])
    return largest


@inline_jit
def power_weight(pdfs, counts, i, beta):
    """``(N_i p_i)^beta / sum_k (N_k p_k)^beta`` (eq. 3.4), scaled by the largest to avoid overflow."""
    own = counts[i] * pdfs[i]
    largest = _largest(pdfs, counts)
    if not (own > 0.0 and largest < math.inf):
        return 0.0
    total = 0.0
    for m in range(pdfs.shape[0]):
        total += (counts[m] * pdfs[m] / largest) ** beta
    return (own / largest) ** beta / total


@inline_jit
def power_pair_weight(pdf_this, pdf_other, beta):
    """Power weight (eq. 3.4) of one sample from each of two strategies, in ratio form.

    The same weight and the same guards as :func:`power_weight` with ``pdfs = (pdf_this,
    pdf_other)`` and counts ``(1, 1)``, without building arrays: a path tracer's NEE and BSDF
    sampling call it per vertex. ``beta = 2`` is computed by one product.
    """
    if not (pdf_this > 0.0 and pdf_this < math.inf and pdf_other < math.inf):
        return 0.0
    ratio = pdf_other / pdf_this
    if beta == 2.0:
        return 1.0 / (1.0 + ratio * ratio)
    return 1.0 / (1.0 + ratio**beta)


@inline_jit
def maximum_weight(pdfs, counts, i, unused=0.0):
    """1 / #ties for the largest ``N_i p_i``, else 0 (eq. 3.5)."""
    own = counts[i] * pdfs[i]
    largest = _largest(pdfs, counts)
    if not (own > 0.0 and largest < math.inf) or own < largest:
        return 0.0
    ties = 0
    for m in range(pdfs.shape[0]):
        if counts[m] * pdfs[m] == largest:
            ties += 1
    return 1.0 / ties


@inline_jit
def cutoff_weight(pdfs, counts, i, alpha):
    """Balance among the ``N_k p_k >= alpha max`` (eq. 3.6)."""
    own = counts[i] * pdfs[i]
    largest = _largest(pdfs, counts)
    if not (own > 0.0 and largest < math.inf):
        return 0.0
    threshold = alpha * largest
    if own < threshold:
        return 0.0
    total = 0.0
    for m in range(pdfs.shape[0]):
        weighted = counts[m] * pdfs[m]
        if weighted >= threshold:
            total += weighted
    return own / total


@jit
def heuristic_weight(tag, param, pdfs, counts, i):
    """Weight of technique ``i`` for one term: ``pdfs[k]`` its prefix densities, ``counts[k]``.

    Hot loops call :func:`weight` instead, which inlines the balance heuristic.
    """
    if tag == BALANCE:
        return balance_weight(pdfs, counts, i, param)
    if tag == POWER:
        return power_weight(pdfs, counts, i, param)
    if tag == MAXIMUM:
        return maximum_weight(pdfs, counts, i, param)
    return cutoff_weight(pdfs, counts, i, param)


def weight_function(tag: int):
    """The scalar weight function of ``tag``, ``f(pdfs, counts, i, param)``: kernels built per
    configuration close over it, so the tag is not dispatched in their hot loop."""
    return {BALANCE: balance_weight, POWER: power_weight, MAXIMUM: maximum_weight, CUTOFF: cutoff_weight}[tag]


@jit
def per_term_weights(tag, param, pdfs, counts, out):
    """Fill ``out[k, n, J]`` with the per-term weights of ``pdfs[k, n, J]`` (eq. 3.3-3.6)."""
    k, n, depth = pdfs.shape
    column = np.empty(k)
    for a in range(n):
        for j in range(depth):
            for m in range(k):
                column[m] = pdfs[m, a, j]
            for i in range(k):
                out[i, a, j] = heuristic_weight(tag, param, column, counts, i)


@jit
def seed_unnormalized_weight(terms, pdfs, length, count):
    """The seed's un-normalized weight ``v_i = N_i / sum_{j<K} L_j^2 / P_ij`` (eq. 3.7).

    ``terms[J]`` and ``pdfs[J]`` belong to one path of ``length`` levels and one technique;
    ``P_ij`` is the prefix density *without* the probability of stopping after level K.
    A term with ``L_j != 0`` where ``P_ij = 0`` makes the sum infinite (``v_i = 0``); a path
    whose terms are all zero gives ``inf`` (the caller falls back, see below).
    """
    total = 0.0
    for j in range(length):
        value = terms[j]
        if value != 0.0:
            if pdfs[j] > 0.0:
                total += value * value / pdfs[j]
            else:
                return 0.0
    if total == 0.0:
        return math.inf
    return count / total


@jit
def seed_path_weights(pdfs, terms, counts, length, out):
    """Fill ``out[k, n]`` with the seed's path-level weights ``v_i / sum_k v_k`` (eq. 3.8).

    A path whose terms are all zero carries nothing; it gets the balance weights of its
    last prefix density so that the weights still sum to one. Allocates nothing (``out``
    holds the un-normalized weights first), so kernels compiled without reference counting
    can call it.
    """
    k, n, _ = pdfs.shape
    for a in range(n):
        depth = length[a]
        infinite = False
        total = 0.0
        for i in range(k):
            v = seed_unnormalized_weight(terms[a], pdfs[i, a], depth, counts[i])
            out[i, a] = v
            if v == math.inf:
                infinite = True
            else:
                total += v
        if infinite or not total > 0.0:
            _last_density_balance(pdfs, counts, a, depth, out)
        else:
            for i in range(k):
                out[i, a] = out[i, a] / total


@inline_jit
def _last_density_balance(pdfs, counts, a, depth, out):
    """``out[:, a]``: the balance weights (:func:`balance_weight`) of path ``a``'s last prefix density."""
    k = pdfs.shape[0]
    last = max(depth - 1, 0)
    total = 0.0
    for m in range(k):
        total += counts[m] * (pdfs[m, a, last] if depth > 0 else 1.0)
    for i in range(k):
        own = counts[i] * (pdfs[i, a, last] if depth > 0 else 1.0)
        out[i, a] = own / total if own > 0.0 and total > 0.0 and total < math.inf else 0.0


ESTIMATE_OK = 0
BAD_DENSITY = 1
OWN_DENSITY_ZERO = 2


@jit
def _gather(pdfs, a, j, source, column):
    """``column[m] = pdfs[m, a, source]`` for the techniques that reach term ``j`` (``P_mj > 0``)."""
    for m in range(pdfs.shape[0]):
        column[m] = pdfs[m, a, source] if pdfs[m, a, j] > 0.0 else 0.0


@jit
def _densities_valid(pdfs, a, j):
    for m in range(pdfs.shape[0]):
        p = pdfs[m, a, j]
        if not (p >= 0.0 and p < math.inf):
            return False
    return True


@jit
def per_term_estimates(tag, param, order, pdfs, terms, counts, length, own, out):
    """``out[a] = sum_j w_own,j L_j / P_own,j`` for paths drawn by ``own`` (eq. 3.1), fused.

    ``order = 0``: per-term weights (eq. 3.3-3.6); ``order = m >= 1``: prefix weights, the
    densities of level ``m`` for terms ``j >= m`` among the techniques reaching ``j`` (eq. 3.9).
    Returns ``ESTIMATE_OK``, ``BAD_DENSITY`` (a negative or non-finite density) or
    ``OWN_DENSITY_ZERO`` (a level of the path where the drawing technique's density is zero:
    it cannot have drawn the path).
    """
    column = np.empty(pdfs.shape[0])
    for a in range(pdfs.shape[1]):
        total = 0.0
        for j in range(length[a]):
            own_pdf = pdfs[own, a, j]
            if not own_pdf > 0.0:
                return OWN_DENSITY_ZERO
            value = terms[a, j]
            if value == 0.0:
                continue
            if not _densities_valid(pdfs, a, j):
                return BAD_DENSITY
            source = j if order == 0 else min(j, order - 1)
            _gather(pdfs, a, j, source, column)
            total += heuristic_weight(tag, param, column, counts, own) * value / own_pdf
        out[a] = total
    return ESTIMATE_OK


@jit
def seed_path_estimates(pdfs, terms, counts, length, own, out):
    """``out[a] = w_own(z) sum_j L_j / P_own,j`` with the seed's path-level weight (eq. 3.7-3.8), fused."""
    k = pdfs.shape[0]
    weights = np.empty((k, 1))
    for a in range(pdfs.shape[1]):
        total = 0.0
        for j in range(length[a]):
            if not pdfs[own, a, j] > 0.0:
                return OWN_DENSITY_ZERO
            value = terms[a, j]
            if value == 0.0:
                continue
            if not _densities_valid(pdfs, a, j):
                return BAD_DENSITY
            total += value / pdfs[own, a, j]
        if total != 0.0:
            seed_path_weights(pdfs[:, a : a + 1], terms[a : a + 1], counts, length[a : a + 1], weights)
            total *= weights[own, 0]
        out[a] = total
    return ESTIMATE_OK
