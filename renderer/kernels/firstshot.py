"""The first shot of the ray-bundle iteration: direct light by light sampling, computed once.

A uniform global direction finds a small lamp rarely, so the iteration's direct light
arrives as rare spikes. The first shot (docs/raybundle.md, *First shot*) computes it once
by sampling the lights instead and lets the iteration transport only what is reflected
after the first bounce. Each *pair* of samples is one light sample (a point on the lights,
shadow ray: :func:`_light_sample_ray`) and one cosine-weighted direction (a ray that may find a
light: :func:`_cosine_sample`), weighted as draws of their half-and-half mixture: with
``pdf_w = (p_light + p_cos) / 2``, ``mean Le g / pdf_w`` over equally many samples of each is
the balance heuristic's estimate of ``int Le g dw``, which unlike light sampling alone keeps
a finite variance near the creases of a room, where ``1 / p_light`` has no bound. The light
samples' shadow rays of a few pairs go through the tree together, as a packet
(:func:`renderer.kernels.packet.packet_any_hit`, which answers each as ``any_hit`` would).

* :func:`eye_first_shot` -- at every fixed primary hit, ``M`` pairs give the reflected
  direct radiance towards the eye (sharp shadows) and the direct parts of the incoming
  terms (eq. 5.4, 5.6);
* :func:`patch_first_shot` -- at every patch, ``K`` fixed pairs from points spread over the
  patch: their directions, ``Le / pdf_w`` (zero when shadowed) and ``pdf_w``;
* :func:`first_shot_reflected` -- the radiance (and incoming terms) those samples reflect
  towards a direction, with the patch's BSDF: the source term of the iteration (eq. 5.5).
  The BSDF is evaluated per sample, so glossy patches reflect their first shot towards
  each new global direction correctly.

Pair ``k`` of one point uses the ``k``-th point of a randomly shifted additive recurrence in
three dimensions: each point alone is uniform, so every sample is unbiased, and together
they are spread more evenly than independent ones.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from renderer.scene.model import DIFFUSE

from . import vec
from .bsdf import bsdf_eval, cosine_hemisphere, lambertian_eval
from .bvh import new_stack
from .data import KernelScene
from .frame import frame_from_normal, to_local, to_world
from .geometry import offset_origin, sample_triangle_barycentrics, surface_point
from .jit import jit, jit_noalloc, parallel_jit
from .lattice import lattice_patch
from .lights import emitted, first_light_hit, light_pdf_a, sample_light_point
from .materials import kind_of, twosided_of
from .packet import LANES, clear_lane, new_packet, packet_any_hit, set_ray
from .rng import sample_key, uniform

TWO_PI = 2.0 * math.pi
_SHADOW_EPS = 1e-6  # shadow rays stop this relative distance short of the light point
# Additive recurrence of the plastic-number family in 3D: frac(shift + k * alpha)
_PHI3 = 1.2207440845522950
_ALPHA = (1.0 / _PHI3, 1.0 / _PHI3**2, 1.0 / _PHI3**3)
_EYE_STREAM = 2**41  # the "pixel" offset of the first shot's random numbers at the eye
_PATCH_STREAM = 2**42  # ... and at the patches
_EYE_BLOCKS = 256  # blocks of eye samples the threads share out (each with its own scratch)
_PATCH_BLOCKS = 256  # ... and of patches


@jit_noalloc
def _spread(k, s0, s1, s2):
    """Point ``k`` of the shifted recurrence: three uniforms."""
    a = s0 + k * _ALPHA[0]
    b = s1 + k * _ALPHA[1]
    c = s2 + k * _ALPHA[2]
    return a - math.floor(a), b - math.floor(b), c - math.floor(c)


@jit_noalloc
def _cosine_pdf_w(n_g, two_sided, w):
    """Density of the cosine technique: about ``n_g`` (both sides if two-sided)."""
    c = vec.dot(n_g, w)
    if two_sided:
        return abs(c) / TWO_PI
    return c / math.pi if c > 0.0 else 0.0


@jit_noalloc
def _light_pdf_w(scene, tri, x, p, n_g_light):
    """Solid-angle density with which light sampling from ``x`` picks point ``p`` of triangle ``tri``."""
    pdf_a = light_pdf_a(scene, tri)
    to_light = vec.sub(p, x)
    dist2 = vec.dot(to_light, to_light)
    cos_light = abs(vec.dot(n_g_light, to_light)) / math.sqrt(dist2) if dist2 > 0.0 else 0.0
    return pdf_a * dist2 / cos_light if cos_light > 0.0 else 0.0


@jit_noalloc
def _light_sample_ray(scene, x, n_g, two_sided, u0, u1, u2):
    """A point on the lights (by power, then area) seen from ``x``, up to its shadow ray.

    Returns ``(w, Le, pdf_w, origin, direction, t_max)``: the sample as it is when the shadow
    ray ``origin + t direction``, t in (0, t_max), is clear (``Le`` is zero when it is not);
    ``pdf_w`` is the mixture's, 0 when the sample carries nothing, and then there is no shadow
    ray to trace.
    """
    black = (0.0, 0.0, 0.0)
    mesh = scene.mesh
    tri, lp, ln_g, ln_s, pdf_a = sample_light_point(scene, u0, u1, u2)
    if tri < 0 or pdf_a <= 0.0:
        return black, black, 0.0, x, black, 0.0
    to_light = vec.sub(lp, x)
    dist2 = vec.dot(to_light, to_light)
    if dist2 <= 0.0:
        return black, black, 0.0, x, black, 0.0
    w = vec.scale(to_light, 1.0 / math.sqrt(dist2))
    le = emitted(scene.emitters.radiance, mesh.emitter[tri], ln_s, vec.neg(w))
    p_light = _light_pdf_w(scene, tri, x, lp, ln_g)
    if vec.is_black(le) or p_light <= 0.0 or vec.dot(n_g, w) == 0.0:
        return black, black, 0.0, x, black, 0.0
    origin = offset_origin(x, n_g, w)
    segment = vec.sub(offset_origin(lp, ln_g, vec.neg(w)), origin)
    length = vec.length(segment)
    if length <= 0.0:
        return black, black, 0.0, x, black, 0.0
    pdf = 0.5 * (p_light + _cosine_pdf_w(n_g, two_sided, w))
    return w, le, pdf, origin, vec.scale(segment, 1.0 / length), length * (1.0 - _SHADOW_EPS)


@jit_noalloc
def _cosine_sample(scene, x, n_g, two_sided, u0, u1, u2, stack):
    """A cosine-weighted direction about ``n_g`` and the light it finds first: ``(w, Le, pdf_w)``.

    A uniform ``u0`` chooses the side of a two-sided surface; ``Le`` is zero when the ray
    finds no light, ``pdf_w`` the mixture's (0 when the sample carries nothing).
    """
    black = (0.0, 0.0, 0.0)
    mesh = scene.mesh
    local = cosine_hemisphere(u1, u2)
    normal = n_g
    if two_sided and u0 < 0.5:
        normal = vec.neg(n_g)
    w = to_world(frame_from_normal(normal), local)
    p_cos = _cosine_pdf_w(n_g, two_sided, w)
    if p_cos <= 0.0:
        return black, black, 0.0
    tri, t, b1, b2 = first_light_hit(scene, offset_origin(x, n_g, w), w, stack)
    if tri < 0:
        return w, black, 0.5 * p_cos
    lp, ln_g, ln_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
    le = emitted(scene.emitters.radiance, mesh.emitter[tri], ln_s, vec.neg(w))
    return w, le, 0.5 * (p_cos + _light_pdf_w(scene, tri, x, lp, ln_g))


@jit_noalloc
def _on_side(n_g, side, w):
    """Whether ``w`` points into the hemisphere of side ``side`` (0 front, 1 back) of ``n_g``."""
    s = vec.dot(n_g, w)
    return s > 0.0 if side == 0 else s < 0.0


@jit
def eye_first_shot(scene, eye, rows, done, total, seed, radiance, incoming_rw, incoming_rb, moment):
    """Direct light at the fixed primary hits ``rows``: their sample pairs ``done .. total - 1`` added to the first ``done``.

    Per eye sample ``s``: ``radiance[s] = mean f(w_eye, w) cos_s Le / pdf_w`` (eq. 5.4; times the
    reflectance of the mirrors the eye sees the hit through, ``eye.throughput``),
    ``incoming_rw[s] = mean Le^2 / pdf_w / 2pi`` and ``incoming_rb[s] = mean Le^2 / pdf_w``
    over the samples arriving on the side the eye sees: the direct parts of ``I_1, I_2``
    (eq. 5.6), and ``moment[s]`` the mean square of the samples' values (RGB means of the
    radiance terms; the light-sample spread the combined renderer reads: ``(moment - mean^2) /
    (2 total)`` is the variance of the mean of independent samples, which the well-spread pairs
    beat); means over ``total`` pairs, the rows' values holding the means of their first
    ``done`` (ignored for ``done = 0``). Pair ``k`` of a hit is always the same, so a first
    shot refined from ``done`` pairs equals one of ``total`` pairs at once up to rounding.
    Emission seen directly is not included (it stays in ``eye.emission``).
    """
    _eye_first_shot_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
                             scene.max_depth, scene.rr_depth, eye, rows, done, total, seed, radiance, incoming_rw,
                             incoming_rb, moment)


@parallel_jit
def _eye_first_shot_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, eye, rows, done,
                             total, seed, radiance, incoming_rw, incoming_rb, moment):
    n_rows = rows.shape[0]
    n_blocks = min(n_rows, _EYE_BLOCKS)
    for b in prange(n_blocks):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        stack, shadow = new_stack(), new_packet()
        light = np.zeros((LANES, 7))  # per lane: w, Le, pdf_w of a light sample (its ray is in ``shadow``)
        for i in range(b * n_rows // n_blocks, (b + 1) * n_rows // n_blocks):
            _eye_sample_first_shot(scene, eye, done, total, seed, rows[i], stack, shadow, light, radiance,
                                   incoming_rw, incoming_rb, moment)


@jit
def _eye_sample_first_shot(scene, eye, done, total, seed, s, stack, shadow, light, radiance, incoming_rw, incoming_rb,
                           moment):
    """Row ``s`` of :func:`eye_first_shot`; ``shadow`` and ``light`` are scratch (a packet, its lanes' samples)."""
    if done == 0:
        moment[s] = 0.0
        for c in range(3):
            radiance[s, c] = 0.0
            incoming_rw[s, c] = 0.0
            incoming_rb[s, c] = 0.0
    if eye.patch[s] < 0:
        return
    side = eye.side[s]
    n_g = vec.row(eye.normal_g, s)
    x = vec.row(eye.position, s)
    m = scene.mesh.material[eye.triangle[s]]
    frame = frame_from_normal(vec.row(eye.normal_s, s))
    wi = to_local(frame, vec.row(eye.to_eye, s))
    mirrored = vec.row(eye.throughput, s)  # the reflectance of the mirrors the eye sees the hit through
    key = sample_key(seed, _EYE_STREAM + s, 0)
    s0, s1, s2 = uniform(key, 0), uniform(key, 1), uniform(key, 2)
    kept = 2.0 * done  # the sums so far
    rad = vec.scale(vec.row(radiance, s), kept)
    second = moment[s] * kept
    squared = vec.scale(vec.row(incoming_rb, s), kept)
    side_normal = n_g if side == 0 else vec.neg(n_g)
    for first in range(done, total, LANES):  # LANES pairs at a time: their light samples' shadow rays as a packet
        last = min(first + LANES, total)
        n_rays = 0
        for lane in range(LANES):
            clear_lane(shadow, lane)
            light[lane, 6] = 0.0
            if first + lane < last:
                u0, u1, u2 = _spread(first + lane, s0, s1, s2)
                w, le, pdf_w, origin, direction, t_max = _light_sample_ray(scene, x, side_normal, False, u0, u1, u2)
                if pdf_w > 0.0:
                    set_ray(shadow, lane, origin, direction, t_max)
                    n_rays += 1
                    for c in range(3):
                        light[lane, c], light[lane, 3 + c] = w[c], le[c]
                    light[lane, 6] = pdf_w
        if n_rays > 0:
            packet_any_hit(scene.bvh, shadow, stack)
        for k in range(2 * first, 2 * last):  # in the order of the pairs, so the sums are those of one at a time
            lane = k // 2 - first
            if k % 2 == 0:
                pdf_w = light[lane, 6]
                w = (light[lane, 0], light[lane, 1], light[lane, 2])
                le = (0.0, 0.0, 0.0) if shadow.best_j[lane] >= 0 else (light[lane, 3], light[lane, 4], light[lane, 5])
            else:
                u0, u1, u2 = _spread(k // 2, s0, s1, s2)
                w, le, pdf_w = _cosine_sample(scene, x, side_normal, False, u0, u1, u2, stack)
            if pdf_w <= 0.0 or not _on_side(n_g, side, w):
                continue
            wo = to_local(frame, w)
            f = vec.mul(bsdf_eval(scene.materials, m, wi, wo), mirrored)
            value = vec.scale(vec.mul(f, le), abs(wo[2]) / pdf_w)
            rad = vec.add(rad, value)
            second += ((value[0] + value[1] + value[2]) / 3.0) ** 2
            squared = vec.add(squared, vec.scale(vec.mul(le, le), 1.0 / pdf_w))
    moment[s] = second / (2 * total)
    for c in range(3):
        radiance[s, c] = rad[c] / (2 * total)
        incoming_rw[s, c] = squared[c] / (2 * total * TWO_PI)
        incoming_rb[s, c] = squared[c] / (2 * total)


@jit_noalloc
def _patch_cell(n, local):
    """``(i, j, down)`` of local patch ``local`` of an ``n``-lattice (inverse of lattice_patch)."""
    i = 0
    while i + 1 < n and lattice_patch(n, i + 1, 0, 0) <= local:
        i += 1
    rest = local - lattice_patch(n, i, 0, 0)
    return i, rest // 2, rest % 2


@jit_noalloc
def _point_in_patch(n, i, j, down, u1, u2):
    """Barycentrics on the parent triangle of a point uniform on patch ``(i, j, down)``."""
    c1, c2 = sample_triangle_barycentrics(u1, u2)
    c0 = 1.0 - c1 - c2
    if down == 0:  # corners (i, j), (i + 1, j), (i, j + 1)
        return (i + c1) / n, (j + c2) / n
    # corners (i + 1, j + 1), (i, j + 1), (i + 1, j)
    return (i + c0 + c2) / n, (j + c0 + c1) / n


@parallel_jit
def patch_first_shot(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, bundle, seed,
                     direction, le_over_pdf, pdf_w):
    """``direction.shape[1]`` fixed samples (pairs of both techniques) per patch, from points spread over it.

    Sample ``k`` of patch ``p`` starts at a point uniform on the patch (stratified) and
    stores its direction, ``Le / pdf_w`` (zero when shadowed) and ``pdf_w`` (zero when it
    carries nothing). The light samples' shadow rays of ``LANES`` pairs go through the tree
    as a packet. Scene given flat, as numba's parallel loops need.
    """
    n_patches = direction.shape[0]
    n_blocks = min(n_patches, _PATCH_BLOCKS)
    for b in prange(n_blocks):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        stack, shadow = new_stack(), new_packet()
        for p in range(b * n_patches // n_blocks, (b + 1) * n_patches // n_blocks):
            _patch_samples(scene, bundle, seed, p, stack, shadow, direction, le_over_pdf, pdf_w)


@jit
def _patch_samples(scene, bundle, seed, p, stack, shadow, direction, le_over_pdf, pdf_w):
    """Row ``p`` of :func:`patch_first_shot`; ``shadow`` is a scratch packet."""
    mesh = scene.mesh
    tri = bundle.patch_triangle[p]
    n = bundle.tri_n[tri]
    i, j, down = _patch_cell(n, p - bundle.tri_patch_offset[tri])
    key = sample_key(seed, _PATCH_STREAM + p, 0)
    s0, s1, s2, s3, s4 = uniform(key, 0), uniform(key, 1), uniform(key, 2), uniform(key, 3), uniform(key, 4)
    two_sided = twosided_of(scene.materials, mesh.material[tri])
    n_samples = direction.shape[1]
    for first in range(0, n_samples, 2 * LANES):  # LANES pairs at a time
        n_rays = 0
        for lane in range(LANES):
            clear_lane(shadow, lane)
        for k in range(first, min(first + 2 * LANES, n_samples)):
            u0, u1, u2 = _spread(k // 2, s0, s1, s2)
            # the point on the patch: stratified in its own two dimensions (k / K and a second shift)
            v1 = (k + s3) / n_samples
            v2 = s4 + k * _ALPHA[0]
            b1, b2 = _point_in_patch(n, i, j, down, v1, v2 - math.floor(v2))
            x, n_g, _ = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
            if k % 2 == 0:
                w, le, pdf, origin, d, t_max = _light_sample_ray(scene, x, n_g, two_sided, u0, u1, u2)
                if pdf > 0.0:
                    set_ray(shadow, (k - first) // 2, origin, d, t_max)
                    n_rays += 1
            else:
                w, le, pdf = _cosine_sample(scene, x, n_g, two_sided, u0, u1, u2, stack)
            for c in range(3):
                direction[p, k, c] = w[c]
                le_over_pdf[p, k, c] = le[c] / pdf if pdf > 0.0 else 0.0
            pdf_w[p, k] = pdf
        if n_rays > 0:  # the shadowed light samples carry nothing
            packet_any_hit(scene.bvh, shadow, stack)
            for lane in range(LANES):
                if shadow.best_j[lane] >= 0:
                    for c in range(3):
                        le_over_pdf[p, first + 2 * lane, c] = 0.0


@jit_noalloc
def first_shot_reflected(materials, m, n_g, n_s, side, to_viewer, samples, p):
    """First-shot radiance and incoming terms leaving side ``side`` of patch ``p`` towards ``to_viewer``.

    Over the patch's samples arriving on that side: ``L = mean f cos_s Le / pdf_w``
    (eq. 5.5), ``I_1 = mean f cos_s Le^2 / pdf_w / 2pi`` and
    ``I_2 = 2pi mean f^2 cos_s^2 Le^2 / pdf_w`` (eq. 5.6). Returns three RGB tuples.
    """
    frame = frame_from_normal(n_s)
    wi = to_local(frame, to_viewer)
    if samples.lambertian[p] == 1:  # f does not depend on the viewer beyond its side
        row = 0 if wi[2] > 0.0 else 1
        c = samples.cached
        return ((c[p, side, row, 0], c[p, side, row, 1], c[p, side, row, 2]),
                (c[p, side, row, 3], c[p, side, row, 4], c[p, side, row, 5]),
                (c[p, side, row, 6], c[p, side, row, 7], c[p, side, row, 8]))
    return _reflected_by_samples(materials, m, n_g, frame, side, wi, samples, p, False)


@jit_noalloc
def _reflected_by_samples(materials, m, n_g, frame, side, wi, samples, p, lambertian_only):
    """:func:`first_shot_reflected` summed over the samples, the viewer ``wi`` in the local ``frame``.

    ``lambertian_only``: reflected by the material's Lambertian lobes alone
    (:func:`renderer.kernels.bsdf.lambertian_eval`).
    """
    direction, le_over_pdf, pdf_w = samples.direction, samples.le_over_pdf, samples.pdf_w
    rad = (0.0, 0.0, 0.0)
    rw = (0.0, 0.0, 0.0)
    rb = (0.0, 0.0, 0.0)
    n_samples = direction.shape[1]
    for k in range(n_samples):
        pdf = pdf_w[p, k]
        if pdf <= 0.0:
            continue
        w = (direction[p, k, 0], direction[p, k, 1], direction[p, k, 2])
        if not _on_side(n_g, side, w):
            continue
        wo = to_local(frame, w)
        f = lambertian_eval(materials, m, wi, wo) if lambertian_only else bsdf_eval(materials, m, wi, wo)
        if vec.is_black(f):
            continue
        cos_s = abs(wo[2])
        le_p = (le_over_pdf[p, k, 0], le_over_pdf[p, k, 1], le_over_pdf[p, k, 2])
        weighted = vec.scale(vec.mul(f, le_p), cos_s)  # f cos Le / pdf
        rad = vec.add(rad, weighted)
        squared = vec.scale(vec.mul(weighted, le_p), pdf)  # f cos Le^2 / pdf
        rw = vec.add(rw, squared)
        rb = vec.add(rb, vec.scale(vec.mul(squared, f), cos_s))  # f^2 cos^2 Le^2 / pdf
    inv = 1.0 / n_samples
    return vec.scale(rad, inv), vec.scale(rw, inv / TWO_PI), vec.scale(rb, TWO_PI * inv)


class PatchLightSamples(NamedTuple):
    """The fixed light samples of every patch; ``K = 0`` samples mean no first shot (plain iteration)."""

    direction: np.ndarray  # [P, K, 3] unit direction from the sample's patch point to the light point
    le_over_pdf: np.ndarray  # [P, K, 3] Le / pdf_w, zero when shadowed
    pdf_w: np.ndarray  # [P, K] solid-angle density, zero when the sample carries nothing
    lambertian: np.ndarray  # [P] 1 where the patch reflects its first shot by Lambertian lobes only: cached
    cached: np.ndarray  # [P, side, sign of the viewer's local z (0: +, 1: -), 9] eq. 5.5-5.6 of such a patch


def new_patch_samples(n_patches: int, n_pairs: int) -> PatchLightSamples:
    """Zeroed :class:`PatchLightSamples` of ``n_pairs`` sample pairs per patch (0: the plain iteration)."""
    n = 2 * n_pairs
    return PatchLightSamples(np.zeros((n_patches, n, 3)), np.zeros((n_patches, n, 3)), np.zeros((n_patches, n)),
                             np.zeros(n_patches, dtype=np.int8), np.zeros((n_patches, 2, 2, 9)))


@jit
def cache_lambertian(mesh, materials, bundle, samples, every_patch):
    """Fill ``samples.cached`` for the diffuse patches: eq. 5.5-5.6 for a viewer on either side of the shading normal.

    ``every_patch``: for every patch, by its Lambertian lobes alone (the source without the
    light first reflected by a glossy lobe, which the combined renderer leaves to BDPT); a
    diffuse patch's values are the same either way.
    """
    _cache_parallel(mesh, materials, bundle, samples.direction, samples.le_over_pdf, samples.pdf_w,
                    samples.lambertian, samples.cached, every_patch)


@parallel_jit
def _cache_parallel(mesh, materials, bundle, direction, le_over_pdf, pdf_w, lambertian, cached, every_patch):
    # the arrays come flat and the tuple is rebuilt inside the loop: numba's parallel loops
    # dropped the writes into the arrays of a tuple argument
    for p in prange(pdf_w.shape[0]):
        m = mesh.material[bundle.patch_triangle[p]]
        if kind_of(materials, m) != DIFFUSE and not every_patch:
            continue
        samples = PatchLightSamples(direction, le_over_pdf, pdf_w, lambertian, cached)
        n_g = (bundle.tri_normal[bundle.patch_triangle[p], 0], bundle.tri_normal[bundle.patch_triangle[p], 1],
               bundle.tri_normal[bundle.patch_triangle[p], 2])
        n_s = (bundle.patch_normal[p, 0], bundle.patch_normal[p, 1], bundle.patch_normal[p, 2])
        frame = frame_from_normal(n_s)
        for side in range(2):
            for row in range(2):
                wi = (0.0, 0.0, 1.0 if row == 0 else -1.0)
                # np.int64: the prange index is uint64 in the parallel code, and the callee would compile twice
                terms = _reflected_by_samples(materials, m, n_g, frame, side, wi, samples, np.int64(p), every_patch)
                for t in range(3):
                    for c in range(3):
                        cached[p, side, row, 3 * t + c] = terms[t][c]
        lambertian[p] = 1
