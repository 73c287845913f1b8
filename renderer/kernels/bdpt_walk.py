"""BDPT subpaths: the camera and light random walks, their vertices and their densities.

A subpath is a float64 array ``verts[k, field]``; vertex 0 is the camera (a pinhole) or the
point on a light, the next ones are surface points. Per vertex it stores position, normals
``n_g`` / ``n_s``, ``wi`` (world direction towards the previous vertex), the throughput
``beta`` of the walk up to and including that vertex, ``f_cos`` (the seed's photon-reflection
density ``w = f |cos|`` of the vertex towards the light, as seen from the eye, mean over RGB;
the reflectance for a delta lobe; used by :mod:`renderer.adapters.bdpt`) and two densities
*per unit area*:

* ``pdf_fwd`` -- the density with which this walk generated the vertex, *including* the
  Russian-roulette survival probability of the vertex before it;
* ``pdf_rev`` -- the density with which a walk coming from the other end would generate it
  from the next vertex of this walk (set once that next vertex exists), *without* roulette:
  the other walk's survival probability depends on its own vertex count, which differs per
  connection strategy, so the MIS code (:mod:`renderer.kernels.bdpt_mis`) multiplies it in.

A vertex whose walk went on through an ideal-mirror lobe has ``delta = 1``; its solid-angle
"density" is the lobe's selection probability, converted to area like any other (the delta
functions of the forward and reverse densities cancel in every ratio MIS takes).

Throughput and shading normals. The path tracer's integrand gives each path segment the
cosine of the *shading* normal at its camera-side end and of the *geometric* normal at its
light-side end (the latter is the area-to-solid-angle Jacobian). The camera walk follows
that order directly; the light walk runs the other way, so it multiplies its throughput by
``|cos_g / cos_s|`` of each outgoing direction and ``|cos_s / cos_g|`` of each incoming one
(Veach 1997, section 5.3: the adjoint BSDF with shading normals). Both walks then estimate
the same measurement as :mod:`renderer.kernels.path`.

Russian roulette. Vertex ``k`` of either walk (``k`` segments from its end) continues with
``q = rr_survival(mats, m, k, rr_depth)``: 1 below ``rr_depth``, else the material's largest
reflectance clamped to 0.95 -- a function of the vertex and its index only, so that the
reverse density of any connection strategy can include it (docs/bdpt.md eq. (B1)).

Random dimensions. Camera walk: 0-1 pixel jitter, then per surface vertex ``k >= 1`` the
seven numbers ``2 + 7 (k - 1) + (lobe, direction 2, roulette, light choice, light point 2)``;
the last three feed next-event connections (s = 1). Light walk (its own key): 0-4 emission,
then ``5 + 4 (k - 1) + (lobe, direction 2, roulette)``.
"""

from __future__ import annotations

import math

import numpy as np

from renderer.scene.model import BLEND

from . import vec
from .bsdf import bsdf_pdf, bsdf_sample
from .bvh import closest_hit
from .camera import camera_pdf_w, generate_ray
from .frame import frame_from_normal, to_local, to_world
from .geometry import offset_origin, surface_point
from .jit import jit, jit_inline, jit_noalloc
from .lights import sample_emission
from .materials import child_of, kind_of, reflectance_of, weight_of
from .rng import uniform

# fields of a vertex row
P, NG, NS, WI, BETA = 0, 3, 6, 9, 12
PDF_FWD, PDF_REV, DELTA, MAT, TRI, F_COS = 15, 16, 17, 18, 19, 20
N_FIELDS = 21

MAX_VERTICES = 256  # per subpath: a walk this long stops (survival <= 0.95 per vertex beyond rr_depth)
CAMERA_DIMS_PER_VERTEX = 7
LIGHT_DIMS_START = 5
LIGHT_DIMS_PER_VERTEX = 4
MAX_SURVIVAL = 0.95


@jit
def new_subpath():
    """An empty subpath array of :data:`MAX_VERTICES` rows."""
    return np.empty((MAX_VERTICES, N_FIELDS))


@jit_inline
def camera_nee_dims(k):
    """First of the three random dimensions of the next-event light point at camera vertex ``k``."""
    return 2 + CAMERA_DIMS_PER_VERTEX * (k - 1) + 4


@jit_inline
def position(verts, k):
    return verts[k, P], verts[k, P + 1], verts[k, P + 2]


