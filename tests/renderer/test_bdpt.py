"""BDPT: known answers (closed diffuse enclosure), delta vertices, max_depth, strategies, determinism.

Error bars of BDPT come from independent renders (batches, different seeds): light-tracing
splats land on other pixels than their sample's, so a pixel's own sample variance does not
cover them. With K batches the batch mean's t-statistic has K - 1 degrees of freedom;
every check below uses the Student-t threshold at a family false-failure probability of
1e-6 (Sidak over the channels and estimates compared), see :func:`t_threshold`.
"""

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from renderer.bdpt import BDPT, strategies
from renderer.film import Film
from renderer.kernels.bdpt import strategy_count, strategy_index
from renderer.kernels.data import prepare_scene
from renderer.render import render
from tests.renderer.handmade import blend, conductor, cornell_box, diffuse, furnace, materials

ROOT = Path(__file__).resolve().parents[2]
FALSE_FAILURE = 1e-6


def t_threshold(batches, n_tests, false_failure=FALSE_FAILURE):
    """|t| beyond which one of ``n_tests`` batch-mean t-statistics fails with the family probability."""
    per_test = -math.expm1(math.log1p(-false_failure) / n_tests)
    return float(stats.t.isf(per_test / 2.0, batches - 1))


def batch_render(scene, spp, batches, seed=0, technique="bdpt", **options):
    """Mean image and variance of that mean from ``batches`` renders of ``spp`` with seeds seed, seed+1, ..."""
    images = np.array([render(scene, technique=technique, spp=spp, seed=seed + k, progress=False, **options).image
                       for k in range(batches)])
    return images.mean(axis=0), images.var(axis=0, ddof=1) / batches, images


def assert_image_mean_is(scene, expected, spp, batches=24, seed=0, **options):
    """The image mean (per channel) of ``batches`` renders equals ``expected`` (batch-mean t-test)."""
    _, _, images = batch_render(scene, spp, batches, seed, **options)
    per_batch = images.mean(axis=(1, 2))
    mean = per_batch.mean(axis=0)
    se = per_batch.std(axis=0, ddof=1) / math.sqrt(batches)
    limit = t_threshold(batches, 3)
    assert np.all(np.abs(mean - expected) <= limit * se + 1e-12), (mean, expected, se, limit)
    return mean, se


@pytest.mark.parametrize("options", [{}, {"heuristic": "balance"}, {"light_only": True}],
                         ids=["power", "balance", "light-tracing"])
def test_enclosure_has_radiance_le_over_one_minus_albedo(options):
    # a closed diffuse cube, every wall emitting Le with albedo a: L = Le / (1 - a) everywhere
    mean, se = assert_image_mean_is(furnace(albedo=0.6, radiance=1.5), 1.5 / (1 - 0.6), spp=16, **options)
    assert np.all(se < 0.02 * mean)  # the check has power: a 10% error would fail by > 5 standard errors


def test_enclosure_with_the_path_tracer():
    result = render(furnace(albedo=0.6, radiance=1.5), spp=256, progress=False)
    n = result.image.shape[0] * result.image.shape[1]
    se = np.sqrt(result.variance.sum(axis=(0, 1))) / n
    assert np.all(np.abs(result.image.mean(axis=(0, 1)) - 3.75) <= 5.5 * se)  # normal tail: 1e-7 per channel


def test_wrong_answers_are_rejected():
    # the same check must fail for an enclosure 5% brighter than claimed
    with pytest.raises(AssertionError):
        assert_image_mean_is(furnace(albedo=0.6, radiance=1.5), 1.05 * 3.75, spp=16)


@pytest.mark.parametrize("light_only", [False, True], ids=["bdpt", "light-tracing"])
def test_max_depth_truncates_the_neumann_series(light_only):
    # depth k keeps Le (1 + a + ... + a^(k-1)) for every strategy mix
    for depth in (1, 2, 4):
        scene = furnace(albedo=0.5)._replace(max_depth=depth)
        assert_image_mean_is(scene, sum(0.5**k for k in range(depth)), spp=8, batches=16, light_only=light_only)


def test_mirror_and_mixed_lobe_enclosures():
    # delta vertices: a 0.5 mirror and a 50/50 blend of 0.5-diffuse and 0.5-mirror reflect half: Le / (1 - 0.5)
    assert_image_mean_is(furnace(material=conductor((0.5, 0.5, 0.5))), 2.0, spp=8, batches=16)
    rows = [diffuse((0.5, 0.5, 0.5)), conductor((0.5, 0.5, 0.5)), blend(0, 1, 0.5)]
    mixed = furnace()
    mixed = mixed._replace(materials=materials(rows), mesh=mixed.mesh._replace(material=np.full_like(
        mixed.mesh.material, 2)))
    assert_image_mean_is(mixed, 2.0, spp=16, batches=16)


