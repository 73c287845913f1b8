"""BDPT and light tracing against Mitsuba 3's references and against the path tracer.

The comparison is the path tracer's (:func:`tests.renderer.test_path_reference.check`, i.e.
:func:`renderer.validation.compare_to_reference`: per-pixel Sidak z-test at family level
0.01 passing on 99% of the pixels, and every 16 x 16 block mean within the Sidak threshold at family level 1e-6;
false failures as stated there). Every scene is rendered on a film 4 x 4 times smaller than
the reference's (its pixels are exactly the reference's 4 x 4 means): BDPT's error bars come
from ``BATCHES`` independent renders (light-tracing splats are not in a pixel's own
variance), and the smaller film keeps them affordable at CI scale.

Light tracing alone (t = 1) must match the reference of ``cornell-box`` too, and agree with
the path tracer block by block (two-sample z-test on 8 x 8 block means, Sidak at 1e-6).
The checks run at ``long_scale()`` times the listed samples (CI: 0.25); the mirrored image
must fail the same check, so it has power at that count.
"""

import math

import numpy as np
import pytest
from scipy import stats

from renderer.render import render
from renderer.scene.builtin import load_builtin, meta, reference
from renderer.validation import compare_to_reference
from tests.conftest import long_scale
from tests.renderer.test_bdpt import batch_render

BINNING = 4
BATCHES = 8
# name: (samples per pixel at scale 1, seed)
SCENES = {
    "cornell-box": (256, 10),
    "cornell-glossy": (256, 20),
    "cornell-caustic": (512, 30),
    "room": (256, 40),
}


def small_scene(name):
    scene = load_builtin(name)
    cam = scene.camera
    return scene._replace(camera=cam._replace(width=cam.width // BINNING, height=cam.height // BINNING))


def spp_per_batch(name):
    return max(1, round(SCENES[name][0] * long_scale() / BATCHES))


def compare(name, image, variance):
    return compare_to_reference(image, variance, reference(name), meta(name)["estimated_reference_relmse"],
                                binning=BINNING)


@pytest.mark.long
@pytest.mark.parametrize("name", list(SCENES))
def test_bdpt_matches_the_mitsuba_reference(name):
    image, variance, _ = batch_render(small_scene(name), spp_per_batch(name), BATCHES, seed=SCENES[name][1])
    comparison = compare(name, image, variance)
    assert comparison.pixels_passed, f"{name}: {comparison.message}"
    assert comparison.blocks_passed, f"{name}: {comparison.message}"
    flipped = compare(name, np.flip(image, 1), np.flip(variance, 1))
    assert not flipped.passed, f"{name} mirrored still passes: {flipped.message}"


def _block_means(image, variance, block=8):
    h, w = image.shape[0] // block, image.shape[1] // block
    mean = image[:h * block, :w * block].reshape(h, block, w, block, 3).mean(axis=(1, 3))
    var = variance[:h * block, :w * block].reshape(h, block, w, block, 3).sum(axis=(1, 3)) / block**4
    return mean, var


@pytest.mark.long
def test_light_tracing_matches_the_reference_and_the_path_tracer():
    name = "cornell-box"
    scene = small_scene(name)
    spp = spp_per_batch(name)
    light, light_var, _ = batch_render(scene, 2 * spp, BATCHES, seed=50, light_only=True)
    comparison = compare(name, light, light_var)
    assert comparison.passed, f"light tracing: {comparison.message}"
    path = render(scene, spp=4 * spp, seed=51, progress=False)
    bdpt, bdpt_var, _ = batch_render(scene, spp, BATCHES, seed=52)
    light_mean, light_block_var = _block_means(light, light_var)
    for label, image, var in (("path", path.image, path.variance), ("bdpt", bdpt, bdpt_var)):
        mean, block_var = _block_means(image, var)
        z = (light_mean - mean) / np.sqrt(light_block_var + block_var)
        # t with BATCHES - 1 degrees of freedom bounds the batch-variance side (conservative)
        per_test = -math.expm1(math.log1p(-1e-6) / z.size)
        limit = stats.t.isf(per_test / 2.0, BATCHES - 1)
        assert np.abs(z).max() < limit, f"light tracing vs {label}: max |z| {np.abs(z).max():.2f} >= {limit:.2f}"
