"""Unidirectional path tracer: next-event estimation plus BSDF sampling, power-heuristic MIS.

One pixel sample follows a camera path ``x0 (camera), x1, x2, ...``; ``depth`` counts its
segments (``max_depth = 1`` shows only directly visible emitters, 0 nothing, as in Mitsuba).
At every vertex with a non-delta lobe a light point is sampled (NEE) and, independently, the
BSDF is sampled to extend the path; an emitter found by either strategy is weighted by the
power heuristic of the two densities in solid angle, so each light path is counted once in
expectation. From ``rr_depth`` segments on, Russian roulette continues with probability
``q = min(max(throughput), 0.95)`` and divides the throughput by ``q`` (as Mitsuba does).

Random dimensions of a sample: 0-1 pixel jitter, then per vertex ``DIMS_PER_VERTEX``
numbers (light choice, light point 2, BSDF lobe, BSDF direction 2, roulette).

The ``LANES`` samples of a pixel are traced side by side (:func:`trace_paths`): their rays of
one depth go through the BVH as one packet (:mod:`renderer.kernels.packet`), which finds for
each the hit a ray traced alone would find, and so do the shadow rays of their next-event
estimates at the vertices they reach (a second packet, traced once every lane has sampled
its light point; each lane's contribution waits in ``PathLanes.direct``). Samples reach
the film in sample order.

A sample whose estimate is NaN or infinite is counted in ``bad`` and added as 0: it never
reaches the film.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange, set_parallel_chunksize

from misseries.kernels.weights import power_pair_weight

from . import vec
from .bsdf import bsdf_eval_pdf, bsdf_sample, has_nondelta
from .bvh import new_stack
from .camera import generate_ray
from .data import KernelScene
from .film import add_sample
from .frame import frame_from_normal, to_local, to_world
from .geometry import offset_origin, surface_point
from .jit import jit, jit_inline, jit_noalloc, parallel_jit
from .lights import emitted, light_pdf_a, sample_light_point
from .packet import LANES, clear_lane, new_packet, packet_any_hit, packet_closest_hit, packet_direction, set_ray
from .rng import sample_key, uniform

DIMS_PER_VERTEX = 7
_SHADOW_EPS = 1e-6  # shadow rays stop this relative distance short of the light point
_PIXELS_PER_CHUNK = 64  # threads take pixels in chunks this size as they get free


class PathLanes(NamedTuple):
    """State of the paths of one packet, one row per lane."""

    key: np.ndarray  # [LANES] uint64 sample keys
    throughput: np.ndarray  # [LANES, 3]
    total: np.ndarray  # [LANES, 3] radiance gathered so far
    prev_pdf_w: np.ndarray  # [LANES] solid-angle density of the last BSDF sample
    prev_delta: np.ndarray  # [LANES] bool: was it a delta lobe (or the camera ray)
    depth: np.ndarray  # [LANES] int64 segments so far, the one being traced included
    rays: np.ndarray  # [LANES] int64 rays traced
    direct: np.ndarray  # [LANES, 3] NEE's contribution at the last vertex, if its shadow ray is clear


@jit
def new_path_lanes():
    """Scratch state of one packet of paths."""
    return PathLanes(np.zeros(LANES, dtype=np.uint64), np.zeros((LANES, 3)), np.zeros((LANES, 3)), np.zeros(LANES),
                     np.zeros(LANES, dtype=np.bool_), np.zeros(LANES, dtype=np.int64), np.zeros(LANES, dtype=np.int64),
                     np.zeros((LANES, 3)))


@jit_noalloc
def trace_paths(scene, seed, pixel, first_sample, n_paths, lanes, packet, shadow, stack):
    """Samples ``first_sample .. first_sample + n_paths - 1`` (n_paths <= LANES) of one pixel.

    The samples' paths advance together, one segment each per step, so that their rays
    are traced as one packet (:func:`renderer.kernels.packet.packet_closest_hit`), and so
    are the shadow rays of their next-event estimates at the vertices they reach
    (``shadow``, :func:`renderer.kernels.packet.packet_any_hit`). Each path is the same
    estimator and uses the same random numbers as when traced alone: afterwards
    ``lanes.total[k]`` is the radiance estimate of sample ``first_sample + k`` and
    ``lanes.rays[k]`` the number of rays it traced.
    """
    camera, bvh = scene.camera, scene.bvh
    row, col = pixel // camera.width, pixel % camera.width
    for k in range(LANES):
        if k >= n_paths:
            clear_lane(packet, k)
            continue
        key = sample_key(seed, pixel, first_sample + k)
        o, d = generate_ray(camera, row, col, uniform(key, 0), uniform(key, 1))
        set_ray(packet, k, o, d, np.inf)
        lanes.key[k] = key
        for c in range(3):
            lanes.throughput[k, c] = 1.0
            lanes.total[k, c] = 0.0
        lanes.prev_pdf_w[k] = 0.0
        lanes.prev_delta[k] = True  # the camera ray: emitters seen directly get weight 1
        lanes.depth[k] = 1
        lanes.rays[k] = 0
    n_alive = n_paths
    while n_alive > 0:
        packet_closest_hit(bvh, packet, stack)
        n_shadow = 0
        for k in range(LANES):
            clear_lane(shadow, k)
            if packet.best_t[k] < 0.0:  # no path in this lane
                continue
            lanes.rays[k] += 1
            slot = packet.best_j[k]
            alive = False
            if slot >= 0:
                alive, o, d = _vertex(scene, lanes, k, packet_direction(packet, k), bvh.tri_index[slot],
                                      packet.best_t[k], packet.best_b1[k], packet.best_b2[k], shadow)
                if shadow.best_t[k] >= 0.0:
                    n_shadow += 1
            if alive:
                set_ray(packet, k, o, d, np.inf)
            else:
                clear_lane(packet, k)
                n_alive -= 1
        if n_shadow > 0:
            _add_unshadowed(bvh, lanes, shadow, stack)


@jit_inline
def _add_unshadowed(bvh, lanes, shadow, stack):
    """Trace the packet of shadow rays; add each lane's NEE contribution where its ray is clear."""
    traced = (shadow.best_t[0] >= 0.0, shadow.best_t[1] >= 0.0, shadow.best_t[2] >= 0.0, shadow.best_t[3] >= 0.0)
    packet_any_hit(bvh, shadow, stack)
    for k in range(LANES):
        if traced[k]:
            lanes.rays[k] += 1
            if shadow.best_j[k] < 0:
                for c in range(3):
                    lanes.total[k, c] += lanes.direct[k, c]


