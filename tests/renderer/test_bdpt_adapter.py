"""The BDPT adapter: the core's technique contract, per-sample terms that add up to the image, seed sums."""

from __future__ import annotations

import math

import numpy as np
import pytest

from misseries.testing.contract import TechniqueContract
from renderer.adapters.bdpt import BDPT_TECHNIQUE, RAY_BUNDLE, BDPTAdapter, BDPTDirections, seed_weights
from renderer.kernels.data import prepare_scene
from tests.renderer.handmade import cornell_box, furnace


class TestBDPTDirections(TechniqueContract):
    def make_technique(self):
        return BDPTDirections(0.6)

    def make_other(self):
        return BDPTDirections(0.8, depth=3)


class TestBDPTDirectionsBounded(TechniqueContract):
    def make_technique(self):
        return BDPTDirections(0.7, depth=3)


def test_prefix_density_is_the_product_of_brdf_cosine_densities():
    technique = BDPTDirections(0.5, depth=4)
    batch = technique.sample(200, 3)
    pdf = technique.prefix_pdf(batch)
    w = 0.5 / math.pi * batch.points[:, :, 2]  # w(omega', omega) = f cos of a diffuse BRDF
    expected = np.where(batch.mask, np.cumprod(np.where(batch.mask, w, 1.0), axis=1), 0.0)
    np.testing.assert_allclose(pdf, expected, rtol=1e-13)


def test_bad_arguments_are_refused():
    for albedo in (0.0, 1.5, "0.5"):
        with pytest.raises(ValueError, match="albedo"):
            BDPTDirections(albedo)
    with pytest.raises(ValueError, match="depth"):
        BDPTDirections(0.5, depth=0)
    with pytest.raises(ValueError, match="albedo < 1"):
        BDPTDirections(1.0)
    kernel_scene, _ = prepare_scene(cornell_box(4, 4))
    with pytest.raises(ValueError, match="max_terms"):
        BDPTAdapter(kernel_scene, max_terms=0)


def test_terms_and_splats_add_up_to_the_image():
    scene = cornell_box(12, 10)._replace(max_depth=4)
    adapter = BDPTAdapter(prepare_scene(scene)[0], max_terms=4)
    first = adapter.sample(seed=5, n_samples=3)
    second = adapter.sample(seed=5, n_samples=2)
    camera_side = np.concatenate([first.terms, second.terms], axis=1).sum(axis=2).mean(axis=1)
    image = camera_side.reshape(10, 12, 3) + adapter.splat_terms().sum(axis=0)
    np.testing.assert_allclose(image, adapter.image, rtol=1e-10, atol=1e-14)
    assert first.terms.shape == (120, 3, 4, 3) and first.seed_sums.shape == (120, 3, 2)
    assert np.all(first.seed_sums >= 0.0) and np.all(first.w_eye >= 0.0)
    assert set(np.unique(first.first_hit)) <= set(range(-1, len(scene.mesh.triangles)))
    assert np.mean(first.first_hit >= 0) > 0.5  # most camera rays hit the box (its front is open)


def test_seed_sums_of_directly_seen_emission():
    # max_depth 1: only emission seen directly, no reflection (j = 0, p~ = 1): S_1 = S_2 = c^2
    adapter = BDPTAdapter(prepare_scene(furnace(albedo=0.5, radiance=2.0)._replace(max_depth=1))[0], max_terms=2)
    samples = adapter.sample(seed=1, n_samples=2)
    c = samples.terms[:, :, 0].mean(axis=2)
    np.testing.assert_allclose(samples.seed_sums[..., 0], c * c, rtol=1e-12)
    np.testing.assert_allclose(samples.seed_sums[..., 1], c * c, rtol=1e-12)
    assert np.all(samples.w_eye == 0.0)  # the camera walk ends at its first hit: no reflection sampled
    # with a reflection, its density is f cos of the 0.5-diffuse walls: in (0, 0.5 / pi]
    adapter = BDPTAdapter(prepare_scene(furnace(albedo=0.5, radiance=2.0)._replace(max_depth=3))[0], max_terms=3)
    samples = adapter.sample(seed=1, n_samples=2)
    assert np.all((samples.w_eye > 0.0) & (samples.w_eye <= 0.5 / math.pi + 1e-15))


def test_seed_weights_are_the_seeds_formula():
    rng = np.random.default_rng(4)
    sums = rng.random((40, 2)) * [3.0, 50.0]
    counts = (2.0, 100.0)
    weights = seed_weights(counts, sums)
    v = np.array(counts)[:, None] / sums.T  # v_k = N_k / S_k
    np.testing.assert_allclose(weights, v / v.sum(axis=0), rtol=1e-12)
    empty = seed_weights((1.0, 3.0), np.zeros((3, 2)))
    np.testing.assert_allclose(empty[RAY_BUNDLE], 0.75)
    np.testing.assert_allclose(empty[BDPT_TECHNIQUE], 0.25)
