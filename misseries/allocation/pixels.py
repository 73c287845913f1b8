"""Per-pixel allocation of a sampler against a global iteration (docs/combined.md, eq. (C.2)-(C.4)).

A renderer that combines a per-pixel sampler (BDPT: ``n_p`` samples at pixel ``p``, each
with variance ``var_b(p)``) and a global iteration that improves every pixel at once (ray
bundles: ``M`` iterations, per-iteration variance ``var_r(p)``) by inverse-variance
weights has the pixel variance ``1 / (n_p a_p + M b_p)`` with the precisions
``a_p = 1 / var_b(p)`` and ``b_p = 1 / var_r(p)``. A part of the pixel that only the sampler
renders (BDPT's specular class, which ray bundles cannot make) adds ``d_p / n_p``, with ``d_p``
its per-sample variance (the *exclusive* variance). An iteration whose estimate also has a part
fixed for the whole run (ray bundles' first shot and eye samples) has the variance
``f_p + 1 / (M b_p)``, which no number of iterations brings below its *floor* ``f_p``; its
precision is then ``B_p(M) = M b_p / (1 + f_p b_p M)``, written ``M b_p`` below where
``f = 0``. The budget problem is

    minimise  V(n, M) = sum_p q_p (d_p / n_p + 1 / (n_p a_p + M b_p))         (C.2)
    subject to  c_b sum_p n_p + c_r M = C,   n_p >= 0,  M >= 0,

with ``q_p >= 0`` an importance per pixel (1 for the plain variance sum; ``1 / (ref^2 + eps)``
aims at the relative MSE). :class:`PixelVarianceModel` is the model in the form the generic
solvers of :mod:`misseries.allocation.solvers` take (one "technique" per pixel plus the
iteration); :func:`solve_pixels` solves it for any number of pixels: for a fixed
``M`` and ``d = 0`` the optimum is water-filling (eq. (C.3))

    n_p = max(0, mu sqrt(q_p / a_p) - M b_p / a_p),   mu chosen to spend the budget,

solved exactly on sorted breakpoints; with ``d_p > 0`` each pixel's count is the root of its
KKT condition ``q_p (d_p / n^2 + a_p / (n a_p + M b_p)^2) = L`` (a pixel with ``d_p > 0``
always gets samples), found by monotone Newton steps, with ``L`` the multiplier that spends
the budget. ``V`` is jointly convex in ``(n, M)`` (``d / n`` is, and ``1 / (n a + B(M))`` is the
reciprocal of a positive concave function), so
``min_n V`` is convex in ``M``, which a bounded scalar search finds (eq. (C.4)).

A sampler whose samples also serve other pixels has a part of its per-sample variance,
``g_p`` (its *global variance*), that falls with the mean count ``n_mean = sum_p n_p / P``
instead of the pixel's own (BDPT's light-tracing splats: every light path may land on any
pixel). Its precision at ``p`` is then ``A_p = 1 / ((1 / a_p - g_p) / n_p + g_p / n_mean)``
(eq. (C.1a)) in place of ``n_p a_p``. The budget fixes ``sum_p n_p`` for a given ``M``, so the
search over ``M`` knows ``n_mean`` at every ``M``: each pixel's part is then a precision
with a fixed part of its own, ``n c_p / (1 + k_p c_p n)`` with ``c_p = 1 / (1 / a_p - g_p)``
and ``k_p = g_p / n_mean``, and water-filling and the KKT roots keep their forms with
``c_p' = c_p (1 + k_p B_p(M))`` (docstrings of :func:`water_fill` and :func:`_pixel_count`).
``A_p`` is a weighted harmonic mean of ``n_p`` and ``n_mean``, concave in ``n``, so ``V``
stays jointly convex.

A second part of the pixel may be rendered by both, the other side's estimate of it being
fixed for the run (the ray bundles' first shot at the eye, drawn at set-up: no iteration
changes it): with the sampler's precision ``A2_p(n)`` of that part (its own ``a2_p``, ``g2_p``)
and the fixed estimate's precision ``e_p`` it adds ``1 / (A2_p(n) + e_p)`` to the pixel, a
term the iterations do not touch (the *set-up part*). Without it, a model would have to
count that part with the first, and a pixel's whole gain from the fixed estimate would look
like a gain of the iterations. It is convex in ``n`` like the first, so ``V`` stays jointly
convex, and the KKT condition gains the matching term.
:func:`round_pixel_counts` makes integer counts that stay within the budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from numba import prange

from misseries.kernels.jit import jit, parallel_jit


def _per_pixel(name: str, values, shape=None) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).ravel()
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name}: expected {shape[0]} values (one per pixel), got {array.shape[0]}")
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"{name}: expected finite non-negative values per pixel")
    return array


class PixelVarianceModel:
    """``V(n, M) = sum_p q_p (d_p / n_p + 1 / (A_p(n) + B_p(M)) + 1 / (A2_p(n) + e_p))`` over the covered pixels.

    ``precision_sampler`` is ``a_p`` (samples' inverse variance of the part both techniques
    render, at one sample per pixel everywhere), ``precision_iteration`` ``b_p``;
    ``exclusive_variance`` is ``d_p``, the per-sample variance of the part only the sampler
    renders (default 0); ``importance`` is ``q_p`` (default 1); ``iteration_floor`` is ``f_p``,
    the variance of the iteration's fixed part (default 0); ``sampler_global_variance`` is
    ``g_p <= 1 / a_p``, the part of the sampler's per-sample variance that falls with the
    mean count rather than the pixel's own (default 0, when ``A_p = n_p a_p``; ignored where
    ``a_p = 0``). ``setup_precision_sampler`` (``a2_p``), ``setup_global_variance`` (``g2_p``)
    and ``setup_precision`` (``e_p``) describe the set-up part (module docstring; default
    absent). A pixel with ``a_p = b_p = d_p = a2_p = e_p = 0`` has no variance estimate and
    leaves the objective (it is constant). Counts are ordered ``(n_1, ..., n_P, M)``:
    ``technique_count = P + 1``, as the generic solvers expect. ``value`` is ``inf`` where a
    covered pixel gets no sample it needs (``n_p = 0`` with ``d_p > 0``, or no sample at all).
    """

    def __init__(self, precision_sampler, precision_iteration, importance=None, exclusive_variance=None,
                 iteration_floor=None, sampler_global_variance=None, setup_precision_sampler=None,
                 setup_precision=None, setup_global_variance=None):
        a = _per_pixel("precision_sampler", precision_sampler)
        b = _per_pixel("precision_iteration", precision_iteration, a.shape)
        q = np.ones_like(a) if importance is None else _per_pixel("importance", importance, a.shape)
        d = np.zeros_like(a) if exclusive_variance is None else _per_pixel("exclusive_variance", exclusive_variance,
                                                                          a.shape)
        f = np.zeros_like(a) if iteration_floor is None else _per_pixel("iteration_floor", iteration_floor, a.shape)
        zeros = np.zeros_like(a)
        g = zeros if sampler_global_variance is None else _per_pixel("sampler_global_variance",
                                                                    sampler_global_variance, a.shape)
        a2 = zeros if setup_precision_sampler is None else _per_pixel("setup_precision_sampler",
                                                                     setup_precision_sampler, a.shape)
        e = zeros if setup_precision is None else _per_pixel("setup_precision", setup_precision, a.shape)
        g2 = zeros if setup_global_variance is None else _per_pixel("setup_global_variance", setup_global_variance,
                                                                   a.shape)
        self.f = f
        self.c, self.g = self._own_precision("sampler_global_variance", a, g)
        self.c2, self.g2 = self._own_precision("setup_global_variance", a2, g2)
        self.covered = (a > 0) | (b > 0) | (d > 0) | (a2 > 0) | (e > 0)
        self.a2, self.e = a2, e
        self.a, self.b, self.q = a, b, np.where(self.covered, q, 0.0)
        self.d = np.where(self.covered, d, 0.0)
        self.pixel_count = a.shape[0]
        self.technique_count = self.pixel_count + 1

    @staticmethod
    def _own_precision(name: str, a: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(c, g)``: the precision ``1 / (1 / a - g)`` of one own sample, and ``g`` kept only where ``a > 0``."""
        whole = 1.0 / np.where(a > 0, a, 1.0)
        g = np.where(a > 0, g, 0.0)
        if np.any(g > whole * (1 + 1e-12)):
            raise ValueError(f"{name}: expected at most the whole per-sample variance (1 / its precision) per pixel")
        # the variance only the pixel's own samples remove; a pixel all of whose variance were
        # global would gain nothing from its own samples, which no count can express: kept at 1e-12 of the whole
        own = np.where(a > 0, np.maximum(whole - g, 1e-12 * whole), 0.0)
        return np.where(a > 0, 1.0 / np.where(a > 0, own, 1.0), 0.0), g

    def _split(self, counts) -> tuple[np.ndarray, float]:
        counts = np.asarray(counts, dtype=np.float64)
        if counts.shape != (self.technique_count,) or not np.all(np.isfinite(counts)) or np.any(counts < 0):
            raise ValueError(f"counts: expected {self.technique_count} finite non-negative counts (n_p..., M)")
        return counts[:-1], float(counts[-1])

    def pixel_variances(self, counts) -> np.ndarray:
        """``d_p / n_p + 1 / (A_p(n) + B_p(M)) + 1 / (A2_p(n) + e_p)`` per pixel (0 uncovered, inf where a needed
        sample is missing)."""
        n, m = self._split(counts)
        return np.where(self.covered, self._exclusive(n) + self._shared(n, m) + self._setup(n), 0.0)

    def sampler_precision(self, sampler_counts) -> np.ndarray:
        """``A_p = 1 / ((1 / a_p - g_p) / n_p + g_p / n_mean)``, ``n_p a_p`` without global variance (eq. (C.1a))."""
        n = np.asarray(sampler_counts, dtype=np.float64)
        return _counts_precision(n, self.c, _global_part(self.g, float(n.mean())))

    def setup_sampler_precision(self, sampler_counts) -> np.ndarray:
        """``A2_p``: the sampler's precision of the set-up part, of the form of (C.1a)."""
        n = np.asarray(sampler_counts, dtype=np.float64)
        return _counts_precision(n, self.c2, _global_part(self.g2, float(n.mean())))

    def _shared(self, n: np.ndarray, m: float) -> np.ndarray:
        return _inverse(self.sampler_precision(n) + self.iteration_precision(m), (self.a > 0) | (self.b > 0))

    def _setup(self, n: np.ndarray) -> np.ndarray:
        return _inverse(self.setup_sampler_precision(n) + self.e, (self.a2 > 0) | (self.e > 0))

    def iteration_precision(self, iterations: float) -> np.ndarray:
        """``B_p(M) = M b_p / (1 + f_p b_p M)``: the precision of ``M`` iterations with their fixed part."""
        return iterations * self.b / (1.0 + self.f * self.b * iterations)

    def _exclusive(self, n: np.ndarray) -> np.ndarray:
        return np.where(self.d > 0, self.d / np.where(n > 0, n, 1.0), 0.0) + np.where((self.d > 0) & (n <= 0),
                                                                                      np.inf, 0.0)

    def value(self, counts) -> float:
        """``V(n, M)`` (eq. (C.2))."""
        terms = self.q * self.pixel_variances(counts)
        return float(np.sum(terms[self.q > 0]))

    def value_and_gradient(self, counts) -> tuple[float, np.ndarray]:
        """``V`` and its gradient: ``dV/dn_p = -q_p (d_p / n_p^2 + A_p' / D_p^2) + (dV/dn_mean) / P``,
        ``dV/dM = -sum_p q_p B_p'(M) / D_p^2``, with ``D_p = A_p + B_p`` and ``A_p`` of (C.1a)."""
        value = self.value(counts)
        if not np.isfinite(value):
            return float("inf"), np.full(self.technique_count, np.nan)
        n, m = self._split(counts)
        mean_count = float(n.mean())
        shared = self._shared(n, m)
        own_slope, through_mean = self._count_slopes(n, mean_count, self.c, self.g, shared)
        # the set-up part, of the same form with its own precisions and no iteration in it
        own_slope2, through_mean2 = self._count_slopes(n, mean_count, self.c2, self.g2, self._setup(n))
        exclusive = np.where(self.d > 0, self.q * self.d / np.where(n > 0, n, 1.0) ** 2, 0.0)
        slope = self.b / (1.0 + self.f * self.b * m) ** 2
        through = (through_mean + through_mean2) / self.pixel_count
        return value, np.append(-own_slope - own_slope2 - exclusive - through,
                                -float(np.sum(self.q * shared * shared * slope)))

    def _count_slopes(self, n: np.ndarray, mean_count: float, c: np.ndarray, g: np.ndarray,
                      variance: np.ndarray) -> tuple[np.ndarray, float]:
        """For a part of variance ``1 / D_p`` with the sampler's precision ``A_p`` of (C.1a) in ``D_p``:
        ``q_p A_p' / D_p^2`` per pixel (``dA_p / dn_p``) and ``sum_p q_p (dA_p / dn_mean) / D_p^2``.

        ``dA_p / dn_mean = A_p^2 g_p / n_mean^2`` is shared by every count through ``n_mean = sum n / P``.
        With no sample anywhere, one more at ``p`` is the mean count's only sample (``n_mean = n_p / P``).
        """
        squared = self.q * variance * variance
        if mean_count <= 0:
            return squared * c / (1.0 + c * g * self.pixel_count), 0.0
        k = _global_part(g, mean_count)
        own = _counts_precision(n, c, k)
        return squared * c / (1.0 + k * c * n) ** 2, float(np.sum(squared * own * own * g)) / mean_count**2


