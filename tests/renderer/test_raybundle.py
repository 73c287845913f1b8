"""Ray-bundle stochastic iteration: per-line power conservation, the known-answer enclosure,
reproducibility and thread-count independence."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from scipy import stats

from renderer.bench.raybundle import downsampled
from renderer.kernels import firstshot
from renderer.kernels.bvh import any_hit, new_stack
from renderer.kernels.data import prepare_scene
from renderer.kernels.geometry import surface_point
from renderer.kernels.materials import twosided_of
from renderer.kernels.raybundle import (
    accumulate_frame,
    bundle_gather,
    bundle_reflect,
    bundle_transfer,
    new_transfer_scratch,
    radical_inverse_2,
    sobol_2,
    transfer_line,
)
from renderer.kernels.rng import sample_key, uniform
from renderer.patches import subdivide
from renderer.raybundle import (GATHERS, BatchMeans, RayBundleIteration, bundle_data, eye_samples, iteration_direction,
                                patch_light_samples, refine_first_shot)
from renderer.scene.builtin import load_builtin, reference
from renderer.scene.model import ROUGH_CONDUCTOR
from tests.renderer.handmade import blend, diffuse, materials, rough
from tests.renderer.raybundle_scenes import ALBEDO, LE, box_quads, enclosure, one_thread, scene_of_quads  # noqa: F401 (fixture)

def test_transfer_line_conserves_power_on_any_list_of_hits():
    rng = np.random.default_rng(3)
    for n_hits in (0, 1, 2, 5, 9):
        n_patches = 7
        state = rng.random((n_patches, 2, 3))
        flux = np.zeros_like(state)
        hit_patch = rng.integers(0, n_patches, n_hits)
        hit_side = rng.integers(0, 2, n_hits)
        weight = 0.37
        escaped = transfer_line(n_hits, hit_patch, hit_side, state, flux, weight)
        # every hit sends its state both ways along the line: from the side facing +d
        # forwards and from the other side backwards; all of it lands or escapes
        sent = weight * sum(state[p, s].sum() + state[p, 1 - s].sum() for p, s in zip(hit_patch, hit_side))
        assert flux.sum() + escaped == pytest.approx(sent, rel=1e-12)


def test_transfer_line_couples_the_facing_sides():
    state = np.zeros((2, 2, 3))
    state[0, 0] = (1.0, 2.0, 3.0)  # front of patch 0 faces +d
    state[1, 1] = (5.0, 6.0, 7.0)  # back of patch 1 faces -d (its front faces +d too)
    flux = np.zeros_like(state)
    escaped = transfer_line(2, np.array([0, 1]), np.array([0, 0]), state, flux, 2.0)
    np.testing.assert_allclose(flux[1, 1], [2.0, 4.0, 6.0])
    np.testing.assert_allclose(flux[0, 0], [10.0, 12.0, 14.0])
    assert flux[0, 1].sum() == flux[1, 0].sum() == 0.0
    assert escaped == 0.0  # patch 0's back and patch 1's front are dark


def test_every_line_conserves_power_in_a_closed_scene():
    # a closed room with a box inside: lines cross 2 or 4 surfaces, the box's inside is the
    # back of one-sided faces; nothing may escape, and the received power is what was sent
    scene = scene_of_quads([box_quads(1.0, inward=True), box_quads(0.4, inward=False)], [True, False])
    kernel_scene, _ = prepare_scene(scene)
    engine = RayBundleIteration(kernel_scene, patches=600, lines=64, eye_spp=1, burn_in=0)
    rng = np.random.default_rng(5)
    engine.state[:, 0] = rng.random((engine.patches.n_patches, 3))  # one-sided: backs stay dark
    engine.state[:, 1] = 0.0
    scratch = new_transfer_scratch(engine.patches.n_patches, engine.state.shape[2])
    for iteration in range(5):
        d, sx, sy = iteration_direction(7, iteration)
        flux = np.full_like(engine.state, np.nan)  # every entry must be written
        cast, escaped = bundle_transfer(kernel_scene.bvh, engine.bundle, d, engine.lines, sx, sy, engine.state,
                                        scratch, flux)
        assert cast > 0
        assert escaped == 0.0
        # the box's inner (back) sides receive from each other's dark backs only
        box = engine.patches.tri_patch_offset[12]
        assert flux[box:, 1].sum() == 0.0
        received = flux.sum()
        # the chunks' accumulators are left zero for the next transfer
        assert not scratch.flux.any() and not scratch.marked.any() and not scratch.n_touched.any()
        # power sent into lines: per patch, state * (lines through it) * spacing^2; count the
        # lines through each front side by transferring a unit state instead
        unit = np.zeros_like(engine.state)
        unit[:, 0] = 1.0
        counted = np.zeros_like(flux)
        bundle_transfer(kernel_scene.bvh, engine.bundle, d, engine.lines, sx, sy, unit, scratch, counted)
        spacing2 = (2.0 * engine.bundle.radius / engine.lines) ** 2
        # a unit front state reaches exactly the sides facing a front: in this scene every
        # front faces a front, so the partner's count equals the sender's
        sent = (engine.state[:, 0, :] * counted[:, 0, :]).sum()
        assert received == pytest.approx(sent, rel=1e-12)
        assert counted.sum() / spacing2 == pytest.approx(round(counted.sum() / spacing2), abs=1e-6)


def test_reflection_of_a_uniform_field_scales_with_the_projected_area():
    kernel_scene, _ = prepare_scene(enclosure())
    engine = RayBundleIteration(kernel_scene, patches=1200, lines=128, eye_spp=1, burn_in=0, first_shot=False)
    expected = LE / (1.0 - ALBEDO)
    engine.state[:, 0] = expected
    d, sx, sy = iteration_direction(11, 0)
    flux = np.zeros_like(engine.state)
    bundle_transfer(kernel_scene.bvh, engine.bundle, d, engine.lines, sx, sy, engine.state,
                    new_transfer_scratch(engine.patches.n_patches, engine.state.shape[2]), flux)
    next_state = np.zeros_like(engine.state)
    bundle_reflect(kernel_scene, engine.bundle, engine.source, flux, d, iteration_direction(11, 1)[0], next_state, 0)
    # diffuse: L_out = Le + 2 albedo flux / area. Summed over the patches, the lines' two ends
    # see twice the box's projected area 4 |d|_1 out of its area 24, so the area-weighted
    # mean is Le + albedo L (2/3) |d|_1 (= Le + albedo L = L on average over directions);
    # the grid measures the projected area to about (perimeter x spacing) / area ~ 1%
    area = engine.patches.patch_area[:, None]
    mean = (next_state[:, 0] * area).sum(axis=0) / area.sum()
    np.testing.assert_allclose(mean, LE + ALBEDO * expected * (2.0 / 3.0) * np.abs(d).sum(), rtol=0.01)
    assert np.all(next_state[:, 1] == 0.0)


def _batch_means(engine, batch, n_batches):
    """The image's channel means over each of ``n_batches`` batches of ``batch`` iterations, [n_batches, 3]."""
    means = []
    for _ in range(n_batches):
        before = engine.total.mean(axis=(0, 1))
        engine.iterate(batch)
        means.append((engine.total.mean(axis=(0, 1)) - before) / batch)
    return np.array(means)


