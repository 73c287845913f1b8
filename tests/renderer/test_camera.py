"""Camera: Mitsuba's primary-ray formula, projection back to pixels, pdf and importance."""

import math

import numpy as np
import pytest

from renderer.kernels import camera as C
from renderer.kernels import lights, vec
from renderer.kernels.bvh import any_hit, new_stack
from renderer.kernels.data import prepare_scene
from renderer.kernels.geometry import offset_origin
from renderer.kernels.jit import jit
from renderer.kernels.rng import sample_key, uniform
from renderer.render import render
from tests.renderer.handmade import cornell_box, lookat_camera

CAM = lookat_camera((1.0, 2.0, 3.0), (-0.5, 0.3, -1.0), (0.1, 1.0, 0.2), 50.0, 32, 24)
DATA = C.camera_data(CAM)


def readme_direction(cam, row, col, u, v):
    x, y = (col + u) / cam.width, (row + v) / cam.height
    t = math.tan(cam.fov_x / 2)
    aspect = cam.width / cam.height
    d = (1 - 2 * x) * t * cam.left + (1 - 2 * y) * (t / aspect) * cam.up + cam.direction
    return d / np.linalg.norm(d)


def test_primary_rays_follow_the_scene_convention():
    rng = np.random.default_rng(1)
    for _ in range(200):
        row, col = rng.integers(0, 24), rng.integers(0, 32)
        u, v = rng.random(2)
        o, d = C.generate_ray(DATA, row, col, u, v)
        expected = readme_direction(CAM, row, col, u, v)
        np.testing.assert_allclose(d, expected, rtol=1e-12, atol=1e-14)
        cos = np.dot(expected, CAM.direction)
        np.testing.assert_allclose(o, CAM.origin + expected * 0.01 / cos, rtol=1e-12)


def test_row_zero_is_the_top_and_column_zero_the_left():
    _, top = C.generate_ray(DATA, 0, 16, 0.5, 0.5)
    _, bottom = C.generate_ray(DATA, 23, 16, 0.5, 0.5)
    assert np.dot(top, CAM.up) > 0 > np.dot(bottom, CAM.up)
    _, left = C.generate_ray(DATA, 12, 0, 0.5, 0.5)
    _, right = C.generate_ray(DATA, 12, 31, 0.5, 0.5)
    assert np.dot(left, CAM.left) > 0 > np.dot(right, CAM.left)


def test_projection_inverts_ray_generation():
    rng = np.random.default_rng(2)
    for _ in range(500):
        row, col = rng.integers(0, 24), rng.integers(0, 32)
        u, v = rng.uniform(0.01, 0.99, 2)
        o, d = C.generate_ray(DATA, row, col, u, v)
        distance = rng.uniform(0.5, 20.0)
        ok, r, c, d_back, dist = C.camera_project(DATA, tuple(np.array(o) + distance * np.array(d)))
        assert ok and (r, c) == (row, col)
        np.testing.assert_allclose(d_back, d, atol=1e-12)
    ok, *_ = C.camera_project(DATA, tuple(CAM.origin - CAM.direction))  # behind the camera
    assert not ok
    ok, *_ = C.camera_project(DATA, tuple(CAM.origin + 0.001 * CAM.direction))  # before the near plane
    assert not ok


