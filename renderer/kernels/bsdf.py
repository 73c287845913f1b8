"""BSDFs of the scene subset: evaluate, sample and pdf, dispatched on the material tag.

``mats`` is the scene's material table (:mod:`renderer.kernels.materials`: one row of
floats per material, so that a BSDF call passes one array and LLVM inlines it), ``m`` a row.
The leaf lobes and GGX pieces are inlined by numba into the dispatching functions below
(each compiled once, so the compile time does not grow with the callers): called, they
returned their tuples through the stack, which the dispatchers then read back stalled.

Vocabulary. Directions are in the local shading frame (normal = +z) and both point away
from the surface: ``wi`` is the fixed direction (towards the previous vertex: the camera
side for a path tracer, the light side for a light path), ``wo`` the generated one. The
BSDFs here are all reciprocal, so ``f(wi, wo) = f(wo, wi)`` and the reverse density of a
BDPT vertex is ``bsdf_pdf(mats, m, wo, wi)``.

* :func:`bsdf_eval` -- ``f(wi, wo)`` (RGB, without the cosine) of the non-delta lobes;
* :func:`bsdf_pdf` -- ``pdf_w(wo | wi)``, solid-angle density of :func:`bsdf_sample`'s
  non-delta lobes;
* :func:`bsdf_sample` -- ``(wo, weight, pdf_w, delta)`` with ``weight = f cos(theta_o) / pdf_w``.
  For a delta lobe (ideal mirror) ``delta`` is True, ``pdf_w`` is the discrete
  probability of picking that lobe and ``weight`` its reflectance divided by it. A failed
  sample returns a zero weight and ``pdf_w = 0``.
* :func:`bsdf_eval_pdf` -- both of the first two in one pass;
* :func:`has_nondelta` -- whether next-event estimation can connect at this material.

Formulas are Mitsuba 3's (see ``docs/conventions.md``): one-sided surfaces reflect only
when both cosines are positive; ``twosided`` mirrors both directions to the front when
``wi`` is behind; the GGX ``roughconductor`` uses the separable Smith G1 and Fresnel = 1
and samples the distribution of visible normals (Heitz 2018, "Sampling the GGX
distribution of visible normals"); ``blendbsdf`` picks its second child with probability
``weight``.
"""

from __future__ import annotations

import math

from renderer.scene.model import BLEND, CONDUCTOR, DIFFUSE, ROUGH_CONDUCTOR

from . import vec
from .jit import jit_inline, jit_noalloc
from .materials import alpha_of, child_of, kind_of, reflectance_of, twosided_of, weight_of

_BLACK = (0.0, 0.0, 0.0)
_INV_PI = 1.0 / math.pi

# Taylor coefficients for quarter_sincos, highest power first (Horner's order):
# (-1)^k / (2k+1)! for sin, powers 15 .. 3, and (-1)^k / (2k)! for cos, powers 16 .. 2
_SIN_TAYLOR = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(7, 0, -1))
_COS_TAYLOR = tuple((-1) ** k / math.factorial(2 * k) for k in range(8, 0, -1))


@jit_inline
def _front(mats, m, wi, wo):
    """Mirror (wi, wo) to the front side for a two-sided material seen from behind."""
    if twosided_of(mats, m) and wi[2] < 0.0:
        return (wi[0], wi[1], -wi[2]), (wo[0], wo[1], -wo[2])
    return wi, wo


# --- GGX microfacet distribution (alpha used as is) ---------------------------------


@jit_inline
def ggx_d(alpha, h):
    """GGX normal distribution D(h) per unit solid angle of h (0 below the surface)."""
    if h[2] <= 0.0:
        return 0.0
    a2 = alpha * alpha
    s = (h[0] * h[0] + h[1] * h[1]) / a2 + h[2] * h[2]
    return 1.0 / (math.pi * a2 * s * s)


@jit_inline
def ggx_g1(alpha, v, h):
    """Separable Smith shadowing G1(v) for GGX; 0 when v sees the back of the facet h."""
    if (v[0] * h[0] + v[1] * h[1] + v[2] * h[2]) * v[2] <= 0.0:
        return 0.0
    tan2 = (v[0] * v[0] + v[1] * v[1]) / (v[2] * v[2])
    return 2.0 / (1.0 + math.sqrt(1.0 + alpha * alpha * tan2))


