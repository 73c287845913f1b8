"""Benchmark: a path vertex's shading one hit at a time against a batch of hits in SoA rows.

The question this answers is whether a *wavefront* path tracer (many paths per thread,
their state in one array per quantity) would shade faster than the present one, which
shades its four lanes one after the other in scalar float64 code (see "Speed" in
docs/renderer-kernels.md). Both sides run the same part of a diffuse vertex with the
renderer's own kernels: the surface point and normals of the hit
(``geometry.surface_point``, or ``geometry.corner_blend`` on gathered corners), the shading frame, the incident direction in it, a
cosine-weighted direction from the sample's random numbers and the spawned ray's origin.

* per hit: one loop that does everything for a hit before the next, as ``path.trace_paths``
  does;
* batch: a scalar loop that gathers the hit triangles' vertices into one row per
  coordinate, then loops over the rows that call the same kernels. LLVM's loop vectoriser
  turns such a loop into 8-lane AVX-512 (or 4-lane AVX2) code when the kernels inline into
  it, their branches become selects, the rows are contiguous float64 and, as numba cannot
  say that arrays do not overlap, the loop writes few enough rows for LLVM's run-time
  overlap checks: one loop writing the seven outputs stays scalar, two loops writing four
  and three (each recomputing the vertex) vectorise. The indexed loads of the gather stay
  scalar.

The two must give the same bits (IEEE operations in the same order: vector lanes round
as the scalar code does). Hits are random points on random triangles of cornell-caustic
(6412 triangles), ``--batch`` hits at a time (a wavefront's batch per thread, in the
cache), ``--rounds`` batches in one kernel call per timing,
timed ``--repeats`` times interleaved, best of each in CPU seconds. Last line:
``wavefront_shading_speedup=<per-hit seconds / the faster batch's seconds>``.

    python examples/bench_wavefront_shading.py [--batch 256] [--rounds 4000] [--repeats 5] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from renderer.kernels.bsdf import cosine_hemisphere
from renderer.kernels.data import prepare_scene
from renderer.kernels.frame import frame_from_normal, to_local, to_world
from renderer.kernels.geometry import corner_blend, offset_origin, surface_point
from renderer.kernels.jit import jit_inline, jit_noalloc
from renderer.kernels.rng import uniform
from renderer.scene.builtin import load_builtin

_U1, _U2 = 6, 7  # random dimensions of the direction at a path's first vertex (path.DIMS_PER_VERTEX)


@jit_inline
def _diffuse_bounce(n_s, d, keys, i):
    """Hit ``i``'s incident direction in the shading frame of ``n_s`` and its cosine-weighted new direction."""
    frame = frame_from_normal(n_s)
    wi = to_local(frame, (-d[0, i], -d[1, i], -d[2, i]))
    wo = to_world(frame, cosine_hemisphere(uniform(keys[i], _U1), uniform(keys[i], _U2)))
    return wi, wo


@jit_inline
def _write_ray(out, i, p, n_g, wi, wo):
    """Column ``i`` of ``out``: the new ray's origin and direction, and the incident cosine."""
    o = offset_origin(p, n_g, wo)
    for c in range(3):
        out[c, i] = o[c]
        out[3 + c, i] = wo[c]
    out[6, i] = wi[2]


@jit_noalloc
def shade_per_hit(positions, normals, triangles, tri, b, d, keys, out):
    """Each hit's surface point, frame and new ray, one hit after the other.

    ``b``: [2, N] barycentrics; ``d``: [3, N] ray directions; ``out``: [7, N] the new ray's
    origin and direction and the cosine of the incident direction.
    """
    for i in range(tri.shape[0]):
        p, n_g, n_s = surface_point(positions, normals, triangles, tri[i], b[0, i], b[1, i])
        wi, wo = _diffuse_bounce(n_s, d, keys, i)
        _write_ray(out, i, p, n_g, wi, wo)


@jit_noalloc
def gather_vertices(positions, normals, triangles, tri, corners):
    """The hit triangles' vertex positions and normals: ``corners[3 * j + c]`` (positions) and
    ``corners[9 + 3 * j + c]`` (normals), coordinate ``c`` of corner ``j``, one row each."""
    for i in range(tri.shape[0]):
        for j in range(3):
            v = triangles[tri[i], j]
            for c in range(3):
                corners[3 * j + c, i] = positions[v, c]
                corners[9 + 3 * j + c, i] = normals[v, c]


@jit_inline
def _batch_vertex(corners, b, d, keys, i):
    """Hit ``i`` of the gathered batch: ``(p, n_g, wi, wo)`` as :func:`shade_per_hit` finds them."""
    p, n_g, n_s = corner_blend((corners[0, i], corners[1, i], corners[2, i]),
                               (corners[3, i], corners[4, i], corners[5, i]),
                               (corners[6, i], corners[7, i], corners[8, i]),
                               (corners[9, i], corners[10, i], corners[11, i]),
                               (corners[12, i], corners[13, i], corners[14, i]),
                               (corners[15, i], corners[16, i], corners[17, i]), b[0, i], b[1, i])
    wi, wo = _diffuse_bounce(n_s, d, keys, i)
    return p, n_g, wi, wo


