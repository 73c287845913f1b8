"""The combined renderer: class split, known answers with and without mirror lobes, guards, technique.

Error bars come from independent renders (each with its own pilot and main run, seeds
0, 1, ...): with K renders the mean's t-statistic has K - 1 degrees of freedom, and each
check uses the Student-t threshold at a family false-failure probability of 1e-6 (Sidak
over the channels), as the BDPT tests do. The ray bundles' converged answer in these
enclosures is within 0.5% of the exact one (their known-answer test), so the combined
image may differ from the exact answer by that share of the ray-bundle weight on top.
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from renderer.bdpt import BDPT, HEURISTICS
from renderer.combined import (BDPTImages, CombinedRenderer, bdpt_precision, box_filter, expected_variance_factor,
                               first_shot_precision, leave_one_out_pool, one_sample_variance, precisions, prefix_weight,
                               render_combined, sample_blocks)
from renderer.compare import RELMSE_EPSILON
from renderer.film import Film
from renderer.kernels.bdpt import LIGHT_STREAM, connect, new_workspace, next_event
from renderer.kernels.bdpt_walk import MAX_VERTICES, camera_subpath, light_subpath, position
from renderer.kernels.combined import (DIRECT, EMISSION, PREFIX_KINDS, SEED, SMOOTH, SPECULAR, _lambertian_share,
                                       _lambertian_share_of)
from renderer.kernels.data import prepare_scene
from renderer.kernels.jit import jit
from renderer.kernels.rng import mix64, sample_key
from renderer.raybundle import RayBundleIteration
from renderer.render import render
from tests.conftest import long_scale
from tests.renderer.handmade import (Builder, blend, chain, conductor, diffuse, furnace, materials, rough, scale,
                                    translate)
from tests.renderer.raybundle_scenes import ALBEDO, LE, enclosure

FALSE_FAILURE = 1e-6
RAY_BUNDLE_FLOOR = 0.005  # relative, the ray bundles' known-answer tolerance
SMALL = dict(patches=200, lines=24, eye_spp=1, burn_in=8, pilot_spp=4, pilot_iterations=16, pool_bundles=2,
             bundle_floor=0.0)


def t_threshold(batches, n_tests, false_failure=FALSE_FAILURE):
    per_test = -math.expm1(math.log1p(-false_failure) / n_tests)
    return float(stats.t.isf(per_test / 2.0, batches - 1))


def mixed_furnace():
    """Closed cube, walls emit 1 and reflect by a 50/50 blend of 0.5-diffuse and a 0.5-mirror: L = 2."""
    rows = [diffuse((0.5, 0.5, 0.5)), conductor((0.5, 0.5, 0.5)), blend(0, 1, 0.5)]
    scene = furnace(width=6, height=6)
    return scene._replace(materials=materials(rows), mesh=scene.mesh._replace(material=np.full_like(
        scene.mesh.material, 2)))


@pytest.fixture(scope="module")
def mixed():
    return prepare_scene(mixed_furnace())[0]


@pytest.fixture(scope="module")
def diffuse_furnace():
    return prepare_scene(furnace(albedo=0.5, width=6, height=6))[0]


def test_the_classes_add_up_to_bdpt_sample_for_sample(mixed):
    """Same keys, same strategies: the four classes add up to BDPT's image, and the mirror class is not empty."""
    images = BDPTImages(mixed)
    pixels = 36
    images.add(3, np.full(pixels, 2, dtype=np.int64))
    film = Film(6, 6)
    BDPT(mixed).render_pass(film, 3, 0, 2)
    np.testing.assert_allclose(sum(images.image(kind) for kind in (SMOOTH, DIRECT, SPECULAR, EMISSION)), film.mean(),
                               rtol=1e-10, atol=1e-12)
    assert images.image(SPECULAR).mean() > 0.05 * film.mean().mean()
    assert images.image(DIRECT).mean() > 0.05 * film.mean().mean()


def test_the_direct_class_holds_the_paths_of_two_segments(diffuse_furnace):
    """With paths of at most two segments there is nothing smooth; direct and emission are BDPT's image."""
    short = diffuse_furnace._replace(max_depth=2)
    images = BDPTImages(short)
    images.add(4, np.full(36, 3, dtype=np.int64))
    film = Film(6, 6)
    BDPT(short).render_pass(film, 4, 0, 3)
    assert np.all(images.image(SMOOTH) == 0.0) and np.all(images.image(DIRECT) > 0.0)
    np.testing.assert_allclose(images.image(DIRECT) + images.image(EMISSION), film.mean(), rtol=1e-10, atol=1e-12)


def glossy_furnace():
    """Closed cube, walls emit 1 and reflect by a 50/50 blend of 0.5-diffuse and GGX (alpha 0.2): no mirror lobe."""
    rows = [diffuse((0.5, 0.5, 0.5)), rough((0.5, 0.5, 0.5), 0.2), blend(0, 1, 0.5)]
    scene = furnace(width=6, height=6)
    return scene._replace(materials=materials(rows), mesh=scene.mesh._replace(material=np.full_like(
        scene.mesh.material, 2)))


