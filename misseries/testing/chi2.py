"""Chi-square goodness-of-fit test of a sampler against the density it claims.

The domain is cut into a grid of cells in two coordinates; the expected count of a cell is
the number of samples times the integral of the density over the cell (Gauss-Legendre
quadrature per cell), the observed count is how many samples fell in it. Cells expected
to hold fewer than ``min_expected`` samples are pooled into one (the chi-square
approximation needs a few expected samples per cell). A sampler that may fail (return a
NaN row) is tested on the failure probability too: the failures form one more cell whose
expected count is the density mass missing from the domain, ``n (1 - integral of pdf)``.

Several tests run together (e.g. one per incoming direction) share a significance level
through the Sidak correction: each test passes when its p-value exceeds
``1 - (1 - alpha)^(1 / n_tests)``, so all of them pass together with probability
``1 - alpha`` when every sampler is right.

A domain maps sample points to the two grid coordinates and back, with the Jacobian
between the density's measure and the coordinates' area:

* :class:`SphericalDomain` -- unit directions, coordinates ``(cos theta, phi)``; equal
  areas in these coordinates are equal solid angles, so the Jacobian is 1 for a density
  per unit solid angle;
* :class:`PlanarDomain` -- points of a rectangle, the identity map.

Example::

    result = chi2_test(sample=lambda n: sample_directions(n), pdf=pdf_of_directions,
                       domain=SphericalDomain(), n_samples=100_000)
    assert result.passed, result.message
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import stats


class SphericalDomain:
    """Unit 3-vectors, gridded in ``(cos theta, phi)`` over [-1, 1] x [-pi, pi]."""

    bounds = ((-1.0, 1.0), (-math.pi, math.pi))

    def to_coordinates(self, points: np.ndarray) -> np.ndarray:
        """[N, 3] directions -> [N, 2] (cos theta, phi)."""
        points = np.asarray(points, dtype=np.float64)
        z = np.clip(points[:, 2], -1.0, 1.0)
        return np.stack([z, np.arctan2(points[:, 1], points[:, 0])], axis=1)

    def from_coordinates(self, coords: np.ndarray) -> np.ndarray:
        """[N, 2] (cos theta, phi) -> [N, 3] directions."""
        z = coords[:, 0]
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        return np.stack([r * np.cos(coords[:, 1]), r * np.sin(coords[:, 1]), z], axis=1)

    def jacobian(self, coords: np.ndarray) -> np.ndarray:
        """Solid angle per unit coordinate area: 1."""
        return np.ones(len(coords))


@dataclass(frozen=True)
class PlanarDomain:
    """Points of the rectangle ``[x0, x1] x [y0, y1]`` with the area measure."""

    bounds: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 1.0), (0.0, 1.0))

    def to_coordinates(self, points: np.ndarray) -> np.ndarray:
        """[N, 2] points are their own coordinates."""
        return np.asarray(points, dtype=np.float64)[:, :2]

    def from_coordinates(self, coords: np.ndarray) -> np.ndarray:
        """The identity."""
        return coords

    def jacobian(self, coords: np.ndarray) -> np.ndarray:
        """Area per unit coordinate area: 1."""
        return np.ones(len(coords))


@dataclass
class ChiSquareResult:
    """Outcome of :func:`chi2_test`.

    ``observed`` and ``expected`` are the [n0, n1] histograms before pooling (plot them
    when a test fails); ``failures`` / ``expected_failures`` count samples outside the
    domain. ``pdf_integral`` is the quadrature integral of the density over the domain.
    """

    statistic: float
    dof: int
    p_value: float
    alpha: float  # the Sidak-corrected level this test was held to
    passed: bool
    observed: np.ndarray
    expected: np.ndarray
    failures: int
    expected_failures: float
    pdf_integral: float
    pooled_cells: int
    message: str = field(default="")


def sidak_alpha(alpha: float, n_tests: int) -> float:
    """Per-test level giving family-wise level ``alpha`` over ``n_tests`` independent tests."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    if n_tests < 1:
        raise ValueError(f"n_tests must be >= 1, got {n_tests}")
    return -math.expm1(math.log1p(-alpha) / n_tests)


def integrate_cells(pdf: Callable[[np.ndarray], np.ndarray], domain, resolution: tuple[int, int],
                    order: int = 6) -> np.ndarray:
    """Integral of ``pdf`` over every grid cell: [n0, n1], by ``order``-point Gauss-Legendre per axis."""
    n0, n1 = resolution
    (a0, b0), (a1, b1) = domain.bounds
    nodes, weights = np.polynomial.legendre.leggauss(order)
    edges0 = np.linspace(a0, b0, n0 + 1)
    edges1 = np.linspace(a1, b1, n1 + 1)
    h0, h1 = (b0 - a0) / n0, (b1 - a1) / n1
    x0 = (edges0[:-1, None] + 0.5 * h0 * (nodes[None, :] + 1.0)).ravel()  # [n0 * order]
    x1 = (edges1[:-1, None] + 0.5 * h1 * (nodes[None, :] + 1.0)).ravel()
    g0, g1 = np.meshgrid(x0, x1, indexing="ij")
    coords = np.stack([g0.ravel(), g1.ravel()], axis=1)
    values = np.asarray(pdf(domain.from_coordinates(coords)), dtype=np.float64) * domain.jacobian(coords)
    if values.shape != (len(coords),):
        raise ValueError(f"pdf: expected {len(coords)} densities, got an array of shape {values.shape}")
    if not np.isfinite(values).all() or (values < 0).any():
        raise ValueError("pdf: returned a negative, NaN or infinite density")
    w = np.outer(weights, weights).reshape(1, order, 1, order) * (0.25 * h0 * h1)
    return (values.reshape(n0, order, n1, order) * w).sum(axis=(1, 3))