@jit_inline
def _vertex(scene, lanes, k, d, tri, t, b1, b2, shadow):
    """Lane ``k``'s path at its hit: emission, NEE, then BSDF sample and roulette.

    Returns whether the path goes on and the next ray. NEE's shadow ray goes into lane ``k``
    of ``shadow`` (which the caller has cleared), its contribution into ``lanes.direct[k]``.
    """
    mesh, mats, radiance = scene.mesh, scene.materials, scene.emitters.radiance
    max_depth, rr_depth = scene.max_depth, scene.rr_depth
    key, depth = lanes.key[k], lanes.depth[k]
    throughput = (lanes.throughput[k, 0], lanes.throughput[k, 1], lanes.throughput[k, 2])
    total = (lanes.total[k, 0], lanes.total[k, 1], lanes.total[k, 2])
    p, n_g, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
    wi_world = vec.neg(d)
    emitter = mesh.emitter[tri]
    if emitter >= 0 and max_depth != 0:  # max_depth 0 allows no segment at all (Mitsuba: black)
        le = emitted(radiance, emitter, n_s, wi_world)
        if not vec.is_black(le):
            weight = 1.0
            if not lanes.prev_delta[k]:
                cos_light = abs(vec.dot(n_g, wi_world))
                pdf_light_w = light_pdf_a(scene, tri) * t * t / cos_light if cos_light > 0.0 else 0.0
                weight = power_pair_weight(lanes.prev_pdf_w[k], pdf_light_w, 2.0)
            total = vec.add(total, vec.scale(vec.mul(throughput, le), weight))
    alive = False
    o = p
    if not (max_depth >= 0 and depth >= max_depth):
        m = mesh.material[tri]
        frame = frame_from_normal(n_s)
        wi = to_local(frame, wi_world)
        base = 2 + DIMS_PER_VERTEX * (depth - 1)
        if has_nondelta(mats, m):
            contribution, origin, direction, length = _next_event(scene, frame, p, n_g, wi, m, key, base)
            if length > 0.0:
                set_ray(shadow, k, origin, direction, length)
                direct = vec.mul(throughput, contribution)
                for c in range(3):
                    lanes.direct[k, c] = direct[c]
        wo, weight, pdf_w, delta = bsdf_sample(mats, m, wi, uniform(key, base + 3), uniform(key, base + 4),
                                              uniform(key, base + 5))
        if not vec.is_black(weight):
            throughput = vec.mul(throughput, weight)
            d = to_world(frame, wo)
            o = offset_origin(p, n_g, d)
            lanes.prev_pdf_w[k], lanes.prev_delta[k] = pdf_w, delta
            depth += 1
            alive = True
            if depth > rr_depth:
                q = min(vec.max_component(throughput), 0.95)
                if uniform(key, base + 6) >= q:
                    alive = False
                else:
                    throughput = vec.scale(throughput, 1.0 / q)
    lanes.depth[k] = depth
    for c in range(3):
        lanes.throughput[k, c] = throughput[c]
        lanes.total[k, c] = total[c]
    return alive, o, d


