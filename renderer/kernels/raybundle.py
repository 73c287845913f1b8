"""Global ray-bundle stochastic iteration: line grid, transfer, reflection, eye gather.

One iteration of ``docs/raybundle.md`` with global direction ``d``:

1. :func:`bundle_transfer` casts a grid of parallel lines along ``d`` over the disk that
   covers the scene's bounding sphere, offset by a random shift of the grid; along every
   line the hits come sorted by t, and each pair of consecutive hits exchanges radiance
   both ways (:func:`transfer_line`). What a patch side receives is *flux* per unit
   solid angle: ``spacing^2 * L`` per line.
2. Gouraud vertex values for the gather: of the state (:func:`vertex_state`, the default
   ray gather reads them where its ray lands) or of the patches' ``flux / area``
   (:func:`vertex_density`, the patch gather).
3. :func:`bundle_gather` makes the eye image of the iteration at fixed primary hits (all
   of them, or the subset of this iteration when the engine rotates over them): by
   default a final gather, one ray per hit along the direction (:func:`trace_gather_rays`),
   else from the Gouraud values. :func:`emission_image` estimates the emission seen
   directly apart, once.
4. :func:`bundle_reflect` reflects the received flux towards the next direction and adds
   the source term: the state the next iteration transfers. The source is the emission
   (the plain iteration) or, with the first shot (:mod:`renderer.kernels.firstshot`), the
   direct light reflected towards that direction; the eye then adds its own first-shot
   direct light and the emission it sees.

State layout: ``state[p, side, c]`` is the value leaving side ``side`` (0 front, 1 back)
of patch ``p`` towards whichever of ``+d`` / ``-d`` lies in that side's hemisphere.
Channels ``c``: 0-2 RGB radiance; with incoming terms (9 channels) 3-5 the random-walk
term ``I_1`` and 6-8 the ray-bundle term ``I_2`` (THEORY.md section 5, per RGB channel).
The back of a one-sided surface absorbs and sends nothing.

Estimators. A line hits a patch of area A with probability ``A cos_g / spacing^2`` over
the random grid shift, so ``L_in = flux / (A cos_g)`` is unbiased; both directions of a
line make the incoming direction uniform on each side's hemisphere (density ``1 / 2pi``):
``L_out = Le + 2pi f cos_s L_in``. For the incoming terms, with ``w = f cos_s``:
``I_1 <- Le^2 + w I_1`` and ``I_2 <- 2pi Le^2 + 2pi w^2 I_2`` (eq. 5.3 of docs/raybundle.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from . import vec
from .bsdf import bsdf_eval
from .bvh import all_hits, new_stack
from .camera import generate_ray
from .data import KernelScene
from .firstshot import first_shot_reflected
from .frame import frame_from_normal, to_local
from .geometry import offset_origin, surface_point
from .jit import jit, jit_inline, jit_noalloc, parallel_jit
from .lattice import locate
from .packet import LANES, clear_lane, new_packet, packet_closest_hit, packet_direction, set_ray
from .lights import emitted
from .materials import twosided_of
from .mirror import through_mirrors
from .rng import sample_key, uniform

TWO_PI = 2.0 * math.pi
RADIANCE_CHANNELS = 3
ALL_CHANNELS = 9  # radiance, I_1, I_2 (RGB each)
GATHER_PATCH, GATHER_RAY_FLAT, GATHER_RAY = 0, 1, 2  # how the eye gets its incoming radiance (gather_sample)
N_CHUNKS = 16  # line rows are split into this many chunks, whatever the thread count
BLOCK = 256  # patches or pixels per task of a parallel loop (the scene tuple is built once per task)


class BundleData(NamedTuple):
    """Patch tables as the kernels read them (see :mod:`renderer.patches`)."""

    tri_normal: np.ndarray  # [T, 3] unit geometric normal of each triangle
    tri_n: np.ndarray  # [T] int32 lattice resolution
    tri_patch_offset: np.ndarray  # [T] int64
    tri_vertex_offset: np.ndarray  # [T] int64 first lattice vertex of each triangle
    lattice_to_vertex: np.ndarray  # [L] int32 welded Gouraud vertex of each lattice vertex
    patch_triangle: np.ndarray  # [P] int32
    patch_area: np.ndarray  # [P]
    patch_normal: np.ndarray  # [P, 3] shading normal at the patch centroid
    vertex_patch_ptr: np.ndarray  # [V + 1] int64
    vertex_patch: np.ndarray  # [nnz] int32
    vertex_patch_weight: np.ndarray  # [nnz]
    center: np.ndarray  # [3] bounding-sphere centre
    radius: float  # bounding-sphere radius


class EyeSamples(NamedTuple):
    """Fixed primary hits, ``eye_spp`` consecutive rows per pixel (row-major pixels)."""

    patch: np.ndarray  # [S] int32, -1 when the sample sees nothing that reflects or emits
    triangle: np.ndarray  # [S] int32 mesh triangle of the hit
    side: np.ndarray  # [S] int32 side of the patch the eye sees
    vertex: np.ndarray  # [S, 3] int32 welded Gouraud vertices of the hit's lattice cell
    vertex_weight: np.ndarray  # [S, 3] barycentric weights on them
    normal_g: np.ndarray  # [S, 3] geometric normal of the hit's triangle (front side)
    normal_s: np.ndarray  # [S, 3] shading normal at the hit (front side)
    to_eye: np.ndarray  # [S, 3] unit direction from the hit towards the viewer (the camera, or the last mirror)
    emission: np.ndarray  # [S, 3] radiance emitted towards the camera
    position: np.ndarray  # [S, 3] the hit point
    throughput: np.ndarray  # [S, 3] reflectance of the mirrors the eye's ray came through (1: none)
    direct: np.ndarray  # [S, 3] first-shot direct radiance reflected towards the camera (eq. 5.4), or 0
    direct_rw: np.ndarray  # [S, 3] its part of the incoming term I_1 (eq. 5.6), or 0
    direct_rb: np.ndarray  # [S, 3] its part of the incoming term I_2 (eq. 5.6), or 0
    direct_moment: np.ndarray  # [S] mean square of its sample pairs' values (RGB means): their spread


@jit
def patch_normals(mesh, patch_triangle, patch_center, tri_normal, patch_normal):
    """Geometric normal of every triangle and shading normal at every patch centroid."""
    for t in range(mesh.triangles.shape[0]):
        _, n_g, _ = surface_point(mesh.positions, mesh.normals, mesh.triangles, t, 1.0 / 3.0, 1.0 / 3.0)
        for c in range(3):
            tri_normal[t, c] = n_g[c]
    for p in range(patch_triangle.shape[0]):
        _, _, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, patch_triangle[p],
                                  patch_center[p, 0], patch_center[p, 1])
        for c in range(3):
            patch_normal[p, c] = n_s[c]


@jit_noalloc
def radical_inverse_2(k):
    """The base-2 radical inverse of ``k >= 0``: its binary digits mirrored about the point."""
    value, scale = 0.0, 0.5
    while k > 0:
        value += scale * (k & 1)
        k >>= 1
        scale *= 0.5
    return value


@jit_noalloc
def sobol_2(k):
    """Point ``k`` of the second dimension of Sobol's sequence (generator: Pascal's triangle mod 2).

    With :func:`radical_inverse_2` as the first dimension this is the base-2 (0, 2)-sequence:
    every aligned block of ``2^a`` consecutive points is a (0, a, 2)-net, one point in each
    elementary box of area ``2^-a``.
    """
    direction = 1 << 31
    bits = 0
    while k > 0:
        if k & 1:
            bits ^= direction
        k >>= 1
        direction ^= direction >> 1
    return bits / 4294967296.0


@jit_noalloc
def _n_blocks(n):
    return (n + BLOCK - 1) // BLOCK


@jit_noalloc
def side_towards(n_g, d):
    """The side (0 front, 1 back) of a surface with normal ``n_g`` that faces direction ``d``."""
    return 0 if vec.dot(n_g, d) > 0.0 else 1


@jit_noalloc
def transfer_line(n_hits, hit_patch, hit_side, state, flux, weight):
    """Exchange ``weight * state`` between consecutive hits of one line, both ways.

    ``hit_side[k]`` is the side of hit k that faces the line's direction ``+d``. The pair
    (k, k + 1) couples side ``hit_side[k]`` of hit k with the side of hit k + 1 facing
    ``-d``: each sends its state to the other. Returns the RGB sum of what leaves the
    line's two ends (hit 0 towards ``-d``, the last hit towards ``+d``): the only power
    a line loses, zero in a closed scene.
    """
    n_channels = state.shape[2]
    for k in range(n_hits - 1):
        a, sa = hit_patch[k], hit_side[k]
        b, sb = hit_patch[k + 1], 1 - hit_side[k + 1]
        for c in range(n_channels):
            to_b = state[a, sa, c]
            flux[a, sa, c] += weight * state[b, sb, c]
            flux[b, sb, c] += weight * to_b
    escaped = 0.0
    if n_hits > 0:
        first, last = hit_patch[0], hit_patch[n_hits - 1]
        for c in range(RADIANCE_CHANNELS):
            escaped += weight * (state[first, 1 - hit_side[0], c] + state[last, hit_side[n_hits - 1], c])
    return escaped


@jit
def line_frame(d):
    """Two unit vectors spanning the plane perpendicular to the line direction ``d``."""
    s, t, _ = frame_from_normal(d)
    return s, t


class TransferScratch(NamedTuple):
    """Per-chunk accumulators of :func:`bundle_transfer`, all zero between two transfers."""

    flux: np.ndarray  # [N_CHUNKS, P, 2, C] what the lines of each chunk delivered
    touched: np.ndarray  # [N_CHUNKS, 2 P] int32 patch sides ``2 p + side`` a chunk wrote, in first-write order
    n_touched: np.ndarray  # [N_CHUNKS] int64 length of each chunk's list
    marked: np.ndarray  # [N_CHUNKS, 2 P] int8: 1 while the patch side is on the chunk's list


def new_transfer_scratch(n_patches: int, n_channels: int) -> TransferScratch:
    """Zeroed :class:`TransferScratch` for ``n_patches`` patches of ``n_channels`` channels."""
    return TransferScratch(np.zeros((N_CHUNKS, n_patches, 2, n_channels)), np.zeros((N_CHUNKS, 2 * n_patches), np.int32),
                           np.zeros(N_CHUNKS, dtype=np.int64), np.zeros((N_CHUNKS, 2 * n_patches), np.int8))


@jit
def bundle_transfer(bvh, bundle, d, resolution, shift_x, shift_y, state, scratch, flux):
    """Transfer ``state`` along the grid of lines in direction ``d`` into ``flux`` (step 1 of the module).

    The grid has ``resolution + 1`` lines per axis with spacing ``2 radius / resolution``,
    shifted by ``(shift_x, shift_y)`` spacings, so it covers the bounding disk for any
    shift; lines outside the disk are skipped. Chunk ``k`` of the rows adds into its own
    accumulator of ``scratch`` and lists the patch sides it wrote, so no two threads write
    one array; ``flux`` is then the sum over the chunks in chunk order, taken over the
    listed sides only (an iteration with few lines does not pay for every patch), and
    bit-identical for any thread count. Returns ``(lines cast, escaped RGB power)``.
    """
    cast, escaped = _transfer_parallel(bvh, bundle, d, resolution, shift_x, shift_y, state, scratch.flux,
                                       scratch.touched, scratch.n_touched, scratch.marked)
    _sum_chunks(scratch.flux, scratch.touched, scratch.n_touched, scratch.marked, flux)
    return cast, escaped


@parallel_jit
def _transfer_parallel(bvh, bundle, d, resolution, shift_x, shift_y, state, chunk_flux, touched, n_touched, marked):
    # the accumulators come flat: numba's parallel loops drop writes into the arrays of a tuple
    n_chunks = chunk_flux.shape[0]
    cast = np.zeros(n_chunks, dtype=np.int64)
    escaped = np.zeros(n_chunks)
    for chunk in prange(n_chunks):
        # np.int64: the prange index is uint64 in the parallel code, and the callee would compile twice
        _transfer_chunk(bvh, bundle, d, resolution, shift_x, shift_y, state, chunk_flux[chunk], touched[chunk],
                        n_touched, marked[chunk], np.int64(chunk), n_chunks, cast, escaped)
    return cast.sum(), escaped.sum()


@jit_noalloc
def _mark(touched, n_touched, marked, chunk, p, side):
    """Put patch side ``(p, side)`` on chunk ``chunk``'s list unless it is there."""
    entry = 2 * p + side
    if marked[entry] == 0:
        marked[entry] = 1
        touched[n_touched[chunk]] = entry
        n_touched[chunk] += 1


