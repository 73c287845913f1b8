"""BDPT for the combined renderer: per-pixel sample counts, contributions split by what ray bundles can do.

The strategies are BDPT's own (:mod:`renderer.kernels.bdpt`: the same walks, connections and
MIS weights); this kernel differs in what it records of each weighted strategy estimate
``c = w_st * value`` of a path ``z``:

* **class**: *emission* for a path of one segment (an emitter seen directly, ``s + t = 2``),
  which the combined renderer takes from the ray bundles' stratified emission image alone;
  *specular* when an interior vertex of ``z`` went on through an ideal-mirror
  lobe (a camera walk vertex ``1 .. t-2`` or a light walk vertex ``1 .. s-2`` with
  ``delta = 1``); else *direct* for a path of two segments (the light one surface reflects
  to the camera, a term of its own that the combined renderer weighs against the ray
  bundles' first shot at the eye) and *smooth* for a longer one. Ray bundles draw global
  directions, so their density of a specular path is zero (docs/raybundle.md): the combined
  renderer gives those to BDPT alone and weights only the smooth class (docs/combined.md,
  eq. (C.1)). With ``glossy_first_specular``, a smooth path of three or more segments is
  split at its vertex next to the light by the BSDF's lobes there: the share ``f_L / f`` of
  its Lambertian lobes (:func:`renderer.kernels.bsdf.lambertian_eval`, per channel) stays
  smooth and the rest, the light first reflected by a glossy lobe, is *specular*. The ray
  bundles built with ``glossy_first=False`` leave out exactly that rest (their first-shot
  source holds the Lambertian lobes only), so it is BDPT's alone as well (docs/combined.md,
  *Light reflected first by a glossy surface*).
  With ``mirror_prefix`` the mirrors that lead the camera walk (:func:`renderer.kernels.mirror.leading_mirrors`)
  are seen through, as the ray bundles built with ``through_mirrors`` see them: they count
  neither as the interior mirror vertices above nor as segments of the class (an emitter
  seen in a mirror is *emission*, a surface seen in it lit directly is *direct*), since
  both techniques make those paths.
* **the seed weight** (THEORY.md section 5, docs/combined.md eq. (C.5)), through the core's
  :func:`misseries.kernels.weights.seed_path_weights`. A camera sample is one path of the
  seed: its sums ``S_1 = sum c^2 p~`` and ``S_2 = sum c^2 p~^2 (2 pi)^j`` over its connected
  paths (``c`` an estimate, RGB mean, ``p~`` the random-walk density ``prod f |cos|`` of its
  path from the eye, ``j`` its reflections; the convention of :mod:`renderer.adapters.bdpt`)
  give ``v_k = N_k / S_k`` and one weight for everything the sample carries. A light-tracing
  splat is a path of its own (one term).

Pixel ``p`` takes samples ``start[p] .. start[p] + count[p] - 1`` (keys of ``(seed, p, s)``),
so counts may differ per pixel; the pass's blocks of pixels are given (``bounds``), so that the
caller can make them hold equal numbers of samples. Camera-side estimates land in
``camera[kind]`` of their pixel, splats in ``block_splats[b, kind]`` of their block (fixed
order for given blocks, thread-count independent),
with ``kind`` in :data:`SMOOTH`, :data:`SPECULAR`, :data:`EMISSION`, :data:`DIRECT`, :data:`SEED` (the
seed-weighted estimate of all four classes). ``seed_weight[p] += (w_1 mean(c), mean(c))`` of the camera-side estimates gives the
contribution-weighted mean seed weight per pixel. Non-finite estimates are dropped and counted.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from misseries.kernels.weights import seed_path_weights
from renderer.scene.model import DIFFUSE

from . import vec
from .bdpt import (LIGHT_STREAM, connect, hit_emitter, local_direction, new_workspace, next_event,
                   rgb_mean, to_camera, walk_density)
from .bdpt_walk import DELTA, MAX_VERTICES, camera_subpath, incoming, light_subpath, material, position
from .bsdf import bsdf_eval, lambertian_eval
from .data import KernelScene
from .jit import jit, jit_noalloc, parallel_jit
from .materials import kind_of
from .mirror import leading_mirrors
from .rng import mix64, sample_key

SMOOTH, SPECULAR, EMISSION, DIRECT, SEED = 0, 1, 2, 3, 4
_BLACK = (0.0, 0.0, 0.0)
KINDS = 5
PREFIX_KINDS = 4  # the classes the prefix weights keep: every kind but SEED, the last (arrays of 4 suffice)
_TWO_PI = 2.0 * math.pi


@jit_noalloc
def _light_to_camera_density(mats, light, s, eye):
    """``f |cos|`` of light vertex ``s - 1`` seen from the eye (cosine on its light side)."""
    if s < 2:
        return 1.0
    d = vec.normalize(vec.sub(eye, position(light, s - 1)))
    wi = local_direction(light, s - 1, d)
    wo = local_direction(light, s - 1, incoming(light, s - 1))
    f = bsdf_eval(mats, material(light, s - 1), wi, wo)
    return (f[0] + f[1] + f[2]) / 3.0 * abs(wo[2])


@jit_noalloc
def _mirror_flags(verts, n, lead, flags):
    """``flags[k]``: some vertex ``lead + 1 .. k`` of the walk went on through a mirror lobe."""
    for k in range(min(n, lead + 1)):
        flags[k] = False
    for k in range(lead + 1, n):
        flags[k] = flags[k - 1] or verts[k, DELTA] != 0.0


@jit_noalloc
def _share(f_l, f):
    """Per channel ``f_l / f``, 1 where ``f`` is zero."""
    return (f_l[0] / f[0] if f[0] > 0.0 else 1.0, f_l[1] / f[1] if f[1] > 0.0 else 1.0,
            f_l[2] / f[2] if f[2] > 0.0 else 1.0)


@jit_noalloc
def _lambertian_share(mats, cam, t, light, s, nee, eye):
    """Per channel, the share ``f_L / f`` of the Lambertian lobes in the BSDF at the path's vertex next to the light.

    For the path of strategy ``(s, t)`` (three or more segments) that vertex is light vertex 1
    when the light walk has one (``s >= 2``), else the camera vertex the light sample
    connects to (``s = 1``) or the one before the emitter the camera walk hit (``s = 0``); its
    two directions are towards the light point and towards the next vertex on the way to the
    camera. 1 at a diffuse vertex and where ``f`` is zero.
    """
    if s >= 2:
        verts, k = light, 1
        to_light = incoming(light, 1)
        if s >= 3:
            onwards = position(light, 2)
        elif t >= 2:
            onwards = position(cam, t - 1)
        else:
            onwards = eye
    elif s == 1:
        verts, k = cam, t - 1
        to_light = vec.normalize(vec.sub(position(nee, 0), position(cam, t - 1)))
        onwards = position(cam, t - 2)
    else:
        verts, k = cam, t - 2
        to_light = vec.normalize(vec.sub(position(cam, t - 1), position(cam, t - 2)))
        onwards = position(cam, t - 3)
    m = material(verts, k)
    if kind_of(mats, m) == DIFFUSE:
        return 1.0, 1.0, 1.0
    wi = local_direction(verts, k, vec.normalize(vec.sub(onwards, position(verts, k))))
    wo = local_direction(verts, k, to_light)
    return _share(lambertian_eval(mats, m, wi, wo), bsdf_eval(mats, m, wi, wo))


@jit_noalloc
def _lambertian_share_of(mats, verts, k, towards, f):
    """:func:`_lambertian_share` at vertex ``k`` of ``verts`` where a strategy evaluated ``f`` already.

    ``f`` is the BSDF value there for the vertex's incoming direction and the one to the point
    ``towards`` (the connections of ``s = 1`` and ``s = 2``): only the Lambertian lobes are
    evaluated again.
    """
    m = material(verts, k)
    if kind_of(mats, m) == DIFFUSE:
        return 1.0, 1.0, 1.0
    wi = local_direction(verts, k, incoming(verts, k))
    wo = local_direction(verts, k, vec.normalize(vec.sub(towards, position(verts, k))))
    return _share(lambertian_eval(mats, m, wi, wo), f)


@jit_noalloc
def _seed_weight(sum_bdpt, sum_bundles, n_bdpt, n_bundles, scratch):
    """BDPT's seed weight ``v_1 / (v_1 + v_2)``, ``v_k = N_k / S_k`` (eq. (C.5)), by the core's kernel.

    ``scratch`` is ``(pdfs [2, 1, 1], terms [1, 1], counts [2], length [1], out [2, 1])``; the
    sums enter as one term of value 1 and density ``1 / S_k``, whose sum is exactly ``S_k``.
    """
    pdfs, terms, counts, length, out = scratch
    carries = sum_bdpt > 0.0 and sum_bundles > 0.0 and math.isfinite(sum_bdpt) and math.isfinite(sum_bundles)
    pdfs[0, 0, 0] = 1.0 / sum_bdpt if carries else 1.0
    pdfs[1, 0, 0] = 1.0 / sum_bundles if carries else 1.0
    terms[0, 0] = 1.0 if carries else 0.0
    counts[0], counts[1] = n_bdpt, n_bundles
    length[0] = 1
    seed_path_weights(pdfs, terms, counts, length, out)
    return out[0, 0]


@jit_noalloc
def _add(images, kind, row, col, value, scale):
    for c in range(3):
        images[kind, row, col, c] += value[c] * scale


@jit_noalloc
def combined_sample(scene, key, row, col, cam, light, nee, ratios, ones, stack, tag, param, n_bdpt_image, n_bundles,
                    glossy_first_specular, mirror_prefix, seed_weighted, keep_emission, mirror_cam, mirror_light,
                    scratch, camera, splat, seed_weight):
    """One pixel sample into ``camera[kind]`` and ``splat[kind]``; returns ``(rays, dropped)``.

    The seed weight (its sums, densities and class) is computed only when ``seed_weighted``, and
    the class *emission* only when ``keep_emission``.
    """
    mats, max_depth = scene.materials, scene.max_depth
    cap_cam = MAX_VERTICES if max_depth < 0 else min(MAX_VERTICES, max_depth + 1)
    cap_light = MAX_VERTICES if max_depth < 0 else min(MAX_VERTICES, max_depth)
    n_cam, rays = camera_subpath(scene, key, row, col, cam, cap_cam, stack)
    n_light, light_rays = light_subpath(scene, mix64(key ^ LIGHT_STREAM), light, cap_light, stack)
    rays += light_rays
    lead = leading_mirrors(scene, cam, n_cam) if mirror_prefix else 0  # mirrors the ray bundles see through
    _mirror_flags(cam, n_cam, lead, mirror_cam)
    _mirror_flags(light, n_light, 0, mirror_light)
    eye = (scene.camera.frame[0, 0], scene.camera.frame[0, 1], scene.camera.frame[0, 2])
    # the share at light vertex 1 of every strategy with s >= 3 (its directions are the light walk's own)
    deep_share = (1.0, 1.0, 1.0)
    if glossy_first_specular and n_light >= 3:
        deep_share = _lambertian_share(mats, cam, 1, light, 3, nee, eye)
    dropped = 0
    sample = (0.0, 0.0, 0.0)
    sum_bdpt, sum_bundles = 0.0, 0.0
    for t in range(1, n_cam + 1):
        for s in range(0, n_light + 1):
            depth = s + t - 1
            if depth < 1 or (max_depth >= 0 and depth > max_depth):
                continue
            seen = depth - (lead if t >= 2 else 0)  # segments after the leading mirrors (t = 1 sees none)
            if seen == 1 and not keep_emission:
                continue
            r, c = row, col
            end_density = 1.0
            traced = 0
            f_first = _BLACK  # the BSDF value at the vertex next to the light, where the strategy has it
            if t == 1:
                value, weight, r, c, traced = to_camera(scene, light, s, cam, stack, ratios, ones, tag, param,
                                                         False)
                if seed_weighted:
                    end_density = _light_to_camera_density(mats, light, s, eye)
            elif s == 0:
                value, weight = hit_emitter(scene, cam, t, light, ratios, ones, tag, param)
            elif s == 1:
                value, weight, traced, end_density, f_first = next_event(scene, cam, t, nee, key, stack, ratios,
                                                                          ones, tag, param)
            else:
                value, weight, traced, end_density, f_first = connect(scene, light, s, cam, t, stack, ratios, ones,
                                                                       tag, param)
            rays += traced
            if weight <= 0.0:
                continue
            estimate = vec.scale(value, weight)
            if not vec.is_finite(estimate):
                dropped += 1
                continue
            specular = (t >= 3 and mirror_cam[t - 2]) or (s >= 3 and mirror_light[s - 2])
            kind = EMISSION if seen == 1 else (SPECULAR if specular else (DIRECT if seen == 2 else SMOOTH))
            glossy = (0.0, 0.0, 0.0)  # the part first reflected by a glossy lobe, specular with the split
            if glossy_first_specular and kind == SMOOTH:
                if s >= 3:
                    share = deep_share
                elif s == 0:
                    share = _lambertian_share(mats, cam, t, light, s, nee, eye)
                elif s == 1:
                    share = _lambertian_share_of(mats, cam, t - 1, position(nee, 0), f_first)
                else:  # light vertex 1, connected to camera vertex t - 1 (t = 1 makes two segments: direct)
                    share = _lambertian_share_of(mats, light, 1, position(cam, t - 1), f_first)
                lambertian = vec.mul(estimate, share)
                glossy = vec.sub(estimate, lambertian)
                estimate = lambertian
            split = not vec.is_black(glossy)  # a Lambertian vertex has no glossy part
            if t == 1:
                _add(splat, kind, r, c, estimate, 1.0)
                if split:
                    _add(splat, SPECULAR, r, c, glossy, 1.0)
            else:
                _add(camera, kind, row, col, estimate, 1.0)
                if split:
                    _add(camera, SPECULAR, row, col, glossy, 1.0)
            if not seed_weighted:
                continue
            whole = vec.add(estimate, glossy)
            density = walk_density(cam, t - 2) * end_density * walk_density(light, s - 2)
            m = rgb_mean(whole)
            s_bdpt = m * m * density
            s_bundles = s_bdpt * density * _TWO_PI ** (depth - 1)
            if t == 1:
                w = _seed_weight(s_bdpt, s_bundles, n_bdpt_image[r, c], n_bundles, scratch)
                _add(splat, SEED, r, c, whole, w)
            else:
                sample = vec.add(sample, whole)
                sum_bdpt += s_bdpt
                sum_bundles += s_bundles
    if seed_weighted:
        w = _seed_weight(sum_bdpt, sum_bundles, n_bdpt_image[row, col], n_bundles, scratch)
        _add(camera, SEED, row, col, sample, w)
        mean = rgb_mean(sample)
        seed_weight[row, col, 0] += w * mean
        seed_weight[row, col, 1] += mean
    return rays, dropped


@jit
def combined_pass(scene, seed, start, count, bounds, tag, param, n_bdpt_image, n_bundles, glossy_first_specular,
                  mirror_prefix, seed_weighted, keep_emission, camera, block_splats, seed_weight, bad, rays):
    """Add samples ``start[p] .. start[p] + count[p] - 1`` of every pixel ``p`` (flat row-major index).

    Block ``b`` holds the pixels ``bounds[b] .. bounds[b + 1] - 1``. ``camera`` is [K, H, W, 3]
    and ``block_splats`` [B, K, H, W, 3], with K = KINDS, or PREFIX_KINDS without
    ``seed_weighted``; ``seed_weight`` is [H, W, 2]; ``n_bdpt_image``
    [H, W] and ``n_bundles`` are the seed weights' ``N_1`` per pixel and ``N_2``;
    ``glossy_first_specular`` puts the paths first reflected by a non-Lambertian surface in the
    specular class and ``mirror_prefix`` sees through the mirrors that lead the camera walk
    (the module's docstring); ``keep_emission`` renders the class *emission* (the prefix
    weights take it from the ray bundles alone, and its light-tracing strategy costs a shadow
    ray a sample); ``seed_weighted`` computes the seed class and
    weights (the prefix weights need neither: their cost was a fifth of a sample). ``bad`` /
    ``rays`` count per pixel.
    """
    _combined_pass_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
                            scene.max_depth, scene.rr_depth, seed, start, count, bounds, tag, param, n_bdpt_image,
                            n_bundles, glossy_first_specular, mirror_prefix, seed_weighted, keep_emission, camera,
                            block_splats, seed_weight, bad, rays)


@parallel_jit
def _combined_pass_parallel(mesh, materials, emitters, bvh, lights, camera_data, max_depth, rr_depth, seed, start,
                            count, bounds, tag, param, n_bdpt_image, n_bundles, glossy_first_specular, mirror_prefix,
                            seed_weighted, keep_emission, camera, block_splats, seed_weight, bad, rays):
    width = camera_data.width
    n_blocks = block_splats.shape[0]
    for b in prange(n_blocks):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera_data, max_depth, rr_depth)
        stack, cam, light, nee, ratios, ones = new_workspace()
        first, end = bounds[b], bounds[b + 1]
        mirror_cam = np.zeros(MAX_VERTICES, dtype=np.bool_)
        mirror_light = np.zeros(MAX_VERTICES, dtype=np.bool_)
        scratch = (np.zeros((2, 1, 1)), np.zeros((1, 1)), np.zeros(2), np.zeros(1, dtype=np.int64), np.zeros((2, 1)))
        splat = block_splats[b]
        for pixel in range(first, end):
            row, col = pixel // width, pixel % width
            for s in range(start[pixel], start[pixel] + count[pixel]):
                key = sample_key(seed, pixel, s)
                traced, dropped = combined_sample(scene, key, row, col, cam, light, nee, ratios, ones, stack, tag,
                                                  param, n_bdpt_image, n_bundles, glossy_first_specular,
                                                  mirror_prefix, seed_weighted, keep_emission, mirror_cam,
                                                  mirror_light, scratch, camera, splat, seed_weight)
                rays[pixel] += traced
                bad[pixel] += dropped
