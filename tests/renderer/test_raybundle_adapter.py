"""The ray-bundle adapter: the core's technique contract, the seed weights, the incoming terms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from misseries.testing.contract import TechniqueContract
from renderer.adapters.raybundle import BDPT, RAY_BUNDLE, RayBundleAdapter, RayBundleDirections, seed_weights
from renderer.kernels.data import prepare_scene
from renderer.raybundle import RayBundleIteration
from tests.renderer.raybundle_scenes import ENCLOSURE_TERMS, enclosure, one_thread, small_eye_enclosure  # noqa: F401 (fixture)


class TestRayBundleDirections(TechniqueContract):
    def make_technique(self):
        return RayBundleDirections(3)

    def make_other(self):
        return RayBundleDirections(5)


def test_prefix_density_is_a_power_of_one_over_two_pi():
    technique = RayBundleDirections(4)
    batch = technique.sample(100, 1)
    pdf = technique.prefix_pdf(batch)
    np.testing.assert_allclose(pdf, (2.0 * math.pi) ** -np.arange(1.0, 5.0)[None, :].repeat(100, 0), rtol=1e-14)
    below = batch.points.copy()
    below[:, 1, 2] *= -1.0  # level 2 points into the surface: no ray bundle goes there
    pdf = technique.prefix_pdf(type(batch)(below, batch.length))
    assert np.all(pdf[:, 1:] == 0.0) and np.all(pdf[:, 0] > 0.0)


def test_seed_weights_are_the_seeds_formula():
    rng = np.random.default_rng(2)
    n = 50
    w_eye, i1, i2 = rng.random((n, 3)), rng.random((n, 3)) * 3.0, rng.random((n, 3)) * 40.0
    counts = (3.0, 200.0)
    weights = seed_weights(counts, w_eye, i1, i2)
    w = w_eye.mean(axis=1)
    v1 = counts[0] / (w * i1.mean(axis=1))  # the seed's v_1 = N_1 / (w(omega_eye, omega_1) I_1)
    v2 = counts[1] / (2.0 * math.pi * w * w * i2.mean(axis=1))  # v_2 = N_2 / (2 pi w^2 I_2)
    np.testing.assert_allclose(weights[BDPT], v1 / (v1 + v2), rtol=1e-12)
    np.testing.assert_allclose(weights[RAY_BUNDLE], v2 / (v1 + v2), rtol=1e-12)


def test_seed_weights_without_light_fall_back_to_the_count_shares():
    zero = np.zeros((4, 3))
    weights = seed_weights((1.0, 3.0), zero, zero, zero)
    np.testing.assert_allclose(weights[RAY_BUNDLE], 0.75)
    np.testing.assert_allclose(weights.sum(axis=0), 1.0)


def test_incoming_terms_leave_the_radiance_unchanged():
    kernel_scene, _ = prepare_scene(enclosure())
    # the adapter gathers every eye sample with its own emission: so does this plain engine
    plain = RayBundleIteration(kernel_scene, patches=300, lines=32, eye_spp=2, eye_per_iteration=2, emission_spp=0,
                               burn_in=2, seed=5)
    adapter = RayBundleAdapter(kernel_scene, patches=300, lines=32, eye_spp=2, burn_in=2, seed=5)
    plain.iterate(6)
    adapter.iterate(6)
    np.testing.assert_allclose(adapter.image, plain.image, rtol=1e-12)
    assert np.all((adapter.weight_image >= 0.0) & (adapter.weight_image <= 1.0))


def test_incoming_terms_in_the_enclosure_match_their_expectation_without_first_shot(one_thread):
    # A uniform diffuse enclosure: per bounce E[w I_1] = (albedo / 2pi) I_1 and
    # E[2pi w^2 I_2] = (2 albedo^2 / 3pi) I_2 over the uniform hemisphere, so the terms that
    # arrive at the eye are I_1 = Le^2 / (1 - albedo / 2pi), I_2 = 2pi Le^2 / (1 - 2 albedo^2 / 3pi).
    kernel_scene, _ = prepare_scene(small_eye_enclosure())
    engine = RayBundleIteration(kernel_scene, patches=12, lines=16, eye_spp=1, burn_in=48, incoming_terms=True,
                                first_shot=False, seed=3)
    engine.run_burn_in()
    batch, n_batches = 100, 120
    means = []
    for _ in range(n_batches):
        total = np.zeros((2, 3))
        for _ in range(batch):
            _, _, i1, i2 = engine.step_terms()
            total += [i1.mean(axis=0), i2.mean(axis=0)]
        means.append(total / batch)
    means = np.array(means)
    stderr = means.std(axis=0, ddof=1) / math.sqrt(n_batches)
    # 1.5% is over 5 standard errors (checked): a correct kernel fails with probability < 1e-6
    assert np.all(stderr < 0.003 * ENCLOSURE_TERMS)
    np.testing.assert_allclose(means.mean(axis=0), ENCLOSURE_TERMS, rtol=0.015)


def test_first_shot_incoming_terms_in_the_enclosure_match_the_same_expectation(one_thread):
    # With the first shot, the direct parts of I_1, I_2 come from light samples (eq. 5.6) and
    # the iteration carries the rest; their sum must keep the expectation of the plain terms.
    # The first shot is fixed per run, so the replicates are independent runs.
    kernel_scene, _ = prepare_scene(small_eye_enclosure())
    means = []
    for seed in range(24):
        engine = RayBundleIteration(kernel_scene, patches=12, lines=16, eye_spp=1, burn_in=32, incoming_terms=True,
                                    first_shot_eye=64, first_shot_patch=64, seed=seed)
        engine.run_burn_in()
        total = np.zeros((2, 3))
        for _ in range(100):
            _, _, i1, i2 = engine.step_terms()
            total += [i1.mean(axis=0), i2.mean(axis=0)]
        means.append(total / 100)
    means = np.array(means)
    stderr = means.std(axis=0, ddof=1) / math.sqrt(len(means))
    # iid run means: 1.5% is over 5 standard errors when they are below 0.3% (asserted), so a
    # correct first shot fails with probability below 1e-6
    assert np.all(stderr < 0.003 * ENCLOSURE_TERMS)
    np.testing.assert_allclose(means.mean(axis=0), ENCLOSURE_TERMS, rtol=0.015)


def test_bad_counts_are_refused():
    kernel_scene, _ = prepare_scene(enclosure())
    with pytest.raises(ValueError, match="counts"):
        RayBundleAdapter(kernel_scene, counts=(0.0, 0.0), patches=300, lines=8)
    with pytest.raises(ValueError, match="depth"):
        RayBundleDirections(0)


def test_seed_weights_take_counts_per_sample_and_a_zero_count():
    rng = np.random.default_rng(3)
    n = 40
    w_eye, i1, i2 = rng.random((n, 3)) + 0.1, rng.random((n, 3)) * 3.0 + 0.1, rng.random((n, 3)) * 40.0 + 0.1
    counts = np.stack([rng.integers(1, 9, n).astype(float), np.full(n, 200.0)], axis=1)
    weights = seed_weights(counts, w_eye, i1, i2)
    for s in range(0, n, 7):  # each sample as if its counts were everyone's
        np.testing.assert_allclose(weights[:, s], seed_weights(counts[s], w_eye, i1, i2)[:, s], rtol=1e-12)
    counts[:, 1] = 0.0  # no ray-bundle iterations: BDPT's side then gives itself everything
    np.testing.assert_array_equal(seed_weights(counts, w_eye, i1, i2)[RAY_BUNDLE], 0.0)
    zero = np.zeros((n, 3))  # a sample without light falls back to its own counts' shares
    np.testing.assert_allclose(seed_weights(counts + 1.0, zero, zero, zero)[BDPT], (counts[:, 0] + 1.0) / (counts[:, 0] + 2.0))
    with pytest.raises(ValueError, match="counts"):
        seed_weights((0.0, 0.0), w_eye, i1, i2)