def test_enclosure_converges_to_the_known_answer_without_first_shot(one_thread):
    scene = enclosure()
    scene = scene._replace(camera=scene.camera._replace(width=8, height=8, fov_x=math.radians(120.0)))
    kernel_scene, _ = prepare_scene(scene)
    engine = RayBundleIteration(kernel_scene, patches=12, lines=16, eye_spp=1, burn_in=48, first_shot=False, seed=1)
    n_batches = 80
    means = _batch_means(engine, 200, n_batches)
    expected = LE / (1.0 - ALBEDO)
    stderr = means.std(axis=0, ddof=1) / math.sqrt(n_batches)
    # Batches of 200 iterations are long against the chain's memory (ALBEDO^k), so their
    # means are nearly independent. The standard error must be below 0.1% for the 0.5%
    # tolerance to be over 5 standard errors: a correct iteration then fails with
    # probability below 1e-6. The burn-in leaves a bias of ALBEDO^48 / (1 - ALBEDO) < 1e-18.
    assert np.all(stderr < 0.001 * expected)
    np.testing.assert_allclose(engine.image.mean(axis=(0, 1)), expected, rtol=0.005)
    assert np.isfinite(engine.image).all()


def _small_enclosure():
    scene = enclosure()
    return prepare_scene(scene._replace(camera=scene.camera._replace(width=8, height=8, fov_x=math.radians(120.0))))[0]


@pytest.mark.parametrize("gather", ["ray", "ray-flat", "patch"])
def test_enclosure_with_first_shot_converges_to_the_known_answer(one_thread, gather):
    # The first shot is fixed for a whole run, so batches of one run share its error: the
    # replicates are independent runs (own seed, own first shot), whose means are iid.
    kernel_scene = _small_enclosure()
    means = []
    for seed in range(20):
        engine = RayBundleIteration(kernel_scene, patches=12, lines=16, eye_spp=1, burn_in=32, first_shot_eye=64,
                                    first_shot_patch=64, gather=gather, seed=seed)
        engine.iterate(300)
        means.append(engine.image.mean(axis=(0, 1)))
    means = np.array(means)
    expected = LE / (1.0 - ALBEDO)
    stderr = means.std(axis=0, ddof=1) / math.sqrt(len(means))
    # The standard error must be below 0.1% for the 0.5% tolerance to be over 5 standard
    # errors: a correct first shot then fails with probability below 1e-6 per gather (measured:
    # 0.03% to 0.08%). The burn-in leaves a bias of ALBEDO^32 / (1 - ALBEDO) < 1e-12.
    assert np.all(stderr < 0.001 * expected)
    np.testing.assert_allclose(means.mean(axis=0), expected, rtol=0.005)