@jit_inline
def geometric_normal(verts, k):
    return verts[k, NG], verts[k, NG + 1], verts[k, NG + 2]


@jit_inline
def shading_normal(verts, k):
    return verts[k, NS], verts[k, NS + 1], verts[k, NS + 2]


@jit_inline
def incoming(verts, k):
    return verts[k, WI], verts[k, WI + 1], verts[k, WI + 2]


@jit_inline
def throughput(verts, k):
    return verts[k, BETA], verts[k, BETA + 1], verts[k, BETA + 2]


@jit_inline
def material(verts, k):
    """Material index of vertex ``k``, an int32 like the mesh's (one BSDF version for all callers)."""
    return np.int32(verts[k, MAT])


@jit_inline
def _write(verts, k, p, n_g, n_s, wi, beta, pdf_fwd, m, tri):
    for c in range(3):
        verts[k, P + c] = p[c]
        verts[k, NG + c] = n_g[c]
        verts[k, NS + c] = n_s[c]
        verts[k, WI + c] = wi[c]
        verts[k, BETA + c] = beta[c]
    verts[k, PDF_FWD] = pdf_fwd
    verts[k, PDF_REV] = 0.0
    verts[k, DELTA] = 0.0
    verts[k, MAT] = m
    verts[k, TRI] = tri
    verts[k, F_COS] = 0.0


@jit_inline
def _mean(rgb):
    return (rgb[0] + rgb[1] + rgb[2]) / 3.0


@jit_inline
def area_density(pdf_w, from_p, to_p, to_n_g):
    """Solid-angle density at ``from_p`` turned into area density at ``to_p`` (normal ``to_n_g``)."""
    d = vec.sub(to_p, from_p)
    dist2 = vec.dot(d, d)
    if dist2 <= 0.0:
        return 0.0
    return pdf_w * abs(vec.dot(to_n_g, d)) / (dist2 * math.sqrt(dist2))


@jit_inline
def rr_survival(mats, m, k, rr_depth):
    """Probability that vertex ``k`` of a walk (material ``m``) continues; 1 at an end point."""
    if k < 1 or k < rr_depth or m < 0:
        return 1.0
    if kind_of(mats, m) == BLEND:
        w = weight_of(mats, m)
        a = (1.0 - w) * vec.max_component(reflectance_of(mats, child_of(mats, m, 0))) + w * vec.max_component(
            reflectance_of(mats, child_of(mats, m, 1)))
    else:
        a = vec.max_component(reflectance_of(mats, m))
    return min(max(a, 0.0), MAX_SURVIVAL)


@jit_inline
def _hit(scene, o, d, stack):
    """Closest surface along the ray: ``(ok, p, n_g, n_s, tri)``."""
    tri, t, b1, b2 = closest_hit(scene.bvh, o, d, 0.0, np.inf, stack)
    if tri < 0:
        zero = (0.0, 0.0, 0.0)
        return False, zero, zero, zero, -1
    mesh = scene.mesh
    p, n_g, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
    return True, p, n_g, n_s, tri


@jit_noalloc
def camera_subpath(scene, key, row, col, verts, max_vertices, stack):
    """Trace the camera walk of one pixel sample into ``verts``: ``(vertex count, rays)``."""
    cam, mats = scene.camera, scene.materials
    o, d = generate_ray(cam, row, col, uniform(key, 0), uniform(key, 1))
    eye = vec.row(cam.frame, 0)
    view = vec.row(cam.frame, 3)
    beta = (1.0, 1.0, 1.0)
    _write(verts, 0, eye, view, view, view, beta, 1.0, -1, -1)
    pdf_w = camera_pdf_w(cam, d)
    n, rays = 1, 0
    while n < max_vertices:
        ok, p, n_g, n_s, tri = _hit(scene, o, d, stack)
        rays += 1
        if not ok:
            break
        wi = vec.neg(d)
        k = n
        m = scene.mesh.material[tri]
        _write(verts, k, p, n_g, n_s, wi, beta, area_density(pdf_w, position(verts, k - 1), p, n_g), m, tri)
        n += 1
        if n >= max_vertices:
            break
        frame = frame_from_normal(n_s)
        wi_local = to_local(frame, wi)
        base = 2 + CAMERA_DIMS_PER_VERTEX * (k - 1)
        wo_local, weight, pdf_w_sampled, delta = bsdf_sample(mats, m, wi_local, uniform(key, base),
                                                             uniform(key, base + 1), uniform(key, base + 2))
        if vec.is_black(weight) or pdf_w_sampled <= 0.0:
            break
        q = rr_survival(mats, m, k, scene.rr_depth)
        if q < 1.0 and uniform(key, base + 3) >= q:
            break
        verts[k, DELTA] = 1.0 if delta else 0.0
        verts[k, F_COS] = _mean(weight) * (1.0 if delta else pdf_w_sampled)
        if k >= 2:
            rev_w = pdf_w_sampled if delta else bsdf_pdf(mats, m, wo_local, wi_local)
            verts[k - 1, PDF_REV] = area_density(rev_w, p, position(verts, k - 1), geometric_normal(verts, k - 1))
        beta = vec.scale(vec.mul(beta, weight), 1.0 / q)
        pdf_w = pdf_w_sampled * q
        d = to_world(frame, wo_local)
        o = offset_origin(p, n_g, d)
    return n, rays