def _pixels_hit(cam_data, corners, grid=12):
    """Flat indices of the pixels some ray of a ``grid x grid`` jitter lattice sends into the triangle (brute force)."""
    jitter = (np.arange(grid) + 0.5) / grid
    rows, cols, u, v = (x.ravel() for x in np.meshgrid(np.arange(cam_data.height), np.arange(cam_data.width),
                                                       jitter, jitter, indexing="ij"))
    rays = [C.generate_ray(cam_data, r, c, du, dv) for r, c, du, dv in zip(rows, cols, u, v)]
    o, d = (np.array([ray[k] for ray in rays]) for k in (0, 1))
    a, b, c = corners
    e1, e2 = b - a, c - a  # Moller-Trumbore over every ray at once
    h = np.cross(d, e2)
    det = h @ e1
    s = o - a
    bu = np.sum(s * h, axis=1) / det
    q = np.cross(s, e1)
    bv = np.sum(d * q, axis=1) / det
    hits = (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (q @ e2 / det > 0)
    return set((rows[hits] * cam_data.width + cols[hits]).tolist())


def test_the_pixels_seeing_a_triangle_hold_every_pixel_whose_rays_meet_it():
    small = C.camera_data(lookat_camera((1.0, 2.0, 3.0), (-0.5, 0.3, -1.0), (0.1, 1.0, 0.2), 50.0, 16, 12))
    rng = np.random.default_rng(4)
    origin, _, _, direction = small.frame
    found_some = 0
    for _ in range(12):
        centre = origin + direction * rng.uniform(1.0, 6.0) + rng.normal(scale=1.5, size=3)
        corners = centre + rng.normal(scale=0.6, size=(3, 3))
        seeing = set(C.pixels_seeing(small, corners[None]).tolist())
        hit = _pixels_hit(small, corners)
        assert hit <= seeing, f"pixels meeting the triangle but left out: {sorted(hit - seeing)}"
        found_some += bool(hit)
    assert found_some >= 4  # the triangles were in view
    # a small triangle in the middle of the view: a few pixels, not the film
    middle = origin + 3.0 * direction + 0.1 * rng.normal(size=(3, 3))
    assert 0 < len(C.pixels_seeing(small, middle[None])) < small.width * small.height // 4
    # a corner behind the eye: the projection is unbounded, so every pixel
    behind = np.array([origin - direction, origin + 3 * direction + 0.5, origin + 3 * direction - 0.5])
    assert len(C.pixels_seeing(small, behind[None])) == small.width * small.height


@jit
def _pdf_and_importance(cam, dirs):
    pdf = np.empty(dirs.shape[0])
    we = np.empty(dirs.shape[0])
    for i in range(dirs.shape[0]):
        d = (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        pdf[i] = C.camera_pdf_w(cam, d)
        we[i] = C.camera_importance(cam, d)
    return pdf, we


def test_direction_pdf_integrates_to_one_and_matches_the_importance():
    rng = np.random.default_rng(3)
    n = 2_000_000
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pdf, we = _pdf_and_importance(DATA, dirs)
    estimate = pdf * 4 * math.pi  # E over uniform directions of pdf / (1 / 4 pi)
    mean, se = estimate.mean(), estimate.std() / math.sqrt(n)
    assert abs(mean - 1.0) < 6 * se  # 6 sigma: false failure 2e-9
    cos = dirs @ CAM.direction
    inside = pdf > 0
    np.testing.assert_allclose(we[inside] * cos[inside], pdf[inside], rtol=1e-12)
    assert (we[~inside] == 0).all()
    # the pdf of the primary rays is the density of the film mapping: check at a pixel centre
    _, d = C.generate_ray(DATA, 5, 7, 0.5, 0.5)
    h = 1e-4
    _, du = C.generate_ray(DATA, 5, 7, 0.5 + h, 0.5)
    _, dv = C.generate_ray(DATA, 5, 7, 0.5, 0.5 + h)
    solid_angle = np.linalg.norm(np.cross(np.subtract(du, d), np.subtract(dv, d)))  # of an h x h patch
    pixel_fraction = h * h / (32 * 24)
    assert C.camera_pdf_w(DATA, d) == pytest.approx(pixel_fraction / solid_angle, rel=1e-3)


def test_bad_cameras_are_rejected():
    bad = CAM._replace(width=0)
    with pytest.raises(ValueError, match="width"):
        C.camera_data(bad)
    with pytest.raises(ValueError, match="fov"):
        C.camera_data(CAM._replace(fov_x=4.0))


@jit
def _light_trace_direct(scene, n_paths, splat, splat_sq):
    """Light tracing of emitters seen directly (BDPT's s = 1, t = 1): per light path a point
    on the lights, connected to the camera, splatted with the film-normalised importance."""
    stack = new_stack()
    cam = scene.camera
    origin = (cam.frame[0, 0], cam.frame[0, 1], cam.frame[0, 2])
    direction = (cam.frame[3, 0], cam.frame[3, 1], cam.frame[3, 2])
    for i in range(n_paths):
        key = sample_key(9, 0, i)
        tri, p, n_g, n_s, pdf_a = lights.sample_light_point(scene, uniform(key, 0), uniform(key, 1), uniform(key, 2))
        ok, row, col, d, r = C.camera_project(cam, p)
        if not ok:
            continue
        to_camera = vec.neg(d)
        le = lights.emitted(scene.emitters.radiance, scene.mesh.emitter[tri], n_s, to_camera)
        if vec.is_black(le):
            continue
        start = offset_origin(p, n_g, to_camera)
        if any_hit(scene.bvh, start, to_camera, 0.0, r * (1.0 - 1e-6), stack):
            continue
        g = vec.dot(d, direction) * abs(vec.dot(n_g, to_camera)) / (r * r)
        w = C.camera_importance(cam, d) * g / pdf_a
        for k in range(3):
            splat[row, col, k] += le[k] * w
            splat_sq[row, col, k] += (le[k] * w) ** 2


def test_light_tracing_with_the_importance_reproduces_the_directly_seen_light():
    # the path tracer at max_depth 1 shows emitters as seen; connecting light points to the
    # camera with We must give the same image after the film's W * H / n_paths scale
    scene = cornell_box(24, 24)._replace(max_depth=1)  # seen from below, the light fills the view
    scene = scene._replace(camera=lookat_camera((0.0, 0.7, 0.01), (0.0, 1.0, 0.01), (0, 0, -1), 70.0, 24, 24))
    kernel_scene, _ = prepare_scene(scene)
    n_paths = 1_000_000
    splat = np.zeros((24, 24, 3))
    splat_sq = np.zeros((24, 24, 3))
    _light_trace_direct(kernel_scene, n_paths, splat, splat_sq)
    scale_factor = 24 * 24 / n_paths
    light_image = splat * scale_factor
    light_var = (splat_sq / n_paths - (splat / n_paths) ** 2) / n_paths * (24 * 24) ** 2
    camera_image = render(kernel_scene, spp=1024, progress=False)
    assert (camera_image.image > 0).mean() > 0.3
    se = np.sqrt(light_var + camera_image.variance)
    z = (light_image - camera_image.image) / np.where(se > 0, se, 1.0)
    assert np.abs(z).max() < 6.5, np.abs(z).max()  # 1728 pixel-channels x 8e-11: false failure < 2e-7
    assert light_image.sum() == pytest.approx(camera_image.image.sum(), rel=0.01)