def _wall_means(engine, state):
    """Area-weighted mean of ``state[:, 0]`` over each of the room's six walls (two triangles each)."""
    area = engine.patches.patch_area
    walls = engine.patches.patch_triangle[:] // 2
    return np.array([(state[walls == w, 0] * area[walls == w, None]).sum(axis=0) / area[walls == w].sum()
                     for w in range(6)])


@pytest.mark.parametrize("glossy", [False, True])
def test_first_shot_source_has_the_expectation_of_the_plain_first_bounce(one_thread, glossy):
    # A room lit by a small emitting box: what the first shot makes the iteration's source
    # (the direct light reflected by each patch towards a fixed direction) must have the
    # expectation of the plain iteration's first bounce, Le transferred along a random
    # direction and reflected towards it. Diffuse walls take the cached sums, GGX walls
    # (alpha 0.3) evaluate their BSDF per stored sample.
    # Beyond the source both run the same transport, so their images share their expectation
    # on the patches; at the eye the first shot replaces the Gouraud-interpolated direct light
    # by the exact one at each hit (sharper shadows: docs/raybundle.md).
    scene = scene_of_quads([box_quads(1.0, inward=True), box_quads(0.15, inward=False)], [False, True])
    if glossy:
        scene = scene._replace(materials=scene.materials._replace(kind=np.array([ROUGH_CONDUCTOR], np.int32),
                                                                  alpha=np.array([0.3])))
    kernel_scene, _ = prepare_scene(scene)
    d_out = np.array([0.48, -0.6, 0.64])
    plain = RayBundleIteration(kernel_scene, patches=300, lines=48, eye_spp=1, burn_in=0, first_shot=False)
    emission = plain.state.copy()
    bounces = []
    for iteration in range(1000):
        d, sx, sy = iteration_direction(21, iteration)
        flux = np.zeros_like(emission)
        bundle_transfer(kernel_scene.bvh, plain.bundle, d, plain.lines, sx, sy, emission, plain.scratch, flux)
        reflected = np.zeros_like(emission)
        bundle_reflect(kernel_scene, plain.bundle, plain.source, flux, d, d_out, reflected, 0)
        bounces.append(_wall_means(plain, reflected - emission))
    sources = []
    for seed in range(120):
        first = RayBundleIteration(kernel_scene, patches=plain.patches, lines=2, eye_spp=1, burn_in=0,
                                   first_shot_patch=4, seed=seed)
        source = np.zeros_like(first.state)
        bundle_reflect(kernel_scene, first.bundle, first.source, np.zeros_like(first.state), d_out, d_out, source, 0)
        sources.append(_wall_means(first, source))
    bounces, sources = np.array(bounces), np.array(sources)
    difference = bounces.mean(axis=0) - sources.mean(axis=0)
    stderr = np.sqrt(bounces.var(axis=0, ddof=1) / len(bounces) + sources.var(axis=0, ddof=1) / len(sources))
    # 18 z-scores (6 walls x RGB) of iid means; |z| < 5.5 for all of them fails a correct
    # first shot with probability below 18 * 3.8e-8 < 1e-6 (Sidak, normal approximation)
    assert np.all(stderr > 0.0)
    assert np.all(np.abs(difference / stderr) < 5.5), difference / stderr
    # the check can fail: the walls' direct light is over 10 standard errors above zero (measured:
    # at least 24 diffuse, 12 GGX), so an error of half of it (a lost factor 2, a lost lobe) shows
    assert np.all(sources.mean(axis=0) > 10.0 * stderr)


def test_accumulated_frame_adds_the_emission_and_zeroes_non_finite_pixels():
    # what iterate adds per iteration: frame + emission into the average and the batch; a
    # pixel with any NaN or Inf channel is counted and added as zero, whole
    rng = np.random.default_rng(2)
    frame, emission = rng.random((5, 3)), rng.random((5, 3))
    frame[1, 2], frame[3, 0] = np.nan, np.inf
    expected = frame + emission
    expected[[1, 3]] = 0.0
    total, current = np.ones((5, 3)), np.zeros((5, 3))
    assert accumulate_frame(frame, emission, total, current) == 2
    np.testing.assert_array_equal(frame, expected)
    np.testing.assert_array_equal(total, 1.0 + expected)
    np.testing.assert_array_equal(current, expected)