def test_glossy_first_paths_move_from_the_smooth_class_to_the_specular_one():
    """Sample for sample: the smooth class without the split is the smooth and specular ones with it (by lobe)."""
    kernel_scene = prepare_scene(glossy_furnace())[0]
    plain, split = BDPTImages(kernel_scene), BDPTImages(kernel_scene, glossy_first_specular=True)
    for images in (plain, split):
        images.add(5, np.full(36, 3, dtype=np.int64))
    assert np.all(plain.image(SPECULAR) == 0.0)  # no mirror lobe
    np.testing.assert_allclose(split.image(SMOOTH) + split.image(SPECULAR), plain.image(SMOOTH), rtol=1e-10,
                               atol=1e-12)
    for kind in (EMISSION, DIRECT):  # a path of two segments is never first reflected *before* the glossy vertex
        np.testing.assert_array_equal(split.image(kind), plain.image(kind))
    # every wall is the blend: the longer paths (a^2 / (1 - a) Le with the albedo a just below
    # 0.5, about 0.48) are split by the lobes of their first reflection, half Lambertian (0.25
    # Le, then reflected on) and half GGX (a little less: the lobe loses some energy), so each
    # class holds about 0.24; under a rule by material (the whole blend glossy) the smooth
    # class would be empty. The walls' light reflected once (a Le) stays direct.
    assert split.image(SPECULAR).mean() > 0.15 and split.image(SMOOTH).mean() > 0.15
    assert split.image(DIRECT).mean() > 0.3


