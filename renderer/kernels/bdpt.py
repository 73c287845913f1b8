"""Bidirectional path tracing: every (s, t) connection of a camera and a light subpath.

One pixel sample traces a camera walk ``z_0 (camera), z_1, ...`` and a light walk
``y_0 (light point), y_1, ...`` (:mod:`renderer.kernels.bdpt_walk`) and forms, for every
``s`` light vertices and ``t >= 1`` camera vertices with ``s + t - 1`` segments within the
scene's ``max_depth``, one path estimate (Veach 1997, chapter 10):

* ``s = 0``: the camera walk itself hit an emitter, ``beta_z Le``;
* ``s = 1``: next-event estimation: a fresh point on the lights connected to ``z_{t-1}``;
* ``t = 1``: light tracing: ``y_{s-1}`` connected to the camera and splatted to the pixel it
  projects to, with the film-normalised importance ``We`` of :mod:`renderer.kernels.camera`;
* otherwise ``beta_y f_y G f_z beta_z`` with a shadow ray between ``y_{s-1}`` and ``z_{t-1}``.

Each estimate is weighted by the MIS weight of :mod:`renderer.kernels.bdpt_mis` (balance or
power heuristic of misseries, chosen by ``tag`` / ``param``); with ``light_only`` the
technique keeps only the unweighted t = 1 strategies (plain light tracing). The segment
``G`` takes the shading cosine at its camera-side end and the geometric one at its
light-side end, like the path tracer's integrand.

Output of a pass: camera-side estimates go to the film accumulators of their own pixel;
splats go to ``block_splats[b]``, one buffer per fixed block of pixels, so the image does not
depend on the thread count. With ``debug_depth = D > 0`` every strategy of at most ``D``
segments also lands, weighted and unweighted, in its own image (:func:`strategy_index`).
Non-finite estimates are counted in ``bad`` and dropped.

The strategies (:func:`hit_emitter`, :func:`next_event`, :func:`to_camera`, :func:`connect`),
their helpers (:func:`local_direction`, :func:`walk_density`, :func:`rgb_mean`) and the
parallel pass's scaffolding (:func:`new_workspace`, :func:`block_pixels`) are public:
:mod:`renderer.kernels.combined` records the same strategies differently.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from . import vec
from .bdpt_mis import mis_weight
from .bdpt_walk import (DELTA, F_COS, MAT, MAX_VERTICES, N_FIELDS, PDF_FWD, TRI, area_density, camera_nee_dims, camera_subpath,
                        geometric_normal, incoming, light_subpath, material, new_subpath, position,
                        shading_normal, throughput)
from .bsdf import bsdf_eval, bsdf_eval_pdf, bsdf_pdf, has_nondelta
from .bvh import any_hit, new_stack
from .camera import camera_importance, camera_pdf_w, camera_project
from .data import KernelScene
from .film import add_sample
from .frame import frame_from_normal, to_local
from .geometry import offset_origin
from .jit import jit, jit_inline, jit_noalloc, parallel_jit
from .lights import emission_pdf_w, emitted, light_pdf_a, sample_light_point
from .rng import mix64, sample_key, uniform

_SHADOW_EPS = 1e-6  # shadow rays stop this relative distance short of their target
LIGHT_STREAM = np.uint64(0x6C62272E07BB0142)  # makes the light walk's key differ from the camera's
_BLACK = (0.0, 0.0, 0.0)
SPLAT_BLOCKS = 8  # fixed pixel blocks, each with its own splat buffer


@jit_noalloc
def strategy_index(s, t):
    """Index of strategy (s, t) among the debug images: by segments ``s + t - 1``, then ``s``."""
    depth = s + t - 1
    return depth * (depth + 1) // 2 - 1 + s


@jit_noalloc
def strategy_count(max_depth):
    """Number of strategies with 1 .. ``max_depth`` segments."""
    return (max_depth + 1) * (max_depth + 2) // 2 - 1


@jit_inline
def _visible(scene, a, n_a, b, n_b, stack):
    """True when the segment between surface points ``a`` and ``b`` is unoccluded."""
    d = vec.sub(b, a)
    origin = offset_origin(a, n_a, d)
    target = offset_origin(b, n_b, vec.neg(d))
    segment = vec.sub(target, origin)
    length = vec.length(segment)
    if length <= 0.0:
        return False
    return not any_hit(scene.bvh, origin, vec.scale(segment, 1.0 / length), 0.0, length * (1.0 - _SHADOW_EPS), stack)


@jit_inline
def local_direction(verts, k, w):
    """World direction ``w`` in the shading frame of vertex ``k`` of a subpath (``z`` along its normal)."""
    return to_local(frame_from_normal(shading_normal(verts, k)), w)


@jit_inline
def _rev_at_previous(mats, verts, k, w_from_next):
    """Area density of ``verts[k-1]`` sampled at ``verts[k]`` arriving from ``w_from_next``."""
    wi = local_direction(verts, k, w_from_next)
    wo = local_direction(verts, k, incoming(verts, k))
    pdf_w = bsdf_pdf(mats, material(verts, k), wi, wo)
    return area_density(pdf_w, position(verts, k), position(verts, k - 1), geometric_normal(verts, k - 1))


@jit_noalloc
def hit_emitter(scene, cam, t, light, ratios, ones, tag, param):
    """Strategy (0, t): the camera walk's vertex ``t - 1`` lies on an emitter."""
    mesh = scene.mesh
    tri = int(cam[t - 1, TRI])
    emitter = mesh.emitter[tri]
    if emitter < 0:
        return _BLACK, 0.0
    le = emitted(scene.emitters.radiance, emitter, shading_normal(cam, t - 1), incoming(cam, t - 1))
    if vec.is_black(le):
        return _BLACK, 0.0
    value = vec.mul(throughput(cam, t - 1), le)
    z_rev_last = light_pdf_a(scene, tri)
    z_rev_prev = 0.0
    if t >= 3:
        pdf_w = emission_pdf_w(shading_normal(cam, t - 1), incoming(cam, t - 1))
        z_rev_prev = area_density(pdf_w, position(cam, t - 1), position(cam, t - 2), geometric_normal(cam, t - 2))
    weight = mis_weight(scene.materials, scene.rr_depth, cam, light, 0, t, z_rev_last, z_rev_prev, 0.0, 0.0,
                        ratios, ones, tag, param)
    return value, weight