@jit
def _transfer_chunk(bvh, bundle, direction, resolution, shift_x, shift_y, state, flux, touched, n_touched, marked,
                    chunk, n_chunks, cast, escaped):
    """The rows of chunk ``chunk`` of :func:`bundle_transfer`, into its accumulator ``flux``."""
    d = (direction[0], direction[1], direction[2])
    radius = bundle.radius
    spacing = 2.0 * radius / resolution
    weight = spacing * spacing
    e1, e2 = line_frame(d)
    center = (bundle.center[0], bundle.center[1], bundle.center[2])
    n_lines = resolution + 1
    stack = new_stack()
    capacity = 64
    hit_t = np.empty(capacity)
    hit_tri = np.empty(capacity, dtype=np.int32)
    hit_b1 = np.empty(capacity)
    hit_b2 = np.empty(capacity)
    hit_patch = np.empty(capacity, dtype=np.int64)
    hit_side = np.empty(capacity, dtype=np.int64)
    for row in range(chunk * n_lines // n_chunks, (chunk + 1) * n_lines // n_chunks):
        y = -radius + (row - shift_y) * spacing
        for col in range(n_lines):
            x = -radius + (col - shift_x) * spacing
            if x * x + y * y > radius * radius:
                continue
            o = vec.madd(vec.madd(vec.madd(center, e1, x), e2, y), d, -1.001 * radius)
            n = all_hits(bvh, o, d, 0.0, 2.002 * radius, stack, hit_t, hit_tri, hit_b1, hit_b2)
            if n > capacity:
                capacity = 2 * n
                hit_t = np.empty(capacity)
                hit_tri = np.empty(capacity, dtype=np.int32)
                hit_b1 = np.empty(capacity)
                hit_b2 = np.empty(capacity)
                hit_patch = np.empty(capacity, dtype=np.int64)
                hit_side = np.empty(capacity, dtype=np.int64)
                n = all_hits(bvh, o, d, 0.0, 2.002 * radius, stack, hit_t, hit_tri, hit_b1, hit_b2)
            cast[chunk] += 1
            for k in range(n):
                tri = hit_tri[k]
                local = locate(bundle.tri_n[tri], hit_b1[k], hit_b2[k])[0]
                hit_patch[k] = bundle.tri_patch_offset[tri] + local
                hit_side[k] = side_towards(vec.row(bundle.tri_normal, tri), d)
                # what transfer_line writes: the side facing +d of all but the last hit,
                # the side facing -d of all but the first
                if k + 1 < n:
                    _mark(touched, n_touched, marked, chunk, hit_patch[k], hit_side[k])
                if k > 0:
                    _mark(touched, n_touched, marked, chunk, hit_patch[k], 1 - hit_side[k])
            escaped[chunk] += transfer_line(n, hit_patch, hit_side, state, flux, weight)


@jit_noalloc
def _sum_chunks(chunk_flux, touched, n_touched, marked, flux):
    """``flux = sum of the chunks`` in chunk order over their listed sides; the accumulators are zeroed again."""
    n_channels = flux.shape[2]
    for p in range(flux.shape[0]):
        for side in range(2):
            for c in range(n_channels):
                flux[p, side, c] = 0.0
    for k in range(chunk_flux.shape[0]):
        for i in range(n_touched[k]):
            entry = touched[k, i]
            p, side = entry // 2, entry % 2
            for c in range(n_channels):
                flux[p, side, c] += chunk_flux[k, p, side, c]
                chunk_flux[k, p, side, c] = 0.0
            marked[k, entry] = 0
        n_touched[k] = 0


@jit_noalloc
def vertex_density(bundle, flux, density):
    """Gouraud vertex values ``density[v] = area-weighted mean of flux / area`` over its patches.

    One thread: about a millisecond at 25,000 patches, less than what a parallel region
    costs on a loaded machine (waking its threads took 10-40 ms on the shared 2-core one).
    """
    ptr, patches, weights = bundle.vertex_patch_ptr, bundle.vertex_patch, bundle.vertex_patch_weight
    for v in range(density.shape[0]):
        for side in range(2):
            for c in range(density.shape[2]):
                total = 0.0
                for k in range(ptr[v], ptr[v + 1]):
                    p = patches[k]
                    total += weights[k] * flux[p, side, c] / bundle.patch_area[p]
                density[v, side, c] = total


@parallel_jit
def vertex_state(bundle, state, smooth):
    """Gouraud vertex values of the state: ``smooth[v]`` = area-weighted mean of ``state`` over its patches."""
    n = smooth.shape[0]
    for block in prange(_n_blocks(n)):
        _vertex_state_block(bundle.vertex_patch_ptr, bundle.vertex_patch, bundle.vertex_patch_weight, state, smooth,
                            block * BLOCK, min(n, (block + 1) * BLOCK))


@jit_noalloc
def _vertex_state_block(ptr, patches, weights, state, smooth, lo, hi):
    for v in range(lo, hi):
        for side in range(2):
            for c in range(smooth.shape[2]):
                total = 0.0
                for k in range(ptr[v], ptr[v + 1]):
                    total += weights[k] * state[patches[k], side, c]
                smooth[v, side, c] = total


@jit_noalloc
def _facing(n_g, side, d):
    """Whichever of ``+d`` / ``-d`` (an array or tuple) lies in the hemisphere of side ``side``."""
    s = n_g[0] * d[0] + n_g[1] * d[1] + n_g[2] * d[2]
    if side == 1:
        s = -s
    if s > 0.0:
        return (d[0], d[1], d[2])
    return (-d[0], -d[1], -d[2])


@jit_inline
def _reflection(materials, m, n_g, n_s, to_viewer, from_light):
    """``(f, cos_s, cos_g)`` for light arriving from ``from_light`` and leaving to ``to_viewer``."""
    frame = frame_from_normal(n_s)
    wi = to_local(frame, to_viewer)
    wo = to_local(frame, from_light)
    f = bsdf_eval(materials, m, wi, wo)
    return f, abs(wo[2]), abs(vec.dot(n_g, from_light))


@jit
def bundle_reflect(scene, bundle, source, flux, d_in, d_out, state, layers):
    """The next state: the source term plus the received flux reflected towards ``+-d_out``.

    ``flux`` arrived along ``+-d_in``; ``L_in = flux / (area cos_g)`` (docs/raybundle.md
    eq. 5.1) and the reflected radiance ``2pi f cos_s L_in`` (eq. 5.2); the incoming terms
    follow eq. 5.3. The source is the emission when ``source`` (the patches'
    :class:`renderer.kernels.firstshot.PatchLightSamples`) holds no samples, else the
    first-shot radiance reflected towards ``+-d_out`` (eq. 5.5). The back of a one-sided
    material gets zero. With ``layers`` 0 the state is one RGB radiance per patch side;
    with ``layers > 0`` it holds that many RGB layers, one per number of reflections since
    the source (a bounded path length, docs/raybundle.md):
    layer 0 gets the source and layer ``b`` the flux of layer ``b - 1`` reflected; the last
    layer's flux, light that would go over the bound, is dropped.
    """
    _reflect_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
        scene.max_depth, scene.rr_depth, bundle, source, flux, d_in, d_out, state, layers)


