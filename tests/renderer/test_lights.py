"""Area lights: choice by power, points by area, one-sided emission, emission sampling."""

import math

import numpy as np
import pytest
from scipy import stats

from misseries.testing.chi2 import PlanarDomain, SphericalDomain, chi2_test
from renderer.kernels import bvh as B, geometry, lights as L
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


@jit
def _light_hits(scene, origins, dirs, alone):
    """Per ray ``(tri, t, b1, b2)``: by ``first_light_hit``, or (``alone`` False) by the closest hit kept on a light."""
    out = np.empty((origins.shape[0], 4))
    stack = B.new_stack()
    for i in range(origins.shape[0]):
        o = (origins[i, 0], origins[i, 1], origins[i, 2])
        d = (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        if alone:
            tri, t, b1, b2 = L.first_light_hit(scene, o, d, stack)
        else:
            tri, t, b1, b2 = B.closest_hit(scene.bvh, o, d, 0.0, np.inf, stack)
            if tri >= 0 and scene.lights.tri_pdf_a[tri] <= 0.0:
                tri, t, b1, b2 = -1, np.inf, 0.0, 0.0
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = tri, t, b1, b2
    return out


@pytest.mark.parametrize("n_lights", [1, 6, L.FEW_LIGHT_TRIANGLES + 4])
def test_the_first_light_hit_is_the_closest_hit_when_it_lies_on_a_light(n_lights):
    """Exactly the closest hit's triangle, distance and barycentrics, or none, on 4000 rays through a soup
    of 400 triangles, half of them aimed at the lights; emitters of zero power block as any triangle."""
    rng = np.random.default_rng(n_lights)
    n = 400
    positions = (rng.random((n, 1, 3)) + 0.1 * rng.normal(size=(n, 3, 3))).reshape(-1, 3)
    triangles = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
    emitter = np.full(n, -1, dtype=np.int32)
    chosen = rng.choice(n, n_lights + 5, replace=False)
    emitter[chosen[:n_lights]] = 0
    emitter[chosen[n_lights:]] = 1  # black emitters: no light, but in the way
    lights = L.build_lights(positions, triangles, emitter, np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]))
    # a real KernelScene (so that no type of this module enters a package kernel's cache) with the
    # soup's tree and lights: first_light_hit reads nothing else
    scene = two_light_scene()._replace(bvh=B.build_bvh(positions, triangles), lights=lights)
    origins = rng.random((4000, 3)) * 1.6 - 0.3
    targets = positions[triangles[rng.choice(chosen[:n_lights], 4000)]].mean(axis=1)
    dirs = np.where(rng.random((4000, 1)) < 0.5, targets - origins, rng.normal(size=(4000, 3)))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    found, reference = _light_hits(scene, origins, dirs, True), _light_hits(scene, origins, dirs, False)
    assert np.array_equal(found, reference)
    on_light = found[:, 0] >= 0
    assert on_light.sum() > 300 and np.isin(found[on_light, 0], chosen[:n_lights]).all()
    assert (_light_hits(scene._replace(lights=lights._replace(tri_pdf_a=np.ones(n))), origins, dirs, False)[:, 0]
            >= 0).sum() > on_light.sum() + 300  # many rays meet something else first: the shadow ray matters