@jit_noalloc
def next_event(scene, cam, t, nee, key, stack, ratios, ones, tag, param):
    """Strategy (1, t): a light point connected to camera vertex ``t - 1``; ``(value, weight, rays, w_z, f)``.

    ``w_z`` is the photon-reflection density ``f |cos|`` of the camera vertex towards the light,
    ``f`` its BSDF value there (the combined renderer splits the estimate by its lobes).
    """
    mats = scene.materials
    z = t - 1
    m = material(cam, z)
    if not has_nondelta(mats, m):
        return _BLACK, 0.0, 0, 0.0, _BLACK
    base = camera_nee_dims(z)
    tri, lp, ln_g, ln_s, pdf_a = sample_light_point(scene, uniform(key, base), uniform(key, base + 1),
                                                    uniform(key, base + 2))
    if tri < 0 or not pdf_a > 0.0:
        return _BLACK, 0.0, 0, 0.0, _BLACK
    zp = position(cam, z)
    to_light = vec.sub(lp, zp)
    dist2 = vec.dot(to_light, to_light)
    if dist2 <= 0.0:
        return _BLACK, 0.0, 0, 0.0, _BLACK
    wl = vec.scale(to_light, 1.0 / math.sqrt(dist2))
    le = emitted(scene.emitters.radiance, scene.mesh.emitter[tri], ln_s, vec.neg(wl))
    if vec.is_black(le):
        return _BLACK, 0.0, 0, 0.0, _BLACK
    wi_local = local_direction(cam, z, incoming(cam, z))
    wo_local = local_direction(cam, z, wl)
    f, pdf_w = bsdf_eval_pdf(mats, m, wi_local, wo_local)
    if vec.is_black(f):
        return _BLACK, 0.0, 0, 0.0, _BLACK
    g = abs(wo_local[2]) * abs(vec.dot(ln_g, wl)) / dist2
    if g <= 0.0:
        return _BLACK, 0.0, 0, 0.0, _BLACK
    if not _visible(scene, zp, geometric_normal(cam, z), lp, ln_g, stack):
        return _BLACK, 0.0, 1, 0.0, _BLACK
    value = vec.scale(vec.mul(vec.mul(throughput(cam, z), f), le), g / pdf_a)
    # the light point as vertex 0 of a one-vertex light subpath
    for c in range(3):
        nee[0, c] = lp[c]
        nee[0, 3 + c] = ln_g[c]
        nee[0, 6 + c] = ln_s[c]
    nee[0, PDF_FWD] = pdf_a
    nee[0, DELTA] = 0.0
    nee[0, MAT] = scene.mesh.material[tri]
    nee[0, TRI] = tri
    y_rev_last = area_density(pdf_w, zp, lp, ln_g)
    z_rev_last = area_density(emission_pdf_w(ln_s, vec.neg(wl)), lp, zp, geometric_normal(cam, z))
    z_rev_prev = _rev_at_previous(mats, cam, z, wl) if t >= 3 else 0.0
    weight = mis_weight(mats, scene.rr_depth, cam, nee, 1, t, z_rev_last, z_rev_prev, y_rev_last, 0.0,
                        ratios, ones, tag, param)
    return value, weight, 1, rgb_mean(f) * abs(wo_local[2]), f