def test_first_shot_of_diffuse_patches_is_cached_and_equals_the_sum_over_its_samples():
    # diffuse patches send their first shot from sums made once (it does not depend on the
    # viewer beyond its side); the cache must be filled, on both sides of a two-sided
    # material, and give what the per-sample sum gives towards any direction
    scene = scene_of_quads([box_quads(1.0, inward=True), box_quads(0.15, inward=False)], [True, True])
    kernel_scene, _ = prepare_scene(scene)
    engine = RayBundleIteration(kernel_scene, patches=300, lines=2, eye_spp=1, burn_in=0, first_shot_patch=4)
    assert np.all(engine.source.lambertian == 1)
    per_sample = engine.source._replace(lambertian=np.zeros_like(engine.source.lambertian))
    flux = np.random.default_rng(4).random(engine.state.shape)
    for seed in range(4):
        d_in, d_out = iteration_direction(seed, 0)[0], iteration_direction(seed, 1)[0]
        cached, summed = np.zeros_like(engine.state), np.zeros_like(engine.state)
        bundle_reflect(kernel_scene, engine.bundle, engine.source, flux, d_in, d_out, cached, 0)
        bundle_reflect(kernel_scene, engine.bundle, per_sample, flux, d_in, d_out, summed, 0)
        assert summed[:, :, :3].max() > 0.0
        np.testing.assert_allclose(cached, summed, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("gather, default_per_iteration", [("ray", 1), ("ray-flat", 1), ("patch", 4)])
def test_rotating_eye_blocks_cover_every_eye_sample_once_per_rotation(gather, default_per_iteration):
    # iteration n gathers block n mod m of each pixel's samples; over m iterations with the
    # same state and densities the mean is the gather of all eye_spp samples; the engine's
    # default takes 1 of 16 per iteration with the ray gather, 4 with the patch gather
    kernel_scene, _ = prepare_scene(enclosure())
    engine = RayBundleIteration(kernel_scene, patches=300, lines=16, eye_spp=16, burn_in=2, gather=gather, seed=3)
    assert engine.eye_per_iteration == default_per_iteration
    engine.iterate(1)
    rng = np.random.default_rng(8)
    state, density = rng.random(engine.state.shape), rng.random(engine.density.shape)
    n_pixels = engine.width * engine.height

    def gathered(first, count):
        image = np.empty((n_pixels, 3))
        bundle_gather(kernel_scene, engine.bundle, engine.eye, 16, first, count, state, density, engine.direction,
                      GATHERS[gather], True, image)
        return image

    blocks = [gathered(first, 4) for first in range(0, 16, 4)]
    np.testing.assert_allclose(np.mean(blocks, axis=0), gathered(0, 16), rtol=1e-12)
    assert not np.allclose(blocks[0], blocks[1])  # the blocks see other points of the pixels


def test_orthogonal_chains_take_uniform_independent_axes_of_random_frames():
    # The steps of one turn of three chains take the three axes of one frame: orthonormal.
    # Over 20,000 frames, each axis alone must be uniform on the sphere: its mean is 0 and its
    # second moments are I / 3. With 20,000 iid unit vectors each mean component has standard
    # deviation sqrt(1/3 / 20000) = 0.0041 and each second moment about sqrt(4/45 / 20000) =
    # 0.0021 (at most); a chain's consecutive directions are independent, so their mean dot
    # product has standard deviation 0.0041. The 39 checks at 5.7 standard deviations fail a
    # correct generator with probability below 39 * 1.2e-8 < 1e-6.
    n = 20_000
    axes = np.array([[iteration_direction(5, 3 * k + c, 3)[0] for c in range(3)] for k in range(n)])
    gram = np.einsum("kai,kbi->kab", axes, axes)
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(3), gram.shape), atol=1e-12)
    for c in range(3):
        mean = axes[:, c].mean(axis=0)
        second = np.einsum("ki,kj->ij", axes[:, c], axes[:, c]) / n
        assert np.all(np.abs(mean) < 5.7 * math.sqrt(1.0 / 3.0 / n)), mean
        assert np.all(np.abs(second - np.eye(3) / 3.0) < 5.7 * math.sqrt(4.0 / 45.0 / n)), second
        consecutive = np.einsum("ki,ki->k", axes[:-1, c], axes[1:, c]).mean()
        assert abs(consecutive) < 5.7 * math.sqrt(1.0 / 3.0 / n), consecutive
    # one chain takes the frames' first axes; the grid shift belongs to the step, not the frame
    np.testing.assert_array_equal(iteration_direction(5, 7)[0], iteration_direction(5, 21, 3)[0])
    assert len({iteration_direction(5, 21 + c, 3)[1] for c in range(3)}) == 3


def _glossy_room():
    scene = scene_of_quads([box_quads(1.0, inward=True), box_quads(0.15, inward=False)], [False, True], size=12)
    scene = scene._replace(materials=scene.materials._replace(kind=np.array([ROUGH_CONDUCTOR], np.int32),
                                                              alpha=np.array([0.3])))
    return prepare_scene(scene)[0]


def _branched_pair(kernel_scene, seed, steps):
    """Two equal one-chain iterations after ``steps`` steps; the second branched into three chains."""
    pair = [RayBundleIteration(kernel_scene, patches=300, lines=24, eye_spp=1, chains=1, burn_in=4, seed=seed)
            for _ in range(2)]
    for engine in pair:
        for _ in range(steps):
            engine.step()
    pair[1].branch(3)
    return pair


