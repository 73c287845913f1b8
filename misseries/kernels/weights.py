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

from misseries.kernels.jit import jit

BALANCE = 0
POWER = 1
MAXIMUM = 2
CUTOFF = 3


@jit
def heuristic_weight(tag, param, pdfs, counts, i):
    """Weight of technique ``i`` for one term: ``pdfs[k]`` its prefix densities, ``counts[k]``."""
    own = counts[i] * pdfs[i]
    if not own > 0.0:
        return 0.0
    k = pdfs.shape[0]
    if tag == BALANCE:
        total = 0.0
        for m in range(k):
            total += counts[m] * pdfs[m]
        if not (total > 0.0 and total < math.inf):
            return 0.0
        return own / total
    largest = 0.0
    for m in range(k):
        largest = max(largest, counts[m] * pdfs[m])
    if not largest < math.inf:
        return 0.0
    if tag == POWER:
        total = 0.0
        for m in range(k):
            total += (counts[m] * pdfs[m] / largest) ** param
        return (own / largest) ** param / total
    if tag == MAXIMUM:
        if own < largest:
            return 0.0
        ties = 0
        for m in range(k):
            if counts[m] * pdfs[m] == largest:
                ties += 1
        return 1.0 / ties
    # CUTOFF
    threshold = param * largest
    if own < threshold:
        return 0.0
    total = 0.0
    for m in range(k):
        weighted = counts[m] * pdfs[m]
        if weighted >= threshold:
            total += weighted
    return own / total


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
    last prefix density so that the weights still sum to one.
    """
    k, n, _ = pdfs.shape
    unnormalized = np.empty(k)
    column = np.empty(k)
    for a in range(n):
        depth = length[a]
        infinite = False
        total = 0.0
        for i in range(k):
            v = seed_unnormalized_weight(terms[a], pdfs[i, a], depth, counts[i])
            unnormalized[i] = v
            if v == math.inf:
                infinite = True
            else:
                total += v
        if infinite or not total > 0.0:
            last = max(depth - 1, 0)
            for m in range(k):
                column[m] = pdfs[m, a, last] if depth > 0 else 1.0
            for i in range(k):
                out[i, a] = heuristic_weight(BALANCE, 0.0, column, counts, i)
        else:
            for i in range(k):
                out[i, a] = unnormalized[i] / total