@jit_inline
def ggx_sample_visible_normal(alpha, wi, u1, u2):
    """A microfacet normal drawn from D_wi(h) = G1(wi) max(0, wi.h) D(h) / cos(theta_i)."""
    vh = vec.normalize((alpha * wi[0], alpha * wi[1], wi[2]))
    lensq = vh[0] * vh[0] + vh[1] * vh[1]
    if lensq > 0.0:
        inv = 1.0 / math.sqrt(lensq)
        t1v = (-vh[1] * inv, vh[0] * inv, 0.0)
    else:
        t1v = (1.0, 0.0, 0.0)
    t2v = vec.cross(vh, t1v)
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    p1 = r * math.cos(phi)
    p2 = r * math.sin(phi)
    s = 0.5 * (1.0 + vh[2])
    p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
    p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    nh = vec.add(vec.add(vec.scale(t1v, p1), vec.scale(t2v, p2)), vec.scale(vh, p3))
    return vec.normalize((alpha * nh[0], alpha * nh[1], max(0.0, nh[2])))


@jit_inline
def reflect(w, h):
    """Mirror image of ``w`` about the unit normal ``h``."""
    c = 2.0 * vec.dot(w, h)
    return (c * h[0] - w[0], c * h[1] - w[1], c * h[2] - w[2])


# --- leaf BSDFs, directions already on the front side ---------------------------------


@jit_inline
def _leaf_eval(mats, m, wi, wo):
    wi, wo = _front(mats, m, wi, wo)
    if wi[2] <= 0.0 or wo[2] <= 0.0:
        return _BLACK
    kind = kind_of(mats, m)
    if kind == DIFFUSE:
        return vec.scale(reflectance_of(mats, m), _INV_PI)
    if kind == ROUGH_CONDUCTOR:
        alpha = alpha_of(mats, m)
        h = vec.normalize(vec.add(wi, wo))
        value = ggx_d(alpha, h) * ggx_g1(alpha, wi, h) * ggx_g1(alpha, wo, h) / (4.0 * wi[2] * wo[2])
        return vec.scale(reflectance_of(mats, m), value)
    return _BLACK  # CONDUCTOR: delta lobe only


@jit_inline
def _leaf_pdf(mats, m, wi, wo):
    wi, wo = _front(mats, m, wi, wo)
    if wi[2] <= 0.0 or wo[2] <= 0.0:
        return 0.0
    kind = kind_of(mats, m)
    if kind == DIFFUSE:
        return wo[2] * _INV_PI
    if kind == ROUGH_CONDUCTOR:
        alpha = alpha_of(mats, m)
        h = vec.normalize(vec.add(wi, wo))
        # D_wi(h) / (4 wi.h) with D_wi(h) = G1(wi) (wi.h) D(h) / cos(theta_i)
        return ggx_d(alpha, h) * ggx_g1(alpha, wi, h) / (4.0 * wi[2])
    return 0.0


@jit_inline
def _leaf_eval_pdf(mats, m, wi, wo):
    """``(f, pdf_w)`` of leaf ``m`` at once (the half vector and D shared)."""
    wi, wo = _front(mats, m, wi, wo)
    if wi[2] <= 0.0 or wo[2] <= 0.0:
        return _BLACK, 0.0
    kind = kind_of(mats, m)
    if kind == DIFFUSE:
        return vec.scale(reflectance_of(mats, m), _INV_PI), wo[2] * _INV_PI
    if kind == ROUGH_CONDUCTOR:
        alpha = alpha_of(mats, m)
        h = vec.normalize(vec.add(wi, wo))
        d_g1 = ggx_d(alpha, h) * ggx_g1(alpha, wi, h)
        value = d_g1 * ggx_g1(alpha, wo, h) / (4.0 * wi[2] * wo[2])
        return vec.scale(reflectance_of(mats, m), value), d_g1 / (4.0 * wi[2])
    return _BLACK, 0.0