@jit_noalloc
def to_camera(scene, light, s, cam, stack, ratios, ones, tag, param, light_only):
    """Strategy (s, 1): light vertex ``s - 1`` seen by the camera; ``(value, weight, row, col, rays)``."""
    mats = scene.materials
    y = s - 1
    camera = scene.camera
    yp = position(light, y)
    ok, row, col, d, distance = camera_project(camera, yp)
    if not ok:
        return _BLACK, 0.0, -1, -1, 0
    to_camera = vec.neg(d)
    y_n_g = geometric_normal(light, y)
    if s == 1:
        f = emitted(scene.emitters.radiance, scene.mesh.emitter[int(light[0, TRI])], shading_normal(light, 0),
                    to_camera)
    else:
        m = material(light, y)
        if not has_nondelta(mats, m):
            return _BLACK, 0.0, -1, -1, 0
        f = bsdf_eval(mats, m, local_direction(light, y, incoming(light, y)), local_direction(light, y, to_camera))
    if vec.is_black(f):
        return _BLACK, 0.0, -1, -1, 0
    cos_camera = vec.dot(d, vec.row(camera.frame, 3))
    importance = camera_importance(camera, d) * cos_camera * abs(vec.dot(y_n_g, d)) / (distance * distance)
    if not importance > 0.0:
        return _BLACK, 0.0, -1, -1, 0
    eye = vec.row(camera.frame, 0)
    target = offset_origin(yp, y_n_g, to_camera)
    segment = vec.sub(eye, target)
    length = vec.length(segment)
    if any_hit(scene.bvh, target, vec.scale(segment, 1.0 / length), 0.0, length * (1.0 - _SHADOW_EPS), stack):
        return _BLACK, 0.0, -1, -1, 1
    value = vec.scale(vec.mul(throughput(light, y), f), importance)
    if light_only:
        return value, 1.0, row, col, 1
    y_rev_last = area_density(camera_pdf_w(camera, d), eye, yp, y_n_g)
    y_rev_prev = _rev_at_previous(mats, light, y, to_camera) if s >= 2 else 0.0
    weight = mis_weight(mats, scene.rr_depth, cam, light, s, 1, 0.0, 0.0, y_rev_last, y_rev_prev,
                        ratios, ones, tag, param)
    return value, weight, row, col, 1