@parallel_jit
def _reflect_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, bundle, source, flux, d_in,
                      d_out, state, layers):
    # numba's parallel loops take flat tuples only: the scene is rebuilt once per block
    n = state.shape[0]
    for block in prange(_n_blocks(n)):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        _reflect_block(scene, bundle, source, flux, d_in, d_out, state, layers, block * BLOCK,
                       min(n, (block + 1) * BLOCK))


@jit_noalloc
def _reflect_block(scene, bundle, source, flux, d_in, d_out, state, layers, lo, hi):
    """Patches ``lo .. hi - 1`` of :func:`bundle_reflect`: one call per block, outside the
    parallel loop, so that :func:`_reflect_patch` is inlined (see :func:`_gather_block`)."""
    for p in range(lo, hi):
        _reflect_patch(scene, bundle, source, flux, d_in, d_out, state, layers, p)


@jit_inline
def _reflect_patch(scene, bundle, source, flux, d_in, d_out, state, layers, p):
    """Both sides of patch ``p`` in :func:`bundle_reflect`."""
    mesh, materials = scene.mesh, scene.materials
    n_channels = state.shape[2]
    tri = bundle.patch_triangle[p]
    m = mesh.material[tri]
    n_g = vec.row(bundle.tri_normal, tri)
    n_s = vec.row(bundle.patch_normal, p)
    for side in range(2):
        if side == 1 and not twosided_of(materials, m):
            for c in range(n_channels):
                state[p, 1, c] = 0.0
            continue
        from_light = _facing(n_g, side, d_in)
        to_viewer = _facing(n_g, side, d_out)
        le = (0.0, 0.0, 0.0)
        le_rw = (0.0, 0.0, 0.0)
        le_rb = (0.0, 0.0, 0.0)
        if source.pdf_w.shape[1] > 0:
            le, le_rw, le_rb = first_shot_reflected(materials, m, n_g, n_s, side, to_viewer, source, p)
        elif side == 0:
            le = emitted(scene.emitters.radiance, mesh.emitter[tri], n_s, to_viewer)
            le_rw = vec.mul(le, le)
            le_rb = vec.scale(le_rw, TWO_PI)
        f, cos_s, cos_g = _reflection(materials, m, n_g, n_s, to_viewer, from_light)
        g = 0.0
        if cos_g > 0.0:
            g = cos_s / (cos_g * bundle.patch_area[p])
        if layers > 0:
            for c in range(RADIANCE_CHANNELS):
                state[p, side, c] = le[c]
            for b in range(1, layers):
                for c in range(RADIANCE_CHANNELS):
                    state[p, side, 3 * b + c] = TWO_PI * f[c] * g * flux[p, side, 3 * (b - 1) + c]
            continue
        for c in range(RADIANCE_CHANNELS):
            state[p, side, c] = le[c] + TWO_PI * f[c] * g * flux[p, side, c]
            if n_channels == ALL_CHANNELS:
                state[p, side, 3 + c] = le_rw[c] + f[c] * g * flux[p, side, 3 + c]
                state[p, side, 6 + c] = le_rb[c] + TWO_PI * f[c] * f[c] * cos_s * g * flux[p, side, 6 + c]


