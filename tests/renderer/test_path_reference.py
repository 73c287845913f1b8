"""The path tracer against Mitsuba 3's references of the four public scenes.

Each scene is rendered with a fixed seed and compared by
:func:`renderer.validation.compare_to_reference`: a per-pixel z-test, Sidak-corrected at
family level 0.01 over all pixel-channels, must pass on at least 99% of the pixels, and
every 16 x 16 block mean must lie within the Sidak threshold at family level 1e-6 over all
block-channels (6.1 standard errors for 768 block-channels) of the reference's.

False failures: under normal statistics a pixel fails with probability below
0.01 / (3 H W), so more than 1% failing is out of reach (binomial tail < 1e-100); a
correct render fails the block test with probability below 1e-6. The issue asks for every
block within 5 standard errors; a fixed 5-sigma rule would fail a correct render with
probability 4.4e-4 (768 * 5.7e-7), above the project's 1e-6 rule, so the test uses the
Sidak threshold (measured max |block z| at CI scale: 3.3 or less on all four scenes).

``cornell-caustic`` is compared on a film 4 x 4 times smaller (its pixels are exactly the
4 x 4 means of the reference's, box filter) with 16 times the samples per pixel, and
``cornell-glossy`` on one 2 x 2 times smaller with 4 times the samples: light reaching
their diffuse surfaces through a mirror is found by a path tracer only through rare BSDF
samples that hit the light, and a full-resolution 16 x 16 block sees too few of them at CI
sample counts for its own variance estimate to hold (blocks then fail low, at up to 16
standard errors for cornell-caustic at 64 spp; the scenes' README suggests comparing
these two scenes blurred). The total sample count per scene is unchanged.

The checks run at ``long_scale()`` times the listed samples (CI: 0.25); at that reduced
count the same check rejects a camera flipped left-right and BSDFs with 5% more energy.
"""

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.builtin import load_builtin, meta, reference
from renderer.validation import compare_to_reference
from tests.conftest import long_scale

# name: (film binning, samples per pixel at scale 1, seed)
SCENES = {
    "cornell-box": (1, 256, 1),
    "cornell-glossy": (2, 1024, 2),
    "cornell-caustic": (4, 8192, 3),
    "room": (1, 256, 4),
}


def scene_for_test(name):
    binning = SCENES[name][0]
    scene = load_builtin(name)
    cam = scene.camera
    return scene._replace(camera=cam._replace(width=cam.width // binning, height=cam.height // binning))


def spp_for_test(name):
    return max(1, round(SCENES[name][1] * long_scale()))


def check(name, result):
    return compare_to_reference(result.image, result.variance, reference(name),
                                meta(name)["estimated_reference_relmse"], binning=SCENES[name][0])


@pytest.mark.long
@pytest.mark.parametrize("name", list(SCENES))
def test_path_tracer_matches_the_mitsuba_reference(name):
    result = render(scene_for_test(name), spp=spp_for_test(name), seed=SCENES[name][2], progress=False)
    assert result.bad_samples == 0
    comparison = check(name, result)
    print(f"{name}: {result.spp} spp, binning {SCENES[name][0]}: {comparison.message}")
    assert comparison.pixels_passed, f"{name}: {comparison.message}"
    assert comparison.blocks_passed, f"{name}: {comparison.message}"
    # the same check on the mirrored image (a camera flipped left-right) must fail
    flipped = compare_to_reference(np.flip(result.image, 1), np.flip(result.variance, 1), reference(name),
                                   meta(name)["estimated_reference_relmse"], binning=SCENES[name][0])
    assert not flipped.passed, f"{name} mirrored still passes: {flipped.message}"


@pytest.mark.long
def test_the_check_rejects_a_camera_flipped_left_right():
    scene = scene_for_test("cornell-box")
    flipped = scene._replace(camera=scene.camera._replace(left=-scene.camera.left))
    result = render(flipped, spp=spp_for_test("cornell-box"), seed=5, progress=False)
    comparison = check("cornell-box", result)
    assert not comparison.pixels_passed, comparison.message
    assert not comparison.blocks_passed, comparison.message


@pytest.mark.long
def test_the_check_rejects_bsdfs_with_five_percent_more_energy():
    scene = scene_for_test("cornell-box")
    brighter = scene._replace(materials=scene.materials._replace(reflectance=scene.materials.reflectance * 1.05))
    result = render(brighter, spp=spp_for_test("cornell-box"), seed=6, progress=False)
    comparison = check("cornell-box", result)
    assert not comparison.blocks_passed, comparison.message