@jit_noalloc
def connect(scene, light, s, cam, t, stack, ratios, ones, tag, param):
    """Strategy (s >= 2, t >= 2): join ``light[s-1]`` and ``cam[t-1]``; ``(value, weight, rays, w_zy, f_y)``.

    ``w_zy`` is the product of both end points' photon-reflection densities ``f |cos|`` towards the light,
    ``f_y`` the BSDF value at the light vertex (the combined renderer splits the estimate by its lobes).
    """
    mats = scene.materials
    y, z = s - 1, t - 1
    my, mz = material(light, y), material(cam, z)
    if not (has_nondelta(mats, my) and has_nondelta(mats, mz)):
        return _BLACK, 0.0, 0, 0.0, _BLACK
    yp, zp = position(light, y), position(cam, z)
    to_y = vec.sub(yp, zp)
    dist2 = vec.dot(to_y, to_y)
    if dist2 <= 0.0:
        return _BLACK, 0.0, 0, 0.0, _BLACK
    w = vec.scale(to_y, 1.0 / math.sqrt(dist2))  # from z towards y
    z_wi, z_wo = local_direction(cam, z, incoming(cam, z)), local_direction(cam, z, w)
    y_wi, y_wo = local_direction(light, y, incoming(light, y)), local_direction(light, y, vec.neg(w))
    f_z, pdf_z = bsdf_eval_pdf(mats, mz, z_wi, z_wo)
    f_y, pdf_y = bsdf_eval_pdf(mats, my, y_wi, y_wo)
    if vec.is_black(f_z) or vec.is_black(f_y):
        return _BLACK, 0.0, 0, 0.0, _BLACK
    y_n_g, z_n_g = geometric_normal(light, y), geometric_normal(cam, z)
    g = abs(z_wo[2]) * abs(vec.dot(y_n_g, w)) / dist2
    if g <= 0.0:
        return _BLACK, 0.0, 0, 0.0, _BLACK
    if not _visible(scene, zp, z_n_g, yp, y_n_g, stack):
        return _BLACK, 0.0, 1, 0.0, _BLACK
    value = vec.scale(vec.mul(vec.mul(throughput(cam, z), f_z), vec.mul(f_y, throughput(light, y))), g)
    z_rev_last = area_density(pdf_y, yp, zp, z_n_g)
    z_rev_prev = _rev_at_previous(mats, cam, z, w) if t >= 3 else 0.0
    y_rev_last = area_density(pdf_z, zp, yp, y_n_g)
    y_rev_prev = _rev_at_previous(mats, light, y, vec.neg(w))
    weight = mis_weight(mats, scene.rr_depth, cam, light, s, t, z_rev_last, z_rev_prev, y_rev_last, y_rev_prev,
                        ratios, ones, tag, param)
    return value, weight, 1, rgb_mean(f_z) * abs(z_wo[2]) * rgb_mean(f_y) * abs(y_wi[2]), f_y


@jit_inline
def rgb_mean(rgb):
    """The mean of an RGB triple: the scalar the seed's densities and sums use."""
    return (rgb[0] + rgb[1] + rgb[2]) / 3.0


@jit_inline
def walk_density(verts, last):
    """The seed's random-walk density ``prod w`` over the reflection vertices ``1 .. last`` of a walk."""
    p = 1.0
    for k in range(1, last + 1):
        p *= verts[k, F_COS]
    return p


@jit_noalloc
def _record_term(terms, seed_sums, depth, weighted, density):
    """Add one camera-side estimate to a sample's per-depth terms and to its seed sums (S_1, S_2)."""
    if depth > terms.shape[0]:
        return
    for c in range(3):
        terms[depth - 1, c] += weighted[c]
    m = rgb_mean(weighted)
    seed_sums[0] += m * m * density
    seed_sums[1] += m * m * density * density * (2.0 * math.pi) ** (depth - 1)


