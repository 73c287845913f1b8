"""Area lights: choice by power, points by area, one-sided emission, emission sampling."""

import math

import numpy as np
import pytest
from scipy import stats

from misseries.testing.chi2 import PlanarDomain, SphericalDomain, chi2_test
from renderer.kernels import geometry, lights as L
from renderer.kernels.data import prepare_scene
from renderer.kernels.frame import frame_from_normal, to_local
from renderer.kernels.jit import jit
from renderer.kernels.rng import sample_key, uniform
from renderer.scene.model import Emitters
from tests.renderer.handmade import Builder, chain, diffuse, lookat_camera, materials, rotate, scale, translate
from renderer.scene.model import Scene


def two_light_scene():
    b = Builder()
    b.rectangle(chain(scale(0.5, 0.25, 1), translate(0, 0, 1)), 0, 0)  # area 0.5, faces +z
    b.rectangle(chain(rotate((1, 0, 0), 180), translate(0, 0, 3)), 0, 1)  # area 4, faces -z
    b.rectangle(chain(translate(0, 0, -1)), 0)  # not an emitter
    cam = lookat_camera((0, 0, 2), (0, 0, 0), (0, 1, 0), 40, 8, 8)
    radiance = np.array([[4.0, 2.0, 3.0], [0.5, 0.5, 0.5]])
    scene = Scene(b.mesh(), materials([diffuse((0.5, 0.5, 0.5))]), Emitters(radiance), cam, -1, 5, "lights",
                  ("m",), ("a", "b", "c"))
    return prepare_scene(scene)[0]


@jit
def _sample_points(scene, n):
    tris = np.empty(n, dtype=np.int64)
    points = np.empty((n, 3))
    pdf = np.empty(n)
    for i in range(n):
        key = sample_key(0, 0, i)
        tri, p, _, _, pdf_a = L.sample_light_point(scene, uniform(key, 0), uniform(key, 1), uniform(key, 2))
        tris[i], pdf[i] = tri, pdf_a
        points[i, 0], points[i, 1], points[i, 2] = p
    return tris, points, pdf


def test_triangles_are_chosen_by_power_and_points_by_area():
    scene = two_light_scene()
    lights = scene.lights
    power = np.array([0.25, 0.25, 2.0, 2.0]) * math.pi * np.array([3.0, 3.0, 0.5, 0.5])
    assert list(lights.tri) == [0, 1, 2, 3]
    np.testing.assert_allclose(np.diff(np.concatenate([[0], lights.cdf])), power / power.sum(), rtol=1e-12)
    assert lights.total_power == pytest.approx(power.sum())
    area = np.array([geometry.triangle_area(scene.mesh.positions, scene.mesh.triangles, k) for k in range(6)])
    assert (lights.tri_pdf_a * area).sum() == pytest.approx(1.0)
    assert (lights.tri_pdf_a[4:] == 0).all()
    n = 400_000
    tris, points, pdf = _sample_points(scene, n)
    counts = np.bincount(tris, minlength=4)[:4]
    assert stats.chisquare(counts, power / power.sum() * n).pvalue > 1e-7
    np.testing.assert_allclose(pdf, lights.tri_pdf_a[tris], rtol=0)
    # points on the big light (z = 3, [-1, 1]^2) are uniform in area
    big = points[tris >= 2][:, :2]
    result = chi2_test(lambda _: (big + 1) / 2, lambda p: np.ones(len(p)), PlanarDomain(), len(big),
                       resolution=(20, 20), alpha=1e-7)
    assert result.passed, result.message


@jit
def _barycentrics(n):
    out = np.empty((n, 2))
    for i in range(n):
        key = sample_key(1, 0, i)
        out[i, 0], out[i, 1] = geometry.sample_triangle_barycentrics(uniform(key, 0), uniform(key, 1))
    return out


def test_triangle_barycentrics_are_uniform():
    b = _barycentrics(300_000)
    result = chi2_test(lambda _: b, lambda p: np.where(p[:, 0] + p[:, 1] <= 1, 2.0, 0.0), PlanarDomain(), len(b),
                       resolution=(30, 30), alpha=1e-7, order=12)
    assert result.passed, result.message


def test_emission_is_one_sided():
    radiance = np.array([[1.0, 2.0, 3.0]])
    n = (0.0, 0.0, 1.0)
    assert L.emitted(radiance, 0, n, (0.3, 0.0, 0.9)) == (1.0, 2.0, 3.0)
    assert L.emitted(radiance, 0, n, (0.3, 0.0, -0.9)) == (0.0, 0.0, 0.0)
    assert L.emitted(radiance, -1, n, (0.3, 0.0, 0.9)) == (0.0, 0.0, 0.0)


@jit
def _emission_dirs(scene, n):
    out = np.empty((n, 3))
    pdf = np.empty(n)
    for i in range(n):
        key = sample_key(2, 0, i)
        tri, p, n_g, n_s, w, le, pdf_a, pdf_w = L.sample_emission(scene, 0.99, uniform(key, 1), uniform(key, 2),
                                                                  uniform(key, 3), uniform(key, 4))
        out[i, 0], out[i, 1], out[i, 2] = to_local(frame_from_normal(n_s), w)
        pdf[i] = pdf_w
        if le[0] != 0.5 or abs(pdf_w - L.emission_pdf_w(n_s, w)) > 1e-12:
            pdf[i] = -1.0
    return out, pdf


def test_emission_directions_are_cosine_distributed():
    scene = two_light_scene()
    local, pdf = _emission_dirs(scene, 300_000)
    assert (pdf > 0).all()
    np.testing.assert_allclose(pdf, local[:, 2] / math.pi, rtol=1e-9)
    result = chi2_test(lambda _: local, lambda w: np.maximum(w[:, 2], 0) / math.pi, SphericalDomain(), len(local),
                       alpha=1e-7)
    assert result.passed, result.message


def test_a_scene_without_lights_samples_nothing():
    scene = two_light_scene()
    dark = scene._replace(lights=L.build_lights(scene.mesh.positions, scene.mesh.triangles,
                                                np.full(6, -1, dtype=np.int32), scene.emitters.radiance))
    tri, *_ , pdf_a = L.sample_light_point(dark, 0.5, 0.5, 0.5)
    assert tri == -1 and pdf_a == 0.0