def test_a_branched_chain_goes_on_from_the_single_chain(one_thread):
    kernel_scene = _glossy_room()
    single, branched = _branched_pair(kernel_scene, 3, 7)
    used = [iteration_direction(3, k)[0] for k in range(12)]  # the single chain's frames 0 .. 11
    # chain 0 takes the single chain's next step as it was; the new chains the frame's other axes
    turn = np.array(branched.directions)
    np.testing.assert_allclose(turn @ turn.T, np.eye(3), atol=1e-12)
    np.testing.assert_array_equal(turn[0], used[7])
    assert np.array_equal(single.step(), branched.step())
    branched.step(), branched.step()
    later = np.array(branched.directions)  # the next turn's frame: one no step used before
    assert min(np.abs(later @ np.array(used).T).max(axis=1)) < 1.0 - 1e-9
    assert branched.chains == 3 and branched.steps == single.steps + 2
    with pytest.raises(ValueError, match="branch"):
        branched.branch(2)
    with pytest.raises(ValueError, match="branch"):
        RayBundleIteration(kernel_scene, patches=300, lines=4, eye_spp=1, chains=1, burn_in=0).branch(4)


def test_iterations_advanced_without_an_image_leave_the_chain_where_steps_leave_it(one_thread):
    kernel_scene = _glossy_room()
    stepped, advanced = _branched_pair(kernel_scene, 5, 3)[1], _branched_pair(kernel_scene, 5, 3)[1]
    for _ in range(4):
        stepped.step()
    advanced.advance(4)
    assert advanced.steps == stepped.steps
    for _ in range(3):
        assert np.array_equal(stepped.step(), advanced.step())
    with pytest.raises(ValueError, match="advance"):
        advanced.advance(-1)


def test_the_new_chains_first_steps_have_the_single_chains_expectation(one_thread):
    # The new chains start from the single chain's state, reflected towards their own
    # directions (GGX walls, alpha 0.3: the reflected radiance depends on the direction). Paired
    # by seed, the single chain's two steps after the branch point and the new chains' first
    # steps share their expectation; the images' channel means differ by noise only. Over 100
    # iid pairs, |t| < 6 on each channel fails a correct branch with probability below
    # 3 * 2e-8 (Student t, 99 degrees of freedom). New chains left dark fail it (measured: |t|
    # 9.6 to 13). A copy of the one chain's state, reflected towards its direction instead of
    # theirs, is within the noise here (|t| about 1, also at alpha 0.05): averaged over uniform
    # directions that error is of second order; the directions' test above pins the frame.
    kernel_scene = _glossy_room()
    differences = []
    for seed in range(100):
        single, branched = _branched_pair(kernel_scene, seed, 6)
        single.step(), branched.step()
        ahead = single.step().mean(axis=(0, 1)) + single.step().mean(axis=(0, 1))
        new = branched.step().mean(axis=(0, 1)) + branched.step().mean(axis=(0, 1))
        differences.append(new - ahead)
    differences = np.array(differences)
    t = differences.mean(axis=0) / (differences.std(axis=0, ddof=1) / math.sqrt(len(differences)))
    assert np.all(np.abs(t) < 6.0), t


def _room_of(rows):
    """The glossy room's quads with materials ``rows`` (material 0 on every triangle)."""
    scene = scene_of_quads([box_quads(1.0, inward=True), box_quads(0.15, inward=False)], [False, True], size=12)
    return prepare_scene(scene._replace(materials=materials(rows)))[0]


def test_without_the_glossy_first_paths_the_source_keeps_the_lambertian_lobes_only():
    """``glossy_first=False``: each patch's first-shot source is its Lambertian lobes' part, from the same samples.

    A GGX room has no Lambertian lobe: every first state is dark. A blend of 40% diffuse and
    60% GGX: the first state of the same room made of the diffuse child at 40%. A diffuse
    enclosure: nothing changes.
    """
    albedo = tuple(ALBEDO)
    blend_room = _room_of([blend(1, 2, 0.6), diffuse(albedo), rough(albedo, 0.3)])
    diffuse_part = _room_of([diffuse(tuple(0.4 * ALBEDO))])
    options = dict(patches=300, lines=8, eye_spp=1, chains=1, burn_in=0, seed=2)
    for scene, expected in ((_glossy_room(), None), (blend_room, diffuse_part), (prepare_scene(enclosure())[0], "same")):
        full, split = (RayBundleIteration(scene, glossy_first=g, **options) for g in (True, False))
        np.testing.assert_array_equal(split.source.pdf_w, full.source.pdf_w)  # the same light samples
        if expected is None:
            assert np.all(split.states[0] == 0.0) and full.states[0].max() > 0.0
        elif expected == "same":
            np.testing.assert_allclose(split.states[0], full.states[0], rtol=1e-12, atol=0)
        else:
            lambertian = RayBundleIteration(expected, **options).states[0]
            assert lambertian.max() > 0.0 and full.states[0].max() > 1.1 * lambertian.max()
            np.testing.assert_allclose(split.states[0], lambertian, rtol=1e-10, atol=1e-14)
    with pytest.raises(ValueError, match="glossy_first"):
        RayBundleIteration(blend_room, patches=300, lines=8, eye_spp=1, first_shot=False, glossy_first=False)