@jit_noalloc
def gather_ray(eye, s, d_in):
    """The final-gather ray of eye sample ``s``: ``(origin, direction)`` from its hit along
    whichever of ``+-d_in`` lies in the hemisphere of the side the eye sees."""
    n_g = vec.row(eye.normal_g, s)
    w = _facing(n_g, eye.side[s], d_in)
    return offset_origin(vec.row(eye.position, s), n_g, w), w


@jit_inline
def locate_patch(bundle, tri, b1, b2, vertex, weight, row):
    """The patch of the point with barycentrics ``(b1, b2)`` on triangle ``tri``; its lattice
    cell's welded Gouraud vertices and the point's weights on them go to ``vertex[row]`` and
    ``weight[row]``."""
    local, c0, c1, c2, w0, w1, w2 = locate(bundle.tri_n[tri], b1, b2)
    base = bundle.tri_vertex_offset[tri]
    vertex[row, 0] = bundle.lattice_to_vertex[base + c0]
    vertex[row, 1] = bundle.lattice_to_vertex[base + c1]
    vertex[row, 2] = bundle.lattice_to_vertex[base + c2]
    weight[row, 0] = w0
    weight[row, 1] = w1
    weight[row, 2] = w2
    return bundle.tri_patch_offset[tri] + local


@jit_inline
def trace_gather_rays(bvh, bundle, eye, rows, d_in, packet, stack, seen, seen_side, seen_vertex, seen_weight):
    """The patch (``seen``, -1 for none), its side facing back (``seen_side``) and the hit's
    Gouraud corners and weights (``seen_vertex``, ``seen_weight``, rows per lane) that the
    final-gather ray of each eye sample ``rows[lane]`` meets first; one packet for all lanes.

    The rays of neighbouring samples share their direction and nearly their origins, so
    they traverse nearly the same nodes. Lanes with ``rows[lane] < 0`` or a hit that
    reflects nothing (``eye.patch < 0``) cast no ray.
    """
    for lane in range(LANES):
        seen[lane] = -1
        seen_side[lane] = 0
        s = rows[lane]
        if s < 0 or eye.patch[s] < 0:
            clear_lane(packet, lane)
            continue
        origin, w = gather_ray(eye, s, d_in)
        set_ray(packet, lane, origin, w, np.inf)
    packet_closest_hit(bvh, packet, stack)
    for lane in range(LANES):
        slot = packet.best_j[lane]
        if packet.best_t[lane] < 0.0 or slot < 0:
            continue
        tri = bvh.tri_index[slot]
        seen[lane] = locate_patch(bundle, tri, packet.best_b1[lane], packet.best_b2[lane], seen_vertex, seen_weight, lane)
        seen_side[lane] = side_towards(vec.row(bundle.tri_normal, tri), vec.neg(packet_direction(packet, lane)))


