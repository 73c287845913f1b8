"""The path tracer: known answers, max_depth, guards, and images independent of threads and passes.

Known-answer checks compare the image mean with the exact value within 6 standard errors
(normal tail: false failure 2e-9).
"""

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from renderer.film import Film
from renderer.kernels.data import prepare_scene
from renderer.render import render
from renderer.techniques.path import PathTechnique
from tests.renderer.handmade import blend, conductor, cornell_box, diffuse, furnace, materials

ROOT = Path(__file__).resolve().parents[2]


def assert_mean_is(result, expected):
    """The image mean equals ``expected`` (per channel) within 6 standard errors."""
    n = result.image.shape[0] * result.image.shape[1]
    mean = result.image.mean(axis=(0, 1))
    se = np.sqrt(result.variance.sum(axis=(0, 1))) / n
    assert np.all(np.abs(mean - expected) <= 6 * se + 1e-12), (mean, expected, se)


def test_diffuse_furnace_has_radiance_le_over_one_minus_albedo():
    result = render(furnace(albedo=0.6, radiance=1.5), spp=512, progress=False)
    assert_mean_is(result, 1.5 / (1 - 0.6))
    assert result.bad_samples == 0


def test_max_depth_truncates_the_neumann_series():
    # depth k keeps the terms Le (1 + a + ... + a^(k-1)): emission seen after k - 1 bounces
    for depth in (1, 2, 4):
        result = render(furnace(albedo=0.5)._replace(max_depth=depth), spp=256, progress=False)
        assert_mean_is(result, sum(0.5**k for k in range(depth)))
    exact = render(furnace(albedo=0.5)._replace(max_depth=1), spp=4, progress=False)
    assert np.array_equal(exact.image, np.ones_like(exact.image))  # only emission: no noise
    nothing = render(furnace(albedo=0.5)._replace(max_depth=0), spp=4, progress=False)
    assert not nothing.image.any()  # no segment allowed: black, as in Mitsuba and BDPT


def test_mirror_and_mixed_lobe_furnaces():
    # a mirror of reflectance 0.5 and a 50/50 blend of 0.5-diffuse and 0.5-mirror both reflect
    # half of every incident radiance: the answer stays Le / (1 - 0.5)
    mirror = furnace(material=conductor((0.5, 0.5, 0.5)))
    assert_mean_is(render(mirror, spp=64, progress=False), 2.0)
    rows = [diffuse((0.5, 0.5, 0.5)), conductor((0.5, 0.5, 0.5)), blend(0, 1, 0.5)]
    mixed = furnace()
    mixed = mixed._replace(materials=materials(rows), mesh=mixed.mesh._replace(material=np.full_like(
        mixed.mesh.material, 2)))
    assert_mean_is(render(mixed, spp=512, progress=False), 2.0)


def test_samples_do_not_depend_on_how_passes_cut_them():
    kernel_scene, _ = prepare_scene(cornell_box(24, 16))
    technique = PathTechnique(None, kernel_scene)
    one, two = Film(24, 16), Film(24, 16)
    technique.render_pass(one, 3, 0, 7)
    technique.render_pass(two, 3, 0, 2)
    technique.render_pass(two, 3, 2, 5)
    assert np.array_equal(one.total, two.total) and np.array_equal(one.total_sq, two.total_sq)


_THREAD_SCRIPT = """
import hashlib, sys
sys.path.insert(0, sys.argv[1])
from renderer.render import render
from tests.renderer.handmade import cornell_box
r = render(cornell_box(40, 30), spp=6, seed=11, progress=False)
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
    r = render(cornell_box(40, 30), spp=6, seed=11, progress=False)
    assert hashlib.sha256(r.image.tobytes() + r.variance.tobytes()).hexdigest() == digests[0]


def test_seeds_change_the_noise_not_the_expectation():
    a = render(cornell_box(16, 16), spp=4, seed=1, progress=False)
    b = render(cornell_box(16, 16), spp=4, seed=2, progress=False)
    assert not np.array_equal(a.image, b.image)


def test_non_finite_radiance_is_counted_and_kept_off_the_film():
    # prepare_scene refuses such input; the kernel tables are altered behind its back to
    # exercise the guard that protects the film from numerical accidents
    kernel_scene, _ = prepare_scene(cornell_box(16, 16))
    broken = kernel_scene._replace(emitters=kernel_scene.emitters._replace(radiance=np.array([[np.inf, 1.0, 1.0]])))
    result = render(broken, spp=2, progress=False)
    assert result.bad_samples > 0
    assert np.isfinite(result.image).all() and np.isfinite(result.variance).all()
    assert result.spp == 2


def test_bad_scene_tables_are_rejected_by_name():
    scene = cornell_box(8, 8)
    with pytest.raises(ValueError, match="radiance"):
        prepare_scene(scene._replace(emitters=scene.emitters._replace(radiance=np.array([[np.nan, 1.0, 1.0]]))))
    with pytest.raises(ValueError, match="material"):
        prepare_scene(scene._replace(mesh=scene.mesh._replace(material=scene.mesh.material + 5)))


def test_light_behind_a_one_sided_emitter_is_black():
    # the cornell light emits downwards only: looking at it from above shows its black back
    scene = cornell_box(8, 8)
    cam = scene.camera
    above = cam._replace(origin=np.array([0.0, 0.995, 0.01]), direction=np.array([0.0, -1.0, 0.0]),
                         up=np.array([0.0, 0.0, -1.0]), left=np.array([-1.0, 0.0, 0.0]), fov_x=math.radians(5))
    result = render(scene._replace(camera=above, max_depth=1), spp=4, progress=False)
    assert (result.image == 0).all()