@jit_inline
def _leaf_sample(mats, m, wi, u1, u2):
    """:func:`bsdf_sample` of a leaf: the weight in closed form, without evaluating f.

    Diffuse: ``f cos / pdf_w`` is the reflectance. GGX with visible-normal sampling:
    ``f cos / pdf_w = R G1(wo)`` (the D and G1(wi) of f and pdf cancel).
    """
    wo, ok = _leaf_sample_direction(mats, m, wi, u1, u2)
    if not ok:
        return _BLACK, _BLACK, 0.0, False
    kind = kind_of(mats, m)
    reflectance = reflectance_of(mats, m)
    if kind == CONDUCTOR:
        return wo, reflectance, 1.0, True
    wi_f, wo_f = _front(mats, m, wi, wo)
    if kind == DIFFUSE:
        return wo, reflectance, wo_f[2] * _INV_PI, False
    alpha = alpha_of(mats, m)
    h = vec.normalize(vec.add(wi_f, wo_f))
    pdf_w = ggx_d(alpha, h) * ggx_g1(alpha, wi_f, h) / (4.0 * wi_f[2])
    if not pdf_w > 0.0:
        return _BLACK, _BLACK, 0.0, False
    return wo, vec.scale(reflectance, ggx_g1(alpha, wo_f, h)), pdf_w, False


@jit_inline
def _leaf_sample_direction(mats, m, wi, u1, u2):
    """A direction from leaf ``m``'s own sampler (front-side frame): ``(wo, ok)``."""
    flip = twosided_of(mats, m) and wi[2] < 0.0
    if flip:
        wi = (wi[0], wi[1], -wi[2])
    if wi[2] <= 0.0:
        return _BLACK, False
    kind = kind_of(mats, m)
    if kind == DIFFUSE:
        wo = cosine_hemisphere(u1, u2)
    elif kind == CONDUCTOR:
        wo = (-wi[0], -wi[1], wi[2])
    else:
        h = ggx_sample_visible_normal(alpha_of(mats, m), wi, u1, u2)
        wo = reflect(wi, h)
    if wo[2] <= 0.0:
        return _BLACK, False
    if flip:
        wo = (wo[0], wo[1], -wo[2])
    return wo, True


@jit_inline
def cosine_hemisphere(u1, u2):
    """Cosine-weighted direction on the +z hemisphere (concentric disk mapping)."""
    a = 2.0 * u1 - 1.0
    b = 2.0 * u2 - 1.0
    if a == 0.0 and b == 0.0:
        return (0.0, 0.0, 1.0)
    if abs(a) > abs(b):
        c, s = quarter_sincos(0.25 * math.pi * (b / a))
        x, y = a * c, a * s
    else:  # the angle is pi/2 - theta: cos and sin trade places
        c, s = quarter_sincos(0.25 * math.pi * (a / b))
        x, y = b * s, b * c
    return (x, y, math.sqrt(max(0.0, 1.0 - x * x - y * y)))


@jit_inline
def quarter_sincos(theta):
    """``(cos theta, sin theta)`` for ``|theta| <= pi/4``, as polynomials (within 2 ulp of libm's).

    Taylor series to the 16th power, whose remainder is below 5e-17 on this interval (half a
    unit in the last place of sin(pi/4) is 5.6e-17): inline arithmetic instead of a call to
    libm's ``sincos``, which took 3% of a path-traced sample.
    """
    z = theta * theta
    sin_tail, cos_tail = 0.0, 0.0
    for c in _SIN_TAYLOR:
        sin_tail = c + z * sin_tail
    for c in _COS_TAYLOR:
        cos_tail = c + z * cos_tail
    return 1.0 + z * cos_tail, theta * (1.0 + z * sin_tail)


# --- the dispatch ---------------------------------------------------------------------


@jit_noalloc
def bsdf_eval(mats, m, wi, wo):
    """f(wi, wo) of material ``m`` without the cosine (non-delta lobes only)."""
    if kind_of(mats, m) != BLEND:
        return _leaf_eval(mats, m, wi, wo)
    wi, wo = _front(mats, m, wi, wo)
    w = weight_of(mats, m)
    f0 = _leaf_eval(mats, child_of(mats, m, 0), wi, wo)
    f1 = _leaf_eval(mats, child_of(mats, m, 1), wi, wo)
    return vec.add(vec.scale(f0, 1.0 - w), vec.scale(f1, w))


@jit_noalloc
def lambertian_eval(mats, m, wi, wo):
    """The Lambertian lobes' part of :func:`bsdf_eval`: a diffuse material's whole f, a blend's diffuse children's terms.

    ``bsdf_eval - lambertian_eval`` is the glossy lobes' part; the combined renderer splits the
    light first reflected by a surface by these two parts (docs/combined.md).
    """
    kind = kind_of(mats, m)
    if kind == DIFFUSE:
        return _leaf_eval(mats, m, wi, wo)
    if kind != BLEND:
        return _BLACK
    wi, wo = _front(mats, m, wi, wo)
    w = weight_of(mats, m)
    f = _BLACK
    for child, share in ((child_of(mats, m, 0), 1.0 - w), (child_of(mats, m, 1), w)):
        if kind_of(mats, child) == DIFFUSE:
            f = vec.add(f, vec.scale(_leaf_eval(mats, child, wi, wo), share))
    return f