@jit_noalloc
def _debug_add(images, index, row, col, value):
    for c in range(3):
        images[index, row, col, c] += value[c]


@jit_noalloc
def trace_sample(scene, key, row, col, cam, light, nee, ratios, ones, stack, tag, param, light_only,
                 splat, debug_depth, debug_weighted, debug_unweighted, debug_splat_weighted,
                 debug_splat_unweighted, terms, seed_sums):
    """One BDPT pixel sample: ``(camera-side estimate, rays, dropped splats)``; splats go to ``splat``.

    With ``terms`` of ``D > 0`` rows ([D, 3], zeroed by the caller) the camera-side estimates
    are also split by path length (row ``d - 1``: ``d`` segments) and ``seed_sums`` [4] gets
    the seed's sums ``S_1 = sum c^2 p~``, ``S_2 = sum c^2 p~^2 (2 pi)^j`` over them (``c`` the
    weighted estimate, RGB mean; ``p~`` the random-walk density of its path from the eye,
    ``j`` its reflections), ``w(omega_eye, omega_1)`` of the camera walk and the triangle of
    its first hit (-1: none).
    """
    with_terms = terms.shape[0] > 0
    max_depth = scene.max_depth
    cap_cam = MAX_VERTICES if max_depth < 0 else min(MAX_VERTICES, max_depth + 1)
    cap_light = MAX_VERTICES if max_depth < 0 else min(MAX_VERTICES, max_depth)
    if light_only:
        n_cam, rays = 1, 0
    else:
        n_cam, rays = camera_subpath(scene, key, row, col, cam, cap_cam, stack)
    n_light, light_rays = light_subpath(scene, mix64(key ^ LIGHT_STREAM), light, cap_light, stack)
    rays += light_rays
    if with_terms:
        seed_sums[2] = cam[1, F_COS] if n_cam >= 2 else 0.0
        seed_sums[3] = cam[1, TRI] if n_cam >= 2 else -1.0
    total = _BLACK
    dropped = 0
    for t in range(1, n_cam + 1):
        for s in range(0, n_light + 1):
            depth = s + t - 1
            if depth < 1 or (max_depth >= 0 and depth > max_depth):
                continue
            if t == 1:
                value, weight, r, c, traced = to_camera(scene, light, s, cam, stack, ratios, ones, tag, param,
                                                         light_only)
                rays += traced
                if weight <= 0.0:
                    continue
                weighted = vec.scale(value, weight)
                if not vec.is_finite(weighted):
                    dropped += 1
                    continue
                _debug_add(splat, 0, r, c, weighted)
                if depth <= debug_depth:
                    index = strategy_index(s, t)
                    _debug_add(debug_splat_weighted, index, r, c, weighted)
                    _debug_add(debug_splat_unweighted, index, r, c, value)
                continue
            if s == 0:
                value, weight = hit_emitter(scene, cam, t, light, ratios, ones, tag, param)
                end_density = 1.0
            elif s == 1:
                value, weight, traced, end_density, _ = next_event(scene, cam, t, nee, key, stack, ratios, ones,
                                                                    tag, param)
                rays += traced
            else:
                value, weight, traced, end_density, _ = connect(scene, light, s, cam, t, stack, ratios, ones, tag,
                                                                 param)
                rays += traced
            if weight <= 0.0:
                continue
            weighted = vec.scale(value, weight)
            total = vec.add(total, weighted)
            if with_terms and vec.is_finite(weighted):
                density = walk_density(cam, t - 2) * end_density * walk_density(light, s - 2)
                _record_term(terms, seed_sums, depth, weighted, density)
            if depth <= debug_depth and vec.is_finite(weighted):
                index = strategy_index(s, t)
                _debug_add(debug_weighted, index, row, col, weighted)
                _debug_add(debug_unweighted, index, row, col, value)
    return total, rays, dropped