@pytest.mark.parametrize("eye_per_iteration", [1, 2, 4])
def test_the_first_shots_part_of_the_image_is_what_its_iterations_gathered(one_thread, eye_per_iteration):
    """``image - direct_part`` is, bit for bit up to rounding, the image of the same chain with no first shot at the eye.

    After whole turns of the eye blocks the part is every eye sample's first shot (``direct_image()``).
    """
    kernel_scene = _glossy_room()
    pair = [RayBundleIteration(kernel_scene, patches=300, lines=24, eye_spp=4, eye_per_iteration=eye_per_iteration,
                               burn_in=2, seed=5) for _ in range(2)]
    pair[1].eye.direct[:] = 0.0
    blocks = 4 // eye_per_iteration
    for engine in pair:
        engine.iterate(3 * blocks + 1)
    with_direct, without = pair
    assert np.count_nonzero(with_direct.direct_part) > 0.5 * with_direct.direct_part.size  # not a vacuous check
    np.testing.assert_allclose(with_direct.image - with_direct.direct_part, without.image, rtol=1e-12, atol=1e-12)
    block_images = [with_direct.direct_image(b) for b in range(blocks)]
    np.testing.assert_allclose(np.mean(block_images, axis=0), with_direct.direct_image(), rtol=1e-12)
    whole_turns = RayBundleIteration(kernel_scene, patches=300, lines=24, eye_spp=4,
                                     eye_per_iteration=eye_per_iteration, burn_in=2, seed=5)
    whole_turns.iterate(3 * blocks)
    np.testing.assert_allclose(whole_turns.direct_part, whole_turns.direct_image(), rtol=1e-12)


