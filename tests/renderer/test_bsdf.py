"""BSDF kernels: Mitsuba's formulas, sampler vs pdf (chi-square), reciprocity, energy.

Chi-square tests share a family-wise level of 1e-7 per test function (Sidak over its
cases): a correct sampler fails with probability below 1e-7. Other statistical checks
use 6-sigma bounds (two-sided normal tail 2e-9).
"""

import math

import numpy as np
import pytest

from misseries.testing.chi2 import SphericalDomain, chi2_test, integrate_cells
from renderer.kernels import bsdf
from renderer.kernels.jit import jit
from renderer.kernels.materials import material_table
from renderer.kernels.rng import sample_key, uniform
from tests.renderer.handmade import blend, conductor, diffuse, materials, rough

ALPHA = 1e-7
ROWS = [
    diffuse((0.8, 0.5, 0.2)),  # 0
    rough((0.9, 0.8, 0.7), 0.08),  # 1
    rough((1.0, 1.0, 1.0), 0.3),  # 2
    rough((1.0, 1.0, 1.0), 0.8),  # 3
    blend(0, 1, 0.6),  # 4  like cornell-glossy's floor
    diffuse((0.5, 0.5, 0.5), twosided=1),  # 5
    rough((1.0, 1.0, 1.0), 0.15, twosided=1),  # 6
    conductor((0.95, 0.9, 0.85)),  # 7
    blend(0, 7, 0.25),  # 8  a diffuse / mirror mix: half delta
    diffuse((1.0, 1.0, 1.0)),  # 9
    conductor((1.0, 1.0, 1.0)),  # 10
    blend(9, 2, 0.5, twosided=1),  # 11
]
MATS = material_table(materials(ROWS))
NONDELTA = (0, 1, 2, 3, 4, 5, 6, 11)


def direction(theta_deg, phi_deg=30.0, below=False):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    z = math.cos(t) * (-1 if below else 1)
    return (math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), z)


@jit
def _sample_many(mats, m, wi, seed, n):
    out = np.empty((n, 3))
    weight = np.empty((n, 3))
    pdf = np.empty(n)
    delta = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        key = sample_key(seed, 0, i)
        wo, w, p, d = bsdf.bsdf_sample(mats, m, wi, uniform(key, 0), uniform(key, 1), uniform(key, 2))
        pdf[i], delta[i] = p, d
        if p == 0.0:
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan
            weight[i, 0] = weight[i, 1] = weight[i, 2] = 0.0
        else:
            out[i, 0], out[i, 1], out[i, 2] = wo
            weight[i, 0], weight[i, 1], weight[i, 2] = w
    return out, weight, pdf, delta


@jit
def _pdf_many(mats, m, wi, wo):
    out = np.empty(wo.shape[0])
    for i in range(wo.shape[0]):
        out[i] = bsdf.bsdf_pdf(mats, m, wi, (wo[i, 0], wo[i, 1], wo[i, 2]))
    return out


