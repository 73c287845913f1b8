"""The chi-square sampler test: it passes right samplers and rejects wrong ones.

Every test uses fixed seeds; a correct sampler fails a single test with probability
``alpha`` (1e-7 here unless the test says otherwise), below the project's 1e-6 limit.
"""

import math

import numpy as np
import pytest

from misseries.testing.chi2 import PlanarDomain, SphericalDomain, chi2_test, integrate_cells, sidak_alpha

ALPHA = 1e-7


def uniform_sphere(rng, n):
    z = rng.uniform(-1, 1, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def cosine_hemisphere(rng, n):
    u1, u2 = rng.random(n), rng.random(n)
    r, phi = np.sqrt(u1), 2 * math.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)], axis=1)


def cosine_pdf(w):
    return np.where(w[:, 2] > 0, w[:, 2] / math.pi, 0.0)


def test_sidak_alpha_matches_its_definition():
    assert sidak_alpha(0.01, 1) == pytest.approx(0.01)
    level = sidak_alpha(0.05, 10)
    assert (1 - level) ** 10 == pytest.approx(0.95)
    with pytest.raises(ValueError, match="alpha"):
        sidak_alpha(1.5, 2)
    with pytest.raises(ValueError, match="n_tests"):
        sidak_alpha(0.1, 0)


def test_integrate_cells_is_exact_for_smooth_densities():
    mass = integrate_cells(cosine_pdf, SphericalDomain(), (10, 20))
    assert mass.sum() == pytest.approx(1.0, abs=1e-12)
    assert mass[:5].sum() == 0.0  # the lower hemisphere
    planar = integrate_cells(lambda p: 6 * p[:, 0] * (1 - p[:, 0]), PlanarDomain(), (7, 3))
    assert planar.sum() == pytest.approx(1.0, abs=1e-12)


def test_right_samplers_pass():
    rng = np.random.default_rng(1)
    for sampler, pdf in ((uniform_sphere, lambda w: np.full(len(w), 1 / (4 * math.pi))),
                         (cosine_hemisphere, cosine_pdf)):
        result = chi2_test(lambda n: sampler(rng, n), pdf, SphericalDomain(), 200_000, alpha=ALPHA, n_tests=2)
        assert result.passed, result.message
        assert result.dof > 100


def test_p_values_of_a_right_sampler_look_uniform():
    rng = np.random.default_rng(2)
    p = [chi2_test(lambda n: cosine_hemisphere(rng, n), cosine_pdf, SphericalDomain(), 20_000,
                   resolution=(10, 20)).p_value for _ in range(40)]
    # Kolmogorov-Smirnov against U(0, 1); false failure probability 1e-7
    from scipy import stats

    assert stats.kstest(p, "uniform").pvalue > 1e-7


def test_wrong_pdf_is_rejected():
    rng = np.random.default_rng(3)
    result = chi2_test(lambda n: cosine_hemisphere(rng, n), lambda w: np.full(len(w), 1 / (4 * math.pi)),
                       SphericalDomain(), 50_000, alpha=ALPHA)
    assert not result.passed
    assert "samples fell where the pdf integrates to 0" not in result.message


def test_a_five_percent_tilt_is_rejected():
    rng = np.random.default_rng(4)

    def tilted(n):  # 5% more mass in the x > 0 half than the cosine pdf says
        w = cosine_hemisphere(rng, n)
        flip = (w[:, 0] < 0) & (rng.random(n) < 0.05 / 1.05 * 2)
        w[flip, 0] *= -1
        return w

    result = chi2_test(tilted, cosine_pdf, SphericalDomain(), 400_000, alpha=ALPHA)
    assert not result.passed, result.message


def test_samples_where_the_pdf_is_zero_fail_at_once():
    rng = np.random.default_rng(5)
    result = chi2_test(lambda n: uniform_sphere(rng, n), cosine_pdf, SphericalDomain(), 10_000)
    assert not result.passed and result.p_value == 0.0
    assert "pdf integrates to 0" in result.message


def test_failed_samples_are_checked_against_the_missing_mass():
    rng = np.random.default_rng(6)

    def half_failing(n):
        w = uniform_sphere(rng, n)
        w[w[:, 2] < 0] = np.nan  # the sampler gives up below the horizon
        return w

    pdf = lambda w: np.where(w[:, 2] > 0, 1 / (4 * math.pi), 0.0)  # noqa: E731  mass 1/2
    result = chi2_test(half_failing, pdf, SphericalDomain(), 100_000, alpha=ALPHA)
    assert result.passed, result.message
    assert result.expected_failures == pytest.approx(50_000)
    wrong = chi2_test(half_failing, lambda w: np.where(w[:, 2] > 0, 1.2 / (4 * math.pi), 0.0),
                      SphericalDomain(), 100_000, alpha=ALPHA)
    assert not wrong.passed, wrong.message


def test_planar_domain_and_small_cells_are_pooled():
    rng = np.random.default_rng(7)

    def beta(n):
        return np.stack([rng.beta(2, 2, n), rng.random(n)], axis=1)

    result = chi2_test(beta, lambda p: 6 * p[:, 0] * (1 - p[:, 0]), PlanarDomain(), 20_000,
                       resolution=(30, 30), alpha=ALPHA)
    assert result.passed, result.message
    assert result.pooled_cells > 0
    assert result.observed.shape == (30, 30) and result.observed.sum() == 20_000


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="n_samples"):
        chi2_test(lambda n: np.zeros((n, 3)), cosine_pdf, SphericalDomain(), 0)
    with pytest.raises(ValueError, match="sample"):
        chi2_test(lambda n: np.zeros((n + 1, 3)), cosine_pdf, SphericalDomain(), 10)
    with pytest.raises(ValueError, match="pdf"):
        chi2_test(lambda n: np.zeros((n, 3)), lambda w: -np.ones(len(w)), SphericalDomain(), 10)