def test_every_strategy_alone_is_unbiased_and_the_weights_sum_to_one():
    # One-bounce light only (max_depth 2) in an enclosure: each of (0,3), (1,2), (2,1), (3,0 - not a
    # strategy) sees Le a = 0.5 unweighted, and the weighted images of one depth add up to it.
    scene = furnace(albedo=0.5, width=8, height=8)._replace(max_depth=2)
    kernel_scene, _ = prepare_scene(scene)
    batches, per_strategy = 16, {}
    for k in range(batches):
        engine = BDPT(kernel_scene, debug_depth=2)
        film = Film(8, 8)
        engine.render_pass(film, k, 0, 16)
        for key, (weighted, unweighted) in engine.strategy_images().items():
            per_strategy.setdefault(key, []).append((weighted.mean(axis=(0, 1)), unweighted.mean(axis=(0, 1))))
    limit = t_threshold(batches, 3 * 2 * len(per_strategy))
    for (s, t), values in per_strategy.items():
        depth = s + t - 1
        unweighted = np.array([v[1] for v in values])
        expected = 0.5 ** (depth - 1)
        se = unweighted.std(axis=0, ddof=1) / math.sqrt(batches)
        assert np.all(np.abs(unweighted.mean(axis=0) - expected) <= limit * se + 1e-12), ((s, t), unweighted.mean(0))
    for depth in (1, 2):
        weighted = sum(np.array([v[0] for v in per_strategy[(s, depth + 1 - s)]]) for s in range(depth + 1))
        se = weighted.std(axis=0, ddof=1) / math.sqrt(batches)
        assert np.all(np.abs(weighted.mean(axis=0) - 0.5 ** (depth - 1)) <= limit * se + 1e-12)


def test_weighted_strategy_images_add_up_to_the_image():
    scene = cornell_box(16, 16)._replace(max_depth=3)
    kernel_scene, _ = prepare_scene(scene)
    engine = BDPT(kernel_scene, debug_depth=3)
    film = Film(16, 16)
    engine.render_pass(film, 4, 0, 6)
    images = engine.strategy_images()
    assert sorted(images) == sorted(strategies(3)) and len(images) == strategy_count(3)
    total = sum(weighted for weighted, _ in images.values())
    np.testing.assert_allclose(total, film.mean(), rtol=1e-9, atol=1e-12)
    assert [strategy_index(s, t) for s, t in strategies(3)] == list(range(strategy_count(3)))


def test_debug_images_are_written_as_exr(tmp_path):
    result = render(cornell_box(8, 8)._replace(max_depth=2), technique="bdpt", spp=2, progress=False,
                    debug_strategies=str(tmp_path))
    assert result.spp == 2
    names = sorted(p.name for p in tmp_path.iterdir())
    expected = sorted(f"s{s}_t{t}_{kind}.exr" for s, t in strategies(5) for kind in ("weighted", "unweighted"))
    assert names == expected


def test_samples_do_not_depend_on_how_passes_cut_them():
    kernel_scene, _ = prepare_scene(cornell_box(24, 16))
    engine = BDPT(kernel_scene)
    one, two = Film(24, 16), Film(24, 16)
    engine.render_pass(one, 3, 0, 5)
    engine.render_pass(two, 3, 0, 2)
    engine.render_pass(two, 3, 2, 3)
    np.testing.assert_array_equal(one.total, two.total)
    np.testing.assert_allclose(one.splat, two.splat, rtol=1e-12)
    assert one.light_paths == two.light_paths == 5 * 24 * 16


_THREAD_SCRIPT = """
import hashlib, sys
sys.path.insert(0, sys.argv[1])
from renderer.render import render
from tests.renderer.handmade import cornell_box
r = render(cornell_box(40, 30), technique="bdpt", spp=3, seed=11, progress=False)
print(hashlib.sha256(r.image.tobytes() + r.variance.tobytes()).hexdigest())
"""


def test_image_is_independent_of_the_thread_count():
    digests = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        out = subprocess.run([sys.executable, "-c", _THREAD_SCRIPT, str(ROOT)], env=env, capture_output=True,
                             text=True, check=True)
        digests.append(out.stdout.strip().splitlines()[-1])
    assert digests[0] == digests[1]