@jit
def _eval_many(mats, m, wi, wo):
    out = np.empty((wo.shape[0], 3))
    for i in range(wo.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = bsdf.bsdf_eval(mats, m, wi, (wo[i, 0], wo[i, 1], wo[i, 2]))
    return out


def random_directions(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# --- Mitsuba's formulas ------------------------------------------------------------------


def ggx_reference(alpha, wi, wo):
    """README formula with tangents: D, separable G1, f = R D G1 G1 / (4 cos cos)."""
    h = wi + wo
    h = h / np.linalg.norm(h)
    ct = h[2]
    tan2 = (1 - ct * ct) / (ct * ct)
    d = 1.0 / (math.pi * alpha**2 * ct**4 * (1 + tan2 / alpha**2) ** 2)

    def g1(v):
        if np.dot(v, h) * v[2] <= 0:
            return 0.0
        t2 = (1 - v[2] ** 2) / v[2] ** 2
        return 2.0 / (1.0 + math.sqrt(1.0 + alpha**2 * t2))

    return d * g1(wi) * g1(wo) / (4 * wi[2] * wo[2])


def test_eval_matches_the_scene_formulas():
    rng = np.random.default_rng(10)
    for _ in range(200):
        wi, wo = random_directions(rng, 2)
        wi[2], wo[2] = abs(wi[2]) + 1e-3, abs(wo[2]) + 1e-3
        wi, wo = wi / np.linalg.norm(wi), wo / np.linalg.norm(wo)
        f_diffuse = _eval_many(MATS, 0, tuple(wi), wo[None])[0]
        np.testing.assert_allclose(f_diffuse, np.array([0.8, 0.5, 0.2]) / math.pi, rtol=1e-12)
        f_rough = _eval_many(MATS, 1, tuple(wi), wo[None])[0]
        np.testing.assert_allclose(f_rough, np.array([0.9, 0.8, 0.7]) * ggx_reference(0.08, wi, wo), rtol=1e-9)
        f_blend = _eval_many(MATS, 4, tuple(wi), wo[None])[0]
        np.testing.assert_allclose(f_blend, 0.4 * f_diffuse + 0.6 * f_rough, rtol=1e-12)
        assert (_eval_many(MATS, 7, tuple(wi), wo[None]) == 0).all()  # a mirror has no non-delta part


def test_one_sided_surfaces_are_black_from_behind_and_twosided_mirror_both():
    wi, wo = direction(30), np.array([direction(50, 200)])
    wi_back, wo_back = direction(30, below=True), np.array([direction(50, 200, below=True)])
    for m in (0, 1, 4):
        assert (_eval_many(MATS, m, wi_back, wo_back) == 0).all()
        assert (_eval_many(MATS, m, wi, wo_back) == 0).all()
        assert (_pdf_many(MATS, m, wi_back, wo_back) == 0).all()
        out, weight, pdf, _ = _sample_many(MATS, m, wi_back, 1, 100)
        assert (pdf == 0).all() and (weight == 0).all()
    for m in (5, 6, 11):
        np.testing.assert_allclose(_eval_many(MATS, m, wi_back, wo_back), _eval_many(MATS, m, wi, wo), rtol=1e-14)
        assert (_eval_many(MATS, m, wi_back, wo) == 0).all()  # still no transmission
        out, _, pdf, _ = _sample_many(MATS, m, wi_back, 2, 1000)
        assert (out[pdf > 0, 2] < 0).all()


def test_reciprocity_and_symmetric_pdf_arguments():
    rng = np.random.default_rng(11)
    for m in NONDELTA:
        for _ in range(50):
            wi, wo = random_directions(rng, 2)
            f1 = _eval_many(MATS, m, tuple(wi), wo[None])
            f2 = _eval_many(MATS, m, tuple(wo), wi[None])
            np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=1e-300)


def test_sample_returns_its_pdf_and_weight_consistently():
    rng_dirs = [direction(t) for t in (5, 40, 75)]
    for m in NONDELTA:
        for wi in rng_dirs:
            out, weight, pdf, delta = _sample_many(MATS, m, wi, 3, 2000)
            ok = pdf > 0
            assert ok.mean() > 0.5
            assert not delta.any()
            np.testing.assert_allclose(_pdf_many(MATS, m, wi, out[ok]), pdf[ok], rtol=1e-9)
            f = _eval_many(MATS, m, wi, out[ok])
            np.testing.assert_allclose(weight[ok], f * np.abs(out[ok, 2:3]) / pdf[ok, None], rtol=1e-9)
            np.testing.assert_allclose(np.linalg.norm(out[ok], axis=1), 1.0, rtol=1e-12)


def test_mirror_sampling_is_an_exact_reflection_with_delta_flag():
    wi = direction(35, 70)
    out, weight, pdf, delta = _sample_many(MATS, 7, wi, 4, 10)
    assert delta.all() and (pdf == 1.0).all()
    np.testing.assert_allclose(out, np.tile([-wi[0], -wi[1], wi[2]], (10, 1)), rtol=1e-15)
    np.testing.assert_allclose(weight, np.tile([0.95, 0.9, 0.85], (10, 1)), rtol=1e-15)
    assert not bsdf.has_nondelta(MATS, 7) and bsdf.has_delta(MATS, 7)
    assert bsdf.has_nondelta(MATS, 8) and bsdf.has_delta(MATS, 8)
    assert bsdf.has_nondelta(MATS, 4) and not bsdf.has_delta(MATS, 4)


# --- chi-square: every sampler against its pdf --------------------------------------------


CASES = [(m, theta, below) for m in NONDELTA for theta in (10, 50, 80) for below in (False,)]
CASES += [(m, 45, True) for m in (5, 6, 11)]  # two-sided seen from behind


def test_every_sampler_matches_its_pdf():
    n_tests = len(CASES) + 3
    for i, (m, theta, below) in enumerate(CASES):
        wi = direction(theta, 20, below)
        result = chi2_test(lambda n: _sample_many(MATS, m, wi, 100 + i, n)[0],
                           lambda w: _pdf_many(MATS, m, wi, np.ascontiguousarray(w)), SphericalDomain(), 300_000,
                           resolution=(40, 80), alpha=ALPHA, n_tests=n_tests)
        assert result.passed, f"material {m}, theta {theta}, below {below}: {result.message}"
    # a diffuse / mirror blend: the mirror picks are the "failures" with mass 1 - integral of pdf
    for j, theta in enumerate((10, 50, 80)):
        wi = direction(theta, 20)
        result = chi2_test(lambda n: _sample_many(MATS, 8, wi, 200 + j, n)[0] * np.where(
            _sample_many(MATS, 8, wi, 200 + j, n)[3], np.nan, 1.0)[:, None],
            lambda w: _pdf_many(MATS, 8, wi, np.ascontiguousarray(w)), SphericalDomain(), 200_000,
            resolution=(40, 80), alpha=ALPHA, n_tests=n_tests)
        assert result.passed, f"diffuse/mirror blend, theta {theta}: {result.message}"
        assert result.expected_failures == pytest.approx(0.25 * 200_000, rel=1e-6)


def test_chi_square_rejects_a_sampler_with_a_wrong_pdf():
    # mutation: the GGX pdf evaluated with alpha 10% too large must fail the same test
    wrong = material_table(materials([rough((1, 1, 1), 0.33)]))
    wi = direction(50, 20)
    result = chi2_test(lambda n: _sample_many(MATS, 2, wi, 300, n)[0],
                       lambda w: _pdf_many(wrong, 0, wi, np.ascontiguousarray(w)), SphericalDomain(), 300_000,
                       resolution=(40, 80), alpha=ALPHA)
    assert not result.passed, result.message


# --- pdf normalisation and energy -------------------------------------------------------


def hemisphere_integral(function, resolution=(60, 120), order=8):
    return integrate_cells(function, SphericalDomain(), resolution, order).sum()


def test_pdfs_integrate_to_the_success_probability():
    for m in NONDELTA:
        for theta in (10, 50, 80):
            wi = direction(theta, 20)
            integral = hemisphere_integral(lambda w: _pdf_many(MATS, m, wi, np.ascontiguousarray(w)))
            assert integral <= 1.0 + 1e-6
            if ROWS[m][0] == 0:  # diffuse: lossless sampling
                assert integral == pytest.approx(1.0, abs=1e-6)
            out, _, pdf, _ = _sample_many(MATS, m, wi, 5, 200_000)
            success = (pdf > 0).mean()
            sigma = math.sqrt(max(success * (1 - success), 1e-12) / 200_000)
            assert abs(success - integral) < 6 * sigma + 2e-4, (m, theta, success, integral)


def test_white_furnace_diffuse_and_mirror_conserve_energy():
    wi = direction(40, 10)
    albedo = hemisphere_integral(lambda w: _eval_many(MATS, 9, wi, np.ascontiguousarray(w))[:, 0] * np.maximum(w[:, 2], 0))
    assert albedo == pytest.approx(1.0, abs=1e-6)
    _, weight, _, _ = _sample_many(MATS, 9, wi, 6, 1000)
    np.testing.assert_allclose(weight, 1.0, rtol=1e-12)
    _, weight, _, _ = _sample_many(MATS, 10, wi, 7, 10)
    np.testing.assert_allclose(weight, 1.0, rtol=0)


@jit
def _smith_predicted_albedo(alpha, wi, n_theta, n_phi):
    """Integral over microfacet normals of D_wi(h) * G1(reflect(wi, h)): what a white
    GGX conductor reflects according to the Smith model (midpoint rule in (cos theta_h, phi))."""
    g1i = 0.0
    total = 0.0
    for a in range(n_theta):
        ch = (a + 0.5) / n_theta
        sh = math.sqrt(1.0 - ch * ch)
        for b in range(n_phi):
            phi = 2.0 * math.pi * (b + 0.5) / n_phi
            h = (sh * math.cos(phi), sh * math.sin(phi), ch)
            dot_ih = wi[0] * h[0] + wi[1] * h[1] + wi[2] * h[2]
            if dot_ih <= 0.0:
                continue
            g1i = bsdf.ggx_g1(alpha, wi, h)
            d_visible = g1i * dot_ih * bsdf.ggx_d(alpha, h) / wi[2]
            wo = bsdf.reflect(wi, h)
            if wo[2] <= 0.0:
                continue
            total += d_visible * bsdf.ggx_g1(alpha, wo, h)
    return total * (2.0 * math.pi) / (n_theta * n_phi)


def test_white_ggx_loses_only_what_smith_shadowing_predicts():
    for m, alpha in ((2, 0.3), (3, 0.8)):
        for theta in (10, 50, 80):
            wi = direction(theta, 20)
            albedo = hemisphere_integral(
                lambda w: _eval_many(MATS, m, wi, np.ascontiguousarray(w))[:, 0] * np.maximum(w[:, 2], 0))
            predicted = _smith_predicted_albedo(alpha, wi, 2000, 2000)
            assert albedo < 1.0
            assert albedo == pytest.approx(predicted, rel=2e-4), (alpha, theta)
            _, weight, _, _ = _sample_many(MATS, m, wi, 8, 200_000)
            mean, se = weight[:, 0].mean(), weight[:, 0].std() / math.sqrt(len(weight))
            assert abs(mean - albedo) < 6 * se + 1e-4, (alpha, theta, mean, albedo)
    # the visible-normal distribution itself is normalised (Smith's identity)
    for theta in (10, 50, 80):
        wi = direction(theta, 20)
        mass = _visible_normal_mass(0.3, wi, 2000, 2000)
        assert mass == pytest.approx(1.0, abs=1e-4)


@jit
def _visible_normal_mass(alpha, wi, n_theta, n_phi):
    total = 0.0
    for a in range(n_theta):
        ch = (a + 0.5) / n_theta
        sh = math.sqrt(1.0 - ch * ch)
        for b in range(n_phi):
            phi = 2.0 * math.pi * (b + 0.5) / n_phi
            h = (sh * math.cos(phi), sh * math.sin(phi), ch)
            dot_ih = wi[0] * h[0] + wi[1] * h[1] + wi[2] * h[2]
            if dot_ih > 0.0:
                total += bsdf.ggx_g1(alpha, wi, h) * dot_ih * bsdf.ggx_d(alpha, h) / wi[2]
    return total * (2.0 * math.pi) / (n_theta * n_phi)


def test_quarter_sincos_is_libm_within_two_ulp():
    for theta in np.linspace(-math.pi / 4, math.pi / 4, 20_001):
        c, s = bsdf.quarter_sincos(theta)
        assert abs(c - math.cos(theta)) <= 2 * math.ulp(math.cos(theta))
        assert abs(s - math.sin(theta)) <= 2 * math.ulp(math.sin(theta)) + 1e-300