@jit_noalloc
def bsdf_eval_pdf(mats, m, wi, wo):
    """``(bsdf_eval, bsdf_pdf)`` of material ``m`` in one pass (what next-event estimation needs)."""
    if kind_of(mats, m) != BLEND:
        return _leaf_eval_pdf(mats, m, wi, wo)
    wi, wo = _front(mats, m, wi, wo)
    w = weight_of(mats, m)
    f0, pdf0 = _leaf_eval_pdf(mats, child_of(mats, m, 0), wi, wo)
    f1, pdf1 = _leaf_eval_pdf(mats, child_of(mats, m, 1), wi, wo)
    return vec.add(vec.scale(f0, 1.0 - w), vec.scale(f1, w)), (1.0 - w) * pdf0 + w * pdf1


@jit_noalloc
def bsdf_pdf(mats, m, wi, wo):
    """Solid-angle density of sampling ``wo`` given ``wi`` (non-delta lobes)."""
    if kind_of(mats, m) != BLEND:
        return _leaf_pdf(mats, m, wi, wo)
    wi, wo = _front(mats, m, wi, wo)
    w = weight_of(mats, m)
    return (1.0 - w) * _leaf_pdf(mats, child_of(mats, m, 0), wi, wo) + w * _leaf_pdf(
        mats, child_of(mats, m, 1), wi, wo
    )


@jit_noalloc
def bsdf_sample(mats, m, wi, u_lobe, u1, u2):
    """Sample ``wo`` given ``wi``: ``(wo, weight = f cos / pdf_w, pdf_w, delta)``."""
    if kind_of(mats, m) != BLEND:
        return _leaf_sample(mats, m, wi, u1, u2)
    w = weight_of(mats, m)
    if u_lobe < w:
        leaf, lobe_probability = child_of(mats, m, 1), w
    else:
        leaf, lobe_probability = child_of(mats, m, 0), 1.0 - w
    wi_f, _ = _front(mats, m, wi, wi)
    wo_f, ok = _leaf_sample_direction(mats, leaf, wi_f, u1, u2)
    if not ok or lobe_probability <= 0.0:
        return _BLACK, _BLACK, 0.0, False
    wo = wo_f
    if wi_f[2] != wi[2]:  # undo the two-sided mirror of the blend
        wo = (wo_f[0], wo_f[1], -wo_f[2])
    if kind_of(mats, leaf) == CONDUCTOR:
        # the blend weight of the mirror equals its selection probability: they cancel
        reflectance = reflectance_of(mats, leaf)
        return wo, reflectance, lobe_probability, True
    f, pdf_w = bsdf_eval_pdf(mats, m, wi, wo)
    if pdf_w <= 0.0:
        return _BLACK, _BLACK, 0.0, False
    return wo, vec.scale(f, abs(wo[2]) / pdf_w), pdf_w, False


@jit_noalloc
def has_nondelta(mats, m):
    """True unless every lobe of ``m`` is a delta lobe (then NEE cannot connect)."""
    kind = kind_of(mats, m)
    if kind == CONDUCTOR:
        return False
    if kind == BLEND:
        w = weight_of(mats, m)
        c0, c1 = child_of(mats, m, 0), child_of(mats, m, 1)
        return (w < 1.0 and kind_of(mats, c0) != CONDUCTOR) or (w > 0.0 and kind_of(mats, c1) != CONDUCTOR)
    return True


@jit_noalloc
def has_delta(mats, m):
    """True when ``m`` has an ideal-mirror lobe that sampling can pick."""
    kind = kind_of(mats, m)
    if kind == CONDUCTOR:
        return True
    if kind == BLEND:
        w = weight_of(mats, m)
        c0, c1 = child_of(mats, m, 0), child_of(mats, m, 1)
        return (w < 1.0 and kind_of(mats, c0) == CONDUCTOR) or (w > 0.0 and kind_of(mats, c1) == CONDUCTOR)
    return False