def test_a_scene_without_emitters_is_black():
    scene = cornell_box(12, 12)
    scene = scene._replace(mesh=scene.mesh._replace(emitter=np.full_like(scene.mesh.emitter, -1)))
    result = render(scene, technique="bdpt", spp=2, progress=False)
    assert result.bad_samples == 0 and (result.image == 0).all() and result.film.light_paths == 2 * 144


def test_bad_options_are_refused():
    kernel_scene, _ = prepare_scene(cornell_box(8, 8))
    with pytest.raises(ValueError, match="heuristic"):
        BDPT(kernel_scene, heuristic="maximum-likelihood")
    with pytest.raises(ValueError, match="debug_depth"):
        BDPT(kernel_scene, debug_depth=-1)
    with pytest.raises(ValueError, match="unknown options"):
        render(cornell_box(8, 8), technique="bdpt", spp=1, progress=False, bounces=3)
    with pytest.raises(ValueError, match="does not exist"):
        render(cornell_box(8, 8), technique="bdpt", spp=1, progress=False, debug_strategies="/no/such/folder")
    with pytest.raises(ValueError, match="debug_depth > 0"):
        BDPT(kernel_scene).strategy_images()
    with pytest.raises(ValueError, match="film"):
        BDPT(kernel_scene).render_pass(Film(4, 4), 0, 0, 1)


def test_seeds_change_the_noise_not_the_expectation():
    a = render(cornell_box(16, 16), technique="bdpt", spp=2, seed=1, progress=False)
    b = render(cornell_box(16, 16), technique="bdpt", spp=2, seed=2, progress=False)
    assert not np.array_equal(a.image, b.image)
    assert hashlib.sha256(a.image.tobytes()).hexdigest() != hashlib.sha256(b.image.tobytes()).hexdigest()


def test_command_line_writes_the_strategy_images(tmp_path, capsys):
    from renderer.cli import main

    scene = ROOT / "renderer" / "scenes" / "cornell-box" / "scene.xml"
    output = tmp_path / "image.exr"
    debug = tmp_path / "strategies"
    debug.mkdir()
    code = main(["render", str(scene), "--technique", "bdpt", "--spp", "1", "-q", "-o", str(output),
                 "--debug-strategies", str(debug), "--option", "debug_depth=2"])
    assert code == 0 and output.is_file()
    assert sorted(p.name for p in debug.iterdir()) == sorted(
        f"s{s}_t{t}_{kind}.exr" for s, t in strategies(2) for kind in ("weighted", "unweighted"))
    assert main(["render", str(scene), "--technique", "path", "--spp", "1", "-q", "-o", str(output),
                 "--debug-strategies", str(debug)]) == 2
    assert "unknown options" in capsys.readouterr().err


def test_bench_part_prints_its_final_line(capsys):
    from renderer import bench

    figures = bench.run_part("bdpt", ["--seconds", "0.05", "--seeds", "1", "--scenes", "cornell-box"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == "bdpt_vs_path_caustic=nan" and math.isnan(figures["bdpt_vs_path_caustic"])
    assert any(line.startswith("cornell-box") for line in lines)
    with pytest.raises(ValueError, match="unknown scene"):
        bench.run_part("bdpt", ["--scenes", "no-such-scene"])


def test_the_variance_image_covers_the_splats():
    """The render's variance includes light tracing: it matches the spread of independent renders.

    With light tracing alone every estimate is a splat, so a camera-side variance would be 0.
    ``K`` renders of ``n`` samples: per pixel, the mean of their reported variances estimates
    the variance of one render's mean, as does the sample variance across the renders. The
    grey furnace makes the three channels equal, so the summed spread rests on 36 pixels of
    ``K - 1 = 23`` degrees of freedom each (splats of one light path land on different pixels,
    so pixels are nearly independent): its log has a standard error of about
    ``sqrt(2 / (23 * 36)) = 0.05``, the reported side's is smaller still. The bound 0.5 is
    about 10 standard errors: a false failure has probability far below 1e-6. A variance
    without the splats gives a log ratio of -inf here and fails.
    """
    scene = furnace(albedo=0.6, radiance=1.5, width=6, height=6)
    renders, spp = 24, 16
    results = [render(scene, technique="bdpt", spp=spp, seed=100 + k, progress=False, light_only=True)
               for k in range(renders)]
    images = np.array([r.image for r in results])
    reported = np.mean([r.variance for r in results], axis=0)
    spread = images.var(axis=0, ddof=1)
    ratio = reported.sum() / spread.sum()
    assert abs(math.log(ratio)) < 0.5, ratio
    bdpt = render(scene, technique="bdpt", spp=spp, seed=7, progress=False)
    assert np.all(bdpt.variance > 0) and np.all(np.isfinite(bdpt.variance))