@jit_inline
def gather_sample(scene, eye, s, state, density, d_in, mode, seen, seen_side, seen_vertex, seen_weight, with_emission):
    """One eye sample of the iteration: ``(radiance, w_eye, I_1, I_2)``.

    ``radiance = Le + direct + 2pi f cos_s L_in`` (``Le`` only ``with_emission``: the engine
    may estimate the emission seen directly with its own camera samples). The incoming
    radiance ``L_in`` from this iteration's direction comes, by ``mode``, from the point the
    final-gather ray from the hit meets (:func:`trace_gather_rays`; exact at the hit, so the
    patches' discretization enters one bounce later): ``GATHER_RAY`` reads ``density``
    there, the state's Gouraud vertex values (:func:`vertex_state`) at corners
    ``seen_vertex`` with weights ``seen_weight``, which averages the line noise of the
    patches around the point; ``GATHER_RAY_FLAT`` reads the state of side ``seen_side`` of
    patch ``seen`` itself; ``GATHER_PATCH`` casts no ray and takes the Gouraud
    interpolation of ``density`` at the eye's own hit (``flux / area`` of the
    patches around the hit) over ``cos_g``. ``w_eye = f cos_s`` is the photon-reflection
    density w(omega_eye, omega_1) of THEORY.md section 5 and ``I_1, I_2`` the incoming terms
    at the hit (zero without them).
    """
    zero = (0.0, 0.0, 0.0)
    emission = vec.row(eye.emission, s) if with_emission else zero
    p = eye.patch[s]
    if p < 0:
        return emission, zero, zero, zero
    source = vec.add(emission, vec.row(eye.direct, s))
    side = eye.side[s]
    tri = eye.triangle[s]
    n_g = vec.row(eye.normal_g, s)
    from_light = _facing(n_g, side, d_in)
    f, cos_s, cos_g = _reflection(scene.materials, scene.mesh.material[tri], n_g,
                                  vec.row(eye.normal_s, s), vec.row(eye.to_eye, s), from_light)
    terms = state.shape[2] == ALL_CHANNELS
    direct_rw, direct_rb = zero, zero
    if terms:  # only then read: the gather streams through the eye samples' rows
        direct_rw, direct_rb = vec.row(eye.direct_rw, s), vec.row(eye.direct_rb, s)
    if cos_g <= 0.0:
        return source, zero, direct_rw, direct_rb
    incoming, i1, i2 = zero, zero, zero
    if mode == GATHER_RAY_FLAT:
        if seen >= 0:
            incoming = (state[seen, seen_side, 0], state[seen, seen_side, 1], state[seen, seen_side, 2])
            if terms:
                i1 = (state[seen, seen_side, 3], state[seen, seen_side, 4], state[seen, seen_side, 5])
                i2 = (state[seen, seen_side, 6], state[seen, seen_side, 7], state[seen, seen_side, 8])
    elif mode == GATHER_RAY:
        if seen >= 0:
            incoming = _weighted(density, seen_vertex, seen_weight, seen_side, 0)
            if terms:
                i1 = _weighted(density, seen_vertex, seen_weight, seen_side, 3)
                i2 = _weighted(density, seen_vertex, seen_weight, seen_side, 6)
    else:
        vertex, weight = eye.vertex[s], eye.vertex_weight[s]
        incoming = vec.scale(_weighted(density, vertex, weight, side, 0), 1.0 / cos_g)
        if terms:
            i1 = vec.scale(_weighted(density, vertex, weight, side, 3), 1.0 / cos_g)
            i2 = vec.scale(_weighted(density, vertex, weight, side, 6), 1.0 / cos_g)
    reflected = vec.mul(vec.mul(f, incoming), vec.row(eye.throughput, s))  # through the mirrors seen, if any
    radiance = vec.add(source, vec.scale(reflected, TWO_PI * cos_s))
    if not terms:
        return radiance, vec.scale(f, cos_s), zero, zero
    return radiance, vec.scale(f, cos_s), vec.add(direct_rw, i1), vec.add(direct_rb, i2)