@jit
def _connection_shares(scene, keys, tag, param, out):
    """Per connection of ``s = 1`` or ``2`` (three or more segments): its Lambertian share from its own BSDF value
    (``out[:, 3:]``, what the split uses) and from the directions alone (``out[:, :3]``); returns the rows filled."""
    stack, cam, light, nee, ratios, ones = new_workspace()
    eye = (scene.camera.frame[0, 0], scene.camera.frame[0, 1], scene.camera.frame[0, 2])
    width, height = scene.camera.width, scene.camera.height
    filled = 0
    for i in range(keys.shape[0]):
        key = keys[i]
        n_cam, _ = camera_subpath(scene, key, (i // width) % height, i % width, cam, MAX_VERTICES, stack)
        n_light, _ = light_subpath(scene, mix64(key ^ LIGHT_STREAM), light, MAX_VERTICES, stack)
        for t in range(2, n_cam + 1):
            for s in range(1, min(2, n_light) + 1):
                if s + t - 1 < 3 or filled == out.shape[0]:
                    continue
                if s == 1:
                    _, weight, _, _, f = next_event(scene, cam, t, nee, key, stack, ratios, ones, tag, param)
                    towards, verts, k = position(nee, 0), cam, t - 1
                else:
                    _, weight, _, _, f = connect(scene, light, s, cam, t, stack, ratios, ones, tag, param)
                    towards, verts, k = position(cam, t - 1), light, 1
                if weight <= 0.0:
                    continue
                by_directions = _lambertian_share(scene.materials, cam, t, light, s, nee, eye)
                by_value = _lambertian_share_of(scene.materials, verts, k, towards, f)
                for c in range(3):
                    out[filled, c], out[filled, 3 + c] = by_directions[c], by_value[c]
                filled += 1
    return filled


def _sample_keys(n: int) -> np.ndarray:
    """``n`` distinct sample keys (pixel samples of seed 3)."""
    return np.array([sample_key(np.uint64(3), i, 0) for i in range(n)], dtype=np.uint64)


def test_the_connections_split_at_the_vertex_next_to_the_light_by_their_own_bsdf_value():
    """Next-event estimation and the joins of light vertex 1 hand the split the BSDF value they evaluated there.

    Its Lambertian share must be the one evaluated afresh from the vertex's two directions
    (:func:`_lambertian_share`): the same vertex, the same directions (a swapped vertex, a
    share of 1 or the other end's value differ by tenths at most connections of the glossy
    furnace). The directions differ by the hit points' rounding (the walk's stored direction
    against one recomputed from the vertices' positions), which the GGX lobe makes at most
    5e-4 of a share here: 1% is the tolerance, and at most 0.1% of the connections may pass it.
    """
    kernel_scene = prepare_scene(glossy_furnace())[0]
    tag, param = HEURISTICS["power"]
    out = np.zeros((20000, 6))
    filled = _connection_shares(kernel_scene, _sample_keys(4000), tag, param, out)
    shares = out[:filled]
    assert filled > 5000
    assert np.mean((shares[:, 0] > 0.05) & (shares[:, 0] < 0.95)) > 0.5  # the blend's lobes share the light
    agree = np.isclose(shares[:, :3], shares[:, 3:], rtol=1e-2, atol=1e-9).all(axis=1)
    assert agree.mean() > 0.999, agree.mean()


def test_both_techniques_leave_the_same_paths_to_bdpt_alone():
    """In the glossy furnace, the ray bundles' longer paths (``glossy_first=False``) and BDPT's smooth class agree.

    Both hold the paths of three or more segments whose first reflection is by a Lambertian
    lobe (about 0.23 of the 0.44 of every longer path). The ray-bundle estimate is the mean of
    8 chains of 200 iterations; over 12 seeds one chain spread by 0.016, so the mean's
    standard deviation is about 0.006 and BDPT's (36 pixels x 64 samples) 0.0013: the bound
    0.05 is 8 of their combined deviations (normal tail below 1e-15). Splitting nothing (all
    to the smooth class) or everything (all specular, as a rule by material would) moves
    BDPT's figure by about 0.2.
    """
    kernel_scene = prepare_scene(glossy_furnace())[0]
    images = BDPTImages(kernel_scene, glossy_first_specular=True)
    images.add(5, np.full(36, 64, dtype=np.int64))
    longer = []
    for seed in range(8):
        chain = RayBundleIteration(kernel_scene, patches=600, lines=32, eye_spp=4, burn_in=8, seed=seed,
                                   glossy_first=False)
        chain.iterate(200)
        longer.append((chain.image - chain.emission.reshape(6, 6, 3) - chain.direct_part).mean())
    bdpt = images.image(SMOOTH).mean()
    assert 0.15 < bdpt < 0.3
    assert abs(np.mean(longer) - bdpt) < 0.05, (np.mean(longer), bdpt)


def mirror_furnace():
    """The 8 x 8 furnace (walls emit 1, 0.5-diffuse) with an ideal mirror of reflectance 0.8 in the middle of the view.

    The mirror faces the camera and emits nothing; the walls behind the camera are seen in it.
    """
    scene = furnace(width=8, height=8)
    b = Builder()
    b.cube(np.diag([1.0, -1.0, 1.0, 1.0]), 0, 0)
    b.rectangle(chain(scale(0.3, 0.3, 1.0), translate(0.38, -0.15, -0.6)), 1)
    return scene._replace(mesh=b.mesh(), materials=materials([diffuse((0.5, 0.5, 0.5)), conductor((0.8, 0.8, 0.8))]),
                          material_names=("wall", "mirror"), shape_names=("box", "mirror"))


def test_both_techniques_see_the_same_paths_through_a_mirror():
    """Where the eye sees a mirror, the ray bundles' classes of paths are BDPT's with the mirror counted out.

    At the pixels seen wholly through the mirror (every eye sample's ray reflected there, so
    its throughput is 0.8) the ray bundles' emission, first shot and longer paths
    (``through_mirrors``) and BDPT's emission, direct and smooth classes (``mirror_prefix``)
    estimate the same terms: about 0.81, 0.39 and 0.37 (the mirror's 0.8 of the walls' 1, 0.5
    and 0.5 less what the mirror's black back takes). Without either side's change those
    pixels' classes differ by their whole value (the ray bundles see a black mirror; BDPT's
    paths through it are all specular). The bounds are 8 standard deviations of the
    difference: one chain's spread over 12 seeds was 0.00045, 0.0038 and 0.013 (so the 8
    chains' mean has 0.00016, 0.0013 and 0.0047), BDPT's mean 0.00035, 0.0028 and 0.0029
    (8 batches); a normal tail below 1e-15 per class.
    """
    kernel_scene = prepare_scene(mirror_furnace())[0]
    images = BDPTImages(kernel_scene, mirror_prefix=True)
    images.add(7, np.full(64, 256, dtype=np.int64))
    found = []
    for seed in range(8):
        bundles = RayBundleIteration(kernel_scene, patches=600, lines=32, eye_spp=4, burn_in=8, seed=seed)
        bundles.iterate(200)
        through = np.all(bundles.eye.throughput.reshape(8, 8, 4, 3) == 0.8, axis=(2, 3))
        emission = bundles.emission.reshape(8, 8, 3)
        found.append([part[through].mean() for part in (emission, bundles.direct_part,
                                                         bundles.image - emission - bundles.direct_part)])
    assert through.mean() > 0.15
    bdpt = [images.image(kind)[through].mean() for kind in (EMISSION, DIRECT, SMOOTH)]
    assert bdpt[0] > 0.7 and bdpt[1] > 0.3 and bdpt[2] > 0.3, bdpt
    difference = np.abs(np.mean(found, axis=0) - bdpt)
    assert np.all(difference < (0.0031, 0.025, 0.044)), (np.mean(found, axis=0), bdpt)


def test_a_scene_without_mirrors_has_no_specular_class(diffuse_furnace):
    images = BDPTImages(diffuse_furnace)
    images.add(0, np.full(36, 2, dtype=np.int64))
    assert np.all(images.image(SPECULAR) == 0.0)
    assert np.all(images.image(SMOOTH) > 0.0)


def test_the_emission_class_is_the_emitter_seen_directly(diffuse_furnace):
    """In the furnace every camera ray meets an emitting wall (Le = 1): the one-segment class averages to 1.

    Its two strategies (the camera ray hits the wall, or a light sample is splatted) are
    MIS-weighted, so the value is random: over seeds 0-29 the image mean (36 pixels x 64
    samples) spread with a standard deviation of 0.00095. The bound 0.006 is 6.3 of them
    (a mean of 2304 samples: normal tail below 1e-9).
    """
    images = BDPTImages(diffuse_furnace)
    images.add(5, np.full(36, 64, dtype=np.int64))
    emission = images.image(EMISSION)
    assert abs(emission.mean() - 1.0) < 0.006, emission.mean()
    assert images.image(SMOOTH).mean() > 0.5  # the longer paths stay in the smooth class


def test_per_pixel_counts_continue_the_sample_indices(diffuse_furnace):
    """Samples 0..1 then 2..4 equal samples 0..4 at once; a pixel with count 0 gets nothing of its own."""
    once, twice = BDPTImages(diffuse_furnace), BDPTImages(diffuse_furnace)
    counts = np.array([5, 0] * 18, dtype=np.int64)
    once.add(7, counts)
    twice.add(7, np.minimum(counts, 2))
    twice.add(7, counts - np.minimum(counts, 2))
    np.testing.assert_allclose(once.camera, twice.camera, rtol=1e-12, atol=0)
    assert np.all(once.camera[SMOOTH].reshape(36, 3)[1::2] == 0.0)


def _renders(scene, weights, renders, rounds, **options):
    return [render_combined(scene, rounds=rounds, seed=k, weights=weights, **{**SMALL, **options})
            for k in range(renders)]


@pytest.mark.long
@pytest.mark.parametrize("scene_name", ["diffuse", "mixed"])
def test_prefix_weights_give_the_known_answer(scene_name, diffuse_furnace, mixed):
    """Le / (1 - albedo) = 2 in both enclosures; in the mixed one ray bundles alone are far too dark."""
    scene = diffuse_furnace if scene_name == "diffuse" else mixed
    renders = max(16, int(32 * long_scale()))
    # given costs make ray-bundle iterations cheap, so that they take a large share
    results = _renders(scene, "prefix", renders, rounds=4, cost_bdpt=1e-5, cost_iteration=3e-4)
    per_render = np.array([r.image.mean(axis=(0, 1)) for r in results])
    mean, se = per_render.mean(axis=0), per_render.std(axis=0, ddof=1) / math.sqrt(renders)
    share = np.mean([r.images["weight_raybundle"].mean() for r in results])
    limit = t_threshold(renders, 3) * se + RAY_BUNDLE_FLOOR * 2.0 * share
    assert np.all(np.abs(mean - 2.0) <= limit), (mean, se, share)
    if scene_name == "mixed":
        bundles = np.mean([r.images["raybundle"].mean() for r in results])
        assert bundles < 1.9  # the mirror paths are missing from the ray bundles
        assert share > 0.3  # the ray bundles take a large share: a lost specular class would show


def test_weighted_parts_add_up_and_weights_are_shares(mixed):
    for weights in ("prefix", "seed"):
        result = render_combined(mixed, rounds=2, weights=weights, **SMALL)
        images = result.images
        np.testing.assert_allclose(images["bdpt_weighted"] + images["raybundle_weighted"], images["combined"])
        for name in ("weight_bdpt", "weight_raybundle"):
            assert np.all((images[name] >= 0.0) & (images[name] <= 1.0 + 1e-12)), name
        assert np.all(np.isfinite(result.variance)) and np.all(result.variance >= 0)


def test_a_plan_without_ray_bundle_iterations_gives_them_seed_weight_zero(mixed):
    # the ray bundles still run their one iteration; with N_2 = 0 both sides' seed weights
    # give BDPT everything (this once overflowed into the fallback of equal shares)
    engine = CombinedRenderer(mixed, weights="seed", **SMALL)
    engine.plan().iterations_rate = 0.0
    with np.errstate(all="raise"):
        engine.run_rounds(1)
    images = engine.images()
    assert engine.bundle_iterations >= 1
    np.testing.assert_array_equal(images["weight_raybundle"], 0.0)
    np.testing.assert_allclose(images["weight_bdpt"], 1.0)


def test_seed_weights_with_no_ray_bundles_give_bdpt_everything(mixed):
    images = BDPTImages(mixed, seed_weighted=True)
    images.add(1, np.full(36, 2, dtype=np.int64), seed_counts=np.full(36, 2.0), bundle_count=0.0)
    np.testing.assert_allclose(images.image(SEED),
                               sum(images.image(kind) for kind in (SMOOTH, DIRECT, SPECULAR, EMISSION)), rtol=1e-12)
    np.testing.assert_allclose(images.seed_weight_image(), 1.0)
    # without the seed weights the classes are the same, sample for sample, and the seed class is not kept
    plain = BDPTImages(mixed)
    plain.add(1, np.full(36, 2, dtype=np.int64))
    for kind in (SMOOTH, DIRECT, SPECULAR, EMISSION):
        np.testing.assert_array_equal(plain.image(kind), images.image(kind))
    assert plain.camera.shape[0] == PREFIX_KINDS == SEED and np.all(plain.seed_weight == 0.0)


def test_without_the_emission_class_the_others_are_the_same_sample_for_sample(mixed):
    # the prefix weights take the emission seen directly from the ray bundles, so their BDPT
    # skips its strategies (and their shadow rays); what it renders must not change
    kept, skipped = BDPTImages(mixed), BDPTImages(mixed, keep_emission=False)
    for images in (kept, skipped):
        images.add(3, np.full(36, 2, dtype=np.int64))
    for kind in (SMOOTH, DIRECT, SPECULAR):
        np.testing.assert_array_equal(skipped.image(kind), kept.image(kind))
    assert np.all(skipped.image(EMISSION) == 0.0) and np.all(kept.image(EMISSION) > 0.0)
    assert skipped.rays < kept.rays


def test_guards_of_the_weights():
    variance = np.array([[np.nan, 0.0, 4.0, np.inf]])
    p = precisions(variance)
    assert p[0, 0] == 0.0 and p[0, 3] == 0.0 and p[0, 2] == 0.25
    assert np.isfinite(p[0, 1]) and p[0, 1] > 1e5
    own = bdpt_precision(np.array([1.0, 0.0, 1.0, 2.0]), np.array([0.0, 1.0, 1.0, 1.0]), 0.0, 1.0)
    assert own.tolist() == [0.0, 0.0, 1.0, 2.0]  # n a without splats
    w = prefix_weight(own, 3.0, np.array([0.0, 1.0, 0.0, 2.0]))
    assert w.tolist() == [1.0, 0.0, 1.0, 0.25]


def test_the_splats_precision_grows_with_the_mean_count_not_the_pixels():
    """Per-sample variance 1, of which 0.5 splats; 2.5 light paths per pixel: 0.5 / n + 0.5 / 2.5."""
    own = bdpt_precision(np.array([1.0, 4.0, 0.0]), np.array([1.0, 1.0, 1.0]), np.array([0.5, 0.5, 0.5]), 2.5)
    np.testing.assert_allclose(own, [1.0 / 0.7, 1.0 / 0.325, 0.0], rtol=1e-12)



def test_the_expected_variance_of_a_few_batch_means_gives_precisions_without_bias():
    """Eight batch means of variance 2, 200,000 times: the plain precision ``1 / s^2`` is 7/5 of
    the true one on average, the one of ``factor x s^2`` is the true one. The mean of 1 / s^2
    has a relative standard error of 0.18% here (its relative spread is 0.82 for 7 degrees
    of freedom); a 2% tolerance is 11 of them: false failure below 1e-20 (normal tail)."""
    rng = np.random.default_rng(8)
    means = rng.normal(0.0, math.sqrt(2.0), size=(200_000, 8))
    measured = means.var(axis=1, ddof=1)
    factor = expected_variance_factor(7)
    assert factor == 7 / 5
    assert np.mean(2.0 / measured) == pytest.approx(7 / 5, rel=0.02)
    assert np.mean(2.0 / (factor * measured)) == pytest.approx(1.0, rel=0.02)
    for dof in (2, 1, 0):
        with pytest.raises(ValueError, match="more than 2 degrees of freedom"):
            expected_variance_factor(dof)


_FRESH_CACHE_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[1])
import numpy as np
from renderer.kernels.combined import _seed_weight
scratch = (np.zeros((2, 1, 1)), np.zeros((1, 1)), np.zeros(2), np.zeros(1, dtype=np.int64), np.zeros((2, 1)))
print(_seed_weight(1.0, 3.0, 2.0, 1.0, scratch))
"""


def test_the_seed_weight_compiles_first_in_a_fresh_process(tmp_path):
    """The combined kernel (no reference counting) may be the first to compile the core's weights.

    The core's ``seed_path_weights`` once allocated its scratch arrays: it compiled when a test
    of the core had compiled it before, and failed for a user whose first render was
    ``--technique combined`` (either weighting: the kernel holds both). v_1 = 2 / 1 and
    v_2 = 1 / 3 give 6 / 7.
    """
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", _FRESH_CACHE_SCRIPT, str(Path(__file__).parents[2])], env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert float(out.stdout.strip().splitlines()[-1]) == pytest.approx(6.0 / 7.0, rel=1e-12)


def test_box_filter_is_the_neighbourhood_mean():
    image = np.arange(20.0).reshape(4, 5)
    out = box_filter(image, 1)
    assert out[1, 1] == pytest.approx(image[0:3, 0:3].mean())
    assert out[0, 0] == pytest.approx(np.pad(image, 1, mode="edge")[0:3, 0:3].mean())


def test_pooling_beside_a_firefly_stays_exact():
    """A variance 1e12 times its neighbours' must not eat their digits (a summed-area table did)."""
    image = np.full((64, 64), 1e-3)
    image[5, 5] = 1e9
    far = box_filter(image, 3)[40:, 40:]
    np.testing.assert_allclose(far, 1e-3, rtol=1e-12)
    assert np.all(leave_one_out_pool(image, 3)[40:, 40:] == pytest.approx(1e-3, rel=1e-12))


def test_the_render_loop_runs_it_and_the_film_holds_the_combined_image(mixed):
    """With given costs the allocation, and so the image, is reproducible."""
    costs = dict(cost_bdpt=1e-5, cost_iteration=1e-4)
    result = render(mixed, technique="combined", spp=2, progress=False, **SMALL, **costs)
    assert result.spp == 2 and result.image.shape == (6, 6, 3)
    direct = render_combined(mixed, rounds=2, **SMALL, **costs)
    np.testing.assert_allclose(result.image, direct.image, rtol=1e-12)
    np.testing.assert_allclose(result.variance, direct.variance, rtol=1e-9, atol=1e-15)


def test_bad_options_are_refused(mixed):
    with pytest.raises(ValueError, match="weights"):
        CombinedRenderer(mixed, weights="maximum")
    with pytest.raises(ValueError, match="pilot_spp"):
        CombinedRenderer(mixed, pilot_spp=1)
    with pytest.raises(ValueError, match="unknown options"):
        render(mixed, technique="combined", spp=1, progress=False, colour="red")
    with pytest.raises(ValueError, match="cost_bdpt"):
        CombinedRenderer(mixed, cost_bdpt=-1.0)
    with pytest.raises(ValueError, match="exactly one"):
        render_combined(mixed)
    for chains in (0, 4, True):
        with pytest.raises(ValueError, match="chains"):
            CombinedRenderer(mixed, chains=chains)
    with pytest.raises(ValueError, match="glossy_first"):
        CombinedRenderer(mixed, glossy_first="both")
    with pytest.raises(ValueError, match="prefix"):
        CombinedRenderer(mixed, glossy_first="bdpt", weights="seed")
    for name, radius in (("pool_specular", -1), ("pool_bdpt", 1.5), ("pool_bundles", True)):
        with pytest.raises(ValueError, match=name):
            CombinedRenderer(mixed, **{name: radius})


def test_a_sparse_pilot_gives_the_variance_of_full_images():
    """Splats of images that sample a quarter of the pixels carry four times a full image's variance.

    Known answer: camera part of variance 1, splats of full-image variance 1 (4 in the sparse
    images), so a full image has 2 per sample. 50 independent pixels give a t-statistic
    (49 degrees of freedom) against 2; the threshold is at a false-failure probability of 1e-6.
    Taken whole, the sparse images' variance would be 5.
    """
    rng = np.random.default_rng(3)
    camera = rng.normal(0.0, 1.0, (4000, 50))
    splats = rng.normal(0.0, 2.0, (4000, 50))
    values = one_sample_variance(camera + splats, splats, 0.25)
    t = (values.mean() - 2.0) / (values.std(ddof=1) / math.sqrt(values.size))
    assert abs(t) < stats.t.isf(0.5e-6, values.size - 1), (values.mean(), t)
    full = one_sample_variance(camera + splats, splats, 1.0)
    np.testing.assert_array_equal(full, (camera + splats).var(axis=0, ddof=1))  # a full image as it is


def test_the_bdpt_blocks_hold_equal_shares_of_the_samples():
    counts = np.random.default_rng(5).integers(0, 40, 1000) * (np.arange(1000) > 600)
    bounds = sample_blocks(counts, 8)
    assert bounds[0] == 0 and bounds[-1] == 1000 and np.all(np.diff(bounds) >= 0)
    shares = np.array([counts[bounds[b]:bounds[b + 1]].sum() for b in range(8)])
    assert shares.sum() == counts.sum() and shares.max() <= counts.sum() / 8 + counts.max()
    np.testing.assert_array_equal(sample_blocks(np.zeros(16, dtype=np.int64), 8), np.arange(0, 17, 2))


def count_aware_objective(pilot, plan):
    """(C.2) as the prefix weights have it, for ``plan``'s counts: BDPT's precisions of :func:`bdpt_precision`
    (C.1a); the smooth class weighed against the iterations (the squared bias their floor), the direct class
    against the first shot at the eye, which no iteration changes."""
    rate, iterations = plan.bdpt_rate, plan.iterations_rate
    mean_count = float(rate.mean())
    own = bdpt_precision(rate, plan.precision_bdpt, pilot.var_smooth_splats, mean_count)
    b, f = plan.precision_bundles, pilot.var_bias
    total = own + iterations * b / (1.0 + f * b * iterations)
    shared = np.where((plan.precision_bdpt > 0) | (b > 0), 1.0 / total, 0.0)
    direct = bdpt_precision(rate, precisions(pilot.var_direct), pilot.var_direct_splats, mean_count)
    first_shot = first_shot_precision(pilot)
    setup = np.where((direct > 0) | (first_shot > 0), 1.0 / (direct + first_shot), 0.0)
    exclusive = np.where(pilot.var_specular > 0, pilot.var_specular / np.where(rate > 0, rate, 1.0), 0.0)
    return float(np.sum((shared + setup + exclusive) / (pilot.mean.mean(axis=2) ** 2 + RELMSE_EPSILON)))


def test_the_plan_minimises_the_count_aware_objective(mixed):
    """The solver's objective is (C.1a)'s, splats falling with the mean count; a splat-blind plan does worse under it."""
    engine = CombinedRenderer(mixed, **SMALL, cost_bdpt=1e-5, cost_iteration=1e-4)
    pilot = engine.run_pilot()
    # splats: most of the variance of either class
    pilot.var_smooth_splats = 0.9 * np.where(np.isfinite(pilot.var_smooth), pilot.var_smooth, 0.0)
    pilot.var_direct_splats = 0.9 * np.where(np.isfinite(pilot.var_direct), pilot.var_direct, 0.0)
    # a ray-bundle floor, so that BDPT shares the smooth class (this furnace's chain has almost no error),
    # and a first shot as noisy as one BDPT sample, so that BDPT shares the direct class too (this
    # furnace's first shot is exact, and its weight would leave BDPT's direct class, splats and all, nothing)
    pilot.var_bias = np.full_like(pilot.var_bias, 0.02)
    pilot.var_first_shot = pilot.var_direct.copy()
    aware = engine.plan()
    assert aware.predicted_variance == pytest.approx(count_aware_objective(pilot, aware), rel=1e-9)
    splats = pilot.var_smooth_splats, pilot.var_direct_splats
    pilot.var_smooth_splats, pilot.var_direct_splats = (np.zeros_like(part) for part in splats)
    blind = engine.plan()
    pilot.var_smooth_splats, pilot.var_direct_splats = splats
    assert count_aware_objective(pilot, blind) > aware.predicted_variance * (1 + 1e-5)  # deterministic: given costs


def test_the_pilot_caps_grow_with_a_budget_beyond_thirty_seconds(mixed):
    assert CombinedRenderer(mixed).pilot_caps() == (8, 64)
    assert CombinedRenderer(mixed, budget=15).pilot_caps() == (8, 64)
    assert CombinedRenderer(mixed, budget=30).pilot_caps() == (8, 64)
    assert CombinedRenderer(mixed, budget=120).pilot_caps() == (32, 256)
    assert CombinedRenderer(mixed, budget=45, pilot_spp=4, pilot_iterations=16).pilot_caps() == (6, 24)


def test_the_specular_variance_is_pooled_over_its_own_radius(mixed):
    """var(S + D) - var(S) over ``pool_specular`` pixels, the smooth class's variance over ``pool_bdpt``."""
    engine = CombinedRenderer(mixed, pilot_stride=1, **{**SMALL, "pool_bdpt": 0}, pool_specular=2)
    pilot = engine.run_pilot()
    smooth = (pilot.smooth_batches + pilot.direct_batches).mean(axis=3).var(axis=0, ddof=1)
    both = (pilot.smooth_batches + pilot.direct_batches + pilot.specular_batches).mean(axis=3).var(axis=0, ddof=1)
    assert np.allclose(pilot.var_bdpt, smooth)  # radius 0: each pixel its own
    assert np.allclose(pilot.var_specular, np.maximum(box_filter(both, 2) - box_filter(smooth, 2), 0.0))
    assert np.any(pilot.var_specular > 0) and not np.allclose(pilot.var_specular, np.maximum(both - smooth, 0.0))


def test_the_first_shot_at_the_eye_is_refined_where_the_time_left_pays_for_it(mixed):
    """With a budget the chain starts with ``first_shot_start`` pairs; the plan refines the pixels where that pays.

    When a second of the main run is worth nothing every pixel whose first shot has noise to
    lose is refined (here all); when no time is left, none. Without a budget, or with the seed
    weights, every pixel has ``first_shot_eye`` pairs from the start.
    """
    options = dict(SMALL, eye_spp=2, first_shot_eye=16, first_shot_start=4, first_shot_most=16, cost_bdpt=1e-5,
                   cost_iteration=1e-4)
    for free_time in (True, False):
        engine = CombinedRenderer(mixed, budget=0.5, **options)
        pilot = engine.run_pilot()
        assert np.all(engine.bundles.first_shot_pairs == 2)  # 4 pairs per pixel, over 2 eye samples
        assert np.all(pilot.var_first_shot_light > 0)
        before = pilot.var_first_shot.copy()
        if free_time:
            engine._objective = lambda rounds: 1.0  # a flat objective: a second buys nothing
            engine.budget = 100.0  # and time left however long the pilot took on a loaded machine
        else:
            engine.budget = 1e-9  # no time left
        planned = engine.plan().first_shot_pairs
        refined = planned > 4
        np.testing.assert_array_equal(engine.bundles.first_shot_pairs.reshape(refined.shape), planned // 2)
        np.testing.assert_array_equal(planned, np.where(refined, 16, 4))
        assert refined.all() if free_time else not refined.any()
        # a refined pixel's variance is predicted from what was measured before (its light part at 4 / 16)
        np.testing.assert_array_less(pilot.var_first_shot[refined], before[refined])
        np.testing.assert_array_equal(pilot.var_first_shot[~refined], before[~refined])
    # levels of 4 times the pairs, up to first_shot_most: 4, 16, 64
    engine = CombinedRenderer(mixed, budget=0.5, **{**options, "first_shot_most": 64})
    engine.run_pilot()
    engine._objective, engine.budget = (lambda rounds: 1.0), 100.0
    np.testing.assert_array_equal(engine.plan().first_shot_pairs, 64)
    assert np.all(engine.bundles.first_shot_pairs == 32)
    for extra in (dict(), dict(budget=0.5, weights="seed")):
        engine = CombinedRenderer(mixed, **{**options, **extra})
        engine.run_pilot()
        assert np.all(engine.bundles.first_shot_pairs == 8) and engine.plan().first_shot_pairs is None


def test_the_bdpt_pilot_stops_at_two_batches_where_the_plan_would_give_bdpt_nothing(diffuse_furnace):
    """With BDPT far dearer than an iteration the plan gives it nothing: two batches, all measuring, none
    reused. With BDPT cheap, or with a BDPT sample every pixel must have, the pilot takes its four."""
    options = dict(SMALL, budget=30.0)
    for cost_bdpt, min_spp, batches, reused in ((1.0, 0, 2, 0), (1e-9, 0, 2, 2), (1.0, 1, 2, 2)):
        engine = CombinedRenderer(diffuse_furnace, cost_bdpt=cost_bdpt, cost_iteration=1e-6, min_spp=min_spp,
                                  **options)
        pilot = engine.run_pilot()
        assert (pilot.smooth_batches.shape[0], pilot.reused_samples) == (batches, reused)


def test_the_main_runs_chains_branch_from_the_pilots_one(diffuse_furnace):
    engine = CombinedRenderer(diffuse_furnace, chains=2, **SMALL)
    engine.run_pilot()
    assert engine.bundles.chains == 2


@pytest.mark.parametrize("chains", [1, 3])
def test_the_pilots_batch_means_are_whole_turns_of_the_main_runs_chains(diffuse_furnace, chains):
    """The chain branches before the pilot's iterations, so its batch means measure the main run's chains."""
    engine = CombinedRenderer(diffuse_furnace, chains=chains, **SMALL)
    steps = []
    branch = RayBundleIteration.branch

    def recording_branch(chain, n):
        steps.append(chain.steps)
        branch(chain, n)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(RayBundleIteration, "branch", recording_branch)
        engine.run_pilot()
    chain = engine.bundles
    assert chain.chains == chains and chain.batches.batch % chains == 0
    assert steps == ([] if chains == 1 else [chain._burn_in_steps])  # right after the one chain's burn-in


def test_bias_gate_holds_its_false_alarms_when_the_channels_share_their_noise():
    # Rendering noise is mostly the same in the three channels. The gate tests their mean, so
    # it stays at its 0.001 per pixel: 16,384 pixels hold about 650 clumps of 25 (5 x 5 pools),
    # so 2% flagged needs about 13 of them; even at twice the nominal rate (Poisson(1.3)) that
    # has probability below 1e-8. The earlier chi-square on the channels as if independent
    # flagged 2.7-3.1% on seeds 0-4 of this set-up (about 2% per pool, P(|z| > 2.33)).
    kernel_scene = prepare_scene(furnace(albedo=0.5, width=128, height=128))[0]
    engine = CombinedRenderer(kernel_scene, **SMALL)
    rng = np.random.default_rng(17)
    truth = np.ones((128, 128, 3))
    batches = truth + 0.2 * rng.standard_normal((8, 128, 128, 1)) * np.ones(3)
    flagged = engine._bundle_bias_squared(truth, batches, engine._pilot_mask(), np.full((128, 128), 1e-6), 8) > 0
    assert flagged.mean() < 0.02, flagged.mean()


def test_bias_estimate_is_gated_where_the_difference_is_noise_and_kept_where_it_is_not():
    # _bundle_bias_squared compares the ray bundles' pilot image with BDPT's pilot batches,
    # pooled; without bias the t-test gate (false alarm 0.001 per pixel) must zero it,
    # with a bias far above the pooled noise it must keep it everywhere at about its square.
    # Pooled neighbourhoods (5 x 5 pixels) overlap, so the flags come in clumps of about 25
    # pixels: 4096 pixels hold about 160 independent clumps, and 10% flagged needs 16 of them,
    # Binomial(160, 0.001) >= 16, probability below 1e-20. In the biased case each pooled
    # difference is 0.3 against a standard error of about 0.024, 12 of them, where the t-test
    # asks for about 3.4.
    kernel_scene = prepare_scene(furnace(albedo=0.5, width=64, height=64))[0]
    engine = CombinedRenderer(kernel_scene, **SMALL)
    rng = np.random.default_rng(17)
    truth = np.ones((64, 64, 3))
    batches = truth + 0.2 * rng.standard_normal((8, 64, 64, 3))
    mask = engine._pilot_mask()
    variance = np.full((64, 64), 1e-6)
    unbiased = engine._bundle_bias_squared(truth, batches, mask, variance, 8)
    assert (unbiased > 0).mean() < 0.1, (unbiased > 0).mean()
    biased = engine._bundle_bias_squared(1.3 * truth, batches, mask, variance, 8)
    # every pixel but the last corner, whose pool holds a single pilot pixel: 7 degrees of
    # freedom there ask for 5.4 standard errors, and 0.3 is 4.2 of them
    assert np.all(np.delete(biased.ravel(), -1) > 0) and biased[-1, -1] == 0
    assert abs(biased.mean() - 0.09) < 0.01, biased.mean()


def test_a_bounded_path_length_is_kept_by_both_parts():
    # max_depth 2 in the enclosure: LE (1 + ALBEDO); the unbounded LE / (1 - ALBEDO) is 4-17% more
    scene = enclosure()._replace(max_depth=2)
    scene = scene._replace(camera=scene.camera._replace(width=64, height=64, fov_x=math.radians(120.0)))
    result = render(scene, technique="combined", spp=8, seed=1, progress=False, patches=48)
    expected = LE * (1.0 + ALBEDO)
    mean = result.image.mean(axis=(0, 1))
    stderr = np.sqrt(result.variance.sum(axis=(0, 1))) / (64 * 64)
    # the 2% tolerance is over 5 standard errors of the image mean (a false failure below 1e-6)
    assert np.all(stderr < 0.004 * expected), stderr / expected
    np.testing.assert_allclose(mean, expected, rtol=0.02)