@jit
def render_pass(scene, seed, sample_start, n_samples, tag, param, light_only, total, total_sq, count,
                block_splats, bad, rays, debug_depth, debug_weighted, debug_unweighted, debug_splat_weighted,
                debug_splat_unweighted, sample_terms, sample_seed):
    """Add samples ``sample_start ..`` of every pixel: camera side to the film, splats to ``block_splats``.

    ``block_splats`` is [B, H, W, 3] (B fixed blocks of consecutive pixels); the debug arrays
    are [S, H, W, 3] and [B, S, H, W, 3] with S = ``strategy_count(debug_depth)`` (S = 0 when
    ``debug_depth = 0``). ``bad`` / ``rays`` count per pixel. ``sample_terms`` [P, n_samples, D, 3]
    and ``sample_seed`` [P, n_samples, 4] (zeroed; P = 0 to skip) receive every sample's terms
    and seed sums (see :func:`trace_sample`).
    """
    _render_pass_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
                          scene.max_depth, scene.rr_depth, seed, sample_start, n_samples, tag, param, light_only,
                          total, total_sq, count, block_splats, bad, rays, debug_depth, debug_weighted,
                          debug_unweighted, debug_splat_weighted, debug_splat_unweighted, sample_terms, sample_seed)


@jit
def new_workspace():
    """One thread's scratch for BDPT samples: ``(stack, cam, light, nee, ratios, ones)``.

    The BVH traversal stack, the camera and light subpaths, the one-vertex subpath of
    next-event estimation, and the density-ratio buffers of :func:`renderer.kernels.bdpt_mis.mis_weight`.
    """
    return (new_stack(), new_subpath(), new_subpath(), np.zeros((1, N_FIELDS)), np.zeros(2 * MAX_VERTICES + 2),
            np.ones(2 * MAX_VERTICES + 2))


@jit_noalloc
def block_pixels(block, n_blocks, n_pixels):
    """``(first, end)`` of the flat pixel indices of fixed block ``block`` out of ``n_blocks``.

    A pass loops over blocks in parallel and over a block's pixels in order; each block has
    its own splat buffer, so the image does not depend on the thread count.
    """
    per_block = (n_pixels + n_blocks - 1) // n_blocks
    return block * per_block, min(n_pixels, (block + 1) * per_block)


@parallel_jit
def _render_pass_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, seed, sample_start,
                          n_samples, tag, param, light_only, total, total_sq, count, block_splats, bad, rays,
                          debug_depth, debug_weighted, debug_unweighted, debug_splat_weighted,
                          debug_splat_unweighted, sample_terms, sample_seed):
    # numba's parallel loops take flat tuples only: the scene is rebuilt inside the loop
    width = camera.width
    n_blocks = block_splats.shape[0]
    for b in prange(n_blocks):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        stack, cam, light, nee, ratios, ones = new_workspace()
        # np.int64: the prange index is uint64 in the parallel code, and the callee would compile twice
        first, end = block_pixels(np.int64(b), n_blocks, width * camera.height)
        splat = block_splats[b:b + 1]
        splat_weighted, splat_unweighted = debug_splat_weighted[b], debug_splat_unweighted[b]
        with_terms = sample_terms.shape[0] > 0
        no_terms, no_seed = np.zeros((0, 3)), np.zeros(4)
        for pixel in range(first, end):
            row, col = pixel // width, pixel % width
            for s in range(sample_start, sample_start + n_samples):
                key = sample_key(seed, pixel, s)
                terms = sample_terms[pixel, s - sample_start] if with_terms else no_terms
                seed_sums = sample_seed[pixel, s - sample_start] if with_terms else no_seed
                value, traced, dropped = trace_sample(scene, key, row, col, cam, light, nee, ratios, ones, stack,
                                                      tag, param, light_only, splat, debug_depth, debug_weighted,
                                                      debug_unweighted, splat_weighted, splat_unweighted, terms,
                                                      seed_sums)
                rays[pixel] += traced
                bad[pixel] += dropped
                if not add_sample(total, total_sq, count, row, col, value):
                    bad[pixel] += 1
                    add_sample(total, total_sq, count, row, col, _BLACK)