def chi2_test(sample: Callable[[int], np.ndarray], pdf: Callable[[np.ndarray], np.ndarray], domain,
              n_samples: int, resolution: tuple[int, int] = (20, 40), min_expected: float = 5.0,
              alpha: float = 0.01, n_tests: int = 1, order: int = 6) -> ChiSquareResult:
    """Test that ``sample(n)`` draws points with density ``pdf`` over ``domain``.

    Parameters
    ----------
    sample : callable
        ``sample(n)`` returns ``n`` points as an array ``[n, d]``; a row with a NaN is a
        failed sample (the sampler drew nothing).
    pdf : callable
        Vectorised density of a point array, in the measure the domain's Jacobian expects.
    domain : SphericalDomain, PlanarDomain or alike
        Provides ``bounds``, ``to_coordinates``, ``from_coordinates`` and ``jacobian``.
    n_samples : int
        Number of samples drawn.
    resolution : (int, int)
        Grid cells along the two coordinates.
    min_expected : float
        Cells expected to hold fewer samples are pooled.
    alpha, n_tests : float, int
        Family-wise significance level and the number of tests sharing it (Sidak).
    order : int
        Gauss-Legendre points per axis and cell for the expected counts.
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be positive, got {n_samples}")
    level = sidak_alpha(alpha, n_tests)
    points = np.asarray(sample(n_samples), dtype=np.float64)
    if points.ndim != 2 or len(points) != n_samples:
        raise ValueError(f"sample: expected an array [{n_samples}, d], got shape {points.shape}")
    valid = ~np.isnan(points).any(axis=1)
    failures = int((~valid).sum())
    coords = domain.to_coordinates(points[valid])
    (a0, b0), (a1, b1) = domain.bounds
    n0, n1 = resolution
    outside = ((coords[:, 0] < a0) | (coords[:, 0] > b0) | (coords[:, 1] < a1) | (coords[:, 1] > b1))
    failures += int(outside.sum())
    coords = coords[~outside]
    i0 = np.clip(((coords[:, 0] - a0) / (b0 - a0) * n0).astype(np.int64), 0, n0 - 1)
    i1 = np.clip(((coords[:, 1] - a1) / (b1 - a1) * n1).astype(np.int64), 0, n1 - 1)
    observed = np.zeros((n0, n1))
    np.add.at(observed, (i0, i1), 1.0)
    mass = integrate_cells(pdf, domain, resolution, order)
    expected = mass * n_samples
    pdf_integral = float(mass.sum())
    expected_failures = max(0.0, n_samples * (1.0 - pdf_integral))
    obs = np.append(observed.ravel(), failures)
    exp = np.append(expected.ravel(), expected_failures)
    impossible = (exp <= 0.0) & (obs > 0)
    if impossible.any():
        message = f"{int(obs[impossible].sum())} samples fell where the pdf integrates to 0"
        return ChiSquareResult(math.inf, 0, 0.0, level, False, observed, expected, failures, expected_failures,
                               pdf_integral, 0, message)
    small = exp < min_expected
    kept_obs, kept_exp = list(obs[~small]), list(exp[~small])
    pooled = int(small.sum())
    if pooled:
        kept_obs.append(obs[small].sum())
        kept_exp.append(exp[small].sum())
    kept_obs, kept_exp = np.array(kept_obs), np.array(kept_exp)
    positive = kept_exp > 0.0
    if (kept_obs[~positive] > 0).any():
        message = "samples fell in pooled cells whose pdf integrates to 0"
        return ChiSquareResult(math.inf, 0, 0.0, level, False, observed, expected, failures, expected_failures,
                               pdf_integral, pooled, message)
    kept_obs, kept_exp = kept_obs[positive], kept_exp[positive]
    statistic = float(((kept_obs - kept_exp) ** 2 / kept_exp).sum())
    dof = len(kept_exp) - 1
    if dof < 1:
        raise ValueError("chi2_test: fewer than two cells after pooling; use more samples or cells")
    p_value = float(stats.chi2.sf(statistic, dof))
    passed = p_value > level
    message = (f"chi2 = {statistic:.1f} on {dof} dof, p = {p_value:.3g} "
               f"({'>' if passed else '<='} Sidak level {level:.3g}); pdf integral {pdf_integral:.6f}, "
               f"{failures} failed samples vs {expected_failures:.1f} expected")
    return ChiSquareResult(statistic, dof, p_value, level, passed, observed, expected, failures, expected_failures,
                           pdf_integral, pooled, message)