@jit_noalloc
def light_subpath(scene, key, verts, max_vertices, stack):
    """Trace a light walk into ``verts``: ``(vertex count, rays)``; 0 vertices without lights."""
    mats = scene.materials
    if max_vertices < 1:
        return 0, 0
    tri, p, n_g, n_s, w, le, pdf_a, pdf_w = sample_emission(scene, uniform(key, 0), uniform(key, 1),
                                                            uniform(key, 2), uniform(key, 3), uniform(key, 4))
    if tri < 0 or not pdf_a > 0.0:
        return 0, 0
    inv = 1.0 / pdf_a
    _write(verts, 0, p, n_g, n_s, (0.0, 0.0, 0.0), (inv, inv, inv), pdf_a, scene.mesh.material[tri], tri)
    n, rays = 1, 0
    if vec.is_black(le) or not pdf_w > 0.0:
        return n, rays
    beta = vec.scale(le, abs(vec.dot(n_g, w)) / (pdf_a * pdf_w))
    d = w
    o = offset_origin(p, n_g, w)
    while n < max_vertices:
        ok, p, n_g, n_s, tri = _hit(scene, o, d, stack)
        rays += 1
        if not ok:
            break
        wi = vec.neg(d)
        cos_g_in = abs(vec.dot(n_g, wi))
        if cos_g_in <= 0.0:
            break
        beta = vec.scale(beta, abs(vec.dot(n_s, wi)) / cos_g_in)
        k = n
        m = scene.mesh.material[tri]
        _write(verts, k, p, n_g, n_s, wi, beta, area_density(pdf_w, position(verts, k - 1), p, n_g), m, tri)
        n += 1
        if n >= max_vertices:
            break
        frame = frame_from_normal(n_s)
        wi_local = to_local(frame, wi)
        base = LIGHT_DIMS_START + LIGHT_DIMS_PER_VERTEX * (k - 1)
        wo_local, weight, pdf_w_sampled, delta = bsdf_sample(mats, m, wi_local, uniform(key, base),
                                                             uniform(key, base + 1), uniform(key, base + 2))
        if vec.is_black(weight) or pdf_w_sampled <= 0.0 or wo_local[2] == 0.0:
            break
        q = rr_survival(mats, m, k, scene.rr_depth)
        if q < 1.0 and uniform(key, base + 3) >= q:
            break
        verts[k, DELTA] = 1.0 if delta else 0.0
        # seen from the eye the light side is wi: f cos(wi) = weight pdf_w cos(wi) / cos(wo)
        verts[k, F_COS] = _mean(weight) * (1.0 if delta else pdf_w_sampled * abs(wi_local[2]) / abs(wo_local[2]))
        rev_w = pdf_w_sampled if delta else bsdf_pdf(mats, m, wo_local, wi_local)
        verts[k - 1, PDF_REV] = area_density(rev_w, p, position(verts, k - 1), geometric_normal(verts, k - 1))
        d = to_world(frame, wo_local)
        beta = vec.scale(vec.mul(beta, weight), abs(vec.dot(n_g, d)) / (abs(wo_local[2]) * q))
        pdf_w = pdf_w_sampled * q
        o = offset_origin(p, n_g, d)
    return n, rays