@jit_noalloc
def _weighted(values, vertex, weight, side, first):
    """Gouraud value of channels ``first .. first + 2`` at corners ``vertex`` with weights ``weight``."""
    v0, v1, v2 = vertex[0], vertex[1], vertex[2]
    w0, w1, w2 = weight[0], weight[1], weight[2]
    return (
        w0 * values[v0, side, first] + w1 * values[v1, side, first] + w2 * values[v2, side, first],
        w0 * values[v0, side, first + 1] + w1 * values[v1, side, first + 1] + w2 * values[v2, side, first + 1],
        w0 * values[v0, side, first + 2] + w1 * values[v1, side, first + 2] + w2 * values[v2, side, first + 2],
    )


@jit
def bundle_gather(scene, bundle, eye, eye_spp, first, count, state, density, d_in, mode, with_emission, image):
    """The eye image of one iteration: ``image[pixel]`` = mean of the pixel's samples ``first .. first + count - 1``.

    ``first = 0, count = eye_spp`` gathers all of them; the engine rotates over blocks. See
    :func:`gather_sample` for ``mode`` and ``with_emission``.
    """
    _gather_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
        scene.max_depth, scene.rr_depth, bundle, eye, eye_spp, first, count, state, density, d_in, mode,
        with_emission, image)


@parallel_jit
def _gather_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, bundle, eye, eye_spp, first,
                     count, state, density, d_in, mode, with_emission, image):
    n = image.shape[0]
    for block in prange(_n_blocks(n)):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        packet, stack, rows, seen, seen_side, seen_vertex, seen_weight = _lane_scratch()
        _gather_block(scene, bundle, eye, eye_spp, first, count, state, density, d_in, mode, with_emission, image,
                      block * BLOCK, min(n, (block + 1) * BLOCK), packet, stack, rows, seen, seen_side, seen_vertex,
                      seen_weight)


