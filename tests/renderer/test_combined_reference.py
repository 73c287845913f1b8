"""The combined renderer (prefix weights) against Mitsuba 3's reference of cornell-glossy.

cornell-glossy has an ideal-mirror box: the box itself (seen through the mirror) and the
light it throws on the walls are paths with a mirror bounce, BDPT's specular class, which ray
bundles never make. The combined image ``beta P + (1 - beta) (D + w S + (1 - w) R)``
(docs/combined.md, eq. (C.1) and (C.6)) must agree with the reference, and two wrong images
built from the same renders must not:

* **specular class dropped**: ``D`` left out (a combination that forgets the paths only BDPT
  makes);
* **weights that do not sum to one**: the ray bundles' weight ``1.3 (1 - w)``, so the weights
  of the smooth class sum to ``1 + 0.3 (1 - w)``: a 30% excess on the ray bundles' share. (A
  20% excess gave max |block z| 27.95 against the threshold 27.64 once the ray gather had
  lowered the ray bundles' floor, too close to call; 5% is below what 8 renders resolve.)
  (Weighting the specular class like the smooth one, ``w D``, is caught only by the pixel
  test, with 98.8% of the pixels passing against the 99% asked: too close to call a check.)

Both settings of ``glossy_first`` are checked: with ``bdpt`` (the default) the paths first
reflected by the glossy floor and wall are in the specular class and out of the ray bundles'
image, so a class rule that differed between the two sides would show as a missing or doubled
part of the glossy light.

The film is 4 x 4 times smaller than the reference's (its pixels are exactly the reference's
4 x 4 means, box filter). Error bars come from ``RENDERS`` independent renders (seeds 0, 1,
...; each with its own pilot, allocation and main run; given costs make the allocation
reproducible and give the ray bundles a large share), so the variance of the mean image is
the renders' spread over their count, splats and ray-bundle correlations included.

The check is :func:`renderer.validation.compare_to_reference`. Pixels: a Sidak z-test at
family level 0.01 over all pixel-channels must pass on 99% of the pixels; each pixel's
variance is the larger of its own and its 9 x 9 neighbourhood's mean (hundreds of degrees of
freedom), so more than 1% failing is out of reach for a correct image. Blocks: every 16 x 16
block within the Student-t threshold of ``RENDERS - 1 = 7`` degrees of freedom (a block's
variance rests on the 8 renders alone) at Sidak family level 1e-6 over the 48
block-channels: a correct image fails with probability below 1e-6.

The ray bundles converge to their patch-discretized answer, not the exact one, so the
combined image carries their share times that floor as a bias (docs/combined.md, Limits):
measured at CI scale (8 rounds, all 4 eye samples gathered per iteration), max |block z| 7.0
for the right image (9.8 at 32 rounds), against 110 (dropped) and 37 (excess) for the wrong
ones (263 and 54 at 32 rounds). CI scale runs about 20 s. Since the plan weighs the paths of
two segments apart (twenty-sixth session) it buys fewer iterations here, and the given
iteration cost is 1e-3 s instead of 4e-3 s, so that the ray bundles keep a real share (at
4e-3, 0.018 of the image with ``glossy_first="bdpt"``): at CI scale the ray bundles' share
was then 0.54 / 0.31 (``glossy_first`` bundles / bdpt), max |block z| 8.1 / 5.0 for the right
image, 142 / 220 (dropped) and 76 / 63 (excess) for the wrong ones.
"""

import math

import numpy as np
import pytest
from scipy import stats

from renderer.bench.raybundle import downsampled
from renderer.combined import CombinedRenderer
from renderer.kernels.combined import SPECULAR
from renderer.kernels.data import prepare_scene
from renderer.scene.builtin import load_builtin, meta, reference
from renderer.validation import compare_to_reference
from tests.conftest import long_scale

NAME = "cornell-glossy"
BINNING = 4
RENDERS = 8
OPTIONS = dict(patches=600, lines=64, eye_spp=4, eye_per_iteration=4, burn_in=8, pilot_spp=4, pilot_iterations=16,
               cost_bdpt=2e-5, cost_iteration=1e-3)


def block_threshold(block_channels: int) -> float:
    """Student-t threshold (RENDERS - 1 degrees of freedom) at Sidak family level 1e-6."""
    per_test = -math.expm1(math.log1p(-1e-6) / block_channels)
    return float(stats.t.isf(per_test / 2.0, RENDERS - 1))


def one_render(kernel_scene, seed: int, rounds: int, glossy_first: str) -> dict:
    engine = CombinedRenderer(kernel_scene, seed=seed, glossy_first=glossy_first, **OPTIONS)
    engine.run_pilot()
    engine.plan()
    engine.run_rounds(rounds)
    images = engine.images()
    outside = (1.0 - engine.pilot_share_of())[..., None]
    specular = outside * engine.bdpt.image(SPECULAR)
    return dict(right=images["combined"], dropped=images["combined"] - specular,
                excess=images["combined"] + 0.3 * images["raybundle_weighted"],
                raybundle_share=float(images["weight_raybundle"].mean()))


@pytest.mark.long
@pytest.mark.parametrize("glossy_first", ["bundles", "bdpt"])
def test_combined_prefix_image_matches_the_reference_and_wrong_weights_do_not(glossy_first):
    scene, _ = downsampled(load_builtin(NAME), reference(NAME), BINNING)
    kernel_scene, _ = prepare_scene(scene)
    rounds = max(8, round(32 * long_scale()))
    renders = [one_render(kernel_scene, seed, rounds, glossy_first) for seed in range(RENDERS)]
    ref, ref_relmse = reference(NAME), meta(NAME)["estimated_reference_relmse"]

    def compare(kind):
        images = np.array([r[kind] for r in renders])
        mean, variance = images.mean(axis=0), images.var(axis=0, ddof=1) / RENDERS
        blocks = math.ceil(mean.shape[0] / 16) * math.ceil(mean.shape[1] / 16) * 3
        return compare_to_reference(mean, variance, ref, ref_relmse, binning=BINNING,
                                    block_sigmas=block_threshold(blocks))

    right = compare("right")
    assert right.passed, f"combined: {right.message}"
    share = np.mean([r["raybundle_share"] for r in renders])
    assert share > 0.2, share  # the ray bundles take a real share: a wrong weighting shows
    for wrong in ("dropped", "excess"):
        found = compare(wrong)
        assert not found.passed, f"specular class {wrong}: still passes, {found.message}"