def _global_part(g: np.ndarray, mean_count: float) -> np.ndarray:
    """``k_p = g_p / n_mean``: the sampler's variance that no own sample removes, at this mean count."""
    return g / mean_count if mean_count > 0 else np.zeros_like(g)


def _counts_precision(n: np.ndarray, c: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``n c_p / (1 + k_p c_p n)``, 0 where the pixel has no sample or the sampler no precision."""
    return n * c / (1.0 + k * c * n)


def _inverse(precision: np.ndarray, present: np.ndarray) -> np.ndarray:
    """A part's variance ``1 / precision`` where the part is ``present`` (inf at no precision), else 0."""
    inverse = np.where(precision > 0, 1.0 / np.where(precision > 0, precision, 1.0), np.inf)
    return np.where(present, inverse, 0.0)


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

    The budget fixes the mean count, and with it each pixel's own-sample precision ``c_p``
    and its slope ``c_p' = c_p (1 + k_p B_p)`` at the optimum (``c_p' = c_p = a_p`` without
    global variance): ``n_p = max(0, (mu sqrt(q_p c_p) - B_p) / c_p')``. Without exclusive
    variance it is exact: the breakpoints ``mu_p = B_p(M) / sqrt(q_p c_p)`` where pixel ``p``
    starts to get samples are sorted, and ``mu`` is solved on the linear piece that spends the
    budget. With it, or with a set-up part, :func:`_kkt_counts` solves every pixel's KKT
    condition for the multiplier that spends the budget.
    """
    return _water_fill(model, iterations, sampler_budget, cost_sampler, 0.0)[0]


def _water_fill(model: PixelVarianceModel, iterations: float, sampler_budget: float, cost_sampler: float,
                guess: float) -> tuple[np.ndarray, float]:
    """:func:`water_fill` and the KKT multiplier it found (0 when it needed none).

    ``guess`` (0: none) is a multiplier to start from: the search over ``M`` calls this at
    nearby ``M``, whose multipliers are nearby too, and starting from the last one saves most
    of the bracketing.
    """
    total = sampler_budget / cost_sampler
    n = np.zeros(model.pixel_count)
    useful = ((model.a > 0) | (model.d > 0) | (model.a2 > 0)) & (model.q > 0)
    if total <= 0 or not useful.any():
        return n, 0.0
    m_all = model.iteration_precision(iterations)
    mean_count = total / model.pixel_count
    steep_all = model.c * (1.0 + _global_part(model.g, mean_count) * m_all)  # c_p'
    if np.any(model.d[useful] > 0) or np.any(model.a2[useful] > 0):
        steep2_all = model.c2 * (1.0 + _global_part(model.g2, mean_count) * model.e)  # the set-up part's c2_p'
        c, steep, m, q, d, c2, steep2, e = (np.ascontiguousarray(x[useful]) for x in (
            model.c, steep_all, m_all, model.q, model.d, model.c2, steep2_all, model.e))
        n[useful], multiplier = _kkt_counts(c, steep, m, q, d, c2, steep2, e, total, guess)
        return n, multiplier
    c, steep, q = model.c[useful], steep_all[useful], model.q[useful]
    slope = np.sqrt(q * c) / steep
    offset = m_all[useful] / steep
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
    return n, 0.0


@jit
def _shared_term(c, steep, m, n):
    """``(c / (n c' + m)^2, its derivative's magnitude / 2)``, zeros without a precision ``c``."""
    if c <= 0.0:
        return 0.0, 0.0
    s = n * steep + m
    return c / (s * s), c * steep / (s * s * s)


@jit
def _pixel_count(c, steep, m, q, d, c2, steep2, e, multiplier):
    """Root ``n >= 0`` of ``g(n) = q (d / n^2 + c / (n c' + m)^2 + c2 / (n c2' + e)^2) = multiplier``, and
    ``dn / d multiplier``.

    ``c`` is the precision of one own sample, ``steep`` its slope ``c'`` at the mean count
    (``c' = c (1 + k m)``: ``c / (n c' + m)^2`` is ``A'(n) / (A(n) + m)^2`` for
    ``A(n) = n c / (1 + k c n)``), ``m`` the iteration's precision ``B_p(M)``; ``c2``,
    ``steep2`` and ``e`` are the set-up part's alike, with the fixed estimate's precision
    ``e``. ``g`` is decreasing and convex, so Newton steps from a point below the root rise
    monotonically to it; the start is the largest of the roots of each term alone. Where even
    ``n = 0`` is too many the count is 0 (and so is its derivative).
    """
    if d <= 0.0 and c2 <= 0.0:
        if c <= 0.0:
            return 0.0, 0.0
        n = (math.sqrt(q * c / multiplier) - m) / steep
        if n <= 0.0:
            return 0.0, 0.0
        return n, -0.5 * (n + m / steep) / multiplier
    n = math.sqrt(q * d / multiplier) if d > 0.0 else 0.0
    if c > 0.0:
        n = max(n, (math.sqrt(q * c / multiplier) - m) / steep)
    if c2 > 0.0:
        n = max(n, (math.sqrt(q * c2 / multiplier) - e) / steep2)
    if d <= 0.0 and not ((c > 0.0 and m <= 0.0) or (c2 > 0.0 and e <= 0.0)):
        # no term grows without bound as n falls to 0: the count may be 0
        shared, _ = _shared_term(c, steep, m, 0.0)
        setup, _ = _shared_term(c2, steep2, e, 0.0)
        if q * (shared + setup) <= multiplier:
            return 0.0, 0.0
        n = max(n, 0.0)
    slope = -1.0
    for _ in range(100):
        shared, shared_slope = _shared_term(c, steep, m, n)
        setup, setup_slope = _shared_term(c2, steep2, e, n)
        exclusive, exclusive_slope = (d / (n * n), d / (n * n * n)) if d > 0.0 else (0.0, 0.0)
        g = q * (exclusive + shared + setup) - multiplier
        slope = -2.0 * q * (exclusive_slope + shared_slope + setup_slope)
        step = -g / slope
        n += step
        if step <= 1e-14 * n:
            break
    return n, 1.0 / slope


@parallel_jit
def _pixel_counts(c, steep, m, q, d, c2, steep2, e, multiplier, n, slopes):
    """Every pixel's :func:`_pixel_count` at ``multiplier`` into ``n`` and ``slopes``, pixels on the threads."""
    for p in prange(c.shape[0]):
        n[p], slopes[p] = _pixel_count(c[p], steep[p], m[p], q[p], d[p], c2[p], steep2[p], e[p], multiplier)


@jit
def _counts_at(c, steep, m, q, d, c2, steep2, e, multiplier, n, slopes):
    """Every pixel's :func:`_pixel_count` at ``multiplier`` into ``n``; their sum and its derivative.

    The roots are found in parallel, the sums taken in pixel order, so the counts do not
    depend on the thread count.
    """
    _pixel_counts(c, steep, m, q, d, c2, steep2, e, multiplier, n, slopes)
    total, derivative = 0.0, 0.0
    for p in range(c.shape[0]):
        total += n[p]
        derivative += slopes[p]
    return total, derivative


@jit
def _kkt_counts(c, steep, m, q, d, c2, steep2, e, total, guess):
    """Counts that meet every pixel's KKT condition and sum to ``total`` (``m = B(M)``), and ``L``.

    The sum of the counts falls monotonically with the multiplier ``L``: a bracket (around
    ``guess`` when it is positive, else from an upper bound of every count; widened by
    factors of 4), then Newton steps on ``log L`` kept inside the bracket (bisection where a
    step leaves it).
    """
    n, slopes = np.zeros(c.shape[0]), np.zeros(c.shape[0])
    if guess > 0.0:
        high, low = 1.25 * guess, 0.8 * guess
    else:
        # n_p <= sqrt(q_p (d_p + c_p / c_p'^2 + c2_p / c2_p'^2) / L): at the L where those bounds sum to
        # total, the counts are short
        bound = 0.0
        for p in range(c.shape[0]):
            shared = c[p] / (steep[p] * steep[p]) if c[p] > 0.0 else 0.0
            setup = c2[p] / (steep2[p] * steep2[p]) if c2[p] > 0.0 else 0.0
            bound += math.sqrt(q[p] * (d[p] + shared + setup))
        high = (bound / total) ** 2
        low = 0.5 * high
    while _counts_at(c, steep, m, q, d, c2, steep2, e, low, n, slopes)[0] < total:
        low *= 0.25
    while _counts_at(c, steep, m, q, d, c2, steep2, e, high, n, slopes)[0] > total:
        high *= 4.0
    multiplier = math.sqrt(low * high)
    for _ in range(200):
        found, derivative = _counts_at(c, steep, m, q, d, c2, steep2, e, multiplier, n, slopes)
        error = found - total
        if abs(error) <= 1e-12 * total:
            break
        if error > 0.0:
            low = multiplier
        else:
            high = multiplier
        step = -error / (derivative * multiplier) if derivative < 0.0 else 0.0
        proposal = multiplier * math.exp(max(-50.0, min(50.0, step)))
        multiplier = proposal if low < proposal < high else math.sqrt(low * high)
        if high <= low * (1.0 + 1e-15):
            break
    found = _counts_at(c, steep, m, q, d, c2, steep2, e, multiplier, n, slopes)[0]
    for p in range(c.shape[0]):
        n[p] *= total / found  # remove the last drift
    return n, multiplier


def solve_pixels(model: PixelVarianceModel, cost_sampler: float, cost_iteration: float, budget: float,
                 tolerance: float = 1e-7) -> PixelAllocation:
    """Minimiser of :class:`PixelVarianceModel` under ``c_b sum n + c_r M = C`` (eq. (C.3)-(C.4)).

    ``tolerance`` is the search's resolution in ``M``, relative to ``C / c_r``.
    """
    for name, value in (("cost_sampler", cost_sampler), ("cost_iteration", cost_iteration), ("budget", budget)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a finite positive number, got {value!r}")
    if not model.covered.any():
        raise ValueError("solve_pixels: no pixel has a variance estimate from either technique")
    most = budget / cost_iteration
    if np.any(model.d > 0) or np.any((model.a2 > 0) & (model.e <= 0)):
        most *= 1.0 - 1e-9  # pixels with exclusive variance need some samples

    solved: dict[float, tuple[float, np.ndarray]] = {}  # M -> (V, n): each M is solved once
    search_multiplier = 0.0  # the last KKT multiplier of the search, the next solve's start

    def solve_at(iterations: float, warm: bool) -> float:
        nonlocal search_multiplier
        if iterations not in solved:
            n, multiplier = _water_fill(model, iterations, budget - cost_iteration * iterations, cost_sampler,
                                        search_multiplier if warm else 0.0)
            value = model.value(np.append(n, iterations))
            solved[iterations] = (value if np.isfinite(value) else np.finfo(float).max, n)
            if warm:
                search_multiplier = multiplier
        return solved[iterations][0]

    result = minimize_scalar(lambda iterations: solve_at(float(iterations), True), bounds=(0.0, most),
                             method="bounded", options={"xatol": tolerance * most, "maxiter": 500})
    # the ends start cold: their multipliers are far from the search's (M = C / c_r leaves BDPT almost nothing)
    best = min((0.0, most, float(result.x)), key=lambda iterations: solve_at(iterations, False))
    n = solved[best][1]
    return PixelAllocation(n, best, model.value(np.append(n, best)))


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