@jit_inline
def _next_event(scene, frame, p, n_g, wi, m, key, base):
    """NEE at a surface point: the MIS-weighted direct light if the light point is visible,
    and the shadow ray that decides it, ``(contribution, origin, direction, length)``;
    length 0 where no ray is needed (the contribution is then 0)."""
    mesh = scene.mesh
    light_tri, lp, ln_g, ln_s, pdf_a = sample_light_point(scene, uniform(key, base), uniform(key, base + 1),
                                                          uniform(key, base + 2))
    black = (0.0, 0.0, 0.0)
    if light_tri < 0 or pdf_a <= 0.0:
        return black, p, black, 0.0
    to_light = vec.sub(lp, p)
    dist2 = vec.dot(to_light, to_light)
    if dist2 <= 0.0:
        return black, p, black, 0.0
    dist = math.sqrt(dist2)
    wl = vec.scale(to_light, 1.0 / dist)
    le = emitted(scene.emitters.radiance, mesh.emitter[light_tri], ln_s, vec.neg(wl))
    cos_light = abs(vec.dot(ln_g, wl))
    if vec.is_black(le) or cos_light <= 0.0:
        return black, p, black, 0.0
    wo = to_local(frame, wl)
    f, pdf_bsdf_w = bsdf_eval_pdf(scene.materials, m, wi, wo)
    if vec.is_black(f):
        return black, p, black, 0.0
    origin = offset_origin(p, n_g, wl)
    target = offset_origin(lp, ln_g, vec.neg(wl))
    segment = vec.sub(target, origin)
    seg_len = vec.length(segment)
    if seg_len <= 0.0:
        return black, p, black, 0.0
    pdf_light_w = pdf_a * dist2 / cos_light
    weight = power_pair_weight(pdf_light_w, pdf_bsdf_w, 2.0)
    contribution = vec.scale(vec.mul(f, le), abs(wo[2]) * weight / pdf_light_w)
    return contribution, origin, vec.scale(segment, 1.0 / seg_len), seg_len * (1.0 - _SHADOW_EPS)


def render_pass(scene, seed, sample_start, n_samples, total, total_sq, count, bad, rays):
    """Add samples ``sample_start .. sample_start + n_samples - 1`` of every pixel to the film.

    ``bad`` and ``rays`` are per-pixel int64 counters ([H * W]) of non-finite samples and
    traced rays. Every number a sample uses derives from (seed, pixel, sample index).
    Pixels go to the threads in chunks of ``_PIXELS_PER_CHUNK`` as the threads get free,
    not in one equal share each: paths differ in length across the image, and equal
    shares left a thread idle for up to a tenth of a pass. The image does not depend on
    the split. (Called from Python: numba cannot cache a kernel that sets the chunk size.)
    """
    previous_chunk = set_parallel_chunksize(1)  # one chunk of _PIXELS_PER_CHUNK pixels at a time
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
    # numba's parallel loops take flat tuples only: the scene is rebuilt inside the loop;
    # the scratch arrays are allocated once per chunk of pixels, not once per pixel
    width = camera.width
    n_pixels = width * camera.height
    end = sample_start + n_samples
    for chunk in prange((n_pixels + _PIXELS_PER_CHUNK - 1) // _PIXELS_PER_CHUNK):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        stack = new_stack()
        packet = new_packet()
        shadow = new_packet()
        lanes = new_path_lanes()
        for pixel in range(chunk * _PIXELS_PER_CHUNK, min(n_pixels, (chunk + 1) * _PIXELS_PER_CHUNK)):
            row, col = pixel // width, pixel % width
            for first in range(sample_start, end, LANES):
                n_paths = min(LANES, end - first)
                trace_paths(scene, seed, pixel, first, n_paths, lanes, packet, shadow, stack)
                for k in range(n_paths):  # in sample order: the film's sums do not depend on the packets
                    rays[pixel] += lanes.rays[k]
                    value = (lanes.total[k, 0], lanes.total[k, 1], lanes.total[k, 2])
                    if not add_sample(total, total_sq, count, row, col, value):
                        bad[pixel] += 1
                        add_sample(total, total_sq, count, row, col, (0.0, 0.0, 0.0))