@jit_noalloc
def _gather_block(scene, bundle, eye, eye_spp, first, count, state, density, d_in, mode, with_emission, image, lo, hi,
                  packet, stack, rows, seen, seen_side, seen_vertex, seen_weight):
    """Pixels ``lo .. hi - 1`` of :func:`bundle_gather`, in packets of ``LANES`` samples.

    One call per block, outside the parallel loop: the per-sample kernels are inlined here,
    where numba's parallel transforms do not touch them.
    """
    image[lo:hi, :] = 0.0
    n_samples = (hi - lo) * count  # sample i of the block: pixel lo + i // count, its sample first + i % count
    for group in range(0, n_samples, LANES):
        for lane in range(LANES):
            i = group + lane
            rows[lane] = (lo + i // count) * eye_spp + first + i % count if i < n_samples else -1
        if mode != GATHER_PATCH:
            trace_gather_rays(scene.bvh, bundle, eye, rows, d_in, packet, stack, seen, seen_side, seen_vertex,
                              seen_weight)
        for lane in range(min(LANES, n_samples - group)):
            pixel = lo + (group + lane) // count
            radiance = gather_sample(scene, eye, rows[lane], state, density, d_in, mode, seen[lane],
                                     seen_side[lane], seen_vertex[lane], seen_weight[lane], with_emission)[0]
            for c in range(3):
                image[pixel, c] += radiance[c] / count


@jit
def _lane_scratch():
    """Scratch of one task of the gather: a packet, its stack, and per lane the eye-sample row
    (-1 for an empty lane), the patch its final-gather ray meets (-1 for none) and that patch's
    side facing back along the ray."""
    return (new_packet(), new_stack(), np.empty(LANES, dtype=np.int64), np.empty(LANES, dtype=np.int64),
            np.empty(LANES, dtype=np.int64), np.zeros((LANES, 3), dtype=np.int64), np.zeros((LANES, 3)))


@jit
def bundle_gather_terms(scene, bundle, eye, state, density, d_in, mode, radiance, w_eye, incoming_rw,
                        incoming_rb):
    """Per eye sample, emission included: radiance, ``w_eye`` and the incoming terms (see :func:`gather_sample`)."""
    _gather_terms_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
        scene.max_depth, scene.rr_depth, bundle, eye, state, density, d_in, mode, radiance, w_eye, incoming_rw,
        incoming_rb)


@parallel_jit
def _gather_terms_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, bundle, eye, state,
                           density, d_in, mode, radiance, w_eye, incoming_rw, incoming_rb):
    n = radiance.shape[0]
    for block in prange(_n_blocks(n)):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        packet, stack, rows, seen, seen_side, seen_vertex, seen_weight = _lane_scratch()
        _gather_terms_block(scene, bundle, eye, state, density, d_in, mode, radiance, w_eye, incoming_rw, incoming_rb,
                            block * BLOCK, min(n, (block + 1) * BLOCK), packet, stack, rows, seen, seen_side,
                            seen_vertex, seen_weight)


@jit_noalloc
def _gather_terms_block(scene, bundle, eye, state, density, d_in, mode, radiance, w_eye, incoming_rw, incoming_rb, lo,
                        hi, packet, stack, rows, seen, seen_side, seen_vertex, seen_weight):
    """Eye samples ``lo .. hi - 1`` of :func:`bundle_gather_terms` (outside the parallel loop, as in
    :func:`_gather_block`)."""
    for group in range(lo, hi, LANES):
        for lane in range(LANES):
            rows[lane] = group + lane if group + lane < hi else -1
        if mode != GATHER_PATCH:
            trace_gather_rays(scene.bvh, bundle, eye, rows, d_in, packet, stack, seen, seen_side, seen_vertex,
                              seen_weight)
        for lane in range(min(LANES, hi - group)):
            s = group + lane
            _store_terms(gather_sample(scene, eye, s, state, density, d_in, mode, seen[lane], seen_side[lane],
                                       seen_vertex[lane], seen_weight[lane], True), s, radiance, w_eye, incoming_rw,
                         incoming_rb)


@jit_noalloc
def _store_terms(terms, s, radiance, w_eye, incoming_rw, incoming_rb):
    r, w, i1, i2 = terms
    for c in range(3):
        radiance[s, c] = r[c]
        w_eye[s, c] = w[c]
        incoming_rw[s, c] = i1[c]
        incoming_rb[s, c] = i2[c]


@jit
def find_eye_samples(scene, bundle, eye_spp, seed, patch, triangle, side, vertex, vertex_weight,
                     normal_g, normal_s, to_eye, emission, position, throughput, follow):
    """Trace the fixed primary rays: ``eye_spp`` samples per pixel, row-major.

    The samples of pixel i are the first K = eye_spp points ``(radical_inverse_2(k),
    sobol_2(k))`` of the (0, 2)-sequence, shifted modulo 1 by a uniform ``(u, v)`` drawn from
    ``sample_key(seed, i, 0)``: each point alone is uniform on the pixel (so every sample is
    unbiased); for K a power of two both projections are evenly spaced, so edges along the
    image axes (a lamp seen edge-on is a strip a pixel high) are stratified K-fold, and every
    aligned block of a power-of-two count is again stratified, which the iteration's
    rotating blocks of eye samples use. A sample on the back of a one-sided surface, or
    seeing nothing, gets ``patch = -1``. With ``follow`` a ray that meets a mirror goes on
    through it (:func:`renderer.kernels.mirror.through_mirrors`): the hit is the first surface
    that is not a mirror, ``to_eye`` points back along the ray's last segment and
    ``throughput`` holds the mirrors' reflectance, which multiplies everything gathered there.
    """
    _eye_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
        scene.max_depth, scene.rr_depth, bundle, eye_spp, seed, patch, triangle, side, vertex, vertex_weight, normal_g, normal_s,
                  to_eye, emission, position, throughput, follow)


@parallel_jit
def _eye_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, bundle, eye_spp, seed, patch,
                  triangle, side, vertex, vertex_weight, normal_g, normal_s, to_eye, emission, position, throughput, follow):
    for index in prange(camera.width * camera.height):
        pixel = np.int64(index)  # uint64 in the parallel code: the callees would compile twice
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        stack = new_stack()
        for k in range(eye_spp):
            _eye_sample(scene, bundle, pixel, k, eye_spp, pixel * eye_spp + k, seed, stack, patch, triangle, side, vertex,
                        vertex_weight, normal_g, normal_s, to_eye, emission, position, throughput, follow)