@jit_noalloc
def shade_batch_one_loop(corners, b, d, keys, out):
    """The gathered batch in one loop writing all seven rows of ``out``: LLVM leaves it scalar
    (it would need more run-time checks that the rows do not overlap the inputs than it allows)."""
    for i in range(keys.shape[0]):
        p, n_g, wi, wo = _batch_vertex(corners, b, d, keys, i)
        _write_ray(out, i, p, n_g, wi, wo)


@jit_noalloc
def shade_batch_two_loops(corners, b, d, keys, out):
    """The gathered batch in two loops of at most four rows each (origins and cosine, then
    directions), each recomputing the vertex: both loops vectorise."""
    for i in range(keys.shape[0]):
        p, n_g, wi, wo = _batch_vertex(corners, b, d, keys, i)
        o = offset_origin(p, n_g, wo)
        for c in range(3):
            out[c, i] = o[c]
        out[6, i] = wi[2]
    for i in range(keys.shape[0]):
        wo = _batch_vertex(corners, b, d, keys, i)[3]
        for c in range(3):
            out[3 + c, i] = wo[c]


@jit_noalloc
def repeat_per_hit(rounds, positions, normals, triangles, tri, b, d, keys, out):
    """:func:`shade_per_hit` ``rounds`` times (timed inside one kernel: no call overhead per round)."""
    for _ in range(rounds):
        shade_per_hit(positions, normals, triangles, tri, b, d, keys, out)


@jit_noalloc
def repeat_batch(rounds, two_loops, positions, normals, triangles, tri, b, d, keys, corners, out):
    """The gather and one of the batch shadings, ``rounds`` times."""
    for _ in range(rounds):
        gather_vertices(positions, normals, triangles, tri, corners)
        if two_loops:
            shade_batch_two_loops(corners, b, d, keys, out)
        else:
            shade_batch_one_loop(corners, b, d, keys, out)


def random_hits(mesh, n: int, seed: int = 1) -> tuple[np.ndarray, ...]:
    """``n`` random points on random triangles, random incident directions and sample keys."""
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, mesh.triangles.shape[0], n)
    b = rng.random((2, n))
    flip = b.sum(axis=0) > 1.0
    b[:, flip] = 1.0 - b[:, flip]
    d = rng.normal(size=(3, n))
    d /= np.linalg.norm(d, axis=0)
    keys = rng.integers(0, 2**63, n).astype(np.uint64)
    return tri, b, d, keys


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256, help="hits shaded per call (default 256)")
    parser.add_argument("--rounds", type=int, default=4000, help="batches per timing (default 4000)")
    parser.add_argument("--repeats", type=int, default=5, help="timings of each side (default 5)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random hits (default 1)")
    args = parser.parse_args()
    if args.batch < 1 or args.rounds < 1 or args.repeats < 1:
        parser.error("--batch, --rounds and --repeats must be positive")

    mesh = prepare_scene(load_builtin("cornell-caustic"))[0].mesh
    tri, b, d, keys = random_hits(mesh, args.batch, args.seed)
    corners = np.empty((18, args.batch))
    outputs = {name: np.empty((7, args.batch)) for name in ("per hit", "one loop", "two loops")}

    def per_hit(rounds):
        repeat_per_hit(rounds, mesh.positions, mesh.normals, mesh.triangles, tri, b, d, keys, outputs["per hit"])

    def batch(two_loops, out):
        def run(rounds):
            repeat_batch(rounds, two_loops, mesh.positions, mesh.normals, mesh.triangles, tri, b, d, keys, corners, out)
        return run

    sides = {"per hit": per_hit, "one loop": batch(False, outputs["one loop"]),
             "two loops": batch(True, outputs["two loops"])}
    for side in sides.values():
        side(1)
    for name in ("one loop", "two loops"):
        if not np.array_equal(outputs[name], outputs["per hit"]):
            raise SystemExit(f"bench_wavefront_shading: the batch ({name}) differs from the per-hit results")

    best = dict.fromkeys(sides, np.inf)
    for _ in range(args.repeats):
        for name, side in sides.items():
            start = time.process_time()
            side(args.rounds)
            best[name] = min(best[name], (time.process_time() - start) / (args.rounds * args.batch))
    print(f"ns per hit, batches of {args.batch} (the same bits on every side): "
          + ", ".join(f"{name} {seconds * 1e9:.1f}" for name, seconds in best.items()))
    print(f"wavefront_shading_speedup={best['per hit'] / min(best['one loop'], best['two loops']):.3f}")


if __name__ == "__main__":
    main()