def test_a_restarted_average_holds_the_later_iterations_only(one_thread):
    """After ``restart_average`` the image, its first-shot part and batch means are those of the steps after it."""
    kernel_scene = _glossy_room()
    engine = RayBundleIteration(kernel_scene, patches=300, lines=8, eye_spp=4, burn_in=2, seed=6)
    twin = RayBundleIteration(kernel_scene, patches=300, lines=8, eye_spp=4, burn_in=2, seed=6)
    engine.batches = BatchMeans(engine.total.shape, batch=2)
    engine.iterate(5)  # two batches closed, one image in the third
    engine.restart_average()
    twin.iterate(5)
    frames, direct = [], []
    for _ in range(6):
        direct.append(twin.direct_image(twin.next_block))
        frames.append(twin.step())
    engine.iterate(6)
    assert engine.iterations == 6 and engine.batches.n_batches == 3 and engine.batches.in_current == 0
    np.testing.assert_allclose(engine.image, np.mean(frames, axis=0), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(engine.direct_part, np.mean(direct, axis=0), rtol=1e-12, atol=1e-14)


def test_a_refined_first_shot_equals_one_of_as_many_pairs_at_once():
    """8 pairs refined to 32 on half the pixels: those are the 32-pair shot's, the others the 8-pair one's."""
    kernel_scene = _glossy_room()
    options = dict(patches=300, lines=8, eye_spp=4, burn_in=0, seed=4)
    coarse, fine = (RayBundleIteration(kernel_scene, first_shot_eye=pairs, **options) for pairs in (8, 32))
    refined = RayBundleIteration(kernel_scene, first_shot_eye=8, **options)
    pixels = np.zeros((12, 12), dtype=bool)
    pixels[::2] = True
    refined.refine_first_shot(pixels, 32)
    rows = np.repeat(pixels.ravel(), 4)
    assert not np.allclose(fine.eye.direct[rows], coarse.eye.direct[rows])
    for name in ("direct", "direct_rw", "direct_rb"):
        np.testing.assert_allclose(getattr(refined.eye, name)[rows], getattr(fine.eye, name)[rows], rtol=1e-12,
                                   atol=1e-15)
        np.testing.assert_array_equal(getattr(refined.eye, name)[~rows], getattr(coarse.eye, name)[~rows])
    np.testing.assert_array_equal(refined.first_shot_pairs, np.where(pixels.ravel(), 8, 2))
    np.testing.assert_allclose(refined.direct_image()[pixels], fine.direct_image()[pixels], rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="mask of 144 pixels"):
        refined.refine_first_shot(np.ones(10, dtype=bool), 64)


def test_emission_image_agrees_with_the_eye_samples_emission_row_by_row():
    # The emission seen directly, from its own camera samples, and the emission the eye
    # samples see (another shift of the same sequence, so independent) estimate the same pixel
    # integrals. Per image row and channel of cornell-box (32 x 32 pixels, the lamp seen
    # edge-on), z = difference / sqrt(sum of both variances); each variance treats its
    # stratified samples as independent, which can only overstate it. The Sidak threshold at
    # family level 1e-6 over the 96 row-channels makes a correct image fail with probability
    # below 1e-6 (normal approximation); an image flipped upside down, or the lamp's back
    # counted, fails on the lamp's rows.
    scene, _ = downsampled(load_builtin("cornell-box"), reference("cornell-box"), 8)
    kernel_scene, _ = prepare_scene(scene)
    spp = 64
    engine = RayBundleIteration(kernel_scene, patches=len(kernel_scene.mesh.triangles), lines=8, eye_spp=spp,
                                emission_spp=spp, burn_in=0, first_shot=False, seed=4)
    h, w = engine.height, engine.width
    own = engine.eye.emission.reshape(h, w, spp, 3)
    eye_rows = own.mean(axis=2).sum(axis=1)
    eye_var = (own.var(axis=2, ddof=1) / spp).sum(axis=1)
    rows = engine.emission.reshape(h, w, 3).sum(axis=1)
    rows_var = engine.emission_variance.reshape(h, w, 3).sum(axis=1)
    assert rows.max() > 0.0 and np.count_nonzero(rows_var) > 0  # the lamp is seen, partly covering pixels
    threshold = stats.norm.isf(-math.expm1(math.log1p(-1e-6) / rows.size) / 2.0)
    both = eye_var + rows_var
    seen = both > 0.0
    assert np.array_equal(rows[~seen], eye_rows[~seen])  # rows without a partly covered pixel agree exactly
    z = np.abs(rows - eye_rows)[seen] / np.sqrt(both[seen])
    assert z.max() < threshold, (z.max(), threshold)
    flipped = np.abs(rows[::-1] - eye_rows)[seen] / np.sqrt(both[seen])
    assert flipped.max() > threshold  # the check can fail


def test_eye_sample_positions_are_stratified_in_both_axes_also_per_block():
    # the (0, 2)-sequence of a pixel: for K a power of two both coordinates of the first K
    # points are a permutation of the K evenly spaced points j / K, and so are those of every
    # aligned block of 4 (j / 4 plus the block's offset), and the block is a (0, 2, 2)-net
    for count in (4, 16, 64):
        points = np.array([(radical_inverse_2(k), sobol_2(k)) for k in range(count)])
        for axis in range(2):
            np.testing.assert_allclose(np.sort(points[:, axis]), np.arange(count) / count, atol=1e-15)
        for block in points.reshape(-1, 4, 2):
            for axis in range(2):
                np.testing.assert_allclose(np.diff(np.sort(block[:, axis])), 0.25, atol=1e-15)
            # one point in each quarter-area box of the four shapes 1 x 1/4, 1/2 x 1/2, 1/4 x 1
            for nx in (1, 2, 4):
                cells = {(int(x * nx), int(y * 4 // nx)) for x, y in block}
                assert len(cells) == 4


def test_image_does_not_depend_on_the_thread_count():
    kernel_scene, _ = prepare_scene(scene_of_quads([box_quads(1.0, inward=True), box_quads(0.4, inward=False)],
                                           [True, False]))
    before = numba.get_num_threads()
    images = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            engine = RayBundleIteration(kernel_scene, patches=800, lines=64, eye_spp=2, burn_in=3, seed=9)
            engine.iterate(4)
            images.append(engine.image)
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(images[0], images[1])


def test_runs_are_reproducible_and_seeds_differ():
    kernel_scene, _ = prepare_scene(enclosure())
    images = []
    for seed in (3, 3, 4):
        engine = RayBundleIteration(kernel_scene, patches=300, lines=32, eye_spp=2, burn_in=2, seed=seed)
        engine.iterate(3)
        images.append(engine.image)
    assert np.array_equal(images[0], images[1])
    assert not np.array_equal(images[0], images[2])


def test_bad_options_name_the_parameter():
    kernel_scene, _ = prepare_scene(enclosure())
    for name, value in (("lines", 0), ("eye_spp", 1.5), ("burn_in", -1), ("patches", 3), ("eye_per_iteration", 3),
                        ("gather", "final"), ("emission_spp", -1), ("chains", 4)):
        with pytest.raises(ValueError, match=name):
            RayBundleIteration(kernel_scene, **{name: value})


@pytest.mark.parametrize("first_shot", [False, True])
@pytest.mark.parametrize("max_depth", [1, 2, 3, 5])
def test_a_bounded_path_length_converges_to_the_truncated_series(one_thread, max_depth, first_shot):
    # paths of at most max_depth segments: LE (1 - ALBEDO^D) / (1 - ALBEDO) in the enclosure
    scene = enclosure()._replace(max_depth=max_depth)
    scene = scene._replace(camera=scene.camera._replace(width=8, height=8, fov_x=math.radians(120.0)))
    engine = RayBundleIteration(prepare_scene(scene)[0], patches=12, lines=16, eye_spp=1, burn_in=0,
                                first_shot=first_shot, seed=2)
    n_batches = 40
    means = _batch_means(engine, 100, n_batches)
    expected = LE * (1.0 - ALBEDO**max_depth) / (1.0 - ALBEDO)
    stderr = means.std(axis=0, ddof=1) / math.sqrt(n_batches)
    # As in the unbounded test: the 1% tolerance is over 5 standard errors (a false failure
    # below 1e-6), and the burn-in (at least one step per layer) leaves no bias at all.
    assert np.all(stderr < 0.002 * expected)
    np.testing.assert_allclose(engine.image.mean(axis=(0, 1)), expected, rtol=0.01)


def test_the_seed_terms_need_every_path_length():
    kernel_scene, _ = prepare_scene(enclosure()._replace(max_depth=4))
    with pytest.raises(ValueError, match="max_depth 4"):
        RayBundleIteration(kernel_scene, patches=12, lines=2, incoming_terms=True)


def test_a_mesh_finer_than_the_default_patch_count_keeps_a_patch_per_triangle(monkeypatch):
    # the default is 25,000 patches or the triangle count, whichever is larger: a scene of
    # more triangles once failed in every ray-bundle technique for want of a patch count
    import renderer.raybundle as raybundle

    kernel_scene, _ = prepare_scene(enclosure())
    n_triangles = len(kernel_scene.mesh.triangles)
    monkeypatch.setattr(raybundle, "DEFAULT_PATCHES", n_triangles // 2)
    engine = RayBundleIteration(kernel_scene, lines=2, eye_spp=1, burn_in=0)
    assert engine.patches.n_patches >= n_triangles
    with pytest.raises(ValueError, match=f"patches: expected at least one patch per triangle \\({n_triangles}"):
        RayBundleIteration(kernel_scene, patches=n_triangles - 1, lines=2)


@numba.njit(cache=False)
def _patch_shot_one_ray_at_a_time(scene, bundle, seed, direction, le_over_pdf, pdf_w):
    """:func:`renderer.kernels.firstshot.patch_first_shot` with every shadow ray traced alone (``bvh.any_hit``)."""
    stack = new_stack()
    mesh = scene.mesh
    n_samples = direction.shape[1]
    for p in range(direction.shape[0]):
        tri = bundle.patch_triangle[p]
        n = bundle.tri_n[tri]
        i, j, down = firstshot._patch_cell(n, p - bundle.tri_patch_offset[tri])
        key = sample_key(seed, firstshot._PATCH_STREAM + p, 0)
        s0, s1, s2, s3, s4 = uniform(key, 0), uniform(key, 1), uniform(key, 2), uniform(key, 3), uniform(key, 4)
        two_sided = twosided_of(scene.materials, mesh.material[tri])
        for k in range(n_samples):
            u0, u1, u2 = firstshot._spread(k // 2, s0, s1, s2)
            v2 = s4 + k * firstshot._ALPHA[0]
            b1, b2 = firstshot._point_in_patch(n, i, j, down, (k + s3) / n_samples, v2 - math.floor(v2))
            x, n_g, _ = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
            if k % 2 == 0:
                w, le, pdf, origin, d, t_max = firstshot._light_sample_ray(scene, x, n_g, two_sided, u0, u1, u2)
                if pdf > 0.0 and any_hit(scene.bvh, origin, d, 0.0, t_max, stack):
                    le = (0.0, 0.0, 0.0)
            else:
                w, le, pdf = firstshot._cosine_sample(scene, x, n_g, two_sided, u0, u1, u2, stack)
            for c in range(3):
                direction[p, k, c] = w[c]
                le_over_pdf[p, k, c] = le[c] / pdf if pdf > 0.0 else 0.0
            pdf_w[p, k] = pdf


@pytest.mark.parametrize("pairs", [16, 6])
def test_patch_first_shot_packets_answer_as_rays_traced_alone(pairs):
    """The light samples' shadow rays go through the tree four at a time; each answer is a lone ray's.

    cornell-box: the boxes shadow part of the floor and walls, so both answers occur. 6
    pairs leave the last packet two lanes without a ray.
    """
    kernel_scene = prepare_scene(load_builtin("cornell-box"))[0]
    bundle = bundle_data(kernel_scene, subdivide(kernel_scene.mesh, target_patches=600))
    samples = patch_light_samples(kernel_scene, bundle, pairs, 7)
    expected = tuple(np.zeros_like(a) for a in samples[:3])
    _patch_shot_one_ray_at_a_time(kernel_scene, bundle, np.uint64(7), *expected)
    for got, want in zip(samples[:3], expected):
        np.testing.assert_array_equal(got, want)
    lit = expected[2][:, ::2] > 0.0
    shadowed = lit & (expected[1][:, ::2].max(axis=2) == 0.0)
    assert 0.05 < shadowed.sum() / lit.sum() < 0.95


def test_eye_first_shot_packets_do_not_depend_on_which_pairs_share_one():
    """Four pairs at once (one packet of four shadow rays) against one pair a call (packets of one lane).

    The sums differ only by their rescaling between calls.
    """
    kernel_scene = prepare_scene(load_builtin("cornell-box"))[0]
    bundle = bundle_data(kernel_scene, subdivide(kernel_scene.mesh, target_patches=600))
    at_once, one_by_one = (eye_samples(kernel_scene, bundle, 1, 5) for _ in range(2))
    rows = np.arange(0, at_once.patch.shape[0], 37)
    refine_first_shot(kernel_scene, at_once, rows, 0, 4, 5)
    for done in range(4):
        refine_first_shot(kernel_scene, one_by_one, rows, done, done + 1, 5)
    for name in ("direct", "direct_rw", "direct_rb", "direct_moment"):
        np.testing.assert_allclose(getattr(one_by_one, name)[rows], getattr(at_once, name)[rows], rtol=1e-12,
                                   atol=1e-15)
    assert np.count_nonzero(at_once.direct[rows].max(axis=1) > 0.0) > 0.5 * rows.size