@jit
def _eye_sample(scene, bundle, pixel, k, eye_spp, s, seed, stack, patch, triangle, side, vertex, vertex_weight,
                normal_g, normal_s, to_eye, emission, position, throughput, follow):
    """Row ``s`` of the eye samples: sample ``k`` of ``pixel``."""
    cam, mesh = scene.camera, scene.mesh
    key = sample_key(seed, pixel, 0)
    u = uniform(key, 0) + radical_inverse_2(k)
    v = uniform(key, 1) + sobol_2(k)
    o, d = generate_ray(cam, pixel // cam.width, pixel % cam.width, u - math.floor(u), v - math.floor(v))
    tri, b1, b2, d, mirrored = through_mirrors(scene, o, d, stack, follow)
    patch[s] = -1
    triangle[s] = max(tri, 0)
    side[s] = 0
    vertex[s, :] = 0
    vertex_weight[s, :] = 0.0
    normal_g[s, :] = 0.0
    normal_s[s, :] = 0.0
    to_eye[s, :] = 0.0
    emission[s, :] = 0.0
    position[s, :] = 0.0
    throughput[s, :] = 0.0
    if tri < 0:
        return
    x, n_g, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
    w = vec.neg(d)
    sd = side_towards(n_g, w)
    if sd == 1 and not twosided_of(scene.materials, mesh.material[tri]):
        return
    patch[s] = locate_patch(bundle, tri, b1, b2, vertex, vertex_weight, s)
    side[s] = sd
    le = (0.0, 0.0, 0.0)
    if sd == 0:
        le = emitted(scene.emitters.radiance, mesh.emitter[tri], n_s, w)
    for c in range(3):
        normal_g[s, c] = n_g[c]
        normal_s[s, c] = n_s[c]
        to_eye[s, c] = w[c]
        emission[s, c] = mirrored[c] * le[c]
        position[s, c] = x[c]
        throughput[s, c] = mirrored[c]


@jit_noalloc
def accumulate_frame(frame, emission, total, current):
    """``frame += emission`` per pixel, a pixel with a non-finite value zeroed, then added into
    ``total`` and ``current`` (all [N, 3]); returns the number of pixels zeroed.

    One pass for what the engine does after every iteration (four array passes in numpy).
    """
    bad = 0
    for i in range(frame.shape[0]):
        finite = True
        for c in range(3):
            frame[i, c] += emission[i, c]
            finite = finite and math.isfinite(frame[i, c])
        if not finite:
            bad += 1
            for c in range(3):
                frame[i, c] = 0.0
        for c in range(3):
            total[i, c] += frame[i, c]
            current[i, c] += frame[i, c]
    return bad


_EMISSION_SAMPLE = 1  # sample index of the emission image's per-pixel shift (the eye samples use 0)


@jit
def emission_image(scene, spp, seed, pixels, mean, variance, follow):
    """The emission seen directly, from ``spp`` camera samples per pixel: per pixel (row-major) the
    mean and the variance of the mean, each [N, 3], at the flat pixel indices ``pixels`` (the
    others are left as they are: the caller passes those an emitter may be seen in). With
    ``follow``, also the emission seen through mirrors, as the eye samples see it.

    The samples are the first ``spp`` points of the eye samples' (0, 2)-sequence under a shift
    of their own, so the image is independent of the eye samples. The variance is that of
    independent samples: stratification with one sample per stratum can only lower it.
    """
    _emission_parallel(scene.mesh, scene.materials, scene.emitters, scene.bvh, scene.lights, scene.camera,
                       scene.max_depth, scene.rr_depth, spp, seed, pixels, mean, variance, follow)


@parallel_jit
def _emission_parallel(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth, spp, seed, pixels, mean,
                       variance, follow):
    n = pixels.shape[0]
    for block in prange(_n_blocks(n)):
        scene = KernelScene(mesh, materials, emitters, bvh, lights, camera, max_depth, rr_depth)
        stack = new_stack()
        for i in range(block * BLOCK, min(n, (block + 1) * BLOCK)):
            pixel = pixels[i]
            key = sample_key(seed, pixel, _EMISSION_SAMPLE)
            total = (0.0, 0.0, 0.0)
            total_sq = (0.0, 0.0, 0.0)
            for k in range(spp):
                u = uniform(key, 0) + radical_inverse_2(k)
                v = uniform(key, 1) + sobol_2(k)
                o, d = generate_ray(camera, pixel // camera.width, pixel % camera.width, u - math.floor(u),
                                    v - math.floor(v))
                tri, b1, b2, d, mirrored = through_mirrors(scene, o, d, stack, follow)
                if tri < 0 or mesh.emitter[tri] < 0:
                    continue
                _, n_g, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
                w = vec.neg(d)
                if side_towards(n_g, w) != 0:
                    continue
                le = vec.mul(mirrored, emitted(emitters.radiance, mesh.emitter[tri], n_s, w))
                total = vec.add(total, le)
                total_sq = vec.add(total_sq, vec.mul(le, le))
            for c in range(3):
                m = total[c] / spp
                mean[pixel, c] = m
                variance[pixel, c] = max(total_sq[c] / spp - m * m, 0.0) / max(spp - 1, 1)
