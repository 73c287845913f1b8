"""Unidirectional path tracer: next-event estimation plus BSDF sampling, power-heuristic MIS.

One pixel sample follows a camera path ``x0 (camera), x1, x2, ...``; ``depth`` counts its
segments (``max_depth = 1`` shows only directly visible emitters). At every vertex with a
non-delta lobe a light point is sampled (NEE) and, independently, the BSDF is sampled to
extend the path; an emitter found by either strategy is weighted by the power heuristic of
the two densities in solid angle, so each light path is counted once in expectation. From
``rr_depth`` segments on, Russian roulette continues with probability
``q = min(max(throughput), 0.95)`` and divides the throughput by ``q`` (as Mitsuba does).

Random dimensions of a sample: 0-1 pixel jitter, then per vertex ``DIMS_PER_VERTEX``
numbers (light choice, light point 2, BSDF lobe, BSDF direction 2, roulette).

A sample whose estimate is NaN or infinite is counted in ``bad`` and added as 0: it never
reaches the film.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange, set_parallel_chunksize

from misseries.kernels.weights import power_pair_weight

from . import vec
from .bsdf import bsdf_eval_pdf, bsdf_sample, has_nondelta
from .bvh import any_hit, closest_hit, new_stack
from .camera import generate_ray
from .data import KernelScene
from .film import add_sample
from .frame import frame_from_normal, to_local, to_world
from .geometry import offset_origin, surface_point
from .jit import jit, jit_inline, jit_noalloc, parallel_jit
from .lights import emitted, light_pdf_a, sample_light_point
from .rng import sample_key, uniform

DIMS_PER_VERTEX = 7
_SHADOW_EPS = 1e-6  # shadow rays stop this relative distance short of the light point
_PIXELS_PER_CHUNK = 64  # threads take pixels in chunks this size as they get free


@jit_noalloc
def trace_path(scene, key, row, col, stack):
    """Radiance estimate of one pixel sample and the number of rays traced."""
    mesh, mats, radiance = scene.mesh, scene.materials, scene.emitters.radiance
    max_depth, rr_depth = scene.max_depth, scene.rr_depth
    o, d = generate_ray(scene.camera, row, col, uniform(key, 0), uniform(key, 1))
    throughput = (1.0, 1.0, 1.0)
    total = (0.0, 0.0, 0.0)
    prev_pdf_w, prev_delta = 0.0, True  # the camera ray: emitters seen directly get weight 1
    depth = 1
    rays = 0
    while True:
        tri, t, b1, b2 = closest_hit(scene.bvh, o, d, 0.0, np.inf, stack)
        rays += 1
        if tri < 0:
            break
        p, n_g, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
        wi_world = vec.neg(d)
        emitter = mesh.emitter[tri]
        if emitter >= 0:
            le = emitted(radiance, emitter, n_s, wi_world)
            if not vec.is_black(le):
                weight = 1.0
                if not prev_delta:
                    cos_light = abs(vec.dot(n_g, wi_world))
                    pdf_light_w = light_pdf_a(scene, tri) * t * t / cos_light if cos_light > 0.0 else 0.0
                    weight = power_pair_weight(prev_pdf_w, pdf_light_w, 2.0)
                total = vec.add(total, vec.scale(vec.mul(throughput, le), weight))
        if max_depth >= 0 and depth >= max_depth:
            break
        m = mesh.material[tri]
        frame = frame_from_normal(n_s)
        wi = to_local(frame, wi_world)
        base = 2 + DIMS_PER_VERTEX * (depth - 1)
        if has_nondelta(mats, m):
            contribution, traced = _next_event(scene, frame, p, n_g, wi, m, key, base, stack)
            rays += traced
            total = vec.add(total, vec.mul(throughput, contribution))
        wo, weight, pdf_w, delta = bsdf_sample(mats, m, wi, uniform(key, base + 3), uniform(key, base + 4),
                                              uniform(key, base + 5))
        if vec.is_black(weight):
            break
        throughput = vec.mul(throughput, weight)
        d = to_world(frame, wo)
        o = offset_origin(p, n_g, d)
        prev_pdf_w, prev_delta = pdf_w, delta
        depth += 1
        if depth > rr_depth:
            q = min(vec.max_component(throughput), 0.95)
            if uniform(key, base + 6) >= q:
                break
            throughput = vec.scale(throughput, 1.0 / q)
    return total, rays


@jit_inline
def _next_event(scene, frame, p, n_g, wi, m, key, base, stack):
    """NEE at a surface point: the MIS-weighted direct light and the rays traced (0 or 1)."""
    mesh = scene.mesh
    light_tri, lp, ln_g, ln_s, pdf_a = sample_light_point(scene, uniform(key, base), uniform(key, base + 1),
                                                          uniform(key, base + 2))
    black = (0.0, 0.0, 0.0)
    if light_tri < 0 or pdf_a <= 0.0:
        return black, 0
    to_light = vec.sub(lp, p)
    dist2 = vec.dot(to_light, to_light)
    if dist2 <= 0.0:
        return black, 0
    dist = math.sqrt(dist2)
    wl = vec.scale(to_light, 1.0 / dist)
    le = emitted(scene.emitters.radiance, mesh.emitter[light_tri], ln_s, vec.neg(wl))
    cos_light = abs(vec.dot(ln_g, wl))
    if vec.is_black(le) or cos_light <= 0.0:
        return black, 0
    wo = to_local(frame, wl)
    f, pdf_bsdf_w = bsdf_eval_pdf(scene.materials, m, wi, wo)
    if vec.is_black(f):
        return black, 0
    origin = offset_origin(p, n_g, wl)
    target = offset_origin(lp, ln_g, vec.neg(wl))
    segment = vec.sub(target, origin)
    seg_len = vec.length(segment)
    if seg_len <= 0.0:
        return black, 0
    if any_hit(scene.bvh, origin, vec.scale(segment, 1.0 / seg_len), 0.0, seg_len * (1.0 - _SHADOW_EPS), stack):
        return black, 1
    pdf_light_w = pdf_a * dist2 / cos_light
    weight = power_pair_weight(pdf_light_w, pdf_bsdf_w, 2.0)
    return vec.scale(vec.mul(f, le), abs(wo[2]) * weight / pdf_light_w), 1


def render_pass(scene, seed, sample_start, n_samples, total, total_sq, count, bad, rays):
    """Add samples ``sample_start .. sample_start + n_samples - 1`` of every pixel to the film.

    ``bad`` and ``rays`` are per-pixel int64 counters ([H * W]) of non-finite samples and
    traced rays. Every number a sample uses derives from (seed, pixel, sample index).
    Pixels go to the threads in chunks of ``_PIXELS_PER_CHUNK`` as the threads get free,
    not in one equal share each: paths differ in length across the image, and equal
    shares left a thread idle for up to a tenth of a pass. The image does not depend on
    the split. (Called from Python: numba cannot cache a kernel that sets the chunk size.)
    """
    previous_chunk = set_parallel_chunksize(_PIXELS_PER_CHUNK)
    try:
        _render_pass(scene, seed, sample_start, n_samples, total, total_sq, count, bad, rays)
    finally:
        set_parallel_chunksize(previous_chunk)


@jit
def _render_pass(scene, seed, sample_start, n_samples, total, total_sq, count, bad, rays):
    _render_pass_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
                          scene.max_depth, scene.rr_depth, seed, sample_start, n_samples, total, total_sq,
                          count, bad, rays)


@parallel_jit
def _render_pass_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, seed,
                          sample_start, n_samples, total, total_sq, count, bad, rays):
    # numba's parallel loops take flat tuples only: the scene is rebuilt inside the loop
    width = camera.width
    for pixel in prange(width * camera.height):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        row, col = pixel // width, pixel % width
        stack = new_stack()
        for s in range(sample_start, sample_start + n_samples):
            key = sample_key(seed, pixel, s)
            value, traced = trace_path(scene, key, row, col, stack)
            rays[pixel] += traced
            if not add_sample(total, total_sq, count, row, col, value):
                bad[pixel] += 1
                add_sample(total, total_sq, count, row, col, (0.0, 0.0, 0.0))
